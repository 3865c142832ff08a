//! The signing methods a host calls on the node: the key, its persisted record and clock,
//! and the signed transmit on each link ([`super::signing`] holds the signing state and
//! admits incoming frames).

use super::signing::SigningRecord;
use super::Node;
use crate::link::signing::{timestamp_from_unix_us, SecretKey, SigningStats};
use crate::link::{IFLAG_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2, V1_HEADER_LEN, V2_HEADER_LEN};

impl<const Q: usize> Node<Q> {
    /// Signing counters (accepted, refused by reason, signed on the way out).
    pub fn signing_stats(&self) -> SigningStats {
        *self.signing.stats()
    }

    /// Whether a signing key is set.
    pub fn signing_enabled(&self) -> bool {
        self.signing.signing.enabled()
    }

    /// The key and clock to persist (`None` without a key). The clock is the one taken when
    /// the record was last due (a key change, a disarm, a shutdown, or every 5 min: see
    /// [`super::signing::PERSIST_INTERVAL`]), so the record's bytes change that rarely.
    pub fn signing_record(&self) -> Option<SigningRecord> {
        let signing = &self.signing.signing;
        signing.key().map(|k| SigningRecord {
            key: *k,
            timestamp: self.signing.persisted_clock(),
        })
    }

    /// The running signing clock [10 µs since 2015].
    pub fn signing_clock(&self) -> u64 {
        self.signing.signing.timestamp()
    }

    /// Restores a persisted key at boot; the clock starts `margin` (see [`super::signing::restore_margin`])
    /// past the saved one, so frames captured before the restart are stale after it and the
    /// vehicle's own timestamps keep increasing.
    pub fn restore_signing(&mut self, record: &SigningRecord, margin: u64) {
        self.set_signing_key(Some(record.key), record.timestamp.saturating_add(margin));
    }

    /// Sets (or with `None` removes) the key directly, e.g. from a host's configuration.
    pub fn set_signing_key(&mut self, key: Option<SecretKey>, timestamp: u64) {
        let mut out = self.out.outbox(self.now_us);
        self.signing.set_key(&mut out, key, timestamp);
    }

    /// Changes with every key change (for a host that persists the key).
    pub fn signing_revision(&self) -> u32 {
        self.signing.revision
    }

    /// The host's real time (Unix µs), when it has one: the signing clock never runs behind
    /// it (stale streams are judged against it, outgoing timestamps follow it).
    pub fn set_signing_time(&mut self, unix_us: u64) {
        self.signing
            .signing
            .advance_to(timestamp_from_unix_us(unix_us));
    }

    /// Moves queued frames into `buf` for `link`, signing each (link id = `link`) when a
    /// key is set; returns the bytes written. Give it at least 280 bytes.
    pub fn transmit_on(&mut self, link: usize, buf: &mut [u8]) -> usize {
        let mut used = 0;
        while let Some((bytes, _)) = self.out.queue.front() {
            let n = bytes.len();
            let flagged = is_flagged_signed(bytes);
            let need = if flagged { n + SIGNATURE_LEN } else { n };
            if need > buf.len() {
                // Cannot ever fit this buffer: drop it rather than block the queue.
                self.out.queue.pop_with(|_, _| ());
                continue;
            }
            let Some(dst) = buf.get_mut(used..used + need) else {
                break;
            };
            dst[..n].copy_from_slice(bytes);
            self.out.queue.pop_with(|_, _| ());
            if flagged
                && self
                    .signing
                    .signing
                    .sign_in_place(dst, n, link as u8)
                    .is_none()
            {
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
