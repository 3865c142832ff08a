//! Controller behaviours, named after what they guarantee.

use nalgebra::{Vector2, Vector3};
use smh_firmware::control::wrap_pi;
use smh_firmware::{
    AttitudeDemand, Controller, ControllerConfig, Decoupling, Gains, ReferenceSample, SatFlags,
    VehicleState, YawMode,
};

fn hover_state() -> VehicleState {
    VehicleState::at_rest(Vector3::new(1.0, -2.0, 3.0), 0.4)
}

fn hold_at(s: &VehicleState) -> ReferenceSample {
    ReferenceSample::hold(s.pos, s.eta.z)
}

fn all_configs() -> Vec<ControllerConfig> {
    let mut v = Vec::new();
    for gains in [Gains::SCENARIO_A, Gains::SCENARIO_B] {
        for yaw in [YawMode::Given, YawMode::Heading, YawMode::Error] {
            for robust in [false, true] {
                for dec in [Decoupling::Paper, Decoupling::Body] {
                    let mut c = ControllerConfig::paper(gains, yaw);
                    c.robust = robust;
                    c.decoupling = dec;
                    v.push(c);
                }
            }
        }
    }
    v
}

#[test]
fn hover_gives_weight_thrust_centred_masses_and_no_yaw_torque_in_every_mode() {
    for cfg in all_configs() {
        let mut c = Controller::new(cfg);
        let s = hover_state();
        for _ in 0..50 {
            let out = c.tick(&s, &hold_at(&s));
            assert!(
                (out.command.thrust - 11.772).abs() < 1e-4,
                "{cfg:?}: {:?}",
                out.command
            );
            assert!(out.command.l_x.abs() < 1e-7 && out.command.l_y.abs() < 1e-7);
            assert!(out.command.m_psi.abs() < 1e-7);
            assert_eq!(out.flags, SatFlags::default());
            assert_eq!(out.zeta, [0.0; 6]);
        }
    }
}

#[test]
fn non_finite_state_or_reference_gives_the_safe_command_and_leaves_the_state_untouched() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    let mut good = Controller::new(cfg);
    let mut poked = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::new(0.3, 0.1, -0.2), 0.2);
    let r = ReferenceSample::hold(Vector3::zeros(), 0.0);
    let bad_values = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
    for k in 0..30 {
        let a = good.tick(&s, &r);
        // Between good ticks, hit the poked controller with every kind of bad input.
        for (i, bad) in bad_values.iter().enumerate() {
            let mut sb = s;
            match (k + i) % 5 {
                0 => sb.pos.x = *bad,
                1 => sb.vel.z = *bad,
                2 => sb.eta.y = *bad,
                3 => sb.eta_dot.z = *bad,
                _ => sb.servo = Some(Vector2::new(*bad, 0.0)),
            }
            let out = poked.tick(&sb, &r);
            assert!(out.input_fault());
            let hover = smh_firmware::Params::<f32>::paper().hover_thrust();
            assert_eq!(
                (
                    out.command.thrust,
                    out.command.l_x,
                    out.command.l_y,
                    out.command.m_psi
                ),
                (hover, 0.0, 0.0, 0.0)
            );
            let mut rb = r;
            match (k + i) % 3 {
                0 => rb.pos.y = *bad,
                1 => rb.acc.x = *bad,
                _ => rb.yaw = *bad,
            }
            let out = poked.tick(&s, &rb);
            assert!(out.input_fault() && out.command.is_finite());
        }
        let b = poked.tick(&s, &r);
        assert_eq!(a, b, "the bad ticks changed the controller state");
    }
}

#[test]
fn a_state_near_the_euler_singularity_never_yields_a_non_finite_command() {
    let mut c = Controller::new(ControllerConfig::paper(Gains::SCENARIO_A, YawMode::Heading));
    use core::f32::consts::FRAC_PI_2;
    // Exactly at the singularity, one ulp either side, and 1e-4 rad short of it.
    for theta in [
        FRAC_PI_2,
        -FRAC_PI_2,
        f32::from_bits(FRAC_PI_2.to_bits() + 1),
        f32::from_bits(FRAC_PI_2.to_bits() - 1),
        FRAC_PI_2 - 1e-4,
    ] {
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        s.eta.y = theta;
        s.eta_dot = Vector3::new(3.0, -2.0, 1.0);
        let out = c.tick(&s, &ReferenceSample::hold(Vector3::new(5.0, 0.0, 0.0), 0.0));
        assert!(out.command.is_finite(), "{out:?}");
        assert!(out.command.l_x.abs() <= 0.2 && out.command.l_y.abs() <= 0.2);
    }
}

#[test]
fn large_errors_saturate_tilt_thrust_and_stroke_within_the_limits() {
    let mut cfg = ControllerConfig::paper(Gains::SCENARIO_A, YawMode::Given);
    cfg.limits.m_psi_max = 0.05;
    let lim = cfg.limits;
    let mut c = Controller::new(cfg);
    // 100 m away sideways and far below: tilt and thrust limits.
    let s = VehicleState::at_rest(Vector3::zeros(), 0.0);
    let r = ReferenceSample::hold(Vector3::new(100.0, -80.0, 300.0), 3.0);
    let out = c.tick(&s, &r);
    assert!(out.flags.has(SatFlags::TILT) && out.flags.has(SatFlags::THRUST));
    assert_eq!(out.command.thrust, lim.thrust_max);
    assert!(
        out.attitude_ref.x.abs() <= lim.tilt_max + 1e-6
            && out.attitude_ref.y.abs() <= lim.tilt_max + 1e-6
    );
    // Falling fast from far above: thrust floor.
    let mut s2 = VehicleState::at_rest(Vector3::new(0.0, 0.0, 500.0), 0.0);
    s2.vel.z = 30.0;
    let out = Controller::new(cfg).tick(&s2, &ReferenceSample::hold(Vector3::zeros(), 0.0));
    assert_eq!(out.command.thrust, lim.thrust_min);
    assert!(out.flags.has(SatFlags::THRUST));
    // Tumbling fast: stroke and yaw-torque limits.
    let mut s3 = VehicleState::at_rest(Vector3::zeros(), 0.0);
    s3.eta = Vector3::new(0.6, -0.5, 2.0);
    s3.eta_dot = Vector3::new(60.0, -50.0, 30.0);
    let out = Controller::new(cfg).tick(&s3, &ReferenceSample::hold(Vector3::zeros(), 0.0));
    assert!(
        out.flags.has(SatFlags::L_X)
            && out.flags.has(SatFlags::L_Y)
            && out.flags.has(SatFlags::YAW_TORQUE)
    );
    assert_eq!(out.command.l_x.abs(), lim.l_max);
    assert_eq!(out.command.l_y.abs(), lim.l_max);
    assert_eq!(out.command.m_psi.abs(), 0.05);
}

#[test]
fn anti_windup_freezes_the_saturated_channels_and_integrates_the_others() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    let mut c = Controller::new(cfg);
    // Tilt-saturated: translational integrators frozen, the yaw channel still integrates.
    let s = VehicleState::at_rest(Vector3::zeros(), 0.3);
    let r = ReferenceSample::hold(Vector3::new(50.0, 0.0, 0.0), 0.0);
    for _ in 0..20 {
        let out = c.tick(&s, &r);
        assert!(out.flags.has(SatFlags::TILT) && out.flags.has(SatFlags::ANTI_WINDUP));
        assert_eq!(&out.zeta[0..3], &[0.0; 3]);
    }
    let z = c.zeta();
    assert!(z[5] > 0.0, "yaw integrator should run: {z:?}");
    // Unsaturated small error: everything integrates, kp e / g per second.
    let mut c = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::new(0.1, 0.0, 0.0), 0.0);
    let out = c.tick(&s, &ReferenceSample::hold(Vector3::zeros(), 0.0));
    assert!(!out.flags.has(SatFlags::ANTI_WINDUP));
    let expect = 0.01 * 0.8 * 0.1 * 1.2;
    assert!((out.zeta[0] - expect).abs() < 1e-7, "{:?}", out.zeta);
}

#[test]
fn integrator_state_is_clamped_to_zeta_max() {
    let mut cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    cfg.limits.zeta_max = [0.01; 6];
    cfg.limits.tilt_max = 1.4; // keep the tilt limit out of the way
    let mut c = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -0.5), 0.0);
    for _ in 0..500 {
        let out = c.tick(&s, &ReferenceSample::hold(Vector3::zeros(), 0.0));
        assert!(out.zeta.iter().all(|z| z.abs() <= 0.01));
    }
    assert_eq!(c.zeta()[2], -0.01);
}

#[test]
fn plain_controller_never_integrates() {
    let mut cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    cfg.robust = false;
    let mut c = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::new(0.2, -0.3, 0.1), 0.5);
    for _ in 0..100 {
        assert_eq!(
            c.tick(&s, &ReferenceSample::hold(Vector3::zeros(), 0.0))
                .zeta,
            [0.0; 6]
        );
    }
}

#[test]
fn attitude_reference_filter_is_strictly_causal() {
    // Two controllers see the same history; at the last tick only the reference differs.
    // The attitude reference (filtered phi*, theta*) must not move within that tick, so the
    // roll/pitch errors are identical, while the IK outputs (attitude_ref) differ.
    let cfg = ControllerConfig::paper(Gains::SCENARIO_A, YawMode::Given);
    let mut a = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::zeros(), 0.0);
    let r0 = ReferenceSample::hold(Vector3::new(0.2, 0.1, 0.0), 0.0);
    for _ in 0..10 {
        a.tick(&s, &r0);
    }
    let mut b = a.clone();
    let oa = a.tick(&s, &r0);
    let ob = b.tick(
        &s,
        &ReferenceSample::hold(Vector3::new(-0.3, 0.4, 0.0), 0.0),
    );
    assert_ne!(oa.attitude_ref.x, ob.attitude_ref.x);
    assert_eq!(oa.error[3], ob.error[3]);
    assert_eq!(oa.error[4], ob.error[4]);
    // One tick later the difference shows.
    let oa2 = a.tick(&s, &r0);
    let ob2 = b.tick(&s, &r0);
    assert_ne!(oa2.error[3], ob2.error[3]);
}

#[test]
fn heading_yaw_follows_the_reference_velocity_and_holds_when_it_stops() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_A, YawMode::Heading);
    let mut c = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::zeros(), 0.0);
    // At rest: the sample's yaw (direction of the planned displacement).
    let mut r = ReferenceSample::hold(Vector3::zeros(), 0.7);
    assert!((c.tick(&s, &r).attitude_ref.z - 0.7).abs() < 1e-6);
    r.vel = Vector3::new(0.0, -1.0, 0.0);
    assert!((c.tick(&s, &r).attitude_ref.z + core::f32::consts::FRAC_PI_2).abs() < 1e-6);
    r.vel = Vector3::zeros();
    assert!((c.tick(&s, &r).attitude_ref.z + core::f32::consts::FRAC_PI_2).abs() < 1e-6);
}

#[test]
fn error_yaw_points_at_the_target_and_holds_within_5_cm() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_A, YawMode::Error);
    let mut c = Controller::new(cfg);
    let s = VehicleState::at_rest(Vector3::zeros(), 0.0);
    let out = c.tick(
        &s,
        &ReferenceSample::hold(Vector3::new(-1.0, 1.0, 0.0), 0.0),
    );
    assert!((out.attitude_ref.z - 3.0 * core::f32::consts::FRAC_PI_4).abs() < 1e-6);
    let out = c.tick(
        &s,
        &ReferenceSample::hold(Vector3::new(0.01, -0.02, 0.0), 0.0),
    );
    assert!((out.attitude_ref.z - 3.0 * core::f32::consts::FRAC_PI_4).abs() < 1e-6);
}

#[test]
fn yaw_reference_is_unwrapped_across_pi_and_the_error_wrapped() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    let mut c = Controller::new(cfg);
    let mut prev: Option<f32> = None;
    // Given yaw sweeps through +pi, arriving wrapped to -pi..pi.
    for k in 0..100 {
        let yaw = wrap_pi(3.0 + 0.005 * k as f32);
        let s = VehicleState::at_rest(Vector3::zeros(), yaw);
        let out = c.tick(&s, &ReferenceSample::hold(Vector3::zeros(), yaw));
        let psi_ref = out.attitude_ref.z;
        if let Some(p) = prev {
            assert!(
                (psi_ref - p - 0.005f32).abs() < 1e-4,
                "jump from {p} to {psi_ref}"
            );
        }
        prev = Some(psi_ref);
        assert!(
            out.error[5].abs() < 1e-5,
            "yaw error must be wrapped: {}",
            out.error[5]
        );
    }
    assert!(prev.unwrap() > core::f32::consts::PI);
}

#[test]
fn wrap_pi_maps_into_the_half_open_interval() {
    use core::f32::consts::PI;
    for (a, w) in [
        (0.0, 0.0),
        (PI, PI),
        (-PI, PI),
        (3.0 * PI, PI),
        (2.0 * PI + 0.5, 0.5),
        (-0.5, -0.5),
    ] {
        assert!(
            (wrap_pi(a) - w).abs() < 1e-5,
            "wrap({a}) = {} want {w}",
            wrap_pi(a)
        );
    }
}

/// Two controllers with the same history; at the switch tick one gets new gains (or the robust
/// loop switched on). With the bumpless transfer its command equals the unchanged one's; a
/// plain replacement of the gains would jump by `delta_kp * m_t * e` and more.
#[test]
fn a_configuration_change_is_bumpless() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    let s = VehicleState {
        pos: Vector3::new(0.4, -0.3, 0.2),
        vel: Vector3::new(0.1, 0.05, -0.1),
        eta: Vector3::new(0.02, -0.03, 0.1),
        eta_dot: Vector3::new(0.05, 0.02, -0.04),
        servo: None,
    };
    let r = ReferenceSample::hold(Vector3::zeros(), 0.0);
    let mut changes = Vec::new();
    let mut stiffer = cfg;
    stiffer.gains.kp = stiffer.gains.kp.map(|k| 2.0 * k);
    stiffer.gains.kd[0] *= 1.5;
    stiffer.gains.ki[3] *= 3.0;
    changes.push(("gains", cfg, stiffer));
    let mut plain = cfg;
    plain.robust = false;
    changes.push(("robust on", plain, cfg));
    for (what, before, after) in changes {
        let mut a = Controller::new(before);
        for _ in 0..30 {
            a.tick(&s, &r);
        }
        let mut b = a.clone();
        let mut naive = a.clone();
        b.set_config(after);
        // A naive switch: the same new gains without re-solving the integrator.
        naive.set_config(before);
        let zeta = naive.zeta();
        let mut naive_cfg = Controller::new(after);
        for _ in 0..30 {
            naive_cfg.tick(&s, &r);
        }
        naive_cfg.set_zeta(zeta);
        let ca = a.tick(&s, &r).command;
        let cb = b.tick(&s, &r).command;
        let cn = naive_cfg.tick(&s, &r).command;
        // The matching is exact at the last tick's errors; the attitude reference still moves
        // one tick on, so roll/pitch keep a residue of (delta gain) x (one tick of error change).
        assert!(
            (ca.thrust - cb.thrust).abs() < 1e-3,
            "{what}: thrust {} -> {}",
            ca.thrust,
            cb.thrust
        );
        let dl = |x: &smh_firmware::Command, y: &smh_firmware::Command| {
            (x.l_x - y.l_x).abs().max((x.l_y - y.l_y).abs())
        };
        let (bumpless, naive) = (dl(&ca, &cb), dl(&ca, &cn));
        assert!(
            bumpless < 0.03 * naive,
            "{what}: l moved {bumpless} (a naive switch: {naive})"
        );
        assert!(
            naive > 1e-3 || (ca.thrust - cn.thrust).abs() > 0.1,
            "{what}: the check cannot tell a naive switch"
        );
    }
}

#[test]
fn the_attitude_loop_alone_gives_what_the_cascade_gives_for_the_same_aim() {
    // The position loop's aim (roll, pitch, thrust of the inverse kinematics, the yaw
    // reference) given to tick_attitude on a twin controller: the same command, tick by tick
    // (both run the same filters and decoupling; zeta is not integrated by tick_attitude, so
    // the robust configurations are compared on the first tick only).
    for cfg in all_configs() {
        let mut cascade = Controller::new(cfg);
        let mut alone = Controller::new(cfg);
        let mut s = VehicleState::at_rest(Vector3::new(0.4, -0.3, 2.8), 0.3);
        s.eta.x = 0.02;
        s.eta_dot.y = -0.05;
        let r = ReferenceSample::hold(Vector3::new(0.0, 0.0, 3.0), 0.5);
        let ticks = if cfg.robust { 1 } else { 20 };
        for k in 0..ticks {
            let full = cascade.tick(&s, &r);
            let demand = AttitudeDemand {
                phi: full.attitude_ref.x,
                theta: full.attitude_ref.y,
                psi: full.attitude_ref.z,
                psi_rate: 0.0,
                thrust: full.command.thrust,
            };
            let att = alone.tick_attitude(&s, &demand);
            let d = [
                att.command.thrust - full.command.thrust,
                att.command.l_x - full.command.l_x,
                att.command.l_y - full.command.l_y,
                att.command.m_psi - full.command.m_psi,
            ];
            assert!(
                d.iter().all(|v| v.abs() < 1e-6),
                "{cfg:?} tick {k}: {:?} vs {:?}",
                att.command,
                full.command
            );
        }
    }
}

#[test]
fn the_attitude_loop_alone_clamps_tilt_and_thrust_and_refuses_non_finite_demands() {
    let cfg = ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given);
    let lim = cfg.limits;
    let mut c = Controller::new(cfg);
    let s = hover_state();
    let level = AttitudeDemand {
        phi: 0.0,
        theta: 0.0,
        psi: 0.4,
        psi_rate: 0.0,
        thrust: 11.772,
    };
    let out = c.tick_attitude(&s, &level);
    assert_eq!(out.flags, SatFlags::default());
    assert!(out.command.l_x.abs() < 1e-7 && out.command.l_y.abs() < 1e-7);
    assert!((out.command.thrust - 11.772).abs() < 1e-6);

    let steep = AttitudeDemand {
        phi: 1.2,
        theta: -1.2,
        thrust: 1e3,
        ..level
    };
    let out = c.tick_attitude(&s, &steep);
    assert!(out.flags.has(SatFlags::TILT) && out.flags.has(SatFlags::THRUST));
    assert_eq!(out.attitude_ref.x, lim.tilt_max);
    assert_eq!(out.attitude_ref.y, -lim.tilt_max);
    assert_eq!(out.command.thrust, lim.thrust_max);

    let before = c.clone();
    let out = c.tick_attitude(
        &s,
        &AttitudeDemand {
            phi: f32::NAN,
            ..level
        },
    );
    assert!(out.input_fault());
    assert_eq!(c.zeta(), before.zeta());
}
