//! Property test of the mission service: any sequence of mission messages (valid, invalid,
//! legacy, interleaved from two clients, with time passing) never panics the node, never
//! leaves a half-written or invalid plan in force, and changes a plan only with an ACCEPTED
//! MISSION_ACK carrying the new plan's opaque id.

mod common;

use common::*;
use proptest::prelude::*;
use smh_dialect::smh::*;
use smh_dialect::MessageData;
use smh_firmware::link::Encoder;
use smh_firmware::mission::{check_item, check_plan, opaque_id, MissionType};

#[derive(Clone, Debug)]
enum Op {
    Count {
        who: u8,
        t: u8,
        n: u16,
    },
    Item {
        who: u8,
        t: u8,
        seq: u16,
        legacy: bool,
        cmd: u16,
        frame: u8,
        p: [f32; 4],
        x: i32,
        y: i32,
        z: f32,
    },
    Request {
        who: u8,
        t: u8,
        seq: u16,
        legacy: bool,
    },
    List {
        who: u8,
        t: u8,
    },
    Ack {
        who: u8,
        t: u8,
    },
    Clear {
        who: u8,
        t: u8,
    },
    SetCurrent {
        seq: u16,
    },
    Start,
    Ticks(u16),
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -50.0f32..50.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(0.0f32),
        1 => Just(1.0f32),
        1 => Just(4.0f32),
        1 => any::<f32>(),
    ]
}

fn mission_type() -> impl Strategy<Value = u8> {
    prop_oneof![6 => 0u8..3, 1 => Just(255u8), 1 => any::<u8>()]
}

fn command() -> impl Strategy<Value = u16> {
    prop_oneof![
        8 => prop::sample::select(vec![16u16, 17, 19, 20, 21, 22, 93, 177, 178, 31100, 5001, 5002, 5003, 5004, 5100]),
        1 => any::<u16>(),
    ]
}

fn lat() -> impl Strategy<Value = i32> {
    prop_oneof![4 => 473_970_000i32..473_990_000, 1 => any::<i32>(), 1 => Just(0)]
}

fn lon() -> impl Strategy<Value = i32> {
    prop_oneof![4 => 85_450_000i32..85_460_000, 1 => any::<i32>(), 1 => Just(0)]
}

fn op() -> impl Strategy<Value = Op> {
    let who = prop_oneof![4 => Just(0u8), 1 => Just(1u8)];
    prop_oneof![
        3 => (who.clone(), mission_type(), prop_oneof![4 => 0u16..5, 1 => any::<u16>()])
            .prop_map(|(who, t, n)| Op::Count { who, t, n }),
        8 => (
            who.clone(),
            mission_type(),
            0u16..8,
            any::<bool>(),
            command(),
            prop_oneof![6 => prop::sample::select(vec![0u8, 2, 3, 5, 6]), 1 => any::<u8>()],
            [any_f32(), any_f32(), any_f32(), any_f32()],
            lat(),
            lon(),
            any_f32(),
        )
            .prop_map(|(who, t, seq, legacy, cmd, frame, p, x, y, z)| Op::Item {
                who, t, seq, legacy, cmd, frame, p, x, y, z
            }),
        // Well-formed items (a waypoint, or a rally point), so uploads complete often.
        8 => (who.clone(), prop::sample::select(vec![0u8, 2]), 0u16..4, any::<bool>(), lat(), 0.0f32..20.0)
            .prop_map(|(who, t, seq, legacy, x, z)| Op::Item {
                who, t, seq, legacy,
                cmd: if t == 0 { 16 } else { 5100 },
                frame: if legacy { 3 } else { 6 },
                p: [0.0, 1.0, 0.0, f32::NAN],
                x: x.clamp(473_970_000, 473_990_000),
                y: 85_455_000,
                z,
            }),
        1 => (who.clone(), mission_type(), 0u16..10, any::<bool>())
            .prop_map(|(who, t, seq, legacy)| Op::Request { who, t, seq, legacy }),
        1 => (who.clone(), mission_type()).prop_map(|(who, t)| Op::List { who, t }),
        1 => (who.clone(), mission_type()).prop_map(|(who, t)| Op::Ack { who, t }),
        1 => (who, mission_type()).prop_map(|(who, t)| Op::Clear { who, t }),
        1 => (0u16..10).prop_map(|seq| Op::SetCurrent { seq }),
        1 => Just(Op::Start),
        2 => (1u16..700).prop_map(Op::Ticks),
    ]
}

/// A frame from client `who` (0: the test GCS 245/190, 1: another one 7/1) with a raw payload,
/// so unknown commands, frames and types go on the wire as they are.
fn raw(who: u8, id: u32, crc: u8, payload: &[u8]) -> Vec<u8> {
    let (sys, comp) = if who == 0 {
        (GCS_SYS, GCS_COMP)
    } else {
        (7, 1)
    };
    let mut enc = Encoder::new(sys, comp);
    let mut out = [0u8; 300];
    let n = enc
        .encode_payload(id, crc, payload, &mut out)
        .expect("encodes");
    out[..n].to_vec()
}

#[allow(deprecated)]
fn wire(op: &Op) -> Option<Vec<u8>> {
    Some(match *op {
        Op::Count { who, t, n } => {
            let mut p = [0u8; 9];
            p[0..2].copy_from_slice(&n.to_le_bytes());
            p[2] = 1;
            p[3] = 1;
            p[4] = t;
            raw(
                who,
                MISSION_COUNT_DATA::ID,
                MISSION_COUNT_DATA::EXTRA_CRC,
                &p,
            )
        }
        Op::Item {
            who,
            t,
            seq,
            legacy,
            cmd,
            frame,
            p: params,
            x,
            y,
            z,
        } => {
            let mut p = [0u8; 38];
            for (i, v) in params.iter().enumerate() {
                p[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
            }
            if legacy {
                p[16..20].copy_from_slice(&(x as f32 * 1e-7).to_le_bytes());
                p[20..24].copy_from_slice(&(y as f32 * 1e-7).to_le_bytes());
            } else {
                p[16..20].copy_from_slice(&x.to_le_bytes());
                p[20..24].copy_from_slice(&y.to_le_bytes());
            }
            p[24..28].copy_from_slice(&z.to_le_bytes());
            p[28..30].copy_from_slice(&seq.to_le_bytes());
            p[30..32].copy_from_slice(&cmd.to_le_bytes());
            p[32] = 1;
            p[33] = 1;
            p[34] = frame;
            p[36] = 1;
            p[37] = t;
            let (id, crc) = if legacy {
                (MISSION_ITEM_DATA::ID, MISSION_ITEM_DATA::EXTRA_CRC)
            } else {
                (MISSION_ITEM_INT_DATA::ID, MISSION_ITEM_INT_DATA::EXTRA_CRC)
            };
            raw(who, id, crc, &p)
        }
        Op::Request {
            who,
            t,
            seq,
            legacy,
        } => {
            let mut p = [0u8; 5];
            p[0..2].copy_from_slice(&seq.to_le_bytes());
            p[2] = 1;
            p[3] = 1;
            p[4] = t;
            let (id, crc) = if legacy {
                (MISSION_REQUEST_DATA::ID, MISSION_REQUEST_DATA::EXTRA_CRC)
            } else {
                (
                    MISSION_REQUEST_INT_DATA::ID,
                    MISSION_REQUEST_INT_DATA::EXTRA_CRC,
                )
            };
            raw(who, id, crc, &p)
        }
        Op::List { who, t } => raw(
            who,
            MISSION_REQUEST_LIST_DATA::ID,
            MISSION_REQUEST_LIST_DATA::EXTRA_CRC,
            &[1, 1, t],
        ),
        Op::Ack { who, t } => raw(
            who,
            MISSION_ACK_DATA::ID,
            MISSION_ACK_DATA::EXTRA_CRC,
            &[1, 1, 15, t, 0, 0, 0, 0],
        ),
        Op::Clear { who, t } => raw(
            who,
            MISSION_CLEAR_ALL_DATA::ID,
            MISSION_CLEAR_ALL_DATA::EXTRA_CRC,
            &[1, 1, t],
        ),
        Op::SetCurrent { seq } => {
            let s = seq.to_le_bytes();
            raw(
                0,
                MISSION_SET_CURRENT_DATA::ID,
                MISSION_SET_CURRENT_DATA::EXTRA_CRC,
                &[s[0], s[1], 1, 1],
            )
        }
        _ => return None,
    })
}

fn snapshot(g: &Gcs) -> [(u32, usize); 3] {
    let p = g.node.missions().plans();
    [
        (p.mission.opaque_id, p.mission.len()),
        (p.fence.opaque_id, p.fence.len()),
        (p.rally.opaque_id, p.rally.len()),
    ]
}

fn check_plans(g: &Gcs) {
    let plans = g.node.missions().plans();
    for t in MissionType::ALL {
        let items = plans.items(t);
        assert!(items.len() <= t.capacity());
        for it in items {
            assert_eq!(
                check_item(t, it),
                Ok(()),
                "{t:?} plan holds an invalid item {it:?}"
            );
        }
        assert_eq!(
            check_plan(t, items),
            Ok(()),
            "{t:?} plan fails the whole-plan check"
        );
        assert_eq!(plans.opaque_id(t), opaque_id(items), "{t:?} opaque id");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn mission_messages_never_panic_nor_leave_a_half_plan(ops in prop::collection::vec(op(), 1..120)) {
        let mut g = Gcs::new();
        for op in &ops {
            let before = snapshot(&g);
            g.inbox.clear();
            match op {
                Op::Ticks(n) => g.ticks(*n as usize),
                Op::Start => {
                    g.send(&command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], 1, 1));
                }
                _ => {
                    let bytes = wire(op).unwrap();
                    g.send_bytes(&bytes);
                }
            }
            check_plans(&g);
            let after = snapshot(&g);
            for (i, t) in MissionType::ALL.iter().enumerate() {
                if before[i] == after[i] || after[i].1 == 0 {
                    continue; // unchanged, or cleared (COUNT 0 / CLEAR_ALL)
                }
                // A new non-empty plan: only with an ACCEPTED ack carrying its id.
                let acked = g.messages(|m| match m {
                    MavMessage::MISSION_ACK(a) => Some(a.clone()),
                    _ => None,
                }).iter().any(|a| a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED
                    && a.mission_type as u8 == *t as u8 && a.opaque_id == after[i].0);
                prop_assert!(acked, "{t:?} plan changed without its ACCEPTED ack: {op:?}");
            }
            if let Some(f) = g.node.last_flight_output() {
                prop_assert!(f.reference.is_finite());
            }
        }
    }
}
