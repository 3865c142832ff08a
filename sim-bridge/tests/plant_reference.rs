//! The plants' fast paths against a straightforward reference: the derivatives as they were
//! first written (nalgebra matrices E, E', W, R and the model's functions, `J` rebuilt at every
//! evaluation), kept here, integrated with `plant::rk4`. The fast paths do the same operations
//! in the same order minus the products with structural zeros and ones, so the states agree
//! bit for bit (a one-ulp difference would move the closed-loop figures by ~1e-7 through the
//! f32 controller), which is what these tests assert (stricter than a relative tolerance).

use nalgebra::{Matrix3, SVector, Vector2, Vector3};
use rand::{rngs::StdRng, Rng, SeedableRng};
use sim_bridge::simulated::closed_loop::{ClosedLoop, LoopConfig};
use sim_bridge::simulated::plant::{
    rk4, Actuation, Disturbance, DisturbanceStep, PaperPlant, Plant, PlantKind, PlantModel,
    RigidPlant, TrueState,
};
use smh_firmware::model::{self, Params};

/// The state vector of the paper plant `(p, p', eta, eta')` or the rigid one
/// `(p, p', eta, omega, l)`.
fn v3<const N: usize>(x: &SVector<f64, N>, i: usize) -> Vector3<f64> {
    Vector3::new(x[i], x[i + 1], x[i + 2])
}

fn put3<const N: usize>(x: &mut SVector<f64, N>, i: usize, v: &Vector3<f64>) {
    x[i] = v.x;
    x[i + 1] = v.y;
    x[i + 2] = v.z;
}

fn rotor(model: &PlantModel, u: &Actuation) -> Actuation {
    Actuation {
        thrust: u.thrust * model.thrust_gain,
        m_psi: u.m_psi * model.yaw_moment_gain,
        ..*u
    }
}

/// The paper plant's derivative as first written (spec 3).
fn paper_reference(
    model: &PlantModel,
    x: &SVector<f64, 12>,
    input: &Actuation,
    d: &Disturbance,
) -> SVector<f64, 12> {
    let params = &model.params;
    let trig = model::Trig::new(&v3(x, 6));
    let eta_dot = v3(x, 9);
    let acc = model::translational_accel(params, &trig, input.thrust, &d.force);
    let j = model.scale_inertia(&params.inertia(input.l_x, input.l_y));
    let eta_ddot = model::paper_euler_accel_with_inertia(
        params,
        &j,
        &trig,
        &eta_dot,
        input.thrust,
        input.l_x,
        input.l_y,
        input.m_psi,
        &d.euler_accel,
    )
    .unwrap_or(Vector3::repeat(f64::NAN));
    let mut dx = SVector::<f64, 12>::zeros();
    put3(&mut dx, 0, &v3(x, 3));
    put3(&mut dx, 3, &acc);
    put3(&mut dx, 6, &eta_dot);
    put3(&mut dx, 9, &eta_ddot);
    dx
}

/// The rigid plant's derivative as first written (spec 8).
fn rigid_reference(
    model: &PlantModel,
    x: &SVector<f64, 14>,
    input: &Actuation,
    d: &Disturbance,
) -> SVector<f64, 14> {
    let p = &model.params;
    let tau_s = model.servo_tau_s;
    let eta = v3(x, 6);
    let omega = v3(x, 9);
    let l = Vector2::new(x[12], x[13]);
    let l_dot = if tau_s > 0.0 {
        (Vector2::new(input.l_x, input.l_y) - l) / tau_s
    } else {
        Vector2::zeros()
    };
    let k = p.mass_swash * (0.5 - p.beta());
    let m_beta = p.mass_swash * p.beta();
    let (lx, ly) = (l.x, l.y);
    let ixx = p.i0() + k * lx * lx;
    let iyy = p.i0() + k * ly * ly;
    let ixy = m_beta * lx * ly;
    let j = Matrix3::new(ixx, ixy, 0.0, ixy, iyy, 0.0, 0.0, 0.0, ixx + iyy);
    let dxx = 2.0 * k * lx * l_dot.x;
    let dyy = 2.0 * k * ly * l_dot.y;
    let dxy = m_beta * (l_dot.x * ly + lx * l_dot.y);
    let j_dot = Matrix3::new(dxx, dxy, 0.0, dxy, dyy, 0.0, 0.0, 0.0, dxx + dyy);
    let (j, j_dot) = (model.scale_inertia(&j), model.scale_inertia(&j_dot));
    let trig = model::Trig::new(&eta);
    let acc = model::translational_accel(p, &trig, input.thrust, &d.force);
    let tau_t = Vector3::new(
        p.beta() * input.thrust * l.x,
        -p.beta() * input.thrust * l.y,
        0.0,
    );
    let w = model::euler_w(&trig);
    let rhs =
        tau_t + Vector3::new(0.0, 0.0, input.m_psi) - omega.cross(&(j * omega)) - j_dot * omega
            + j * (w * d.euler_accel);
    let omega_dot = model::solve_inertia(&j, &rhs).unwrap_or(Vector3::repeat(f64::NAN));
    let eta_dot = model::euler_e(&trig) * omega;
    let mut dx = SVector::<f64, 14>::zeros();
    put3(&mut dx, 0, &v3(x, 3));
    put3(&mut dx, 3, &acc);
    put3(&mut dx, 6, &eta_dot);
    put3(&mut dx, 9, &omega_dot);
    dx[12] = l_dot.x;
    dx[13] = l_dot.y;
    dx
}

fn paper_vec(s: &TrueState) -> SVector<f64, 12> {
    let mut x = SVector::zeros();
    put3(&mut x, 0, &s.pos);
    put3(&mut x, 3, &s.vel);
    put3(&mut x, 6, &s.eta);
    put3(&mut x, 9, &s.eta_dot);
    x
}

fn paper_state(x: &SVector<f64, 12>) -> Vec<f64> {
    x.iter().copied().collect()
}

fn plant_values(s: &TrueState) -> Vec<f64> {
    [s.pos, s.vel, s.eta, s.eta_dot]
        .iter()
        .flat_map(|v| v.iter().copied())
        .chain(s.servo.iter().copied())
        .collect()
}

/// Reference paper plant: one step with the disturbance at RK4's stage times.
fn paper_ref_step(
    model: &PlantModel,
    x: &SVector<f64, 12>,
    input: &Actuation,
    t: f64,
    h: f64,
    dist: &dyn Fn(f64) -> Disturbance,
) -> SVector<f64, 12> {
    let u = rotor(model, input);
    rk4(x, t, h, |ts, x| paper_reference(model, x, &u, &dist(ts)))
}

/// The rigid plant's state vector from a reference state (body rates from Euler rates).
fn rigid_vec(s: &TrueState) -> SVector<f64, 14> {
    let mut x = SVector::zeros();
    put3(&mut x, 0, &s.pos);
    put3(&mut x, 3, &s.vel);
    put3(&mut x, 6, &s.eta);
    put3(
        &mut x,
        9,
        &(model::euler_w(&model::Trig::new(&s.eta)) * s.eta_dot),
    );
    x[12] = s.servo.x;
    x[13] = s.servo.y;
    x
}

fn rigid_ref_step(
    model: &PlantModel,
    x: &SVector<f64, 14>,
    input: &Actuation,
    t: f64,
    h: f64,
    dist: &dyn Fn(f64) -> Disturbance,
) -> SVector<f64, 14> {
    let mut x = *x;
    if model.servo_tau_s <= 0.0 {
        x[12] = input.l_x;
        x[13] = input.l_y;
    }
    let u = rotor(model, input);
    rk4(&x, t, h, |ts, x| rigid_reference(model, x, &u, &dist(ts)))
}

fn rigid_true_state(x: &SVector<f64, 14>) -> TrueState {
    let eta = v3(x, 6);
    TrueState {
        pos: v3(x, 0),
        vel: v3(x, 3),
        eta,
        eta_dot: model::euler_e(&model::Trig::new(&eta)) * v3(x, 9),
        servo: Vector2::new(x[12], x[13]),
    }
}

fn random_state(rng: &mut StdRng) -> TrueState {
    let mut v = |s: f64| {
        Vector3::new(
            rng.random_range(-s..s),
            rng.random_range(-s..s),
            rng.random_range(-s..s),
        )
    };
    let pos = v(10.0);
    let vel = v(5.0);
    let eta_dot = v(3.0);
    let mut eta = v(1.3);
    eta.z = rng.random_range(-10.0..10.0);
    TrueState {
        pos,
        vel,
        eta,
        eta_dot,
        servo: Vector2::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)),
    }
}

fn random_input(rng: &mut StdRng) -> Actuation {
    Actuation {
        thrust: rng.random_range(0.0..23.5),
        l_x: rng.random_range(-0.2..0.2),
        l_y: rng.random_range(-0.2..0.2),
        m_psi: rng.random_range(-0.05..0.05),
    }
}

fn random_disturbance(rng: &mut StdRng) -> Disturbance {
    let mut v = || {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
    };
    Disturbance {
        force: v(),
        euler_accel: v(),
    }
}

/// The nominal vehicle, and one away from it in every factor a sweep moves.
fn models() -> [PlantModel; 2] {
    let off = PlantModel {
        params: Params {
            mass_total: 1.45,
            mass_swash: 0.12,
            stroke: 0.23,
            gravity: 9.81,
        },
        inertia_scale: [1.3, 0.8, 1.15],
        thrust_gain: 0.93,
        yaw_moment_gain: 1.2,
        servo_tau_s: 0.035,
    };
    [PlantModel::nominal(), off]
}

/// Asserts bit-identity (NaN where the reference is NaN); the message gives the relative
/// difference.
fn assert_same(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let rel = (g - w).abs() / w.abs().max(1e-300);
        assert!(
            g == w || (g.is_nan() && w.is_nan()),
            "{what}: component {i}: {g:e} vs reference {w:e} (rel {rel:e})"
        );
    }
}

/// A disturbance that switches on inside the step (between stages 1 and 2).
fn switching(d: Disturbance, at: f64) -> impl Fn(f64) -> Disturbance {
    move |t| if t >= at { d } else { Disturbance::default() }
}

#[test]
fn paper_plant_step_equals_the_reference_at_random_states_both_models() {
    let mut rng = StdRng::seed_from_u64(7);
    let h = 0.001;
    for model in models() {
        for case in 0..2000 {
            let s = random_state(&mut rng);
            let input = random_input(&mut rng);
            let d = random_disturbance(&mut rng);
            let t = 0.37;
            let dist = switching(d, t + 0.25 * h);
            let mut plant = PaperPlant::with_model(&model, &s);
            plant.step(&input, t, h, &dist);
            let want = paper_ref_step(&model, &paper_vec(&s), &input, t, h, &dist);
            let got = plant_values(&plant.state());
            assert_same(
                &format!("paper case {case}"),
                &got[..12],
                &paper_state(&want),
            );
            assert_eq!(plant.state().servo, Vector2::new(input.l_x, input.l_y));
        }
    }
}

#[test]
fn paper_plant_held_run_equals_ten_reference_steps() {
    let mut rng = StdRng::seed_from_u64(8);
    let h = 0.001;
    for model in models() {
        for case in 0..300 {
            let s = random_state(&mut rng);
            let input = random_input(&mut rng);
            let d = random_disturbance(&mut rng);
            let mut plant = PaperPlant::with_model(&model, &s);
            plant.step_held(&input, h, 10, &d);
            let mut x = paper_vec(&s);
            for k in 0..10 {
                x = paper_ref_step(&model, &x, &input, k as f64 * h, h, &|_| d);
            }
            let got = plant_values(&plant.state());
            assert_same(
                &format!("paper held case {case}"),
                &got[..12],
                &paper_state(&x),
            );
        }
    }
}

#[test]
fn paper_plant_singular_inertia_or_vertical_pitch_gives_nan_like_the_reference() {
    let model = PlantModel {
        params: Params {
            mass_swash: 0.0,
            ..Params::paper()
        },
        ..PlantModel::nominal()
    };
    let s = TrueState::at_rest(Vector3::zeros(), Vector3::zeros());
    let input = Actuation {
        thrust: 11.0,
        l_x: 0.0,
        l_y: 0.0,
        m_psi: 0.0,
    };
    let mut plant = PaperPlant::with_model(&model, &s);
    plant.step(&input, 0.0, 0.001, &|_| Disturbance::default());
    let want = paper_ref_step(&model, &paper_vec(&s), &input, 0.0, 0.001, &|_| {
        Disturbance::default()
    });
    assert!(plant.state().eta_dot.x.is_nan());
    assert_same(
        "singular J",
        &plant_values(&plant.state())[..12],
        &paper_state(&want),
    );
}

#[test]
fn rigid_plant_step_and_held_run_equal_the_reference_both_models() {
    let mut rng = StdRng::seed_from_u64(9);
    let h = 0.001;
    for model in models() {
        for case in 0..1000 {
            let s = random_state(&mut rng);
            let input = random_input(&mut rng);
            let d = random_disturbance(&mut rng);
            let t = 1.5;
            let dist = switching(d, t + 0.75 * h);
            let mut plant = RigidPlant::with_model(&model, &s);
            plant.step(&input, t, h, &dist);
            let want = rigid_ref_step(&model, &rigid_vec(&s), &input, t, h, &dist);
            assert_same(
                &format!("rigid case {case}"),
                &plant_values(&plant.state()),
                &plant_values(&rigid_true_state(&want)),
            );
            // Ten held steps.
            let mut plant = RigidPlant::with_model(&model, &s);
            plant.step_held(&input, h, 10, &d);
            let mut x = rigid_vec(&s);
            for k in 0..10 {
                x = rigid_ref_step(&model, &x, &input, k as f64 * h, h, &|_| d);
            }
            assert_same(
                &format!("rigid held case {case}"),
                &plant_values(&plant.state()),
                &plant_values(&rigid_true_state(&x)),
            );
        }
    }
    // Ideal servos (tau = 0): the input is applied at once.
    let model = PlantModel {
        servo_tau_s: 0.0,
        ..PlantModel::nominal()
    };
    let s = random_state(&mut rng);
    let input = random_input(&mut rng);
    let mut plant = RigidPlant::with_model(&model, &s);
    plant.step_held(&input, h, 3, &Disturbance::uniform(0.8));
    let mut x = rigid_vec(&s);
    for k in 0..3 {
        x = rigid_ref_step(&model, &x, &input, k as f64 * h, h, &|_| {
            Disturbance::uniform(0.8)
        });
    }
    assert_same(
        "rigid ideal servos",
        &plant_values(&plant.state()),
        &plant_values(&rigid_true_state(&x)),
    );
}

/// The loop's fast path (runs of substeps with the disturbance held, one plant call per run)
/// against the reference stepped substep by substep, with a disturbance that starts in the
/// middle of a substep (at its stage time t + h/2) and so splits a tick into three runs.
#[test]
fn closed_loop_substep_runs_equal_stepping_the_reference_one_substep_at_a_time() {
    let initial = TrueState::at_rest(Vector3::new(0.5, -0.2, 1.0), Vector3::new(0.05, -0.02, 1.0));
    let step = DisturbanceStep::uniform(0.8, 0.0125);
    for (kind, model) in [
        (PlantKind::Paper, models()[1]),
        (PlantKind::Rigid, models()[1]),
        (PlantKind::Paper, PlantModel::nominal()),
    ] {
        let mut sim = ClosedLoop::new(&LoopConfig {
            plant: kind,
            initial,
            ground_z: None,
            plant_dt_s: 0.001,
            tick_us: 10_000,
            disturbance: Some(step),
            sensors: None,
            model,
            battery: None,
        })
        .unwrap();
        sim.start_flight();
        let dist = |t: f64| {
            if t >= step.start_s {
                step.applied()
            } else {
                Disturbance::default()
            }
        };
        let mut xp = paper_vec(&initial);
        let mut xr = rigid_vec(&initial);
        let mut rng = StdRng::seed_from_u64(10);
        for tick in 0..4u64 {
            let input = Actuation {
                thrust: model.params.hover_thrust() * rng.random_range(0.9..1.1),
                l_x: rng.random_range(-0.01..0.01),
                l_y: rng.random_range(-0.01..0.01),
                m_psi: rng.random_range(-0.01..0.01),
            };
            sim.advance(&input);
            for s in 0..10u64 {
                let t = (tick * 10_000 + s * 1_000) as f64 * 1e-6;
                match kind {
                    PlantKind::Paper => xp = paper_ref_step(&model, &xp, &input, t, 0.001, &dist),
                    PlantKind::Rigid => xr = rigid_ref_step(&model, &xr, &input, t, 0.001, &dist),
                }
            }
            let got = plant_values(&sim.truth());
            match kind {
                PlantKind::Paper => assert_same(
                    &format!("{kind:?} tick {tick}"),
                    &got[..12],
                    &paper_state(&xp),
                ),
                PlantKind::Rigid => assert_same(
                    &format!("{kind:?} tick {tick}"),
                    &got,
                    &plant_values(&rigid_true_state(&xr)),
                ),
            };
        }
    }
}
