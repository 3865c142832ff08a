//! The mission service through the node's MAVLink bytes: the protocol (upload, download,
//! retries, timeouts, atomic replacement, error codes) and the execution (AUTO.MISSION,
//! reached items, pause/resume, DO_JUMP, RTL, fence, rally, link loss), with the test ground
//! station's kinematic vehicle (state = reference while the motors run).

#![allow(deprecated)]

mod common;

use common::*;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader};
use smh_firmware::frames::GeoOrigin;
use smh_firmware::mission::{opaque_id, Item};

const T_MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
const T_FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;
const T_RALLY: MavMissionType = MavMissionType::MAV_MISSION_TYPE_RALLY;
const NAN: f32 = f32::NAN;

/// Latitude/longitude [1e-7 deg] of a local NED offset from the default origin.
fn ll(north: f32, east: f32) -> (i32, i32) {
    GeoOrigin::default().global_from_ned(north, east)
}

fn send_as(g: &mut Gcs, sys: u8, comp: u8, msg: &MavMessage) {
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: sys as _,
        component_id: comp as _,
        sequence: 0,
    };
    write_v2_msg(&mut wire, header, msg).expect("encode");
    g.send_bytes(&wire);
}

#[derive(Clone, Copy)]
struct It {
    cmd: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    x: i32,
    y: i32,
    z: f32,
}

fn wp(north: f32, east: f32, alt: f32) -> It {
    let (x, y) = ll(north, east);
    It {
        cmd: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        p: [0.0, 0.5, 0.0, NAN],
        x,
        y,
        z: alt,
    }
}

fn non_pos(cmd: MavCmd, p: [f32; 4]) -> It {
    It {
        cmd,
        frame: MavFrame::MAV_FRAME_MISSION,
        p,
        x: 0,
        y: 0,
        z: 0.0,
    }
}

fn item_int(seq: u16, it: &It, t: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: it.p[0],
        param2: it.p[1],
        param3: it.p[2],
        param4: it.p[3],
        x: it.x,
        y: it.y,
        z: it.z,
        seq,
        command: it.cmd,
        target_system: 1,
        target_component: 1,
        frame: it.frame,
        current: (seq == 0) as u8,
        autocontinue: 1,
        mission_type: t,
    })
}

fn count(n: u16, t: MavMissionType) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: t,
        opaque_id: 0,
    })
}

fn acks(g: &Gcs) -> Vec<MISSION_ACK_DATA> {
    g.messages(|m| match m {
        MavMessage::MISSION_ACK(a) => Some(a.clone()),
        _ => None,
    })
}

fn requests(g: &Gcs) -> Vec<u16> {
    g.messages(|m| match m {
        MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
        _ => None,
    })
}

/// Uploads `items` answering every request; returns the final ACK.
fn upload(g: &mut Gcs, t: MavMissionType, items: &[It]) -> MISSION_ACK_DATA {
    g.inbox.clear();
    g.send(&count(items.len() as u16, t));
    for _ in 0..(items.len() * 4 + 4) {
        if let Some(a) = acks(g).last() {
            return a.clone();
        }
        let Some(seq) = requests(g).last().copied() else {
            panic!("no request and no ack: {:?}", g.inbox);
        };
        g.inbox.clear();
        g.send(&item_int(seq, &items[seq as usize], t));
    }
    panic!("upload did not end");
}

/// The legacy MISSION_ITEMs the vehicle answers a MISSION_REQUEST for `seq` with.
#[allow(deprecated)]
fn request_legacy(g: &mut Gcs, seq: u16) -> Vec<MISSION_ITEM_DATA> {
    g.inbox.clear();
    g.send(&MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq,
        target_system: 1,
        target_component: 1,
        mission_type: T_MISSION,
    }));
    g.messages(|m| match m {
        MavMessage::MISSION_ITEM(i) => Some(i.clone()),
        _ => None,
    })
}

/// Downloads a plan with MISSION_REQUEST_LIST / MISSION_REQUEST_INT.
fn download(g: &mut Gcs, t: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
    g.inbox.clear();
    g.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        },
    ));
    let n = g
        .messages(|m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        })
        .pop()
        .expect("MISSION_COUNT");
    let mut out = Vec::new();
    for seq in 0..n {
        g.inbox.clear();
        g.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: t,
        }));
        let item = g
            .messages(|m| match m {
                MavMessage::MISSION_ITEM_INT(i) => Some(i.clone()),
                _ => None,
            })
            .pop()
            .expect("MISSION_ITEM_INT");
        assert_eq!(item.seq, seq);
        out.push(item);
    }
    out
}

fn mixed_mission() -> Vec<It> {
    vec![
        It {
            cmd: MavCmd::MAV_CMD_NAV_TAKEOFF,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            p: [NAN, NAN, NAN, NAN],
            x: 0,
            y: 0,
            z: 3.0,
        },
        wp(5.0, 0.0, 3.0),
        non_pos(MavCmd::MAV_CMD_DO_CHANGE_SPEED, [1.0, 1.5, -1.0, NAN]),
        wp(5.0, 5.0, 4.0),
        It {
            p: [2.0, 0.5, 0.0, 90.0],
            ..wp(0.0, 5.0, 4.0)
        },
        non_pos(MavCmd::MAV_CMD_NAV_DELAY, [1.0, NAN, NAN, NAN]),
        non_pos(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [NAN; 4]),
    ]
}

fn same(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn upload_then_download_returns_every_field() {
    let mut g = Gcs::new();
    let items = mixed_mission();
    let ack = upload(&mut g, T_MISSION, &items);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(
        (ack.target_system, ack.target_component),
        (GCS_SYS, GCS_COMP)
    );
    assert_ne!(ack.opaque_id, 0);
    let back = download(&mut g, T_MISSION);
    assert_eq!(back.len(), items.len());
    for (i, (a, b)) in items.iter().zip(&back).enumerate() {
        assert_eq!(b.command, a.cmd, "item {i}");
        assert_eq!(b.frame, a.frame, "item {i}");
        assert_eq!((b.x, b.y), (a.x, a.y), "item {i}");
        assert!(same(b.z, a.z), "item {i}");
        let bp = [b.param1, b.param2, b.param3, b.param4];
        assert!(a.p.iter().zip(bp).all(|(x, y)| same(*x, y)), "item {i}");
        assert_eq!(b.mission_type, T_MISSION);
        assert_eq!(b.current, (i == 0) as u8, "the current item is flagged");
        assert_eq!(b.autocontinue, 1);
    }
    // The opaque id is the plan's CRC, reported in MISSION_COUNT too.
    let stored: Vec<Item> = g.node.missions().plans().mission.items.to_vec();
    assert_eq!(ack.opaque_id, opaque_id(&stored));
}

#[test]
fn items_are_served_in_any_order_and_repeatedly() {
    let mut g = Gcs::new();
    upload(&mut g, T_MISSION, &mixed_mission());
    for seq in [3u16, 0, 3, 6, 1] {
        g.inbox.clear();
        g.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 0,
            mission_type: T_MISSION,
        }));
        let got: Vec<u16> = g.messages(|m| match m {
            MavMessage::MISSION_ITEM_INT(i) => Some(i.seq),
            _ => None,
        });
        assert_eq!(got, vec![seq]);
    }
    // Out of range: INVALID_SEQUENCE.
    g.inbox.clear();
    g.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq: 7,
        target_system: 1,
        target_component: 1,
        mission_type: T_MISSION,
    }));
    assert_eq!(
        acks(&g)[0].mavtype,
        MavMissionResult::MAV_MISSION_INVALID_SEQUENCE
    );
}

#[test]
#[allow(deprecated)]
fn legacy_item_upload_and_legacy_request_download() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.send(&count(1, T_MISSION));
    assert_eq!(requests(&g), vec![0], "always MISSION_REQUEST_INT");
    g.inbox.clear();
    g.send(&MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        param1: 0.0,
        param2: 0.5,
        param3: 0.0,
        param4: NAN,
        x: 47.397_85,
        y: 8.545_6,
        z: 5.0,
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: 1,
        autocontinue: 1,
        mission_type: T_MISSION,
    }));
    assert_eq!(acks(&g)[0].mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    let stored = g.node.missions().plans().mission.items[0];
    // f32 degrees carry about 7 digits: 1e-7 deg is below that, so compare to 2e-6 deg.
    assert!((stored.x - 473_978_500).abs() < 20, "{}", stored.x);
    assert!((stored.y - 85_456_000).abs() < 20, "{}", stored.y);
    let legacy = request_legacy(&mut g, 0);
    assert_eq!(legacy.len(), 1);
    assert!((legacy[0].x - 47.397_85).abs() < 1e-5);
}

#[test]
fn a_missing_item_is_requested_again_every_250_ms_then_abandoned_after_5_s() {
    let mut g = Gcs::new();
    upload(&mut g, T_MISSION, &mixed_mission()[..2]);
    let old = g.node.missions().plans().mission.opaque_id;
    g.inbox.clear();
    g.send(&count(3, T_MISSION));
    assert_eq!(requests(&g), vec![0]);
    g.inbox.clear();
    g.send(&item_int(0, &wp(1.0, 1.0, 5.0), T_MISSION));
    g.inbox.clear();
    // No item for 1 s: four re-requests of seq 1 (tick clock = link clock here).
    g.ticks(100);
    assert_eq!(requests(&g), vec![1, 1, 1, 1]);
    // Silence up to 5 s after the last item: abandoned, with an ERROR ack and a warning.
    g.inbox.clear();
    g.ticks(400);
    assert_eq!(acks(&g).len(), 1);
    assert_eq!(acks(&g)[0].mavtype, MavMissionResult::MAV_MISSION_ERROR);
    let texts = texts(&g);
    assert!(texts.iter().any(|t| t.contains("timeout")), "{texts:?}");
    // The old plan is in force and downloadable.
    assert_eq!(g.node.missions().plans().mission.opaque_id, old);
    assert_eq!(download(&mut g, T_MISSION).len(), 2);
    // An item after the abandon is ignored (no transfer).
    g.inbox.clear();
    g.send(&item_int(1, &wp(1.0, 1.0, 5.0), T_MISSION));
    assert!(acks(&g).is_empty() && requests(&g).is_empty());
}

#[test]
fn a_wrong_seq_is_answered_with_the_expected_request() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.send(&count(2, T_MISSION));
    g.inbox.clear();
    g.send(&item_int(1, &wp(1.0, 1.0, 5.0), T_MISSION));
    assert_eq!(requests(&g), vec![0]);
    g.inbox.clear();
    g.send(&item_int(0, &wp(1.0, 1.0, 5.0), T_MISSION));
    g.inbox.clear();
    g.send(&item_int(0, &wp(1.0, 1.0, 5.0), T_MISSION));
    assert!(
        requests(&g).is_empty(),
        "a stale duplicate is not answered (each answer would be duplicated in turn)"
    );
    // The retry timer asks again (250 ms).
    for _ in 0..30 {
        g.tick();
    }
    assert!(
        requests(&g).contains(&1),
        "re-requested by the timer: {:?}",
        requests(&g)
    );
}

#[test]
fn bad_items_are_refused_with_their_code_and_the_old_plan_stays() {
    use MavMissionResult::*;
    let good = wp(1.0, 1.0, 5.0);
    let cases: Vec<(It, MavMissionResult)> = vec![
        (
            It {
                frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..good
            },
            MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (
            It {
                cmd: MavCmd::MAV_CMD_DO_SET_SERVO,
                ..good
            },
            MAV_MISSION_UNSUPPORTED,
        ),
        (
            It {
                p: [-1.0, 0.5, 0.0, NAN],
                ..good
            },
            MAV_MISSION_INVALID_PARAM1,
        ),
        (
            It {
                p: [0.0, f32::INFINITY, 0.0, NAN],
                ..good
            },
            MAV_MISSION_INVALID_PARAM2,
        ),
        (
            It {
                x: 910_000_000,
                ..good
            },
            MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            It {
                y: -1_810_000_000,
                ..good
            },
            MAV_MISSION_INVALID_PARAM6_Y,
        ),
        (It { z: NAN, ..good }, MAV_MISSION_INVALID_PARAM7),
        (
            non_pos(MavCmd::MAV_CMD_NAV_DELAY, [NAN; 4]),
            MAV_MISSION_INVALID_PARAM1,
        ),
        (
            It {
                cmd: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                p: [10.0, 0.0, 0.0, 0.0],
                ..good
            },
            MAV_MISSION_ERROR,
        ),
    ];
    let mut g = Gcs::new();
    upload(&mut g, T_MISSION, &[good]);
    let old = g.node.missions().plans().mission.opaque_id;
    for (bad, code) in cases {
        let ack = upload(&mut g, T_MISSION, &[good, bad]);
        assert_eq!(ack.mavtype, code);
        assert_eq!(g.node.missions().plans().mission.opaque_id, old);
        assert_eq!(download(&mut g, T_MISSION).len(), 1);
    }
    // A DO_JUMP to a missing item fails the whole-plan check.
    let jump = non_pos(MavCmd::MAV_CMD_DO_JUMP, [5.0, 1.0, NAN, NAN]);
    let ack = upload(&mut g, T_MISSION, &[good, jump]);
    assert_eq!(ack.mavtype, MAV_MISSION_INVALID_PARAM1);
    assert_eq!(g.node.missions().plans().mission.opaque_id, old);
}

#[test]
fn capacity_count_zero_busy_and_repeated_last_item() {
    let mut g = Gcs::new();
    g.inbox.clear();
    g.send(&count(101, T_MISSION));
    assert_eq!(acks(&g)[0].mavtype, MavMissionResult::MAV_MISSION_NO_SPACE);
    g.inbox.clear();
    g.send(&count(17, T_RALLY));
    assert_eq!(acks(&g)[0].mavtype, MavMissionResult::MAV_MISSION_NO_SPACE);

    // Repeated last item after the final ACK: acked again.
    let items = [wp(1.0, 0.0, 5.0), wp(2.0, 0.0, 5.0)];
    let ack = upload(&mut g, T_MISSION, &items);
    g.inbox.clear();
    g.send(&item_int(1, &items[1], T_MISSION));
    assert_eq!(acks(&g), vec![ack.clone()]);

    // Busy: a second client's COUNT during an upload gets ERROR; the first one goes on.
    g.inbox.clear();
    g.send(&count(2, T_MISSION));
    send_as(&mut g, 7, 190, &count(1, T_MISSION));
    let a = acks(&g);
    assert_eq!(a.len(), 1);
    assert_eq!(
        (a[0].target_system, a[0].mavtype),
        (7, MavMissionResult::MAV_MISSION_ERROR)
    );
    g.inbox.clear();
    g.send(&item_int(0, &items[0], T_MISSION));
    assert_eq!(requests(&g), vec![1]);
    // The first client cancels: nothing changes.
    g.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
        mission_type: T_MISSION,
        opaque_id: 0,
    }));
    assert_eq!(g.node.missions().plans().mission.opaque_id, ack.opaque_id);
    assert!(!g.node.missions().uploading());

    // COUNT 0 clears; CLEAR_ALL clears all types.
    upload(
        &mut g,
        T_RALLY,
        &[It {
            cmd: MavCmd::MAV_CMD_NAV_RALLY_POINT,
            ..wp(3.0, 3.0, 5.0)
        }],
    );
    let ack = upload(&mut g, T_MISSION, &[]);
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert!(g.node.missions().plans().mission.is_empty());
    assert_eq!(g.node.missions().plans().rally.len(), 1);
    g.inbox.clear();
    g.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
    }));
    assert_eq!(acks(&g)[0].mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert!(g.node.missions().plans().rally.is_empty());
}

fn mission_current(g: &Gcs) -> Vec<MISSION_CURRENT_DATA> {
    g.messages(|m| match m {
        MavMessage::MISSION_CURRENT(c) => Some(c.clone()),
        _ => None,
    })
}

fn reached(g: &Gcs) -> Vec<u16> {
    g.messages(|m| match m {
        MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
        _ => None,
    })
}

/// Ticks until MISSION_CURRENT reports `state` (at most `seconds`); the inbox keeps all.
fn run_until_state(g: &mut Gcs, state: MissionState, seconds: f32) {
    for _ in 0..(seconds * 100.0) as usize {
        g.tick();
        if mission_current(g)
            .last()
            .is_some_and(|c| c.mission_state == state)
        {
            return;
        }
    }
    panic!(
        "mission state {state:?} not reached in {seconds} s; last {:?}",
        mission_current(g).last()
    );
}

fn start(g: &mut Gcs) {
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn mission_start_without_a_mission_is_denied() {
    let mut g = Gcs::new();
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_DENIED);
    g.inbox.clear();
    g.ticks(101);
    let c = mission_current(&g);
    assert!(!c.is_empty(), "MISSION_CURRENT at 1 Hz");
    assert_eq!(
        (c[0].total, c[0].mission_state),
        (u16::MAX, MissionState::MISSION_STATE_NO_MISSION)
    );
}

#[test]
fn a_square_is_flown_smoothly_to_completion_from_the_ground() {
    let mut g = Gcs::new();
    let side = 10.0;
    let items: Vec<It> = [
        (0.0, 0.0),
        (side, 0.0),
        (side, side),
        (0.0, side),
        (0.0, 0.0),
    ]
    .iter()
    .map(|&(n, e)| wp(n, e, 5.0))
    .collect();
    upload(&mut g, T_MISSION, &items);
    g.inbox.clear();
    start(&mut g);
    assert!(g.armed(), "MISSION_START arms");
    let mut last_acc = Vector3::zeros();
    let mut max_jerk = 0.0f32;
    let mut closest = [f32::MAX; 5];
    for _ in 0..(120 * 100) {
        g.tick();
        let r = g.node.last_flight_output().unwrap().reference;
        max_jerk = max_jerk.max((r.acc - last_acc).norm() / 0.01);
        last_acc = r.acc;
        for (k, &(n, e)) in [
            (0.0, 0.0),
            (side, 0.0),
            (side, side),
            (0.0, side),
            (0.0, 0.0),
        ]
        .iter()
        .enumerate()
        {
            let d =
                ((r.pos.x - n).powi(2) + (-r.pos.y - e).powi(2) + (r.pos.z - 5.0).powi(2)).sqrt();
            closest[k] = closest[k].min(d);
        }
        if mission_current(&g)
            .last()
            .is_some_and(|c| c.mission_state == MissionState::MISSION_STATE_COMPLETE)
        {
            break;
        }
    }
    assert_eq!(reached(&g), vec![0, 1, 2, 3, 4]);
    let c = mission_current(&g);
    assert_eq!(
        c.last().unwrap().mission_state,
        MissionState::MISSION_STATE_COMPLETE
    );
    assert_eq!(c.last().unwrap().seq, 4);
    // Active in between, and the current item rose through every seq.
    let seqs: Vec<u16> = c.iter().map(|c| c.seq).collect();
    for k in 0..5 {
        assert!(seqs.contains(&k), "{seqs:?}");
    }
    // Fly-through corners within the 0.5 m acceptance radius; stops exactly. (Items carry
    // 1e-7 deg: the waypoints themselves sit up to 1.1 cm from the test's round numbers.)
    for (k, d) in closest.iter().enumerate() {
        assert!(*d <= 0.5 + 0.015, "waypoint {k}: closest {d}");
    }
    assert!(closest[0] < 0.015 && closest[4] < 0.015, "{closest:?}");
    // Jerk-limited (MPC_JERK_AUTO 4 m/s^3; the yaw-free path, per-tick differences).
    assert!(max_jerk <= 4.0 * 1.1, "max jerk {max_jerk}");
    // The last waypoint is held.
    let hold = g.node.last_flight_output().unwrap().reference;
    g.ticks(200);
    let after = g.node.last_flight_output().unwrap().reference;
    assert!((after.pos - hold.pos).norm() < 1e-4);
    assert_eq!(g.custom_mode() >> 16 & 0xFF, 4);
}

#[test]
fn hold_pauses_and_mission_resumes_at_the_current_item() {
    let mut g = Gcs::new();
    let items = [wp(0.0, 0.0, 3.0), wp(20.0, 0.0, 3.0), wp(20.0, 20.0, 3.0)];
    upload(&mut g, T_MISSION, &items);
    start(&mut g);
    // Fly until heading to item 1, then pause.
    for _ in 0..3000 {
        g.tick();
        if g.node.flight().mission().current() == 1 && g.state.pos.x > 5.0 {
            break;
        }
    }
    assert_eq!(g.node.flight().mission().current(), 1);
    assert_eq!(g.set_mode(4, 3), MavResult::MAV_RESULT_ACCEPTED);
    g.ticks(500);
    let paused = g.state.pos;
    assert!(g.state.vel.norm() < 1e-3, "stopped");
    assert!(paused.x < 19.0, "paused before item 1: {paused:?}");
    assert_eq!(
        mission_current(&g).last().unwrap().mission_state,
        MissionState::MISSION_STATE_PAUSED
    );
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    run_until_state(&mut g, MissionState::MISSION_STATE_COMPLETE, 60.0);
    assert_eq!(reached(&g), vec![1, 2], "resumed at item 1");
}

#[test]
fn do_jump_repeats_the_zigzag_legs() {
    let mut g = Gcs::new();
    let items = [
        wp(0.0, 0.0, 3.0),
        wp(5.0, 3.0, 3.0),
        wp(10.0, 0.0, 3.0),
        non_pos(MavCmd::MAV_CMD_DO_JUMP, [1.0, 2.0, NAN, NAN]),
        wp(10.0, 10.0, 3.0),
    ];
    upload(&mut g, T_MISSION, &items);
    start(&mut g);
    run_until_state(&mut g, MissionState::MISSION_STATE_COMPLETE, 200.0);
    assert_eq!(reached(&g), vec![0, 1, 2, 3, 1, 2, 3, 1, 2, 3, 4]);
}

#[test]
fn set_current_moves_the_mission_and_an_rtl_item_lands_and_disarms() {
    let mut g = Gcs::new();
    let items = [
        wp(0.0, 0.0, 3.0),
        wp(30.0, 0.0, 3.0),
        wp(3.0, 3.0, 3.0),
        non_pos(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [NAN; 4]),
    ];
    upload(&mut g, T_MISSION, &items);
    // Out of range: FAILED, the mode stays.
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [9.0, NAN, NAN, NAN, NAN, NAN, NAN]
        ),
        MavResult::MAV_RESULT_FAILED
    );
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [2.0, NAN, NAN, NAN, NAN, NAN, NAN]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        g.custom_mode(),
        MODE_HOLD,
        "set current does not change the mode"
    );
    // MISSION_START p1 = -1: from the current item (0 would restart at item 0, as in PX4).
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_MISSION_START,
            [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    run_until_state(&mut g, MissionState::MISSION_STATE_COMPLETE, 60.0);
    assert_eq!(reached(&g), vec![2, 3], "items 0 and 1 skipped");
    assert!(g.state.pos.x < 10.0, "never flew to the far item");
    assert_eq!(g.custom_mode(), MODE_RTL);
    for _ in 0..6000 {
        g.tick();
        if !g.node.flight().armed() {
            break;
        }
    }
    assert!(!g.node.flight().armed(), "RTL lands and disarms");
    assert!(g.state.pos.xy().norm() < 0.05, "at home: {:?}", g.state.pos);
}

#[test]
fn rtl_goes_to_the_nearest_rally_point() {
    let mut g = Gcs::new();
    let rally = It {
        cmd: MavCmd::MAV_CMD_NAV_RALLY_POINT,
        ..wp(18.0, 0.0, 0.0)
    };
    assert_eq!(
        upload(&mut g, T_RALLY, &[rally]).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let items = [
        wp(0.0, 0.0, 3.0),
        wp(20.0, 0.0, 3.0),
        non_pos(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [NAN; 4]),
    ];
    upload(&mut g, T_MISSION, &items);
    start(&mut g);
    for _ in 0..20_000 {
        g.tick();
        if g.node.flight().mission().state() == smh_firmware::flight::MissionState::Complete
            && !g.node.flight().armed()
        {
            break;
        }
    }
    assert!(!g.node.flight().armed());
    let at = g.state.pos;
    assert!(
        (at.x - 18.0).abs() < 0.05 && at.y.abs() < 0.05,
        "landed at {at:?}"
    );
}

/// Uploads a 20 m square inclusion polygon around home (edges at +-10 m north and east).
fn upload_square_fence(g: &mut Gcs) {
    let corners = [(-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)];
    let fence: Vec<It> = corners
        .iter()
        .map(|&(n, e)| It {
            cmd: MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            p: [4.0, 0.0, 0.0, 0.0],
            ..wp(n, e, 0.0)
        })
        .collect();
    assert_eq!(
        upload(g, T_FENCE, &fence).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
}

#[test]
fn a_predicted_fence_breach_stops_inside_and_holds() {
    let mut g = Gcs::new();
    // A 20 m square inclusion polygon around home.
    upload_square_fence(&mut g);
    // A mission leaving the fence cannot start.
    upload(&mut g, T_MISSION, &[wp(0.0, 0.0, 3.0), wp(30.0, 0.0, 3.0)]);
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]),
        MavResult::MAV_RESULT_DENIED
    );
    // Take off, then fly offboard at 2 m/s north toward the fence.
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7);
    g.ticks(800);
    let vel = |g: &mut Gcs| {
        g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                vx: 2.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(0x0DC7),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ))
    };
    vel(&mut g);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    let mut max_north = 0.0f32;
    for i in 0..2000 {
        if i % 5 == 0 {
            vel(&mut g);
        }
        g.tick();
        max_north = max_north.max(g.state.pos.x);
    }
    assert!(max_north <= 10.0, "stopped inside the fence: {max_north}");
    assert!(max_north > 8.0, "but not far from it: {max_north}");
    let texts = texts(&g);
    assert!(
        texts.iter().any(|t| t.starts_with("Geofence breach")),
        "{texts:?}"
    );
    assert_eq!(g.custom_mode(), MODE_HOLD);
}

#[test]
fn link_loss_takes_nav_dll_act_after_com_dl_loss_t() {
    let mut settings = smh_firmware::params::Settings::default();
    settings.flight.link_loss_action = smh_firmware::flight::LinkLossAction::Land;
    settings.flight.link_loss_timeout_us = 2_000_000;
    let mut g = Gcs::with(settings);
    let hb = common::gcs_heartbeat();
    g.send(&hb);
    g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7);
    for i in 0..600 {
        if i % 100 == 0 {
            g.send(&hb);
        }
        g.tick();
    }
    assert_eq!(g.custom_mode(), MODE_HOLD, "heartbeats: no failsafe");
    g.inbox.clear();
    g.ticks(250);
    let texts = texts(&g);
    assert!(
        texts.iter().any(|t| t.contains("data link lost")),
        "{texts:?}"
    );
    assert_eq!(g.custom_mode(), MODE_LAND);
}

#[test]
#[allow(deprecated)]
fn autopilot_version_protocol_version_and_component_metadata() {
    let mut g = Gcs::new();
    g.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let v = g
        .messages(|m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
            _ => None,
        })
        .pop()
        .unwrap();
    for bit in [
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ] {
        assert!(v.capabilities.contains(bit), "{bit:?}");
    }
    assert_eq!(
        v.flight_sw_version >> 8,
        smh_firmware::node::FLIGHT_SW_VERSION >> 8
    );
    assert_eq!(
        g.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [300.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let pv = g
        .messages(|m| match m {
            MavMessage::PROTOCOL_VERSION(p) => Some(p.clone()),
            _ => None,
        })
        .pop()
        .expect("PROTOCOL_VERSION");
    assert_eq!(pv.max_version, 200);
    for id in [395.0, 397.0] {
        assert_eq!(
            g.command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_UNSUPPORTED
        );
    }
}

#[test]
fn mavsdk_placeholder_circle_is_taken_and_fences_nothing() {
    let mut g = Gcs::new();
    // MAVSDK's upload_geofence: the polygon, then a circle of radius 0 at 0/0.
    let fence = fence_items_with_circle(0.0);
    assert_eq!(
        upload(&mut g, T_FENCE, &fence).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert!(texts(&g).is_empty(), "{:?}", texts(&g));
    assert_eq!(download(&mut g, T_FENCE).len(), 5, "downloaded as uploaded");
    // The polygon fences, the circle does not.
    let f = g.node.flight().fence();
    assert!(f.contains(&Vector3::new(5.0, 5.0, 3.0)));
    assert!(!f.contains(&Vector3::new(15.0, 0.0, 3.0)));
    // A negative radius is still refused.
    assert_eq!(
        upload(&mut g, T_FENCE, &fence_items_with_circle(-1.0)).mavtype,
        MavMissionResult::MAV_MISSION_INVALID_PARAM1
    );
}

/// A 20 m inclusion square around home and a circle of `radius` at latitude/longitude 0/0.
fn fence_items_with_circle(radius: f32) -> Vec<It> {
    let mut v: Vec<It> = [(-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)]
        .iter()
        .map(|&(n, e)| It {
            cmd: MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            p: [4.0, 0.0, 0.0, 0.0],
            ..wp(n, e, 0.0)
        })
        .collect();
    v.push(It {
        cmd: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        p: [radius, 0.0, 0.0, 0.0],
        x: 0,
        y: 0,
        ..wp(0.0, 0.0, 0.0)
    });
    v
}

/// A MISSION_ITEM (float) for `it`'s command and frame at `x`, `y` [deg], `z`.
#[allow(deprecated)]
fn item_float(it: &It, x: f32, y: f32, z: f32, t: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        param1: it.p[0],
        param2: it.p[1],
        param3: it.p[2],
        param4: it.p[3],
        x,
        y,
        z,
        seq: 0,
        command: it.cmd,
        target_system: 1,
        target_component: 1,
        frame: match it.frame {
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            f => f,
        },
        current: 1,
        autocontinue: 1,
        mission_type: t,
    })
}

#[test]
fn a_position_item_without_a_position_is_refused_on_both_paths() {
    use MavMissionResult::*;
    let mut g = Gcs::new();
    assert_eq!(
        upload(&mut g, T_MISSION, &mixed_mission()[..2]).mavtype,
        MAV_MISSION_ACCEPTED
    );
    let old = g.node.missions().plans().mission.opaque_id;
    let good = wp(5.0, 5.0, 4.0);
    let (lat, lon) = (good.x as f32 * 1e-7, good.y as f32 * 1e-7);
    let cases: [(&str, MavMessage, MavMissionResult); 6] = [
        (
            "legacy x NaN",
            item_float(&good, NAN, lon, 4.0, T_MISSION),
            MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            "legacy y NaN",
            item_float(&good, lat, NAN, 4.0, T_MISSION),
            MAV_MISSION_INVALID_PARAM6_Y,
        ),
        (
            "legacy z NaN",
            item_float(&good, lat, lon, NAN, T_MISSION),
            MAV_MISSION_INVALID_PARAM7,
        ),
        (
            "int x out of range",
            item_int(
                0,
                &It {
                    x: 900_000_001,
                    ..good
                },
                T_MISSION,
            ),
            MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            "int y out of range",
            item_int(
                0,
                &It {
                    y: -1_800_000_001,
                    ..good
                },
                T_MISSION,
            ),
            MAV_MISSION_INVALID_PARAM6_Y,
        ),
        (
            "int z NaN",
            item_int(0, &It { z: NAN, ..good }, T_MISSION),
            MAV_MISSION_INVALID_PARAM7,
        ),
    ];
    for (what, item, want) in cases {
        g.inbox.clear();
        g.send(&count(1, T_MISSION));
        assert_eq!(requests(&g), vec![0], "{what}");
        g.inbox.clear();
        g.send(&item);
        let a = acks(&g);
        assert_eq!(a.len(), 1, "{what}: {:?}", g.inbox);
        assert_eq!(a[0].mavtype, want, "{what}");
        assert_eq!(
            g.node.missions().plans().mission.opaque_id,
            old,
            "{what}: old plan kept"
        );
    }
    // A rally point too (the same position check).
    g.inbox.clear();
    g.send(&count(1, T_RALLY));
    g.inbox.clear();
    let rally = It {
        cmd: MavCmd::MAV_CMD_NAV_RALLY_POINT,
        ..good
    };
    g.send(&item_float(&rally, NAN, lon, 4.0, T_RALLY));
    assert_eq!(acks(&g)[0].mavtype, MAV_MISSION_INVALID_PARAM5_X);

    // An item without a position may leave x/y NaN on the legacy path: accepted, and sent back
    // as NaN there (0 on the integer path).
    g.inbox.clear();
    g.send(&count(1, T_MISSION));
    g.inbox.clear();
    let rtl = non_pos(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [NAN; 4]);
    g.send(&item_float(&rtl, NAN, NAN, 0.0, T_MISSION));
    assert_eq!(acks(&g)[0].mavtype, MAV_MISSION_ACCEPTED);
    let int = download(&mut g, T_MISSION);
    assert_eq!((int[0].x, int[0].y), (0, 0));
    let legacy = request_legacy(&mut g, 0);
    assert!(
        legacy[0].x.is_nan() && legacy[0].y.is_nan(),
        "{:?}",
        legacy[0]
    );
}

#[test]
fn an_offboard_target_beyond_the_fence_is_taken_and_the_vehicle_holds_at_the_fence() {
    let mut g = Gcs::new();
    // A 20 m square inclusion polygon around home: the north edge at 10 m.
    upload_square_fence(&mut g);
    g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7);
    g.ticks(800);
    // As PX4: a target 60 m beyond the fence is a setpoint like any other, OFFBOARD starts.
    let rejected = g.node.stats().setpoints_rejected;
    g.setpoint_ned(70.0, 0.0, -2.5, 0.0);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    g.inbox.clear();
    let mut max_north = 0.0f32;
    for i in 0..3000 {
        if i % 5 == 0 {
            g.setpoint_ned(70.0, 0.0, -2.5, 0.0);
        }
        g.tick();
        max_north = max_north.max(g.state.pos.x);
    }
    assert_eq!(g.node.stats().setpoints_rejected, rejected);
    println!("target 60 m beyond the fence: max north {max_north:.3} m (edge at 10 m)");
    // The breach prediction stopped it at the fence, GF_ACTION (Hold) said why.
    assert!(max_north <= 10.0, "stopped inside the fence: {max_north}");
    assert!(max_north > 9.0, "within 1 m of it: {max_north}");
    let texts = texts(&g);
    assert!(
        texts.iter().any(|t| t.starts_with("Geofence breach")),
        "{texts:?}"
    );
    assert_eq!(g.custom_mode(), MODE_HOLD);
}
