//! Position fusion (motion capture, external vision, GNSS), with the reset after continuous
//! rejection and the barometer offset tracking.

use super::dims::{N, PO, VE};
use super::hrow::HRow;
use super::nominal::Nominal;
use super::Estimator;
use crate::math::V3;
use crate::PositionFix;

/// Velocity standard deviation after a reset to zero with the position [m/s].
const RESET_VEL_SIGMA: f32 = 2.0;

impl Estimator {
    pub(super) fn fuse_pos(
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
}
