pub mod links;
pub mod pacing;
pub mod session;
pub mod tlog;
pub mod vehicle;
