//! Follow me (PX4 AUTO.FOLLOW_TARGET): keep station at `FLW_TGT_DST` from a moving target
//! (FOLLOW_TARGET), at `FLW_TGT_FA` from its heading and `FLW_TGT_HT` up, nose at the target.

use super::clock::{LinkClock, Stamp};
use super::params::{FlightParams, FollowAltitude};
use super::shaper::{Goal, Shaper};
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// A target older than this is lost: the vehicle brakes and holds [us].
pub const FOLLOW_TARGET_TIMEOUT_US: u64 = 2_500_000;
/// Slowest target speed that sets its heading [m/s] (slower: the last heading is kept).
const HEADING_MIN_SPEED: f32 = 0.3;
/// The station's correction gain is `1 / (FASTEST_S + FLW_TGT_RS * RESPONSIVENESS_TIME_S)`
/// [1/s]: RS 0 closes the gap with a 1 s time constant, RS 1 with 6 s.
const FASTEST_S: f32 = 1.0;
const RESPONSIVENESS_TIME_S: f32 = 5.0;

/// What FOLLOW_TARGET says, in the paper frame (velocity zero when not given).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FollowTarget {
    pub pos: Vector3<f32>,
    pub vel: Vector3<f32>,
}

/// The target being followed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Follow {
    target: Option<(FollowTarget, Stamp, u64)>,
    /// The target's heading (paper yaw), from its velocity.
    heading: f32,
}

impl Follow {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        Follow {
            target: None,
            heading: 0.0,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Follow::blank();
    }

    /// A target fix received at `now_us`.
    pub(super) fn receive(&mut self, t: FollowTarget, at: Stamp, now_us: u64) {
        if t.vel.xy().norm() >= HEADING_MIN_SPEED {
            self.heading = t.vel.y.atan2(t.vel.x);
        }
        self.target = Some((t, at, now_us));
    }

    /// One tick: the shaper flies the target's velocity plus a correction toward the station
    /// (so a target at constant velocity is followed with no lag), the nose toward the target.
    /// With no fresh target the vehicle brakes and holds.
    pub(super) fn step(
        &mut self,
        now_us: u64,
        clock: &LinkClock,
        p: &FlightParams,
        home_z: f32,
        here: Vector3<f32>,
        shaper: &mut Shaper,
    ) {
        let fresh = self
            .target
            .filter(|(_, at, _)| clock.fresh(now_us, *at, FOLLOW_TARGET_TIMEOUT_US));
        let Some((t, _, rx_us)) = fresh else {
            let _ = shaper.set_goals(
                Goal::Velocity(0.0),
                Goal::Velocity(0.0),
                Goal::Velocity(0.0),
            );
            shaper.step();
            return;
        };
        // Where the target is now, from its last fix and velocity.
        let dt = now_us.saturating_sub(rx_us) as f32 * 1e-6;
        let pos = t.pos + t.vel * dt;
        let f = &p.follow;
        // FLW_TGT_FA: 0 in front, 180 behind, positive to the target's right (clockwise).
        let a = self.heading - f.angle_deg.to_radians();
        let (sn, cs) = crate::trig::sin_cos(a);
        let z = match f.altitude {
            FollowAltitude::Constant | FollowAltitude::Terrain => home_z + f.height_m,
            FollowAltitude::Target => pos.z + f.height_m,
        };
        let station = Vector3::new(pos.x + f.distance_m * cs, pos.y + f.distance_m * sn, z);
        let k = 1.0 / (FASTEST_S + f.responsiveness * RESPONSIVENESS_TIME_S);
        let v = t.vel + (station - shaper.sample().pos) * k;
        let _ = shaper.set_goals(
            Goal::Velocity(v.x),
            Goal::Velocity(v.y),
            Goal::Velocity(v.z),
        );
        let to_target = pos.xy() - here.xy();
        if to_target.norm() > 0.5 {
            let _ = shaper.set_yaw_target(to_target.y.atan2(to_target.x));
        }
        shaper.step();
    }
}
