//! The vehicle's side of MAVLink log download (LOG_REQUEST_LIST, LOG_ENTRY, LOG_REQUEST_DATA,
//! LOG_DATA, LOG_ERASE, LOG_REQUEST_END). The node takes the requests addressed to it and
//! sends the replies; the logs are the host's (the data directory in SITL, a flash region on a
//! board), which serves what the node queues: [`super::Node::take_log_request`], then
//! [`super::Node::send_log_entry`] and [`super::Node::send_log_data`] as its queue has room.
//! LOG_ERASE is refused while armed (a STATUSTEXT says so), as PX4's log handler refuses to
//! touch the logs in flight.

use super::outbox::Outbox;
use crate::link::Frame;
use heapless::Deque;
use smh_dialect::smh::*;
use smh_dialect::MessageData;

/// A request for the host's log store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogRequest {
    /// LOG_ENTRY for the logs `start..=end` (0xFFFF: to the last).
    List { start: u16, end: u16 },
    /// LOG_DATA of log `id` from `ofs`, `count` bytes (to the end of the log at most).
    Data { id: u16, ofs: u32, count: u32 },
    /// Remove every log.
    Erase,
    /// Stop any transfer.
    End,
}

/// One log as LOG_ENTRY describes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogEntry {
    pub id: u16,
    pub size: u32,
    /// UTC seconds since 1970 (0: unknown).
    pub time_utc: u32,
}

/// LOG_DATA's payload capacity [bytes].
pub const LOG_DATA_LEN: usize = 90;

/// Requests not yet taken by the host (the oldest dropped when full).
pub(super) struct LogRequests {
    pending: Deque<LogRequest, 4>,
}

impl LogRequests {
    pub(super) const fn new() -> Self {
        LogRequests {
            pending: Deque::new(),
        }
    }

    pub(super) fn take(&mut self) -> Option<LogRequest> {
        self.pending.pop_front()
    }

    fn queue(&mut self, r: LogRequest) {
        if self.pending.is_full() {
            self.pending.pop_front();
        }
        let _ = self.pending.push_back(r);
    }

    /// A LOG_* frame: queued for the host when it is for us.
    pub(super) fn handle(&mut self, f: &Frame, out: &mut Outbox, armed: bool) {
        match f.msg_id {
            LOG_REQUEST_LIST_DATA::ID => {
                if let Some(m) = f
                    .decode::<LOG_REQUEST_LIST_DATA>()
                    .filter(|m| out.for_us(m.target_system, m.target_component))
                {
                    self.queue(LogRequest::List {
                        start: m.start,
                        end: m.end,
                    });
                }
            }
            LOG_REQUEST_DATA_DATA::ID => {
                if let Some(m) = f
                    .decode::<LOG_REQUEST_DATA_DATA>()
                    .filter(|m| out.for_us(m.target_system, m.target_component))
                {
                    self.queue(LogRequest::Data {
                        id: m.id,
                        ofs: m.ofs,
                        count: m.count,
                    });
                }
            }
            LOG_ERASE_DATA::ID => {
                let for_us = f
                    .decode::<LOG_ERASE_DATA>()
                    .is_some_and(|m| out.for_us(m.target_system, m.target_component));
                if for_us {
                    if armed {
                        out.status_text(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            "Log erase refused while armed",
                        );
                    } else {
                        self.queue(LogRequest::Erase);
                    }
                }
            }
            LOG_REQUEST_END_DATA::ID => {
                let for_us = f
                    .decode::<LOG_REQUEST_END_DATA>()
                    .is_some_and(|m| out.for_us(m.target_system, m.target_component));
                if for_us {
                    self.queue(LogRequest::End);
                }
            }
            _ => {}
        }
    }
}

/// LOG_ENTRY of `e` among `num_logs` (ids `0..num_logs`).
pub(super) fn entry_msg(e: &LogEntry, num_logs: u16) -> LOG_ENTRY_DATA {
    LOG_ENTRY_DATA {
        time_utc: e.time_utc,
        size: e.size,
        id: e.id,
        num_logs,
        last_log_num: num_logs.saturating_sub(1),
    }
}

/// LOG_DATA of `data` (at most [`LOG_DATA_LEN`] bytes; fewer, or none at the end of the log).
pub(super) fn data_msg(id: u16, ofs: u32, data: &[u8]) -> LOG_DATA_DATA {
    let n = data.len().min(LOG_DATA_LEN);
    let mut m = LOG_DATA_DATA {
        ofs,
        id,
        count: n as u8,
        data: [0; LOG_DATA_LEN],
    };
    m.data[..n].copy_from_slice(&data[..n]);
    m
}
