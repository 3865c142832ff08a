//! The vehicle's MAVLink node: bytes in, bytes out, `now` given by the caller.
//!
//! It owns the flight-mode state machine ([`crate::flight`]), the controller and the
//! parameters, and speaks the PX4 flavour of MAVLink that MAVSDK, pymavlink and MAVProxy
//! expect (`docs/mavlink-wire.md`). It owns no socket and no clock: the SITL bridge feeds it
//! UDP datagrams, the board feeds it UART bytes, and both call [`Node::tick`] at the
//! controller rate with the state estimate and the time.
//!
//! `Node` dispatches: each protocol keeps its own state in its own file and answers through
//! an [`outbox::Outbox`] (encoder, queue, counters) rather than through the whole node.
//!
//! Everything inside is in the paper's frame (z up); [`crate::frames`] converts at the edge.

// The dispatcher below uses these: each holds a protocol's state or a shared leaf item, and
// none of them uses this file (no `super::Node`).
pub mod battery;
mod constants;
pub mod failure;
mod file_transfer;
mod log_transfer;
mod measurement;
mod modes;
mod outbox;
mod params;
mod payload;
mod route;
pub mod sensors;
mod setpoint;
pub mod signing;
mod stats;
pub mod telemetry;

// These only add `impl Node` methods (they use `Node`; this file uses nothing of them).
mod commands;
mod estimation;
mod files;
mod goto;
mod host_signing;
mod logs;
mod mission;
mod storage;
mod telemetry_msgs;

use crate::control::{Command, Controller, SatFlags, TickOutput, VehicleState};
use crate::flight::{FlightEvent, FlightManager, FlightOutput, StickLimits};
use crate::link::{Encoder, Frame, OutQueue, Parser, ParserStats, Priority};
use crate::mission::fence::Fence;
use crate::mission::protocol::MissionService;
use crate::params::Settings;
use nalgebra::Vector3;
use outbox::{Outbox, Outgoing};
use route::Route;
use smh_dialect::smh::*;
use smh_dialect::MessageData;
use telemetry::{Scheduler, Stream};

pub use crate::frames::GeoOrigin;
/// Kept here too: the actuator command is the node's output, but it belongs with the output
/// stage (which must not depend on the node).
pub use crate::outputs::ActuatorOutput;
pub use constants::{COMP_ID, FLIGHT_SW_VERSION, FORCE_MAGIC, MAX_LINKS, TICK_US};
pub use log_transfer::{LogEntry, LogRequest, LOG_DATA_LEN};
pub use modes::{
    mode_from_px4, px4_custom_mode, px4_mode_name, px4_mode_numbers, Px4Mode, PX4_MODES,
};
pub use outbox::{named_value_int_msg, status_text_msg, SentText};
pub(crate) use params::param_table;
pub use stats::NodeStats;

/// The node; `Q` is the capacity of its outgoing frame queue (default 32 frames, about
/// 9 KB; a board that drains the queue every tick can use fewer, see [`Node::with_queue`]).
pub struct Node<const Q: usize = 32> {
    origin: GeoOrigin,
    settings: Settings,
    flight: FlightManager,
    controller: Controller,
    parsers: [Parser; MAX_LINKS],
    /// Encoder, send queue and counters.
    out: Outgoing<Q>,
    now_us: u64,
    /// The links' clock [us], when the caller keeps one apart from the flight clock (SITL:
    /// the wall clock); the mission transfers' timers run on it.
    link_now_us: Option<u64>,
    scheduler: Scheduler,
    /// What the last tick flew on and produced, for telemetry.
    last: LastTick,
    params: params::ParamProtocol,
    /// Mission, fence and rally plans and their transfers.
    missions: MissionService,
    setpoints: setpoint::SetpointInput,
    /// The on-board estimator and the sensor messages' results.
    sensors: sensors::SensorInput,
    /// MAVLink 2 signing: key, clock, stream table ([`signing`]).
    signing: signing::SigningLink,
    /// Injected failures ([`failure`]).
    failures: failure::Failures,
    /// PREFLIGHT_REBOOT_SHUTDOWN: whether the host can reboot the node, and a request for it.
    reboot: Reboot,
    /// The flight battery, when a power module reports ([`battery`]).
    battery: battery::BatteryMonitor,
    /// Log-download requests for the host ([`log_transfer`]).
    logs: log_transfer::LogRequests,
    /// MAVLink FTP requests for the host and the server's state ([`file_transfer`]).
    ftp: file_transfer::FileTransfer,
}

/// What the node knows of rebooting: a host that can (SITL rebuilds the node) says so.
#[derive(Clone, Copy, Debug, Default)]
struct Reboot {
    supported: bool,
    requested: bool,
}

/// The state the last tick flew on and its results.
struct LastTick {
    /// The state estimate (given, or the estimator's).
    state: VehicleState,
    flight: Option<FlightOutput>,
    tick: Option<TickOutput>,
    output: ActuatorOutput,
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
            origin,
            flight: FlightManager::blank(),
            controller: Controller::new(settings.controller),
            settings,
            // Whole constants (a repeat expression would be a loop, which the optimiser
            // does not write straight into `slot`; see `Node::init_in`).
            parsers: const { [const { Parser::new() }; MAX_LINKS] },
            out: Outgoing {
                encoder: Encoder::new(sysid, COMP_ID),
                queue: const { OutQueue::new() },
                stats: NodeStats::default(),
                texts: heapless::Deque::new(),
            },
            now_us: 0,
            link_now_us: None,
            scheduler: Scheduler::EMPTY,
            last: LastTick {
                state: VehicleState::at_rest(Vector3::zeros(), 0.0),
                flight: None,
                tick: None,
                output: ActuatorOutput {
                    command: Command {
                        thrust: 0.0,
                        l_x: 0.0,
                        l_y: 0.0,
                        m_psi: 0.0,
                    },
                    motors_on: false,
                    flags: SatFlags::default(),
                },
            },
            params: params::ParamProtocol::new(),
            missions: MissionService::new(),
            setpoints: setpoint::SetpointInput::new(),
            sensors: sensors::SensorInput::new(),
            signing: const { signing::SigningLink::new() },
            failures: failure::Failures::new(),
            battery: battery::BatteryMonitor::default(),
            logs: log_transfer::LogRequests::new(),
            ftp: file_transfer::FileTransfer::new(),
            reboot: Reboot {
                supported: false,
                requested: false,
            },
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

    /// The node's clock [us]: the latest time a caller gave it (it never moves back).
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    pub fn sysid(&self) -> u8 {
        self.out.sysid()
    }
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    pub fn stats(&self) -> NodeStats {
        let mut s = self.out.stats;
        s.tx_dropped = self.out.queue.stats().total_dropped();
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
        self.last.flight.as_ref()
    }
    pub fn last_tick(&self) -> Option<&TickOutput> {
        self.last.tick.as_ref()
    }
    /// The state the last tick flew on (given, or the estimate).
    pub fn last_state(&self) -> &VehicleState {
        &self.last.state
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
        parser.push_slice(bytes, |f| self.handle_frame(f));
        self.parsers[l] = parser;
    }

    /// Feeds one datagram received on `link` (UDP: each datagram parsed on its own, a
    /// partial frame at its end is dropped and counted).
    pub fn receive_datagram(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        self.now_us = self.now_us.max(now_us);
        let l = link.min(MAX_LINKS - 1);
        let mut parser = core::mem::take(&mut self.parsers[l]);
        parser.parse_datagram(datagram, |f| self.handle_frame(f));
        self.parsers[l] = parser;
    }

    /// Moves queued frames into `buf` (one datagram / DMA buffer) for link 0, signed when a
    /// key is set ([`Node::transmit_on`] for another link); returns the bytes written. Give
    /// it at least 280 bytes.
    pub fn transmit(&mut self, buf: &mut [u8]) -> usize {
        self.transmit_on(0, buf)
    }

    /// Whether frames are waiting to be sent.
    pub fn has_output(&self) -> bool {
        !self.out.queue.is_empty()
    }

    /// A frame from a link's parser: admitted by signing, then handed to its protocol
    /// ([`route`] is the one table of who handles what).
    fn handle_frame(&mut self, f: &Frame) {
        let mut out = self.out.outbox(self.now_us);
        if !self.signing.admit(f, &mut out) {
            return;
        }
        if self.failures.blocks(f.msg_id, f.command_id()) {
            out.stats.blocked_by_failure = out.stats.blocked_by_failure.wrapping_add(1);
            return;
        }
        let route = route::route(f.msg_id);
        if route == Some(Route::Signing) {
            self.signing.handle_setup(f, &mut out, self.flight.armed());
            return;
        }
        out.stats.frames_in = out.stats.frames_in.wrapping_add(1);
        match route {
            Some(Route::Params) => {
                if self.params.handle(f, &mut out, &mut self.settings) {
                    self.apply_settings();
                }
            }
            Some(Route::Missions) => self.handle_mission_frame(f),
            Some(Route::Sensors) => {
                if self
                    .sensors
                    .handle(f, &mut out, &self.origin, &mut self.failures)
                {
                    self.flight.require_navigation();
                }
                if let Some(sample) = self.sensors.battery.take() {
                    battery::feed(
                        &mut self.battery,
                        &mut self.flight,
                        &self.settings.battery,
                        out.now_us,
                        sample,
                        self.failures.of(failure::Unit::Battery).is_some(),
                    );
                }
            }
            Some(Route::Commands) => self.handle_command_frame(f),
            Some(Route::FollowTarget) => self.handle_follow_target(f),
            Some(Route::Sticks) => {
                let lim = &self.settings.controller.limits;
                let limits = StickLimits {
                    tilt_max: lim.tilt_max,
                    thrust_max: lim.thrust_max,
                };
                self.setpoints
                    .handle_sticks(f, &mut out, &mut self.flight, limits)
            }
            Some(Route::Setpoint) => {
                let frame_of = if f.msg_id == SET_POSITION_TARGET_GLOBAL_INT_DATA::ID {
                    setpoint::SetpointFrame::Global {
                        origin: &self.origin,
                        home_z: self.flight.home().z,
                        here: &self.last.state,
                    }
                } else {
                    setpoint::SetpointFrame::Local(&self.last.state)
                };
                self.setpoints
                    .handle(f, &mut out, &mut self.flight, &frame_of)
            }
            Some(Route::AttitudeSetpoint) => {
                let lim = &self.settings.controller.limits;
                let limits = (lim.thrust_max, lim.tilt_max);
                self.setpoints
                    .handle_attitude(f, &mut out, &mut self.flight, limits)
            }
            Some(Route::SetMode) => self.handle_set_mode(f),
            Some(Route::Logs) => self.logs.handle(f, &mut out, self.flight.armed()),
            Some(Route::Ftp) => self.ftp.handle(f, &mut out),
            Some(Route::Ping) => route::reply_ping(f, &mut out),
            Some(Route::Timesync) => route::reply_timesync(f, &mut out),
            // A ground station's heartbeat (type GCS, byte 4) feeds the link-loss failsafe.
            Some(Route::Heartbeat) if f.payload[4] == MavType::MAV_TYPE_GCS as u8 => {
                self.flight.gcs_heartbeat(self.now_us);
            }
            // REQUEST_DATA_STREAM, ...: ignored, as PX4.
            Some(Route::Heartbeat | Route::Ignored | Route::Signing) | None => {}
        }
    }

    /// SET_MODE, the legacy mode change: like DO_SET_MODE, no ack.
    // SET_MODE is deprecated in common.xml but clients still send it.
    #[allow(deprecated)]
    fn handle_set_mode(&mut self, f: &Frame) {
        if let Some(m) = f.decode::<SET_MODE_DATA>() {
            if m.target_system == self.sysid() {
                let main = ((m.custom_mode >> 16) & 0xFF) as f32;
                let sub = ((m.custom_mode >> 24) & 0xFF) as f32;
                let _ = self.do_set_mode(m.base_mode.bits() as f32, main, sub);
            }
        }
    }

    /// One controller tick at `now_us` with the state estimate (paper frame): runs the flight
    /// modes and the controller, schedules telemetry, and returns the actuator command to hold
    /// until the next tick.
    pub fn tick(&mut self, now_us: u64, state: &VehicleState) -> ActuatorOutput {
        self.now_us = self.now_us.max(now_us);
        let now = self.now_us;
        self.last.state = *state;
        self.signing.clock_tick(self.link_now());
        self.mission_tick();
        let input = Self::mission_input(&self.missions, self.origin);
        let out = self.flight.update_with(now, state, Some(&input));
        self.signing.persist_tick(self.flight.armed());
        for e in out.events.iter() {
            self.report_event(e);
        }
        let tick = match &out.attitude {
            Some(d) => self.controller.tick_attitude(state, d),
            None => self.controller.tick(state, &out.reference),
        };
        let output = if out.spooled_down {
            // Landed: the rotor at its lowest thrust, the controller fresh for a take-off.
            self.controller.reset();
            let idle = Command {
                thrust: self.settings.controller.limits.thrust_min,
                l_x: 0.0,
                l_y: 0.0,
                m_psi: 0.0,
            };
            ActuatorOutput {
                command: self.failures.actuate(&idle, &self.settings.outputs),
                motors_on: true,
                flags: tick.flags,
            }
        } else if out.motors_on {
            ActuatorOutput {
                command: self.failures.actuate(&tick.command, &self.settings.outputs),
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
        self.last.flight = Some(out);
        self.last.tick = Some(tick);
        self.last.output = output;
        self.mission_feedback();
        self.params
            .send_batch(&mut self.out.outbox(now), &self.settings);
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

    /// The handlers' view of the sending side at the node's time.
    fn outbox(&mut self) -> Outbox<'_> {
        self.out.outbox(self.now_us)
    }

    fn push<M: MessageData>(&mut self, msg: &M) {
        self.outbox().push(msg);
    }

    fn push_with<M: MessageData>(&mut self, prio: Priority, msg: &M) {
        self.outbox().push_with(prio, msg);
    }

    fn push_raw(&mut self, prio: Priority, id: u32, crc_extra: u8, payload: &[u8]) {
        self.outbox().push_raw(prio, id, crc_extra, payload);
    }

    /// STATUSTEXT with `text` cut to 50 bytes.
    pub(crate) fn status_text(&mut self, severity: MavSeverity, text: &str) {
        self.outbox().status_text(severity, text);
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
        self.out.encoder.seq
    }

    fn report_event(&mut self, e: &FlightEvent) {
        let (sev, text) = modes::event_text(e, self.flight.mode());
        self.status_text(sev, text);
        if matches!(
            e,
            FlightEvent::ModeChanged(_) | FlightEvent::Armed | FlightEvent::Disarmed(_)
        ) {
            self.scheduler.expedite(Stream::Heartbeat, self.now_us);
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
