//! Failsafes: the watches (geofence, GCS data link, navigation; offboard loss is watched by
//! the offboard part) that trip, and the [`Reaction`] the flight manager then carries out.
//! A new watch (a battery check) is one more field of [`Failsafes`] and one more check in
//! `FlightManager::check_failsafes`.

use super::clock::{LinkClock, Stamp};
use super::events::{BatteryWarning, FlightEvent};
use super::geofence::GeofenceWatch;
use super::params::{
    FenceAction, FlightParams, LinkLossAction, LowBatteryAction, OffboardLossAction,
};
use crate::trajectory::ReferenceSample;

/// What the flight manager does when a failsafe trips (then the failsafe flag is set).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Reaction {
    /// Hold, unless holding already.
    Hold,
    /// Hold, unless holding or landing already.
    HoldUnlessLanding,
    /// RTL (Hold if RTL is refused), unless returning already.
    Return,
    /// Land where it is, unless landing already.
    Land,
}

impl Reaction {
    /// `GF_ACTION`; None for no reaction (Warning only reports).
    pub(super) fn for_fence(a: FenceAction) -> Option<Reaction> {
        match a {
            FenceAction::None | FenceAction::Warning => None,
            FenceAction::Hold => Some(Reaction::HoldUnlessLanding),
            FenceAction::Return => Some(Reaction::Return),
            FenceAction::Land => Some(Reaction::Land),
        }
    }

    /// `NAV_DLL_ACT`.
    pub(super) fn for_link(a: LinkLossAction) -> Option<Reaction> {
        match a {
            LinkLossAction::Off => None,
            LinkLossAction::Hold => Some(Reaction::Hold),
            LinkLossAction::Return => Some(Reaction::Return),
            LinkLossAction::Land => Some(Reaction::Land),
        }
    }

    /// `COM_OBL_RC_ACT`.
    pub(super) fn for_offboard_loss(a: OffboardLossAction) -> Reaction {
        match a {
            OffboardLossAction::Hold => Reaction::Hold,
            OffboardLossAction::Land => Reaction::Land,
        }
    }
}

/// A failsafe that tripped: the event to report, then the reaction (None: report only).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Trip {
    pub event: FlightEvent,
    pub reaction: Option<Reaction>,
}

/// The GCS data-link watchdog (`COM_DL_LOSS_T`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct LinkWatch {
    /// The last GCS HEARTBEAT.
    last_gcs: Option<Stamp>,
    lost: bool,
}

impl LinkWatch {
    #[inline(always)]
    const fn blank() -> Self {
        LinkWatch {
            last_gcs: None,
            lost: false,
        }
    }

    /// A HEARTBEAT from a ground station; true if it ends a loss.
    pub(super) fn heartbeat(&mut self, at: Stamp) -> bool {
        self.last_gcs = Some(at);
        core::mem::replace(&mut self.lost, false)
    }

    /// A new loss: a GCS was seen and no HEARTBEAT for `COM_DL_LOSS_T` on either clock (the
    /// offboard watchdog's rule). True once per loss.
    pub(super) fn new_loss(&mut self, now_us: u64, clock: &LinkClock, p: &FlightParams) -> bool {
        let Some(at) = self.last_gcs else {
            return false;
        };
        if self.lost || p.link_loss_action == LinkLossAction::Off {
            return false;
        }
        if clock.fresh(now_us, at, p.link_loss_timeout_us) {
            return false;
        }
        self.lost = true;
        true
    }
}

/// The failsafe watches and the failsafe flag.
#[derive(Clone, Debug)]
pub(super) struct Failsafes {
    /// A failsafe acted; cleared by the next accepted mode command.
    pub active: bool,
    pub geofence: GeofenceWatch,
    pub link: LinkWatch,
    /// Whether the state estimate is usable (always, when the vehicle flies on the truth).
    nav_ok: bool,
    /// The battery monitor's level, and the highest one reported.
    battery: BatteryWarning,
    battery_reported: BatteryWarning,
}

impl Failsafes {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        Failsafes {
            active: false,
            geofence: GeofenceWatch::blank(),
            link: LinkWatch::blank(),
            nav_ok: true,
            battery: BatteryWarning::None,
            battery_reported: BatteryWarning::None,
        }
    }

    /// Back to [`Failsafes::blank`], in place.
    pub(super) fn reset(&mut self) {
        self.active = false;
        self.geofence.reset();
        self.link = LinkWatch::blank();
        self.nav_ok = true;
        self.battery = BatteryWarning::None;
        self.battery_reported = BatteryWarning::None;
    }

    /// The battery at its critical level or below.
    pub(super) fn battery_critical(&self) -> bool {
        self.battery >= BatteryWarning::Critical
    }

    pub(super) fn set_battery(&mut self, level: BatteryWarning) {
        self.battery = level;
    }

    /// The battery watch: a level above the last reported trips `COM_LOW_BAT_ACT` in the air
    /// (low: a warning only; critical: land, or return; emergency: land).
    pub(super) fn check_battery(&mut self, in_air: bool, p: &FlightParams) -> Option<Trip> {
        if self.battery <= self.battery_reported {
            return None;
        }
        self.battery_reported = self.battery;
        let reaction = match (self.battery, p.low_battery_action) {
            (BatteryWarning::None | BatteryWarning::Low, _) | (_, LowBatteryAction::Warn) => None,
            (BatteryWarning::Critical, LowBatteryAction::ReturnThenLand) => Some(Reaction::Return),
            (BatteryWarning::Critical | BatteryWarning::Emergency, _) => Some(Reaction::Land),
        };
        Some(Trip {
            event: FlightEvent::Battery(self.battery),
            reaction: reaction.filter(|_| in_air),
        })
    }

    pub(super) fn nav_ok(&self) -> bool {
        self.nav_ok
    }

    /// The estimator's verdict; true if it changed.
    pub(super) fn set_nav(&mut self, ok: bool) -> bool {
        core::mem::replace(&mut self.nav_ok, ok) != ok
    }

    /// The geofence watch in the air: a new predicted breach trips `GF_ACTION` (None: off).
    pub(super) fn check_fence(
        &mut self,
        on_ground: bool,
        r: &ReferenceSample,
        p: &FlightParams,
    ) -> Option<Trip> {
        if !self.geofence.new_breach(on_ground, r, p) || p.fence_action == FenceAction::None {
            return None;
        }
        Some(Trip {
            event: FlightEvent::FenceBreach(p.fence_action),
            reaction: Reaction::for_fence(p.fence_action),
        })
    }

    /// The data-link watch: a new loss trips `NAV_DLL_ACT` (reported only on the ground).
    pub(super) fn check_link(
        &mut self,
        now_us: u64,
        on_ground: bool,
        clock: &LinkClock,
        p: &FlightParams,
    ) -> Option<Trip> {
        if !self.link.new_loss(now_us, clock, p) {
            return None;
        }
        Some(Trip {
            event: FlightEvent::DataLinkLost,
            reaction: if on_ground {
                None
            } else {
                Reaction::for_link(p.link_loss_action)
            },
        })
    }
}
