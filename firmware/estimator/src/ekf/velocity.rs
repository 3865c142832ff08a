//! Velocity fusion (GNSS), with the reset after continuous rejection.

use super::dims::{N, VE};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::math::V3;
use crate::VelocityFix;

impl Estimator {
    pub(super) fn fuse_vel(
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
}
