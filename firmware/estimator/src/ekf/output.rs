//! Outputs: the estimate at the newest step and the diagnostics.

use super::dims::{PO, TH, VE};
use super::Estimator;
use crate::math::{absf, sqrt, V3};
use crate::types::*;

impl Estimator {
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
