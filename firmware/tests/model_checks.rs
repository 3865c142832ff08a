//! The spec's section 7 implementation checks on the model, plus consistency of the fast
//! matrix-vector forms with the definitions.

use nalgebra::{Matrix3, Vector3};
use smh_firmware::model::{self, Params, Trig};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

fn assert_mat_close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) {
    let d = (a - b).amax();
    assert!(d <= tol, "matrices differ by {d:e}:\n{a}\n{b}");
}

#[test]
fn inertia_matches_spec_values() {
    let p = Params::<f64>::paper();
    let j = p.inertia(0.01, -0.02);
    assert!(close(j.m11, 2.016111e-3, 1e-6), "Ixx {}", j.m11);
    assert!(close(j.m22, 2.004028e-3, 1e-6), "Iyy {}", j.m22);
    assert!(close(j.m33, 4.020139e-3, 1e-6), "Izz {}", j.m33);
    assert!(close(j.m12, -1.666667e-6, 1e-6), "Ixy {}", j.m12);
    assert_eq!(j.m12, j.m21);
    assert_eq!((j.m13, j.m23, j.m31, j.m32), (0.0, 0.0, 0.0, 0.0));
    assert!(close(p.k_j(), 0.0402778, 1e-5));
    assert!(close(p.i0(), 2.0e-3, 1e-12));
}

#[test]
fn absolute_inertia_is_et_j_e_with_the_printed_elements_and_determinant() {
    let p = Params::<f64>::paper();
    let j = p.inertia(0.01, -0.02);
    let (phi, theta) = (0.1f64, -0.2f64);
    let a = Trig::new(&Vector3::new(phi, theta, 0.3));
    let e = model::euler_e(&a);
    let i_dag = model::inertia_absolute(&e, &j);
    assert_mat_close(&i_dag, &(e.transpose() * j * e), 1e-18);
    // Elements printed in the paper (spec 3.3).
    let (ixx, ixy) = (j.m11, j.m12);
    let i12 = ixy * phi.cos() + ixx * phi.sin() * theta.tan();
    let i13 = ixx * phi.cos() * theta.tan() - ixy * phi.sin();
    assert!(close(i_dag.m12, i12, 1e-12) && close(i_dag.m13, i13, 1e-12));
    assert!(close(
        i_dag.determinant(),
        j.determinant() / (0.2f64.cos().powi(2)),
        1e-10
    ));
}

#[test]
fn torque_input_matrix_is_a_rotation() {
    let a = Trig::new(&Vector3::new(0.1f64, -0.2, 0.5));
    let r = model::rotation(&a);
    let p_perm = Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let mc = r * p_perm;
    assert_mat_close(&(mc.transpose() * mc), &Matrix3::identity(), 1e-15);
    assert!(close(mc.determinant(), 1.0, 1e-14));
    // Mc tau with tau = (beta T1 l_y, beta T1 l_x, M_psi) equals R tau_B (spec 3.4).
    let p = Params::<f64>::paper();
    let (t1, lx, ly, m) = (12.0, 0.01, -0.004, 0.002);
    let tau = Vector3::new(p.beta() * t1 * ly, p.beta() * t1 * lx, m);
    let via_body = r * model::swash_torque_body(&p, t1, lx, ly, m);
    assert!((mc * tau - via_body).amax() < 1e-15);
}

#[test]
fn w_is_the_inverse_of_e() {
    for eta in [
        Vector3::new(0.3f64, -0.7, 2.0),
        Vector3::new(-1.2, 1.3, -0.4),
    ] {
        let a = Trig::new(&eta);
        assert_mat_close(
            &(model::euler_e(&a) * model::euler_w(&a)),
            &Matrix3::identity(),
            1e-12,
        );
    }
}

/// `E'` and `W'` against central finite differences along a motion.
#[test]
fn euler_matrix_rates_match_finite_differences() {
    let eta = Vector3::new(0.3f64, -0.4, 0.2);
    let rate = Vector3::new(0.7f64, -1.1, 0.5);
    let h = 1e-6;
    let at = |s: f64| Trig::new(&(eta + rate * s));
    let fd_e = (model::euler_e(&at(h)) - model::euler_e(&at(-h))) / (2.0 * h);
    let fd_w = (model::euler_w(&at(h)) - model::euler_w(&at(-h))) / (2.0 * h);
    let a = at(0.0);
    assert_mat_close(&model::euler_e_dot(&a, rate.x, rate.y), &fd_e, 1e-8);
    assert_mat_close(&model::euler_w_dot(&a, rate.x, rate.y), &fd_w, 1e-8);
}

/// The matrix-vector forms used at run time equal the matrix definitions.
#[test]
fn fast_forms_equal_the_matrix_definitions() {
    let p = Params::<f64>::paper();
    let j = p.inertia(0.012, -0.007);
    let eta = Vector3::new(0.2f64, -0.3, 1.1);
    let eta_dot = Vector3::new(0.4f64, -0.9, 0.6);
    let accel = Vector3::new(-2.0f64, 3.0, 0.5);
    let a = Trig::new(&eta);
    let e = model::euler_e(&a);
    let e_dot = model::euler_e_dot(&a, eta_dot.x, eta_dot.y);
    let i_dag = model::inertia_absolute(&e, &j);
    let i_dag_dot = model::inertia_absolute_dot(&e, &e_dot, &j);
    let upsilon = i_dag * accel + i_dag_dot * eta_dot;
    let fast = model::paper_generalised_torque(&a, &j, &eta_dot, &accel);
    assert!((upsilon - fast).amax() < 1e-14, "{upsilon} vs {fast}");

    // The plant's acceleration is the inverse of the same map (with d_r = 0).
    let (t1, lx, ly, m) = (11.0, 0.012, -0.007, 0.003);
    let torque = model::rotation(&a) * model::swash_torque_body(&p, t1, lx, ly, m);
    let zero = Vector3::zeros();
    let acc = model::paper_euler_accel(&p, &a, &eta_dot, t1, lx, ly, m, &zero).unwrap();
    let direct = i_dag.lu().solve(&(torque - i_dag_dot * eta_dot)).unwrap();
    assert!(
        (acc - direct).amax() < 1e-9 * direct.amax(),
        "{acc} vs {direct}"
    );
}

#[test]
fn paper_plant_is_singular_only_at_theta_half_pi() {
    let p = Params::<f64>::paper();
    let a = Trig::new(&Vector3::new(1.5f64, 0.1, 3.1));
    assert!(model::paper_euler_accel(
        &p,
        &a,
        &Vector3::zeros(),
        5.0,
        0.0,
        0.0,
        0.0,
        &Vector3::zeros()
    )
    .is_some());
    let mut s = Trig::new(&Vector3::new(0.0f64, 0.0, 0.0));
    s.c_theta = 0.0;
    s.s_theta = 1.0;
    assert!(model::paper_euler_accel(
        &p,
        &s,
        &Vector3::zeros(),
        5.0,
        0.0,
        0.0,
        0.0,
        &Vector3::zeros()
    )
    .is_none());
}

/// f32 carries about 7 digits: `Ixx` (2e-3) next to `Ixy` (1e-7) and the division by `beta T1`
/// must still give the f64 answer of the Paper decoupling to well under 1e-4 relative.
#[test]
fn f32_decoupling_keeps_precision_against_f64() {
    let cases = [
        (
            Vector3::new(0.05, -0.08, 1.0),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(2.0, -1.5, 0.3),
            0.004,
            -0.009,
            12.0,
        ),
        (
            Vector3::new(-0.2, 0.25, -2.5),
            Vector3::new(-0.6, 0.4, -0.3),
            Vector3::new(-6.0, 4.0, -0.8),
            0.013,
            0.011,
            2.0,
        ),
    ];
    for (eta, eta_dot, accel, lx, ly, t1) in cases {
        let body = |eta: Vector3<f64>, eta_dot: Vector3<f64>, accel: Vector3<f64>| {
            let p = Params::<f64>::paper();
            let a = Trig::new(&eta);
            let u = model::paper_generalised_torque(&a, &p.inertia(lx, ly), &eta_dot, &accel);
            model::rotation(&a).tr_mul(&u) / (p.beta() * t1)
        };
        let body32 = {
            let p = Params::<f32>::paper();
            let c = |v: Vector3<f64>| v.map(|x| x as f32);
            let a = Trig::new(&c(eta));
            let u = model::paper_generalised_torque(
                &a,
                &p.inertia(lx as f32, ly as f32),
                &c(eta_dot),
                &c(accel),
            );
            model::rotation(&a).tr_mul(&u) / (p.beta() * t1 as f32)
        };
        let reference = body(eta, eta_dot, accel);
        let err = (body32.map(|x| x as f64) - reference).amax() / reference.amax();
        assert!(err < 1e-5, "relative f32 error {err:e}");
    }
}
