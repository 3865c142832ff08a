//! The nominal state, one filter step of the history, and the propagation of a state by
//! one step's IMU deltas.

use crate::math::{v3_finite, Quat, V3};

/// Nominal kinematic state (the biases are kept once, current).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Nominal {
    pub(super) q: Quat,
    pub(super) v: V3,
    pub(super) p: V3,
}

/// One filter step in the history: the state after it and the raw IMU deltas that led to it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Step {
    pub(super) t_us: u64,
    pub(super) x: Nominal,
    pub(super) dang: V3,
    pub(super) dvel: V3,
    pub(super) dt: f32,
}

/// Propagates a nominal state by raw deltas, bias-corrected.
#[inline]
pub(super) fn propagate(
    x: &Nominal,
    dang: &V3,
    dvel: &V3,
    dt: f32,
    bg: &V3,
    ba: &V3,
    g: f32,
) -> Nominal {
    let da = dang - bg * dt;
    let dv = dvel - ba * dt;
    let dv_w = x.q.rotate(&dv);
    let v_new = V3::new(x.v.x + dv_w.x, x.v.y + dv_w.y, x.v.z + dv_w.z - g * dt);
    let p_new = x.p + (x.v + v_new) * (0.5 * dt);
    let qn = x.q.mul(&Quat::from_rotvec(&da));
    Nominal {
        q: qn.normalized().unwrap_or(x.q),
        v: v_new,
        p: p_new,
    }
}

pub(super) fn nominal_finite(x: &Nominal) -> bool {
    x.q.is_finite() && v3_finite(&x.v) && v3_finite(&x.p)
}
