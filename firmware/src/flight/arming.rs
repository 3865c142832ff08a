//! Arming: the pre-arm checks and the auto-disarm timers (`COM_DISARM_LAND`,
//! `COM_DISARM_PRFLT`).

use super::events::DisarmReason;
use super::finite::state_finite;
use super::land::LandDetector;
use super::mode::FlightMode;
use super::params::FlightParams;
use super::refusal::Refusal;
use crate::control::VehicleState;

/// Arming (without force) is refused above this measured speed [m/s].
pub const ARM_MAX_SPEED: f32 = 1.0;

/// Whether the motors may run, and since when.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Arming {
    armed: bool,
    armed_at_us: u64,
}

/// What the pre-arm checks look at besides the state.
pub(super) struct ArmChecks {
    pub on_ground: bool,
    pub failsafe: bool,
    /// The battery at its critical level or below (PX4 refuses to arm then).
    pub battery_critical: bool,
    pub nav_ok: bool,
    pub mode: FlightMode,
}

impl Arming {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        Arming {
            armed: false,
            armed_at_us: 0,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Self::blank();
    }

    pub(super) fn armed(&self) -> bool {
        self.armed
    }

    pub(super) fn arm(&mut self, now_us: u64) {
        self.armed = true;
        self.armed_at_us = now_us;
    }

    pub(super) fn disarm(&mut self) {
        self.armed = false;
    }

    /// The pre-arm checks: the state finite and, without `force`, the vehicle at rest (below
    /// [`ARM_MAX_SPEED`]) on the ground, no failsafe in force, the battery above its critical
    /// level, a valid estimate, mode not Land/RTL.
    pub(super) fn check(state: &VehicleState, force: bool, c: &ArmChecks) -> Result<(), Refusal> {
        if !state_finite(state) {
            return Err(Refusal::NonFiniteState);
        }
        if force {
            return Ok(());
        }
        if !c.on_ground {
            return Err(Refusal::InAir);
        }
        if c.failsafe {
            return Err(Refusal::Failsafe);
        }
        if c.battery_critical {
            return Err(Refusal::BatteryCritical);
        }
        if !c.nav_ok {
            return Err(Refusal::NoNavigation);
        }
        if matches!(c.mode, FlightMode::Land | FlightMode::Rtl) {
            return Err(Refusal::ModeNotArmable);
        }
        let speed = state.vel.norm();
        if speed.is_nan() || speed >= ARM_MAX_SPEED {
            return Err(Refusal::Moving);
        }
        Ok(())
    }

    /// Whether an auto-disarm is due: `COM_DISARM_LAND` after landing, or `COM_DISARM_PRFLT`
    /// after arming when the vehicle never left the ground (not while a takeoff is running).
    pub(super) fn auto_disarm_due(
        &self,
        now_us: u64,
        land: &LandDetector,
        mode: FlightMode,
        p: &FlightParams,
    ) -> Option<DisarmReason> {
        if !(self.armed && land.on_ground()) {
            return None;
        }
        if let Some(t) = land.landed_at_us() {
            if p.disarm_land_us > 0 && now_us.saturating_sub(t) >= p.disarm_land_us {
                return Some(DisarmReason::AutoLand);
            }
        } else if !land.flown()
            && mode != FlightMode::Takeoff
            && p.disarm_preflight_us > 0
            && now_us.saturating_sub(self.armed_at_us) >= p.disarm_preflight_us
        {
            return Some(DisarmReason::AutoPreflight);
        }
        None
    }
}
