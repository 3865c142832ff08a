//! Ground contact of the SITL plant: both plants rest on the ground instead of falling
//! through it, stay level, and still lift off with more than hover thrust.

use nalgebra::Vector3;
use sim_bridge::simulated::ground::{ground_contact, on_ground, on_ground_at, Grounded};
use sim_bridge::simulated::plant::{
    make_plant, Actuation, Disturbance, Plant, PlantKind, TrueState,
};
use smh_firmware::Params;

const H: f64 = 0.001;
const KINDS: [PlantKind; 2] = [PlantKind::Paper, PlantKind::Rigid];

fn hover() -> f64 {
    let p = Params::<f64>::paper();
    p.mass_total * p.gravity
}

fn thrust(t: f64) -> Actuation {
    Actuation {
        thrust: t,
        l_x: 0.0,
        l_y: 0.0,
        m_psi: 0.0,
    }
}

fn grounded(kind: PlantKind, s: &TrueState) -> Grounded<Box<dyn Plant>> {
    Grounded::new(make_plant(kind, s), 0.0)
}

/// Steps `seconds` with `input` held, checking every state on the way.
fn fly(p: &mut impl Plant, input: &Actuation, seconds: f64, mut check: impl FnMut(&TrueState)) {
    let none = |_t: f64| Disturbance::default();
    let n = (seconds / H).round() as u64;
    for k in 0..n {
        p.step(input, k as f64 * H, H, &none);
        let s = p.state();
        assert!(s.is_finite(), "non-finite state {s:?}");
        check(&s);
    }
}

#[test]
fn zero_thrust_falls_then_rests_on_the_ground() {
    for kind in KINDS {
        let start = TrueState::at_rest(Vector3::new(1.0, -2.0, 1.0), Vector3::new(0.0, 0.0, 0.7));
        let mut p = grounded(kind, &start);
        assert!(!p.on_ground());
        let mut min_z = f64::INFINITY;
        let mut touched_at = None;
        let mut k = 0;
        fly(&mut p, &thrust(0.0), 2.0, |s| {
            k += 1;
            min_z = min_z.min(s.pos.z);
            if touched_at.is_none() && s.pos.z <= 0.0 {
                touched_at = Some(k as f64 * H);
            }
        });
        // Free fall from 1 m: sqrt(2 / 9.81) = 0.45 s.
        let t = touched_at.expect("reached the ground");
        assert!((t - 0.4515).abs() < 0.01, "{kind:?} touched at {t}");
        assert!(min_z >= -0.001, "{kind:?} went below the ground: {min_z}");
        let s = p.state();
        assert_eq!(s.pos.z, 0.0, "{kind:?}");
        assert_eq!((s.pos.x, s.pos.y), (1.0, -2.0), "{kind:?} slid");
        assert_eq!((s.eta.x, s.eta.y), (0.0, 0.0), "{kind:?} not level");
        assert!((s.eta.z - 0.7).abs() < 1e-12, "{kind:?} yaw changed");
        assert!(
            s.vel.norm() < 0.05 && s.eta_dot.norm() < 1e-9,
            "{kind:?} {s:?}"
        );
        assert!(p.in_contact() && p.on_ground() && on_ground(&s), "{kind:?}");
    }
}

#[test]
fn tilted_and_spinning_touchdown_ends_level_with_yaw_kept() {
    for kind in KINDS {
        let mut start =
            TrueState::at_rest(Vector3::new(0.0, 0.0, 0.2), Vector3::new(0.2, -0.1, -1.0));
        start.vel = Vector3::new(1.0, 0.5, -1.0);
        start.eta_dot = Vector3::new(0.5, -0.3, 0.4);
        let mut p = grounded(kind, &start);
        let mut min_z = f64::INFINITY;
        fly(&mut p, &thrust(0.0), 1.0, |s| min_z = min_z.min(s.pos.z));
        assert!(min_z >= -0.001, "{kind:?} {min_z}");
        let s = p.state();
        assert_eq!((s.eta.x, s.eta.y), (0.0, 0.0), "{kind:?}");
        assert!(
            s.eta.z.is_finite() && s.eta.z != -1.0,
            "{kind:?} yaw turned in the air"
        );
        assert!(on_ground(&s), "{kind:?} {s:?}");
    }
}

#[test]
fn hover_thrust_on_the_ground_stays() {
    for kind in KINDS {
        let mut p = grounded(
            kind,
            &TrueState::at_rest(Vector3::zeros(), Vector3::zeros()),
        );
        fly(&mut p, &thrust(hover()), 2.0, |s| {
            assert!(s.pos.z.abs() < 1e-6, "{kind:?} {s:?}")
        });
        assert!(p.on_ground(), "{kind:?}");
        // Slightly less than hover: still resting, never below.
        fly(&mut p, &thrust(0.95 * hover()), 1.0, |s| {
            assert!(s.pos.z >= 0.0 && s.pos.z < 1e-9, "{kind:?} {s:?}")
        });
        assert!(p.on_ground(), "{kind:?}");
    }
}

#[test]
fn more_than_hover_thrust_lifts_off() {
    for kind in KINDS {
        let mut p = grounded(
            kind,
            &TrueState::at_rest(Vector3::zeros(), Vector3::zeros()),
        );
        fly(&mut p, &thrust(0.0), 0.2, |_| {});
        // 10 % above hover: a = 0.981 m/s^2, 0.49 m after 1 s.
        fly(&mut p, &thrust(1.1 * hover()), 1.0, |_| {});
        let s = p.state();
        assert!((s.pos.z - 0.4905).abs() < 0.01, "{kind:?} {s:?}");
        assert!(!p.in_contact() && !p.on_ground(), "{kind:?}");
        // And lands again when the thrust is cut.
        fly(&mut p, &thrust(0.0), 2.0, |s| assert!(s.pos.z >= -0.001));
        assert!(p.on_ground(), "{kind:?}");
    }
}

#[test]
fn starts_below_ground_are_lifted_onto_it() {
    for kind in KINDS {
        let p = grounded(
            kind,
            &TrueState::at_rest(Vector3::new(0.0, 0.0, -0.5), Vector3::zeros()),
        );
        assert_eq!(p.state().pos.z, 0.0);
        assert!(p.in_contact());
    }
}

#[test]
fn raised_ground() {
    let mut p = Grounded::new(
        make_plant(
            PlantKind::Rigid,
            &TrueState::at_rest(Vector3::new(0.0, 0.0, 3.0), Vector3::zeros()),
        ),
        2.5,
    );
    fly(&mut p, &thrust(0.0), 1.0, |s| assert!(s.pos.z >= 2.499));
    assert!(on_ground_at(&p.state(), 2.5) && !on_ground(&p.state()));
}

#[test]
fn contact_leaves_states_above_ground_and_non_finite_states_alone() {
    let mut s = TrueState::at_rest(Vector3::new(0.0, 0.0, 0.1), Vector3::new(0.1, 0.0, 0.0));
    assert_eq!(ground_contact(&s, 0.0, H), None);
    s.pos.z = f64::NAN;
    assert_eq!(ground_contact(&s, 0.0, H), None);
    s.pos.z = -0.1;
    s.vel = Vector3::new(1.0, 2.0, 3.0);
    let g = ground_contact(&s, 0.0, f64::INFINITY).unwrap();
    assert_eq!(g.vel, Vector3::new(0.0, 0.0, 3.0), "rising: vz kept");
    // Within a step the gear takes off at most 3 g: 0.03 m/s in 1 ms.
    s.vel = Vector3::new(1.0, -0.01, -0.7);
    let g = ground_contact(&s, 0.0, H).unwrap();
    assert!(
        (g.vel - Vector3::new(0.97, 0.0, -0.67)).norm() < 1e-12,
        "{:?}",
        g.vel
    );
    assert_eq!(g.pos.z, 0.0);
    assert_eq!(ground_contact(&s, f64::NAN, H), None);
}

#[test]
fn on_ground_tolerances() {
    let mut s = TrueState::at_rest(Vector3::new(0.0, 0.0, 0.009), Vector3::zeros());
    assert!(on_ground(&s));
    s.pos.z = 0.02;
    assert!(!on_ground(&s));
    s.pos.z = 0.0;
    s.vel.z = -0.5;
    assert!(!on_ground(&s));
}

#[test]
fn a_tumbling_vehicle_is_held_at_80_deg_and_falls_to_the_ground_finite() {
    use sim_bridge::simulated::ground::{tumble_stop, TUMBLE_STOP_RAD};
    // Within the stop: untouched.
    let mut s = TrueState::at_rest(Vector3::new(0.0, 0.0, 3.0), Vector3::new(1.0, -1.2, 0.3));
    assert!(tumble_stop(&s).is_none());
    // Beyond: put back on it, roll and pitch rates zeroed, the rest kept.
    s.eta = Vector3::new(1.5, -1.5, 0.3);
    s.eta_dot = Vector3::new(4.0, -4.0, 20.0);
    s.vel = Vector3::new(1.0, 2.0, -3.0);
    let g = tumble_stop(&s).expect("beyond the stop");
    assert_eq!(g.eta, Vector3::new(TUMBLE_STOP_RAD, -TUMBLE_STOP_RAD, 0.3));
    assert_eq!(g.eta_dot, Vector3::new(0.0, 0.0, 20.0));
    assert_eq!((g.pos, g.vel), (s.pos, s.vel));
    // Both plants, pitching up at 10 rad/s with one rotor's torque and hover thrust: without
    // the stop the Euler angles reach 90 deg; with it the vehicle falls and lands, finite.
    for kind in KINDS {
        let mut start = TrueState::at_rest(Vector3::new(0.0, 0.0, 2.5), Vector3::zeros());
        start.eta_dot = Vector3::new(0.0, 10.0, 30.0);
        let mut p = grounded(kind, &start);
        let input = Actuation {
            m_psi: -0.5,
            ..thrust(hover())
        };
        let mut max_tilt: f64 = 0.0;
        fly(&mut p, &input, 3.0, |s| {
            max_tilt = max_tilt.max(s.eta.y.abs()).max(s.eta.x.abs());
        });
        assert!(max_tilt <= TUMBLE_STOP_RAD + 1e-12, "{kind:?}: {max_tilt}");
        assert!(
            p.in_contact() || p.state().pos.z < 1e-9,
            "{kind:?}: {:?}",
            p.state()
        );
    }
}
