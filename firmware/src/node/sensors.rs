//! The sensing path of the node: samples in (from the caller, or from the standard HIL and
//! external-vision messages), the on-board estimator, and the estimated tick.
//!
//! Messages, converted to the paper frame through [`crate::frames`] only:
//! - HIL_SENSOR (107): the IMU (FRD body) and, when flagged, magnetometer and barometer.
//! - ATT_POS_MOCAP (138): motion capture, NED position and attitude (the yaw is used).
//! - HIL_GPS (113): GNSS position (through the geodetic origin) and NED velocity.
//! - ODOMETRY (331), VISION_POSITION_ESTIMATE (102): external vision from a companion, as
//!   PX4's EKF2 takes it (position and yaw; ODOMETRY in MAV_FRAME_LOCAL_FRD or LOCAL_NED).
//!
//! Time stamps: HIL messages carry the vehicle's own clock (the simulator's lockstep time), so
//! their `time_usec` is when the sample was taken. A companion does not know the vehicle's
//! clock: its fixes are stamped at arrival minus `EKF2_EV_DELAY`, as PX4 does without
//! timesync.

use super::Node;
use crate::frames;
use crate::VehicleState;
use nalgebra::{Vector2, Vector3};
use smh_dialect::smh::*;
use smh_dialect::MessageData;
pub use smh_estimator::{
    Estimate, Estimator, EstimatorConfig, HeightFix, ImuSample, MagSample, PositionFix,
    SampleCheck, VelocityFix, YawFix,
};

/// One sensor sample for the estimator (paper frame, stamped when taken).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement {
    Imu(ImuSample),
    Position(PositionFix),
    Velocity(VelocityFix),
    Yaw(YawFix),
    Height(HeightFix),
    Mag(MagSample),
}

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

impl<const Q: usize> Node<Q> {
    /// Feeds one sensor sample to the estimator; refusals (NaN, frozen, out of order) are
    /// counted by the estimator and reported at most once a second as a STATUSTEXT.
    pub fn push_measurement(&mut self, m: &Measurement) -> SampleCheck {
        let check = push_to(&mut self.estimator, m);
        if !check.accepted() {
            let due = self
                .last_sensor_text_us
                // Not `t + 1 s`: the clock can be anywhere up to u64::MAX (hardware in the loop
                // ticks at the time stamp of the last SMH_HIL_STATE; found by fuzzing).
                .is_none_or(|t| self.now_us.saturating_sub(t) >= 1_000_000);
            if due {
                self.last_sensor_text_us = Some(self.now_us);
                self.status_text(MavSeverity::MAV_SEVERITY_WARNING, check.text());
            }
        }
        check
    }

    /// The on-board estimator (status, health).
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The estimator itself (a board's boot benchmark; tests).
    pub fn estimator_mut(&mut self) -> &mut Estimator {
        &mut self.estimator
    }

    /// From now on the vehicle flies on its estimator: arming waits for a valid estimate. Called
    /// by a caller that knows it (SITL); a board switches on its first HIL_SENSOR.
    pub fn fly_on_estimator(&mut self) {
        if !self.estimated {
            self.estimated = true;
            if self.estimator.estimate().is_none() {
                self.flight.require_navigation();
            }
        }
    }

    /// Whether the last tick flew on the estimate (rather than on a given state).
    pub fn flies_estimated(&self) -> bool {
        self.estimated
    }

    /// One controller tick on the estimate: the estimator predicts with the IMU samples pushed
    /// since the last tick and fuses the fixes, its health goes to the flight manager (no valid
    /// estimate: arming refused, landing if in the air), then [`Node::tick`] with it. `servo`
    /// is the servo-position measurement, if the hardware has one.
    pub fn tick_estimated(
        &mut self,
        now_us: u64,
        servo: Option<Vector2<f32>>,
    ) -> super::ActuatorOutput {
        self.fly_on_estimator();
        self.estimator.update(now_us);
        let nav_ok = !self.estimator.failsafe() && self.estimator.estimate().is_some();
        self.flight.set_navigation(now_us, nav_ok);
        let state = match self.estimator.estimate() {
            Some(e) => VehicleState {
                pos: e.pos,
                vel: e.vel,
                eta: e.eta,
                eta_dot: e.eta_dot,
                servo,
            },
            // Not aligned yet (or lost): the last state, at rest; the flight manager keeps the
            // vehicle disarmed or lands it.
            None => VehicleState {
                vel: Vector3::zeros(),
                eta_dot: Vector3::zeros(),
                servo,
                ..self.state
            },
        };
        self.tick(now_us, &state)
    }

    /// Hardware in the loop with sensors: the time of the lockstep tick that the last
    /// HIL_SENSOR completed (the IMU sample stamped on a tick boundary), once.
    pub fn take_hil_sensor_tick(&mut self) -> Option<u64> {
        self.hil_sensor_tick.take()
    }

    /// Sensor and external-vision messages; true if `f` was one of them.
    pub(super) fn handle_sensor_frame(&mut self, f: &crate::link::Frame) -> bool {
        match f.msg_id {
            HIL_SENSOR_DATA::ID => {
                if let Some(m) = f.decode::<HIL_SENSOR_DATA>() {
                    self.hil_sensor(&m);
                }
            }
            ATT_POS_MOCAP_DATA::ID => {
                if let Some(m) = f.decode::<ATT_POS_MOCAP_DATA>() {
                    let t = self.fix_time(m.time_usec);
                    let yaw = frames::paper_yaw_from_ned_quat(&m.q);
                    self.vision_fix(t, [m.x, m.y, m.z], &m.covariance, Some(yaw));
                }
            }
            HIL_GPS_DATA::ID => {
                if let Some(m) = f.decode::<HIL_GPS_DATA>() {
                    self.hil_gps(&m);
                }
            }
            VISION_POSITION_ESTIMATE_DATA::ID => {
                if let Some(m) = f.decode::<VISION_POSITION_ESTIMATE_DATA>() {
                    let t = self.now_us.saturating_sub(EV_DELAY_US);
                    let yaw = frames::paper_yaw_from_ned(m.yaw);
                    self.vision_fix(t, [m.x, m.y, m.z], &m.covariance, Some(yaw));
                }
            }
            ODOMETRY_DATA::ID => {
                if let Some(m) = f.decode::<ODOMETRY_DATA>() {
                    // Local NED (PX4 also accepts LOCAL_FRD, the same axes for a vision
                    // system aligned with North); anything else is ignored.
                    if matches!(
                        m.frame_id,
                        MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_FRD
                    ) {
                        let t = self.now_us.saturating_sub(EV_DELAY_US);
                        let yaw =
                            m.q.iter()
                                .all(|c| c.is_finite())
                                .then(|| frames::paper_yaw_from_ned_quat(&m.q));
                        self.vision_fix(t, [m.x, m.y, m.z], &m.pose_covariance, yaw);
                    }
                }
            }
            _ => return false,
        }
        true
    }

    /// One motion-capture / external-vision fix: NED position and its pose covariance (upper
    /// triangle, x..yaw), the yaw already in the paper's convention.
    fn vision_fix(&mut self, t_us: u64, ned: [f32; 3], cov: &[f32; 21], yaw: Option<f32>) {
        let pos = frames::paper_from_ned(&Vector3::from(ned));
        self.push_measurement(&Measurement::Position(PositionFix {
            t_us,
            pos,
            sigma: Vector3::repeat(sigma_from_var(cov[0], EV_POS_SIGMA)),
        }));
        if let Some(psi) = yaw {
            self.push_measurement(&Measurement::Yaw(YawFix {
                t_us,
                psi,
                sigma: sigma_from_var(cov[20], EV_YAW_SIGMA),
            }));
        }
    }

    /// The time a HIL fix was taken: its stamp, which is the vehicle's clock in lockstep.
    fn fix_time(&self, time_usec: u64) -> u64 {
        time_usec
    }

    fn hil_sensor(&mut self, m: &HIL_SENSOR_DATA) {
        let t = m.time_usec;
        let frd = |x: f32, y: f32, z: f32| frames::flu_from_frd(&Vector3::new(x, y, z));
        let updated = m.fields_updated.bits();
        // Bits 0-5: accelerometer and gyro.
        let imu = updated & 0x3F != 0;
        if imu {
            self.fly_on_estimator();
            self.push_measurement(&Measurement::Imu(ImuSample {
                t_us: t,
                gyro: frd(m.xgyro, m.ygyro, m.zgyro),
                accel: frd(m.xacc, m.yacc, m.zacc),
            }));
        }
        // Bits 6-8: magnetometer; bit 11: pressure altitude (HIL_SENSOR_UPDATED_FLAGS).
        if updated & (0x7 << 6) != 0 {
            self.push_measurement(&Measurement::Mag(MagSample {
                t_us: t,
                field: frd(m.xmag, m.ymag, m.zmag),
            }));
        }
        if updated & (1 << 11) != 0 {
            self.push_measurement(&Measurement::Height(HeightFix {
                t_us: t,
                z: m.pressure_alt - self.origin.alt_mm as f32 * 1e-3,
                sigma: BARO_SIGMA,
            }));
        }
        if imu && t.is_multiple_of(super::TICK_US) {
            self.hil_sensor_tick = Some(t);
        }
    }

    fn hil_gps(&mut self, m: &HIL_GPS_DATA) {
        if m.fix_type < 3 {
            return;
        }
        let t = self.fix_time(m.time_usec);
        let (north, east) = self.origin.ned_from_global(m.lat, m.lon);
        // In i64: any i32 altitude from the wire minus the origin's overflowed i32 (found by
        // fuzzing).
        let down = -((i64::from(m.alt) - i64::from(self.origin.alt_mm)) as f32) * 1e-3;
        let pos = frames::paper_from_ned(&Vector3::new(north, east, down));
        // eph/epv are HDOP/VDOP * 100 in the message; the simulator sends the 1-sigma in cm.
        let h = (m.eph as f32 * 0.01).max(0.01);
        let v = (m.epv as f32 * 0.01).max(0.01);
        self.push_measurement(&Measurement::Position(PositionFix {
            t_us: t,
            pos,
            sigma: Vector3::new(h, h, v),
        }));
        let vel = frames::paper_from_ned(&Vector3::new(
            m.vn as f32 * 0.01,
            m.ve as f32 * 0.01,
            m.vd as f32 * 0.01,
        ));
        self.push_measurement(&Measurement::Velocity(VelocityFix {
            t_us: t,
            vel,
            sigma: Vector3::repeat(GPS_VEL_SIGMA),
        }));
    }
}

/// Barometer and GNSS velocity noise assumed for HIL samples (the messages carry none) [m],
/// [m/s]: the simulator's defaults.
const BARO_SIGMA: f32 = 0.1;
const GPS_VEL_SIGMA: f32 = 0.1;
