//! Byte-at-a-time MAVLink 1/2 parser with resynchronisation.
//!
//! # API
//!
//! Frames are delivered through a callback, because one input byte can complete more than one
//! frame: after a false start byte is rejected, the bytes buffered behind it are re-scanned and
//! may hold several complete frames (see below).
//!
//! - [`Parser::push`] feeds one byte, [`Parser::push_slice`] many;
//! - [`Parser::finish`] declares the end of the input (end of a UDP datagram): a candidate frame
//!   still incomplete is dropped (counted in [`ParserStats::truncated`]) and the bytes behind its
//!   start byte are re-scanned, so nothing complete is held back;
//! - [`Parser::parse_datagram`] is `push_slice` + `finish`, for transports where each datagram
//!   must be parsed independently (UDP). A UART stream uses `push`/`push_slice` only.
//!
//! # Checks
//!
//! A frame is accepted when its start byte is 0xFE (MAVLink 1) or 0xFD (MAVLink 2), its message
//! id is in [`MESSAGES`] (unknown ids cannot be CRC-checked: dropped, counted in
//! [`ParserStats::unknown_id`]), its MAVLink 2 `incompat_flags` has no bit other than 0x01
//! (else dropped, [`ParserStats::bad_flags`]) and its CRC-16/MCRF4XX over header and payload
//! plus the message's CRC_EXTRA matches (else [`ParserStats::crc_errors`]). Unknown
//! `compat_flags` are ignored. Signed frames (`incompat_flags` 0x01) are accepted with their
//! 13-byte signature kept in [`Frame::signature`]: the parser does not verify it, the node
//! does ([`super::signing`]). A payload longer than the message's known length (a sender with newer extension
//! fields) is accepted; a shorter one (MAVLink 2 zero truncation, or a MAVLink 1 sender without
//! extensions) is zero-filled: [`Frame::payload`] is always a full 255-byte zero-filled buffer.
//!
//! # Resynchronisation
//!
//! The parser keeps the current candidate frame, from its start byte on, in a 280-byte buffer
//! (the largest frame). Bytes outside a candidate that are not start bytes are discarded. When
//! the candidate is rejected (bad flags or unknown id as soon as the header is in, bad CRC once
//! the frame is complete), only its start byte is dropped and the buffered bytes behind it are
//! re-scanned for the next start byte, exactly as if they arrived again. So a false start byte
//! (0xFD inside garbage, with whatever length) or a partial frame never swallows a following
//! good frame: the good frame's start byte is reached on the re-scan. The only way a good frame
//! can be lost is that a false candidate starting before it *passes* all checks (known id, valid
//! flags and a matching 16-bit CRC over bytes that include the good frame's start byte). A
//! candidate is at most 280 bytes long, so after arbitrary garbage every frame starting at
//! least 279 bytes after the garbage is found (for frames without stray start bytes inside).
//!
//! Each input position becomes a candidate start at most once, so the work per byte is bounded
//! (at most 280 re-scans of a byte in the worst, adversarial case; one pass on clean input).
//!
//! # Counters
//!
//! [`ParserStats`] counters wrap (mod 2^32). Every input byte ends up in exactly one of: an
//! accepted frame, [`ParserStats::bytes_discarded`] (garbage and the start bytes of rejected
//! candidates), or the pending candidate ([`Parser::pending`]). Drop counters count rejected
//! candidates: in garbage a false start byte counts like a real broken frame.

// PING, SET_MODE and REQUEST_DATA_STREAM are deprecated in common.xml, but clients still send
// (and expect) them.
#![allow(deprecated)]

use smh_dialect::smh::{
    ATT_POS_MOCAP_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, FILE_TRANSFER_PROTOCOL_DATA,
    FOLLOW_TARGET_DATA, HEARTBEAT_DATA, HIL_GPS_DATA, HIL_SENSOR_DATA, HIL_STATE_QUATERNION_DATA,
    LOG_ERASE_DATA, LOG_REQUEST_DATA_DATA, LOG_REQUEST_END_DATA, LOG_REQUEST_LIST_DATA,
    MANUAL_CONTROL_DATA, MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA,
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MISSION_SET_CURRENT_DATA, ODOMETRY_DATA, PARAM_REQUEST_LIST_DATA,
    PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PING_DATA, RADIO_STATUS_DATA,
    REQUEST_DATA_STREAM_DATA, SETUP_SIGNING_DATA, SET_ATTITUDE_TARGET_DATA, SET_MODE_DATA,
    SET_POSITION_TARGET_GLOBAL_INT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA, SMH_ACTUATORS_DATA,
    SMH_HIL_SENSORS_DATA, SMH_HIL_STATE_DATA, SYSTEM_TIME_DATA, TIMESYNC_DATA,
    VISION_POSITION_ESTIMATE_DATA,
};
use smh_dialect::{calculate_crc, MavlinkVersion, MessageData};

use super::{
    CHECKSUM_LEN, IFLAG_SIGNED, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, SIGNATURE_LEN, STX_V1, STX_V2,
    V1_HEADER_LEN, V2_HEADER_LEN,
};

/// What the parser knows about one accepted message id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgSpec {
    /// Message id.
    pub id: u32,
    /// CRC_EXTRA seed byte of the message definition.
    pub crc_extra: u8,
    /// Full payload length known to the dialect (`MessageData::ENCODED_LEN`). Received payloads
    /// may be shorter (zero-filled) or longer (newer extension fields; kept, CRC-checked).
    pub len: u8,
}

macro_rules! spec {
    ($t:ty) => {
        MsgSpec {
            id: <$t as MessageData>::ID,
            crc_extra: <$t as MessageData>::EXTRA_CRC,
            len: {
                assert!(<$t as MessageData>::ENCODED_LEN <= MAX_PAYLOAD_LEN);
                <$t as MessageData>::ENCODED_LEN as u8
            },
        }
    };
}

/// The message ids the node accepts on input, with CRC_EXTRA and length taken from the
/// dialect. This is the only place that decides which ids are accepted; every other id is
/// dropped (and counted) by the parser.
pub const MESSAGES: [MsgSpec; 41] = [
    spec!(HEARTBEAT_DATA),
    spec!(SYSTEM_TIME_DATA),
    spec!(PING_DATA),
    spec!(SET_MODE_DATA),
    spec!(PARAM_REQUEST_READ_DATA),
    spec!(PARAM_REQUEST_LIST_DATA),
    spec!(PARAM_SET_DATA),
    spec!(MISSION_REQUEST_LIST_DATA),
    spec!(MISSION_COUNT_DATA),
    spec!(MISSION_ITEM_DATA),
    spec!(MISSION_ITEM_INT_DATA),
    spec!(MISSION_REQUEST_DATA),
    spec!(MISSION_REQUEST_INT_DATA),
    spec!(MISSION_ACK_DATA),
    spec!(MISSION_CLEAR_ALL_DATA),
    spec!(MISSION_SET_CURRENT_DATA),
    spec!(REQUEST_DATA_STREAM_DATA),
    spec!(MANUAL_CONTROL_DATA),
    spec!(COMMAND_INT_DATA),
    spec!(COMMAND_LONG_DATA),
    spec!(SET_POSITION_TARGET_LOCAL_NED_DATA),
    spec!(FILE_TRANSFER_PROTOCOL_DATA),
    spec!(TIMESYNC_DATA),
    spec!(HIL_STATE_QUATERNION_DATA),
    spec!(SMH_ACTUATORS_DATA),
    spec!(SMH_HIL_STATE_DATA),
    spec!(SMH_HIL_SENSORS_DATA),
    spec!(HIL_SENSOR_DATA),
    spec!(HIL_GPS_DATA),
    spec!(ATT_POS_MOCAP_DATA),
    spec!(VISION_POSITION_ESTIMATE_DATA),
    spec!(ODOMETRY_DATA),
    spec!(RADIO_STATUS_DATA),
    spec!(SETUP_SIGNING_DATA),
    spec!(FOLLOW_TARGET_DATA),
    spec!(SET_POSITION_TARGET_GLOBAL_INT_DATA),
    spec!(SET_ATTITUDE_TARGET_DATA),
    spec!(LOG_REQUEST_LIST_DATA),
    spec!(LOG_REQUEST_DATA_DATA),
    spec!(LOG_ERASE_DATA),
    spec!(LOG_REQUEST_END_DATA),
];

/// Looks a message id up in [`MESSAGES`].
pub fn lookup(id: u32) -> Option<&'static MsgSpec> {
    MESSAGES.iter().find(|m| m.id == id)
}

/// A received, CRC-checked frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// 1 (magic 0xFE) or 2 (magic 0xFD).
    pub version: u8,
    /// MAVLink 2 `incompat_flags` (0 or [`super::IFLAG_SIGNED`]); 0 for MAVLink 1.
    pub incompat_flags: u8,
    /// MAVLink 2 `compat_flags` as received (not interpreted); 0 for MAVLink 1.
    pub compat_flags: u8,
    /// Sequence number.
    pub seq: u8,
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Message id (24 bits in MAVLink 2, 8 bits in MAVLink 1).
    pub msg_id: u32,
    /// Payload as received, zero-filled up to 255 bytes (so truncated payloads read as full).
    pub payload: [u8; MAX_PAYLOAD_LEN],
    /// Payload length as received on the wire.
    pub payload_len: u8,
    /// The CRC as received (checked).
    pub checksum: u16,
    /// The 13-byte signature trailer (link id, timestamp, signature) of a signed MAVLink 2
    /// frame, as received (checked by [`super::signing::Signing::admit`]); zeros otherwise.
    pub signature: [u8; SIGNATURE_LEN],
}

impl Frame {
    /// The received payload bytes (without the zero fill).
    pub fn payload(&self) -> &[u8] {
        &self.payload[..usize::from(self.payload_len)]
    }

    /// The MAVLink 2 header as it was on the wire (magic through message id): with the
    /// payload and CRC, what a signature covers.
    pub fn header_v2(&self) -> [u8; V2_HEADER_LEN] {
        let id = self.msg_id.to_le_bytes();
        [
            STX_V2,
            self.payload_len,
            self.incompat_flags,
            self.compat_flags,
            self.seq,
            self.sysid,
            self.compid,
            id[0],
            id[1],
            id[2],
        ]
    }

    /// Whether the frame carried a signature (checked by the node, not by the parser).
    pub fn is_signed(&self) -> bool {
        self.version == 2 && self.incompat_flags & IFLAG_SIGNED != 0
    }

    /// Length the frame had on the wire (header, payload, checksum, signature).
    pub fn wire_len(&self) -> usize {
        let header = if self.version == 1 {
            V1_HEADER_LEN
        } else {
            V2_HEADER_LEN
        };
        let signature = if self.is_signed() { SIGNATURE_LEN } else { 0 };
        header + usize::from(self.payload_len) + CHECKSUM_LEN + signature
    }

    /// Deserializes the payload as message `M` (zero-filled to `M::ENCODED_LEN`). `None` when
    /// the frame carries another message id or the payload does not decode (e.g. an enum field
    /// with a value the dialect does not define: see [`Frame::command_id`]).
    pub fn decode<M: MessageData>(&self) -> Option<M> {
        if self.msg_id != M::ID {
            return None;
        }
        let payload = self.payload.get(..M::ENCODED_LEN)?;
        M::deser(MavlinkVersion::V2, payload).ok()
    }

    /// The command id (`u16` at payload offset 28) of a COMMAND_LONG or COMMAND_INT frame,
    /// read from the raw bytes, so it works for command ids the dialect does not define
    /// (whose `decode` fails with `InvalidEnum`) and can be answered with UNSUPPORTED.
    /// `None` for other messages.
    pub fn command_id(&self) -> Option<u16> {
        if self.msg_id == COMMAND_LONG_DATA::ID || self.msg_id == COMMAND_INT_DATA::ID {
            Some(u16::from_le_bytes([self.payload[28], self.payload[29]]))
        } else {
            None
        }
    }
}

/// Parser counters. All wrap (mod 2^32).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParserStats {
    /// Frames accepted.
    pub frames_ok: u32,
    /// Complete candidates with a known id and valid flags whose CRC did not match.
    pub crc_errors: u32,
    /// Candidates whose message id is not in [`MESSAGES`].
    pub unknown_id: u32,
    /// MAVLink 2 candidates with an `incompat_flags` bit other than 0x01.
    pub bad_flags: u32,
    /// Candidates still incomplete at [`Parser::finish`] (end of a datagram).
    pub truncated: u32,
    /// Bytes not part of an accepted frame: garbage between frames and the start bytes of
    /// rejected candidates (the rest of a rejected candidate is re-scanned and counted by
    /// what it turns out to be).
    pub bytes_discarded: u32,
}

impl ParserStats {
    /// Rejected candidates of any kind.
    pub fn drops(&self) -> u32 {
        self.crc_errors
            .wrapping_add(self.unknown_id)
            .wrapping_add(self.bad_flags)
            .wrapping_add(self.truncated)
    }
}

/// Outcome of checking the buffered candidate.
enum Check {
    /// Not enough bytes yet to decide.
    NeedMore,
    /// A valid frame of this wire length starts the buffer.
    Accept(usize),
    /// The candidate starting the buffer is invalid.
    Reject(Reject),
}

enum Reject {
    Crc,
    UnknownId,
    BadFlags,
}

/// Byte-at-a-time MAVLink 1/2 parser (see the module documentation).
#[derive(Debug, Clone)]
pub struct Parser {
    /// The current candidate, from its start byte on: `buf[..len]`; `buf[0]` is a start byte
    /// whenever `len > 0`.
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    stats: ParserStats,
}

impl Default for Parser {
    fn default() -> Self {
        Self::new()
    }
}

fn is_stx(b: u8) -> bool {
    b == STX_V1 || b == STX_V2
}

impl Parser {
    /// An empty parser.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            stats: ParserStats {
                frames_ok: 0,
                crc_errors: 0,
                unknown_id: 0,
                bad_flags: 0,
                truncated: 0,
                bytes_discarded: 0,
            },
        }
    }

    /// Counters since creation (or [`Parser::reset_stats`]).
    pub fn stats(&self) -> &ParserStats {
        &self.stats
    }

    /// Zeroes the counters.
    pub fn reset_stats(&mut self) {
        self.stats = ParserStats::default();
    }

    /// Bytes of the current, still incomplete candidate frame.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Feeds one byte; calls `on_frame` for every frame it completes (zero, one or, after a
    /// re-scan, several).
    pub fn push(&mut self, byte: u8, mut on_frame: impl FnMut(&Frame)) {
        self.push_byte(byte, &mut on_frame);
    }

    /// Feeds a slice of bytes; calls `on_frame` for every completed frame, in stream order.
    pub fn push_slice(&mut self, bytes: &[u8], mut on_frame: impl FnMut(&Frame)) {
        for &b in bytes {
            self.push_byte(b, &mut on_frame);
        }
    }

    /// End of input (end of a datagram): drops the incomplete candidate, if any (counted in
    /// [`ParserStats::truncated`]), re-scans the bytes behind its start byte and delivers any
    /// complete frame found there. Afterwards the parser is empty.
    pub fn finish(&mut self, mut on_frame: impl FnMut(&Frame)) {
        while self.len > 0 {
            // `process` left an incomplete candidate at the front.
            self.stats.truncated = self.stats.truncated.wrapping_add(1);
            self.reject_front();
            self.process(&mut on_frame);
        }
    }

    /// Parses one datagram independently of any other: [`Parser::push_slice`] then
    /// [`Parser::finish`].
    pub fn parse_datagram(&mut self, datagram: &[u8], mut on_frame: impl FnMut(&Frame)) {
        self.push_slice(datagram, &mut on_frame);
        self.finish(&mut on_frame);
    }

    /// Discards the pending candidate without re-scanning it (counted as discarded bytes).
    pub fn reset(&mut self) {
        self.stats.bytes_discarded = self.stats.bytes_discarded.wrapping_add(self.len as u32);
        self.len = 0;
    }

    fn push_byte(&mut self, byte: u8, on_frame: &mut impl FnMut(&Frame)) {
        if self.len == 0 && !is_stx(byte) {
            self.stats.bytes_discarded = self.stats.bytes_discarded.wrapping_add(1);
            return;
        }
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = byte;
                self.len += 1;
            }
            None => {
                // Unreachable: a candidate is decided at MAX_FRAME_LEN bytes at the latest.
                // Recover anyway rather than panic.
                self.reset();
                return;
            }
        }
        self.process(on_frame);
    }

    /// Decides candidates at the front of the buffer until one needs more bytes or the
    /// buffer is empty.
    fn process(&mut self, on_frame: &mut impl FnMut(&Frame)) {
        while self.len > 0 {
            match self.check() {
                Check::NeedMore => return,
                Check::Accept(total) => {
                    let frame = self.frame(total);
                    self.stats.frames_ok = self.stats.frames_ok.wrapping_add(1);
                    on_frame(&frame);
                    self.drop_front(total);
                }
                Check::Reject(why) => {
                    let counter = match why {
                        Reject::Crc => &mut self.stats.crc_errors,
                        Reject::UnknownId => &mut self.stats.unknown_id,
                        Reject::BadFlags => &mut self.stats.bad_flags,
                    };
                    *counter = counter.wrapping_add(1);
                    self.reject_front();
                }
            }
        }
    }

    /// Drops the start byte of a rejected candidate and re-scans what follows it.
    fn reject_front(&mut self) {
        self.stats.bytes_discarded = self.stats.bytes_discarded.wrapping_add(1);
        self.drop_front(1);
    }

    /// Removes `n` bytes from the front, then any non-start bytes (counted as discarded), so
    /// that the buffer is empty or starts with a start byte.
    fn drop_front(&mut self, n: usize) {
        let len = self.len.min(self.buf.len());
        let mut start = n.min(len);
        let skip_from = start;
        while start < len && !is_stx(self.buf[start]) {
            start += 1;
        }
        self.stats.bytes_discarded = self
            .stats
            .bytes_discarded
            .wrapping_add((start - skip_from) as u32);
        self.buf.copy_within(start..len, 0);
        self.len = len - start;
    }

    /// Examines the candidate `buf[..len]` (`buf[0]` is a start byte).
    fn check(&self) -> Check {
        let b = &self.buf[..self.len.min(self.buf.len())];
        let Some(&stx) = b.first() else {
            return Check::NeedMore;
        };
        let v2 = stx == STX_V2;
        let header_len = if v2 { V2_HEADER_LEN } else { V1_HEADER_LEN };
        if v2 {
            if let Some(&iflags) = b.get(2) {
                if iflags & !IFLAG_SIGNED != 0 {
                    return Check::Reject(Reject::BadFlags);
                }
            }
        }
        if b.len() < header_len {
            return Check::NeedMore;
        }
        let msg_id = if v2 {
            u32::from_le_bytes([b[7], b[8], b[9], 0])
        } else {
            u32::from(b[5])
        };
        let Some(spec) = lookup(msg_id) else {
            return Check::Reject(Reject::UnknownId);
        };
        let payload_len = usize::from(b[1]);
        let signature = if v2 && b[2] & IFLAG_SIGNED != 0 {
            SIGNATURE_LEN
        } else {
            0
        };
        let crc_at = header_len + payload_len;
        let total = crc_at + CHECKSUM_LEN + signature;
        if b.len() < total {
            return Check::NeedMore;
        }
        let crc = calculate_crc(&b[1..crc_at], spec.crc_extra);
        if crc.to_le_bytes() == [b[crc_at], b[crc_at + 1]] {
            Check::Accept(total)
        } else {
            Check::Reject(Reject::Crc)
        }
    }

    /// Builds the frame accepted at the front of the buffer.
    fn frame(&self, total: usize) -> Frame {
        let b = &self.buf[..total.min(self.buf.len())];
        let payload_len = b[1];
        let mut payload = [0u8; MAX_PAYLOAD_LEN];
        let (version, header_len) = if b[0] == STX_V2 {
            (2, V2_HEADER_LEN)
        } else {
            (1, V1_HEADER_LEN)
        };
        let end = header_len + usize::from(payload_len);
        payload[..usize::from(payload_len)].copy_from_slice(&b[header_len..end]);
        let checksum = u16::from_le_bytes([b[end], b[end + 1]]);
        let mut signature = [0u8; SIGNATURE_LEN];
        if let Some(t) = b.get(end + CHECKSUM_LEN..end + CHECKSUM_LEN + SIGNATURE_LEN) {
            if version == 2 && b[2] & IFLAG_SIGNED != 0 {
                signature.copy_from_slice(t);
            }
        }
        if version == 2 {
            Frame {
                version,
                incompat_flags: b[2],
                compat_flags: b[3],
                seq: b[4],
                sysid: b[5],
                compid: b[6],
                msg_id: u32::from_le_bytes([b[7], b[8], b[9], 0]),
                payload,
                payload_len,
                checksum,
                signature,
            }
        } else {
            Frame {
                version,
                incompat_flags: 0,
                compat_flags: 0,
                seq: b[2],
                sysid: b[3],
                compid: b[4],
                msg_id: u32::from(b[5]),
                payload,
                payload_len,
                checksum,
                signature,
            }
        }
    }
}
