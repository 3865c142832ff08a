//! The SMH flight controller on a Cortex-M4F (QEMU `mps2-an386`).
//!
//! The board layer only moves bytes and time: UART0 carries MAVLink to and from the
//! `smh-firmware` node (the same node and controller SITL links in); SysTick at 100 Hz is
//! the board's clock. In hardware-in-the-loop the simulator is the time base: each
//! SMH_HIL_STATE from the host triggers one lockstep [`Node::tick`] at the time it carries,
//! answered with SMH_ACTUATORS. SysTick then watches that link: no state for
//! [`HIL_TIMEOUT_TICKS`] puts the outputs in the safe state.
//!
//! Figures (NAMED_VALUE_INT on the link, every [`REPORT_EVERY`] lockstep ticks): guest
//! instructions per controller tick (a boot-time bench on the helix) and per node tick (in
//! flight, mean and max), and the stack high-water mark (the stack is painted at boot).
//! Instruction counts are exact under `qemu -icount shift=0` (1 instruction = 1 ns of virtual
//! time), calibrated at boot against a loop of known length; without icount they are
//! meaningless.
#![no_std]
#![no_main]

mod uart;

use core::panic::PanicInfo;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{entry, exception};
use nalgebra::Vector3;
use smh_dialect::smh::{
    MavSeverity, SmhLimitFlags, NAMED_VALUE_INT_DATA, SMH_ACTUATORS_DATA, SMH_HIL_STATE_DATA,
    STATUSTEXT_DATA,
};
use smh_dialect::MessageData;
use smh_firmware::link::{Encoder, Parser};
use smh_firmware::node::{ActuatorOutput, GeoOrigin, Node, COMP_ID};
use smh_firmware::params::Settings;
use smh_firmware::trajectory::Helix;
use smh_firmware::{Command, Controller, ControllerConfig, Gains, Params, VehicleState, YawMode};
use uart::{Uart, UART0_BASE};

/// Core clock of the mps2-an386 (SysTick counts it).
const CORE_HZ: u32 = 25_000_000;
const TICK_HZ: u32 = 100;
const SYSTICK_RELOAD: u32 = CORE_HZ / TICK_HZ - 1;
const BAUD: u32 = 115_200;
/// Lockstep tick period [us] (the simulator's 100 Hz).
const TICK_US: u64 = 1_000_000 / TICK_HZ as u64;
const SYSID: u8 = 1;
/// The node's parser index for the UART.
const LINK_UART: usize = 0;
/// SysTick ticks (10 ms) without SMH_HIL_STATE, once HIL has started, before the outputs go
/// to the safe state.
const HIL_TIMEOUT_TICKS: u32 = 50;
/// Lockstep ticks between two reports of the figures.
const REPORT_EVERY: u32 = 100;
/// Controller ticks of the boot-time bench.
const BENCH_TICKS: u32 = 200;
/// Outgoing frame queue of the node [frames]: the loop drains it every tick, so a few
/// ticks' worth (a parameter listing sends 8 per tick) is plenty; 16 x 284 B.
const QUEUE_FRAMES: usize = 16;
type BoardNode = Node<QUEUE_FRAMES>;
/// Stack paint pattern.
const PAINT: u32 = 0xC0FF_EE55;

/// What the outputs do in the safe state (panic, HIL link lost).
#[allow(dead_code)]
#[derive(Clone, Copy, PartialEq, Eq)]
enum SafeThrust {
    /// Rotor off.
    Cut,
    /// Hover thrust `m g`, masses centred: the vehicle stays level.
    Hover,
}
/// The safe state: masses centred, and this thrust.
const SAFE_THRUST: SafeThrust = SafeThrust::Cut;

static SYSTICKS: AtomicU32 = AtomicU32::new(0);
/// Time [ms] of the lockstep tick in progress (`NO_TICK` between ticks): a panic during a
/// tick still answers it.
static TICK_IN_PROGRESS_MS: AtomicU32 = AtomicU32::new(NO_TICK);
const NO_TICK: u32 = u32::MAX;
/// The node lives here (static RAM), not on the stack.
static mut NODE: core::mem::MaybeUninit<BoardNode> = core::mem::MaybeUninit::uninit();

#[exception]
fn SysTick() {
    SYSTICKS.fetch_add(1, Ordering::Relaxed);
}

/// Core clock cycles since boot (SysTick wraps counted), for cost measurement.
fn cycles() -> u64 {
    loop {
        let t0 = SYSTICKS.load(Ordering::Relaxed);
        let v = cortex_m::peripheral::SYST::get_current();
        let t1 = SYSTICKS.load(Ordering::Relaxed);
        if t0 == t1 {
            return t0 as u64 * (SYSTICK_RELOAD as u64 + 1) + (SYSTICK_RELOAD - v) as u64;
        }
    }
}

/// Runs `n` iterations of a two-instruction loop: a known instruction count.
fn known_loop(n: u32) {
    // SAFETY: register-only loop, no memory access.
    unsafe {
        core::arch::asm!("2:", "subs {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
}

/// Guest instructions per SysTick cycle, in 1/1024 (calibrated once at boot).
struct Calibration {
    ins_per_cycle_q10: u64,
    cycles: u64,
}

impl Calibration {
    fn measure() -> Self {
        const N: u32 = 2_000_000;
        let c0 = cycles();
        known_loop(N);
        let dc = (cycles() - c0).max(1);
        Calibration {
            ins_per_cycle_q10: (2 * N as u64 * 1024) / dc,
            cycles: dc,
        }
    }
    fn instructions(&self, cycles: u64) -> u64 {
        (cycles * self.ins_per_cycle_q10) >> 10
    }
}

extern "C" {
    static mut _stack_end: u32;
    static _stack_start: u32;
}

/// Paints the free stack (from the end of .bss/.uninit up to just below the current stack
/// pointer) with [`PAINT`].
fn paint_stack() {
    let sp = cortex_m::register::msp::read() as usize;
    // SAFETY: the words between `_stack_end` and 64 bytes below the live stack pointer are
    // unused stack; nothing else refers to them.
    unsafe {
        let mut p = core::ptr::addr_of_mut!(_stack_end);
        while (p as usize) < sp - 64 {
            core::ptr::write_volatile(p, PAINT);
            p = p.add(1);
        }
    }
}

/// Bytes of stack ever used (top of RAM down to the deepest word not holding [`PAINT`]), and
/// the size of the stack region.
fn stack_high_water() -> (u32, u32) {
    // SAFETY: reads of the stack region painted at boot.
    unsafe {
        let end = core::ptr::addr_of_mut!(_stack_end) as *const u32;
        let start = core::ptr::addr_of!(_stack_start) as usize;
        let mut p = end;
        while (p as usize) < start && core::ptr::read_volatile(p) == PAINT {
            p = p.add(1);
        }
        ((start - p as usize) as u32, (start - end as usize) as u32)
    }
}

/// The board's outputs. QEMU has no actuators: in HIL the outputs are the SMH_ACTUATORS
/// reply; a real board would write its PWM/servo registers here.
fn apply_outputs(_out: &ActuatorOutput) {}

fn safe_command() -> Command {
    let mut c = Command::safe(&Params::<f32>::paper());
    if SAFE_THRUST == SafeThrust::Cut {
        c.thrust = 0.0;
    }
    c
}

fn send<M: MessageData>(uart: &mut Uart, enc: &mut Encoder, msg: &M) {
    let mut buf = [0u8; smh_firmware::link::encoder::MAX_ENCODED_LEN];
    if let Some(n) = enc.encode(msg, &mut buf) {
        uart.write_all(&buf[..n]);
    }
}

fn named(uart: &mut Uart, enc: &mut Encoder, time_ms: u32, name: &[u8], value: u64) {
    let mut n = [0u8; 10];
    let k = name.len().min(10);
    n[..k].copy_from_slice(&name[..k]);
    let msg = NAMED_VALUE_INT_DATA {
        time_boot_ms: time_ms,
        name: n.into(),
        value: value.min(i32::MAX as u64) as i32,
    };
    send(uart, enc, &msg);
}

fn status(uart: &mut Uart, enc: &mut Encoder, severity: MavSeverity, parts: &[&[u8]]) {
    let mut text = [0u8; 50];
    let mut k = 0;
    for p in parts {
        for &b in p.iter() {
            if k < text.len() {
                text[k] = b;
                k += 1;
            }
        }
    }
    let msg = STATUSTEXT_DATA {
        severity,
        text: text.into(),
        id: 0,
        chunk_seq: 0,
    };
    send(uart, enc, &msg);
}

/// Mean and max guest instructions of the controller alone, over [`BENCH_TICKS`] ticks on
/// scenario B's helix with the vehicle off the reference, tilted and turning (so every term
/// of the law works).
fn bench_controller(cal: &Calibration) -> (u64, u64) {
    let mut c = Controller::new(ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given));
    let helix = Helix::scenario_b(Vector3::zeros());
    let (mut sum, mut max) = (0u64, 0u64);
    for k in 0..BENCH_TICKS {
        let r = helix.sample(k as u64 * 10_000);
        let mut s = VehicleState::at_rest(r.pos + Vector3::new(0.05, -0.03, 0.02), r.yaw + 0.01);
        s.vel = r.vel;
        // Tilted and turning, as in flight (level attitudes take libm's trivial paths).
        let kf = k as f32;
        s.eta.x = 0.02 + 0.0003 * kf;
        s.eta.y = -0.03 + 0.0002 * kf;
        s.eta_dot = Vector3::new(0.01, -0.02, 0.005);
        let c0 = cycles();
        let out = c.tick(&s, &r);
        let dc = cycles() - c0;
        core::hint::black_box(out);
        let ins = cal.instructions(dc);
        sum += ins;
        max = max.max(ins);
    }
    (sum / BENCH_TICKS as u64, max)
}

/// Guest instructions of the estimator's work in one 10 ms tick, mean and max over
/// [`BENCH_TICKS`] ticks after alignment: the tick's five 500 Hz IMU samples pushed
/// (integrated), one motion-capture fix (position and yaw, 8 ms old) pushed, and the update
/// (covariance predict, the delayed fusion with its re-propagation). Turning and tilting, as in
/// flight. The node's estimator is used (no second one in RAM) and reset afterwards.
#[inline(never)]
fn bench_estimator(est: &mut smh_firmware::estimator::Estimator, cal: &Calibration) -> (u64, u64) {
    use smh_firmware::estimator::{ImuSample, PositionFix, YawFix};
    let (mut sum, mut max) = (0u64, 0u64);
    let g = 9.80665f32;
    // 1 s at rest to align, then the measured ticks.
    let align = 100u32;
    for k in 0..align + BENCH_TICKS {
        let kf = k as f32;
        let moving = k >= align;
        let c0 = cycles();
        for i in 1..=5u64 {
            let t = k as u64 * 10_000 + i * 2_000;
            let w = if moving { 0.05 + 0.001 * kf } else { 0.0 };
            let s = ImuSample {
                t_us: t,
                gyro: Vector3::new(w, -0.5 * w, 0.2 * w),
                accel: Vector3::new(0.01 * w, -0.02 * w, g + 0.001 * (i as f32)),
            };
            core::hint::black_box(est.push_imu(&s));
        }
        let t_fix = (k as u64 * 10_000 + 10_000).saturating_sub(8_000);
        let p = Vector3::new(0.001 * kf, -0.0005 * kf, 1.0);
        core::hint::black_box(est.push_position(&PositionFix {
            t_us: t_fix,
            pos: p,
            sigma: Vector3::repeat(0.001),
        }));
        core::hint::black_box(est.push_yaw(&YawFix {
            t_us: t_fix,
            psi: 0.3,
            sigma: 0.01,
        }));
        est.update(k as u64 * 10_000 + 10_000);
        let dc = cycles() - c0;
        if moving {
            let ins = cal.instructions(dc);
            sum += ins;
            max = max.max(ins);
        }
    }
    core::hint::black_box(est.estimate());
    (sum / BENCH_TICKS as u64, max)
}

/// Mean guest instructions of one `sin_cos` over 100 angles in [-0.5, 0.5) rad (attitudes in
/// flight): `libm`'s (through nalgebra; its f32 kernels compute in f64, soft-float on this
/// FPU) and the core's f32 [`smh_firmware::trig::sin_cos`], which the controller uses.
fn bench_sin_cos(cal: &Calibration) -> (u64, u64) {
    use nalgebra::ComplexField;
    let x = |k: u32| core::hint::black_box(k as f32 * 0.01 - 0.5);
    let c0 = cycles();
    for k in 0..100u32 {
        core::hint::black_box(ComplexField::sin_cos(x(k)));
    }
    let c1 = cycles();
    for k in 0..100u32 {
        core::hint::black_box(smh_firmware::trig::sin_cos(x(k)));
    }
    let c2 = cycles();
    (
        cal.instructions(c1 - c0) / 100,
        cal.instructions(c2 - c1) / 100,
    )
}

/// Mean guest instructions to verify one signed frame and to sign one, each over 50 frames:
/// a HEARTBEAT (9-byte payload, 2 SHA-256 blocks with the key) and a 255-byte payload
/// (6 blocks). Returns (verify HB, sign HB, verify 255, sign 255).
fn bench_signing(cal: &Calibration) -> [u64; 4] {
    use smh_firmware::link::{Parser, SecretKey, Signing};
    let mut out = [0u64; 4];
    let key = SecretKey::new([0x5a; 32]);
    for (i, payload_len) in [9usize, 255].into_iter().enumerate() {
        let mut signer = Signing::new();
        signer.set_key(Some(key), 1);
        let mut enc = Encoder::new(SYSID, COMP_ID);
        enc.signed = true;
        let payload = [0xA5u8; 255];
        let mut frames = [[0u8; 280]; 2];
        let mut lens = [0usize; 2];
        // Sign 50 frames (alternating buffers), then verify the last two 25 times each.
        let c0 = cycles();
        for k in 0..50 {
            let f = &mut frames[k % 2];
            let n = enc
                .encode_payload(0, 50, &payload[..payload_len], f)
                .unwrap_or(0);
            lens[k % 2] = signer.sign_in_place(f, n, 0).unwrap_or(0);
        }
        let c1 = cycles();
        let mut parsed = [None, None];
        for (j, f) in frames.iter().enumerate() {
            let mut p = Parser::new();
            // Id 0 with CRC_EXTRA 50 parses as a HEARTBEAT (any length).
            p.parse_datagram(&f[..lens[j]], |fr| parsed[j] = Some(fr.clone()));
        }
        let mut verifier = Signing::new();
        verifier.set_key(Some(key), 0);
        let c2 = cycles();
        for k in 0..50 {
            if let Some(f) = &parsed[k % 2] {
                core::hint::black_box(verifier.admit(f).is_ok());
            }
        }
        let c3 = cycles();
        out[2 * i] = cal.instructions(c3 - c2) / 50;
        out[2 * i + 1] = cal.instructions(c1 - c0) / 50;
    }
    out
}

/// Builds the node into its static slot. Not inlined: the value is built on the stack and
/// copied (about 23 KB), and in `main`, which never returns, that temporary would hold its
/// stack for good; here it is freed when the call returns.
#[inline(never)]
fn init_node(slot: &'static mut core::mem::MaybeUninit<BoardNode>) -> &'static mut BoardNode {
    slot.write(BoardNode::with_queue(
        SYSID,
        GeoOrigin::default(),
        Settings::default(),
    ))
}

#[entry]
fn main() -> ! {
    paint_stack();
    let mut cp = cortex_m::Peripherals::take().expect("first take");
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(SYSTICK_RELOAD);
    cp.SYST.clear_current();
    cp.SYST.enable_interrupt();
    cp.SYST.enable_counter();
    // VAL reads 0 until the counter has loaded the reload value.
    while cortex_m::peripheral::SYST::get_current() == 0 {}

    // SAFETY: UART0 is driven by this loop only (the panic handler takes over after it stops).
    let mut uart = unsafe { Uart::new(UART0_BASE) };
    uart.init(CORE_HZ, BAUD);
    let mut enc = Encoder::new(SYSID, COMP_ID);

    let cal = Calibration::measure();
    let (ctl_mean, ctl_max) = bench_controller(&cal);

    // The boot figures, once (the host may not be listening yet on a real board).
    named(&mut uart, &mut enc, 0, b"CTL_INS", ctl_mean);
    named(&mut uart, &mut enc, 0, b"CTL_MAX", ctl_max);
    named(&mut uart, &mut enc, 0, b"IPC_Q10", cal.ins_per_cycle_q10);
    named(&mut uart, &mut enc, 0, b"CAL_CYC", cal.cycles);
    let (libm_sc, trig_sc) = bench_sin_cos(&cal);
    named(&mut uart, &mut enc, 0, b"LIBM_SC", libm_sc);
    named(&mut uart, &mut enc, 0, b"TRIG_SC", trig_sc);
    let sig = bench_signing(&cal);
    named(&mut uart, &mut enc, 0, b"SIG_VFY9", sig[0]);
    named(&mut uart, &mut enc, 0, b"SIG_SGN9", sig[1]);
    named(&mut uart, &mut enc, 0, b"SIG_VFY255", sig[2]);
    named(&mut uart, &mut enc, 0, b"SIG_SGN255", sig[3]);

    // SAFETY: `main` runs once and never returns: this is the only reference to NODE.
    let node: &'static mut BoardNode = unsafe { init_node(&mut *core::ptr::addr_of_mut!(NODE)) };
    named(
        &mut uart,
        &mut enc,
        0,
        b"STACK_BOOT",
        stack_high_water().0 as u64,
    );
    let (est_mean, est_max) = bench_estimator(node.estimator_mut(), &cal);
    node.estimator_mut().reset();
    named(&mut uart, &mut enc, 0, b"EST_INS", est_mean);
    named(&mut uart, &mut enc, 0, b"EST_MAX", est_max);

    let mut rx = [0u8; 64];
    let mut tx = [0u8; 300];
    let mut now_us = 0u64;
    let mut hil_ticks = 0u32;
    let mut last_hil_systick: Option<u32> = None;
    let mut timed_out = false;
    let (mut node_sum, mut node_max) = (0u64, 0u64);
    loop {
        let mut n = 0;
        while n < rx.len() {
            match uart.read() {
                Some(b) => {
                    rx[n] = b;
                    n += 1;
                }
                None => break,
            }
        }
        if n > 0 {
            // Bytes between two lockstep ticks belong to the next tick, as in the SITL loop
            // (which hands datagrams to the node at the time of the tick that follows).
            let next = if last_hil_systick.is_some() {
                now_us + TICK_US
            } else {
                0
            };
            node.receive_stream(LINK_UART, &rx[..n], next);
        }
        // A lockstep tick: SMH_HIL_STATE (the truth) or the IMU sample that ends the tick
        // (HIL_SENSOR stamped on a tick boundary: the estimator flies).
        let tick = match node.take_hil_state() {
            Some((t, state)) => Some((t, Some(state))),
            None => node.take_hil_sensor_tick().map(|t| (t, None)),
        };
        if let Some((t, state)) = tick {
            now_us = t;
            TICK_IN_PROGRESS_MS.store((t / 1000) as u32, Ordering::Relaxed);
            let c0 = cycles();
            let out = match state {
                Some(s) => node.tick(t, &s),
                None => node.tick_estimated(t, None),
            };
            let dc = cycles() - c0;
            apply_outputs(&out);
            let ins = cal.instructions(dc);
            node_sum += ins;
            node_max = node_max.max(ins);
            hil_ticks += 1;
            last_hil_systick = Some(SYSTICKS.load(Ordering::Relaxed));
            timed_out = false;
            #[cfg(feature = "panic-test")]
            if hil_ticks == 300 {
                panic!("panic-test");
            }
            if hil_ticks % REPORT_EVERY == 0 {
                let ms = (t / 1000) as u32;
                let (hw, size) = stack_high_water();
                named(&mut uart, &mut enc, ms, b"CTL_INS", ctl_mean);
                named(&mut uart, &mut enc, ms, b"CTL_MAX", ctl_max);
                named(
                    &mut uart,
                    &mut enc,
                    ms,
                    b"NODE_INS",
                    node_sum / hil_ticks as u64,
                );
                named(&mut uart, &mut enc, ms, b"NODE_MAX", node_max);
                named(&mut uart, &mut enc, ms, b"STACK_HW", hw as u64);
                named(&mut uart, &mut enc, ms, b"STACK_SZ", size as u64);
                named(&mut uart, &mut enc, ms, b"IPC_Q10", cal.ins_per_cycle_q10);
                named(&mut uart, &mut enc, ms, b"CAL_CYC", cal.cycles);
                let st = SYSTICKS.load(Ordering::Relaxed) as u64;
                named(&mut uart, &mut enc, ms, b"SYSTICKS", st);
            }
            // The reply goes last: the host reads everything of this tick before it.
            node.queue_hil_reply();
            TICK_IN_PROGRESS_MS.store(NO_TICK, Ordering::Relaxed);
        }
        while node.has_output() {
            let k = node.transmit(&mut tx);
            if k == 0 {
                break;
            }
            uart.write_all(&tx[..k]);
        }
        if let Some(seen) = last_hil_systick {
            let silent = SYSTICKS.load(Ordering::Relaxed).wrapping_sub(seen);
            if !timed_out && silent > HIL_TIMEOUT_TICKS {
                timed_out = true;
                apply_outputs(&ActuatorOutput {
                    command: safe_command(),
                    motors_on: SAFE_THRUST == SafeThrust::Hover,
                    flags: Default::default(),
                });
                status(
                    &mut uart,
                    &mut enc,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &[b"HIL state lost: outputs safe"],
                );
            }
        }
    }
}

/// A fault is handled like a panic: safe outputs, a report naming the faulting pc.
#[exception]
unsafe fn HardFault(ef: &cortex_m_rt::ExceptionFrame) -> ! {
    let mut pc = [0u8; 10];
    let pc = digits(ef.pc(), &mut pc);
    // SAFETY: the faulted code no longer runs; the handler owns UART0 from here on.
    let mut uart = unsafe { Uart::new(UART0_BASE) };
    uart.init(CORE_HZ, BAUD);
    let mut enc = Encoder::new(SYSID, COMP_ID);
    status(
        &mut uart,
        &mut enc,
        MavSeverity::MAV_SEVERITY_EMERGENCY,
        &[b"PANIC HardFault pc=", pc],
    );
    panic!("HardFault");
}

/// Decimal digits of `v`.
fn digits(mut v: u32, buf: &mut [u8; 10]) -> &[u8] {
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

/// Safe outputs first, then a STATUSTEXT naming the place; then it keeps answering the
/// simulator's states with the safe command (so a HIL run sees it and stops cleanly) and
/// repeats the report every 100 states.
#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    let cmd = safe_command();
    let motors_on = SAFE_THRUST == SafeThrust::Hover;
    apply_outputs(&ActuatorOutput {
        command: cmd,
        motors_on,
        flags: Default::default(),
    });
    // SAFETY: the main loop no longer runs; the panic handler owns UART0 from here on.
    let mut uart = unsafe { Uart::new(UART0_BASE) };
    uart.init(CORE_HZ, BAUD);
    let mut enc = Encoder::new(SYSID, COMP_ID);
    let mut line = [0u8; 10];
    let (file, line) = match info.location() {
        Some(l) => (l.file().as_bytes(), digits(l.line(), &mut line)),
        None => (&b"?"[..], &b"?"[..]),
    };
    let file = &file[file.len().saturating_sub(30)..];
    let report = |uart: &mut Uart, enc: &mut Encoder| {
        status(
            uart,
            enc,
            MavSeverity::MAV_SEVERITY_EMERGENCY,
            &[b"PANIC ", file, b":", line],
        )
    };
    report(&mut uart, &mut enc);
    let mut limits = SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY;
    if !motors_on {
        limits |= SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF;
    }
    let reply = |ms: u32| SMH_ACTUATORS_DATA {
        time_boot_ms: ms,
        t1_cmd: cmd.thrust,
        t1: cmd.thrust,
        l_x_cmd: 0.0,
        l_x: 0.0,
        l_y_cmd: 0.0,
        l_y: 0.0,
        m_psi_cmd: 0.0,
        m_psi: 0.0,
        limits,
    };
    // The tick that panicked gets its answer too.
    let pending = TICK_IN_PROGRESS_MS.load(Ordering::Relaxed);
    if pending != NO_TICK {
        send(&mut uart, &mut enc, &reply(pending));
    }
    let mut parser = Parser::new();
    let mut answered = 0u32;
    loop {
        let Some(b) = uart.read() else { continue };
        let mut time_ms = None;
        parser.push(b, |f| {
            if let Some(s) = f.decode::<SMH_HIL_STATE_DATA>() {
                time_ms = Some((s.time_usec / 1000) as u32);
            }
        });
        if let Some(ms) = time_ms {
            if answered % 100 == 0 {
                report(&mut uart, &mut enc);
            }
            answered = answered.wrapping_add(1);
            send(&mut uart, &mut enc, &reply(ms));
        }
    }
}
