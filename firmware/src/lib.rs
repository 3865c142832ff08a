//! Flight-control core of the swash mass helicopter (SMH).
//!
//! Hardware-independent and `no_std`: plain data in, plain data out, no heap, no clock of its
//! own. The maths follows `docs/model.md` (section numbers below refer to it).
//!
//! - [`model`]: parameters, `J(l)`, `I_dag = E^T J E` and its derivative, `Mc`; generic over the
//!   float type so the f64 simulator integrates exactly the model the f32 controller inverts.
//! - [`control`]: the per-tick cascaded PD+ / IDA-PBC controller with the robust PI loop.
//! - [`trajectory`]: reference generators (hold, quintic rest-to-rest, scenario B's curve).
#![no_std]
#![forbid(unsafe_code)]

pub mod flight;
pub mod frames;
pub mod ftp;
pub mod link;
/// The control core and the mission service are crates of their own, so a board can build the
/// per-tick maths for speed and the rest for size.
pub use smh_control::{control, model, trajectory, trig};
/// The state estimator (IMU, motion capture, GNSS, barometer, magnetometer).
pub use smh_estimator as estimator;
/// The mission service (plan stores, protocol, paths, geofence).
pub use smh_mission as mission;
pub mod flash_storage;
pub mod node;
pub mod outputs;
pub mod params;
pub mod storage;
pub mod ulog;

pub use control::{
    AttitudeDemand, Command, Controller, ControllerConfig, Decoupling, Gains, IkYaw, Limits,
    SatFlags, TickOutput, VehicleState, YawMode,
};
pub use model::Params;
pub use trajectory::{ReferenceSample, Trajectory};
