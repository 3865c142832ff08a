//! Alignment at rest: tilt from gravity, heading from a yaw fix or the magnetometer, the
//! position (and velocity) from the first fixes.

use super::accum::Accum;
use super::nominal::{nominal_finite, Nominal};
use super::Estimator;
use crate::math::{absf, atan2, clampf, sqrt, wrap_pi, Quat, V3};
use crate::ImuSample;

impl Estimator {
    pub(super) fn align_sample(&mut self, s: &ImuSample) {
        let g = self.cfg.gravity;
        let an = s.accel.norm();
        let at_rest =
            absf(an - g) < self.cfg.align_accel_tol && s.gyro.norm() < self.cfg.align_gyro_max;
        let a = &mut self.align;
        if !at_rest {
            a.n = 0;
            return;
        }
        if a.n == 0 {
            a.t_start = s.t_us;
            a.accel = V3::zeros();
            a.gyro = V3::zeros();
        }
        // Running mean, the weight floored (an exponential mean after 2000 samples).
        a.n = a.n.saturating_add(1).min(2000);
        let k = 1.0 / a.n as f32;
        a.accel += (s.accel - a.accel) * k;
        a.gyro += (s.gyro - a.gyro) * k;
    }

    pub(super) fn try_align(&mut self) {
        let a = self.align;
        let Some(t_imu) = self.imu_last_t else { return };
        if a.n == 0 || t_imu.saturating_sub(a.t_start) < self.cfg.align_us {
            return;
        }
        let Some(pos) = a.pos else { return };
        // Tilt from gravity: f_body = R^T (0, 0, g).
        let f = a.accel;
        let phi = atan2(f.y, f.z);
        let theta = atan2(-f.x, sqrt(f.y * f.y + f.z * f.z));
        let (psi, yaw_sigma) = if let Some(y) = a.yaw {
            (wrap_pi(y.psi), y.sigma.max(1.0e-3))
        } else if let Some(m) = a.mag {
            let tilt = Quat::from_euler(phi, theta, 0.0);
            let h = tilt.rotate(&m.field);
            let r = self.cfg.mag_world_field;
            if h.x * h.x + h.y * h.y < 1.0e-8 || r.x * r.x + r.y * r.y < 1.0e-8 {
                return;
            }
            (
                wrap_pi(atan2(r.y, r.x) - atan2(h.y, h.x)),
                self.cfg.mag_heading_sigma,
            )
        } else {
            return;
        };
        let q = Quat::from_euler(phi, theta, psi);
        let v = a.vel.map(|v| v.vel).unwrap_or_else(V3::zeros);
        let x = Nominal { q, v, p: pos.pos };
        if !nominal_finite(&x) {
            return;
        }
        self.bg = if self.cfg.align_gyro_bias_from_rest {
            let l = self.cfg.gyro_bias_limit;
            a.gyro.map(|b| clampf(b, -l, l))
        } else {
            V3::zeros()
        };
        self.ba = V3::zeros();
        self.hreset(t_imu, x);
        self.init_covariance(yaw_sigma, &pos.sigma, a.vel.map(|v| v.sigma));
        self.aligned = true;
        self.acc = Accum::ZERO;
        self.omega = V3::zeros();
        self.last_good = Some((x, self.bg, self.ba));
        self.pass_pos_t = t_imu;
        self.pass_vel_t = t_imu;
        self.pass_yaw_t = t_imu;
        self.pass_mag_t = t_imu;
        self.pass_hgt_t = t_imu;
        self.aid_pos_t = t_imu;
        self.aid_any_t = t_imu;
        self.baro_offset = None;
        self.st.alignments = self.st.alignments.saturating_add(1);
    }
}
