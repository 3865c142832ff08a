//! The fix queues (a `Ring` per kind), and the fixes of a tick as one kind of value.

use super::Estimator;
use crate::{HeightFix, MagSample, PositionFix, VelocityFix, YawFix};

#[derive(Clone, Copy, Debug)]
pub(super) enum Meas {
    Pos(PositionFix),
    Vel(VelocityFix),
    Yaw(YawFix),
    Height(HeightFix),
    Mag(MagSample),
}

impl Meas {
    pub(super) fn t(&self) -> u64 {
        match self {
            Meas::Pos(f) => f.t_us,
            Meas::Vel(f) => f.t_us,
            Meas::Yaw(f) => f.t_us,
            Meas::Height(f) => f.t_us,
            Meas::Mag(f) => f.t_us,
        }
    }
}

impl Estimator {
    pub(super) fn requeue(&mut self, m: &Meas) {
        let dropped = match *m {
            Meas::Pos(f) => self.q_pos.push(f),
            Meas::Vel(f) => self.q_vel.push(f),
            Meas::Yaw(f) => self.q_yaw.push(f),
            Meas::Height(f) => self.q_hgt.push(f),
            Meas::Mag(f) => self.q_mag.push(f),
        };
        if dropped {
            self.count_dropped(m);
        }
    }

    pub(super) fn count_dropped(&mut self, m: &Meas) {
        let c = match m {
            Meas::Pos(_) => &mut self.st.pos,
            Meas::Vel(_) => &mut self.st.vel,
            Meas::Yaw(_) => &mut self.st.yaw,
            Meas::Height(_) => &mut self.st.height,
            Meas::Mag(_) => &mut self.st.mag,
        };
        c.dropped = c.dropped.saturating_add(1);
    }
}
