//! The SMH flight controller's MAVLink dialect: `common.xml` plus the SMH messages
//! (`SMH_ACTUATORS`, `SMH_CONTROLLER`) and the command `MAV_CMD_SMH_FLY_TRAJECTORY`,
//! generated from `message_definitions/smh.xml` by `mavlink-bindgen` at build time.
//!
//! Built on `mavlink-core` (not the `mavlink` crate, which refuses `std` and `embedded`
//! together). Features: `std` for the host, `embedded` for `no_std` targets; one of them is
//! required (`std` is the default), both together work (std wins). From a no_std crate:
//! `smh-dialect = { path = "../mav-dialect", default-features = false, features = ["embedded"] }`.
//!
//! The generated code refers to `crate::...` items of `mavlink-core`, so everything of
//! `mavlink_core` is re-exported here: `smh_dialect::MavHeader`, `smh_dialect::MAVLinkV2MessageRaw`,
//! `smh_dialect::Message`, ... and the dialect is `smh_dialect::smh`
//! (`smh_dialect::smh::MavMessage`, `smh_dialect::smh::SMH_ACTUATORS_DATA`, ...).
//!
//! # Frames without the `MavMessage` enum (small flash on the target)
//!
//! Decoding through `MavMessage::parse` links the (de)serializers of all ~236 messages
//! (about 50 KB of .text on thumbv7em); handle raw frames and call only the `*_DATA` types the
//! node needs. Everything below is `no_std`, allocation-free and I/O-free:
//!
//! ```
//! use smh_dialect::smh::{MavCmd, COMMAND_LONG_DATA, HEARTBEAT_DATA, SMH_ACTUATORS_DATA};
//! use smh_dialect::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, MessageData};
//!
//! // Build a MAVLink 2 frame from one message's data (CRC_EXTRA comes from the type).
//! let header = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
//! let mut tx = MAVLinkV2MessageRaw::new();
//! tx.serialize_message_data(header, &SMH_ACTUATORS_DATA { t1: 19.6, ..SMH_ACTUATORS_DATA::DEFAULT });
//! let wire: &[u8] = tx.raw_bytes(); // 0xFD ... CRC, trailing payload zeros stripped
//!
//! // Parse a received frame: copy it into a raw buffer (it must start at the 0xFD marker;
//! // check the length and incompat_flags yourself), look up CRC_EXTRA only for the ids you
//! // handle, check the CRC, then deserialize only that message. `deser` zero-fills
//! // truncated payloads.
//! let mut rx = MAVLinkV2MessageRaw::new();
//! rx.as_mut_slice()[..wire.len()].copy_from_slice(wire);
//! let extra_crc = match rx.message_id() {
//!     HEARTBEAT_DATA::ID => Some(HEARTBEAT_DATA::EXTRA_CRC),
//!     COMMAND_LONG_DATA::ID => Some(COMMAND_LONG_DATA::EXTRA_CRC),
//!     SMH_ACTUATORS_DATA::ID => Some(SMH_ACTUATORS_DATA::EXTRA_CRC),
//!     _ => None, // unknown id: drop
//! };
//! assert!(rx.has_valid_crc_with_extra_crc(extra_crc.unwrap()));
//! let act = SMH_ACTUATORS_DATA::deser(MavlinkVersion::V2, rx.payload()).unwrap();
//! assert_eq!(act.t1, 19.6);
//! # let _ = MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY;
//! ```
//!
//! Alternatives: `rx.has_valid_crc::<smh::MavMessage>()` looks CRC_EXTRA up for every id of
//! the dialect (`<smh::MavMessage as Message>::extra_crc(id)`, about 1.6 KB; it returns 0 for
//! unknown ids, so reject those first); `MavlinkReader::new(&bytes[..]).read_raw_message::<smh::MavMessage>(MavlinkVersion::V2)`
//! finds frames in a byte stream or datagram (resynchronises after garbage, checks CRC),
//! about 5 KB more.
//!
//! Trap: `COMMAND_LONG_DATA::command` (and `COMMAND_INT_DATA::command`) is the `MavCmd` enum,
//! so a command id the dialect does not define fails `deser` with
//! `ParserError::InvalidEnum`. To answer such a command with `MAV_RESULT_UNSUPPORTED`, read the
//! id from the payload (little-endian `u16` at payload offset 28 in both COMMAND_LONG and
//! COMMAND_INT). Every enum-typed field behaves the same way (e.g. `COMMAND_INT_DATA::frame`).
#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(not(any(feature = "std", feature = "embedded")))]
compile_error!("smh-dialect needs the `std` (host) or the `embedded` (no_std) feature");

pub use mavlink_core::*;

include!(concat!(env!("OUT_DIR"), "/smh_mod.rs"));

/// Message id of `SMH_ACTUATORS`.
pub const SMH_ACTUATORS_ID: u32 = 52800;
/// Message id of `SMH_CONTROLLER`.
pub const SMH_CONTROLLER_ID: u32 = 52801;
/// Message id of `SMH_HIL_STATE` (hardware-in-the-loop state, simulator -> vehicle).
pub const SMH_HIL_STATE_ID: u32 = 52802;
/// Message id of `SMH_HIL_SENSORS` (hardware-in-the-loop sensor samples of one tick,
/// simulator -> vehicle).
pub const SMH_HIL_SENSORS_ID: u32 = 52803;
/// Command id of `MAV_CMD_SMH_FLY_TRAJECTORY` (in `COMMAND_LONG`/`COMMAND_INT`).
pub const MAV_CMD_SMH_FLY_TRAJECTORY_ID: u16 = 31100;
