//! Go-to commands (PX4 `MAV_CMD_DO_REPOSITION`, `DO_CHANGE_ALTITUDE`, `DO_CHANGE_SPEED`):
//! fly to a point through the shaper, C² and straight in xy, and hold there in Hold; and
//! `DO_ORBIT` (see [`crate::flight::orbit`]).

use super::FlightManager;
use crate::control::wrap_pi;
use crate::flight::finite::finite3;
use crate::flight::mode::FlightMode;
use crate::flight::orbit::{Orbit, OrbitRequest};
use crate::flight::refusal::Refusal;
use crate::flight::shaper::Goal;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Slowest horizontal speed a go-to or a speed change asks for [m/s] (below it the shaper's
/// time to the target is unbounded in practice).
pub const MIN_GOTO_SPEED: f32 = 0.1;

impl FlightManager {
    /// Flies to `target` (paper frame) and holds there, in Hold (PX4: DO_REPOSITION with the
    /// change-mode flag). `yaw`: the heading to turn to (`None` keeps the current one);
    /// `speed`: the horizontal speed cap [m/s] until the next mode change (`None`: the
    /// `MPC_XY_VEL_MAX` limit). Armed, in the air, with a valid estimate; the target finite,
    /// within `max_distance_m` of home and inside the geofence.
    pub fn reposition(
        &mut self,
        target: Vector3<f32>,
        yaw: Option<f32>,
        speed: Option<f32>,
    ) -> Result<(), Refusal> {
        self.check_goto(&target, yaw, speed)?;
        self.enter(FlightMode::Hold);
        self.failsafes.active = false;
        if let Some(v) = speed {
            self.cap_speed(v);
        }
        let _ = self.shaper.set_position_target(target);
        if let Some(y) = yaw {
            let _ = self.shaper.set_yaw_target(wrap_pi(y));
        }
        Ok(())
    }

    /// Climbs or descends to `z` (paper frame, m) over the point the vehicle holds or flies to
    /// (PX4: DO_CHANGE_ALTITUDE, a reposition in altitude only).
    pub fn change_altitude(&mut self, z: f32) -> Result<(), Refusal> {
        let g = self.shaper.goals();
        let xy = |goal: Goal, here: f32| match goal {
            Goal::Position(p) => p,
            Goal::Velocity(_) => here,
        };
        let r = self.reference.pos;
        let target = Vector3::new(xy(g[0], r.x), xy(g[1], r.y), z);
        if self.mode == FlightMode::Hold {
            // Keep any speed cap of the reposition being flown.
            self.check_goto(&target, None, None)?;
            let _ = self.shaper.set_position_target(target);
            return Ok(());
        }
        self.reposition(target, None, None)
    }

    /// Caps the horizontal speed [m/s] of the flight in progress (PX4: DO_CHANGE_SPEED; the
    /// cap lasts until the next mode change). `None`: back to `MPC_XY_VEL_MAX`.
    pub fn change_speed(&mut self, speed: Option<f32>) -> Result<(), Refusal> {
        match speed {
            Some(v) if !(v.is_finite() && v >= MIN_GOTO_SPEED) => Err(Refusal::InvalidTarget),
            Some(v) => {
                self.cap_speed(v);
                self.mission.set_cruise(Some(v));
                Ok(())
            }
            None => {
                let _ = self.shaper.set_limits(self.params.shaper);
                self.mission.set_cruise(None);
                Ok(())
            }
        }
    }

    /// Flies the orbit `req` (PX4: DO_ORBIT), in Orbit mode. Armed, in the air, a valid
    /// estimate; the request within [`OrbitRequest::check`]'s limits (speed up to
    /// `MPC_XY_VEL_MAX`, centripetal acceleration against `MPC_ACC_HOR`), the circle within
    /// `max_distance_m` of home and inside the geofence (checked at 32 points).
    pub fn orbit(&mut self, req: OrbitRequest) -> Result<(), Refusal> {
        let centre = Vector3::new(req.centre.x, req.centre.y, req.z);
        self.check_goto(&centre, None, None)?;
        let s = self.params.shaper;
        req.check(s.h_vel, s.h_acc)?;
        let far = (centre - self.home).xy().norm() + req.radius > self.params.max_distance_m;
        if far {
            return Err(Refusal::InvalidTarget);
        }
        let fence = self.failsafes.geofence.fence();
        for k in 0..32 {
            let a = k as f32 * core::f32::consts::TAU / 32.0;
            let (sn, cs) = crate::trig::sin_cos(a);
            let p = centre + Vector3::new(cs, sn, 0.0) * req.radius;
            if !fence.contains(&p) {
                return Err(Refusal::OutsideFence);
            }
        }
        self.enter(FlightMode::Orbit);
        self.failsafes.active = false;
        self.orbit = Some(Orbit::start(
            req,
            &self.reference,
            &mut self.shaper,
            s.h_acc,
        ));
        Ok(())
    }

    /// The orbit being flown, and whether the vehicle is round its circle yet.
    pub fn orbit_status(&self) -> Option<(OrbitRequest, bool)> {
        self.orbit.as_ref().map(|o| (*o.request(), o.circling()))
    }

    fn check_goto(
        &self,
        target: &Vector3<f32>,
        yaw: Option<f32>,
        speed: Option<f32>,
    ) -> Result<(), Refusal> {
        if !self.armed() {
            return Err(Refusal::NotArmed);
        }
        if self.land.on_ground() {
            return Err(Refusal::OnGround);
        }
        if !self.failsafes.nav_ok() {
            return Err(Refusal::NoNavigation);
        }
        let far = (target - self.home).norm() > self.params.max_distance_m;
        let bad_yaw = yaw.is_some_and(|y| !y.is_finite());
        let bad_speed = speed.is_some_and(|v| !(v.is_finite() && v >= MIN_GOTO_SPEED));
        if !finite3(target) || far || bad_yaw || bad_speed {
            return Err(Refusal::InvalidTarget);
        }
        if !self.failsafes.geofence.fence().contains(target) {
            return Err(Refusal::OutsideFence);
        }
        Ok(())
    }

    /// The shaper's horizontal speed limit becomes `min(v, MPC_XY_VEL_MAX)` (until the next
    /// mode change).
    pub(super) fn cap_speed(&mut self, v: f32) {
        let mut limits = self.params.shaper;
        limits.h_vel = v.min(limits.h_vel);
        let _ = self.shaper.set_limits(limits);
    }
}
