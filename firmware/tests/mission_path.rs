//! Smooth mission paths through waypoints, named after what they guarantee.
//!
//! Most tests sample the reference densely and check it with [`check`]: exact derivatives
//! (finite differences), C^2 continuity, the speed/acceleration/jerk limits, rest at both ends
//! and at stops, corner distances within the acceptance radii, `passed_us` in order.

use nalgebra::Vector3;
use proptest::prelude::*;
use smh_firmware::mission::path::*;

fn v3(x: f32, y: f32, z: f32) -> Vector3<f32> {
    Vector3::new(x, y, z)
}

/// Different horizontal and vertical limits, so a mix-up shows.
fn limits() -> PathLimits {
    PathLimits {
        cruise_m_s: 5.0,
        up_m_s: 2.0,
        down_m_s: 1.0,
        h_acc: 2.0,
        v_acc: 1.5,
        jerk: 4.0,
    }
}

fn fly(x: f32, y: f32, z: f32, radius: f32) -> PathPoint {
    PathPoint::fly(v3(x, y, z), radius, 5.0)
}

fn stop(x: f32, y: f32, z: f32) -> PathPoint {
    PathPoint::stop(v3(x, y, z), 1.0, 5.0)
}

fn horiz(v: &Vector3<f32>) -> f32 {
    (v.x * v.x + v.y * v.y).sqrt()
}

/// Spacing of f32 values around `x` (at least around 1).
fn ulp(x: f32) -> f32 {
    x.abs().max(1.0) * f32::EPSILON
}

/// What [`check`] saw.
#[derive(Debug, Default)]
struct Seen {
    max_speed_h: f32,
    max_vz: f32,
    min_vz: f32,
    max_acc_h: f32,
    max_acc_z: f32,
    max_jerk: f32,
    /// Closest sampled approach to each point.
    min_dist: Vec<f32>,
}

/// Samples `path` every `h_us` (and at its end) and checks every general behaviour.
///
/// Tolerances, with `h` the step, `P` the size of the coordinates, `V`, `A`, `J` bounds of
/// speed, acceleration and jerk:
/// - velocity vs the difference quotient of position, compared with the trapezoid mean of the
///   velocities: truncation `J h^2 / 12`; f32 rounding of the positions (a few ulp of `P` per
///   sample, divided by `h`); and the whole-microsecond rounding of a cruise, whose end can
///   miss the next piece by `V * 0.5 us` (see the module doc).
/// - acceleration vs the difference quotient of velocity: `J h / 4` (acceleration is only
///   Lipschitz where the jerk jumps) plus rounding of the velocities.
/// - jerk: the difference quotient of acceleration is a mean of the jerk, so the limit itself
///   (+5 %) plus rounding of the accelerations.
fn check(
    path: &Path,
    start: Vector3<f32>,
    points: &[PathPoint],
    lim: &PathLimits,
    h_us: u64,
) -> Seen {
    let n = points.len();
    assert_eq!(path.len(), n);
    let dur = path.duration_us();
    let p_scale = points
        .iter()
        .map(|p| p.pos.amax())
        .fold(start.amax(), f32::max);
    let speed_h = points
        .iter()
        .map(|p| p.speed_m_s.min(lim.cruise_m_s))
        .fold(0.0, f32::max);
    let v_bound = (speed_h + lim.up_m_s.max(lim.down_m_s)) * 1.5;
    let a_bound = lim.h_acc.max(lim.v_acc) * 1.5;
    let j = lim.jerk;

    // Rest at the start...
    let s0 = path.sample(0);
    assert!((s0.pos - start).amax() <= 1e-6 * p_scale.max(1.0), "{s0:?}");
    assert_eq!((s0.vel, s0.acc), (Vector3::zeros(), Vector3::zeros()));
    // ...and at the last point from the end on.
    let last = points[n - 1].pos;
    for t in [dur, dur + 1, dur + 1_000_000, u64::MAX] {
        let s = path.sample(t);
        assert!((s.pos - last).amax() <= MERGE_DISTANCE_M, "{s:?}");
        assert_eq!((s.vel, s.acc), (Vector3::zeros(), Vector3::zeros()));
    }

    let mut seen = Seen {
        min_dist: vec![f32::INFINITY; n],
        ..Seen::default()
    };
    let mut prev: Option<(u64, PathSample)> = None;
    let mut t = 0u64;
    loop {
        let s = path.sample(t);
        let all = [s.pos, s.vel, s.acc];
        assert!(
            all.iter().all(|v| v.iter().all(|c| c.is_finite())),
            "{t}: {s:?}"
        );
        // Limits.
        assert!(
            horiz(&s.vel) <= 1.01 * speed_h,
            "{t}: horizontal speed {s:?}"
        );
        assert!(s.vel.z <= 1.01 * lim.up_m_s, "{t}: climb {s:?}");
        assert!(-s.vel.z <= 1.01 * lim.down_m_s, "{t}: descent {s:?}");
        assert!(
            horiz(&s.acc) <= 1.02 * lim.h_acc,
            "{t}: horizontal acc {s:?}"
        );
        assert!(s.acc.z.abs() <= 1.02 * lim.v_acc, "{t}: vertical acc {s:?}");
        seen.max_speed_h = seen.max_speed_h.max(horiz(&s.vel));
        seen.max_vz = seen.max_vz.max(s.vel.z);
        seen.min_vz = seen.min_vz.min(s.vel.z);
        seen.max_acc_h = seen.max_acc_h.max(horiz(&s.acc));
        seen.max_acc_z = seen.max_acc_z.max(s.acc.z.abs());
        for (k, p) in points.iter().enumerate() {
            seen.min_dist[k] = seen.min_dist[k].min((s.pos - p.pos).norm());
        }
        // Derivatives and continuity against the previous sample.
        if let Some((tp, sp)) = prev {
            let h = (t - tp) as f32 * 1e-6;
            let tol_v = j * h * h / 12.0 + 8.0 * ulp(p_scale) / h + v_bound * 1e-6 / h + 1e-5;
            let tol_a = j * h / 4.0 + 8.0 * ulp(v_bound) / h + 1e-5;
            let tol_j = 0.05 * j + 8.0 * ulp(a_bound) / h;
            let dv = (s.pos - sp.pos) / h - (s.vel + sp.vel) * 0.5;
            assert!(dv.amax() <= tol_v, "{t}: d pos/dt - vel = {dv:?} > {tol_v}");
            let da = (s.vel - sp.vel) / h - (s.acc + sp.acc) * 0.5;
            assert!(da.amax() <= tol_a, "{t}: d vel/dt - acc = {da:?} > {tol_a}");
            let jerk = ((s.acc - sp.acc) / h).norm();
            assert!(jerk <= j + tol_j, "{t}: jerk {jerk} > {j}");
            seen.max_jerk = seen.max_jerk.max(jerk);
        }
        prev = Some((t, s));
        if t >= dur {
            break;
        }
        t = (t + h_us).min(dur);
    }

    // Points: passed in order, stops at rest, corners within their acceptance radius.
    for k in 0..n {
        let p = &points[k];
        let tk = path.passed_us(k);
        let at = path.sample(tk);
        let cut = path.corner_distance_m(k);
        let tol_d = 1e-5 + 4.0 * ulp(p_scale);
        assert!(
            cut >= 0.0 && cut <= p.acceptance_radius_m + tol_d,
            "{k}: cut {cut}"
        );
        // Sampled: the closest sample is at most h/2 from the closest approach (distance
        // e <= R, speed <= V, acceleration <= A), where |p - C|^2 <= e^2 + (e A + V^2) dt^2
        // to second order (x1.5 for the rest).
        let md = seen.min_dist[k];
        let (r, hs) = (p.acceptance_radius_m, h_us as f32 * 0.5e-6);
        let md_max = (r * r + 1.5 * (r * a_bound + v_bound * v_bound) * hs * hs).sqrt();
        assert!(md <= md_max + tol_d, "{k}: sampled closest {md} > {md_max}");
        // The reference's closest approach is at passed_us and as far as reported.
        let at_dist = (at.pos - p.pos).norm();
        assert!(
            (at_dist - cut).abs() <= 1e-4 + tol_d,
            "{k}: {at_dist} vs {cut}"
        );
        if p.stop || k == n - 1 {
            assert!(
                at_dist <= MERGE_DISTANCE_M + tol_d,
                "{k}: stop missed by {at_dist}"
            );
            assert!(
                at.vel.norm() <= 1e-5 && at.acc.norm() <= 1e-4,
                "{k}: {at:?}"
            );
        }
        if k > 0 {
            let t_prev = path.passed_us(k - 1);
            if (p.pos - points[k - 1].pos).norm() > MERGE_DISTANCE_M {
                assert!(tk > t_prev, "{k}: passed {tk} after {t_prev}");
            } else {
                assert_eq!(tk, t_prev, "{k}: a duplicate shares its time");
            }
        }
    }
    assert_eq!(path.passed_us(n - 1), dur);
    seen
}

fn plan_and_check(start: Vector3<f32>, points: &[PathPoint], lim: &PathLimits) -> (Path, Seen) {
    let path = Path::plan(start, points, lim).expect("plan");
    let seen = check(&path, start, points, lim, 1_000);
    (path, seen)
}

#[test]
fn square_flies_round_its_corners_smoothly_within_limits() {
    let start = v3(0.0, 0.0, 5.0);
    let points = [
        fly(20.0, 0.0, 5.0, 1.5),
        fly(20.0, 20.0, 5.0, 1.5),
        fly(0.0, 20.0, 5.0, 1.5),
        stop(0.0, 0.0, 5.0),
    ];
    let (path, seen) = plan_and_check(start, &points, &limits());
    for k in 0..3 {
        // Flown through, not stopped at, and the corner is cut by a visible amount.
        assert!(path.sample(path.passed_us(k)).vel.norm() > 0.5, "{k}");
        assert!(path.corner_distance_m(k) > 0.1, "{k}");
    }
    // The limits are used, not just respected.
    assert!(
        seen.max_speed_h > 0.9 * 5.0 && seen.max_acc_h > 0.9 * 1.5,
        "{seen:?}"
    );
    assert!(seen.max_jerk > 0.5 * 4.0, "{seen:?}");
}

#[test]
fn zigzag_with_climbs_and_descents_stays_smooth_within_limits() {
    let start = v3(0.0, 0.0, 2.0);
    let points = [
        fly(4.0, 3.0, 3.0, 0.5),
        fly(8.0, -3.0, 4.0, 2.0),
        fly(12.0, 3.0, 3.0, 0.2),
        fly(16.0, -3.0, 2.0, 5.0),
        stop(20.0, 0.0, 2.0),
    ];
    let (path, seen) = plan_and_check(start, &points, &limits());
    for k in 0..4 {
        assert!(path.sample(path.passed_us(k)).vel.norm() > 0.1, "{k}");
    }
    assert!(seen.max_vz > 0.1 && seen.min_vz < -0.1, "{seen:?}");
}

#[test]
fn stop_points_are_reached_at_rest() {
    let start = v3(0.0, 0.0, 0.0);
    let points = [
        fly(5.0, 0.0, 0.0, 1.0),
        stop(5.0, 5.0, 0.0),
        fly(0.0, 5.0, 1.0, 1.0),
        stop(0.0, 0.0, 1.0),
    ];
    let (path, _) = plan_and_check(start, &points, &limits());
    let at = path.sample(path.passed_us(1));
    assert!((at.pos - points[1].pos).norm() < 1e-5, "{at:?}");
    assert_eq!(path.corner_distance_m(1), 0.0);
    assert!(path.sample(path.passed_us(0)).vel.norm() > 0.5);
}

#[test]
fn collinear_middle_point_is_flown_through_at_full_speed() {
    let start = v3(0.0, 0.0, 0.0);
    let points = [fly(20.0, 0.0, 0.0, 1.0), stop(40.0, 0.0, 0.0)];
    let (path, _) = plan_and_check(start, &points, &limits());
    let at = path.sample(path.passed_us(0));
    assert!((at.pos - points[0].pos).norm() < 1e-4, "{at:?}");
    assert!((at.vel - v3(5.0, 0.0, 0.0)).norm() < 1e-4, "{at:?}");
    assert_eq!(path.corner_distance_m(0), 0.0);
}

#[test]
fn reversal_stops_at_the_turn_point() {
    let start = v3(0.0, 0.0, 0.0);
    for back in [v3(0.0, 0.0, 0.0), v3(0.0, 0.5, 0.0)] {
        // 180 deg and about 177 deg.
        let points = [fly(10.0, 0.0, 0.0, 1.0), stop(back.x, back.y, back.z)];
        let (path, _) = plan_and_check(start, &points, &limits());
        let at = path.sample(path.passed_us(0));
        assert!((at.pos - points[0].pos).norm() < 1e-5, "{at:?}");
        assert_eq!((at.vel, at.acc), (Vector3::zeros(), Vector3::zeros()));
    }
    // A sharp turn below the reversal threshold (150 deg) is still flown through.
    let (c, s) = (150f32.to_radians().cos(), 150f32.to_radians().sin());
    let points = [
        fly(10.0, 0.0, 0.0, 1.0),
        stop(10.0 + 10.0 * c, 10.0 * s, 0.0),
    ];
    let (path, _) = plan_and_check(start, &points, &limits());
    assert!(path.sample(path.passed_us(0)).vel.norm() > 0.1);
}

#[test]
fn corner_speed_and_distance_follow_the_documented_formulas() {
    // A 90 deg corner with 50 m legs: s = sin(45 deg), a_c = min(h_acc, v_acc), j.
    let lim = limits();
    let (a_c, j, s) = (1.5f32, 4.0f32, 45f32.to_radians().sin());
    let start = v3(0.0, 0.0, 0.0);
    let u_mid = (v3(1.0, 0.0, 0.0) + v3(0.0, 1.0, 0.0)) * 0.5;
    for radius in [10.0f32, 0.5] {
        let points = [fly(50.0, 0.0, 0.0, radius), stop(50.0, 50.0, 0.0)];
        let (path, _) = plan_and_check(start, &points, &lim);
        let d_needed = |v: f32| (1.5 * v * v * s / a_c).max((3.0 * v * v * v * s / j).sqrt());
        let d_max = (0.4 * 50.0f32).min(8.0 * radius / (3.0 * s));
        let d = d_max.min(d_needed(5.0));
        let v_c = 5f32
            .min((2.0 * a_c * d / (3.0 * s)).sqrt())
            .min((j * d * d / (3.0 * s)).cbrt());
        let d = d.min(d_needed(v_c));
        let cut = 0.375 * d * s;
        let got = path.corner_distance_m(0);
        assert!(
            (got - cut).abs() < 1e-3 * cut,
            "R {radius}: cut {got} vs {cut}"
        );
        // At the middle of the blend the velocity is the mean of the two leg velocities.
        let vel = path.sample(path.passed_us(0)).vel;
        assert!(
            (vel - u_mid * v_c).norm() < 1e-3 * v_c,
            "R {radius}: {vel:?} vs {v_c}"
        );
        if radius == 10.0 {
            assert!(
                (v_c - 5.0).abs() < 1e-6,
                "a wide corner keeps the cruise speed"
            );
        } else {
            assert!(
                (cut - radius).abs() < 1e-3,
                "a tight radius is used in full: {cut}"
            );
            assert!(v_c < 2.0, "and slows the corner: {v_c}");
        }
    }
}

#[test]
fn a_point_speed_limits_the_leg_ending_there() {
    let start = v3(0.0, 0.0, 0.0);
    let slow = PathPoint::stop(v3(40.0, 0.0, 0.0), 1.0, 2.0);
    let points = [fly(20.0, 0.0, 0.0, 1.0), slow];
    let (path, _) = plan_and_check(start, &points, &limits());
    let t0 = path.passed_us(0);
    let before = (0..t0).step_by(1_000).map(|t| path.sample(t).vel.norm());
    assert!(before.fold(0.0, f32::max) > 4.99);
    for t in (t0..path.duration_us()).step_by(1_000) {
        assert!(path.sample(t).vel.norm() <= 2.0 * 1.0001, "{t}");
    }
}

#[test]
fn short_legs_of_10_cm_stay_smooth_within_limits() {
    let start = v3(0.0, 0.0, 1.0);
    let mut points = Vec::new();
    for i in 1..=10 {
        let (x, y) = ((i / 2) as f32 * 0.1, ((i + 1) / 2) as f32 * 0.1);
        points.push(fly(x, y, 1.0, 0.05));
    }
    points.push(stop(0.5, 0.6, 1.0));
    plan_and_check(start, &points, &limits());
}

#[test]
fn kilometre_legs_reach_cruise_and_stay_smooth() {
    let start = v3(0.0, 0.0, 10.0);
    let points = [
        fly(1000.0, 0.0, 10.0, 5.0),
        fly(1000.0, 1000.0, 30.0, 5.0),
        stop(0.0, 1000.0, 10.0),
    ];
    let lim = limits();
    let path = Path::plan(start, &points, &lim).unwrap();
    // Coarser steps: positions near 1 km resolve only to 61 um in f32.
    let seen = check(&path, start, &points, &lim, 10_000);
    assert!(seen.max_speed_h > 4.99, "{seen:?}");
    // Roughly 3 km at 5 m/s.
    let secs = path.duration_us() as f32 * 1e-6;
    assert!(secs > 600.0 && secs < 640.0, "{secs}");
}

#[test]
fn duplicate_points_neither_produce_nan_nor_lose_a_stop() {
    let start = v3(0.0, 0.0, 0.0);
    let a = fly(5.0, 0.0, 0.0, 1.0);
    let b = fly(5.0, 5.0, 0.0, 1.0);
    let points = [
        a,
        a,
        PathPoint { stop: true, ..a },
        b,
        b,
        stop(5.0, 5.0, 0.0),
    ];
    let (path, _) = plan_and_check(start, &points, &limits());
    // The duplicate that asks for a stop makes the shared point a stop.
    let at = path.sample(path.passed_us(0));
    assert_eq!(at.vel, Vector3::zeros());
    // The path ends at the repeated last point.
    assert_eq!(path.passed_us(3), path.duration_us());
}

#[test]
fn a_first_point_at_the_start_is_passed_at_time_zero() {
    let start = v3(1.0, 2.0, 3.0);
    let points = [fly(1.0, 2.0, 3.0, 1.0), stop(5.0, 2.0, 3.0)];
    let (path, _) = plan_and_check(start, &points, &limits());
    assert_eq!(path.passed_us(0), 0);
    // Every point at the start: nothing to fly, rest there.
    let path = Path::plan(start, &[stop(1.0, 2.0, 3.0)], &limits()).unwrap();
    assert_eq!(path.duration_us(), 0);
    assert_eq!(path.sample(0).pos, start);
    assert_eq!(path.sample(0).vel, Vector3::zeros());
}

#[test]
fn vertical_legs_obey_the_climb_and_descent_limits() {
    let lim = limits();
    let start = v3(0.0, 0.0, 0.0);
    let points = [stop(0.0, 0.0, 20.0), stop(0.0, 0.0, 0.0)];
    let (_, seen) = plan_and_check(start, &points, &lim);
    assert!(seen.max_vz > 0.99 * lim.up_m_s, "{seen:?}");
    assert!(seen.min_vz < -0.99 * lim.down_m_s, "{seen:?}");
    assert_eq!(seen.max_speed_h, 0.0);
    assert!(seen.max_acc_z > 0.9 * lim.v_acc, "{seen:?}");
    // A climb that turns into a horizontal leg through a rounded corner.
    let points = [fly(0.0, 0.0, 10.0, 1.0), stop(10.0, 0.0, 10.0)];
    let (path, _) = plan_and_check(start, &points, &lim);
    assert!(path.corner_distance_m(0) > 0.0);
}

#[test]
fn sixteen_points_plan_and_seventeen_are_refused() {
    let start = v3(0.0, 0.0, 5.0);
    let ring: Vec<PathPoint> = (0..17)
        .map(|i| {
            let a = i as f32 * 0.7;
            fly(8.0 * a.cos(), 8.0 * a.sin(), 5.0 + (i % 3) as f32, 1.0)
        })
        .collect();
    let mut sixteen = ring[..16].to_vec();
    sixteen[15].stop = true;
    plan_and_check(start, &sixteen, &limits());
    assert_eq!(
        Path::plan(start, &ring, &limits()).unwrap_err(),
        PathError::TooManyPoints
    );
    assert_eq!(
        Path::plan(start, &[], &limits()).unwrap_err(),
        PathError::Empty
    );
}

#[test]
fn non_finite_and_non_positive_inputs_are_refused() {
    let start = v3(0.0, 0.0, 0.0);
    let good = [fly(5.0, 0.0, 0.0, 1.0), stop(5.0, 5.0, 0.0)];
    let lim = limits();
    assert!(Path::plan(start, &good, &lim).is_ok());
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let err = |start, points: &[PathPoint], lim| Path::plan(start, points, lim).unwrap_err();
        assert_eq!(err(v3(0.0, bad, 0.0), &good, &lim), PathError::NotFinite);
        let mut p = good;
        p[1].pos.z = bad;
        assert_eq!(err(start, &p, &lim), PathError::NotFinite);
        let mut p = good;
        p[0].acceptance_radius_m = bad;
        assert_eq!(err(start, &p, &lim), PathError::NotFinite);
        let mut p = good;
        p[0].speed_m_s = bad;
        assert_eq!(err(start, &p, &lim), PathError::NotFinite);
        let l = PathLimits { jerk: bad, ..lim };
        assert_eq!(err(start, &good, &l), PathError::NotFinite);
    }
    for bad in [0.0, -1.0] {
        let l = PathLimits { v_acc: bad, ..lim };
        assert_eq!(
            Path::plan(start, &good, &l).unwrap_err(),
            PathError::BadLimits
        );
        let mut p = good;
        p[0].acceptance_radius_m = bad;
        assert_eq!(
            Path::plan(start, &p, &lim).unwrap_err(),
            PathError::BadPoint
        );
        let mut p = good;
        p[1].speed_m_s = bad;
        assert_eq!(
            Path::plan(start, &p, &lim).unwrap_err(),
            PathError::BadPoint
        );
    }
    // Finite but too large for f32 arithmetic.
    let far = [stop(3e38, -3e38, 0.0)];
    assert_eq!(
        Path::plan(start, &far, &lim).unwrap_err(),
        PathError::OutOfRange
    );
}

#[test]
fn a_climb_to_rest_never_turns_into_a_descent_by_rounding() {
    // Found by the proptest: with a descent limit of ~0, f32 rounding of the smoothstep past 1
    // once gave a -5e-7 m/s descent at the end of the climb.
    let start = v3(0.0, -10.977448, 0.0);
    let end = v3(-0.09077209, 0.0, 1.7255471);
    let points = [PathPoint::fly(end, 4.316541e32, 1.7238517e24)];
    let lim = limits_from(&[
        24.446619,
        2.206952e13,
        5.832299e-34,
        3.1178904,
        9.673801e22,
        7.5914144e26,
    ]);
    let path = Path::plan(start, &points, &lim).unwrap();
    check_coarse(&path, &points, &lim);
    for t in (0..=path.duration_us()).step_by(100) {
        assert!(path.sample(t).vel.z >= 0.0, "{t}");
    }
}

#[test]
fn passed_and_corner_queries_past_the_end_are_harmless() {
    let points = [fly(5.0, 0.0, 0.0, 1.0), stop(5.0, 5.0, 0.0)];
    let path = Path::plan(Vector3::zeros(), &points, &limits()).unwrap();
    assert_eq!(path.passed_us(2), path.duration_us());
    assert_eq!(path.passed_us(usize::MAX), path.duration_us());
    assert_eq!(path.corner_distance_m(99), 0.0);
    assert_eq!(path.end(), points[1].pos);
    assert!(!path.is_empty());
}

/// Points on a coarse grid (so duplicates, collinear runs and reversals are common) or
/// anywhere in a 60 m box.
fn point() -> impl Strategy<Value = PathPoint> {
    let pos = prop_oneof![
        (-4i32..=4, -4i32..=4, 0i32..=2).prop_map(|(x, y, z)| v3(
            x as f32 * 2.5,
            y as f32 * 2.5,
            z as f32 * 2.0
        )),
        (-30.0f32..30.0, -30.0f32..30.0, 0.0f32..20.0).prop_map(|(x, y, z)| v3(x, y, z)),
    ];
    (
        pos,
        any::<bool>(),
        any::<bool>(),
        0.05f32..5.0,
        0.3f32..20.0,
    )
        .prop_map(|(pos, s1, s2, acceptance_radius_m, speed_m_s)| PathPoint {
            pos,
            // A stop one time in four.
            stop: s1 && s2,
            acceptance_radius_m,
            speed_m_s,
        })
}

fn path_limits() -> impl Strategy<Value = PathLimits> {
    (
        0.5f32..20.0,
        0.3f32..5.0,
        0.3f32..5.0,
        0.3f32..6.0,
        0.3f32..6.0,
        0.5f32..20.0,
    )
        .prop_map(
            |(cruise_m_s, up_m_s, down_m_s, h_acc, v_acc, jerk)| PathLimits {
                cruise_m_s,
                up_m_s,
                down_m_s,
                h_acc,
                v_acc,
                jerk,
            },
        )
}

fn any_point() -> impl Strategy<Value = PathPoint> {
    let f = || proptest::num::f32::ANY;
    (f(), f(), f(), any::<bool>(), f(), f()).prop_map(|(x, y, z, stop, r, s)| PathPoint {
        pos: v3(x, y, z),
        stop,
        acceptance_radius_m: r,
        speed_m_s: s,
    })
}

/// Any finite coordinate: one in eleven wild (every magnitude, subnormals, zero), so some
/// plans succeed with a few wild values in them.
fn finite_coord() -> impl Strategy<Value = f32> {
    use proptest::num::f32::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    prop_oneof![
        1 => POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO,
        10 => -50.0f32..50.0,
    ]
}

/// Any finite positive value: one in eleven wild.
fn finite_positive() -> impl Strategy<Value = f32> {
    use proptest::num::f32::{NORMAL, POSITIVE, SUBNORMAL};
    prop_oneof![1 => POSITIVE | NORMAL | SUBNORMAL, 10 => 1e-2f32..1e2]
}

fn finite_point() -> impl Strategy<Value = PathPoint> {
    let c = finite_coord;
    let p = finite_positive;
    (c(), c(), c(), any::<bool>(), p(), p()).prop_map(|(x, y, z, stop, r, s)| PathPoint {
        pos: v3(x, y, z),
        stop,
        acceptance_radius_m: r,
        speed_m_s: s,
    })
}

fn limits_from(l: &[f32]) -> PathLimits {
    PathLimits {
        cruise_m_s: l[0],
        up_m_s: l[1],
        down_m_s: l[2],
        h_acc: l[3],
        v_acc: l[4],
        jerk: l[5],
    }
}

/// 400 samples: finite and within the limits; rest at the last point at the end.
fn check_coarse(path: &Path, points: &[PathPoint], lim: &PathLimits) {
    let dur = path.duration_us();
    let speed_h = points
        .iter()
        .map(|p| p.speed_m_s.min(lim.cruise_m_s))
        .fold(0.0, f32::max);
    for i in 0..=400u64 {
        let s = path.sample(dur / 400 * i);
        let all = [s.pos, s.vel, s.acc];
        assert!(all.iter().all(|v| v.iter().all(|c| c.is_finite())), "{s:?}");
        assert!(horiz(&s.vel) <= 1.01 * speed_h, "{s:?}");
        assert!(s.vel.z <= 1.01 * lim.up_m_s, "{s:?}");
        assert!(-s.vel.z <= 1.01 * lim.down_m_s, "{s:?}");
        assert!(horiz(&s.acc) <= 1.02 * lim.h_acc, "{s:?}");
        assert!(s.acc.z.abs() <= 1.02 * lim.v_acc, "{s:?}");
    }
    let end = path.sample(dur);
    let last = points[points.len() - 1].pos;
    assert!((end.pos - last).amax() <= MERGE_DISTANCE_M, "{end:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn random_paths_plan_and_obey_every_check(
        start in point(),
        points in proptest::collection::vec(point(), 1..=16),
        lim in path_limits(),
    ) {
        let path = Path::plan(start.pos, &points, &lim);
        // Ordinary inputs always plan.
        prop_assert!(path.is_ok(), "{path:?}");
        let path = path.unwrap();
        let mut last = points.clone();
        let n = last.len();
        last[n - 1].stop = true;
        check(&path, start.pos, &last, &lim, 5_000);
    }

    #[test]
    fn arbitrary_floats_never_panic_and_plans_sample_finite(
        start in (proptest::num::f32::ANY, proptest::num::f32::ANY, proptest::num::f32::ANY),
        points in proptest::collection::vec(any_point(), 0..=17),
        l in proptest::collection::vec(proptest::num::f32::ANY, 6),
    ) {
        let lim = limits_from(&l);
        if let Ok(path) = Path::plan(v3(start.0, start.1, start.2), &points, &lim) {
            check_coarse(&path, &points, &lim);
            for k in 0..points.len() {
                prop_assert!(path.passed_us(k) <= path.duration_us());
                prop_assert!(path.corner_distance_m(k).is_finite());
            }
        }
    }

    #[test]
    fn any_finite_input_never_panics_and_plans_obey_the_limits(
        start in (finite_coord(), finite_coord(), finite_coord()),
        points in proptest::collection::vec(finite_point(), 1..=16),
        l in proptest::collection::vec(finite_positive(), 6),
    ) {
        let lim = limits_from(&l);
        let start = v3(start.0, start.1, start.2);
        match Path::plan(start, &points, &lim) {
            Err(e) => prop_assert!(e == PathError::OutOfRange, "{e:?}"),
            Ok(path) => check_coarse(&path, &points, &lim),
        }
    }
}
