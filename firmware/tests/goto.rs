//! The go-to commands over MAVLink (DO_REPOSITION, DO_CHANGE_ALTITUDE, DO_CHANGE_SPEED,
//! DO_FLIGHTTERMINATION, the kill switch), on the test ground station's kinematic vehicle.

// MAVSDK still sends the superseded *_INT frames (5, 6): the tests use them on purpose.
#![allow(deprecated)]

mod common;

use common::{Gcs, GCS_COMP, GCS_SYS, NAN7};
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_firmware::frames::GeoOrigin;

/// PX4's AUTO.LOITER custom mode (main 4, sub 3): what Hold reports.
const HOLD_MODE: u32 = (4 << 16) | (3 << 24);

/// COMMAND_INT to the vehicle; returns the one ACK's result.
fn command_int(
    g: &mut Gcs,
    command: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    x: i32,
    y: i32,
    z: f32,
) -> MavResult {
    g.inbox.clear();
    g.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        x,
        y,
        z,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: 0,
        autocontinue: 0,
    }));
    let acks: Vec<_> = g.messages(|m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.clone()),
        _ => None,
    });
    assert_eq!(acks.len(), 1, "one ACK, got {acks:?}");
    assert_eq!(
        (acks[0].target_system, acks[0].target_component),
        (GCS_SYS, GCS_COMP)
    );
    acks[0].result
}

/// The latitude/longitude [1e-7 deg] of a point `north`, `east` metres from the origin.
fn latlon(north: f32, east: f32) -> (i32, i32) {
    GeoOrigin::default().global_from_ned(north, east)
}

fn local_ned(g: &Gcs) -> Vector3<f32> {
    smh_firmware::frames::ned_from_paper(&g.state.pos)
}

#[test]
fn reposition_flies_to_the_point_at_the_asked_speed_and_holds_there() {
    let mut g = Gcs::airborne();
    let (lat, lon) = latlon(20.0, -10.0);
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [2.0, 1.0, 0.0, f32::NAN],
        lat,
        lon,
        6.0,
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut top_speed: f32 = 0.0;
    for _ in 0..3000 {
        g.tick();
        top_speed = top_speed.max(g.state.vel.xy().norm());
    }
    let ned = local_ned(&g);
    assert!(
        (ned - Vector3::new(20.0, -10.0, -6.0)).norm() < 0.2,
        "at {ned:?}"
    );
    assert!(
        top_speed <= 2.0 + 1e-3 && top_speed > 1.9,
        "speed cap: {top_speed}"
    );
    assert_eq!(g.custom_mode(), HOLD_MODE);
}

#[test]
fn mavsdk_goto_location_amsl_with_yaw_in_radians() {
    let mut g = Gcs::airborne();
    let (lat, lon) = latlon(-8.0, 5.0);
    // MAVSDK: GLOBAL_INT, p1 NaN, p2 = 1 (change mode), p4 yaw in radians, z AMSL.
    let amsl = GeoOrigin::default().alt_mm as f32 / 1000.0 + 4.0;
    let yaw = 90f32.to_radians();
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [f32::NAN, 1.0, f32::NAN, yaw],
        lat,
        lon,
        amsl,
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(3000);
    let ned = local_ned(&g);
    assert!(
        (ned - Vector3::new(-8.0, 5.0, -4.0)).norm() < 0.2,
        "at {ned:?}"
    );
    let heading = smh_firmware::frames::ned_yaw_from_paper(g.state.eta.z);
    assert!((heading - yaw).abs() < 0.01, "heading {heading}");
}

/// A COMMAND_INT's frame, p1..p4, x, y, z, and what is wrong with it.
type Case = (MavFrame, [f32; 4], i32, i32, f32, &'static str);

#[test]
fn reposition_bad_input_is_denied_with_a_reason_and_nothing_moves() {
    let mut g = Gcs::airborne();
    let here = g.state.pos;
    let (lat, lon) = latlon(5.0, 5.0);
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    let cases: Vec<Case> = vec![
        (
            rel,
            [f32::NAN, 1.0, 0.0, f32::INFINITY],
            lat,
            lon,
            3.0,
            "yaw infinite",
        ),
        (
            rel,
            [f32::NAN, 1.0, 0.0, f32::NAN],
            lat,
            lon,
            f32::INFINITY,
            "z infinite",
        ),
        (
            rel,
            [0.01, 1.0, 0.0, f32::NAN],
            lat,
            lon,
            3.0,
            "speed too low",
        ),
        (
            rel,
            [f32::NAN, 1.0, 0.0, f32::NAN],
            950_000_000,
            lon,
            3.0,
            "latitude over 90",
        ),
        (
            rel,
            [f32::NAN, 1000.0, 0.0, f32::NAN],
            lat,
            lon,
            3.0,
            "flags out of range",
        ),
        (
            MavFrame::MAV_FRAME_LOCAL_NED,
            [f32::NAN, 1.0, 0.0, f32::NAN],
            1,
            1,
            3.0,
            "local frame",
        ),
        (
            rel,
            [f32::NAN, 1.0, 0.0, f32::NAN],
            latlon(20_000.0, 0.0).0,
            lon,
            3.0,
            "20 km away",
        ),
        (
            rel,
            [f32::NAN, 0.0, 0.0, f32::NAN],
            lat,
            lon,
            3.0,
            "no change-mode flag outside Hold",
        ),
    ];
    // Leave Hold for the last case (Takeoff is over: RTL would move, Offboard needs a setpoint;
    // Land is refused by nothing and keeps xy, so check the z drift below instead).
    for (frame, p, x, y, z, what) in cases {
        if what.starts_with("no change-mode") {
            assert_eq!(
                g.command(MavCmd::MAV_CMD_NAV_LAND, NAN7),
                MavResult::MAV_RESULT_ACCEPTED
            );
        }
        let r = command_int(&mut g, MavCmd::MAV_CMD_DO_REPOSITION, frame, p, x, y, z);
        assert_eq!(r, MavResult::MAV_RESULT_DENIED, "{what}");
        let texts = common::texts(&g);
        assert!(
            texts.iter().any(|t| t.starts_with("Denied")),
            "{what}: no reason in {texts:?}"
        );
        g.ticks(50);
        assert!(
            (g.state.pos.xy() - here.xy()).norm() < 1e-4,
            "{what}: moved to {:?}",
            g.state.pos
        );
    }
}

#[test]
fn reposition_on_the_ground_and_disarmed_is_refused() {
    let mut g = Gcs::new();
    let (lat, lon) = latlon(5.0, 5.0);
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [f32::NAN, 1.0, 0.0, f32::NAN],
        lat,
        lon,
        3.0,
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    g.ticks(100);
    assert_eq!(g.state.pos, Vector3::zeros());
}

#[test]
fn reposition_outside_the_fence_is_refused() {
    let mut g = Gcs::airborne();
    // GF_MAX_HOR_DIST 15 m.
    g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 15.0,
        target_system: 1,
        target_component: 1,
        param_id: "GF_MAX_HOR_DIST".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let (lat, lon) = latlon(30.0, 0.0);
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [f32::NAN, 1.0, 0.0, f32::NAN],
        lat,
        lon,
        3.0,
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    let (lat, lon) = latlon(10.0, 0.0);
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [f32::NAN, 1.0, 0.0, f32::NAN],
        lat,
        lon,
        3.0,
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn change_altitude_and_change_speed() {
    let mut g = Gcs::airborne();
    // DO_CHANGE_SPEED ground speed 1 m/s, then a reposition in Hold keeps flying at ... its
    // own speed (NaN: the default): the cap lasts until the next mode change only.
    let r = g.command(
        MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE,
        [7.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(1500);
    assert!((local_ned(&g).z + 7.0).abs() < 0.05, "{:?}", local_ned(&g));
    // A reposition at the default speed, slowed to 1 m/s on the way.
    let (lat, lon) = latlon(30.0, 0.0);
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [-1.0, 1.0, 0.0, f32::NAN],
        lat,
        lon,
        f32::NAN,
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(500);
    let fast = g.state.vel.xy().norm();
    assert!(fast > 1.5, "default speed: {fast}");
    let r = g.command(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(300);
    let slow = g.state.vel.xy().norm();
    assert!((slow - 1.0).abs() < 0.01, "after DO_CHANGE_SPEED: {slow}");
    assert!(
        (local_ned(&g).z + 7.0).abs() < 0.05,
        "altitude kept: {:?}",
        local_ned(&g)
    );
    // Bad speeds: refused.
    for bad in [f32::NAN, f32::INFINITY, 0.05, -5.0] {
        let r = g.command(
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1.0, bad, -1.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_DENIED, "speed {bad}");
    }
    let r = g.command(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [2.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED, "climb speed");
}

#[test]
fn kill_and_flight_termination_stop_the_motors_in_the_air_at_once() {
    let mut g = Gcs::airborne();
    let r = g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!g.tick_output().motors_on, "kill: motors still on");
    let mut g = Gcs::airborne();
    let r = g.command(
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!g.tick_output().motors_on, "termination: motors still on");
    let mut g = Gcs::airborne();
    let r = g.command(
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
        [f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(g.tick_output().motors_on);
}

/// DO_ORBIT as COMMAND_INT (MAVSDK's do_orbit: radius, speed, yaw behaviour, centre, AMSL).
/// `p`: radius, speed, yaw behaviour, turns; `at`: the centre north, east [m] and its height
/// above home.
fn orbit(g: &mut Gcs, p: [f32; 4], at: [f32; 3]) -> MavResult {
    let (lat, lon) = latlon(at[0], at[1]);
    let rel_alt = at[2];
    // MAVSDK: frame 3 (its COMMAND_INT default) with the altitude AMSL, read as PX4 does.
    let amsl = GeoOrigin::default().alt_mm as f32 / 1000.0 + rel_alt;
    command_int(
        g,
        MavCmd::MAV_CMD_DO_ORBIT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        p,
        lat,
        lon,
        amsl,
    )
}

/// PX4's POSCTL.ORBIT custom mode (main 3, sub 1).
const ORBIT_MODE: u32 = (3 << 16) | (1 << 24);

#[test]
fn orbit_flies_the_circle_clockwise_at_its_speed_smoothly_facing_the_centre() {
    let mut g = Gcs::airborne();
    assert_eq!(
        orbit(&mut g, [10.0, 2.0, 0.0, 0.0], [10.0, 0.0, 5.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(g.custom_mode(), ORBIT_MODE);
    let centre = Vector3::new(10.0, 0.0, -5.0);
    let (mut prev_vel, mut prev_acc): (Option<Vector3<f32>>, Option<Vector3<f32>>) = (None, None);
    let (mut max_dvel, mut max_dacc, mut worst_radius, mut swept) =
        (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let mut last_angle: Option<f32> = None;
    let mut top_speed: f32 = 0.0;
    for _ in 0..6000 {
        g.tick();
        let r = g.node.last_flight_output().unwrap().reference;
        if let (Some(v), Some(a)) = (prev_vel, prev_acc) {
            max_dvel = max_dvel.max((r.vel - v).norm());
            max_dacc = max_dacc.max((r.acc - a).norm());
        }
        prev_vel = Some(r.vel);
        prev_acc = Some(r.acc);
        let ned = local_ned(&g);
        let d = ned - centre;
        if d.xy().norm() > 9.0 && g.state.vel.xy().norm() > 0.5 {
            // On the circle: how far from it, and the angle swept (NED: clockwise from above
            // is atan2(east, north) increasing).
            worst_radius = worst_radius.max((d.xy().norm() - 10.0).abs());
            let a = d.y.atan2(d.x);
            if let Some(p) = last_angle {
                let mut da = a - p;
                if da > std::f32::consts::PI {
                    da -= std::f32::consts::TAU;
                } else if da < -std::f32::consts::PI {
                    da += std::f32::consts::TAU;
                }
                swept += da;
            }
            last_angle = Some(a);
            top_speed = top_speed.max(g.state.vel.xy().norm());
            // The nose points at the centre.
            let heading = smh_firmware::frames::ned_yaw_from_paper(g.state.eta.z);
            let to_centre = (-d.y).atan2(-d.x);
            let e = (heading - to_centre + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU)
                - std::f32::consts::PI;
            assert!(e.abs() < 0.02, "heading {heading} vs centre {to_centre}");
        }
    }
    println!(
        "orbit: swept {:.1} deg, off the circle {worst_radius:.4} m, speed {top_speed:.3} m/s, \
         steps per tick: velocity {max_dvel:.4} m/s, acceleration {max_dacc:.4} m/s^2",
        swept.to_degrees()
    );
    assert!(
        swept.to_degrees() > 270.0,
        "swept {} deg (clockwise positive)",
        swept.to_degrees()
    );
    assert!(worst_radius < 0.05, "off the circle by {worst_radius} m");
    assert!((top_speed - 2.0).abs() < 0.01, "speed {top_speed}");
    // C²: per 10 ms tick the velocity moves by at most MPC_ACC_HOR * dt, the acceleration by
    // at most jerk * dt (with margin).
    let lim = g.node.flight().params().shaper;
    assert!(
        max_dvel <= lim.h_acc.max(lim.v_acc) * 0.01 * 1.5,
        "velocity step {max_dvel}"
    );
    assert!(
        max_dacc <= lim.h_jerk.max(lim.v_jerk) * 0.01 * 1.5 + 0.01,
        "acceleration step {max_dacc}"
    );
    // ORBIT_EXECUTION_STATUS: radius +10 (clockwise), the centre.
    g.inbox.clear();
    g.ticks(30);
    let st: Vec<ORBIT_EXECUTION_STATUS_DATA> = g.messages(|m| match m {
        MavMessage::ORBIT_EXECUTION_STATUS(s) => Some(s.clone()),
        _ => None,
    });
    assert!(!st.is_empty(), "no ORBIT_EXECUTION_STATUS");
    let (lat, lon) = latlon(10.0, 0.0);
    assert_eq!(st[0].radius, 10.0);
    assert!((st[0].x - lat).abs() <= 2 && (st[0].y - lon).abs() <= 2);
}

#[test]
fn orbit_counter_clockwise_for_one_turn_then_holds() {
    let mut g = Gcs::airborne();
    assert_eq!(
        orbit(&mut g, [-5.0, 1.0, 3.0, 1.0], [0.0, 5.0, 3.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut left_orbit_at = None;
    for k in 0..8000 {
        g.tick();
        if g.node.flight().mode() != smh_firmware::flight::FlightMode::Orbit {
            left_orbit_at = Some(k);
            break;
        }
    }
    let k = left_orbit_at.expect("the orbit of one turn never ended");
    // Approach (about 5 s) + one turn of 2 pi 5 m at 1 m/s (31.4 s) + the ramp.
    assert!(
        (3000..5000).contains(&k),
        "left the orbit after {} s",
        k as f32 / 100.0
    );
    assert_eq!(g.custom_mode(), HOLD_MODE);
}

#[test]
fn orbit_too_tight_or_bad_is_denied_with_a_reason_and_nothing_moves() {
    let mut g = Gcs::airborne();
    let here = g.state.pos;
    let cases: [(f32, f32, f32, f32, &str); 6] = [
        (1.0, 1.9, 0.0, 0.0, "too tight"),
        (0.5, 0.2, 0.0, 0.0, "radius under 1 m"),
        (10.0, 50.0, 0.0, 0.0, "faster than MPC_XY_VEL_MAX"),
        (10.0, 1.0, 7.0, 0.0, "yaw behaviour 7"),
        (10.0, 1.0, 0.0, -1.0, "negative turns"),
        (f32::INFINITY, 1.0, 0.0, 0.0, "infinite radius"),
    ];
    for (r, v, yaw, turns, what) in cases {
        assert_eq!(
            orbit(&mut g, [r, v, yaw, turns], [5.0, 0.0, 3.0]),
            MavResult::MAV_RESULT_DENIED,
            "{what}"
        );
        let texts = common::texts(&g);
        assert!(
            texts.iter().any(|t| t.starts_with("Denied")),
            "{what}: {texts:?}"
        );
        if what == "too tight" {
            assert!(
                texts.iter().any(|t| t.contains("orbit too tight")),
                "{texts:?}"
            );
        }
        g.ticks(20);
        assert!((g.state.pos - here).norm() < 1e-4, "{what}: moved");
    }
    assert_eq!(g.custom_mode(), HOLD_MODE);
}

/// SET_POSITION_TARGET_LOCAL_NED in `frame`: a position (type_mask 0x0DF8) or a velocity
/// (0x0DC7), yaw and yaw rate ignored.
fn setpoint_in(g: &mut Gcs, frame: MavFrame, v: [f32; 3], velocity: bool) {
    let mut sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
        target_system: 1,
        target_component: 1,
        coordinate_frame: frame,
        ..Default::default()
    };
    if velocity {
        (sp.vx, sp.vy, sp.vz) = (v[0], v[1], v[2]);
        sp.type_mask = PositionTargetTypemask::from_bits_truncate(0x0DC7);
    } else {
        (sp.x, sp.y, sp.z) = (v[0], v[1], v[2]);
        sp.type_mask = PositionTargetTypemask::from_bits_truncate(0x0DF8);
    }
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp));
}

#[test]
fn offset_and_body_frame_setpoints_move_relative_to_the_vehicle_and_its_nose() {
    let mut g = Gcs::airborne();
    // Turn the nose east (a reposition in place with a yaw of 90 deg).
    let r = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [f32::NAN, 1.0, 0.0, std::f32::consts::FRAC_PI_2],
        i32::MAX,
        i32::MAX,
        f32::NAN,
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(500);
    // One setpoint must do for a while: COM_OF_LOSS_T 10 s.
    g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 10.0,
        target_system: 1,
        target_component: 1,
        param_id: "COM_OF_LOSS_T".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let start = local_ned(&g);
    // LOCAL_OFFSET_NED: 5 m north of where it is.
    setpoint_in(
        &mut g,
        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED,
        [5.0, 0.0, 0.0],
        false,
    );
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(800);
    let at = local_ned(&g);
    assert!(
        (at - start - Vector3::new(5.0, 0.0, 0.0)).norm() < 0.05,
        "offset: {at:?} from {start:?}"
    );
    // BODY_OFFSET_NED: 3 m forward, 1 m right of the nose (east): 3 m east, 1 m south.
    setpoint_in(
        &mut g,
        MavFrame::MAV_FRAME_BODY_OFFSET_NED,
        [3.0, 1.0, 0.0],
        false,
    );
    g.ticks(800);
    let at2 = local_ned(&g);
    assert!(
        (at2 - at - Vector3::new(-1.0, 3.0, 0.0)).norm() < 0.05,
        "body offset: {at2:?} from {at:?}"
    );
    // BODY_NED velocity: 1 m/s forward is 1 m/s east.
    setpoint_in(&mut g, MavFrame::MAV_FRAME_BODY_NED, [1.0, 0.0, 0.0], true);
    g.ticks(300);
    let v = smh_firmware::frames::ned_from_paper(&g.state.vel);
    assert!(
        (v - Vector3::new(0.0, 1.0, 0.0)).norm() < 0.01,
        "body velocity: {v:?}"
    );
    // Other frames are still refused.
    let before = g.node.stats().setpoints_rejected;
    setpoint_in(&mut g, MavFrame::MAV_FRAME_GLOBAL, [1.0, 0.0, 0.0], true);
    assert_eq!(g.node.stats().setpoints_rejected, before + 1);
}

/// MANUAL_CONTROL as MAVSDK's `set_manual_control_input` sends it (x, y, r over +-1000, z over
/// 0..1000).
fn sticks(g: &mut Gcs, x: i16, y: i16, z: i16, r: i16) {
    g.send(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        y,
        z,
        r,
        target: 1,
        ..Default::default()
    }));
}

/// Ticks `n` times sending the sticks every 50 ms (MAVSDK's rate is the script's; 20 Hz here).
fn fly_sticks(g: &mut Gcs, n: usize, x: i16, y: i16, z: i16, r: i16) {
    for k in 0..n {
        if k % 5 == 0 {
            sticks(g, x, y, z, r);
        }
        g.tick();
    }
}

/// PX4's POSCTL custom mode (main 3, sub 0).
const POSCTL_MODE: u32 = 3 << 16;

#[test]
fn posctl_sticks_centred_hold_pitch_flies_forward_throttle_climbs_yaw_turns() {
    let mut g = Gcs::airborne();
    sticks(&mut g, 0, 0, 500, 0);
    assert_eq!(g.set_mode(3, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), POSCTL_MODE);
    let here = local_ned(&g);
    fly_sticks(&mut g, 500, 0, 0, 500, 0);
    assert!(
        (local_ned(&g) - here).norm() < 1e-3,
        "centred sticks moved it"
    );
    // Inside the deadzone (10 %): still held.
    fly_sticks(&mut g, 300, 90, -90, 540, 90);
    assert!(
        (local_ned(&g) - here).norm() < 1e-3,
        "deadzone sticks moved it"
    );
    // Full pitch forward, the nose north: north at MPC_XY_VEL_MAX (2 m/s).
    fly_sticks(&mut g, 400, 1000, 0, 500, 0);
    let v = smh_firmware::frames::ned_from_paper(&g.state.vel);
    assert!(
        (v - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-3,
        "full forward: {v:?}"
    );
    // Half right roll: (0.4 d + 0.6 d^3) of 2 m/s east, d = (0.5 - 0.1) / 0.9.
    fly_sticks(&mut g, 800, 0, 500, 500, 0);
    let v = smh_firmware::frames::ned_from_paper(&g.state.vel);
    let d: f32 = (0.5 - 0.1) / 0.9;
    let expect = 2.0 * (0.4 * d + 0.6 * d * d * d);
    // (The nose is 0.25 deg off north after the climb: a few mm/s of the demand go north.)
    assert!(
        v.x.abs() < 0.01 && (v.y - expect).abs() < 1e-3,
        "half right: {v:?}, {expect}"
    );
    // Throttle up: climb at MPC_Z_VEL_MAX_UP.
    fly_sticks(&mut g, 600, 0, 0, 1000, 0);
    let v = smh_firmware::frames::ned_from_paper(&g.state.vel);
    let up = g.node.flight().params().shaper.up_vel;
    assert!(
        (v.z + up).abs() < 1e-3 && v.xy().norm() < 0.02,
        "throttle up: {v:?}"
    );
    // Yaw stick right: clockwise, the NED heading grows.
    fly_sticks(&mut g, 100, 0, 0, 500, 0);
    let h0 = smh_firmware::frames::ned_yaw_from_paper(g.state.eta.z);
    fly_sticks(&mut g, 100, 0, 0, 500, 1000);
    let h1 = smh_firmware::frames::ned_yaw_from_paper(g.state.eta.z);
    assert!(h1 > h0 + 0.3, "yaw right: {h0} -> {h1}");
    // Centred again: brakes and holds where it stopped.
    fly_sticks(&mut g, 300, 0, 0, 500, 0);
    let stop = local_ned(&g);
    fly_sticks(&mut g, 300, 0, 0, 500, 0);
    assert!((local_ned(&g) - stop).norm() < 1e-3, "held after braking");
}

#[test]
fn stick_loss_in_posctl_trips_nav_rcl_act_and_bad_sticks_are_refused() {
    let mut g = Gcs::airborne();
    sticks(&mut g, 0, 0, 500, 0);
    assert_eq!(g.set_mode(3, 0), MavResult::MAV_RESULT_ACCEPTED);
    let before = g.node.stats().setpoints_rejected;
    g.inbox.clear();
    sticks(&mut g, 1001, 0, 500, 0);
    sticks(&mut g, 0, 0, -1, 0);
    assert_eq!(g.node.stats().setpoints_rejected, before + 2);
    let texts = common::texts(&g);
    assert_eq!(
        texts,
        vec!["Manual control refused: axis out of range".to_string()]
    );
    // Another system's sticks are not ours.
    g.send(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 1000,
        target: 7,
        ..Default::default()
    }));
    // No sticks for COM_RC_LOSS_T (0.5 s): NAV_RCL_ACT (2, return).
    g.inbox.clear();
    g.ticks(60);
    let texts = common::texts(&g);
    assert!(
        texts.iter().any(|t| t == "Failsafe: manual control lost"),
        "{texts:?}"
    );
    assert_eq!(
        g.node.flight().mode(),
        smh_firmware::flight::FlightMode::Rtl
    );
}

/// FOLLOW_TARGET as MAVSDK's follow_me sends it: position and velocity (capabilities 1 | 2).
fn follow_target(g: &mut Gcs, ned: Vector3<f32>, vel_ned: Vector3<f32>) {
    let (lat, lon) = latlon(ned.x, ned.y);
    let alt = GeoOrigin::default().alt_mm as f32 / 1000.0 - ned.z;
    g.send(&MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA {
        lat,
        lon,
        alt,
        vel: [vel_ned.x, vel_ned.y, vel_ned.z],
        est_capabilities: 3,
        ..Default::default()
    }));
}

#[test]
fn follow_me_keeps_station_behind_a_target_moving_at_1_m_s() {
    let mut g = Gcs::airborne();
    // AUTO.FOLLOW_TARGET (4, 8), then a target walking north at 1 m/s from 10 m north-east.
    assert_eq!(g.set_mode(4, 8), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), (4 << 16) | (8 << 24));
    let vel = Vector3::new(1.0, 0.0, 0.0);
    let mut worst_late: f32 = 0.0;
    for k in 0..4000 {
        let t = k as f32 * 0.01;
        let target = Vector3::new(10.0 + t, 10.0, 0.0);
        if k % 100 == 0 {
            // MAVSDK sends at 1 Hz.
            follow_target(&mut g, target, vel);
        }
        g.tick();
        // Station: FLW_TGT_DST 8 m behind (south of) the target, FLW_TGT_HT 8 m up.
        let station = target + Vector3::new(-8.0, 0.0, -8.0);
        if k >= 2500 {
            worst_late = worst_late.max((local_ned(&g) - station).norm());
        }
    }
    println!("follow me: worst distance from the station over the last 15 s {worst_late:.3} m");
    assert!(worst_late < 2.0, "{worst_late} m from the station");
    // The nose points at the target (north).
    let heading = smh_firmware::frames::ned_yaw_from_paper(g.state.eta.z);
    assert!(heading.abs() < 0.05, "heading {heading}");
    // The target is lost (nothing for 2.5 s): brakes and holds.
    g.ticks(800);
    let here = local_ned(&g);
    g.ticks(300);
    assert!(
        (local_ned(&g) - here).norm() < 0.01,
        "held after losing the target"
    );
    // Bad targets are refused and counted.
    let before = g.node.stats().setpoints_rejected;
    follow_target(&mut g, Vector3::new(0.0, 0.0, f32::NAN), vel);
    g.send(&MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA {
        lat: 950_000_000,
        est_capabilities: 3,
        ..Default::default()
    }));
    // Latitude/longitude 0/0: 5,000 km away.
    g.send(&MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA {
        est_capabilities: 3,
        ..Default::default()
    }));
    follow_target(
        &mut g,
        Vector3::zeros(),
        Vector3::new(f32::INFINITY, 0.0, 0.0),
    );
    assert_eq!(g.node.stats().setpoints_rejected, before + 4);
}

#[test]
fn follow_me_needs_the_air_and_its_parameters_exist() {
    let mut g = Gcs::new();
    assert_eq!(g.set_mode(4, 8), MavResult::MAV_RESULT_DENIED);
    for name in [
        "FLW_TGT_HT",
        "FLW_TGT_DST",
        "FLW_TGT_FA",
        "FLW_TGT_RS",
        "FLW_TGT_ALT_M",
        "FLW_TGT_MAX_VEL",
        "COM_RC_LOSS_T",
        "NAV_RCL_ACT",
    ] {
        assert!(
            smh_firmware::params::find(name.as_bytes()).is_some(),
            "{name}"
        );
    }
}

#[test]
fn global_int_setpoints_fly_to_latitude_longitude_at_amsl_or_relative_altitude() {
    let mut g = Gcs::airborne();
    let send = |g: &mut Gcs, frame: MavFrame, north: f32, east: f32, alt: f32| {
        let (lat_int, lon_int) = latlon(north, east);
        g.send(&MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
            SET_POSITION_TARGET_GLOBAL_INT_DATA {
                lat_int,
                lon_int,
                alt,
                yaw: 0.0,
                // MAVSDK set_position_global: position and yaw.
                type_mask: PositionTargetTypemask::from_bits_truncate(0x09F8),
                target_system: 1,
                target_component: 1,
                coordinate_frame: frame,
                ..Default::default()
            },
        ));
    };
    send(
        &mut g,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        6.0,
        -4.0,
        5.0,
    );
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    for k in 0..1000 {
        if k % 10 == 0 {
            send(
                &mut g,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                6.0,
                -4.0,
                5.0,
            );
        }
        g.tick();
    }
    let at = local_ned(&g);
    assert!(
        (at - Vector3::new(6.0, -4.0, -5.0)).norm() < 0.05,
        "relative: {at:?}"
    );
    let amsl = GeoOrigin::default().alt_mm as f32 / 1000.0 + 3.0;
    for k in 0..1000 {
        if k % 10 == 0 {
            send(&mut g, MavFrame::MAV_FRAME_GLOBAL_INT, 0.0, 0.0, amsl);
        }
        g.tick();
    }
    let at = local_ned(&g);
    assert!(
        (at - Vector3::new(0.0, 0.0, -3.0)).norm() < 0.05,
        "AMSL: {at:?}"
    );
    // Latitude over 90 deg, a NaN altitude, a local frame: refused.
    let before = g.node.stats().setpoints_rejected;
    let mut bad = SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: 950_000_000,
        type_mask: PositionTargetTypemask::from_bits_truncate(0x09F8),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        ..Default::default()
    };
    g.send(&MavMessage::SET_POSITION_TARGET_GLOBAL_INT(bad.clone()));
    bad.lat_int = 0;
    bad.alt = f32::NAN;
    g.send(&MavMessage::SET_POSITION_TARGET_GLOBAL_INT(bad.clone()));
    bad.alt = 0.0;
    bad.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    g.send(&MavMessage::SET_POSITION_TARGET_GLOBAL_INT(bad));
    assert_eq!(g.node.stats().setpoints_rejected, before + 3);
}

/// PX4's ALTCTL custom mode (main 2, sub 0).
const ALTCTL_MODE: u32 = 2 << 16;

#[test]
fn altctl_sticks_tilt_the_vehicle_throttle_climbs_and_mid_throttle_holds_the_height() {
    let mut g = Gcs::airborne();
    let refused = g.set_mode(2, 0);
    assert_eq!(
        refused,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "no sticks yet"
    );
    sticks(&mut g, 0, 0, 500, 0);
    assert_eq!(g.set_mode(2, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), ALTCTL_MODE);
    let reference = |g: &Gcs| g.node.last_flight_output().unwrap().reference;
    // Centred: no acceleration, the height held.
    let z0 = reference(&g).pos.z;
    fly_sticks(&mut g, 200, 0, 0, 500, 0);
    let r = reference(&g);
    assert_eq!((r.acc.x, r.acc.y), (0.0, 0.0));
    assert!((r.pos.z - z0).abs() < 1e-4, "held: {z0} -> {}", r.pos.z);
    // Full pitch forward, the nose north: the acceleration a full tilt gives, g tan(tilt_max),
    // north (paper x), flown on the measured state.
    fly_sticks(&mut g, 50, 1000, 0, 500, 0);
    let tilt = g.node.settings().controller.limits.tilt_max;
    let r = reference(&g);
    assert!(
        (r.acc.x - 9.80665 * tilt.tan()).abs() < 0.05 && r.acc.y.abs() < 0.05,
        "{:?}",
        r.acc
    );
    assert_eq!((r.pos.x, r.pos.y), (g.state.pos.x, g.state.pos.y));
    // Half right roll: west is paper +y, so right (east) is -y.
    fly_sticks(&mut g, 50, 0, 500, 500, 0);
    let r = reference(&g);
    assert!(r.acc.y < -1.0 && r.acc.x.abs() < 0.05, "{:?}", r.acc);
    // Throttle up: climbs at MPC_Z_VEL_MAX_UP.
    fly_sticks(&mut g, 300, 0, 0, 1000, 0);
    let up = g.node.flight().params().shaper.up_vel;
    assert!(
        (reference(&g).vel.z - up).abs() < 1e-3,
        "{:?}",
        reference(&g).vel
    );
    // Sticks lost: NAV_RCL_ACT (return).
    g.ticks(60);
    assert_eq!(
        g.node.flight().mode(),
        smh_firmware::flight::FlightMode::Rtl
    );
}

#[test]
fn acro_sticks_are_body_rates_integrated_within_the_tilt_limit() {
    let mut g = Gcs::airborne();
    sticks(&mut g, 0, 0, 500, 0);
    assert_eq!(g.set_mode(5, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), 5 << 16);
    let demand = |g: &Gcs| g.node.last_flight_output().unwrap().attitude.unwrap();
    // Centred: the attitude the vehicle had, held; mid throttle is half the thrust.
    fly_sticks(&mut g, 50, 0, 0, 500, 0);
    let d = demand(&g);
    assert!(d.phi.abs() < 1e-6 && d.theta.abs() < 1e-6, "{d:?}");
    let thrust_max = g.node.settings().controller.limits.thrust_max;
    assert!((d.thrust - 0.5 * thrust_max).abs() < 1e-4, "{d:?}");
    // Full right roll for 0.1 s: 100 deg/s -> 10 deg (roll right is phi > 0 in the paper's
    // frame, as in NED).
    fly_sticks(&mut g, 10, 0, 1000, 500, 0);
    let phi = demand(&g).phi.to_degrees();
    assert!((phi - 10.0).abs() < 1.1, "{phi} deg");
    // Centred again: the roll stays where the rate left it.
    fly_sticks(&mut g, 50, 0, 0, 500, 0);
    assert!((demand(&g).phi.to_degrees() - phi).abs() < 1e-3);
    // Held at the tilt limit however long the stick stays.
    fly_sticks(&mut g, 200, 0, 1000, 500, 0);
    let tilt = g.node.settings().controller.limits.tilt_max;
    assert!((demand(&g).phi - tilt).abs() < 1e-5, "{:?}", demand(&g));
    // Sticks lost: NAV_RCL_ACT.
    g.ticks(60);
    assert_eq!(
        g.node.flight().mode(),
        smh_firmware::flight::FlightMode::Rtl
    );
}
