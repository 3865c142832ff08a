//! Finiteness checks of vectors and vehicle states, shared by the manager and its parts.

use crate::control::VehicleState;
use nalgebra::Vector3;

pub(super) fn finite3(v: &Vector3<f32>) -> bool {
    v.iter().all(|c| c.is_finite())
}

pub(super) fn state_finite(s: &VehicleState) -> bool {
    finite3(&s.pos) && finite3(&s.vel) && finite3(&s.eta) && finite3(&s.eta_dot)
}
