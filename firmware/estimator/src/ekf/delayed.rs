//! Delayed fusion: the fixes of a tick fused at the time they were taken, in one forward
//! sweep through the history (see the module documentation of `ekf`).

use super::dims::{N, PO, QN, TH, VE};
use super::lag::Lag;
use super::nominal::{propagate, Nominal};
use super::queue::Meas;
use super::Estimator;
use crate::math::{Quat, V3};

/// Fixes handled in one update at most (5 queues).
const MAX_MEAS: usize = 5 * QN;

impl Estimator {
    /// Fuses the queued fixes in one forward sweep through the history (see module doc).
    pub(super) fn fuse_queued(&mut self) {
        let mut list: [Option<Meas>; MAX_MEAS] = [None; MAX_MEAS];
        let n = self.drain_queues(&mut list);
        if n == 0 {
            return;
        }
        sort_by_time(&mut list, n);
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
            sweep = Some(self.fuse_at(m, t_m, sweep, t_cur, last));
        }
        if let Some((pos, x)) = sweep {
            self.repropagate(pos, x, last);
        }
    }

    /// Empties the queues into `list`, kind by kind; the number of fixes taken.
    fn drain_queues(&mut self, list: &mut [Option<Meas>; MAX_MEAS]) -> usize {
        let mut n = 0usize;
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
        n
    }

    /// Fuses one fix taken at `t_m` (inside the history), continuing the sweep from where
    /// the previous fix left it; the sweep's new position and nominal state.
    fn fuse_at(
        &mut self,
        m: &Meas,
        t_m: u64,
        sweep: Option<(usize, Nominal)>,
        t_cur: u64,
        last: usize,
    ) -> (usize, Nominal) {
        // The step at or before t_m (the history is short: linear search from the end).
        let mut j = last;
        while j > 0 && self.hget(j).t_us > t_m {
            j -= 1;
        }
        let (pos, x) = match sweep {
            Some(s) => s,
            None => (j, self.hget(j).x),
        };
        let (pos, mut x) = self.repropagate(pos, x, j);
        let xi = self.state_at(pos, &x, t_m, last);
        // The lag to now, for the row transport and the back-mapping.
        let cur = self.cur().x;
        let g = self.cfg.gravity;
        self.lag = Lag::between(t_m.max(self.hget(pos).t_us), t_cur, &cur, &xi.v, &xi.q, g);
        let lag_inj = Lag::between(self.hget(pos).t_us, t_cur, &cur, &x.v, &x.q, g);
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
        (pos, x)
    }

    /// Re-propagates the nominal `x` at history position `pos` forward to position `to`,
    /// storing each step's state; the position and state reached.
    fn repropagate(&mut self, pos: usize, x: Nominal, to: usize) -> (usize, Nominal) {
        let (mut pos, mut x) = (pos, x);
        while pos < to {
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
        (pos, x)
    }

    /// The state at `t_m`: `x` (at history position `pos`) propagated by the fraction of the
    /// next step's deltas up to `t_m`.
    fn state_at(&self, pos: usize, x: &Nominal, t_m: u64, last: usize) -> Nominal {
        if pos < last {
            let s = *self.hget(pos + 1);
            let span = s.t_us.saturating_sub(self.hget(pos).t_us);
            if span > 0 && t_m > self.hget(pos).t_us {
                let al = (t_m - self.hget(pos).t_us) as f32 / span as f32;
                propagate(
                    x,
                    &(s.dang * al),
                    &(s.dvel * al),
                    s.dt * al,
                    &self.bg,
                    &self.ba,
                    self.cfg.gravity,
                )
            } else {
                *x
            }
        } else {
            *x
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
}

/// Insertion sort of the first `n` fixes by time (stable: position before yaw at equal times).
fn sort_by_time(list: &mut [Option<Meas>; MAX_MEAS], n: usize) {
    let key = |m: &Option<Meas>| m.map(|m| m.t()).unwrap_or(u64::MAX);
    for i in 1..n {
        let mut j = i;
        while j > 0 && key(&list[j - 1]) > key(&list[j]) {
            list.swap(j - 1, j);
            j -= 1;
        }
    }
}
