//! Reference generators: position, velocity and acceleration (and yaw with its derivatives),
//! in the paper's z-up frame. Time is an integer count of microseconds since the trajectory
//! started; it is turned into seconds only after periodic parts are reduced, so a long run
//! keeps its resolution.

use core::f32::consts::PI;
// Float math comes from nalgebra's traits in no_std; which trait supplies a method depends on
// nalgebra's features, so one of the two can look unused on some builds.
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// One sample of the reference the controller tracks (paper frame, SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSample {
    /// `p*` [m].
    pub pos: Vector3<f32>,
    /// `p*'` [m/s].
    pub vel: Vector3<f32>,
    /// `p*''` [m/s^2].
    pub acc: Vector3<f32>,
    /// `psi*` [rad]. In `Heading` yaw mode the controller uses it only before any motion.
    pub yaw: f32,
    /// `psi*'` [rad/s].
    pub yaw_rate: f32,
    /// `psi*''` [rad/s^2].
    pub yaw_acc: f32,
}

impl ReferenceSample {
    /// Rest at `pos` with heading `yaw`.
    pub fn hold(pos: Vector3<f32>, yaw: f32) -> Self {
        ReferenceSample {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
            yaw,
            yaw_rate: 0.0,
            yaw_acc: 0.0,
        }
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f32>| x.iter().all(|c| c.is_finite());
        v(&self.pos)
            && v(&self.vel)
            && v(&self.acc)
            && self.yaw.is_finite()
            && self.yaw_rate.is_finite()
            && self.yaw_acc.is_finite()
    }
}

/// Quintic rest-to-rest motion (the paper's (57)-(62), generalised to any two points and any
/// duration): zero velocity and acceleration at both ends, yaw blended with the same profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quintic {
    pub start: Vector3<f32>,
    pub end: Vector3<f32>,
    pub yaw_start: f32,
    pub yaw_end: f32,
    /// Duration [us]; at least 1.
    pub duration_us: u64,
}

impl Quintic {
    /// Rest-to-rest move; yaw stays at `yaw`.
    pub fn new(start: Vector3<f32>, end: Vector3<f32>, duration_us: u64, yaw: f32) -> Self {
        Quintic {
            start,
            end,
            yaw_start: yaw,
            yaw_end: yaw,
            duration_us: duration_us.max(1),
        }
    }

    /// Scenario A: (0,0,0) to (5,5,5) m in 10 s, yaw pointing along the displacement (45 deg).
    pub fn scenario_a() -> Self {
        let end = Vector3::new(5.0, 5.0, 5.0);
        Quintic::new(Vector3::zeros(), end, 10_000_000, 5.0f32.atan2(5.0))
    }

    /// Normalised profile `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5` and its first two
    /// derivatives with respect to time.
    fn profile(&self, elapsed_us: u64) -> (f32, f32, f32) {
        if elapsed_us >= self.duration_us {
            return (1.0, 0.0, 0.0);
        }
        let t_f = self.duration_us as f32 * 1e-6;
        let tau = elapsed_us as f32 / self.duration_us as f32;
        let t2 = tau * tau;
        let s = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        let ds = t2 * (30.0 + tau * (-60.0 + 30.0 * tau)) / t_f;
        let dds = tau * (60.0 + tau * (-180.0 + 120.0 * tau)) / (t_f * t_f);
        (s, ds, dds)
    }

    pub fn sample(&self, elapsed_us: u64) -> ReferenceSample {
        let (s, ds, dds) = self.profile(elapsed_us);
        let delta = self.end - self.start;
        let dyaw = self.yaw_end - self.yaw_start;
        ReferenceSample {
            pos: self.start + delta * s,
            vel: delta * ds,
            acc: delta * dds,
            yaw: self.yaw_start + dyaw * s,
            yaw_rate: dyaw * ds,
            yaw_acc: dyaw * dds,
        }
    }
}

/// Scenario B's curve (spec 6.2), shifted to start at `origin`:
/// `x = 2 (1 - cos(2 pi t / Tx))`, `y = 2 sin(2 pi t / Ty)`, `z = climb t`, `psi = yaw`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Helix {
    pub origin: Vector3<f32>,
    /// Amplitudes of the x and y motions [m].
    pub amplitude_x: f32,
    pub amplitude_y: f32,
    /// Periods of the x and y motions [us].
    pub period_x_us: u64,
    pub period_y_us: u64,
    /// Climb rate [m/s].
    pub climb_rate: f32,
    pub yaw: f32,
    /// How long the curve is flown [us]; afterwards the reference holds its end point.
    pub duration_us: u64,
}

impl Helix {
    /// The paper's scenario B: periods 36 s and 18 s, amplitude 2 m, 1 m/s climb, 60 s.
    pub fn scenario_b(origin: Vector3<f32>) -> Self {
        Helix {
            origin,
            amplitude_x: 2.0,
            amplitude_y: 2.0,
            period_x_us: 36_000_000,
            period_y_us: 18_000_000,
            climb_rate: 1.0,
            yaw: 0.0,
            duration_us: 60_000_000,
        }
    }

    pub fn sample(&self, elapsed_us: u64) -> ReferenceSample {
        let t_us = elapsed_us.min(self.duration_us);
        // On the curve up to and including the end time, then holding its end point.
        let moving = elapsed_us <= self.duration_us;
        // Phase from the integer clock reduced modulo the period: exact for any run length.
        let phase = |period_us: u64| {
            let p = period_us.max(1);
            let frac = (t_us % p) as f32 / p as f32;
            (2.0 * PI * frac, 2.0 * PI / (p as f32 * 1e-6))
        };
        let (ax, wx) = phase(self.period_x_us);
        let (ay, wy) = phase(self.period_y_us);
        let (sx, cx) = crate::trig::sin_cos(ax);
        let (sy, cy) = crate::trig::sin_cos(ay);
        let (hx, hy) = (self.amplitude_x, self.amplitude_y);
        let t = t_us as f32 * 1e-6;
        let pos = self.origin + Vector3::new(hx * (1.0 - cx), hy * sy, self.climb_rate * t);
        let (vel, acc) = if moving {
            (
                Vector3::new(hx * wx * sx, hy * wy * cy, self.climb_rate),
                Vector3::new(hx * wx * wx * cx, -hy * wy * wy * sy, 0.0),
            )
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        ReferenceSample {
            pos,
            vel,
            acc,
            yaw: self.yaw,
            yaw_rate: 0.0,
            yaw_acc: 0.0,
        }
    }
}

/// Every reference generator the vehicle knows, as plain data (no trait objects, no heap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trajectory {
    Hold(ReferenceSample),
    Quintic(Quintic),
    Helix(Helix),
}

impl Trajectory {
    /// Sample at `elapsed_us` microseconds after the trajectory started.
    pub fn sample(&self, elapsed_us: u64) -> ReferenceSample {
        match self {
            Trajectory::Hold(s) => *s,
            Trajectory::Quintic(q) => q.sample(elapsed_us),
            Trajectory::Helix(h) => h.sample(elapsed_us),
        }
    }

    /// Duration [us] of the moving part (0 for a hold).
    pub fn duration_us(&self) -> u64 {
        match self {
            Trajectory::Hold(_) => 0,
            Trajectory::Quintic(q) => q.duration_us,
            Trajectory::Helix(h) => h.duration_us,
        }
    }

    /// Fraction of the moving part flown, in `[0, 1]`.
    pub fn progress(&self, elapsed_us: u64) -> f32 {
        match self.duration_us() {
            0 => 1.0,
            d => (elapsed_us.min(d) as f32) / d as f32,
        }
    }
}
