//! SMH simulator library: plants, closed-loop scenario runner, logs and plots.
pub mod closed_loop;
pub mod ground;
pub mod harness;
pub mod hil;
pub mod logtool;
pub mod mission_report;
pub mod plant;
pub mod relay;
pub mod report;
pub mod scenario;
pub mod sensors;
pub mod sitl;
pub mod sweep;
