//! Geofence: inclusion / exclusion zones plus the home-relative distance limits, with the
//! checks the flight manager needs to stop *before* the vehicle leaves the fence.
//!
//! # Frame
//! The vehicle's local frame (x North, y West, z Up, metres). The caller converts the
//! MAVLink fence items (lat/lon) to local coordinates before building the fence. Zones are
//! 2-D (horizontal) and unlimited in height.
//!
//! # Semantics (PX4's)
//! A position is *allowed* iff it is
//! - outside every exclusion zone,
//! - inside at least one inclusion zone, when any inclusion zone exists,
//! - within `GF_MAX_HOR_DIST` of home horizontally and within `GF_MAX_VER_DIST` above home
//!   (each limit off when `<= 0`; there is no lower limit).
//!
//! # Boundary
//! The allowed set is *closed*: a point within [`BOUNDARY_TOL_M`] of a zone's boundary (or
//! of a limit) counts as on it, and a point on the boundary is allowed, for inclusion and
//! exclusion zones alike. That is what lets [`Fence::clip_segment`] return a point on the
//! boundary that [`Fence::contains`] accepts, and it makes the answers independent of which
//! way rounding goes for a point exactly on an edge or a vertex.
//!
//! # Exactness
//! Point-in-polygon is the crossing number (half-open rule on the edge's y range, decided by
//! the sign of a cross product, no division), after the boundary test. Segment checks never
//! sample: the parameters where the segment meets a polygon edge, a circle, the horizontal
//! limit circle or the ceiling are computed, and between two consecutive ones the membership
//! of every zone is constant, so one test per sub-interval decides it.
//!
//! Polygons are checked to be simple at construction (so even-odd and non-zero winding agree).
//! Everything is heap-free (`heapless` storage) and never panics; non-finite input is refused
//! at construction, and a non-finite point is never allowed.

#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField, Vector2, Vector3};

/// Zones of one fence (polygons and circles together; the two limits are not zones).
pub const MAX_ZONES: usize = 16;
/// Vertices of all polygons together.
pub const MAX_VERTICES: usize = 64;
/// Distance [m] under which a point counts as on a boundary (so, allowed). Well below GPS
/// noise, above the f32 rounding of local coordinates of a few km.
pub const BOUNDARY_TOL_M: f32 = 1e-4;

/// A polygon vertex this close [m] to a segment adds its projection to the segment's split
/// points, so a crossing right at a vertex is not lost to rounding of the edge tests.
const VERTEX_SNAP_M: f32 = 10.0 * BOUNDARY_TOL_M;
/// Relative slack of the edge parameter in segment/edge intersection (extra split points
/// only cost a test; a missed one could hide a crossing).
const EDGE_PARAM_SLACK: f32 = 1e-4;
/// Split points of one segment: per edge one intersection and per vertex one projection,
/// two per circle, two for the horizontal limit, one for the ceiling, plus the two ends.
const MAX_SPLITS: usize = 2 * MAX_VERTICES + 2 * MAX_ZONES + 5;
/// Bisection steps refining an exit point when the split points did not bracket it exactly
/// (rounding): 2^-32 of the segment is below f32 resolution.
const BISECT_STEPS: usize = 32;

/// Whether the vehicle must stay in (inclusion) or out of (exclusion) a zone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZoneKind {
    /// NAV_FENCE_POLYGON_VERTEX_INCLUSION / NAV_FENCE_CIRCLE_INCLUSION.
    Inclusion,
    /// NAV_FENCE_POLYGON_VERTEX_EXCLUSION / NAV_FENCE_CIRCLE_EXCLUSION.
    Exclusion,
}

/// Why a zone or a limit was refused (the fence is then unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FenceError {
    /// Fewer than 3 distinct vertices (after dropping consecutive repeats).
    TooFewVertices,
    /// The polygon does not fit in the [`MAX_VERTICES`] shared by all polygons.
    TooManyVertices,
    /// Already [`MAX_ZONES`] zones.
    TooManyZones,
    /// A coordinate, radius or limit is NaN or infinite.
    NotFinite,
    /// Circle radius not `> 0`.
    BadRadius,
    /// Two edges of the polygon cross, touch or fold back on each other.
    SelfIntersecting,
}

/// Braking capability used to predict the stopping point (see [`Braking::stopping_point`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Braking {
    /// Horizontal braking deceleration [m/s^2] (MPC_ACC_HOR-like), `> 0`.
    pub h_acc: f32,
    /// Vertical braking deceleration [m/s^2], `> 0`.
    pub v_acc: f32,
    /// Jerk with which the braking is ramped up [m/s^3], `> 0` (`+inf`: instant braking).
    pub jerk: f32,
    /// Fixed margin added along the motion [m], `>= 0`.
    pub margin_m: f32,
}

impl Braking {
    /// Accelerations positive and finite, jerk positive (may be `+inf`), margin finite `>= 0`.
    pub fn is_valid(&self) -> bool {
        let acc_ok = |a: f32| a.is_finite() && a > 0.0;
        acc_ok(self.h_acc)
            && acc_ok(self.v_acc)
            && !self.jerk.is_nan()
            && self.jerk > 0.0
            && self.margin_m.is_finite()
            && self.margin_m >= 0.0
    }

    /// Distance [m] to stop from `speed` >= 0 at deceleration `acc`: the constant-deceleration
    /// distance `s^2 / (2 a)`, plus `s a / j` for the ramp-up of the braking at jerk `j` (an
    /// upper bound of what the ramp adds, which is `s a / (2 j)` to first order), plus the
    /// margin. Zero when not moving: the margin extends the motion, it does not push a
    /// hovering vehicle out of the fence.
    fn stopping_distance(&self, speed: f32, acc: f32) -> f32 {
        if speed <= 0.0 {
            return 0.0;
        }
        speed * speed / (2.0 * acc) + speed * acc / self.jerk + self.margin_m
    }

    /// Predicted stopping point from reference position `p` and velocity `v`, braking
    /// horizontally (along the horizontal velocity, at `h_acc`) and vertically (at `v_acc`)
    /// separately. `None` for invalid braking or non-finite input.
    pub fn stopping_point(&self, p: &Vector3<f32>, v: &Vector3<f32>) -> Option<Vector3<f32>> {
        if !self.is_valid() || !finite3(p) || !finite3(v) {
            return None;
        }
        let vh = v.xy();
        let sh = vh.norm();
        let mut stop = *p;
        if sh > 0.0 {
            let dh = vh * (self.stopping_distance(sh, self.h_acc) / sh);
            stop.x += dh.x;
            stop.y += dh.y;
        }
        let sv = v.z.abs();
        if sv > 0.0 {
            stop.z += v.z.signum() * self.stopping_distance(sv, self.v_acc);
        }
        finite3(&stop).then_some(stop)
    }
}

#[derive(Clone, Copy, Debug)]
enum Shape {
    /// `verts[start..start + len]`, with its bounding box for a quick rejection.
    Polygon {
        start: usize,
        len: usize,
        min: Vector2<f32>,
        max: Vector2<f32>,
    },
    Circle {
        centre: Vector2<f32>,
        radius: f32,
    },
}

#[derive(Clone, Copy, Debug)]
struct Zone {
    kind: ZoneKind,
    shape: Shape,
}

/// Home-relative limits; a limit `<= 0` is off.
#[derive(Clone, Copy, Debug)]
struct Limits {
    home: Vector3<f32>,
    max_hor: f32,
    max_ver: f32,
}

/// The geofence. Fixed capacity: [`MAX_ZONES`] zones, [`MAX_VERTICES`] polygon vertices.
#[derive(Clone, Debug)]
pub struct Fence {
    zones: heapless::Vec<Zone, MAX_ZONES>,
    verts: heapless::Vec<Vector2<f32>, MAX_VERTICES>,
    limits: Option<Limits>,
}

impl Default for Fence {
    fn default() -> Self {
        Fence::empty()
    }
}

impl Fence {
    /// No zones, no limits: everything (finite) is allowed.
    pub const fn empty() -> Fence {
        Fence {
            zones: heapless::Vec::new(),
            verts: heapless::Vec::new(),
            limits: None,
        }
    }

    /// Removes every zone and limit.
    pub fn clear(&mut self) {
        *self = Fence::empty();
    }

    /// Adds a polygon zone. Consecutive repeated vertices (and a last vertex repeating the
    /// first, as some ground stations send) are dropped; the rest must be at least 3, simple
    /// (no two edges touching except neighbours at their shared vertex) and fit in the
    /// vertex store. On error the fence is unchanged.
    pub fn add_polygon(
        &mut self,
        kind: ZoneKind,
        vertices: &[Vector2<f32>],
    ) -> Result<(), FenceError> {
        if self.zones.is_full() {
            return Err(FenceError::TooManyZones);
        }
        if vertices.iter().any(|v| !finite2(v)) {
            return Err(FenceError::NotFinite);
        }
        // One spare slot for a closing repeat of the first vertex, dropped below.
        let mut poly: heapless::Vec<Vector2<f32>, { MAX_VERTICES + 1 }> = heapless::Vec::new();
        for v in vertices {
            if poly.last() == Some(v) {
                continue;
            }
            if poly.push(*v).is_err() {
                return Err(FenceError::TooManyVertices);
            }
        }
        while poly.len() > 1 && poly.first() == poly.last() {
            poly.pop();
        }
        if poly.len() > MAX_VERTICES - self.verts.len() {
            return Err(FenceError::TooManyVertices);
        }
        if poly.len() < 3 {
            return Err(FenceError::TooFewVertices);
        }
        if !is_simple(&poly) {
            return Err(FenceError::SelfIntersecting);
        }
        let mut min = poly[0];
        let mut max = poly[0];
        for v in poly.iter() {
            min = min.inf(v);
            max = max.sup(v);
        }
        let start = self.verts.len();
        let len = poly.len();
        // Capacity was checked above: neither can fail, but stay panic-free regardless.
        if self.verts.extend_from_slice(&poly).is_err() {
            self.verts.truncate(start);
            return Err(FenceError::TooManyVertices);
        }
        let zone = Zone {
            kind,
            shape: Shape::Polygon {
                start,
                len,
                min,
                max,
            },
        };
        if self.zones.push(zone).is_err() {
            self.verts.truncate(start);
            return Err(FenceError::TooManyZones);
        }
        Ok(())
    }

    /// Adds a circle zone (`radius_m > 0`). On error the fence is unchanged.
    pub fn add_circle(
        &mut self,
        kind: ZoneKind,
        centre: Vector2<f32>,
        radius_m: f32,
    ) -> Result<(), FenceError> {
        if self.zones.is_full() {
            return Err(FenceError::TooManyZones);
        }
        if !finite2(&centre) || !radius_m.is_finite() {
            return Err(FenceError::NotFinite);
        }
        if radius_m <= 0.0 {
            return Err(FenceError::BadRadius);
        }
        let zone = Zone {
            kind,
            shape: Shape::Circle {
                centre,
                radius: radius_m,
            },
        };
        self.zones.push(zone).map_err(|_| FenceError::TooManyZones)
    }

    /// Sets GF_MAX_HOR_DIST (horizontal distance from `home`) and GF_MAX_VER_DIST (height above
    /// `home`); a value `<= 0` turns that limit off, as in PX4. Non-finite input is refused
    /// (limits unchanged).
    pub fn set_limits(
        &mut self,
        home: Vector3<f32>,
        max_hor_dist_m: f32,
        max_ver_dist_m: f32,
    ) -> Result<(), FenceError> {
        if !finite3(&home) || !max_hor_dist_m.is_finite() || !max_ver_dist_m.is_finite() {
            return Err(FenceError::NotFinite);
        }
        self.limits = (max_hor_dist_m > 0.0 || max_ver_dist_m > 0.0).then_some(Limits {
            home,
            max_hor: max_hor_dist_m,
            max_ver: max_ver_dist_m,
        });
        Ok(())
    }

    /// No zones and no limits (everything finite is allowed).
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty() && self.limits.is_none()
    }

    /// Number of zones (polygons and circles).
    pub fn zone_count(&self) -> usize {
        self.zones.len()
    }

    /// Number of stored polygon vertices (all polygons).
    pub fn vertex_count(&self) -> usize {
        self.verts.len()
    }

    /// Whether `p` is allowed (boundary included, see the module doc). False for non-finite `p`.
    pub fn contains(&self, p: &Vector3<f32>) -> bool {
        if !finite3(p) {
            return false;
        }
        if let Some(l) = &self.limits {
            if l.hor_margin(p) < -BOUNDARY_TOL_M || l.ver_margin(p) < -BOUNDARY_TOL_M {
                return false;
            }
        }
        let q = p.xy();
        let mut any_inclusion = false;
        let mut in_inclusion = false;
        for z in self.zones.iter() {
            match z.kind {
                ZoneKind::Exclusion => {
                    if self.zone_state(z, &q) == State::Inside {
                        return false;
                    }
                }
                ZoneKind::Inclusion => {
                    any_inclusion = true;
                    if !in_inclusion && self.zone_state(z, &q) != State::Outside {
                        in_inclusion = true;
                    }
                }
            }
        }
        !any_inclusion || in_inclusion
    }

    /// Whether every point of the straight segment `a -> b` is allowed (for refusing a mission
    /// leg or an offboard setpoint). Exact: no sampling (see the module doc).
    pub fn segment_allowed(&self, a: &Vector3<f32>, b: &Vector3<f32>) -> bool {
        self.contains(a) && finite3(b) && self.first_exit(a, b).is_none()
    }

    /// The last point of `a -> b` up to which the whole segment from `a` is allowed: `b` if the
    /// segment is allowed, the point where it first leaves the fence otherwise (on the boundary,
    /// and accepted by [`Fence::contains`]), `a` itself if `a` is not allowed or `b` is not
    /// finite.
    pub fn clip_segment(&self, a: &Vector3<f32>, b: &Vector3<f32>) -> Vector3<f32> {
        if !self.contains(a) || !finite3(b) {
            return *a;
        }
        match self.first_exit(a, b) {
            None => *b,
            Some(t) => lerp(a, b, t),
        }
    }

    /// Whether stopping from reference position `p` and velocity `v` with `brake` would take
    /// the vehicle out of the fence: the straight segment from `p` to
    /// [`Braking::stopping_point`] is checked with [`Fence::segment_allowed`], so a breach is
    /// reported while there is still room to stop. Fail-safe: true when `p` is not allowed, for
    /// non-finite input and for invalid braking.
    pub fn predict_breach(&self, p: &Vector3<f32>, v: &Vector3<f32>, brake: &Braking) -> bool {
        match brake.stopping_point(p, v) {
            Some(stop) => !self.segment_allowed(p, &stop),
            None => true,
        }
    }

    /// Signed distance [m] from `p` to the fence boundary: `>= 0` iff [`Fence::contains`]
    /// (`+inf` for an empty fence), `< 0` outside (`-inf` for non-finite `p`). Exact for a
    /// single zone or limit; with several it is composed per zone (max over inclusion zones,
    /// min over the rest), which never overstates the distance (conservative for a warning).
    pub fn distance_to_boundary(&self, p: &Vector3<f32>) -> f32 {
        if !finite3(p) {
            return f32::NEG_INFINITY;
        }
        let mut d = f32::INFINITY;
        if let Some(l) = &self.limits {
            d = d.min(l.hor_margin(p)).min(l.ver_margin(p));
        }
        let q = p.xy();
        let mut incl = f32::NEG_INFINITY;
        let mut any_inclusion = false;
        for z in self.zones.iter() {
            let s = self.zone_signed_distance(z, &q);
            match z.kind {
                ZoneKind::Inclusion => {
                    any_inclusion = true;
                    incl = incl.max(s);
                }
                ZoneKind::Exclusion => d = d.min(-s),
            }
        }
        if any_inclusion {
            d = d.min(incl);
        }
        // Same sign as `contains` whatever the rounding of the distances near a boundary.
        if self.contains(p) {
            d.max(0.0)
        } else {
            d.min(-f32::MIN_POSITIVE)
        }
    }

    fn poly(&self, start: usize, len: usize) -> &[Vector2<f32>] {
        self.verts.get(start..start + len).unwrap_or(&[])
    }

    fn zone_state(&self, z: &Zone, q: &Vector2<f32>) -> State {
        match z.shape {
            Shape::Circle { centre, radius } => State::of(radius - (q - centre).norm()),
            Shape::Polygon {
                start,
                len,
                min,
                max,
            } => {
                let t = BOUNDARY_TOL_M;
                if q.x < min.x - t || q.y < min.y - t || q.x > max.x + t || q.y > max.y + t {
                    return State::Outside;
                }
                let (inside, d2) = polygon_eval(self.poly(start, len), q);
                if d2 <= t * t {
                    State::Boundary
                } else if inside {
                    State::Inside
                } else {
                    State::Outside
                }
            }
        }
    }

    /// Positive inside the zone, negative outside; `|.|` = distance to the zone's boundary.
    fn zone_signed_distance(&self, z: &Zone, q: &Vector2<f32>) -> f32 {
        match z.shape {
            Shape::Circle { centre, radius } => radius - (q - centre).norm(),
            Shape::Polygon { start, len, .. } => {
                let (inside, d2) = polygon_eval(self.poly(start, len), q);
                let d = d2.sqrt();
                if inside {
                    d
                } else {
                    -d
                }
            }
        }
    }

    /// For `a` allowed and `b` finite: `None` if all of `a -> b` is allowed, else the largest
    /// verified-allowed parameter `t` in `[0, 1)` before the segment leaves the fence.
    fn first_exit(&self, a: &Vector3<f32>, b: &Vector3<f32>) -> Option<f32> {
        let mut splits = Splits::new();
        self.split_points(a, b, &mut splits);
        if splits.overflow {
            // Cannot happen by construction; refuse rather than answer on partial splits.
            return Some(0.0);
        }
        let ts = splits.sorted();
        let mut prev = 0.0f32;
        for &t in ts {
            if t <= prev {
                continue;
            }
            let mid = 0.5 * (prev + t);
            if !self.contains(&lerp(a, b, mid)) {
                return Some(self.bisect(a, b, prev, mid));
            }
            if !self.contains(&lerp(a, b, t)) {
                return Some(self.bisect(a, b, mid, t));
            }
            prev = t;
        }
        None
    }

    /// `lo` allowed, `hi` not: the last allowed parameter found by bisection. With exact split
    /// points this converges onto `lo`; it only moves when rounding lost a split point.
    fn bisect(&self, a: &Vector3<f32>, b: &Vector3<f32>, mut lo: f32, mut hi: f32) -> f32 {
        for _ in 0..BISECT_STEPS {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.contains(&lerp(a, b, mid)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Every parameter of `a -> b` where membership of a zone or a limit may change.
    fn split_points(&self, a: &Vector3<f32>, b: &Vector3<f32>, out: &mut Splits) {
        out.push(0.0);
        out.push(1.0);
        let p = a.xy();
        let d = b.xy() - p;
        let dd = d.dot(&d);
        let horizontal = dd > 0.0 && dd.is_finite();
        if let Some(l) = &self.limits {
            if l.max_ver > 0.0 {
                let dz = b.z - a.z;
                if dz != 0.0 {
                    out.push((l.home.z + l.max_ver - a.z) / dz);
                }
            }
            if l.max_hor > 0.0 && horizontal {
                circle_splits(&p, &d, &l.home.xy(), l.max_hor, out);
            }
        }
        if !horizontal {
            // Horizontally a point: zone membership is constant along the segment.
            return;
        }
        for z in self.zones.iter() {
            match z.shape {
                Shape::Circle { centre, radius } => circle_splits(&p, &d, &centre, radius, out),
                Shape::Polygon {
                    start,
                    len,
                    min,
                    max,
                } => {
                    let t = VERTEX_SNAP_M;
                    let (lo, hi) = (p.inf(&b.xy()), p.sup(&b.xy()));
                    if hi.x < min.x - t || hi.y < min.y - t || lo.x > max.x + t || lo.y > max.y + t
                    {
                        continue;
                    }
                    let poly = self.poly(start, len);
                    for (i, v) in poly.iter().enumerate() {
                        let w = poly.get(i + 1).unwrap_or(&poly[0]);
                        edge_split(&p, &d, v, &(w - v), out);
                        vertex_split(&p, &d, dd, v, out);
                    }
                }
            }
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Inside,
    Boundary,
    Outside,
}

impl State {
    /// From a signed distance (positive inside).
    fn of(s: f32) -> State {
        if s > BOUNDARY_TOL_M {
            State::Inside
        } else if s >= -BOUNDARY_TOL_M {
            State::Boundary
        } else {
            State::Outside
        }
    }
}

impl Limits {
    /// `> 0` within GF_MAX_HOR_DIST of home (`+inf` when off).
    fn hor_margin(&self, p: &Vector3<f32>) -> f32 {
        if self.max_hor > 0.0 {
            self.max_hor - (p.xy() - self.home.xy()).norm()
        } else {
            f32::INFINITY
        }
    }

    /// `> 0` below GF_MAX_VER_DIST above home (`+inf` when off).
    fn ver_margin(&self, p: &Vector3<f32>) -> f32 {
        if self.max_ver > 0.0 {
            self.home.z + self.max_ver - p.z
        } else {
            f32::INFINITY
        }
    }
}

/// Fixed-capacity list of split parameters in `[0, 1]`.
struct Splits {
    ts: heapless::Vec<f32, MAX_SPLITS>,
    overflow: bool,
}

impl Splits {
    fn new() -> Self {
        Splits {
            ts: heapless::Vec::new(),
            overflow: false,
        }
    }

    /// Keeps `t` (clamped onto `[0, 1]`) if finite and within the slack of `[0, 1]`.
    fn push(&mut self, t: f32) {
        if t.is_finite()
            && (-EDGE_PARAM_SLACK..=1.0 + EDGE_PARAM_SLACK).contains(&t)
            && self.ts.push(t.clamp(0.0, 1.0)).is_err()
        {
            self.overflow = true;
        }
    }

    fn sorted(&mut self) -> &[f32] {
        // Insertion sort: a handful of crossings, and a fraction of the flash of
        // `sort_unstable` (4 KB of quicksort on the M4F).
        let ts = &mut self.ts;
        for i in 1..ts.len() {
            let mut j = i;
            while j > 0 && ts[j - 1].total_cmp(&ts[j]).is_gt() {
                ts.swap(j - 1, j);
                j -= 1;
            }
        }
        &self.ts
    }
}

fn finite2(v: &Vector2<f32>) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

fn finite3(v: &Vector3<f32>) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

fn cross(a: &Vector2<f32>, b: &Vector2<f32>) -> f32 {
    a.x * b.y - a.y * b.x
}

fn lerp(a: &Vector3<f32>, b: &Vector3<f32>, t: f32) -> Vector3<f32> {
    if t <= 0.0 {
        *a
    } else if t >= 1.0 {
        *b
    } else {
        a + (b - a) * t
    }
}

/// Squared distance from `q` to the segment `v -> w`.
fn dist2_to_edge(q: &Vector2<f32>, v: &Vector2<f32>, w: &Vector2<f32>) -> f32 {
    let e = w - v;
    let r = q - v;
    let ee = e.dot(&e);
    let t = if ee > 0.0 {
        (r.dot(&e) / ee).clamp(0.0, 1.0)
    } else {
        0.0
    };
    // `clamp` keeps a NaN (overflowing coordinates): fall back to the vertex.
    let t = if t.is_nan() { 0.0 } else { t };
    (r - e * t).norm_squared()
}

/// Crossing-number parity of `q` (meaningful off the boundary) and the squared distance to the
/// nearest edge. Half-open rule: an edge counts when `q.y` is in `[min y, max y)` of the edge,
/// so a ray through a vertex counts it once and horizontal / zero-length edges never count;
/// the side is the sign of a cross product, not a divided-out intersection abscissa.
fn polygon_eval(poly: &[Vector2<f32>], q: &Vector2<f32>) -> (bool, f32) {
    let mut inside = false;
    let mut d2 = f32::INFINITY;
    for (i, v) in poly.iter().enumerate() {
        let w = poly.get(i + 1).unwrap_or(&poly[0]);
        d2 = d2.min(dist2_to_edge(q, v, w));
        let up = v.y <= q.y && q.y < w.y;
        let down = w.y <= q.y && q.y < v.y;
        if up || down {
            // > 0: q left of v -> w; for an upward edge the crossing is right of q.
            let c = cross(&(w - v), &(q - v));
            if (up && c > 0.0) || (down && c < 0.0) {
                inside = !inside;
            }
        }
    }
    (inside, d2)
}

/// Where the segment `p + t d` crosses the edge `v + u e` (not parallel), with slack on `u`.
fn edge_split(
    p: &Vector2<f32>,
    d: &Vector2<f32>,
    v: &Vector2<f32>,
    e: &Vector2<f32>,
    out: &mut Splits,
) {
    let den = cross(d, e);
    if den == 0.0 {
        // Parallel: a collinear overlap is bracketed by the vertex splits.
        return;
    }
    let w = v - p;
    let t = cross(&w, e) / den;
    let u = cross(&w, d) / den;
    if u.is_finite() && (-EDGE_PARAM_SLACK..=1.0 + EDGE_PARAM_SLACK).contains(&u) {
        out.push(t);
    }
}

/// Projection of vertex `v` on the segment when it lies within [`VERTEX_SNAP_M`] of it.
fn vertex_split(p: &Vector2<f32>, d: &Vector2<f32>, dd: f32, v: &Vector2<f32>, out: &mut Splits) {
    let t = ((v - p).dot(d) / dd).clamp(0.0, 1.0);
    if t.is_nan() {
        return;
    }
    if (p + d * t - v).norm_squared() <= VERTEX_SNAP_M * VERTEX_SNAP_M {
        out.push(t);
    }
}

/// Where `p + t d` crosses the circle (`|d| > 0`): the roots of
/// `|d|^2 t^2 + 2 (d.w) t + |w|^2 - r^2 = 0`, `w = p - c`, in the cancellation-free form.
fn circle_splits(p: &Vector2<f32>, d: &Vector2<f32>, c: &Vector2<f32>, r: f32, out: &mut Splits) {
    let w = p - c;
    let qa = d.dot(d);
    let qb = d.dot(&w);
    let qc = w.dot(&w) - r * r;
    let disc = qb * qb - qa * qc;
    if disc.is_nan() || disc < 0.0 || qa <= 0.0 {
        // The line misses the circle: membership is constant (up to a tangent sliver).
        return;
    }
    let q = -(qb + qb.signum() * disc.sqrt());
    out.push(q / qa);
    if q != 0.0 {
        out.push(qc / q);
    }
}

/// Orientation of `c` relative to `a -> b`: `> 0` left, `< 0` right, `0` collinear.
fn orient(a: &Vector2<f32>, b: &Vector2<f32>, c: &Vector2<f32>) -> f32 {
    cross(&(b - a), &(c - a))
}

/// `c`, collinear with `a -> b`, lies within its bounding box.
fn on_segment(a: &Vector2<f32>, b: &Vector2<f32>, c: &Vector2<f32>) -> bool {
    c.x >= a.x.min(b.x) && c.x <= a.x.max(b.x) && c.y >= a.y.min(b.y) && c.y <= a.y.max(b.y)
}

/// Closed segments `a -> b` and `c -> d` share a point.
fn segments_touch(a: &Vector2<f32>, b: &Vector2<f32>, c: &Vector2<f32>, d: &Vector2<f32>) -> bool {
    let (o1, o2) = (orient(a, b, c), orient(a, b, d));
    let (o3, o4) = (orient(c, d, a), orient(c, d, b));
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && on_segment(a, b, c))
        || (o2 == 0.0 && on_segment(a, b, d))
        || (o3 == 0.0 && on_segment(c, d, a))
        || (o4 == 0.0 && on_segment(c, d, b))
}

/// No two non-neighbouring edges touch and no two neighbouring edges fold back on each other
/// (collinear, opposite directions), which also rules out zero-area polygons. O(n^2) once at
/// construction (n <= 64).
fn is_simple(poly: &[Vector2<f32>]) -> bool {
    let n = poly.len();
    let edge = |i: usize| (poly[i % n], poly[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = edge(i);
        let (_, c) = edge(i + 1);
        // Neighbours i and i+1 share b.
        if orient(&a, &b, &c) == 0.0 && (b - a).dot(&(c - b)) < 0.0 {
            return false;
        }
        for j in (i + 2)..n {
            if i == 0 && j == n - 1 {
                continue; // Neighbours through vertex 0.
            }
            let (c, d) = edge(j);
            if segments_touch(&a, &b, &c, &d) {
                return false;
            }
        }
    }
    true
}
