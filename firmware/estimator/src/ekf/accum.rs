//! The IMU deltas accumulated between two filter steps.

use crate::math::{Quat, V3};

/// IMU deltas accumulated since the last step.
#[derive(Clone, Copy, Debug)]
pub(super) struct Accum {
    pub(super) dq: Quat,
    pub(super) dv: V3,
    pub(super) dt: f32,
    pub(super) n: u32,
    pub(super) t_end: u64,
}

impl Accum {
    pub(super) const ZERO: Accum = Accum {
        dq: Quat::IDENTITY,
        dv: V3::new(0.0, 0.0, 0.0),
        dt: 0.0,
        n: 0,
        t_end: 0,
    };
}
