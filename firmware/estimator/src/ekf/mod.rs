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
//!
//! # Layout
//! As PX4's EKF2, one file per job: `history` (the history ring), `imu` (IMU integration
//! and the state prediction), `covariance` (its prediction and maintenance), `fusion` (the
//! sequential scalar update every fix uses), `delayed` (the sweep that fuses the queued
//! fixes at their times), one file per fix kind (`position`, `velocity`, `yaw`, `mag`,
//! `baro`), `fixes` and `queue` (the checks and queues a fix goes through), `align`,
//! `health`, `output`. Each is an `impl Estimator` block. The data they share are leaves
//! that use nothing of `ekf`: `dims` (state indices, history and queue lengths), `nominal`
//! (nominal state, history step, propagation), `hrow` (sparse measurement row), `lag` (the
//! transition of a delayed fix), `accum` (IMU deltas), `ring` (fix queue), `align_accum`
//! (alignment means). This file uses only those, so the children may use `Estimator`
//! without an import cycle.

use crate::config::EstimatorConfig;
use crate::math::{Quat, V3};
use crate::types::*;
use crate::{HeightFix, MagSample, PositionFix, VelocityFix, YawFix};

// The leaf data the `Estimator` is made of (they use nothing of `ekf` but each other).
mod accum;
mod align_accum;
mod dims;
mod hrow;
mod lag;
mod nominal;
mod ring;

// The jobs of the `Estimator`, each an `impl Estimator` block; `ekf` uses none of them, so
// they may use `super::Estimator`.
mod align;
mod baro;
mod covariance;
mod delayed;
mod fixes;
mod fusion;
mod health;
mod history;
mod imu;
mod mag;
mod output;
mod position;
mod queue;
mod velocity;
mod yaw;

use accum::Accum;
use align_accum::Align;
use dims::{Mat, HIST_N, N, QN};
use lag::Lag;
use nominal::{Nominal, Step};
use ring::Ring;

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
}
