//! The C² setpoint shaper: limits, no overshoot, re-targeting continuity, yaw wrapping,
//! velocity mode, refusal of non-finite input.

#![allow(clippy::field_reassign_with_default)]

use nalgebra::Vector3;
use smh_firmware::control::wrap_pi;
use smh_firmware::flight::{Goal, Shaper, ShaperLimits};
use smh_firmware::ReferenceSample;

const DT: f32 = 0.01;

fn shaper_at(p: Vector3<f32>, yaw: f32) -> Shaper {
    Shaper::new(ShaperLimits::default(), DT, &ReferenceSample::hold(p, yaw)).unwrap()
}

/// Steps until settled (or `max_s`), checking the limits and continuity on every tick.
/// Returns the samples.
fn run(s: &mut Shaper, max_s: f32) -> Vec<ReferenceSample> {
    let l = *s.limits();
    let mut prev = s.sample();
    let mut out = vec![prev];
    for _ in 0..(max_s / DT) as usize {
        let r = s.step();
        assert!(r.is_finite());
        let h = r.vel.xy().norm();
        assert!(h <= l.h_vel * 1.001 + 1e-4, "xy speed {h}");
        assert!(r.vel.z <= l.up_vel * 1.001 + 1e-4 && r.vel.z >= -l.down_vel * 1.001 - 1e-4);
        assert!(
            r.acc.xy().norm() <= l.h_acc * 1.001 + 1e-4,
            "xy acc {:?}",
            r.acc
        );
        assert!(r.acc.z.abs() <= l.v_acc * 1.001 + 1e-4);
        assert!(r.yaw_rate.abs() <= l.yaw_rate * 1.001 + 1e-4);
        assert!(r.yaw_acc.abs() <= l.yaw_acc * 1.001 + 1e-4);
        // Jerk bounded, hence acceleration continuous.
        let j = (r.acc - prev.acc) / DT;
        assert!(j.xy().norm() <= l.h_jerk * 1.01 + 1e-3, "xy jerk {j:?}");
        assert!(j.z.abs() <= l.v_jerk * 1.01 + 1e-3);
        assert!(((r.yaw_acc - prev.yaw_acc) / DT).abs() <= l.yaw_jerk * 1.01 + 1e-3);
        prev = r;
        out.push(r);
        if s.settled(1e-3, 1e-3) {
            break;
        }
    }
    out
}

#[test]
fn steps_of_every_size_arrive_without_overshoot_within_limits() {
    for &d in &[0.001f32, 0.05, 0.3, 1.0, 2.0, 4.0, 10.0, 100.0] {
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut s = shaper_at(Vector3::zeros(), 0.0);
                let mut t = Vector3::zeros();
                t[axis] = sign * d;
                s.set_position_target(t).unwrap();
                let out = run(&mut s, 400.0);
                assert!(s.settled(1e-3, 1e-3), "axis {axis} step {d} not settled");
                let over = out
                    .iter()
                    .map(|r| sign * r.pos[axis] - d)
                    .fold(f32::MIN, f32::max);
                assert!(
                    over <= 0.01 * d + 1e-5,
                    "axis {axis} step {d}: overshoot {over}"
                );
                // Other axes untouched.
                let last = out.last().unwrap();
                assert!((last.pos - t).norm() <= 1e-3 + 1e-6 * d);
            }
        }
    }
}

#[test]
fn hundred_metre_step_reaches_the_velocity_limit() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    s.set_position_target(Vector3::new(100.0, 0.0, 0.0))
        .unwrap();
    let out = run(&mut s, 200.0);
    let vmax = out.iter().map(|r| r.vel.x).fold(0.0, f32::max);
    let amax = out.iter().map(|r| r.acc.x.abs()).fold(0.0, f32::max);
    assert!(vmax > 1.99 && vmax <= 2.0 + 1e-3, "vmax {vmax}");
    assert!(amax > 1.5 && amax <= 2.0 + 1e-3, "amax {amax}");
    // Total time near the ideal: 100 m / 2 m/s plus ramps.
    assert!(out.len() as f32 * DT < 60.0);
}

#[test]
fn diagonal_step_is_a_straight_line_within_the_vector_limits() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    let t = Vector3::new(30.0, -10.0, 0.0);
    s.set_position_target(t).unwrap();
    let out = run(&mut s, 200.0);
    let dir = t.xy().normalize();
    for r in &out {
        let off = r.pos.xy() - dir * r.pos.xy().dot(&dir);
        assert!(off.norm() < 1e-3, "off the line by {}", off.norm());
    }
    let vmax = out.iter().map(|r| r.vel.xy().norm()).fold(0.0, f32::max);
    assert!(vmax > 1.98, "uses the full vector speed: {vmax}");
}

#[test]
fn vertical_limits_are_asymmetric() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    s.set_position_target(Vector3::new(0.0, 0.0, 20.0)).unwrap();
    let up = run(&mut s, 100.0);
    assert!(up.iter().map(|r| r.vel.z).fold(0.0, f32::max) > 1.49);
    s.set_position_target(Vector3::zeros()).unwrap();
    let down = run(&mut s, 100.0);
    let vmin = down.iter().map(|r| r.vel.z).fold(0.0, f32::min);
    assert!((-1.0 - 1e-3..-0.99).contains(&vmin), "descent {vmin}");
}

#[test]
fn retargeting_mid_flight_keeps_pos_vel_acc_continuous() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    s.set_position_target(Vector3::new(20.0, 0.0, 5.0)).unwrap();
    let mut prev = s.sample();
    let targets = [
        Vector3::new(-5.0, 10.0, 0.0),
        Vector3::new(3.0, 3.0, 3.0),
        Vector3::new(3.0, 3.0, 3.0),
        Vector3::new(50.0, -40.0, 10.0),
    ];
    for (k, t) in targets.iter().enumerate() {
        for _ in 0..(150 + 37 * k) {
            let r = s.step();
            assert!((r.pos - prev.pos).amax() <= 2.0 * DT * 1.01, "pos jump");
            assert!((r.vel - prev.vel).amax() <= 2.0 * DT * 1.01, "vel jump");
            assert!((r.acc - prev.acc).amax() <= 4.0 * DT * 1.01, "acc jump");
            prev = r;
        }
        s.set_position_target(*t).unwrap();
    }
    run(&mut s, 300.0);
    assert!((s.sample().pos - targets[3]).norm() < 2e-3);
}

#[test]
fn yaw_takes_the_shortest_way_across_pi() {
    let mut s = shaper_at(Vector3::zeros(), 3.0);
    s.set_yaw_target(-3.0).unwrap();
    let out = run(&mut s, 30.0);
    // Shortest way from 3.0 to -3.0 is +0.283 rad through pi: yaw rate never negative.
    assert!(out.iter().all(|r| r.yaw_rate >= -1e-4));
    assert!(
        out.iter().all(|r| r.yaw.abs() >= 2.99 - 1e-4),
        "went the long way"
    );
    assert!(wrap_pi(s.sample().yaw + 3.0).abs() < 2e-3);
    // A target given unwrapped (10 pi + 1) means 1 rad.
    s.set_yaw_target(10.0 * core::f32::consts::PI + 1.0)
        .unwrap();
    run(&mut s, 30.0);
    assert!(wrap_pi(s.sample().yaw - 1.0).abs() < 2e-3);
}

#[test]
fn yaw_rate_mode_wraps_and_stays_bounded() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    s.set_yaw_rate_target(5.0).unwrap(); // clamped to 1 rad/s
    for _ in 0..10_000 {
        let r = s.step();
        assert!(r.yaw.abs() <= core::f32::consts::PI + 1e-5);
        assert!(r.yaw_rate <= 1.0 + 1e-4);
    }
    assert!((s.sample().yaw_rate - 1.0).abs() < 1e-4);
}

#[test]
fn velocity_mode_integrates_and_brakes_smoothly() {
    let mut s = shaper_at(Vector3::new(0.0, 0.0, 10.0), 0.0);
    s.set_velocity_target(Vector3::new(0.0, 0.0, -0.7)).unwrap();
    let out = run(&mut s, 5.0);
    assert!((out.last().unwrap().vel.z + 0.7).abs() < 1e-3);
    let z0 = s.sample().pos.z;
    for _ in 0..100 {
        s.step();
    }
    assert!((s.sample().pos.z - (z0 - 0.7)).abs() < 0.01);
    // Over-limit target is clamped; vector clamp horizontally.
    s.set_velocity_target(Vector3::new(30.0, 30.0, 0.0))
        .unwrap();
    let out = run(&mut s, 10.0);
    assert!(out.iter().all(|r| r.vel.xy().norm() <= 2.0 + 2e-3));
    // Stop.
    s.set_velocity_target(Vector3::zeros()).unwrap();
    run(&mut s, 10.0);
    assert!(s.sample().vel.norm() < 2e-3, "{:?}", s.sample());
}

#[test]
fn reset_is_bumpless_and_brakes_from_the_given_motion() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    let mut start = ReferenceSample::hold(Vector3::new(1.0, 2.0, 3.0), 0.5);
    start.vel = Vector3::new(1.5, 0.0, -0.5);
    start.acc = Vector3::new(0.5, 0.0, 0.0);
    s.reset(&start).unwrap();
    assert_eq!(s.sample(), start);
    let r = s.step();
    assert!((r.pos - start.pos - start.vel * DT).norm() < 1e-3);
    assert!((r.vel - start.vel).norm() < 0.05);
    run(&mut s, 20.0);
    assert!(s.sample().vel.norm() < 1e-3);
    // Reset beyond the limits: still continuous, recovers within the limits.
    start.vel = Vector3::new(10.0, 0.0, 0.0);
    start.acc = Vector3::new(5.0, 0.0, 0.0);
    s.reset(&start).unwrap();
    let mut prev = s.sample();
    for _ in 0..2000 {
        let r = s.step();
        assert!((r.acc - prev.acc).norm() <= 4.0 * DT * 1.01 + 1e-4);
        prev = r;
    }
    assert!(s.sample().vel.norm() < 1e-3);
}

#[test]
fn non_finite_inputs_are_refused_and_not_stored() {
    let mut s = shaper_at(Vector3::new(1.0, 1.0, 1.0), 0.0);
    s.set_position_target(Vector3::new(2.0, 1.0, 1.0)).unwrap();
    let goals = s.goals();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert!(s.set_position_target(Vector3::new(bad, 0.0, 0.0)).is_err());
        assert!(s.set_velocity_target(Vector3::new(0.0, bad, 0.0)).is_err());
        assert!(s.set_yaw_target(bad).is_err());
        assert!(s.set_yaw_rate_target(bad).is_err());
        assert!(s
            .set_goals(
                Goal::Position(0.0),
                Goal::Velocity(bad),
                Goal::Position(0.0)
            )
            .is_err());
        let mut r = ReferenceSample::hold(Vector3::zeros(), 0.0);
        r.acc.z = bad;
        assert!(s.reset(&r).is_err());
        assert!(s
            .reset_xyz(
                Vector3::zeros(),
                Vector3::new(bad, 0.0, 0.0),
                Vector3::zeros()
            )
            .is_err());
    }
    assert_eq!(s.goals(), goals);
    run(&mut s, 20.0);
    assert!((s.sample().pos - Vector3::new(2.0, 1.0, 1.0)).norm() < 2e-3);
    let mut l = ShaperLimits::default();
    l.h_acc = f32::NAN;
    assert!(Shaper::new(l, DT, &ReferenceSample::hold(Vector3::zeros(), 0.0)).is_err());
    assert!(Shaper::new(
        ShaperLimits::default(),
        0.0,
        &ReferenceSample::hold(Vector3::zeros(), 0.0)
    )
    .is_err());
    assert!(s.set_limits(l).is_err());
}

#[test]
fn huge_but_finite_targets_stay_finite() {
    let mut s = shaper_at(Vector3::zeros(), 0.0);
    s.set_position_target(Vector3::new(f32::MAX, -f32::MAX, f32::MAX))
        .unwrap();
    for _ in 0..1000 {
        assert!(s.step().is_finite());
    }
    s.set_yaw_target(f32::MAX).unwrap();
    for _ in 0..1000 {
        assert!(s.step().is_finite());
    }
}
