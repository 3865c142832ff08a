//! State estimator of the swash mass helicopter (no_std, no heap, f32).
//!
//! Frames are the paper's (`smh_control::model`): world NWU (x North, y West, z Up), body FLU,
//! attitude as the body -> world rotation, ZYX Euler angles `(phi, theta, psi)`, gravity
//! `(0, 0, -g)`. MAVLink's NED/FRD conversions happen in `smh_firmware::frames`, not here.
//!
//! Plain data in (sensor samples, each stamped with the time it was *taken* on the vehicle's
//! clock, in microseconds), plain data out (the estimate, its health); no clock of its own:
//! every call that needs the time is given `now_us`.
#![no_std]
#![forbid(unsafe_code)]
// `!(x > 0.0)` is how a NaN is refused along with the out-of-range values: kept on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// The covariance maths indexes fixed-size rows and columns as the equations do.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;

mod config;
mod ekf;
mod math;
mod types;

pub use config::EstimatorConfig;
pub use ekf::Estimator;
pub use types::{Estimate, FixCounters, Health, ImuCounters, SampleCheck, Status, TestRatios};

/// One IMU sample: body (FLU) angular rate and specific force, taken at `t_us`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub t_us: u64,
    /// Body angular rate [rad/s].
    pub gyro: Vector3<f32>,
    /// Specific force [m/s^2] (reads `(0, 0, +g)` at rest, level).
    pub accel: Vector3<f32>,
}

/// An external position fix (motion capture, external vision, GNSS), world NWU [m], taken at
/// `t_us`, with its standard deviation per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionFix {
    pub t_us: u64,
    pub pos: Vector3<f32>,
    pub sigma: Vector3<f32>,
}

/// A velocity fix (GNSS, odometry), world NWU [m/s].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityFix {
    pub t_us: u64,
    pub vel: Vector3<f32>,
    pub sigma: Vector3<f32>,
}

/// A heading fix: yaw `psi` [rad] (paper convention, counter-clockwise from North).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawFix {
    pub t_us: u64,
    pub psi: f32,
    pub sigma: f32,
}

/// A barometric height [m] (z up, relative to where the estimator started; its offset from
/// the position source's z is estimated or removed by the filter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightFix {
    pub t_us: u64,
    pub z: f32,
    pub sigma: f32,
}

/// A magnetometer sample: body (FLU) field [gauss].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MagSample {
    pub t_us: u64,
    pub field: Vector3<f32>,
}
