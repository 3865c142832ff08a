//! The node's side of MAVLink 2 signing: its key, clock and stream table, admitting incoming
//! frames, SETUP_SIGNING (rules in [`crate::link::signing`]; the host's key methods and the
//! signed transmit on each link are in `host_signing.rs`).
//!
//! - No key: everything is accepted; an unsigned SETUP_SIGNING to this system sets a key
//!   (trust on first use), refused while armed.
//! - A key: every frame must be signed with it except HEARTBEAT and RADIO_STATUS; changing
//!   or removing the key (all-zero key) takes a SETUP_SIGNING signed with the current key,
//!   refused while armed. The vehicle signs every frame it sends, with the link's index as
//!   link id and strictly increasing timestamps.
//! - Refused frames are counted ([`super::Node::signing_stats`], SYS_STATUS `errors_count1`) and
//!   reported by a STATUSTEXT at most once a second. The key is never sent or logged.

use super::constants::COMP_ID;
use super::outbox::Outbox;
use crate::link::signing::{Refusal, SecretKey, SigningStats, KEY_LEN};
use crate::link::{Frame, Signing};
use smh_dialect::smh::MavSeverity;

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

/// The node's signing state: the key, clock and stream table, and what the node keeps
/// around them.
pub(super) struct SigningLink {
    /// MAVLink 2 signing: key, clock, stream table.
    pub(super) signing: Signing,
    /// The link clock at the last tick, for moving the signing clock.
    clock_us: Option<u64>,
    /// When a refused (unsigned, badly signed, replayed) frame was last reported.
    last_text_us: Option<u64>,
    /// Bumped at every key change (for a host that persists the key).
    pub(super) revision: u32,
    /// The host writes its records for the last time ([`super::Node::prepare_shutdown`]).
    pub(super) shutdown: bool,
    /// The clock the persisted record carries, and the key revision it was taken at: it moves
    /// only when the record is due ([`SigningLink::persist_tick`]), so a host that saves a
    /// record when its bytes change writes it rarely, not every second.
    persisted: Option<(u32, u64)>,
    /// Armed at the last tick (a disarm makes the record due).
    was_armed: bool,
}

/// The longest the persisted signing clock is left behind the running one [10 µs]: 5 min.
/// A restart restores the clock [`restore_margin`] past it.
pub const PERSIST_INTERVAL: u64 = 300 * 100_000;

impl SigningLink {
    pub(super) const fn new() -> Self {
        SigningLink {
            signing: Signing::new(),
            clock_us: None,
            last_text_us: None,
            revision: 0,
            shutdown: false,
            persisted: None,
            was_armed: false,
        }
    }

    /// Each tick: the persisted clock catches up with the running one on a key change, on a
    /// disarm, at shutdown, and when it is [`PERSIST_INTERVAL`] behind.
    pub(super) fn persist_tick(&mut self, armed: bool) {
        let now = self.signing.timestamp();
        let due = match self.persisted {
            None => true,
            Some((rev, ts)) => {
                rev != self.revision
                    || self.shutdown
                    || (self.was_armed && !armed)
                    || now.saturating_sub(ts) >= PERSIST_INTERVAL
            }
        };
        if due {
            self.persisted = Some((self.revision, now));
        }
        self.was_armed = armed;
    }

    /// The clock to persist: the one taken when the record was last due (the running one
    /// after a key change not yet seen by a tick).
    pub(super) fn persisted_clock(&self) -> u64 {
        match self.persisted {
            Some((rev, ts)) if rev == self.revision => ts,
            _ => self.signing.timestamp(),
        }
    }

    /// A clean shutdown: the record carries the exact clock.
    pub(super) fn persist_now(&mut self) {
        self.shutdown = true;
        self.persisted = Some((self.revision, self.signing.timestamp()));
    }

    pub(super) fn stats(&self) -> &SigningStats {
        self.signing.stats()
    }

    /// Sets (or with `None` removes) the key; frames are flagged signed while one is set.
    pub(super) fn set_key(&mut self, out: &mut Outbox, key: Option<SecretKey>, timestamp: u64) {
        self.signing.set_key(key, timestamp);
        out.set_signed(self.signing.enabled());
        self.revision = self.revision.wrapping_add(1);
    }

    /// Moves the signing clock with the link clock (called every tick).
    pub(super) fn clock_tick(&mut self, link_now_us: u64) {
        if let Some(prev) = self.clock_us {
            self.signing.advance_by_us(link_now_us.saturating_sub(prev));
        }
        self.clock_us = Some(link_now_us);
    }

    /// Whether a frame passes signing; a refusal is reported (at most once a second).
    pub(super) fn admit(&mut self, f: &Frame, out: &mut Outbox) -> bool {
        match self.signing.admit(f) {
            Ok(()) => true,
            Err(r) => {
                self.report_refusal(r, out);
                false
            }
        }
    }

    fn report_refusal(&mut self, r: Refusal, out: &mut Outbox) {
        let now = out.now_us;
        let due = self
            .last_text_us
            .is_none_or(|t| now >= t.saturating_add(1_000_000));
        if !due {
            return;
        }
        self.last_text_us = Some(now);
        let text = match r {
            Refusal::Unsigned => "Signing: unsigned frames refused",
            Refusal::BadSignature => "Signing: bad signatures refused",
            Refusal::Replay => "Signing: replayed frames refused",
            Refusal::Stale => "Signing: stale stream refused",
            Refusal::TableFull => "Signing: stream table full",
            Refusal::FarFuture => "Signing: timestamp too far ahead",
        };
        out.status_text(MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    /// SETUP_SIGNING that passed [`crate::link::Signing::admit`] (so, with a key set, it was
    /// signed with that key); key changes are refused while `armed`.
    pub(super) fn handle_setup(&mut self, f: &Frame, out: &mut Outbox, armed: bool) {
        let p = &f.payload;
        // Decoded by hand: the payload holds the key, keep no copy of it in a message value.
        let initial_timestamp =
            u64::from_le_bytes([p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]]);
        let (target_system, target_component) = (p[8], p[9]);
        if target_system != out.sysid() || !(target_component == 0 || target_component == COMP_ID) {
            out.count_not_for_us();
            return;
        }
        out.stats.frames_in = out.stats.frames_in.wrapping_add(1);
        if armed {
            out.status_text(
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
                self.set_key(out, None, initial_timestamp);
                out.status_text(MavSeverity::MAV_SEVERITY_NOTICE, "Signing disabled");
            }
        } else {
            let was = self.signing.enabled();
            self.set_key(out, Some(key), initial_timestamp);
            out.status_text(
                MavSeverity::MAV_SEVERITY_NOTICE,
                if was {
                    "Signing key changed"
                } else {
                    "Signing key set"
                },
            );
        }
    }
}
