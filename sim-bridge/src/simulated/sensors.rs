//! Sensor models: what the vehicle measures of the plant's true state.
//!
//! The closed loop calls [`SensorSuite::observe`] after every plant step with the exact
//! kinematics ([`SensorTruth`]); each sensor whose sample instant has come takes a sample,
//! corrupts it (noise, bias, scale, saturation, quantisation, injected faults) and queues it
//! with its arrival time (taken + latency). [`SensorSuite::drain_arrived`] hands over what has
//! arrived, in arrival order.
//!
//! Conventions: world NWU (x North, y West, z Up), body FLU, ZYX Euler angles
//! `eta = (phi, theta, psi)`, body->world `R = Rz(psi) Ry(theta) Rx(phi)`
//! ([`smh_firmware::model::rotation`]), body rates `omega = W(eta) eta'`
//! ([`smh_firmware::model::euler_w`]). Time is `u64` microseconds, everything else `f64`.
//!
//! Determinism: every random process draws from its own `StdRng` stream derived from the
//! suite's seed, and each stream draws the same numbers whatever the faults do (a faulted
//! sample still advances its noise and bias), so a seed fixes every reading, and changing,
//! say, the mocap parameters does not change the IMU's noise sequence.
//!
//! Profiles: [`SensorProfile::mocap`] and [`SensorProfile::gps`] are the defaults; single
//! values are overridden with [`SensorProfile::set`] (`"imu.gyro_noise_density=1e-4"`) or a
//! TOML file ([`SensorProfile::from_toml_str`], samples in `tools/sensors/`).

use std::f64::consts::PI;

use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use smh_firmware::model::{euler_w, rotation, Trig};

/// Standard gravity [m/s^2] (along -z in the NWU world).
pub const GRAVITY: f64 = 9.80665;

const DEG: f64 = PI / 180.0;
/// Full scale of a signed 16-bit output: LSB = range / 32768.
const I16_FULL_SCALE: f64 = 32768.0;
/// The highest sample rate any sensor may have: the plant steps at 1 kHz, and a sensor is
/// sampled at most once per step.
pub const MAX_SENSOR_RATE_HZ: f64 = 1000.0;

// ---------------------------------------------------------------------------------------------
// Truth and readings
// ---------------------------------------------------------------------------------------------

/// Exact kinematic truth at one instant, from which sensors are synthesised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorTruth {
    pub t_us: u64,
    /// World position [m], NWU.
    pub pos: Vector3<f64>,
    /// World velocity [m/s].
    pub vel: Vector3<f64>,
    /// ZYX Euler angles `(phi, theta, psi)` [rad].
    pub eta: Vector3<f64>,
    /// Euler-angle rates [rad/s].
    pub eta_dot: Vector3<f64>,
    /// World acceleration [m/s^2] (z up, gravity NOT included: `p''`).
    pub accel: Vector3<f64>,
}

impl SensorTruth {
    /// At rest at `pos` with attitude `eta`.
    pub fn at_rest(t_us: u64, pos: Vector3<f64>, eta: Vector3<f64>) -> Self {
        SensorTruth {
            t_us,
            pos,
            vel: Vector3::zeros(),
            eta,
            eta_dot: Vector3::zeros(),
            accel: Vector3::zeros(),
        }
    }

    /// Body->world rotation `R = Rz(psi) Ry(theta) Rx(phi)`.
    pub fn rotation(&self) -> nalgebra::Matrix3<f64> {
        rotation(&Trig::new(&self.eta))
    }

    /// Body angular rate (FLU) `omega = W(eta) eta'` [rad/s]: what an ideal gyro reads.
    pub fn rate_body(&self) -> Vector3<f64> {
        euler_w(&Trig::new(&self.eta)) * self.eta_dot
    }

    /// Specific force in the body frame `R^T (p'' + g e3)` [m/s^2]: what an ideal
    /// accelerometer reads (`(0, 0, +g)` at rest and level).
    pub fn specific_force_body(&self) -> Vector3<f64> {
        self.rotation().transpose() * (self.accel + Vector3::new(0.0, 0.0, GRAVITY))
    }
}

/// One IMU sample, body FLU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuReading {
    /// When the sample was taken [us].
    pub t_us: u64,
    /// Angular rate [rad/s].
    pub gyro: Vector3<f64>,
    /// Specific force [m/s^2].
    pub accel: Vector3<f64>,
    /// The gyro [rad/s] and accelerometer [m/s^2] steps the values are whole counts of
    /// (`ImuParams::gyro_lsb`, `accel_lsb`; 0: not quantised).
    pub lsb: [f64; 2],
}

/// What reaches the vehicle, with the time the sample was TAKEN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reading {
    Imu(ImuReading),
    /// Motion capture: world NWU position [m] and yaw `psi` [rad] in `(-pi, pi]`, with the
    /// configured 1-sigma noise.
    Mocap {
        t_us: u64,
        pos: Vector3<f64>,
        yaw: f64,
        pos_sigma: f64,
        yaw_sigma: f64,
    },
    /// GNSS fix in local NWU relative to the origin [m], velocity [m/s]; the sigmas are the
    /// total 1-sigma (white plus drift) the receiver would report. The bridge converts to
    /// lat/lon for MAVLink.
    Gps {
        t_us: u64,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        h_sigma: f64,
        v_sigma: f64,
        vel_sigma: f64,
    },
    /// Barometric height above the origin [m].
    Baro {
        t_us: u64,
        height: f64,
        sigma: f64,
    },
    /// Magnetic field, body FLU [gauss].
    Mag {
        t_us: u64,
        field: Vector3<f64>,
    },
}

impl Reading {
    /// When the sample was taken [us].
    pub fn t_us(&self) -> u64 {
        match *self {
            Reading::Imu(r) => r.t_us,
            Reading::Mocap { t_us, .. }
            | Reading::Gps { t_us, .. }
            | Reading::Baro { t_us, .. }
            | Reading::Mag { t_us, .. } => t_us,
        }
    }

    /// Mocap or GPS: the readings the position faults act on.
    pub fn is_position(&self) -> bool {
        matches!(self, Reading::Mocap { .. } | Reading::Gps { .. })
    }
}

// ---------------------------------------------------------------------------------------------
// Parameters
// ---------------------------------------------------------------------------------------------

/// IMU (gyro + accelerometer) error model. Defaults: TDK InvenSense ICM-42688-P
/// (datasheet DS-000347), the IMU of current Pixhawk-class and Betaflight boards.
///
/// Per axis and per sample: `measured = quantise(clamp((1 + scale) true + bias + noise,
/// +-range), lsb)`, `noise ~ N(0, density sqrt(rate))`, `bias = turn_on + random walk`,
/// `walk += N(0, random_walk sqrt(dt))`; `turn_on ~ N(0, bias_turn_on)` and
/// `scale ~ N(0, scale_error)` are drawn once from the seed.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuParams {
    /// Sample rate [Hz]. Default 500 Hz: 5 whole samples per 10 ms controller tick and one on
    /// every 2nd 1 kHz plant step, so no sample falls between plant steps. (PX4's SITL sends
    /// the IMU at 250 Hz; real FC IMUs run at 1-8 kHz, then are filtered and decimated.)
    pub rate_hz: f64,
    /// Gyro white noise density [rad/s/sqrt(Hz)]. Default 0.0028 deg/s/sqrt(Hz) (ICM-42688-P
    /// datasheet, "rate noise spectral density").
    pub gyro_noise_density: f64,
    /// Gyro turn-on bias, 1-sigma per axis [rad/s]. Default 0.5 deg/s (ICM-42688-P "initial
    /// ZRO tolerance" +-0.5 deg/s, taken as 1-sigma: conservative). A fixed bias replaces it
    /// through [`FaultSchedule::gyro_bias_override`] (`faults.gyro_bias=x,y,z`).
    pub gyro_bias_turn_on: f64,
    /// Gyro bias random walk [rad/s^2/sqrt(Hz)]. Default 3.9e-5: the rotors_simulator /
    /// PX4 sitl_gazebo IMU plugin default (3.8785e-5, ADIS16448-derived), the top of the
    /// 1e-5..4e-5 range usual for MEMS parts (PX4 EKF2_GYR_B_NOISE = 1e-3 is a filter
    /// tuning, much larger on purpose).
    pub gyro_bias_random_walk: f64,
    /// Gyro scale-factor error, 1-sigma per axis (fraction). Default 0.005 (ICM-42688-P
    /// sensitivity scale factor tolerance +-0.5 %).
    pub gyro_scale_error: f64,
    /// Gyro saturation [rad/s]. Default 2000 deg/s (ICM-42688-P largest FSR, what PX4 uses).
    pub gyro_range: f64,
    /// Gyro quantisation step [rad/s] (0 = none). Default range / 32768 (16-bit output):
    /// 0.061 deg/s = 1.065e-3 rad/s.
    pub gyro_lsb: f64,
    /// Accelerometer white noise density [m/s^2/sqrt(Hz)]. Default 70 ug/sqrt(Hz)
    /// (ICM-42688-P datasheet) = 6.86e-4 m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Accelerometer turn-on bias, 1-sigma per axis [m/s^2]. Default 0.05 m/s^2 (~5 mg): the
    /// datasheet's zero-g offset is +-20 mg uncalibrated, but the offsets are calibrated at
    /// setup (PX4 accelerometer calibration), so a residual of ~5 mg is simulated.
    pub accel_bias_turn_on: f64,
    /// Accelerometer bias random walk [m/s^3/sqrt(Hz)]. Default 2e-4 (Kalibr's IMU noise
    /// model example value for an ADIS16448-class MEMS IMU).
    pub accel_bias_random_walk: f64,
    /// Accelerometer scale-factor error, 1-sigma per axis (fraction). Default 0.005
    /// (ICM-42688-P sensitivity tolerance +-0.5 %).
    pub accel_scale_error: f64,
    /// Accelerometer saturation [m/s^2]. Default 16 g (ICM-42688-P largest FSR).
    pub accel_range: f64,
    /// Accelerometer quantisation step [m/s^2] (0 = none). Default range / 32768 (16-bit):
    /// 0.488 mg = 4.79e-3 m/s^2.
    pub accel_lsb: f64,
}

impl Default for ImuParams {
    fn default() -> Self {
        let gyro_range = 2000.0 * DEG;
        let accel_range = 16.0 * GRAVITY;
        ImuParams {
            rate_hz: 500.0,
            gyro_noise_density: 0.0028 * DEG,
            gyro_bias_turn_on: 0.5 * DEG,
            gyro_bias_random_walk: 3.9e-5,
            gyro_scale_error: 0.005,
            gyro_range,
            gyro_lsb: gyro_range / I16_FULL_SCALE,
            accel_noise_density: 70e-6 * GRAVITY,
            accel_bias_turn_on: 0.05,
            accel_bias_random_walk: 2e-4,
            accel_scale_error: 0.005,
            accel_range,
            accel_lsb: accel_range / I16_FULL_SCALE,
        }
    }
}

impl ImuParams {
    /// White-noise standard deviation of one gyro sample [rad/s]: `density sqrt(rate)`.
    pub fn gyro_sigma(&self) -> f64 {
        self.gyro_noise_density * self.rate_hz.sqrt()
    }
    /// White-noise standard deviation of one accelerometer sample [m/s^2].
    pub fn accel_sigma(&self) -> f64 {
        self.accel_noise_density * self.rate_hz.sqrt()
    }
}

/// Motion capture (Vicon / OptiTrack class, streamed over Wi-Fi / MAVLink).
#[derive(Clone, Debug, PartialEq)]
pub struct MocapParams {
    /// [Hz]. Default 100 Hz (typical streaming rate; cameras run 100-360 Hz).
    pub rate_hz: f64,
    /// Position white noise, 1-sigma per axis [m]. Default 1 mm (Vicon/OptiTrack typical).
    pub pos_noise_m: f64,
    /// Yaw white noise, 1-sigma [rad]. Default 0.5 deg.
    pub yaw_noise_rad: f64,
    /// Capture-to-vehicle latency [us]. Default 8 ms (camera exposure + processing + radio).
    pub latency_us: u64,
    /// Random dropouts (occlusion, radio loss): mean number started per second (Poisson).
    /// Default 0.02 /s (one every ~50 s): on, but rare; reproducible from the seed.
    pub dropout_rate_per_s: f64,
    /// Mean dropout length [s] (exponential). Default 0.2 s.
    pub dropout_mean_s: f64,
}

impl Default for MocapParams {
    fn default() -> Self {
        MocapParams {
            rate_hz: 100.0,
            pos_noise_m: 0.001,
            yaw_noise_rad: 0.5 * DEG,
            latency_us: 8_000,
            dropout_rate_per_s: 0.02,
            dropout_mean_s: 0.2,
        }
    }
}

/// GNSS receiver (u-blox M8/M9 class), in local NWU metres.
///
/// Position error = white noise + a first-order Gauss-Markov drift per axis (started from
/// its stationary distribution, `e <- a e + sqrt(1 - a^2) sigma N`, `a = exp(-dt / tau)`):
/// the slow wander that dominates a real receiver's error.
#[derive(Clone, Debug, PartialEq)]
pub struct GpsParams {
    /// [Hz]. Default 10 Hz (u-blox M8/M9 navigation rate with GPS+GLONASS/Galileo).
    pub rate_hz: f64,
    /// Horizontal white noise, 1-sigma per axis [m]. Default 0.5 m.
    pub h_noise_m: f64,
    /// Vertical white noise, 1-sigma [m]. Default 0.8 m.
    pub v_noise_m: f64,
    /// Velocity white noise, 1-sigma per axis [m/s]. Default 0.1 m/s (u-blox velocity
    /// accuracy 0.05-0.1 m/s).
    pub vel_noise_m_s: f64,
    /// [us]. Default 100 ms (PX4's EKF2_GPS_DELAY default is 110 ms).
    pub latency_us: u64,
    /// Horizontal Gauss-Markov drift, stationary 1-sigma per axis [m]. Default 0.3 m.
    pub h_drift_m: f64,
    /// Vertical Gauss-Markov drift, stationary 1-sigma [m]. Default 0.5 m (vertical error is
    /// ~1.5-2x the horizontal for GNSS).
    pub v_drift_m: f64,
    /// Drift correlation time [s]. Default 100 s.
    pub drift_tau_s: f64,
}

impl Default for GpsParams {
    fn default() -> Self {
        GpsParams {
            rate_hz: 10.0,
            h_noise_m: 0.5,
            v_noise_m: 0.8,
            vel_noise_m_s: 0.1,
            latency_us: 100_000,
            h_drift_m: 0.3,
            v_drift_m: 0.5,
            drift_tau_s: 100.0,
        }
    }
}

/// Barometer (MS5611 / BMP388 class) as a height above the origin.
#[derive(Clone, Debug, PartialEq)]
pub struct BaroParams {
    /// [Hz]. Default 50 Hz (PX4 runs the MS5611 at ~50-100 Hz per sensor).
    pub rate_hz: f64,
    /// White noise, 1-sigma [m]. Default 0.1 m (MS5611 RMS noise at OSR 4096 ~ 0.012 mbar
    /// ~ 0.1 m).
    pub noise_m: f64,
    /// Offset random walk [m/sqrt(s)] (weather, temperature). Default 0.01 m/sqrt(s)
    /// (~0.8 m per hour, 1-sigma). The offset starts at 0 (the vehicle zeroes it at boot).
    pub drift_m_per_sqrt_s: f64,
    /// [us]. Default 0.
    pub latency_us: u64,
}

impl Default for BaroParams {
    fn default() -> Self {
        BaroParams {
            rate_hz: 50.0,
            noise_m: 0.1,
            drift_m_per_sqrt_s: 0.01,
            latency_us: 0,
        }
    }
}

/// Magnetometer (IST8310 / RM3100 class).
#[derive(Clone, Debug, PartialEq)]
pub struct MagParams {
    /// [Hz]. Default 50 Hz.
    pub rate_hz: f64,
    /// White noise, 1-sigma per axis [gauss]. Default 0.005 gauss (IST8310 ~3 mG RMS at
    /// its faster output rates; RM3100 is far better).
    pub noise_gauss: f64,
    /// Earth field in the world NWU frame [gauss]. Default (0.21, 0.0, -0.42): ~0.47 G at a
    /// ~63 deg inclination, mid-northern latitudes (Europe), declination neglected.
    pub field_world: Vector3<f64>,
    /// [us]. Default 0.
    pub latency_us: u64,
}

impl Default for MagParams {
    fn default() -> Self {
        MagParams {
            rate_hz: 50.0,
            noise_gauss: 0.005,
            field_world: Vector3::new(0.21, 0.0, -0.42),
            latency_us: 0,
        }
    }
}

/// Where the vehicle's position comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum PositionProfile {
    /// Indoors: motion capture gives position and yaw.
    Mocap(MocapParams),
    /// Outdoors: GNSS position/velocity, barometric height, magnetometer for heading.
    Gps {
        gps: GpsParams,
        baro: BaroParams,
        mag: MagParams,
    },
}

impl PositionProfile {
    /// `"mocap"` or `"gps"`.
    pub fn name(&self) -> &'static str {
        match self {
            PositionProfile::Mocap(_) => "mocap",
            PositionProfile::Gps { .. } => "gps",
        }
    }
}

/// Injected faults, for tests and reports. Times are simulation microseconds from the
/// flight's t = 0 (the `set`/TOML keys take seconds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSchedule {
    /// `[start, end)` windows in which no position reading (mocap or GPS) is taken; baro and
    /// mag continue. Key `faults.dropout=START_S:DURATION_S` (appends).
    pub position_dropouts: Vec<(u64, u64)>,
    /// No position reading is taken at or after this instant. Key `faults.position_lost=T_S`.
    pub position_lost_from_us: Option<u64>,
    /// The first position reading taken at or after `at` gets `offset` [m] added (to the
    /// position only). Key `faults.outlier=T_S:X,Y,Z` (appends).
    pub position_outliers: Vec<(u64, Vector3<f64>)>,
    /// The first IMU sample at or after each instant has every component NaN. Key
    /// `faults.imu_nan=T_S[,T_S...]` (appends).
    pub imu_nan_at_us: Vec<u64>,
    /// `[start, end)`: every IMU reading taken inside repeats bit-identically the values of
    /// the last reading before `start` (its `t_us` still advances, as a stuck sensor behind
    /// a live driver). Key `faults.imu_frozen=START_S:DURATION_S`.
    pub imu_frozen: Option<(u64, u64)>,
    /// No IMU reading is taken at or after this instant. Key `faults.imu_lost=T_S`.
    pub imu_lost_from_us: Option<u64>,
    /// Replaces the random gyro turn-on bias [rad/s]. Key `faults.gyro_bias=X,Y,Z`.
    pub gyro_bias_override: Option<Vector3<f64>>,
    /// Replaces the random accelerometer turn-on bias [m/s^2]. Key `faults.accel_bias=X,Y,Z`.
    pub accel_bias_override: Option<Vector3<f64>>,
}

impl FaultSchedule {
    /// The same faults `offset_us` later (a runner whose flight starts after an alignment).
    pub fn shifted(&self, offset_us: u64) -> FaultSchedule {
        let w = |(a, b): &(u64, u64)| (a + offset_us, b + offset_us);
        FaultSchedule {
            position_dropouts: self.position_dropouts.iter().map(w).collect(),
            position_lost_from_us: self.position_lost_from_us.map(|t| t + offset_us),
            position_outliers: self
                .position_outliers
                .iter()
                .map(|(t, o)| (t + offset_us, *o))
                .collect(),
            imu_nan_at_us: self.imu_nan_at_us.iter().map(|t| t + offset_us).collect(),
            imu_frozen: self.imu_frozen.as_ref().map(w),
            imu_lost_from_us: self.imu_lost_from_us.map(|t| t + offset_us),
            gyro_bias_override: self.gyro_bias_override,
            accel_bias_override: self.accel_bias_override,
        }
    }

    /// True when nothing is injected.
    pub fn is_empty(&self) -> bool {
        *self == FaultSchedule::default()
    }
}

/// The complete sensor configuration of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorProfile {
    pub imu: ImuParams,
    pub position: PositionProfile,
    pub faults: FaultSchedule,
}

impl Default for SensorProfile {
    fn default() -> Self {
        SensorProfile::mocap()
    }
}

/// Every key [`SensorProfile::set`] accepts, by section (the `faults` keys are listed in
/// [`FaultSchedule`]).
pub const PARAM_KEYS: &[(&str, &[&str])] = &[
    (
        "imu",
        &[
            "rate_hz",
            "gyro_noise_density",
            "gyro_bias_turn_on",
            "gyro_bias_random_walk",
            "gyro_scale_error",
            "gyro_range",
            "gyro_lsb",
            "accel_noise_density",
            "accel_bias_turn_on",
            "accel_bias_random_walk",
            "accel_scale_error",
            "accel_range",
            "accel_lsb",
        ],
    ),
    (
        "mocap",
        &[
            "rate_hz",
            "pos_noise_m",
            "yaw_noise_rad",
            "latency_us",
            "dropout_rate_per_s",
            "dropout_mean_s",
        ],
    ),
    (
        "gps",
        &[
            "rate_hz",
            "h_noise_m",
            "v_noise_m",
            "vel_noise_m_s",
            "latency_us",
            "h_drift_m",
            "v_drift_m",
            "drift_tau_s",
        ],
    ),
    (
        "baro",
        &["rate_hz", "noise_m", "drift_m_per_sqrt_s", "latency_us"],
    ),
    (
        "mag",
        &["rate_hz", "noise_gauss", "field_world", "latency_us"],
    ),
];

/// The `faults.*` keys.
pub const FAULT_KEYS: &[&str] = &[
    "dropout",
    "position_lost",
    "outlier",
    "imu_nan",
    "imu_frozen",
    "imu_lost",
    "gyro_bias",
    "accel_bias",
    "clear",
];

enum Slot<'a> {
    F(&'a mut f64),
    U(&'a mut u64),
    V(&'a mut Vector3<f64>),
}

impl SensorProfile {
    /// Indoor profile: ICM-42688-P IMU at 500 Hz and motion capture, no faults.
    pub fn mocap() -> Self {
        SensorProfile {
            imu: ImuParams::default(),
            position: PositionProfile::Mocap(MocapParams::default()),
            faults: FaultSchedule::default(),
        }
    }

    /// Outdoor profile: ICM-42688-P IMU at 500 Hz, GNSS, barometer and magnetometer.
    pub fn gps() -> Self {
        SensorProfile {
            imu: ImuParams::default(),
            position: PositionProfile::Gps {
                gps: GpsParams::default(),
                baro: BaroParams::default(),
                mag: MagParams::default(),
            },
            faults: FaultSchedule::default(),
        }
    }

    /// A base profile by name: `"mocap"` or `"gps"`.
    pub fn base(name: &str) -> Result<Self, String> {
        match name.trim() {
            "mocap" => Ok(SensorProfile::mocap()),
            "gps" => Ok(SensorProfile::gps()),
            other => Err(format!(
                "unknown sensor profile base {other:?} (expected \"mocap\" or \"gps\")"
            )),
        }
    }

    fn slot(&mut self, section: &str, name: &str) -> Result<Slot<'_>, String> {
        let key = format!("{section}.{name}");
        let unknown = || {
            let list = PARAM_KEYS
                .iter()
                .find(|(s, _)| *s == section)
                .map(|(_, k)| k.join(", "))
                .unwrap_or_default();
            format!("unknown sensor key {key:?} (the {section} keys are: {list})")
        };
        let wrong_base = |have: &str| {
            format!("sensor key {key:?} does not apply: the profile's position source is {have}, not {section}")
        };
        let have = self.position.name();
        Ok(match section {
            "imu" => {
                let p = &mut self.imu;
                Slot::F(match name {
                    "rate_hz" => &mut p.rate_hz,
                    "gyro_noise_density" => &mut p.gyro_noise_density,
                    "gyro_bias_turn_on" => &mut p.gyro_bias_turn_on,
                    "gyro_bias_random_walk" => &mut p.gyro_bias_random_walk,
                    "gyro_scale_error" => &mut p.gyro_scale_error,
                    "gyro_range" => &mut p.gyro_range,
                    "gyro_lsb" => &mut p.gyro_lsb,
                    "accel_noise_density" => &mut p.accel_noise_density,
                    "accel_bias_turn_on" => &mut p.accel_bias_turn_on,
                    "accel_bias_random_walk" => &mut p.accel_bias_random_walk,
                    "accel_scale_error" => &mut p.accel_scale_error,
                    "accel_range" => &mut p.accel_range,
                    "accel_lsb" => &mut p.accel_lsb,
                    _ => return Err(unknown()),
                })
            }
            "mocap" => {
                if !PARAM_KEYS[1].1.contains(&name) {
                    return Err(unknown());
                }
                let PositionProfile::Mocap(p) = &mut self.position else {
                    return Err(wrong_base(have));
                };
                match name {
                    "rate_hz" => Slot::F(&mut p.rate_hz),
                    "pos_noise_m" => Slot::F(&mut p.pos_noise_m),
                    "yaw_noise_rad" => Slot::F(&mut p.yaw_noise_rad),
                    "latency_us" => Slot::U(&mut p.latency_us),
                    "dropout_rate_per_s" => Slot::F(&mut p.dropout_rate_per_s),
                    "dropout_mean_s" => Slot::F(&mut p.dropout_mean_s),
                    _ => return Err(unknown()),
                }
            }
            "gps" | "baro" | "mag" => {
                let idx = match section {
                    "gps" => 2,
                    "baro" => 3,
                    _ => 4,
                };
                if !PARAM_KEYS[idx].1.contains(&name) {
                    return Err(unknown());
                }
                let PositionProfile::Gps { gps, baro, mag } = &mut self.position else {
                    return Err(wrong_base(have));
                };
                match (section, name) {
                    ("gps", "rate_hz") => Slot::F(&mut gps.rate_hz),
                    ("gps", "h_noise_m") => Slot::F(&mut gps.h_noise_m),
                    ("gps", "v_noise_m") => Slot::F(&mut gps.v_noise_m),
                    ("gps", "vel_noise_m_s") => Slot::F(&mut gps.vel_noise_m_s),
                    ("gps", "latency_us") => Slot::U(&mut gps.latency_us),
                    ("gps", "h_drift_m") => Slot::F(&mut gps.h_drift_m),
                    ("gps", "v_drift_m") => Slot::F(&mut gps.v_drift_m),
                    ("gps", "drift_tau_s") => Slot::F(&mut gps.drift_tau_s),
                    ("baro", "rate_hz") => Slot::F(&mut baro.rate_hz),
                    ("baro", "noise_m") => Slot::F(&mut baro.noise_m),
                    ("baro", "drift_m_per_sqrt_s") => Slot::F(&mut baro.drift_m_per_sqrt_s),
                    ("baro", "latency_us") => Slot::U(&mut baro.latency_us),
                    ("mag", "rate_hz") => Slot::F(&mut mag.rate_hz),
                    ("mag", "noise_gauss") => Slot::F(&mut mag.noise_gauss),
                    ("mag", "field_world") => Slot::V(&mut mag.field_world),
                    ("mag", "latency_us") => Slot::U(&mut mag.latency_us),
                    _ => return Err(unknown()),
                }
            }
            _ => {
                return Err(format!(
                    "unknown sensor key {key:?} (sections: imu, mocap, gps, baro, mag, faults)"
                ))
            }
        })
    }

    /// Applies one `key=value` override, e.g. `imu.gyro_noise_density=1e-4`,
    /// `mocap.latency_us=20000`, `gps.h_noise_m=1.5`, `baro.noise_m=0.2`,
    /// `mag.field_world=0.2,0,-0.4`, `faults.dropout=12:1.5` (start and duration in seconds).
    /// Keys: [`PARAM_KEYS`], [`FAULT_KEYS`]; `faults.clear=true` removes every fault.
    /// The whole profile is validated afterwards; on any error the profile is unchanged and
    /// the message names the key and the value.
    pub fn set(&mut self, key_value: &str) -> Result<(), String> {
        let (key, value) = key_value
            .split_once('=')
            .ok_or_else(|| format!("sensor override {key_value:?} is not of the form key=value"))?;
        let (key, value) = (key.trim(), value.trim());
        let mut next = self.clone();
        next.set_unchecked(key, value)?;
        next.validate()
            .map_err(|e| format!("sensor override {key}={value}: {e}"))?;
        *self = next;
        Ok(())
    }

    fn set_unchecked(&mut self, key: &str, value: &str) -> Result<(), String> {
        let (section, name) = key.split_once('.').ok_or_else(|| {
            format!("sensor key {key:?} has no section (expected e.g. imu.rate_hz)")
        })?;
        let bad = |what: &str| format!("sensor key {key}: bad value {value:?} ({what})");
        if section == "faults" {
            let f = &mut self.faults;
            match name {
                "dropout" => {
                    let (s, d) = parse_window(value).map_err(|e| bad(&e))?;
                    f.position_dropouts.push((s, s.saturating_add(d)));
                }
                "position_lost" => {
                    f.position_lost_from_us = Some(parse_time(value).map_err(|e| bad(&e))?)
                }
                "outlier" => {
                    let (t, v) = value
                        .split_once(':')
                        .ok_or_else(|| bad("expected T_S:X,Y,Z"))?;
                    let t = parse_time(t).map_err(|e| bad(&e))?;
                    let v = parse_vec3(v).map_err(|e| bad(&e))?;
                    f.position_outliers.push((t, v));
                }
                "imu_nan" => {
                    for t in value.split(',') {
                        f.imu_nan_at_us.push(parse_time(t).map_err(|e| bad(&e))?);
                    }
                }
                "imu_frozen" => {
                    let (s, d) = parse_window(value).map_err(|e| bad(&e))?;
                    f.imu_frozen = Some((s, s.saturating_add(d)));
                }
                "imu_lost" => f.imu_lost_from_us = Some(parse_time(value).map_err(|e| bad(&e))?),
                "gyro_bias" => f.gyro_bias_override = Some(parse_vec3(value).map_err(|e| bad(&e))?),
                "accel_bias" => {
                    f.accel_bias_override = Some(parse_vec3(value).map_err(|e| bad(&e))?)
                }
                "clear" => match value {
                    "true" => *f = FaultSchedule::default(),
                    "false" => {}
                    _ => return Err(bad("expected true or false")),
                },
                _ => {
                    return Err(format!(
                        "unknown sensor key {key:?} (the faults keys are: {})",
                        FAULT_KEYS.join(", ")
                    ))
                }
            }
            return Ok(());
        }
        match self.slot(section, name)? {
            Slot::F(x) => *x = parse_f64(value).map_err(|e| bad(&e))?,
            Slot::U(x) => {
                *x = value
                    .parse::<u64>()
                    .map_err(|_| bad("expected a whole number of microseconds >= 0"))?
            }
            Slot::V(x) => *x = parse_vec3(value).map_err(|e| bad(&e))?,
        }
        Ok(())
    }

    /// A TOML profile: `base = "mocap" | "gps"` (default `"mocap"`) at the top, then tables
    /// named like the `set` sections with the same keys, e.g.
    /// ```toml
    /// base = "gps"
    /// [imu]
    /// gyro_noise_density = 1e-4
    /// [mag]
    /// field_world = [0.2, 0.0, -0.4]
    /// [faults]
    /// dropout = ["10:2", "30:0.5"]
    /// imu_nan = [5.0, 6.0]
    /// ```
    /// Numbers and arrays of numbers (vectors, time lists) are given as TOML values; the
    /// `faults` windows and outliers as the same strings `set` takes (an array of strings
    /// appends each). Unknown tables or keys are an error naming them.
    pub fn from_toml_str(s: &str) -> Result<Self, String> {
        let doc: toml_edit::DocumentMut = s
            .parse()
            .map_err(|e| format!("sensor profile: TOML syntax error: {e}"))?;
        let root = doc.as_table();
        let mut profile = match root.get("base") {
            None => SensorProfile::mocap(),
            Some(item) => {
                let name = item.as_value().and_then(|v| v.as_str()).ok_or_else(|| {
                    "sensor profile: `base` must be a string, \"mocap\" or \"gps\"".to_string()
                })?;
                SensorProfile::base(name).map_err(|e| format!("sensor profile: {e}"))?
            }
        };
        for (section, item) in root.iter() {
            if section == "base" {
                continue;
            }
            if !matches!(section, "imu" | "mocap" | "gps" | "baro" | "mag" | "faults") {
                return Err(format!(
                    "sensor profile: unknown key or table {section:?} (expected base, imu, mocap, gps, baro, mag, faults)"
                ));
            }
            let table = item
                .as_table_like()
                .ok_or_else(|| format!("sensor profile: {section:?} must be a table"))?;
            for (name, item) in table.iter() {
                let key = format!("{section}.{name}");
                let value = item
                    .as_value()
                    .ok_or_else(|| format!("sensor profile: {key} must be a value, not a table"))?;
                for v in toml_value_strings(&key, value)? {
                    profile
                        .set_unchecked(&key, &v)
                        .map_err(|e| format!("sensor profile: {e}"))?;
                }
            }
        }
        profile
            .validate()
            .map_err(|e| format!("sensor profile: {e}"))?;
        Ok(profile)
    }

    /// The profile as a TOML document that [`SensorProfile::from_toml_str`] reads back to
    /// the same profile (for reports and logs).
    pub fn to_toml_string(&self) -> String {
        let mut out = format!("base = \"{}\"\n", self.position.name());
        let mut copy = self.clone();
        for (section, keys) in PARAM_KEYS {
            let mut body = String::new();
            for name in *keys {
                let Ok(slot) = copy.slot(section, name) else {
                    break;
                };
                let v = match slot {
                    Slot::F(x) => fmt_f64(*x),
                    Slot::U(x) => x.to_string(),
                    Slot::V(x) => fmt_vec3(x),
                };
                body.push_str(&format!("{name} = {v}\n"));
            }
            if !body.is_empty() {
                out.push_str(&format!("\n[{section}]\n{body}"));
            }
        }
        let f = &self.faults;
        if !f.is_empty() {
            let s = |us: u64| fmt_f64(us as f64 / 1e6);
            let mut body = String::new();
            if !f.position_dropouts.is_empty() {
                let list: Vec<String> = f
                    .position_dropouts
                    .iter()
                    .map(|&(a, b)| format!("\"{}:{}\"", s(a), s(b.saturating_sub(a))))
                    .collect();
                body.push_str(&format!("dropout = [{}]\n", list.join(", ")));
            }
            if let Some(t) = f.position_lost_from_us {
                body.push_str(&format!("position_lost = {}\n", s(t)));
            }
            if !f.position_outliers.is_empty() {
                let list: Vec<String> = f
                    .position_outliers
                    .iter()
                    .map(|(t, v)| {
                        format!(
                            "\"{}:{},{},{}\"",
                            s(*t),
                            fmt_f64(v.x),
                            fmt_f64(v.y),
                            fmt_f64(v.z)
                        )
                    })
                    .collect();
                body.push_str(&format!("outlier = [{}]\n", list.join(", ")));
            }
            if !f.imu_nan_at_us.is_empty() {
                let list: Vec<String> = f.imu_nan_at_us.iter().map(|&t| s(t)).collect();
                body.push_str(&format!("imu_nan = [{}]\n", list.join(", ")));
            }
            if let Some((a, b)) = f.imu_frozen {
                body.push_str(&format!(
                    "imu_frozen = \"{}:{}\"\n",
                    s(a),
                    s(b.saturating_sub(a))
                ));
            }
            if let Some(t) = f.imu_lost_from_us {
                body.push_str(&format!("imu_lost = {}\n", s(t)));
            }
            if let Some(v) = &f.gyro_bias_override {
                body.push_str(&format!("gyro_bias = {}\n", fmt_vec3(v)));
            }
            if let Some(v) = &f.accel_bias_override {
                body.push_str(&format!("accel_bias = {}\n", fmt_vec3(v)));
            }
            out.push_str(&format!("\n[faults]\n{body}"));
        }
        out
    }

    /// Checks every value; the message names the offending key and value.
    pub fn validate(&self) -> Result<(), String> {
        self.imu.validate()?;
        self.position.validate()?;
        self.faults.validate()
    }
}

impl ImuParams {
    /// The checks of [`SensorProfile::validate`] on the IMU; the error names the key.
    fn validate(&self) -> Result<(), String> {
        let i = self;
        let rate = i.rate_hz;
        if !(rate.is_finite() && (250.0..=1000.0).contains(&rate)) {
            return Err(format!("imu.rate_hz = {rate}: must be in 250..=1000 Hz"));
        }
        let period = 1e6 / rate;
        if (period - period.round()).abs() > 1e-6 {
            return Err(format!(
                "imu.rate_hz = {rate}: the period 1e6/rate = {period} us is not a whole number of microseconds"
            ));
        }
        for (name, v) in [
            ("imu.gyro_noise_density", i.gyro_noise_density),
            ("imu.gyro_bias_turn_on", i.gyro_bias_turn_on),
            ("imu.gyro_bias_random_walk", i.gyro_bias_random_walk),
            ("imu.gyro_scale_error", i.gyro_scale_error),
            ("imu.gyro_lsb", i.gyro_lsb),
            ("imu.accel_noise_density", i.accel_noise_density),
            ("imu.accel_bias_turn_on", i.accel_bias_turn_on),
            ("imu.accel_bias_random_walk", i.accel_bias_random_walk),
            ("imu.accel_scale_error", i.accel_scale_error),
            ("imu.accel_lsb", i.accel_lsb),
        ] {
            non_negative(name, v)?;
        }
        for (name, v) in [
            ("imu.gyro_scale_error", i.gyro_scale_error),
            ("imu.accel_scale_error", i.accel_scale_error),
        ] {
            if v > 0.2 {
                return Err(format!(
                    "{name} = {v}: a 1-sigma scale error above 0.2 (20 %) is not a sensor"
                ));
            }
        }
        for (name, v) in [
            ("imu.gyro_range", i.gyro_range),
            ("imu.accel_range", i.accel_range),
        ] {
            positive(name, v)?;
        }
        for (name, lsb, range) in [
            ("imu.gyro_lsb", i.gyro_lsb, i.gyro_range),
            ("imu.accel_lsb", i.accel_lsb, i.accel_range),
        ] {
            if lsb > range {
                return Err(format!("{name} = {lsb}: larger than the range {range}"));
            }
        }
        Ok(())
    }
}

impl PositionProfile {
    /// The checks of [`SensorProfile::validate`] on the position sensors.
    fn validate(&self) -> Result<(), String> {
        match self {
            PositionProfile::Mocap(m) => {
                sensor_rate("mocap.rate_hz", m.rate_hz)?;
                non_negative("mocap.pos_noise_m", m.pos_noise_m)?;
                non_negative("mocap.yaw_noise_rad", m.yaw_noise_rad)?;
                latency("mocap.latency_us", m.latency_us)?;
                non_negative("mocap.dropout_rate_per_s", m.dropout_rate_per_s)?;
                non_negative("mocap.dropout_mean_s", m.dropout_mean_s)?;
                if m.dropout_rate_per_s > 0.0 && m.dropout_mean_s <= 0.0 {
                    return Err(format!(
                        "mocap.dropout_mean_s = {}: must be > 0 when mocap.dropout_rate_per_s > 0",
                        m.dropout_mean_s
                    ));
                }
            }
            PositionProfile::Gps { gps, baro, mag } => {
                sensor_rate("gps.rate_hz", gps.rate_hz)?;
                non_negative("gps.h_noise_m", gps.h_noise_m)?;
                non_negative("gps.v_noise_m", gps.v_noise_m)?;
                non_negative("gps.vel_noise_m_s", gps.vel_noise_m_s)?;
                latency("gps.latency_us", gps.latency_us)?;
                non_negative("gps.h_drift_m", gps.h_drift_m)?;
                non_negative("gps.v_drift_m", gps.v_drift_m)?;
                positive("gps.drift_tau_s", gps.drift_tau_s)?;
                sensor_rate("baro.rate_hz", baro.rate_hz)?;
                non_negative("baro.noise_m", baro.noise_m)?;
                non_negative("baro.drift_m_per_sqrt_s", baro.drift_m_per_sqrt_s)?;
                latency("baro.latency_us", baro.latency_us)?;
                sensor_rate("mag.rate_hz", mag.rate_hz)?;
                non_negative("mag.noise_gauss", mag.noise_gauss)?;
                latency("mag.latency_us", mag.latency_us)?;
                if !mag.field_world.iter().all(|x| x.is_finite()) {
                    return Err(format!(
                        "mag.field_world = {}: must be finite",
                        fmt_vec3(&mag.field_world)
                    ));
                }
            }
        }
        Ok(())
    }
}

impl FaultSchedule {
    /// The checks of [`SensorProfile::validate`] on the fault schedule.
    fn validate(&self) -> Result<(), String> {
        let f = self;
        for &(a, b) in f.position_dropouts.iter().chain(f.imu_frozen.iter()) {
            if b < a {
                return Err(format!(
                    "faults: window [{a}, {b}) us ends before it starts"
                ));
            }
        }
        for (t, v) in &f.position_outliers {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(format!(
                    "faults.outlier at {t} us: offset {} must be finite",
                    fmt_vec3(v)
                ));
            }
        }
        for (name, v) in [
            ("faults.gyro_bias", &f.gyro_bias_override),
            ("faults.accel_bias", &f.accel_bias_override),
        ] {
            if let Some(v) = v {
                if !v.iter().all(|x| x.is_finite()) {
                    return Err(format!("{name} = {}: must be finite", fmt_vec3(v)));
                }
            }
        }
        Ok(())
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be finite and >= 0"))
    }
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be finite and > 0"))
    }
}

fn sensor_rate(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= MAX_SENSOR_RATE_HZ {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be > 0 and <= {MAX_SENSOR_RATE_HZ} Hz (one sample per plant step at most)"))
    }
}

fn latency(name: &str, v: u64) -> Result<(), String> {
    if v <= 10_000_000 {
        Ok(())
    } else {
        Err(format!(
            "{name} = {v}: a latency above 10 s is not a sensor"
        ))
    }
}

fn parse_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| "expected a number".to_string())?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err("must be finite".into())
    }
}

fn parse_vec3(s: &str) -> Result<Vector3<f64>, String> {
    let s = s.trim().trim_start_matches('[').trim_end_matches(']');
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err("expected three comma-separated numbers X,Y,Z".into());
    }
    let mut v = Vector3::zeros();
    for (k, p) in parts.iter().enumerate() {
        v[k] = parse_f64(p).map_err(|e| format!("component {}: {e}", k + 1))?;
    }
    Ok(v)
}

/// Seconds (>= 0) to microseconds.
fn parse_time(s: &str) -> Result<u64, String> {
    let v = parse_f64(s).map_err(|e| format!("time in seconds: {e}"))?;
    if !(0.0..=1e9).contains(&v) {
        return Err("time in seconds must be in 0..=1e9".into());
    }
    Ok((v * 1e6).round() as u64)
}

/// `START_S:DURATION_S` to `(start_us, duration_us)`.
fn parse_window(s: &str) -> Result<(u64, u64), String> {
    let (a, b) = s.split_once(':').ok_or("expected START_S:DURATION_S")?;
    Ok((parse_time(a)?, parse_time(b)?))
}

fn fmt_f64(x: f64) -> String {
    // `{:?}` is the shortest representation that reads back exactly, always with a `.` or an
    // exponent (so TOML reads a float).
    format!("{x:?}")
}

fn fmt_vec3(v: &Vector3<f64>) -> String {
    format!("[{}, {}, {}]", fmt_f64(v.x), fmt_f64(v.y), fmt_f64(v.z))
}

/// The `set` value string(s) of one TOML value: numbers and booleans as text, a string as
/// is, an array of numbers comma-joined, an array of strings one value each.
fn toml_value_strings(key: &str, v: &toml_edit::Value) -> Result<Vec<String>, String> {
    use toml_edit::Value as V;
    let scalar = |v: &V| -> Option<String> {
        match v {
            V::Integer(i) => Some(i.value().to_string()),
            V::Float(f) => Some(fmt_f64(*f.value())),
            V::Boolean(b) => Some(b.value().to_string()),
            _ => None,
        }
    };
    match v {
        V::String(s) => Ok(vec![s.value().clone()]),
        V::Array(a) => {
            if a.iter().all(|x| x.is_str()) {
                Ok(a.iter()
                    .map(|x| x.as_str().unwrap_or_default().to_string())
                    .collect())
            } else {
                let parts: Option<Vec<String>> = a.iter().map(scalar).collect();
                parts.map(|p| vec![p.join(",")]).ok_or_else(|| {
                    format!(
                        "sensor profile: {key}: an array must hold only numbers or only strings"
                    )
                })
            }
        }
        other => scalar(other).map(|s| vec![s]).ok_or_else(|| {
            format!(
                "sensor profile: {key}: unsupported TOML value type {}",
                other.type_name()
            )
        }),
    }
}

// ---------------------------------------------------------------------------------------------
// The suite
// ---------------------------------------------------------------------------------------------

/// Sample instants `ceil(k * 1e6 / rate)` us; the first taken is the first at or after the
/// first `observe` call, then one per `observe` call whose time reaches the next instant.
#[derive(Clone, Debug)]
struct Schedule {
    period_us: f64,
    k: u64,
    started: bool,
}

impl Schedule {
    fn new(rate_hz: f64) -> Self {
        Schedule {
            period_us: 1e6 / rate_hz,
            k: 0,
            started: false,
        }
    }
    fn due(&self, k: u64) -> u64 {
        // The small guard keeps exact multiples (k * 2000.0) from rounding up.
        (k as f64 * self.period_us - 1e-6).ceil().max(0.0) as u64
    }
    /// True when a sample is due at `t`; advances past `t`.
    fn poll(&mut self, t: u64) -> bool {
        if !self.started {
            self.started = true;
            self.k = (t as f64 / self.period_us).floor() as u64;
            while self.due(self.k) < t {
                self.k += 1;
            }
        }
        if self.due(self.k) > t {
            return false;
        }
        while self.due(self.k) <= t {
            self.k += 1;
        }
        true
    }
}

/// Independent stream `n` of the seed.
fn stream(seed: u64, n: u64) -> StdRng {
    StdRng::seed_from_u64(seed ^ n.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn gauss(rng: &mut StdRng, sigma: f64) -> f64 {
    let z: f64 = rng.sample(StandardNormal);
    z * sigma
}

fn gauss3(rng: &mut StdRng, sigma: f64) -> Vector3<f64> {
    let x = gauss(rng, sigma);
    let y = gauss(rng, sigma);
    let z = gauss(rng, sigma);
    Vector3::new(x, y, z)
}

/// Exponentially distributed duration [us] with the given mean [s].
fn exp_us(rng: &mut StdRng, mean_s: f64) -> u64 {
    let u: f64 = rng.random(); // [0, 1)
    let s = -(1.0 - u).ln() * mean_s;
    (s * 1e6).round().min(u64::MAX as f64 / 2.0) as u64
}

fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w - 2.0 * PI
    } else {
        w
    }
}

fn corrupt(v: f64, scale: f64, bias: f64, noise: f64, range: f64, lsb: f64) -> f64 {
    let x = ((1.0 + scale) * v + bias + noise).clamp(-range, range);
    if lsb > 0.0 {
        (x / lsb).round() * lsb
    } else {
        x
    }
}

#[derive(Clone, Debug)]
struct ImuState {
    schedule: Schedule,
    rng: StdRng,
    gyro_turn_on: Vector3<f64>,
    accel_turn_on: Vector3<f64>,
    gyro_walk: Vector3<f64>,
    accel_walk: Vector3<f64>,
    gyro_scale: Vector3<f64>,
    accel_scale: Vector3<f64>,
    /// Values of the last reading emitted outside a frozen window.
    last: Option<(Vector3<f64>, Vector3<f64>)>,
    nan_next: usize,
}

/// Random mocap dropouts as an alternating renewal process: gaps ~ Exp(1 / rate), lengths
/// ~ Exp(mean).
#[derive(Clone, Debug)]
struct RandomDropouts {
    rng: StdRng,
    rate_per_s: f64,
    mean_s: f64,
    start: u64,
    end: u64,
}

impl RandomDropouts {
    fn new(mut rng: StdRng, rate_per_s: f64, mean_s: f64) -> Self {
        if rate_per_s <= 0.0 {
            return RandomDropouts {
                rng,
                rate_per_s,
                mean_s,
                start: u64::MAX,
                end: u64::MAX,
            };
        }
        let start = exp_us(&mut rng, 1.0 / rate_per_s);
        let end = start.saturating_add(exp_us(&mut rng, mean_s));
        RandomDropouts {
            rng,
            rate_per_s,
            mean_s,
            start,
            end,
        }
    }
    fn active(&mut self, t: u64) -> bool {
        loop {
            if t < self.start {
                return false;
            }
            if t < self.end {
                return true;
            }
            self.start = self
                .end
                .saturating_add(exp_us(&mut self.rng, 1.0 / self.rate_per_s).max(1));
            self.end = self
                .start
                .saturating_add(exp_us(&mut self.rng, self.mean_s));
        }
    }
}

/// One suite holds one of these: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum PositionState {
    Mocap {
        schedule: Schedule,
        rng: StdRng,
        dropouts: RandomDropouts,
    },
    Gps {
        gps_schedule: Schedule,
        gps_rng: StdRng,
        drift: Vector3<f64>,
        baro_schedule: Schedule,
        baro_rng: StdRng,
        baro_offset: f64,
        mag_schedule: Schedule,
        mag_rng: StdRng,
    },
}

/// All the vehicle's sensors, fed with the plant's truth.
#[derive(Clone, Debug)]
pub struct SensorSuite {
    profile: SensorProfile,
    imu_period_us: u64,
    imu: ImuState,
    position: PositionState,
    outliers: Vec<(u64, Vector3<f64>)>,
    outlier_next: usize,
    nan_at: Vec<u64>,
    last_t: Option<u64>,
    /// `(arrival_us, sequence, reading)`, sorted by `(arrival, sequence)`.
    queue: Vec<(u64, u64, Reading)>,
    seq: u64,
}

impl SensorSuite {
    /// The suite for `profile` (which must pass [`SensorProfile::validate`]; an invalid one
    /// panics), every random draw fixed by `seed`.
    pub fn new(profile: &SensorProfile, seed: u64) -> Self {
        if let Err(e) = profile.validate() {
            panic!("invalid sensor profile: {e}");
        }
        let p = &profile.imu;
        let mut rng = stream(seed, 0);
        // Drawn in a fixed order, whether overridden or not, so the streams stay aligned.
        let gyro_turn_on = gauss3(&mut rng, p.gyro_bias_turn_on);
        let accel_turn_on = gauss3(&mut rng, p.accel_bias_turn_on);
        let gyro_scale = gauss3(&mut rng, p.gyro_scale_error);
        let accel_scale = gauss3(&mut rng, p.accel_scale_error);
        let f = &profile.faults;
        let imu = ImuState {
            schedule: Schedule::new(p.rate_hz),
            rng,
            gyro_turn_on: f.gyro_bias_override.unwrap_or(gyro_turn_on),
            accel_turn_on: f.accel_bias_override.unwrap_or(accel_turn_on),
            gyro_walk: Vector3::zeros(),
            accel_walk: Vector3::zeros(),
            gyro_scale,
            accel_scale,
            last: None,
            nan_next: 0,
        };
        let position = match &profile.position {
            PositionProfile::Mocap(m) => PositionState::Mocap {
                schedule: Schedule::new(m.rate_hz),
                rng: stream(seed, 1),
                dropouts: RandomDropouts::new(
                    stream(seed, 2),
                    m.dropout_rate_per_s,
                    m.dropout_mean_s,
                ),
            },
            PositionProfile::Gps { gps, baro, mag } => {
                let mut gps_rng = stream(seed, 3);
                let drift = Vector3::new(
                    gauss(&mut gps_rng, gps.h_drift_m),
                    gauss(&mut gps_rng, gps.h_drift_m),
                    gauss(&mut gps_rng, gps.v_drift_m),
                );
                PositionState::Gps {
                    gps_schedule: Schedule::new(gps.rate_hz),
                    gps_rng,
                    drift,
                    baro_schedule: Schedule::new(baro.rate_hz),
                    baro_rng: stream(seed, 4),
                    baro_offset: 0.0,
                    mag_schedule: Schedule::new(mag.rate_hz),
                    mag_rng: stream(seed, 5),
                }
            }
        };
        let mut outliers = f.position_outliers.clone();
        outliers.sort_by_key(|o| o.0);
        let mut nan_at = f.imu_nan_at_us.clone();
        nan_at.sort_unstable();
        SensorSuite {
            profile: profile.clone(),
            imu_period_us: (1e6 / p.rate_hz).round() as u64,
            imu,
            position,
            outliers,
            outlier_next: 0,
            nan_at,
            last_t: None,
            queue: Vec::new(),
            seq: 0,
        }
    }

    /// IMU sample period [us] (2000 at the default 500 Hz).
    pub fn imu_period_us(&self) -> u64 {
        self.imu_period_us
    }

    pub fn profile(&self) -> &SensorProfile {
        &self.profile
    }

    /// The gyro bias now (turn-on + random walk) [rad/s]: the truth an estimator's bias
    /// estimate is compared with.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.imu.gyro_turn_on + self.imu.gyro_walk
    }

    /// The accelerometer bias now [m/s^2].
    pub fn accel_bias(&self) -> Vector3<f64> {
        self.imu.accel_turn_on + self.imu.accel_walk
    }

    /// The per-axis scale-factor errors `(gyro, accel)` drawn at construction.
    pub fn scale_errors(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.imu.gyro_scale, self.imu.accel_scale)
    }

    /// Readings queued and not yet arrived.
    pub fn pending(&self) -> usize {
        self.queue.len()
    }

    fn push(&mut self, arrival: u64, reading: Reading) {
        let at = self.queue.partition_point(|e| e.0 <= arrival);
        self.queue.insert(at, (arrival, self.seq, reading));
        self.seq += 1;
    }

    /// Called by the closed loop after every plant step with the truth at the new time.
    /// Every sensor whose next sample instant is at or before `truth.t_us` takes one sample,
    /// stamped `truth.t_us` (the IMU's period is a multiple of the 1 ms plant step, so its
    /// samples fall exactly on steps; a slower sensor whose period is not is sampled at the
    /// first step at or after its due instant). The first call only starts the schedules: a
    /// sensor samples then only if `t_us` is one of its instants. Calls with a time not after
    /// the previous one are ignored. At most one sample per sensor per call: with calls
    /// coarser than a sensor's period, the extra instants are skipped.
    pub fn observe(&mut self, truth: &SensorTruth) {
        let t = truth.t_us;
        if let Some(last) = self.last_t {
            if t <= last {
                return;
            }
        }
        self.last_t = Some(t);
        if self.imu.schedule.poll(t) {
            if let Some(r) = self.sample_imu(truth) {
                self.push(t, Reading::Imu(r));
            }
        }
        let position = match &self.profile.position {
            PositionProfile::Mocap(m) => self.sample_mocap(truth, m.clone()),
            PositionProfile::Gps { gps, baro, mag } => {
                let (gps, baro, mag) = (gps.clone(), baro.clone(), mag.clone());
                self.sample_gps(truth, &gps, &baro, &mag)
            }
        };
        for (arrival, r) in position {
            self.push(arrival, r);
        }
    }

    fn sample_imu(&mut self, truth: &SensorTruth) -> Option<ImuReading> {
        let t = truth.t_us;
        let p = &self.profile.imu;
        let f = &self.profile.faults;
        let s = &mut self.imu;
        let dt = 1.0 / p.rate_hz;
        let gyro_noise = gauss3(&mut s.rng, p.gyro_sigma());
        let accel_noise = gauss3(&mut s.rng, p.accel_sigma());
        let omega = truth.rate_body();
        let force = truth.specific_force_body();
        let gb = s.gyro_turn_on + s.gyro_walk;
        let ab = s.accel_turn_on + s.accel_walk;
        let mut gyro = Vector3::zeros();
        let mut accel = Vector3::zeros();
        for k in 0..3 {
            gyro[k] = corrupt(
                omega[k],
                s.gyro_scale[k],
                gb[k],
                gyro_noise[k],
                p.gyro_range,
                p.gyro_lsb,
            );
            accel[k] = corrupt(
                force[k],
                s.accel_scale[k],
                ab[k],
                accel_noise[k],
                p.accel_range,
                p.accel_lsb,
            );
        }
        // The bias walks after the sample (it was constant over the interval just measured).
        s.gyro_walk += gauss3(&mut s.rng, p.gyro_bias_random_walk * dt.sqrt());
        s.accel_walk += gauss3(&mut s.rng, p.accel_bias_random_walk * dt.sqrt());

        let mut nan = false;
        while s.nan_next < self.nan_at.len() && self.nan_at[s.nan_next] <= t {
            s.nan_next += 1;
            nan = true;
        }
        if f.imu_lost_from_us.is_some_and(|lost| t >= lost) {
            return None;
        }
        if let Some((a, b)) = f.imu_frozen {
            if t >= a && t < b {
                let (g, acc) = *s.last.get_or_insert((gyro, accel));
                return Some(ImuReading {
                    t_us: t,
                    gyro: g,
                    accel: acc,
                    lsb: [p.gyro_lsb, p.accel_lsb],
                });
            }
        }
        if nan {
            gyro = Vector3::repeat(f64::NAN);
            accel = Vector3::repeat(f64::NAN);
        }
        s.last = Some((gyro, accel));
        Some(ImuReading {
            t_us: t,
            gyro,
            accel,
            lsb: [p.gyro_lsb, p.accel_lsb],
        })
    }

    /// Whether the position faults let a position reading be taken at `t`.
    fn position_allowed(&self, t: u64) -> bool {
        let f = &self.profile.faults;
        !(f.position_lost_from_us.is_some_and(|lost| t >= lost)
            || f.position_dropouts.iter().any(|&(a, b)| t >= a && t < b))
    }

    /// The sum of the outlier offsets due at `t` (consumed).
    fn take_outliers(&mut self, t: u64) -> Vector3<f64> {
        let mut off = Vector3::zeros();
        while self.outlier_next < self.outliers.len() && self.outliers[self.outlier_next].0 <= t {
            off += self.outliers[self.outlier_next].1;
            self.outlier_next += 1;
        }
        off
    }

    fn sample_mocap(&mut self, truth: &SensorTruth, m: MocapParams) -> Vec<(u64, Reading)> {
        let t = truth.t_us;
        let PositionState::Mocap {
            schedule,
            rng,
            dropouts,
        } = &mut self.position
        else {
            return Vec::new();
        };
        if !schedule.poll(t) {
            return Vec::new();
        }
        let noise = gauss3(rng, m.pos_noise_m);
        let yaw_noise = gauss(rng, m.yaw_noise_rad);
        let random_drop = dropouts.active(t);
        if random_drop || !self.position_allowed(t) {
            return Vec::new();
        }
        let pos = truth.pos + noise + self.take_outliers(t);
        let reading = Reading::Mocap {
            t_us: t,
            pos,
            yaw: wrap_pi(truth.eta.z + yaw_noise),
            pos_sigma: m.pos_noise_m,
            yaw_sigma: m.yaw_noise_rad,
        };
        vec![(t.saturating_add(m.latency_us), reading)]
    }

    fn sample_gps(
        &mut self,
        truth: &SensorTruth,
        gp: &GpsParams,
        bp: &BaroParams,
        mp: &MagParams,
    ) -> Vec<(u64, Reading)> {
        let t = truth.t_us;
        let mut out = Vec::new();
        let allowed = self.position_allowed(t);
        let PositionState::Gps {
            gps_schedule,
            gps_rng,
            drift,
            baro_schedule,
            baro_rng,
            baro_offset,
            mag_schedule,
            mag_rng,
        } = &mut self.position
        else {
            return out;
        };
        let mut gps_fix = None;
        if gps_schedule.poll(t) {
            let noise = Vector3::new(
                gauss(gps_rng, gp.h_noise_m),
                gauss(gps_rng, gp.h_noise_m),
                gauss(gps_rng, gp.v_noise_m),
            );
            let vel_noise = gauss3(gps_rng, gp.vel_noise_m_s);
            let pos = truth.pos + *drift + noise;
            // Gauss-Markov step to the next sample.
            let a = (-(1.0 / gp.rate_hz) / gp.drift_tau_s).exp();
            let c = (1.0 - a * a).max(0.0).sqrt();
            let w = Vector3::new(
                gauss(gps_rng, gp.h_drift_m),
                gauss(gps_rng, gp.h_drift_m),
                gauss(gps_rng, gp.v_drift_m),
            );
            *drift = *drift * a + w * c;
            if allowed {
                gps_fix = Some((pos, truth.vel + vel_noise));
            }
        }
        if baro_schedule.poll(t) {
            let noise = gauss(baro_rng, bp.noise_m);
            let height = truth.pos.z + *baro_offset + noise;
            *baro_offset += gauss(baro_rng, bp.drift_m_per_sqrt_s * (1.0 / bp.rate_hz).sqrt());
            out.push((
                t.saturating_add(bp.latency_us),
                Reading::Baro {
                    t_us: t,
                    height,
                    sigma: bp.noise_m,
                },
            ));
        }
        if mag_schedule.poll(t) {
            let noise = gauss3(mag_rng, mp.noise_gauss);
            let field = truth.rotation().transpose() * mp.field_world + noise;
            out.push((
                t.saturating_add(mp.latency_us),
                Reading::Mag { t_us: t, field },
            ));
        }
        if let Some((pos, vel)) = gps_fix {
            let pos = pos + self.take_outliers(t);
            out.push((
                t.saturating_add(gp.latency_us),
                Reading::Gps {
                    t_us: t,
                    pos,
                    vel,
                    h_sigma: gp.h_noise_m.hypot(gp.h_drift_m),
                    v_sigma: gp.v_noise_m.hypot(gp.v_drift_m),
                    vel_sigma: gp.vel_noise_m_s,
                },
            ));
        }
        out
    }

    /// Moves the readings whose arrival time is `<= now_us` into `out`, in arrival order
    /// (ties in the order they were taken). IMU readings have zero latency.
    pub fn drain_arrived(&mut self, now_us: u64, out: &mut Vec<Reading>) {
        let n = self.queue.partition_point(|e| e.0 <= now_us);
        out.extend(self.queue.drain(..n).map(|e| e.2));
    }
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    const STEP: u64 = 1000;

    fn level(t_us: u64) -> SensorTruth {
        SensorTruth::at_rest(t_us, Vector3::new(1.0, 2.0, 3.0), Vector3::zeros())
    }

    /// Runs `seconds` of 1 kHz steps (t = 1 ms .. seconds), draining at every step; returns
    /// `(arrival time, reading)`.
    fn run(
        profile: &SensorProfile,
        seed: u64,
        seconds: f64,
        truth: impl Fn(u64) -> SensorTruth,
    ) -> Vec<(u64, Reading)> {
        let mut s = SensorSuite::new(profile, seed);
        let mut out = Vec::new();
        let mut buf = Vec::new();
        let n = (seconds * 1000.0).round() as u64;
        for k in 1..=n {
            let t = k * STEP;
            s.observe(&truth(t));
            s.drain_arrived(t, &mut buf);
            out.extend(buf.drain(..).map(|r| (t, r)));
        }
        out
    }

    fn imus(rs: &[(u64, Reading)]) -> Vec<ImuReading> {
        rs.iter()
            .filter_map(|(_, r)| {
                if let Reading::Imu(i) = r {
                    Some(*i)
                } else {
                    None
                }
            })
            .collect()
    }

    fn mean_std(xs: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
        let n = xs.clone().count() as f64;
        let m = xs.clone().sum::<f64>() / n;
        let v = xs.map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, v.sqrt())
    }

    fn with(base: SensorProfile, sets: &[&str]) -> SensorProfile {
        let mut p = base;
        for s in sets {
            p.set(s).unwrap();
        }
        p
    }

    #[test]
    fn sensors_defaults_are_valid_and_documented_values() {
        SensorProfile::mocap().validate().unwrap();
        SensorProfile::gps().validate().unwrap();
        let i = ImuParams::default();
        assert!((i.gyro_lsb - 1.0653e-3).abs() < 1e-6);
        assert!((i.accel_lsb - 4.788e-3).abs() < 1e-6);
        assert!((i.gyro_sigma() - 1.0928e-3).abs() < 1e-6);
        assert_eq!(
            SensorSuite::new(&SensorProfile::mocap(), 0).imu_period_us(),
            2000
        );
    }

    #[test]
    fn sensors_deterministic_by_seed() {
        for base in [SensorProfile::mocap(), SensorProfile::gps()] {
            let a = run(&base, 7, 2.0, level);
            let b = run(&base, 7, 2.0, level);
            let c = run(&base, 8, 2.0, level);
            assert!(!a.is_empty());
            assert_eq!(a, b);
            assert_ne!(a, c);
        }
    }

    #[test]
    fn sensors_streams_are_independent() {
        // Changing the mocap parameters does not change the IMU's noise sequence.
        let a = run(&SensorProfile::mocap(), 3, 1.0, level);
        let b = run(
            &with(
                SensorProfile::mocap(),
                &["mocap.pos_noise_m=0.05", "mocap.rate_hz=50"],
            ),
            3,
            1.0,
            level,
        );
        assert_eq!(imus(&a), imus(&b));
    }

    #[test]
    fn sensors_at_rest_means_and_noise() {
        let p = with(
            SensorProfile::mocap(),
            &["imu.gyro_lsb=0", "imu.accel_lsb=0"],
        );
        let suite = SensorSuite::new(&p, 11);
        let b0 = suite.gyro_bias();
        let a0 = suite.accel_bias();
        let (_, ascale) = suite.scale_errors();
        let rs = imus(&run(&p, 11, 10.0, level));
        assert_eq!(rs.len(), 5000);
        let gs = p.imu.gyro_sigma();
        let as_ = p.imu.accel_sigma();
        for k in 0..3 {
            let (gm, gsd) = mean_std(rs.iter().map(|r| r.gyro[k]));
            let (am, asd) = mean_std(rs.iter().map(|r| r.accel[k]));
            // Means: the turn-on bias (the walk moves it by ~1e-4 rad/s in 10 s).
            assert!(
                (gm - b0[k]).abs() < 3e-4,
                "gyro mean {gm} vs bias {}",
                b0[k]
            );
            let expect_a = if k == 2 {
                (1.0 + ascale[k]) * GRAVITY
            } else {
                0.0
            } + a0[k];
            assert!(
                (am - expect_a).abs() < 5e-3,
                "accel mean {am} vs {expect_a}"
            );
            // Coarse: within the bias and scale tolerance of (0, 0, g).
            let ideal = if k == 2 { GRAVITY } else { 0.0 };
            assert!((am - ideal).abs() < 4.0 * 0.05 + 4.0 * 0.005 * GRAVITY);
            // White noise: density * sqrt(rate) within 10 %.
            assert!((gsd / gs - 1.0).abs() < 0.1, "gyro sd {gsd} vs {gs}");
            assert!((asd / as_ - 1.0).abs() < 0.1, "accel sd {asd} vs {as_}");
        }
        // Bias override.
        let p = with(p, &["faults.gyro_bias=0.01,-0.02,0.03"]);
        let rs = imus(&run(&p, 11, 2.0, level));
        let (gm, _) = mean_std(rs.iter().map(|r| r.gyro[1]));
        assert!((gm + 0.02).abs() < 3e-4);
    }

    #[test]
    fn sensors_saturation_and_quantisation() {
        let p = SensorProfile::mocap();
        let range = p.imu.gyro_range;
        let spin = |t: u64| SensorTruth {
            eta_dot: Vector3::new(0.0, 0.0, 50.0),
            // Attitude held level so the 200 m/s^2 stays on the body x axis.
            accel: Vector3::new(200.0, 0.0, 0.0),
            ..level(t)
        };
        let rs = imus(&run(&p, 1, 0.2, spin));
        for r in &rs {
            assert_eq!(r.gyro.z, range, "clipped at the range");
            assert_eq!(r.accel.x, p.imu.accel_range);
            for k in 0..3 {
                let q = r.gyro[k] / p.imu.gyro_lsb;
                assert!(
                    (q - q.round()).abs() < 1e-9,
                    "gyro is a multiple of the LSB"
                );
                let q = r.accel[k] / p.imu.accel_lsb;
                assert!(
                    (q - q.round()).abs() < 1e-9,
                    "accel is a multiple of the LSB"
                );
            }
        }
    }

    #[test]
    fn sensors_rates_and_latency() {
        let p = with(SensorProfile::mocap(), &["mocap.dropout_rate_per_s=0"]);
        let rs = run(&p, 5, 1.0, level);
        assert_eq!(imus(&rs).len(), 500);
        let mocap: Vec<_> = rs
            .iter()
            .filter(|(_, r)| matches!(r, Reading::Mocap { .. }))
            .collect();
        // Taken at 10, 20, ... 1000 ms; those taken after 992 ms arrive after the run.
        assert_eq!(mocap.len(), 99);
        for (arrived, r) in &mocap {
            assert_eq!(
                *arrived,
                r.t_us() + 8000,
                "mocap arrives latency_us after it was taken"
            );
            assert_eq!(r.t_us() % 10_000, 0);
        }
        for (arrived, r) in &rs {
            if let Reading::Imu(i) = r {
                assert_eq!(*arrived, i.t_us);
                assert_eq!(i.t_us % 2000, 0);
            }
        }
        // Arrival order.
        assert!(rs.windows(2).all(|w| w[0].0 <= w[1].0));

        let g = run(&SensorProfile::gps(), 5, 2.0, level);
        let count = |f: fn(&Reading) -> bool| g.iter().filter(|(_, r)| f(r)).count();
        assert_eq!(count(|r| matches!(r, Reading::Gps { .. })), 19); // 0.1..2.0 s taken, 1.9 s+0.1 s not yet arrived
        assert_eq!(count(|r| matches!(r, Reading::Baro { .. })), 100);
        assert_eq!(count(|r| matches!(r, Reading::Mag { .. })), 100);
        for (arrived, r) in &g {
            if let Reading::Gps { t_us, .. } = r {
                assert_eq!(*arrived, t_us + 100_000);
            }
        }
    }

    #[test]
    fn sensors_non_multiple_period_samples_at_next_step() {
        let p = with(
            SensorProfile::mocap(),
            &[
                "mocap.rate_hz=120",
                "mocap.dropout_rate_per_s=0",
                "mocap.latency_us=0",
            ],
        );
        let rs = run(&p, 5, 1.0, level);
        let ts: Vec<u64> = rs
            .iter()
            .filter(|(_, r)| r.is_position())
            .map(|(_, r)| r.t_us())
            .collect();
        assert_eq!(ts.len(), 120);
        assert_eq!(&ts[..3], &[9000, 17000, 25000]); // due 8333.3, 16666.7, 25000
    }

    #[test]
    fn sensors_mocap_values() {
        let p = with(SensorProfile::mocap(), &["mocap.dropout_rate_per_s=0"]);
        let truth =
            |t| SensorTruth::at_rest(t, Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 3.1));
        for (_, r) in run(&p, 9, 2.0, truth) {
            if let Reading::Mocap {
                pos,
                yaw,
                pos_sigma,
                ..
            } = r
            {
                assert!((pos - Vector3::new(1.0, 2.0, 3.0)).norm() < 0.01);
                assert!(yaw > -PI && yaw <= PI);
                assert!(wrap_pi(yaw - 3.1).abs() < 0.05);
                assert_eq!(pos_sigma, 0.001);
            }
        }
    }

    #[test]
    fn sensors_position_dropouts_lost_and_outliers() {
        for base in [SensorProfile::mocap(), SensorProfile::gps()] {
            let mut sets = vec![
                "faults.dropout=0.3:0.2",
                "faults.position_lost=1.5",
                "faults.outlier=0.75:10,0,0",
            ];
            if matches!(base.position, PositionProfile::Mocap(_)) {
                sets.push("mocap.dropout_rate_per_s=0");
            }
            let p = with(base, &sets);
            let rs = run(&p, 2, 2.5, level);
            let pos: Vec<(u64, Vector3<f64>)> = rs
                .iter()
                .filter_map(|(_, r)| match r {
                    Reading::Mocap { t_us, pos, .. } | Reading::Gps { t_us, pos, .. } => {
                        Some((*t_us, *pos))
                    }
                    _ => None,
                })
                .collect();
            assert!(!pos.is_empty());
            assert!(
                pos.iter().all(|(t, _)| !(300_000..500_000).contains(t)),
                "none inside the dropout"
            );
            assert!(pos.iter().all(|(t, _)| *t < 1_500_000), "none after lost");
            assert!(
                pos.iter().any(|(t, _)| *t < 300_000) && pos.iter().any(|(t, _)| *t >= 500_000)
            );
            let big: Vec<_> = pos.iter().filter(|(_, p)| p.x > 6.0).collect();
            assert_eq!(big.len(), 1, "one outlier");
            assert!(big[0].0 >= 750_000);
            // Baro and mag continue.
            if matches!(p.position, PositionProfile::Gps { .. }) {
                assert!(rs
                    .iter()
                    .any(|(_, r)| matches!(r, Reading::Baro { t_us, .. } if *t_us > 2_000_000)));
            }
        }
    }

    #[test]
    fn sensors_random_dropouts_reproducible() {
        let p = with(
            SensorProfile::mocap(),
            &["mocap.dropout_rate_per_s=1", "mocap.dropout_mean_s=0.2"],
        );
        let count = |seed| {
            run(&p, seed, 20.0, level)
                .iter()
                .filter(|(_, r)| r.is_position())
                .count()
        };
        let n = count(4);
        assert_eq!(n, count(4));
        // ~1 dropout/s of ~0.2 s out of 1.2 s cycles: ~1/6 lost.
        assert!(n > 1300 && n < 1900, "{n}");
    }

    #[test]
    fn sensors_imu_faults() {
        let p = with(
            SensorProfile::mocap(),
            &[
                "faults.imu_nan=0.1001,0.2",
                "faults.imu_frozen=0.5:0.1",
                "faults.imu_lost=0.9",
            ],
        );
        let rs = imus(&run(&p, 3, 1.0, level));
        let nan: Vec<u64> = rs
            .iter()
            .filter(|r| r.gyro.x.is_nan())
            .map(|r| r.t_us)
            .collect();
        assert_eq!(nan, vec![102_000, 200_000]);
        for r in rs.iter().filter(|r| r.gyro.x.is_nan()) {
            assert!(r.gyro.iter().chain(r.accel.iter()).all(|x| x.is_nan()));
        }
        let before = rs.iter().rfind(|r| r.t_us < 500_000).unwrap();
        let frozen: Vec<_> = rs
            .iter()
            .filter(|r| (500_000..600_000).contains(&r.t_us))
            .collect();
        assert_eq!(frozen.len(), 50);
        for r in &frozen {
            assert_eq!(r.gyro.map(f64::to_bits), before.gyro.map(f64::to_bits));
            assert_eq!(r.accel.map(f64::to_bits), before.accel.map(f64::to_bits));
        }
        let after = rs.iter().find(|r| r.t_us == 600_000).unwrap();
        assert_ne!(after.gyro, before.gyro);
        assert_eq!(rs.last().unwrap().t_us, 898_000, "lost from 0.9 s");
    }

    #[test]
    fn sensors_spinning_body_reads_yaw_rate() {
        let p = with(SensorProfile::mocap(), &["faults.gyro_bias=0,0,0"]);
        let r = 1.0;
        let spin = |t: u64| SensorTruth {
            eta: Vector3::new(0.0, 0.0, wrap_pi(r * t as f64 * 1e-6)),
            eta_dot: Vector3::new(0.0, 0.0, r),
            ..level(t)
        };
        let rs = imus(&run(&p, 6, 2.0, spin));
        let (m, _) = mean_std(rs.iter().map(|x| x.gyro.z));
        let scale = SensorSuite::new(&p, 6).scale_errors().0.z;
        assert!((m - (1.0 + scale) * r).abs() < 1e-3, "{m}");
        assert!((m - r).abs() < 0.03);
        // Accelerometer unaffected by yaw at rest: (0, 0, g).
        let (az, _) = mean_std(rs.iter().map(|x| x.accel.z));
        assert!((az - GRAVITY).abs() < 0.3);
    }

    #[test]
    fn sensors_truth_kinematics() {
        let mut t = level(0);
        t.accel = Vector3::new(1.0, 0.0, 0.0);
        assert!((t.specific_force_body() - Vector3::new(1.0, 0.0, GRAVITY)).norm() < 1e-12);
        // Yawed 90 deg (body x to the West): North acceleration is to the body's right (-y).
        t.eta = Vector3::new(0.0, 0.0, PI / 2.0);
        assert!((t.specific_force_body() - Vector3::new(0.0, -1.0, GRAVITY)).norm() < 1e-12);
        // Rolled: gravity seen in the body y-z plane.
        let phi: f64 = 0.3;
        let mut t = level(0);
        t.eta = Vector3::new(phi, 0.0, 0.0);
        let f = t.specific_force_body();
        assert!((f - Vector3::new(0.0, GRAVITY * phi.sin(), GRAVITY * phi.cos())).norm() < 1e-12);
        // Body rates: yaw rate while rolled.
        t.eta_dot = Vector3::new(0.0, 0.0, 2.0);
        let w = t.rate_body();
        assert!((w - Vector3::new(0.0, 2.0 * phi.sin(), 2.0 * phi.cos())).norm() < 1e-12);
        // Mag at level: the world field.
        let g = run(&SensorProfile::gps(), 1, 0.5, level);
        let mags: Vec<Vector3<f64>> = g
            .iter()
            .filter_map(|(_, r)| {
                if let Reading::Mag { field, .. } = r {
                    Some(*field)
                } else {
                    None
                }
            })
            .collect();
        let m = mags.iter().sum::<Vector3<f64>>() / mags.len() as f64;
        assert!((m - Vector3::new(0.21, 0.0, -0.42)).norm() < 0.01);
    }

    #[test]
    fn sensors_set_parses_and_refuses() {
        let mut p = SensorProfile::mocap();
        p.set("imu.gyro_noise_density=1e-4").unwrap();
        assert_eq!(p.imu.gyro_noise_density, 1e-4);
        p.set(" mocap.latency_us = 20000 ").unwrap();
        assert!(matches!(&p.position, PositionProfile::Mocap(m) if m.latency_us == 20000));
        p.set("faults.dropout=12:1.5").unwrap();
        p.set("faults.dropout=20:1").unwrap();
        assert_eq!(
            p.faults.position_dropouts,
            vec![(12_000_000, 13_500_000), (20_000_000, 21_000_000)]
        );
        p.set("faults.gyro_bias=0.01,0,-0.01").unwrap();
        assert_eq!(
            p.faults.gyro_bias_override,
            Some(Vector3::new(0.01, 0.0, -0.01))
        );
        p.set("faults.clear=true").unwrap();
        assert!(p.faults.is_empty());

        let before = p.clone();
        let err = |p: &mut SensorProfile, kv: &str, needle: &str| {
            let e = p.set(kv).unwrap_err();
            assert!(e.contains(needle), "{kv}: {e}");
        };
        err(&mut p, "imu.gyro_nosie_density=1", "imu.gyro_nosie_density");
        err(&mut p, "imu.gyro_noise_density=abc", "\"abc\"");
        err(
            &mut p,
            "imu.gyro_noise_density=-1",
            "imu.gyro_noise_density",
        );
        err(&mut p, "imu.rate_hz=300", "whole number of microseconds");
        err(&mut p, "imu.rate_hz=2000", "imu.rate_hz");
        err(&mut p, "mocap.latency_us=1.5", "mocap.latency_us");
        err(&mut p, "gps.h_noise_m=1", "gps.h_noise_m");
        err(&mut p, "sonar.range=1", "sonar.range");
        err(&mut p, "faults.dropout=12", "START_S:DURATION_S");
        err(&mut p, "faults.explode=1", "faults.explode");
        err(&mut p, "noequals", "key=value");
        assert_eq!(p, before, "a refused override changes nothing");

        let mut g = SensorProfile::gps();
        g.set("gps.h_noise_m=1.5").unwrap();
        g.set("baro.noise_m=0.2").unwrap();
        g.set("mag.noise_gauss=0.01").unwrap();
        g.set("mag.field_world=0.2,0,-0.4").unwrap();
        let PositionProfile::Gps { gps, baro, mag } = &g.position else {
            panic!()
        };
        assert_eq!(
            (gps.h_noise_m, baro.noise_m, mag.noise_gauss),
            (1.5, 0.2, 0.01)
        );
        assert_eq!(mag.field_world, Vector3::new(0.2, 0.0, -0.4));
        assert!(g
            .set("mocap.pos_noise_m=0.01")
            .unwrap_err()
            .contains("mocap.pos_noise_m"));
        assert!(g
            .set("mag.field_world=1,2")
            .unwrap_err()
            .contains("mag.field_world"));
    }

    #[test]
    fn sensors_toml_profiles() {
        let p = SensorProfile::from_toml_str(
            r#"
            base = "gps"
            [imu]
            gyro_noise_density = 1e-4
            rate_hz = 250
            [gps]
            latency_us = 120000
            [mag]
            field_world = [0.2, 0, -0.4]
            [faults]
            dropout = ["10:2", "30:0.5"]
            imu_nan = [5.0, 6]
            gyro_bias = [0.001, 0.0, 0.0]
            "#,
        )
        .unwrap();
        assert_eq!(p.imu.gyro_noise_density, 1e-4);
        assert_eq!(p.imu.rate_hz, 250.0);
        let PositionProfile::Gps { gps, mag, .. } = &p.position else {
            panic!()
        };
        assert_eq!(gps.latency_us, 120_000);
        assert_eq!(mag.field_world, Vector3::new(0.2, 0.0, -0.4));
        assert_eq!(
            p.faults.position_dropouts,
            vec![(10_000_000, 12_000_000), (30_000_000, 30_500_000)]
        );
        assert_eq!(p.faults.imu_nan_at_us, vec![5_000_000, 6_000_000]);
        // Round trip.
        assert_eq!(
            SensorProfile::from_toml_str(&p.to_toml_string()).unwrap(),
            p
        );
        let m = with(
            SensorProfile::mocap(),
            &[
                "faults.outlier=1.5:1,2,3",
                "faults.imu_frozen=2:0.5",
                "faults.position_lost=9",
            ],
        );
        assert_eq!(
            SensorProfile::from_toml_str(&m.to_toml_string()).unwrap(),
            m
        );
        // Default base is mocap.
        assert_eq!(
            SensorProfile::from_toml_str("").unwrap(),
            SensorProfile::mocap()
        );

        let e = SensorProfile::from_toml_str("[imu]\ngyro_noise = 1").unwrap_err();
        assert!(e.contains("imu.gyro_noise"), "{e}");
        let e = SensorProfile::from_toml_str("[lidar]\nrate_hz = 1").unwrap_err();
        assert!(e.contains("lidar"), "{e}");
        let e = SensorProfile::from_toml_str("colour = 1").unwrap_err();
        assert!(e.contains("colour"), "{e}");
        let e = SensorProfile::from_toml_str("base = \"sonar\"").unwrap_err();
        assert!(e.contains("sonar"), "{e}");
        let e = SensorProfile::from_toml_str("[gps]\nh_noise_m = 1").unwrap_err();
        assert!(e.contains("gps.h_noise_m"), "{e}");
        let e = SensorProfile::from_toml_str("[imu]\nrate_hz = \"fast\"").unwrap_err();
        assert!(e.contains("imu.rate_hz") && e.contains("fast"), "{e}");
        assert!(SensorProfile::from_toml_str("[imu\n")
            .unwrap_err()
            .contains("TOML"));
    }

    #[test]
    fn sensors_sample_profile_files_load() {
        for (name, text) in [
            (
                "mocap.toml",
                include_str!("../../../tools/sensors/mocap.toml"),
            ),
            ("gps.toml", include_str!("../../../tools/sensors/gps.toml")),
            (
                "faults-example.toml",
                include_str!("../../../tools/sensors/faults-example.toml"),
            ),
        ] {
            SensorProfile::from_toml_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        assert_eq!(
            SensorProfile::from_toml_str(include_str!("../../../tools/sensors/mocap.toml"))
                .unwrap(),
            SensorProfile::mocap()
        );
        assert_eq!(
            SensorProfile::from_toml_str(include_str!("../../../tools/sensors/gps.toml")).unwrap(),
            SensorProfile::gps()
        );
    }
}
