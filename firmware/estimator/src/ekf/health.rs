//! Health: aiding bookkeeping, the numerical checks with their recovery, the validity flags
//! and the failsafe.

use super::nominal::nominal_finite;
use super::Estimator;
use crate::math::{absf, v3_finite, V3};
use crate::types::*;

impl Estimator {
    /// Notes an aiding fusion at filter time `t_cur` (for dead reckoning and timeouts).
    pub(super) fn note_aid(&mut self, t_cur: u64, position: bool) {
        if t_cur > self.aid_any_t {
            let dtp = (t_cur - self.aid_any_t).min(2_000_000) as f32;
            self.aid_period_us += 0.1 * (dtp - self.aid_period_us);
        }
        self.aid_any_t = t_cur;
        if position {
            self.aid_pos_t = t_cur;
        }
    }

    /// Everything finite? If not: back to the last good state, covariance re-initialised.
    pub(super) fn check_numerics(&mut self) {
        let mut sum = 0.0f32;
        for row in self.p.iter() {
            for v in row.iter() {
                sum += absf(*v);
            }
        }
        let x = self.cur().x;
        let ok = sum.is_finite()
            && nominal_finite(&x)
            && v3_finite(&self.bg)
            && v3_finite(&self.ba)
            && v3_finite(&self.omega);
        if ok {
            self.last_good = Some((x, self.bg, self.ba));
            return;
        }
        self.st.numerical_resets = self.st.numerical_resets.saturating_add(1);
        let t = self.cur().t_us;
        match self.last_good {
            Some((gx, gbg, gba)) if nominal_finite(&gx) => {
                self.bg = gbg;
                self.ba = gba;
                self.omega = V3::zeros();
                self.hreset(t, gx);
                let ps = V3::repeat(self.cfg.init_pos_sigma.max(0.1));
                self.init_covariance(self.cfg.init_yaw_sigma, &ps, None);
            }
            _ => {
                // Nothing good to go back to: re-align.
                let cfg = self.cfg;
                let st = self.st;
                *self = Self::new(cfg);
                self.st = st;
            }
        }
    }

    pub(super) fn update_health(&mut self) {
        let now = self.now_us;
        let t = self.cur().t_us.max(self.imu_last_t.unwrap_or(0));
        let imu_age = self
            .imu_last_t
            .map(|ti| now.saturating_sub(ti))
            .unwrap_or(u64::MAX);
        let imu_lost = imu_age > self.cfg.imu_timeout_us;
        let aligned = self.aligned;
        let since_any = t.saturating_sub(self.aid_any_t);
        let since_pos = t.saturating_sub(self.aid_pos_t);
        let dr_limit = ((3.0 * self.aid_period_us) as u64).max(self.cfg.dead_reckoning_min_us);
        let src_lost = self
            .last_pos_rx_t
            .map(|tp| t.saturating_sub(tp) > self.cfg.pos_source_lost_us)
            .unwrap_or(true);
        self.health = Health {
            aligned,
            attitude_valid: aligned && !imu_lost,
            velocity_valid: aligned && since_any <= self.cfg.no_aid_timeout_us,
            position_valid: aligned && since_pos <= self.cfg.no_aid_timeout_us,
            dead_reckoning: aligned && since_any > dr_limit,
            imu_lost,
            imu_stuck: self.imu_stuck,
            position_source_lost: src_lost,
            imu_gap: self.imu_gap,
        };
    }

    /// Health, as of the last `update`.
    pub fn health(&self) -> Health {
        self.health
    }

    /// True when the vehicle must land (or must not take off): not aligned, position invalid,
    /// or no accepted IMU sample (lost or frozen) for `imu_failsafe_us`.
    pub fn failsafe(&self) -> bool {
        let imu_age = self
            .imu_last_t
            .map(|ti| self.now_us.saturating_sub(ti))
            .unwrap_or(u64::MAX);
        !self.health.aligned || !self.health.position_valid || imu_age > self.cfg.imu_failsafe_us
    }
}
