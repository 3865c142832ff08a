//! The geofence in force and its breach prediction (the `GF_ACTION` failsafe's trigger).

use super::params::FlightParams;
use crate::mission::fence::{Braking, Fence};
use crate::trajectory::ReferenceSample;
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Margin added to the predicted stopping distance of the geofence check [m].
pub const FENCE_MARGIN_M: f32 = 0.3;

/// The geofence (zones from the fence plan, limits from the parameters and home) and whether
/// the current breach was acted on.
#[derive(Clone, Debug)]
pub(super) struct GeofenceWatch {
    fence: Fence,
    /// A predicted breach was acted on; cleared when the prediction is inside again.
    latched: bool,
}

impl GeofenceWatch {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        GeofenceWatch {
            fence: Fence::empty(),
            latched: false,
        }
    }

    /// No zones, not latched (in place: the fence is large).
    pub(super) fn reset(&mut self) {
        self.fence.clear();
        self.latched = false;
    }

    pub(super) fn fence(&self) -> &Fence {
        &self.fence
    }

    /// Replaces the zones; the limits are then refreshed by the caller.
    pub(super) fn set_fence(&mut self, fence: Fence) {
        self.fence = fence;
        self.latched = false;
    }

    /// The horizontal and vertical limits around `home` (`GF_MAX_HOR_DIST`, `GF_MAX_VER_DIST`).
    pub(super) fn refresh_limits(&mut self, home: Vector3<f32>, p: &FlightParams) {
        let _ = self
            .fence
            .set_limits(home, p.fence_max_hor_m, p.fence_max_ver_m);
    }

    /// A new predicted breach: the reference's stopping point (braking at the shaper's limits
    /// plus a margin) leaves the fence. True once per breach.
    pub(super) fn new_breach(
        &mut self,
        on_ground: bool,
        r: &ReferenceSample,
        p: &FlightParams,
    ) -> bool {
        if on_ground || self.fence.is_empty() {
            self.latched = false;
            return false;
        }
        let breach = self.fence.predict_breach(&r.pos, &r.vel, &braking(p));
        if !breach {
            self.latched = false;
            return false;
        }
        if self.latched {
            return false;
        }
        self.latched = true;
        true
    }
}

/// How the reference brakes in Hold (the shaper's limits), for the fence prediction.
fn braking(p: &FlightParams) -> Braking {
    let l = &p.shaper;
    Braking {
        h_acc: l.h_acc,
        v_acc: l.v_acc,
        jerk: l.h_jerk.min(l.v_jerk),
        margin_m: FENCE_MARGIN_M,
    }
}
