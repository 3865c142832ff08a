//! Property tests of the node: arbitrary byte streams, and arbitrary well-formed messages with
//! any field values (NaN, Inf, extremes), never panic it, and never make the controller's
//! command or any telemetry field non-finite.

mod common;

use common::*;
use proptest::prelude::*;
use smh_dialect::smh::*;

/// Every float of every message the vehicle sent, via the decoded messages' Debug output
/// (which prints NaN and inf literally).
fn assert_telemetry_finite(g: &Gcs) {
    for (_, m) in &g.inbox {
        let text = format!("{m:?}");
        assert!(
            !text.contains("NaN") && !text.contains("inf"),
            "non-finite telemetry: {text}"
        );
    }
}

fn tick_checked(g: &mut Gcs, n: usize) {
    for _ in 0..n {
        let out = g.tick_output();
        assert!(
            out.command.is_finite(),
            "non-finite command {:?}",
            out.command
        );
        if let Some(f) = g.node.last_flight_output() {
            assert!(f.reference.is_finite());
        }
    }
    assert_telemetry_finite(g);
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -100.0f32..100.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => Just(-f32::MAX),
        1 => Just(f32::MIN_POSITIVE),
        1 => Just(0.0f32),
        1 => Just(1.0f32),
        1 => Just(21196.0f32),
        1 => any::<f32>(),
    ]
}

fn any_command() -> impl Strategy<Value = MavCmd> {
    prop_oneof![
        Just(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        Just(MavCmd::MAV_CMD_DO_SET_MODE),
        Just(MavCmd::MAV_CMD_NAV_TAKEOFF),
        Just(MavCmd::MAV_CMD_NAV_LAND),
        Just(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH),
        Just(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
        Just(MavCmd::MAV_CMD_REQUEST_MESSAGE),
        Just(MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY),
        Just(MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN),
    ]
}

fn any_param_name() -> impl Strategy<Value = [u8; 16]> {
    let names = smh_firmware::params::PARAMS
        .iter()
        .map(|p| p.name)
        .collect::<Vec<_>>();
    prop_oneof![
        3 => proptest::sample::select(names).prop_map(|n| {
            let mut id = [0u8; 16];
            id[..n.len()].copy_from_slice(n.as_bytes());
            id
        }),
        1 => any::<[u8; 16]>(),
    ]
}

fn any_message() -> impl Strategy<Value = MavMessage> {
    let command = (
        any_command(),
        proptest::array::uniform7(any_f32()),
        0u8..3,
        0u8..3,
    )
        .prop_map(|(command, p, ts, tc)| command_long(command, p, ts, tc));
    let mode = (0u32..8, 0u32..8).prop_map(|(main, sub)| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 129.0,
            param2: main as f32,
            param3: sub as f32,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    });
    let setpoint = (
        proptest::array::uniform11(any_f32()),
        any::<u16>(),
        prop_oneof![
            Just(MavFrame::MAV_FRAME_LOCAL_NED),
            Just(MavFrame::MAV_FRAME_BODY_FRD)
        ],
    )
        .prop_map(|(v, mask, frame)| {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: v[0],
                y: v[1],
                z: v[2],
                vx: v[3],
                vy: v[4],
                vz: v[5],
                afx: v[6],
                afy: v[7],
                afz: v[8],
                yaw: v[9],
                yaw_rate: v[10],
                type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                target_system: 1,
                target_component: 1,
                coordinate_frame: frame,
            })
        });
    let param_set = (
        any_param_name(),
        any_f32(),
        prop_oneof![
            Just(MavParamType::MAV_PARAM_TYPE_REAL32),
            Just(MavParamType::MAV_PARAM_TYPE_INT32),
            Just(MavParamType::MAV_PARAM_TYPE_UINT8)
        ],
    )
        .prop_map(|(id, v, t)| {
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: v,
                target_system: 1,
                target_component: 1,
                param_id: id.into(),
                param_type: t,
            })
        });
    let param_read = (any_param_name(), any::<i16>()).prop_map(|(id, index)| {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: id.into(),
        })
    });
    prop_oneof![
        4 => command,
        3 => mode,
        4 => setpoint,
        2 => param_set,
        1 => param_read,
        1 => Just(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 })),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, .. ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_never_reach_the_outputs(
        chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..400), 1..20),
        stream in any::<bool>(),
    ) {
        let mut g = Gcs::new();
        for c in &chunks {
            if stream {
                g.node.receive_stream(1, c, g.now_us);
            } else {
                g.node.receive_datagram(0, c, g.now_us);
            }
            tick_checked(&mut g, 2);
        }
        // Still alive: a command is answered.
        prop_assert_eq!(g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), MavResult::MAV_RESULT_ACCEPTED);
    }

    #[test]
    fn arbitrary_messages_never_make_the_command_or_telemetry_non_finite(
        msgs in proptest::collection::vec((any_message(), 0usize..30), 1..40),
    ) {
        let mut g = Gcs::new();
        // Start armed and flying part of the time, so the in-air paths are exercised too.
        if msgs.len() % 2 == 0 {
            g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
            g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7);
            tick_checked(&mut g, 300);
        }
        for (m, ticks) in &msgs {
            g.send(m);
            tick_checked(&mut g, *ticks);
        }
        tick_checked(&mut g, 200);
        let h = g.next_heartbeat();
        prop_assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    }
}
