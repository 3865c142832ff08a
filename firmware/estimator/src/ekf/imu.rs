//! IMU: each sample integrated into the step's deltas (coning and sculling to first order),
//! and the state prediction by those deltas once per filter step.

use super::accum::Accum;
use super::nominal::{propagate, Step};
use super::Estimator;
use crate::math::{absf, v3_bits, v3_finite, Quat, V3};
use crate::types::*;
use crate::ImuSample;

impl Estimator {
    /// One IMU sample (500 Hz). Integrated at once into the step's deltas (or averaged for
    /// the alignment); refused if not finite, not after the previous one, or frozen.
    pub fn push_imu(&mut self, s: &ImuSample) -> SampleCheck {
        if !(v3_finite(&s.gyro) && v3_finite(&s.accel)) {
            self.st.imu.refused_non_finite = self.st.imu.refused_non_finite.saturating_add(1);
            return SampleCheck::RefusedNonFinite;
        }
        if let Some(t) = self.imu_last_t {
            if s.t_us <= t {
                self.st.imu.refused_time_order = self.st.imu.refused_time_order.saturating_add(1);
                return SampleCheck::RefusedTimeOrder;
            }
        }
        // Frozen sensor: N bit-identical samples in a row.
        let gb = v3_bits(&s.gyro);
        let ab = v3_bits(&s.accel);
        let bits = [gb[0], gb[1], gb[2], ab[0], ab[1], ab[2]];
        if bits == self.imu_bits {
            self.imu_repeat = self.imu_repeat.saturating_add(1);
        } else {
            self.imu_repeat = 0;
            self.imu_bits = bits;
        }
        if self.imu_repeat.saturating_add(1) >= self.cfg.imu_stuck_count.max(2) {
            self.imu_stuck = true;
            self.st.imu.refused_frozen = self.st.imu.refused_frozen.saturating_add(1);
            return SampleCheck::RefusedFrozen;
        }
        self.imu_stuck = false;

        let mut check = SampleCheck::Accepted;
        let clip = |v: &V3, lim: f32| absf(v.x) > lim || absf(v.y) > lim || absf(v.z) > lim;
        if clip(&s.gyro, self.cfg.gyro_clip) || clip(&s.accel, self.cfg.accel_clip) {
            self.st.imu.clipped = self.st.imu.clipped.saturating_add(1);
            check = SampleCheck::AcceptedClipped;
        }
        let gap_us = self.imu_last_t.map(|t| s.t_us - t);
        let gap = gap_us.is_some_and(|g| g > self.cfg.imu_gap_us);
        if gap {
            self.st.imu.gaps = self.st.imu.gaps.saturating_add(1);
            check = SampleCheck::AcceptedAfterGap;
        }
        self.imu_gap = gap;
        self.st.imu.accepted = self.st.imu.accepted.saturating_add(1);

        if !self.aligned {
            self.align_sample(s);
        } else if let Some(g_us) = gap_us {
            let dt = g_us.min(self.cfg.imu_max_dt_us) as f32 * 1.0e-6;
            // Trapezoidal (PX4's integrator) unless after a gap.
            let (w, f) = match self.imu_prev {
                Some((pg, pa)) if !gap => ((pg + s.gyro) * 0.5, (pa + s.accel) * 0.5),
                _ => (s.gyro, s.accel),
            };
            let da = w * dt;
            let dv = f * dt;
            // Velocity increment in the step's start frame, at the sample's mid-rotation.
            let dv_mid = dv + da.cross(&dv) * 0.5;
            self.acc.dv += self.acc.dq.rotate(&dv_mid);
            let dq = self.acc.dq.mul(&Quat::from_rotvec(&da));
            self.acc.dq = dq.normalized().unwrap_or(Quat::IDENTITY);
            self.acc.dt += dt;
            self.acc.n += 1;
            self.acc.t_end = s.t_us;
        }
        self.imu_last_t = Some(s.t_us);
        self.imu_prev = Some((s.gyro, s.accel));
        check
    }

    pub(super) fn predict(&mut self) {
        let a = self.acc;
        self.acc = Accum::ZERO;
        let dt = a.dt;
        let dang = a.dq.to_rotvec();
        let dvel = a.dv;
        let x = self.cur().x;
        let r = x.q.rot();
        let dvel_c = dvel - self.ba * dt;
        let dv_w = r * dvel_c;
        self.omega = (dang - self.bg * dt) * (1.0 / dt);
        self.predict_cov(&r, &dv_w, dt);
        let xn = propagate(&x, &dang, &dvel, dt, &self.bg, &self.ba, self.cfg.gravity);
        self.hpush(Step {
            t_us: a.t_end,
            x: xn,
            dang,
            dvel,
            dt,
        });
    }
}
