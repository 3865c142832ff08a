//! Outputs: sample checks, the estimate, health and status.

use nalgebra::Vector3;

/// What became of a pushed sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleCheck {
    /// Used.
    Accepted,
    /// Used; it came more than `imu_gap_us` after the previous one (IMU only).
    AcceptedAfterGap,
    /// Used; a value was beyond the clipping limit (IMU only).
    AcceptedClipped,
    /// Queued, but the queue was full: its oldest entry was dropped (fixes only).
    AcceptedQueueFull,
    /// Refused: a NaN or infinite value.
    RefusedNonFinite,
    /// Refused: a standard deviation zero, negative or not finite.
    RefusedSigma,
    /// Refused: not after the previous sample (IMU only).
    RefusedTimeOrder,
    /// Refused: the sensor is frozen (bit-identical values repeated).
    RefusedFrozen,
    /// Refused: stamped later than the newest IMU sample (plus a slack), or before any IMU.
    RefusedFuture,
    /// Refused: older than the state history.
    RefusedTooOld,
}

impl SampleCheck {
    /// Whether the sample is used.
    pub fn accepted(&self) -> bool {
        matches!(
            self,
            SampleCheck::Accepted
                | SampleCheck::AcceptedAfterGap
                | SampleCheck::AcceptedClipped
                | SampleCheck::AcceptedQueueFull
        )
    }

    /// A short description (for a STATUSTEXT).
    pub fn text(&self) -> &'static str {
        match self {
            SampleCheck::Accepted => "sample accepted",
            SampleCheck::AcceptedAfterGap => "sample accepted after a gap",
            SampleCheck::AcceptedClipped => "sample clipped",
            SampleCheck::AcceptedQueueFull => "fix queue full, oldest dropped",
            SampleCheck::RefusedNonFinite => "sample refused: not finite",
            SampleCheck::RefusedSigma => "fix refused: bad sigma",
            SampleCheck::RefusedTimeOrder => "sample refused: time not increasing",
            SampleCheck::RefusedFrozen => "sample refused: sensor frozen",
            SampleCheck::RefusedFuture => "fix refused: stamped in the future",
            SampleCheck::RefusedTooOld => "fix refused: too old",
        }
    }
}

/// The estimate at the newest filter step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Time of the newest IMU sample integrated [us].
    pub t_us: u64,
    /// Position, world NWU [m].
    pub pos: Vector3<f32>,
    /// Velocity, world NWU [m/s].
    pub vel: Vector3<f32>,
    /// ZYX Euler angles `(phi, theta, psi)` [rad], `psi` in `(-pi, pi]`.
    pub eta: Vector3<f32>,
    /// Euler-angle rates `E(eta) omega_body` [rad/s].
    pub eta_dot: Vector3<f32>,
    /// Bias-corrected body rate [rad/s]: the mean over the last step (its delta angle over
    /// its duration, 5 samples at 500 Hz). The mean rather than the newest sample: it is
    /// what the attitude was integrated with, and averages 5 samples' noise.
    pub omega_body: Vector3<f32>,
    /// Attitude quaternion `[w, x, y, z]`, body -> world.
    pub quat: [f32; 4],
}

/// Health flags for the flight manager.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Health {
    /// Alignment done (tilt, yaw and position initialised).
    pub aligned: bool,
    /// Attitude usable: aligned and the IMU alive.
    pub attitude_valid: bool,
    /// Velocity usable: aided (position or velocity) within `no_aid_timeout_us`.
    pub velocity_valid: bool,
    /// Position usable: position fixes fused within `no_aid_timeout_us`.
    pub position_valid: bool,
    /// No position or velocity fix fused for 3 fix periods: predicting on the IMU alone.
    pub dead_reckoning: bool,
    /// No accepted IMU sample for `imu_timeout_us`.
    pub imu_lost: bool,
    /// The IMU repeats bit-identical values (refused until they change).
    pub imu_stuck: bool,
    /// No valid position fix received for `pos_source_lost_us`.
    pub position_source_lost: bool,
    /// The last accepted IMU sample came after a gap.
    pub imu_gap: bool,
}

/// The last innovation test ratios, `innov^2 / (gate^2 S)` (above 1: rejected).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TestRatios {
    pub pos_horiz: f32,
    pub pos_vert: f32,
    pub vel: f32,
    pub height: f32,
    pub yaw: f32,
    pub mag: f32,
}

/// IMU sample counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ImuCounters {
    pub accepted: u32,
    pub refused_non_finite: u32,
    pub refused_time_order: u32,
    pub refused_frozen: u32,
    pub gaps: u32,
    pub clipped: u32,
}

/// Counters of one kind of fix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct FixCounters {
    /// Passed the checks and queued.
    pub accepted: u32,
    /// Refused by the checks (not finite, bad sigma, future, too old, frozen).
    pub refused: u32,
    /// Dropped from a full queue, or too old by the time it was to be fused.
    pub dropped: u32,
    /// Fused.
    pub fused: u32,
    /// Rejected by the innovation gate.
    pub rejected: u32,
    /// Resets to this source after continuous rejection.
    pub resets: u32,
}

/// Diagnostics.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Status {
    pub test_ratio: TestRatios,
    pub imu: ImuCounters,
    pub pos: FixCounters,
    pub vel: FixCounters,
    pub yaw: FixCounters,
    pub height: FixCounters,
    pub mag: FixCounters,
    /// Recoveries from a non-finite state or covariance (last good state restored).
    pub numerical_resets: u32,
    /// Alignments done (the first one included).
    pub alignments: u32,
    /// sqrt of the covariance diagonal: position [m], velocity [m/s], attitude error
    /// (world frame) [rad].
    pub pos_sigma: Vector3<f32>,
    pub vel_sigma: Vector3<f32>,
    pub att_sigma: Vector3<f32>,
    /// Gyro bias [rad/s], accelerometer bias [m/s^2] (body).
    pub gyro_bias: Vector3<f32>,
    pub accel_bias: Vector3<f32>,
    /// Barometer offset added to the baro height [m].
    pub baro_offset: f32,
}
