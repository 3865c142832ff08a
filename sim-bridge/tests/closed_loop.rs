//! Closed-loop behaviour of the controller on both plants: the paper's scenario figures,
//! limits on every tick, hover, per-channel characteristic response, disturbance rejection.

use nalgebra::Vector3;
use sim_bridge::runs::scenario::{
    self, ControllerKind, DecouplingKind, Flight, FlightStats, RunSpec, ScenarioKind, SensorNoise,
    TickRecord,
};
use sim_bridge::simulated::plant::{DisturbanceStep, PlantKind, PlantModel, TrueState};
use smh_firmware::{ControllerConfig, Decoupling, Gains, ReferenceSample, Trajectory, YawMode};

fn run(
    scenario: ScenarioKind,
    controller: ControllerKind,
    plant: PlantKind,
) -> (FlightStats, Vec<TickRecord>) {
    let mut spec = RunSpec::paper(scenario);
    spec.controller = controller;
    spec.plant = plant;
    spec.decoupling = plant.matching_decoupling();
    let mut log = Vec::new();
    let s = scenario::run(&spec, |r| log.push(*r));
    (s.stats, log)
}

#[test]
fn helix_reproduces_table_1_robust_beats_the_paper_and_plain_shows_the_disturbance() {
    let (robust, _) = run(
        ScenarioKind::Helix,
        ControllerKind::Robust,
        PlantKind::Paper,
    );
    let (plain, _) = run(
        ScenarioKind::Helix,
        ControllerKind::IdaPbc,
        PlantKind::Paper,
    );
    assert!(!robust.diverged && !plain.diverged);
    let r = robust.rmse;
    assert!(
        r.x <= 0.2022 && r.y <= 0.1410 && r.z <= 0.0604,
        "robust RMSE {r:?}"
    );
    assert!(
        (1.0..=1.7).contains(&plain.rmse.x),
        "plain x RMSE {}",
        plain.rmse.x
    );
    assert!(
        plain.rmse.x > plain.rmse.y && plain.rmse.y > plain.rmse.z,
        "plain ordering {:?}",
        plain.rmse
    );
    assert!(r.x <= plain.rmse.x / 5.0);
    assert!(
        robust.final_error_m < 0.02,
        "robust final error {}",
        robust.final_error_m
    );
}

#[test]
fn rest_to_rest_tracks_within_5_cm_and_settles_within_1_cm_of_the_goal() {
    let mut spec = RunSpec::paper(ScenarioKind::RestToRest);
    spec.duration_s = 20.0;
    let mut worst_after_15 = 0.0f64;
    let s = scenario::run(&spec, |r| {
        if r.t_us >= 15_000_000 {
            worst_after_15 = worst_after_15.max((r.state.pos - Vector3::new(5.0, 5.0, 5.0)).norm());
        }
    });
    let e = s.stats.rmse;
    assert!(e.x <= 0.05 && e.y <= 0.05 && e.z <= 0.05, "RMSE {e:?}");
    assert!(
        worst_after_15 < 0.01,
        "{worst_after_15} m from (5,5,5) after 15 s"
    );
}

#[test]
fn limits_hold_on_every_tick_of_every_run() {
    for scenario in [ScenarioKind::RestToRest, ScenarioKind::Helix] {
        for controller in [ControllerKind::Robust, ControllerKind::IdaPbc] {
            for plant in [PlantKind::Paper, PlantKind::Rigid] {
                for decoupling in [DecouplingKind::Paper, DecouplingKind::Body] {
                    let mut spec = RunSpec::paper(scenario);
                    spec.controller = controller;
                    spec.plant = plant;
                    spec.decoupling = decoupling;
                    let lim = spec.controller_config().limits;
                    let mut ticks = 0;
                    scenario::run(&spec, |r| {
                        let c = &r.output.command;
                        assert!(
                            c.l_x.abs() <= lim.l_max && c.l_y.abs() <= lim.l_max,
                            "{spec:?} {c:?}"
                        );
                        assert!(
                            (lim.thrust_min..=lim.thrust_max).contains(&c.thrust),
                            "{spec:?} {c:?}"
                        );
                        assert!(c.is_finite());
                        ticks += 1;
                    });
                    assert!(ticks > 100);
                }
            }
        }
    }
}

#[test]
fn rigid_plant_with_body_decoupling_tracks_within_20_percent_of_the_paper_plant() {
    for scenario in [ScenarioKind::RestToRest, ScenarioKind::Helix] {
        let (paper, _) = run(scenario, ControllerKind::Robust, PlantKind::Paper);
        let (rigid, _) = run(scenario, ControllerKind::Robust, PlantKind::Rigid);
        assert!(!rigid.diverged);
        for (a, b) in [
            (paper.rmse.x, rigid.rmse.x),
            (paper.rmse.y, rigid.rmse.y),
            (paper.rmse.z, rigid.rmse.z),
        ] {
            assert!(
                (b - a).abs() <= 0.2 * a,
                "{scenario:?}: paper {a} rigid {b}"
            );
        }
    }
}

/// Spec 8's finding: the Paper decoupling rotates roll/pitch by -psi on the rigid body, and
/// scenario A's 45 deg heading is past the robust loop's ~42 deg stability limit.
#[test]
fn paper_decoupling_on_the_rigid_plant_diverges_in_a_and_survives_b() {
    for (scenario, diverges) in [
        (ScenarioKind::RestToRest, true),
        (ScenarioKind::Helix, false),
    ] {
        let mut spec = RunSpec::paper(scenario);
        spec.plant = PlantKind::Rigid;
        spec.decoupling = DecouplingKind::Paper;
        let s = scenario::run(&spec, |_| {});
        assert_eq!(
            s.stats.diverged, diverges,
            "{scenario:?}: {:?}",
            s.stats.divergence
        );
        if diverges {
            assert!(s.stats.divergence.as_deref().unwrap().contains("at t ="));
        }
    }
}

fn hold_flight(
    cfg: ControllerConfig,
    plant: PlantKind,
    initial: TrueState,
    duration_s: f64,
) -> Flight {
    Flight {
        controller: cfg,
        plant,
        trajectory: Trajectory::Hold(ReferenceSample::hold(Vector3::new(0.0, 0.0, 1.0), 0.0)),
        initial,
        disturbance: None,
        duration_s,
        plant_dt_s: 0.001,
        noise: SensorNoise::default(),
        sensors: None,
        model: PlantModel::nominal(),
        faults: Vec::new(),
    }
}

fn config_for(plant: PlantKind, gains: Gains, robust: bool) -> ControllerConfig {
    let mut c = ControllerConfig::paper(gains, YawMode::Given);
    c.robust = robust;
    c.decoupling = match plant {
        PlantKind::Paper => Decoupling::Paper,
        PlantKind::Rigid => Decoupling::Body,
    };
    c
}

#[test]
fn hover_is_an_equilibrium_of_both_plants() {
    for plant in [PlantKind::Paper, PlantKind::Rigid] {
        let initial = TrueState::at_rest(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros());
        let mut worst = 0.0f64;
        let f = hold_flight(
            config_for(plant, Gains::SCENARIO_B, true),
            plant,
            initial,
            10.0,
        );
        scenario::fly(&f, |r| {
            worst = worst
                .max((r.state.pos - Vector3::new(0.0, 0.0, 1.0)).amax())
                .max(r.state.eta.amax());
            assert!((r.output.command.thrust - 11.772).abs() < 1e-4);
            assert!(r.output.command.l_x.abs() < 1e-6 && r.output.command.l_y.abs() < 1e-6);
        });
        assert!(worst < 1e-6, "{plant:?} drifted {worst}");
    }
}

/// Solution of the spec's per-channel error dynamics (spec 5.7), by fine RK4:
/// `e'' + kd e' + kp (1 + kI/g^2) e + (kd kI / g) zeta = 0`, `zeta' = kp e / g` (robust), or
/// `e'' + kd e' + kp e = 0` (plain), from `e(0) = e0`, `e'(0) = 0`, `zeta(0) = 0`.
#[allow(clippy::too_many_arguments)]
fn channel_response(
    kp: f64,
    kd: f64,
    ki: f64,
    g: f64,
    robust: bool,
    e0: f64,
    t_end: f64,
    dt: f64,
) -> Vec<f64> {
    let f = |x: [f64; 3]| -> [f64; 3] {
        let [e, de, z] = x;
        if robust {
            [
                de,
                -kd * de - kp * (1.0 + ki / (g * g)) * e - (kd * ki / g) * z,
                kp * e / g,
            ]
        } else {
            [de, -kd * de - kp * e, 0.0]
        }
    };
    let per_tick = 20;
    let h = dt / per_tick as f64;
    let mut x = [e0, 0.0, 0.0];
    let mut out = vec![e0];
    let n = (t_end / dt).round() as usize;
    for _ in 0..n {
        for _ in 0..per_tick {
            let add = |a: [f64; 3], b: [f64; 3], s: f64| {
                [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
            };
            let k1 = f(x);
            let k2 = f(add(x, k1, h / 2.0));
            let k3 = f(add(x, k2, h / 2.0));
            let k4 = f(add(x, k3, h));
            for i in 0..3 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        out.push(x[0]);
    }
    out
}

fn max_dev(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// An unsaturated offset in one channel decays as the spec's characteristic polynomial says.
///
/// The law is exact in continuous time for z, roll, pitch and yaw (roll and pitch measured
/// against the attitude reference), so the controller is run at 1 kHz here, where the
/// zero-order hold costs under 3 % (at the real 100 Hz the hold costs up to 31 % on the
/// lightly damped robust roll/pitch poles; measured, see the issue notes). x and y go through
/// the attitude cascade, whose lag is the controller's main coupling (spec 5.2): 15 %. On the
/// rigid plant the 20 ms servo lag enters roll and pitch: 10 %.
/// Each case must also be at least twice as far from a wrong polynomial (kp x1.25, kd x0.8),
/// so the check tells the right dynamics from nearby ones.
#[test]
fn each_channel_decays_as_its_characteristic_polynomial() {
    let gains = Gains::SCENARIO_B;
    let m_t = 1.2;
    // (channel, initial offset, tolerance as a fraction of the offset)
    let cases = [
        (0usize, 0.05, 0.15),
        (1, 0.05, 0.15),
        (2, 0.05, 0.03),
        (3, 0.02, 0.03),
        (4, 0.02, 0.03),
        (5, 0.1, 0.03),
    ];
    for plant in [PlantKind::Paper, PlantKind::Rigid] {
        for robust in [false, true] {
            for (ch, e0, tol) in cases {
                // The rigid plant's 20 ms servo lag sits inside the roll and pitch loops.
                let tol = if plant == PlantKind::Rigid && (ch == 3 || ch == 4) {
                    0.10
                } else {
                    tol
                };
                let mut q = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
                q[ch] += e0;
                let initial = TrueState::at_rest(
                    Vector3::new(q[0], q[1], q[2]),
                    Vector3::new(q[3], q[4], q[5]),
                );
                let mut cfg = config_for(plant, gains, robust);
                cfg.ts = 0.001;
                let mut f = hold_flight(cfg, plant, initial, 8.0);
                f.plant_dt_s = 0.0002;
                let mut errors = Vec::new();
                let stats = scenario::fly(&f, |r| errors.push(r.output.error[ch] as f64));
                assert_eq!(stats.saturated_ticks, 0);
                let g = if ch < 3 { 1.0 / m_t } else { 1.0 };
                let (kp, kd, ki) = (
                    gains.kp[ch] as f64,
                    gains.kd[ch] as f64,
                    gains.ki[ch] as f64,
                );
                let right = max_dev(
                    &errors,
                    &channel_response(kp, kd, ki, g, robust, e0, 8.0, 0.001),
                );
                let wrong = max_dev(
                    &errors,
                    &channel_response(1.25 * kp, 0.8 * kd, ki, g, robust, e0, 8.0, 0.001),
                );
                let what = format!("{plant:?} robust={robust} channel {ch}");
                assert!(
                    right <= tol * e0,
                    "{what}: deviates {:.1} % from the polynomial",
                    100.0 * right / e0
                );
                assert!(
                    wrong >= 2.0 * right,
                    "{what}: a wrong polynomial fits about as well"
                );
            }
        }
    }
}

/// Spec 7's disturbance check: hold the origin with B's gains, d = 0.8 in all six channels from
/// t = 2 s. Robust: errors under 1 cm at 40 s and still shrinking (the slowest poles,
/// -0.10 +- 1.10j, make the approach oscillatory, so "shrinking" compares the error envelope of
/// 30-40 s with that of 70-80 s), and zeta within 2 % of (KP KI)^-1 d once the oscillation has
/// died down (80 s). Plain: the offsets the spec predicts (z exactly alpha d / kp_z = 0.133 m).
#[test]
fn robust_loop_rejects_a_constant_matched_disturbance_on_both_plants() {
    let gains = Gains::SCENARIO_B;
    let m2 = 1.2f64 * 1.2;
    let zeta_inf: Vec<f64> = (0..6)
        .map(|i| {
            let kp_big = if i < 3 {
                m2 * gains.kd[i] as f64
            } else {
                gains.kd[i] as f64
            };
            0.8 / (kp_big * gains.ki[i] as f64)
        })
        .collect();
    for plant in [PlantKind::Paper, PlantKind::Rigid] {
        for robust in [true, false] {
            let start = TrueState::at_rest(Vector3::zeros(), Vector3::zeros());
            let mut f = hold_flight(
                config_for(plant, gains, robust),
                plant,
                start,
                if robust { 80.0 } else { 40.0 },
            );
            f.trajectory = Trajectory::Hold(ReferenceSample::hold(Vector3::zeros(), 0.0));
            f.disturbance = Some(DisturbanceStep::uniform(0.8, 2.0));
            let mut last = None;
            let (mut at_40, mut env_30_40, mut env_70_80) = (Vector3::zeros(), 0.0f64, 0.0f64);
            scenario::fly(&f, |r| {
                let t = r.t_us / 1_000_000;
                let e = r.state.pos.norm();
                if r.t_us == 40_000_000 {
                    at_40 = r.state.pos;
                }
                if (30..40).contains(&t) {
                    env_30_40 = env_30_40.max(e);
                } else if (70..80).contains(&t) {
                    env_70_80 = env_70_80.max(e);
                }
                last = Some(*r);
            });
            let last = last.unwrap();
            if robust {
                assert!(at_40.amax() < 0.01, "{plant:?}: error {at_40:?} at 40 s");
                assert!(
                    env_70_80 < 0.5 * env_30_40,
                    "{plant:?}: error envelope {env_30_40} -> {env_70_80}"
                );
                for (i, (z, want)) in last.output.zeta.iter().zip(&zeta_inf).enumerate() {
                    let z = *z as f64;
                    assert!(
                        (z - want).abs() <= 0.02 * want,
                        "{plant:?}: zeta[{i}] = {z}, want {want}"
                    );
                }
            } else {
                let p = last.state.pos;
                assert!((p.x - 1.7).abs() < 0.15, "{plant:?}: plain x {}", p.x);
                // The spec says "y near 0.2 m"; the sign is negative: the 0.42 rad yaw offset
                // and the roll offset turn the thrust (linear analysis gives -0.26 m).
                assert!((p.y + 0.2).abs() < 0.1, "{plant:?}: plain y {}", p.y);
                assert!(
                    (p.z - 0.8 / 1.2 / 5.0).abs() < 0.002,
                    "{plant:?}: plain z {}",
                    p.z
                );
            }
        }
    }
}
