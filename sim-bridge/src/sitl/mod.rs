pub mod links;
pub mod pacing;
pub mod session;
pub mod store;
pub mod tlog;
pub mod vehicle;
