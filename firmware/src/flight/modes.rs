//! The flight-mode state machine: arming, modes, landed detection, failsafes, auto-disarm.
//! See the module documentation of [`super`] for the behaviour.

use super::mission::{self, Ctx, MissionAction, MissionInput, MissionRefusal, MissionRun};
use super::params::{FenceAction, FlightParams, LinkLossAction, OffboardLossAction};
use super::shaper::{Goal, Shaper};
use crate::control::{wrap_pi, VehicleState};
use crate::mission::fence::{Braking, Fence};
use crate::mission::RALLY_CAPACITY;
use crate::trajectory::{Helix, Quintic, ReferenceSample, Trajectory};
use heapless::Vec;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Margin added to the predicted stopping distance of the geofence check [m].
pub const FENCE_MARGIN_M: f32 = 0.3;
/// Largest offboard acceleration setpoint [m/s^2] (about 5 g).
pub const MAX_SETPOINT_ACC: f32 = 50.0;
/// Largest offboard yaw-rate setpoint [rad/s].
pub const MAX_SETPOINT_YAW_RATE: f32 = 20.0;
/// Largest peak acceleration of a rest-to-rest trajectory [m/s^2].
pub const MAX_TRAJECTORY_ACC: f32 = 20.0;
/// Longest rest-to-rest trajectory [us] (one hour).
pub const MAX_TRAJECTORY_US: u64 = 3_600_000_000;
/// A built-in trajectory starts only below this speed (reference and measured) [m/s].
pub const TRAJECTORY_START_SPEED: f32 = 0.3;
/// Arming (without force) is refused above this measured speed [m/s].
pub const ARM_MAX_SPEED: f32 = 1.0;
/// Tolerances at which a shaper-driven leg (takeoff, RTL climb and return) counts as done.
const LEG_POS_TOL: f32 = 0.05;
const LEG_VEL_TOL: f32 = 0.05;

/// Flight modes (PX4 names in the docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlightMode {
    /// AUTO.LOITER: brake smoothly and hold the position where the reference stops. Boot mode.
    Hold,
    /// AUTO.TAKEOFF: climb to home + `MIS_TAKEOFF_ALT`, then Hold.
    Takeoff,
    /// AUTO.LAND: descend at `MPC_LAND_SPEED` where it is, detect the ground, auto-disarm.
    Land,
    /// OFFBOARD: follow [`OffboardSetpoint`]s.
    Offboard,
    /// AUTO.RTL: climb, return over home, land.
    Rtl,
    /// A built-in trajectory (entered only through [`FlightManager::fly_trajectory`]).
    Trajectory,
    /// POSCTL: accepted for clients that ask for it; with no stick input it behaves exactly
    /// as Hold.
    Posctl,
    /// AUTO.MISSION: fly the uploaded mission (entered through
    /// [`FlightManager::start_mission`]).
    Mission,
}

/// Like MAVLink's `MAV_LANDED_STATE` in EXTENDED_SYS_STATE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LandedState {
    OnGround,
    Takeoff,
    InAir,
    Landing,
}

/// A built-in trajectory to fly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BuiltIn {
    /// The paper's scenario B curve, [`Helix::scenario_b`], from the current hover position,
    /// yaw kept.
    Helix,
    /// A [`Quintic`] rest-to-rest move from the current hover position to `target` (paper
    /// frame) in `duration_us`; yaw turns (the shortest way) to `yaw`, or is kept if `None`.
    RestToRest {
        target: Vector3<f32>,
        duration_us: u64,
        yaw: Option<f32>,
    },
}

/// Which built-in trajectory is flown (for progress reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuiltInKind {
    Helix,
    RestToRest,
}

impl BuiltIn {
    pub fn kind(&self) -> BuiltInKind {
        match self {
            BuiltIn::Helix => BuiltInKind::Helix,
            BuiltIn::RestToRest { .. } => BuiltInKind::RestToRest,
        }
    }
}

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
    /// The state estimate stopped being usable (position source lost beyond the dead-reckoning
    /// limit, IMU lost); the vehicle lands.
    NavigationLost,
    /// The state estimate is usable again.
    NavigationRegained,
}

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
    /// Offboard needs a valid setpoint received within `COM_OF_LOSS_T`.
    NoOffboardSignal,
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
    /// Parameters failed [`FlightParams::validate`].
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
            Refusal::NoOffboardSignal => "Denied: no offboard setpoint",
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
        }
    }
}

/// One offboard setpoint (paper frame, z up, yaw CCW from North). `None` = ignored field
/// (type_mask bit set). Which combinations do what: see [`super`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct OffboardSetpoint {
    pub pos: Option<Vector3<f32>>,
    pub vel: Option<Vector3<f32>>,
    pub acc: Option<Vector3<f32>>,
    pub yaw: Option<f32>,
    pub yaw_rate: Option<f32>,
}

/// What [`FlightManager::update`] produces each tick.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightOutput {
    /// The reference for the controller (always finite).
    pub reference: ReferenceSample,
    /// False when disarmed: the node then outputs the idle command, not the controller's.
    pub motors_on: bool,
    pub mode: FlightMode,
    pub landed: LandedState,
    pub armed: bool,
    pub failsafe: bool,
    /// While a built-in trajectory is flown: which, and the fraction flown in `[0, 1]`.
    pub trajectory_progress: Option<(BuiltInKind, f32)>,
    /// Events since the previous tick (oldest first; more than 4 carry over to next ticks).
    pub events: Vec<FlightEvent, 4>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// An offboard setpoint fed to the tracker as is.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Direct {
    pos: Vector3<f32>,
    vel: Vector3<f32>,
    acc: Vector3<f32>,
    /// `(yaw, yaw_rate)` if the setpoint carries a yaw.
    yaw: Option<(f32, f32)>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Flying {
    traj: Trajectory,
    kind: BuiltInKind,
    /// The request it was started by (a retry of the same request does not restart it).
    request: BuiltIn,
    start_us: u64,
}

/// A request equal to the trajectory started less than this ago [us] is a client's retry
/// (MAVSDK resends a command 3 times 0.5 s apart with the same confirmation number after a
/// lost ACK): accepted again, not restarted.
pub const TRAJECTORY_RETRY_WINDOW_US: u64 = 3_000_000;

/// The flight-mode manager. Plain data in, plain data out; the caller owns the clock.
#[derive(Clone, Debug)]
pub struct FlightManager {
    params: FlightParams,
    shaper: Shaper,
    reference: ReferenceSample,
    mode: FlightMode,
    rtl_phase: RtlPhase,
    rtl_alt: f32,
    rtl_target: Vector3<f32>,
    flying: Option<Flying>,
    direct: Option<Direct>,
    armed: bool,
    failsafe: bool,
    on_ground: bool,
    /// Left the ground since arming.
    flown: bool,
    armed_at_us: u64,
    /// When the ground was reached (or Land was commanded on the ground), for COM_DISARM_LAND.
    landed_at_us: Option<u64>,
    /// Since when the land detector's conditions hold.
    ground_since_us: Option<u64>,
    home: Vector3<f32>,
    home_yaw: f32,
    /// The last valid setpoint with its receive time on the flight clock and on the link clock.
    last_setpoint: Option<(OffboardSetpoint, u64, Option<u64>)>,
    /// The links' own clock [us], if the caller keeps one apart from the flight clock (SITL
    /// faster than real time: the wall clock). See [`FlightManager::set_link_clock`].
    link_now_us: Option<u64>,
    rejected: u32,
    pending: Vec<FlightEvent, 16>,
    mission: MissionRun,
    /// The geofence in force (zones from the fence plan, limits from the parameters).
    fence: Fence,
    /// A predicted breach was acted on; cleared when the prediction is inside again.
    fence_latched: bool,
    /// Rally points (local frame): RTL goes to the nearest of home and these.
    rally: Vec<Vector3<f32>, RALLY_CAPACITY>,
    /// The last GCS HEARTBEAT on the flight clock and on the link clock.
    last_gcs: Option<(u64, Option<u64>)>,
    link_lost: bool,
    /// Whether the state estimate is usable (always, when the vehicle flies on the truth).
    nav_ok: bool,
}

fn finite3(v: &Vector3<f32>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn state_finite(s: &VehicleState) -> bool {
    finite3(&s.pos) && finite3(&s.vel) && finite3(&s.eta) && finite3(&s.eta_dot)
}

impl FlightManager {
    /// A disarmed manager on the ground in Hold, with home at `home` (heading `home_yaw`).
    /// Refused if the parameters do not validate or the home is not finite.
    pub fn new(params: FlightParams, home: Vector3<f32>, home_yaw: f32) -> Result<Self, Refusal> {
        let mut m = Self::blank();
        m.reinit(params, home, home_yaw)?;
        Ok(m)
    }

    /// A placeholder that [`FlightManager::reinit`] overwrites: valid, its parameters the
    /// defaults but not checked, at rest at the origin. Plain values only (no calls that
    /// could fail, no loops), so that it can be written straight into its destination: the
    /// node is built in place in static RAM (`Node::init_in`).
    #[inline(always)]
    pub(crate) fn blank() -> Self {
        let params = FlightParams::default();
        let home = Vector3::zeros();
        FlightManager {
            params,
            shaper: Shaper::blank(params.shaper, params.dt_s),
            reference: ReferenceSample::hold(home, 0.0),
            mode: FlightMode::Hold,
            rtl_phase: RtlPhase::Climb,
            rtl_alt: 0.0,
            rtl_target: home,
            flying: None,
            direct: None,
            armed: false,
            failsafe: false,
            on_ground: true,
            flown: false,
            armed_at_us: 0,
            landed_at_us: None,
            ground_since_us: None,
            home,
            home_yaw: 0.0,
            last_setpoint: None,
            link_now_us: None,
            rejected: 0,
            pending: Vec::new(),
            mission: MissionRun::default(),
            fence: Fence::empty(),
            fence_latched: false,
            rally: Vec::new(),
            last_gcs: None,
            link_lost: false,
            nav_ok: true,
        }
    }

    /// Re-initialises this manager in place to what [`FlightManager::new`] returns for the
    /// same arguments; refused (and unchanged) if `new` would refuse them.
    pub(crate) fn reinit(
        &mut self,
        params: FlightParams,
        home: Vector3<f32>,
        home_yaw: f32,
    ) -> Result<(), Refusal> {
        if !params.validate() {
            return Err(Refusal::InvalidParams);
        }
        if !(finite3(&home) && home_yaw.is_finite()) {
            return Err(Refusal::NonFiniteState);
        }
        let reference = ReferenceSample::hold(home, wrap_pi(home_yaw));
        let shaper = Shaper::new(params.shaper, params.dt_s, &reference)
            .map_err(|_| Refusal::InvalidParams)?;
        // Field by field, the big ones cleared in place (`*self = ..` would build the whole
        // value on the stack first: 7 KB). Every field is named: one added must be set here.
        let FlightManager {
            params: m_params,
            shaper: m_shaper,
            reference: m_reference,
            mode,
            rtl_phase,
            rtl_alt,
            rtl_target,
            flying,
            direct,
            armed,
            failsafe,
            on_ground,
            flown,
            armed_at_us,
            landed_at_us,
            ground_since_us,
            home: m_home,
            home_yaw: m_home_yaw,
            last_setpoint,
            link_now_us,
            rejected,
            pending,
            mission,
            fence,
            fence_latched,
            rally,
            last_gcs,
            link_lost,
            nav_ok,
        } = self;
        *m_params = params;
        *m_shaper = shaper;
        *m_reference = reference;
        *mode = FlightMode::Hold;
        *rtl_phase = RtlPhase::Climb;
        *rtl_alt = home.z;
        *rtl_target = home;
        *flying = None;
        *direct = None;
        *armed = false;
        *failsafe = false;
        *on_ground = true;
        *flown = false;
        *armed_at_us = 0;
        *landed_at_us = None;
        *ground_since_us = None;
        *m_home = home;
        *m_home_yaw = wrap_pi(home_yaw);
        *last_setpoint = None;
        *link_now_us = None;
        *rejected = 0;
        pending.clear();
        mission.reset();
        fence.clear();
        *fence_latched = false;
        rally.clear();
        *last_gcs = None;
        *link_lost = false;
        *nav_ok = true;
        Ok(())
    }

    pub fn params(&self) -> &FlightParams {
        &self.params
    }

    /// Replaces the parameters (refused whole if they do not validate); the reference is kept.
    pub fn set_params(&mut self, params: FlightParams) -> Result<(), Refusal> {
        if !params.validate() {
            return Err(Refusal::InvalidParams);
        }
        let mut shaper = Shaper::new(params.shaper, params.dt_s, &self.reference)
            .map_err(|_| Refusal::InvalidParams)?;
        // Keep the goals: the state is the current reference already.
        let g = self.shaper.goals();
        let _ = shaper.set_goals(g[0], g[1], g[2]);
        let _ = shaper.set_yaw_goal(g[3]);
        self.shaper = shaper;
        self.params = params;
        self.refresh_fence_limits();
        Ok(())
    }

    /// Replaces the geofence zones (the limits come from the parameters and home).
    pub fn set_fence(&mut self, fence: Fence) {
        self.fence = fence;
        self.fence_latched = false;
        self.refresh_fence_limits();
    }

    pub fn fence(&self) -> &Fence {
        &self.fence
    }

    /// Replaces the rally points (local frame; non-finite ones are skipped).
    pub fn set_rally_points(&mut self, points: &[Vector3<f32>]) {
        self.rally.clear();
        for p in points.iter().filter(|p| finite3(p)) {
            let _ = self.rally.push(*p);
        }
    }

    pub fn rally_points(&self) -> &[Vector3<f32>] {
        &self.rally
    }

    fn refresh_fence_limits(&mut self) {
        let p = &self.params;
        let _ = self
            .fence
            .set_limits(self.home, p.fence_max_hor_m, p.fence_max_ver_m);
    }

    /// How the reference brakes in Hold (the shaper's limits), for the fence prediction.
    fn braking(&self) -> Braking {
        let l = &self.params.shaper;
        Braking {
            h_acc: l.h_acc,
            v_acc: l.v_acc,
            jerk: l.h_jerk.min(l.v_jerk),
            margin_m: FENCE_MARGIN_M,
        }
    }

    /// A HEARTBEAT from a ground station (MAV_TYPE_GCS) arrived.
    pub fn gcs_heartbeat(&mut self, now_us: u64) {
        self.last_gcs = Some((now_us, self.link_now_us));
        if self.link_lost {
            self.link_lost = false;
            self.push(FlightEvent::DataLinkRegained);
        }
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn failsafe(&self) -> bool {
        self.failsafe
    }

    pub fn home(&self) -> Vector3<f32> {
        self.home
    }

    pub fn home_yaw(&self) -> f32 {
        self.home_yaw
    }

    /// The last reference produced (or the boot hold).
    pub fn reference(&self) -> &ReferenceSample {
        &self.reference
    }

    /// Number of offboard setpoints rejected so far (saturating).
    pub fn rejected_setpoints(&self) -> u32 {
        self.rejected
    }

    /// Sets home (refused if not finite). Arming also sets home to the position at arming,
    /// as PX4 does.
    pub fn set_home(&mut self, pos: Vector3<f32>, yaw: f32) -> Result<(), Refusal> {
        if !(finite3(&pos) && yaw.is_finite()) {
            return Err(Refusal::NonFiniteState);
        }
        self.home = pos;
        self.home_yaw = wrap_pi(yaw);
        Ok(())
    }

    pub fn landed_state(&self) -> LandedState {
        if self.on_ground {
            if self.armed && self.mode == FlightMode::Takeoff {
                LandedState::Takeoff
            } else {
                LandedState::OnGround
            }
        } else {
            match self.mode {
                FlightMode::Takeoff => LandedState::Takeoff,
                FlightMode::Land => LandedState::Landing,
                FlightMode::Rtl if self.rtl_phase == RtlPhase::Descend => LandedState::Landing,
                FlightMode::Mission if self.mission.landing() => LandedState::Landing,
                _ => LandedState::InAir,
            }
        }
    }

    fn push(&mut self, e: FlightEvent) {
        if self.pending.is_full() {
            self.pending.remove(0);
        }
        let _ = self.pending.push(e);
    }

    /// Switches the recorded mode (event on change) and restarts the shaper from the last
    /// reference: every mode starts bumpless.
    fn enter(&mut self, mode: FlightMode) {
        if mode != self.mode {
            self.push(FlightEvent::ModeChanged(mode));
            if self.mode == FlightMode::Mission {
                self.mission.pause();
            }
        }
        self.mode = mode;
        self.flying = None;
        self.direct = None;
        let _ = self.shaper.reset(&self.reference);
    }

    /// A valid setpoint arrived within `COM_OF_LOSS_T`. With a link clock the setpoint counts
    /// as fresh while it is fresh on either clock: a client streaming on the wall clock into a
    /// simulation running N times faster than real time must not trip the failsafe (PX4 had
    /// that bug), and a client pacing itself on the vehicle's clock must not either.
    fn offboard_fresh(&self, now_us: u64) -> bool {
        let limit = self.params.offboard_loss_timeout_us;
        self.last_setpoint
            .is_some_and(|(_, t, link_t)| self.fresh_on_either_clock(now_us, t, link_t, limit))
    }

    /// Whether something received at `t_us` on the flight clock (and `link_t_us` on the link
    /// clock) is at most `limit_us` old on either clock: the rule of the offboard and the GCS
    /// link watchdogs.
    fn fresh_on_either_clock(
        &self,
        now_us: u64,
        t_us: u64,
        link_t_us: Option<u64>,
        limit_us: u64,
    ) -> bool {
        let on_flight_clock = now_us.saturating_sub(t_us) <= limit_us;
        let on_link_clock = match (self.link_now_us, link_t_us) {
            (Some(now), Some(t)) => now.saturating_sub(t) <= limit_us,
            _ => false,
        };
        on_flight_clock || on_link_clock
    }

    /// Sets the link clock [us, monotonic]: the clock the clients' setpoint streams run on, when
    /// it differs from the flight clock (SITL at `--speed N`: the wall clock). Without it the
    /// offboard watchdog uses the flight clock alone, as on the vehicle.
    pub fn set_link_clock(&mut self, link_now_us: u64) {
        self.link_now_us = Some(link_now_us);
    }

    // ----- commands -------------------------------------------------------------------------

    /// Arms. Without `force`: the state must be finite and at rest (below
    /// [`ARM_MAX_SPEED`]), the vehicle on the ground, no failsafe in force, mode not Land/RTL.
    /// With `force` only finiteness is checked. Arming when armed is Ok and changes nothing.
    /// Sets home to the position (and yaw) at arming.
    pub fn arm(&mut self, now_us: u64, state: &VehicleState, force: bool) -> Result<(), Refusal> {
        if self.armed {
            return Ok(());
        }
        if !state_finite(state) {
            return Err(Refusal::NonFiniteState);
        }
        if !force {
            if !self.on_ground {
                return Err(Refusal::InAir);
            }
            if self.failsafe {
                return Err(Refusal::Failsafe);
            }
            if !self.nav_ok {
                return Err(Refusal::NoNavigation);
            }
            if matches!(self.mode, FlightMode::Land | FlightMode::Rtl) {
                return Err(Refusal::ModeNotArmable);
            }
            let speed = state.vel.norm();
            if speed.is_nan() || speed >= ARM_MAX_SPEED {
                return Err(Refusal::Moving);
            }
        }
        self.home = state.pos;
        self.home_yaw = wrap_pi(state.eta.z);
        self.refresh_fence_limits();
        self.reference = ReferenceSample::hold(state.pos, self.home_yaw);
        let _ = self.shaper.reset(&self.reference);
        self.armed = true;
        self.on_ground = true;
        self.flown = false;
        self.armed_at_us = now_us;
        self.landed_at_us = None;
        self.ground_since_us = None;
        self.push(FlightEvent::Armed);
        match self.mode {
            FlightMode::Offboard => {
                if let Some((sp, _, _)) = self.last_setpoint {
                    self.apply_offboard(&sp);
                }
            }
            FlightMode::Land | FlightMode::Rtl | FlightMode::Takeoff | FlightMode::Trajectory => {
                self.enter(FlightMode::Hold)
            }
            // Armed in AUTO.MISSION: the mission starts (with a takeoff), as in PX4.
            FlightMode::Mission => self.mission.start(true),
            FlightMode::Hold | FlightMode::Posctl => {}
        }
        Ok(())
    }

    /// Disarms. Refused in the air unless `force`. Disarming when disarmed is Ok.
    pub fn disarm(&mut self, _now_us: u64, force: bool) -> Result<(), Refusal> {
        if !self.armed {
            return Ok(());
        }
        if !self.on_ground && !force {
            return Err(Refusal::InAir);
        }
        let reason = if self.on_ground {
            DisarmReason::Command
        } else {
            DisarmReason::Forced
        };
        self.do_disarm(reason);
        Ok(())
    }

    fn do_disarm(&mut self, reason: DisarmReason) {
        self.armed = false;
        self.on_ground = true;
        self.landed_at_us = None;
        self.ground_since_us = None;
        self.push(FlightEvent::Disarmed(reason));
        self.mission.landed();
        if matches!(
            self.mode,
            FlightMode::Takeoff
                | FlightMode::Land
                | FlightMode::Rtl
                | FlightMode::Trajectory
                | FlightMode::Mission
        ) {
            self.enter(FlightMode::Hold);
        }
    }

    /// Commands a mode (see [`FlightMode`]). Setting the current mode again is Ok and changes
    /// nothing. Clears the failsafe flag when accepted.
    pub fn set_mode(&mut self, now_us: u64, mode: FlightMode) -> Result<(), Refusal> {
        if mode == self.mode {
            self.failsafe = false;
            return Ok(());
        }
        match mode {
            FlightMode::Hold | FlightMode::Posctl => {
                self.enter(mode);
                self.failsafe = false;
                Ok(())
            }
            FlightMode::Takeoff => self.takeoff(now_us),
            FlightMode::Land => self.land(now_us),
            FlightMode::Rtl => self.rtl(),
            FlightMode::Trajectory => Err(Refusal::UseFlyTrajectory),
            FlightMode::Mission => Err(Refusal::UseStartMission),
            FlightMode::Offboard => {
                if !self.offboard_fresh(now_us) {
                    return Err(Refusal::NoOffboardSignal);
                }
                self.enter(FlightMode::Offboard);
                self.failsafe = false;
                if let Some((sp, _, _)) = self.last_setpoint {
                    if self.armed {
                        self.apply_offboard(&sp);
                    }
                }
                Ok(())
            }
        }
    }

    /// Takeoff: climb (holding xy) to home z + `MIS_TAKEOFF_ALT`, then Hold. Armed required.
    pub fn takeoff(&mut self, now_us: u64) -> Result<(), Refusal> {
        let _ = now_us;
        if !self.armed {
            return Err(Refusal::NotArmed);
        }
        if self.mode == FlightMode::Takeoff {
            self.failsafe = false;
            return Ok(());
        }
        self.enter(FlightMode::Takeoff);
        self.failsafe = false;
        let z = self.home.z + self.params.takeoff_alt_m;
        let _ = self
            .shaper
            .set_goals(Goal::Velocity(0.0), Goal::Velocity(0.0), Goal::Position(z));
        Ok(())
    }

    /// Land where it is (xy brakes and holds). Accepted disarmed too (then only the mode).
    pub fn land(&mut self, now_us: u64) -> Result<(), Refusal> {
        if self.mode != FlightMode::Land {
            self.enter(FlightMode::Land);
            self.start_descent(now_us);
        }
        self.failsafe = false;
        Ok(())
    }

    fn start_descent(&mut self, now_us: u64) {
        let vz = if self.on_ground {
            if self.armed && self.landed_at_us.is_none() {
                self.landed_at_us = Some(now_us);
            }
            0.0
        } else {
            -self.params.land_speed_m_s
        };
        let _ = self
            .shaper
            .set_goals(Goal::Velocity(0.0), Goal::Velocity(0.0), Goal::Velocity(vz));
    }

    fn rtl(&mut self) -> Result<(), Refusal> {
        if !self.armed {
            return Err(Refusal::NotArmed);
        }
        if self.on_ground {
            return Err(Refusal::OnGround);
        }
        self.enter(FlightMode::Rtl);
        self.failsafe = false;
        self.rtl_phase = RtlPhase::Climb;
        self.rtl_alt = self
            .reference
            .pos
            .z
            .max(self.home.z + self.params.rtl_return_alt_m);
        let _ = self.shaper.set_goals(
            Goal::Velocity(0.0),
            Goal::Velocity(0.0),
            Goal::Position(self.rtl_alt),
        );
        // Return to the nearest of home and the rally points (horizontally).
        let here = self.reference.pos;
        let d = |p: &Vector3<f32>| (p.xy() - here.xy()).norm();
        let mut target = self.home;
        for r in self.rally.iter() {
            if d(r) < d(&target) {
                target = *r;
            }
        }
        self.rtl_target = target;
        Ok(())
    }

    /// Where RTL returns to (home or the nearest rally point).
    pub fn rtl_target(&self) -> Vector3<f32> {
        self.rtl_target
    }

    /// Flies a built-in trajectory from the current hover (reference position and yaw). In the
    /// air only, armed, state finite, nearly at rest (reference and measured speed below
    /// [`TRAJECTORY_START_SPEED`]). Any mode change or land aborts it (bumpless: the
    /// reference brakes from where it was); completion switches to Hold.
    pub fn fly_trajectory(
        &mut self,
        now_us: u64,
        state: &VehicleState,
        kind: BuiltIn,
    ) -> Result<(), Refusal> {
        if !self.armed {
            return Err(Refusal::NotArmed);
        }
        if let Some(f) = &self.flying {
            let retry = self.mode == FlightMode::Trajectory
                && f.request == kind
                && now_us.saturating_sub(f.start_us) < TRAJECTORY_RETRY_WINDOW_US;
            if retry {
                return Ok(());
            }
        }
        if !state_finite(state) {
            return Err(Refusal::NonFiniteState);
        }
        if self.on_ground {
            return Err(Refusal::OnGround);
        }
        if !(state.vel.norm() < TRAJECTORY_START_SPEED
            && self.reference.vel.norm() < TRAJECTORY_START_SPEED)
        {
            return Err(Refusal::Moving);
        }
        let origin = self.reference.pos;
        let yaw = self.reference.yaw;
        let traj = match kind {
            BuiltIn::Helix => {
                let mut h = Helix::scenario_b(origin);
                h.yaw = yaw;
                Trajectory::Helix(h)
            }
            BuiltIn::RestToRest {
                target,
                duration_us,
                yaw: yaw_end,
            } => {
                let d = (target - origin).norm();
                let t = duration_us as f32 * 1e-6;
                let ok = finite3(&target)
                    && yaw_end.is_none_or(|y| y.is_finite())
                    && duration_us > 0
                    && duration_us <= MAX_TRAJECTORY_US
                    && d.is_finite()
                    && 1.875 * d <= self.params.max_speed_m_s * t
                    && 5.7735 * d <= MAX_TRAJECTORY_ACC * t * t;
                if !ok {
                    return Err(Refusal::InvalidTrajectory);
                }
                let mut q = Quintic::new(origin, target, duration_us, yaw);
                q.yaw_end = yaw + wrap_pi(yaw_end.unwrap_or(yaw) - yaw);
                Trajectory::Quintic(q)
            }
        };
        let end = traj.sample(traj.duration_us()).pos;
        let dist = (end - self.home).norm();
        if dist.is_nan() || dist > self.params.max_distance_m {
            return Err(Refusal::InvalidTrajectory);
        }
        self.enter(FlightMode::Trajectory);
        self.failsafe = false;
        self.flying = Some(Flying {
            traj,
            kind: kind.kind(),
            request: kind,
            start_us: now_us,
        });
        Ok(())
    }

    /// An offboard setpoint. Validated whole: every given field finite, position within
    /// `max_distance_m` of home, `|vel| <= max_speed_m_s`, `|acc| <= MAX_SETPOINT_ACC`,
    /// `|yaw_rate| <= MAX_SETPOINT_YAW_RATE`, and a supported combination. A rejected setpoint
    /// is counted and is not proof of life. An accepted one is stored (proof of life for
    /// entering Offboard) and, in Offboard while armed, applied at once.
    pub fn offboard_setpoint(&mut self, now_us: u64, sp: OffboardSetpoint) -> Result<(), Refusal> {
        if let Err(e) = self.check_setpoint(&sp) {
            self.rejected = self.rejected.saturating_add(1);
            if e == Refusal::OutsideFence {
                // The client now wants to go outside: the setpoint it sent before must not be
                // taken as proof of life (entering OFFBOARD needs a new valid one; in OFFBOARD
                // the loss failsafe follows).
                self.last_setpoint = None;
            }
            return Err(e);
        }
        self.last_setpoint = Some((sp, now_us, self.link_now_us));
        if self.mode == FlightMode::Offboard && self.armed {
            self.apply_offboard(&sp);
        }
        Ok(())
    }

    fn check_setpoint(&self, sp: &OffboardSetpoint) -> Result<(), Refusal> {
        let p = &self.params;
        let pos_ok = sp
            .pos
            .is_none_or(|v| finite3(&v) && (v - self.home).norm() <= p.max_distance_m);
        let vel_ok = sp
            .vel
            .is_none_or(|v| finite3(&v) && v.norm() <= p.max_speed_m_s);
        let acc_ok = sp
            .acc
            .is_none_or(|v| finite3(&v) && v.norm() <= MAX_SETPOINT_ACC);
        let yaw_ok = sp.yaw.is_none_or(|y| y.is_finite());
        let rate_ok = sp
            .yaw_rate
            .is_none_or(|r| r.is_finite() && r.abs() <= MAX_SETPOINT_YAW_RATE);
        if !(pos_ok && vel_ok && acc_ok && yaw_ok && rate_ok) {
            return Err(Refusal::InvalidSetpoint);
        }
        if sp.pos.is_some_and(|v| !self.fence.contains(&v)) {
            return Err(Refusal::OutsideFence);
        }
        let any_motion = sp.pos.is_some() || sp.vel.is_some();
        let any_yaw = sp.yaw.is_some() || sp.yaw_rate.is_some();
        if !any_motion && (sp.acc.is_some() || !any_yaw) {
            return Err(Refusal::UnsupportedSetpoint);
        }
        Ok(())
    }

    /// Points the reference at a (validated) setpoint. The shaper state is the current
    /// reference, so the change is bumpless unless the setpoint is fed directly.
    fn apply_offboard(&mut self, sp: &OffboardSetpoint) {
        let z = Vector3::zeros();
        self.direct = match (sp.pos, sp.vel) {
            (Some(pos), Some(vel)) => Some(Direct {
                pos,
                vel,
                acc: sp.acc.unwrap_or(z),
                yaw: sp.yaw.map(|y| (y, sp.yaw_rate.unwrap_or(0.0))),
            }),
            _ => None,
        };
        let _ = match (sp.pos, sp.vel) {
            (Some(_), Some(_)) => Ok(()),
            (Some(p), None) => self.shaper.set_position_target(p),
            (None, Some(v)) => self.shaper.set_velocity_target(v),
            (None, None) => self.shaper.set_velocity_target(z),
        };
        let direct_yaw = self.direct.is_some_and(|d| d.yaw.is_some());
        if !direct_yaw {
            let _ = match (sp.yaw, sp.yaw_rate) {
                (Some(y), _) => self.shaper.set_yaw_target(y),
                (None, Some(r)) => self.shaper.set_yaw_rate_target(r),
                (None, None) => self.shaper.set_yaw_rate_target(0.0),
            };
        }
    }

    // ----- the tick -------------------------------------------------------------------------

    // ----- missions -------------------------------------------------------------------------

    /// The mission's execution state (current item, MISSION_CURRENT state, reached items).
    pub fn mission(&self) -> &MissionRun {
        &self.mission
    }

    pub fn mission_mut(&mut self) -> &mut MissionRun {
        &mut self.mission
    }

    /// AUTO.MISSION (DO_SET_MODE 4/4, MISSION_START): refused without a mission or with an item
    /// that is not finite or beyond `max_distance_m` of home. Disarmed it waits; armed it flies
    /// from the current item (taking off first on the ground).
    pub fn start_mission(&mut self, now_us: u64, input: &MissionInput) -> Result<(), Refusal> {
        let _ = now_us;
        // Only note the plan: a new plan here must not pass through Hold as the tick's sync
        // does (the mode is about to be set anyway).
        self.mission
            .sync_plan(input.opaque_id, input.items.len() as u16);
        mission::feasible(input, &self.home, &self.params, &self.fence).map_err(|e| match e {
            MissionRefusal::NoMission => Refusal::NoMission,
            MissionRefusal::Infeasible => Refusal::MissionInfeasible,
            MissionRefusal::OutsideFence => Refusal::OutsideFence,
        })?;
        if self.mode == FlightMode::Mission {
            self.failsafe = false;
            return Ok(());
        }
        self.enter(FlightMode::Mission);
        self.failsafe = false;
        self.mission.start(self.armed);
        Ok(())
    }

    /// Takes note of the mission in force (done every tick by [`FlightManager::update_with`];
    /// call it before mission commands). A different plan restarts the run at item 0; one
    /// that replaces the plan being flown stops the vehicle in Hold (PX4 does too).
    pub fn sync_mission(&mut self, input: &MissionInput) {
        let total = input.items.len() as u16;
        if self.mission.sync_plan(input.opaque_id, total) && self.mode == FlightMode::Mission {
            self.enter(FlightMode::Hold);
        }
    }

    /// DO_SET_MISSION_CURRENT: the next item to fly (re-planned at once when flying).
    pub fn set_mission_current(&mut self, seq: u16, reset_jumps: bool) -> bool {
        let ok = self.mission.jump_to(seq, reset_jumps);
        if ok && self.mode == FlightMode::Mission && self.armed {
            let _ = self.shaper.reset(&self.reference);
        }
        ok
    }

    /// Advances everything by one controller tick, with no mission in force.
    pub fn update(&mut self, now_us: u64, state: &VehicleState) -> FlightOutput {
        self.update_with(now_us, state, None)
    }

    /// Advances everything by one controller tick; `mission` is the mission in force.
    pub fn update_with(
        &mut self,
        now_us: u64,
        state: &VehicleState,
        mission: Option<&MissionInput>,
    ) -> FlightOutput {
        match mission {
            Some(m) => self.sync_mission(m),
            None => self.sync_mission(&MissionInput {
                items: &[],
                opaque_id: 0,
                origin: Default::default(),
            }),
        }
        let finite = state_finite(state);
        // Offboard loss (armed or not: PX4 leaves Offboard either way).
        if self.mode == FlightMode::Offboard && !self.offboard_fresh(now_us) {
            self.push(FlightEvent::OffboardLost);
            match self.params.offboard_loss_action {
                OffboardLossAction::Hold => self.enter(FlightMode::Hold),
                OffboardLossAction::Land => {
                    self.enter(FlightMode::Land);
                    self.start_descent(now_us);
                }
            }
            self.failsafe = true;
        }
        let mut progress = None;
        if !self.armed {
            let hold = if finite {
                ReferenceSample::hold(state.pos, wrap_pi(state.eta.z))
            } else {
                ReferenceSample::hold(self.reference.pos, self.reference.yaw)
            };
            self.reference = hold;
            let _ = self.shaper.reset(&hold);
        } else {
            progress = self.advance(now_us, mission);
            let mut r = self.shaper.sample();
            r.yaw = wrap_pi(r.yaw);
            if r.is_finite() {
                self.reference = r;
            } else {
                self.reference = ReferenceSample::hold(self.reference.pos, self.reference.yaw);
                let _ = self.shaper.reset(&self.reference);
            }
            if finite {
                self.detect_ground(now_us, state);
            }
            self.check_fence(now_us);
            self.check_link(now_us);
            self.auto_disarm(now_us);
        }
        let mut events = Vec::new();
        while !events.is_full() && !self.pending.is_empty() {
            let _ = events.push(self.pending.remove(0));
        }
        FlightOutput {
            reference: self.reference,
            motors_on: self.armed,
            mode: self.mode,
            landed: self.landed_state(),
            armed: self.armed,
            failsafe: self.failsafe,
            trajectory_progress: progress,
            events,
        }
    }

    /// Steps the active mode; the shaper then holds the new reference.
    fn advance(&mut self, now_us: u64, input: Option<&MissionInput>) -> Option<(BuiltInKind, f32)> {
        match self.mode {
            FlightMode::Mission => {
                let mut ctx = Ctx {
                    now_us,
                    shaper: &mut self.shaper,
                    reference: self.reference,
                    params: &self.params,
                    home: self.home,
                    on_ground: self.on_ground,
                    input,
                };
                let was_complete = self.mission.state() == super::MissionState::Complete;
                let action = self.mission.step(&mut ctx);
                if !was_complete && self.mission.state() == super::MissionState::Complete {
                    self.push(FlightEvent::MissionComplete);
                }
                match action {
                    Some(MissionAction::Land) => self.start_descent(now_us),
                    Some(MissionAction::Rtl) => {
                        if self.rtl().is_err() {
                            self.enter(FlightMode::Land);
                            self.start_descent(now_us);
                        }
                    }
                    Some(MissionAction::Trajectory) | None => {}
                }
                return None;
            }
            FlightMode::Hold | FlightMode::Posctl | FlightMode::Land => {
                self.shaper.step();
            }
            FlightMode::Takeoff => {
                self.shaper.step();
                if self.shaper.settled(LEG_POS_TOL, LEG_VEL_TOL) {
                    self.push(FlightEvent::TakeoffComplete);
                    self.reference = self.shaper.sample();
                    self.enter(FlightMode::Hold);
                }
            }
            FlightMode::Rtl => {
                self.shaper.step();
                if self.rtl_phase != RtlPhase::Descend
                    && self.shaper.settled(LEG_POS_TOL, LEG_VEL_TOL)
                {
                    let _ = if self.rtl_phase == RtlPhase::Climb {
                        self.rtl_phase = RtlPhase::Return;
                        self.shaper.set_position_target(Vector3::new(
                            self.rtl_target.x,
                            self.rtl_target.y,
                            self.rtl_alt,
                        ))
                    } else {
                        self.rtl_phase = RtlPhase::Descend;
                        self.shaper.set_velocity_target(Vector3::new(
                            0.0,
                            0.0,
                            -self.params.land_speed_m_s,
                        ))
                    };
                }
            }
            FlightMode::Offboard => {
                self.shaper.step();
                if let Some(d) = self.direct {
                    let _ = self.shaper.reset_xyz(d.pos, d.vel, d.acc);
                    if let Some((y, r)) = d.yaw {
                        let _ = self.shaper.reset_yaw(y, r, 0.0);
                    }
                }
            }
            FlightMode::Trajectory => {
                let Some(f) = self.flying else {
                    // Not reachable (entered only with a trajectory); hold.
                    self.enter(FlightMode::Hold);
                    self.shaper.step();
                    return None;
                };
                let elapsed = now_us.saturating_sub(f.start_us);
                let duration = f.traj.duration_us();
                let done = elapsed >= duration;
                let s = f.traj.sample(elapsed.min(duration));
                if self.shaper.reset(&s).is_err() {
                    self.shaper.step();
                }
                if done {
                    self.reference = self.shaper.sample();
                    self.push(FlightEvent::TrajectoryComplete);
                    self.enter(FlightMode::Hold);
                    return Some((f.kind, 1.0));
                }
                return Some((f.kind, f.traj.progress(elapsed)));
            }
        }
        None
    }

    /// Predicted geofence breach: the reference's stopping point (braking at the shaper's
    /// limits plus a margin) leaves the fence -> `GF_ACTION`, once per breach.
    fn check_fence(&mut self, now_us: u64) {
        if self.on_ground || self.fence.is_empty() {
            self.fence_latched = false;
            return;
        }
        let r = self.reference;
        let breach = self.fence.predict_breach(&r.pos, &r.vel, &self.braking());
        if !breach {
            self.fence_latched = false;
            return;
        }
        if self.fence_latched {
            return;
        }
        self.fence_latched = true;
        let action = self.params.fence_action;
        if action == FenceAction::None {
            return;
        }
        self.push(FlightEvent::FenceBreach(action));
        match action {
            FenceAction::None | FenceAction::Warning => {}
            FenceAction::Hold => {
                if !matches!(self.mode, FlightMode::Hold | FlightMode::Land) {
                    self.enter(FlightMode::Hold);
                }
                self.failsafe = true;
            }
            FenceAction::Return => {
                if self.mode != FlightMode::Rtl && self.rtl().is_err() {
                    self.enter(FlightMode::Hold);
                }
                self.failsafe = true;
            }
            FenceAction::Land => {
                if self.mode != FlightMode::Land {
                    self.enter(FlightMode::Land);
                    self.start_descent(now_us);
                }
                self.failsafe = true;
            }
        }
    }

    /// Data-link loss: armed, a GCS was seen, and no HEARTBEAT for `COM_DL_LOSS_T` on either
    /// clock (the offboard watchdog's rule) -> `NAV_DLL_ACT`, once per loss.
    fn check_link(&mut self, now_us: u64) {
        let Some((t, link_t)) = self.last_gcs else {
            return;
        };
        if self.link_lost || self.params.link_loss_action == LinkLossAction::Off {
            return;
        }
        if self.fresh_on_either_clock(now_us, t, link_t, self.params.link_loss_timeout_us) {
            return;
        }
        self.link_lost = true;
        self.push(FlightEvent::DataLinkLost);
        if self.on_ground {
            return;
        }
        match self.params.link_loss_action {
            LinkLossAction::Off => {}
            LinkLossAction::Hold => {
                if self.mode != FlightMode::Hold {
                    self.enter(FlightMode::Hold);
                }
            }
            LinkLossAction::Return => {
                if self.mode != FlightMode::Rtl && self.rtl().is_err() {
                    self.enter(FlightMode::Hold);
                }
            }
            LinkLossAction::Land => {
                if self.mode != FlightMode::Land {
                    self.enter(FlightMode::Land);
                    self.start_descent(now_us);
                }
            }
        }
        self.failsafe = true;
    }

    /// The estimator's verdict, every tick: whether its estimate can be flown on. Losing it in
    /// the air lands (PX4's navigation failsafe with no position: descend); arming waits for it.
    pub fn set_navigation(&mut self, now_us: u64, ok: bool) {
        if ok == self.nav_ok {
            return;
        }
        self.nav_ok = ok;
        if ok {
            self.push(FlightEvent::NavigationRegained);
            return;
        }
        self.push(FlightEvent::NavigationLost);
        if self.armed && !self.on_ground && self.mode != FlightMode::Land {
            self.enter(FlightMode::Land);
            self.start_descent(now_us);
            self.failsafe = true;
        }
    }

    /// The vehicle flies on an estimator that is not valid yet: arming waits for
    /// [`FlightManager::set_navigation`] to report it valid (no event: nothing was lost).
    pub fn require_navigation(&mut self) {
        self.nav_ok = false;
    }

    /// Whether the state estimate is usable ([`FlightManager::set_navigation`]).
    pub fn navigation_ok(&self) -> bool {
        self.nav_ok
    }

    /// Land detector (see [`super`]).
    fn detect_ground(&mut self, now_us: u64, state: &VehicleState) {
        let p = &self.params;
        let tol = p.land_alt_tolerance_m;
        if self.on_ground {
            // Without a valid estimate the height cannot tell a lift-off (a frozen or drifting
            // estimate would make the detector flip between landed and flying).
            if self.nav_ok && state.pos.z > self.home.z + tol {
                self.on_ground = false;
                self.flown = true;
                self.landed_at_us = None;
                self.ground_since_us = None;
                self.push(FlightEvent::LiftOff);
            }
            return;
        }
        let descending = self.mode == FlightMode::Land
            || (self.mode == FlightMode::Rtl && self.rtl_phase == RtlPhase::Descend)
            || (self.mode == FlightMode::Mission && self.mission.landing());
        let near_home =
            (state.pos.z - self.home.z).abs() < tol && self.reference.pos.z < self.home.z + tol;
        let stalled = descending && self.reference.pos.z < state.pos.z - 2.0 * tol;
        if state.vel.z.abs() < p.land_vz_max_m_s && (near_home || stalled) {
            let since = *self.ground_since_us.get_or_insert(now_us);
            if now_us.saturating_sub(since) >= p.land_detect_us {
                self.on_ground = true;
                self.landed_at_us = Some(now_us);
                self.ground_since_us = None;
                self.push(FlightEvent::Landed);
                if self.mission.landing() {
                    self.mission.landed();
                    self.push(FlightEvent::MissionComplete);
                }
                if descending {
                    // Stop the descent smoothly (keeps pressing a little into the ground).
                    let _ = self.shaper.set_goals(
                        Goal::Velocity(0.0),
                        Goal::Velocity(0.0),
                        Goal::Velocity(0.0),
                    );
                }
            }
        } else {
            self.ground_since_us = None;
        }
    }

    fn auto_disarm(&mut self, now_us: u64) {
        if !(self.armed && self.on_ground) {
            return;
        }
        let p = &self.params;
        if let Some(t) = self.landed_at_us {
            if p.disarm_land_us > 0 && now_us.saturating_sub(t) >= p.disarm_land_us {
                self.do_disarm(DisarmReason::AutoLand);
            }
        } else if !self.flown
            && self.mode != FlightMode::Takeoff
            && p.disarm_preflight_us > 0
            && now_us.saturating_sub(self.armed_at_us) >= p.disarm_preflight_us
        {
            self.do_disarm(DisarmReason::AutoPreflight);
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::format;

    /// `reinit` (how the node sets up its flight manager in place) leaves exactly the manager
    /// `new` returns, whatever the manager held before.
    #[test]
    fn reinit_gives_what_new_gives() {
        let mut m = FlightManager::new(FlightParams::default(), Vector3::zeros(), 0.0).unwrap();
        let state = VehicleState::at_rest(Vector3::new(1.0, 2.0, 0.0), 0.3);
        m.set_link_clock(7);
        m.gcs_heartbeat(5);
        m.set_rally_points(&[Vector3::new(3.0, 4.0, 5.0)]);
        m.arm(10, &state, true).unwrap();
        let _ = m.update(20_000, &state);
        assert!(m.armed());
        let params = FlightParams {
            dt_s: 0.02,
            ..Default::default()
        };
        let (home, yaw) = (Vector3::new(-1.0, 0.5, 2.0), 4.0);
        m.reinit(params, home, yaw).unwrap();
        let fresh = FlightManager::new(params, home, yaw).unwrap();
        assert_eq!(format!("{m:?}"), format!("{fresh:?}"));
        // Refused as `new` refuses, the manager unchanged.
        let before = format!("{m:?}");
        assert_eq!(
            m.reinit(params, Vector3::new(f32::NAN, 0.0, 0.0), 0.0),
            Err(Refusal::NonFiniteState)
        );
        assert_eq!(format!("{m:?}"), before);
    }
}
