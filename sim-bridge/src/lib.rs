//! SMH simulator library, one module per room:
//! - [`simulated`]: the simulated vehicle (plants, ground, sensors, the closed loop, its tick);
//! - [`vehicle`]: the interface to a flight controller, and the in-process firmware behind it;
//! - [`sitl`] and [`hil`]: the sessions that fly a vehicle over MAVLink (UDP, serial/QEMU);
//!   [`hil_signing`]: the key a HIL bridge signs its own frames with;
//! - [`runs`]: scenarios, the MAVLink test flights, sweeps and their reports;
//! - [`logtool`]: the flight-log tools (tlog stats, dump, plot).
//!
//! The dependencies go one way, in that order (`logtool` reads what `sitl` writes).
pub mod ftp_files;
pub mod gcs_frames;
pub mod hil;
pub mod hil_sensors;
pub mod hil_signing;
pub mod log_report;
pub mod logtool;
pub mod runs;
pub mod simulated;
pub mod sitl;
pub mod ulog_reader;
pub mod ulog_tool;
pub mod vehicle;
pub mod web;
