//! The flight manager: a composition of parts (arming, land detector, failsafes, RTL,
//! offboard, built-in trajectories, mission run) around the mode state machine and the
//! shaper that holds the reference. See the module documentation of [`super`] for the
//! behaviour.

use super::arming::{ArmChecks, Arming};
use super::attitude_failure::AttitudeFailureDetector;
use super::builtin::{self, Flying};
use super::clock::LinkClock;
use super::events::EventQueue;
use super::failsafe::{Failsafes, Reaction, Trip};
use super::finite::{finite3, state_finite};
use super::follow::{Follow, FollowTarget};
use super::land::{GroundHint, LandDetector, LandInputs, Touch};
use super::mission::{self, Ctx, MissionAction, MissionInput, MissionRefusal, MissionRun};
use super::mode::{LEG_POS_TOL, LEG_VEL_TOL};
use super::offboard::{Offboard, SetpointLimits};
use super::orbit::Orbit;
use super::params::FlightParams;
use super::rtl::Rtl;
use super::shaper::{Goal, Shaper};
use super::sticks::{StickInput, StickLimits, Sticks};
use crate::control::{wrap_pi, AttitudeDemand, VehicleState};
use crate::mission::fence::Fence;
use crate::trajectory::ReferenceSample;
use heapless::Vec;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

// The parts' public items, where they were before the split.
pub use super::arming::ARM_MAX_SPEED;
pub use super::builtin::{
    BuiltIn, BuiltInKind, MAX_TRAJECTORY_ACC, MAX_TRAJECTORY_US, TRAJECTORY_RETRY_WINDOW_US,
    TRAJECTORY_START_SPEED,
};
pub use super::events::{BatteryWarning, DisarmReason, FlightEvent};
pub use super::geofence::FENCE_MARGIN_M;
pub use super::mode::{FlightMode, LandedState};
pub use super::offboard::{
    AttitudeSetpoint, OffboardSetpoint, MAX_SETPOINT_ACC, MAX_SETPOINT_YAW_RATE,
};
pub use super::refusal::Refusal;
pub use goto::MIN_GOTO_SPEED;

mod goto;

/// What [`FlightManager::update`] produces each tick.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightOutput {
    /// The reference for the controller (always finite).
    pub reference: ReferenceSample,
    /// An attitude demand for the attitude loop alone (offboard attitude), in place of the
    /// reference; the reference then follows the vehicle, so leaving the mode is bumpless.
    pub attitude: Option<AttitudeDemand>,
    /// False when disarmed: the node then outputs the idle command, not the controller's.
    pub motors_on: bool,
    /// Landed at the end of a descent and still armed: the rotor idles at its lowest thrust,
    /// masses centred, until COM_DISARM_LAND disarms (PX4 spools down after a landing). Else
    /// the controller would go on flying a ground it cannot leave on whatever the estimate
    /// says (on a drifting one it climbed off again).
    pub spooled_down: bool,
    pub mode: FlightMode,
    pub landed: LandedState,
    pub armed: bool,
    pub failsafe: bool,
    /// While a built-in trajectory is flown: which, and the fraction flown in `[0, 1]`.
    pub trajectory_progress: Option<(BuiltInKind, f32)>,
    /// Events since the previous tick (oldest first; more than 4 carry over to next ticks).
    pub events: Vec<FlightEvent, 4>,
}

/// The flight-mode manager. Plain data in, plain data out; the caller owns the clock.
#[derive(Clone, Debug)]
pub struct FlightManager {
    params: FlightParams,
    /// Its state is the reference; every mode drives it.
    shaper: Shaper,
    reference: ReferenceSample,
    mode: FlightMode,
    home: Vector3<f32>,
    home_yaw: f32,
    arming: Arming,
    land: LandDetector,
    failsafes: Failsafes,
    rtl: Rtl,
    offboard: Offboard,
    /// The built-in trajectory being flown (in Trajectory mode).
    flying: Option<Flying>,
    /// The orbit being flown (in Orbit mode).
    orbit: Option<Orbit>,
    /// The stick input POSCTL and STABILIZED fly on, and its loss watch.
    sticks: Sticks,
    /// The follow-me target and station.
    follow: Follow,
    mission: MissionRun,
    link_clock: LinkClock,
    events: EventQueue,
    /// PX4's failure detector, attitude part.
    attitude_failure: AttitudeFailureDetector,
    /// The IMU's view of ground contact, this tick ([`FlightManager::set_ground_hint`]).
    ground_hint: Option<GroundHint>,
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
            home,
            home_yaw: 0.0,
            arming: Arming::blank(),
            land: LandDetector::blank(),
            failsafes: Failsafes::blank(),
            rtl: Rtl::blank(),
            offboard: Offboard::blank(),
            flying: None,
            orbit: None,
            sticks: Sticks::blank(),
            follow: Follow::blank(),
            mission: MissionRun::default(),
            link_clock: LinkClock::blank(),
            events: EventQueue::blank(),
            attitude_failure: AttitudeFailureDetector::blank(),
            ground_hint: None,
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
        // Field by field, the big parts reset in place (`*self = ..` would build the whole
        // value on the stack first: 7 KB). Every field is named: one added must be set here.
        let FlightManager {
            params: m_params,
            shaper: m_shaper,
            reference: m_reference,
            mode,
            home: m_home,
            home_yaw: m_home_yaw,
            arming,
            land,
            failsafes,
            rtl,
            offboard,
            flying,
            orbit,
            sticks,
            follow,
            mission,
            link_clock,
            events,
            attitude_failure,
            ground_hint,
        } = self;
        *m_params = params;
        *m_shaper = shaper;
        *m_reference = reference;
        *mode = FlightMode::Hold;
        *m_home = home;
        *m_home_yaw = wrap_pi(home_yaw);
        arming.reset();
        land.reset();
        failsafes.reset();
        rtl.reset(home);
        offboard.reset();
        *flying = None;
        *orbit = None;
        sticks.reset();
        follow.reset();
        mission.reset();
        link_clock.reset();
        events.reset();
        attitude_failure.reset();
        *ground_hint = None;
        Ok(())
    }

    // ----- settings and state ---------------------------------------------------------------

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
        self.failsafes.geofence.set_fence(fence);
        self.refresh_fence_limits();
    }

    pub fn fence(&self) -> &Fence {
        self.failsafes.geofence.fence()
    }

    fn refresh_fence_limits(&mut self) {
        self.failsafes
            .geofence
            .refresh_limits(self.home, &self.params);
    }

    /// Replaces the rally points (local frame; non-finite ones are skipped).
    pub fn set_rally_points(&mut self, points: &[Vector3<f32>]) {
        self.rtl.set_rally_points(points);
    }

    pub fn rally_points(&self) -> &[Vector3<f32>] {
        self.rtl.rally_points()
    }

    /// A HEARTBEAT from a ground station (MAV_TYPE_GCS) arrived.
    pub fn gcs_heartbeat(&mut self, now_us: u64) {
        if self.failsafes.link.heartbeat(self.link_clock.stamp(now_us)) {
            self.events.push(FlightEvent::DataLinkRegained);
        }
    }

    /// Sets the link clock [us, monotonic]: the clock the clients' setpoint streams run on, when
    /// it differs from the flight clock (SITL at `--speed N`: the wall clock). Without it the
    /// offboard watchdog uses the flight clock alone, as on the vehicle.
    pub fn set_link_clock(&mut self, link_now_us: u64) {
        self.link_clock.set(link_now_us);
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.arming.armed()
    }

    pub fn failsafe(&self) -> bool {
        self.failsafes.active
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
        self.offboard.rejected()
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
        if self.land.on_ground() {
            if self.armed() && self.mode == FlightMode::Takeoff {
                LandedState::Takeoff
            } else {
                LandedState::OnGround
            }
        } else {
            match self.mode {
                FlightMode::Takeoff => LandedState::Takeoff,
                FlightMode::Land => LandedState::Landing,
                FlightMode::Rtl if self.rtl.descending() => LandedState::Landing,
                FlightMode::Mission if self.mission.landing() => LandedState::Landing,
                _ => LandedState::InAir,
            }
        }
    }

    /// Descending to land on purpose (Land, RTL's last leg, a mission's LAND).
    fn descending(&self) -> bool {
        self.mode == FlightMode::Land
            || (self.mode == FlightMode::Rtl && self.rtl.descending())
            || (self.mode == FlightMode::Mission && self.mission.landing())
    }

    /// Where RTL returns to (home or the nearest rally point).
    pub fn rtl_target(&self) -> Vector3<f32> {
        self.rtl.target()
    }

    /// The estimator's verdict, every tick: whether its estimate can be flown on. Losing it in
    /// the air lands (PX4's navigation failsafe with no position: descend); arming waits for it.
    /// The battery monitor's warning level (see [`Failsafes::check_battery`]).
    pub fn set_battery_warning(&mut self, level: BatteryWarning) {
        self.failsafes.set_battery(level);
    }

    pub fn set_navigation(&mut self, now_us: u64, ok: bool) {
        if !self.failsafes.set_nav(ok) {
            return;
        }
        if ok {
            self.events.push(FlightEvent::NavigationRegained);
            return;
        }
        let in_air = self.armed() && !self.land.on_ground() && self.mode != FlightMode::Land;
        let trip = Trip {
            event: FlightEvent::NavigationLost,
            reaction: in_air.then_some(Reaction::Land),
        };
        self.trip(now_us, trip);
    }

    /// What a live IMU says of ground contact, for the land detector while the estimate is
    /// not usable (`None`: no live IMU). Set by the caller before each tick.
    pub fn set_ground_hint(&mut self, hint: Option<GroundHint>) {
        self.ground_hint = hint;
    }

    /// The vehicle flies on an estimator that is not valid yet: arming waits for
    /// [`FlightManager::set_navigation`] to report it valid (no event: nothing was lost).
    pub fn require_navigation(&mut self) {
        let _ = self.failsafes.set_nav(false);
    }

    /// Whether the state estimate is usable ([`FlightManager::set_navigation`]).
    pub fn navigation_ok(&self) -> bool {
        self.failsafes.nav_ok()
    }

    // ----- mode switching -------------------------------------------------------------------

    /// A follow-me target fix (FOLLOW_TARGET, paper frame); refused if not finite, beyond
    /// `max_distance_m` from home or faster than `max_speed_m_s`.
    pub fn follow_target(&mut self, now_us: u64, t: FollowTarget) -> Result<(), Refusal> {
        let ok = t.pos.iter().chain(t.vel.iter()).all(|c| c.is_finite());
        let far = (t.pos - self.home).norm() > self.params.max_distance_m;
        if !ok || far || t.vel.norm() > self.params.max_speed_m_s {
            return Err(Refusal::InvalidSetpoint);
        }
        self.follow
            .receive(t, self.link_clock.stamp(now_us), now_us);
        Ok(())
    }

    /// AUTO.FOLLOW_TARGET: armed and in the air; holds until a target comes.
    fn start_follow(&mut self) -> Result<(), Refusal> {
        if !self.armed() {
            return Err(Refusal::NotArmed);
        }
        if self.land.on_ground() {
            return Err(Refusal::OnGround);
        }
        self.enter(FlightMode::FollowMe);
        self.failsafes.active = false;
        self.cap_speed(self.params.follow.max_vel_m_s);
        Ok(())
    }

    /// A stick input (MANUAL_CONTROL, normalised) and the controller limits STABILIZED scales
    /// it to; refused unless [`StickInput::is_valid`]. Flown in POSCTL and STABILIZED;
    /// elsewhere it only keeps the loss watch fed.
    pub fn manual_control(
        &mut self,
        now_us: u64,
        input: StickInput,
        limits: StickLimits,
    ) -> Result<(), Refusal> {
        if !input.is_valid() {
            return Err(Refusal::InvalidSetpoint);
        }
        let _ = self
            .sticks
            .receive(input, limits, self.link_clock.stamp(now_us));
        Ok(())
    }

    /// The last stick input (MANUAL_CONTROL), when it came [us, flight clock] and whether it
    /// is still fresh at `now_us` (younger than `COM_RC_LOSS_T`): for the log's
    /// `manual_control_setpoint`.
    pub fn last_sticks(&self, now_us: u64) -> Option<(StickInput, u64, bool)> {
        let (input, at_us) = self.sticks.last_input()?;
        let fresh = self
            .sticks
            .fresh(now_us, &self.link_clock, &self.params)
            .is_some();
        Some((input, at_us, fresh))
    }

    /// Switches the recorded mode (event on change) and restarts the shaper from the last
    /// reference: every mode starts bumpless.
    fn enter(&mut self, mode: FlightMode) {
        if mode != self.mode {
            self.events.push(FlightEvent::ModeChanged(mode));
            if self.mode == FlightMode::Mission {
                self.mission.pause();
            }
        }
        self.mode = mode;
        self.flying = None;
        self.orbit = None;
        self.offboard.stop_direct();
        let _ = self.shaper.reset(&self.reference);
        // A go-to's speed cap lasts until the next mode change.
        if self.shaper.limits() != &self.params.shaper {
            let _ = self.shaper.set_limits(self.params.shaper);
        }
    }

    /// A failsafe tripped: report it, then react (and set the failsafe flag).
    fn trip(&mut self, now_us: u64, trip: Trip) {
        self.events.push(trip.event);
        let Some(reaction) = trip.reaction else {
            return;
        };
        match reaction {
            Reaction::Hold => {
                if self.mode != FlightMode::Hold {
                    self.enter(FlightMode::Hold);
                }
            }
            Reaction::HoldUnlessLanding => {
                if !matches!(self.mode, FlightMode::Hold | FlightMode::Land) {
                    self.enter(FlightMode::Hold);
                }
            }
            Reaction::Return => {
                if self.mode != FlightMode::Rtl && self.rtl().is_err() {
                    self.enter(FlightMode::Hold);
                }
            }
            Reaction::Land => {
                if self.mode != FlightMode::Land {
                    self.enter(FlightMode::Land);
                    self.start_descent(now_us);
                }
            }
        }
        self.failsafes.active = true;
    }

    // ----- commands -------------------------------------------------------------------------

    /// Arms. Without `force`: the state must be finite and at rest (below
    /// [`ARM_MAX_SPEED`]), the vehicle on the ground, no failsafe in force, mode not Land/RTL.
    /// With `force` only finiteness is checked. Arming when armed is Ok and changes nothing.
    /// Sets home to the position (and yaw) at arming.
    pub fn arm(&mut self, now_us: u64, state: &VehicleState, force: bool) -> Result<(), Refusal> {
        if self.armed() {
            return Ok(());
        }
        let checks = ArmChecks {
            on_ground: self.land.on_ground(),
            failsafe: self.failsafes.active,
            battery_critical: self.failsafes.battery_critical(),
            nav_ok: self.failsafes.nav_ok(),
            mode: self.mode,
        };
        Arming::check(state, force, &checks)?;
        self.home = state.pos;
        self.home_yaw = wrap_pi(state.eta.z);
        self.refresh_fence_limits();
        self.reference = ReferenceSample::hold(state.pos, self.home_yaw);
        let _ = self.shaper.reset(&self.reference);
        self.arming.arm(now_us);
        self.land.armed();
        self.attitude_failure.reset();
        self.events.push(FlightEvent::Armed);
        match self.mode {
            FlightMode::Offboard => {
                if let Some(sp) = self.offboard.last_setpoint() {
                    self.offboard.apply(&sp, &mut self.shaper);
                }
            }
            FlightMode::Land
            | FlightMode::Rtl
            | FlightMode::Takeoff
            | FlightMode::Trajectory
            | FlightMode::Orbit
            | FlightMode::FollowMe => self.enter(FlightMode::Hold),
            // Armed in AUTO.MISSION: the mission starts (with a takeoff), as in PX4.
            FlightMode::Mission => self.mission.start(true),
            FlightMode::Hold
            | FlightMode::Posctl
            | FlightMode::Stabilized
            | FlightMode::Altctl
            | FlightMode::Acro => {}
        }
        Ok(())
    }

    /// Disarms. Refused in the air unless `force`. Disarming when disarmed is Ok.
    pub fn disarm(&mut self, _now_us: u64, force: bool) -> Result<(), Refusal> {
        if !self.armed() {
            return Ok(());
        }
        if !self.land.on_ground() && !force {
            return Err(Refusal::InAir);
        }
        let reason = if self.land.on_ground() {
            DisarmReason::Command
        } else {
            DisarmReason::Forced
        };
        self.do_disarm(reason);
        Ok(())
    }

    fn do_disarm(&mut self, reason: DisarmReason) {
        self.arming.disarm();
        self.land.disarmed();
        self.events.push(FlightEvent::Disarmed(reason));
        self.mission.landed();
        if matches!(
            self.mode,
            FlightMode::Takeoff
                | FlightMode::Land
                | FlightMode::Rtl
                | FlightMode::Trajectory
                | FlightMode::Mission
                | FlightMode::Orbit
                | FlightMode::FollowMe
        ) {
            self.enter(FlightMode::Hold);
        }
    }

    /// Commands a mode (see [`FlightMode`]). Setting the current mode again is Ok and changes
    /// nothing. Clears the failsafe flag when accepted.
    pub fn set_mode(&mut self, now_us: u64, mode: FlightMode) -> Result<(), Refusal> {
        if mode == self.mode {
            self.failsafes.active = false;
            return Ok(());
        }
        match mode {
            FlightMode::Hold | FlightMode::Posctl => {
                self.enter(mode);
                self.failsafes.active = false;
                Ok(())
            }
            FlightMode::Stabilized | FlightMode::Altctl | FlightMode::Acro => {
                if self
                    .sticks
                    .fresh(now_us, &self.link_clock, &self.params)
                    .is_none()
                {
                    return Err(Refusal::NoStickInput);
                }
                self.enter(mode);
                self.failsafes.active = false;
                Ok(())
            }
            FlightMode::Takeoff => self.takeoff(now_us),
            FlightMode::Land => self.land(now_us),
            FlightMode::Rtl => self.rtl(),
            FlightMode::Trajectory => Err(Refusal::UseFlyTrajectory),
            FlightMode::Orbit => Err(Refusal::UseOrbitCommand),
            FlightMode::FollowMe => self.start_follow(),
            FlightMode::Mission => Err(Refusal::UseStartMission),
            FlightMode::Offboard => {
                if !self.offboard.fresh(now_us, &self.link_clock, &self.params) {
                    return Err(Refusal::NoOffboardSignal);
                }
                self.enter(FlightMode::Offboard);
                self.failsafes.active = false;
                if let Some(sp) = self.offboard.last_setpoint() {
                    if self.armed() {
                        self.offboard.apply(&sp, &mut self.shaper);
                    }
                }
                Ok(())
            }
        }
    }

    /// Takeoff: climb (holding xy) to home z + `MIS_TAKEOFF_ALT`, then Hold. Armed required.
    pub fn takeoff(&mut self, now_us: u64) -> Result<(), Refusal> {
        let _ = now_us;
        if !self.armed() {
            return Err(Refusal::NotArmed);
        }
        if self.mode == FlightMode::Takeoff {
            self.failsafes.active = false;
            return Ok(());
        }
        self.enter(FlightMode::Takeoff);
        self.failsafes.active = false;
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
        self.failsafes.active = false;
        Ok(())
    }

    fn start_descent(&mut self, now_us: u64) {
        let vz = if self.land.on_ground() {
            if self.armed() {
                self.land.land_commanded(now_us);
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
        if !self.armed() {
            return Err(Refusal::NotArmed);
        }
        if self.land.on_ground() {
            return Err(Refusal::OnGround);
        }
        self.enter(FlightMode::Rtl);
        self.failsafes.active = false;
        let return_alt_m = self.params.rtl_return_alt_m;
        self.rtl.start(
            &mut self.shaper,
            self.reference.pos,
            self.home,
            return_alt_m,
        );
        Ok(())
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
        if !self.armed() {
            return Err(Refusal::NotArmed);
        }
        let retry = self.mode == FlightMode::Trajectory
            && self.flying.is_some_and(|f| f.is_retry(kind, now_us));
        if retry {
            return Ok(());
        }
        if !state_finite(state) {
            return Err(Refusal::NonFiniteState);
        }
        if self.land.on_ground() {
            return Err(Refusal::OnGround);
        }
        if !builtin::at_rest(state, &self.reference) {
            return Err(Refusal::Moving);
        }
        let flying = Flying::start(kind, &self.reference, self.home, &self.params, now_us)?;
        self.enter(FlightMode::Trajectory);
        self.failsafes.active = false;
        self.flying = Some(flying);
        Ok(())
    }

    /// An offboard setpoint. Validated whole: every given field finite, position within
    /// `max_distance_m` of home, `|vel| <= max_speed_m_s`, `|acc| <= MAX_SETPOINT_ACC`,
    /// `|yaw_rate| <= MAX_SETPOINT_YAW_RATE`, and a supported combination. A rejected setpoint
    /// is counted and is not proof of life. An accepted one is stored (proof of life for
    /// entering Offboard) and, in Offboard while armed, applied at once.
    pub fn offboard_setpoint(&mut self, now_us: u64, sp: OffboardSetpoint) -> Result<(), Refusal> {
        let limits = SetpointLimits {
            params: &self.params,
            home: self.home,
        };
        self.offboard
            .receive(sp, self.link_clock.stamp(now_us), &limits)?;
        if self.mode == FlightMode::Offboard && self.armed() {
            self.offboard.apply(&sp, &mut self.shaper);
        }
        Ok(())
    }

    /// An offboard attitude setpoint (SET_ATTITUDE_TARGET: angles, or body rates): finite,
    /// thrust within `0..=thrust_max` [N], rates bounded. An accepted one is proof of life like a
    /// position setpoint and, in Offboard, drives the attitude loop alone until a position or
    /// velocity setpoint comes.
    pub fn offboard_attitude(
        &mut self,
        now_us: u64,
        sp: AttitudeSetpoint,
        thrust_max: f32,
    ) -> Result<(), Refusal> {
        self.offboard
            .receive_attitude(sp, self.link_clock.stamp(now_us), thrust_max)
    }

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
        mission::feasible(input, &self.home, &self.params, self.fence()).map_err(|e| match e {
            MissionRefusal::NoMission => Refusal::NoMission,
            MissionRefusal::Infeasible => Refusal::MissionInfeasible,
            MissionRefusal::OutsideFence => Refusal::OutsideFence,
        })?;
        if self.mode == FlightMode::Mission {
            self.failsafes.active = false;
            return Ok(());
        }
        self.enter(FlightMode::Mission);
        self.failsafes.active = false;
        self.mission.start(self.armed());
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
        if ok && self.mode == FlightMode::Mission && self.armed() {
            let _ = self.shaper.reset(&self.reference);
        }
        ok
    }

    // ----- the tick -------------------------------------------------------------------------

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
        if self.mode == FlightMode::Offboard
            && !self.offboard.fresh(now_us, &self.link_clock, &self.params)
        {
            let reaction = Reaction::for_offboard_loss(self.params.offboard_loss_action);
            let trip = Trip {
                event: FlightEvent::OffboardLost,
                reaction: Some(reaction),
            };
            self.trip(now_us, trip);
        }
        let mut progress = None;
        if !self.armed() {
            self.hold_disarmed(state, finite);
        } else {
            progress = self.advance(now_us, mission);
            self.take_reference();
            if self.mode == FlightMode::Offboard && finite {
                self.offboard.integrate_rates(now_us, &state.eta);
            } else {
                self.offboard.forget_rates();
            }
            if self.mode == FlightMode::Stabilized && finite {
                let yaw_rate_max = self.shaper.limits().yaw_rate;
                self.sticks
                    .step_stabilized(now_us, state.eta.z, yaw_rate_max);
            } else if self.mode == FlightMode::Acro && finite {
                self.sticks.step_acro(now_us, &state.eta);
            } else {
                self.sticks.leave_stabilized();
            }
            if self.attitude_in_force().is_some() && finite {
                self.follow_state(state);
            } else if self.mode == FlightMode::Offboard && finite {
                if let Some(acc) = self.offboard.acceleration_only() {
                    self.follow_acceleration(state, acc);
                }
            } else if self.mode == FlightMode::Altctl && finite {
                self.altctl_horizontal(now_us, state);
            }
            if finite {
                self.detect_ground(now_us, state);
                self.detect_attitude_failure(now_us, state);
            }
            self.check_failsafes(now_us);
            if let Some(reason) =
                self.arming
                    .auto_disarm_due(now_us, &self.land, self.mode, &self.params)
            {
                self.do_disarm(reason);
            }
        }
        FlightOutput {
            reference: self.reference,
            attitude: self.attitude_in_force(),
            motors_on: self.armed(),
            spooled_down: self.armed()
                && self.land.on_ground()
                && self.land.flown()
                && self.land.landed_at_us().is_some()
                && self.descending(),
            mode: self.mode,
            landed: self.landed_state(),
            armed: self.armed(),
            failsafe: self.failsafes.active,
            trajectory_progress: progress,
            events: self.events.take_tick(),
        }
    }

    /// The offboard attitude demand, while it drives the vehicle (armed, in Offboard, the
    /// newest setpoint an attitude one).
    fn attitude_in_force(&self) -> Option<AttitudeDemand> {
        if !self.armed() {
            return None;
        }
        match self.mode {
            FlightMode::Offboard => self.offboard.attitude_demand(),
            FlightMode::Stabilized | FlightMode::Acro => self.sticks.stabilized_demand(),
            _ => None,
        }
    }

    /// Flying on an attitude demand: the reference is the measured position and velocity, so
    /// the geofence prediction sees the real motion and a switch to Hold brakes from it.
    fn follow_state(&mut self, state: &VehicleState) {
        self.reference = ReferenceSample {
            vel: state.vel,
            ..ReferenceSample::hold(state.pos, wrap_pi(state.eta.z))
        };
        let _ = self.shaper.reset(&self.reference);
    }

    /// An acceleration-only offboard setpoint (PX4 feeds it to its thrust vector): the
    /// reference is the measured position and velocity with the setpoint's acceleration, so
    /// the controller flies the acceleration as feedforward alone and its position and
    /// velocity errors stay zero. Yaw: the setpoint's, else held where the vehicle points
    /// (turning at the setpoint's yaw rate).
    fn follow_acceleration(
        &mut self,
        state: &VehicleState,
        (acc, yaw, yaw_rate): (Vector3<f32>, Option<f32>, Option<f32>),
    ) {
        let yaw_rate = if yaw.is_some() {
            0.0
        } else {
            yaw_rate.unwrap_or(0.0)
        };
        // The shaper, reset below with the yaw rate, turned the reference already this tick.
        let yaw = yaw.unwrap_or(self.reference.yaw);
        self.reference = ReferenceSample {
            vel: state.vel,
            acc,
            yaw_rate,
            ..ReferenceSample::hold(state.pos, wrap_pi(yaw))
        };
        let _ = self.shaper.reset(&self.reference);
    }

    /// ALTCTL: the shaper flew the height and the heading from the sticks (as POSCTL); the
    /// horizontal reference is the measured position and velocity with the sticks'
    /// acceleration. Without fresh sticks (the loss failsafe acts): none, drifting.
    fn altctl_horizontal(&mut self, now_us: u64, state: &VehicleState) {
        let (ax, ay) = match self.sticks.fresh(now_us, &self.link_clock, &self.params) {
            Some(input) => {
                Sticks::altctl_acceleration(&input, self.reference.yaw, self.sticks.tilt_max())
            }
            None => (0.0, 0.0),
        };
        let r = &mut self.reference;
        r.pos.x = state.pos.x;
        r.pos.y = state.pos.y;
        r.vel.x = state.vel.x;
        r.vel.y = state.vel.y;
        r.acc.x = ax;
        r.acc.y = ay;
        let _ = self.shaper.reset(&self.reference);
    }

    /// Disarmed: the reference holds at the measured position (so arming is bumpless).
    fn hold_disarmed(&mut self, state: &VehicleState, finite: bool) {
        let hold = if finite {
            ReferenceSample::hold(state.pos, wrap_pi(state.eta.z))
        } else {
            ReferenceSample::hold(self.reference.pos, self.reference.yaw)
        };
        self.reference = hold;
        let _ = self.shaper.reset(&hold);
    }

    /// The shaper's sample becomes the reference (yaw wrapped); a non-finite one is replaced
    /// by a hold at the last reference.
    fn take_reference(&mut self) {
        let mut r = self.shaper.sample();
        r.yaw = wrap_pi(r.yaw);
        if r.is_finite() {
            self.reference = r;
        } else {
            self.reference = ReferenceSample::hold(self.reference.pos, self.reference.yaw);
            let _ = self.shaper.reset(&self.reference);
        }
    }

    /// Steps the active mode; the shaper then holds the new reference.
    fn advance(&mut self, now_us: u64, input: Option<&MissionInput>) -> Option<(BuiltInKind, f32)> {
        match self.mode {
            FlightMode::Mission => self.advance_mission(now_us, input),
            FlightMode::Posctl | FlightMode::Altctl => {
                let p = &self.params;
                if let Some(input) = self.sticks.fresh(now_us, &self.link_clock, p) {
                    Sticks::apply(&input, self.reference.yaw, &mut self.shaper);
                }
                self.shaper.step();
            }
            // STABILIZED: the reference follows the vehicle (`follow_state`).
            FlightMode::Hold | FlightMode::Land | FlightMode::Stabilized | FlightMode::Acro => {
                self.shaper.step();
            }
            FlightMode::Takeoff => {
                self.shaper.step();
                if self.shaper.settled(LEG_POS_TOL, LEG_VEL_TOL) {
                    self.events.push(FlightEvent::TakeoffComplete);
                    self.reference = self.shaper.sample();
                    self.enter(FlightMode::Hold);
                }
            }
            FlightMode::Rtl => self.rtl.step(&mut self.shaper, self.params.land_speed_m_s),
            FlightMode::Offboard => self.offboard.step(&mut self.shaper),
            FlightMode::Trajectory => return self.advance_trajectory(now_us),
            FlightMode::Orbit => self.advance_orbit(now_us),
            FlightMode::FollowMe => self.follow.step(
                now_us,
                &self.link_clock,
                &self.params,
                self.home.z,
                self.reference.pos,
                &mut self.shaper,
            ),
        }
        None
    }

    /// A tick of Orbit; the asked turns flown, Hold (braking from the circle).
    fn advance_orbit(&mut self, now_us: u64) {
        let done = match self.orbit.as_mut() {
            Some(o) => o.step(now_us, &mut self.shaper),
            None => {
                self.shaper.step();
                false
            }
        };
        if done {
            self.take_reference();
            self.enter(FlightMode::Hold);
        }
    }

    /// A tick of AUTO.MISSION: the mission run drives the shaper and may ask for a landing or
    /// an RTL.
    fn advance_mission(&mut self, now_us: u64, input: Option<&MissionInput>) {
        let mut ctx = Ctx {
            now_us,
            shaper: &mut self.shaper,
            reference: self.reference,
            params: &self.params,
            home: self.home,
            on_ground: self.land.on_ground(),
            input,
        };
        let was_complete = self.mission.state() == mission::MissionState::Complete;
        let action = self.mission.step(&mut ctx);
        if !was_complete && self.mission.state() == mission::MissionState::Complete {
            self.events.push(FlightEvent::MissionComplete);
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
    }

    /// A tick of a built-in trajectory; at its end the reference brakes from its last sample
    /// in Hold.
    fn advance_trajectory(&mut self, now_us: u64) -> Option<(BuiltInKind, f32)> {
        let Some(f) = self.flying else {
            // Not reachable (entered only with a trajectory); hold.
            self.enter(FlightMode::Hold);
            self.shaper.step();
            return None;
        };
        if let Some(progress) = f.follow(now_us, &mut self.shaper) {
            return Some((f.kind(), progress));
        }
        self.reference = self.shaper.sample();
        self.events.push(FlightEvent::TrajectoryComplete);
        self.enter(FlightMode::Hold);
        Some((f.kind(), 1.0))
    }

    /// The land detector's tick (see [`super`]); a touchdown ends a mission's LAND and stops
    /// a descent smoothly.
    fn detect_ground(&mut self, now_us: u64, state: &VehicleState) {
        let descending = !self.land.on_ground() && self.descending();
        let inputs = LandInputs {
            params: &self.params,
            home_z: self.home.z,
            reference_z: self.reference.pos.z,
            descending,
            nav_ok: self.failsafes.nav_ok(),
            ground_hint: self.ground_hint,
        };
        match self.land.update(now_us, state, &inputs) {
            Some(Touch::LiftOff) => self.events.push(FlightEvent::LiftOff),
            Some(Touch::Landed) => {
                self.events.push(FlightEvent::Landed);
                if self.mission.landing() {
                    self.mission.landed();
                    self.events.push(FlightEvent::MissionComplete);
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
            None => {}
        }
    }

    /// The failsafe watches of an armed tick, in order; each trip reacts at once. (A battery
    /// check goes here.)
    /// An attitude failure in the air terminates the flight: the rotors stop.
    fn detect_attitude_failure(&mut self, now_us: u64, state: &VehicleState) {
        if !self.armed() || self.land.on_ground() {
            self.attitude_failure.reset();
            return;
        }
        if self
            .attitude_failure
            .update(now_us, state.eta.x, state.eta.y, &self.params)
        {
            self.events.push(FlightEvent::AttitudeFailure);
            self.do_disarm(DisarmReason::FlightTermination);
        }
    }

    fn check_failsafes(&mut self, now_us: u64) {
        let on_ground = self.land.on_ground();
        if let Some(trip) = self
            .failsafes
            .check_fence(on_ground, &self.reference, &self.params)
        {
            self.trip(now_us, trip);
        }
        let on_ground = self.land.on_ground();
        if let Some(trip) =
            self.failsafes
                .check_link(now_us, on_ground, &self.link_clock, &self.params)
        {
            self.trip(now_us, trip);
        }
        let in_air = self.armed() && !self.land.on_ground();
        if let Some(trip) = self.failsafes.check_battery(in_air, &self.params) {
            self.trip(now_us, trip);
        }
        // Stick loss matters where the sticks fly the vehicle: POSCTL and STABILIZED in the
        // air.
        let sticks_fly = matches!(
            self.mode,
            FlightMode::Posctl | FlightMode::Stabilized | FlightMode::Altctl | FlightMode::Acro
        ) && !self.land.on_ground();
        if sticks_fly && self.sticks.new_loss(now_us, &self.link_clock, &self.params) {
            let trip = Trip {
                event: FlightEvent::ManualControlLost,
                reaction: Reaction::for_link(self.params.rc_loss_action),
            };
            self.trip(now_us, trip);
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
