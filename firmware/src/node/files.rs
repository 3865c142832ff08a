//! The node's MAVLink FTP interface for its host ([`super::file_transfer`]).

use super::Node;
use crate::ftp::{FileStore, FtpStats};

/// Queue slots a burst read leaves free for the telemetry and the replies.
const RESERVED_SLOTS: usize = 8;

impl<const Q: usize> Node<Q> {
    /// Serves the FTP requests received since the last call against `store` (the host's
    /// files; [`crate::ftp::NoFiles`] for none) and continues a burst read as far as the send
    /// queue has room. Call it once a tick.
    pub fn serve_ftp(&mut self, store: &mut dyn FileStore) {
        let room = Q.saturating_sub(self.out.queue.len() + RESERVED_SLOTS);
        let mut out = self.out.outbox(self.now_us);
        self.ftp.serve(store, &mut out, room);
        out.stats.ftp_paths_refused = self.ftp.server().stats.paths_refused;
    }

    /// What the FTP server counted.
    pub fn ftp_stats(&self) -> FtpStats {
        self.ftp.server().stats
    }
}
