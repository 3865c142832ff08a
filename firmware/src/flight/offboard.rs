//! Offboard: setpoint validation, the last valid setpoint (proof of life for the loss
//! watchdog) and how a setpoint drives the shaper (combinations: see [`super`]).

use super::clock::{LinkClock, Stamp};
use super::finite::finite3;
use super::params::FlightParams;
use super::refusal::Refusal;
use super::shaper::Shaper;
use crate::control::AttitudeDemand;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Largest offboard acceleration setpoint [m/s^2] (about 5 g).
pub const MAX_SETPOINT_ACC: f32 = 50.0;
/// Largest offboard yaw-rate setpoint [rad/s].
pub const MAX_SETPOINT_YAW_RATE: f32 = 20.0;

/// One offboard setpoint (paper frame, z up, yaw CCW from North). `None` = ignored field
/// (type_mask bit set). Which combinations do what: see [`super`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct OffboardSetpoint {
    pub pos: Option<Vector3<f32>>,
    pub vel: Option<Vector3<f32>>,
    pub acc: Option<Vector3<f32>>,
    pub yaw: Option<f32>,
    pub yaw_rate: Option<f32>,
}

/// An offboard attitude setpoint (SET_ATTITUDE_TARGET), paper frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AttitudeSetpoint {
    /// Angles and thrust, flown as they are.
    Angles(AttitudeDemand),
    /// FLU body rates [rad/s] and the thrust [N]: the demanded angles integrate the rates
    /// tick by tick from the attitude the vehicle has when they start, roll and pitch held
    /// within `tilt_max` [rad].
    Rates {
        omega: Vector3<f32>,
        thrust: f32,
        tilt_max: f32,
    },
}

/// An offboard setpoint fed to the tracker as is.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Direct {
    pos: Vector3<f32>,
    vel: Vector3<f32>,
    acc: Vector3<f32>,
    /// `(yaw, yaw_rate)` if the setpoint carries a yaw.
    yaw: Option<(f32, f32)>,
}

/// What the flight manager keeps of the offboard stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Offboard {
    /// The last valid position/velocity setpoint and when it arrived.
    last: Option<(OffboardSetpoint, Stamp)>,
    /// The last valid attitude setpoint and when it arrived.
    attitude: Option<(AttitudeSetpoint, Stamp)>,
    /// Body rates: the angles integrated so far and the flight time [us] they are for.
    integrated: Option<(AttitudeDemand, u64)>,
    /// Whether the newest valid setpoint is the attitude one (it then drives the attitude
    /// loop alone, and its freshness is the proof of life).
    attitude_newest: bool,
    /// The setpoint fed directly (pos + vel), while in Offboard.
    direct: Option<Direct>,
    rejected: u32,
}

/// What a setpoint is checked against besides the bounds. Not the geofence: as PX4, a
/// setpoint beyond it is taken, and the breach prediction stops the vehicle at the fence
/// (GF_ACTION, [`super::geofence`]).
pub(super) struct SetpointLimits<'a> {
    pub params: &'a FlightParams,
    pub home: Vector3<f32>,
}

impl Offboard {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        Offboard {
            last: None,
            attitude: None,
            integrated: None,
            attitude_newest: false,
            direct: None,
            rejected: 0,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Self::blank();
    }

    /// Number of setpoints rejected so far (saturating).
    pub(super) fn rejected(&self) -> u32 {
        self.rejected
    }

    /// The last valid position/velocity setpoint, unless an attitude setpoint came after it.
    pub(super) fn last_setpoint(&self) -> Option<OffboardSetpoint> {
        self.last
            .filter(|_| !self.attitude_newest)
            .map(|(sp, _)| sp)
    }

    /// The attitude demand in force, when the newest setpoint is an attitude one (for body
    /// rates: the angles integrated so far, see [`Offboard::integrate_rates`]).
    pub(super) fn attitude_demand(&self) -> Option<AttitudeDemand> {
        match self.attitude.filter(|_| self.attitude_newest)?.0 {
            AttitudeSetpoint::Angles(d) => Some(d),
            AttitudeSetpoint::Rates { .. } => self.integrated.map(|(d, _)| d),
        }
    }

    /// The newest setpoint's acceleration when it gives neither a position nor a velocity
    /// (MAVSDK's `set_acceleration_ned`): flown on the measured state (see
    /// `FlightManager::follow_acceleration`).
    pub(super) fn acceleration_only(&self) -> Option<(Vector3<f32>, Option<f32>, Option<f32>)> {
        if self.attitude_newest {
            return None;
        }
        let (sp, _) = self.last?;
        match (sp.pos, sp.vel, sp.acc) {
            (None, None, Some(a)) => Some((a, sp.yaw, sp.yaw_rate)),
            _ => None,
        }
    }

    /// Out of Offboard: a body-rate stream starts again from the vehicle's attitude.
    pub(super) fn forget_rates(&mut self) {
        self.integrated = None;
    }

    /// Body rates in force: the demanded angles advance by `E(eta) omega` over the time since
    /// the last tick (at most 50 ms), starting from the vehicle's attitude `eta`; roll and pitch
    /// stop at the tilt limit, the yaw wraps. The yaw's Euler rate is fed forward.
    pub(super) fn integrate_rates(&mut self, now_us: u64, eta: &Vector3<f32>) {
        let Some((
            AttitudeSetpoint::Rates {
                omega,
                thrust,
                tilt_max,
            },
            _,
        )) = self.attitude.filter(|_| self.attitude_newest)
        else {
            self.integrated = None;
            return;
        };
        let (mut d, since) = self.integrated.unwrap_or((
            AttitudeDemand {
                phi: eta.x,
                theta: eta.y,
                psi: eta.z,
                psi_rate: 0.0,
                thrust,
            },
            now_us,
        ));
        let dt = super::clock::integration_step_s(since, now_us);
        integrate_body_rates(&mut d, &omega, dt, tilt_max);
        d.thrust = thrust;
        self.integrated = Some((d, now_us));
    }

    /// The newest valid setpoint (of either kind) arrived within `COM_OF_LOSS_T` (on either
    /// clock, see [`LinkClock`]).
    pub(super) fn fresh(&self, now_us: u64, clock: &LinkClock, p: &FlightParams) -> bool {
        let limit = p.offboard_loss_timeout_us;
        let at = if self.attitude_newest {
            self.attitude.map(|(_, at)| at)
        } else {
            self.last.map(|(_, at)| at)
        };
        at.is_some_and(|at| clock.fresh(now_us, at, limit))
    }

    /// Validates an attitude setpoint (finite, thrust within `0..=thrust_max`, every rate
    /// within [`MAX_SETPOINT_YAW_RATE`], a tilt limit in `(0, pi/2)`) and keeps it, or counts
    /// it as rejected. Angles end a body-rate integration; rates continue one.
    pub(super) fn receive_attitude(
        &mut self,
        sp: AttitudeSetpoint,
        at: Stamp,
        thrust_max: f32,
    ) -> Result<(), Refusal> {
        let rate_ok = |r: f32| r.is_finite() && r.abs() <= MAX_SETPOINT_YAW_RATE;
        let thrust_ok = |t: f32| t.is_finite() && (0.0..=thrust_max).contains(&t);
        let ok = match sp {
            AttitudeSetpoint::Angles(d) => {
                d.is_finite() && thrust_ok(d.thrust) && rate_ok(d.psi_rate)
            }
            AttitudeSetpoint::Rates {
                omega,
                thrust,
                tilt_max,
            } => {
                omega.iter().all(|r| rate_ok(*r))
                    && thrust_ok(thrust)
                    && tilt_max > 0.0
                    && tilt_max < core::f32::consts::FRAC_PI_2
            }
        };
        if !ok {
            self.rejected = self.rejected.saturating_add(1);
            return Err(Refusal::InvalidSetpoint);
        }
        if matches!(sp, AttitudeSetpoint::Angles(_)) || !self.attitude_newest {
            self.integrated = None;
        }
        self.attitude = Some((sp, at));
        self.attitude_newest = true;
        self.direct = None;
        Ok(())
    }

    /// Validates a setpoint and keeps it (proof of life) or counts it as rejected.
    pub(super) fn receive(
        &mut self,
        sp: OffboardSetpoint,
        at: Stamp,
        lim: &SetpointLimits,
    ) -> Result<(), Refusal> {
        if let Err(e) = check_setpoint(&sp, lim) {
            self.rejected = self.rejected.saturating_add(1);
            return Err(e);
        }
        self.last = Some((sp, at));
        self.attitude_newest = false;
        Ok(())
    }

    /// Leaving (or re-entering) a mode: nothing is fed directly until a setpoint is applied.
    pub(super) fn stop_direct(&mut self) {
        self.direct = None;
    }

    /// Points the reference at a (validated) setpoint. The shaper state is the current
    /// reference, so the change is bumpless unless the setpoint is fed directly.
    pub(super) fn apply(&mut self, sp: &OffboardSetpoint, shaper: &mut Shaper) {
        let z = Vector3::zeros();
        self.direct = match (sp.pos, sp.vel) {
            (Some(pos), Some(vel)) => Some(Direct {
                pos,
                vel,
                acc: sp.acc.unwrap_or(z),
                yaw: sp.yaw.map(|y| (y, sp.yaw_rate.unwrap_or(0.0))),
            }),
            _ => None,
        };
        let _ = match (sp.pos, sp.vel) {
            (Some(_), Some(_)) => Ok(()),
            (Some(p), None) => shaper.set_position_target(p),
            (None, Some(v)) => shaper.set_velocity_target(v),
            (None, None) => shaper.set_velocity_target(z),
        };
        let direct_yaw = self.direct.is_some_and(|d| d.yaw.is_some());
        if !direct_yaw {
            let _ = match (sp.yaw, sp.yaw_rate) {
                (Some(y), _) => shaper.set_yaw_target(y),
                (None, Some(r)) => shaper.set_yaw_rate_target(r),
                (None, None) => shaper.set_yaw_rate_target(0.0),
            };
        }
    }

    /// One tick in Offboard: the shaper steps, a direct setpoint then overrides its state.
    pub(super) fn step(&self, shaper: &mut Shaper) {
        shaper.step();
        if let Some(d) = self.direct {
            let _ = shaper.reset_xyz(d.pos, d.vel, d.acc);
            if let Some((y, r)) = d.yaw {
                let _ = shaper.reset_yaw(y, r, 0.0);
            }
        }
    }
}

/// Advances a demand's angles by FLU body rates `omega` [rad/s] over `dt` [s]: the Euler rates
/// `E(eta) omega`, roll and pitch held within `tilt_max` [rad], the yaw wrapped; `psi_rate` is
/// the yaw's rate. Offboard body rates and ACRO's sticks fly the same integration.
pub(super) fn integrate_body_rates(
    d: &mut AttitudeDemand,
    omega: &Vector3<f32>,
    dt: f32,
    tilt_max: f32,
) {
    let rates = crate::model::euler_e(&crate::model::Trig::new(&Vector3::new(
        d.phi, d.theta, d.psi,
    ))) * omega;
    let clamp = |a: f32| crate::control::clampf(a, -tilt_max, tilt_max);
    d.phi = clamp(d.phi + dt * rates.x);
    d.theta = clamp(d.theta + dt * rates.y);
    d.psi = crate::control::wrap_pi(d.psi + dt * rates.z);
    d.psi_rate = rates.z;
}

/// Every given field finite, position within `max_distance_m` of home, `|vel| <=
/// max_speed_m_s`, `|acc| <= MAX_SETPOINT_ACC`, `|yaw_rate| <=
/// MAX_SETPOINT_YAW_RATE`, and a supported combination.
fn check_setpoint(sp: &OffboardSetpoint, lim: &SetpointLimits) -> Result<(), Refusal> {
    let p = lim.params;
    let pos_ok = sp
        .pos
        .is_none_or(|v| finite3(&v) && (v - lim.home).norm() <= p.max_distance_m);
    let vel_ok = sp
        .vel
        .is_none_or(|v| finite3(&v) && v.norm() <= p.max_speed_m_s);
    let acc_ok = sp
        .acc
        .is_none_or(|v| finite3(&v) && v.norm() <= MAX_SETPOINT_ACC);
    let yaw_ok = sp.yaw.is_none_or(|y| y.is_finite());
    let rate_ok = sp
        .yaw_rate
        .is_none_or(|r| r.is_finite() && r.abs() <= MAX_SETPOINT_YAW_RATE);
    if !(pos_ok && vel_ok && acc_ok && yaw_ok && rate_ok) {
        return Err(Refusal::InvalidSetpoint);
    }
    let any_motion = sp.pos.is_some() || sp.vel.is_some() || sp.acc.is_some();
    let any_yaw = sp.yaw.is_some() || sp.yaw_rate.is_some();
    if !any_motion && !any_yaw {
        return Err(Refusal::UnsupportedSetpoint);
    }
    Ok(())
}
