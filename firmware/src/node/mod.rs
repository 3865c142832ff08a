//! The vehicle's MAVLink node: bytes in, bytes out, `now` given by the caller.
//!
//! It owns the flight-mode state machine ([`crate::flight`]), the controller and the
//! parameters, and speaks the PX4 flavour of MAVLink that MAVSDK, pymavlink and MAVProxy
//! expect (`shared/design/mavlink-wire.md`). It owns no socket and no clock: the SITL bridge
//! feeds it UDP datagrams, the board feeds it UART bytes, and both call [`Node::tick`] at the
//! controller rate with the state estimate and the time.
//!
//! Everything inside is in the paper's frame (z up); [`crate::frames`] converts at the edge.

mod commands;
mod mission;
pub mod sensors;
mod setpoint;
pub mod signing;
mod storage;
pub mod telemetry;

use crate::control::{Command, Controller, SatFlags, TickOutput, VehicleState};
use crate::flight::{FenceAction, FlightEvent, FlightManager, FlightMode, FlightOutput};
use crate::link::{Encoder, Frame, OutQueue, Parser, ParserStats, Priority, Signing};
use crate::mission::fence::Fence;
use crate::mission::protocol::MissionService;
use crate::params::{self, Settings, PARAMS};
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::MessageData;
use telemetry::{Scheduler, Stream};

/// Links the node keeps separate parsers for (e.g. GCS UDP, API UDP, UART, spare).
pub const MAX_LINKS: usize = 4;
/// Our component id: MAV_COMP_ID_AUTOPILOT1 (MAVSDK looks for it).
pub const COMP_ID: u8 = 1;
/// PX4's magic for a forced arm/disarm.
pub const FORCE_MAGIC: f32 = 21196.0;
/// The crate version as AUTOPILOT_VERSION carries it: `major << 24 | minor << 16 | patch << 8
/// | type`, type FIRMWARE_VERSION_TYPE_DEV (0) while the major version is 0.
pub const FLIGHT_SW_VERSION: u32 = {
    const fn num(s: &str) -> u32 {
        let b = s.as_bytes();
        let mut v = 0u32;
        let mut i = 0;
        while i < b.len() {
            v = v * 10 + (b[i] - b'0') as u32;
            i += 1;
        }
        v
    }
    (num(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (num(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (num(env!("CARGO_PKG_VERSION_PATCH")) << 8)
};
/// The controller tick [us] (100 Hz): HIL_SENSOR samples stamped on a multiple of it end a
/// lockstep tick.
pub const TICK_US: u64 = 10_000;
/// PARAM_VALUE messages sent per tick while answering PARAM_REQUEST_LIST.
const PARAMS_PER_TICK: usize = 8;

pub use crate::frames::GeoOrigin;

/// The parameter table, through one function that is not generic: read directly in the
/// methods of `Node<Q>` (generic, instantiated in the crate that picks `Q`), the `PARAMS`
/// constant is emitted again in that crate (2.1 KB of flash per copy).
#[inline(never)]
pub(crate) fn param_table() -> &'static [params::ParamDef] {
    PARAMS
}

/// A STATUSTEXT with `text` cut to 50 bytes (the node's, and a board's panic path that can no
/// longer reach the node).
pub fn status_text_msg(severity: MavSeverity, text: &[u8]) -> STATUSTEXT_DATA {
    let mut buf = [0u8; 50];
    let n = text.len().min(50);
    buf[..n].copy_from_slice(&text[..n]);
    STATUSTEXT_DATA {
        severity,
        text: buf.into(),
        id: 0,
        chunk_seq: 0,
    }
}

/// A NAMED_VALUE_INT: `name` cut to 10 bytes, `value` saturated to i32.
pub fn named_value_int_msg(time_boot_ms: u32, name: &[u8], value: u64) -> NAMED_VALUE_INT_DATA {
    let mut n = [0u8; 10];
    let k = name.len().min(10);
    n[..k].copy_from_slice(&name[..k]);
    NAMED_VALUE_INT_DATA {
        time_boot_ms,
        name: n.into(),
        value: value.min(i32::MAX as u64) as i32,
    }
}

/// Counters the node reports (SYS_STATUS, console, tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeStats {
    pub frames_in: u32,
    /// Frames addressed to another system or component (ignored).
    pub frames_not_for_us: u32,
    pub commands: u32,
    pub setpoints_rejected: u32,
    pub params_rejected: u32,
    /// Frames the send queue dropped (lowest priority first).
    pub tx_dropped: u32,
}

/// The actuator command the node wants applied until the next tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorOutput {
    pub command: Command,
    /// False when disarmed: the caller cuts the rotor (the command is then idle).
    pub motors_on: bool,
    pub flags: SatFlags,
}

/// The node; `Q` is the capacity of its outgoing frame queue (default 32 frames, about
/// 9 KB; a board that drains the queue every tick can use fewer, see [`Node::with_queue`]).
pub struct Node<const Q: usize = 32> {
    sysid: u8,
    origin: GeoOrigin,
    settings: Settings,
    flight: FlightManager,
    controller: Controller,
    parsers: [Parser; MAX_LINKS],
    encoder: Encoder,
    queue: OutQueue<Q>,
    scheduler: Scheduler,
    stats: NodeStats,
    now_us: u64,
    /// Last state estimate and tick results, for telemetry.
    state: VehicleState,
    last_flight: Option<FlightOutput>,
    last_tick: Option<TickOutput>,
    last_output: ActuatorOutput,
    /// Next parameter index to send for PARAM_REQUEST_LIST, if a listing is running.
    param_cursor: Option<usize>,
    /// The latest SMH_HIL_STATE received and not yet taken (hardware in the loop).
    hil_state: Option<(u64, VehicleState)>,
    /// The links' clock [us], when the caller keeps one apart from the flight clock (SITL:
    /// the wall clock); the mission transfers' timers run on it.
    link_now_us: Option<u64>,
    /// Mission, fence and rally plans and their transfers.
    missions: MissionService,
    /// When a refused setpoint was last reported (STATUSTEXT at most 1 Hz).
    last_refusal_text_us: Option<u64>,
    /// The on-board state estimator ([`Node::tick_estimated`]).
    estimator: sensors::Estimator,
    /// Whether the last tick flew on the estimate.
    estimated: bool,
    /// HIL with sensors: the tick time a HIL_SENSOR completed, not yet taken.
    hil_sensor_tick: Option<u64>,
    /// When a refused sensor sample was last reported (STATUSTEXT at most 1 Hz).
    last_sensor_text_us: Option<u64>,
    /// MAVLink 2 signing: key, clock, stream table ([`signing`]).
    signing: Signing,
    /// The link clock at the last tick, for moving the signing clock.
    signing_clock_us: Option<u64>,
    /// When a refused (unsigned, badly signed, replayed) frame was last reported.
    last_signing_text_us: Option<u64>,
    /// Bumped at every key change (for a host that persists the key).
    signing_revision: u32,
    /// The host writes its records for the last time ([`Node::prepare_shutdown`]).
    signing_shutdown: bool,
}

impl Node {
    /// A node with system id `sysid` (1..=254; 0 and 255 are replaced by 1), the default
    /// settings, booting landed and disarmed in HOLD.
    pub fn new(sysid: u8, origin: GeoOrigin, settings: Settings) -> Self {
        Self::with_queue(sysid, origin, settings)
    }
}

impl<const Q: usize> Node<Q> {
    /// [`Node::new`] with an outgoing queue of `Q` frames (1..=255).
    pub fn with_queue(sysid: u8, origin: GeoOrigin, settings: Settings) -> Self {
        let mut node = Self::blank(sysid, origin, settings);
        node.init_flight();
        node
    }

    /// [`Node::with_queue`] built in `slot` rather than returned, for a node in static RAM: a
    /// returned node is built on the stack and then copied (29 KB on a board, its boot's
    /// stack peak). The node is written as plain values the compiler mostly stores straight
    /// into `slot` (no fallible calls, no loops: the flight manager is a placeholder), then
    /// the flight manager is set up in place. What is still built on the stack first is the
    /// compiler's choice (on the boards about 9 KB: parts of the estimator and of the mission
    /// state, which the optimiser copies rather than writes directly).
    pub fn init_in(
        slot: &mut core::mem::MaybeUninit<Self>,
        sysid: u8,
        origin: GeoOrigin,
        settings: Settings,
    ) -> &mut Self {
        let node = slot.write(Self::blank(sysid, origin, settings));
        node.init_flight();
        node
    }

    /// The node of [`Node::with_queue`] but for its flight manager, a placeholder until
    /// [`Node::init_flight`].
    #[inline(always)]
    fn blank(sysid: u8, origin: GeoOrigin, settings: Settings) -> Self {
        let sysid = if sysid == 0 || sysid == 255 { 1 } else { sysid };
        Node {
            sysid,
            origin,
            flight: FlightManager::blank(),
            controller: Controller::new(settings.controller),
            settings,
            // Whole constants (a repeat expression would be a loop, which the optimiser
            // does not write straight into `slot`; see `Node::init_in`).
            parsers: const { [const { Parser::new() }; MAX_LINKS] },
            encoder: Encoder::new(sysid, COMP_ID),
            queue: const { OutQueue::new() },
            scheduler: Scheduler::EMPTY,
            stats: NodeStats::default(),
            now_us: 0,
            state: VehicleState::at_rest(Vector3::zeros(), 0.0),
            last_flight: None,
            last_tick: None,
            last_output: ActuatorOutput {
                command: Command {
                    thrust: 0.0,
                    l_x: 0.0,
                    l_y: 0.0,
                    m_psi: 0.0,
                },
                motors_on: false,
                flags: SatFlags::default(),
            },
            param_cursor: None,
            hil_state: None,
            link_now_us: None,
            missions: MissionService::new(),
            last_refusal_text_us: None,
            estimator: sensors::Estimator::new(Default::default()),
            estimated: false,
            hil_sensor_tick: None,
            last_sensor_text_us: None,
            signing: const { Signing::new() },
            signing_clock_us: None,
            last_signing_text_us: None,
            signing_revision: 0,
            signing_shutdown: false,
        }
    }

    /// The flight manager of the settings (of the default flight parameters if they do not
    /// validate), re-initialised in place.
    fn init_flight(&mut self) {
        let home = Vector3::zeros();
        if self.flight.reinit(self.settings.flight, home, 0.0).is_err() {
            let defaults = self.flight.reinit(Default::default(), home, 0.0);
            debug_assert!(defaults.is_ok(), "the default flight parameters are valid");
        }
    }

    pub fn sysid(&self) -> u8 {
        self.sysid
    }
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    pub fn stats(&self) -> NodeStats {
        let mut s = self.stats;
        s.tx_dropped = self.queue.stats().total_dropped();
        s
    }
    /// Parser counters summed over the links.
    pub fn link_stats(&self) -> ParserStats {
        let mut t = ParserStats::default();
        for p in &self.parsers {
            let s = p.stats();
            t.frames_ok = t.frames_ok.wrapping_add(s.frames_ok);
            t.crc_errors = t.crc_errors.wrapping_add(s.crc_errors);
            t.unknown_id = t.unknown_id.wrapping_add(s.unknown_id);
            t.bad_flags = t.bad_flags.wrapping_add(s.bad_flags);
            t.truncated = t.truncated.wrapping_add(s.truncated);
            t.bytes_discarded = t.bytes_discarded.wrapping_add(s.bytes_discarded);
        }
        t
    }
    pub fn flight(&self) -> &FlightManager {
        &self.flight
    }
    pub fn last_flight_output(&self) -> Option<&FlightOutput> {
        self.last_flight.as_ref()
    }
    pub fn last_tick(&self) -> Option<&TickOutput> {
        self.last_tick.as_ref()
    }
    /// The state the last tick flew on (given, or the estimate).
    pub fn last_state(&self) -> &VehicleState {
        &self.state
    }

    /// Sets the clock the links run on [us], when it is not the flight clock (SITL faster or
    /// slower than real time: the wall clock). The offboard watchdog then fires only when the
    /// setpoints stopped on both clocks.
    pub fn set_link_clock(&mut self, link_now_us: u64) {
        self.link_now_us = Some(link_now_us);
        self.flight.set_link_clock(link_now_us);
    }

    /// The links' clock: the one given by [`Node::set_link_clock`], else the flight clock.
    fn link_now(&self) -> u64 {
        self.link_now_us.unwrap_or(self.now_us)
    }

    /// The mission service (plans in force, transfer counters).
    pub fn missions(&self) -> &MissionService {
        &self.missions
    }

    /// The geofence in force.
    pub fn fence(&self) -> &Fence {
        self.flight.fence()
    }

    /// Feeds bytes received on `link` (a UART stream; frames may be split across calls).
    pub fn receive_stream(&mut self, link: usize, bytes: &[u8], now_us: u64) {
        self.now_us = self.now_us.max(now_us);
        let l = link.min(MAX_LINKS - 1);
        let mut parser = core::mem::take(&mut self.parsers[l]);
        parser.push_slice(bytes, |f| self.accept_frame(f));
        self.parsers[l] = parser;
    }

    /// Feeds one datagram received on `link` (UDP: each datagram parsed on its own, a
    /// partial frame at its end is dropped and counted).
    pub fn receive_datagram(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        self.now_us = self.now_us.max(now_us);
        let l = link.min(MAX_LINKS - 1);
        let mut parser = core::mem::take(&mut self.parsers[l]);
        parser.parse_datagram(datagram, |f| self.accept_frame(f));
        self.parsers[l] = parser;
    }

    /// Moves queued frames into `buf` (one datagram / DMA buffer) for link 0, signed when a
    /// key is set ([`Node::transmit_on`] for another link); returns the bytes written. Give
    /// it at least 280 bytes.
    pub fn transmit(&mut self, buf: &mut [u8]) -> usize {
        self.transmit_on(0, buf)
    }

    /// Hardware in the loop: the simulated time [us] and true state of the latest SMH_HIL_STATE
    /// received since the last call (a newer one replaces an untaken one). The board calls
    /// [`Node::tick`] with them, then [`Node::queue_hil_reply`].
    pub fn take_hil_state(&mut self) -> Option<(u64, VehicleState)> {
        self.hil_state.take()
    }

    /// Hardware in the loop: queues the reply to a lockstep tick, SMH_ACTUATORS (Critical) with
    /// the output of the last [`Node::tick`] as applied (`t1`, `l_x`, `l_y`, `m_psi`), the
    /// controller's command in the `*_cmd` fields, `time_boot_ms` = tick time / 1000 and
    /// `SMH_LIMIT_FLAGS_HIL_REPLY` set (it tells the reply from the SMH_ACTUATORS stream) and
    /// `SMH_LIMIT_FLAGS_MOTORS_OFF` set when the rotor is off.
    pub fn queue_hil_reply(&mut self) {
        let o = self.last_output;
        let cmd = self.last_tick.map(|t| t.command).unwrap_or(o.command);
        let mut limits = SmhLimitFlags::from_bits_truncate(o.flags.0 as _)
            | SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY;
        if !o.motors_on {
            limits |= SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF;
        }
        let m = SMH_ACTUATORS_DATA {
            time_boot_ms: self.time_boot_ms(),
            t1_cmd: cmd.thrust,
            t1: o.command.thrust,
            l_x_cmd: cmd.l_x,
            l_x: o.command.l_x,
            l_y_cmd: cmd.l_y,
            l_y: o.command.l_y,
            m_psi_cmd: cmd.m_psi,
            m_psi: o.command.m_psi,
            limits,
        };
        self.push_with(Priority::Critical, &m);
    }

    /// Whether frames are waiting to be sent.
    pub fn has_output(&self) -> bool {
        !self.queue.is_empty()
    }

    /// One controller tick at `now_us` with the state estimate (paper frame): runs the flight
    /// modes and the controller, schedules telemetry, and returns the actuator command to hold
    /// until the next tick.
    pub fn tick(&mut self, now_us: u64, state: &VehicleState) -> ActuatorOutput {
        self.now_us = self.now_us.max(now_us);
        let now = self.now_us;
        self.state = *state;
        self.signing_clock_tick();
        self.mission_tick();
        let input = Self::mission_input(&self.missions, self.origin);
        let out = self.flight.update_with(now, state, Some(&input));
        for e in out.events.iter() {
            self.report_event(e);
        }
        let tick = self.controller.tick(state, &out.reference);
        let output = if out.motors_on {
            ActuatorOutput {
                command: tick.command,
                motors_on: true,
                flags: tick.flags,
            }
        } else {
            // Disarmed: rotor off, masses centred; the controller restarts fresh when armed.
            self.controller.reset();
            ActuatorOutput {
                command: Command {
                    thrust: 0.0,
                    l_x: 0.0,
                    l_y: 0.0,
                    m_psi: 0.0,
                },
                motors_on: false,
                flags: tick.flags,
            }
        };
        self.last_flight = Some(out);
        self.last_tick = Some(tick);
        self.last_output = output;
        self.mission_feedback();
        self.send_param_batch();
        let rates = self.settings.telemetry;
        let mut due: heapless::Vec<Stream, { telemetry::STREAMS.len() }> = heapless::Vec::new();
        self.scheduler.due(now, &rates, |s| {
            let _ = due.push(s);
        });
        for s in due {
            self.send_stream(s, Priority::for_message(s.msg_id()));
        }
        output
    }

    fn time_boot_ms(&self) -> u32 {
        (self.now_us / 1000) as u32
    }

    fn push<M: MessageData>(&mut self, msg: &M) {
        let prio = Priority::for_message(M::ID);
        self.queue.push_message(prio, &mut self.encoder, msg);
    }

    fn push_with<M: MessageData>(&mut self, prio: Priority, msg: &M) {
        self.queue.push_message(prio, &mut self.encoder, msg);
    }

    /// STATUSTEXT with `text` cut to 50 bytes.
    pub(crate) fn status_text(&mut self, severity: MavSeverity, text: &str) {
        self.send_status_text(severity, text.as_bytes());
    }

    /// Queues a STATUSTEXT of the host's own (a board's report), `text` cut to 50 bytes, on
    /// the node's one sequence stream: a board sends nothing through an encoder of its own.
    pub fn send_status_text(&mut self, severity: MavSeverity, text: &[u8]) {
        self.push(&status_text_msg(severity, text));
    }

    /// Queues a NAMED_VALUE_INT (a board's figure: `name` cut to 10 bytes, `value`
    /// saturated to i32) stamped with the node's time, on the node's sequence stream.
    pub fn send_named_value_int(&mut self, name: &[u8], value: u64) {
        self.push(&named_value_int_msg(self.time_boot_ms(), name, value));
    }

    /// Sequence number of the node's next frame: a panic handler that can no longer reach the
    /// node continues the stream from here rather than starting a second one.
    pub fn next_sequence(&self) -> u8 {
        self.encoder.seq
    }

    fn report_event(&mut self, e: &FlightEvent) {
        use MavSeverity::*;
        let (sev, text): (MavSeverity, &str) = match e {
            FlightEvent::ModeChanged(m) => (MAV_SEVERITY_INFO, mode_text(*m)),
            FlightEvent::Armed => (MAV_SEVERITY_INFO, "Armed"),
            FlightEvent::Disarmed(_) => (MAV_SEVERITY_INFO, "Disarmed"),
            FlightEvent::OffboardLost => {
                (MAV_SEVERITY_WARNING, "Failsafe: offboard setpoints lost")
            }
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
            // Landing only if it was in the air (set_navigation switched to Land).
            FlightEvent::NavigationLost if self.flight.mode() == FlightMode::Land => (
                MAV_SEVERITY_CRITICAL,
                "Failsafe: no valid position estimate, landing",
            ),
            FlightEvent::NavigationLost => (
                MAV_SEVERITY_CRITICAL,
                "Failsafe: no valid position estimate",
            ),
            FlightEvent::NavigationRegained => (MAV_SEVERITY_INFO, "Position estimate valid"),
        };
        self.status_text(sev, text);
        if matches!(
            e,
            FlightEvent::ModeChanged(_) | FlightEvent::Armed | FlightEvent::Disarmed(_)
        ) {
            self.scheduler.expedite(Stream::Heartbeat, self.now_us);
        }
    }

    // SET_MODE and PING are deprecated in common.xml but clients still send them.
    #[allow(deprecated)]
    fn handle_frame(&mut self, f: &Frame) {
        self.stats.frames_in = self.stats.frames_in.wrapping_add(1);
        if self.handle_mission_frame(f) || self.handle_sensor_frame(f) {
            return;
        }
        match f.msg_id {
            COMMAND_LONG_DATA::ID | COMMAND_INT_DATA::ID => self.handle_command_frame(f),
            SET_POSITION_TARGET_LOCAL_NED_DATA::ID => self.handle_setpoint_frame(f),
            PARAM_REQUEST_LIST_DATA::ID => {
                if let Some(m) = f.decode::<PARAM_REQUEST_LIST_DATA>() {
                    if self.for_us(m.target_system, m.target_component) {
                        self.param_cursor = Some(0);
                    }
                }
            }
            PARAM_REQUEST_READ_DATA::ID => {
                if let Some(m) = f.decode::<PARAM_REQUEST_READ_DATA>() {
                    if self.for_us(m.target_system, m.target_component) {
                        let index = if m.param_index >= 0 {
                            Some(m.param_index as usize).filter(|i| *i < PARAMS.len())
                        } else {
                            params::find(&m.param_id[..])
                        };
                        match index {
                            Some(i) => self.send_param(i),
                            None => self.send_param_error(
                                &m.param_id[..],
                                m.param_index,
                                MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                                f,
                            ),
                        }
                    }
                }
            }
            PARAM_SET_DATA::ID => {
                if let Some(m) = f.decode::<PARAM_SET_DATA>() {
                    if self.for_us(m.target_system, m.target_component) {
                        self.handle_param_set(&m, f);
                    }
                }
            }
            SET_MODE_DATA::ID => {
                // Legacy mode change: like DO_SET_MODE, no ack.
                if let Some(m) = f.decode::<SET_MODE_DATA>() {
                    if m.target_system == self.sysid {
                        let main = ((m.custom_mode >> 16) & 0xFF) as f32;
                        let sub = ((m.custom_mode >> 24) & 0xFF) as f32;
                        let _ = self.do_set_mode(m.base_mode.bits() as f32, main, sub);
                    }
                }
            }
            SMH_HIL_STATE_DATA::ID => {
                if let Some(m) = f.decode::<SMH_HIL_STATE_DATA>() {
                    let v = |a: [f32; 3]| Vector3::from(a);
                    let servo = nalgebra::Vector2::from(m.servo);
                    let state = VehicleState {
                        pos: v(m.pos),
                        vel: v(m.vel),
                        eta: v(m.eta),
                        eta_dot: v(m.eta_dot),
                        servo: servo.iter().all(|c| c.is_finite()).then_some(servo),
                    };
                    self.hil_state = Some((m.time_usec, state));
                }
            }
            PING_DATA::ID => {
                if let Some(m) = f.decode::<PING_DATA>() {
                    if m.target_system == 0 {
                        let reply = PING_DATA {
                            time_usec: m.time_usec,
                            seq: m.seq,
                            target_system: f.sysid,
                            target_component: f.compid,
                        };
                        self.push(&reply);
                    }
                }
            }
            TIMESYNC_DATA::ID => {
                if let Some(m) = f.decode::<TIMESYNC_DATA>() {
                    if m.tc1 == 0 {
                        let reply = TIMESYNC_DATA {
                            tc1: (self.now_us as i64).saturating_mul(1000),
                            ts1: m.ts1,
                            ..Default::default()
                        };
                        self.push(&reply);
                    }
                }
            }
            // A ground station's heartbeat (type GCS, byte 4) feeds the link-loss failsafe.
            HEARTBEAT_DATA::ID if f.payload[4] == MavType::MAV_TYPE_GCS as u8 => {
                self.flight.gcs_heartbeat(self.now_us);
            }
            // REQUEST_DATA_STREAM, MANUAL_CONTROL, FTP, ...: ignored, as PX4.
            _ => {}
        }
    }

    /// A message addressed to this vehicle (or broadcast) and to its autopilot (or all).
    fn for_us(&mut self, target_system: u8, target_component: u8) -> bool {
        let ok = (target_system == 0 || target_system == self.sysid)
            && (target_component == 0 || target_component == COMP_ID);
        if !ok {
            self.stats.frames_not_for_us = self.stats.frames_not_for_us.wrapping_add(1);
        }
        ok
    }

    fn param_value_msg(&self, index: usize) -> Option<PARAM_VALUE_DATA> {
        let def = param_table().get(index)?;
        let value = self.settings.get(index)?;
        let mut id = [0u8; 16];
        id[..def.name.len()].copy_from_slice(def.name.as_bytes());
        Some(PARAM_VALUE_DATA {
            param_value: params::to_wire(def, value),
            param_count: PARAMS.len() as u16,
            param_index: index as u16,
            param_id: id.into(),
            param_type: param_type(def.kind),
        })
    }

    fn send_param(&mut self, index: usize) {
        if let Some(m) = self.param_value_msg(index) {
            self.push(&m);
        }
    }

    fn send_param_batch(&mut self) {
        let Some(start) = self.param_cursor else {
            return;
        };
        let end = (start + PARAMS_PER_TICK).min(PARAMS.len());
        for i in start..end {
            self.send_param(i);
        }
        self.param_cursor = if end >= PARAMS.len() { None } else { Some(end) };
    }

    fn send_param_error(&mut self, name: &[u8], index: i16, error: MavParamError, f: &Frame) {
        let mut id = [0u8; 16];
        let n = name.len().min(16);
        id[..n].copy_from_slice(&name[..n]);
        let msg = PARAM_ERROR_DATA {
            param_index: index,
            target_system: f.sysid,
            target_component: f.compid,
            param_id: id.into(),
            error,
        };
        self.push(&msg);
    }

    fn handle_param_set(&mut self, m: &PARAM_SET_DATA, f: &Frame) {
        let Some(index) = params::find(&m.param_id[..]) else {
            self.stats.params_rejected = self.stats.params_rejected.wrapping_add(1);
            self.send_param_error(
                &m.param_id[..],
                -1,
                MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                f,
            );
            return;
        };
        match self.settings.set(index, m.param_value, m.param_type as u8) {
            Ok(_) => {
                self.apply_settings();
                // PX4 broadcasts the new value on every link: the queue goes to all of them.
                self.send_param(index);
            }
            Err(e) => {
                self.stats.params_rejected = self.stats.params_rejected.wrapping_add(1);
                let error = match e {
                    params::ParamError::UnknownName => {
                        MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST
                    }
                    params::ParamError::WrongType => MavParamError::MAV_PARAM_ERROR_TYPE_MISMATCH,
                    _ => MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
                };
                self.send_param_error(&m.param_id[..], index as i16, error, f);
                // The unchanged value, so a client waiting for an echo sees the refusal.
                self.send_param(index);
                self.status_text(MavSeverity::MAV_SEVERITY_WARNING, "Parameter value refused");
            }
        }
    }

    /// Pushes changed settings into the controller and the flight manager. Takes effect at the
    /// next tick; the controller keeps its integrator and filter states.
    fn apply_settings(&mut self) {
        self.controller.set_config(self.settings.controller);
        // The table validated the flight parameters already (Settings::set).
        let _ = self.flight.set_params(self.settings.flight);
    }
}

/// A little-endian f32 at byte `i` of a (zero-filled, 255-byte) payload.
fn f32_at(p: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}

fn param_type(kind: params::ParamKind) -> MavParamType {
    match kind {
        params::ParamKind::Real => MavParamType::MAV_PARAM_TYPE_REAL32,
        params::ParamKind::Int => MavParamType::MAV_PARAM_TYPE_INT32,
    }
}

/// One PX4 mode: what this vehicle calls it, PX4's (main, sub) numbers
/// (mavlink-wire.md section 1) and the name the console and STATUSTEXT use.
pub struct Px4Mode {
    pub mode: FlightMode,
    pub main: u32,
    pub sub: u32,
    pub name: &'static str,
}

/// The one PX4 mode table: HEARTBEAT encoding, DO_SET_MODE / SET_MODE decoding and names.
/// A built-in trajectory flies as AUTO.MISSION too (the mode clients show for "flying a
/// plan"); a mode request 4/4 means the mission.
pub const PX4_MODES: [Px4Mode; 8] = [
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
        mode: FlightMode::Trajectory,
        main: 4,
        sub: 4,
        name: "TRAJECTORY",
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
        FlightMode::Posctl => "Mode: POSCTL (holds position)",
        FlightMode::Takeoff => "Mode: TAKEOFF",
        FlightMode::Land => "Mode: LAND",
        FlightMode::Rtl => "Mode: RTL",
        FlightMode::Offboard => "Mode: OFFBOARD",
        FlightMode::Trajectory => "Mode: TRAJECTORY",
        FlightMode::Mission => "Mode: MISSION",
    }
}
