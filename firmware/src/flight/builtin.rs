//! Built-in trajectories (the paper's helix, rest-to-rest quintics): the request, its checks
//! and the trajectory being flown.

use super::finite::finite3;
use super::params::FlightParams;
use super::refusal::Refusal;
use super::shaper::Shaper;
use crate::control::{wrap_pi, VehicleState};
use crate::trajectory::{Helix, Quintic, ReferenceSample, Trajectory};
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Largest peak acceleration of a rest-to-rest trajectory [m/s^2].
pub const MAX_TRAJECTORY_ACC: f32 = 20.0;
/// Longest rest-to-rest trajectory [us] (one hour).
pub const MAX_TRAJECTORY_US: u64 = 3_600_000_000;
/// A built-in trajectory starts only below this speed (reference and measured) [m/s].
pub const TRAJECTORY_START_SPEED: f32 = 0.3;
/// A request equal to the trajectory started less than this ago [us] is a client's retry
/// (MAVSDK resends a command 3 times 0.5 s apart with the same confirmation number after a
/// lost ACK): accepted again, not restarted.
pub const TRAJECTORY_RETRY_WINDOW_US: u64 = 3_000_000;

/// A built-in trajectory to fly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BuiltIn {
    /// The paper's scenario B curve, [`Helix::scenario_b`], from the current hover position,
    /// yaw kept.
    Helix,
    /// A [`Quintic`] rest-to-rest move from the current hover position to `target` (paper
    /// frame) in `duration_us`; yaw turns (the shortest way) to `yaw`, or is kept if `None`.
    RestToRest {
        target: Vector3<f32>,
        duration_us: u64,
        yaw: Option<f32>,
    },
}

/// Which built-in trajectory is flown (for progress reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuiltInKind {
    Helix,
    RestToRest,
}

impl BuiltIn {
    pub fn kind(&self) -> BuiltInKind {
        match self {
            BuiltIn::Helix => BuiltInKind::Helix,
            BuiltIn::RestToRest { .. } => BuiltInKind::RestToRest,
        }
    }
}

/// A built-in trajectory being flown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Flying {
    traj: Trajectory,
    kind: BuiltInKind,
    /// The request it was started by (a retry of the same request does not restart it).
    request: BuiltIn,
    start_us: u64,
}

/// Nearly at rest: measured and reference speed below [`TRAJECTORY_START_SPEED`].
pub(super) fn at_rest(state: &VehicleState, reference: &ReferenceSample) -> bool {
    state.vel.norm() < TRAJECTORY_START_SPEED && reference.vel.norm() < TRAJECTORY_START_SPEED
}

impl Flying {
    /// The trajectory `request` asks for, from the hover `from` (position and yaw): refused if
    /// it is non-finite, too fast, of zero or absurd duration, or ends beyond `max_distance_m`
    /// of `home`.
    pub(super) fn start(
        request: BuiltIn,
        from: &ReferenceSample,
        home: Vector3<f32>,
        p: &FlightParams,
        now_us: u64,
    ) -> Result<Flying, Refusal> {
        let origin = from.pos;
        let yaw = from.yaw;
        let traj = match request {
            BuiltIn::Helix => {
                let mut h = Helix::scenario_b(origin);
                h.yaw = yaw;
                Trajectory::Helix(h)
            }
            BuiltIn::RestToRest {
                target,
                duration_us,
                yaw: yaw_end,
            } => {
                let d = (target - origin).norm();
                let t = duration_us as f32 * 1e-6;
                let ok = finite3(&target)
                    && yaw_end.is_none_or(|y| y.is_finite())
                    && duration_us > 0
                    && duration_us <= MAX_TRAJECTORY_US
                    && d.is_finite()
                    && 1.875 * d <= p.max_speed_m_s * t
                    && 5.7735 * d <= MAX_TRAJECTORY_ACC * t * t;
                if !ok {
                    return Err(Refusal::InvalidTrajectory);
                }
                let mut q = Quintic::new(origin, target, duration_us, yaw);
                q.yaw_end = yaw + wrap_pi(yaw_end.unwrap_or(yaw) - yaw);
                Trajectory::Quintic(q)
            }
        };
        let end = traj.sample(traj.duration_us()).pos;
        let dist = (end - home).norm();
        if dist.is_nan() || dist > p.max_distance_m {
            return Err(Refusal::InvalidTrajectory);
        }
        Ok(Flying {
            traj,
            kind: request.kind(),
            request,
            start_us: now_us,
        })
    }

    pub(super) fn kind(&self) -> BuiltInKind {
        self.kind
    }

    /// The same request again within [`TRAJECTORY_RETRY_WINDOW_US`] of the start.
    pub(super) fn is_retry(&self, request: BuiltIn, now_us: u64) -> bool {
        self.request == request && now_us.saturating_sub(self.start_us) < TRAJECTORY_RETRY_WINDOW_US
    }

    /// One tick: the shaper is set onto the trajectory's sample. The fraction flown, or None
    /// when the trajectory has ended.
    pub(super) fn follow(&self, now_us: u64, shaper: &mut Shaper) -> Option<f32> {
        let elapsed = now_us.saturating_sub(self.start_us);
        let duration = self.traj.duration_us();
        let done = elapsed >= duration;
        let s = self.traj.sample(elapsed.min(duration));
        if shaper.reset(&s).is_err() {
            shaper.step();
        }
        if done {
            return None;
        }
        Some(self.traj.progress(elapsed))
    }
}
