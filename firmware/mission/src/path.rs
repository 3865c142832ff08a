//! One smooth, time-parametrised reference through a run of mission waypoints.
//!
//! Instead of flying a chain of steps (stop-and-go, or re-targeting a filter at every
//! waypoint), a run of waypoints becomes ONE reference `p(t)` with exact `p'` and `p''`
//! (analytic, not differenced), C^2 (position, velocity and acceleration continuous; jerk
//! bounded but allowed to jump), within speed, acceleration and jerk limits, with rounded
//! corners at fly-through waypoints. Paper frame (x North, y West, z Up), SI units; time is an
//! integer count of microseconds from the start of the path.
//!
//! # Construction
//! Straight legs joined by corner blends, made of a single kind of piece: over a duration `T`
//! the velocity goes from `v0` to `v1` along the smoothstep `s(tau) = 3 tau^2 - 2 tau^3`:
//!
//! ```text
//! p(t) = p0 + v0 t + (v1 - v0) T (tau^3 - tau^4 / 2),   tau = t / T
//! p'   = v0 + (v1 - v0) (3 tau^2 - 2 tau^3)
//! p''  = (v1 - v0) 6 tau (1 - tau) / T          (zero at both ends, peak 1.5 |dv| / T)
//! p''' = (v1 - v0) (6 - 12 tau) / T^2           (peak 6 |dv| / T^2 at the ends)
//! p(T) = p0 + (v0 + v1) T / 2
//! ```
//!
//! A cruise is `v0 = v1`, a speed ramp has `v0`, `v1` along the leg, a corner has them along
//! the two legs. Why one piece: every join then has zero acceleration on both sides, so C^2
//! holds by construction, and there is a single formula to get right.
//!
//! **Corner** at a fly-through point `C` between unit leg directions `u_in`, `u_out` (turn
//! angle `alpha`, `s = sin(alpha/2) = |u_out - u_in| / 2`), corner speed `v_c`, half-length
//! `d`: the piece starts at `C - d u_in` with `v_c u_in`, ends at `C + d u_out` with
//! `v_c u_out`, `T = 2 d / v_c`. Then (checked numerically for all angles) the closest
//! approach is at `tau = 1/2`, `p - C = (3/16) d (u_out - u_in)`:
//!
//! ```text
//! corner distance   e   = (3/8) d s
//! peak acceleration a   = 1.5 |dv| / T = 1.5 v_c^2 s / d
//! peak jerk         j   = 6 |dv| / T^2 = 3 v_c^3 s / d^2
//! ```
//!
//! so, with `a_c = min(h_acc, v_acc)` (the blend's acceleration turns, so the smaller limit
//! is used for its magnitude), the jerk limit `j`, the acceptance radius `R` and the legs'
//! speed limits `v_leg`:
//!
//! ```text
//! d_needed(v) = max(1.5 v^2 s / a_c, sqrt(3 v^3 s / j))        half-length speed v needs
//! d           = min(0.4 L_in, 0.4 L_out, 8 R / (3 s), d_needed(min(v_leg_in, v_leg_out)))
//! v_c         = min(v_leg_in, v_leg_out, sqrt(2 a_c d / (3 s)), cbrt(j d^2 / (3 s)))
//! ```
//!
//! then the passes below may lower `v_c`, and `d` finally shrinks to `d_needed(v_c)`. At the
//! radius bound `v_c^2 = 16 a_c R / (9 s^2)`: like PX4's
//! `v = sqrt(MPC_XY_TRAJ_P a R tan(alpha'/2))`, the corner speed follows from the acceptance
//! radius, the turn angle and the acceleration limit, and it is the leg speed when the corner
//! is gentle enough. Improvements over "use the whole radius": the blend is only as long as
//! its speed needs, so the path stays as close to the waypoint as the limits allow; `d <= 0.4`
//! of each leg keeps a fifth of every leg straight for speed changes. Inside the corner the
//! velocity runs along the chord between the two leg velocities, so the speed dips to
//! `v_c cos(alpha/2)` at the middle. A turn of more than [`STOP_TURN_DEG`] (a reversal) is a
//! stop at the point.
//!
//! **Straight parts** (between blends or stops) run from `v0` to `v1` through a peak speed:
//! ramp, cruise, ramp, each ramp over `T_r = max(1.5 |dv| / a, sqrt(6 |dv| / j))` (so its peak
//! acceleration and jerk are within the limits) covering `(va + vb) T_r / 2`. Corner speeds are
//! first made feasible by a backward then a forward pass (each leg can change between its end
//! speeds within its straight length); a corner left slower than [`MIN_CORNER_SPEED_M_S`]
//! becomes a stop and the passes run again. The peak speed is the largest one whose two ramps
//! fit (bisection on the float's bit pattern: exact to one ulp in 32 steps for any range).
//!
//! **Limits along a leg** of unit direction `u`: speed `min(speed_h / |u_h|, up / u_z` or
//! `down / -u_z)`, acceleration `min(h_acc / |u_h|, v_acc / |u_z|)`, jerk the one limit on the
//! magnitude. In a corner the velocity stays a convex combination of the two legs' end
//! velocities, so its horizontal and vertical speeds stay within those of the legs.
//!
//! **Time**: every piece lasts a whole number of microseconds. Ramp durations are rounded up
//! (limits still hold) and the ramp distances are computed from the rounded durations; a
//! corner's half-length is re-derived from its rounded duration (`d = v_c T / 2`) so corners
//! stay exact (their distance may grow by `v_c * 0.2 us` for it). Only a cruise's rounding
//! remains: its end misses the next piece's start by at most `v * 0.5 us` (5 um at 10 m/s),
//! below f32 resolution of positions a few tens of metres from the origin. Each piece is
//! anchored at its planned point, so this never accumulates.
//!
//! Hold times are not part of the path: a stop point is reached at rest and left at once;
//! the caller holds (e.g. plans the next run after the hold).

// Float math comes from nalgebra's traits in no_std; which trait supplies a method depends on
// nalgebra's features, so one of the two can look unused on some builds.
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector3};

/// Waypoints per path.
pub const MAX_PATH_POINTS: usize = 16;
/// Pieces per path: at most three per leg (ramp, cruise, ramp) and one per corner.
pub const MAX_PATH_PIECES: usize = 4 * MAX_PATH_POINTS;
/// Longest path [us] (about 27.8 h); longer plans are refused as out of range.
pub const MAX_PATH_DURATION_US: u64 = 100_000_000_000;
/// A point closer than this to the previous one is the same point (no leg) [m]: a leg that
/// short has no meaningful direction in f32.
pub const MERGE_DISTANCE_M: f32 = 1e-4;
/// Turns sharper than this are stops (a reversal is not cut as a hairpin) [deg].
pub const STOP_TURN_DEG: f32 = 170.0;
/// Corners the limits would let through slower than this become stops [m/s].
pub const MIN_CORNER_SPEED_M_S: f32 = 0.01;

/// cos(STOP_TURN_DEG).
const STOP_TURN_COS: f32 = -0.984_807_8;
/// Largest share of a leg a corner blend may take at each end.
const BLEND_LEG_FRACTION: f32 = 0.4;

/// Speed, acceleration and jerk limits of a path (all finite and > 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathLimits {
    /// Horizontal cruise speed (MPC_XY_CRUISE / DO_CHANGE_SPEED); caps every point's speed.
    pub cruise_m_s: f32,
    /// Climb speed limit [m/s].
    pub up_m_s: f32,
    /// Descent speed limit [m/s].
    pub down_m_s: f32,
    /// Horizontal acceleration limit [m/s^2].
    pub h_acc: f32,
    /// Vertical acceleration limit [m/s^2].
    pub v_acc: f32,
    /// Jerk limit on the magnitude [m/s^3] (PX4 MPC_JERK_AUTO).
    pub jerk: f32,
}

impl PathLimits {
    fn check(&self) -> Result<(), PathError> {
        let all = [
            self.cruise_m_s,
            self.up_m_s,
            self.down_m_s,
            self.h_acc,
            self.v_acc,
            self.jerk,
        ];
        if !all.iter().all(|x| x.is_finite()) {
            return Err(PathError::NotFinite);
        }
        if !all.iter().all(|&x| x > 0.0) {
            return Err(PathError::BadLimits);
        }
        Ok(())
    }
}

/// One waypoint of a path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPoint {
    pub pos: Vector3<f32>,
    /// Come to rest here (hold time > 0, autocontinue off, or an explicit stop). The LAST point
    /// is always a stop.
    pub stop: bool,
    /// Largest allowed distance of the rounded corner from this waypoint [m] (the mission
    /// item's acceptance radius; > 0).
    pub acceptance_radius_m: f32,
    /// Cruise speed on the leg that ENDS at this point [m/s] (> 0), horizontal, capped by
    /// [`PathLimits::cruise_m_s`].
    pub speed_m_s: f32,
}

impl PathPoint {
    /// A fly-through point.
    pub fn fly(pos: Vector3<f32>, acceptance_radius_m: f32, speed_m_s: f32) -> Self {
        PathPoint {
            pos,
            stop: false,
            acceptance_radius_m,
            speed_m_s,
        }
    }

    /// A point reached at rest.
    pub fn stop(pos: Vector3<f32>, acceptance_radius_m: f32, speed_m_s: f32) -> Self {
        PathPoint {
            stop: true,
            ..PathPoint::fly(pos, acceptance_radius_m, speed_m_s)
        }
    }
}

/// Why a path cannot be planned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathError {
    /// No points.
    Empty,
    /// More than [`MAX_PATH_POINTS`] points.
    TooManyPoints,
    /// A NaN or infinite number in the start, a point or the limits.
    NotFinite,
    /// A limit is zero or negative.
    BadLimits,
    /// A point's acceptance radius or speed is zero or negative.
    BadPoint,
    /// The numbers are too large for f32 or the path would last longer than
    /// [`MAX_PATH_DURATION_US`].
    OutOfRange,
}

/// The reference at one instant (paper frame, SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathSample {
    pub pos: Vector3<f32>,
    pub vel: Vector3<f32>,
    pub acc: Vector3<f32>,
}

/// One piece: the velocity blends from `v0` to `v1` over `dur_us` (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Piece {
    t0_us: u64,
    /// At least 1.
    dur_us: u64,
    p0: Vector3<f32>,
    v0: Vector3<f32>,
    v1: Vector3<f32>,
}

impl Piece {
    const ZERO: Piece = Piece {
        t0_us: 0,
        dur_us: 0,
        p0: Vector3::new(0.0, 0.0, 0.0),
        v0: Vector3::new(0.0, 0.0, 0.0),
        v1: Vector3::new(0.0, 0.0, 0.0),
    };

    fn sample(&self, elapsed_us: u64) -> PathSample {
        let big_t = us_to_s(self.dur_us);
        let t = us_to_s(elapsed_us.min(self.dur_us));
        let tau = (t / big_t).clamp(0.0, 1.0);
        let (tau2, tau3) = (tau * tau, tau * tau * tau);
        let dv = self.v1 - self.v0;
        // The velocity as a convex combination (s clamped against rounding past 1): each
        // component stays between its end values, so a ramp to rest never reverses.
        let s = (3.0 * tau2 - 2.0 * tau3).clamp(0.0, 1.0);
        PathSample {
            pos: self.p0 + self.v0 * t + dv * (big_t * (tau3 - 0.5 * tau3 * tau)),
            vel: self.v0 * (1.0 - s) + self.v1 * s,
            acc: dv * (6.0 * tau * (1.0 - tau) / big_t),
        }
    }

    fn is_finite(&self) -> bool {
        let f = |v: &Vector3<f32>| v.iter().all(|c| c.is_finite());
        f(&self.p0) && f(&self.v0) && f(&self.v1)
    }
}

/// A planned path: pieces in fixed storage (no heap), plus per-point bookkeeping (about
/// 3.8 kB, plain `Copy` data).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Path {
    pieces: [Piece; MAX_PATH_PIECES],
    n_pieces: usize,
    passed_us: [u64; MAX_PATH_POINTS],
    corner_m: [f32; MAX_PATH_POINTS],
    n_points: usize,
    end: Vector3<f32>,
    duration_us: u64,
}

/// A waypoint after merging duplicates.
#[derive(Clone, Copy, Debug, Default)]
struct Vertex {
    pos: Vector3<f32>,
    stop: bool,
    radius: f32,
    /// Horizontal speed on the leg ending here.
    speed_h: f32,
}

/// The straight line ending at a vertex.
#[derive(Clone, Copy, Debug, Default)]
struct Leg {
    u: Vector3<f32>,
    len: f32,
    v_max: f32,
    a_max: f32,
}

impl Path {
    /// A path of no pieces: rest at the origin.
    pub const EMPTY: Path = Path {
        pieces: [Piece::ZERO; MAX_PATH_PIECES],
        n_pieces: 0,
        passed_us: [0; MAX_PATH_POINTS],
        corner_m: [0.0; MAX_PATH_POINTS],
        n_points: 0,
        end: Vector3::new(0.0, 0.0, 0.0),
        duration_us: 0,
    };

    /// Plans from rest at `start` through `points` (ending at rest at the last one).
    pub fn plan(
        start: Vector3<f32>,
        points: &[PathPoint],
        limits: &PathLimits,
    ) -> Result<Path, PathError> {
        let mut path = Path::EMPTY;
        path.plan_into(start, points, limits)?;
        Ok(path)
    }

    /// [`Path::plan`] written in place (a path is 3.6 KB: the flight controller plans into its
    /// own slot rather than through copies on a small stack). On an error `self` is left
    /// empty.
    #[inline(never)]
    pub fn plan_into(
        &mut self,
        start: Vector3<f32>,
        points: &[PathPoint],
        limits: &PathLimits,
    ) -> Result<(), PathError> {
        self.n_pieces = 0;
        self.n_points = 0;
        self.duration_us = 0;
        self.end = start;
        let r = self.plan_checked(start, points, limits);
        if r.is_err() {
            self.n_pieces = 0;
            self.n_points = 0;
            self.duration_us = 0;
            self.end = start;
        }
        r
    }

    /// The plan, on inputs not yet checked.
    fn plan_checked(
        &mut self,
        start: Vector3<f32>,
        points: &[PathPoint],
        limits: &PathLimits,
    ) -> Result<(), PathError> {
        check_points(start, points, limits)?;
        let route = Route::new(start, points, limits)?;
        let a_c = limits.h_acc.min(limits.v_acc);
        let jerk = limits.jerk;
        let mut corners = Corners::plan(&route, a_c, jerk);
        corners.limit_speeds(&route, jerk);
        corners.round_blends(route.nv, a_c, jerk);

        // Pieces.
        self.n_pieces = 0;
        self.passed_us = [0; MAX_PATH_POINTS];
        self.corner_m = [0.0; MAX_PATH_POINTS];
        self.n_points = points.len();
        self.end = route.vx[route.nv - 1].pos;
        self.duration_us = 0;
        let mut passed = [0u64; NV_MAX];
        let t = self.push_legs(&route, &corners, jerk, &mut passed)?;
        if t > MAX_PATH_DURATION_US || !self.pieces[..self.n_pieces].iter().all(Piece::is_finite) {
            return Err(PathError::OutOfRange);
        }
        self.duration_us = t;
        let c = &corners;
        for (k, &j) in route.vertex_of.iter().enumerate().take(points.len()) {
            self.passed_us[k] = passed[j];
            self.corner_m[k] = if c.fly[j] {
                0.375 * c.d[j] * c.sh[j]
            } else {
                0.0
            };
        }
        Ok(())
    }

    /// Appends the pieces of every leg (accelerate, cruise, decelerate) and of every corner
    /// flown through; when the reference passes each vertex goes to `passed`. The duration.
    fn push_legs(
        &mut self,
        route: &Route,
        c: &Corners,
        jerk: f32,
        passed: &mut [u64; NV_MAX],
    ) -> Result<u64, PathError> {
        let (vx, legs, v, d) = (&route.vx, &route.legs, &c.v, &c.d);
        let mut t = 0u64;
        for j in 1..route.nv {
            let leg = legs[j];
            let u = leg.u;
            let s_pos = vx[j - 1].pos + u * d[j - 1];
            let e_pos = vx[j].pos - u * d[j];
            let ls = (leg.len - d[j - 1] - d[j]).max(0.0);
            let (v0, v1) = (v[j - 1], v[j]);
            let dist = |a: f32, b: f32| ramp_dist(a, b, leg.a_max, jerk);
            let vp = bisect_max(v0.max(v1), leg.v_max, |vp| {
                dist(v0, vp) + dist(vp, v1) <= ls
            });
            let (d1, d2) = (dist(v0, vp), dist(vp, v1));
            let t1 = ramp_us((vp - v0).abs(), leg.a_max, jerk);
            let tc = if vp > 0.0 {
                round_us((ls - d1 - d2).max(0.0) / vp)
            } else {
                0
            };
            let t2 = ramp_us((vp - v1).abs(), leg.a_max, jerk);
            self.push(t, t1, s_pos, u * v0, u * vp)?;
            t = t.saturating_add(t1);
            self.push(t, tc, s_pos + u * d1, u * vp, u * vp)?;
            t = t.saturating_add(tc);
            // Anchored at the leg's planned end: a stop is reached exactly.
            self.push(t, t2, e_pos - u * d2, u * vp, u * v1)?;
            t = t.saturating_add(t2);
            passed[j] = t;
            if c.fly[j] && c.blend_us[j] > 0 {
                self.push(t, c.blend_us[j], e_pos, u * v[j], legs[j + 1].u * v[j])?;
                // Closest approach at the blend's middle.
                passed[j] = t.saturating_add(c.blend_us[j] / 2);
                t = t.saturating_add(c.blend_us[j]);
            }
        }
        Ok(t)
    }

    /// Appends a piece unless it lasts no time.
    fn push(
        &mut self,
        t0_us: u64,
        dur_us: u64,
        p0: Vector3<f32>,
        v0: Vector3<f32>,
        v1: Vector3<f32>,
    ) -> Result<(), PathError> {
        if dur_us == 0 {
            return Ok(());
        }
        // Cannot happen (at most 3 per leg + 1 per corner), but never panic.
        let slot = self
            .pieces
            .get_mut(self.n_pieces)
            .ok_or(PathError::TooManyPoints)?;
        *slot = Piece {
            t0_us,
            dur_us,
            p0,
            v0,
            v1,
        };
        self.n_pieces += 1;
        Ok(())
    }

    /// Duration from rest at the start to rest at the last point [us].
    pub fn duration_us(&self) -> u64 {
        self.duration_us
    }

    /// Position, velocity, acceleration at `t_us` (clamped: at or after the end, rest at the
    /// last point).
    pub fn sample(&self, t_us: u64) -> PathSample {
        let pieces = &self.pieces[..self.n_pieces];
        if t_us >= self.duration_us || pieces.is_empty() {
            return PathSample {
                pos: self.end,
                vel: Vector3::zeros(),
                acc: Vector3::zeros(),
            };
        }
        // Pieces are contiguous from 0: the last one starting at or before t_us.
        let i = pieces
            .partition_point(|p| p.t0_us <= t_us)
            .saturating_sub(1);
        let p = &pieces[i];
        p.sample(t_us - p.t0_us)
    }

    /// When the reference passes point `k` (closest approach of a rounded corner, arrival at a
    /// stop) [us]. Merged duplicates share their time; `k` past the end gives the duration.
    pub fn passed_us(&self, k: usize) -> u64 {
        if k < self.n_points {
            self.passed_us[k]
        } else {
            self.duration_us
        }
    }

    /// Largest distance between point `k` and the reference's path (how far the corner is
    /// cut) [m]: `(3/8) d sin(alpha/2)` at a rounded corner, 0 at stops and straight lines.
    pub fn corner_distance_m(&self, k: usize) -> f32 {
        if k < self.n_points {
            self.corner_m[k]
        } else {
            0.0
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.n_points
    }

    /// Never true for a planned path (an empty one is refused); here for completeness.
    pub fn is_empty(&self) -> bool {
        self.n_points == 0
    }

    /// Where the path ends (at rest).
    pub fn end(&self) -> Vector3<f32> {
        self.end
    }
}

/// Vertices of a path at most: the start and the points.
const NV_MAX: usize = MAX_PATH_POINTS + 1;

/// The inputs a plan refuses: no or too many points, bad limits, values not finite, a point
/// without a positive acceptance radius and speed.
fn check_points(
    start: Vector3<f32>,
    points: &[PathPoint],
    limits: &PathLimits,
) -> Result<(), PathError> {
    if points.is_empty() {
        return Err(PathError::Empty);
    }
    if points.len() > MAX_PATH_POINTS {
        return Err(PathError::TooManyPoints);
    }
    limits.check()?;
    let finite3 = |v: &Vector3<f32>| v.iter().all(|c| c.is_finite());
    if !finite3(&start) {
        return Err(PathError::NotFinite);
    }
    for p in points {
        if !finite3(&p.pos) || !p.acceptance_radius_m.is_finite() || !p.speed_m_s.is_finite() {
            return Err(PathError::NotFinite);
        }
        if !(p.acceptance_radius_m > 0.0 && p.speed_m_s > 0.0) {
            return Err(PathError::BadPoint);
        }
    }
    Ok(())
}

/// The straight-line route: the start (at rest) and the points as vertices, duplicates merged
/// into the earlier one (so a zero-length leg never gives a direction 0/0), and the legs
/// between them.
struct Route {
    vx: [Vertex; NV_MAX],
    /// Leg j ends at vertex j (leg 0 unused).
    legs: [Leg; NV_MAX],
    /// Number of vertices.
    nv: usize,
    /// The vertex each point became.
    vertex_of: [usize; MAX_PATH_POINTS],
}

impl Route {
    fn new(
        start: Vector3<f32>,
        points: &[PathPoint],
        limits: &PathLimits,
    ) -> Result<Route, PathError> {
        let mut vx = [Vertex::default(); NV_MAX];
        vx[0] = Vertex {
            pos: start,
            stop: true,
            radius: f32::INFINITY,
            speed_h: 0.0,
        };
        let mut nv = 1;
        let mut vertex_of = [0usize; MAX_PATH_POINTS];
        for (k, p) in points.iter().enumerate() {
            let dist = (p.pos - vx[nv - 1].pos).norm();
            if !dist.is_finite() {
                return Err(PathError::OutOfRange);
            }
            if dist <= MERGE_DISTANCE_M {
                let last = &mut vx[nv - 1];
                last.stop |= p.stop;
                last.radius = last.radius.min(p.acceptance_radius_m);
            } else {
                vx[nv] = Vertex {
                    pos: p.pos,
                    stop: p.stop,
                    radius: p.acceptance_radius_m,
                    speed_h: p.speed_m_s.min(limits.cruise_m_s),
                };
                nv += 1;
            }
            vertex_of[k] = nv - 1;
        }
        vx[nv - 1].stop = true;

        let mut legs = [Leg::default(); NV_MAX];
        for j in 1..nv {
            let delta = vx[j].pos - vx[j - 1].pos;
            let len = delta.norm();
            let u = delta / len;
            let (v_max, a_max) = leg_limits(&u, vx[j].speed_h, limits);
            legs[j] = Leg {
                u,
                len,
                v_max,
                a_max,
            };
        }
        Ok(Route {
            vx,
            legs,
            nv,
            vertex_of,
        })
    }
}

/// The corner at each vertex: flown through (`fly`) at speed `v` on a blend of half-length
/// `d` and `blend_us`, `sh` the sine of half the turn; or a stop (0, 0).
struct Corners {
    fly: [bool; NV_MAX],
    v: [f32; NV_MAX],
    d: [f32; NV_MAX],
    sh: [f32; NV_MAX],
    blend_us: [u64; NV_MAX],
}

impl Corners {
    /// Speed and half-length at each vertex (0, 0 at stops; d = 0 at a fly-through point on
    /// a straight line).
    fn plan(route: &Route, a_c: f32, jerk: f32) -> Corners {
        let (vx, legs) = (&route.vx, &route.legs);
        let mut c = Corners {
            fly: [false; NV_MAX],
            v: [0.0f32; NV_MAX],
            d: [0.0f32; NV_MAX],
            sh: [0.0f32; NV_MAX],
            blend_us: [0u64; NV_MAX],
        };
        for j in 1..route.nv.saturating_sub(1) {
            let (ui, uo) = (legs[j].u, legs[j + 1].u);
            if vx[j].stop || ui.dot(&uo) < STOP_TURN_COS {
                continue;
            }
            let s = ((uo - ui).norm() * 0.5).min(1.0);
            let v_target = legs[j].v_max.min(legs[j + 1].v_max);
            let d_max = (BLEND_LEG_FRACTION * legs[j].len.min(legs[j + 1].len))
                .min(8.0 * vx[j].radius / (3.0 * s));
            let dj = d_max.min(blend_length(v_target, s, a_c, jerk));
            // No measurable turn (or its blend underflows): fly straight through.
            let vj = if dj > 0.0 {
                v_target.min(blend_speed(dj, s, a_c, jerk))
            } else {
                v_target
            };
            if vj >= MIN_CORNER_SPEED_M_S {
                c.fly[j] = true;
                c.v[j] = vj;
                c.d[j] = dj.max(0.0);
                c.sh[j] = s;
            }
        }
        c
    }

    /// Feasible corner speeds. The straight lengths carry a margin for the corners' later
    /// rounding to whole microseconds (which can lengthen d by v * 0.5 us).
    fn limit_speeds(&mut self, route: &Route, jerk: f32) {
        let (nv, legs) = (route.nv, &route.legs);
        let (fly, v, d) = (&mut self.fly, &mut self.v, &mut self.d);
        let mut d_pass = [0.0f32; NV_MAX];
        for j in 0..nv {
            if fly[j] && d[j] > 0.0 {
                d_pass[j] = d[j] + v[j] * 1e-6;
            }
        }
        loop {
            let straight = |j: usize| (legs[j].len - d_pass[j - 1] - d_pass[j]).max(0.0);
            // Backward: each corner can still slow down to the next one...
            for j in (1..nv.saturating_sub(1)).rev() {
                if fly[j] {
                    v[j] = reach(v[j + 1], straight(j + 1), legs[j + 1].a_max, jerk, v[j]);
                }
            }
            // ...forward: and can be reached from the previous one.
            for j in 1..nv.saturating_sub(1) {
                if fly[j] {
                    v[j] = reach(v[j - 1], straight(j), legs[j].a_max, jerk, v[j]);
                }
            }
            let mut changed = false;
            for j in 1..nv.saturating_sub(1) {
                if fly[j] && v[j] < MIN_CORNER_SPEED_M_S {
                    // Too slow to be worth a curve: stop there instead. Only lowers speeds,
                    // so the passes start again from the current ones.
                    fly[j] = false;
                    v[j] = 0.0;
                    d[j] = 0.0;
                    d_pass[j] = 0.0;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// Shrinks each corner to what its final speed needs and rounds it to whole
    /// microseconds, re-deriving d from the rounded duration so the blend meets its legs
    /// exactly.
    fn round_blends(&mut self, nv: usize, a_c: f32, jerk: f32) {
        for j in 0..nv {
            if self.fly[j] && self.d[j] > 0.0 {
                let dn = self.d[j].min(blend_length(self.v[j], self.sh[j], a_c, jerk));
                self.blend_us[j] = ceil_us(2.0 * dn / self.v[j]);
                self.d[j] = 0.5 * self.v[j] * us_to_s(self.blend_us[j]);
            } else {
                self.d[j] = 0.0;
            }
        }
    }
}

/// Speed and acceleration limits along a leg of unit direction `u`.
fn leg_limits(u: &Vector3<f32>, speed_h: f32, l: &PathLimits) -> (f32, f32) {
    let uh = (u.x * u.x + u.y * u.y).sqrt();
    let uz = u.z;
    let (mut v, mut a) = (f32::INFINITY, f32::INFINITY);
    if uh > 0.0 {
        v = v.min(speed_h / uh);
        a = a.min(l.h_acc / uh);
    }
    if uz > 0.0 {
        v = v.min(l.up_m_s / uz);
    } else if uz < 0.0 {
        v = v.min(l.down_m_s / -uz);
    }
    if uz != 0.0 {
        a = a.min(l.v_acc / uz.abs());
    }
    (v, a)
}

/// Corner half-length a corner speed `v` needs at turn `s = sin(alpha/2)`.
fn blend_length(v: f32, s: f32, a: f32, j: f32) -> f32 {
    (1.5 * v * v * s / a).max((3.0 * v * v * v * s / j).sqrt())
}

/// Largest corner speed a half-length `d` allows at turn `s`.
fn blend_speed(d: f32, s: f32, a: f32, j: f32) -> f32 {
    (2.0 * a * d / (3.0 * s))
        .sqrt()
        .min((j * d * d / (3.0 * s)).cbrt())
}

/// Duration of a speed ramp by `dv` (>= 0), rounded up to whole microseconds.
fn ramp_us(dv: f32, a: f32, j: f32) -> u64 {
    // dv = 0 gives 0 (no ramp).
    ceil_us((1.5 * dv / a).max((6.0 * dv / j).sqrt()))
}

/// Distance covered by a speed ramp from `va` to `vb` (with its rounded duration).
fn ramp_dist(va: f32, vb: f32, a: f32, j: f32) -> f32 {
    0.5 * (va + vb) * us_to_s(ramp_us((vb - va).abs(), a, j))
}

/// `cap` lowered, if need be, to the largest speed reachable from `from` within `len`.
fn reach(from: f32, len: f32, a: f32, j: f32, cap: f32) -> f32 {
    if cap <= from {
        return cap;
    }
    bisect_max(from, cap, |v| ramp_dist(from, v, a, j) <= len)
}

/// Largest `x` in `[lo, hi]` (both >= 0) with `ok(x)`, given `ok` holds at `lo` and is
/// monotone. Bisects the bit patterns (ordered like the values for non-negative floats), so
/// 32 steps reach one ulp whatever the range.
fn bisect_max(lo: f32, hi: f32, ok: impl Fn(f32) -> bool) -> f32 {
    if hi <= lo {
        return lo;
    }
    if ok(hi) {
        return hi;
    }
    let (mut a, mut b) = (lo.max(0.0).to_bits(), hi.to_bits());
    while b - a > 1 {
        let m = a + (b - a) / 2;
        if ok(f32::from_bits(m)) {
            a = m;
        } else {
            b = m;
        }
    }
    f32::from_bits(a)
}

fn us_to_s(us: u64) -> f32 {
    us as f32 * 1e-6
}

/// Seconds to whole microseconds, rounded up (saturating; 0 for x <= 0).
fn ceil_us(x: f32) -> u64 {
    if x > 0.0 {
        (x * 1e6).ceil() as u64
    } else {
        0
    }
}

/// Seconds to whole microseconds, rounded to nearest (saturating; 0 for x <= 0).
fn round_us(x: f32) -> u64 {
    if x > 0.0 {
        (x * 1e6).round() as u64
    } else {
        0
    }
}
