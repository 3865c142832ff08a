//! Barometer fusion: a height with an estimated offset.

use super::dims::{N, PO};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::HeightFix;

impl Estimator {
    /// Barometer: `z_baro + offset` as a height; the offset is set on the first sample
    /// (from the estimate), tracked slowly against the position fixes' height, and re-zeroed
    /// after continuous rejection.
    pub(super) fn fuse_height(
        &mut self,
        f: &HeightFix,
        xi: &Nominal,
        t_m: u64,
        dx: &mut [f32; N],
    ) -> bool {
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
}
