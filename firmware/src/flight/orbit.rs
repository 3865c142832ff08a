//! Orbit (PX4 `MAV_CMD_DO_ORBIT`): fly to the nearest point of a horizontal circle through the
//! shaper, then round it with the angular rate ramped up C² (a quintic smoothstep: position,
//! velocity and acceleration continuous), the heading as asked.

use super::mode::{LEG_POS_TOL, LEG_VEL_TOL};
use super::refusal::Refusal;
use super::shaper::Shaper;
use crate::control::{clampf, wrap_pi};
use crate::trajectory::ReferenceSample;
use crate::trig;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector2, Vector3};

/// Smallest and largest radius flown [m] (PX4's orbit flies 1 m .. 1 km as well).
pub const ORBIT_RADIUS_MIN: f32 = 1.0;
pub const ORBIT_RADIUS_MAX: f32 = 1000.0;
/// Share of `MPC_ACC_HOR` the centripetal acceleration may take (the rest is margin for the
/// speed ramp and for tracking).
pub const ORBIT_CENTRIPETAL_SHARE: f32 = 0.8;
/// Share of `MPC_ACC_HOR` the tangential ramp peaks at.
const RAMP_ACC_SHARE: f32 = 0.5;

/// ORBIT_YAW_BEHAVIOUR.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OrbitYaw {
    /// 0: the nose points at the centre (PX4's default).
    FaceCentre,
    /// 1: the heading at the start is kept.
    InitialHeading,
    /// 2: yaw is not controlled (held where it is).
    Uncontrolled,
    /// 3: the nose points along the direction of flight.
    Tangent,
}

/// An orbit as asked (paper frame: x North, y West, z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitRequest {
    pub centre: Vector2<f32>,
    pub z: f32,
    /// Radius [m], > 0.
    pub radius: f32,
    /// Seen from above (PX4: a positive radius).
    pub clockwise: bool,
    /// Tangential speed [m/s], > 0.
    pub speed: f32,
    pub yaw: OrbitYaw,
    /// Number of turns; 0 circles until another mode is commanded.
    pub turns: f32,
}

impl OrbitRequest {
    /// Refused: not finite, radius out of `[1, 1000]` m, speed not in `(0, max_speed]`, turns
    /// negative, or a centripetal acceleration `v^2 / r` over `ORBIT_CENTRIPETAL_SHARE * h_acc`.
    pub fn check(&self, max_speed: f32, h_acc: f32) -> Result<(), Refusal> {
        let finite = self.centre.iter().all(|c| c.is_finite())
            && self.z.is_finite()
            && self.radius.is_finite()
            && self.speed.is_finite()
            && self.turns.is_finite();
        let radius_ok = (ORBIT_RADIUS_MIN..=ORBIT_RADIUS_MAX).contains(&self.radius);
        let speed_ok = self.speed > 0.0 && self.speed <= max_speed;
        if !(finite && radius_ok && speed_ok && self.turns >= 0.0) {
            return Err(Refusal::InvalidTarget);
        }
        if self.speed * self.speed / self.radius > ORBIT_CENTRIPETAL_SHARE * h_acc {
            return Err(Refusal::OrbitBeyondLimits);
        }
        Ok(())
    }

    /// Counter-clockwise angular rate [rad/s] (negative clockwise).
    fn omega(&self) -> f32 {
        let w = self.speed / self.radius;
        if self.clockwise {
            -w
        } else {
            w
        }
    }

    /// The point of the circle at angle `theta` (CCW from North).
    fn point(&self, theta: f32) -> Vector3<f32> {
        let (s, c) = trig::sin_cos(theta);
        Vector3::new(
            self.centre.x + self.radius * c,
            self.centre.y + self.radius * s,
            self.z,
        )
    }

    /// The heading at angle `theta` (`None`: keep the start's).
    fn heading(&self, theta: f32) -> Option<f32> {
        use core::f32::consts::{FRAC_PI_2, PI};
        match self.yaw {
            OrbitYaw::FaceCentre => Some(wrap_pi(theta + PI)),
            OrbitYaw::Tangent => Some(wrap_pi(if self.clockwise {
                theta - FRAC_PI_2
            } else {
                theta + FRAC_PI_2
            })),
            OrbitYaw::InitialHeading | OrbitYaw::Uncontrolled => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Flying (shaped) to the entry point, turning to the start heading.
    Approach { theta0: f32 },
    /// Round the circle since `start_us` from `theta0`. `theta` is the angle now (wrapped),
    /// `swept` the angle flown; after the ramp both advance by `omega dt` of the integer
    /// clock (a closed form in `t` would lose precision in f32 within hours). `offset` (the
    /// reference minus the entry point at the switch, millimetres) fades out during the ramp.
    Circle {
        start_us: u64,
        last_us: u64,
        theta0: f32,
        theta: f32,
        swept: f32,
        yaw0: f32,
        offset: Vector3<f32>,
    },
}

/// The orbit being flown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Orbit {
    req: OrbitRequest,
    phase: Phase,
    /// Length of the angular-rate ramp [us].
    ramp_us: u64,
}

/// The ramp at `tau` in `[0, 1]`: `S = ∫ s` (the angle profile, `S(1) = 1/2`), the quintic
/// smoothstep `s` (the rate profile) and `s'`.
fn ramp(tau: f32) -> (f32, f32, f32) {
    let t = clampf(tau, 0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    let big_s = t2 * t2 * (2.5 - 3.0 * t + t2);
    let s = t3 * (10.0 - 15.0 * t + 6.0 * t2);
    let ds = 30.0 * t2 * (1.0 - t) * (1.0 - t);
    (big_s, s, ds)
}

impl Orbit {
    /// Starts the approach from the reference `from`: to the circle's nearest point, the
    /// heading turning to the circle's start heading.
    pub(super) fn start(
        req: OrbitRequest,
        from: &ReferenceSample,
        shaper: &mut Shaper,
        h_acc: f32,
    ) -> Orbit {
        let d = from.pos.xy() - req.centre;
        let theta0 = if d.norm() > 1e-3 { d.y.atan2(d.x) } else { 0.0 };
        let _ = shaper.set_position_target(req.point(theta0));
        if let Some(y) = req.heading(theta0) {
            let _ = shaper.set_yaw_target(y);
        }
        // The rate ramp's peak tangential acceleration, 1.875 v / T, is RAMP_ACC_SHARE h_acc.
        let ramp_s = 1.875 * req.speed / (RAMP_ACC_SHARE * h_acc);
        Orbit {
            req,
            phase: Phase::Approach { theta0 },
            ramp_us: (ramp_s * 1e6) as u64,
        }
    }

    pub(super) fn request(&self) -> &OrbitRequest {
        &self.req
    }

    /// Whether the vehicle is round the circle (not approaching it).
    pub(super) fn circling(&self) -> bool {
        matches!(self.phase, Phase::Circle { .. })
    }

    /// One tick; returns true when the asked number of turns has been flown.
    pub(super) fn step(&mut self, now_us: u64, shaper: &mut Shaper) -> bool {
        match self.phase {
            Phase::Approach { theta0 } => {
                shaper.step();
                if shaper.settled(LEG_POS_TOL * 0.2, LEG_VEL_TOL * 0.2) {
                    let r = shaper.sample();
                    self.phase = Phase::Circle {
                        start_us: now_us,
                        last_us: now_us,
                        theta0,
                        theta: theta0,
                        swept: 0.0,
                        yaw0: r.yaw,
                        offset: r.pos - self.req.point(theta0),
                    };
                }
                false
            }
            Phase::Circle { .. } => self.circle(now_us, shaper),
        }
    }

    fn circle(&mut self, now_us: u64, shaper: &mut Shaper) -> bool {
        let Phase::Circle {
            start_us,
            last_us,
            theta0,
            theta,
            swept,
            yaw0,
            offset,
        } = &mut self.phase
        else {
            return false;
        };
        let w = self.req.omega();
        let t_us = now_us.saturating_sub(*start_us);
        let ramp_t = self.ramp_us as f32 * 1e-6;
        let (w_now, dw, fade, dfade) = if t_us < self.ramp_us {
            let tau = t_us as f32 / self.ramp_us as f32;
            let (big_s, s, ds) = ramp(tau);
            *swept = (w * ramp_t * big_s).abs();
            *theta = wrap_pi(*theta0 + w * ramp_t * big_s);
            (w * s, w * ds / ramp_t, 1.0 - s, -ds / ramp_t)
        } else {
            let dt = now_us.saturating_sub(*last_us) as f32 * 1e-6;
            *theta = wrap_pi(*theta + w * dt);
            *swept += w.abs() * dt;
            (w, 0.0, 0.0, 0.0)
        };
        *last_us = now_us;
        let (sn, cs) = trig::sin_cos(*theta);
        let r = self.req.radius;
        let radial = Vector3::new(cs, sn, 0.0);
        let tangent = Vector3::new(-sn, cs, 0.0);
        // The offset's second derivative is left out: it is millimetres over seconds.
        let pos = self.req.point(*theta) + *offset * fade;
        let vel = tangent * (r * w_now) + *offset * dfade;
        let acc = tangent * (r * dw) - radial * (r * w_now * w_now);
        let _ = shaper.reset_xyz(pos, vel, acc);
        let _ = match self.req.heading(*theta) {
            Some(y) => shaper.reset_yaw(y, w_now, dw),
            None => shaper.reset_yaw(*yaw0, 0.0, 0.0),
        };
        self.req.turns > 0.0 && *swept >= self.req.turns * core::f32::consts::TAU
    }
}
