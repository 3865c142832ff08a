//! The sensing path of the node: samples in (from the caller, or from the standard HIL and
//! external-vision messages) and the on-board estimator (the host's methods and the tick flown
//! on the estimate are in `estimation.rs`).
//!
//! Messages, converted to the paper frame through [`crate::frames`] only:
//! - HIL_SENSOR (107): the IMU (FRD body) and, when flagged, magnetometer and barometer.
//! - ATT_POS_MOCAP (138): motion capture, NED position and attitude (the yaw is used).
//! - HIL_GPS (113): GNSS position (through the geodetic origin) and NED velocity.
//! - SMH_HIL_SENSORS (52803): one tick's IMU samples (16-bit counts) with at most one motion
//!   capture, magnetometer and barometer sample and the power module's, in one frame: what the
//!   HIL bridge sends a board in place of the messages above (under a third of their bytes).
//! - ODOMETRY (331), VISION_POSITION_ESTIMATE (102): external vision from a companion, as
//!   PX4's EKF2 takes it (position and yaw; ODOMETRY in MAV_FRAME_LOCAL_FRD or LOCAL_NED).
//!
//! Time stamps: HIL messages carry the vehicle's own clock (the simulator's lockstep time), so
//! their `time_usec` is when the sample was taken. A companion does not know the vehicle's
//! clock: its fixes are stamped at arrival minus `EKF2_EV_DELAY`, as PX4 does without
//! timesync.

use super::constants::TICK_US;
use super::failure::{Failures, Sensor};
pub use super::measurement::Measurement;
use super::outbox::Outbox;
use crate::frames::{self, GeoOrigin};
use crate::link::Frame;
use crate::VehicleState;
use nalgebra::{Vector2, Vector3};
use smh_dialect::smh::*;
use smh_dialect::MessageData;
pub use smh_estimator::{
    Estimate, Estimator, EstimatorConfig, HeightFix, ImuSample, MagSample, PositionFix,
    SampleCheck, VelocityFix, YawFix,
};

/// Latency assumed for external-vision fixes that arrive without the vehicle's time [us]
/// (PX4's EKF2_EV_DELAY default is 0; a motion-capture bridge over Wi-Fi is a few ms).
pub const EV_DELAY_US: u64 = 10_000;
/// Standard deviation assumed for external-vision fixes without a covariance [m], [rad].
const EV_POS_SIGMA: f32 = 0.01;
const EV_YAW_SIGMA: f32 = 0.02;

/// A standard deviation from a covariance entry (NaN or non-positive: `fallback`).
fn sigma_from_var(var: f32, fallback: f32) -> f32 {
    if var.is_finite() && var > 0.0 {
        nalgebra::ComplexField::sqrt(var)
    } else {
        fallback
    }
}

/// Feeds one sample to an estimator (the node's, or one a simulator runs without a node).
pub fn push_to(estimator: &mut Estimator, m: &Measurement) -> SampleCheck {
    match m {
        Measurement::Imu(s) => estimator.push_imu(s),
        Measurement::Position(f) => estimator.push_position(f),
        Measurement::Velocity(f) => estimator.push_velocity(f),
        Measurement::Yaw(f) => estimator.push_yaw(f),
        Measurement::Height(f) => estimator.push_height(f),
        Measurement::Mag(f) => estimator.push_mag(f),
    }
}

/// The sensing path's state: the estimator and what the sensor messages left for the tick.
pub(super) struct SensorInput {
    /// The on-board state estimator ([`super::Node::tick_estimated`]).
    pub(super) estimator: Estimator,
    /// Whether the vehicle flies on the estimate.
    pub(super) estimated: bool,
    /// HIL with sensors: the tick time a HIL_SENSOR completed, not yet taken.
    pub(super) hil_sensor_tick: Option<u64>,
    /// The latest SMH_HIL_STATE received and not yet taken (hardware in the loop).
    pub(super) hil_state: Option<(u64, VehicleState)>,
    /// When a refused sensor sample was last reported (STATUSTEXT at most 1 Hz).
    last_text_us: Option<u64>,
    /// A HIL stamp was accepted since boot (the later ones are bounded by the node's clock).
    stamped: bool,
    /// The latest accepted samples, for GPS_RAW_INT and HIGHRES_IMU.
    pub(super) last: LastSamples,
    /// The accelerometer's vibration levels, for VIBRATION.
    pub(super) vibration: Vibration,
    /// A power-module sample (V, A) an SMH_HIL_SENSORS carried, for the battery monitor.
    pub(super) battery: Option<(f32, f32)>,
}

/// Vibration levels of the accelerometer as ArduPilot computes them for VIBRATION: per axis,
/// the RMS of the signal above 5 Hz (the sample minus its 5 Hz low-pass), the square low-passed
/// at 2 Hz [m/s^2]. First-order filters stepped per accepted sample.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Vibration {
    /// The 5 Hz low-pass of the accelerometer (`None` before the first sample).
    floor: Option<Vector3<f32>>,
    /// The 2 Hz low-pass of the high-passed square.
    mean_square: Vector3<f32>,
    last_t_us: Option<u64>,
}

impl Vibration {
    fn push(&mut self, s: &ImuSample) {
        let dt = match self.last_t_us {
            Some(t) if s.t_us > t => (s.t_us - t) as f32 * 1e-6,
            Some(_) => return,
            None => 0.0,
        };
        self.last_t_us = Some(s.t_us);
        // alpha = dt / (RC + dt), RC = 1 / (2 pi f).
        let alpha = |f_hz: f32| dt / (1.0 / (2.0 * core::f32::consts::PI * f_hz) + dt);
        // Held within 100 g: a finite sample far beyond the sensor's range (the estimator
        // takes it, flagged as clipped) must not overflow the squares.
        let a = s.accel.map(|c| crate::control::clampf(c, -1000.0, 1000.0));
        let floor = self.floor.get_or_insert(a);
        *floor += (a - *floor) * alpha(5.0);
        let hp = a - *floor;
        self.mean_square += (hp.component_mul(&hp) - self.mean_square) * alpha(2.0);
    }

    /// The levels per FLU axis [m/s^2].
    pub(super) fn levels(&self) -> Vector3<f32> {
        self.mean_square
            .map(|m| nalgebra::ComplexField::sqrt(m.max(0.0)))
    }
}

/// The latest sample of each kind the estimator accepted, whichever path it came by (HIL
/// messages or the SITL's direct samples).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct LastSamples {
    pub(super) imu: Option<ImuSample>,
    pub(super) mag: Option<MagSample>,
    pub(super) height: Option<HeightFix>,
    /// A GNSS fix: a position followed by a velocity of the same time (only a GNSS receiver
    /// gives both; motion capture gives a position and a yaw).
    pub(super) gnss: Option<(PositionFix, VelocityFix)>,
    position: Option<PositionFix>,
}

impl LastSamples {
    fn record(&mut self, m: &Measurement) {
        match m {
            Measurement::Imu(s) => self.imu = Some(*s),
            Measurement::Mag(s) => self.mag = Some(*s),
            Measurement::Height(f) => self.height = Some(*f),
            Measurement::Position(f) => self.position = Some(*f),
            Measurement::Velocity(v) => {
                if let Some(p) = self.position.filter(|p| p.t_us == v.t_us) {
                    self.gnss = Some((p, *v));
                }
            }
            Measurement::Yaw(_) => {}
        }
    }
}

impl SensorInput {
    #[inline(always)]
    pub(super) fn new() -> Self {
        SensorInput {
            estimator: Estimator::new(Default::default()),
            estimated: false,
            hil_sensor_tick: None,
            hil_state: None,
            last_text_us: None,
            stamped: false,
            last: LastSamples {
                imu: None,
                mag: None,
                height: None,
                gnss: None,
                position: None,
            },
            vibration: Vibration {
                floor: None,
                mean_square: Vector3::new(0.0, 0.0, 0.0),
                last_t_us: None,
            },
            battery: None,
        }
    }

    pub(super) fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    pub(super) fn flies_estimated(&self) -> bool {
        self.estimated
    }

    /// Switches to flying on the estimate; true when the flight manager must now wait for a
    /// valid estimate (there is none yet).
    pub(super) fn start_estimating(&mut self) -> bool {
        if self.estimated {
            return false;
        }
        self.estimated = true;
        self.estimator.estimate().is_none()
    }

    /// Feeds one sample from `sensor`, as its injected failure leaves it; refusals (NaN,
    /// frozen, out of order) are counted by the estimator and reported at most once a second
    /// as a STATUSTEXT. `None`: the failed sensor delivered nothing.
    pub(super) fn push(
        &mut self,
        sensor: Sensor,
        m: &Measurement,
        failures: &mut Failures,
        out: &mut Outbox,
    ) -> Option<SampleCheck> {
        let m = &failures.sample(sensor, m)?;
        let check = push_to(&mut self.estimator, m);
        if check.accepted() {
            self.last.record(m);
            if let Measurement::Imu(s) = m {
                self.vibration.push(s);
            }
        } else {
            self.warn_at_most_1_hz(out, check.text());
        }
        Some(check)
    }

    /// A sensor, external-vision or SMH_HIL_STATE frame; true when the flight manager must
    /// now wait for a valid estimate (the first HIL_SENSOR switched to the estimate).
    pub(super) fn handle(
        &mut self,
        f: &Frame,
        out: &mut Outbox,
        origin: &GeoOrigin,
        failures: &mut Failures,
    ) -> bool {
        let now = out.now_us;
        match f.msg_id {
            HIL_SENSOR_DATA::ID => {
                if let Some(m) = f.decode::<HIL_SENSOR_DATA>() {
                    if self.stamp_ok(m.time_usec, out) {
                        return self.hil_sensor(&m, out, origin, failures);
                    }
                }
            }
            SMH_HIL_SENSORS_DATA::ID => {
                if let Some(m) = f.decode::<SMH_HIL_SENSORS_DATA>() {
                    if self.stamp_ok(m.time_usec, out) {
                        return self.hil_sensors(&m, out, origin, failures);
                    }
                }
            }
            ATT_POS_MOCAP_DATA::ID => {
                if let Some(m) = f
                    .decode::<ATT_POS_MOCAP_DATA>()
                    .filter(|m| self.stamp_ok(m.time_usec, out))
                {
                    let t = fix_time(m.time_usec);
                    let yaw = frames::paper_yaw_from_ned_quat(&m.q);
                    self.vision_fix(out, failures, t, [m.x, m.y, m.z], &m.covariance, Some(yaw));
                }
            }
            HIL_GPS_DATA::ID => {
                if let Some(m) = f
                    .decode::<HIL_GPS_DATA>()
                    .filter(|m| self.stamp_ok(m.time_usec, out))
                {
                    self.hil_gps(&m, out, origin, failures);
                }
            }
            VISION_POSITION_ESTIMATE_DATA::ID => {
                if let Some(m) = f.decode::<VISION_POSITION_ESTIMATE_DATA>() {
                    let t = now.saturating_sub(EV_DELAY_US);
                    let yaw = frames::paper_yaw_from_ned(m.yaw);
                    self.vision_fix(out, failures, t, [m.x, m.y, m.z], &m.covariance, Some(yaw));
                }
            }
            ODOMETRY_DATA::ID => {
                if let Some(m) = f.decode::<ODOMETRY_DATA>() {
                    self.odometry(&m, out, failures);
                }
            }
            SMH_HIL_STATE_DATA::ID => {
                if let Some(m) = f
                    .decode::<SMH_HIL_STATE_DATA>()
                    .filter(|m| self.stamp_ok(m.time_usec, out))
                {
                    self.hil_state = Some((m.time_usec, hil_state(&m)));
                }
            }
            _ => {}
        }
        false
    }

    /// Whether a HIL message's stamp (the vehicle's own clock, in lockstep) is within
    /// [`STAMP_AHEAD_US`] ahead of and [`STAMP_BEHIND_US`] behind the node's clock; the first
    /// one since boot within [`FIRST_STAMP_MAX_US`] (a board reset in the middle of a session
    /// picks the simulation's time up again). A HIL stamp becomes the time of a lockstep tick,
    /// and the node's clock only moves forward: one stamped near `u64::MAX` would have moved it
    /// there for good. Refusals are counted and reported at most once a second.
    fn stamp_ok(&mut self, t_us: u64, out: &mut Outbox) -> bool {
        let now = out.now_us;
        let ahead = if self.stamped {
            now.saturating_add(STAMP_AHEAD_US)
        } else {
            now.max(FIRST_STAMP_MAX_US)
        };
        let text = if t_us > ahead {
            "HIL time stamp refused: too far ahead"
        } else if t_us.saturating_add(STAMP_BEHIND_US) < now {
            "HIL time stamp refused: went back"
        } else {
            self.stamped = true;
            return true;
        };
        out.stats.stamps_refused = out.stats.stamps_refused.wrapping_add(1);
        self.warn_at_most_1_hz(out, text);
        false
    }

    /// A STATUSTEXT warning about the sensing path, at most one a second.
    fn warn_at_most_1_hz(&mut self, out: &mut Outbox, text: &str) {
        let now = out.now_us;
        let due = self
            .last_text_us
            // Not `t + 1 s`: the clock can be anywhere up to u64::MAX (hardware in the loop
            // ticks at the time stamp of the last SMH_HIL_STATE; found by fuzzing).
            .is_none_or(|t| now.saturating_sub(t) >= 1_000_000);
        if due {
            self.last_text_us = Some(now);
            out.status_text(MavSeverity::MAV_SEVERITY_WARNING, text);
        }
    }

    /// ODOMETRY in local NED (PX4 also accepts LOCAL_FRD, the same axes for a vision system
    /// aligned with North); anything else is ignored.
    fn odometry(&mut self, m: &ODOMETRY_DATA, out: &mut Outbox, failures: &mut Failures) {
        if matches!(
            m.frame_id,
            MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_FRD
        ) {
            let t = out.now_us.saturating_sub(EV_DELAY_US);
            let yaw =
                m.q.iter()
                    .all(|c| c.is_finite())
                    .then(|| frames::paper_yaw_from_ned_quat(&m.q));
            self.vision_fix(out, failures, t, [m.x, m.y, m.z], &m.pose_covariance, yaw);
        }
    }

    /// One motion-capture / external-vision fix: NED position and its pose covariance (upper
    /// triangle, x..yaw), the yaw already in the paper's convention.
    fn vision_fix(
        &mut self,
        out: &mut Outbox,
        failures: &mut Failures,
        t_us: u64,
        ned: [f32; 3],
        cov: &[f32; 21],
        yaw: Option<f32>,
    ) {
        let pos = frames::paper_from_ned(&Vector3::from(ned));
        self.push(
            Sensor::Vio,
            &Measurement::Position(PositionFix {
                t_us,
                pos,
                sigma: Vector3::repeat(sigma_from_var(cov[0], EV_POS_SIGMA)),
            }),
            failures,
            out,
        );
        if let Some(psi) = yaw {
            self.push(
                Sensor::Vio,
                &Measurement::Yaw(YawFix {
                    t_us,
                    psi,
                    sigma: sigma_from_var(cov[20], EV_YAW_SIGMA),
                }),
                failures,
                out,
            );
        }
    }

    /// HIL_SENSOR; true when its IMU sample switched the vehicle to the estimate without one.
    fn hil_sensor(
        &mut self,
        m: &HIL_SENSOR_DATA,
        out: &mut Outbox,
        origin: &GeoOrigin,
        failures: &mut Failures,
    ) -> bool {
        let t = m.time_usec;
        let frd = |x: f32, y: f32, z: f32| frames::flu_from_frd(&Vector3::new(x, y, z));
        let updated = m.fields_updated.bits();
        // Bits 0-5: accelerometer and gyro.
        let imu = updated & 0x3F != 0;
        let mut needs_navigation = false;
        if imu {
            needs_navigation = self.start_estimating();
            self.push(
                Sensor::Imu,
                &Measurement::Imu(ImuSample {
                    t_us: t,
                    gyro: frd(m.xgyro, m.ygyro, m.zgyro),
                    accel: frd(m.xacc, m.yacc, m.zacc),
                }),
                failures,
                out,
            );
        }
        // Bits 6-8: magnetometer; bit 11: pressure altitude (HIL_SENSOR_UPDATED_FLAGS).
        if updated & (0x7 << 6) != 0 {
            self.push(
                Sensor::Mag,
                &Measurement::Mag(MagSample {
                    t_us: t,
                    field: frd(m.xmag, m.ymag, m.zmag),
                }),
                failures,
                out,
            );
        }
        if updated & (1 << 11) != 0 {
            self.baro(t, m.pressure_alt, origin, failures, out);
        }
        if imu && t.is_multiple_of(TICK_US) {
            self.hil_sensor_tick = Some(t);
        }
        needs_navigation
    }

    /// A barometer sample: HIL_SENSOR's pressure altitude (AMSL) as a height above `origin`.
    fn baro(
        &mut self,
        t_us: u64,
        pressure_alt: f32,
        origin: &GeoOrigin,
        failures: &mut Failures,
        out: &mut Outbox,
    ) {
        self.push(
            Sensor::Baro,
            &Measurement::Height(HeightFix {
                t_us,
                z: pressure_alt - origin.alt_mm as f32 * 1e-3,
                sigma: BARO_SIGMA,
            }),
            failures,
            out,
        );
    }

    /// SMH_HIL_SENSORS: the IMU samples but the last, then the motion capture, magnetometer
    /// and barometer, then the last IMU sample (the tick's), in the order the bridge sends the
    /// standard messages. A sample stamped before the clock's zero is dropped; an IMU count or
    /// resolution the estimator refuses (NaN) is refused there, like a HIL_SENSOR's. True when
    /// the IMU switched the vehicle to the estimate without one.
    fn hil_sensors(
        &mut self,
        m: &SMH_HIL_SENSORS_DATA,
        out: &mut Outbox,
        origin: &GeoOrigin,
        failures: &mut Failures,
    ) -> bool {
        let t = m.time_usec;
        let count = (m.count as usize).min(m.gyro.len() / 3);
        if count == 0 {
            return false;
        }
        let needs_navigation = self.start_estimating();
        let imu = |i: usize| {
            let axes = |c: &[i16; 15], lsb: f32| {
                frames::flu_from_frd(&Vector3::new(
                    c[3 * i] as f32 * lsb,
                    c[3 * i + 1] as f32 * lsb,
                    c[3 * i + 2] as f32 * lsb,
                ))
            };
            let back = (count - 1 - i) as u64 * m.period_us as u64;
            t.checked_sub(back).map(|t_us| {
                Measurement::Imu(ImuSample {
                    t_us,
                    gyro: axes(&m.gyro, m.gyro_lsb),
                    accel: axes(&m.accel, m.accel_lsb),
                })
            })
        };
        for i in 0..count - 1 {
            if let Some(s) = imu(i) {
                self.push(Sensor::Imu, &s, failures, out);
            }
        }
        let flags = m.flags;
        let aged = |age: u16| t.checked_sub(age as u64);
        if flags.contains(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MOCAP) {
            if let Some(t_us) = aged(m.mocap_age_us) {
                let mut cov = [0.0f32; 21];
                cov[0] = m.mocap_pos_sigma * m.mocap_pos_sigma;
                cov[20] = m.mocap_yaw_sigma * m.mocap_yaw_sigma;
                let yaw = frames::paper_yaw_from_ned(m.mocap_yaw);
                self.vision_fix(out, failures, t_us, m.mocap_pos, &cov, Some(yaw));
            }
        }
        if flags.contains(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MAG) {
            if let Some(t_us) = aged(m.mag_age_us) {
                let field = frames::flu_from_frd(&Vector3::from(m.mag));
                self.push(
                    Sensor::Mag,
                    &Measurement::Mag(MagSample { t_us, field }),
                    failures,
                    out,
                );
            }
        }
        if flags.contains(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BARO) {
            if let Some(t_us) = aged(m.baro_age_us) {
                self.baro(t_us, m.pressure_alt, origin, failures, out);
            }
        }
        if flags.contains(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BATTERY) {
            self.battery = Some((m.battery_voltage, m.battery_current));
        }
        if let Some(s) = imu(count - 1) {
            self.push(Sensor::Imu, &s, failures, out);
        }
        if t.is_multiple_of(TICK_US) {
            self.hil_sensor_tick = Some(t);
        }
        needs_navigation
    }

    fn hil_gps(
        &mut self,
        m: &HIL_GPS_DATA,
        out: &mut Outbox,
        origin: &GeoOrigin,
        failures: &mut Failures,
    ) {
        if m.fix_type < 3 {
            return;
        }
        let t = fix_time(m.time_usec);
        let (north, east) = origin.ned_from_global(m.lat, m.lon);
        // In i64: any i32 altitude from the wire minus the origin's overflowed i32 (found by
        // fuzzing).
        let down = -((i64::from(m.alt) - i64::from(origin.alt_mm)) as f32) * 1e-3;
        let pos = frames::paper_from_ned(&Vector3::new(north, east, down));
        // eph/epv are HDOP/VDOP * 100 in the message; the simulator sends the 1-sigma in cm.
        let h = (m.eph as f32 * 0.01).max(0.01);
        let v = (m.epv as f32 * 0.01).max(0.01);
        self.push(
            Sensor::Gps,
            &Measurement::Position(PositionFix {
                t_us: t,
                pos,
                sigma: Vector3::new(h, h, v),
            }),
            failures,
            out,
        );
        let vel = frames::paper_from_ned(&Vector3::new(
            m.vn as f32 * 0.01,
            m.ve as f32 * 0.01,
            m.vd as f32 * 0.01,
        ));
        self.push(
            Sensor::Gps,
            &Measurement::Velocity(VelocityFix {
                t_us: t,
                vel,
                sigma: Vector3::repeat(GPS_VEL_SIGMA),
            }),
            failures,
            out,
        );
    }
}

/// The time a HIL fix was taken: its stamp, which is the vehicle's clock in lockstep.
fn fix_time(time_usec: u64) -> u64 {
    time_usec
}

/// The true state an SMH_HIL_STATE carries (paper frame; a servo position with a NaN is none).
fn hil_state(m: &SMH_HIL_STATE_DATA) -> VehicleState {
    let v = |a: [f32; 3]| Vector3::from(a);
    let servo = Vector2::from(m.servo);
    VehicleState {
        pos: v(m.pos),
        vel: v(m.vel),
        eta: v(m.eta),
        eta_dot: v(m.eta_dot),
        servo: servo.iter().all(|c| c.is_finite()).then_some(servo),
    }
}

/// How far a HIL stamp may be ahead of the node's clock [us]: lockstep sends a tick's samples
/// at most one tick (10 ms) ahead; 1 s leaves room for a slow link.
pub const STAMP_AHEAD_US: u64 = 1_000_000;
/// How far behind [us]: the simulated GNSS is stamped 100 ms before it arrives; 1 s again.
pub const STAMP_BEHIND_US: u64 = 1_000_000;
/// The latest first stamp after boot [us]: 30 days of simulated time.
pub const FIRST_STAMP_MAX_US: u64 = 30 * 86_400 * 1_000_000;

/// Barometer and GNSS velocity noise assumed for HIL samples (the messages carry none) [m],
/// [m/s]: the simulator's defaults.
const BARO_SIGMA: f32 = 0.1;
const GPS_VEL_SIGMA: f32 = 0.1;
