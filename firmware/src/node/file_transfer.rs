//! MAVLink FTP on the node: FILE_TRANSFER_PROTOCOL requests addressed to us wait here, with
//! their sender, until the host serves them against its files ([`super::Node::serve_ftp`]);
//! the protocol itself is [`crate::ftp`].

use super::outbox::Outbox;
use crate::ftp::{op, FileStore, FtpServer, PAYLOAD_LEN};
use crate::link::Frame;
use heapless::Deque;
use smh_dialect::smh::FILE_TRANSFER_PROTOCOL_DATA;

/// A request and who sent it (the reply goes back to them).
struct Request {
    from: (u8, u8),
    payload: [u8; PAYLOAD_LEN],
}

pub(super) struct FileTransfer {
    /// Clients wait for each reply, so two is enough; the oldest is dropped when full.
    pending: Deque<Request, 2>,
    server: FtpServer,
    /// Who asked for the burst in progress.
    burst_to: (u8, u8),
}

impl FileTransfer {
    pub(super) const fn new() -> Self {
        FileTransfer {
            pending: Deque::new(),
            server: FtpServer::new(),
            burst_to: (0, 0),
        }
    }

    pub(super) fn server(&self) -> &FtpServer {
        &self.server
    }

    /// A FILE_TRANSFER_PROTOCOL frame: queued when it is for us.
    pub(super) fn handle(&mut self, f: &Frame, out: &mut Outbox) {
        let Some(m) = f
            .decode::<FILE_TRANSFER_PROTOCOL_DATA>()
            .filter(|m| out.for_us(m.target_system, m.target_component))
        else {
            return;
        };
        if self.pending.is_full() {
            self.pending.pop_front();
        }
        let _ = self.pending.push_back(Request {
            from: (f.sysid, f.compid),
            payload: m.payload,
        });
    }

    /// Answers the queued requests, then streams a burst read while `room` frames are free.
    pub(super) fn serve(&mut self, store: &mut dyn FileStore, out: &mut Outbox, mut room: usize) {
        let now_us = out.now_us;
        let mut reply = [0u8; PAYLOAD_LEN];
        while let Some(r) = self.pending.pop_front() {
            if r.payload[3] == op::BURST_READ_FILE {
                self.burst_to = r.from;
            }
            if self.server.handle(&r.payload, store, now_us, &mut reply) {
                push(out, r.from, &reply);
                room = room.saturating_sub(1);
            }
        }
        while room > 0 && self.server.next_burst(store, &mut reply) {
            push(out, self.burst_to, &reply);
            room -= 1;
        }
    }
}

fn push(out: &mut Outbox, to: (u8, u8), payload: &[u8; PAYLOAD_LEN]) {
    out.push(&FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: to.0,
        target_component: to.1,
        payload: *payload,
    });
}
