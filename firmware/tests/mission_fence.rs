//! Geofence: zones and limits, boundary points, exact segment checks, clipping, braking
//! prediction, capacity and refusal of bad input, and a proptest against a brute-force
//! winding number.

use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;
use smh_firmware::mission::fence::*;

fn v2(x: f32, y: f32) -> Vector2<f32> {
    Vector2::new(x, y)
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f32> {
    Vector3::new(x, y, z)
}

/// Axis-aligned square `[lo, hi]^2`, counter-clockwise.
fn square(lo: f32, hi: f32) -> [Vector2<f32>; 4] {
    [v2(lo, lo), v2(hi, lo), v2(hi, hi), v2(lo, hi)]
}

fn fence_square_100() -> Fence {
    let mut f = Fence::empty();
    f.add_polygon(ZoneKind::Inclusion, &square(0.0, 100.0))
        .unwrap();
    f
}

/// L shape: `[0, 20] x [0, 10]` plus `[0, 10] x [10, 20]`; the notch is `[10, 20] x [10, 20]`.
fn l_shape() -> [Vector2<f32>; 6] {
    [
        v2(0.0, 0.0),
        v2(20.0, 0.0),
        v2(20.0, 10.0),
        v2(10.0, 10.0),
        v2(10.0, 20.0),
        v2(0.0, 20.0),
    ]
}

fn brake() -> Braking {
    Braking {
        h_acc: 3.0,
        v_acc: 2.0,
        jerk: 10.0,
        margin_m: 1.0,
    }
}

#[test]
fn empty_fence_allows_everything_finite() {
    let f = Fence::empty();
    assert!(f.is_empty());
    for p in [v3(0.0, 0.0, 0.0), v3(1e6, -1e6, 5e3), v3(-3.0, 7.0, -100.0)] {
        assert!(f.contains(&p));
        assert_eq!(f.distance_to_boundary(&p), f32::INFINITY);
    }
    assert!(f.segment_allowed(&v3(-1e5, 0.0, 0.0), &v3(1e5, 3.0, 1e3)));
    assert_eq!(
        f.clip_segment(&v3(0.0, 0.0, 0.0), &v3(10.0, 0.0, 0.0)),
        v3(10.0, 0.0, 0.0)
    );
    assert!(!f.predict_breach(&v3(0.0, 0.0, 0.0), &v3(30.0, 0.0, 10.0), &brake()));
    assert!(!f.contains(&v3(f32::NAN, 0.0, 0.0)));
    assert!(Fence::default().is_empty());
}

#[test]
fn square_inclusion_allows_inside_and_refuses_outside() {
    let f = fence_square_100();
    assert!(!f.is_empty());
    assert!(f.contains(&v3(50.0, 50.0, 0.0)));
    assert!(
        f.contains(&v3(1.0, 99.0, 1000.0)),
        "zones are unlimited in height"
    );
    assert!(!f.contains(&v3(-1.0, 50.0, 0.0)));
    assert!(!f.contains(&v3(50.0, 100.5, 0.0)));
    assert!(!f.contains(&v3(200.0, 200.0, 0.0)));
    assert!((f.distance_to_boundary(&v3(50.0, 50.0, 0.0)) - 50.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(10.0, 30.0, 0.0)) - 10.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(-3.0, 50.0, 0.0)) + 3.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(103.0, 104.0, 0.0)) + 5.0).abs() < 1e-4);
}

#[test]
fn clockwise_and_closed_vertex_lists_are_the_same_polygon() {
    let mut ccw = square(0.0, 10.0).to_vec();
    let mut f = Fence::empty();
    ccw.reverse();
    f.add_polygon(ZoneKind::Inclusion, &ccw).unwrap();
    let mut closed = square(20.0, 30.0).to_vec();
    closed.push(closed[0]);
    closed.insert(1, closed[1]);
    f.add_polygon(ZoneKind::Inclusion, &closed).unwrap();
    assert_eq!(f.vertex_count(), 8, "repeated vertices are dropped");
    assert!(f.contains(&v3(5.0, 5.0, 0.0)));
    assert!(f.contains(&v3(25.0, 25.0, 0.0)));
    assert!(!f.contains(&v3(15.0, 15.0, 0.0)));
}

#[test]
fn exclusion_polygon_inside_inclusion_is_a_hole() {
    let mut f = fence_square_100();
    f.add_polygon(ZoneKind::Exclusion, &square(40.0, 60.0))
        .unwrap();
    assert!(!f.contains(&v3(50.0, 50.0, 10.0)));
    assert!(f.contains(&v3(30.0, 50.0, 10.0)));
    assert!(f.contains(&v3(70.0, 70.0, 10.0)));
    assert!(!f.contains(&v3(-5.0, 50.0, 10.0)));
    assert!((f.distance_to_boundary(&v3(50.0, 50.0, 0.0)) + 10.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(35.0, 50.0, 0.0)) - 5.0).abs() < 1e-4);
    // An exclusion zone alone: everything but the zone is allowed.
    let mut g = Fence::empty();
    g.add_polygon(ZoneKind::Exclusion, &square(40.0, 60.0))
        .unwrap();
    assert!(g.contains(&v3(1e4, -1e4, 0.0)));
    assert!(!g.contains(&v3(41.0, 59.0, 0.0)));
}

#[test]
fn circles_include_and_exclude() {
    let mut f = Fence::empty();
    f.add_circle(ZoneKind::Inclusion, v2(0.0, 0.0), 50.0)
        .unwrap();
    f.add_circle(ZoneKind::Exclusion, v2(20.0, 0.0), 5.0)
        .unwrap();
    assert!(f.contains(&v3(0.0, 0.0, 0.0)));
    assert!(f.contains(&v3(-35.0, 35.0, 0.0))); // 49.5 m from the centre
    assert!(!f.contains(&v3(36.0, 36.0, 0.0))); // 50.9 m
    assert!(!f.contains(&v3(21.0, 1.0, 0.0)));
    assert!(f.contains(&v3(20.0, 6.0, 0.0)));
    assert!((f.distance_to_boundary(&v3(10.0, 0.0, 0.0)) - 5.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(0.0, -60.0, 0.0)) + 10.0).abs() < 1e-4);
    assert!((f.distance_to_boundary(&v3(20.0, 0.0, 0.0)) + 5.0).abs() < 1e-4);
}

#[test]
fn several_inclusion_zones_are_a_union() {
    let mut f = Fence::empty();
    f.add_circle(ZoneKind::Inclusion, v2(0.0, 0.0), 10.0)
        .unwrap();
    f.add_polygon(ZoneKind::Inclusion, &square(5.0, 30.0))
        .unwrap();
    f.add_circle(ZoneKind::Inclusion, v2(100.0, 0.0), 10.0)
        .unwrap();
    assert!(f.contains(&v3(-5.0, 0.0, 0.0)));
    assert!(f.contains(&v3(25.0, 25.0, 0.0)));
    assert!(f.contains(&v3(100.0, 5.0, 0.0)));
    assert!(!f.contains(&v3(50.0, 0.0, 0.0)));
    // Through the overlap of the circle and the square: allowed.
    assert!(f.segment_allowed(&v3(-5.0, 0.0, 0.0), &v3(25.0, 25.0, 0.0)));
    // Between two disjoint zones: refused.
    assert!(!f.segment_allowed(&v3(0.0, 0.0, 0.0), &v3(100.0, 0.0, 0.0)));
}

#[test]
fn max_horizontal_distance_from_home() {
    let mut f = Fence::empty();
    f.set_limits(v3(10.0, 10.0, 5.0), 100.0, 0.0).unwrap();
    assert!(!f.is_empty());
    assert!(f.contains(&v3(10.0, 109.0, 500.0)), "vertical limit off");
    assert!(!f.contains(&v3(10.0, 111.0, 0.0)));
    assert!(!f.contains(&v3(-70.0, -70.0, 0.0))); // 113 m
    assert!((f.distance_to_boundary(&v3(10.0, 10.0, 0.0)) - 100.0).abs() < 1e-3);
    assert!(!f.segment_allowed(&v3(10.0, 10.0, 0.0), &v3(10.0, 200.0, 0.0)));
    let c = f.clip_segment(&v3(10.0, 10.0, 0.0), &v3(10.0, 200.0, 0.0));
    assert!((c - v3(10.0, 110.0, 0.0)).norm() < 1e-3, "{c}");
    // Limits of 0 switch the fence off again.
    f.set_limits(v3(0.0, 0.0, 0.0), 0.0, 0.0).unwrap();
    assert!(f.is_empty());
}

#[test]
fn max_vertical_distance_above_home() {
    let mut f = Fence::empty();
    f.set_limits(v3(0.0, 0.0, 100.0), 0.0, 50.0).unwrap();
    assert!(f.contains(&v3(1e4, 0.0, 149.0)), "horizontal limit off");
    assert!(!f.contains(&v3(0.0, 0.0, 151.0)));
    assert!(f.contains(&v3(0.0, 0.0, 20.0)), "no lower limit");
    assert!((f.distance_to_boundary(&v3(0.0, 0.0, 120.0)) - 30.0).abs() < 1e-4);
    assert!(!f.segment_allowed(&v3(0.0, 0.0, 100.0), &v3(30.0, 0.0, 160.0)));
    let c = f.clip_segment(&v3(0.0, 0.0, 100.0), &v3(30.0, 0.0, 160.0));
    assert!((c - v3(25.0, 0.0, 150.0)).norm() < 1e-3, "{c}");
    assert!(f.contains(&c));
}

#[test]
fn both_limits_and_a_zone_together() {
    let mut f = fence_square_100();
    f.set_limits(v3(50.0, 50.0, 0.0), 30.0, 40.0).unwrap();
    assert!(f.contains(&v3(50.0, 70.0, 30.0)));
    assert!(
        !f.contains(&v3(50.0, 85.0, 30.0)),
        "inside the polygon, beyond the distance"
    );
    assert!(!f.contains(&v3(50.0, 70.0, 45.0)), "too high");
    let d = f.distance_to_boundary(&v3(50.0, 60.0, 35.0));
    assert!((d - 5.0).abs() < 1e-4, "the ceiling is nearest: {d}");
}

#[test]
fn concave_l_shaped_polygon_excludes_its_notch() {
    let mut f = Fence::empty();
    f.add_polygon(ZoneKind::Inclusion, &l_shape()).unwrap();
    assert!(f.contains(&v3(5.0, 5.0, 0.0)));
    assert!(f.contains(&v3(15.0, 5.0, 0.0)));
    assert!(f.contains(&v3(5.0, 15.0, 0.0)));
    assert!(!f.contains(&v3(15.0, 15.0, 0.0)));
    // Both ends inside the L, the leg cuts the notch corner.
    let a = v3(18.0, 8.0, 0.0);
    let b = v3(8.0, 18.0, 0.0);
    assert!(!f.segment_allowed(&a, &b));
    let c = f.clip_segment(&a, &b);
    // Leaves through the edge y = 10 at x = 16.
    assert!((c - v3(16.0, 10.0, 0.0)).norm() < 1e-3, "{c}");
    // Around the inner corner: allowed.
    assert!(f.segment_allowed(&v3(18.0, 5.0, 0.0), &v3(5.0, 5.0, 0.0)));
    assert!(f.segment_allowed(&v3(5.0, 5.0, 0.0), &v3(5.0, 18.0, 0.0)));
    // Touching the reflex vertex (10, 10) only: allowed; just past it through the notch: not.
    assert!(f.segment_allowed(&v3(5.0, 15.0, 0.0), &v3(15.0, 5.0, 0.0)));
    assert!(f.segment_allowed(&v3(5.0, 14.0, 0.0), &v3(16.0, 5.0, 0.0)));
    assert!(!f.segment_allowed(&v3(6.0, 15.0, 0.0), &v3(15.0, 6.0, 0.0)));
}

#[test]
fn points_on_edges_and_vertices_are_allowed() {
    let mut f = fence_square_100();
    f.add_polygon(ZoneKind::Exclusion, &square(40.0, 60.0))
        .unwrap();
    f.add_circle(ZoneKind::Exclusion, v2(80.0, 80.0), 5.0)
        .unwrap();
    let on = [
        v3(0.0, 50.0, 0.0),    // inclusion edge
        v3(100.0, 100.0, 0.0), // inclusion vertex
        v3(0.0, 0.0, 0.0),     // inclusion vertex
        v3(40.0, 50.0, 0.0),   // exclusion edge
        v3(60.0, 60.0, 0.0),   // exclusion vertex
        v3(50.0, 40.0, 0.0),   // exclusion edge
        v3(85.0, 80.0, 0.0),   // exclusion circle
    ];
    for p in on {
        assert!(f.contains(&p), "{p}");
        let d = f.distance_to_boundary(&p);
        assert!((0.0..1e-4).contains(&d), "{p}: {d}");
    }
    // Just off the boundary, on the wrong side: refused.
    for p in [
        v3(-0.01, 50.0, 0.0),
        v3(100.01, 100.0, 0.0),
        v3(40.01, 50.0, 0.0),
        v3(59.99, 59.99, 0.0),
    ] {
        assert!(!f.contains(&p), "{p}");
        assert!(f.distance_to_boundary(&p) < 0.0);
    }
    // Concave polygon: the reflex vertex and points level with vertices (ray through a vertex).
    let mut g = Fence::empty();
    g.add_polygon(ZoneKind::Inclusion, &l_shape()).unwrap();
    assert!(g.contains(&v3(10.0, 10.0, 0.0)));
    assert!(g.contains(&v3(15.0, 10.0, 0.0)));
    assert!(
        g.contains(&v3(5.0, 10.0, 0.0)),
        "ray through the reflex vertex"
    );
    assert!(g.contains(&v3(5.0, 0.0, 0.0)));
    assert!(!g.contains(&v3(-5.0, 10.0, 0.0)));
    assert!(!g.contains(&v3(25.0, 10.0, 0.0)));
    assert!(!g.contains(&v3(15.0, 10.5, 0.0)));
    // A segment along an edge of an exclusion zone stays allowed.
    assert!(f.segment_allowed(&v3(40.0, 30.0, 0.0), &v3(40.0, 70.0, 0.0)));
}

#[test]
fn segment_across_exclusion_with_both_ends_outside_is_refused() {
    let mut f = fence_square_100();
    f.add_polygon(ZoneKind::Exclusion, &square(40.0, 60.0))
        .unwrap();
    let a = v3(30.0, 50.0, 10.0);
    let b = v3(70.0, 50.0, 10.0);
    assert!(f.contains(&a) && f.contains(&b));
    assert!(!f.segment_allowed(&a, &b));
    // Cutting a corner of it: refused; touching the corner (40, 60) only: allowed.
    assert!(!f.segment_allowed(&v3(35.0, 52.0, 0.0), &v3(45.0, 62.0, 0.0)));
    assert!(f.segment_allowed(&v3(35.0, 55.0, 0.0), &v3(45.0, 65.0, 0.0)));
    // Passing beside it: allowed.
    assert!(f.segment_allowed(&v3(30.0, 70.0, 0.0), &v3(70.0, 61.0, 0.0)));
    // A thin circle exclusion crossed by a leg whose ends are outside it.
    let mut g = Fence::empty();
    g.add_circle(ZoneKind::Exclusion, v2(0.0, 0.0), 0.5)
        .unwrap();
    assert!(!g.segment_allowed(&v3(-100.0, 0.2, 0.0), &v3(100.0, 0.2, 0.0)));
    assert!(g.segment_allowed(&v3(-100.0, 0.6, 0.0), &v3(100.0, 0.6, 0.0)));
}

#[test]
fn clip_segment_stops_on_the_boundary() {
    let mut f = fence_square_100();
    f.add_polygon(ZoneKind::Exclusion, &square(40.0, 60.0))
        .unwrap();
    f.add_circle(ZoneKind::Exclusion, v2(80.0, 20.0), 5.0)
        .unwrap();
    let cases = [
        (
            v3(50.0, 20.0, 3.0),
            v3(50.0, 150.0, 3.0),
            v3(50.0, 40.0, 3.0),
        ), // into the hole
        (
            v3(20.0, 20.0, 0.0),
            v3(-20.0, 20.0, 8.0),
            v3(0.0, 20.0, 4.0),
        ), // out of the square
        (
            v3(60.0, 20.0, 0.0),
            v3(100.0, 20.0, 0.0),
            v3(75.0, 20.0, 0.0),
        ), // into the circle
        (
            v3(10.0, 10.0, 0.0),
            v3(120.0, 120.0, 0.0),
            v3(40.0, 40.0, 0.0),
        ), // hole corner
    ];
    for (a, b, want) in cases {
        let c = f.clip_segment(&a, &b);
        assert!((c - want).norm() < 1e-3, "{a} -> {b}: {c}, want {want}");
        assert!(f.contains(&c));
        assert!(f.segment_allowed(&a, &c));
        assert!(f.distance_to_boundary(&c).abs() < 1e-3);
    }
    // Allowed leg: b itself. Start outside: a itself. Zero length: a.
    let (a, b) = (v3(10.0, 10.0, 0.0), v3(30.0, 90.0, 5.0));
    assert_eq!(f.clip_segment(&a, &b), b);
    let out = v3(50.0, 50.0, 0.0);
    assert_eq!(f.clip_segment(&out, &a), out);
    assert_eq!(f.clip_segment(&a, &a), a);
    assert!(f.segment_allowed(&a, &a));
    assert!(!f.segment_allowed(&out, &out));
    // Non-finite end: no motion.
    assert_eq!(f.clip_segment(&a, &v3(f32::NAN, 0.0, 0.0)), a);
}

#[test]
fn predict_breach_before_reaching_the_wall_at_speed() {
    let f = fence_square_100();
    // 5 m/s toward the wall x = 100 from 6 m away: 25/6 + 5*3/10 + 1 = 6.67 m to stop.
    let p = v3(94.0, 50.0, 10.0);
    assert!(f.contains(&p));
    assert!(f.predict_breach(&p, &v3(5.0, 0.0, 0.0), &brake()));
    // The same without the ramp and the margin: 4.17 m, stops in time.
    let bare = Braking {
        h_acc: 3.0,
        v_acc: 2.0,
        jerk: f32::INFINITY,
        margin_m: 0.0,
    };
    assert!(!f.predict_breach(&p, &v3(5.0, 0.0, 0.0), &bare));
    // Moving away from the wall, stationary well inside, slow approach far away.
    assert!(!f.predict_breach(&p, &v3(-5.0, 0.0, 0.0), &brake()));
    assert!(!f.predict_breach(&v3(50.0, 50.0, 0.0), &Vector3::zeros(), &brake()));
    assert!(!f.predict_breach(&v3(50.0, 50.0, 0.0), &v3(1.0, 1.0, -1.0), &brake()));
    // Diagonal speed counts as a vector: 4.24 m/s toward the corner (100, 100), 5.27 m to stop.
    assert!(f.predict_breach(&v3(97.0, 97.0, 0.0), &v3(3.0, 3.0, 0.0), &brake()));
    // Stationary outside: breach.
    assert!(f.predict_breach(&v3(101.0, 50.0, 0.0), &Vector3::zeros(), &brake()));
    let sp = brake().stopping_point(&p, &v3(5.0, 0.0, 0.0)).unwrap();
    assert!((sp.x - (94.0 + 25.0 / 6.0 + 1.5 + 1.0)).abs() < 1e-4 && sp.y == 50.0 && sp.z == 10.0);
}

#[test]
fn predict_breach_of_the_ceiling_uses_vertical_braking() {
    let mut f = Fence::empty();
    f.set_limits(v3(0.0, 0.0, 0.0), 0.0, 30.0).unwrap();
    let b = Braking {
        h_acc: 3.0,
        v_acc: 2.0,
        jerk: 10.0,
        margin_m: 0.5,
    };
    // 3 m/s up from 27 m: 9/4 + 3*2/10 + 0.5 = 3.35 m > 3 m.
    assert!(f.predict_breach(&v3(0.0, 0.0, 27.0), &v3(0.0, 0.0, 3.0), &b));
    // From 26 m it stops at 29.35 m.
    assert!(!f.predict_breach(&v3(0.0, 0.0, 26.0), &v3(0.0, 0.0, 3.0), &b));
    // Descending is never a breach of a ceiling.
    assert!(!f.predict_breach(&v3(0.0, 0.0, 29.9), &v3(20.0, 0.0, -3.0), &b));
}

#[test]
fn predict_breach_sees_an_exclusion_zone_between_here_and_the_stop() {
    let mut f = Fence::empty();
    f.add_circle(ZoneKind::Exclusion, v2(5.0, 0.0), 1.0)
        .unwrap();
    // Stops at x = 14.1, beyond the zone: the straight path to the stop crosses it.
    assert!(f.predict_breach(&v3(0.0, 0.0, 0.0), &v3(8.0, 0.0, 0.0), &brake()));
    assert!(!f.predict_breach(&v3(0.0, 3.0, 0.0), &v3(8.0, 0.0, 0.0), &brake()));
}

#[test]
fn predict_breach_fails_safe_on_bad_input() {
    let f = fence_square_100();
    let p = v3(50.0, 50.0, 0.0);
    let v = v3(1.0, 0.0, 0.0);
    for b in [
        Braking {
            h_acc: 0.0,
            ..brake()
        },
        Braking {
            v_acc: f32::NAN,
            ..brake()
        },
        Braking {
            jerk: 0.0,
            ..brake()
        },
        Braking {
            margin_m: -1.0,
            ..brake()
        },
        Braking {
            h_acc: f32::INFINITY,
            ..brake()
        },
    ] {
        assert!(!b.is_valid());
        assert!(f.predict_breach(&p, &v, &b), "{b:?}");
    }
    assert!(f.predict_breach(&p, &v3(f32::NAN, 0.0, 0.0), &brake()));
    assert!(f.predict_breach(&v3(50.0, f32::INFINITY, 0.0), &v, &brake()));
}

#[test]
fn capacity_errors_leave_the_fence_unchanged() {
    let mut f = Fence::empty();
    for i in 0..MAX_ZONES {
        f.add_circle(ZoneKind::Exclusion, v2(100.0 * i as f32, 0.0), 10.0)
            .unwrap();
    }
    assert_eq!(
        f.add_circle(ZoneKind::Exclusion, v2(0.0, 500.0), 10.0),
        Err(FenceError::TooManyZones)
    );
    assert_eq!(
        f.add_polygon(ZoneKind::Inclusion, &square(0.0, 1.0)),
        Err(FenceError::TooManyZones)
    );
    assert_eq!(f.zone_count(), MAX_ZONES);

    // 64 vertices fit (in two polygons), the 65th does not.
    let ring = |n: usize, cx: f32| -> Vec<Vector2<f32>> {
        (0..n)
            .map(|k| {
                let a = k as f32 * core::f32::consts::TAU / n as f32;
                v2(cx + 10.0 * a.cos(), 10.0 * a.sin())
            })
            .collect()
    };
    let mut g = Fence::empty();
    g.add_polygon(ZoneKind::Inclusion, &ring(60, 0.0)).unwrap();
    assert_eq!(
        g.add_polygon(ZoneKind::Inclusion, &ring(5, 50.0)),
        Err(FenceError::TooManyVertices)
    );
    g.add_polygon(ZoneKind::Inclusion, &ring(4, 50.0)).unwrap();
    assert_eq!(g.vertex_count(), MAX_VERTICES);
    assert_eq!(
        g.add_polygon(ZoneKind::Inclusion, &ring(3, 100.0)),
        Err(FenceError::TooManyVertices)
    );
    assert_eq!(g.zone_count(), 2);
    // 64 distinct vertices plus a closing repeat of the first fit alone.
    let mut closed = ring(64, 0.0);
    closed.push(closed[0]);
    let mut k = Fence::empty();
    k.add_polygon(ZoneKind::Exclusion, &closed).unwrap();
    assert_eq!(k.vertex_count(), MAX_VERTICES);
    assert_eq!(
        Fence::empty().add_polygon(ZoneKind::Inclusion, &ring(65, 0.0)),
        Err(FenceError::TooManyVertices)
    );

    let mut h = Fence::empty();
    assert_eq!(
        h.add_polygon(ZoneKind::Inclusion, &[v2(0.0, 0.0), v2(1.0, 0.0)]),
        Err(FenceError::TooFewVertices)
    );
    assert_eq!(
        h.add_polygon(ZoneKind::Inclusion, &[]),
        Err(FenceError::TooFewVertices)
    );
    assert_eq!(
        h.add_polygon(
            ZoneKind::Inclusion,
            &[v2(0.0, 0.0), v2(1.0, 0.0), v2(1.0, 0.0), v2(0.0, 0.0)]
        ),
        Err(FenceError::TooFewVertices),
        "only 2 distinct vertices"
    );
    assert!(h.is_empty());
    assert_eq!(h.vertex_count(), 0);
}

#[test]
fn non_finite_and_bad_input_is_refused() {
    let mut f = Fence::empty();
    let mut tri = [v2(0.0, 0.0), v2(10.0, 0.0), v2(0.0, 10.0)];
    tri[1].y = f32::NAN;
    assert_eq!(
        f.add_polygon(ZoneKind::Inclusion, &tri),
        Err(FenceError::NotFinite)
    );
    tri[1].y = f32::INFINITY;
    assert_eq!(
        f.add_polygon(ZoneKind::Exclusion, &tri),
        Err(FenceError::NotFinite)
    );
    assert_eq!(
        f.add_circle(ZoneKind::Inclusion, v2(f32::NAN, 0.0), 5.0),
        Err(FenceError::NotFinite)
    );
    assert_eq!(
        f.add_circle(ZoneKind::Inclusion, v2(0.0, 0.0), f32::NAN),
        Err(FenceError::NotFinite)
    );
    assert_eq!(
        f.add_circle(ZoneKind::Inclusion, v2(0.0, 0.0), 0.0),
        Err(FenceError::BadRadius)
    );
    assert_eq!(
        f.add_circle(ZoneKind::Inclusion, v2(0.0, 0.0), -3.0),
        Err(FenceError::BadRadius)
    );
    assert_eq!(
        f.set_limits(v3(0.0, f32::NAN, 0.0), 10.0, 10.0),
        Err(FenceError::NotFinite)
    );
    assert_eq!(
        f.set_limits(v3(0.0, 0.0, 0.0), f32::INFINITY, 10.0),
        Err(FenceError::NotFinite)
    );
    assert!(f.is_empty());
    // A bow tie, a spike folding back, collinear vertices, a figure 8 touching at a vertex.
    let bad: [&[Vector2<f32>]; 4] = [
        &[v2(0.0, 0.0), v2(10.0, 10.0), v2(10.0, 0.0), v2(0.0, 10.0)],
        &[
            v2(0.0, 0.0),
            v2(10.0, 0.0),
            v2(20.0, 0.0),
            v2(10.0, 0.0),
            v2(10.0, 10.0),
        ],
        &[v2(0.0, 0.0), v2(5.0, 0.0), v2(10.0, 0.0)],
        &[
            v2(0.0, 0.0),
            v2(5.0, 5.0),
            v2(10.0, 0.0),
            v2(10.0, 10.0),
            v2(5.0, 5.0),
            v2(0.0, 10.0),
        ],
    ];
    for poly in bad {
        assert_eq!(
            f.add_polygon(ZoneKind::Inclusion, poly),
            Err(FenceError::SelfIntersecting),
            "{poly:?}"
        );
    }
    assert!(f.is_empty());
    // Non-finite points are never allowed, even by a fence without zones.
    f.add_polygon(ZoneKind::Exclusion, &square(0.0, 1.0))
        .unwrap();
    for p in [
        v3(f32::NAN, 5.0, 5.0),
        v3(5.0, f32::INFINITY, 5.0),
        v3(5.0, 5.0, f32::NEG_INFINITY),
    ] {
        assert!(!f.contains(&p));
        assert!(!Fence::empty().contains(&p));
        assert_eq!(f.distance_to_boundary(&p), f32::NEG_INFINITY);
        assert!(!f.segment_allowed(&p, &v3(5.0, 5.0, 5.0)));
        assert!(!f.segment_allowed(&v3(5.0, 5.0, 5.0), &p));
    }
}

#[test]
fn vertical_segment_and_zero_length_segment() {
    let mut f = fence_square_100();
    f.set_limits(v3(50.0, 50.0, 0.0), 0.0, 20.0).unwrap();
    let a = v3(50.0, 50.0, 0.0);
    assert!(f.segment_allowed(&a, &a));
    assert!(f.segment_allowed(&a, &v3(50.0, 50.0, 20.0)));
    assert!(!f.segment_allowed(&a, &v3(50.0, 50.0, 21.0)));
    let c = f.clip_segment(&a, &v3(50.0, 50.0, 40.0));
    assert!((c - v3(50.0, 50.0, 20.0)).norm() < 1e-3, "{c}");
}

#[test]
fn clear_removes_zones_and_limits() {
    let mut f = fence_square_100();
    f.set_limits(v3(0.0, 0.0, 0.0), 10.0, 10.0).unwrap();
    let g = f.clone();
    f.clear();
    assert!(f.is_empty());
    assert!(!g.is_empty());
    assert!(f.contains(&v3(-500.0, 0.0, 500.0)));
}

// ---------------------------------------------------------------------------------------------
// Property tests.

/// Brute force: winding number from the sum of the angles each edge subtends at `q` (f64).
fn winding_number(poly: &[Vector2<f32>], q: Vector2<f32>) -> i32 {
    let mut total = 0.0f64;
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ax, ay) = (a.x as f64 - q.x as f64, a.y as f64 - q.y as f64);
        let (bx, by) = (b.x as f64 - q.x as f64, b.y as f64 - q.y as f64);
        total += (ax * by - ay * bx).atan2(ax * bx + ay * by);
    }
    (total / core::f64::consts::TAU).round() as i32
}

/// Distance from `q` to the polygon's edges (f64), to keep the comparison off the boundary.
fn edge_distance(poly: &[Vector2<f32>], q: Vector2<f32>) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..poly.len() {
        let a = poly[i].cast::<f64>();
        let b = poly[(i + 1) % poly.len()].cast::<f64>();
        let q = q.cast::<f64>();
        let e = b - a;
        let t = if e.norm_squared() > 0.0 {
            ((q - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((q - a - e * t).norm());
    }
    best
}

/// Star-shaped polygon around `c` with every angular step below pi (so it is simple): steps
/// in `[0.5, 1]` normalised to a full turn, 4 to 19 vertices, random radii.
fn star_polygon() -> impl Strategy<Value = Vec<Vector2<f32>>> {
    (
        prop::collection::vec((0.5f32..1.0, 1.0f32..50.0), 4..20),
        -100.0f32..100.0,
        -100.0f32..100.0,
        0.0f32..1.0,
    )
        .prop_map(|(steps, cx, cy, phase)| {
            let total: f32 = steps.iter().map(|s| s.0).sum();
            let mut u = phase;
            steps
                .iter()
                .map(|&(s, r)| {
                    let a = u * core::f32::consts::TAU;
                    u += s / total;
                    v2(cx + r * a.cos(), cy + r * a.sin())
                })
                .collect()
        })
}

/// Random points, half of them level with the grid vertices of `random_polygons_...` (rays
/// through vertices and along horizontal edges).
fn point() -> impl Strategy<Value = Vector2<f32>> {
    prop_oneof![
        (-200.0f32..200.0, -200.0f32..200.0).prop_map(|(x, y)| v2(x, y)),
        (-60.0f32..60.0, -20i32..20).prop_map(|(x, k)| v2(x, k as f32 * 2.5)),
    ]
}

fn wild_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -100.0f32..100.0,
        1 => any::<f32>(),
        1 => Just(0.0f32),
        1 => Just(f32::NAN),
    ]
}

fn wild_v3() -> impl Strategy<Value = Vector3<f32>> {
    (wild_f32(), wild_f32(), wild_f32()).prop_map(|(x, y, z)| v3(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Arbitrary vertex lists (self-intersecting, repeated, collinear) and points: nothing
    /// panics, and an accepted polygon agrees with the winding number off its boundary.
    #[test]
    fn random_polygons_agree_with_winding_number(
        verts in prop::collection::vec(
            prop_oneof![(-20i32..20, -20i32..20).prop_map(|(x, y)| v2(x as f32 * 2.5, y as f32 * 2.5)),
                        (-50.0f32..50.0, -50.0f32..50.0).prop_map(|(x, y)| v2(x, y))],
            0..12),
        pts in prop::collection::vec(point(), 1..20),
    ) {
        let mut f = Fence::empty();
        if f.add_polygon(ZoneKind::Inclusion, &verts).is_ok() {
            for q in pts {
                let p = v3(q.x, q.y, 0.0);
                let inside = f.contains(&p);
                let d = f.distance_to_boundary(&p);
                prop_assert_eq!(inside, d >= 0.0);
                if edge_distance(&verts, q) > 1e-3 {
                    prop_assert_eq!(inside, winding_number(&verts, q) != 0, "{:?} {:?}", verts, q);
                    prop_assert!((d.abs() as f64 - edge_distance(&verts, q)).abs() < 1e-3);
                }
            }
        }
    }

    /// Star-shaped polygons are always accepted and agree with the winding number, for inclusion
    /// and exclusion zones alike.
    #[test]
    fn star_polygons_agree_with_winding_number(
        poly in star_polygon(),
        pts in prop::collection::vec(point(), 1..20),
    ) {
        let mut inc = Fence::empty();
        let mut exc = Fence::empty();
        prop_assert_eq!(inc.add_polygon(ZoneKind::Inclusion, &poly), Ok(()));
        prop_assert_eq!(exc.add_polygon(ZoneKind::Exclusion, &poly), Ok(()));
        for q in pts {
            let p = v3(q.x, q.y, 3.0);
            if edge_distance(&poly, q) > 1e-3 {
                let w = winding_number(&poly, q) != 0;
                prop_assert_eq!(inc.contains(&p), w);
                prop_assert_eq!(exc.contains(&p), !w);
            } else {
                prop_assert!(inc.contains(&p) || exc.contains(&p), "boundary is allowed by one of them");
            }
        }
    }

    /// Segment checks against dense sampling: an allowed segment has no refused sample, a
    /// refused one has its clip point allowed and on the way.
    #[test]
    fn segment_checks_agree_with_sampling(
        poly in star_polygon(),
        hole in (-30.0f32..30.0, -30.0f32..30.0, 1.0f32..15.0),
        a in (-40.0f32..40.0, -40.0f32..40.0, -10.0f32..55.0),
        b in (-40.0f32..40.0, -40.0f32..40.0, -10.0f32..55.0),
    ) {
        // Everything around the polygon's vertex mean, so that most legs start inside.
        let c = poly.iter().sum::<Vector2<f32>>() / poly.len() as f32;
        let mut f = Fence::empty();
        f.add_polygon(ZoneKind::Inclusion, &poly).unwrap();
        f.add_circle(ZoneKind::Exclusion, c + v2(hole.0, hole.1), hole.2).unwrap();
        f.set_limits(v3(c.x, c.y, 0.0), 45.0, 50.0).unwrap();
        let (a, b) = (v3(c.x + a.0, c.y + a.1, a.2), v3(c.x + b.0, c.y + b.1, b.2));
        let allowed = f.segment_allowed(&a, &b);
        let n = 2000;
        let samples_ok = (0..=n).all(|k| {
            let p = a + (b - a) * (k as f32 / n as f32);
            f.contains(&p) || f.distance_to_boundary(&p) > -1e-3
        });
        if allowed {
            prop_assert!(samples_ok);
        }
        let c = f.clip_segment(&a, &b);
        if f.contains(&a) {
            prop_assert!(f.contains(&c));
            prop_assert!(f.segment_allowed(&a, &c));
            if !allowed {
                prop_assert!(f.distance_to_boundary(&c) < 1e-2, "clip {} not at the boundary", c);
            } else {
                prop_assert_eq!(c, b);
            }
        } else {
            prop_assert!(!allowed);
            prop_assert_eq!(c, a);
        }
    }

    /// Whatever the input (NaN, infinities, huge values, degenerate shapes), nothing panics.
    #[test]
    fn never_panics(
        verts in prop::collection::vec((wild_f32(), wild_f32()).prop_map(|(x, y)| v2(x, y)), 0..10),
        centre in (wild_f32(), wild_f32()), radius in wild_f32(),
        home in wild_v3(), hor in wild_f32(), ver in wild_f32(),
        p in wild_v3(), q in wild_v3(),
        b in (wild_f32(), wild_f32(), wild_f32(), wild_f32()),
    ) {
        let mut f = Fence::empty();
        let _ = f.add_polygon(ZoneKind::Exclusion, &verts);
        let _ = f.add_polygon(ZoneKind::Inclusion, &verts);
        let _ = f.add_circle(ZoneKind::Inclusion, v2(centre.0, centre.1), radius);
        let _ = f.set_limits(home, hor, ver);
        let brake = Braking { h_acc: b.0, v_acc: b.1, jerk: b.2, margin_m: b.3 };
        let inside = f.contains(&p);
        let d = f.distance_to_boundary(&p);
        prop_assert_eq!(inside, d >= 0.0);
        let allowed = f.segment_allowed(&p, &q);
        let c = f.clip_segment(&p, &q);
        if inside && q.iter().all(|x| x.is_finite()) {
            prop_assert!(f.contains(&c) || !c.iter().all(|x| x.is_finite()));
        }
        if allowed {
            prop_assert!(inside);
        }
        let _ = f.predict_breach(&p, &q, &brake);
        let _ = brake.stopping_point(&p, &q);
    }
}
