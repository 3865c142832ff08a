//! The land detector: on the ground or in the air, from the measured state (see [`super`]).
//! A better detector (more inputs, a maybe-landed stage) replaces this part alone.

use super::params::FlightParams;
use crate::control::VehicleState;

/// What the detector decided this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Touch {
    LiftOff,
    Landed,
}

/// The land detector's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct LandDetector {
    on_ground: bool,
    /// Left the ground since arming.
    flown: bool,
    /// When the ground was reached (or Land was commanded on the ground), for COM_DISARM_LAND.
    landed_at_us: Option<u64>,
    /// Since when the detector's conditions hold.
    ground_since_us: Option<u64>,
    /// Since when the vehicle descends blind (no usable estimate, no live IMU).
    blind_since_us: Option<u64>,
}

/// What the detector looks at besides the measured state.
pub(super) struct LandInputs<'a> {
    pub params: &'a FlightParams,
    pub home_z: f32,
    pub reference_z: f32,
    /// Descending on purpose (Land, RTL's last leg, a mission's LAND).
    pub descending: bool,
    /// Whether the state estimate is usable.
    pub nav_ok: bool,
    /// Without a usable estimate, what a live IMU says ([`GroundHint`]); `None`: no live
    /// IMU either.
    pub ground_hint: Option<GroundHint>,
}

/// The IMU's view of ground contact, for a vehicle without a usable estimate: at rest (specific
/// force within 15 % of g, no rotation) while the rotor pushes less than 85 % of the hover
/// thrust, which only the ground can make up for (steady descent reads g too, but at hover
/// thrust).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GroundHint {
    Resting,
    Moving,
}

impl LandDetector {
    /// On the ground, never flown (as at boot).
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        LandDetector {
            on_ground: true,
            flown: false,
            landed_at_us: None,
            ground_since_us: None,
            blind_since_us: None,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Self::blank();
    }

    pub(super) fn on_ground(&self) -> bool {
        self.on_ground
    }

    pub(super) fn flown(&self) -> bool {
        self.flown
    }

    /// When the ground was reached (or Land was commanded on the ground).
    pub(super) fn landed_at_us(&self) -> Option<u64> {
        self.landed_at_us
    }

    /// Arming: on the ground, not flown since.
    pub(super) fn armed(&mut self) {
        *self = Self::blank();
    }

    /// Disarmed counts as on the ground (as PX4's land detector does).
    pub(super) fn disarmed(&mut self) {
        self.on_ground = true;
        self.landed_at_us = None;
        self.ground_since_us = None;
    }

    /// Land commanded on the ground while armed: COM_DISARM_LAND counts from now.
    pub(super) fn land_commanded(&mut self, now_us: u64) {
        if self.landed_at_us.is_none() {
            self.landed_at_us = Some(now_us);
        }
    }

    /// One tick with a finite measured state.
    pub(super) fn update(
        &mut self,
        now_us: u64,
        state: &VehicleState,
        inp: &LandInputs,
    ) -> Option<Touch> {
        let p = inp.params;
        let tol = p.land_alt_tolerance_m;
        if self.on_ground {
            // Without a valid estimate the height cannot tell a lift-off (a frozen or drifting
            // estimate would make the detector flip between landed and flying).
            if inp.nav_ok && state.pos.z > inp.home_z + tol {
                self.on_ground = false;
                self.flown = true;
                self.landed_at_us = None;
                self.ground_since_us = None;
                return Some(Touch::LiftOff);
            }
            return None;
        }
        let near_home =
            (state.pos.z - inp.home_z).abs() < tol && inp.reference_z < inp.home_z + tol;
        let stalled = inp.descending && inp.reference_z < state.pos.z - 2.0 * tol;
        let blind = !inp.nav_ok && inp.ground_hint.is_none();
        if !blind {
            self.blind_since_us = None;
        }
        let on_ground = if inp.nav_ok {
            state.vel.z.abs() < p.land_vz_max_m_s && (near_home || stalled)
        } else if blind {
            // No sensor can tell: down once the descent from the last known height has had
            // half as long again as it needs, plus 5 s (a vehicle without an IMU cannot hold
            // its attitude either: it is down by then, one way or another).
            let since = *self.blind_since_us.get_or_insert(now_us);
            let height = (state.pos.z - inp.home_z).max(0.0);
            // Saturating: a height near f32::MAX is u64::MAX microseconds (found by fuzzing).
            let due_us = ((1.5 * height / p.land_speed_m_s * 1e6) as u64).saturating_add(5_000_000);
            now_us.saturating_sub(since) >= due_us
        } else {
            // The estimate cannot tell (a frozen one shows a vehicle at rest wherever it froze:
            // it made landings in the air): only the live IMU can.
            inp.ground_hint == Some(GroundHint::Resting)
        };
        if on_ground {
            let since = *self.ground_since_us.get_or_insert(now_us);
            if now_us.saturating_sub(since) >= p.land_detect_us {
                self.on_ground = true;
                self.landed_at_us = Some(now_us);
                self.ground_since_us = None;
                return Some(Touch::Landed);
            }
        } else {
            self.ground_since_us = None;
        }
        None
    }
}
