//! Failure injection through MAV_CMD_INJECT_FAILURE on the actuator and link side (motor off,
//! servo stuck, RC and MAVLink signal off) and the `Failures` table itself; the sensor side is
//! in `node_sensors.rs`, where the vehicle flies on its estimator.

mod common;

use common::{Gcs, NAN7};
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_firmware::control::Command;
use smh_firmware::flight::{FlightMode, LinkLossAction};
use smh_firmware::node::failure::{Failures, InjectError, Injection, Sensor, Unit};
use smh_firmware::node::sensors::{ImuSample, Measurement, PositionFix};
use smh_firmware::outputs::{mix, OutputParams};
use smh_firmware::params::Settings;

const MOTOR: f32 = 101.0;
const SERVO: f32 = 102.0;
const RC_SIGNAL: f32 = 104.0;
const MAVLINK_SIGNAL: f32 = 105.0;
const GPS: f32 = 4.0;
const OK: f32 = 0.0;
const OFF: f32 = 1.0;
const STUCK: f32 = 2.0;

fn enabled() -> Settings {
    Settings {
        failure_injection: true,
        ..Settings::default()
    }
}

fn inject(g: &mut Gcs, unit: f32, kind: f32, instance: f32) -> MavResult {
    g.command(
        MavCmd::MAV_CMD_INJECT_FAILURE,
        [unit, kind, instance, 0.0, 0.0, 0.0, 0.0],
    )
}

/// A hovering vehicle whose SYS_FAILURE_EN was set to 1 over PARAM_SET, as MAVSDK does.
fn airborne_enabled() -> Gcs {
    let mut g = Gcs::airborne();
    let mut name = [0u8; 16];
    name[..14].copy_from_slice(b"SYS_FAILURE_EN");
    g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(1),
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    assert!(g.node.settings().failure_injection);
    g
}

#[test]
fn the_default_settings_deny_injection_and_sys_failure_en_is_a_px4_int_param() {
    let mut g = Gcs::new();
    assert_eq!(
        inject(&mut g, MOTOR, OFF, 1.0),
        MavResult::MAV_RESULT_DENIED
    );
    let i = smh_firmware::params::find(b"SYS_FAILURE_EN").expect("SYS_FAILURE_EN");
    let def = &smh_firmware::params::PARAMS[i];
    assert_eq!(def.kind.mav_type(), 6, "INT32");
    assert_eq!((def.get)(&Settings::default()), 0.0);
    assert_eq!((def.get)(&enabled()), 1.0);
}

#[test]
fn a_sensor_failure_is_unsupported_while_the_vehicle_flies_on_a_given_state() {
    let mut g = Gcs::with(enabled());
    assert_eq!(
        inject(&mut g, GPS, OFF, 0.0),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    let texts = common::texts(&g);
    assert!(texts.iter().any(|t| t.contains("given state")), "{texts:?}");
}

#[test]
fn motor_off_cuts_one_rotor_after_the_mixer_and_ok_restores_it() {
    let mut g = airborne_enabled();
    let p = g.node.settings().outputs;
    let healthy = g.tick_output().command;
    let (up, low, _, _) = mix(&healthy, &p);
    assert!(up > 1.0 && low > 1.0, "both rotors lift: {up} {low}");

    assert_eq!(
        inject(&mut g, MOTOR, OFF, 1.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let c = g.tick_output().command;
    let (up_f, low_f, _, _) = mix(&c, &p);
    assert!(up_f.abs() < 1e-4, "upper off: {up_f}");
    assert!((c.thrust - low_f).abs() < 1e-4 && low_f > 1.0, "{c:?}");
    // The lower rotor's drag torque, unbalanced.
    assert!((c.m_psi + p.kq * low_f).abs() < 1e-5, "{c:?}");

    // The other one too (instance 2): no thrust at all.
    assert_eq!(
        inject(&mut g, MOTOR, OFF, 2.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let c = g.tick_output().command;
    assert_eq!((c.thrust, c.m_psi), (0.0, 0.0));

    assert_eq!(
        inject(&mut g, MOTOR, OK, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let c = g.tick_output().command;
    let (up, low, _, _) = mix(&c, &p);
    assert!(up > 1.0 && low > 1.0, "restored: {up} {low}");
    assert!(!g.node.failures().any());
}

#[test]
fn a_stuck_servo_holds_its_pair_while_the_other_follows_the_controller() {
    let mut g = airborne_enabled();
    assert_eq!(
        inject(&mut g, SERVO, STUCK, 1.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let held = g.tick_output().command.l_x;
    // Fly north-east offboard: the controller moves both pairs; l_x stays where it stuck.
    g.setpoint_ned(3.0, 3.0, -2.5, 0.0);
    assert_eq!(
        g.set_mode(common::OFFBOARD.0, common::OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let (mut lx, mut ly) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        g.setpoint_ned(3.0, 3.0, -2.5, 0.0);
        let c = g.tick_output().command;
        lx.push(c.l_x);
        ly.push(c.l_y);
    }
    assert!(lx.iter().all(|&l| l == held), "l_x stuck at {held}");
    let ly_span =
        ly.iter().cloned().fold(f32::MIN, f32::max) - ly.iter().cloned().fold(f32::MAX, f32::min);
    assert!(ly_span > 1e-4, "l_y still commanded: span {ly_span}");
    assert_eq!(
        inject(&mut g, SERVO, OFF, 1.0),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
}

#[test]
fn rc_signal_off_hides_the_sticks_and_trips_the_stick_loss_failsafe() {
    let mut g = airborne_enabled();
    let sticks = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        z: 500,
        target: 1,
        ..Default::default()
    });
    g.send(&sticks);
    assert_eq!(g.set_mode(3, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        inject(&mut g, RC_SIGNAL, OFF, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let blocked = g.node.stats().blocked_by_failure;
    g.inbox.clear();
    for _ in 0..60 {
        g.send(&sticks);
        g.tick();
    }
    assert_eq!(g.node.stats().blocked_by_failure, blocked + 60);
    let texts = common::texts(&g);
    assert!(
        texts.iter().any(|t| t == "Failsafe: manual control lost"),
        "{texts:?}"
    );
    assert_eq!(g.node.flight().mode(), FlightMode::Rtl);
}

#[test]
fn mavlink_signal_off_hides_everything_but_the_command_that_ends_it() {
    let mut settings = enabled();
    settings.flight.link_loss_action = LinkLossAction::Land;
    let mut g = Gcs::with(settings);
    let hb = common::gcs_heartbeat();
    g.send(&hb);
    g.arm_and_take_off();
    for k in 0..1000 {
        if k % 100 == 0 {
            g.send(&hb);
        }
        g.tick();
    }
    assert_eq!(
        inject(&mut g, MAVLINK_SIGNAL, OFF, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Heartbeats and commands are not heard: no ack, and COM_DL_LOSS_T (10 s) later, LAND.
    g.inbox.clear();
    g.send(&common::command_long(
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        NAN7,
        1,
        1,
    ));
    for k in 0..1100 {
        if k % 100 == 0 {
            g.send(&hb);
        }
        g.tick();
    }
    let acks = g.messages(|m| matches!(m, MavMessage::COMMAND_ACK(_)).then_some(()));
    assert!(acks.is_empty(), "a hidden command was acked");
    assert_eq!(g.node.flight().mode(), FlightMode::Land);
    // The command that ends it is heard.
    assert_eq!(
        inject(&mut g, MAVLINK_SIGNAL, OK, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(!g.node.failures().any());
}

#[test]
fn injections_parse_as_px4_sends_them() {
    let gps_all = Injection::parse(4.0, 1.0, 0.0).unwrap();
    assert_eq!((gps_all.unit, gps_all.mask), (Unit::Gps, 1));
    // MAVSDK's NaN instance is every instance.
    assert_eq!(Injection::parse(101.0, 1.0, f32::NAN).unwrap().mask, 0b11);
    assert_eq!(Injection::parse(101.0, 1.0, 2.0).unwrap().mask, 0b10);
    assert_eq!(
        Injection::parse(101.0, 1.0, 3.0),
        Err(InjectError::BadInstance)
    );
    assert_eq!(
        Injection::parse(101.0, 2.0, 1.0),
        Err(InjectError::Unsupported)
    );
    // The battery: off (it reads empty), nothing else.
    assert!(Injection::parse(100.0, 1.0, 0.0).is_ok());
    assert_eq!(
        Injection::parse(100.0, 2.0, 0.0),
        Err(InjectError::Unsupported)
    );
    // Optical flow: not on this vehicle.
    assert_eq!(
        Injection::parse(5.0, 1.0, 0.0),
        Err(InjectError::Unsupported)
    );
    assert_eq!(
        Injection::parse(f32::NAN, 1.0, 0.0),
        Err(InjectError::Unsupported)
    );
    assert_eq!(
        Injection::parse(4.0, f32::INFINITY, 0.0),
        Err(InjectError::Unsupported)
    );
    for t in 3..=7 {
        assert_eq!(
            Injection::parse(0.0, t as f32, 0.0),
            Err(InjectError::Unsupported)
        );
    }
}

#[test]
fn a_stuck_sensor_repeats_its_last_healthy_value_newly_stamped() {
    let mut f = Failures::new();
    let fix = |t: u64, x: f32| {
        Measurement::Position(PositionFix {
            t_us: t,
            pos: Vector3::new(x, 0.0, 1.0),
            sigma: Vector3::repeat(0.5),
        })
    };
    assert_eq!(f.sample(Sensor::Gps, &fix(1, 1.0)), Some(fix(1, 1.0)));
    f.apply(&Injection::parse(4.0, 2.0, 0.0).unwrap());
    assert_eq!(f.sample(Sensor::Gps, &fix(2, 5.0)), Some(fix(2, 1.0)));
    // Another sensor's fixes pass.
    assert_eq!(f.sample(Sensor::Vio, &fix(3, 7.0)), Some(fix(3, 7.0)));
    f.apply(&Injection::parse(4.0, 1.0, 0.0).unwrap());
    assert_eq!(f.sample(Sensor::Gps, &fix(4, 5.0)), None);
    f.apply(&Injection::parse(4.0, 0.0, 0.0).unwrap());
    assert_eq!(f.sample(Sensor::Gps, &fix(5, 6.0)), Some(fix(5, 6.0)));
    // A stuck gyro before any sample: nothing to repeat, nothing delivered.
    let mut f = Failures::new();
    f.apply(&Injection::parse(0.0, 2.0, 0.0).unwrap());
    let imu = Measurement::Imu(ImuSample {
        t_us: 9,
        gyro: Vector3::new(0.1, 0.2, 0.3),
        accel: Vector3::new(0.0, 0.0, 9.8),
    });
    assert_eq!(f.sample(Sensor::Imu, &imu), None);
    // A command through a motor failure is finite for any finite command.
    let mut f = Failures::new();
    f.apply(&Injection::parse(101.0, 1.0, 1.0).unwrap());
    let c = f.actuate(
        &Command {
            thrust: 1e9,
            l_x: 0.0,
            l_y: 0.0,
            m_psi: -1e9,
        },
        &OutputParams::default(),
    );
    assert!(c.thrust.is_finite() && c.m_psi.is_finite(), "{c:?}");
}

/// Ticks with the roll held at `roll` [rad] (the kinematic vehicle keeps its attitude).
fn tilted(g: &mut Gcs, roll: f32, ticks: usize) {
    for _ in 0..ticks {
        g.state.eta.x = roll;
        g.tick();
    }
}

#[test]
fn a_roll_past_fd_fail_r_for_its_trigger_time_terminates_the_flight() {
    let mut g = Gcs::airborne();
    // 29 ticks (0.29 s) beyond 60 deg: not yet; back level resets the timer.
    tilted(&mut g, 1.1, 29);
    tilted(&mut g, 0.0, 1);
    tilted(&mut g, 1.1, 29);
    assert!(g.node.flight().armed());
    g.inbox.clear();
    tilted(&mut g, 1.1, 2);
    assert!(!g.node.flight().armed(), "terminated");
    let texts = common::texts(&g);
    assert!(
        texts
            .iter()
            .any(|t| t == "Attitude failure detected: flight termination"),
        "{texts:?}"
    );
    // Disarmed: the rotors are off.
    assert!(!g.tick_output().motors_on);
}

#[test]
fn fd_fail_r_0_switches_the_detector_off_and_the_limits_are_px4s() {
    let mut s = Settings::default();
    let i = smh_firmware::params::find(b"FD_FAIL_R").unwrap();
    let int32 = smh_firmware::params::MAV_PARAM_TYPE_INT32;
    assert_eq!(
        s.set(i, f32::from_bits(30), int32),
        Err(smh_firmware::params::ParamError::Inconsistent),
        "below PX4's 60 deg minimum"
    );
    assert_eq!(s.set(i, f32::from_bits(0), int32), Ok(0.0));
    let mut g = Gcs::airborne_with(s);
    tilted(&mut g, 1.4, 100);
    assert!(g.node.flight().armed(), "FD_FAIL_R = 0: no termination");
    // On the ground no tilt is a failure (a vehicle lying on its side after a landing).
    let mut g = Gcs::new();
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    tilted(&mut g, 1.4, 100);
    assert!(g.node.flight().armed());
}
