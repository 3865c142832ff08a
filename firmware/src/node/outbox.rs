//! What a protocol handler answers through: the node's one encoder (one sequence stream), its
//! send queue and its counters. A handler gets an [`Outbox`], not the node.

use super::constants::COMP_ID;
use super::stats::NodeStats;
use crate::link::{Encoder, OutQueue, Priority, PushOutcome, MAX_FRAME_LEN};
use heapless::Deque;
use smh_dialect::smh::{MavSeverity, NAMED_VALUE_INT_DATA, STATUSTEXT_DATA};
use smh_dialect::MessageData;

/// The node's sending side: the queue of `Q` frames is the only part that depends on `Q`.
pub(super) struct Outgoing<const Q: usize> {
    pub(super) encoder: Encoder,
    pub(super) queue: OutQueue<Q>,
    pub(super) stats: NodeStats,
    /// The STATUSTEXTs sent, for a flight log's logged strings.
    pub(super) texts: SentTexts,
}

/// A STATUSTEXT the node sent, with its time: a ULog logged string.
#[derive(Clone, Copy, Debug)]
pub struct SentText {
    pub t_us: u64,
    /// MAV_SEVERITY (0 emergency .. 7 debug, the syslog levels ULog uses too).
    pub severity: u8,
    len: u8,
    text: [u8; 50],
}

impl SentText {
    pub fn text(&self) -> &str {
        let b = &self.text[..self.len as usize];
        // Texts are built from &str and cut at 50 bytes: keep the valid UTF-8 prefix.
        match core::str::from_utf8(b) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

/// The last STATUSTEXTs sent (the oldest dropped when nobody takes them: a board that does not
/// log).
pub(super) type SentTexts = Deque<SentText, 8>;

impl<const Q: usize> Outgoing<Q> {
    /// Our system id (1..=254) as the encoder stamps it.
    pub(super) fn sysid(&self) -> u8 {
        self.encoder.sysid
    }

    /// The handlers' view at the node time `now_us` (a trait object for the queue, so the
    /// handlers are compiled once, not once per `Q`).
    pub(super) fn outbox(&mut self, now_us: u64) -> Outbox<'_> {
        Outbox {
            encoder: &mut self.encoder,
            queue: &mut self.queue,
            stats: &mut self.stats,
            texts: &mut self.texts,
            now_us,
        }
    }
}

/// A send queue of any capacity.
pub(super) trait FrameSink {
    fn push_frame(&mut self, prio: Priority, frame: &[u8]) -> PushOutcome;
    fn push_encoded(
        &mut self,
        prio: Priority,
        encode: &mut dyn FnMut(&mut [u8]) -> Option<usize>,
    ) -> PushOutcome;
}

impl<const Q: usize> FrameSink for OutQueue<Q> {
    fn push_frame(&mut self, prio: Priority, frame: &[u8]) -> PushOutcome {
        self.push(prio, frame)
    }
    fn push_encoded(
        &mut self,
        prio: Priority,
        encode: &mut dyn FnMut(&mut [u8]) -> Option<usize>,
    ) -> PushOutcome {
        OutQueue::push_encoded(self, prio, encode)
    }
}

/// Encoder, queue and counters lent to one handler call, with the node's time.
pub(crate) struct Outbox<'a> {
    encoder: &'a mut Encoder,
    queue: &'a mut dyn FrameSink,
    pub(super) stats: &'a mut NodeStats,
    texts: &'a mut SentTexts,
    /// The node's (flight) clock [us].
    pub(super) now_us: u64,
}

impl Outbox<'_> {
    pub(super) fn sysid(&self) -> u8 {
        self.encoder.sysid
    }

    /// Flags the frames written from now on signed (a key is set) or not.
    pub(super) fn set_signed(&mut self, signed: bool) {
        self.encoder.signed = signed;
    }

    /// Queues `msg` at the priority of its id.
    pub(super) fn push<M: MessageData>(&mut self, msg: &M) {
        self.push_with(Priority::for_message(M::ID), msg);
    }

    /// Queues `msg` at `prio` (encoded straight into the queue: a dropped frame uses no
    /// sequence number).
    pub(super) fn push_with<M: MessageData>(&mut self, prio: Priority, msg: &M) {
        let encoder = &mut *self.encoder;
        self.queue
            .push_encoded(prio, &mut |slot| encoder.encode(msg, slot));
    }

    /// Queues a frame built from a raw payload (trailing zeros truncated by the encoder).
    /// Encoded before it is queued, so a dropped frame still used its sequence number.
    pub(super) fn push_raw(&mut self, prio: Priority, id: u32, crc_extra: u8, payload: &[u8]) {
        let mut frame = [0u8; MAX_FRAME_LEN];
        if let Some(n) = self
            .encoder
            .encode_payload(id, crc_extra, payload, &mut frame)
        {
            self.queue.push_frame(prio, &frame[..n]);
        }
    }

    /// STATUSTEXT with `text` cut to 50 bytes.
    pub(super) fn status_text(&mut self, severity: MavSeverity, text: &str) {
        let msg = status_text_msg(severity, text.as_bytes());
        self.push(&msg);
        if self.texts.is_full() {
            self.texts.pop_front();
        }
        let n = text.len().min(50);
        let _ = self.texts.push_back(SentText {
            t_us: self.now_us,
            severity: severity as u8,
            len: n as u8,
            text: msg.text.into(),
        });
    }

    /// A message addressed to this vehicle (or broadcast) and to its autopilot (or all);
    /// anything else is counted as not for us.
    pub(super) fn for_us(&mut self, target_system: u8, target_component: u8) -> bool {
        let ok = (target_system == 0 || target_system == self.sysid())
            && (target_component == 0 || target_component == COMP_ID);
        if !ok {
            self.count_not_for_us();
        }
        ok
    }

    pub(super) fn count_not_for_us(&mut self) {
        self.stats.frames_not_for_us = self.stats.frames_not_for_us.wrapping_add(1);
    }
}

/// A STATUSTEXT with `text` cut to 50 bytes (the node's, and a board's panic path that can no
/// longer reach the node).
pub fn status_text_msg(severity: MavSeverity, text: &[u8]) -> STATUSTEXT_DATA {
    let mut buf = [0u8; 50];
    let n = text.len().min(50);
    buf[..n].copy_from_slice(&text[..n]);
    STATUSTEXT_DATA {
        severity,
        text: buf.into(),
        id: 0,
        chunk_seq: 0,
    }
}

/// A NAMED_VALUE_INT: `name` cut to 10 bytes, `value` saturated to i32.
pub fn named_value_int_msg(time_boot_ms: u32, name: &[u8], value: u64) -> NAMED_VALUE_INT_DATA {
    let mut n = [0u8; 10];
    let k = name.len().min(10);
    n[..k].copy_from_slice(&name[..k]);
    NAMED_VALUE_INT_DATA {
        time_boot_ms,
        name: n.into(),
        value: value.min(i32::MAX as u64) as i32,
    }
}
