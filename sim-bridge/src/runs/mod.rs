//! The runs: the paper's scenarios, the MAVLink test flights (helix, hover, missions), the
//! Monte-Carlo sweeps, and the reports (CSV, tables, plots) of them.
pub mod harness;
pub mod mission_report;
pub mod report;
pub mod scenario;
pub mod sweep;
