//! The board-support layer every SMH board image shares.
//!
//! A board crate only brings up its chip (clocks, the MAVLink serial port, the PWM timer,
//! storage, sensors) and implements [`Board`]; then it calls [`run`], which never returns.
//! Everything above the pins is here and in `smh-firmware`:
//! - the hardware-in-the-loop lockstep loop ([`run`]): each SMH_HIL_STATE (the truth) or
//!   HIL_SENSOR stamped on a 10 ms boundary (the estimator) triggers one node tick at the time
//!   it carries, answered with SMH_ACTUATORS; bytes received between two ticks belong to the
//!   next one, as in the SITL loop;
//! - the outputs: the node's command mixed to PWM pulses (`smh_firmware::outputs`), safe
//!   (rotors off, masses centred) at boot, on panic, on a HardFault and when the HIL link
//!   goes silent for [`HIL_TIMEOUT_TICKS`];
//! - the figures as NAMED_VALUE_INT (boot benches once, then every [`REPORT_EVERY`] ticks);
//! - the records (parameters, plans, signing) through `smh_firmware::storage::Storage`:
//!   loaded at boot, saved when their bytes change (checked every [`SAVE_EVERY`] ticks);
//! - one MAVLink sequence stream: the board's own frames go through the node's encoder and
//!   queue; after a panic the handler continues the node's sequence numbers.
#![no_std]

pub mod clock;
pub mod figures;

use core::panic::PanicInfo;
use core::sync::atomic::{AtomicU32, AtomicU8, Ordering};
use figures::{stack_high_water, Calibration};
use smh_dialect::smh::{MavSeverity, SmhLimitFlags, SMH_ACTUATORS_DATA, SMH_HIL_STATE_DATA};
use smh_dialect::MessageData;
use smh_firmware::link::{Encoder, Parser};
use smh_firmware::node::{
    named_value_int_msg, status_text_msg, ActuatorOutput, GeoOrigin, Node, COMP_ID,
};
use smh_firmware::outputs::{pulses_us, safe_pulses_us, OutputParams};
use smh_firmware::params::Settings;
use smh_firmware::storage::{crc32, RecordKind, Storage, StorageError, MAX_RECORD_LEN};
use smh_firmware::VehicleState;

/// System id of the vehicle.
pub const SYSID: u8 = 1;
/// Lockstep tick period [us] (the simulator's 100 Hz).
pub const TICK_US: u64 = 10_000;
/// The node's parser index for the MAVLink serial link.
pub const LINK_SERIAL: usize = 0;
/// The node's parser index for the telemetry link, on a board that has one.
pub const LINK_TELEMETRY: usize = 1;
/// SysTick ticks (10 ms) without a lockstep tick, once HIL has started, before the outputs go
/// to the safe state.
pub const HIL_TIMEOUT_TICKS: u32 = 50;
/// Lockstep ticks between two reports of the figures.
pub const REPORT_EVERY: u32 = 100;
/// Lockstep ticks between two checks of the records for changes (1 s).
pub const SAVE_EVERY: u32 = 100;
/// Outgoing frame queue of the node [frames]: the loop drains it every tick, so a few
/// ticks' worth (a parameter listing sends 8 per tick) is plenty; 16 x 284 B.
pub const QUEUE_FRAMES: usize = 16;
pub type BoardNode = Node<QUEUE_FRAMES>;

/// What one board provides. The link is the MAVLink serial port (the HIL link under QEMU).
pub trait Board {
    /// A received byte, if one is waiting (never blocks).
    fn read(&mut self) -> Option<u8>;
    /// Sends `bytes` (may wait for the transmitter).
    fn write_all(&mut self, bytes: &[u8]);
    /// Puts these pulse widths [us] on the four outputs (0: no pulse), at `rate_hz`.
    fn set_pulses(&mut self, pulses: [u16; 4], rate_hz: u16);
    /// A second MAVLink link (a telemetry radio), the node's link [`LINK_TELEMETRY`].
    fn has_telemetry(&self) -> bool {
        false
    }
    /// A byte received on the telemetry link, if one is waiting.
    fn read_telemetry(&mut self) -> Option<u8> {
        None
    }
    /// Sends `bytes` on the telemetry link.
    fn write_telemetry(&mut self, _bytes: &[u8]) {}
    /// The pulse widths the output hardware holds now, read back from its registers, for the
    /// figures (`PWM1`..`PWM4`); `None` on a board without outputs.
    fn read_back_pulses(&self) -> Option<[u16; 4]> {
        None
    }
    /// Where the records live.
    fn storage(&mut self) -> &mut dyn Storage;
    /// Board-specific reports once the node exists (a sensor probe's result, the clock
    /// source), sent as STATUSTEXT or NAMED_VALUE_INT through the node.
    fn boot_report(&mut self, _node: &mut BoardNode) {}
}

/// A storage that keeps nothing (a board without non-volatile memory).
pub struct NoStorage;

impl Storage for NoStorage {
    fn load(&mut self, _: RecordKind, _: &mut [u8]) -> Result<Option<usize>, StorageError> {
        Ok(None)
    }
    fn save(&mut self, _: RecordKind, _: &[u8]) -> Result<(), StorageError> {
        Ok(())
    }
}

/// What the outputs do in the safe state besides centring the masses.
#[allow(dead_code)]
#[derive(Clone, Copy, PartialEq, Eq)]
enum SafeThrust {
    /// Rotors off.
    Cut,
    /// Hover thrust `m g`, masses centred: the vehicle stays level (HIL reply only).
    Hover,
}
const SAFE_THRUST: SafeThrust = SafeThrust::Cut;

/// Time [ms] of the lockstep tick in progress (`NO_TICK` between ticks): a panic during a
/// tick still answers it.
static TICK_IN_PROGRESS_MS: AtomicU32 = AtomicU32::new(NO_TICK);
const NO_TICK: u32 = u32::MAX;
/// The node's next sequence number, kept for the panic handler.
static NEXT_SEQ: AtomicU8 = AtomicU8::new(0);
/// The safe pulses of the current output parameters (two u16 per word), for the panic handler.
static SAFE_PULSES: [AtomicU32; 2] = [AtomicU32::new(0), AtomicU32::new(0)];
/// The node lives here (static RAM), not on the stack.
static mut NODE: core::mem::MaybeUninit<BoardNode> = core::mem::MaybeUninit::uninit();
/// One record at a time is encoded here to be compared and saved.
static mut RECORD: [u8; MAX_RECORD_LEN] = [0; MAX_RECORD_LEN];

fn remember_safe(p: [u16; 4]) {
    for (w, pair) in SAFE_PULSES.iter().zip(p.chunks(2)) {
        w.store(pair[0] as u32 | (pair[1] as u32) << 16, Ordering::Relaxed);
    }
}

fn remembered_safe() -> [u16; 4] {
    core::array::from_fn(|i| (SAFE_PULSES[i / 2].load(Ordering::Relaxed) >> (16 * (i % 2))) as u16)
}

/// Outputs to the safe state of `params`, remembered for a later panic.
fn go_safe(board: &mut impl Board, params: &OutputParams) {
    let safe = safe_pulses_us(params);
    remember_safe(safe);
    board.set_pulses(safe, params.rate_hz);
}

/// Builds the node into its static slot, in place (`Node::init_in`: no copy of the node on
/// the stack). Not inlined: whatever the construction keeps on the stack is freed when this
/// returns (in `run`, which never returns, it would stay).
#[inline(never)]
fn init_node(slot: &'static mut core::mem::MaybeUninit<BoardNode>) -> &'static mut BoardNode {
    BoardNode::init_in(slot, SYSID, GeoOrigin::default(), Settings::default())
}

/// What the node does with received bytes (parsing, every message handler) runs in this
/// frame, freed on return; inlined, it would stay on `run`'s for good. Likewise [`node_tick`].
#[inline(never)]
fn receive(node: &mut BoardNode, link: usize, bytes: &[u8], now_us: u64) {
    node.receive_stream(link, bytes, now_us);
}

/// The estimator back to its boot state after the bench: out of line, as [`receive`] (its
/// reset builds part of the estimator, a 2.5 KB history, on the stack first).
#[inline(never)]
fn reset_estimator(node: &mut BoardNode) {
    node.estimator_mut().reset();
}

/// One node tick: on the simulator's truth (`state`) or on the estimator.
#[inline(never)]
fn node_tick(node: &mut BoardNode, t: u64, state: Option<&VehicleState>) -> ActuatorOutput {
    match state {
        Some(s) => node.tick(t, s),
        None => node.tick_estimated(t, None),
    }
}

/// MAVLink FTP over a root with nothing in it: the board has no file system, and a client's
/// listing ends at once instead of timing out.
#[inline(never)]
fn serve_ftp(node: &mut BoardNode) {
    node.serve_ftp(&mut smh_firmware::ftp::NoFiles);
}

/// Drains the node's queue onto the link, and a copy signed for it onto the telemetry link.
fn flush(board: &mut impl Board, node: &mut BoardNode, tx: &mut [u8]) {
    // Room for the frames of `tx` with a 13-byte signature each.
    let mut telemetry = [0u8; 420];
    while node.has_output() {
        let k = node.transmit(tx);
        if k == 0 {
            break;
        }
        board.write_all(&tx[..k]);
        if board.has_telemetry() {
            let m = node.reseal(LINK_TELEMETRY, &tx[..k], &mut telemetry);
            board.write_telemetry(&telemetry[..m]);
        }
    }
    NEXT_SEQ.store(node.next_sequence(), Ordering::Relaxed);
}

/// The pulses the output hardware holds, read back, as `PWM1`..`PWM4` (boards with outputs).
fn report_pulses(board: &mut impl Board, node: &mut BoardNode) {
    if let Some(p) = board.read_back_pulses() {
        for (name, v) in [b"PWM1", b"PWM2", b"PWM3", b"PWM4"].iter().zip(p) {
            node.send_named_value_int(&name[..], v as u64);
        }
    }
}

/// A sealed record's own CRC32 (its last four bytes), which covers everything before it. (The
/// CRC32 of a whole sealed record is the same for every record: CRC-32's residue.)
fn record_crc(record: &[u8]) -> u32 {
    let n = record.len();
    match record.get(n.saturating_sub(4)..) {
        Some(&[a, b, c, d]) => u32::from_le_bytes([a, b, c, d]),
        _ => crc32(record),
    }
}

/// The records' checksums as last loaded or saved, so only changes are written.
struct Records {
    crc: [Option<u32>; 3],
    /// Records written, and saves that failed (reported as `REC_SAVES`, `REC_ERRS`).
    saves: u32,
    errors: u32,
}

impl Records {
    /// Loads every stored record into the node; remembers what the node holds afterwards.
    #[inline(never)]
    fn load(board: &mut impl Board, node: &mut BoardNode, buf: &mut [u8]) -> Records {
        let mut r = Records {
            crc: [None; 3],
            saves: 0,
            errors: 0,
        };
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            match board.storage().load(kind, buf) {
                Ok(Some(n)) => {
                    // A bad record is reported by the node (STATUSTEXT) and changes nothing.
                    let _ = node.load_record(kind, &buf[..n]);
                }
                Ok(None) => {}
                Err(e) => node.report_storage_error(kind, e),
            }
            r.crc[i] = node
                .save_record(kind, buf)
                .ok()
                .map(|n| record_crc(&buf[..n]));
        }
        r
    }

    /// Saves the records whose bytes changed; a failed save is reported and retried later.
    #[inline(never)]
    fn save_changed(&mut self, board: &mut impl Board, node: &mut BoardNode, buf: &mut [u8]) {
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            let Ok(n) = node.save_record(kind, buf) else {
                continue;
            };
            let crc = record_crc(&buf[..n]);
            if self.crc[i] == Some(crc) {
                continue;
            }
            match board.storage().save(kind, &buf[..n]) {
                Ok(()) => {
                    self.crc[i] = Some(crc);
                    self.saves = self.saves.wrapping_add(1);
                }
                Err(e) => {
                    self.errors = self.errors.wrapping_add(1);
                    node.report_storage_error(kind, e);
                }
            }
        }
    }
}

/// Boots the node (benches, records, the board's report) and runs the lockstep loop forever.
/// Call with the core clock running ([`clock::start`]) and the stack painted
/// ([`figures::paint_stack`], first thing in `main`).
pub fn run(board: &mut impl Board) -> ! {
    go_safe(board, &OutputParams::default());
    let cal = Calibration::measure();
    let ctl = figures::bench_controller(&cal);
    let (libm_sc, trig_sc) = figures::bench_sin_cos(&cal);
    let sig = figures::bench_signing(&cal);

    // SAFETY: `run` runs once and never returns: this is the only reference to NODE.
    let node: &'static mut BoardNode = unsafe { init_node(&mut *core::ptr::addr_of_mut!(NODE)) };
    let boot_stack = stack_high_water().0;
    let (est_mean, est_max) = figures::bench_estimator(node.estimator_mut(), &cal);
    reset_estimator(node);
    let mut tx = [0u8; 300];
    // The boot figures, once (the host may not be listening yet on a real board).
    send_figures(
        board,
        node,
        &mut tx,
        &[
            (&b"CTL_INS"[..], ctl.0),
            (b"CTL_MAX", ctl.1),
            (b"IPC_Q10", cal.ins_per_cycle_q10),
            (b"CAL_CYC", cal.cycles),
            (b"LIBM_SC", libm_sc),
            (b"TRIG_SC", trig_sc),
            (b"SIG_VFY9", sig[0]),
            (b"SIG_SGN9", sig[1]),
            (b"SIG_VFY255", sig[2]),
            (b"SIG_SGN255", sig[3]),
            (b"STACK_BOOT", boot_stack as u64),
            (b"EST_INS", est_mean),
            (b"EST_MAX", est_max),
        ],
    );
    // SAFETY: `run` runs once; RECORD is used by this loop only.
    let record: &'static mut [u8; MAX_RECORD_LEN] =
        unsafe { &mut *core::ptr::addr_of_mut!(RECORD) };
    let mut records = Records::load(board, node, record);
    go_safe(board, &node.settings().outputs);
    board.boot_report(node);
    report_pulses(board, node);
    flush(board, node, &mut tx);

    let mut ls = Lockstep::new();
    loop {
        let next = if ls.last_hil_systick.is_some() {
            ls.now_us + TICK_US
        } else {
            0
        };
        poll_links(board, node, next);
        serve_ftp(node);
        // A lockstep tick: SMH_HIL_STATE (the truth) or the IMU sample that ends the tick
        // (HIL_SENSOR stamped on a tick boundary: the estimator flies).
        let tick = match node.take_hil_state() {
            Some((t, state)) => Some((t, Some(state))),
            None => node.take_hil_sensor_tick().map(|t| (t, None)),
        };
        if let Some((t, state)) = tick {
            ls.tick(board, node, t, state.as_ref(), &cal);
            #[cfg(feature = "panic-test")]
            if ls.hil_ticks == 300 {
                panic!("panic-test");
            }
            // Disarmed only: a flash sector erase (a compaction) stalls the core for 1-2 s.
            if ls.hil_ticks.is_multiple_of(SAVE_EVERY) && !node.flight().armed() {
                records.save_changed(board, node, record);
            }
            if ls.hil_ticks.is_multiple_of(REPORT_EVERY) {
                ls.report(board, node, &mut tx, &cal, ctl, &records);
            }
            // The reply goes last: the host reads everything of this tick before it.
            node.queue_hil_reply();
            TICK_IN_PROGRESS_MS.store(NO_TICK, Ordering::Relaxed);
        }
        flush(board, node, &mut tx);
        ls.check_timeout(board, node, &mut tx);
    }
}

/// Hands the bytes waiting on the links to the node at `now_us`, the telemetry link's first.
fn poll_links(board: &mut impl Board, node: &mut BoardNode, now_us: u64) {
    let mut rx = [0u8; 64];
    let mut n = 0;
    while n < rx.len() {
        match board.read() {
            Some(b) => {
                rx[n] = b;
                n += 1;
            }
            None => break,
        }
    }
    let mut m = 0;
    let mut telemetry = [0u8; 64];
    while m < telemetry.len() {
        match board.read_telemetry() {
            Some(b) => {
                telemetry[m] = b;
                m += 1;
            }
            None => break,
        }
    }
    if m > 0 {
        receive(node, LINK_TELEMETRY, &telemetry[..m], now_us);
    }
    if n > 0 {
        // Bytes between two lockstep ticks belong to the next tick, as in the SITL loop
        // (which hands datagrams to the node at the time of the tick that follows).
        receive(node, LINK_SERIAL, &rx[..n], now_us);
    }
}

/// Sends each `(name, value)` as NAMED_VALUE_INT, flushing after each.
fn send_figures(
    board: &mut impl Board,
    node: &mut BoardNode,
    tx: &mut [u8],
    figures: &[(&[u8], u64)],
) {
    for &(name, v) in figures {
        node.send_named_value_int(name, v);
        flush(board, node, tx);
    }
}

/// The lockstep loop's clock, tick count, link watchdog and node instruction counts.
struct Lockstep {
    now_us: u64,
    hil_ticks: u32,
    /// SysTick count at the last lockstep tick; `None` until HIL starts.
    last_hil_systick: Option<u32>,
    timed_out: bool,
    node_sum: u64,
    node_max: u64,
}

impl Lockstep {
    fn new() -> Lockstep {
        Lockstep {
            now_us: 0,
            hil_ticks: 0,
            last_hil_systick: None,
            timed_out: false,
            node_sum: 0,
            node_max: 0,
        }
    }

    /// One node tick at `t` (on the truth `state`, or on the estimator), its command to the
    /// outputs, its instruction count.
    fn tick(
        &mut self,
        board: &mut impl Board,
        node: &mut BoardNode,
        t: u64,
        state: Option<&VehicleState>,
        cal: &Calibration,
    ) {
        self.now_us = t;
        TICK_IN_PROGRESS_MS.store((t / 1000) as u32, Ordering::Relaxed);
        let c0 = clock::cycles();
        let out = node_tick(node, t, state);
        let dc = clock::cycles() - c0;
        let params = node.settings().outputs;
        remember_safe(safe_pulses_us(&params));
        board.set_pulses(
            pulses_us(&out, node.flight().armed(), &params),
            params.rate_hz,
        );
        let ins = cal.instructions(dc);
        self.node_sum += ins;
        self.node_max = self.node_max.max(ins);
        self.hil_ticks += 1;
        self.last_hil_systick = Some(clock::systicks());
        self.timed_out = false;
    }

    /// The periodic figures (`ctl`: the controller bench's mean and max), then the pulses.
    fn report(
        &self,
        board: &mut impl Board,
        node: &mut BoardNode,
        tx: &mut [u8],
        cal: &Calibration,
        ctl: (u64, u64),
        records: &Records,
    ) {
        let (hw, size) = stack_high_water();
        send_figures(
            board,
            node,
            tx,
            &[
                (&b"CTL_INS"[..], ctl.0),
                (b"CTL_MAX", ctl.1),
                (b"NODE_INS", self.node_sum / self.hil_ticks as u64),
                (b"NODE_MAX", self.node_max),
                (b"STACK_HW", hw as u64),
                (b"STACK_SZ", size as u64),
                (b"IPC_Q10", cal.ins_per_cycle_q10),
                (b"CAL_CYC", cal.cycles),
                (b"SYSTICKS", clock::systicks() as u64),
                (b"REC_SAVES", records.saves as u64),
                (b"REC_ERRS", records.errors as u64),
            ],
        );
        report_pulses(board, node);
        flush(board, node, tx);
    }

    /// Once HIL has started, outputs safe (and said so) when it goes silent for
    /// [`HIL_TIMEOUT_TICKS`].
    fn check_timeout(&mut self, board: &mut impl Board, node: &mut BoardNode, tx: &mut [u8]) {
        if let Some(seen) = self.last_hil_systick {
            let silent = clock::systicks().wrapping_sub(seen);
            if !self.timed_out && silent > HIL_TIMEOUT_TICKS {
                self.timed_out = true;
                go_safe(board, &node.settings().outputs);
                node.send_status_text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    b"HIL state lost: outputs safe",
                );
                report_pulses(board, node);
                flush(board, node, tx);
            }
        }
    }
}

/// Writes `msg` on the panic path's encoder (continuing the node's sequence).
fn send<M: MessageData>(board: &mut impl Board, enc: &mut Encoder, msg: &M) {
    let mut buf = [0u8; smh_firmware::link::encoder::MAX_ENCODED_LEN];
    if let Some(n) = enc.encode(msg, &mut buf) {
        board.write_all(&buf[..n]);
    }
}

fn status(board: &mut impl Board, enc: &mut Encoder, parts: &[&[u8]]) {
    let mut text = [0u8; 50];
    let mut k = 0;
    for &b in parts.iter().flat_map(|p| p.iter()) {
        if k < text.len() {
            text[k] = b;
            k += 1;
        }
    }
    let msg = status_text_msg(MavSeverity::MAV_SEVERITY_EMERGENCY, &text[..k]);
    send(board, enc, &msg);
}

/// Decimal digits of `v`.
pub fn digits(mut v: u32, buf: &mut [u8; 10]) -> &[u8] {
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 || i == 0 {
            return &buf[i..];
        }
    }
}

/// The panic path, for a board's `#[panic_handler]` (with a `board` it took over from the
/// stopped main loop): safe outputs first, then a STATUSTEXT `PANIC file:line`; then it keeps
/// answering the simulator's states with the safe command (so a HIL run sees it and stops
/// cleanly) and repeats the report every 100 states. No formatting machinery is involved
/// (`PanicInfo`'s message is not printed: it would link core::fmt).
pub fn on_panic(board: &mut impl Board, info: &PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    let mut line = [0u8; 10];
    let (file, line) = match info.location() {
        Some(l) => (l.file().as_bytes(), digits(l.line(), &mut line)),
        None => (&b"?"[..], &b"?"[..]),
    };
    let file = &file[file.len().saturating_sub(30)..];
    on_fault(board, &[b"PANIC ", file, b":", line])
}

/// [`on_panic`] for a fault that has no `PanicInfo` (a HardFault): `what` names it.
pub fn on_fault(board: &mut impl Board, what: &[&[u8]]) -> ! {
    cortex_m::interrupt::disable();
    board.set_pulses(remembered_safe(), 0);
    let mut enc = Encoder::new(SYSID, COMP_ID);
    enc.seq = NEXT_SEQ.load(Ordering::Relaxed);
    status(board, &mut enc, what);
    // What the output hardware holds now, read back (boards with outputs).
    if let Some(p) = board.read_back_pulses() {
        for (name, v) in [b"PWM1", b"PWM2", b"PWM3", b"PWM4"].iter().zip(p) {
            send(
                board,
                &mut enc,
                &named_value_int_msg(0, &name[..], v as u64),
            );
        }
    }
    let mut limits = SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY;
    let motors_on = SAFE_THRUST == SafeThrust::Hover;
    if !motors_on {
        limits |= SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF;
    }
    let thrust = if motors_on {
        smh_firmware::Command::safe(&smh_firmware::Params::<f32>::paper()).thrust
    } else {
        0.0
    };
    let reply = |ms: u32| SMH_ACTUATORS_DATA {
        time_boot_ms: ms,
        t1_cmd: thrust,
        t1: thrust,
        limits,
        ..Default::default()
    };
    // The tick that panicked gets its answer too.
    let pending = TICK_IN_PROGRESS_MS.load(Ordering::Relaxed);
    if pending != NO_TICK {
        send(board, &mut enc, &reply(pending));
    }
    let mut parser = Parser::new();
    let mut answered = 0u32;
    loop {
        let Some(b) = board.read() else { continue };
        let mut time_ms = None;
        parser.push(b, |f| {
            if let Some(s) = f.decode::<SMH_HIL_STATE_DATA>() {
                time_ms = Some((s.time_usec / 1000) as u32);
            }
        });
        if let Some(ms) = time_ms {
            if answered.is_multiple_of(100) {
                status(board, &mut enc, what);
            }
            answered = answered.wrapping_add(1);
            send(board, &mut enc, &reply(ms));
        }
    }
}
