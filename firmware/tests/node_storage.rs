//! Persistent vehicle data through the node: parameters set with PARAM_SET and plans uploaded
//! with the mission protocol are saved as records, loaded into a fresh node and come back
//! equal and downloadable; a corrupt or hostile record never changes anything it should not.

#![allow(deprecated)]

mod common;

use common::*;
use smh_dialect::smh::*;
use smh_firmware::frames::GeoOrigin;
use smh_firmware::mission::{MissionResult, MissionType};
use smh_firmware::params::{self, Settings, PARAMS};
use smh_firmware::storage::{
    encode_record, Loaded, RamStorage, RecordKind, Storage, StorageError, ITEM_LEN, OVERHEAD,
    PARAMS_RECORD_MAX, PLANS_RECORD_MAX,
};

const T_MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
const T_FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;
const T_RALLY: MavMissionType = MavMissionType::MAV_MISSION_TYPE_RALLY;
const NAN: f32 = f32::NAN;

// ------------------------------------------------------------------------------ parameters

fn param_id(name: &str) -> [u8; 16] {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id
}

/// PARAM_SET as a ground station sends it (INT32 values bit-copied into the float).
fn param_set(g: &mut Gcs, name: &str, value: f32) -> f32 {
    let def = &PARAMS[params::find(name.as_bytes()).expect("known parameter")];
    let (wire, t) = match def.kind {
        params::ParamKind::Real => (value, MavParamType::MAV_PARAM_TYPE_REAL32),
        params::ParamKind::Int => (
            f32::from_bits(value as i32 as u32),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ),
    };
    g.inbox.clear();
    g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: wire,
        target_system: 1,
        target_component: 1,
        param_id: param_id(name).into(),
        param_type: t,
    }));
    param_echo(g, name)
}

/// The value of the last PARAM_VALUE for `name` in the inbox, in the parameter's own type.
fn param_echo(g: &Gcs, name: &str) -> f32 {
    let def = &PARAMS[params::find(name.as_bytes()).unwrap()];
    let wire = g
        .messages(|m| match m {
            MavMessage::PARAM_VALUE(v) if v.param_id[..] == param_id(name)[..] => {
                Some(v.param_value)
            }
            _ => None,
        })
        .pop()
        .unwrap_or_else(|| panic!("PARAM_VALUE {name}"));
    params::from_wire(def, wire)
}

fn param_read(g: &mut Gcs, name: &str) -> f32 {
    g.inbox.clear();
    g.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: param_id(name).into(),
    }));
    param_echo(g, name)
}

fn status_texts(g: &Gcs) -> Vec<(MavSeverity, String)> {
    g.messages(|m| match m {
        MavMessage::STATUSTEXT(t) => {
            let end = t.text.iter().position(|&b| b == 0).unwrap_or(t.text.len());
            Some((
                t.severity,
                String::from_utf8_lossy(&t.text[..end]).into_owned(),
            ))
        }
        _ => None,
    })
}

const CHANGED: [(&str, f32); 7] = [
    ("SMH_KP_X", 2.5),
    ("SMH_ROBUST", 0.0),
    ("SMH_YAW_MODE", 1.0),
    ("MIS_TAKEOFF_ALT", 4.5),
    ("COM_OF_LOSS_T", 2.5),
    ("GF_ACTION", 3.0),
    ("SMH_RATE_ATT", 20.0),
];

fn saved_params(g: &Gcs) -> Vec<u8> {
    let mut buf = vec![0u8; PARAMS_RECORD_MAX];
    let n = g.node.save_params(&mut buf).expect("fits");
    buf.truncate(n);
    buf
}

#[test]
fn parameters_set_over_mavlink_come_back_in_a_fresh_node() {
    let mut g = Gcs::new();
    for (name, v) in CHANGED {
        assert_eq!(param_set(&mut g, name, v), v, "{name}");
    }
    let record = saved_params(&g);

    let mut fresh = Gcs::new();
    assert_ne!(fresh.node.settings(), g.node.settings());
    let r = fresh.node.load_params(&record).expect("loads");
    assert_eq!(
        r,
        smh_firmware::storage::ParamsLoad {
            applied: PARAMS.len() as u16,
            refused: 0,
            unknown: 0
        }
    );
    assert_eq!(fresh.node.settings(), g.node.settings());
    for (name, v) in CHANGED {
        assert_eq!(param_read(&mut fresh, name), v, "{name}");
    }
    // Saving again gives the same bytes: a caller can compare records to see a change.
    assert_eq!(saved_params(&fresh), record);
    assert_ne!(saved_params(&Gcs::new()), record);
}

#[test]
fn loaded_parameters_take_effect_as_a_param_set_does() {
    let mut g = Gcs::new();
    param_set(&mut g, "SMH_RATE_ATT", 5.0);
    let record = saved_params(&g);
    let mut fresh = Gcs::new();
    fresh.node.load_params(&record).unwrap();
    fresh.inbox.clear();
    fresh.ticks(200);
    let att = fresh
        .messages(|m| matches!(m, MavMessage::ATTITUDE(_)).then_some(()))
        .len();
    assert!((9..=11).contains(&att), "{att} ATTITUDE in 2 s at 5 Hz");
    // The flight manager got its parameters too.
    param_set(&mut g, "MIS_TAKEOFF_ALT", 6.0);
    let mut fresh = Gcs::new();
    fresh.node.load_params(&saved_params(&g)).unwrap();
    assert_eq!(fresh.node.flight().params().takeoff_alt_m, 6.0);
}

/// A parameter payload from `(name, MAV_PARAM_TYPE, wire value)` entries.
fn params_record(entries: &[(&str, u8, f32)]) -> Vec<u8> {
    let mut p = (entries.len() as u16).to_le_bytes().to_vec();
    for (name, t, v) in entries {
        p.push(name.len() as u8);
        p.extend_from_slice(name.as_bytes());
        p.push(*t);
        p.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    let mut out = vec![0u8; p.len() + OVERHEAD];
    let n = encode_record(RecordKind::Params, &p, &mut out).unwrap();
    assert_eq!(n, out.len());
    out
}

const REAL: u8 = params::MAV_PARAM_TYPE_REAL32;
const INT: u8 = params::MAV_PARAM_TYPE_INT32;

#[test]
fn unknown_names_and_refused_values_are_skipped_and_counted() {
    let record = params_record(&[
        ("SMH_GONE", REAL, 1.0),
        ("SMH_KP_X", REAL, 1e6),
        ("SMH_KP_Y", INT, 3.0),
        ("SMH_KP_Z", REAL, f32::NAN),
        ("GF_ACTION", INT, f32::from_bits(4)),
        ("SMH_KD_X", REAL, 3.25),
        ("SMH_DECOUPLING", INT, f32::from_bits(1)),
    ]);
    let mut g = Gcs::new();
    let before = *g.node.settings();
    g.inbox.clear();
    let r = g.node.load_params(&record).unwrap();
    assert_eq!((r.applied, r.refused, r.unknown), (2, 4, 1), "{r:?}");
    let s = g.node.settings();
    assert_eq!(s.controller.gains.kd[0], 3.25);
    assert_eq!(
        s.controller.decoupling,
        smh_firmware::Decoupling::Body,
        "INT32 values are bit-copied as PARAM_SET carries them"
    );
    assert_eq!(s.controller.gains.kp, before.controller.gains.kp);
    assert_eq!(s.flight.fence_action, before.flight.fence_action);
    g.collect();
    let texts = status_texts(&g);
    assert!(
        texts
            .iter()
            .any(|(sev, t)| *sev == MavSeverity::MAV_SEVERITY_WARNING
                && t == "Stored params: 4 refused, 1 unknown, skipped"),
        "{texts:?}"
    );
    assert_eq!(
        format!("{}", Loaded::Params(r)),
        "2 parameters, 4 refused, 1 unknown"
    );
}

#[test]
fn values_that_depend_on_each_other_load_in_any_order() {
    // A thrust floor above the default ceiling goes in once the stored ceiling is in.
    let ceiling = Settings::default().controller.limits.thrust_max;
    let (lo, hi) = (ceiling + 1.0, ceiling + 5.0);
    let record = params_record(&[("SMH_THR_MIN", REAL, lo), ("SMH_THR_MAX", REAL, hi)]);
    let mut g = Gcs::new();
    let r = g.node.load_params(&record).unwrap();
    assert_eq!((r.applied, r.refused), (2, 0));
    let l = g.node.settings().controller.limits;
    assert_eq!((l.thrust_min, l.thrust_max), (lo, hi));
    // An inconsistent pair stays refused (and the rest of the table consistent).
    let record = params_record(&[("SMH_THR_MIN", REAL, 29.0), ("SMH_THR_MAX", REAL, 28.0)]);
    let mut g = Gcs::new();
    let r = g.node.load_params(&record).unwrap();
    assert_eq!((r.applied, r.refused), (1, 1));
    let l = g.node.settings().controller.limits;
    assert!(l.thrust_min < l.thrust_max);
}

#[test]
fn a_corrupt_parameter_record_boots_on_defaults_and_says_so() {
    let mut g = Gcs::new();
    for (name, v) in CHANGED {
        param_set(&mut g, name, v);
    }
    let record = saved_params(&g);
    // Every flipped bit is refused, and nothing changes.
    let mut node = smh_firmware::node::Node::new(1, GeoOrigin::default(), Settings::default());
    for byte in 0..record.len() {
        for bit in 0..8 {
            let mut bad = record.clone();
            bad[byte] ^= 1 << bit;
            assert!(node.load_params(&bad).is_err(), "byte {byte} bit {bit}");
            assert_eq!(*node.settings(), Settings::default());
        }
    }
    // Truncated, lengthened, empty, another kind's record.
    let mut plans = vec![0u8; PLANS_RECORD_MAX];
    let n = g.node.save_plans(&mut plans).unwrap();
    let mut long = record.clone();
    long.push(0);
    let cases: [(&[u8], StorageError); 4] = [
        (&record[..record.len() - 1], StorageError::Truncated),
        (&long, StorageError::TrailingBytes),
        (&[], StorageError::Truncated),
        (
            &plans[..n],
            StorageError::WrongKind {
                expected: RecordKind::Params,
                found: RecordKind::Plans,
            },
        ),
    ];
    for (bytes, e) in cases {
        let mut fresh = Gcs::new();
        fresh.inbox.clear();
        assert_eq!(fresh.node.load_params(bytes), Err(e));
        assert_eq!(*fresh.node.settings(), Settings::default());
        fresh.collect();
        let texts = status_texts(&fresh);
        let want = format!("Stored params bad ({}): defaults", e.as_str());
        assert!(
            texts
                .iter()
                .any(|(sev, t)| *sev == MavSeverity::MAV_SEVERITY_ERROR && *t == want),
            "{texts:?}"
        );
        assert!(want.len() <= 50);
    }
    // An intact record whose payload does not parse: refused whole.
    let mut bad_payload = params_record(&[("SMH_KD_X", REAL, 3.25)]);
    let mut payload = bad_payload[8..bad_payload.len() - 4].to_vec();
    payload[0] = 2; // says two entries, holds one
    bad_payload = vec![0u8; payload.len() + OVERHEAD];
    encode_record(RecordKind::Params, &payload, &mut bad_payload).unwrap();
    let mut fresh = Gcs::new();
    assert_eq!(
        fresh.node.load_params(&bad_payload),
        Err(StorageError::BadPayload)
    );
    assert_eq!(*fresh.node.settings(), Settings::default());
}

// ------------------------------------------------------------------------------ plans

#[derive(Clone, Copy)]
struct It {
    cmd: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    x: i32,
    y: i32,
    z: f32,
}

fn at(north: f32, east: f32, alt: f32, cmd: MavCmd) -> It {
    let (x, y) = GeoOrigin::default().global_from_ned(north, east);
    It {
        cmd,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        p: [0.0, 0.5, 0.0, NAN],
        x,
        y,
        z: alt,
    }
}

fn wp(north: f32, east: f32, alt: f32) -> It {
    at(north, east, alt, MavCmd::MAV_CMD_NAV_WAYPOINT)
}

fn mission() -> Vec<It> {
    vec![
        It {
            p: [NAN; 4],
            ..at(0.0, 0.0, 3.0, MavCmd::MAV_CMD_NAV_TAKEOFF)
        },
        wp(5.0, 0.0, 3.0),
        It {
            cmd: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            frame: MavFrame::MAV_FRAME_MISSION,
            p: [1.0, 1.5, -1.0, NAN],
            x: 0,
            y: 0,
            z: 0.0,
        },
        It {
            p: [2.0, 0.5, 0.0, 90.0],
            ..wp(5.0, 5.0, 4.0)
        },
        It {
            cmd: MavCmd::MAV_CMD_DO_JUMP,
            frame: MavFrame::MAV_FRAME_MISSION,
            p: [1.0, 2.0, NAN, NAN],
            x: 0,
            y: 0,
            z: 0.0,
        },
        It {
            p: [NAN; 4],
            ..at(0.0, 0.0, 0.0, MavCmd::MAV_CMD_NAV_LAND)
        },
    ]
}

fn fence() -> Vec<It> {
    let square = [(-30.0, -30.0), (-30.0, 30.0), (30.0, 30.0), (30.0, -30.0)];
    let mut v: Vec<It> = square
        .iter()
        .map(|&(n, e)| It {
            p: [4.0, 0.0, 0.0, 0.0],
            ..at(
                n,
                e,
                0.0,
                MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            )
        })
        .collect();
    v.push(It {
        p: [3.0, 0.0, 0.0, 0.0],
        ..at(10.0, 10.0, 0.0, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
    });
    v
}

fn rally() -> Vec<It> {
    vec![
        at(8.0, 0.0, 5.0, MavCmd::MAV_CMD_NAV_RALLY_POINT),
        at(-8.0, 2.0, 6.0, MavCmd::MAV_CMD_NAV_RALLY_POINT),
    ]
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
        current: 0,
        autocontinue: 1,
        mission_type: t,
    })
}

/// Uploads `items` answering every MISSION_REQUEST_INT; returns the final ACK.
fn upload(g: &mut Gcs, t: MavMissionType, items: &[It]) -> MISSION_ACK_DATA {
    g.inbox.clear();
    g.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: t,
        opaque_id: 0,
    }));
    for _ in 0..items.len() + 2 {
        if let Some(a) = g
            .messages(|m| match m {
                MavMessage::MISSION_ACK(a) => Some(a.clone()),
                _ => None,
            })
            .pop()
        {
            return a;
        }
        let seq = g
            .messages(|m| match m {
                MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
                _ => None,
            })
            .pop()
            .expect("a request or an ack");
        g.inbox.clear();
        g.send(&item_int(seq, &items[seq as usize], t));
    }
    panic!("upload did not end");
}

/// MISSION_REQUEST_LIST, then every item: the count's opaque id and the items.
fn download(g: &mut Gcs, t: MavMissionType) -> (u32, Vec<MISSION_ITEM_INT_DATA>) {
    g.inbox.clear();
    g.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        },
    ));
    let (n, id) = g
        .messages(|m| match m {
            MavMessage::MISSION_COUNT(c) => Some((c.count, c.opaque_id)),
            _ => None,
        })
        .pop()
        .expect("MISSION_COUNT");
    let mut items = Vec::new();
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
        items.push(item);
    }
    (id, items)
}

/// The fields a download returns, bit for bit (NaN included).
fn fields(items: &[MISSION_ITEM_INT_DATA]) -> Vec<(u16, u8, u8, [u32; 5], i32, i32)> {
    items
        .iter()
        .map(|i| {
            (
                i.command as u16,
                i.frame as u8,
                i.autocontinue,
                [
                    i.param1.to_bits(),
                    i.param2.to_bits(),
                    i.param3.to_bits(),
                    i.param4.to_bits(),
                    i.z.to_bits(),
                ],
                i.x,
                i.y,
            )
        })
        .collect()
}

fn saved_plans(g: &Gcs) -> Vec<u8> {
    let mut buf = vec![0u8; PLANS_RECORD_MAX];
    let n = g.node.save_plans(&mut buf).expect("fits");
    buf.truncate(n);
    buf
}

fn uploaded() -> Gcs {
    let mut g = Gcs::new();
    for (t, items) in [
        (T_MISSION, mission()),
        (T_FENCE, fence()),
        (T_RALLY, rally()),
    ] {
        assert_eq!(
            upload(&mut g, t, &items).mavtype,
            MavMissionResult::MAV_MISSION_ACCEPTED,
            "{t:?}"
        );
    }
    g
}

#[test]
fn plans_uploaded_over_mavlink_come_back_equal_and_downloadable() {
    let mut g = uploaded();
    let record = saved_plans(&g);
    let mut fresh = Gcs::new();
    let r = fresh.node.load_plans(&record).expect("loads");
    assert_eq!(r.plans, [Ok(6), Ok(5), Ok(2)]);
    assert_eq!(
        format!("{}", Loaded::Plans(r)),
        "mission 6 items, fence 5 items, rally 2 items"
    );
    for t in [T_MISSION, T_FENCE, T_RALLY] {
        let (id_a, a) = download(&mut g, t);
        let (id_b, b) = download(&mut fresh, t);
        assert_ne!(id_a, 0);
        assert_eq!(id_a, id_b, "{t:?}: the same opaque id");
        assert_eq!(fields(&a), fields(&b), "{t:?}");
    }
    // Fence and rally are in force at once, as after an upload.
    assert_eq!(fresh.node.fence().zone_count(), 2);
    assert_eq!(fresh.node.flight().rally_points().len(), 2);
    assert_eq!(
        fresh.node.flight().rally_points(),
        g.node.flight().rally_points()
    );
    // Not counted as an upload.
    assert_eq!(fresh.node.missions().stats().uploads_accepted, 0);
    assert_eq!(saved_plans(&fresh), record);
    // The loaded mission flies: AUTO.MISSION is accepted.
    assert_eq!(
        fresh.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(fresh.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn an_empty_vehicle_saves_empty_plans_and_a_plan_record_clears_nothing_else() {
    let g = Gcs::new();
    let record = saved_plans(&g);
    assert_eq!(record.len(), OVERHEAD + 9);
    let mut full = uploaded();
    let before = *full.node.settings();
    full.node.load_plans(&record).unwrap();
    for t in MissionType::ALL {
        assert!(full.node.missions().plans().items(t).is_empty());
    }
    assert_eq!(full.node.fence().zone_count(), 0);
    assert_eq!(*full.node.settings(), before);
}

/// A plan payload from `(MAV_MISSION_TYPE, items)` sections, items as the record stores them.
fn plans_record(sections: &[(u8, Vec<[u8; ITEM_LEN]>)]) -> Vec<u8> {
    let mut p = Vec::new();
    for (t, items) in sections {
        p.push(*t);
        p.extend_from_slice(&(items.len() as u16).to_le_bytes());
        for it in items {
            p.extend_from_slice(it);
        }
    }
    let mut out = vec![0u8; p.len() + OVERHEAD];
    encode_record(RecordKind::Plans, &p, &mut out).unwrap();
    out
}

/// The stored form of one item: command, frame, autocontinue, params, x, y, z.
fn stored(cmd: u16, frame: u8, p: [f32; 4], x: i32, y: i32, z: f32) -> [u8; ITEM_LEN] {
    let mut b = [0u8; ITEM_LEN];
    b[0..2].copy_from_slice(&cmd.to_le_bytes());
    b[2] = frame;
    b[3] = 1;
    for (i, v) in p.iter().enumerate() {
        b[4 + 4 * i..8 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    b[20..24].copy_from_slice(&x.to_le_bytes());
    b[24..28].copy_from_slice(&y.to_le_bytes());
    b[28..32].copy_from_slice(&z.to_le_bytes());
    b
}

#[test]
fn a_stored_plan_never_bypasses_the_upload_checks() {
    let (x, y) = GeoOrigin::default().global_from_ned(5.0, 0.0);
    let good_wp = stored(16, 6, [0.0; 4], x, y, 3.0);
    let bad_lat = stored(16, 6, [0.0; 4], 950_000_000, y, 3.0);
    let jump_nowhere = stored(177, 2, [7.0, 1.0, 0.0, 0.0], 0, 0, 0.0);
    let rally_in_mission = stored(5100, 6, [0.0; 4], x, y, 3.0);
    let circle = stored(5003, 6, [50.0, 0.0, 0.0, 0.0], x, y, 0.0);
    let open_polygon = stored(5001, 6, [4.0, 0.0, 0.0, 0.0], x, y, 0.0);
    let cases: Vec<(Vec<[u8; ITEM_LEN]>, MissionResult)> = vec![
        (vec![good_wp, bad_lat], MissionResult::InvalidParam5X),
        (vec![good_wp, jump_nowhere], MissionResult::InvalidParam1),
        (vec![rally_in_mission], MissionResult::Error),
        (vec![good_wp; 101], MissionResult::NoSpace),
    ];
    for (items, why) in cases {
        let mut g = uploaded();
        let before = download(&mut g, T_MISSION);
        // The fence section is good and goes in; the mission is refused, the old one stays.
        let record = plans_record(&[(0, items), (1, vec![circle])]);
        g.inbox.clear();
        let r = g.node.load_plans(&record).unwrap();
        assert_eq!(r.plans[0], Err(why));
        assert_eq!(r.plans[1], Ok(1));
        assert_eq!(r.plans[2], Ok(2), "absent from the record: kept");
        assert_eq!(r.refused(), 1);
        g.collect();
        assert!(status_texts(&g)
            .iter()
            .any(|(_, t)| t == "Stored mission plan refused by the checks"));
        let after = download(&mut g, T_MISSION);
        assert_eq!(before.0, after.0);
        assert_eq!(fields(&before.1), fields(&after.1));
        assert_eq!(g.node.fence().zone_count(), 1);
    }
    // A polygon whose vertex run is short is refused as a fence.
    let mut g = Gcs::new();
    let r = g
        .node
        .load_plans(&plans_record(&[(1, vec![open_polygon; 3])]))
        .unwrap();
    assert_eq!(r.plans[1], Err(MissionResult::Error));
    assert_eq!(g.node.fence().zone_count(), 0);
}

#[test]
fn a_corrupt_plan_record_changes_nothing_and_says_so() {
    let g = uploaded();
    let record = saved_plans(&g);
    let mut node = smh_firmware::node::Node::new(1, GeoOrigin::default(), Settings::default());
    for byte in 0..record.len() {
        for bit in 0..8 {
            let mut bad = record.clone();
            bad[byte] ^= 1 << bit;
            assert!(node.load_plans(&bad).is_err(), "byte {byte} bit {bit}");
            for t in MissionType::ALL {
                assert!(node.missions().plans().items(t).is_empty());
            }
        }
    }
    // Intact records with a payload that does not parse: an unknown plan type, a type twice,
    // a count beyond the bytes, bytes after the last plan.
    let one = stored(20, 2, [0.0; 4], 0, 0, 0.0);
    let mut extra = plans_record(&[(0, vec![one])]);
    let mut payload = extra[8..extra.len() - 4].to_vec();
    payload.push(0);
    extra = vec![0u8; payload.len() + OVERHEAD];
    encode_record(RecordKind::Plans, &payload, &mut extra).unwrap();
    let mut short = plans_record(&[(0, vec![one, one])]);
    let mut payload = short[8..short.len() - 4].to_vec();
    payload[1] = 3;
    short = vec![0u8; payload.len() + OVERHEAD];
    encode_record(RecordKind::Plans, &payload, &mut short).unwrap();
    for bad in [
        plans_record(&[(3, vec![one])]),
        plans_record(&[(0, vec![one]), (0, vec![one])]),
        short,
        extra,
    ] {
        let mut fresh = Gcs::new();
        fresh.inbox.clear();
        assert_eq!(fresh.node.load_plans(&bad), Err(StorageError::BadPayload));
        assert!(fresh.node.missions().plans().mission.is_empty());
        fresh.collect();
        assert!(status_texts(&fresh)
            .iter()
            .any(|(_, t)| t == "Stored plans bad (bad payload): defaults"));
    }
}

// ------------------------------------------------------------------------------ storage

#[test]
fn records_round_trip_through_a_ram_storage() {
    let mut g = uploaded();
    param_set(&mut g, "SMH_KP_X", 2.5);
    let mut store = RamStorage::<8192>::new();
    let mut buf = vec![0u8; smh_firmware::storage::MAX_RECORD_LEN];
    for kind in RecordKind::ALL {
        let n = g.node.save_record(kind, &mut buf).unwrap();
        assert!(n <= kind.max_len());
        store.save(kind, &buf[..n]).unwrap();
    }
    let mut fresh = Gcs::new();
    for kind in RecordKind::ALL {
        let n = store.load(kind, &mut buf).unwrap().expect("stored");
        let loaded = fresh.node.load_record(kind, &buf[..n]).unwrap();
        assert!(!loaded.skipped_any());
    }
    assert_eq!(fresh.node.settings(), g.node.settings());
    assert_eq!(
        fresh.node.missions().plans().mission.opaque_id,
        g.node.missions().plans().mission.opaque_id
    );
    // A bit flipped in the storage: the record is refused, the node stays on its defaults.
    // (A storage holding the plans last.)
    let mut store = RamStorage::<8192>::new();
    for kind in [RecordKind::Params, RecordKind::Plans] {
        let n = g.node.save_record(kind, &mut buf).unwrap();
        store.save(kind, &buf[..n]).unwrap();
    }
    let last = store.used() - 10;
    store.bytes_mut()[last] ^= 0x10;
    let mut again = Gcs::new();
    let n = store.load(RecordKind::Plans, &mut buf).unwrap().unwrap();
    assert_eq!(
        again.node.load_record(RecordKind::Plans, &buf[..n]),
        Err(StorageError::BadChecksum)
    );
    assert!(again.node.missions().plans().mission.is_empty());
}

#[test]
fn record_sizes() {
    // The default parameter table, and a full 100-item mission.
    let g = Gcs::new();
    let params = saved_params(&g);
    let names: usize = PARAMS.iter().map(|p| p.name.len()).sum();
    assert_eq!(params.len(), OVERHEAD + 2 + PARAMS.len() * 6 + names);
    assert!(params.len() <= PARAMS_RECORD_MAX);
    let mut g = Gcs::new();
    let items: Vec<It> = (0..100)
        .map(|i| wp((i % 10) as f32 * 3.0, (i / 10) as f32 * 3.0, 3.0))
        .collect();
    assert_eq!(
        upload(&mut g, T_MISSION, &items).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let plans = saved_plans(&g);
    assert_eq!(plans.len(), OVERHEAD + 9 + 100 * ITEM_LEN);
    eprintln!(
        "record sizes: default params {} bytes ({} parameters), 100-item mission {} bytes, max params {} plans {}",
        params.len(),
        PARAMS.len(),
        plans.len(),
        PARAMS_RECORD_MAX,
        PLANS_RECORD_MAX
    );
    let mut fresh = Gcs::new();
    assert_eq!(fresh.node.load_plans(&plans).unwrap().plans[0], Ok(100));
    assert_eq!(
        fields(&download(&mut fresh, T_MISSION).1),
        fields(&download(&mut g, T_MISSION).1)
    );
}

// ------------------------------------------------------------------------------ never panics

mod arbitrary_bytes {
    use super::*;
    use proptest::prelude::*;
    use smh_firmware::node::Node;

    fn node() -> Node {
        Node::new(1, GeoOrigin::default(), Settings::default())
    }

    /// A payload wrapped in an intact record, so the payload parsers see it.
    fn wrapped(kind: RecordKind, payload: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; payload.len() + OVERHEAD];
        encode_record(kind, payload, &mut out).unwrap();
        out
    }

    /// Parameter entries with real names and any type byte and value.
    fn entries() -> impl Strategy<Value = Vec<u8>> {
        prop::collection::vec((0..PARAMS.len(), any::<u8>(), any::<u32>()), 0..80).prop_map(|v| {
            let mut p = (v.len() as u16).to_le_bytes().to_vec();
            for (i, t, bits) in v {
                let name = PARAMS[i].name.as_bytes();
                p.push(name.len() as u8);
                p.extend_from_slice(name);
                p.push(if t % 2 == 0 {
                    PARAMS[i].kind.mav_type()
                } else {
                    t
                });
                p.extend_from_slice(&bits.to_le_bytes());
            }
            p
        })
    }

    /// Plan sections with plausible items: known commands and frames, edge-case values.
    fn plan_sections() -> impl Strategy<Value = Vec<u8>> {
        let cmd = prop::sample::select(vec![
            16u16, 17, 19, 20, 21, 22, 93, 177, 178, 5001, 5002, 5003, 5004, 5100, 31100, 999,
        ]);
        let frame = prop::sample::select(vec![0u8, 2, 3, 5, 6, 9]);
        let value = prop::sample::select(vec![
            0.0f32,
            1.0,
            2.0,
            3.0,
            4.0,
            -1.0,
            0.5,
            50.0,
            1e9,
            f32::NAN,
            f32::INFINITY,
        ]);
        let (x0, y0) = GeoOrigin::default().global_from_ned(0.0, 0.0);
        let item = (
            cmd,
            frame,
            prop::array::uniform4(value),
            -2000i32..2000,
            -2000i32..2000,
        )
            .prop_map(move |(c, f, p, dx, dy)| stored(c, f, p, x0 + dx, y0 + dy, 3.0));
        prop::collection::vec((0u8..3, prop::collection::vec(item, 0..12)), 0..3).prop_map(|v| {
            let mut p = Vec::new();
            let mut seen = [false; 3];
            for (t, items) in v {
                if std::mem::replace(&mut seen[t as usize], true) {
                    continue;
                }
                p.push(t);
                p.extend_from_slice(&(items.len() as u16).to_le_bytes());
                for it in items {
                    p.extend_from_slice(&it);
                }
            }
            p
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn stored_plans_in_force_always_pass_the_upload_checks(payload in plan_sections()) {
            use smh_firmware::mission::{check_item, check_plan};
            let mut n = node();
            let r = n.load_plans(&wrapped(RecordKind::Plans, &payload)).unwrap();
            for t in MissionType::ALL {
                let items = n.missions().plans().items(t);
                prop_assert_eq!(r.plans[t.index()].is_ok(), r.plans[t.index()] == Ok(items.len() as u16));
                prop_assert!(items.iter().all(|it| check_item(t, it).is_ok()));
                prop_assert!(check_plan(t, items).is_ok());
            }
            for i in 1..5 {
                n.tick(i * 10_000, &smh_firmware::VehicleState::at_rest(Default::default(), 0.0));
            }
        }

        #[test]
        fn raw_bytes_are_refused_without_a_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
            let mut n = node();
            for kind in RecordKind::ALL {
                prop_assert!(n.load_record(kind, &bytes).is_err());
            }
            prop_assert_eq!(*n.settings(), Settings::default());
        }

        #[test]
        fn any_payload_in_an_intact_record_never_panics(
            payload in prop::collection::vec(any::<u8>(), 0..1200)
        ) {
            let mut n = node();
            let _ = n.load_record(RecordKind::Params, &wrapped(RecordKind::Params, &payload));
            let _ = n.load_record(RecordKind::Plans, &wrapped(RecordKind::Plans, &payload));
            let l = n.settings().controller.limits;
            prop_assert!(l.thrust_min < l.thrust_max);
            n.tick(10_000, &smh_firmware::VehicleState::at_rest(Default::default(), 0.0));
        }

        #[test]
        fn stored_values_go_through_the_table_checks(payload in entries()) {
            let mut n = node();
            let r = n.load_params(&wrapped(RecordKind::Params, &payload)).unwrap();
            prop_assert_eq!(r.unknown, 0);
            // Whatever went in is a state PARAM_SET could reach: every value in its range.
            let s = n.settings();
            for (i, def) in PARAMS.iter().enumerate() {
                let v = s.get(i).unwrap();
                prop_assert!(v.is_finite() && v >= def.min - 1e-3 * def.min.abs().max(1.0)
                    && v <= def.max + 1e-3 * def.max.abs().max(1.0), "{} = {}", def.name, v);
            }
            let l = s.controller.limits;
            prop_assert!(l.thrust_min < l.thrust_max);
        }
    }
}
