//! Hardware in the loop: the firmware runs on a board (or the Cortex-M4F image under QEMU),
//! the plant stays here, and both meet over one serial line in lockstep.
//!
//! Each tick [`HilVehicle::tick`] writes SMH_HIL_STATE (the true state, f32, paper frame; the
//! very values the in-process node gets in SITL) and reads until the board's reply, the
//! SMH_ACTUATORS frame flagged `SMH_LIMIT_FLAGS_HIL_REPLY` with that tick's time. Every other
//! frame the board sends (HEARTBEAT, telemetry, acks, its NAMED_VALUE_INT figures) is queued
//! whole for [`Vehicle::transmit`], and ground-station datagrams go out on the line as they
//! come ([`Vehicle::receive`]), so the SITL loop and its UDP clients work unchanged.
//!
//! Why SMH_HIL_STATE and not HIL_STATE_QUATERNION: the latter quantises (lat/lon 1e-7 deg,
//! velocities in cm/s as int16, altitude in mm), is NED with body rates and a quaternion (a
//! conversion each way), and has no servo positions. The dialect message carries the f32
//! paper-frame state bit for bit, so HIL differs from SITL only by the target's float maths
//! (the 20 s helix: equal RMSE to 6 digits).
//!
//! Timing: commands from the ground station are written to the line before the next state, and
//! the board stamps bytes received between two ticks with the next tick's time, as the SITL
//! loop does: a command takes effect at the same tick in both.
//!
//! Transports: [`HilVehicle::serial`] (a real board or a pseudo-terminal, via `serialport`) and
//! [`HilVehicle::qemu`], which starts `qemu-system-arm -M mps2-an386` with the image and
//! connects its UART0 through a TCP chardev with `nodelay` ([`QemuLink::Tcp`], the default: the
//! fastest, and no pty or serial settings in the way; [`QemuLink::Pty`] exercises the serial
//! path instead). Measured on a loaded 2-core machine: about 4 ms per lockstep round trip over
//! TCP, 5 ms over the pty (a 20 s flight plus take-off is 2,600 round trips). QEMU runs with
//! `-icount shift=0` so the board's instruction counts are exact; it is killed on drop.
//!
//! [`fly_helix`] is one MAVLink-driven flight (arm, take off, fly the built-in helix) over any
//! [`Vehicle`]: the same flight and code path in SITL ([`InProcess`]) and in HIL.

use crate::ground::Grounded;
use crate::plant::{Actuation, Disturbance, Plant, TrueState};
use crate::scenario::{make_plant, PlantKind};
pub use crate::sitl::vehicle::{InProcess, Vehicle};
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion, Message, MessageData};
use smh_firmware::link::Encoder;
use smh_firmware::node::{ActuatorOutput, FORCE_MAGIC};
use smh_firmware::{frames, Command, Params, SatFlags, VehicleState};
use std::collections::{BTreeMap, VecDeque};
use std::io::{ErrorKind, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Our identity on the serial line (a simulator, not a ground station).
const BRIDGE_SYS: u8 = 250;
const BRIDGE_COMP: u8 = 1;
/// Wall-clock limit for the board's reply to one lockstep tick (`$SMH_HIL_REPLY_TIMEOUT_MS`
/// overrides it, e.g. on a loaded machine).
pub const DEFAULT_REPLY_TIMEOUT: Duration = Duration::from_millis(500);

/// How [`HilVehicle::qemu_with`] reaches the emulated UART.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QemuLink {
    /// TCP chardev with `nodelay` (about 1.5 ms round trips): the default.
    Tcp,
    /// A pseudo-terminal through `serialport` (about 3 ms): the real serial path.
    Pty,
}

/// Where `sim-bridge hil` finds the flight controller.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HilTarget {
    /// `--serial PATH [--baud N]`.
    Serial { path: String, baud: u32 },
    /// `--qemu [IMAGE]` (None: [`HilVehicle::built_image`]).
    Qemu { image: Option<PathBuf> },
}

impl HilVehicle {
    /// Opens what the command line names.
    pub fn open(target: &HilTarget) -> Result<Self, String> {
        match target {
            HilTarget::Serial { path, baud } => Self::serial(path, *baud),
            HilTarget::Qemu { image } => {
                let image = image.clone().unwrap_or_else(Self::built_image);
                Self::qemu(&image)
            }
        }
    }
}

/// A byte stream to the board.
trait Port: Read + Write + Send {}
impl<T: Read + Write + Send> Port for T {}

/// The flight controller on the far side of a serial line.
pub struct HilVehicle {
    port: Box<dyn Port>,
    qemu: Option<Child>,
    what: String,
    encoder: Encoder,
    rx: Vec<u8>,
    out: VecDeque<Vec<u8>>,
    reply_timeout: Duration,
    /// Latest NAMED_VALUE_INT figures the board reported (CTL_INS, NODE_INS, STACK_HW, ...).
    pub figures: BTreeMap<String, i32>,
    /// STATUSTEXTs the board sent, in order (also forwarded).
    pub status_texts: Vec<String>,
    /// Lockstep round trips and their total wall time.
    pub round_trips: u64,
    pub round_trip_time: Duration,
    /// Replies that carried another tick's time (ignored), and the last such time [ms].
    pub stale_replies: u64,
    last_stale_ms: Option<u32>,
}

/// The board's image built by `tools/build-board.sh` (relative to the repository root).
pub const IMAGE_PATH: &str = "target/board/thumbv7em-none-eabihf/release/smh-board";

impl HilVehicle {
    /// A board on a serial device (`/dev/ttyACM0`, a socat pty, ...).
    pub fn serial(path: &str, baud: u32) -> Result<Self, String> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(5))
            .open()
            .map_err(|e| format!("serial port {path}: {e}"))?;
        Ok(Self::with_port(
            Box::new(port),
            None,
            format!("serial {path}"),
        ))
    }

    /// Starts QEMU (`$SMH_QEMU` or `qemu-system-arm`) with `image` and connects to its UART0
    /// through a TCP chardev with `nodelay` (the fastest link, see the module docs).
    pub fn qemu(image: &Path) -> Result<Self, String> {
        Self::qemu_with(image, QemuLink::Tcp)
    }

    /// [`HilVehicle::qemu`] with a choice of link.
    pub fn qemu_with(image: &Path, link: QemuLink) -> Result<Self, String> {
        match link {
            QemuLink::Tcp => Self::qemu_tcp(image),
            QemuLink::Pty => Self::qemu_pty(image),
        }
    }

    fn qemu_command(image: &Path) -> (String, std::process::Command) {
        let qemu_bin = std::env::var("SMH_QEMU").unwrap_or_else(|_| "qemu-system-arm".into());
        let mut cmd = std::process::Command::new(&qemu_bin);
        cmd.args(["-M", "mps2-an386", "-nographic", "-monitor", "none"])
            .args(["-icount", "shift=0", "-kernel"])
            .arg(image)
            .stdin(Stdio::null());
        // QEMU dies with the bridge even when the bridge cannot run its destructors (SIGKILL):
        // an orphaned emulator keeps a core busy forever.
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::process::CommandExt;
            // SAFETY: the closure runs in the child between fork and exec and only calls
            // prctl(2), which is async-signal-safe; it touches no memory of the parent.
            unsafe {
                cmd.pre_exec(|| {
                    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
                        .map_err(std::io::Error::from)
                });
            }
        }
        (qemu_bin, cmd)
    }

    fn spawn_error(qemu_bin: &str, e: std::io::Error) -> String {
        if e.kind() == ErrorKind::NotFound {
            format!("{qemu_bin} not found: install QEMU (Debian: apt-get install qemu-system-arm)")
        } else {
            format!("starting {qemu_bin}: {e}")
        }
    }

    /// UART0 on a pseudo-terminal (`-serial pty`), opened with `serialport`: the real serial
    /// path of [`HilVehicle::serial`].
    fn qemu_pty(image: &Path) -> Result<Self, String> {
        use std::io::BufRead;
        if !image.is_file() {
            return Err(format!(
                "firmware image {} not found (build it with tools/build-board.sh)",
                image.display()
            ));
        }
        let (qemu_bin, mut cmd) = Self::qemu_command(image);
        let mut child = cmd
            .args(["-serial", "pty"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| Self::spawn_error(&qemu_bin, e))?;
        // QEMU names the pty on stdout or stderr: "char device redirected to /dev/pts/N".
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        for pipe in [
            child
                .stdout
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
            child
                .stderr
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                    let _ = tx.send(line);
                }
            });
        }
        let deadline = Instant::now() + Duration::from_secs(20);
        let path = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left.min(Duration::from_millis(100))) {
                Ok(line) => {
                    if let Some(i) = line.find("/dev/pts/") {
                        let p: String = line[i..]
                            .chars()
                            .take_while(|c| !c.is_whitespace() && *c != ')')
                            .collect();
                        break p;
                    }
                }
                Err(_) => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(format!(
                            "{qemu_bin} exited ({status}) before naming its pty"
                        ));
                    }
                    if Instant::now() >= deadline {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(format!("{qemu_bin} named no pty within 20 s"));
                    }
                }
            }
        };
        match Self::serial(&path, 115_200) {
            Ok(mut v) => {
                v.qemu = Some(child);
                v.what = format!("QEMU ({}) on {path}", image.display());
                Ok(v)
            }
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                Err(e)
            }
        }
    }

    fn qemu_tcp(image: &Path) -> Result<Self, String> {
        if !image.is_file() {
            return Err(format!(
                "firmware image {} not found (build it with tools/build-board.sh)",
                image.display()
            ));
        }
        let listener =
            TcpListener::bind("127.0.0.1:0").map_err(|e| format!("HIL listener: {e}"))?;
        let port = listener.local_addr().map_err(|e| e.to_string())?.port();
        let (qemu_bin, mut cmd) = Self::qemu_command(image);
        let mut child = cmd
            .arg("-chardev")
            .arg(format!(
                "socket,id=mav,host=127.0.0.1,port={port},server=off,nodelay=on"
            ))
            .args(["-serial", "chardev:mav"])
            .stdout(Stdio::null())
            .spawn()
            .map_err(|e| Self::spawn_error(&qemu_bin, e))?;
        listener.set_nonblocking(true).map_err(|e| e.to_string())?;
        let deadline = Instant::now() + Duration::from_secs(20);
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(format!(
                            "{qemu_bin} exited ({status}) before connecting to the HIL link"
                        ));
                    }
                    if Instant::now() > deadline {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(format!("{qemu_bin} did not connect within 20 s"));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(format!("HIL listener: {e}"));
                }
            }
        };
        stream.set_nonblocking(false).map_err(|e| e.to_string())?;
        stream.set_nodelay(true).map_err(|e| e.to_string())?;
        stream
            .set_read_timeout(Some(Duration::from_millis(5)))
            .map_err(|e| e.to_string())?;
        Ok(Self::with_port(
            Box::new(stream),
            Some(child),
            format!("QEMU ({})", image.display()),
        ))
    }

    /// The image of this source tree (for `sim-bridge hil --qemu` without an IMAGE): the
    /// repository this crate was built from, [`IMAGE_PATH`].
    pub fn built_image() -> PathBuf {
        Self::default_image(&Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
    }

    /// The image in `repo`'s target folder (see [`IMAGE_PATH`]).
    pub fn default_image(repo: &Path) -> PathBuf {
        repo.join(IMAGE_PATH)
    }

    fn with_port(port: Box<dyn Port>, qemu: Option<Child>, what: String) -> Self {
        HilVehicle {
            port,
            qemu,
            what,
            encoder: Encoder::new(BRIDGE_SYS, BRIDGE_COMP),
            rx: Vec::with_capacity(4096),
            out: VecDeque::new(),
            reply_timeout: std::env::var("SMH_HIL_REPLY_TIMEOUT_MS")
                .ok()
                .and_then(|v| v.parse().ok())
                .map(Duration::from_millis)
                .unwrap_or(DEFAULT_REPLY_TIMEOUT),
            figures: BTreeMap::new(),
            status_texts: Vec::new(),
            round_trips: 0,
            round_trip_time: Duration::ZERO,
            stale_replies: 0,
            last_stale_ms: None,
        }
    }

    pub fn set_reply_timeout(&mut self, t: Duration) {
        self.reply_timeout = t;
    }

    /// Why the link may have failed: QEMU's exit status if it has exited.
    fn cause(&mut self) -> String {
        match self.qemu.as_mut().map(|c| c.try_wait()) {
            Some(Ok(Some(status))) => format!("; QEMU exited ({status})"),
            _ => String::new(),
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.port
            .write_all(bytes)
            .and_then(|_| self.port.flush())
            .map_err(|e| format!("{}: write: {e}", self.what))
    }

    /// Reads what is there (waiting at most the port's short timeout); false on end of stream.
    fn fill(&mut self) -> Result<bool, String> {
        let mut buf = [0u8; 2048];
        match self.port.read(&mut buf) {
            Ok(0) => Ok(false),
            Ok(n) => {
                self.rx.extend_from_slice(&buf[..n]);
                Ok(true)
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(true),
            Err(e) if e.kind() == ErrorKind::Interrupted => Ok(true),
            Err(e) => Err(format!("{}: read: {e}", self.what)),
        }
    }

    /// Takes the complete frames out of `rx`; returns the HIL reply among them, if any.
    fn sort_frames(&mut self, want_ms: u32) -> Option<SMH_ACTUATORS_DATA> {
        let mut reply = None;
        while let Some(frame) = take_frame(&mut self.rx) {
            let id = frame_id(&frame);
            if id == SMH_ACTUATORS_DATA::ID {
                if let Some(a) = decode::<SMH_ACTUATORS_DATA>(&frame) {
                    if a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY) {
                        if a.time_boot_ms == want_ms {
                            reply = Some(a);
                        } else {
                            self.stale_replies += 1;
                            self.last_stale_ms = Some(a.time_boot_ms);
                        }
                        // A reply is link-local: not forwarded.
                        continue;
                    }
                }
            } else if id == NAMED_VALUE_INT_DATA::ID {
                if let Some(m) = decode::<NAMED_VALUE_INT_DATA>(&frame) {
                    let name = String::from_utf8_lossy(&m.name[..])
                        .trim_end_matches('\0')
                        .to_string();
                    self.figures.insert(name, m.value);
                }
            } else if id == STATUSTEXT_DATA::ID {
                if let Some(m) = decode::<STATUSTEXT_DATA>(&frame) {
                    let text = String::from_utf8_lossy(&m.text[..])
                        .trim_end_matches('\0')
                        .to_string();
                    self.status_texts.push(text);
                }
            }
            self.out.push_back(frame);
        }
        reply
    }
}

impl Drop for HilVehicle {
    fn drop(&mut self) {
        if let Some(mut c) = self.qemu.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Vehicle for HilVehicle {
    fn receive(&mut self, _link: usize, datagram: &[u8], _now_us: u64) {
        // The board parses a stream: whole datagrams keep their frames whole. A write error
        // shows up as a tick error right after.
        let _ = self.write(datagram);
    }

    fn tick(&mut self, now_us: u64, state: &VehicleState) -> Result<ActuatorOutput, String> {
        let started = Instant::now();
        let msg = SMH_HIL_STATE_DATA {
            time_usec: now_us,
            pos: state.pos.into(),
            vel: state.vel.into(),
            eta: state.eta.into(),
            eta_dot: state.eta_dot.into(),
            servo: state.servo.map(|s| [s.x, s.y]).unwrap_or([f32::NAN; 2]),
        };
        let mut frame = [0u8; 300];
        let n = self.encoder.encode(&msg, &mut frame).expect("fits");
        self.write(&frame[..n])?;
        let want_ms = (now_us / 1000) as u32;
        let deadline = started + self.reply_timeout;
        loop {
            if let Some(a) = self.sort_frames(want_ms) {
                self.round_trips += 1;
                self.round_trip_time += started.elapsed();
                let motors_on = !a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF);
                return Ok(ActuatorOutput {
                    command: Command {
                        thrust: a.t1,
                        l_x: a.l_x,
                        l_y: a.l_y,
                        m_psi: a.m_psi,
                    },
                    motors_on,
                    flags: SatFlags((a.limits.bits() & 0x7F) as u8),
                });
            }
            if Instant::now() > deadline {
                let c = self.cause();
                return Err(format!(
                    "{}: no SMH_ACTUATORS reply to the state at t = {:.2} s within {} ms{c} \
                     ({} bytes pending: {:02x?}; stale replies {}, last for {:?} ms)",
                    self.what,
                    now_us as f64 * 1e-6,
                    self.reply_timeout.as_millis(),
                    self.rx.len(),
                    &self.rx[..self.rx.len().min(24)],
                    self.stale_replies,
                    self.last_stale_ms
                ));
            }
            if !self.fill()? {
                let c = self.cause();
                return Err(format!("{}: serial link closed{c}", self.what));
            }
        }
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        let mut n = 0;
        while let Some(f) = self.out.front() {
            if n + f.len() > out.len() {
                break;
            }
            out[n..n + f.len()].copy_from_slice(f);
            n += f.len();
            self.out.pop_front();
        }
        n
    }
}

/// Message id of a MAVLink 2 frame.
fn frame_id(f: &[u8]) -> u32 {
    u32::from_le_bytes([f[7], f[8], f[9], 0])
}

fn decode<M: MessageData>(f: &[u8]) -> Option<M> {
    let len = f[1] as usize;
    let mut payload = [0u8; 255];
    payload[..len].copy_from_slice(&f[10..10 + len]);
    M::deser(MavlinkVersion::V2, &payload[..M::ENCODED_LEN.max(len)]).ok()
}

/// Cuts the first complete, CRC-checked MAVLink 2 frame off the front of `buf`, skipping
/// garbage and frames that fail the check (resynchronising one byte after a false start).
fn take_frame(buf: &mut Vec<u8>) -> Option<Vec<u8>> {
    loop {
        let start = buf.iter().position(|&b| b == 0xFD);
        match start {
            None => {
                buf.clear();
                return None;
            }
            Some(s) if s > 0 => {
                buf.drain(..s);
            }
            _ => {}
        }
        if buf.len() < 10 {
            return None;
        }
        let len = buf[1] as usize;
        let signed = buf[2] & 1 != 0;
        let total = 10 + len + 2 + if signed { 13 } else { 0 };
        if buf.len() < total {
            return None;
        }
        let id = frame_id(buf);
        let crc_ok = {
            let extra = MavMessage::extra_crc(id);
            let crc = smh_dialect::calculate_crc(&buf[1..10 + len], extra);
            crc.to_le_bytes() == [buf[10 + len], buf[11 + len]]
        };
        if crc_ok {
            return Some(buf.drain(..total).collect());
        }
        buf.drain(..1);
    }
}

/// What [`fly_helix`] measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct HelixFlight {
    /// RMSE of the position against the firmware's own reference (POSITION_TARGET_LOCAL_NED
    /// at 100 Hz), per paper axis, over the measured segment [m].
    pub rmse: [f64; 3],
    pub max_error_m: f64,
    /// Simulated time at which the helix was accepted [s].
    pub helix_start_s: f64,
    /// Length of the measured segment [s].
    pub segment_s: f64,
    pub ticks: u64,
    pub wall_seconds: f64,
    /// Final position (paper frame) [m].
    pub final_position: [f64; 3],
}

/// The flight: on the ground at the origin with scenario B's yaw, it asks for the reference
/// at 100 Hz, arms, takes off, waits for the hover to settle, starts the built-in helix
/// (MAV_CMD_SMH_FLY_TRAJECTORY) and measures `segment_s` seconds of it. All through MAVLink,
/// ticks in lockstep on the paper plant with ground contact.
pub fn fly_helix(vehicle: &mut dyn Vehicle, segment_s: f64) -> Result<HelixFlight, String> {
    let wall = Instant::now();
    let params = Params::<f64>::paper();
    let thrust_max = 2.0 * params.hover_thrust();
    let start = TrueState::at_rest(
        Vector3::zeros(),
        Vector3::new(0.0, 0.0, core::f64::consts::FRAC_PI_3),
    );
    let mut plant = Grounded::new(make_plant(PlantKind::Paper, &start), 0.0);
    let period_us = crate::scenario::CONTROL_PERIOD_US;
    let substeps = 10u64;
    let h = period_us as f64 * 1e-6 / substeps as f64;
    let no_disturbance = |_t: f64| Disturbance::default();
    let mut gcs = Gcs::default();
    let mut out = vec![0u8; 1500];

    #[derive(PartialEq, Debug)]
    enum Phase {
        Interval,
        Arm,
        Takeoff,
        Climbing,
        Settling(u64),
        Helix,
        Measuring(u64),
    }
    let mut phase = Phase::Interval;
    let mut sent_at = 0u64;
    let mut sq = Vector3::<f64>::zeros();
    let mut n = 0u64;
    let mut max_err = 0.0f64;
    let mut helix_start = 0u64;
    let max_ticks = ((segment_s + 60.0) * 1e6 / period_us as f64) as u64;
    for k in 0..max_ticks {
        let now = k * period_us;
        // Commands go out between ticks, when a phase wants them (re-sent after 1 s).
        let want = match phase {
            Phase::Interval => Some((
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [85.0, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )),
            Phase::Arm => Some((
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )),
            Phase::Takeoff => Some((
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            )),
            Phase::Helix => Some((
                MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY,
                [1.0, 0.0, f32::NAN, f32::NAN, 0.0, 0.0, 0.0],
            )),
            _ => None,
        };
        if let Some((cmd, p)) = want {
            if gcs.pending != Some(cmd) || now >= sent_at + 1_000_000 {
                let f = gcs.command(cmd, p);
                vehicle.receive(0, &f, now);
                sent_at = now;
            }
        }
        let truth = plant.state();
        let measured = truth.to_vehicle_state(plant.measures_servo());
        let output = vehicle.tick(now, &measured)?;
        loop {
            let m = vehicle.transmit(&mut out);
            if m == 0 {
                break;
            }
            gcs.see(&out[..m]);
        }
        let acked = |gcs: &mut Gcs, cmd: MavCmd| gcs.take_ack(cmd);
        phase = match phase {
            Phase::Interval if acked(&mut gcs, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) => Phase::Arm,
            Phase::Arm if acked(&mut gcs, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => Phase::Takeoff,
            Phase::Takeoff if acked(&mut gcs, MavCmd::MAV_CMD_NAV_TAKEOFF) => Phase::Climbing,
            Phase::Climbing if gcs.texts.iter().any(|t| t.contains("Takeoff complete")) => {
                Phase::Settling(now)
            }
            Phase::Settling(t0) if now >= t0 + 2_000_000 && truth.vel.norm() < 0.02 => Phase::Helix,
            Phase::Helix if acked(&mut gcs, MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY) => {
                helix_start = now;
                Phase::Measuring(now)
            }
            p => p,
        };
        if let Some(text) = gcs.texts.iter().find(|t| t.starts_with("PANIC")) {
            return Err(format!("the firmware panicked: {text}"));
        }
        if let Phase::Measuring(t0) = phase {
            // The reference of this very tick (streamed at 100 Hz).
            if let Some(r) = gcs.reference.filter(|(ms, _)| *ms == (now / 1000) as u32) {
                let e = truth.pos - r.1;
                sq += e.component_mul(&e);
                n += 1;
                max_err = max_err.max(e.norm());
            }
            if now >= t0 + (segment_s * 1e6) as u64 {
                let rmse = (sq / n.max(1) as f64).map(f64::sqrt);
                return Ok(HelixFlight {
                    rmse: rmse.into(),
                    max_error_m: max_err,
                    helix_start_s: helix_start as f64 * 1e-6,
                    segment_s,
                    ticks: n,
                    wall_seconds: wall.elapsed().as_secs_f64(),
                    final_position: truth.pos.into(),
                });
            }
        }
        let applied = Actuation::from_output(&output, &params, thrust_max);
        let t = now as f64 * 1e-6;
        for s in 0..substeps {
            plant.step(&applied, t + s as f64 * h, h, &no_disturbance);
        }
        if !plant.state().is_finite() {
            return Err(format!("the plant diverged at t = {t:.2} s"));
        }
    }
    Err(format!(
        "the flight did not reach the measured segment (stuck in {phase:?}; messages: {:?})",
        gcs.texts
    ))
}

/// The ground-station side of [`fly_helix`] and of the mission report
/// ([`crate::mission_report`]): frames out, what came back.
#[derive(Default)]
pub(crate) struct Gcs {
    seq: u8,
    pub(crate) pending: Option<MavCmd>,
    pub(crate) acks: Vec<(MavCmd, MavResult)>,
    pub(crate) texts: Vec<String>,
    /// Latest POSITION_TARGET_LOCAL_NED: (time_boot_ms, paper position).
    pub(crate) reference: Option<(u32, Vector3<f64>)>,
    /// Mission protocol: requested seqs, acks, the last MISSION_CURRENT (seq, state).
    pub(crate) mission_requests: Vec<u16>,
    pub(crate) mission_acks: Vec<MavMissionResult>,
    pub(crate) mission_current: Option<(u16, u8)>,
}

impl Gcs {
    /// A frame of ours (sysid 245, compid 190, as a ground station).
    pub(crate) fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: 245,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut wire = Vec::new();
        write_v2_msg(&mut wire, header, msg).expect("encode");
        wire
    }

    pub(crate) fn command(&mut self, command: MavCmd, p: [f32; 7]) -> Vec<u8> {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: if command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && p[1] != 0.0 {
                FORCE_MAGIC
            } else {
                p[1]
            },
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        });
        self.pending = Some(command);
        self.encode(&msg)
    }

    pub(crate) fn see(&mut self, bytes: &[u8]) {
        let mut r = MavlinkReader::new(bytes);
        while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
            match m {
                MavMessage::COMMAND_ACK(a) => self.acks.push((a.command, a.result)),
                MavMessage::STATUSTEXT(t) => self.texts.push(
                    String::from_utf8_lossy(&t.text[..])
                        .trim_end_matches('\0')
                        .to_string(),
                ),
                MavMessage::POSITION_TARGET_LOCAL_NED(p) => {
                    let ned = Vector3::new(p.x, p.y, p.z);
                    self.reference = Some((
                        p.time_boot_ms,
                        frames::paper_from_ned(&ned).map(|c| c as f64),
                    ));
                }
                MavMessage::MISSION_REQUEST_INT(r) => self.mission_requests.push(r.seq),
                MavMessage::MISSION_ACK(a) => self.mission_acks.push(a.mavtype),
                MavMessage::MISSION_CURRENT(c) => {
                    self.mission_current = Some((c.seq, c.mission_state as u8))
                }
                _ => {}
            }
        }
    }

    /// Whether `cmd` was acknowledged ACCEPTED (a refusal is forgotten: the phase re-sends).
    pub(crate) fn take_ack(&mut self, cmd: MavCmd) -> bool {
        let hit = self
            .acks
            .iter()
            .any(|(c, r)| *c == cmd && *r == MavResult::MAV_RESULT_ACCEPTED);
        self.acks.retain(|(c, _)| *c != cmd);
        if hit {
            self.pending = None;
        }
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_bytes(msg: &MavMessage) -> Vec<u8> {
        let mut w = Vec::new();
        write_v2_msg(&mut w, MavHeader::default(), msg).unwrap();
        w
    }

    #[test]
    fn frames_are_cut_whole_after_garbage_false_starts_and_split_reads() {
        let hb = frame_bytes(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let mut stream = vec![0x00, 0xFD, 0x03, 0x55];
        stream.extend_from_slice(&hb);
        stream.extend_from_slice(&hb);
        let mut buf = Vec::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(5) {
            buf.extend_from_slice(chunk);
            while let Some(f) = take_frame(&mut buf) {
                got.push(f);
            }
        }
        assert_eq!(got, vec![hb.clone(), hb]);
    }

    #[test]
    fn a_missing_image_is_an_error_naming_it() {
        let e = HilVehicle::qemu(Path::new("no/such/image"))
            .err()
            .expect("error");
        assert!(e.contains("no/such/image"), "{e}");
    }
}
