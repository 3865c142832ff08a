//! Scenario tests on a simulated flight (see `common`).
#![allow(clippy::field_reassign_with_default)]
mod common;
use common::*;
use nalgebra::Vector3;
use smh_estimator::*;

fn report(name: &str, r: &Run, t0: f64, t1: f64) {
    let s = r.est.status();
    eprintln!(
        "{name}: pos rms {:.4} m, vel rms {:.4} m/s, att rms {:.3} deg, max pos {:.4} m, max att {:.3} deg; \
         gyro bias err {:.4} deg/s\n  {:?}",
        r.rms(t0, t1, |x| x.pos_err),
        r.rms(t0, t1, |x| x.vel_err),
        r.rms(t0, t1, |x| x.att_err),
        r.max(t0, t1, |x| x.pos_err),
        r.max(t0, t1, |x| x.att_err),
        r.recs.last().unwrap().gyro_bias_err.norm().to_degrees(),
        s
    );
}

#[test]
fn mocap_converges_and_tracks() {
    let sc = Scenario {
        duration_s: 30.0,
        ..Default::default()
    };
    let r = run(sc);
    report("mocap", &r, 10.0, 30.0);
    assert!(r.rms(10.0, 30.0, |x| x.pos_err) < 0.01);
    assert!(r.rms(10.0, 30.0, |x| x.att_err) < 0.5);
    assert!(r.rms(10.0, 30.0, |x| x.vel_err) < 0.05);
    let h = r.est.health();
    assert!(h.aligned && h.attitude_valid && h.position_valid && h.velocity_valid);
    assert!(!h.dead_reckoning && !h.imu_lost && !h.imu_stuck && !h.position_source_lost);
    assert!(!r.est.failsafe());
    // Not aligned at first, then aligned within the first second.
    assert!(r.recs[0].est.is_none() && r.recs[0].failsafe);
    assert!(r.recs[100].est.is_some());
}

#[test]
fn gyro_turn_on_bias_is_learned() {
    let mut cfg = EstimatorConfig::default();
    cfg.align_gyro_bias_from_rest = false; // learn it through the filter, as PX4
    let sc = Scenario {
        duration_s: 21.0,
        gyro_bias: Vector3::repeat(1.0f64.to_radians()),
        cfg,
        ..Default::default()
    };
    let r = run(sc);
    report("gyro bias", &r, 10.0, 21.0);
    let at20 = r.recs.iter().find(|x| x.t >= 20.0).unwrap();
    let err = at20.gyro_bias_err.abs().max().to_degrees();
    assert!(err < 0.1, "gyro bias error at 20 s {err} deg/s");
    assert!(r.rms(10.0, 21.0, |x| x.att_err) < 0.5);
}

#[test]
fn mocap_dropout_dead_reckons_and_recovers() {
    let sc = Scenario {
        duration_s: 18.0,
        dropouts: vec![(12.0, 13.0)],
        ..Default::default()
    };
    let r = run(sc);
    report("dropout", &r, 10.0, 18.0);
    // Flagged during the dropout (after 3 periods), not before, not after recovery.
    for x in r.recs.iter().filter(|x| x.t > 12.06 && x.t < 13.0) {
        assert!(x.health.dead_reckoning, "not dead reckoning at {}", x.t);
        assert!(x.health.position_valid);
    }
    for x in r
        .recs
        .iter()
        .filter(|x| (x.t > 5.0 && x.t < 12.0) || x.t > 13.1)
    {
        assert!(!x.health.dead_reckoning, "dead reckoning at {}", x.t);
    }
    let max_drop = r.max(12.0, 13.1, |x| x.pos_err);
    eprintln!("max position error in the dropout {max_drop:.4} m");
    assert!(max_drop < 0.10);
    assert!(r.max(14.0, 18.0, |x| x.pos_err) < 0.01);
    assert_eq!(r.est.status().pos.resets, 0);
}

#[test]
fn single_outlier_is_rejected() {
    let base = run(Scenario {
        duration_s: 17.0,
        ..Default::default()
    });
    let sc = Scenario {
        duration_s: 17.0,
        outlier: Some((15.0, Vector3::new(1.0, 0.0, 0.0))),
        ..Default::default()
    };
    let r = run(sc);
    let (sb, so) = (base.est.status(), r.est.status());
    assert_eq!(so.pos.rejected, sb.pos.rejected + 1);
    assert_eq!(so.pos.resets, 0);
    let mut moved: f64 = 0.0;
    for (a, b) in base.recs.iter().zip(r.recs.iter()) {
        if let (Some(ea), Some(eb)) = (a.est, b.est) {
            moved = moved.max((v64(&ea.pos) - v64(&eb.pos)).norm());
        }
    }
    eprintln!("outlier moved the estimate by {moved:.2e} m");
    assert!(moved < 0.005);
}

#[test]
fn nan_and_frozen_imu_are_refused() {
    let sc = Scenario {
        duration_s: 12.0,
        ..Default::default()
    };
    let r = run_with(sc, |sim, now| {
        // A NaN sample between two ticks at 8 s (its own time stamp, in order).
        if now == 8_000_000 {
            let s = ImuSample {
                t_us: now + 1,
                gyro: Vector3::new(f32::NAN, 0.0, 0.0),
                accel: Vector3::new(0.0, 0.0, 9.8),
            };
            assert_eq!(sim.est.push_imu(&s), SampleCheck::RefusedNonFinite);
            let s2 = ImuSample {
                t_us: now + 1,
                gyro: Vector3::zeros(),
                accel: Vector3::new(0.0, 0.0, f32::INFINITY),
            };
            assert_eq!(sim.est.push_imu(&s2), SampleCheck::RefusedNonFinite);
            // Out of order.
            let s3 = ImuSample {
                t_us: now - 4_000,
                gyro: Vector3::zeros(),
                accel: Vector3::new(0.0, 0.0, 9.8),
            };
            assert_eq!(sim.est.push_imu(&s3), SampleCheck::RefusedTimeOrder);
        }
    });
    let s = r.est.status();
    assert_eq!(s.imu.refused_non_finite, 2);
    assert_eq!(s.imu.refused_time_order, 1);
    let e = r.est.estimate().unwrap();
    assert!(e
        .pos
        .iter()
        .chain(e.vel.iter())
        .chain(e.eta.iter())
        .all(|v| v.is_finite()));
    assert!(r.rms(8.0, 12.0, |x| x.att_err) < 0.5);
}

#[test]
fn frozen_imu_is_flagged() {
    let sc = Scenario {
        duration_s: 12.0,
        ..Default::default()
    };
    let mut sim = Sim::new(sc);
    let mut held: Option<ImuSample> = None;
    sim.imu_hook = Some(Box::new(move |s: &mut ImuSample| {
        if s.t_us >= 9_000_000 && s.t_us < 9_200_000 {
            let h = *held.get_or_insert(*s);
            s.gyro = h.gyro;
            s.accel = h.accel;
        }
    }));
    let mut prev = 0;
    let mut stuck_ticks = 0;
    let mut failsafe_ticks = 0;
    for k in 1..=1200u64 {
        let now = k * TICK_US;
        sim.tick(now, prev);
        prev = now;
        let h = sim.est.health();
        if h.imu_stuck {
            stuck_ticks += 1;
            assert!((9_000_000..=9_200_000).contains(&now));
        }
        if sim.est.failsafe() && now > 2_000_000 {
            failsafe_ticks += 1;
        }
        if now == 9_190_000 {
            assert!(h.imu_stuck && h.imu_lost && !h.attitude_valid);
            assert!(sim.est.failsafe());
        }
    }
    let s = sim.est.status();
    // 100 samples frozen, the first 7 (one real, 6 repeats) accepted, the 8th identical on refused.
    assert_eq!(s.imu.refused_frozen, 100 - 7);
    assert!(stuck_ticks >= 18, "{stuck_ticks}");
    assert!(failsafe_ticks > 0);
    let h = sim.est.health();
    assert!(!h.imu_stuck && !h.imu_lost && h.attitude_valid);
    assert!(sim
        .est
        .estimate()
        .unwrap()
        .pos
        .iter()
        .all(|v| v.is_finite()));
    assert!(!sim.est.failsafe());
}

#[test]
fn mocap_lost_for_good_fails_safe() {
    let sc = Scenario {
        duration_s: 16.0,
        lost_from_s: Some(10.0),
        ..Default::default()
    };
    let r = run(sc);
    for x in &r.recs {
        if x.t > 10.6 {
            assert!(x.health.dead_reckoning && x.health.position_source_lost);
        }
        if x.t > 10.05 && x.t < 14.9 {
            assert!(x.health.position_valid, "{}", x.t);
            assert!(!x.failsafe);
        }
        if x.t > 15.1 {
            assert!(
                !x.health.position_valid && !x.health.velocity_valid,
                "{}",
                x.t
            );
            assert!(x.failsafe);
            assert!(x.health.attitude_valid);
        }
        if let Some(e) = x.est {
            assert!(e
                .pos
                .iter()
                .chain(e.vel.iter())
                .chain(e.eta.iter())
                .all(|v| v.is_finite()));
        }
    }
}

#[test]
fn gnss_baro_mag_profile() {
    let sc = Scenario {
        duration_s: 60.0,
        aiding: Aiding::Gnss,
        seed: 7,
        ..Default::default()
    };
    let r = run(sc);
    report("gnss", &r, 10.0, 60.0);
    assert!(r.rms(10.0, 60.0, |x| x.pos_err) < 0.5);
    assert!(r.rms(10.0, 60.0, |x| x.att_err) < 2.0);
    assert!(r.max(10.0, 60.0, |x| x.att_err) < 5.0);
    assert!(r.max(10.0, 60.0, |x| x.pos_err) < 2.0);
    let s = r.est.status();
    assert!(s.mag.fused > 1000 && s.height.fused > 1000 && s.vel.fused > 400);
    let h = r.est.health();
    assert!(h.position_valid && !h.dead_reckoning && !r.est.failsafe());
}

#[test]
fn fusing_at_measurement_time_beats_zero_latency() {
    let mk = |zero: bool| {
        let mut cfg = EstimatorConfig::default();
        cfg.assume_zero_latency = zero;
        // GNSS-like 100 ms latency on a precise (mocap-like) position source.
        run(Scenario {
            duration_s: 20.0,
            mocap_latency_us: 100_000,
            mocap_pos_sigma: 0.01,
            cfg,
            ..Default::default()
        })
    };
    let delayed = mk(false);
    let zero = mk(true);
    let (ed, ez) = (
        delayed.rms(8.0, 20.0, |x| x.pos_err),
        zero.rms(8.0, 20.0, |x| x.pos_err),
    );
    let (ad, az) = (
        delayed.rms(8.0, 20.0, |x| x.att_err),
        zero.rms(8.0, 20.0, |x| x.att_err),
    );
    eprintln!("100 ms latency: pos rms {ed:.4} m (at measurement time) vs {ez:.4} m (as if current); att {ad:.3} vs {az:.3} deg");
    assert!(ed < 0.5 * ez);
    assert!(ed < 0.02);
}
