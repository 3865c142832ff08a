//! The node's counters, kept by the sending side ([`super::outbox`]).

/// Counters the node reports (SYS_STATUS, console, tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeStats {
    pub frames_in: u32,
    /// Frames addressed to another system or component (ignored).
    pub frames_not_for_us: u32,
    pub commands: u32,
    pub setpoints_rejected: u32,
    pub params_rejected: u32,
    /// Frames the send queue dropped (lowest priority first).
    pub tx_dropped: u32,
    /// Received frames ignored because an injected failure (RC or MAVLink signal off) hides
    /// them.
    pub blocked_by_failure: u32,
    /// HIL messages refused for a time stamp too far ahead of or behind the node's clock.
    pub stamps_refused: u32,
    /// MAVLink FTP paths refused because they could leave the root ([`crate::ftp`]).
    pub ftp_paths_refused: u32,
}
