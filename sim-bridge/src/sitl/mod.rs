pub mod links;
pub mod pacing;
pub mod tlog;
