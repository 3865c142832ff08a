//! The node's log-download interface for its host ([`super::log_transfer`]).

use super::log_transfer::{data_msg, entry_msg, LogEntry, LogRequest};
use super::outbox::SentText;
use super::Node;

/// Queue slots a log transfer leaves free for the telemetry and the replies.
const RESERVED_SLOTS: usize = 8;

impl<const Q: usize> Node<Q> {
    /// The oldest log request not yet served (see [`super::log_transfer`]).
    pub fn take_log_request(&mut self) -> Option<LogRequest> {
        self.logs.take()
    }

    /// The oldest STATUSTEXT sent and not taken yet (the last 8 are kept), for the flight
    /// log's logged strings.
    pub fn take_sent_text(&mut self) -> Option<SentText> {
        self.out.texts.pop_front()
    }

    /// Frames a log transfer may queue now.
    pub fn log_room(&self) -> usize {
        Q.saturating_sub(self.out.queue.len() + RESERVED_SLOTS)
    }

    /// LOG_ENTRY of `e` among `num_logs` logs.
    pub fn send_log_entry(&mut self, e: &LogEntry, num_logs: u16) {
        let mut out = self.out.outbox(self.now_us);
        out.push(&entry_msg(e, num_logs));
    }

    /// LOG_DATA of log `id` at `ofs` (`data`: at most 90 bytes; empty at the end of the log).
    pub fn send_log_data(&mut self, id: u16, ofs: u32, data: &[u8]) {
        let mut out = self.out.outbox(self.now_us);
        out.push(&data_msg(id, ofs, data));
    }
}
