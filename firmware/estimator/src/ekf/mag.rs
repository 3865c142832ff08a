//! Magnetometer fusion, as a heading.

use super::dims::{N, TH};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::math::{atan2, wrap_pi};
use crate::MagSample;

impl Estimator {
    /// Magnetometer as a heading: the body field rotated to the world with the estimate,
    /// its horizontal direction against the configured world field's. For a world-frame
    /// error, `innov = dtheta_z - (mx mz dtheta_x + my mz dtheta_y) / (mx^2 + my^2)` (the
    /// inclination makes tilt errors show as heading: that is in H).
    pub(super) fn fuse_mag(
        &mut self,
        f: &MagSample,
        xi: &Nominal,
        t_m: u64,
        dx: &mut [f32; N],
    ) -> bool {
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
}
