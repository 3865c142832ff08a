//! The error-state EKF.
//!
//! # State
//! Nominal: attitude `q` (body -> world), velocity `v`, position `p` (world NWU), gyro bias
//! `bg`, accelerometer bias `ba` (body). Error state (15): `dtheta` (attitude error in the
//! WORLD frame, `q_true = exp(dtheta) * q`), `dv`, `dp`, `dbg`, `dba`. With the world-frame
//! attitude error the transition is `I` plus four sparse 3x3 blocks:
//!
//! ```text
//! dtheta+ = dtheta - R dt dbg
//! dv+     = dv - [R dvel]x dtheta - R dt dba
//! dp+     = dp + dt dv
//! ```
//!
//! and the covariance predict is written out by blocks (about 900 multiply-adds, not the
//! 2 x 3375 of a dense `F P F^T`).
//!
//! # Timing
//! Every IMU sample is integrated when pushed (trapezoidal, as PX4's sensor integrator)
//! into a delta angle and a delta velocity (in the body frame at the start of the step,
//! rotated by the delta angle accumulated so far: coning and sculling to first order).
//! `update` runs one filter step per call, normally per controller tick of 10 ms (PX4's EKF2
//! default predict period, EKF2_PREDICT_US, is 10 ms too): the deltas, bias-corrected with
//! the current bias estimates (as PX4 does), propagate the nominal state and the covariance.
//!
//! # Delayed fusion
//! PX4 runs its whole filter on a delayed time horizon (the oldest sensor's delay) and
//! predicts forward to now with an output predictor (a complementary filter). Here the
//! filter runs at now, and a history ring keeps the nominal state after each of the last 32
//! steps (320 ms at 10 ms) together with the raw IMU deltas of each step. A fix taken at
//! `t_m` is compared with the nominal state at `t_m` (the step before it, propagated by the
//! fraction of the next step's deltas), the correction is computed with the CURRENT
//! covariance and applied to that historical state, and the nominal state is re-propagated
//! forward through the stored deltas to now (no covariance: ~100 flops a step). All the
//! fixes of a tick are sorted by time and fused in one forward sweep. The approximation
//! (the covariance is the current one, not the one at `t_m`) is that of the "latency
//! compensation by re-propagation" filters; for 10-100 ms latencies it is negligible
//! against the cost of PX4's delayed horizon, and the estimate needs no output predictor.

use crate::config::EstimatorConfig;
use crate::math::{absf, atan2, clampf, sqrt, v3_bits, v3_finite, wrap_pi, Quat, V3};
use crate::types::*;
use crate::{HeightFix, ImuSample, MagSample, PositionFix, VelocityFix, YawFix};
use nalgebra::Matrix3;

const N: usize = 15;
const TH: usize = 0;
const VE: usize = 3;
const PO: usize = 6;
const BG: usize = 9;
const BA: usize = 12;

/// History steps (a power of two): 32 x 10 ms = 320 ms.
const HIST_N: usize = 32;
/// Velocity standard deviation after a reset to zero with the position [m/s].
const RESET_VEL_SIGMA: f32 = 2.0;
/// Queue length per fix kind.
const QN: usize = 8;
/// Fixes handled in one update at most (5 queues).
const MAX_MEAS: usize = 5 * QN;

type Mat = [[f32; N]; N];

/// Variance bounds per block (attitude, velocity, position, gyro bias, accel bias).
const VAR_MIN: [f32; 5] = [1.0e-12, 1.0e-10, 1.0e-10, 1.0e-14, 1.0e-12];
const VAR_MAX: [f32; 5] = [1.0, 1.0e4, 1.0e8, 1.0e-2, 1.0];

/// A small fixed ring queue (oldest dropped when full).
#[derive(Clone, Copy, Debug)]
struct Ring<T: Copy, const M: usize> {
    buf: [Option<T>; M],
    head: usize,
    len: usize,
}

impl<T: Copy, const M: usize> Ring<T, M> {
    const fn new() -> Self {
        Ring {
            buf: [None; M],
            head: 0,
            len: 0,
        }
    }
    /// Pushes; true if the oldest entry had to be dropped.
    fn push(&mut self, x: T) -> bool {
        let mut dropped = false;
        if self.len >= M {
            self.head = (self.head + 1) % M;
            self.len = M - 1;
            dropped = true;
        }
        let i = (self.head + self.len) % M;
        if let Some(slot) = self.buf.get_mut(i) {
            *slot = Some(x);
        }
        self.len += 1;
        dropped
    }
    fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let x = self.buf.get_mut(self.head).and_then(|s| s.take());
        self.head = (self.head + 1) % M;
        self.len -= 1;
        x
    }
}

/// Nominal kinematic state (the biases are kept once, current).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Nominal {
    q: Quat,
    v: V3,
    p: V3,
}

/// One filter step in the history: the state after it and the raw IMU deltas that led to it.
#[derive(Clone, Copy, Debug)]
struct Step {
    t_us: u64,
    x: Nominal,
    dang: V3,
    dvel: V3,
    dt: f32,
}

/// IMU deltas accumulated since the last step.
#[derive(Clone, Copy, Debug)]
struct Accum {
    dq: Quat,
    dv: V3,
    dt: f32,
    n: u32,
    t_end: u64,
}

impl Accum {
    const ZERO: Accum = Accum {
        dq: Quat::IDENTITY,
        dv: V3::new(0.0, 0.0, 0.0),
        dt: 0.0,
        n: 0,
        t_end: 0,
    };
}

#[derive(Clone, Copy, Debug)]
enum Meas {
    Pos(PositionFix),
    Vel(VelocityFix),
    Yaw(YawFix),
    Height(HeightFix),
    Mag(MagSample),
}

impl Meas {
    fn t(&self) -> u64 {
        match self {
            Meas::Pos(f) => f.t_us,
            Meas::Vel(f) => f.t_us,
            Meas::Yaw(f) => f.t_us,
            Meas::Height(f) => f.t_us,
            Meas::Mag(f) => f.t_us,
        }
    }
}

/// Sparse measurement row: up to 8 (index, value) pairs.
#[derive(Clone, Copy, Debug)]
struct HRow {
    idx: [usize; 8],
    val: [f32; 8],
    n: usize,
}

impl HRow {
    fn one(i: usize) -> Self {
        let mut h = HRow {
            idx: [0; 8],
            val: [0.0; 8],
            n: 0,
        };
        h.add(i, 1.0);
        h
    }
    fn three(i: [usize; 3], v: [f32; 3]) -> Self {
        let mut h = HRow {
            idx: [0; 8],
            val: [0.0; 8],
            n: 0,
        };
        for k in 0..3 {
            h.add(i[k], v[k]);
        }
        h
    }
    /// Adds `v` at state index `i` (merged with an existing entry; ignored when full).
    fn add(&mut self, i: usize, v: f32) {
        for k in 0..self.n.min(8) {
            if self.idx[k] == i {
                self.val[k] += v;
                return;
            }
        }
        if self.n < 8 {
            self.idx[self.n] = i % N;
            self.val[self.n] = v;
            self.n += 1;
        }
    }
}

/// The error-state transition from a fix's time to now, first order: `Phi = I + G` with the
/// blocks of the predict (`dvw`: world specific-force velocity change over the lag).
#[derive(Clone, Copy, Debug)]
struct Lag {
    dt: f32,
    dvw: V3,
    rdt: Matrix3<f32>,
}

impl Lag {
    const NONE: Lag = Lag {
        dt: 0.0,
        dvw: V3::new(0.0, 0.0, 0.0),
        rdt: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// `H Phi^-1`, `Phi^-1 = I - G`: the fix's row expressed in the CURRENT error state
    /// (a position at `t_m` sees `dp - lag dv`, a velocity `dv + [dvw]x dtheta + R lag dba`,
    /// an attitude `dtheta + R lag dbg`).
    fn transport(&self, h: &HRow) -> HRow {
        if self.dt <= 0.0 {
            return *h;
        }
        let mut o = *h;
        let sk = crate::math::skew(&self.dvw);
        for a in 0..h.n.min(8) {
            let (c, v) = (h.idx[a], h.val[a]);
            let i = c % 3;
            match c / 3 {
                2 => o.add(VE + i, -self.dt * v),
                1 => {
                    for k in 0..3 {
                        o.add(TH + k, v * sk[(i, k)]);
                        o.add(BA + k, v * self.rdt[(i, k)]);
                    }
                }
                0 => {
                    for k in 0..3 {
                        o.add(BG + k, v * self.rdt[(i, k)]);
                    }
                }
                _ => {}
            }
        }
        o
    }

    /// `Phi^-1 dx`: the current-time correction mapped back to the historical state, so
    /// that re-propagating lands on `dx` now.
    fn back(&self, dx: &[f32; N]) -> [f32; N] {
        let mut o = *dx;
        if self.dt <= 0.0 {
            return o;
        }
        let sk = crate::math::skew(&self.dvw);
        for i in 0..3 {
            let mut th = 0.0;
            let mut ve = 0.0;
            for k in 0..3 {
                th += self.rdt[(i, k)] * dx[BG + k];
                ve += sk[(i, k)] * dx[TH + k] + self.rdt[(i, k)] * dx[BA + k];
            }
            o[TH + i] += th;
            o[VE + i] += ve;
            o[PO + i] -= self.dt * dx[VE + i];
        }
        o
    }
}

/// Alignment accumulator (running means at rest).
#[derive(Clone, Copy, Debug)]
struct Align {
    n: u32,
    t_start: u64,
    accel: V3,
    gyro: V3,
    pos: Option<PositionFix>,
    vel: Option<VelocityFix>,
    yaw: Option<YawFix>,
    mag: Option<MagSample>,
}

impl Align {
    const EMPTY: Align = Align {
        n: 0,
        t_start: 0,
        accel: V3::new(0.0, 0.0, 0.0),
        gyro: V3::new(0.0, 0.0, 0.0),
        pos: None,
        vel: None,
        yaw: None,
        mag: None,
    };
}

/// The estimator. See the crate and module documentation.
#[derive(Clone, Debug)]
pub struct Estimator {
    cfg: EstimatorConfig,
    aligned: bool,
    align: Align,
    // Nominal state: the newest history entry is the current state.
    hist: [Step; HIST_N],
    hist_head: usize,
    hist_len: usize,
    bg: V3,
    ba: V3,
    p: Mat,
    last_good: Option<(Nominal, V3, V3)>,
    omega: V3,
    // IMU input.
    acc: Accum,
    imu_last_t: Option<u64>,
    imu_prev: Option<(V3, V3)>,
    imu_bits: [u32; 6],
    imu_repeat: u16,
    imu_stuck: bool,
    imu_gap: bool,
    // Fix queues and bookkeeping.
    q_pos: Ring<PositionFix, QN>,
    q_vel: Ring<VelocityFix, QN>,
    q_yaw: Ring<YawFix, QN>,
    q_hgt: Ring<HeightFix, QN>,
    q_mag: Ring<MagSample, QN>,
    last_pos_bits: Option<[u32; 3]>,
    last_pos_rx_t: Option<u64>,
    baro_offset: Option<f32>,
    last_hgt_t: Option<u64>,
    /// Measurement times of the last fix that passed its gate, per kind (for resets).
    pass_pos_t: u64,
    pass_vel_t: u64,
    pass_yaw_t: u64,
    pass_mag_t: u64,
    pass_hgt_t: u64,
    /// Filter times of the last fused position, and position-or-velocity, fix.
    aid_pos_t: u64,
    aid_any_t: u64,
    /// Measured period of the aiding fusions [us] (EMA).
    aid_period_us: f32,
    now_us: u64,
    /// The lag of the fix being fused, and whether its correction is a reset.
    lag: Lag,
    reset_pending: bool,
    health: Health,
    st: Status,
}

#[inline]
fn blk(i: usize) -> usize {
    // Block of a state index (0..5), for the variance bounds.
    (i / 3).min(4)
}

/// Propagates a nominal state by raw deltas, bias-corrected.
#[inline]
fn propagate(x: &Nominal, dang: &V3, dvel: &V3, dt: f32, bg: &V3, ba: &V3, g: f32) -> Nominal {
    let da = dang - bg * dt;
    let dv = dvel - ba * dt;
    let dv_w = x.q.rotate(&dv);
    let v_new = V3::new(x.v.x + dv_w.x, x.v.y + dv_w.y, x.v.z + dv_w.z - g * dt);
    let p_new = x.p + (x.v + v_new) * (0.5 * dt);
    let qn = x.q.mul(&Quat::from_rotvec(&da));
    Nominal {
        q: qn.normalized().unwrap_or(x.q),
        v: v_new,
        p: p_new,
    }
}

fn nominal_finite(x: &Nominal) -> bool {
    x.q.is_finite() && v3_finite(&x.v) && v3_finite(&x.p)
}

impl Estimator {
    /// A new estimator, not aligned.
    pub fn new(config: EstimatorConfig) -> Self {
        let step0 = Step {
            t_us: 0,
            x: Nominal {
                q: Quat::IDENTITY,
                v: V3::zeros(),
                p: V3::zeros(),
            },
            dang: V3::zeros(),
            dvel: V3::zeros(),
            dt: 0.0,
        };
        Estimator {
            cfg: config,
            aligned: false,
            align: Align::EMPTY,
            hist: [step0; HIST_N],
            hist_head: 0,
            hist_len: 1,
            bg: V3::zeros(),
            ba: V3::zeros(),
            p: [[0.0; N]; N],
            last_good: None,
            omega: V3::zeros(),
            acc: Accum::ZERO,
            imu_last_t: None,
            imu_prev: None,
            imu_bits: [0; 6],
            imu_repeat: 0,
            imu_stuck: false,
            imu_gap: false,
            q_pos: Ring::new(),
            q_vel: Ring::new(),
            q_yaw: Ring::new(),
            q_hgt: Ring::new(),
            q_mag: Ring::new(),
            last_pos_bits: None,
            last_pos_rx_t: None,
            baro_offset: None,
            last_hgt_t: None,
            pass_pos_t: 0,
            pass_vel_t: 0,
            pass_yaw_t: 0,
            pass_mag_t: 0,
            pass_hgt_t: 0,
            aid_pos_t: 0,
            aid_any_t: 0,
            aid_period_us: 10_000.0,
            now_us: 0,
            lag: Lag::NONE,
            reset_pending: false,
            health: Health::default(),
            st: Status::default(),
        }
    }

    /// Back to the state of [`Estimator::new`] (same configuration): re-aligns.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    // ------------------------------------------------------------------------------------
    // History ring
    // ------------------------------------------------------------------------------------

    #[inline]
    fn hidx(&self, i: usize) -> usize {
        (self.hist_head + i) & (HIST_N - 1)
    }
    #[inline]
    fn hget(&self, i: usize) -> &Step {
        &self.hist[self.hidx(i)]
    }
    #[inline]
    fn hget_mut(&mut self, i: usize) -> &mut Step {
        let k = self.hidx(i);
        &mut self.hist[k]
    }
    #[inline]
    fn cur(&self) -> &Step {
        self.hget(self.hist_len.saturating_sub(1))
    }
    fn hpush(&mut self, s: Step) {
        if self.hist_len >= HIST_N {
            self.hist_head = (self.hist_head + 1) & (HIST_N - 1);
            self.hist_len = HIST_N - 1;
        }
        let k = self.hidx(self.hist_len);
        self.hist[k] = s;
        self.hist_len += 1;
    }
    fn hreset(&mut self, t_us: u64, x: Nominal) {
        self.hist_head = 0;
        self.hist_len = 1;
        self.hist[0] = Step {
            t_us,
            x,
            dang: V3::zeros(),
            dvel: V3::zeros(),
            dt: 0.0,
        };
    }

    // ------------------------------------------------------------------------------------
    // IMU
    // ------------------------------------------------------------------------------------

    /// One IMU sample (500 Hz). Integrated at once into the step's deltas (or averaged for
    /// the alignment); refused if not finite, not after the previous one, or frozen.
    pub fn push_imu(&mut self, s: &ImuSample) -> SampleCheck {
        if !(v3_finite(&s.gyro) && v3_finite(&s.accel)) {
            self.st.imu.refused_non_finite = self.st.imu.refused_non_finite.saturating_add(1);
            return SampleCheck::RefusedNonFinite;
        }
        if let Some(t) = self.imu_last_t {
            if s.t_us <= t {
                self.st.imu.refused_time_order = self.st.imu.refused_time_order.saturating_add(1);
                return SampleCheck::RefusedTimeOrder;
            }
        }
        // Frozen sensor: N bit-identical samples in a row.
        let gb = v3_bits(&s.gyro);
        let ab = v3_bits(&s.accel);
        let bits = [gb[0], gb[1], gb[2], ab[0], ab[1], ab[2]];
        if bits == self.imu_bits {
            self.imu_repeat = self.imu_repeat.saturating_add(1);
        } else {
            self.imu_repeat = 0;
            self.imu_bits = bits;
        }
        if self.imu_repeat.saturating_add(1) >= self.cfg.imu_stuck_count.max(2) {
            self.imu_stuck = true;
            self.st.imu.refused_frozen = self.st.imu.refused_frozen.saturating_add(1);
            return SampleCheck::RefusedFrozen;
        }
        self.imu_stuck = false;

        let mut check = SampleCheck::Accepted;
        let clip = |v: &V3, lim: f32| absf(v.x) > lim || absf(v.y) > lim || absf(v.z) > lim;
        if clip(&s.gyro, self.cfg.gyro_clip) || clip(&s.accel, self.cfg.accel_clip) {
            self.st.imu.clipped = self.st.imu.clipped.saturating_add(1);
            check = SampleCheck::AcceptedClipped;
        }
        let gap_us = self.imu_last_t.map(|t| s.t_us - t);
        let gap = gap_us.is_some_and(|g| g > self.cfg.imu_gap_us);
        if gap {
            self.st.imu.gaps = self.st.imu.gaps.saturating_add(1);
            check = SampleCheck::AcceptedAfterGap;
        }
        self.imu_gap = gap;
        self.st.imu.accepted = self.st.imu.accepted.saturating_add(1);

        if !self.aligned {
            self.align_sample(s);
        } else if let Some(g_us) = gap_us {
            let dt = g_us.min(self.cfg.imu_max_dt_us) as f32 * 1.0e-6;
            // Trapezoidal (PX4's integrator) unless after a gap.
            let (w, f) = match self.imu_prev {
                Some((pg, pa)) if !gap => ((pg + s.gyro) * 0.5, (pa + s.accel) * 0.5),
                _ => (s.gyro, s.accel),
            };
            let da = w * dt;
            let dv = f * dt;
            // Velocity increment in the step's start frame, at the sample's mid-rotation.
            let dv_mid = dv + da.cross(&dv) * 0.5;
            self.acc.dv += self.acc.dq.rotate(&dv_mid);
            let dq = self.acc.dq.mul(&Quat::from_rotvec(&da));
            self.acc.dq = dq.normalized().unwrap_or(Quat::IDENTITY);
            self.acc.dt += dt;
            self.acc.n += 1;
            self.acc.t_end = s.t_us;
        }
        self.imu_last_t = Some(s.t_us);
        self.imu_prev = Some((s.gyro, s.accel));
        check
    }

    fn align_sample(&mut self, s: &ImuSample) {
        let g = self.cfg.gravity;
        let an = s.accel.norm();
        let at_rest =
            absf(an - g) < self.cfg.align_accel_tol && s.gyro.norm() < self.cfg.align_gyro_max;
        let a = &mut self.align;
        if !at_rest {
            a.n = 0;
            return;
        }
        if a.n == 0 {
            a.t_start = s.t_us;
            a.accel = V3::zeros();
            a.gyro = V3::zeros();
        }
        // Running mean, the weight floored (an exponential mean after 2000 samples).
        a.n = a.n.saturating_add(1).min(2000);
        let k = 1.0 / a.n as f32;
        a.accel += (s.accel - a.accel) * k;
        a.gyro += (s.gyro - a.gyro) * k;
    }

    // ------------------------------------------------------------------------------------
    // Fixes
    // ------------------------------------------------------------------------------------

    /// Common time checks of a fix against the IMU clock and the history.
    fn check_time(&self, t_us: u64) -> Result<(), SampleCheck> {
        let newest = match self.imu_last_t {
            Some(t) => t,
            None => return Err(SampleCheck::RefusedFuture),
        };
        if t_us > newest.saturating_add(self.cfg.future_slack_us) {
            return Err(SampleCheck::RefusedFuture);
        }
        let oldest = if self.aligned {
            self.hget(0).t_us
        } else {
            newest.saturating_sub((HIST_N as u64 - 1) * 10_000)
        };
        if t_us < oldest {
            return Err(SampleCheck::RefusedTooOld);
        }
        Ok(())
    }

    fn sigma_ok(s: f32) -> bool {
        s.is_finite() && s > 0.0
    }

    /// A position fix (motion capture, vision, GNSS): checked and queued.
    pub fn push_position(&mut self, f: &PositionFix) -> SampleCheck {
        let c = self.check_position(f);
        if c.accepted() {
            self.last_pos_rx_t = Some(f.t_us);
        }
        let slot = (!self.aligned).then_some(&mut self.align.pos);
        admit(c, *f, &mut self.st.pos, slot, &mut self.q_pos)
    }

    fn check_position(&mut self, f: &PositionFix) -> SampleCheck {
        let c = self.check_fix(v3_finite(&f.pos), sigma3_ok(&f.sigma), f.t_us);
        if !c.accepted() {
            return c;
        }
        let bits = v3_bits(&f.pos);
        if self.last_pos_bits == Some(bits) {
            return SampleCheck::RefusedFrozen;
        }
        self.last_pos_bits = Some(bits);
        SampleCheck::Accepted
    }

    /// The checks every fix gets: finite values, a usable sigma, a time inside the history.
    fn check_fix(&self, finite: bool, sigma_ok: bool, t_us: u64) -> SampleCheck {
        if !finite {
            SampleCheck::RefusedNonFinite
        } else if !sigma_ok {
            SampleCheck::RefusedSigma
        } else {
            match self.check_time(t_us) {
                Err(e) => e,
                Ok(()) => SampleCheck::Accepted,
            }
        }
    }

    /// A velocity fix (GNSS): checked and queued.
    pub fn push_velocity(&mut self, f: &VelocityFix) -> SampleCheck {
        let c = self.check_fix(v3_finite(&f.vel), sigma3_ok(&f.sigma), f.t_us);
        let slot = (!self.aligned).then_some(&mut self.align.vel);
        admit(c, *f, &mut self.st.vel, slot, &mut self.q_vel)
    }

    /// A yaw fix (motion capture, vision): checked and queued.
    pub fn push_yaw(&mut self, f: &YawFix) -> SampleCheck {
        let c = self.check_fix(f.psi.is_finite(), Self::sigma_ok(f.sigma), f.t_us);
        let slot = (!self.aligned).then_some(&mut self.align.yaw);
        admit(c, *f, &mut self.st.yaw, slot, &mut self.q_yaw)
    }

    /// A barometric height: checked and queued (not used for the alignment: dropped before).
    pub fn push_height(&mut self, f: &HeightFix) -> SampleCheck {
        let c = self.check_fix(f.z.is_finite(), Self::sigma_ok(f.sigma), f.t_us);
        let mut unused = None;
        let slot = (!self.aligned).then_some(&mut unused);
        admit(c, *f, &mut self.st.height, slot, &mut self.q_hgt)
    }

    /// A magnetometer sample: checked and queued (fused as a heading). A field of (nearly)
    /// zero length is a dead sensor: refused as frozen.
    pub fn push_mag(&mut self, f: &MagSample) -> SampleCheck {
        let n2 = f.field.norm_squared();
        let c = if v3_finite(&f.field) && n2.is_finite() && n2 < 1.0e-6 {
            SampleCheck::RefusedFrozen
        } else {
            self.check_fix(v3_finite(&f.field) && n2.is_finite(), true, f.t_us)
        };
        let slot = (!self.aligned).then_some(&mut self.align.mag);
        admit(c, *f, &mut self.st.mag, slot, &mut self.q_mag)
    }

    // ------------------------------------------------------------------------------------
    // Alignment
    // ------------------------------------------------------------------------------------

    fn try_align(&mut self) {
        let a = self.align;
        let Some(t_imu) = self.imu_last_t else { return };
        if a.n == 0 || t_imu.saturating_sub(a.t_start) < self.cfg.align_us {
            return;
        }
        let Some(pos) = a.pos else { return };
        // Tilt from gravity: f_body = R^T (0, 0, g).
        let f = a.accel;
        let phi = atan2(f.y, f.z);
        let theta = atan2(-f.x, sqrt(f.y * f.y + f.z * f.z));
        let (psi, yaw_sigma) = if let Some(y) = a.yaw {
            (wrap_pi(y.psi), y.sigma.max(1.0e-3))
        } else if let Some(m) = a.mag {
            let tilt = Quat::from_euler(phi, theta, 0.0);
            let h = tilt.rotate(&m.field);
            let r = self.cfg.mag_world_field;
            if h.x * h.x + h.y * h.y < 1.0e-8 || r.x * r.x + r.y * r.y < 1.0e-8 {
                return;
            }
            (
                wrap_pi(atan2(r.y, r.x) - atan2(h.y, h.x)),
                self.cfg.mag_heading_sigma,
            )
        } else {
            return;
        };
        let q = Quat::from_euler(phi, theta, psi);
        let v = a.vel.map(|v| v.vel).unwrap_or_else(V3::zeros);
        let x = Nominal { q, v, p: pos.pos };
        if !nominal_finite(&x) {
            return;
        }
        self.bg = if self.cfg.align_gyro_bias_from_rest {
            let l = self.cfg.gyro_bias_limit;
            a.gyro.map(|b| clampf(b, -l, l))
        } else {
            V3::zeros()
        };
        self.ba = V3::zeros();
        self.hreset(t_imu, x);
        self.init_covariance(yaw_sigma, &pos.sigma, a.vel.map(|v| v.sigma));
        self.aligned = true;
        self.acc = Accum::ZERO;
        self.omega = V3::zeros();
        self.last_good = Some((x, self.bg, self.ba));
        self.pass_pos_t = t_imu;
        self.pass_vel_t = t_imu;
        self.pass_yaw_t = t_imu;
        self.pass_mag_t = t_imu;
        self.pass_hgt_t = t_imu;
        self.aid_pos_t = t_imu;
        self.aid_any_t = t_imu;
        self.baro_offset = None;
        self.st.alignments = self.st.alignments.saturating_add(1);
    }

    fn init_covariance(&mut self, yaw_sigma: f32, pos_sigma: &V3, vel_sigma: Option<V3>) {
        let c = &self.cfg;
        let mut d = [0.0f32; N];
        let t2 = c.init_tilt_sigma * c.init_tilt_sigma;
        let ys = yaw_sigma.max(c.init_yaw_sigma.min(yaw_sigma * 3.0));
        d[0] = t2;
        d[1] = t2;
        d[2] = ys * ys;
        for i in 0..3 {
            let vs = vel_sigma
                .map(|s| s[i])
                .unwrap_or(c.init_vel_sigma)
                .max(1.0e-3);
            d[VE + i] = vs * vs;
            let ps = pos_sigma[i].max(c.init_pos_sigma);
            d[PO + i] = ps * ps;
            d[BG + i] = c.init_gyro_bias_sigma * c.init_gyro_bias_sigma;
            d[BA + i] = c.init_accel_bias_sigma * c.init_accel_bias_sigma;
        }
        self.p = [[0.0; N]; N];
        for (i, di) in d.iter().enumerate() {
            self.p[i][i] = *di;
        }
        self.bound_diag();
    }

    // ------------------------------------------------------------------------------------
    // Filter step
    // ------------------------------------------------------------------------------------

    /// One filter step (call once per controller tick, 10 ms): predict with the IMU samples
    /// pushed since the last call, fuse the queued fixes at the time they were taken, update
    /// the health. `now_us` is the vehicle clock, for the timeouts.
    pub fn update(&mut self, now_us: u64) {
        self.now_us = now_us;
        if !self.aligned {
            self.try_align();
        } else {
            if self.acc.n > 0 && self.acc.dt > 0.0 {
                self.predict();
            }
            self.fuse_queued();
            self.bound_diag();
            self.check_numerics();
        }
        self.update_health();
    }

    fn predict(&mut self) {
        let a = self.acc;
        self.acc = Accum::ZERO;
        let dt = a.dt;
        let dang = a.dq.to_rotvec();
        let dvel = a.dv;
        let x = self.cur().x;
        let r = x.q.rot();
        let dvel_c = dvel - self.ba * dt;
        let dv_w = r * dvel_c;
        self.omega = (dang - self.bg * dt) * (1.0 / dt);
        self.predict_cov(&r, &dv_w, dt);
        let xn = propagate(&x, &dang, &dvel, dt, &self.bg, &self.ba, self.cfg.gravity);
        self.hpush(Step {
            t_us: a.t_end,
            x: xn,
            dang,
            dvel,
            dt,
        });
    }

    /// `P = F P F^T + Q` by blocks, `F = I + G`, G's blocks: `(TH,BG) = B`, `(VE,TH) = A`,
    /// `(VE,BA) = B`, `(PO,VE) = dt I`, with `B = -R dt`, `A = -[R dvel]x`.
    fn predict_cov(&mut self, r: &Matrix3<f32>, dv_w: &V3, dt: f32) {
        let b = r * (-dt);
        let am = -crate::math::skew(dv_w);
        let p = &mut self.p;
        // Rows: M = F P (in place, the rows in the order p, v, theta).
        for j in 0..N {
            for i in 0..3 {
                p[PO + i][j] += dt * p[VE + i][j];
            }
            let th = [p[TH][j], p[TH + 1][j], p[TH + 2][j]];
            let bgc = [p[BG][j], p[BG + 1][j], p[BG + 2][j]];
            let bac = [p[BA][j], p[BA + 1][j], p[BA + 2][j]];
            for i in 0..3 {
                p[VE + i][j] += am[(i, 0)] * th[0]
                    + am[(i, 1)] * th[1]
                    + am[(i, 2)] * th[2]
                    + b[(i, 0)] * bac[0]
                    + b[(i, 1)] * bac[1]
                    + b[(i, 2)] * bac[2];
            }
            for i in 0..3 {
                p[TH + i][j] += b[(i, 0)] * bgc[0] + b[(i, 1)] * bgc[1] + b[(i, 2)] * bgc[2];
            }
        }
        // Columns: P' = M F^T (in place, the columns in the order p, v, theta).
        for row in p.iter_mut() {
            for i in 0..3 {
                row[PO + i] += dt * row[VE + i];
            }
            let th = [row[TH], row[TH + 1], row[TH + 2]];
            let bgc = [row[BG], row[BG + 1], row[BG + 2]];
            let bac = [row[BA], row[BA + 1], row[BA + 2]];
            for i in 0..3 {
                row[VE + i] += am[(i, 0)] * th[0]
                    + am[(i, 1)] * th[1]
                    + am[(i, 2)] * th[2]
                    + b[(i, 0)] * bac[0]
                    + b[(i, 1)] * bac[1]
                    + b[(i, 2)] * bac[2];
            }
            for i in 0..3 {
                row[TH + i] += b[(i, 0)] * bgc[0] + b[(i, 1)] * bgc[1] + b[(i, 2)] * bgc[2];
            }
        }
        // Process noise (world-frame attitude noise is isotropic: R Q R^T = Q).
        let c = &self.cfg;
        let qa = c.gyro_noise * c.gyro_noise * dt;
        let qv = c.accel_noise * c.accel_noise * dt;
        let qbg = c.gyro_bias_rw * c.gyro_bias_rw * dt;
        let qba = c.accel_bias_rw * c.accel_bias_rw * dt;
        for i in 0..3 {
            p[TH + i][TH + i] += qa;
            p[VE + i][VE + i] += qv;
            // Position: the velocity noise integrated over the step (dt^2 / 3 of it).
            p[PO + i][PO + i] += qv * dt * dt * (1.0 / 3.0);
            p[BG + i][BG + i] += qbg;
            p[BA + i][BA + i] += qba;
        }
        // Symmetrise.
        for i in 0..N {
            for j in (i + 1)..N {
                let m = 0.5 * (p[i][j] + p[j][i]);
                p[i][j] = m;
                p[j][i] = m;
            }
        }
    }

    /// Keeps the variances within bounds.
    fn bound_diag(&mut self) {
        for i in 0..N {
            let k = blk(i);
            let d = self.p[i][i];
            self.p[i][i] = if d.is_finite() {
                clampf(d, VAR_MIN[k], VAR_MAX[k])
            } else {
                d
            };
        }
    }

    /// `H P H^T + r` for a sparse row.
    fn innov_var(&self, h: &HRow, r: f32) -> f32 {
        let mut s = r;
        for a in 0..h.n.min(8) {
            for b in 0..h.n.min(8) {
                s += h.val[a] * h.val[b] * self.p[h.idx[a] % N][h.idx[b] % N];
            }
        }
        s
    }

    /// One sequential scalar update; `dx` accumulates the error-state correction of the
    /// measurement vector being fused (`innov` is against the uncorrected state).
    fn fuse_scalar(&mut self, h: &HRow, innov: f32, r: f32, dx: &mut [f32; N]) -> bool {
        let n = h.n.min(8);
        let mut pht = [0.0f32; N];
        for (i, row) in self.p.iter().enumerate() {
            let mut acc = 0.0;
            for a in 0..n {
                acc += row[h.idx[a] % N] * h.val[a];
            }
            pht[i] = acc;
        }
        let mut s = r;
        let mut hdx = 0.0;
        for a in 0..n {
            s += h.val[a] * pht[h.idx[a] % N];
            hdx += h.val[a] * dx[h.idx[a] % N];
        }
        if !(s > 0.0 && s.is_finite()) {
            return false;
        }
        let si = 1.0 / s;
        let e = innov - hdx;
        let mut k = [0.0f32; N];
        for i in 0..N {
            k[i] = pht[i] * si;
        }
        if !k.iter().all(|v| v.is_finite()) || !e.is_finite() {
            return false;
        }
        for i in 0..N {
            dx[i] += k[i] * e;
        }
        // P -= K (P H^T)^T, upper triangle then mirrored.
        for i in 0..N {
            let ki = k[i];
            for j in i..N {
                self.p[i][j] -= ki * pht[j];
            }
        }
        for i in 0..N {
            for j in 0..i {
                self.p[i][j] = self.p[j][i];
            }
        }
        // A variance driven negative by rounding: floor it.
        for i in 0..N {
            let kb = blk(i);
            if self.p[i][i] < VAR_MIN[kb] {
                self.p[i][i] = VAR_MIN[kb];
            }
        }
        true
    }

    /// Injects an error-state correction into a nominal state and the biases.
    fn inject(&mut self, x: &mut Nominal, dx: &[f32; N]) {
        let dth = V3::new(dx[TH], dx[TH + 1], dx[TH + 2]);
        let q = Quat::from_rotvec(&dth).mul(&x.q);
        if let Some(qn) = q.normalized() {
            x.q = qn;
        }
        x.v += V3::new(dx[VE], dx[VE + 1], dx[VE + 2]);
        x.p += V3::new(dx[PO], dx[PO + 1], dx[PO + 2]);
        let lg = self.cfg.gyro_bias_limit;
        let la = self.cfg.accel_bias_limit;
        for i in 0..3 {
            self.bg[i] = clampf(self.bg[i] + dx[BG + i], -lg, lg);
            self.ba[i] = clampf(self.ba[i] + dx[BA + i], -la, la);
        }
    }

    /// Zeroes the rows and columns of a block and sets its variances.
    fn reset_block(&mut self, b: usize, var: &V3) {
        self.reset_pending = true;
        for i in 0..3 {
            for j in 0..N {
                self.p[b + i][j] = 0.0;
                self.p[j][b + i] = 0.0;
            }
            self.p[b + i][b + i] = var[i];
        }
    }

    /// Fuses the queued fixes in one forward sweep through the history (see module doc).
    fn fuse_queued(&mut self) {
        let mut list: [Option<Meas>; MAX_MEAS] = [None; MAX_MEAS];
        let mut n = 0usize;
        {
            let mut add = |m: Meas| {
                if let Some(slot) = list.get_mut(n) {
                    *slot = Some(m);
                    n += 1;
                }
            };
            while let Some(f) = self.q_pos.pop() {
                add(Meas::Pos(f));
            }
            while let Some(f) = self.q_vel.pop() {
                add(Meas::Vel(f));
            }
            while let Some(f) = self.q_yaw.pop() {
                add(Meas::Yaw(f));
            }
            while let Some(f) = self.q_hgt.pop() {
                add(Meas::Height(f));
            }
            while let Some(f) = self.q_mag.pop() {
                add(Meas::Mag(f));
            }
        }
        if n == 0 {
            return;
        }
        // Insertion sort by time (stable: position before yaw at equal times).
        let key = |m: &Option<Meas>| m.map(|m| m.t()).unwrap_or(u64::MAX);
        for i in 1..n {
            let mut j = i;
            while j > 0 && key(&list[j - 1]) > key(&list[j]) {
                list.swap(j - 1, j);
                j -= 1;
            }
        }
        let t_cur = self.cur().t_us;
        let t_old = self.hget(0).t_us;
        let last = self.hist_len.saturating_sub(1);
        // Sweep state: history position and the (corrected) nominal there.
        let mut sweep: Option<(usize, Nominal)> = None;
        for m in list.iter().take(n).flatten() {
            let t_raw = m.t();
            if t_raw > t_cur {
                // Taken after the newest step: next tick.
                self.requeue(m);
                continue;
            }
            let t_m = if self.cfg.assume_zero_latency {
                t_cur
            } else {
                t_raw
            };
            if t_m < t_old {
                self.count_dropped(m);
                continue;
            }
            // The step at or before t_m (the history is short: linear search from the end).
            let mut j = last;
            while j > 0 && self.hget(j).t_us > t_m {
                j -= 1;
            }
            let (mut pos, mut x) = match sweep {
                Some(s) => s,
                None => (j, self.hget(j).x),
            };
            while pos < j {
                pos += 1;
                let s = *self.hget(pos);
                x = propagate(
                    &x,
                    &s.dang,
                    &s.dvel,
                    s.dt,
                    &self.bg,
                    &self.ba,
                    self.cfg.gravity,
                );
                self.hget_mut(pos).x = x;
            }
            // The state at t_m: a fraction of the next step.
            let xi = if pos < last {
                let s = *self.hget(pos + 1);
                let span = s.t_us.saturating_sub(self.hget(pos).t_us);
                if span > 0 && t_m > self.hget(pos).t_us {
                    let al = (t_m - self.hget(pos).t_us) as f32 / span as f32;
                    propagate(
                        &x,
                        &(s.dang * al),
                        &(s.dvel * al),
                        s.dt * al,
                        &self.bg,
                        &self.ba,
                        self.cfg.gravity,
                    )
                } else {
                    x
                }
            } else {
                x
            };
            // The lag to now, for the row transport and the back-mapping.
            let cur = self.cur().x;
            let lag_of = |t: u64, v: &V3, rq: &Quat, g: f32| {
                let dt = t_cur.saturating_sub(t) as f32 * 1.0e-6;
                Lag {
                    dt,
                    dvw: cur.v - v + V3::new(0.0, 0.0, g * dt),
                    rdt: rq.rot() * dt,
                }
            };
            let g = self.cfg.gravity;
            self.lag = lag_of(t_m.max(self.hget(pos).t_us), &xi.v, &xi.q, g);
            let lag_inj = lag_of(self.hget(pos).t_us, &x.v, &x.q, g);
            self.reset_pending = false;
            let mut dx = [0.0f32; N];
            let fused = match m {
                Meas::Pos(f) => self.fuse_pos(f, &xi, t_m, t_cur, &mut dx),
                Meas::Vel(f) => self.fuse_vel(f, &xi, t_m, t_cur, &mut dx),
                Meas::Yaw(f) => self.fuse_yaw(f, &xi, t_m, &mut dx),
                Meas::Height(f) => self.fuse_height(f, &xi, t_m, &mut dx),
                Meas::Mag(f) => self.fuse_mag(f, &xi, t_m, &mut dx),
            };
            if fused {
                let dxh = if self.reset_pending {
                    dx
                } else {
                    lag_inj.back(&dx)
                };
                self.inject(&mut x, &dxh);
                self.hget_mut(pos).x = x;
                self.shift_older(pos, &dxh);
            }
            sweep = Some((pos, x));
        }
        if let Some((mut pos, mut x)) = sweep {
            while pos < last {
                pos += 1;
                let s = *self.hget(pos);
                x = propagate(
                    &x,
                    &s.dang,
                    &s.dvel,
                    s.dt,
                    &self.bg,
                    &self.ba,
                    self.cfg.gravity,
                );
                self.hget_mut(pos).x = x;
            }
        }
    }

    /// Applies a correction made at history position `pos` to the older entries too, so
    /// that a fix taken earlier but fused later is compared with a state that already has
    /// it (otherwise the information since its time would be counted twice).
    fn shift_older(&mut self, pos: usize, dx: &[f32; N]) {
        if pos == 0 {
            return;
        }
        let dq = Quat::from_rotvec(&V3::new(dx[TH], dx[TH + 1], dx[TH + 2]));
        let dv = V3::new(dx[VE], dx[VE + 1], dx[VE + 2]);
        let dp = V3::new(dx[PO], dx[PO + 1], dx[PO + 2]);
        let tj = self.hget(pos).t_us;
        for k in 0..pos {
            let e = self.hget_mut(k);
            let lag = tj.saturating_sub(e.t_us) as f32 * 1.0e-6;
            e.x.q = dq.mul(&e.x.q);
            e.x.v += dv;
            e.x.p += dp - dv * lag;
        }
    }

    fn requeue(&mut self, m: &Meas) {
        let dropped = match *m {
            Meas::Pos(f) => self.q_pos.push(f),
            Meas::Vel(f) => self.q_vel.push(f),
            Meas::Yaw(f) => self.q_yaw.push(f),
            Meas::Height(f) => self.q_hgt.push(f),
            Meas::Mag(f) => self.q_mag.push(f),
        };
        if dropped {
            self.count_dropped(m);
        }
    }

    fn count_dropped(&mut self, m: &Meas) {
        let c = match m {
            Meas::Pos(_) => &mut self.st.pos,
            Meas::Vel(_) => &mut self.st.vel,
            Meas::Yaw(_) => &mut self.st.yaw,
            Meas::Height(_) => &mut self.st.height,
            Meas::Mag(_) => &mut self.st.mag,
        };
        c.dropped = c.dropped.saturating_add(1);
    }

    /// Notes an aiding fusion at filter time `t_cur` (for dead reckoning and timeouts).
    fn note_aid(&mut self, t_cur: u64, position: bool) {
        if t_cur > self.aid_any_t {
            let dtp = (t_cur - self.aid_any_t).min(2_000_000) as f32;
            self.aid_period_us += 0.1 * (dtp - self.aid_period_us);
        }
        self.aid_any_t = t_cur;
        if position {
            self.aid_pos_t = t_cur;
        }
    }

    fn fuse_pos(
        &mut self,
        f: &PositionFix,
        xi: &Nominal,
        t_m: u64,
        t_cur: u64,
        dx: &mut [f32; N],
    ) -> bool {
        let innov = f.pos - xi.p;
        let g2 = self.cfg.pos_gate * self.cfg.pos_gate;
        let mut ratio = [0.0f32; 3];
        let mut r = [0.0f32; 3];
        for i in 0..3 {
            r[i] = f.sigma[i] * f.sigma[i];
            let s = self.innov_var(&self.lag.transport(&HRow::one(PO + i)), r[i]);
            ratio[i] = innov[i] * innov[i] / (g2 * s);
        }
        let rh = ratio[0].max(ratio[1]);
        let rv = ratio[2];
        self.st.test_ratio.pos_horiz = rh;
        self.st.test_ratio.pos_vert = rv;
        let h_ok = rh <= 1.0;
        let v_ok = rv <= 1.0;
        if !(h_ok && v_ok) {
            self.st.pos.rejected = self.st.pos.rejected.saturating_add(1);
            if t_m.saturating_sub(self.pass_pos_t) > self.cfg.pos_reset_us {
                // Continuously rejected: reset the position to the fix.
                for i in 0..3 {
                    dx[PO + i] = innov[i];
                }
                self.reset_block(PO, &V3::new(r[0], r[1], r[2]));
                // Without a velocity source the velocity is what made the fixes fail (e.g. a
                // touchdown impulse the accelerometer clipped): reset it too, to zero with a
                // wide variance, so the next fixes pull it in (PX4 resets the velocity to zero
                // when it resets the position without velocity aiding).
                if t_m.saturating_sub(self.pass_vel_t) > self.cfg.vel_reset_us {
                    for i in 0..3 {
                        dx[VE + i] = -xi.v[i];
                    }
                    let v = RESET_VEL_SIGMA * RESET_VEL_SIGMA;
                    self.reset_block(VE, &V3::new(v, v, v));
                }
                self.st.pos.resets = self.st.pos.resets.saturating_add(1);
                self.pass_pos_t = t_m;
                self.note_aid(t_cur, true);
                return true;
            }
        }
        let mut any = false;
        for i in 0..3 {
            let ok = if i < 2 { h_ok } else { v_ok };
            if ok {
                any |=
                    self.fuse_scalar(&self.lag.transport(&HRow::one(PO + i)), innov[i], r[i], dx);
            }
        }
        if h_ok && v_ok {
            self.pass_pos_t = t_m;
        }
        if any {
            self.st.pos.fused = self.st.pos.fused.saturating_add(1);
            self.note_aid(t_cur, true);
            // Baro offset tracking: the fix's height innovation, integrated slowly.
            if v_ok {
                if let (Some(off), Some(_)) = (self.baro_offset, self.last_hgt_t) {
                    // Gain: fix period over the time constant (an integrator of tau).
                    let k = (self.aid_period_us * 1.0e-6 / self.cfg.baro_offset_tau_s.max(0.1))
                        .clamp(0.0, 1.0);
                    let nv = off + k * innov.z;
                    if nv.is_finite() {
                        self.baro_offset = Some(nv);
                    }
                }
            }
        }
        any
    }

    fn fuse_vel(
        &mut self,
        f: &VelocityFix,
        xi: &Nominal,
        t_m: u64,
        t_cur: u64,
        dx: &mut [f32; N],
    ) -> bool {
        let innov = f.vel - xi.v;
        let g2 = self.cfg.vel_gate * self.cfg.vel_gate;
        let mut ratio = 0.0f32;
        let mut r = [0.0f32; 3];
        for i in 0..3 {
            r[i] = f.sigma[i] * f.sigma[i];
            let s = self.innov_var(&self.lag.transport(&HRow::one(VE + i)), r[i]);
            ratio = ratio.max(innov[i] * innov[i] / (g2 * s));
        }
        self.st.test_ratio.vel = ratio;
        if ratio > 1.0 {
            self.st.vel.rejected = self.st.vel.rejected.saturating_add(1);
            if t_m.saturating_sub(self.pass_vel_t) > self.cfg.vel_reset_us {
                for i in 0..3 {
                    dx[VE + i] = innov[i];
                }
                self.reset_block(VE, &V3::new(r[0], r[1], r[2]));
                self.st.vel.resets = self.st.vel.resets.saturating_add(1);
                self.pass_vel_t = t_m;
                self.note_aid(t_cur, false);
                return true;
            }
            return false;
        }
        self.pass_vel_t = t_m;
        let mut any = false;
        for i in 0..3 {
            any |= self.fuse_scalar(&self.lag.transport(&HRow::one(VE + i)), innov[i], r[i], dx);
        }
        if any {
            self.st.vel.fused = self.st.vel.fused.saturating_add(1);
            self.note_aid(t_cur, false);
        }
        any
    }

    /// Yaw `psi = atan2(R10, R00)`; for a world-frame error `dtheta`,
    /// `dpsi = [-R00 R20, -R10 R20, R00^2 + R10^2] dtheta / (R00^2 + R10^2)`.
    fn yaw_h(x: &Nominal) -> Option<(f32, HRow)> {
        let r = x.q.rot();
        let (r00, r10, r20) = (r[(0, 0)], r[(1, 0)], r[(2, 0)]);
        let d = r00 * r00 + r10 * r10;
        if d < 1.0e-2 {
            return None; // within ~6 deg of pitch 90 deg: yaw unobservable this way
        }
        let psi = atan2(r10, r00);
        Some((
            psi,
            HRow::three([TH, TH + 1, TH + 2], [-r00 * r20 / d, -r10 * r20 / d, 1.0]),
        ))
    }

    fn fuse_yaw(&mut self, f: &YawFix, xi: &Nominal, t_m: u64, dx: &mut [f32; N]) -> bool {
        let Some((psi, h)) = Self::yaw_h(xi) else {
            return false;
        };
        let h = self.lag.transport(&h);
        let innov = wrap_pi(f.psi - psi);
        let r = f.sigma * f.sigma;
        let s = self.innov_var(&h, r);
        let g = self.cfg.yaw_gate;
        let ratio = innov * innov / (g * g * s);
        self.st.test_ratio.yaw = ratio;
        if !(ratio <= 1.0) {
            self.st.yaw.rejected = self.st.yaw.rejected.saturating_add(1);
            if t_m.saturating_sub(self.pass_yaw_t) > self.cfg.yaw_reset_us && innov.is_finite() {
                self.reset_yaw(innov, r, dx);
                self.st.yaw.resets = self.st.yaw.resets.saturating_add(1);
                self.pass_yaw_t = t_m;
                return true;
            }
            return false;
        }
        self.pass_yaw_t = t_m;
        let ok = self.fuse_scalar(&h, innov, r, dx);
        if ok {
            self.st.yaw.fused = self.st.yaw.fused.saturating_add(1);
        }
        ok
    }

    /// A yaw reset: a world z rotation by `dpsi` (keeps roll and pitch exactly).
    fn reset_yaw(&mut self, dpsi: f32, var: f32, dx: &mut [f32; N]) {
        self.reset_pending = true;
        dx[TH + 2] = dpsi;
        for j in 0..N {
            self.p[TH + 2][j] = 0.0;
            self.p[j][TH + 2] = 0.0;
        }
        self.p[TH + 2][TH + 2] = var;
    }

    /// Magnetometer as a heading: the body field rotated to the world with the estimate,
    /// its horizontal direction against the configured world field's. For a world-frame
    /// error, `innov = dtheta_z - (mx mz dtheta_x + my mz dtheta_y) / (mx^2 + my^2)` (the
    /// inclination makes tilt errors show as heading: that is in H).
    fn fuse_mag(&mut self, f: &MagSample, xi: &Nominal, t_m: u64, dx: &mut [f32; N]) -> bool {
        let m = self.cfg.mag_world_field;
        let dh = m.x * m.x + m.y * m.y;
        let mw = xi.q.rotate(&f.field);
        let hm2 = mw.x * mw.x + mw.y * mw.y;
        if !(dh > 1.0e-6) || !(hm2 > 0.09 * dh) || !(hm2 < 25.0 * dh) {
            return false; // no horizontal field, or a disturbed one
        }
        let innov = wrap_pi(atan2(m.y, m.x) - atan2(mw.y, mw.x));
        let h = HRow::three(
            [TH, TH + 1, TH + 2],
            [-m.x * m.z / dh, -m.y * m.z / dh, 1.0],
        );
        let h = self.lag.transport(&h);
        let r = self.cfg.mag_heading_sigma * self.cfg.mag_heading_sigma;
        let s = self.innov_var(&h, r);
        let g = self.cfg.mag_gate;
        let ratio = innov * innov / (g * g * s);
        self.st.test_ratio.mag = ratio;
        if !(ratio <= 1.0) {
            self.st.mag.rejected = self.st.mag.rejected.saturating_add(1);
            if t_m.saturating_sub(self.pass_mag_t) > self.cfg.yaw_reset_us && innov.is_finite() {
                self.reset_yaw(innov, r, dx);
                self.st.mag.resets = self.st.mag.resets.saturating_add(1);
                self.pass_mag_t = t_m;
                return true;
            }
            return false;
        }
        self.pass_mag_t = t_m;
        let ok = self.fuse_scalar(&h, innov, r, dx);
        if ok {
            self.st.mag.fused = self.st.mag.fused.saturating_add(1);
        }
        ok
    }

    /// Barometer: `z_baro + offset` as a height; the offset is set on the first sample
    /// (from the estimate), tracked slowly against the position fixes' height, and re-zeroed
    /// after continuous rejection.
    fn fuse_height(&mut self, f: &HeightFix, xi: &Nominal, t_m: u64, dx: &mut [f32; N]) -> bool {
        self.last_hgt_t = Some(t_m);
        let Some(off) = self.baro_offset else {
            self.baro_offset = Some(xi.p.z - f.z);
            self.pass_hgt_t = t_m;
            return false;
        };
        let innov = f.z + off - xi.p.z;
        let r = f.sigma * f.sigma;
        let s = self.innov_var(&self.lag.transport(&HRow::one(PO + 2)), r);
        let g = self.cfg.height_gate;
        let ratio = innov * innov / (g * g * s);
        self.st.test_ratio.height = ratio;
        if !(ratio <= 1.0) {
            self.st.height.rejected = self.st.height.rejected.saturating_add(1);
            if t_m.saturating_sub(self.pass_hgt_t) > self.cfg.height_reset_us {
                self.baro_offset = Some(xi.p.z - f.z);
                self.st.height.resets = self.st.height.resets.saturating_add(1);
                self.pass_hgt_t = t_m;
            }
            return false;
        }
        self.pass_hgt_t = t_m;
        let ok = self.fuse_scalar(&self.lag.transport(&HRow::one(PO + 2)), innov, r, dx);
        if ok {
            self.st.height.fused = self.st.height.fused.saturating_add(1);
        }
        ok
    }

    /// Everything finite? If not: back to the last good state, covariance re-initialised.
    fn check_numerics(&mut self) {
        let mut sum = 0.0f32;
        for row in self.p.iter() {
            for v in row.iter() {
                sum += absf(*v);
            }
        }
        let x = self.cur().x;
        let ok = sum.is_finite()
            && nominal_finite(&x)
            && v3_finite(&self.bg)
            && v3_finite(&self.ba)
            && v3_finite(&self.omega);
        if ok {
            self.last_good = Some((x, self.bg, self.ba));
            return;
        }
        self.st.numerical_resets = self.st.numerical_resets.saturating_add(1);
        let t = self.cur().t_us;
        match self.last_good {
            Some((gx, gbg, gba)) if nominal_finite(&gx) => {
                self.bg = gbg;
                self.ba = gba;
                self.omega = V3::zeros();
                self.hreset(t, gx);
                let ps = V3::repeat(self.cfg.init_pos_sigma.max(0.1));
                self.init_covariance(self.cfg.init_yaw_sigma, &ps, None);
            }
            _ => {
                // Nothing good to go back to: re-align.
                let cfg = self.cfg;
                let st = self.st;
                *self = Self::new(cfg);
                self.st = st;
            }
        }
    }

    fn update_health(&mut self) {
        let now = self.now_us;
        let t = self.cur().t_us.max(self.imu_last_t.unwrap_or(0));
        let imu_age = self
            .imu_last_t
            .map(|ti| now.saturating_sub(ti))
            .unwrap_or(u64::MAX);
        let imu_lost = imu_age > self.cfg.imu_timeout_us;
        let aligned = self.aligned;
        let since_any = t.saturating_sub(self.aid_any_t);
        let since_pos = t.saturating_sub(self.aid_pos_t);
        let dr_limit = ((3.0 * self.aid_period_us) as u64).max(self.cfg.dead_reckoning_min_us);
        let src_lost = self
            .last_pos_rx_t
            .map(|tp| t.saturating_sub(tp) > self.cfg.pos_source_lost_us)
            .unwrap_or(true);
        self.health = Health {
            aligned,
            attitude_valid: aligned && !imu_lost,
            velocity_valid: aligned && since_any <= self.cfg.no_aid_timeout_us,
            position_valid: aligned && since_pos <= self.cfg.no_aid_timeout_us,
            dead_reckoning: aligned && since_any > dr_limit,
            imu_lost,
            imu_stuck: self.imu_stuck,
            position_source_lost: src_lost,
            imu_gap: self.imu_gap,
        };
    }

    // ------------------------------------------------------------------------------------
    // Outputs
    // ------------------------------------------------------------------------------------

    /// The estimate at the newest step; `None` until aligned.
    pub fn estimate(&self) -> Option<Estimate> {
        if !self.aligned {
            return None;
        }
        let s = self.cur();
        let q = s.x.q;
        let eta = q.euler();
        let (sf, cf) = crate::math::sin_cos(eta.x);
        let (st, ct0) = crate::math::sin_cos(eta.y);
        let ct = if absf(ct0) < 1.0e-3 { 1.0e-3 } else { ct0 };
        let tt = st / ct;
        let w = self.omega;
        let eta_dot = V3::new(
            w.x + sf * tt * w.y + cf * tt * w.z,
            cf * w.y - sf * w.z,
            (sf * w.y + cf * w.z) / ct,
        );
        Some(Estimate {
            t_us: s.t_us,
            pos: s.x.p,
            vel: s.x.v,
            eta,
            eta_dot,
            omega_body: w,
            quat: [q.w, q.x, q.y, q.z],
        })
    }

    /// Health, as of the last `update`.
    pub fn health(&self) -> Health {
        self.health
    }

    /// True when the vehicle must land (or must not take off): not aligned, position invalid,
    /// or no accepted IMU sample (lost or frozen) for `imu_failsafe_us`.
    pub fn failsafe(&self) -> bool {
        let imu_age = self
            .imu_last_t
            .map(|ti| self.now_us.saturating_sub(ti))
            .unwrap_or(u64::MAX);
        !self.health.aligned || !self.health.position_valid || imu_age > self.cfg.imu_failsafe_us
    }

    /// Diagnostics: test ratios, counters, standard deviations, biases.
    pub fn status(&self) -> Status {
        let mut s = self.st;
        let sd = |i: usize| sqrt(self.p[i][i].max(0.0));
        s.att_sigma = V3::new(sd(TH), sd(TH + 1), sd(TH + 2));
        s.vel_sigma = V3::new(sd(VE), sd(VE + 1), sd(VE + 2));
        s.pos_sigma = V3::new(sd(PO), sd(PO + 1), sd(PO + 2));
        s.gyro_bias = self.bg;
        s.accel_bias = self.ba;
        s.baro_offset = self.baro_offset.unwrap_or(0.0);
        s
    }
}

/// All three standard deviations usable.
fn sigma3_ok(s: &V3) -> bool {
    Estimator::sigma_ok(s.x) && Estimator::sigma_ok(s.y) && Estimator::sigma_ok(s.z)
}

/// Counts a checked fix and stores it: before the alignment in its alignment slot (`slot`,
/// `Some` only then), after it in its queue (the oldest dropped and counted when full).
fn admit<T: Copy, const M: usize>(
    c: SampleCheck,
    f: T,
    counters: &mut FixCounters,
    slot: Option<&mut Option<T>>,
    queue: &mut Ring<T, M>,
) -> SampleCheck {
    if !c.accepted() {
        counters.refused = counters.refused.saturating_add(1);
        return c;
    }
    counters.accepted = counters.accepted.saturating_add(1);
    if let Some(slot) = slot {
        *slot = Some(f);
        return c;
    }
    if queue.push(f) {
        counters.dropped = counters.dropped.saturating_add(1);
        return SampleCheck::AcceptedQueueFull;
    }
    c
}
