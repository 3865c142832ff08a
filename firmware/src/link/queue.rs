//! Fixed-capacity outgoing frame queue with per-frame priority.
//!
//! # Policy
//!
//! - [`OutQueue::push`] never blocks. While there is a free slot the frame is queued.
//! - When the queue is full, the *victim* is the lowest-priority queued frame, the oldest among
//!   equals. If the victim's priority is lower than or equal to the new frame's, the victim is
//!   dropped and the new frame queued ([`PushOutcome::Replaced`]); otherwise the new frame is
//!   dropped ([`PushOutcome::Dropped`]). Either way the dropped frame is counted under its own
//!   priority in [`QueueStats::dropped`].
//! - Consequence: a [`Priority::Critical`] frame (HEARTBEAT, COMMAND_ACK) is never dropped while
//!   the queue holds any frame of lower priority, so floods of Normal/Low/High traffic cannot
//!   drop a heartbeat. Only when all N slots hold Critical frames (the link has not drained N
//!   heartbeats/acks: it is dead) does a new Critical frame replace the oldest one.
//! - Frames leave in FIFO order (of what remains), whatever their priority: priority decides
//!   what is dropped, not the send order, so acks and heartbeats stay in sequence-number order.
//!
//! # RAM
//!
//! Slot storage: `N` × (280 data bytes + 2 length + 1 priority, 2-byte aligned) = N × 284 bytes,
//! plus an N-byte FIFO index and counters. [`TxQueue`] (N = 32) is about 9.1 KB; the exact
//! figure is `core::mem::size_of::<TxQueue>()` (checked by a test). Use a smaller `N` if the
//! link does not need 32 frames of backlog.

// PING, SET_MODE and REQUEST_DATA_STREAM are deprecated in common.xml, but clients still send
// (and expect) them.
#![allow(deprecated)]

use smh_dialect::smh::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA,
    MESSAGE_INTERVAL_DATA, MISSION_COUNT_DATA, PARAM_ERROR_DATA, PARAM_VALUE_DATA, PING_DATA,
    SMH_CONTROLLER_DATA, STATUSTEXT_DATA, TIMESYNC_DATA,
};
use smh_dialect::MessageData;

use super::{Encoder, MAX_FRAME_LEN};

/// Importance of an outgoing frame; decides which frame is dropped when the queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u8)]
pub enum Priority {
    /// Bulk telemetry (e.g. SMH_CONTROLLER).
    Low = 0,
    /// Periodic streams.
    Normal = 1,
    /// Replies and requested messages (PARAM_VALUE, STATUSTEXT, AUTOPILOT_VERSION, ...).
    High = 2,
    /// HEARTBEAT and COMMAND_ACK: never dropped for a lower priority.
    Critical = 3,
}

impl Priority {
    /// All priorities, lowest first (index = `self as usize`).
    pub const ALL: [Priority; 4] = [
        Priority::Low,
        Priority::Normal,
        Priority::High,
        Priority::Critical,
    ];

    /// Default priority of an outgoing message id: HEARTBEAT and COMMAND_ACK Critical; replies
    /// and one-shot requested messages (PARAM_VALUE, PARAM_ERROR, STATUSTEXT, AUTOPILOT_VERSION,
    /// HOME_POSITION, MESSAGE_INTERVAL, MISSION_COUNT, PING, TIMESYNC) High; SMH_CONTROLLER Low;
    /// everything else (streams) Normal. A caller that answers REQUEST_MESSAGE for a streamed
    /// message should push that reply as High itself.
    pub fn for_message(msg_id: u32) -> Priority {
        match msg_id {
            HEARTBEAT_DATA::ID | COMMAND_ACK_DATA::ID => Priority::Critical,
            PARAM_VALUE_DATA::ID
            | PARAM_ERROR_DATA::ID
            | STATUSTEXT_DATA::ID
            | AUTOPILOT_VERSION_DATA::ID
            | HOME_POSITION_DATA::ID
            | MESSAGE_INTERVAL_DATA::ID
            | MISSION_COUNT_DATA::ID
            | PING_DATA::ID
            | TIMESYNC_DATA::ID => Priority::High,
            SMH_CONTROLLER_DATA::ID => Priority::Low,
            _ => Priority::Normal,
        }
    }
}

/// Result of a push.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Queued in a free slot.
    Queued,
    /// Queued after dropping the oldest queued frame of this (lower or equal) priority.
    Replaced(Priority),
    /// Not queued: the queue is full of higher-priority frames.
    Dropped,
    /// Not queued: empty or longer than [`MAX_FRAME_LEN`] (or not encodable).
    Invalid,
}

impl PushOutcome {
    /// Whether the new frame is in the queue.
    pub fn is_queued(self) -> bool {
        matches!(self, PushOutcome::Queued | PushOutcome::Replaced(_))
    }
}

/// Queue counters. All wrap (mod 2^32).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueStats {
    /// Frames accepted into the queue.
    pub queued: u32,
    /// Frames dropped by the full-queue policy, by priority (index `Priority as usize`):
    /// victims replaced by a newer frame and new frames refused.
    pub dropped: [u32; 4],
    /// Pushes refused as [`PushOutcome::Invalid`].
    pub invalid: u32,
    /// Frames discarded by [`OutQueue::drain_into`] because they are larger than its whole
    /// buffer (a misuse: give it at least [`MAX_FRAME_LEN`] bytes).
    pub unsendable: u32,
}

impl QueueStats {
    /// Frames of priority `p` dropped by the full-queue policy.
    pub fn dropped(&self, p: Priority) -> u32 {
        self.dropped[p as usize]
    }

    /// Frames dropped by the full-queue policy, all priorities.
    pub fn total_dropped(&self) -> u32 {
        self.dropped.iter().fold(0u32, |a, &d| a.wrapping_add(d))
    }
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    data: [u8; MAX_FRAME_LEN],
    /// 0 = free.
    len: u16,
    prio: Priority,
}

impl Slot {
    const EMPTY: Slot = Slot {
        data: [0; MAX_FRAME_LEN],
        len: 0,
        prio: Priority::Low,
    };
}

/// Outgoing frame queue of `N` slots of up to [`MAX_FRAME_LEN`] bytes (1 ≤ N ≤ 255; see the
/// module documentation for the policy).
#[derive(Debug, Clone)]
pub struct OutQueue<const N: usize> {
    slots: [Slot; N],
    /// Slot indices in FIFO order: `order[..count]`.
    order: [u8; N],
    count: usize,
    stats: QueueStats,
}

/// The link's default queue: 32 frames.
pub type TxQueue = OutQueue<32>;

impl<const N: usize> Default for OutQueue<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> OutQueue<N> {
    const CAPACITY_OK: () = assert!(N >= 1 && N <= 255, "OutQueue capacity must be 1..=255");

    /// An empty queue.
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::CAPACITY_OK;
        Self {
            slots: [Slot::EMPTY; N],
            order: [0; N],
            count: 0,
            stats: QueueStats {
                queued: 0,
                dropped: [0; 4],
                invalid: 0,
                unsendable: 0,
            },
        }
    }

    /// Number of slots.
    pub const fn capacity(&self) -> usize {
        N
    }

    /// Frames queued.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether no frame is queued.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Whether every slot is in use.
    pub fn is_full(&self) -> bool {
        self.count >= N
    }

    /// Counters.
    pub fn stats(&self) -> &QueueStats {
        &self.stats
    }

    /// Number of queued frames of priority `p`.
    pub fn count_of(&self, p: Priority) -> usize {
        self.order[..self.count]
            .iter()
            .filter(|&&i| self.slots[usize::from(i)].prio == p)
            .count()
    }

    /// Drops every queued frame (not counted as drops).
    pub fn clear(&mut self) {
        for s in self.slots.iter_mut() {
            s.len = 0;
        }
        self.count = 0;
    }

    /// Queues a copy of `frame` (a complete wire frame) with priority `prio`.
    pub fn push(&mut self, prio: Priority, frame: &[u8]) -> PushOutcome {
        if frame.is_empty() || frame.len() > MAX_FRAME_LEN {
            self.stats.invalid = self.stats.invalid.wrapping_add(1);
            return PushOutcome::Invalid;
        }
        let Some((slot, outcome)) = self.make_room(prio) else {
            return PushOutcome::Dropped;
        };
        let s = &mut self.slots[slot];
        s.data[..frame.len()].copy_from_slice(frame);
        s.len = frame.len() as u16;
        s.prio = prio;
        self.commit(slot);
        outcome
    }

    /// Encodes `msg` with `encoder` straight into a slot (no intermediate copy). When the
    /// frame is dropped by the policy, nothing is encoded and the sequence number is not used.
    pub fn push_message<M: MessageData>(
        &mut self,
        prio: Priority,
        encoder: &mut Encoder,
        msg: &M,
    ) -> PushOutcome {
        self.push_encoded(prio, &mut |slot| encoder.encode(msg, slot))
    }

    /// Lets `encode` write a frame straight into a slot and return its length (`None`: nothing
    /// written). When the frame is dropped by the policy, `encode` is not called. Not generic
    /// over the message, so one copy serves every message type.
    pub fn push_encoded(
        &mut self,
        prio: Priority,
        encode: &mut dyn FnMut(&mut [u8]) -> Option<usize>,
    ) -> PushOutcome {
        let Some((slot, outcome)) = self.make_room(prio) else {
            return PushOutcome::Dropped;
        };
        let s = &mut self.slots[slot];
        match encode(&mut s.data) {
            Some(n) => {
                s.len = n as u16;
                s.prio = prio;
                self.commit(slot);
                outcome
            }
            None => {
                // Not reachable with MAVLink-sized messages (267 bytes always fit a slot).
                s.len = 0;
                self.stats.invalid = self.stats.invalid.wrapping_add(1);
                PushOutcome::Invalid
            }
        }
    }

    /// The oldest queued frame and its priority.
    pub fn front(&self) -> Option<(&[u8], Priority)> {
        let &i = self.order[..self.count].first()?;
        let s = &self.slots[usize::from(i)];
        Some((&s.data[..usize::from(s.len)], s.prio))
    }

    /// Removes the oldest frame, handing it to `f` first; `None` when empty.
    pub fn pop_with<R>(&mut self, f: impl FnOnce(&[u8], Priority) -> R) -> Option<R> {
        let (bytes, prio) = self.front()?;
        let r = f(bytes, prio);
        self.remove_at(0);
        Some(r)
    }

    /// Removes the oldest frame and copies it into `out`; returns its length. If `out` is too
    /// small the frame stays queued and `None` is returned.
    pub fn pop_into(&mut self, out: &mut [u8]) -> Option<usize> {
        let (bytes, _) = self.front()?;
        let n = bytes.len();
        out.get_mut(..n)?.copy_from_slice(bytes);
        self.remove_at(0);
        Some(n)
    }

    /// Moves as many whole frames as fit into `buf`, oldest first, stopping at the first frame
    /// that does not fit (FIFO order is kept); returns the bytes written (0 if empty). One call
    /// fills one UDP datagram or UART DMA buffer. A frame larger than the whole of `buf` can
    /// never be sent through it and is discarded (counted in [`QueueStats::unsendable`]) so it
    /// cannot block the queue: give `buf` at least [`MAX_FRAME_LEN`] bytes.
    pub fn drain_into(&mut self, buf: &mut [u8]) -> usize {
        let mut used = 0;
        while let Some((bytes, _)) = self.front() {
            let n = bytes.len();
            if n > buf.len() {
                self.stats.unsendable = self.stats.unsendable.wrapping_add(1);
                self.remove_at(0);
                continue;
            }
            let Some(dst) = buf.get_mut(used..used + n) else {
                break;
            };
            dst.copy_from_slice(bytes);
            used += n;
            self.remove_at(0);
        }
        used
    }

    /// Finds a free slot for a frame of priority `prio`, dropping the policy's victim if the
    /// queue is full. `None` (and the refusal counted) if the new frame must be dropped.
    fn make_room(&mut self, prio: Priority) -> Option<(usize, PushOutcome)> {
        if self.count < N {
            let slot = self.slots.iter().position(|s| s.len == 0)?;
            return Some((slot, PushOutcome::Queued));
        }
        // Full: the lowest priority, oldest among equals (first in FIFO order).
        let mut victim_pos = 0;
        let mut victim_prio = Priority::Critical;
        for (pos, &i) in self.order[..self.count].iter().enumerate() {
            let p = self.slots[usize::from(i)].prio;
            if p < victim_prio || pos == 0 {
                victim_prio = p;
                victim_pos = pos;
            }
        }
        if victim_prio > prio {
            self.stats.dropped[prio as usize] = self.stats.dropped[prio as usize].wrapping_add(1);
            return None;
        }
        let slot = usize::from(self.order[victim_pos]);
        self.stats.dropped[victim_prio as usize] =
            self.stats.dropped[victim_prio as usize].wrapping_add(1);
        self.remove_at(victim_pos);
        Some((slot, PushOutcome::Replaced(victim_prio)))
    }

    /// Appends a filled slot to the FIFO.
    fn commit(&mut self, slot: usize) {
        if self.count < N {
            self.order[self.count] = slot as u8;
            self.count += 1;
            self.stats.queued = self.stats.queued.wrapping_add(1);
        }
    }

    /// Removes the frame at FIFO position `pos` and frees its slot.
    fn remove_at(&mut self, pos: usize) {
        if pos >= self.count {
            return;
        }
        let slot = usize::from(self.order[pos]);
        self.slots[slot].len = 0;
        self.order.copy_within(pos + 1..self.count, pos);
        self.count -= 1;
    }
}
