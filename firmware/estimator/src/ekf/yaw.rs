//! Yaw fusion (motion capture, vision), and the yaw reset it shares with the magnetometer.

use super::dims::{N, TH};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::math::{atan2, wrap_pi};
use crate::YawFix;

impl Estimator {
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

    pub(super) fn fuse_yaw(
        &mut self,
        f: &YawFix,
        xi: &Nominal,
        t_m: u64,
        dx: &mut [f32; N],
    ) -> bool {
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
    pub(super) fn reset_yaw(&mut self, dpsi: f32, var: f32, dx: &mut [f32; N]) {
        self.reset_pending = true;
        dx[TH + 2] = dpsi;
        for j in 0..N {
            self.p[TH + 2][j] = 0.0;
            self.p[j][TH + 2] = 0.0;
        }
        self.p[TH + 2][TH + 2] = var;
    }
}
