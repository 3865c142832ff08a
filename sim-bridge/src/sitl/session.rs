//! The SITL main loop: plant and flight controller in lockstep, UDP links served between
//! ticks, logs, console.
//!
//! Per 10 ms tick of simulated time: serve the links (datagrams in go to the vehicle, its output
//! goes to every link), one vehicle tick on what [`ClosedLoop::input`] gives (the true state,
//! and the sensor readings for a vehicle on its estimator), the loop's ten 1 ms RK4 plant steps
//! with the command held, ground contact and the sensors, then wait for the wall clock
//! (`--speed`) while still serving the links, so a command is acked as soon as it arrives
//! rather than a tick later. A vehicle on its estimator first boots for [`BOOT_TICKS`].
//!
//! Several vehicles ([`run_group`], `sitl --instances N`) share the loop: each has its own
//! plant, vehicle, links and logs, every tick runs the steps above for each in turn at the
//! same simulated time, and the one pacer waits on all their sockets. One vehicle ([`run`])
//! is the group of one.
//!
//! Clocks: the vehicle's own logic (modes, takeoff, landing detection, auto-disarm, offboard
//! watchdog) runs on simulated time; the offboard watchdog additionally accepts a setpoint as
//! fresh on the wall clock (see `Vehicle`), and the UDP peer table forgets silent peers after
//! 10 s of wall clock. Nothing on the vehicle reads the wall clock.

use super::links::{self, LinkSpec, LinkStats, UdpLinks};
use super::pacing::{Pacer, SimClock, Speed};
use super::tlog::TlogWriter;
use crate::runs::report::{CsvLog, RunLog};
use crate::runs::scenario::TickRecord;
use crate::simulated::battery::BatteryParams;
use crate::simulated::closed_loop::{ClosedLoop, LoopConfig, StateSource};
use crate::simulated::plant::{Actuation, PlantKind, TrueState};
use crate::simulated::sensors::SensorProfile;
use crate::vehicle::{FaultEvent, PendingFaults, Vehicle};
use nalgebra::Vector3;
use smh_dialect::smh::{MavMessage, MavModeFlag, SMH_CONTROLLER_DATA};
use smh_dialect::{MavlinkReader, MavlinkVersion};
use smh_firmware::control::{Command, SatFlags, TickOutput};
use smh_firmware::frames;
use smh_firmware::ReferenceSample;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Ticks a vehicle on its estimator runs before the links open (1 s: the estimator aligns in
/// 0.5 s of IMU samples at rest).
pub const BOOT_TICKS: u64 = 100;

/// How the console reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Console {
    /// A live status line on a terminal, plain log lines otherwise.
    Auto,
    /// Errors only.
    Quiet,
}

#[derive(Clone, Debug)]
pub struct SitlOptions {
    pub plant: PlantKind,
    pub speed: Speed,
    pub console: Console,
    /// Stops after this much simulated time (runs until Ctrl-C otherwise).
    pub duration_s: Option<f64>,
    /// Plant integration step [s]; divides the 10 ms tick.
    pub plant_dt_s: f64,
    /// What the vehicle flies on; with `Estimated` the loop simulates `sensors`.
    pub state: StateSource,
    pub sensors: SensorProfile,
    /// Failures injected at simulated times (`--fault`), every vehicle of the session.
    pub faults: Vec<FaultEvent>,
    /// The flight battery of every vehicle (`--battery`); `None` with `--battery none`.
    pub battery: Option<BatteryParams>,
}

/// What a session did, for the exit report and the benchmarks.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SitlReport {
    pub sim_seconds: f64,
    pub wall_seconds: f64,
    pub achieved_speed: f64,
    pub ticks: u64,
    pub datagrams_in: u64,
    pub datagrams_out: u64,
    pub send_errors: u64,
    pub pacing_lag_events: u64,
    /// HEARTBEATs the links carried (after boot; an accepted or refused command and a flight
    /// event each add one, sent early).
    pub heartbeats_sent: u64,
    /// The largest simulated time between two consecutive outgoing HEARTBEATs [us].
    pub heartbeat_max_gap_us: u64,
    /// Simulated time of the first and the last datagram the links carried [us]: the window
    /// the stream figures cover.
    pub served_from_us: Option<u64>,
    pub served_to_us: Option<u64>,
    /// Scheduler figures of the periodic streams, from the outgoing datagrams.
    pub streams: StreamsReport,
    /// Learned peers over the session, all links.
    pub peers_learned: u64,
    pub peers_forgotten: u64,
    pub peers_evicted: u64,
    pub recv_errors: u64,
    /// SYS_STATUS.errors_comm last sent (the parser's drops, saturating at 65535).
    pub sys_status_errors_comm: u16,
    /// The node's counters at the end (in-process vehicle only).
    pub node: Option<NodeCounters>,
    /// Lockstep input per tick written to a HIL board [bytes] (what sets its speed under
    /// QEMU, whose UARTs take one byte at a time).
    pub hil_bytes_per_tick: Option<f64>,
    /// What the web view wrote to the browsers' event streams [bytes] (none without it).
    pub web_bytes_sent: Option<u64>,
}

/// Per-stream scheduler figures over the session.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StreamsReport {
    pub heartbeat: StreamFigures,
    pub sys_status: StreamFigures,
    pub attitude: StreamFigures,
}

/// One outgoing message on simulated time: how many, when the first and the last went out,
/// the largest and smallest time between two consecutive ones [us].
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StreamFigures {
    pub count: u64,
    pub first_us: Option<u64>,
    pub last_us: Option<u64>,
    pub max_gap_us: u64,
    pub min_gap_us: Option<u64>,
}

impl StreamFigures {
    fn seen(&mut self, now_us: u64) {
        if let Some(last) = self.last_us {
            let gap = now_us.saturating_sub(last);
            self.max_gap_us = self.max_gap_us.max(gap);
            self.min_gap_us = Some(self.min_gap_us.map_or(gap, |m| m.min(gap)));
        }
        self.first_us.get_or_insert(now_us);
        self.last_us = Some(now_us);
        self.count += 1;
    }
}

/// The node's counters (all u32, wrapping), for a soak to check how far they are from a wrap.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct NodeCounters {
    pub frames_in: u32,
    pub frames_not_for_us: u32,
    pub commands: u32,
    pub setpoints_rejected: u32,
    pub params_rejected: u32,
    /// Frames the send queue dropped.
    pub tx_dropped: u32,
    /// Frames an injected RC or MAVLink signal failure hid.
    pub blocked_by_failure: u32,
    /// HIL messages refused for their time stamp.
    pub stamps_refused: u32,
    /// MAVLink FTP paths refused for leaving the root.
    pub ftp_paths_refused: u32,
    pub parser_frames_ok: u32,
    pub parser_crc_errors: u32,
    pub parser_unknown_id: u32,
    pub parser_bad_flags: u32,
    pub parser_truncated: u32,
    pub parser_bytes_discarded: u32,
}

impl NodeCounters {
    pub fn new(
        node: &smh_firmware::node::NodeStats,
        parser: &smh_firmware::link::ParserStats,
    ) -> Self {
        NodeCounters {
            frames_in: node.frames_in,
            frames_not_for_us: node.frames_not_for_us,
            commands: node.commands,
            setpoints_rejected: node.setpoints_rejected,
            params_rejected: node.params_rejected,
            tx_dropped: node.tx_dropped,
            blocked_by_failure: node.blocked_by_failure,
            stamps_refused: node.stamps_refused,
            ftp_paths_refused: node.ftp_paths_refused,
            parser_frames_ok: parser.frames_ok,
            parser_crc_errors: parser.crc_errors,
            parser_unknown_id: parser.unknown_id,
            parser_bad_flags: parser.bad_flags,
            parser_truncated: parser.truncated,
            parser_bytes_discarded: parser.bytes_discarded,
        }
    }
}

/// What the console shows, decoded from the vehicle's own telemetry (the same for SITL and
/// HIL).
#[derive(Default)]
struct Watch {
    custom_mode: u32,
    armed: bool,
    target: Option<Vector3<f32>>,
    reference: Option<ReferenceSample>,
    controller: Option<SMH_CONTROLLER_DATA>,
    /// Frames the vehicle dropped (bad CRC, unknown id, ...), from SYS_STATUS.errors_comm.
    rx_errors: u16,
    /// The scheduler's output on simulated time, and the window it covers.
    streams: StreamsReport,
    first_us: Option<u64>,
    last_us: Option<u64>,
}

impl Watch {
    /// Decodes the vehicle's outgoing frames with mavlink-core's full reader (the firmware's
    /// parser only knows the vehicle's inputs); `now_us` is the simulated time they go out.
    fn see(&mut self, datagram: &[u8], now_us: u64) {
        self.first_us.get_or_insert(now_us);
        self.last_us = Some(now_us);
        let mut reader = MavlinkReader::new(datagram);
        while let Ok((_, msg)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            match msg {
                MavMessage::ATTITUDE(_) => self.streams.attitude.seen(now_us),
                MavMessage::HEARTBEAT(h) => {
                    self.streams.heartbeat.seen(now_us);
                    self.custom_mode = h.custom_mode;
                    self.armed = h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                }
                MavMessage::POSITION_TARGET_LOCAL_NED(t) => {
                    let ned = Vector3::new(t.x, t.y, t.z);
                    self.target = Some(ned);
                    let v = Vector3::new(t.vx, t.vy, t.vz);
                    let a = Vector3::new(t.afx, t.afy, t.afz);
                    self.reference = Some(ReferenceSample {
                        pos: frames::paper_from_ned(&ned),
                        vel: frames::paper_from_ned(&v),
                        acc: frames::paper_from_ned(&a),
                        yaw: frames::paper_yaw_from_ned(t.yaw),
                        yaw_rate: frames::paper_yaw_rate_from_ned(t.yaw_rate),
                        yaw_acc: 0.0,
                    });
                }
                MavMessage::SMH_CONTROLLER(c) => self.controller = Some(c),
                MavMessage::SYS_STATUS(s) => {
                    self.streams.sys_status.seen(now_us);
                    self.rx_errors = s.errors_comm;
                }
                _ => {}
            }
        }
    }

    fn mode_name(&self) -> &'static str {
        smh_firmware::node::px4_mode_name(self.custom_mode)
    }
}

/// One vehicle of a session: its flight controller, its links, its logs.
pub struct Member<'a> {
    pub vehicle: &'a mut dyn Vehicle,
    pub links: Vec<LinkSpec>,
    /// Writes `sitl.tlog` (every frame in and out) and `sitl.csv` (state, reference, command
    /// at the controller rate) into this folder.
    pub log_dir: Option<PathBuf>,
    /// Draws the flight at exit.
    pub plot: Option<PathBuf>,
    /// Seed of this vehicle's simulated sensors.
    pub sensor_seed: u64,
    /// How the console and the errors name it when a session flies several (the sysid).
    pub label: String,
    /// Its live view in the browser ([`crate::web`]).
    pub web: Option<WebSpec>,
}

/// Where a vehicle's web view listens; `required`: asked for with `--web` (a taken port is an
/// error), else the default (a taken port is a warning, and the session runs without it).
#[derive(Clone, Copy, Debug)]
pub struct WebSpec {
    pub addr: std::net::SocketAddr,
    pub required: bool,
}

/// A running web view, what it shows, and when it gets its next snapshot.
struct Page {
    view: crate::web::WebView,
    state: crate::web::PageState,
    due: Instant,
    /// The masses' stroke L [m] the page scales its bars to (the default parameters').
    stroke: f32,
}

/// Snapshots a second for the page (it streams at 25 Hz).
const PAGE_PERIOD: Duration = Duration::from_millis(40);

/// Runs a SITL (or HIL) session of one vehicle until `stop` is set or the duration is reached.
pub fn run(
    opts: &SitlOptions,
    member: Member<'_>,
    stop: &AtomicBool,
) -> Result<SitlReport, String> {
    let mut reports = run_group(opts, vec![member], stop)?;
    Ok(reports.remove(0))
}

/// Everything one vehicle of the group has apart from the common clock and pacing.
struct Instance<'a> {
    vehicle: &'a mut dyn Vehicle,
    label: String,
    /// Prefix of its errors and console lines (empty when it flies alone).
    tag: String,
    plot: Option<PathBuf>,
    links: UdpLinks,
    sim: ClosedLoop,
    tlog: Option<TlogWriter<std::fs::File>>,
    csv: Option<CsvLog>,
    plot_log: RunLog,
    watch: Watch,
    report: SitlReport,
    last_mode: (u32, bool),
    /// `--fault` events not yet injected.
    faults: PendingFaults,
    page: Option<Page>,
}

/// Buffers the instances share (one serves at a time).
struct Scratch {
    buf: Vec<u8>,
    out: Vec<u8>,
    resealed: Vec<u8>,
}

impl Instance<'_> {
    fn open<'a>(
        opts: &SitlOptions,
        m: Member<'a>,
        tick_us: u64,
        several: bool,
    ) -> Result<Instance<'a>, String> {
        let tag = if several {
            format!("vehicle {}: ", m.label)
        } else {
            String::new()
        };
        let links = UdpLinks::open(&m.links).map_err(|e| format!("{tag}{e}"))?;
        let sim = ClosedLoop::new(&LoopConfig {
            plant: opts.plant,
            initial: TrueState::at_rest(Vector3::zeros(), Vector3::zeros()),
            ground_z: Some(0.0),
            plant_dt_s: opts.plant_dt_s,
            tick_us,
            disturbance: None,
            sensors: (opts.state == StateSource::Estimated)
                .then(|| (opts.sensors.clone(), m.sensor_seed)),
            model: crate::simulated::plant::PlantModel::nominal(),
            battery: opts.battery.clone(),
        })?;
        let (tlog, csv) = match &m.log_dir {
            Some(dir) => {
                std::fs::create_dir_all(dir)
                    .map_err(|e| format!("--log {}: {e}", dir.display()))?;
                let t =
                    TlogWriter::create(dir.join("sitl.tlog")).map_err(|e| format!("--log: {e}"))?;
                let c = CsvLog::create(&dir.join("sitl.csv")).map_err(|e| format!("--log: {e}"))?;
                (Some(t), Some(c))
            }
            None => (None, None),
        };
        let page = match m.web {
            Some(w) => open_page(&w, &m.links, &tag, opts.console)?,
            None => None,
        };
        Ok(Instance {
            vehicle: m.vehicle,
            label: m.label,
            tag,
            plot: m.plot,
            links,
            sim,
            tlog,
            csv,
            plot_log: RunLog::default(),
            watch: Watch::default(),
            report: SitlReport::default(),
            last_mode: (0, false),
            faults: PendingFaults::new(&opts.faults),
            page,
        })
    }

    /// The page's next snapshot, when due (the wall clock, so at any speed 25 a second).
    fn publish_page(&mut self, now_us: u64) {
        let Some(p) = self.page.as_mut() else {
            return;
        };
        let now = Instant::now();
        if now < p.due {
            return;
        }
        p.due = now + PAGE_PERIOD;
        if let Some(h) = p.state.home() {
            p.view.set_home(h);
        }
        p.view.publish(
            p.state
                .snapshot(&self.label, now_us as f64 * 1e-6, p.stroke),
        );
    }

    /// Serves the links once: datagrams in to the vehicle, everything it has to send out.
    fn serve(&mut self, now_us: u64, s: &mut Scratch) {
        let (vehicle, tlog, report) = (&mut *self.vehicle, &mut self.tlog, &mut self.report);
        let page = &mut self.page;
        self.links.recv(&mut s.buf, |link, datagram| {
            report.datagrams_in += 1;
            if let Some(p) = page.as_mut() {
                p.state.heard(link, datagram, now_us);
            }
            if let Some(t) = tlog.as_mut() {
                let _ = t.write_datagram_now(datagram);
            }
            vehicle.receive(link, datagram, now_us);
        });
        loop {
            let n = self.vehicle.transmit(&mut s.out);
            if n == 0 {
                break;
            }
            // One copy per link, each signed with the link's own id when a key is set.
            self.links.send_on(0, &s.out[..n]);
            for link in 1..self.links.len() {
                let m = self.vehicle.reseal(link, &s.out[..n], &mut s.resealed);
                self.links.send_on(link, &s.resealed[..m]);
            }
            self.report.datagrams_out += 1;
            self.watch.see(&s.out[..n], now_us);
            if let Some(p) = self.page.as_mut() {
                p.state.see(&s.out[..n]);
            }
            if let Some(t) = self.tlog.as_mut() {
                let _ = t.write_datagram_now(&s.out[..n]);
            }
        }
    }

    /// A boot tick: the vehicle's output goes to the log only.
    fn boot_tick(&mut self, s: &mut Scratch) -> Result<(), String> {
        let input = self.sim.input();
        let output = self
            .vehicle
            .tick(&input)
            .map_err(|e| format!("{}{e}", self.tag))?;
        loop {
            let n = self.vehicle.transmit(&mut s.out);
            if n == 0 {
                break;
            }
            if let Some(t) = self.tlog.as_mut() {
                let _ = t.write_datagram_now(&s.out[..n]);
            }
        }
        self.sim.advance(&self.sim.actuation(&output));
        self.report.ticks += 1;
        Ok(())
    }

    /// One lockstep tick at `now_us`: links, vehicle, links again, logs, plant.
    fn tick(&mut self, now_us: u64, keep_plot: bool, s: &mut Scratch) -> Result<(), String> {
        self.serve(now_us, s);
        while let Some(injection) = self.faults.next_due(now_us) {
            self.vehicle
                .inject_failure(&injection)
                .map_err(|e| format!("{}{e}", self.tag))?;
        }
        let truth = self.sim.truth();
        let input = self.sim.input();
        debug_assert_eq!(input.now_us, now_us);
        let output = self
            .vehicle
            .tick(&input)
            .map_err(|e| format!("{}{e}", self.tag))?;
        self.serve(now_us, s);
        let applied = self.sim.actuation(&output);
        let record = tick_record(
            now_us,
            truth,
            applied,
            &output.command,
            output.flags,
            &*self.vehicle,
            &self.watch,
        );
        if let Some(c) = self.csv.as_mut() {
            c.push(&record).map_err(|e| format!("--log: {e}"))?;
        }
        if keep_plot && self.plot.is_some() {
            self.plot_log.push(&record);
        }
        self.sim.advance(&applied);
        self.report.ticks += 1;
        self.publish_page(now_us);
        Ok(())
    }

    /// Flushes the logs, draws the plot and completes the report.
    fn finish(mut self) -> Result<SitlReport, String> {
        if let Some(mut t) = self.tlog.take() {
            t.flush().map_err(|e| format!("--log: {e}"))?;
        }
        if let Some(mut c) = self.csv.take() {
            c.flush().map_err(|e| format!("--log: {e}"))?;
        }
        if let Some(path) = &self.plot {
            let title = if self.tag.is_empty() {
                "SITL flight".to_string()
            } else {
                format!("SITL flight, sysid {}", self.label)
            };
            crate::runs::report::plot_run(&self.plot_log, &title, path)
                .map_err(|e| format!("--plot {}: {e}", path.display()))?;
        }
        let stats = self.links.total_stats();
        self.report.web_bytes_sent = self
            .page
            .as_ref()
            .map(|p| p.view.bytes_sent.load(std::sync::atomic::Ordering::Relaxed));
        let (report, watch) = (&mut self.report, &mut self.watch);
        report.send_errors = stats.send_errors;
        report.peers_learned = stats.peers_learned;
        report.peers_forgotten = stats.peers_forgotten;
        report.peers_evicted = stats.peers_evicted;
        report.recv_errors = stats.recv_errors;
        report.heartbeats_sent = watch.streams.heartbeat.count;
        report.heartbeat_max_gap_us = watch.streams.heartbeat.max_gap_us;
        report.served_from_us = watch.first_us;
        report.served_to_us = watch.last_us;
        report.streams = std::mem::take(&mut watch.streams);
        report.sys_status_errors_comm = watch.rx_errors;
        report.hil_bytes_per_tick = self
            .vehicle
            .lockstep_bytes()
            .map(|b| b as f64 / report.ticks.max(1) as f64);
        report.node = self
            .vehicle
            .counters()
            .map(|(node, parser)| NodeCounters::new(&node, &parser));
        Ok(self.report)
    }
}

/// Runs several vehicles in one lockstep session until `stop` is set or the duration is
/// reached: every tick serves every member's links, ticks every vehicle and advances every
/// plant; one pacer holds the whole group to `--speed`. The common settings come from `opts`
/// (plant, speed, console, duration, state source, sensors); each member brings its own
/// links, logs, plot and sensor seed. Returns one report per member, in order.
pub fn run_group(
    opts: &SitlOptions,
    members: Vec<Member<'_>>,
    stop: &AtomicBool,
) -> Result<Vec<SitlReport>, String> {
    if members.is_empty() {
        return Err("a session needs at least one vehicle".into());
    }
    let mut clock = SimClock::default();
    let several = members.len() > 1;
    let mut group = Vec::with_capacity(members.len());
    for m in members {
        group.push(Instance::open(opts, m, clock.tick_us(), several)?);
    }
    let mut pacer = Pacer::new(opts.speed);
    let end_us = opts.duration_s.map(|d| (d * 1e6) as u64);
    let mut s = Scratch {
        buf: vec![0u8; 65_536],
        out: vec![0u8; 1500],
        resealed: vec![0u8; 1500],
    };
    let interactive = opts.console == Console::Auto && std::io::stdout().is_terminal();
    let wall_start = Instant::now();
    let mut next_status = wall_start;

    // Boot: a vehicle on its estimator aligns (tilt, gyro bias, first fixes) before the links
    // open, as a flight controller is ready some time after power-on: a client that arms as
    // soon as it sees a HEARTBEAT finds a valid estimate.
    if opts.state == StateSource::Estimated {
        for _ in 0..BOOT_TICKS {
            for inst in group.iter_mut() {
                inst.boot_tick(&mut s)?;
            }
            clock.tick();
        }
    }

    let mut ticks = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let now_us = clock.now_us();
        if end_us.is_some_and(|e| now_us > e) {
            break;
        }
        // The plot keeps 20 records per simulated second.
        let keep_plot = ticks.is_multiple_of(5);
        for inst in group.iter_mut() {
            inst.tick(now_us, keep_plot, &mut s)?;
        }
        clock.tick();
        ticks += 1;

        // Wait for the wall clock, serving every link meanwhile.
        if let Some(deadline) = pacer.deadline(clock.now_us()) {
            serve_until(deadline, clock.now_us(), &mut group, &mut s);
        }
        if opts.console != Console::Quiet {
            print_status(&clock, &mut group, interactive, &mut next_status);
        }
    }
    if interactive {
        println!();
    }
    let sim_seconds = clock.now_s();
    let wall_seconds = wall_start.elapsed().as_secs_f64();
    let mut reports = Vec::with_capacity(group.len());
    for inst in group {
        let mut r = inst.finish()?;
        r.sim_seconds = sim_seconds;
        r.wall_seconds = wall_seconds;
        r.achieved_speed = if wall_seconds > 0.0 {
            sim_seconds / wall_seconds
        } else {
            0.0
        };
        r.pacing_lag_events = pacer.lag_events();
        reports.push(r);
    }
    Ok(reports)
}

/// Serves every member's links until the wall clock reaches `deadline`.
fn serve_until(deadline: Instant, now_us: u64, group: &mut [Instance<'_>], s: &mut Scratch) {
    loop {
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        let _ = links::wait_readable_any(group.iter().map(|i| &i.links), deadline - now);
        for inst in group.iter_mut() {
            inst.serve(now_us, s);
        }
    }
}

/// The console: on a terminal a status line of the group, redrawn every 200 ms (next at
/// `next_status`); otherwise one log line per member whose flight mode or arming changed.
fn print_status(
    clock: &SimClock,
    group: &mut [Instance<'_>],
    interactive: bool,
    next_status: &mut Instant,
) {
    let now = Instant::now();
    if interactive && now >= *next_status {
        *next_status = now + Duration::from_millis(200);
        print!("\r{}\x1b[K", group_status_line(clock.now_us(), group));
        let _ = std::io::stdout().flush();
    }
    for inst in group.iter_mut() {
        let mode = (inst.watch.custom_mode, inst.watch.armed);
        if !interactive && mode != inst.last_mode {
            println!(
                "[{:9.2} s] {}{}",
                clock.now_s(),
                inst.tag,
                status_line(clock.now_us(), &inst.sim.truth(), &inst.watch, &inst.links)
            );
        }
        inst.last_mode = mode;
    }
}

/// Starts a vehicle's web view; its controls talk to the vehicle's first link (the GCS one).
fn open_page(
    w: &WebSpec,
    links: &[LinkSpec],
    tag: &str,
    console: Console,
) -> Result<Option<Page>, String> {
    let Some(first) = links.first() else {
        return Ok(None);
    };
    let mut vehicle = first.bind;
    if vehicle.ip().is_unspecified() {
        vehicle.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    match crate::web::WebView::start(w.addr, vehicle) {
        Ok(view) => {
            if console != Console::Quiet {
                eprintln!("{tag}web view: {}", view.url());
            }
            Ok(Some(Page {
                view,
                state: crate::web::PageState::new(links.iter().map(|l| l.name.clone())),
                due: Instant::now(),
                stroke: smh_firmware::params::Settings::default()
                    .controller
                    .params
                    .stroke,
            }))
        }
        Err(e) if w.required => Err(format!("{tag}{e}")),
        Err(e) => {
            eprintln!("{tag}warning: {e}; running without the web view (--web ADDR:PORT to move it, --no-web to turn it off)");
            Ok(None)
        }
    }
}

fn tick_record(
    t_us: u64,
    state: TrueState,
    applied: Actuation,
    command: &Command,
    flags: SatFlags,
    vehicle: &dyn Vehicle,
    watch: &Watch,
) -> TickRecord {
    let (reference, output) = vehicle.signals().unwrap_or_else(|| {
        // HIL: what the firmware reported in its telemetry.
        let c = watch.controller.as_ref();
        let output = TickOutput {
            command: *command,
            flags,
            zeta: c.map(|c| c.zeta).unwrap_or([0.0; 6]),
            error: c.map(|c| c.error).unwrap_or([0.0; 6]),
            attitude_ref: c
                .map(|c| Vector3::new(c.phi_ref, c.theta_ref, c.psi_ref))
                .unwrap_or_default(),
        };
        let reference = watch.reference.unwrap_or_else(|| {
            ReferenceSample::hold(state.pos.map(|v| v as f32), state.eta.z as f32)
        });
        (reference, output)
    });
    TickRecord {
        t_us,
        state,
        reference,
        output,
        applied,
        estimate: vehicle.estimate(),
    }
}

fn status_line(now_us: u64, s: &TrueState, w: &Watch, links: &UdpLinks) -> String {
    let ned = frames::ned_from_paper(&s.pos.map(|v| v as f32));
    let target = match w.target {
        Some(t) => format!("({:.2}, {:.2}, {:.2})", t.x, t.y, t.z),
        None => "-".into(),
    };
    let stats = links.total_stats();
    format!(
        "t {:8.2} s | {:10} {:8} | NED ({:7.2}, {:7.2}, {:7.2}) | setpoint {} | peers {} | in {} out {} | rx-drop {} send-err {}",
        now_us as f64 * 1e-6,
        w.mode_name(),
        if w.armed { "ARMED" } else { "disarmed" },
        ned.x,
        ned.y,
        ned.z,
        target,
        links.peers().len(),
        stats.datagrams_in,
        stats.datagrams_out,
        w.rx_errors,
        stats.send_errors,
    )
}

/// The console line: the one vehicle's full status, or a compact one per vehicle (a count
/// beyond four, so the line fits a terminal).
fn group_status_line(now_us: u64, group: &[Instance<'_>]) -> String {
    if let [one] = group {
        return status_line(now_us, &one.sim.truth(), &one.watch, &one.links);
    }
    let mut line = format!("t {:8.2} s", now_us as f64 * 1e-6);
    let (mut peers, mut stats, mut armed) = (0, LinkStats::default(), 0);
    for inst in group {
        peers += inst.links.peers().len();
        stats += inst.links.total_stats();
        armed += usize::from(inst.watch.armed);
        if group.len() <= 4 {
            let ned = frames::ned_from_paper(&inst.sim.truth().pos.map(|v| v as f32));
            line += &format!(
                " | {} {} {} ({:.1}, {:.1}, {:.1})",
                inst.label,
                inst.watch.mode_name(),
                if inst.watch.armed {
                    "ARMED"
                } else {
                    "disarmed"
                },
                ned.x,
                ned.y,
                ned.z
            );
        }
    }
    if group.len() > 4 {
        line += &format!(" | {} vehicles, {armed} armed", group.len());
    }
    line += &format!(
        " | peers {peers} | in {} out {} | send-err {}",
        stats.datagrams_in, stats.datagrams_out, stats.send_errors
    );
    line
}
