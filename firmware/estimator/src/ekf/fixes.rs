//! Fix intake: the checks every fix gets (values, sigma, time against the history), then
//! its alignment slot or its queue.

use super::dims::HIST_N;
use super::ring::Ring;
use super::Estimator;
use crate::math::{v3_bits, v3_finite, V3};
use crate::types::*;
use crate::{HeightFix, MagSample, PositionFix, VelocityFix, YawFix};

impl Estimator {
    /// Common time checks of a fix against the IMU clock and the history.
    fn check_time(&self, t_us: u64) -> Result<(), SampleCheck> {
        let newest = match self.imu_last_t {
            Some(t) => t,
            None => return Err(SampleCheck::RefusedFuture),
        };
        if t_us > newest.saturating_add(self.cfg.future_slack_us) {
            return Err(SampleCheck::RefusedFuture);
        }
        let oldest = if self.aligned {
            self.hget(0).t_us
        } else {
            newest.saturating_sub((HIST_N as u64 - 1) * 10_000)
        };
        if t_us < oldest {
            return Err(SampleCheck::RefusedTooOld);
        }
        Ok(())
    }

    fn sigma_ok(s: f32) -> bool {
        s.is_finite() && s > 0.0
    }

    /// A position fix (motion capture, vision, GNSS): checked and queued.
    pub fn push_position(&mut self, f: &PositionFix) -> SampleCheck {
        let c = self.check_position(f);
        if c.accepted() {
            self.last_pos_rx_t = Some(f.t_us);
        }
        let slot = (!self.aligned).then_some(&mut self.align.pos);
        admit(c, *f, &mut self.st.pos, slot, &mut self.q_pos)
    }

    fn check_position(&mut self, f: &PositionFix) -> SampleCheck {
        let c = self.check_fix(v3_finite(&f.pos), sigma3_ok(&f.sigma), f.t_us);
        if !c.accepted() {
            return c;
        }
        let bits = v3_bits(&f.pos);
        if self.last_pos_bits == Some(bits) {
            return SampleCheck::RefusedFrozen;
        }
        self.last_pos_bits = Some(bits);
        SampleCheck::Accepted
    }

    /// The checks every fix gets: finite values, a usable sigma, a time inside the history.
    fn check_fix(&self, finite: bool, sigma_ok: bool, t_us: u64) -> SampleCheck {
        if !finite {
            SampleCheck::RefusedNonFinite
        } else if !sigma_ok {
            SampleCheck::RefusedSigma
        } else {
            match self.check_time(t_us) {
                Err(e) => e,
                Ok(()) => SampleCheck::Accepted,
            }
        }
    }

    /// A velocity fix (GNSS): checked and queued.
    pub fn push_velocity(&mut self, f: &VelocityFix) -> SampleCheck {
        let c = self.check_fix(v3_finite(&f.vel), sigma3_ok(&f.sigma), f.t_us);
        let slot = (!self.aligned).then_some(&mut self.align.vel);
        admit(c, *f, &mut self.st.vel, slot, &mut self.q_vel)
    }

    /// A yaw fix (motion capture, vision): checked and queued.
    pub fn push_yaw(&mut self, f: &YawFix) -> SampleCheck {
        let c = self.check_fix(f.psi.is_finite(), Self::sigma_ok(f.sigma), f.t_us);
        let slot = (!self.aligned).then_some(&mut self.align.yaw);
        admit(c, *f, &mut self.st.yaw, slot, &mut self.q_yaw)
    }

    /// A barometric height: checked and queued (not used for the alignment: dropped before).
    pub fn push_height(&mut self, f: &HeightFix) -> SampleCheck {
        let c = self.check_fix(f.z.is_finite(), Self::sigma_ok(f.sigma), f.t_us);
        let mut unused = None;
        let slot = (!self.aligned).then_some(&mut unused);
        admit(c, *f, &mut self.st.height, slot, &mut self.q_hgt)
    }

    /// A magnetometer sample: checked and queued (fused as a heading). A field of (nearly)
    /// zero length is a dead sensor: refused as frozen.
    pub fn push_mag(&mut self, f: &MagSample) -> SampleCheck {
        let n2 = f.field.norm_squared();
        let c = if v3_finite(&f.field) && n2.is_finite() && n2 < 1.0e-6 {
            SampleCheck::RefusedFrozen
        } else {
            self.check_fix(v3_finite(&f.field) && n2.is_finite(), true, f.t_us)
        };
        let slot = (!self.aligned).then_some(&mut self.align.mag);
        admit(c, *f, &mut self.st.mag, slot, &mut self.q_mag)
    }
}

/// All three standard deviations usable.
fn sigma3_ok(s: &V3) -> bool {
    Estimator::sigma_ok(s.x) && Estimator::sigma_ok(s.y) && Estimator::sigma_ok(s.z)
}

/// Counts a checked fix and stores it: before the alignment in its alignment slot (`slot`,
/// `Some` only then), after it in its queue (the oldest dropped and counted when full).
fn admit<T: Copy, const M: usize>(
    c: SampleCheck,
    f: T,
    counters: &mut FixCounters,
    slot: Option<&mut Option<T>>,
    queue: &mut Ring<T, M>,
) -> SampleCheck {
    if !c.accepted() {
        counters.refused = counters.refused.saturating_add(1);
        return c;
    }
    counters.accepted = counters.accepted.saturating_add(1);
    if let Some(slot) = slot {
        *slot = Some(f);
        return c;
    }
    if queue.push(f) {
        counters.dropped = counters.dropped.saturating_add(1);
        return SampleCheck::AcceptedQueueFull;
    }
    c
}
