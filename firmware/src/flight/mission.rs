//! Mission execution (AUTO.MISSION): walks the mission items from the current one and turns
//! each run of waypoints into one smooth path ([`crate::mission::path`]) that the tracker
//! follows exactly (position, velocity and acceleration), with the yaw shaped on the side.
//!
//! A *section* is the run of waypoint-like items (WAYPOINT, LOITER_TIME, LOITER_UNLIM, TAKEOFF,
//! LAND with a position) from rest to the next stop: a waypoint with a hold time or without
//! autocontinue, a loiter, a takeoff or land, the last item, or an item that is not a waypoint
//! (DELAY, RTL, a built-in trajectory). DO_CHANGE_SPEED and DO_JUMP are applied while the section
//! is planned (a jump is followed and its counter taken when the reference passes it), so a
//! zig-zag repeated by DO_JUMP is one smooth path. Each section starts and ends at rest.
//!
//! Events: MISSION_ITEM_REACHED for every item (a fly-through waypoint when the reference
//! passes its corner, a stop on arrival, DO items when the walk passes them, a delay or loiter
//! when it ends, LAND on touchdown, RTL when it hands over), and the current item as it moves.
//!
//! PX4 choices followed (`docs/missions.md` sections 6-8): started on the
//! ground, the vehicle first climbs to `MIS_TAKEOFF_ALT` above home unless the first item is a
//! TAKEOFF; HOLD pauses and AUTO.MISSION resumes at the current item (re-planned from where the
//! vehicle stopped); the last waypoint is held with the mission COMPLETE; an RTL item hands over
//! to RTL mode (which lands and disarms). Choices of ours: a waypoint yaw (param 4) is shaped
//! toward while flying the leg that ends there, NaN keeps the heading (no "yaw toward the next
//! waypoint", which PX4 defaults to: this helicopter's paper controller tracks a given yaw).

use super::params::FlightParams;
use super::shaper::{Goal, Shaper};
use crate::control::wrap_pi;
use crate::frames::{self, GeoOrigin};
use crate::mission::fence::Fence;
use crate::mission::path::{Path, PathLimits, PathPoint, MAX_PATH_POINTS};
use crate::mission::{cmd, frame, Item, MISSION_CAPACITY};
use crate::trajectory::{Helix, Quintic, ReferenceSample, Trajectory};
use heapless::Vec;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// `MISSION_STATE` of MISSION_CURRENT.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissionState {
    NoMission = 1,
    NotStarted = 2,
    Active = 3,
    Paused = 4,
    Complete = 5,
}

/// What the flight manager is given each tick while a mission exists.
#[derive(Clone, Copy, Debug)]
pub struct MissionInput<'a> {
    pub items: &'a [Item],
    /// The plan's opaque id (a new id means a new plan).
    pub opaque_id: u32,
    pub origin: GeoOrigin,
}

/// What the mission asks of the flight manager.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissionAction {
    /// Descend where the reference is and land (then auto-disarm).
    Land,
    /// Switch to RTL.
    Rtl,
    /// Fly a built-in trajectory from here (its item is reached when it ends).
    Trajectory,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Anchor {
    Start,
    /// When the reference passes path point `k`.
    Passed(u8),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum SectionEvent {
    Reached(u16),
    Current(u16),
    Jump(u16),
    Cruise(Option<f32>),
    Yaw(f32),
}

/// What happens when a section's path ends.
#[derive(Clone, Copy, Debug, PartialEq)]
enum SectionEnd {
    /// Go on with item `next`.
    Continue(u16),
    /// Hold for the time, then item `next`.
    HoldFor(u64, u16),
    /// Hold until told otherwise (LOITER_UNLIM).
    HoldForever,
    /// Land here (NAV_LAND).
    Land,
    /// No more items: hold, mission complete.
    Complete,
}

#[derive(Clone, Debug)]
struct Section {
    path: Path,
    start_us: u64,
    events: Vec<(Anchor, SectionEvent), 48>,
    fired: usize,
    end: SectionEnd,
}

#[derive(Clone, Debug)]
enum Phase {
    /// Waiting to be flown (disarmed, paused or just entered).
    Idle,
    /// Braking to rest before planning from the reference.
    Brake,
    /// Flying [`MissionRun::section`].
    Section,
    /// Holding until the time (None: until told), then item `next`.
    Hold {
        until_us: Option<u64>,
        next: u16,
        reached: Option<u16>,
    },
    /// A built-in trajectory item, then item `next`.
    Trajectory {
        traj: Trajectory,
        start_us: u64,
        seq: u16,
    },
    /// Descending to land (item `seq`).
    Landing { seq: u16 },
    /// Complete (holding) or handed over.
    Done,
}

/// The mission's execution state, kept by the flight manager.
#[derive(Clone, Debug)]
pub struct MissionRun {
    /// The section being flown (in `Phase::Section`). Kept here and planned in place: a path
    /// is 3.6 KB, and the board's stack is small.
    section: Section,
    current: u16,
    state: MissionState,
    phase: Phase,
    jumps: [u16; MISSION_CAPACITY],
    cruise: Option<f32>,
    opaque_id: u32,
    reached: Vec<u16, 16>,
    /// The item reached last (PX4's `mission_result.seq_reached`), kept when `reached` is
    /// taken.
    last_reached: Option<u16>,
    changed: bool,
    /// Sequence and total of the plan as last seen.
    total: u16,
}

impl Default for MissionRun {
    fn default() -> Self {
        MissionRun {
            section: Section {
                path: Path::EMPTY,
                start_us: 0,
                events: Vec::new(),
                fired: 0,
                end: SectionEnd::Complete,
            },
            current: 0,
            state: MissionState::NoMission,
            phase: Phase::Idle,
            jumps: [0; MISSION_CAPACITY],
            cruise: None,
            opaque_id: 0,
            reached: Vec::new(),
            last_reached: None,
            changed: true,
            total: 0,
        }
    }
}

impl MissionRun {
    /// Back to [`MissionRun::default`], in place (a new value would be built on the stack
    /// first: 4.7 KB). Every field is named: one added must be reset here too.
    pub(crate) fn reset(&mut self) {
        let MissionRun {
            section,
            current,
            state,
            phase,
            jumps,
            cruise,
            opaque_id,
            reached,
            last_reached,
            changed,
            total,
        } = self;
        let Section {
            path,
            start_us,
            events,
            fired,
            end,
        } = section;
        *path = Path::EMPTY;
        *start_us = 0;
        events.clear();
        *fired = 0;
        *end = SectionEnd::Complete;
        *current = 0;
        *state = MissionState::NoMission;
        *phase = Phase::Idle;
        *jumps = [0; MISSION_CAPACITY];
        *cruise = None;
        *opaque_id = 0;
        reached.clear();
        *last_reached = None;
        *changed = true;
        *total = 0;
    }
}

/// Context a tick of the mission works in.
pub(super) struct Ctx<'a> {
    pub now_us: u64,
    pub shaper: &'a mut Shaper,
    pub reference: ReferenceSample,
    pub params: &'a FlightParams,
    pub home: Vector3<f32>,
    pub on_ground: bool,
    pub input: Option<&'a MissionInput<'a>>,
}

/// Why a mission cannot start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissionRefusal {
    NoMission,
    /// A position item is not finite or too far from home.
    Infeasible,
    /// A position item, or the straight leg between two, outside the geofence.
    OutsideFence,
}

fn finite3(v: &Vector3<f32>) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// Local (paper-frame) position of an item; `here` supplies what the item leaves out (0/0
/// latitude/longitude of TAKEOFF and LAND).
pub fn item_position(
    it: &Item,
    origin: &GeoOrigin,
    home: &Vector3<f32>,
    here: &Vector3<f32>,
) -> Vector3<f32> {
    let (x, y) = if it.x == 0 && it.y == 0 && matches!(it.command, cmd::NAV_TAKEOFF | cmd::NAV_LAND)
    {
        (here.x, here.y)
    } else {
        origin.paper_xy_from_global(it.x, it.y)
    };
    let z = if it.command == cmd::NAV_LAND {
        here.z
    } else if frame::is_relative(it.frame) {
        home.z + it.z
    } else {
        origin.paper_z_from_amsl(it.z)
    };
    Vector3::new(x, y, z)
}

fn has_position(it: &Item) -> bool {
    match it.command {
        cmd::NAV_WAYPOINT | cmd::NAV_LOITER_UNLIM | cmd::NAV_LOITER_TIME | cmd::NAV_TAKEOFF => true,
        cmd::NAV_LAND => !(it.x == 0 && it.y == 0),
        cmd::SMH_FLY_TRAJECTORY => it.params[0] == 2.0,
        _ => false,
    }
}

/// Every position item of the plan is finite, within `max_distance_m` of home and inside the
/// fence, and so is the straight leg between consecutive position items (the path rounds its
/// corners inside the acceptance radius, which the fence prediction then watches).
pub fn feasible(
    input: &MissionInput,
    home: &Vector3<f32>,
    params: &FlightParams,
    fence: &Fence,
) -> Result<(), MissionRefusal> {
    if input.items.is_empty() {
        return Err(MissionRefusal::NoMission);
    }
    let mut last: Option<Vector3<f32>> = None;
    for it in input.items.iter().filter(|it| has_position(it)) {
        let here = last.unwrap_or(*home);
        let p = item_position(it, &input.origin, home, &here);
        let d = (p - home).norm();
        if !(finite3(&p) && d <= params.max_distance_m) {
            return Err(MissionRefusal::Infeasible);
        }
        if !fence.is_empty() {
            if !fence.contains(&p) {
                return Err(MissionRefusal::OutsideFence);
            }
            if let Some(a) = last {
                if !fence.segment_allowed(&a, &p) {
                    return Err(MissionRefusal::OutsideFence);
                }
            }
        }
        last = Some(p);
    }
    Ok(())
}

impl MissionRun {
    pub fn current(&self) -> u16 {
        self.current
    }

    pub fn state(&self) -> MissionState {
        self.state
    }

    pub fn total(&self) -> u16 {
        self.total
    }

    /// The item reached last, if any since the plan started.
    pub fn last_reached(&self) -> Option<u16> {
        self.last_reached
    }

    /// The plan's opaque id (MISSION_ACK's), 0 without a plan.
    pub fn opaque_id(&self) -> u32 {
        self.opaque_id
    }

    /// Items reached since the last call, oldest first.
    pub fn take_reached(&mut self) -> Vec<u16, 16> {
        core::mem::take(&mut self.reached)
    }

    /// Whether the current item or the state changed since the last call.
    pub fn take_changed(&mut self) -> bool {
        core::mem::take(&mut self.changed)
    }

    fn set_state(&mut self, s: MissionState) {
        if self.state != s {
            self.state = s;
            self.changed = true;
        }
    }

    fn set_current(&mut self, seq: u16) {
        if self.current != seq {
            self.current = seq;
            self.changed = true;
        }
    }

    fn reach(&mut self, seq: u16) {
        self.last_reached = Some(seq);
        if self.reached.is_full() {
            self.reached.remove(0);
        }
        let _ = self.reached.push(seq);
    }

    /// A plan with this id and length is in force (called every tick by the flight manager).
    /// A different plan restarts the run at item 0 (an identical re-upload changes nothing).
    pub(super) fn sync_plan(&mut self, opaque_id: u32, total: u16) -> bool {
        if opaque_id == self.opaque_id && total == self.total {
            return false;
        }
        self.opaque_id = opaque_id;
        self.total = total;
        self.current = 0;
        self.last_reached = None;
        self.jumps = [0; MISSION_CAPACITY];
        self.cruise = None;
        self.phase = Phase::Idle;
        self.state = if total == 0 {
            MissionState::NoMission
        } else {
            MissionState::NotStarted
        };
        self.changed = true;
        true
    }

    /// DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT: the next item to fly; `reset_jumps`
    /// restores the DO_JUMP counters. The flight manager re-plans if flying.
    pub(super) fn jump_to(&mut self, seq: u16, reset_jumps: bool) -> bool {
        if seq >= self.total {
            return false;
        }
        if reset_jumps {
            self.jumps = [0; MISSION_CAPACITY];
        }
        self.current = seq;
        self.changed = true;
        if self.state == MissionState::Complete {
            self.state = MissionState::NotStarted;
        }
        if !matches!(self.phase, Phase::Idle) {
            self.phase = Phase::Brake;
        }
        true
    }

    /// Entering AUTO.MISSION (armed or not): brake, then fly from the current item.
    pub(super) fn start(&mut self, armed: bool) {
        if self.state == MissionState::Complete {
            // Started again after the end: from the beginning.
            self.current = 0;
            self.jumps = [0; MISSION_CAPACITY];
            self.cruise = None;
            self.changed = true;
        }
        self.phase = if armed { Phase::Brake } else { Phase::Idle };
        if armed {
            self.set_state(MissionState::Active);
        }
    }

    /// Leaving AUTO.MISSION: paused where it is (resumed at the current item).
    /// The cruise speed of the legs planned from now on (DO_CHANGE_SPEED as a command; `None`:
    /// `MPC_XY_CRUISE`). The section being flown keeps the speed it was planned with.
    pub(super) fn set_cruise(&mut self, v: Option<f32>) {
        self.cruise = v;
    }

    pub(super) fn pause(&mut self) {
        if matches!(self.phase, Phase::Done) {
            self.phase = Phase::Idle;
            return;
        }
        self.phase = Phase::Idle;
        if self.state == MissionState::Active {
            self.set_state(MissionState::Paused);
        }
    }

    /// The vehicle landed during a mission's LAND item (or disarmed after it).
    pub(super) fn landed(&mut self) {
        if let Phase::Landing { seq } = self.phase {
            self.reach(seq);
            self.phase = Phase::Done;
            self.set_state(MissionState::Complete);
        }
    }

    pub(super) fn landing(&self) -> bool {
        matches!(self.phase, Phase::Landing { .. })
    }

    /// One tick in AUTO.MISSION while armed. Drives the shaper (its state is the reference);
    /// returns what the flight manager must do.
    pub(super) fn step(&mut self, c: &mut Ctx) -> Option<MissionAction> {
        let Some(input) = c.input else {
            self.phase = Phase::Done;
            self.hold(c);
            return None;
        };
        // Bounded: each pass either finishes or changes phase; a few items can end per tick.
        for _ in 0..8 {
            let pass = match self.phase {
                Phase::Idle => {
                    self.phase = Phase::Brake;
                    let _ = c.shaper.reset(&c.reference);
                    Pass::Again
                }
                Phase::Brake => self.brake(c, input),
                Phase::Section => self.fly_section(c, input),
                Phase::Hold {
                    until_us,
                    next,
                    reached,
                } => self.hold_until(c, input, until_us, next, reached),
                Phase::Trajectory {
                    traj,
                    start_us,
                    seq,
                } => self.fly_trajectory(c, &traj, start_us, seq),
                Phase::Landing { .. } => {
                    c.shaper.step();
                    Pass::Done(None)
                }
                Phase::Done => {
                    self.hold(c);
                    Pass::Done(None)
                }
            };
            if let Pass::Done(action) = pass {
                return action;
            }
        }
        self.hold(c);
        None
    }

    /// Brakes to rest; at rest snaps exactly onto it and starts the current item from there.
    fn brake(&mut self, c: &mut Ctx, input: &MissionInput) -> Pass {
        let r = c.shaper.sample();
        if r.vel.norm() < 1e-3 && r.acc.norm() < 1e-2 {
            let rest = ReferenceSample {
                vel: Vector3::zeros(),
                acc: Vector3::zeros(),
                ..r
            };
            let _ = c.shaper.reset_xyz(rest.pos, rest.vel, rest.acc);
            return Pass::after_next_phase(self.next_phase(c, input, rest.pos));
        }
        let _ = c.shaper.set_goals(
            Goal::Velocity(0.0),
            Goal::Velocity(0.0),
            Goal::Velocity(0.0),
        );
        c.shaper.step();
        Pass::Done(None)
    }

    /// Follows the section's path, firing the events whose anchor it has passed; at its end,
    /// what the section ends with.
    fn fly_section(&mut self, c: &mut Ctx, input: &MissionInput) -> Pass {
        let s = &mut self.section;
        let elapsed = c.now_us.saturating_sub(s.start_us);
        let duration = s.path.duration_us();
        let t = elapsed.min(duration);
        // Events whose anchor has been passed.
        let mut fire: Vec<SectionEvent, 48> = Vec::new();
        while s.fired < s.events.len() {
            let (anchor, ev) = s.events[s.fired];
            let at = match anchor {
                Anchor::Start => 0,
                Anchor::Passed(k) => s.path.passed_us(k as usize),
            };
            if at > t {
                break;
            }
            let _ = fire.push(ev);
            s.fired += 1;
        }
        let sample = s.path.sample(t);
        let end = s.end;
        let done = elapsed >= duration && s.fired >= s.events.len();
        for ev in fire {
            self.apply(c, ev);
        }
        c.shaper.step();
        let _ = c.shaper.reset_xyz(sample.pos, sample.vel, sample.acc);
        if !done {
            return Pass::Done(None);
        }
        Pass::Done(self.end_section(c, input, end, sample.pos))
    }

    /// The section's path ended at `here` (at rest).
    fn end_section(
        &mut self,
        c: &mut Ctx,
        input: &MissionInput,
        end: SectionEnd,
        here: Vector3<f32>,
    ) -> Option<MissionAction> {
        match end {
            SectionEnd::Continue(next) => {
                self.set_current(next);
                self.next_phase(c, input, here)
            }
            SectionEnd::HoldFor(us, next) => {
                self.phase = Phase::Hold {
                    until_us: Some(c.now_us.saturating_add(us)),
                    next,
                    reached: None,
                };
                None
            }
            SectionEnd::HoldForever => {
                self.phase = Phase::Hold {
                    until_us: None,
                    next: self.current,
                    reached: None,
                };
                None
            }
            SectionEnd::Land => {
                self.phase = Phase::Landing { seq: self.current };
                Some(MissionAction::Land)
            }
            SectionEnd::Complete => {
                self.phase = Phase::Done;
                self.set_state(MissionState::Complete);
                None
            }
        }
    }

    /// Holds until `until` (None: until told), then item `next` (`reached` reported first).
    fn hold_until(
        &mut self,
        c: &mut Ctx,
        input: &MissionInput,
        until: Option<u64>,
        next: u16,
        reached: Option<u16>,
    ) -> Pass {
        match until {
            Some(t) if c.now_us >= t => {
                if let Some(seq) = reached {
                    self.reach(seq);
                }
                self.set_current(next);
                let here = c.shaper.sample().pos;
                Pass::after_next_phase(self.next_phase(c, input, here))
            }
            _ => {
                self.hold(c);
                Pass::Done(None)
            }
        }
    }

    /// Flies a trajectory item; at its end the item is reached and the next follows at rest.
    fn fly_trajectory(&mut self, c: &mut Ctx, traj: &Trajectory, start_us: u64, seq: u16) -> Pass {
        let elapsed = c.now_us.saturating_sub(start_us);
        let s = traj.sample(elapsed.min(traj.duration_us()));
        let _ = c.shaper.reset(&s);
        if elapsed < traj.duration_us() {
            return Pass::Done(None);
        }
        self.reach(seq);
        self.set_current(seq + 1);
        self.phase = Phase::Brake;
        Pass::Done(None)
    }

    /// Brakes and holds where the reference stops.
    fn hold(&self, c: &mut Ctx) {
        let g = c.shaper.goals();
        if !matches!(g[0], Goal::Velocity(v) if v == 0.0) {
            let _ = c.shaper.set_goals(
                Goal::Velocity(0.0),
                Goal::Velocity(0.0),
                Goal::Velocity(0.0),
            );
        }
        c.shaper.step();
    }

    fn apply(&mut self, c: &mut Ctx, ev: SectionEvent) {
        match ev {
            SectionEvent::Reached(seq) => self.reach(seq),
            SectionEvent::Current(seq) => self.set_current(seq),
            SectionEvent::Jump(seq) => {
                if let Some(j) = self.jumps.get_mut(seq as usize) {
                    *j = j.saturating_add(1);
                }
            }
            SectionEvent::Cruise(v) => self.cruise = v,
            SectionEvent::Yaw(y) => {
                let _ = c.shaper.set_yaw_target(y);
            }
        }
    }

    /// The path limits: the shaper's; each leg's cruise speed comes with its point.
    fn limits(&self, p: &FlightParams) -> PathLimits {
        let s = &p.shaper;
        PathLimits {
            cruise_m_s: s.h_vel,
            up_m_s: s.up_vel,
            down_m_s: s.down_vel,
            h_acc: s.h_acc,
            v_acc: s.v_acc,
            jerk: s.h_jerk.min(s.v_jerk),
        }
    }

    /// At rest at `here`: starts whatever item `current` is (a section, a hold, a trajectory,
    /// a landing, an RTL) or completes the mission.
    fn next_phase(
        &mut self,
        c: &mut Ctx,
        input: &MissionInput,
        here: Vector3<f32>,
    ) -> Option<MissionAction> {
        // Started on the ground with no TAKEOFF first: climb to MIS_TAKEOFF_ALT first.
        if c.on_ground && self.plan_takeoff_climb(c, input.items, here) {
            return None;
        }
        let k = self.current as usize;
        let Some(it) = input.items.get(k).copied() else {
            self.phase = Phase::Done;
            self.set_state(MissionState::Complete);
            return None;
        };
        let seq = k as u16;
        match it.command {
            cmd::NAV_DELAY => {
                let us = (it.params[0].max(0.0) as f64 * 1e6) as u64;
                self.phase = Phase::Hold {
                    until_us: Some(c.now_us.saturating_add(us)),
                    next: seq + 1,
                    reached: Some(seq),
                };
                None
            }
            cmd::NAV_RETURN_TO_LAUNCH => {
                self.reach(seq);
                self.phase = Phase::Done;
                self.set_state(MissionState::Complete);
                Some(MissionAction::Rtl)
            }
            cmd::NAV_LAND if !has_position(&it) => {
                self.phase = Phase::Landing { seq };
                Some(MissionAction::Land)
            }
            cmd::SMH_FLY_TRAJECTORY => {
                self.phase = Phase::Trajectory {
                    traj: trajectory_item(&it, c, input, here),
                    start_us: c.now_us,
                    seq,
                };
                Some(MissionAction::Trajectory)
            }
            _ => {
                match self.plan_section(c, input, here) {
                    true => self.phase = Phase::Section,
                    false => {
                        // Nothing to fly from here (should not happen: items are validated).
                        self.reach(seq);
                        self.set_current(seq + 1);
                        self.phase = Phase::Brake;
                    }
                }
                None
            }
        }
    }

    /// On the ground with no TAKEOFF as the current item: a section straight up from `here`
    /// to `MIS_TAKEOFF_ALT` above home, then the current item. False if none was planned.
    fn plan_takeoff_climb(&mut self, c: &Ctx, items: &[Item], here: Vector3<f32>) -> bool {
        let first_is_takeoff = items
            .get(self.current as usize)
            .is_some_and(|it| it.command == cmd::NAV_TAKEOFF);
        if first_is_takeoff {
            return false;
        }
        let top = Vector3::new(here.x, here.y, c.home.z + c.params.takeoff_alt_m);
        let point = PathPoint {
            pos: top,
            stop: true,
            acceptance_radius_m: c.params.acceptance_radius_m,
            speed_m_s: c.params.cruise_m_s,
        };
        let limits = self.limits(c.params);
        let s = &mut self.section;
        if s.path.plan_into(here, &[point], &limits).is_err() {
            return false;
        }
        s.start_us = c.now_us;
        s.events.clear();
        s.fired = 0;
        s.end = SectionEnd::Continue(self.current);
        self.phase = Phase::Section;
        true
    }

    /// Walks the items from `current` and plans the section's path (see the module doc).
    fn plan_section(&mut self, c: &Ctx, input: &MissionInput, start: Vector3<f32>) -> bool {
        let p = c.params;
        let mut points: Vec<PathPoint, MAX_PATH_POINTS> = Vec::new();
        let limits = self.limits(p);
        self.section.events.clear();
        let mut walk = SectionWalk {
            k: self.current as usize,
            jumps: self.jumps,
            cruise: self.cruise,
            last: start,
            points: &mut points,
            events: &mut self.section.events,
        };
        let mut end = SectionEnd::Complete;
        for _ in 0..(4 * MISSION_CAPACITY) {
            if let Some(e) = walk.take(c, input) {
                end = e;
                break;
            }
        }
        if points.is_empty() {
            // Only DO items up to the end or the next non-path item: a zero-length section that
            // fires their events and moves on.
            let _ = points.push(PathPoint {
                pos: start,
                stop: true,
                acceptance_radius_m: p.acceptance_radius_m,
                speed_m_s: p.cruise_m_s,
            });
        }
        let s = &mut self.section;
        s.start_us = c.now_us;
        s.fired = 0;
        s.end = end;
        s.path.plan_into(start, &points, &limits).is_ok()
    }
}

/// A trajectory item from the rest at `here`: a rest-to-rest quintic to the item's position
/// (`params[0] == 2`) or the paper's helix, from the reference's yaw.
fn trajectory_item(it: &Item, c: &Ctx, input: &MissionInput, here: Vector3<f32>) -> Trajectory {
    let yaw = c.shaper.sample().yaw;
    if it.params[0] == 2.0 {
        let target = item_position(it, &input.origin, &c.home, &here);
        let d = if it.params[1].is_finite() && it.params[1] > 0.0 {
            it.params[1]
        } else {
            10.0
        };
        let mut q = Quintic::new(here, target, (d as f64 * 1e6) as u64, yaw);
        if it.params[3].is_finite() {
            let y = frames::paper_yaw_from_ned_deg(it.params[3]);
            q.yaw_end = yaw + wrap_pi(y - yaw);
        }
        Trajectory::Quintic(q)
    } else {
        let mut h = Helix::scenario_b(here);
        h.yaw = yaw;
        Trajectory::Helix(h)
    }
}

/// What one pass of [`MissionRun::step`] ended with.
enum Pass {
    /// The tick is over; what the flight manager must do.
    Done(Option<MissionAction>),
    /// The phase changed: pass again.
    Again,
}

impl Pass {
    /// After [`MissionRun::next_phase`]: an action ends the tick, else the new phase runs.
    fn after_next_phase(action: Option<MissionAction>) -> Pass {
        match action {
            Some(a) => Pass::Done(Some(a)),
            None => Pass::Again,
        }
    }
}

/// The walk over the items that makes a section's path points and events (see the module
/// doc).
struct SectionWalk<'a> {
    /// The item taken next.
    k: usize,
    /// The DO_JUMP counters as the walk takes them (the run's are taken when the reference
    /// passes a jump).
    jumps: [u16; MISSION_CAPACITY],
    cruise: Option<f32>,
    /// Where the last point is (a TAKEOFF or LAND without a position stays there).
    last: Vector3<f32>,
    points: &'a mut Vec<PathPoint, MAX_PATH_POINTS>,
    events: &'a mut Vec<(Anchor, SectionEvent), 48>,
}

impl SectionWalk<'_> {
    /// Takes item `k`; how the section ends if it ends here.
    fn take(&mut self, c: &Ctx, input: &MissionInput) -> Option<SectionEnd> {
        let Some(it) = input.items.get(self.k).copied() else {
            return Some(SectionEnd::Complete);
        };
        if self.events.len() + 4 > self.events.capacity() || self.points.is_full() {
            return Some(SectionEnd::Continue(self.k as u16));
        }
        let seq = self.k as u16;
        let anchor = match self.points.len() {
            0 => Anchor::Start,
            n => Anchor::Passed((n - 1) as u8),
        };
        match it.command {
            cmd::DO_CHANGE_SPEED => {
                self.change_speed(&it, anchor, seq);
                None
            }
            cmd::DO_JUMP => {
                self.jump(&it, anchor, seq);
                None
            }
            cmd::NAV_WAYPOINT
            | cmd::NAV_LOITER_TIME
            | cmd::NAV_LOITER_UNLIM
            | cmd::NAV_TAKEOFF
            | cmd::NAV_LAND
                if has_position(&it) =>
            {
                self.waypoint(&it, anchor, seq, c, input)
            }
            // Not part of a path: the section ends before it.
            _ => Some(SectionEnd::Continue(seq)),
        }
    }

    fn change_speed(&mut self, it: &Item, anchor: Anchor, seq: u16) {
        let v = it.params[1];
        let kind = it.params[0];
        // Horizontal speed (airspeed 0 or ground speed 1); climb/descent speeds (2, 3) are
        // accepted and not applied (the vertical limits stay).
        if !(kind == 2.0 || kind == 3.0) {
            self.cruise = if v > 0.0 { Some(v) } else { None };
            let _ = self
                .events
                .push((anchor, SectionEvent::Cruise(self.cruise)));
        }
        let _ = self.events.push((anchor, SectionEvent::Reached(seq)));
        self.k += 1;
    }

    fn jump(&mut self, it: &Item, anchor: Anchor, seq: u16) {
        let target = it.params[0] as usize;
        let repeat = it.params[1] as u16;
        let _ = self.events.push((anchor, SectionEvent::Reached(seq)));
        let k = self.k;
        if self.jumps[k] < repeat {
            self.jumps[k] += 1;
            let _ = self.events.push((anchor, SectionEvent::Jump(seq)));
            self.k = target;
        } else {
            self.k += 1;
        }
    }

    /// A waypoint-like item with a position: its path point and events; how the section ends
    /// if the point is a stop.
    fn waypoint(
        &mut self,
        it: &Item,
        anchor: Anchor,
        seq: u16,
        c: &Ctx,
        input: &MissionInput,
    ) -> Option<SectionEnd> {
        let (point, stop_end) = waypoint_point(it, seq, c, input, &self.last, self.cruise);
        let _ = self.events.push((anchor, SectionEvent::Current(seq)));
        if it.params[3].is_finite() {
            let _ = self.events.push((
                anchor,
                SectionEvent::Yaw(frames::paper_yaw_from_ned_deg(it.params[3])),
            ));
        }
        let n = self.points.len() as u8;
        let _ = self.points.push(point);
        // Reached on arrival (a fly-through waypoint at its corner); LAND on touchdown.
        if it.command != cmd::NAV_LAND {
            let _ = self
                .events
                .push((Anchor::Passed(n), SectionEvent::Reached(seq)));
        }
        self.last = point.pos;
        self.k += 1;
        point.stop.then_some(stop_end)
    }
}

/// The path point of a waypoint-like item (the previous point at `last`), and how the section
/// ends if the point is a stop (a hold time, no autocontinue, a loiter, a takeoff or land).
fn waypoint_point(
    it: &Item,
    seq: u16,
    c: &Ctx,
    input: &MissionInput,
    last: &Vector3<f32>,
    cruise: Option<f32>,
) -> (PathPoint, SectionEnd) {
    let p = c.params;
    let mut pos = item_position(it, &input.origin, &c.home, last);
    if it.command == cmd::NAV_TAKEOFF && c.on_ground && pos.z < c.home.z + p.takeoff_alt_m {
        pos.z = pos.z.max(c.home.z + p.land_alt_tolerance_m * 2.0);
    }
    let hold_s = match it.command {
        cmd::NAV_WAYPOINT | cmd::NAV_LOITER_TIME if it.params[0].is_finite() => {
            it.params[0].max(0.0)
        }
        _ => 0.0,
    };
    let (stop, stop_end) = match it.command {
        cmd::NAV_WAYPOINT => (
            hold_s > 0.0 || it.autocontinue == 0,
            if hold_s > 0.0 {
                SectionEnd::HoldFor((hold_s as f64 * 1e6) as u64, seq + 1)
            } else {
                SectionEnd::Continue(seq + 1)
            },
        ),
        cmd::NAV_LOITER_TIME => (
            true,
            SectionEnd::HoldFor((hold_s as f64 * 1e6) as u64, seq + 1),
        ),
        cmd::NAV_LOITER_UNLIM => (true, SectionEnd::HoldForever),
        cmd::NAV_LAND => (true, SectionEnd::Land),
        _ => (true, SectionEnd::Continue(seq + 1)),
    };
    let radius =
        if it.command == cmd::NAV_WAYPOINT && it.params[1].is_finite() && it.params[1] > 0.0 {
            it.params[1]
        } else {
            p.acceptance_radius_m
        };
    let speed = cruise.unwrap_or(p.cruise_m_s).min(p.shaper.h_vel);
    let point = PathPoint {
        pos,
        stop,
        acceptance_radius_m: radius,
        speed_m_s: speed,
    };
    (point, stop_end)
}
