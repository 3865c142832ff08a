//! What the flight manager reports to the node ([`FlightEvent`]), and the queue that holds the
//! events between ticks.

use super::mode::FlightMode;
use super::params::FenceAction;
use heapless::Vec;

/// Why the vehicle disarmed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DisarmReason {
    /// A disarm command.
    Command,
    /// A forced disarm command (in the air).
    Forced,
    /// `COM_DISARM_LAND` after landing.
    AutoLand,
    /// `COM_DISARM_PRFLT` after arming without taking off.
    AutoPreflight,
    /// The failure detector terminated the flight (the rotors stopped in the air).
    FlightTermination,
}

/// PX4's battery warning levels, lowest first (BATTERY_STATUS.charge_state order: OK, LOW,
/// CRITICAL, EMERGENCY).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum BatteryWarning {
    #[default]
    None,
    Low,
    Critical,
    Emergency,
}

/// Something the node may report (STATUSTEXT).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlightEvent {
    ModeChanged(FlightMode),
    Armed,
    Disarmed(DisarmReason),
    /// Offboard setpoints stopped for `COM_OF_LOSS_T`; the failsafe action follows (its
    /// `ModeChanged` comes right after).
    OffboardLost,
    /// Left the ground (measured height above home + the land band).
    LiftOff,
    Landed,
    TakeoffComplete,
    TrajectoryComplete,
    /// The mission's last item was reached (or it handed over to RTL).
    MissionComplete,
    /// The reference's stopping point left the geofence; the action follows.
    FenceBreach(FenceAction),
    /// No GCS HEARTBEAT for `COM_DL_LOSS_T` while armed; the `NAV_DLL_ACT` action follows.
    DataLinkLost,
    /// GCS HEARTBEATs again after a loss.
    DataLinkRegained,
    /// No MANUAL_CONTROL for `COM_RC_LOSS_T` in POSCTL; the `NAV_RCL_ACT` action follows.
    ManualControlLost,
    /// The state estimate stopped being usable (position source lost beyond the dead-reckoning
    /// limit, IMU lost); the vehicle lands.
    NavigationLost,
    /// The state estimate is usable again.
    NavigationRegained,
    /// Roll or pitch beyond `FD_FAIL_R` / `FD_FAIL_P` for their trigger time in the air; the
    /// flight is terminated (its `Disarmed(FlightTermination)` comes right after).
    AttitudeFailure,
    /// The battery reached a warning level (they only rise); the `COM_LOW_BAT_ACT` action
    /// follows in the air.
    Battery(BatteryWarning),
}

/// Events not yet handed out; when full the oldest is dropped.
#[derive(Clone, Debug)]
pub(super) struct EventQueue {
    pending: Vec<FlightEvent, 16>,
}

impl EventQueue {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        EventQueue {
            pending: Vec::new(),
        }
    }

    pub(super) fn reset(&mut self) {
        self.pending.clear();
    }

    pub(super) fn push(&mut self, e: FlightEvent) {
        if self.pending.is_full() {
            self.pending.remove(0);
        }
        let _ = self.pending.push(e);
    }

    /// The oldest events, as many as fit in a tick's output; the rest wait for the next ticks.
    pub(super) fn take_tick(&mut self) -> Vec<FlightEvent, 4> {
        let mut events = Vec::new();
        while !events.is_full() && !self.pending.is_empty() {
            let _ = events.push(self.pending.remove(0));
        }
        events
    }
}
