//! The covariance: its initialisation, prediction by blocks, bounds and block resets.

use super::dims::{BA, BG, N, PO, TH, VE};
use super::Estimator;
use crate::math::{clampf, V3};
use nalgebra::Matrix3;

/// Variance bounds per block (attitude, velocity, position, gyro bias, accel bias).
pub(super) const VAR_MIN: [f32; 5] = [1.0e-12, 1.0e-10, 1.0e-10, 1.0e-14, 1.0e-12];
const VAR_MAX: [f32; 5] = [1.0, 1.0e4, 1.0e8, 1.0e-2, 1.0];

#[inline]
pub(super) fn blk(i: usize) -> usize {
    // Block of a state index (0..5), for the variance bounds.
    (i / 3).min(4)
}

impl Estimator {
    pub(super) fn init_covariance(
        &mut self,
        yaw_sigma: f32,
        pos_sigma: &V3,
        vel_sigma: Option<V3>,
    ) {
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

    /// `P = F P F^T + Q` by blocks, `F = I + G`, G's blocks: `(TH,BG) = B`, `(VE,TH) = A`,
    /// `(VE,BA) = B`, `(PO,VE) = dt I`, with `B = -R dt`, `A = -[R dvel]x`.
    pub(super) fn predict_cov(&mut self, r: &Matrix3<f32>, dv_w: &V3, dt: f32) {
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
    pub(super) fn bound_diag(&mut self) {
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

    /// Zeroes the rows and columns of a block and sets its variances.
    pub(super) fn reset_block(&mut self, b: usize, var: &V3) {
        self.reset_pending = true;
        for i in 0..3 {
            for j in 0..N {
                self.p[b + i][j] = 0.0;
                self.p[j][b + i] = 0.0;
            }
            self.p[b + i][b + i] = var[i];
        }
    }
}
