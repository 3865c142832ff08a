//! Return to launch: climb (xy braking) to the return height, fly straight to over home or
//! the nearest rally point, then descend as Land.

use super::finite::finite3;
use super::mode::{LEG_POS_TOL, LEG_VEL_TOL};
use super::shaper::{Goal, Shaper};
use crate::mission::RALLY_CAPACITY;
use heapless::Vec;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// RTL's leg, its height and target, and the rally points it may return to.
#[derive(Clone, Debug)]
pub(super) struct Rtl {
    phase: RtlPhase,
    alt: f32,
    target: Vector3<f32>,
    /// Rally points (local frame): RTL goes to the nearest of home and these.
    rally: Vec<Vector3<f32>, RALLY_CAPACITY>,
}

impl Rtl {
    #[inline(always)]
    pub(super) fn blank() -> Self {
        Rtl {
            phase: RtlPhase::Climb,
            alt: 0.0,
            target: Vector3::zeros(),
            rally: Vec::new(),
        }
    }

    /// No rally points, the target at `home`.
    pub(super) fn reset(&mut self, home: Vector3<f32>) {
        self.phase = RtlPhase::Climb;
        self.alt = home.z;
        self.target = home;
        self.rally.clear();
    }

    /// Replaces the rally points (non-finite ones are skipped).
    pub(super) fn set_rally_points(&mut self, points: &[Vector3<f32>]) {
        self.rally.clear();
        for p in points.iter().filter(|p| finite3(p)) {
            let _ = self.rally.push(*p);
        }
    }

    pub(super) fn rally_points(&self) -> &[Vector3<f32>] {
        &self.rally
    }

    /// Where RTL returns to (home or the nearest rally point).
    pub(super) fn target(&self) -> Vector3<f32> {
        self.target
    }

    /// On the last leg (descending to land).
    pub(super) fn descending(&self) -> bool {
        self.phase == RtlPhase::Descend
    }

    /// Starts the climb from the reference at `here` to `max(z, home z + return_alt_m)`; the
    /// shaper climbs holding xy.
    pub(super) fn start(
        &mut self,
        shaper: &mut Shaper,
        here: Vector3<f32>,
        home: Vector3<f32>,
        return_alt_m: f32,
    ) {
        self.phase = RtlPhase::Climb;
        self.alt = here.z.max(home.z + return_alt_m);
        let _ = shaper.set_goals(
            Goal::Velocity(0.0),
            Goal::Velocity(0.0),
            Goal::Position(self.alt),
        );
        // Return to the nearest of home and the rally points (horizontally).
        let d = |p: &Vector3<f32>| (p.xy() - here.xy()).norm();
        let mut target = home;
        for r in self.rally.iter() {
            if d(r) < d(&target) {
                target = *r;
            }
        }
        self.target = target;
    }

    /// One tick: when a leg is done the next starts (the descent at `land_speed_m_s`).
    pub(super) fn step(&mut self, shaper: &mut Shaper, land_speed_m_s: f32) {
        shaper.step();
        if self.phase == RtlPhase::Descend || !shaper.settled(LEG_POS_TOL, LEG_VEL_TOL) {
            return;
        }
        let _ = if self.phase == RtlPhase::Climb {
            self.phase = RtlPhase::Return;
            shaper.set_position_target(Vector3::new(self.target.x, self.target.y, self.alt))
        } else {
            self.phase = RtlPhase::Descend;
            shaper.set_velocity_target(Vector3::new(0.0, 0.0, -land_speed_m_s))
        };
    }
}
