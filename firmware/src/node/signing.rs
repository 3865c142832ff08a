//! The node's side of MAVLink 2 signing: admitting incoming frames, SETUP_SIGNING, and
//! signing what leaves on each link (rules in [`crate::link::signing`]).
//!
//! - No key: everything is accepted; an unsigned SETUP_SIGNING to this system sets a key
//!   (trust on first use), refused while armed.
//! - A key: every frame must be signed with it except HEARTBEAT and RADIO_STATUS; changing
//!   or removing the key (all-zero key) takes a SETUP_SIGNING signed with the current key,
//!   refused while armed. The vehicle signs every frame it sends, with the link's index as
//!   link id and strictly increasing timestamps.
//! - Refused frames are counted ([`Node::signing_stats`], SYS_STATUS `errors_count1`) and
//!   reported by a STATUSTEXT at most once a second. The key is never sent or logged.

use super::{Node, COMP_ID};
use crate::link::signing::{timestamp_from_unix_us, Refusal, SecretKey, SigningStats, KEY_LEN};
use crate::link::{
    Frame, IFLAG_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2, V1_HEADER_LEN, V2_HEADER_LEN,
};
use smh_dialect::smh::{MavSeverity, SETUP_SIGNING_DATA};
use smh_dialect::MessageData;

/// What persists of the signing state: the key and the clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SigningRecord {
    pub key: SecretKey,
    /// The signing clock when saved [10 µs since 2015].
    pub timestamp: u64,
}

/// The margin a restored clock is moved forward by [10 µs]: 60 s (a new stream up to 60 s
/// old is accepted) plus the host's save interval, so that no frame accepted before the
/// restart, even after the last save, can be replayed after it.
pub fn restore_margin(save_interval_us: u64) -> u64 {
    crate::link::signing::STALE_LIMIT + save_interval_us / 10 + 1
}

impl<const Q: usize> Node<Q> {
    /// Signing counters (accepted, refused by reason, signed on the way out).
    pub fn signing_stats(&self) -> SigningStats {
        *self.signing.stats()
    }

    /// Whether a signing key is set.
    pub fn signing_enabled(&self) -> bool {
        self.signing.enabled()
    }

    /// The key and clock to persist (`None` without a key).
    pub fn signing_record(&self) -> Option<SigningRecord> {
        self.signing.key().map(|k| SigningRecord {
            key: *k,
            timestamp: self.signing.timestamp(),
        })
    }

    /// Restores a persisted key at boot; the clock starts `margin` (see [`restore_margin`])
    /// past the saved one, so frames captured before the restart are stale after it and the
    /// vehicle's own timestamps keep increasing.
    pub fn restore_signing(&mut self, record: &SigningRecord, margin: u64) {
        self.set_signing_key(Some(record.key), record.timestamp.saturating_add(margin));
    }

    /// Sets (or with `None` removes) the key directly, e.g. from a host's configuration.
    pub fn set_signing_key(&mut self, key: Option<SecretKey>, timestamp: u64) {
        self.signing.set_key(key, timestamp);
        self.encoder.signed = self.signing.enabled();
        self.signing_revision = self.signing_revision.wrapping_add(1);
    }

    /// Changes with every key change (for a host that persists the key).
    pub fn signing_revision(&self) -> u32 {
        self.signing_revision
    }

    /// The host's real time (Unix µs), when it has one: the signing clock never runs behind
    /// it (stale streams are judged against it, outgoing timestamps follow it).
    pub fn set_signing_time(&mut self, unix_us: u64) {
        self.signing.advance_to(timestamp_from_unix_us(unix_us));
    }

    /// Moves the signing clock with the link clock (called every tick).
    pub(super) fn signing_clock_tick(&mut self) {
        let now = self.link_now();
        if let Some(prev) = self.signing_clock_us {
            self.signing.advance_by_us(now.saturating_sub(prev));
        }
        self.signing_clock_us = Some(now);
    }

    /// A frame from the parser of `link`: admitted by signing, then handled.
    pub(super) fn accept_frame(&mut self, f: &Frame) {
        if let Err(r) = self.signing.admit(f) {
            self.report_refusal(r);
            return;
        }
        if f.msg_id == SETUP_SIGNING_DATA::ID {
            self.handle_setup_signing(f);
        } else {
            self.handle_frame(f);
        }
    }

    fn report_refusal(&mut self, r: Refusal) {
        let due = self
            .last_signing_text_us
            .is_none_or(|t| self.now_us >= t.saturating_add(1_000_000));
        if !due {
            return;
        }
        self.last_signing_text_us = Some(self.now_us);
        let text = match r {
            Refusal::Unsigned => "Signing: unsigned frames refused",
            Refusal::BadSignature => "Signing: bad signatures refused",
            Refusal::Replay => "Signing: replayed frames refused",
            Refusal::Stale => "Signing: stale stream refused",
            Refusal::TableFull => "Signing: stream table full",
            Refusal::FarFuture => "Signing: timestamp too far ahead",
        };
        self.status_text(MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    /// SETUP_SIGNING that passed [`crate::link::Signing::admit`] (so, with a key set, it was
    /// signed with that key).
    fn handle_setup_signing(&mut self, f: &Frame) {
        let p = &f.payload;
        // Decoded by hand: the payload holds the key, keep no copy of it in a message value.
        let initial_timestamp =
            u64::from_le_bytes([p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]]);
        let (target_system, target_component) = (p[8], p[9]);
        if target_system != self.sysid || !(target_component == 0 || target_component == COMP_ID) {
            self.stats.frames_not_for_us = self.stats.frames_not_for_us.wrapping_add(1);
            return;
        }
        self.stats.frames_in = self.stats.frames_in.wrapping_add(1);
        if self.flight.armed() {
            self.status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Signing: key change refused while armed",
            );
            return;
        }
        let mut key = [0u8; KEY_LEN];
        key.copy_from_slice(&p[10..10 + KEY_LEN]);
        let key = SecretKey::new(key);
        if key.is_zero() {
            if self.signing.enabled() {
                self.set_signing_key(None, initial_timestamp);
                self.status_text(MavSeverity::MAV_SEVERITY_NOTICE, "Signing disabled");
            }
        } else {
            let was = self.signing.enabled();
            self.set_signing_key(Some(key), initial_timestamp);
            self.status_text(
                MavSeverity::MAV_SEVERITY_NOTICE,
                if was {
                    "Signing key changed"
                } else {
                    "Signing key set"
                },
            );
        }
    }

    /// Moves queued frames into `buf` for `link`, signing each (link id = `link`) when a
    /// key is set; returns the bytes written. Give it at least 280 bytes.
    pub fn transmit_on(&mut self, link: usize, buf: &mut [u8]) -> usize {
        let mut used = 0;
        while let Some((bytes, _)) = self.queue.front() {
            let n = bytes.len();
            let flagged = is_flagged_signed(bytes);
            let need = if flagged { n + SIGNATURE_LEN } else { n };
            if need > buf.len() {
                // Cannot ever fit this buffer: drop it rather than block the queue.
                self.queue.pop_with(|_, _| ());
                continue;
            }
            let Some(dst) = buf.get_mut(used..used + need) else {
                break;
            };
            dst[..n].copy_from_slice(bytes);
            self.queue.pop_with(|_, _| ());
            if flagged && self.signing.sign_in_place(dst, n, link as u8).is_none() {
                // Queued while a key was set, and the key is gone: not sent.
                continue;
            }
            used += need;
        }
        used
    }

    /// The frames of `frames` (as [`Node::transmit_on`] wrote them for another link) signed
    /// again for `link`, into `out`; returns the bytes written (as many as `frames` holds,
    /// less only for a frame that could not be signed again, which is left out). Without a
    /// key it copies. A host with several links drains the queue once and re-signs per link.
    pub fn reseal(&mut self, link: usize, frames: &[u8], out: &mut [u8]) -> usize {
        let (mut at, mut written) = (0, 0);
        while at < frames.len() {
            let rest = &frames[at..];
            let Some(size) = wire_size(rest) else {
                break;
            };
            at += size;
            let Some(dst) = out.get_mut(written..written + size) else {
                break;
            };
            dst.copy_from_slice(&rest[..size]);
            if is_flagged_signed(dst)
                && self
                    .signing
                    .sign_in_place(dst, size - SIGNATURE_LEN, link as u8)
                    .is_none()
            {
                // No key any more, or the clock at its end: never send another link's
                // signature.
                continue;
            }
            written += size;
        }
        written
    }
}

fn is_flagged_signed(frame: &[u8]) -> bool {
    frame.len() > 2 && frame[0] == STX_V2 && frame[2] & IFLAG_SIGNED != 0
}

/// Length of the frame starting `b` (header, payload, CRC, signature), if `b` holds it whole.
fn wire_size(b: &[u8]) -> Option<usize> {
    let len = usize::from(*b.get(1)?);
    let size = match b[0] {
        STX_V2 => {
            let signed = *b.get(2)? & IFLAG_SIGNED != 0;
            V2_HEADER_LEN + len + 2 + if signed { SIGNATURE_LEN } else { 0 }
        }
        STX_V1 => V1_HEADER_LEN + len + 2,
        _ => return None,
    };
    (size <= b.len()).then_some(size)
}
