//! The flight mode, the landed state and the leg tolerances: plain values the flight
//! manager (`modes`) and its parts share, kept here so that the parts need not use the
//! manager.

/// Tolerances at which a shaper-driven leg (takeoff, RTL climb and return) counts as done.
pub(super) const LEG_POS_TOL: f32 = 0.05;
pub(super) const LEG_VEL_TOL: f32 = 0.05;

/// Flight modes (PX4 names in the docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlightMode {
    /// AUTO.LOITER: brake smoothly and hold the position where the reference stops. Boot mode.
    Hold,
    /// AUTO.TAKEOFF: climb to home + `MIS_TAKEOFF_ALT`, then Hold.
    Takeoff,
    /// AUTO.LAND: descend at `MPC_LAND_SPEED` where it is, detect the ground, auto-disarm.
    Land,
    /// OFFBOARD: follow [`OffboardSetpoint`](super::OffboardSetpoint)s.
    Offboard,
    /// AUTO.RTL: climb, return over home, land.
    Rtl,
    /// A built-in trajectory (entered only through
    /// [`FlightManager::fly_trajectory`](super::FlightManager::fly_trajectory)).
    Trajectory,
    /// POSCTL: the sticks (MANUAL_CONTROL) fly velocity demands; with no stick input it
    /// behaves exactly as Hold.
    Posctl,
    /// AUTO.MISSION: fly the uploaded mission (entered through
    /// [`FlightManager::start_mission`](super::FlightManager::start_mission)).
    Mission,
    /// Orbit (PX4 POSCTL.ORBIT): round a circle (entered through
    /// [`FlightManager::orbit`](super::FlightManager::orbit)).
    Orbit,
    /// AUTO.FOLLOW_TARGET: keep station by a moving target (FOLLOW_TARGET).
    FollowMe,
    /// STABILIZED (also what PX4's MANUAL is on a multicopter): the sticks are roll and pitch
    /// angles, a yaw rate and the collective thrust, flown by the attitude loop alone.
    /// Entered only while stick input comes.
    Stabilized,
    /// ALTCTL: the roll and pitch sticks tilt the vehicle (the acceleration that tilt gives,
    /// flown on the measured state: centred, it drifts on), the throttle climbs or descends
    /// with the height held at mid stick, the yaw stick turns. Entered only while stick input
    /// comes.
    Altctl,
    /// ACRO: the sticks are body rates integrated into the attitude (within the tilt limit),
    /// the throttle the thrust, flown by the attitude loop alone. Entered only while stick
    /// input comes.
    Acro,
}

/// Like MAVLink's `MAV_LANDED_STATE` in EXTENDED_SYS_STATE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LandedState {
    OnGround,
    Takeoff,
    InAir,
    Landing,
}
