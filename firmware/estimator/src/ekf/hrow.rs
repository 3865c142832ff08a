//! The sparse measurement row every fix is fused with.

use super::dims::N;

/// Sparse measurement row: up to 8 (index, value) pairs.
#[derive(Clone, Copy, Debug)]
pub(super) struct HRow {
    pub(super) idx: [usize; 8],
    pub(super) val: [f32; 8],
    pub(super) n: usize,
}

impl HRow {
    pub(super) fn one(i: usize) -> Self {
        let mut h = HRow {
            idx: [0; 8],
            val: [0.0; 8],
            n: 0,
        };
        h.add(i, 1.0);
        h
    }
    pub(super) fn three(i: [usize; 3], v: [f32; 3]) -> Self {
        let mut h = HRow {
            idx: [0; 8],
            val: [0.0; 8],
            n: 0,
        };
        for k in 0..3 {
            h.add(i[k], v[k]);
        }
        h
    }
    /// Adds `v` at state index `i` (merged with an existing entry; ignored when full).
    pub(super) fn add(&mut self, i: usize, v: f32) {
        for k in 0..self.n.min(8) {
            if self.idx[k] == i {
                self.val[k] += v;
                return;
            }
        }
        if self.n < 8 {
            self.idx[self.n] = i % N;
            self.val[self.n] = v;
            self.n += 1;
        }
    }
}
