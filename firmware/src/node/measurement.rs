//! One sensor sample as the estimator takes it, whichever path it came by (a leaf: the sensing
//! path and the failure injection both use it).

use smh_estimator::{HeightFix, ImuSample, MagSample, PositionFix, VelocityFix, YawFix};

/// One sensor sample for the estimator (paper frame, stamped when taken).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement {
    Imu(ImuSample),
    Position(PositionFix),
    Velocity(VelocityFix),
    Yaw(YawFix),
    Height(HeightFix),
    Mag(MagSample),
}
