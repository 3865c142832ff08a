//! Benchmarks: one controller tick, one plant RK4 step (both plants), one controller tick's
//! ten held plant steps (`step_held`, what the closed loop calls), and the whole 60 s
//! scenario B run. The throughput of the last is reported in "elements" = simulated seconds,
//! so criterion's `thrpt` line is the real-time factor (e.g. 5 Kelem/s = 5,000x real time).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::Vector3;
use sim_bridge::runs::scenario::{self, RunSpec, ScenarioKind};
use sim_bridge::simulated::plant::{
    Actuation, Disturbance, PaperPlant, Plant, RigidPlant, TrueState,
};
use smh_firmware::{
    Controller, ControllerConfig, Gains, Params, ReferenceSample, VehicleState, YawMode,
};
use std::hint::black_box;

fn controller_tick(c: &mut Criterion) {
    let mut ctl = Controller::new(ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given));
    let mut state = VehicleState::at_rest(Vector3::new(0.1, -0.2, 1.0), 0.3);
    state.vel = Vector3::new(0.2, 0.1, -0.1);
    state.eta_dot = Vector3::new(0.05, -0.02, 0.1);
    let reference = ReferenceSample::hold(Vector3::new(0.0, 0.0, 1.0), 0.0);
    c.bench_function("controller_tick", |b| {
        b.iter(|| black_box(ctl.tick(black_box(&state), black_box(&reference))))
    });
}

/// Every iteration starts from the same state: left to run on, the held input spins the
/// vehicle up until the angles are huge and libm's `sin_cos` takes its slow path.
fn plant_step(c: &mut Criterion) {
    let params = Params::<f64>::paper();
    let initial = TrueState::at_rest(Vector3::zeros(), Vector3::new(0.05, -0.03, 0.5));
    let input = Actuation {
        thrust: 11.8,
        l_x: 0.002,
        l_y: -0.001,
        m_psi: 0.001,
    };
    let d = |_t: f64| Disturbance::uniform(0.8);
    let mut paper = PaperPlant::new(params, &initial);
    c.bench_function("plant_rk4_step_paper", |b| {
        b.iter(|| {
            paper.set_state(&initial);
            paper.step(black_box(&input), 0.0, 0.001, &d)
        })
    });
    let mut rigid = RigidPlant::new(params, RigidPlant::SERVO_TAU, &initial);
    c.bench_function("plant_rk4_step_rigid", |b| {
        b.iter(|| {
            rigid.set_state(&initial);
            rigid.step(black_box(&input), 0.0, 0.001, &d)
        })
    });
    // One 10 ms tick at 1 kHz with the input and disturbance held.
    let dist = Disturbance::uniform(0.8);
    let mut paper = PaperPlant::new(params, &initial);
    c.bench_function("plant_tick_10_steps_paper", |b| {
        b.iter(|| {
            paper.set_state(&initial);
            paper.step_held(black_box(&input), 0.001, 10, &dist)
        })
    });
    let mut rigid = RigidPlant::new(params, RigidPlant::SERVO_TAU, &initial);
    c.bench_function("plant_tick_10_steps_rigid", |b| {
        b.iter(|| {
            rigid.set_state(&initial);
            rigid.step_held(black_box(&input), 0.001, 10, &dist)
        })
    });
}

fn scenario_b(c: &mut Criterion) {
    let spec = RunSpec::paper(ScenarioKind::Helix);
    let mut group = c.benchmark_group("scenario_b_60s");
    group.sample_size(20);
    group.throughput(Throughput::Elements(60)); // simulated seconds per run
    group.bench_function("robust_paper_plant", |b| {
        b.iter(|| black_box(scenario::run(&spec, |_| {})))
    });
    group.finish();
}

criterion_group!(benches, controller_tick, plant_step, scenario_b);
criterion_main!(benches);
