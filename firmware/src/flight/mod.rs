//! Flight modes: arming, takeoff, land, hold, offboard, RTL and built-in trajectories, with
//! the PX4 behaviour MAVLink clients expect (`docs/mavlink-wire.md` sections 3 and 6).
//! It produces the [`ReferenceSample`](crate::ReferenceSample) the controller tracks.
//!
//! Plain data in, plain data out, no I/O, no clock: every call takes `now_us` (integer
//! microseconds from the caller's clock) and [`FlightManager::update`] is called once per
//! controller tick. Everything is in the paper frame (z up, x North, y West, yaw CCW from
//! North); the MAVLink NED conversion belongs to the node.
//!
//! - [`shaper`]: the C² setpoint shaper (jerk-limited, per axis, horizontal limits on the xy
//!   vector, yaw the shortest way).
//! - [`params`]: [`FlightParams`], named after the PX4 parameters.
//! - [`modes`]: [`FlightManager`], the mode state machine composed of one part per concern,
//!   each with its own state, `blank()` and `reset()`: `arming` (pre-arm checks,
//!   auto-disarm), `land` (the land detector), `failsafe` (the watches and their reactions;
//!   `geofence` is one, the offboard loss is watched by `offboard`), `rtl`, `offboard`,
//!   `builtin` (built-in trajectories) and [`mission`] (AUTO.MISSION execution); `clock` is the
//!   link clock the watchdogs share, `events` the event queue, `refusal` why a command failed,
//!   `mode` the flight mode and landed state the parts share, `finite` the finiteness checks.
//!
//! # Behaviour
//! - **Boot**: disarmed, on the ground, Hold. While disarmed the reference is a hold at the
//!   measured position (so arming is bumpless) and `motors_on` is false.
//! - **Home** is set at construction and by [`FlightManager::set_home`], and, as PX4 does,
//!   to the measured position and yaw at every arming.
//! - **Bumpless**: every mode starts its shaper from the previous reference's pos/vel/acc.
//!   Only the built-in trajectories start from their own first sample (at the current hover
//!   position, and only when nearly at rest); the helix starts with its nonzero velocity
//!   `(0, 0.70, 1.0)` m/s, as the curve demands. When a trajectory ends (or is aborted) the
//!   reference brakes from the trajectory's last sample.
//! - **Hold / Posctl**: brake within the limits and hold where the reference stops (shaper
//!   velocity goal 0). On the ground it stays on the ground. Posctl flies the sticks
//!   (MANUAL_CONTROL, [`sticks`]) received within `COM_RC_LOSS_T`: velocity demands along and
//!   across the nose, climb, yaw rate; centred sticks hold. Sticks seen and then lost for
//!   `COM_RC_LOSS_T` in the air trip `NAV_RCL_ACT`. Without sticks it is exactly Hold.
//! - **Stabilized** (PX4's STABILIZED, and MANUAL): entered only with sticks received within
//!   `COM_RC_LOSS_T`; the sticks are roll/pitch angles, a yaw rate and the thrust
//!   ([`FlightOutput::attitude`], flown by the attitude loop alone); the reference follows the
//!   measured state meanwhile. Stick loss in the air trips `NAV_RCL_ACT` as in Posctl.
//! - **Orbit** ([`orbit`]): a shaped approach to the circle, then round it (DO_ORBIT).
//! - **Takeoff** (armed): climb holding xy to home z + `MIS_TAKEOFF_ALT`; when there (5 cm,
//!   5 cm/s) `TakeoffComplete` and Hold.
//! - **Land**: xy brakes and holds, z descends at `MPC_LAND_SPEED` until the land detector
//!   fires, then the descent reference stops smoothly; auto-disarm `COM_DISARM_LAND` later.
//! - **RTL** (armed, in the air): climb (xy braking) to `max(z, home z + RTL_RETURN_ALT)`,
//!   fly straight to over home at that height, then descend as Land. The mode stays Rtl
//!   until the auto-disarm, which switches to Hold.
//! - **Offboard**: entered only with a valid setpoint received within `COM_OF_LOSS_T` (one
//!   is enough; disarmed is allowed, as in PX4). Setpoint combinations:
//!   - pos + vel (+ acc): fed directly as `p*`, `p*'`, `p*''` (acc 0 when absent), held
//!     between setpoints (no extrapolation); yaw given → `psi*` = yaw, `psi*'` = yaw rate
//!     (or 0) directly, else yaw shaped.
//!   - pos (+ acc, ignored): shaped to the position.
//!   - vel (+ acc, ignored): shaper velocity mode; the position reference integrates it.
//!   - yaw and/or yaw rate only: xyz brakes and holds, yaw shaped.
//!   - acc only, or nothing: rejected (`UnsupportedSetpoint`).
//!   - an attitude setpoint (SET_ATTITUDE_TARGET, [`AttitudeSetpoint`]): angles and thrust, or
//!     body rates integrated into angles, for the attitude loop alone
//!     ([`FlightOutput::attitude`]); the newest setpoint of either kind drives.
//!   - yaw (shaped cases): angle target the shortest way; yaw rate only: rate target; neither:
//!     yaw brakes and holds.
//!   - No valid setpoint for `COM_OF_LOSS_T` → `OffboardLost`, the `COM_OBL_RC_ACT` action
//!     (Hold or Land), `failsafe` set until the next commanded mode change; still armed; no
//!     automatic return to Offboard.
//! - **Land detector**: armed and in the air, the ground is declared after `land_detect_us`
//!   (1 s) of measured `|vz| < land_vz_max_m_s` (0.2 m/s) together with either: the vehicle
//!   within `land_alt_tolerance_m` (0.3 m) of home altitude and the reference below
//!   home + 0.3 m; or, while descending (Land, RTL's last leg), the reference 0.6 m below the
//!   vehicle (the ground holds it up away from home altitude). Lift-off: measured z above
//!   home + 0.3 m. Disarmed counts as on the ground (as PX4's land detector does).
//! - **Auto-disarm**: `COM_DISARM_LAND` after landing in any mode (as PX4) or after Land was
//!   commanded on the ground; `COM_DISARM_PRFLT` after arming when the vehicle never left the
//!   ground (not while a takeoff is running). 0 disables either.

mod arming;
mod attitude_failure;
mod builtin;
mod clock;
mod events;
mod failsafe;
mod finite;
pub mod follow;
mod geofence;
mod land;
pub mod mission;
mod mode;
pub mod modes;
mod offboard;
pub mod orbit;
pub mod params;
mod refusal;
mod rtl;
pub mod shaper;
pub mod sticks;

pub use follow::FollowTarget;
pub use land::GroundHint;
pub use mission::{MissionAction, MissionInput, MissionRefusal, MissionRun, MissionState};
pub use modes::{
    AttitudeSetpoint, BatteryWarning, BuiltIn, BuiltInKind, DisarmReason, FlightEvent,
    FlightManager, FlightMode, FlightOutput, LandedState, OffboardSetpoint, Refusal,
};
pub use orbit::{OrbitRequest, OrbitYaw};
pub use params::{
    FenceAction, FlightParams, FollowAltitude, FollowParams, LinkLossAction, LowBatteryAction,
    OffboardLossAction,
};
pub use shaper::{Goal, Shaper, ShaperLimits};
pub use sticks::{StickInput, StickLimits};
