//! The MAVLink node driven through bytes in / bytes out with a test clock: every command path,
//! every mode transition, offboard entry and loss, parameters, message intervals, requests.

mod common;

use common::*;
use smh_dialect::smh::*;
use smh_dialect::MessageData;
use smh_firmware::link::Encoder;
use smh_firmware::params::Settings;

fn arm(g: &mut Gcs) {
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

fn take_off(g: &mut Gcs) {
    arm(g);
    assert_eq!(
        g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..1500 {
        g.tick();
        if g.node.last_flight_output().unwrap().mode == smh_firmware::flight::FlightMode::Hold {
            break;
        }
    }
    assert_eq!(g.custom_mode(), MODE_HOLD, "takeoff should end in HOLD");
}

fn local_z(g: &mut Gcs) -> f32 {
    g.inbox.clear();
    g.ticks(3);
    g.messages(|m| match m {
        MavMessage::LOCAL_POSITION_NED(p) => Some(p.z),
        _ => None,
    })
    .pop()
    .expect("LOCAL_POSITION_NED streamed")
}

#[test]
fn boots_disarmed_in_hold_with_a_px4_heartbeat_from_component_1() {
    let mut g = Gcs::new();
    let h = g.next_heartbeat();
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.mavtype, MavType::MAV_TYPE_HELICOPTER);
    assert_eq!(h.base_mode, MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
    assert_eq!(h.custom_mode, MODE_HOLD);
    assert_eq!(h.system_status, MavState::MAV_STATE_STANDBY);
    assert_eq!(h.mavlink_version, 3);
    let (hdr, _) = g
        .inbox
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        .unwrap();
    assert_eq!((hdr.system_id, hdr.component_id), (1, 1));
}

#[test]
fn heartbeat_is_1_hz_and_local_position_50_hz_by_default() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.ticks(1000);
    let hb = g
        .messages(|m| matches!(m, MavMessage::HEARTBEAT(_)).then_some(()))
        .len();
    let lp = g
        .messages(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_)).then_some(()))
        .len();
    let att = g
        .messages(|m| matches!(m, MavMessage::ATTITUDE(_)).then_some(()))
        .len();
    assert!((10..=11).contains(&hb), "{hb} heartbeats in 10 s");
    assert!((499..=501).contains(&lp), "{lp} LOCAL_POSITION_NED in 10 s");
    assert!((499..=501).contains(&att), "{att} ATTITUDE in 10 s");
    for name in [
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        "GLOBAL_POSITION_INT",
        "SMH_ACTUATORS",
        "SMH_CONTROLLER",
        "POSITION_TARGET_LOCAL_NED",
    ] {
        assert!(
            g.inbox
                .iter()
                .any(|(_, m)| format!("{m:?}").starts_with(name)),
            "no {name}"
        );
    }
}

#[test]
fn arming_is_idempotent_visible_and_refused_for_bad_parameters() {
    let mut g = Gcs::new();
    arm(&mut g);
    assert!(g.armed());
    assert_eq!(g.next_heartbeat().system_status, MavState::MAV_STATE_ACTIVE);
    arm(&mut g); // a retry: accepted again
    let p = |a: f32| {
        [
            a,
            f32::NAN,
            f32::NAN,
            f32::NAN,
            f32::NAN,
            f32::NAN,
            f32::NAN,
        ]
    };
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(f32::NAN)),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(2.0)),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(f32::INFINITY)),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(!g.armed());
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn takeoff_climbs_to_mis_takeoff_alt_then_holds_and_in_air_disarm_needs_force() {
    let mut g = Gcs::new();
    assert_ne!(
        g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7),
        MavResult::MAV_RESULT_ACCEPTED,
        "takeoff disarmed"
    );
    arm(&mut g);
    assert_eq!(
        g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(g.custom_mode(), MODE_TAKEOFF);
    take_off(&mut g);
    let z = local_z(&mut g);
    assert!((z + 2.5).abs() < 0.05, "NED z {z} after takeoff");
    let landed = g.messages(|m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    g.ticks(50);
    let landed2 = g.messages(|m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    assert!(landed
        .iter()
        .chain(&landed2)
        .any(|l| *l == MavLandedState::MAV_LANDED_STATE_IN_AIR));
    let disarm = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, disarm),
        MavResult::MAV_RESULT_DENIED
    );
    assert!(g.armed());
    let forced = [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, forced),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(!g.armed());
}

#[test]
fn offboard_needs_a_recent_setpoint_then_flies_it_and_falls_back_to_hold_on_loss() {
    let mut g = Gcs::new();
    take_off(&mut g);
    let r = g.set_mode(OFFBOARD.0, OFFBOARD.1);
    assert!(
        matches!(
            r,
            MavResult::MAV_RESULT_DENIED | MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        ),
        "{r:?}"
    );
    assert_eq!(g.custom_mode(), MODE_HOLD);
    // One setpoint is enough (MAVSDK starts a few ms after the first one).
    g.setpoint_ned(1.0, 2.0, -3.0, 0.5);
    assert_eq!(
        g.set_mode(OFFBOARD.0, OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Keep streaming at 20 Hz (a gap of COM_OF_LOSS_T would end OFFBOARD).
    for _ in 0..400 {
        g.setpoint_ned(1.0, 2.0, -3.0, 0.5);
        g.ticks(5);
    }
    let h = g.last_heartbeat().unwrap();
    assert_eq!(h.custom_mode, MODE_OFFBOARD);
    assert!(
        h.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        "p1's armed bit is neither an arm nor a disarm request"
    );
    g.inbox.clear();
    g.ticks(2);
    let p = g.messages(|m| match m {
        MavMessage::LOCAL_POSITION_NED(p) => Some((p.x, p.y, p.z)),
        _ => None,
    });
    let (x, y, z) = *p.last().unwrap();
    assert!(
        (x - 1.0).abs() < 0.05 && (y - 2.0).abs() < 0.05 && (z + 3.0).abs() < 0.05,
        "{p:?}"
    );
    let yaw = g.messages(|m| match m {
        MavMessage::ATTITUDE(a) => Some(a.yaw),
        _ => None,
    });
    assert!((yaw.last().unwrap() - 0.5).abs() < 0.02, "yaw {yaw:?}");
    // Stop the stream: after COM_OF_LOSS_T (1 s) it leaves OFFBOARD for HOLD, still armed.
    g.inbox.clear();
    g.ticks(90);
    assert_eq!(
        g.last_heartbeat()
            .map(|h| h.custom_mode)
            .unwrap_or(MODE_OFFBOARD),
        MODE_OFFBOARD
    );
    g.ticks(30);
    let texts = g.messages(|m| match m {
        MavMessage::STATUSTEXT(t) => Some(String::from_utf8_lossy(&t.text[..]).to_string()),
        _ => None,
    });
    assert!(texts.iter().any(|t| t.contains("offboard")), "{texts:?}");
    assert_eq!(g.custom_mode(), MODE_HOLD);
    assert!(g.armed());
    let z = local_z(&mut g);
    assert!((z + 3.0).abs() < 0.3, "altitude held: {z}");
    // No automatic return to OFFBOARD when setpoints resume.
    g.setpoint_ned(0.0, 0.0, -3.0, 0.0);
    g.ticks(20);
    assert_eq!(g.custom_mode(), MODE_HOLD);
}

#[test]
fn offboard_loss_can_land_instead() {
    let mut s = Settings::default();
    s.flight.offboard_loss_action = smh_firmware::flight::OffboardLossAction::Land;
    let mut g = Gcs::with(s);
    take_off(&mut g);
    g.setpoint_ned(0.0, 0.0, -2.5, 0.0);
    assert_eq!(
        g.set_mode(OFFBOARD.0, OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    g.ticks(150);
    assert_eq!(g.custom_mode(), MODE_LAND);
}

#[test]
fn do_set_mode_refuses_what_it_cannot_do_and_keeps_the_mode() {
    let mut g = Gcs::new();
    let cases = [
        ([0.0, 4.0, 3.0], "p1 without CUSTOM_MODE_ENABLED"),
        ([1.0, 4.0, 4.0], "MISSION without a mission"),
        ([1.0, f32::NAN, 0.0], "NaN main mode"),
        ([f32::INFINITY, 4.0, 3.0], "Inf base mode"),
        ([1.0, 4.5, 3.0], "fractional mode"),
    ];
    for (p, what) in cases {
        let r = g.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [p[0], p[1], p[2], f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        );
        assert_eq!(r, MavResult::MAV_RESULT_DENIED, "{what}");
        assert_eq!(g.custom_mode(), MODE_HOLD, "{what}");
    }
    // STABILIZED, MANUAL and ALTCTL without stick input: not now (TEMPORARILY_REJECTED).
    for (main, what) in [
        (7.0, "STABILIZED"),
        (1.0, "MANUAL"),
        (2.0, "ALTCTL"),
        (5.0, "ACRO"),
    ] {
        let r = g.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, main, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        );
        assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED, "{what}");
        assert_eq!(g.custom_mode(), MODE_HOLD, "{what}");
    }
    // POSCTL is accepted and holds position (no sticks); HOLD again is fine.
    assert_eq!(g.set_mode(3, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), 0x0003_0000);
    assert_eq!(g.set_mode(HOLD.0, HOLD.1), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.set_mode(HOLD.0, HOLD.1), MavResult::MAV_RESULT_ACCEPTED);
    assert!(!g.armed(), "p1 = 129 must not arm");
}

#[test]
fn land_descends_detects_the_ground_and_auto_disarms() {
    let mut g = Gcs::new();
    take_off(&mut g);
    assert_eq!(
        g.command(MavCmd::MAV_CMD_NAV_LAND, NAN7),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(g.custom_mode(), MODE_LAND);
    let mut disarmed_at = None;
    for k in 0..2000 {
        g.tick();
        if !g.node.last_flight_output().unwrap().armed {
            disarmed_at = Some(k);
            break;
        }
    }
    assert!(disarmed_at.is_some(), "never auto-disarmed");
    let z = local_z(&mut g);
    assert!(z.abs() < 0.3, "on the ground: {z}");
    assert!(!g.armed());
}

#[test]
fn rtl_climbs_above_home_returns_and_lands() {
    let mut g = Gcs::new();
    take_off(&mut g);
    g.setpoint_ned(6.0, -4.0, -2.5, 0.0);
    assert_eq!(
        g.set_mode(OFFBOARD.0, OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..300 {
        g.setpoint_ned(6.0, -4.0, -2.5, 0.0);
        g.ticks(5);
    }
    assert_eq!(
        g.command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, NAN7),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(g.custom_mode(), MODE_RTL);
    let mut min_z = 0.0f32;
    let mut landed = false;
    for _ in 0..6000 {
        g.tick();
        min_z = min_z.min(-g.state.pos.z);
        if !g.node.last_flight_output().unwrap().armed {
            landed = true;
            break;
        }
    }
    assert!(landed, "RTL never landed");
    assert!(
        min_z < -9.9,
        "RTL climbs to RTL_RETURN_ALT (10 m): reached NED z {min_z}"
    );
    assert!(
        g.state.pos.x.abs() < 0.1 && g.state.pos.y.abs() < 0.1,
        "landed at home: {:?}",
        g.state.pos
    );
}

#[test]
fn unknown_and_unsupported_commands_get_unsupported_and_other_targets_get_nothing() {
    let mut g = Gcs::new();
    assert_eq!(
        g.command(MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, NAN7),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_DO_SET_SERVO, NAN7),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    // A command id no dialect defines: built by hand, acked UNSUPPORTED with that id.
    let mut payload = [0u8; 33];
    payload[28..30].copy_from_slice(&12345u16.to_le_bytes());
    payload[30] = 1;
    payload[31] = 1;
    let mut enc = Encoder::new(GCS_SYS, GCS_COMP);
    let mut frame = [0u8; 300];
    let n = enc
        .encode_payload(
            COMMAND_LONG_DATA::ID,
            COMMAND_LONG_DATA::EXTRA_CRC,
            &payload,
            &mut frame,
        )
        .unwrap();
    g.inbox.clear();
    g.node.receive_datagram(0, &frame[..n], g.now_us);
    let mut buf = [0u8; 1500];
    let n = g.node.transmit(&mut buf);
    // COMMAND_ACK: id 77, command at payload offset 0, result at 2.
    let f = &buf[..n];
    assert_eq!(f[0], 0xFD);
    assert_eq!(u32::from_le_bytes([f[7], f[8], f[9], 0]), 77);
    assert_eq!(u16::from_le_bytes([f[10], f[11]]), 12345);
    assert_eq!(f[12], 3, "UNSUPPORTED");
    // Addressed to another system or component: ignored, no ack.
    g.inbox.clear();
    g.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        target_system: 7,
        target_component: 1,
        ..Default::default()
    }));
    g.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        target_system: 1,
        target_component: 100,
        ..Default::default()
    }));
    assert!(!g
        .inbox
        .iter()
        .any(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(_))));
    assert!(!g.armed());
    // Broadcast target (0, 0) is for us.
    assert_eq!(
        g.command_to(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0,
            0
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn command_int_is_handled_like_command_long() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    }));
    let acks = g.messages(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    });
    assert_eq!(acks, vec![MavResult::MAV_RESULT_ACCEPTED]);
    assert!(g.armed());
}

fn count_of(g: &Gcs, name: &str) -> usize {
    g.inbox
        .iter()
        .filter(|(_, m)| format!("{m:?}").starts_with(name))
        .count()
}

#[test]
#[allow(deprecated)] // GET_MESSAGE_INTERVAL: superseded, still sent by older GCSs
fn set_message_interval_changes_stops_and_restores_a_stream() {
    let mut g = Gcs::new();
    let set = |g: &mut Gcs, id: f32, us: f32| {
        g.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id, us, f32::NAN, f32::NAN, f32::NAN, f32::NAN, 0.0],
        )
    };
    assert_eq!(set(&mut g, 30.0, 200_000.0), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    g.ticks(200);
    assert!(
        (9..=11).contains(&count_of(&g, "ATTITUDE")),
        "5 Hz over 2 s: {}",
        count_of(&g, "ATTITUDE")
    );
    assert_eq!(set(&mut g, 30.0, -1.0), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    g.ticks(100);
    assert_eq!(count_of(&g, "ATTITUDE"), 0);
    assert_eq!(set(&mut g, 30.0, 0.0), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    g.ticks(100);
    assert!((49..=51).contains(&count_of(&g, "ATTITUDE")));
    assert_eq!(
        set(&mut g, 245.0, 1_000_000.0),
        MavResult::MAV_RESULT_ACCEPTED,
        "MAVSDK's EXTENDED_SYS_STATE request"
    );
    for bad in [f32::NAN, f32::INFINITY, -5.0, 1e9] {
        assert_eq!(
            set(&mut g, 30.0, bad),
            MavResult::MAV_RESULT_DENIED,
            "interval {bad}"
        );
    }
    assert_eq!(set(&mut g, f32::NAN, 1000.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(
        set(&mut g, 9999.0, 1000.0),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        set(&mut g, 0.0, -1.0),
        MavResult::MAV_RESULT_DENIED,
        "HEARTBEAT cannot be switched off"
    );
    g.inbox.clear();
    g.ticks(100);
    assert!(count_of(&g, "HEARTBEAT") >= 1);
    // GET_MESSAGE_INTERVAL answers MESSAGE_INTERVAL.
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
            [32.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mi = g.messages(|m| match m {
        MavMessage::MESSAGE_INTERVAL(i) => Some((i.message_id, i.interval_us)),
        _ => None,
    });
    assert_eq!(mi, vec![(32, 20_000)]);
}

#[test]
fn request_message_sends_the_message_once_after_the_ack() {
    let mut g = Gcs::new();
    let req = |g: &mut Gcs, id: f32| {
        g.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    assert_eq!(req(&mut g, 148.0), MavResult::MAV_RESULT_ACCEPTED);
    let av = g.messages(|m| match m {
        MavMessage::AUTOPILOT_VERSION(a) => Some(a.capabilities),
        _ => None,
    });
    assert_eq!(av.len(), 1);
    assert!(av[0].contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE));
    assert!(av[0].contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2));
    assert_eq!(req(&mut g, 242.0), MavResult::MAV_RESULT_ACCEPTED);
    let home = g.messages(|m| match m {
        MavMessage::HOME_POSITION(h) => Some((h.latitude, h.longitude)),
        _ => None,
    });
    assert_eq!(home, vec![(473_977_420, 85_455_940)]);
    assert_eq!(req(&mut g, 30.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(count_of(&g, "ATTITUDE"), 1);
    assert_eq!(req(&mut g, 9999.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(req(&mut g, f32::NAN), MavResult::MAV_RESULT_DENIED);
}

fn param_values(g: &Gcs) -> Vec<PARAM_VALUE_DATA> {
    g.messages(|m| match m {
        MavMessage::PARAM_VALUE(p) => Some(p.clone()),
        _ => None,
    })
}

fn name_of(p: &PARAM_VALUE_DATA) -> String {
    String::from_utf8_lossy(&p.param_id[..])
        .trim_end_matches('\0')
        .to_string()
}

fn id16(name: &str) -> [u8; 16] {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id
}

#[test]
fn parameter_list_is_complete_and_consistent_and_reads_by_index_and_name() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    g.ticks(30);
    let list = param_values(&g);
    let n = list.len();
    assert!(n > 40, "{n} parameters");
    let mut seen = vec![false; n];
    for p in &list {
        assert_eq!(p.param_count as usize, n);
        assert!(
            !seen[p.param_index as usize],
            "index {} twice",
            p.param_index
        );
        seen[p.param_index as usize] = true;
    }
    let mut names: Vec<String> = list.iter().map(name_of).collect();
    for needed in [
        "MIS_TAKEOFF_ALT",
        "RTL_RETURN_ALT",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "COM_DISARM_LAND",
        "COM_DISARM_PRFLT",
        "SMH_KP_X",
        "SMH_KD_YAW",
        "SMH_KI_Z",
        "SMH_ROBUST",
        "SMH_DECOUPLING",
        "SMH_YAW_MODE",
        "SMH_L_MAX",
        "SMH_THR_MAX",
        "SMH_TILT_MAX",
        "MPC_XY_VEL_MAX",
        "SMH_RATE_LPOS",
    ] {
        assert!(names.contains(&needed.to_string()), "missing {needed}");
    }
    names.sort();
    names.dedup();
    assert_eq!(names.len(), n, "names unique");
    // By index and by name (index -1) agree.
    let by = |g: &mut Gcs, index: i16, name: &str| {
        g.inbox.clear();
        g.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: id16(name).into(),
        }));
        param_values(g)
    };
    let a = by(&mut g, 5, "");
    let b = by(&mut g, -1, &name_of(&a[0]));
    assert_eq!(a, b);
    // MIS_TAKEOFF_ALT is a REAL32 2.5; COM_OBL_RC_ACT an INT32 5 copied bytewise.
    let t = by(&mut g, -1, "MIS_TAKEOFF_ALT");
    assert_eq!(
        (t[0].param_value, t[0].param_type),
        (2.5, MavParamType::MAV_PARAM_TYPE_REAL32)
    );
    let c = by(&mut g, -1, "COM_OBL_RC_ACT");
    assert_eq!(
        (c[0].param_value.to_bits(), c[0].param_type),
        (5, MavParamType::MAV_PARAM_TYPE_INT32)
    );
    // Unknown name: PARAM_ERROR, never another parameter.
    let u = by(&mut g, -1, "NO_SUCH_PARAM");
    assert!(u.is_empty());
    assert_eq!(count_of(&g, "PARAM_ERROR"), 1);
    let u = by(&mut g, 9999, "");
    assert!(u.is_empty());
}

#[test]
fn parameter_set_echoes_the_new_value_and_refuses_bad_ones() {
    let mut g = Gcs::new();
    let set = |g: &mut Gcs, name: &str, value: f32, t: MavParamType| {
        g.inbox.clear();
        g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: id16(name).into(),
            param_type: t,
        }));
        (param_values(g), count_of(g, "PARAM_ERROR"))
    };
    let (v, e) = set(
        &mut g,
        "MIS_TAKEOFF_ALT",
        4.0,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    assert_eq!((v.len(), e), (1, 0));
    assert_eq!(
        (name_of(&v[0]), v[0].param_value, v[0].param_type),
        (
            "MIS_TAKEOFF_ALT".into(),
            4.0,
            MavParamType::MAV_PARAM_TYPE_REAL32
        )
    );
    assert_eq!(g.node.settings().flight.takeoff_alt_m, 4.0);
    let (v, e) = set(
        &mut g,
        "COM_OBL_RC_ACT",
        f32::from_bits(4),
        MavParamType::MAV_PARAM_TYPE_INT32,
    );
    assert_eq!((v[0].param_value.to_bits(), e), (4, 0));
    for (name, value, t) in [
        (
            "MIS_TAKEOFF_ALT",
            f32::NAN,
            MavParamType::MAV_PARAM_TYPE_REAL32,
        ),
        (
            "MIS_TAKEOFF_ALT",
            f32::INFINITY,
            MavParamType::MAV_PARAM_TYPE_REAL32,
        ),
        ("MIS_TAKEOFF_ALT", -1.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        ("MIS_TAKEOFF_ALT", 4.0, MavParamType::MAV_PARAM_TYPE_INT32),
        (
            "COM_OBL_RC_ACT",
            f32::from_bits(2),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ),
        ("SMH_KP_X", 0.0, MavParamType::MAV_PARAM_TYPE_REAL32),
    ] {
        let (v, e) = set(&mut g, name, value, t);
        assert_eq!(e, 1, "{name} = {value}: PARAM_ERROR");
        assert_eq!(v.len(), 1, "{name}: the unchanged value is echoed");
        assert!(v[0].param_value.is_finite());
    }
    assert_eq!(g.node.settings().flight.takeoff_alt_m, 4.0);
    let (v, e) = set(
        &mut g,
        "NO_SUCH_PARAM",
        1.0,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    assert_eq!((v.len(), e), (0, 1));
    // The new takeoff altitude is flown.
    take_off(&mut g);
    let z = local_z(&mut g);
    assert!((z + 4.0).abs() < 0.05, "{z}");
}

#[test]
fn invalid_setpoints_are_rejected_whole_counted_and_are_no_proof_of_life() {
    let mut g = Gcs::new();
    take_off(&mut g);
    let before = g.node.stats().setpoints_rejected;
    g.setpoint_ned(f32::NAN, 0.0, -3.0, 0.0);
    g.setpoint_ned(0.0, f32::INFINITY, -3.0, 0.0);
    g.setpoint_ned(1e7, 0.0, -3.0, 0.0);
    let mut wrong_frame = SET_POSITION_TARGET_LOCAL_NED_DATA {
        type_mask: PositionTargetTypemask::from_bits_truncate(0x09F8),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL,
        ..Default::default()
    };
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        wrong_frame.clone(),
    ));
    wrong_frame.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    wrong_frame.type_mask = PositionTargetTypemask::from_bits_truncate(0x09F8 | 0b001); // x ignored only
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(wrong_frame));
    assert_eq!(g.node.stats().setpoints_rejected - before, 5);
    let r = g.set_mode(OFFBOARD.0, OFFBOARD.1);
    assert_ne!(
        r,
        MavResult::MAV_RESULT_ACCEPTED,
        "rejected setpoints are no proof of life"
    );
    g.inbox.clear();
    g.ticks(100);
    let text = format!("{:?}", g.inbox);
    assert!(
        !text.contains("NaN") && !text.contains("inf"),
        "non-finite telemetry"
    );
}

#[test]
fn setpoint_with_position_velocity_and_acceleration_is_tracked_directly() {
    let mut g = Gcs::new();
    take_off(&mut g);
    let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: 0.5,
        y: -0.5,
        z: -2.5,
        vx: 0.2,
        vy: 0.1,
        vz: -0.3,
        afx: 0.05,
        afy: 0.0,
        afz: 0.1,
        yaw: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(0x0800), // all but yaw rate
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    };
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp.clone()));
    assert_eq!(
        g.set_mode(OFFBOARD.0, OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp));
    g.tick();
    let r = g.node.last_flight_output().unwrap().reference;
    // Paper frame (z up, y west): the NED values mapped, unshaped.
    assert_eq!((r.pos.x, r.pos.y, r.pos.z), (0.5, 0.5, 2.5));
    assert_eq!((r.vel.x, r.vel.y, r.vel.z), (0.2, -0.1, 0.3));
    assert_eq!((r.acc.x, r.acc.y, r.acc.z), (0.05, 0.0, -0.1));
}

#[test]
fn built_in_trajectory_flies_from_the_hover_reports_progress_and_is_aborted_by_a_mode_change() {
    let mut g = Gcs::new();
    let fly = |g: &mut Gcs, p: [f32; 7]| g.command(MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY, p);
    assert_ne!(
        fly(
            &mut g,
            [
                1.0,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN
            ]
        ),
        MavResult::MAV_RESULT_ACCEPTED,
        "on the ground"
    );
    take_off(&mut g);
    // Rest-to-rest to NED (2, 1, -4) in 5 s.
    assert_eq!(
        fly(&mut g, [2.0, 5.0, f32::NAN, f32::NAN, 2.0, 1.0, -4.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        fly(&mut g, [2.0, 5.0, f32::NAN, f32::NAN, f32::NAN, 1.0, -4.0]),
        MavResult::MAV_RESULT_DENIED,
        "target needed"
    );
    assert_eq!(
        fly(&mut g, [7.0, 5.0, f32::NAN, f32::NAN, 2.0, 1.0, -4.0]),
        MavResult::MAV_RESULT_DENIED,
        "unknown trajectory"
    );
    g.inbox.clear();
    g.ticks(250);
    let progress = g.messages(|m| match m {
        MavMessage::SMH_CONTROLLER(c) => Some((c.traj_id, c.traj_progress)),
        _ => None,
    });
    let (id, p) = *progress.last().unwrap();
    assert_eq!(id, SmhTrajectory::SMH_TRAJECTORY_REST_TO_REST);
    assert!((0.4..0.6).contains(&p), "progress {p} at half time");
    g.ticks(400);
    assert_eq!(g.custom_mode(), MODE_HOLD, "completion ends in HOLD");
    assert!(
        (g.state.pos.x - 2.0).abs() < 0.01
            && (g.state.pos.y + 1.0).abs() < 0.01
            && (g.state.pos.z - 4.0).abs() < 0.01,
        "{:?}",
        g.state.pos
    );
    // The helix, aborted by HOLD.
    assert_eq!(
        fly(
            &mut g,
            [
                1.0,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN
            ]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    g.ticks(300);
    assert_eq!(
        g.custom_mode(),
        0x0404_0000,
        "a built-in trajectory shows as AUTO.MISSION"
    );
    assert_eq!(g.set_mode(HOLD.0, HOLD.1), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.custom_mode(), MODE_HOLD);
}

#[test]
fn garbage_and_a_flood_never_stop_the_heartbeat_or_the_commands() {
    let mut g = Gcs::new();
    let mut x: u32 = 12345;
    let mut rand = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x
    };
    g.inbox.clear();
    for k in 0..300 {
        let len = (rand() % 300) as usize;
        let mut d: Vec<u8> = (0..len).map(|_| rand() as u8).collect();
        if k % 3 == 0 && !d.is_empty() {
            d[0] = 0xFD;
        }
        g.node.receive_datagram(0, &d, g.now_us);
        g.tick();
    }
    assert!(count_of(&g, "HEARTBEAT") >= 3);
    // 10,000 PARAM_REQUEST_READs within one tick: the queue overflows, HEARTBEAT survives.
    let req = g.frame(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 0,
        target_system: 1,
        target_component: 1,
        param_id: id16("").into(),
    }));
    for _ in 0..10_000 {
        g.node.receive_datagram(0, &req, g.now_us);
    }
    g.inbox.clear();
    g.ticks(150);
    assert!(count_of(&g, "HEARTBEAT") >= 1);
    arm(&mut g);
    assert!(
        g.node.stats().tx_dropped > 0,
        "the flood should have overflowed the queue"
    );
}

/// SITL at 100x real time: a client streaming 20 Hz on the wall clock sends a setpoint every
/// 5 s of simulated time. With the link clock set, that is no loss; silence on both clocks is.
#[test]
fn offboard_watchdog_does_not_fire_falsely_when_the_simulation_runs_faster_than_the_link() {
    let mut g = Gcs::new();
    take_off(&mut g);
    let mut wall_us = 0u64;
    g.node.set_link_clock(wall_us);
    g.setpoint_ned(0.0, 0.0, -2.5, 0.0);
    assert_eq!(
        g.set_mode(OFFBOARD.0, OFFBOARD.1),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..20 {
        // 5 s of simulated time per 50 ms of wall time.
        for _ in 0..500 {
            g.tick();
            wall_us += 100;
            g.node.set_link_clock(wall_us);
        }
        g.setpoint_ned(0.0, 0.0, -2.5, 0.0);
    }
    assert_eq!(g.custom_mode(), MODE_OFFBOARD, "no false failsafe at 100x");
    // The client stops: once 1 s has passed on the wall clock too, the failsafe fires.
    for _ in 0..12_000 {
        g.tick();
        wall_us += 100;
        g.node.set_link_clock(wall_us);
    }
    assert_eq!(g.custom_mode(), MODE_HOLD);
}

/// `Node::init_in` (how a board builds its node in place, in static RAM) gives the node
/// `with_queue` returns: the same state, and the same frames for the same traffic; with
/// invalid flight parameters too (both fall back to the defaults).
#[test]
fn a_node_built_in_place_is_the_node_with_queue_returns() {
    use smh_firmware::flight::FlightManager;
    use smh_firmware::node::{GeoOrigin, Node};
    let mut bad = Settings::default();
    bad.flight.dt_s = -1.0;
    for settings in [Settings::default(), bad] {
        let mut a = Node::<16>::with_queue(0, GeoOrigin::default(), settings);
        let mut slot = Box::new(core::mem::MaybeUninit::<Node<16>>::uninit());
        let b = Node::<16>::init_in(&mut slot, 0, GeoOrigin::default(), settings);
        assert_eq!(b.sysid(), 1);
        assert_eq!(a.settings(), b.settings());
        assert_eq!(format!("{:?}", a.flight()), format!("{:?}", b.flight()));
        assert_eq!(
            format!("{:?}", a.estimator()),
            format!("{:?}", b.estimator())
        );
        if settings == bad {
            let defaults = FlightManager::new(Default::default(), Default::default(), 0.0);
            assert_eq!(
                format!("{:?}", b.flight()),
                format!("{:?}", defaults.unwrap())
            );
        }
        let mut wire = Vec::new();
        let header = smh_dialect::MavHeader {
            system_id: GCS_SYS as _,
            component_id: GCS_COMP as _,
            sequence: 0,
        };
        let msg = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        smh_dialect::write_v2_msg(&mut wire, header, &msg).unwrap();
        let state = smh_firmware::VehicleState::at_rest(Default::default(), 0.0);
        for k in 0..40u64 {
            let t = k * 10_000;
            if k == 3 {
                a.receive_stream(0, &wire, t);
                b.receive_stream(0, &wire, t);
            }
            assert_eq!(a.tick(t, &state), b.tick(t, &state));
            let (mut fa, mut fb) = ([0u8; 1500], [0u8; 1500]);
            loop {
                let (na, nb) = (a.transmit(&mut fa), b.transmit(&mut fb));
                assert_eq!(fa[..na], fb[..nb], "tick {k}");
                if na == 0 {
                    break;
                }
            }
        }
    }
}

#[test]
fn a_reboot_is_taken_only_from_a_host_that_can_and_never_while_armed() {
    let reboot = |g: &mut Gcs, p1: f32| {
        g.command(
            MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
            [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    let mut g = Gcs::new();
    assert_eq!(reboot(&mut g, 1.0), MavResult::MAV_RESULT_UNSUPPORTED);
    assert!(!g.node.take_reboot_request());
    g.node.enable_reboot();
    for (p1, want) in [
        (0.0, MavResult::MAV_RESULT_ACCEPTED),
        (2.0, MavResult::MAV_RESULT_UNSUPPORTED),
        (3.0, MavResult::MAV_RESULT_UNSUPPORTED),
        (f32::NAN, MavResult::MAV_RESULT_DENIED),
    ] {
        assert_eq!(reboot(&mut g, p1), want, "p1 = {p1}");
        assert!(!g.node.take_reboot_request(), "p1 = {p1}");
    }
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(reboot(&mut g, 1.0), MavResult::MAV_RESULT_DENIED);
    assert!(common::texts(&g)
        .iter()
        .any(|t| t == "Reboot denied: armed"));
    assert!(!g.node.take_reboot_request());
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(reboot(&mut g, 1.0), MavResult::MAV_RESULT_ACCEPTED);
    assert!(g.node.take_reboot_request());
    assert!(!g.node.take_reboot_request(), "once");
}
