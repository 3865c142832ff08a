//! Hardware in the loop: the firmware runs on a board (or the Cortex-M4F image under QEMU),
//! the plant stays here, and both meet over one serial line in lockstep.
//!
//! Each tick [`HilVehicle::tick`] writes the tick's input and reads until the board's reply.
//! The input is, on the estimator (the default of `sim-bridge hil`), the sensor readings that
//! arrived during the tick (one SMH_HIL_SENSORS, or PX4's HIL messages: [`crate::hil_sensors`]),
//! the IMU sample stamped on the tick last: it starts the board's tick. On the truth it is
//! SMH_HIL_STATE (the true state, f32, paper frame; the very values
//! the in-process node gets in SITL). The reply is the
//! SMH_ACTUATORS frame flagged `SMH_LIMIT_FLAGS_HIL_REPLY` with that tick's time. Every other
//! frame the board sends (HEARTBEAT, telemetry, acks, its NAMED_VALUE_INT figures) is queued
//! whole for [`Vehicle::transmit`], and ground-station datagrams go out on the line as they
//! come ([`Vehicle::receive`]), so the SITL loop and its UDP clients work unchanged.
//!
//! Why SMH_HIL_STATE and not HIL_STATE_QUATERNION for the truth: the latter quantises (lat/lon 1e-7 deg,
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
//! [`fly_helix`](crate::runs::harness::fly_helix) is one MAVLink-driven flight (arm, take off,
//! fly the built-in helix) over any [`Vehicle`]: the same flight and code path in SITL
//! ([`InProcess`](crate::vehicle::InProcess)) and in HIL.

use crate::hil_sensors::{tick_messages, HilMessage, SensorEncoding};
use crate::hil_signing::BridgeSigning;
use crate::simulated::closed_loop::{StateSource, VehicleInput};
use crate::vehicle::Vehicle;
use smh_dialect::smh::*;
use smh_dialect::{
    error::MessageReadError, MAVLinkMessageRaw, MavlinkReader, MavlinkVersion, MessageData,
};
use smh_firmware::link::Encoder;
use smh_firmware::node::{ActuatorOutput, GeoOrigin};
use smh_firmware::{Command, SatFlags};
use std::collections::{BTreeMap, VecDeque};
use std::io::{ErrorKind, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Our identity on the serial line (a simulator, not a ground station).
const BRIDGE_SYS: u8 = 250;
/// The board images' system id (`bsp`'s SYSID).
const BOARD_SYSID: u8 = 1;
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

/// The boards QEMU runs (`sim-bridge hil --qemu --board NAME`), one image each from
/// `tools/build-board.sh`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum HilBoard {
    /// ARM's FPGA evaluation board (QEMU `mps2-an386`, CMSDK UART0): the first image.
    #[default]
    #[value(name = "mps2-an386")]
    Mps2An386,
    /// The STM32F405 flight-controller chip (QEMU `netduinoplus2`, USART1).
    #[value(name = "stm32f405")]
    Stm32f405,
}

impl HilBoard {
    pub const ALL: [HilBoard; 2] = [HilBoard::Mps2An386, HilBoard::Stm32f405];

    /// The board's name (as `--board` takes it and in the image's name).
    pub fn name(self) -> &'static str {
        match self {
            HilBoard::Mps2An386 => "mps2-an386",
            HilBoard::Stm32f405 => "stm32f405",
        }
    }

    /// QEMU's machine for the board.
    pub fn machine(self) -> &'static str {
        match self {
            HilBoard::Mps2An386 => "mps2-an386",
            HilBoard::Stm32f405 => "netduinoplus2",
        }
    }

    /// The image `tools/build-board.sh` builds, relative to the repository root.
    pub fn image_path(self) -> String {
        format!("{IMAGE_DIR}/smh-board-{}", self.name())
    }

    /// A board by name (`$SMH_BOARD` in the tests).
    pub fn from_name(name: &str) -> Option<HilBoard> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }
}

/// Where `sim-bridge hil` finds the flight controller.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HilTarget {
    /// `--serial PATH [--baud N]`.
    Serial { path: String, baud: u32 },
    /// `--qemu [IMAGE] [--board NAME]` (None: the board's [`HilVehicle::built_image`]).
    Qemu {
        image: Option<PathBuf>,
        board: HilBoard,
    },
}

impl HilVehicle {
    /// Opens what the command line names.
    pub fn open(target: &HilTarget) -> Result<Self, String> {
        match target {
            HilTarget::Serial { path, baud } => Self::serial(path, *baud),
            HilTarget::Qemu { image, board } => {
                let image = image.clone().unwrap_or_else(|| Self::built_image(*board));
                Self::qemu(*board, &image)
            }
        }
    }
}

/// A byte stream to the board.
trait Port: Read + Write + Send {}
impl<T: Read + Write + Send> Port for T {}

/// The flight controller on the far side of a serial line.
pub struct HilVehicle {
    /// The line to the board: mavlink-core's incremental reader cuts its byte stream into
    /// CRC-checked frames (skipping garbage); writes go to the port underneath.
    reader: MavlinkReader<Box<dyn Port>>,
    qemu: Option<Child>,
    what: String,
    encoder: Encoder,
    /// Frames read and not yet sorted (reply, figures, forwarded).
    rx: VecDeque<Vec<u8>>,
    out: VecDeque<Vec<u8>>,
    reply_timeout: Duration,
    /// Latest NAMED_VALUE_INT figures the board reported (CTL_INS, NODE_INS, STACK_HW, ...).
    pub figures: BTreeMap<String, i32>,
    /// STATUSTEXTs the board sent, in order (also forwarded).
    pub status_texts: Vec<String>,
    /// Lockstep round trips and their total wall time.
    pub round_trips: u64,
    pub round_trip_time: Duration,
    /// Frames received from the board, and the frames missing from its sequence numbers
    /// (per system and component; see [`HilVehicle::count_sequence`]).
    pub frames_in: u64,
    pub sequence_gaps: u64,
    last_seq: BTreeMap<(u8, u8), u8>,
    /// Replies that carried another tick's time (ignored), and the last such time [ms].
    pub stale_replies: u64,
    last_stale_ms: Option<u32>,
    /// Truth: SMH_HIL_STATE each tick. Estimated: the sensors' HIL messages.
    source: StateSource,
    /// The geodetic origin the board uses (HIL_GPS carries latitude and longitude).
    origin: GeoOrigin,
    /// How the sensor readings go on the line.
    encoding: SensorEncoding,
    /// Bytes of lockstep input written (states or sensor frames).
    pub bytes_out: u64,
    /// The board's signing key, once a relayed SETUP_SIGNING set it: the bridge's own frames
    /// are signed with it.
    signing: BridgeSigning,
}

/// Where `tools/build-board.sh` puts the boards' images (relative to the repository root).
pub const IMAGE_DIR: &str = "target/board/thumbv7em-none-eabihf/release";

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

    /// Starts QEMU (`$SMH_QEMU` or `qemu-system-arm`) as `board` with `image` and connects to
    /// its first serial port (UART0, USART1) through a TCP chardev with `nodelay` (the fastest
    /// link, see the module docs).
    pub fn qemu(board: HilBoard, image: &Path) -> Result<Self, String> {
        Self::qemu_with(board, image, QemuLink::Tcp)
    }

    /// [`HilVehicle::qemu`] with a choice of link.
    pub fn qemu_with(board: HilBoard, image: &Path, link: QemuLink) -> Result<Self, String> {
        match link {
            QemuLink::Tcp => Self::qemu_tcp(board, image),
            QemuLink::Pty => Self::qemu_pty(board, image),
        }
    }

    fn qemu_command(board: HilBoard, image: &Path) -> (String, std::process::Command) {
        let qemu_bin = std::env::var("SMH_QEMU").unwrap_or_else(|_| "qemu-system-arm".into());
        let mut cmd = std::process::Command::new(&qemu_bin);
        cmd.args([
            "-M",
            board.machine(),
            "-display",
            "none",
            "-monitor",
            "none",
        ])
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
    fn qemu_pty(board: HilBoard, image: &Path) -> Result<Self, String> {
        use std::io::BufRead;
        if !image.is_file() {
            return Err(format!(
                "firmware image {} not found (build it with tools/build-board.sh)",
                image.display()
            ));
        }
        let (qemu_bin, mut cmd) = Self::qemu_command(board, image);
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
                v.what = format!("QEMU {} ({}) on {path}", board.name(), image.display());
                v.await_boot()?;
                Ok(v)
            }
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                Err(e)
            }
        }
    }

    fn qemu_tcp(board: HilBoard, image: &Path) -> Result<Self, String> {
        Self::qemu_tcp_links(board, image, false).map(|(v, _)| v)
    }

    /// [`HilVehicle::qemu`], with the board's second serial port (the STM32F405's USART2, its
    /// telemetry radio: the node's link 1) on a TCP stream of its own, for a test to speak
    /// MAVLink on it.
    pub fn qemu_with_telemetry(
        board: HilBoard,
        image: &Path,
    ) -> Result<(Self, std::net::TcpStream), String> {
        let (v, telemetry) = Self::qemu_tcp_links(board, image, true)?;
        telemetry
            .map(|t| (v, t))
            .ok_or_else(|| "no telemetry link".to_string())
    }

    fn qemu_tcp_links(
        board: HilBoard,
        image: &Path,
        telemetry: bool,
    ) -> Result<(Self, Option<std::net::TcpStream>), String> {
        if !image.is_file() {
            return Err(format!(
                "firmware image {} not found (build it with tools/build-board.sh)",
                image.display()
            ));
        }
        let listen = || {
            let l = TcpListener::bind("127.0.0.1:0").map_err(|e| format!("HIL listener: {e}"))?;
            let port = l.local_addr().map_err(|e| e.to_string())?.port();
            l.set_nonblocking(true).map_err(|e| e.to_string())?;
            Ok::<_, String>((l, port))
        };
        let (listener, port) = listen()?;
        let second = if telemetry { Some(listen()?) } else { None };
        let (qemu_bin, mut cmd) = Self::qemu_command(board, image);
        cmd.arg("-chardev")
            .arg(format!(
                "socket,id=mav,host=127.0.0.1,port={port},server=off,nodelay=on"
            ))
            .args(["-serial", "chardev:mav"]);
        if let Some((_, tport)) = &second {
            cmd.arg("-chardev")
                .arg(format!(
                    "socket,id=tel,host=127.0.0.1,port={tport},server=off,nodelay=on"
                ))
                .args(["-serial", "chardev:tel"]);
        }
        let mut child = cmd
            .stdout(Stdio::null())
            .spawn()
            .map_err(|e| Self::spawn_error(&qemu_bin, e))?;
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut accept = |listener: &TcpListener| loop {
            match listener.accept() {
                Ok((s, _)) => {
                    s.set_nonblocking(false).map_err(|e| e.to_string())?;
                    s.set_nodelay(true).map_err(|e| e.to_string())?;
                    s.set_read_timeout(Some(Duration::from_millis(5)))
                        .map_err(|e| e.to_string())?;
                    return Ok(s);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(format!(
                            "{qemu_bin} exited ({status}) before connecting to the HIL link"
                        ));
                    }
                    if Instant::now() > deadline {
                        return Err(format!("{qemu_bin} did not connect within 20 s"));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(format!("HIL listener: {e}")),
            }
        };
        let links = accept(&listener).and_then(|stream| {
            let tel = second.as_ref().map(|(l, _)| accept(l)).transpose()?;
            Ok((stream, tel))
        });
        let (stream, tel) = match links {
            Ok(l) => l,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(e);
            }
        };
        let mut v = Self::with_port(
            Box::new(stream),
            Some(child),
            format!("QEMU {} ({})", board.name(), image.display()),
        );
        v.await_boot()?;
        Ok((v, tel))
    }

    /// Waits for the emulated board's first frame (its boot figures). QEMU drops what reaches
    /// a UART before the firmware has enabled its receiver, so nothing is sent before.
    fn await_boot(&mut self) -> Result<(), String> {
        let deadline = Instant::now() + Duration::from_secs(20);
        while self.rx.is_empty() {
            if !self.fill()? || Instant::now() > deadline {
                let c = self.cause();
                return Err(format!(
                    "{}: no frame from the board within 20 s{c}",
                    self.what
                ));
            }
        }
        Ok(())
    }

    /// The board's image of this source tree (for `sim-bridge hil --qemu` without an IMAGE):
    /// in the repository this crate was built from, [`HilBoard::image_path`].
    pub fn built_image(board: HilBoard) -> PathBuf {
        Self::default_image(board, &Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
    }

    /// The board's image in `repo`'s target folder (see [`HilBoard::image_path`]).
    pub fn default_image(board: HilBoard, repo: &Path) -> PathBuf {
        repo.join(board.image_path())
    }

    fn with_port(port: Box<dyn Port>, qemu: Option<Child>, what: String) -> Self {
        HilVehicle {
            reader: MavlinkReader::new(port),
            qemu,
            what,
            encoder: Encoder::new(BRIDGE_SYS, BRIDGE_COMP),
            rx: VecDeque::new(),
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
            frames_in: 0,
            sequence_gaps: 0,
            last_seq: BTreeMap::new(),
            stale_replies: 0,
            last_stale_ms: None,
            source: StateSource::Truth,
            origin: GeoOrigin::default(),
            encoding: SensorEncoding::default(),
            bytes_out: 0,
            signing: BridgeSigning::new(BOARD_SYSID),
        }
    }

    /// Whether the bridge signs its frames (it learnt the board's key from a relayed
    /// SETUP_SIGNING and saw the board sign with it).
    pub fn signs(&self) -> bool {
        self.signing.keyed()
    }

    pub fn set_reply_timeout(&mut self, t: Duration) {
        self.reply_timeout = t;
    }

    /// How the sensor readings go to a board on its estimator (default: batched).
    pub fn set_sensor_encoding(&mut self, encoding: SensorEncoding) {
        self.encoding = encoding;
    }

    /// What the board flies on: the truth (SMH_HIL_STATE, the default) or its estimator on the
    /// sensors' HIL messages; `origin` must be the board's (the default one: PX4's Zurich).
    pub fn set_state_source(&mut self, source: StateSource, origin: GeoOrigin) {
        self.source = source;
        self.origin = origin;
    }

    /// Writes the tick's input: the state, or the sensor readings (arrival order, the IMU
    /// sample stamped with the tick's time last: it starts the board's tick).
    fn write_input(&mut self, input: &VehicleInput) -> Result<(), String> {
        let mut bytes = Vec::with_capacity(1024);
        let mut frame = [0u8; 300];
        self.encoder.signed = self.signing.keyed();
        let signing = &mut self.signing;
        let mut put = |enc: &mut Encoder, msg: &dyn EncodeInto| {
            let n = msg.encode_into(enc, &mut frame);
            let n = signing.sign(&mut frame, n);
            bytes.extend_from_slice(&frame[..n]);
        };
        match self.source {
            StateSource::Truth => {
                let st = &input.truth;
                let msg = SMH_HIL_STATE_DATA {
                    time_usec: input.now_us,
                    pos: st.pos.into(),
                    vel: st.vel.into(),
                    eta: st.eta.into(),
                    eta_dot: st.eta_dot.into(),
                    servo: st.servo.map(|s| [s.x, s.y]).unwrap_or([f32::NAN; 2]),
                };
                put(&mut self.encoder, &msg);
            }
            StateSource::Estimated => {
                let messages = tick_messages(
                    &input.readings,
                    input.now_us,
                    &self.origin,
                    self.encoding,
                    input.battery,
                );
                for m in &messages {
                    match m {
                        HilMessage::Sensor(m) => put(&mut self.encoder, m),
                        HilMessage::Mocap(m) => put(&mut self.encoder, m),
                        HilMessage::Gps(m) => put(&mut self.encoder, m),
                        HilMessage::Batch(m) => put(&mut self.encoder, m.as_ref()),
                    }
                }
            }
        }
        self.bytes_out += bytes.len() as u64;
        self.write(&bytes)
    }

    /// Why the link may have failed: QEMU's exit status if it has exited.
    fn cause(&mut self) -> String {
        match self.qemu.as_mut().map(|c| c.try_wait()) {
            Some(Ok(Some(status))) => format!("; QEMU exited ({status})"),
            _ => String::new(),
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), String> {
        let port = self.reader.get_mut();
        port.write_all(bytes)
            .and_then(|_| port.flush())
            .map_err(|e| format!("{}: write: {e}", self.what))
    }

    /// Reads the next whole frame, waiting at most the port's short timeout; false on end of
    /// stream.
    fn fill(&mut self) -> Result<bool, String> {
        match self.reader.read_any_raw_message::<MavMessage>() {
            Ok(MAVLinkMessageRaw::V2(m)) => {
                self.rx.push_back(m.raw_bytes().to_vec());
                Ok(true)
            }
            // The board speaks MAVLink 2 only; a MAVLink 1 frame is line noise that passed a
            // CRC: not forwarded.
            Ok(MAVLinkMessageRaw::V1(_)) => Ok(true),
            Err(MessageReadError::Io(e)) => match e.kind() {
                ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted => Ok(true),
                ErrorKind::UnexpectedEof => Ok(false),
                _ => Err(format!("{}: read: {e}", self.what)),
            },
            // Not produced for raw frames (nothing is decoded); skip it if it ever is.
            Err(MessageReadError::Parse(_)) => Ok(true),
        }
    }

    /// Counts the frames each (system, component) of the board sent that its sequence numbers
    /// say never arrived: what a client counting losses sees (0 on a clean line).
    fn count_sequence(&mut self, frame: &[u8]) {
        let (seq, key) = (frame[4], (frame[5], frame[6]));
        if let Some(last) = self.last_seq.insert(key, seq) {
            self.sequence_gaps += u64::from(seq.wrapping_sub(last).wrapping_sub(1));
        }
        self.frames_in += 1;
    }

    /// Reads and sorts what the board sends for `wait` of wall time without sending it
    /// anything (a lost HIL link, seen from the board).
    pub fn listen(&mut self, wait: Duration) -> Result<(), String> {
        let until = Instant::now() + wait;
        while Instant::now() < until {
            if !self.fill()? {
                let c = self.cause();
                return Err(format!("{}: serial link closed{c}", self.what));
            }
            self.sort_frames(u32::MAX);
        }
        Ok(())
    }

    /// Takes the complete frames out of `rx`; returns the HIL reply among them, if any.
    fn sort_frames(&mut self, want_ms: u32) -> Option<SMH_ACTUATORS_DATA> {
        let mut reply = None;
        while let Some(frame) = self.rx.pop_front() {
            let id = frame_id(&frame);
            self.count_sequence(&frame);
            if id == SMH_ACTUATORS_DATA::ID {
                if let Some(a) = decode::<SMH_ACTUATORS_DATA>(&frame) {
                    if a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY) {
                        if a.time_boot_ms == want_ms {
                            reply = Some(a);
                        } else {
                            self.stale_replies += 1;
                            self.last_stale_ms = Some(a.time_boot_ms);
                        }
                        // Forwarded like every frame of the board: it is the tick's output,
                        // and holding it back would leave a gap in the board's sequence
                        // numbers that a client would count as a lost frame.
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
                    self.signing.board_said(&text);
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
        self.signing.relayed(datagram);
        // The board parses a stream: whole datagrams keep their frames whole. A write error
        // shows up as a tick error right after.
        let _ = self.write(datagram);
    }

    fn tick(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String> {
        let started = Instant::now();
        let now_us = input.now_us;
        self.write_input(input)?;
        let mut keys = self.signing.changes();
        let want_ms = (now_us / 1000) as u32;
        let deadline = started + self.reply_timeout;
        loop {
            if self.signing.changes() != keys {
                // The board took (or dropped) a key since the input went out unsigned (or
                // signed): it refused that copy.
                keys = self.signing.changes();
                self.write_input(input)?;
            }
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
                     (stale replies {}, last for {:?} ms)",
                    self.what,
                    now_us as f64 * 1e-6,
                    self.reply_timeout.as_millis(),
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

    fn reseal(&mut self, _link: usize, frames: &[u8], out: &mut [u8]) -> usize {
        crate::vehicle::copy_frames(frames, out)
    }
    fn signals(&self) -> Option<(smh_firmware::ReferenceSample, smh_firmware::TickOutput)> {
        None
    }
    fn estimate(&self) -> Option<smh_firmware::VehicleState> {
        None
    }
    fn counters(
        &self,
    ) -> Option<(
        smh_firmware::node::NodeStats,
        smh_firmware::link::ParserStats,
    )> {
        None
    }
    fn inject_failure(
        &mut self,
        _injection: &smh_firmware::node::failure::Injection,
    ) -> Result<(), String> {
        Err("--fault needs the in-process vehicle (over HIL send MAV_CMD_INJECT_FAILURE)".into())
    }
    fn lockstep_bytes(&self) -> Option<u64> {
        Some(self.bytes_out)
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

/// A message the bridge encodes (any of the HIL messages).
trait EncodeInto {
    fn encode_into(&self, enc: &mut Encoder, out: &mut [u8]) -> usize;
}

impl<M: MessageData> EncodeInto for M {
    fn encode_into(&self, enc: &mut Encoder, out: &mut [u8]) -> usize {
        enc.encode(self, out).unwrap_or(0)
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

#[cfg(test)]
mod tests {
    use super::*;
    use smh_dialect::{write_v2_msg, MavHeader};

    fn frame_bytes(msg: &MavMessage, sequence: u8) -> Vec<u8> {
        let mut w = Vec::new();
        let header = MavHeader {
            sequence,
            ..Default::default()
        };
        write_v2_msg(&mut w, header, msg).unwrap();
        w
    }

    /// A port that hands out its bytes a few at a time, then times out.
    struct Chunked {
        data: VecDeque<u8>,
        chunk: usize,
    }

    impl Read for Chunked {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.chunk.min(buf.len()).min(self.data.len());
            if n == 0 {
                return Err(ErrorKind::TimedOut.into());
            }
            for b in buf.iter_mut().take(n) {
                *b = self.data.pop_front().unwrap();
            }
            Ok(n)
        }
    }

    impl Write for Chunked {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn frames_are_cut_whole_after_garbage_false_starts_corrupt_frames_and_split_reads() {
        let hb = frame_bytes(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), 7);
        let mut corrupt = frame_bytes(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), 8);
        corrupt[12] ^= 0x40;
        let mut stream = vec![0x00, 0xFD, 0x03, 0x55];
        stream.extend_from_slice(&hb);
        stream.extend_from_slice(&corrupt);
        stream.extend_from_slice(&hb);
        let port = Chunked {
            data: stream.into(),
            chunk: 5,
        };
        let mut v = HilVehicle::with_port(Box::new(port), None, "test".into());
        for _ in 0..64 {
            v.fill().unwrap();
        }
        let got: Vec<_> = v.rx.iter().cloned().collect();
        assert_eq!(got, vec![hb.clone(), hb]);
    }

    #[test]
    fn a_missing_image_is_an_error_naming_it() {
        let e = HilVehicle::qemu(HilBoard::Stm32f405, Path::new("no/such/image"))
            .err()
            .expect("error");
        assert!(e.contains("no/such/image"), "{e}");
    }

    #[test]
    fn boards_have_their_machine_and_image() {
        assert_eq!(HilBoard::default(), HilBoard::Mps2An386);
        assert_eq!(HilBoard::Stm32f405.machine(), "netduinoplus2");
        assert!(HilBoard::Stm32f405
            .image_path()
            .ends_with("release/smh-board-stm32f405"));
        assert_eq!(HilBoard::from_name("mps2-an386"), Some(HilBoard::Mps2An386));
        assert_eq!(HilBoard::from_name("f405"), None);
    }
}
