//! The sequential scalar update every fix uses: the innovation variance, gain and covariance
//! update, and the injection of the correction.

use super::covariance::{blk, VAR_MIN};
use super::dims::{BA, BG, N, PO, TH, VE};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::math::{clampf, Quat, V3};

impl Estimator {
    /// `H P H^T + r` for a sparse row.
    pub(super) fn innov_var(&self, h: &HRow, r: f32) -> f32 {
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
    pub(super) fn fuse_scalar(&mut self, h: &HRow, innov: f32, r: f32, dx: &mut [f32; N]) -> bool {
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
    pub(super) fn inject(&mut self, x: &mut Nominal, dx: &[f32; N]) {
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
}
