//! Software in the loop: a session of simulated vehicles over MAVLink/UDP, paced in real
//! time or faster, with their data directories and tlogs.
pub mod flight_log;
pub mod links;
pub mod log_server;
pub mod pacing;
pub mod session;
pub mod store;
pub mod tlog;
