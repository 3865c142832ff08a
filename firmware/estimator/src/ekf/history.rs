//! The history ring of filter steps (the newest entry is the current state).

use super::dims::HIST_N;
use super::nominal::{Nominal, Step};
use super::Estimator;
use crate::math::V3;

impl Estimator {
    #[inline]
    fn hidx(&self, i: usize) -> usize {
        (self.hist_head + i) & (HIST_N - 1)
    }

    #[inline]
    pub(super) fn hget(&self, i: usize) -> &Step {
        &self.hist[self.hidx(i)]
    }

    #[inline]
    pub(super) fn hget_mut(&mut self, i: usize) -> &mut Step {
        let k = self.hidx(i);
        &mut self.hist[k]
    }

    #[inline]
    pub(super) fn cur(&self) -> &Step {
        self.hget(self.hist_len.saturating_sub(1))
    }

    pub(super) fn hpush(&mut self, s: Step) {
        if self.hist_len >= HIST_N {
            self.hist_head = (self.hist_head + 1) & (HIST_N - 1);
            self.hist_len = HIST_N - 1;
        }
        let k = self.hidx(self.hist_len);
        self.hist[k] = s;
        self.hist_len += 1;
    }

    pub(super) fn hreset(&mut self, t_us: u64, x: Nominal) {
        self.hist_head = 0;
        self.hist_len = 1;
        self.hist[0] = Step {
            t_us,
            x,
            dang: V3::zeros(),
            dvel: V3::zeros(),
            dt: 0.0,
        };
    }
}
