//! Why a flight command was refused, with the text and the ACK kind the node reports.

/// Why a command was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The command needs the vehicle armed.
    NotArmed,
    /// Not allowed in the air (arm, disarm without force).
    InAir,
    /// Not allowed on the ground (RTL, built-in trajectories).
    OnGround,
    /// The vehicle state has a NaN/Inf.
    NonFiniteState,
    /// The vehicle moves too fast (arming, trajectory start).
    Moving,
    /// A failsafe is in force; command a mode first.
    Failsafe,
    /// Arming with the battery at its critical level or below.
    BatteryCritical,
    /// Offboard needs a valid setpoint received within `COM_OF_LOSS_T`.
    NoOffboardSignal,
    /// STABILIZED asked for without stick input (MANUAL_CONTROL) within `COM_RC_LOSS_T`.
    NoStickInput,
    /// A setpoint with a NaN/Inf or beyond `max_distance_m` / `max_speed_m_s` / the
    /// acceleration and yaw-rate bounds.
    InvalidSetpoint,
    /// A setpoint combination that is not supported (nothing, or acceleration only).
    UnsupportedSetpoint,
    /// A trajectory that is non-finite, too far, too fast or of zero/absurd duration.
    InvalidTrajectory,
    /// Trajectory mode is entered with `fly_trajectory`, not `set_mode`.
    UseFlyTrajectory,
    /// Arming is not allowed in this mode (Land, RTL).
    ModeNotArmable,
    /// Parameters failed [`FlightParams::validate`](super::FlightParams::validate).
    InvalidParams,
    /// AUTO.MISSION without a mission.
    NoMission,
    /// A mission item is too far from home or not finite.
    MissionInfeasible,
    /// Mission mode is entered with `start_mission`, not `set_mode`.
    UseStartMission,
    /// A setpoint, a mission item or a mission leg outside the geofence.
    OutsideFence,
    /// The state estimate is not valid (not aligned, position source lost).
    NoNavigation,
    /// A go-to target, heading or speed that is not finite, too far or too slow.
    InvalidTarget,
    /// An orbit whose centripetal acceleration is over the limit (`MPC_ACC_HOR` share).
    OrbitBeyondLimits,
    /// Orbit is entered with an orbit command, not `set_mode`.
    UseOrbitCommand,
}

impl Refusal {
    /// True when retrying later may succeed (COMMAND_ACK TEMPORARILY_REJECTED rather than
    /// DENIED).
    pub fn is_temporary(&self) -> bool {
        matches!(
            self,
            Refusal::NotArmed
                | Refusal::InAir
                | Refusal::OnGround
                | Refusal::Moving
                | Refusal::Failsafe
                | Refusal::NoOffboardSignal
                | Refusal::NoStickInput
                | Refusal::NonFiniteState
                | Refusal::NoNavigation
        )
    }

    /// Short text for a STATUSTEXT (ASCII, under 50 characters).
    pub fn text(&self) -> &'static str {
        match self {
            Refusal::NotArmed => "Denied: not armed",
            Refusal::InAir => "Denied: vehicle in the air",
            Refusal::OnGround => "Denied: vehicle on the ground",
            Refusal::NonFiniteState => "Denied: vehicle state invalid",
            Refusal::Moving => "Denied: vehicle moving",
            Refusal::Failsafe => "Denied: failsafe active",
            Refusal::BatteryCritical => "Arming denied: battery critical",
            Refusal::NoOffboardSignal => "Denied: no offboard setpoint",
            Refusal::NoStickInput => "Denied: no manual control input",
            Refusal::InvalidSetpoint => "Setpoint rejected: invalid",
            Refusal::UnsupportedSetpoint => "Setpoint rejected: unsupported",
            Refusal::InvalidTrajectory => "Denied: invalid trajectory",
            Refusal::UseFlyTrajectory => "Denied: use a trajectory command",
            Refusal::ModeNotArmable => "Denied: cannot arm in this mode",
            Refusal::InvalidParams => "Denied: invalid parameters",
            Refusal::NoMission => "Denied: no valid mission",
            Refusal::MissionInfeasible => "Denied: mission item too far or invalid",
            Refusal::UseStartMission => "Denied: start a mission",
            Refusal::OutsideFence => "Denied: outside the geofence",
            Refusal::NoNavigation => "Denied: no valid state estimate",
            Refusal::InvalidTarget => "Denied: target invalid, too far or too slow",
            Refusal::OrbitBeyondLimits => "Denied: orbit too tight for its speed",
            Refusal::UseOrbitCommand => "Denied: use an orbit command",
        }
    }
}
