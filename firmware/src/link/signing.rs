//! MAVLink 2 message signing: checking incoming signatures and signing outgoing frames.
//!
//! Rules (MAVLink signing guide, the C reference's `mavlink_signature_check`, PX4 v1.18;
//! `docs/signing.md`):
//!
//! - signature = the first 6 bytes of SHA-256(key ‖ frame from the 0xFD magic through the CRC
//!   ‖ link id ‖ 48-bit timestamp); timestamps count 10 µs since 2015-01-01 00:00 UTC;
//! - the signature is checked first, and nothing is learned from a frame whose signature
//!   fails (a forged frame with a future timestamp cannot lock out the real stream);
//! - one stream table keyed by (system, component, link id, key) is shared by all links, so a
//!   frame captured on one link cannot be replayed on another, nor after the key went away and
//!   came back (A, B, A: found by fuzzing, when a key change emptied the table);
//! - a known stream's frame must be newer than the stream's last; a new stream more than 60 s
//!   behind the vehicle's signing clock is stale; a full table makes room by forgetting a
//!   stream of another key (the oldest), and refuses a new stream when all are of this key;
//! - only after every check passed are the stream's timestamp and the clock moved forward.
//!
//! The key is held in [`SecretKey`], whose `Debug` never prints it. No heap; the SHA-256 is
//! `sha2` without its default features (the board selects its compact backend).

use heapless::Vec;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use super::{Frame, IFLAG_SIGNED, SIGNATURE_LEN, STX_V2, V2_HEADER_LEN};

/// Length of a signing key.
pub const KEY_LEN: usize = 32;
/// Streams (system, component, link id) the vehicle tracks (the C library's figure).
pub const MAX_STREAMS: usize = 16;
/// A new stream this far behind the vehicle's clock is stale: 60 s in 10 µs units.
pub const STALE_LIMIT: u64 = 6_000_000;
/// Unix time [s] of the signing epoch, 2015-01-01 00:00 UTC.
pub const EPOCH_UNIX_S: u64 = 1_420_070_400;
/// Largest signing timestamp (48 bits).
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;
/// The largest timestamp accepted from a sender (about the year 2103): a validly signed frame
/// stamped nearer the 48-bit end would move the vehicle's clock where its own timestamps
/// could no longer increase (found by fuzzing); 2^40 units (127 days of frames every 10 µs)
/// stay free above it.
pub const MAX_ACCEPTED_TIMESTAMP: u64 = MAX_TIMESTAMP - (1 << 40);

/// The signing timestamp (10 µs units since 2015-01-01) of a Unix time in microseconds
/// (0 before the epoch).
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    (unix_us.saturating_sub(EPOCH_UNIX_S * 1_000_000) / 10).min(MAX_TIMESTAMP)
}

/// A 32-byte signing key. `Debug` prints no key material.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SecretKey([u8; KEY_LEN]);

impl SecretKey {
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        SecretKey(bytes)
    }
    /// The all-zero key, which SETUP_SIGNING uses to switch signing off.
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&b| b == 0)
    }
    /// The key bytes, for persistent storage only (never log or send them).
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }
}

impl core::fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("SecretKey(..)")
    }
}

/// The 6-byte signature of a frame. `frame` is the frame from the magic byte through the CRC
/// (its `incompat_flags` already carrying the signed bit).
pub fn signature(key: &SecretKey, frame: &[u8], link_id: u8, timestamp: u64) -> [u8; 6] {
    let ts = timestamp.to_le_bytes();
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(frame);
    h.update([link_id]);
    h.update(&ts[..6]);
    let digest = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&digest[..6]);
    out
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// Unsigned (or MAVLink 1) while a key is set, and not on the allow-list.
    Unsigned,
    /// The signature does not match the key.
    BadSignature,
    /// Not newer than its stream's last frame.
    Replay,
    /// A new stream more than 60 s behind the vehicle's clock.
    Stale,
    /// A new stream while the stream table is full.
    TableFull,
    /// Stamped after [`MAX_ACCEPTED_TIMESTAMP`].
    FarFuture,
}

/// Signing counters (all wrap mod 2^32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SigningStats {
    /// Signed frames accepted.
    pub accepted: u32,
    /// Unsigned frames let through by the allow-list while a key is set.
    pub unsigned_allowed: u32,
    pub unsigned_refused: u32,
    pub bad_signature: u32,
    pub replay: u32,
    pub stale: u32,
    pub table_full: u32,
    pub far_future: u32,
    /// Frames not signed on the way out because the clock reached the 48-bit end.
    pub clock_exhausted: u32,
    /// Frames signed on the way out.
    pub signed_out: u32,
}

impl SigningStats {
    /// Frames refused for any reason.
    pub fn refused(&self) -> u32 {
        self.unsigned_refused
            .wrapping_add(self.bad_signature)
            .wrapping_add(self.replay)
            .wrapping_add(self.stale)
            .wrapping_add(self.table_full)
            .wrapping_add(self.far_future)
    }

    fn count(&mut self, r: Refusal) {
        let c = match r {
            Refusal::Unsigned => &mut self.unsigned_refused,
            Refusal::BadSignature => &mut self.bad_signature,
            Refusal::Replay => &mut self.replay,
            Refusal::Stale => &mut self.stale,
            Refusal::TableFull => &mut self.table_full,
            Refusal::FarFuture => &mut self.far_future,
        };
        *c = c.wrapping_add(1);
    }
}

#[derive(Clone, Copy, Debug)]
struct StreamEntry {
    sysid: u8,
    compid: u8,
    link_id: u8,
    /// [`key_tag`] of the key its frames were signed with.
    key: u32,
    timestamp: u64,
}

/// A key's name in the stream table: the first 4 bytes of SHA-256(key). Two keys that share
/// it (1 in 2^32) would only share their streams' replay floors.
fn key_tag(key: &SecretKey) -> u32 {
    let d = Sha256::digest(key.0);
    u32::from_le_bytes([d[0], d[1], d[2], d[3]])
}

/// The vehicle's signing state: key, clock, stream table, counters.
#[derive(Clone, Debug)]
pub struct Signing {
    key: Option<SecretKey>,
    /// [`key_tag`] of `key` (computed when it is set, not per frame).
    tag: u32,
    /// The signing clock [10 µs since 2015]: the host's time when it has one, moved forward
    /// by every accepted timestamp and every signed frame.
    timestamp: u64,
    /// The timestamp of the last frame signed on the way out (strictly increasing).
    last_sent: u64,
    streams: Vec<StreamEntry, MAX_STREAMS>,
    stats: SigningStats,
}

impl Default for Signing {
    fn default() -> Self {
        Self::new()
    }
}

/// Message ids accepted unsigned while a key is set: HEARTBEAT and RADIO_STATUS (PX4 v1.18
/// also lets ADSB_VEHICLE and COLLISION through; this vehicle does not read them).
pub const UNSIGNED_ALLOWED: [u32; 2] = [0, 109];

impl Signing {
    /// No key: signing off.
    pub const fn new() -> Self {
        Signing {
            key: None,
            tag: 0,
            timestamp: 0,
            last_sent: 0,
            streams: Vec::new(),
            stats: SigningStats {
                accepted: 0,
                unsigned_allowed: 0,
                unsigned_refused: 0,
                bad_signature: 0,
                replay: 0,
                stale: 0,
                table_full: 0,
                far_future: 0,
                clock_exhausted: 0,
                signed_out: 0,
            },
        }
    }

    /// Whether a key is set (incoming frames must be signed, outgoing ones are).
    pub fn enabled(&self) -> bool {
        self.key.is_some()
    }

    pub fn key(&self) -> Option<&SecretKey> {
        self.key.as_ref()
    }

    pub fn stats(&self) -> &SigningStats {
        &self.stats
    }

    /// The signing clock [10 µs since 2015].
    pub fn timestamp(&self) -> u64 {
        self.timestamp.max(self.last_sent)
    }

    /// Sets the key (`None` or the all-zero key: signing off) and moves the clock to at least
    /// `timestamp`. The stream table is kept, each stream under the key it was signed with:
    /// emptying it on a change would let frames of the last 60 s be replayed once the old key
    /// came back (found by fuzzing), or after signing went off and on. A client that restarts
    /// its clock when it sets a new key (pymavlink's and MAVProxy's `setup_signing` start from
    /// the wall clock, which can be behind the timestamps they last sent, the vehicle's clock
    /// having pulled them ahead) starts a new stream under the new key, not a replay.
    pub fn set_key(&mut self, key: Option<SecretKey>, timestamp: u64) {
        self.key = key.filter(|k| !k.is_zero());
        self.tag = self.key.as_ref().map_or(0, key_tag);
        self.advance_to(timestamp);
    }

    /// Moves the clock forward to `timestamp` (never back, never past
    /// [`MAX_ACCEPTED_TIMESTAMP`]: a SETUP_SIGNING's initial timestamp is any u64).
    pub fn advance_to(&mut self, timestamp: u64) {
        self.timestamp = self.timestamp.max(timestamp.min(MAX_ACCEPTED_TIMESTAMP));
    }

    /// Moves the clock forward by `dt_us` microseconds of the vehicle's own clock.
    pub fn advance_by_us(&mut self, dt_us: u64) {
        self.timestamp = self
            .timestamp
            .saturating_add(dt_us / 10)
            .min(MAX_ACCEPTED_TIMESTAMP);
    }

    /// Decides whether frame `f` may reach the handlers: with no key everything passes; with
    /// a key, signed frames are checked (see the module documentation) and unsigned ones pass
    /// only if their id is in [`UNSIGNED_ALLOWED`]. Refusals are counted.
    pub fn admit(&mut self, f: &Frame) -> Result<(), Refusal> {
        let Some(key) = self.key else {
            return Ok(());
        };
        let r = if f.is_signed() {
            self.check(&key, f)
        } else if UNSIGNED_ALLOWED.contains(&f.msg_id) {
            self.stats.unsigned_allowed = self.stats.unsigned_allowed.wrapping_add(1);
            return Ok(());
        } else {
            Err(Refusal::Unsigned)
        };
        match r {
            Ok(()) => self.stats.accepted = self.stats.accepted.wrapping_add(1),
            Err(e) => self.stats.count(e),
        }
        r
    }

    /// Checks a signed frame against `key` and the stream table; learns only on success.
    fn check(&mut self, key: &SecretKey, f: &Frame) -> Result<(), Refusal> {
        let t = &f.signature;
        let link_id = t[0];
        let mut ts_bytes = [0u8; 8];
        ts_bytes[..6].copy_from_slice(&t[1..7]);
        let ts = u64::from_le_bytes(ts_bytes);
        let mut h = Sha256::new();
        h.update(key.0);
        h.update(f.header_v2());
        h.update(f.payload());
        h.update(f.checksum.to_le_bytes());
        h.update([link_id]);
        h.update(&t[1..7]);
        let digest = h.finalize();
        if !bool::from(digest[..6].ct_eq(&t[7..13])) {
            return Err(Refusal::BadSignature);
        }
        if ts > MAX_ACCEPTED_TIMESTAMP {
            return Err(Refusal::FarFuture);
        }
        let tag = self.tag;
        let found = self.streams.iter().position(|s| {
            s.sysid == f.sysid && s.compid == f.compid && s.link_id == link_id && s.key == tag
        });
        match found {
            Some(i) => {
                if ts <= self.streams[i].timestamp {
                    return Err(Refusal::Replay);
                }
                self.streams[i].timestamp = ts;
            }
            None => {
                if ts.saturating_add(STALE_LIMIT) < self.timestamp() {
                    return Err(Refusal::Stale);
                }
                let entry = StreamEntry {
                    sysid: f.sysid,
                    compid: f.compid,
                    link_id,
                    key: tag,
                    timestamp: ts,
                };
                if self.streams.is_full() {
                    // Room from a stream of another key, the one that spoke last longest ago.
                    let Some(i) = self
                        .streams
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| s.key != tag)
                        .min_by_key(|(_, s)| s.timestamp)
                        .map(|(i, _)| i)
                    else {
                        return Err(Refusal::TableFull);
                    };
                    self.streams.swap_remove(i);
                }
                let _ = self.streams.push(entry);
            }
        }
        self.advance_to(ts);
        Ok(())
    }

    /// Signs the frame at the start of `buf`: `buf[..len]` is a MAVLink 2 frame (magic
    /// through CRC) whose `incompat_flags` already has the signed bit (its CRC covers it);
    /// writes the 13-byte trailer behind it and returns the signed length. `None` (nothing
    /// written) without a key, for a frame not flagged signed, or when `buf` is too short.
    pub fn sign_in_place(&mut self, buf: &mut [u8], len: usize, link_id: u8) -> Option<usize> {
        let key = self.key?;
        let total = len.checked_add(SIGNATURE_LEN)?;
        if buf.len() < total
            || len < V2_HEADER_LEN + 2
            || buf[0] != STX_V2
            || buf[2] & IFLAG_SIGNED == 0
        {
            return None;
        }
        let ts = self.timestamp.max(self.last_sent.saturating_add(1));
        if ts > MAX_TIMESTAMP {
            self.stats.clock_exhausted = self.stats.clock_exhausted.wrapping_add(1);
            return None;
        }
        self.last_sent = ts;
        let sig = signature(&key, &buf[..len], link_id, ts);
        buf[len] = link_id;
        buf[len + 1..len + 7].copy_from_slice(&ts.to_le_bytes()[..6]);
        buf[len + 7..total].copy_from_slice(&sig);
        self.stats.signed_out = self.stats.signed_out.wrapping_add(1);
        Some(total)
    }
}
