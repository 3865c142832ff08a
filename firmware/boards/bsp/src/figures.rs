//! What a board measures about itself: instruction counts (calibrated against a loop of known
//! length; exact under `qemu -icount shift=0`, where 1 instruction = 1 ns of virtual time),
//! the boot benches (controller, estimator, trig, signing) and the painted stack.

use crate::clock::cycles;
use nalgebra::Vector3;
use smh_firmware::link::Encoder;
use smh_firmware::node::COMP_ID;
use smh_firmware::trajectory::Helix;
use smh_firmware::{Controller, ControllerConfig, Gains, VehicleState, YawMode};

/// Controller and estimator ticks of the boot benches.
pub const BENCH_TICKS: u32 = 200;
/// Stack paint pattern.
const PAINT: u32 = 0xC0FF_EE55;

/// Runs `n` iterations of a two-instruction loop: a known instruction count.
pub fn known_loop(n: u32) {
    // SAFETY: register-only loop, no memory access.
    unsafe {
        core::arch::asm!("2:", "subs {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
}

/// Guest instructions per SysTick cycle, in 1/1024 (calibrated once at boot).
pub struct Calibration {
    pub ins_per_cycle_q10: u64,
    pub cycles: u64,
}

impl Calibration {
    #[inline(never)]
    pub fn measure() -> Self {
        const N: u32 = 2_000_000;
        let c0 = cycles();
        known_loop(N);
        let dc = (cycles() - c0).max(1);
        Calibration {
            ins_per_cycle_q10: (2 * N as u64 * 1024) / dc,
            cycles: dc,
        }
    }
    pub fn instructions(&self, cycles: u64) -> u64 {
        (cycles * self.ins_per_cycle_q10) >> 10
    }
}

extern "C" {
    static mut _stack_end: u32;
    static _stack_start: u32;
}

/// Paints the free stack (from the end of .bss/.uninit up to just below the current stack
/// pointer) with [`PAINT`].
pub fn paint_stack() {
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
pub fn stack_high_water() -> (u32, u32) {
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

/// Mean and max guest instructions of the controller alone, over [`BENCH_TICKS`] ticks on
/// scenario B's helix with the vehicle off the reference, tilted and turning (so every term
/// of the law works).
#[inline(never)]
pub fn bench_controller(cal: &Calibration) -> (u64, u64) {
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
pub fn bench_estimator(
    est: &mut smh_firmware::estimator::Estimator,
    cal: &Calibration,
) -> (u64, u64) {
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
#[inline(never)]
pub fn bench_sin_cos(cal: &Calibration) -> (u64, u64) {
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
#[inline(never)]
pub fn bench_signing(cal: &Calibration) -> [u64; 4] {
    use smh_firmware::link::{Parser, SecretKey, Signing};
    let mut out = [0u64; 4];
    let key = SecretKey::new([0x5a; 32]);
    for (i, payload_len) in [9usize, 255].into_iter().enumerate() {
        let mut signer = Signing::new();
        signer.set_key(Some(key), 1);
        let mut enc = Encoder::new(1, COMP_ID); // never sent: bench frames only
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
