//! Hardware in the loop at the node: SMH_HIL_STATE in (bit-exact f32 state), the board's
//! lockstep tick, SMH_ACTUATORS out as the reply.

use nalgebra::{Vector2, Vector3};
use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion};
use smh_firmware::node::{GeoOrigin, Node};
use smh_firmware::params::Settings;
use smh_firmware::VehicleState;

fn hil_frame(time_usec: u64, s: &VehicleState) -> Vec<u8> {
    let servo = s.servo.map(|v| [v.x, v.y]).unwrap_or([f32::NAN; 2]);
    let msg = MavMessage::SMH_HIL_STATE(SMH_HIL_STATE_DATA {
        time_usec,
        pos: s.pos.into(),
        vel: s.vel.into(),
        eta: s.eta.into(),
        eta_dot: s.eta_dot.into(),
        servo,
    });
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    write_v2_msg(&mut wire, header, &msg).expect("encode");
    wire
}

fn sent(node: &mut Node) -> Vec<MavMessage> {
    let mut out = Vec::new();
    loop {
        let mut buf = [0u8; 1500];
        let n = node.transmit(&mut buf);
        if n == 0 {
            return out;
        }
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
            out.push(m);
        }
    }
}

fn odd_state() -> VehicleState {
    VehicleState {
        pos: Vector3::new(1.234_567_8, -0.000_123_4, 2.5e-7),
        vel: Vector3::new(0.1, -0.2, 1e-6),
        eta: Vector3::new(0.01, -0.02, 1.047),
        eta_dot: Vector3::new(1e-5, 0.3, -0.4),
        servo: Some(Vector2::new(0.003, -0.004)),
    }
}

#[test]
fn hil_state_arrives_bit_exact_split_across_uart_reads_and_is_taken_once() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    assert_eq!(node.take_hil_state(), None);
    let s = odd_state();
    let wire = hil_frame(1_230_000, &s);
    // A UART delivers the frame in pieces.
    for chunk in wire.chunks(7) {
        node.receive_stream(2, chunk, 0);
    }
    assert_eq!(node.take_hil_state(), Some((1_230_000, s)));
    assert_eq!(node.take_hil_state(), None);
}

#[test]
fn unmeasured_servo_is_nan_on_the_wire_and_none_in_the_state_and_newer_states_win() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut s = odd_state();
    s.servo = None;
    node.receive_stream(0, &hil_frame(10_000, &odd_state()), 0);
    node.receive_stream(0, &hil_frame(20_000, &s), 0);
    assert_eq!(node.take_hil_state(), Some((20_000, s)));
}

#[test]
fn reply_is_smh_actuators_with_the_tick_time_the_applied_output_and_motors_off_flag() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let s = VehicleState::at_rest(Vector3::zeros(), 0.3);
    node.receive_stream(0, &hil_frame(40_000, &s), 0);
    let (t, st) = node.take_hil_state().unwrap();
    let out = node.tick(t, &st);
    node.queue_hil_reply();
    let msgs = sent(&mut node);
    let MavMessage::SMH_ACTUATORS(a) = msgs.last().expect("a reply") else {
        panic!("the reply comes last: {:?}", msgs.last());
    };
    assert_eq!(a.time_boot_ms, 40);
    assert!(!out.motors_on);
    assert!(a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF));
    assert!(a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY));
    // The telemetry stream's SMH_ACTUATORS (if any this tick) does not carry the reply flag.
    assert!(msgs[..msgs.len() - 1].iter().all(|m| !matches!(m,
        MavMessage::SMH_ACTUATORS(a) if a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY))));
    assert_eq!(
        (a.t1, a.l_x, a.l_y, a.m_psi),
        (
            out.command.thrust,
            out.command.l_x,
            out.command.l_y,
            out.command.m_psi
        )
    );
}

#[test]
fn a_hil_driven_tick_gives_exactly_the_in_process_output_when_armed() {
    let settings = Settings::default();
    let mut hil = Node::new(1, GeoOrigin::default(), settings);
    let mut sitl = Node::new(1, GeoOrigin::default(), settings);
    let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 21196.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let mut wire = Vec::new();
    write_v2_msg(&mut wire, MavHeader::default(), &arm).unwrap();
    let mut s = odd_state();
    for k in 1..=50u64 {
        let now = k * 10_000;
        if k == 2 {
            hil.receive_stream(0, &wire, now);
            sitl.receive_datagram(0, &wire, now);
        }
        s.pos.z += 0.001;
        hil.receive_stream(1, &hil_frame(now, &s), now);
        let (t, st) = hil.take_hil_state().unwrap();
        let a = hil.tick(t, &st);
        hil.queue_hil_reply();
        let b = sitl.tick(now, &s);
        assert_eq!(a, b, "tick {k}");
        let reply = sent(&mut hil)
            .into_iter()
            .filter_map(|m| match m {
                MavMessage::SMH_ACTUATORS(a)
                    if a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY) =>
                {
                    Some(a)
                }
                _ => None,
            })
            .next_back()
            .expect("reply");
        assert_eq!(reply.time_boot_ms, (now / 1000) as u32);
        assert_eq!(reply.t1, b.command.thrust);
        assert_eq!(reply.l_x, b.command.l_x);
        assert_eq!(
            reply
                .limits
                .contains(SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF),
            !b.motors_on
        );
        let _ = sent(&mut sitl);
    }
    assert!(hil.flight().armed());
}

#[test]
fn a_board_node_with_a_small_queue_is_smaller_and_still_answers() {
    let small = core::mem::size_of::<Node<16>>();
    let default = core::mem::size_of::<Node>();
    assert!(default - small >= 16 * 280, "{small} vs {default}");
    let mut node = Node::<16>::with_queue(1, GeoOrigin::default(), Settings::default());
    let s = VehicleState::at_rest(Vector3::zeros(), 0.0);
    node.receive_stream(0, &hil_frame(10_000, &s), 0);
    let (t, st) = node.take_hil_state().unwrap();
    node.tick(t, &st);
    node.queue_hil_reply();
    let mut buf = [0u8; 1500];
    let mut all = Vec::new();
    loop {
        let n = node.transmit(&mut buf);
        if n == 0 {
            break;
        }
        all.extend_from_slice(&buf[..n]);
    }
    let mut r = MavlinkReader::new(&all[..]);
    let mut replies = 0;
    while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
        if matches!(m, MavMessage::SMH_ACTUATORS(a) if a.limits.contains(SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY))
        {
            replies += 1;
        }
    }
    assert_eq!(replies, 1);
}

fn frame_of(msg: &MavMessage) -> Vec<u8> {
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    write_v2_msg(&mut wire, header, msg).expect("encode");
    wire
}

/// The four HIL messages that carry the vehicle's clock, stamped `t`.
fn stamped(t: u64) -> [(&'static str, Vec<u8>); 4] {
    [
        ("SMH_HIL_STATE", hil_frame(t, &odd_state())),
        (
            "HIL_SENSOR",
            frame_of(&MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
                time_usec: t,
                zacc: -9.8,
                fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
                ..Default::default()
            })),
        ),
        (
            "HIL_GPS",
            frame_of(&MavMessage::HIL_GPS(HIL_GPS_DATA {
                time_usec: t,
                fix_type: 3,
                eph: 50,
                epv: 80,
                ..Default::default()
            })),
        ),
        (
            "ATT_POS_MOCAP",
            frame_of(&MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
                time_usec: t,
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            })),
        ),
    ]
}

#[test]
fn a_far_future_or_backward_hil_stamp_is_refused_counted_and_leaves_the_clock_alone() {
    // Over a UART stream (a board) and over datagrams (SITL's links), for each message kind.
    for stream in [true, false] {
        for k in 0..4 {
            let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
            let feed = |node: &mut Node, bytes: &[u8], now: u64| {
                if stream {
                    node.receive_stream(0, bytes, now);
                } else {
                    node.receive_datagram(0, bytes, now);
                }
            };
            // The vehicle at 100 s of lockstep, its first stamp taken 1.5 s before (what that
            // sample made the node say is out of the STATUSTEXT limiter's second by now).
            feed(&mut node, &stamped(98_500_000)[k].1, 98_500_000);
            node.tick(100_000_000, &odd_state());
            let _ = node.take_hil_state();
            let _ = node.take_hil_sensor_tick();
            let _ = sent(&mut node);
            let (name, _) = &stamped(0)[k];
            for (bad, why) in [
                (u64::MAX - 5, "too far ahead"),
                (101_000_001, "too far ahead"),
                (98_999_999, "went back"),
            ] {
                let before = node.stats().stamps_refused;
                feed(&mut node, &stamped(bad)[k].1, 100_000_000);
                assert_eq!(node.stats().stamps_refused, before + 1, "{name} at {bad}");
                assert_eq!(node.take_hil_state(), None, "{name} at {bad}");
                assert_eq!(node.take_hil_sensor_tick(), None, "{name} at {bad}");
                let texts: Vec<String> = sent(&mut node)
                    .iter()
                    .filter_map(|m| match m {
                        MavMessage::STATUSTEXT(t) => Some(
                            String::from_utf8_lossy(&t.text[..])
                                .trim_end_matches('\0')
                                .to_string(),
                        ),
                        _ => None,
                    })
                    .collect();
                // One text a second at most: only the first of the three says it.
                if bad == u64::MAX - 5 {
                    assert_eq!(
                        texts,
                        vec![format!("HIL time stamp refused: {why}")],
                        "{name}"
                    );
                } else {
                    assert!(texts.is_empty(), "{name}: {texts:?}");
                }
            }
            // Timers unaffected: the next tick is at 100.01 s, the heartbeat keeps its pace
            // (one within the next second of ticks), and in-bound stamps still pass.
            feed(&mut node, &stamped(100_010_000)[k].1, 100_010_000);
            assert_eq!(node.stats().stamps_refused, 3, "{name}");
            let mut heartbeats = 0;
            for i in 1..=100u64 {
                node.tick(100_000_000 + i * 10_000, &odd_state());
                heartbeats += sent(&mut node)
                    .iter()
                    .filter(|m| matches!(m, MavMessage::HEARTBEAT(_)))
                    .count();
            }
            assert!(
                (1..=2).contains(&heartbeats),
                "{name}: {heartbeats} heartbeats in 1 s"
            );
        }
    }
}

#[test]
fn the_first_stamp_after_boot_picks_up_the_simulation_time_within_30_days() {
    // A board reset in the middle of a session: its clock is 0, the simulation's 1.23 s.
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    node.receive_stream(0, &hil_frame(1_230_000, &odd_state()), 0);
    assert_eq!(node.take_hil_state().map(|(t, _)| t), Some(1_230_000));
    // But not the end of the clock's range.
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    node.receive_stream(0, &hil_frame(u64::MAX, &odd_state()), 0);
    node.receive_stream(0, &hil_frame(30 * 86_400_000_000 + 1, &odd_state()), 0);
    assert_eq!(node.take_hil_state(), None);
    assert_eq!(node.stats().stamps_refused, 2);
}
