//! PX4's flight-mode numbering (docs/mavlink-wire.md section 1) and the texts the node reports
//! flight events with.

use crate::flight::{BatteryWarning, FenceAction, FlightEvent, FlightMode};
use smh_dialect::smh::MavSeverity;

/// One PX4 mode: what this vehicle calls it, PX4's (main, sub) numbers
/// (docs/mavlink-wire.md section 1) and the name the console and STATUSTEXT use.
pub struct Px4Mode {
    pub mode: FlightMode,
    pub main: u32,
    pub sub: u32,
    pub name: &'static str,
}

/// The one PX4 mode table: HEARTBEAT encoding, DO_SET_MODE / SET_MODE decoding and names.
/// A built-in trajectory flies as AUTO.MISSION too (the mode clients show for "flying a
/// plan"); a mode request 4/4 means the mission.
pub const PX4_MODES: [Px4Mode; 14] = [
    Px4Mode {
        mode: FlightMode::Posctl,
        main: 3,
        sub: 0,
        name: "POSCTL",
    },
    Px4Mode {
        mode: FlightMode::Hold,
        main: 4,
        sub: 3,
        name: "HOLD",
    },
    Px4Mode {
        mode: FlightMode::Stabilized,
        main: 7,
        sub: 0,
        name: "STABILIZED",
    },
    Px4Mode {
        mode: FlightMode::Altctl,
        main: 2,
        sub: 0,
        name: "ALTCTL",
    },
    Px4Mode {
        mode: FlightMode::Acro,
        main: 5,
        sub: 0,
        name: "ACRO",
    },
    // PX4 flies a multicopter's MANUAL as STABILIZED; the heartbeat then says STABILIZED.
    Px4Mode {
        mode: FlightMode::Stabilized,
        main: 1,
        sub: 0,
        name: "MANUAL",
    },
    Px4Mode {
        mode: FlightMode::Takeoff,
        main: 4,
        sub: 2,
        name: "TAKEOFF",
    },
    Px4Mode {
        mode: FlightMode::Land,
        main: 4,
        sub: 6,
        name: "LAND",
    },
    Px4Mode {
        mode: FlightMode::Rtl,
        main: 4,
        sub: 5,
        name: "RTL",
    },
    Px4Mode {
        mode: FlightMode::Mission,
        main: 4,
        sub: 4,
        name: "MISSION",
    },
    Px4Mode {
        mode: FlightMode::FollowMe,
        main: 4,
        sub: 8,
        name: "FOLLOW_TARGET",
    },
    Px4Mode {
        mode: FlightMode::Trajectory,
        main: 4,
        sub: 4,
        name: "TRAJECTORY",
    },
    // After POSCTL: a mode request 3/1 is POSCTL (PX4 enters an orbit only by DO_ORBIT).
    Px4Mode {
        mode: FlightMode::Orbit,
        main: 3,
        sub: 1,
        name: "ORBIT",
    },
    Px4Mode {
        mode: FlightMode::Offboard,
        main: 6,
        sub: 0,
        name: "OFFBOARD",
    },
];

fn px4_entry(mode: FlightMode) -> &'static Px4Mode {
    PX4_MODES
        .iter()
        .find(|m| m.mode == mode)
        .unwrap_or(&PX4_MODES[1])
}

/// PX4's custom_mode encoding: `main << 16 | sub << 24`.
pub fn px4_custom_mode(mode: FlightMode) -> u32 {
    let e = px4_entry(mode);
    (e.main << 16) | (e.sub << 24)
}

/// `(main, sub)` of PX4's mode numbering.
pub fn px4_mode_numbers(mode: FlightMode) -> (u32, u32) {
    let e = px4_entry(mode);
    (e.main, e.sub)
}

/// The mode a PX4 (main, sub) request asks for (POSCTL and OFFBOARD ignore the sub mode);
/// `None` for modes this vehicle does not fly (MANUAL, ALTCTL, ACRO, STABILIZED, ...).
pub fn mode_from_px4(main: u32, sub: u32) -> Option<FlightMode> {
    PX4_MODES
        .iter()
        .find(|m| m.main == main && (m.sub == sub || matches!(main, 3 | 6)))
        .map(|m| m.mode)
}

/// The name of a HEARTBEAT custom_mode ("?" if unknown).
pub fn px4_mode_name(custom_mode: u32) -> &'static str {
    let (main, sub) = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF);
    PX4_MODES
        .iter()
        .find(|m| m.main == main && m.sub == sub)
        .map_or("?", |m| m.name)
}

fn mode_text(m: FlightMode) -> &'static str {
    match m {
        FlightMode::Hold => "Mode: HOLD",
        FlightMode::Posctl => "Mode: POSCTL",
        FlightMode::Takeoff => "Mode: TAKEOFF",
        FlightMode::Land => "Mode: LAND",
        FlightMode::Rtl => "Mode: RTL",
        FlightMode::Offboard => "Mode: OFFBOARD",
        FlightMode::Trajectory => "Mode: TRAJECTORY",
        FlightMode::Mission => "Mode: MISSION",
        FlightMode::Orbit => "Mode: ORBIT",
        FlightMode::FollowMe => "Mode: FOLLOW TARGET",
        FlightMode::Stabilized => "Mode: STABILIZED",
        FlightMode::Altctl => "Mode: ALTCTL",
        FlightMode::Acro => "Mode: ACRO",
    }
}

/// The STATUSTEXT a flight event is reported with; `mode` is the flight mode after it.
pub(super) fn event_text(e: &FlightEvent, mode: FlightMode) -> (MavSeverity, &'static str) {
    use MavSeverity::*;
    match e {
        FlightEvent::ModeChanged(m) => (MAV_SEVERITY_INFO, mode_text(*m)),
        FlightEvent::Armed => (MAV_SEVERITY_INFO, "Armed"),
        FlightEvent::Disarmed(_) => (MAV_SEVERITY_INFO, "Disarmed"),
        FlightEvent::OffboardLost => (MAV_SEVERITY_WARNING, "Failsafe: offboard setpoints lost"),
        FlightEvent::Landed => (MAV_SEVERITY_INFO, "Landing detected"),
        FlightEvent::TakeoffComplete => (MAV_SEVERITY_INFO, "Takeoff complete"),
        FlightEvent::TrajectoryComplete => (MAV_SEVERITY_INFO, "Trajectory complete"),
        FlightEvent::LiftOff => (MAV_SEVERITY_INFO, "Lift-off"),
        FlightEvent::MissionComplete => (MAV_SEVERITY_INFO, "Mission finished"),
        FlightEvent::FenceBreach(a) => (
            MAV_SEVERITY_CRITICAL,
            match a {
                FenceAction::Warning | FenceAction::None => "Geofence breach predicted",
                FenceAction::Hold => "Geofence breach predicted: holding",
                FenceAction::Return => "Geofence breach predicted: returning",
                FenceAction::Land => "Geofence breach predicted: landing",
            },
        ),
        FlightEvent::DataLinkLost => (MAV_SEVERITY_CRITICAL, "Failsafe: GCS data link lost"),
        FlightEvent::DataLinkRegained => (MAV_SEVERITY_INFO, "GCS data link regained"),
        FlightEvent::ManualControlLost => (MAV_SEVERITY_CRITICAL, "Failsafe: manual control lost"),
        // Landing only if it was in the air (set_navigation switched to Land).
        FlightEvent::NavigationLost if mode == FlightMode::Land => (
            MAV_SEVERITY_CRITICAL,
            "Failsafe: no valid position estimate, landing",
        ),
        FlightEvent::NavigationLost => (
            MAV_SEVERITY_CRITICAL,
            "Failsafe: no valid position estimate",
        ),
        FlightEvent::NavigationRegained => (MAV_SEVERITY_INFO, "Position estimate valid"),
        FlightEvent::AttitudeFailure => (
            MAV_SEVERITY_EMERGENCY,
            "Attitude failure detected: flight termination",
        ),
        // PX4's commander words; the action as the mode after the event says.
        FlightEvent::Battery(level) => match (level, mode) {
            (BatteryWarning::Emergency, FlightMode::Land) => {
                (MAV_SEVERITY_EMERGENCY, "Emergency battery level! Landing")
            }
            (BatteryWarning::Emergency, _) => {
                (MAV_SEVERITY_EMERGENCY, "Emergency battery level! Land now")
            }
            (BatteryWarning::Critical, FlightMode::Rtl) => (
                MAV_SEVERITY_CRITICAL,
                "Critical battery level! Executing RTL",
            ),
            (BatteryWarning::Critical, FlightMode::Land) => {
                (MAV_SEVERITY_CRITICAL, "Critical battery level! Landing")
            }
            (BatteryWarning::Critical, _) => (
                MAV_SEVERITY_CRITICAL,
                "Critical battery level! Landing advised",
            ),
            _ => (MAV_SEVERITY_WARNING, "Low battery level! Return advised"),
        },
    }
}
