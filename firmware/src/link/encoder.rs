//! MAVLink 2 frame writer.
//!
//! Frames are MAVLink 2 (`compat_flags` = 0; `incompat_flags` 0, or 0x01 when the node
//! signs them as they leave, see [`Encoder::signed`]) with the payload's
//! trailing zero bytes removed as the MAVLink 2 spec requires (at least one payload byte is
//! kept). The payload comes from the dialect's `MessageData::ser`, the CRC_EXTRA from
//! `MessageData::EXTRA_CRC`; nothing goes through the `MavMessage` enum. No allocation: frames
//! are written into the caller's buffer, or into a fixed-size `heapless::Vec`.

use heapless::Vec;
use smh_dialect::{calculate_crc, MavlinkVersion, MessageData};

use super::{CHECKSUM_LEN, IFLAG_SIGNED, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, STX_V2, V2_HEADER_LEN};

/// Writes MAVLink 2 frames from one (system, component) identity; `seq` is the sequence number
/// of the next frame and advances (wrapping) with every frame written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoder {
    /// Our system id.
    pub sysid: u8,
    /// Our component id (1 = MAV_COMP_ID_AUTOPILOT1 for the flight controller).
    pub compid: u8,
    /// Sequence number of the next frame.
    pub seq: u8,
    /// Write frames flagged signed (`incompat_flags` 0x01, the CRC covering it), for the
    /// node to append the 13-byte signature as each frame leaves on a link
    /// ([`super::signing::Signing::sign_in_place`]).
    pub signed: bool,
}

/// Largest unsigned MAVLink 2 frame the encoder writes: 10 + 255 + 2 = 267 bytes.
pub const MAX_ENCODED_LEN: usize = V2_HEADER_LEN + MAX_PAYLOAD_LEN + CHECKSUM_LEN;

impl Encoder {
    /// An encoder starting at sequence number 0.
    pub const fn new(sysid: u8, compid: u8) -> Self {
        Self {
            sysid,
            compid,
            seq: 0,
            signed: false,
        }
    }

    /// Writes `msg` as a MAVLink 2 frame into `out`; returns the frame length, or `None` (and
    /// leaves `seq` unchanged) when `out` is too small. [`MAX_ENCODED_LEN`] bytes always
    /// suffice.
    pub fn encode<M: MessageData>(&mut self, msg: &M, out: &mut [u8]) -> Option<usize> {
        if M::ENCODED_LEN > MAX_PAYLOAD_LEN {
            return None;
        }
        let mut payload = [0u8; MAX_PAYLOAD_LEN];
        let n = msg
            .ser(MavlinkVersion::V2, &mut payload)
            .min(MAX_PAYLOAD_LEN);
        self.encode_payload(M::ID, M::EXTRA_CRC, &payload[..n], out)
    }

    /// Like [`Encoder::encode`], into a fixed-size vector (`None` only if the message type
    /// were larger than MAVLink allows).
    pub fn encode_to_vec<M: MessageData>(&mut self, msg: &M) -> Option<Vec<u8, MAX_FRAME_LEN>> {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let n = self.encode(msg, &mut buf)?;
        Vec::from_slice(&buf[..n]).ok()
    }

    /// Writes a frame from a raw payload (e.g. a message with extension fields the dialect does
    /// not emit), with the given message id and CRC_EXTRA. Trailing zeros of `payload` are
    /// removed (an empty payload is sent as one zero byte). `None` (and `seq` unchanged) when
    /// the id does not fit 24 bits, the payload is longer than 255 bytes or `out` is too small.
    pub fn encode_payload(
        &mut self,
        msg_id: u32,
        crc_extra: u8,
        payload: &[u8],
        out: &mut [u8],
    ) -> Option<usize> {
        if msg_id > 0x00FF_FFFF || payload.len() > MAX_PAYLOAD_LEN {
            return None;
        }
        let mut n = payload.len();
        while n > 1 && payload[n - 1] == 0 {
            n -= 1;
        }
        let payload_len = n.max(1);
        let total = V2_HEADER_LEN + payload_len + CHECKSUM_LEN;
        let frame = out.get_mut(..total)?;
        let id = msg_id.to_le_bytes();
        frame[..V2_HEADER_LEN].copy_from_slice(&[
            STX_V2,
            payload_len as u8,
            if self.signed { IFLAG_SIGNED } else { 0 },
            0, // compat_flags
            self.seq,
            self.sysid,
            self.compid,
            id[0],
            id[1],
            id[2],
        ]);
        let body = &mut frame[V2_HEADER_LEN..V2_HEADER_LEN + payload_len];
        body.fill(0);
        body[..n].copy_from_slice(&payload[..n]);
        let crc_at = V2_HEADER_LEN + payload_len;
        let crc = calculate_crc(&frame[1..crc_at], crc_extra);
        frame[crc_at..].copy_from_slice(&crc.to_le_bytes());
        self.seq = self.seq.wrapping_add(1);
        Some(total)
    }
}
