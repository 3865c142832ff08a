//! Offboard attitude (SET_ATTITUDE_TARGET) over MAVLink: what the node accepts and refuses,
//! what reaches the attitude loop, and the offboard rules it shares with position setpoints.
//! The physical effect (an attitude held on the simulated vehicle) is checked against the
//! SITL with MAVSDK (tests/python/test_px4_actions.py).

mod common;

use common::{texts, Gcs};
use smh_dialect::smh::*;
use smh_firmware::flight::FlightMode;
use smh_firmware::AttitudeDemand;

/// PX4's AUTO.LOITER custom mode (main 4, sub 3): what Hold reports.
const HOLD_MODE: u32 = (4 << 16) | (3 << 24);
/// The default thrust limit of the controller [N]: twice the hover thrust of the paper's
/// 1.2 kg vehicle.
const THRUST_MAX: f32 = 2.0 * 1.2 * 9.81;

/// The NED/FRD quaternion (w, x, y, z) of roll, pitch, yaw [rad] (ZYX).
fn quat(roll: f32, pitch: f32, yaw: f32) -> [f32; 4] {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// MAVSDK's `offboard.set_attitude`: type_mask 7 (body rates ignored), q and thrust.
fn attitude(q: [f32; 4], thrust: f32, type_mask: u8) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(type_mask),
        thrust_body: [0.0; 3],
    })
}

/// MAVSDK's `offboard.set_attitude_rate`: type_mask 128 (attitude ignored), FRD body rates
/// [rad/s] and thrust.
fn rates(frd: [f32; 3], thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: frd[0],
        body_pitch_rate: frd[1],
        body_yaw_rate: frd[2],
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(128),
        thrust_body: [0.0; 3],
    })
}

/// Ticks `ticks` times sending `m` every 50 ms; the attitude demand of the last tick.
fn stream(g: &mut Gcs, m: &MavMessage, ticks: usize) -> AttitudeDemand {
    for i in 0..ticks {
        if i % 5 == 0 {
            g.send(m);
        }
        g.tick();
    }
    let out = g.node.last_flight_output().expect("a tick");
    out.attitude.expect("an attitude demand drives")
}

#[test]
fn an_attitude_stream_starts_offboard_and_drives_the_attitude_loop_alone() {
    let mut g = Gcs::airborne();
    // Roll 10 deg right, pitch 5 deg nose up, yaw 30 deg (NED), thrust 0.5.
    let (roll, pitch, yaw) = (10f32.to_radians(), 5f32.to_radians(), 30f32.to_radians());
    let sp = attitude(quat(roll, pitch, yaw), 0.5, 7);
    g.send(&sp);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    for i in 0..100 {
        if i % 5 == 0 {
            g.send(&sp);
        }
        g.tick();
    }
    let f = g.node.last_flight_output().expect("a tick");
    assert_eq!(f.mode, FlightMode::Offboard);
    let d = f.attitude.expect("the attitude loop flies the demand");
    // Paper frame: phi = roll, theta = -pitch, psi = -yaw.
    assert!((d.phi - roll).abs() < 1e-5, "{d:?}");
    assert!((d.theta + pitch).abs() < 1e-5, "{d:?}");
    assert!((d.psi + yaw).abs() < 1e-5, "{d:?}");
    assert!((d.thrust - 0.5 * THRUST_MAX).abs() < 1e-3, "{d:?}");
    // The reference follows the vehicle (bumpless when the mode changes).
    assert_eq!(f.reference.pos, g.state.pos);
    let t = g.node.last_tick().expect("a controller tick");
    assert!(
        (t.attitude_ref.x - roll).abs() < 1e-5,
        "{:?}",
        t.attitude_ref
    );
    assert!(
        (t.command.thrust - 0.5 * THRUST_MAX).abs() < 1e-3,
        "{:?}",
        t.command
    );

    // A position setpoint takes over again.
    g.setpoint_ned(1.0, 0.0, -2.5, 0.0);
    g.tick();
    assert!(g.node.last_flight_output().unwrap().attitude.is_none());

    // The stream stopping is an offboard loss like any other (COM_OF_LOSS_T 1 s, then Hold).
    g.send(&sp);
    g.tick();
    assert!(g.node.last_flight_output().unwrap().attitude.is_some());
    g.ticks(150);
    assert_eq!(g.custom_mode(), HOLD_MODE);
    assert!(g.node.last_flight_output().unwrap().attitude.is_none());
}

#[test]
fn bad_attitude_setpoints_are_refused_counted_and_reported_and_nothing_moves() {
    let mut g = Gcs::airborne();
    let start = g.state.pos;
    let q = quat(0.1, 0.0, 0.0);
    let bad: [(&str, MavMessage); 8] = [
        (
            "NaN quaternion",
            attitude([f32::NAN, 0.0, 0.0, 0.0], 0.5, 7),
        ),
        ("zero quaternion", attitude([0.0; 4], 0.5, 7)),
        ("thrust NaN", attitude(q, f32::NAN, 7)),
        ("thrust above 1", attitude(q, 1.5, 7)),
        ("thrust below 0", attitude(q, -0.1, 7)),
        ("a body rate NaN", rates([f32::NAN, 0.0, 0.0], 0.5)),
        ("a body rate of 30 rad/s", rates([0.0, 0.0, 30.0], 0.5)),
        ("throttle ignored", attitude(q, 0.5, 7 | 64)),
    ];
    for (what, m) in bad {
        let before = g.node.stats().setpoints_rejected;
        g.inbox.clear();
        // Past the once-a-second limit of the report.
        g.ticks(101);
        g.send(&m);
        assert_eq!(g.node.stats().setpoints_rejected, before + 1, "{what}");
        let t = texts(&g);
        assert!(
            t.iter().any(|s| s.starts_with("Attitude setpoint refused")),
            "{what}: {t:?}"
        );
        // No proof of life: OFFBOARD cannot start on it.
        assert_eq!(
            g.set_mode(6, 0),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            "{what}"
        );
    }
    assert_eq!(g.custom_mode(), HOLD_MODE);
    assert_eq!(g.state.pos, start, "nothing moved");
}

#[test]
fn body_rates_integrate_the_demand_from_the_attitude_the_vehicle_has() {
    let mut g = Gcs::airborne();
    let tilt_max = smh_firmware::params::Settings::default()
        .controller
        .limits
        .tilt_max;
    // Roll right at 0.2 rad/s for 1 s, from the level vehicle: phi = 0.2 rad.
    let roll = rates([0.2, 0.0, 0.0], 0.5);
    g.send(&roll);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    let start_psi = g.state.eta.z;
    let d = stream(&mut g, &roll, 100);
    assert!((d.phi - 0.2).abs() < 0.01, "{d:?}");
    assert!(
        d.theta.abs() < 1e-4 && (d.psi - start_psi).abs() < 1e-4,
        "{d:?}"
    );
    assert!((d.thrust - 0.5 * THRUST_MAX).abs() < 1e-3);
    // The roll stops at the tilt limit.
    let d = stream(&mut g, &roll, 400);
    assert_eq!(d.phi, tilt_max, "{d:?}");
    // An angle setpoint ends the integration; rates then start from the vehicle's attitude.
    g.send(&attitude(quat(0.0, 0.0, 0.0), 0.5, 7));
    g.tick();
    assert_eq!(
        g.node.last_flight_output().unwrap().attitude.unwrap().phi,
        0.0
    );
    // Yaw right (clockwise seen from above) at 0.5 rad/s for 1 s: the paper yaw
    // (counter-clockwise) turns by -0.5 rad, its rate fed forward.
    let yaw = rates([0.0, 0.0, 0.5], 0.5);
    let level_psi = g.state.eta.z;
    let d = stream(&mut g, &yaw, 100);
    assert!(d.phi.abs() < 1e-4, "from the level vehicle: {d:?}");
    let turned = smh_firmware::control::wrap_pi(d.psi - level_psi);
    assert!((turned + 0.5).abs() < 0.02, "turned {turned}: {d:?}");
    assert!((d.psi_rate + 0.5).abs() < 1e-4, "{d:?}");
}

/// MANUAL_CONTROL as a ground station sends it: x forward, y right, r clockwise in
/// -1000..1000, z throttle 0..1000.
fn sticks(x: i16, y: i16, z: i16, r: i16) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        y,
        z,
        r,
        target: 1,
        ..Default::default()
    })
}

/// PX4's STABILIZED custom mode (main 7).
const STABILIZED_MODE: u32 = 7 << 16;

#[test]
fn stabilized_flies_the_sticks_as_angles_yaw_rate_and_thrust() {
    let mut g = Gcs::airborne();
    let lim = smh_firmware::params::Settings::default().controller.limits;
    // Without stick input: refused, as PX4 refuses a manual mode without RC.
    g.inbox.clear();
    assert_eq!(g.set_mode(7, 0), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(texts(&g)
        .iter()
        .any(|t| t == "Denied: no manual control input"));
    // Half forward, full left, mid throttle, no yaw.
    let s = sticks(500, -1000, 500, 0);
    g.send(&s);
    assert_eq!(g.set_mode(7, 0), MavResult::MAV_RESULT_ACCEPTED);
    let start_psi = g.state.eta.z;
    let d = stream(&mut g, &s, 50);
    assert_eq!(
        g.node.last_flight_output().unwrap().mode,
        FlightMode::Stabilized
    );
    // Paper frame: left is phi < 0; forward (nose down) is theta > 0.
    assert!((d.phi + lim.tilt_max).abs() < 1e-6, "{d:?}");
    assert!((d.theta - 0.5 * lim.tilt_max).abs() < 1e-6, "{d:?}");
    assert!((d.thrust - 0.5 * lim.thrust_max).abs() < 1e-3, "{d:?}");
    assert!(
        (d.psi - start_psi).abs() < 1e-6 && d.psi_rate == 0.0,
        "{d:?}"
    );
    // Full yaw right for 1 s: the heading turns clockwise at the yaw-rate limit (1 rad/s).
    g.inbox.clear();
    let d = stream(&mut g, &sticks(0, 0, 500, 1000), 100);
    let turned = smh_firmware::control::wrap_pi(d.psi - start_psi);
    assert!((turned + 1.0).abs() < 0.03, "turned {turned}: {d:?}");
    assert!((d.psi_rate + 1.0).abs() < 1e-6, "{d:?}");
    // The heartbeats of that second say STABILIZED.
    let hb = g.last_heartbeat().expect("a heartbeat in 1 s");
    assert_eq!(hb.custom_mode, STABILIZED_MODE);
    // MANUAL (main 1) is flown as STABILIZED, as PX4 flies a multicopter.
    g.send(&s);
    assert_eq!(g.set_mode(1, 0), MavResult::MAV_RESULT_ACCEPTED);
    // The sticks stop in the air: COM_RC_LOSS_T (0.5 s), then NAV_RCL_ACT (2: return).
    g.ticks(60);
    let f = g.node.last_flight_output().unwrap();
    assert_eq!(f.mode, FlightMode::Rtl, "{:?}", texts(&g));
    assert!(f.attitude.is_none());
}
