//! SMH simulator library: plants, closed-loop scenario runner, logs and plots.
pub mod ground;
pub mod hil;
pub mod mission_report;
pub mod plant;
pub mod report;
pub mod scenario;
pub mod sitl;
