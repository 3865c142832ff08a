//! The simulated vehicle: the plants, the ground, the sensors and the closed loop that ties
//! them to a flight controller, all on the controller's tick.
pub mod battery;
pub mod closed_loop;
pub mod ground;
pub mod plant;
pub mod sensors;

/// Controller period [us]: 100 Hz (the tick of the closed loop, the SITL clock and the runs).
pub const CONTROL_PERIOD_US: u64 = 10_000;
