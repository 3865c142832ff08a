//! C² setpoint shaper: turns a target position (or a target velocity) per axis into a reference
//! `(pos, vel, acc)` with continuous acceleration and bounded jerk, within velocity and
//! acceleration limits, re-targetable at any tick.
//!
//! # Law (per axis, discrete time, one step per controller tick)
//! A cascade of three saturated proportional loops whose linear part places a triple real pole
//! at `-omega` (so the small-signal step response is monotone: no overshoot):
//!
//! 1. desired velocity from the position error `e`: ArduPilot-style "sqrt controller",
//!    `v_des = kp e` for `|e| <= a_b / kp^2`, else `sign(e) sqrt(2 a_b (|e| - a_b / (2 kp^2)))`
//!    (continuous with a continuous slope at the junction), clamped to the velocity limit of
//!    that direction. `a_b = BRAKE_FRACTION * a_max` leaves acceleration headroom for the jerk
//!    limited loops to follow the braking curve, which is what keeps overshoot away. In velocity
//!    mode `v_des` is the (clamped) target velocity.
//! 2. desired acceleration `a_des = omega (v_des - v)`, clamped to `+-a_max`.
//! 3. jerk `j = 3 omega (a_des - a)`, clamped to `+-j_max`, then limited so `|a|` stays within
//!    `a_max` (approached at no more than `j_max`), and finally a velocity guard: the
//!    acceleration after the tick is capped so that ramping it to zero at `j_max` ends exactly
//!    at the velocity limit, which is then met from below without chattering.
//!
//! `kp = omega / 3`, `kv = omega`, `ka = 3 omega` give `(s + omega)^3` in the linear region;
//! `omega = OMEGA_PER_JERK_ACC * j_max / a_max` (bounded for the discrete loop to stay well
//! damped at the given `dt`). The state is advanced exactly for a constant jerk over the tick,
//! so position, velocity and acceleration are continuous and the jerk is bounded by `j_max`.
//!
//! # Horizontal limits: on the xy vector
//! When x and y both have position goals (or both velocity goals), each axis' limits are the
//! horizontal limits scaled by that axis' share of the displacement (resp. of the target
//! velocity), `c_i = |d_i| / |d|`. From rest (or when already moving along the new direction)
//! the two axes are then exact scaled copies of one 1-D motion: the path is a straight line and
//! the xy speed, acceleration and jerk obey the horizontal limits as vectors. The share is
//! never set below what the current motion of the axis needs (`|v_i| / v_max`,
//! `|a_i| / a_max`), so a re-target sideways mid-flight stays continuous; during such a
//! transient the xy speed may exceed the limit by up to a factor `sqrt(2)`. Mixed goals (one
//! axis position, the other velocity) use the full limits per axis.
//!
//! # Yaw
//! Same law on the yaw angle with the error wrapped to `(-pi, pi]` (shortest way); the yaw
//! state is kept wrapped to `(-pi, pi]`, so the output angle jumps by `2 pi` when it crosses
//! `+-pi` (the controller wraps its yaw error).

use crate::control::{clampf, wrap_pi};
use crate::trajectory::ReferenceSample;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Fraction of `a_max` the braking curve of the velocity law uses.
pub const BRAKE_FRACTION: f32 = 0.5;
/// `omega = OMEGA_PER_JERK_ACC * j_max / a_max` [rad/s].
pub const OMEGA_PER_JERK_ACC: f32 = 1.2;
/// Upper bound of `omega * dt` (the discrete loops stay well damped below it).
pub const MAX_OMEGA_DT: f32 = 0.1;
/// Position error below which a settled axis snaps exactly onto its target [m or rad].
const SNAP_POS: f32 = 1e-4;
const SNAP_VEL: f32 = 1e-4;
const SNAP_ACC: f32 = 1e-3;

/// Limits of the shaper (all positive and finite, see [`ShaperLimits::is_valid`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShaperLimits {
    /// Horizontal speed [m/s] (PX4 MPC_XY_VEL_MAX-like).
    pub h_vel: f32,
    /// Horizontal acceleration [m/s^2] (MPC_ACC_HOR).
    pub h_acc: f32,
    /// Horizontal jerk [m/s^3] (MPC_JERK_AUTO).
    pub h_jerk: f32,
    /// Climb speed [m/s] (MPC_Z_VEL_MAX_UP).
    pub up_vel: f32,
    /// Descent speed [m/s] (MPC_Z_VEL_MAX_DN).
    pub down_vel: f32,
    /// Vertical acceleration, both directions [m/s^2] (MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX).
    pub v_acc: f32,
    /// Vertical jerk [m/s^3] (MPC_JERK_AUTO).
    pub v_jerk: f32,
    /// Yaw rate [rad/s] (MPC_YAWRAUTO_MAX).
    pub yaw_rate: f32,
    /// Yaw acceleration [rad/s^2] (MPC_YAWRAUTO_ACC).
    pub yaw_acc: f32,
    /// Yaw jerk [rad/s^3] (no PX4 counterpart).
    pub yaw_jerk: f32,
}

impl Default for ShaperLimits {
    /// Horizontal 2 m/s, 2 m/s^2, 4 m/s^3; up 1.5 m/s, down 1 m/s, 2 m/s^2, 4 m/s^3;
    /// yaw 1 rad/s, 2 rad/s^2, 8 rad/s^3.
    fn default() -> Self {
        ShaperLimits {
            h_vel: 2.0,
            h_acc: 2.0,
            h_jerk: 4.0,
            up_vel: 1.5,
            down_vel: 1.0,
            v_acc: 2.0,
            v_jerk: 4.0,
            yaw_rate: 1.0,
            yaw_acc: 2.0,
            yaw_jerk: 8.0,
        }
    }
}

impl ShaperLimits {
    /// Every limit finite, positive and not absurd (speeds up to 100 m/s, accelerations up to
    /// 100 m/s^2, jerks up to 1000 m/s^3; yaw up to 100 rad/s, 1000 rad/s^2, 10^4 rad/s^3).
    pub fn is_valid(&self) -> bool {
        let ok = |x: f32, max: f32| x.is_finite() && x > 0.0 && x <= max;
        ok(self.h_vel, 100.0)
            && ok(self.h_acc, 100.0)
            && ok(self.h_jerk, 1000.0)
            && ok(self.up_vel, 100.0)
            && ok(self.down_vel, 100.0)
            && ok(self.v_acc, 100.0)
            && ok(self.v_jerk, 1000.0)
            && ok(self.yaw_rate, 100.0)
            && ok(self.yaw_acc, 1000.0)
            && ok(self.yaw_jerk, 10_000.0)
    }
}

/// What one axis is driven toward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Goal {
    /// Come to rest at this position [m] (yaw: angle [rad], reached the shortest way).
    Position(f32),
    /// Reach and keep this velocity [m/s] (yaw: rate [rad/s]); the position integrates it.
    Velocity(f32),
}

impl Goal {
    fn is_finite(&self) -> bool {
        match *self {
            Goal::Position(x) | Goal::Velocity(x) => x.is_finite(),
        }
    }
}

/// Position, velocity and acceleration of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct AxisState {
    pub pos: f32,
    pub vel: f32,
    pub acc: f32,
}

impl AxisState {
    fn is_finite(&self) -> bool {
        self.pos.is_finite() && self.vel.is_finite() && self.acc.is_finite()
    }
}

/// Limits of one axis after the horizontal scaling.
#[derive(Clone, Copy, Debug, PartialEq)]
struct AxisLimits {
    /// Largest velocity in the positive direction.
    v_pos: f32,
    /// Largest speed in the negative direction (positive number).
    v_neg: f32,
    acc: f32,
    jerk: f32,
    /// Loop bandwidth (from the unscaled limits).
    omega: f32,
}

impl AxisLimits {
    fn new(v_pos: f32, v_neg: f32, acc: f32, jerk: f32, dt: f32) -> Self {
        let omega = (OMEGA_PER_JERK_ACC * jerk / acc).min(MAX_OMEGA_DT / dt);
        AxisLimits {
            v_pos,
            v_neg,
            acc,
            jerk,
            omega,
        }
    }

    fn scaled(&self, c: f32) -> Self {
        AxisLimits {
            v_pos: self.v_pos * c,
            v_neg: self.v_neg * c,
            acc: self.acc * c,
            jerk: self.jerk * c,
            omega: self.omega,
        }
    }
}

/// Velocity wanted at position error `e` to come to rest at the target (sqrt controller).
fn sqrt_law(e: f32, kp: f32, a_b: f32) -> f32 {
    if a_b <= 0.0 || kp <= 0.0 {
        return 0.0;
    }
    let linear = a_b / (kp * kp);
    let m = e.abs();
    let v = if m <= linear {
        kp * m
    } else {
        (2.0 * a_b * (m - 0.5 * linear)).sqrt()
    };
    v.copysign(e)
}

/// One tick of one axis. `wrap`: the position is an angle.
fn step_axis(s: AxisState, goal: Goal, lim: &AxisLimits, dt: f32, wrap: bool) -> AxisState {
    let w = lim.omega;
    let v_des = match goal {
        Goal::Position(t) => {
            let e = if wrap { wrap_pi(t - s.pos) } else { t - s.pos };
            if e.abs() < SNAP_POS && s.vel.abs() < SNAP_VEL && s.acc.abs() < SNAP_ACC {
                return AxisState {
                    pos: if wrap { wrap_pi(t) } else { t },
                    vel: 0.0,
                    acc: 0.0,
                };
            }
            sqrt_law(e, w / 3.0, BRAKE_FRACTION * lim.acc)
        }
        Goal::Velocity(v) => v,
    };
    let v_des = clampf(v_des, -lim.v_neg, lim.v_pos);
    let a_des = clampf(w * (v_des - s.vel), -lim.acc, lim.acc);
    let jm = lim.jerk;
    let mut j = clampf(3.0 * w * (a_des - s.acc), -jm, jm);
    // Keep |a| within the limit, approaching it at no more than the jerk limit.
    j = j.min(((lim.acc - s.acc) / dt).max(-jm));
    j = j.max(((-lim.acc - s.acc) / dt).min(jm));
    // Velocity guard: never head past the velocity limit. `a1` is capped so that ramping it
    // to zero at `j_max` afterwards ends at the limit (largest root of
    // `v + (a + a1) dt / 2 + a1^2 / (2 j_max) = v_lim`).
    if jm > 0.0 {
        let cap = |v: f32, a: f32, v_lim: f32| {
            let c = v + 0.5 * a * dt - v_lim;
            let disc = 0.25 * dt * dt - 2.0 * c / jm;
            let x = if disc > 0.0 {
                jm * (disc.sqrt() - 0.5 * dt)
            } else {
                0.0
            };
            ((x.max(0.0) - a) / dt).max(-jm)
        };
        j = j.min(cap(s.vel, s.acc, lim.v_pos));
        j = j.max(-cap(-s.vel, -s.acc, lim.v_neg));
    }
    let pos = s.pos + (s.vel + (0.5 * s.acc + j * dt / 6.0) * dt) * dt;
    let next = AxisState {
        pos: if wrap { wrap_pi(pos) } else { pos },
        vel: s.vel + (s.acc + 0.5 * j * dt) * dt,
        acc: s.acc + j * dt,
    };
    if next.is_finite() {
        next
    } else {
        AxisState {
            pos: s.pos,
            vel: 0.0,
            acc: 0.0,
        }
    }
}

/// The shaper of the four axes x, y, z (paper frame, z up) and yaw.
#[derive(Clone, Debug, PartialEq)]
pub struct Shaper {
    limits: ShaperLimits,
    dt: f32,
    axes: [AxisState; 4],
    goals: [Goal; 4],
    /// Horizontal shares of x and y (see the module doc).
    scale: [f32; 2],
}

/// Why the shaper refused an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShaperError {
    /// Limits or period not finite/positive (or absurd).
    InvalidLimits,
    /// A non-finite target or state; nothing was stored.
    NonFinite,
}

impl Shaper {
    /// A shaper at rest at `start`, holding there. `dt` is the fixed step [s], in `(0, 1]`.
    pub fn new(
        limits: ShaperLimits,
        dt: f32,
        start: &ReferenceSample,
    ) -> Result<Self, ShaperError> {
        let dt_ok = dt.is_finite() && dt > 0.0 && dt <= 1.0;
        if !limits.is_valid() || !dt_ok {
            return Err(ShaperError::InvalidLimits);
        }
        let mut s = Shaper {
            limits,
            dt,
            axes: [AxisState::default(); 4],
            goals: [Goal::Velocity(0.0); 4],
            scale: [1.0; 2],
        };
        let hold = if start.is_finite() {
            *start
        } else {
            ReferenceSample::hold(Vector3::zeros(), 0.0)
        };
        s.reset(&hold)?;
        Ok(s)
    }

    /// A shaper at rest at the origin with `limits` and `dt` taken as they are (not checked):
    /// the placeholder of `FlightManager::blank`, never run before it is replaced.
    #[inline(always)]
    pub(crate) fn blank(limits: ShaperLimits, dt: f32) -> Self {
        Shaper {
            limits,
            dt,
            axes: [AxisState::default(); 4],
            goals: [Goal::Velocity(0.0); 4],
            scale: [1.0; 2],
        }
    }

    pub fn limits(&self) -> &ShaperLimits {
        &self.limits
    }

    pub fn dt(&self) -> f32 {
        self.dt
    }

    /// Replaces the limits (refused if invalid); the state is kept.
    pub fn set_limits(&mut self, limits: ShaperLimits) -> Result<(), ShaperError> {
        if !limits.is_valid() {
            return Err(ShaperError::InvalidLimits);
        }
        self.limits = limits;
        self.rescale();
        Ok(())
    }

    /// Bumpless entry: the state becomes `sample`'s pos/vel/acc and yaw/rate/acc, and every
    /// goal becomes "stop" (velocity 0: brake within the limits and hold where it stops).
    /// Refused (nothing changed) if the sample is not finite.
    pub fn reset(&mut self, sample: &ReferenceSample) -> Result<(), ShaperError> {
        if !sample.is_finite() {
            return Err(ShaperError::NonFinite);
        }
        self.reset_xyz(sample.pos, sample.vel, sample.acc)?;
        self.axes[3] = AxisState {
            pos: wrap_pi(sample.yaw),
            vel: sample.yaw_rate,
            acc: sample.yaw_acc,
        };
        self.goals[3] = Goal::Velocity(0.0);
        Ok(())
    }

    /// [`Shaper::reset`] of x, y, z only (yaw state and goal kept).
    pub fn reset_xyz(
        &mut self,
        pos: Vector3<f32>,
        vel: Vector3<f32>,
        acc: Vector3<f32>,
    ) -> Result<(), ShaperError> {
        let ok = |v: &Vector3<f32>| v.iter().all(|c| c.is_finite());
        if !(ok(&pos) && ok(&vel) && ok(&acc)) {
            return Err(ShaperError::NonFinite);
        }
        for i in 0..3 {
            self.axes[i] = AxisState {
                pos: pos[i],
                vel: vel[i],
                acc: acc[i],
            };
            self.goals[i] = Goal::Velocity(0.0);
        }
        self.rescale();
        Ok(())
    }

    /// Sets the yaw state (goal kept). Refused if non-finite.
    pub fn reset_yaw(&mut self, yaw: f32, rate: f32, acc: f32) -> Result<(), ShaperError> {
        if !(yaw.is_finite() && rate.is_finite() && acc.is_finite()) {
            return Err(ShaperError::NonFinite);
        }
        self.axes[3] = AxisState {
            pos: wrap_pi(yaw),
            vel: rate,
            acc,
        };
        Ok(())
    }

    /// Sets the goals of x, y and z (refused whole if any is non-finite).
    pub fn set_goals(&mut self, x: Goal, y: Goal, z: Goal) -> Result<(), ShaperError> {
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(ShaperError::NonFinite);
        }
        self.goals[0] = x;
        self.goals[1] = y;
        self.goals[2] = z;
        self.rescale();
        Ok(())
    }

    /// Come to rest at `target`.
    pub fn set_position_target(&mut self, target: Vector3<f32>) -> Result<(), ShaperError> {
        self.set_goals(
            Goal::Position(target.x),
            Goal::Position(target.y),
            Goal::Position(target.z),
        )
    }

    /// Reach and keep `vel` (clamped to the limits); the position integrates it.
    pub fn set_velocity_target(&mut self, vel: Vector3<f32>) -> Result<(), ShaperError> {
        self.set_goals(
            Goal::Velocity(vel.x),
            Goal::Velocity(vel.y),
            Goal::Velocity(vel.z),
        )
    }

    /// Turn to `yaw` [rad] the shortest way and stop there.
    pub fn set_yaw_target(&mut self, yaw: f32) -> Result<(), ShaperError> {
        self.set_yaw_goal(Goal::Position(yaw))
    }

    /// Turn at `rate` [rad/s] (clamped to the yaw-rate limit).
    pub fn set_yaw_rate_target(&mut self, rate: f32) -> Result<(), ShaperError> {
        self.set_yaw_goal(Goal::Velocity(rate))
    }

    pub fn set_yaw_goal(&mut self, goal: Goal) -> Result<(), ShaperError> {
        if !goal.is_finite() {
            return Err(ShaperError::NonFinite);
        }
        self.goals[3] = goal;
        Ok(())
    }

    /// Goals of x, y, z, yaw.
    pub fn goals(&self) -> [Goal; 4] {
        self.goals
    }

    /// States of x, y, z, yaw.
    pub fn axes(&self) -> [AxisState; 4] {
        self.axes
    }

    /// Horizontal shares of x and y currently applied to the horizontal limits.
    fn rescale(&mut self) {
        let (sx, sy) = (self.axes[0], self.axes[1]);
        let share = match (self.goals[0], self.goals[1]) {
            (Goal::Position(tx), Goal::Position(ty)) => Some((tx - sx.pos, ty - sy.pos)),
            (Goal::Velocity(vx), Goal::Velocity(vy)) => Some((vx, vy)),
            _ => None,
        };
        let l = &self.limits;
        self.scale = match share {
            Some((dx, dy)) => {
                let n = (dx * dx + dy * dy).sqrt();
                let floor = |s: &AxisState| (s.vel.abs() / l.h_vel).max(s.acc.abs() / l.h_acc);
                let c = |d: f32, s: &AxisState| {
                    let base = if n > 1e-6 && n.is_finite() {
                        d.abs() / n
                    } else {
                        0.0
                    };
                    let c = base.max(floor(s));
                    if c.is_finite() {
                        c.min(1.0)
                    } else {
                        1.0
                    }
                };
                [c(dx, &sx), c(dy, &sy)]
            }
            None => [1.0, 1.0],
        };
    }

    fn axis_limits(&self, i: usize) -> AxisLimits {
        let l = &self.limits;
        let dt = self.dt;
        match i {
            0 | 1 => AxisLimits::new(l.h_vel, l.h_vel, l.h_acc, l.h_jerk, dt).scaled(self.scale[i]),
            2 => AxisLimits::new(l.up_vel, l.down_vel, l.v_acc, l.v_jerk, dt),
            _ => AxisLimits::new(l.yaw_rate, l.yaw_rate, l.yaw_acc, l.yaw_jerk, dt),
        }
    }

    /// Advances one tick and returns the new reference.
    pub fn step(&mut self) -> ReferenceSample {
        for i in 0..4 {
            let lim = self.axis_limits(i);
            self.axes[i] = step_axis(self.axes[i], self.goals[i], &lim, self.dt, i == 3);
        }
        self.sample()
    }

    /// The current reference (no step).
    pub fn sample(&self) -> ReferenceSample {
        let a = &self.axes;
        ReferenceSample {
            pos: Vector3::new(a[0].pos, a[1].pos, a[2].pos),
            vel: Vector3::new(a[0].vel, a[1].vel, a[2].vel),
            acc: Vector3::new(a[0].acc, a[1].acc, a[2].acc),
            yaw: a[3].pos,
            yaw_rate: a[3].vel,
            yaw_acc: a[3].acc,
        }
    }

    /// True when every axis has reached its goal: position goals within `pos_tol` [m / rad]
    /// and at rest within `vel_tol`; velocity goals within `vel_tol` of the (clamped) target.
    /// Accelerations must be below `10 vel_tol` too.
    pub fn settled(&self, pos_tol: f32, vel_tol: f32) -> bool {
        (0..4).all(|i| {
            let s = self.axes[i];
            let lim = self.axis_limits(i);
            let still = s.acc.abs() <= 10.0 * vel_tol;
            match self.goals[i] {
                Goal::Position(t) => {
                    let e = if i == 3 {
                        wrap_pi(t - s.pos)
                    } else {
                        t - s.pos
                    };
                    e.abs() <= pos_tol && s.vel.abs() <= vel_tol && still
                }
                Goal::Velocity(v) => {
                    (clampf(v, -lim.v_neg, lim.v_pos) - s.vel).abs() <= vel_tol && still
                }
            }
        })
    }
}
