//! The MAVLink mission protocol (upload, download, clear) for the three plan types, PX4
//! flavour, as plain data: each handler takes the fields of one received message and returns
//! the replies to send ([`Out`]); the node encodes them. No clock of its own: every call is
//! given `now_us` on the links' clock (the wall clock in SITL, so the 250 ms re-requests and
//! the 5 s timeout mean what the clients expect at any simulation speed).
//!
//! Rules (`docs/missions.md` sections 2-5):
//! - One upload at a time across all links. A COUNT from another partner while an upload runs
//!   gets ACK ERROR; a repeated COUNT from the same partner restarts it (a retry).
//! - An upload fills one staging buffer; only a complete upload whose every item and whole plan
//!   check passed replaces the plan in force (atomically). Anything else (a bad item, a timeout,
//!   a cancel) leaves the old plan in force and downloadable.
//! - While an item is missing the request is re-sent every [`REQUEST_RETRY_US`]; after
//!   [`TRANSFER_TIMEOUT_US`] without an item the upload is abandoned.
//! - The last item repeated after the final ACK (its ACK was lost) is acked again.
//! - Downloads hold no state: any requested seq of the plan in force is served, in any order,
//!   so a client that never sends the final ACK (MAVProxy) blocks nothing.
//! - Always MISSION_REQUEST_INT; MISSION_ITEM_INT and the legacy MISSION_ITEM both accepted; a
//!   legacy MISSION_REQUEST is answered with the legacy MISSION_ITEM.

use super::{check_item, check_plan, Item, MissionResult, MissionType, Plans, MAX_CAPACITY};
use heapless::Vec;

/// Re-request period while an upload waits for an item (PX4: 250 ms).
pub const REQUEST_RETRY_US: u64 = 250_000;
/// An upload silent this long is abandoned (PX4: 5 s).
pub const TRANSFER_TIMEOUT_US: u64 = 5_000_000;

/// The other end of a transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Partner {
    pub sysid: u8,
    pub compid: u8,
}

/// A reply to send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Out {
    /// MISSION_REQUEST_INT.
    Request {
        t: MissionType,
        seq: u16,
        to: Partner,
    },
    /// MISSION_ACK. `t_raw` is the type as the client sent it (an unknown type is acked in its
    /// own type).
    Ack {
        t_raw: u8,
        result: MissionResult,
        opaque_id: u32,
        to: Partner,
    },
    /// MISSION_COUNT.
    Count {
        t: MissionType,
        count: u16,
        opaque_id: u32,
        to: Partner,
    },
    /// MISSION_ITEM_INT, or the legacy MISSION_ITEM when `legacy`.
    Item {
        t: MissionType,
        seq: u16,
        item: Item,
        legacy: bool,
        to: Partner,
    },
    /// A STATUSTEXT (warning).
    Text(&'static str),
}

/// Up to two replies per message.
pub type Replies = Vec<Out, 2>;

/// Counters, for tests and the console.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MissionStats {
    pub uploads_accepted: u32,
    pub uploads_failed: u32,
    pub items_refused: u32,
    pub timeouts: u32,
    /// Items, acks and requests that matched no transfer (ignored).
    pub ignored: u32,
}

#[derive(Clone, Copy, Debug)]
struct Upload {
    t: MissionType,
    partner: Partner,
    count: u16,
    next: u16,
    last_rx_us: u64,
    last_request_us: u64,
}

#[derive(Clone, Copy, Debug)]
struct Finished {
    t: MissionType,
    partner: Partner,
    count: u16,
}

/// The plans in force and the transfer in progress.
#[derive(Clone, Debug)]
pub struct MissionService {
    plans: Plans,
    staging: Vec<Item, MAX_CAPACITY>,
    upload: Option<Upload>,
    finished: Option<Finished>,
    /// Plans replaced or cleared since [`MissionService::take_changed`].
    changed: [bool; 3],
    stats: MissionStats,
}

impl Default for MissionService {
    fn default() -> Self {
        Self::new()
    }
}

fn one(o: Out) -> Replies {
    let mut v = Vec::new();
    let _ = v.push(o);
    v
}

impl MissionService {
    pub const fn new() -> Self {
        MissionService {
            plans: Plans::new(),
            staging: Vec::new(),
            upload: None,
            finished: None,
            changed: [false; 3],
            stats: MissionStats {
                uploads_accepted: 0,
                uploads_failed: 0,
                items_refused: 0,
                timeouts: 0,
                ignored: 0,
            },
        }
    }

    pub fn plans(&self) -> &Plans {
        &self.plans
    }

    pub fn stats(&self) -> MissionStats {
        self.stats
    }

    /// Whether an upload is in progress.
    pub fn uploading(&self) -> bool {
        self.upload.is_some()
    }

    /// Which plans were replaced or cleared since the last call (index: [`MissionType`]).
    pub fn take_changed(&mut self) -> [bool; 3] {
        core::mem::take(&mut self.changed)
    }

    fn ack(t_raw: u8, result: MissionResult, opaque_id: u32, to: Partner) -> Out {
        Out::Ack {
            t_raw,
            result,
            opaque_id,
            to,
        }
    }

    fn fail_upload(&mut self) {
        self.upload = None;
        self.staging.clear();
        self.stats.uploads_failed = self.stats.uploads_failed.wrapping_add(1);
    }

    /// MISSION_COUNT: starts an upload (or clears the plan when `count` is 0).
    pub fn on_count(&mut self, now_us: u64, from: Partner, t_raw: u8, count: u16) -> Replies {
        let Some(t) = MissionType::from_wire(t_raw) else {
            return one(Self::ack(t_raw, MissionResult::Invalid, 0, from));
        };
        if let Some(u) = self.upload {
            let alive = now_us.saturating_sub(u.last_rx_us) < TRANSFER_TIMEOUT_US;
            if u.partner != from && alive {
                // Busy with another partner's upload.
                return one(Self::ack(t_raw, MissionResult::Error, 0, from));
            }
            // The same partner again (a retry or a new start), or a dead transfer: restart.
            self.fail_upload();
        }
        self.finished = None;
        if count as usize > t.capacity() {
            return one(Self::ack(t_raw, MissionResult::NoSpace, 0, from));
        }
        if count == 0 {
            self.plans.clear(t);
            self.changed[t.index()] = true;
            return one(Self::ack(t_raw, MissionResult::Accepted, 0, from));
        }
        self.staging.clear();
        self.upload = Some(Upload {
            t,
            partner: from,
            count,
            next: 0,
            last_rx_us: now_us,
            last_request_us: now_us,
        });
        one(Out::Request {
            t,
            seq: 0,
            to: from,
        })
    }

    /// MISSION_ITEM_INT or MISSION_ITEM (already converted to [`Item`]).
    pub fn on_item(
        &mut self,
        now_us: u64,
        from: Partner,
        t_raw: u8,
        seq: u16,
        item: Item,
    ) -> Replies {
        let Some(u) = self.upload.filter(|u| u.partner == from) else {
            return self.on_item_after_upload(from, t_raw, seq);
        };
        if t_raw != u.t as u8 {
            self.fail_upload();
            return one(Self::ack(t_raw, MissionResult::Error, 0, from));
        }
        if seq < u.next {
            // A stale copy (a duplicate, or the client's resend of an item we already have):
            // ignored. Answering each with a request would answer every later duplicate too
            // and double the traffic for the rest of the upload (the lossy-link tests saw 59
            // requests for 31 items); the 250 ms retry timer asks again if ours was lost.
            self.stats.ignored = self.stats.ignored.wrapping_add(1);
            return Replies::new();
        }
        if seq != u.next {
            // An item from the future: ask again for the one we need.
            self.upload = Some(Upload {
                last_request_us: now_us,
                ..u
            });
            return one(Out::Request {
                t: u.t,
                seq: u.next,
                to: from,
            });
        }
        if let Err(e) = check_item(u.t, &item) {
            self.stats.items_refused = self.stats.items_refused.wrapping_add(1);
            self.fail_upload();
            return one(Self::ack(t_raw, e, 0, from));
        }
        if self.staging.push(item).is_err() {
            self.fail_upload();
            return one(Self::ack(t_raw, MissionResult::NoSpace, 0, from));
        }
        let next = u.next + 1;
        if next < u.count {
            self.upload = Some(Upload {
                next,
                last_rx_us: now_us,
                last_request_us: now_us,
                ..u
            });
            return one(Out::Request {
                t: u.t,
                seq: next,
                to: from,
            });
        }
        self.complete_upload(u, t_raw, from)
    }

    /// An item from a partner with no upload of ours running. The final ACK was lost and
    /// the client sends its last item again: ack again; anything else is ignored.
    fn on_item_after_upload(&mut self, from: Partner, t_raw: u8, seq: u16) -> Replies {
        if let Some(f) = self.finished {
            // `seq` is any u16 off the wire: 65535 + 1 overflowed (found by fuzzing).
            if f.partner == from && t_raw == f.t as u8 && u32::from(seq) + 1 == u32::from(f.count) {
                let id = self.plans.opaque_id(f.t);
                return one(Self::ack(t_raw, MissionResult::Accepted, id, from));
            }
        }
        self.stats.ignored = self.stats.ignored.wrapping_add(1);
        Replies::new()
    }

    /// The upload's last item is staged: check the whole plan, then swap it in.
    fn complete_upload(&mut self, u: Upload, t_raw: u8, from: Partner) -> Replies {
        self.upload = None;
        if let Err(e) = check_plan(u.t, &self.staging) {
            self.staging.clear();
            self.stats.uploads_failed = self.stats.uploads_failed.wrapping_add(1);
            return one(Self::ack(t_raw, e, 0, from));
        }
        self.plans.replace(u.t, &self.staging);
        self.staging.clear();
        self.changed[u.t.index()] = true;
        self.finished = Some(Finished {
            t: u.t,
            partner: from,
            count: u.count,
        });
        self.stats.uploads_accepted = self.stats.uploads_accepted.wrapping_add(1);
        let id = self.plans.opaque_id(u.t);
        one(Self::ack(t_raw, MissionResult::Accepted, id, from))
    }

    /// Installs a plan that did not come over a link (one read back from storage at boot)
    /// through the checks an upload goes through: the capacity, every item ([`check_item`]),
    /// the whole plan ([`check_plan`]), then the same atomic replacement. On `Err` the plan in
    /// force is kept. Not counted as an upload; an upload in progress is not touched.
    pub fn install(&mut self, t: MissionType, items: &[Item]) -> Result<(), MissionResult> {
        if items.len() > t.capacity() {
            return Err(MissionResult::NoSpace);
        }
        for it in items {
            check_item(t, it)?;
        }
        check_plan(t, items)?;
        if !self.plans.replace(t, items) {
            return Err(MissionResult::NoSpace);
        }
        if self.finished.is_some_and(|f| f.t == t) {
            self.finished = None;
        }
        self.changed[t.index()] = true;
        Ok(())
    }

    /// MISSION_REQUEST_LIST: the count of the plan in force.
    pub fn on_request_list(&mut self, from: Partner, t_raw: u8) -> Replies {
        let Some(t) = MissionType::from_wire(t_raw) else {
            return one(Self::ack(t_raw, MissionResult::Invalid, 0, from));
        };
        one(Out::Count {
            t,
            count: self.plans.items(t).len() as u16,
            opaque_id: self.plans.opaque_id(t),
            to: from,
        })
    }

    /// MISSION_REQUEST_INT (or the legacy MISSION_REQUEST when `legacy`): one item of the plan
    /// in force, any seq in any order.
    pub fn on_request(&mut self, from: Partner, t_raw: u8, seq: u16, legacy: bool) -> Replies {
        let Some(t) = MissionType::from_wire(t_raw) else {
            return one(Self::ack(t_raw, MissionResult::Invalid, 0, from));
        };
        match self.plans.items(t).get(seq as usize) {
            Some(item) => one(Out::Item {
                t,
                seq,
                item: *item,
                legacy,
                to: from,
            }),
            None => one(Self::ack(t_raw, MissionResult::InvalidSequence, 0, from)),
        }
    }

    /// MISSION_ACK from a client: ends its upload (a cancel, or an error on its side). The
    /// final ACK of a download needs nothing (downloads hold no state).
    pub fn on_ack(&mut self, from: Partner, t_raw: u8) {
        match self.upload {
            Some(u) if u.partner == from && u.t as u8 == t_raw => self.fail_upload(),
            _ => {}
        }
    }

    /// MISSION_CLEAR_ALL (type 255 clears all three).
    pub fn on_clear_all(&mut self, from: Partner, t_raw: u8) -> Replies {
        let types: &[MissionType] = if t_raw == 255 {
            &MissionType::ALL
        } else {
            match MissionType::from_wire(t_raw) {
                Some(MissionType::Mission) => &[MissionType::Mission],
                Some(MissionType::Fence) => &[MissionType::Fence],
                Some(MissionType::Rally) => &[MissionType::Rally],
                None => return one(Self::ack(t_raw, MissionResult::Invalid, 0, from)),
            }
        };
        for &t in types {
            if self.upload.is_some_and(|u| u.t == t) {
                self.fail_upload();
            }
            if self.finished.is_some_and(|f| f.t == t) {
                self.finished = None;
            }
            self.plans.clear(t);
            self.changed[t.index()] = true;
        }
        one(Self::ack(t_raw, MissionResult::Accepted, 0, from))
    }

    /// Timers: re-requests the missing item every [`REQUEST_RETRY_US`], abandons an upload
    /// silent for [`TRANSFER_TIMEOUT_US`]. Call every tick.
    pub fn poll(&mut self, now_us: u64) -> Replies {
        let Some(u) = self.upload else {
            return Replies::new();
        };
        if now_us.saturating_sub(u.last_rx_us) >= TRANSFER_TIMEOUT_US {
            self.fail_upload();
            self.stats.timeouts = self.stats.timeouts.wrapping_add(1);
            let mut v = one(Self::ack(u.t as u8, MissionResult::Error, 0, u.partner));
            let _ = v.push(Out::Text("Mission upload timeout: old plan kept"));
            return v;
        }
        if now_us.saturating_sub(u.last_request_us) >= REQUEST_RETRY_US {
            self.upload = Some(Upload {
                last_request_us: now_us,
                ..u
            });
            return one(Out::Request {
                t: u.t,
                seq: u.next,
                to: u.partner,
            });
        }
        Replies::new()
    }
}
