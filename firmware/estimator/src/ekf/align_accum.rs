//! The alignment accumulator: running means at rest and the first fixes.

use crate::math::V3;
use crate::{MagSample, PositionFix, VelocityFix, YawFix};

/// Alignment accumulator (running means at rest).
#[derive(Clone, Copy, Debug)]
pub(super) struct Align {
    pub(super) n: u32,
    pub(super) t_start: u64,
    pub(super) accel: V3,
    pub(super) gyro: V3,
    pub(super) pos: Option<PositionFix>,
    pub(super) vel: Option<VelocityFix>,
    pub(super) yaw: Option<YawFix>,
    pub(super) mag: Option<MagSample>,
}

impl Align {
    pub(super) const EMPTY: Align = Align {
        n: 0,
        t_start: 0,
        accel: V3::new(0.0, 0.0, 0.0),
        gyro: V3::new(0.0, 0.0, 0.0),
        pos: None,
        vel: None,
        yaw: None,
        mag: None,
    };
}
