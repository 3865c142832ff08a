//! Cost of one controller tick (5 IMU samples + one mocap fix, position and yaw, + update).
//! `cargo test --release -p smh-estimator --test perf -- --ignored --nocapture`, or under
//! `valgrind --tool=callgrind` for instruction counts.
mod common;
use common::*;
use smh_estimator::*;

#[test]
#[ignore]
fn tick_cost() {
    // Warm up on a simulated flight, then time ticks replayed from recorded samples.
    let sc = Scenario {
        duration_s: 5.0,
        ..Default::default()
    };
    let tr = sc.truth;
    let mut sim = Sim::new(sc);
    let mut prev = 0;
    for k in 1..=500u64 {
        sim.tick(k * TICK_US, prev);
        prev = k * TICK_US;
    }
    let mut est = sim.est.clone();
    let n = 2000u64;
    let mut ticks = Vec::new();
    for k in 0..n {
        let now = 5_000_000 + (k + 1) * TICK_US;
        let imu: Vec<ImuSample> = (0..5)
            .map(|i| {
                let t = now - 8_000 + i * 2_000;
                let ts = t as f64 * 1e-6;
                let g = tr.omega(ts);
                let a = tr.specific_force(ts);
                ImuSample {
                    t_us: t,
                    gyro: g.map(|x| x as f32),
                    accel: a.map(|x| x as f32),
                }
            })
            .collect();
        let tf = now - 7_000;
        let p = tr.pos(tf as f64 * 1e-6).map(|x| x as f32);
        let psi = tr.yaw(tf as f64 * 1e-6) as f32;
        ticks.push((now, imu, p, psi, tf));
    }
    let t0 = std::time::Instant::now();
    for (now, imu, p, psi, tf) in &ticks {
        for s in imu {
            est.push_imu(s);
        }
        est.push_position(&PositionFix {
            t_us: *tf,
            pos: *p,
            sigma: nalgebra::Vector3::repeat(0.001),
        });
        est.push_yaw(&YawFix {
            t_us: *tf,
            psi: *psi,
            sigma: 0.01,
        });
        est.update(*now);
    }
    let dt = t0.elapsed();
    eprintln!(
        "{:.2} us per tick (host)",
        dt.as_secs_f64() * 1e6 / n as f64
    );
    assert!(est.estimate().is_some());
    eprintln!("{:?}", est.status().pos);
}
