//! Boundary conditions and internal consistency of each reference generator.

use nalgebra::Vector3;
use smh_firmware::trajectory::{Helix, Quintic};
use smh_firmware::{ReferenceSample, Trajectory};

fn assert_vec_close(a: &Vector3<f32>, b: &Vector3<f32>, tol: f32, what: &str) {
    assert!((a - b).amax() <= tol, "{what}: {a:?} vs {b:?}");
}

/// Velocity and acceleration agree with central differences of position and velocity.
fn check_derivatives(traj: &Trajectory, t_us: u64, tol_v: f32, tol_a: f32) {
    let h = 1_000u64; // 1 ms
    let (a, m, b) = (
        traj.sample(t_us - h),
        traj.sample(t_us),
        traj.sample(t_us + h),
    );
    let dt = 2.0 * h as f32 * 1e-6;
    assert_vec_close(
        &((b.pos - a.pos) / dt),
        &m.vel,
        tol_v,
        "velocity vs d pos/dt",
    );
    assert_vec_close(
        &((b.vel - a.vel) / dt),
        &m.acc,
        tol_a,
        "acceleration vs d vel/dt",
    );
}

#[test]
fn quintic_rests_at_both_ends_between_any_two_points() {
    let start = Vector3::new(1.0, -2.0, 0.5);
    let end = Vector3::new(-3.0, 4.0, 7.5);
    let q = Quintic {
        start,
        end,
        yaw_start: 0.2,
        yaw_end: -1.0,
        duration_us: 7_000_000,
    };
    let s0 = q.sample(0);
    assert_eq!(s0.pos, start);
    assert_eq!((s0.vel, s0.acc), (Vector3::zeros(), Vector3::zeros()));
    assert_eq!((s0.yaw, s0.yaw_rate, s0.yaw_acc), (0.2, 0.0, 0.0));
    for t in [7_000_000, 9_000_000, u64::MAX] {
        let s = q.sample(t);
        assert_eq!(s.pos, end);
        assert_eq!((s.vel, s.acc), (Vector3::zeros(), Vector3::zeros()));
        assert_eq!(s.yaw, -1.0);
    }
    // Just before the end the profile has (nearly) come to rest: C2 at the boundary.
    let near = q.sample(6_999_000);
    assert_vec_close(&near.pos, &end, 1e-5, "position near the end");
    assert!(near.vel.amax() < 1e-4 && near.acc.amax() < 0.1);
    // Midpoint by symmetry, and peak speed 15/8 * distance / T.
    let mid = q.sample(3_500_000);
    assert_vec_close(&mid.pos, &((start + end) / 2.0), 1e-5, "midpoint");
    assert_vec_close(
        &mid.vel,
        &((end - start) * (15.0 / 8.0 / 7.0)),
        1e-4,
        "peak speed",
    );
    assert!(mid.acc.amax() < 1e-4);
    let traj = Trajectory::Quintic(q);
    for t in [500_000, 2_000_000, 3_500_000, 6_000_000] {
        check_derivatives(&traj, t, 2e-3, 2e-3);
    }
}

#[test]
fn scenario_a_is_the_papers_quintic() {
    let q = Quintic::scenario_a();
    // q*(t) = 5 (10 s^3 - 15 s^4 + 6 s^5), s = t / 10.
    for t_s in [1.0f32, 2.5, 5.0, 8.0] {
        let s = t_s / 10.0;
        let expect = 5.0 * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
        let got = q.sample((t_s * 1e6) as u64).pos;
        assert_vec_close(&got, &Vector3::repeat(expect), 1e-5, "scenario A position");
    }
    assert!((q.yaw_start - core::f32::consts::FRAC_PI_4).abs() < 1e-6);
}

#[test]
fn helix_starts_at_its_origin_with_the_papers_derivatives_and_holds_at_the_end() {
    let origin = Vector3::new(1.0, 2.0, 3.0);
    let h = Helix::scenario_b(origin);
    let s0 = h.sample(0);
    assert_eq!(s0.pos, origin);
    let w_x = 2.0 * core::f32::consts::PI / 36.0;
    let w_y = 2.0 * core::f32::consts::PI / 18.0;
    assert_vec_close(
        &s0.vel,
        &Vector3::new(0.0, 2.0 * w_y, 1.0),
        1e-6,
        "initial velocity",
    );
    assert_vec_close(
        &s0.acc,
        &Vector3::new(2.0 * w_x * w_x, 0.0, 0.0),
        1e-6,
        "initial acceleration",
    );
    // x* = 2 (1 - cos(pi t / 18)), y* = 2 sin(pi t / 9), z* = t.
    for t_s in [4.5f32, 9.0, 18.0, 27.0, 59.0] {
        let t = t_s;
        let expect = origin
            + Vector3::new(
                2.0 * (1.0 - (core::f32::consts::PI * t / 18.0).cos()),
                2.0 * (core::f32::consts::PI * t / 9.0).sin(),
                t,
            );
        assert_vec_close(
            &h.sample((t_s * 1e6) as u64).pos,
            &expect,
            2e-5,
            "helix position",
        );
    }
    let traj = Trajectory::Helix(h);
    for t in [1_000_000, 13_000_000, 44_000_000] {
        check_derivatives(&traj, t, 1e-3, 1e-3);
    }
    let end = traj.sample(60_000_000);
    let later = traj.sample(3_600_000_000);
    assert_eq!(end.pos, later.pos);
    assert_eq!((later.vel, later.acc), (Vector3::zeros(), Vector3::zeros()));
    assert_eq!(traj.progress(30_000_000), 0.5);
    assert_eq!(traj.progress(90_000_000), 1.0);
}

#[test]
fn hold_is_constant_and_at_rest() {
    let s = ReferenceSample::hold(Vector3::new(1.0, 2.0, 3.0), 0.5);
    let traj = Trajectory::Hold(s);
    for t in [0, 1, 10_000_000, u64::MAX] {
        assert_eq!(traj.sample(t), s);
    }
    assert_eq!(
        (s.vel, s.acc, s.yaw_rate, s.yaw_acc),
        (Vector3::zeros(), Vector3::zeros(), 0.0, 0.0)
    );
}
