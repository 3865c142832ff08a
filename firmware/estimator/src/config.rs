//! Estimator configuration: noises, gates, timeouts, initial uncertainties.

use nalgebra::Vector3;

/// Tuning of the [`crate::Estimator`]. Every field has its unit and where its default comes
/// from; PX4 names are the EKF2 parameters that play the same role.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorConfig {
    // --- IMU process noise -----------------------------------------------------------------
    /// Gyro white-noise density [rad/s/sqrt(Hz)]. ICM-42688: 0.0028 deg/s/sqrt(Hz) = 4.9e-5;
    /// default 1e-4 (2x: unmodelled vibration, integration). PX4 EKF2_GYR_NOISE (0.015 rad/s)
    /// is an rms per sample at the filter rate, not a density.
    pub gyro_noise: f32,
    /// Accelerometer white-noise density [m/s^2/sqrt(Hz)]. ICM-42688: 70 ug/sqrt(Hz) =
    /// 6.9e-4; default 2e-3 (vibration margin). PX4 EKF2_ACC_NOISE is 0.35 m/s^2 rms.
    pub accel_noise: f32,
    /// Gyro bias random walk [rad/s^2/sqrt(Hz)] (PX4 EKF2_GYR_B_NOISE 1e-3 rad/s^2; ours is
    /// a density: default 1e-4, which still learns a 1 deg/s turn-on bias in seconds).
    pub gyro_bias_rw: f32,
    /// Accelerometer bias random walk [m/s^3/sqrt(Hz)] (PX4 EKF2_ACC_B_NOISE 3e-3).
    pub accel_bias_rw: f32,
    /// Limit of the gyro bias estimate, per axis [rad/s] (PX4 clips to ~20 deg/s... we use
    /// 0.2 rad/s = 11 deg/s: well beyond the ~1 deg/s turn-on bias).
    pub gyro_bias_limit: f32,
    /// Limit of the accelerometer bias estimate, per axis [m/s^2] (PX4 EKF2_ABL_LIM 0.4).
    pub accel_bias_limit: f32,

    // --- IMU sample checks -----------------------------------------------------------------
    /// Gyro magnitude per axis counted as clipping [rad/s] (2000 deg/s range = 34.9).
    pub gyro_clip: f32,
    /// Accelerometer magnitude per axis counted as clipping [m/s^2] (16 g = 157).
    pub accel_clip: f32,
    /// This many consecutive bit-identical samples (gyro and accel) = a frozen sensor: the
    /// N-th and following are refused until the values change. Default 8 (16 ms at 500 Hz; a
    /// live ICM-42688 never repeats 6 axes of noise 8 times).
    pub imu_stuck_count: u16,
    /// An interval between accepted samples above this is accepted but flagged [us] (50 ms).
    pub imu_gap_us: u64,
    /// The longest interval integrated as one step [us] (longer gaps are integrated over
    /// this much; the estimate is flagged anyway). Default 100 ms.
    pub imu_max_dt_us: u64,
    /// No accepted IMU sample for this long: IMU lost, attitude invalid [us] (50 ms = 25
    /// samples at 500 Hz).
    pub imu_timeout_us: u64,
    /// No accepted IMU sample for this long (lost or frozen): `failsafe()` [us] (100 ms).
    pub imu_failsafe_us: u64,

    // --- Alignment -------------------------------------------------------------------------
    /// IMU averaging at rest before alignment [us] (0.5 s; PX4 tilt-aligns in ~1 s).
    pub align_us: u64,
    /// At rest: each sample's |accel| within this of g [m/s^2] (a disturbed sample restarts
    /// the average). Default 1.0.
    pub align_accel_tol: f32,
    /// At rest: each sample's |gyro| below this [rad/s] (0.1).
    pub align_gyro_max: f32,
    /// Initialise the gyro bias to the mean rate at rest (true), or to zero as PX4 does.
    pub align_gyro_bias_from_rest: bool,
    /// Gravity [m/s^2].
    pub gravity: f32,

    // --- Initial uncertainty (1 sigma) -----------------------------------------------------
    /// Roll and pitch after alignment [rad] (0.02: accel bias 0.05 m/s^2 ~ 0.3 deg).
    pub init_tilt_sigma: f32,
    /// Yaw after alignment [rad] (used when the fix's sigma is smaller; 0.1 rad).
    pub init_yaw_sigma: f32,
    /// Velocity [m/s] (PX4 EKF2 initialises 0.5 m/s).
    pub init_vel_sigma: f32,
    /// Position, floor over the aligning fix's sigma [m] (0.01).
    pub init_pos_sigma: f32,
    /// Gyro bias [rad/s] (0.02 = 1.1 deg/s: the turn-on bias; PX4 EKF2_GBIAS_INIT 0.1).
    pub init_gyro_bias_sigma: f32,
    /// Accelerometer bias [m/s^2] (0.1; PX4 EKF2_ABIAS_INIT 0.2).
    pub init_accel_bias_sigma: f32,

    // --- Innovation gates [sigma] (PX4 defaults) -------------------------------------------
    /// Position fixes (EKF2_EV_POS_GATE / EKF2_GPS_P_GATE: 5).
    pub pos_gate: f32,
    /// Velocity fixes (EKF2_GPS_V_GATE: 5).
    pub vel_gate: f32,
    /// Height fixes (EKF2_BARO_GATE: 5).
    pub height_gate: f32,
    /// Yaw fixes (EKF2_EV_ANG_GATE... heading gate EKF2_HDG_GATE: 3; mocap yaw uses 3 too).
    pub yaw_gate: f32,
    /// Magnetometer heading (EKF2_HDG_GATE: 3).
    pub mag_gate: f32,

    // --- Resets and timeouts ---------------------------------------------------------------
    /// A position source rejected by its gate continuously for this long: the position is
    /// reset to the fix [us] (PX4 EKF2_..._TOUT; 1 s).
    pub pos_reset_us: u64,
    /// Same for the velocity fixes [us] (1 s).
    pub vel_reset_us: u64,
    /// Same for yaw fixes and the magnetometer heading [us] (1 s).
    pub yaw_reset_us: u64,
    /// Same for the barometer: its offset is re-zeroed on the estimate [us] (1 s).
    pub height_reset_us: u64,
    /// No position or velocity fix fused for this long: position and velocity invalid,
    /// `failsafe()` [us] (PX4 EKF2_NOAID_TOUT: 5 s).
    pub no_aid_timeout_us: u64,
    /// Dead reckoning once no position/velocity fix has been fused for 3 fix periods (the
    /// period is measured), and at least this long [us] (30 ms).
    pub dead_reckoning_min_us: u64,
    /// No valid position fix received for this long: `position_source_lost` [us] (0.5 s).
    pub pos_source_lost_us: u64,
    /// A fix stamped up to this much after the newest IMU sample is accepted [us] (20 ms).
    pub future_slack_us: u64,

    // --- Sources ---------------------------------------------------------------------------
    /// Earth magnetic field, world NWU [gauss] (default (0.21, 0, -0.42): North and down,
    /// 63 deg inclination, no declination).
    pub mag_world_field: Vector3<f32>,
    /// Heading noise of the magnetometer [rad] (0.05; PX4 EKF2_HEAD_NOISE 0.3 is for a real
    /// vehicle's disturbed field).
    pub mag_heading_sigma: f32,
    /// Time constant of the barometer offset tracking against the position fixes' height [s]
    /// (20 s; the offset drifts slowly, the baro's short-term noise is low).
    pub baro_offset_tau_s: f32,
    /// Fuse fixes as if taken at the current step (test and comparison only; false).
    pub assume_zero_latency: bool,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            gyro_noise: 1.0e-4,
            accel_noise: 2.0e-3,
            gyro_bias_rw: 1.0e-4,
            accel_bias_rw: 1.0e-3,
            gyro_bias_limit: 0.2,
            accel_bias_limit: 1.0,
            gyro_clip: 35.0,
            accel_clip: 160.0,
            imu_stuck_count: 8,
            imu_gap_us: 50_000,
            imu_max_dt_us: 100_000,
            imu_timeout_us: 50_000,
            imu_failsafe_us: 100_000,
            align_us: 500_000,
            align_accel_tol: 1.0,
            align_gyro_max: 0.1,
            align_gyro_bias_from_rest: true,
            gravity: 9.80665,
            init_tilt_sigma: 0.02,
            init_yaw_sigma: 0.1,
            init_vel_sigma: 0.5,
            init_pos_sigma: 0.01,
            init_gyro_bias_sigma: 0.02,
            init_accel_bias_sigma: 0.1,
            pos_gate: 5.0,
            vel_gate: 5.0,
            height_gate: 5.0,
            yaw_gate: 3.0,
            mag_gate: 3.0,
            pos_reset_us: 1_000_000,
            vel_reset_us: 1_000_000,
            yaw_reset_us: 1_000_000,
            height_reset_us: 1_000_000,
            no_aid_timeout_us: 5_000_000,
            dead_reckoning_min_us: 30_000,
            pos_source_lost_us: 500_000,
            future_slack_us: 20_000,
            mag_world_field: Vector3::new(0.21, 0.0, -0.42),
            mag_heading_sigma: 0.05,
            baro_offset_tau_s: 20.0,
            assume_zero_latency: false,
        }
    }
}
