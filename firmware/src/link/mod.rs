//! MAVLink link layer: stream/datagram parser, MAVLink 2 encoder and a prioritised outgoing
//! frame queue. `no_std`, allocation-free, no `unsafe`, and panic-free on any input.
//!
//! The layer works on raw frames and calls only the `*_DATA` (de)serializers of the messages the
//! node handles. It deliberately never touches the dialect's `MavMessage` enum (neither
//! `MavMessage::parse` nor `Message::extra_crc`): that enum links the code of every message of
//! the dialect (about 50 KB of flash on the target). The messages accepted on input are listed
//! once, in [`parser::MESSAGES`].
//!
//! - [`parser`]: [`Parser`] turns bytes (a UART stream or UDP datagrams) into checked
//!   [`Frame`]s, resynchronising after garbage, false start bytes, bad CRCs and partial frames.
//! - [`encoder`]: [`Encoder`] writes MAVLink 2 frames (unsigned, trailing payload zeros
//!   truncated) into caller buffers.
//! - [`signing`]: [`Signing`] checks incoming MAVLink 2 signatures (one stream table for all
//!   links, replay and stale checks) and signs outgoing frames.
//! - [`queue`]: [`TxQueue`], a fixed-capacity outgoing frame queue with per-frame
//!   [`Priority`] and a drop policy that never sacrifices `Critical` frames (HEARTBEAT,
//!   COMMAND_ACK) for less important ones.
//!
//! Wire contract: `docs/mavlink-wire.md`, section 0 (framing) and 7 (other input).

pub mod encoder;
pub mod parser;
pub mod queue;
pub mod signing;

pub use encoder::Encoder;
pub use parser::{lookup, Frame, MsgSpec, Parser, ParserStats, MESSAGES};
pub use queue::{OutQueue, Priority, PushOutcome, QueueStats, TxQueue};
pub use signing::{Refusal, SecretKey, Signing, SigningStats};

/// Start byte (magic) of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// Start byte (magic) of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// Largest payload of any MAVLink frame.
pub const MAX_PAYLOAD_LEN: usize = 255;
/// Length of a MAVLink 2 signature (link id, 6-byte timestamp, 6-byte signature).
pub const SIGNATURE_LEN: usize = 13;
/// MAVLink 2 header length including the start byte.
pub const V2_HEADER_LEN: usize = 10;
/// MAVLink 1 header length including the start byte.
pub const V1_HEADER_LEN: usize = 6;
/// Checksum length (both versions).
pub const CHECKSUM_LEN: usize = 2;
/// Largest MAVLink frame on the wire: a signed MAVLink 2 frame with a 255-byte payload
/// (10 + 255 + 2 + 13 = 280 bytes).
pub const MAX_FRAME_LEN: usize = V2_HEADER_LEN + MAX_PAYLOAD_LEN + CHECKSUM_LEN + SIGNATURE_LEN;
/// `incompat_flags` bit: the frame is signed (13-byte signature after the checksum).
pub const IFLAG_SIGNED: u8 = 0x01;
