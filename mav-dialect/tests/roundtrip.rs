//! MAVLink 2 round trips of the SMH messages and of COMMAND_LONG carrying
//! MAV_CMD_SMH_FLY_TRAJECTORY, through both the enum path (`write_v2_msg` + `MavlinkReader`)
//! and the raw-frame path a no_std node uses (`MAVLinkV2MessageRaw` + `*_DATA::deser`).

use smh_dialect::smh::{
    MavCmd, MavMessage, SmhDecouplingMode, SmhLimitFlags, SmhTrajectory, COMMAND_LONG_DATA,
    SMH_ACTUATORS_DATA, SMH_CONTROLLER_DATA,
};
use smh_dialect::{
    calculate_crc, error::ParserError, write_v2_msg, MAVLinkV2MessageRaw, MavHeader, MavlinkReader,
    MavlinkVersion, Message, MessageData,
};

const HEADER: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 200,
};

fn actuators() -> SMH_ACTUATORS_DATA {
    SMH_ACTUATORS_DATA {
        time_boot_ms: 4_000_000_001,
        t1_cmd: 21.7,
        t1: 20.0,
        l_x_cmd: 0.031,
        l_x: 0.03,
        l_y_cmd: -0.042,
        l_y: -0.04,
        m_psi_cmd: -0.35,
        m_psi: -0.3,
        limits: SmhLimitFlags::SMH_LIMIT_FLAGS_THRUST
            | SmhLimitFlags::SMH_LIMIT_FLAGS_LX
            | SmhLimitFlags::SMH_LIMIT_FLAGS_LY
            | SmhLimitFlags::SMH_LIMIT_FLAGS_INPUT_FAULT,
    }
}

fn controller() -> SMH_CONTROLLER_DATA {
    SMH_CONTROLLER_DATA {
        time_boot_ms: 77,
        zeta: [0.1, -0.2, 0.3, -0.04, 0.05, -0.06],
        error: [1.0, 2.0, -3.0, 0.1, -0.2, 3.1],
        phi_ref: 0.02,
        theta_ref: -0.03,
        psi_ref: -1.2,
        robust: 1,
        decoupling: SmhDecouplingMode::SMH_DECOUPLING_MODE_PAPER,
        traj_id: SmhTrajectory::SMH_TRAJECTORY_REST_TO_REST,
        traj_progress: 0.5,
    }
}

fn fly_trajectory() -> COMMAND_LONG_DATA {
    COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY,
        confirmation: 0,
        param1: SmhTrajectory::SMH_TRAJECTORY_REST_TO_REST as u8 as f32,
        param2: 8.0,
        param3: f32::NAN,
        param4: 1.5,
        param5: 3.0,
        param6: -2.0,
        param7: -5.0,
    }
}

/// Enum path: `write_v2_msg` into a Vec, `MavlinkReader::read_message` back.
fn enum_round_trip(msg: &MavMessage) -> (MavHeader, MavMessage, Vec<u8>) {
    let mut wire = Vec::new();
    let n = write_v2_msg(&mut wire, HEADER, msg).expect("write");
    assert_eq!(n, wire.len());
    assert_eq!(wire[0], smh_dialect::MAV_STX_V2);
    let mut reader = MavlinkReader::new(&wire[..]);
    let (header, back) = reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .expect("read back");
    (header, back, wire)
}

/// Raw path: serialize one message's data into a frame, check the CRC with the per-message
/// CRC_EXTRA, decode only that message.
fn raw_round_trip<D: MessageData + PartialEq + std::fmt::Debug>(data: &D) -> D {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(HEADER, data);
    assert_eq!(raw.message_id(), D::ID);
    assert_eq!(raw.system_id(), HEADER.system_id);
    assert_eq!(raw.component_id(), HEADER.component_id);
    assert_eq!(raw.sequence(), HEADER.sequence);
    assert!(raw.has_valid_crc_with_extra_crc(D::EXTRA_CRC));
    assert!(raw.has_valid_crc::<MavMessage>());
    assert_eq!(MavMessage::extra_crc(D::ID), D::EXTRA_CRC);
    D::deser(MavlinkVersion::V2, raw.payload()).expect("deser")
}

#[test]
fn smh_actuators_round_trip() {
    let data = actuators();
    let (header, back, _) = enum_round_trip(&MavMessage::SMH_ACTUATORS(data.clone()));
    assert_eq!(header, HEADER);
    let MavMessage::SMH_ACTUATORS(back) = back else {
        panic!("wrong message {back:?}");
    };
    assert_eq!(back, data);
    assert_eq!(back.limits.bits(), 1 | 4 | 8 | 64);
    assert_eq!(raw_round_trip(&data), data);
    assert_eq!(SMH_ACTUATORS_DATA::ID, 52800);
    assert_eq!(smh_dialect::SMH_ACTUATORS_ID, SMH_ACTUATORS_DATA::ID);
    assert_eq!(SMH_ACTUATORS_DATA::NAME, "SMH_ACTUATORS");
    assert_eq!(SMH_ACTUATORS_DATA::ENCODED_LEN, 4 + 8 * 4 + 2);
}

#[test]
fn smh_controller_round_trip() {
    let data = controller();
    let (header, back, _) = enum_round_trip(&MavMessage::SMH_CONTROLLER(data.clone()));
    assert_eq!(header, HEADER);
    let MavMessage::SMH_CONTROLLER(back) = back else {
        panic!("wrong message {back:?}");
    };
    assert_eq!(back, data);
    assert_eq!(raw_round_trip(&data), data);
    assert_eq!(SMH_CONTROLLER_DATA::ID, 52801);
    assert_eq!(smh_dialect::SMH_CONTROLLER_ID, SMH_CONTROLLER_DATA::ID);
    assert_eq!(SMH_CONTROLLER_DATA::ENCODED_LEN, 4 + 6 * 4 * 2 + 4 * 4 + 3);
}

/// NaN != NaN, so compare COMMAND_LONG field by field.
fn assert_command_eq(a: &COMMAND_LONG_DATA, b: &COMMAND_LONG_DATA) {
    assert_eq!(a.command, b.command);
    assert_eq!(
        (a.target_system, a.target_component, a.confirmation),
        (b.target_system, b.target_component, b.confirmation)
    );
    let pa = [
        a.param1, a.param2, a.param3, a.param4, a.param5, a.param6, a.param7,
    ];
    let pb = [
        b.param1, b.param2, b.param3, b.param4, b.param5, b.param6, b.param7,
    ];
    for (i, (x, y)) in pa.iter().zip(pb.iter()).enumerate() {
        assert!(
            x.to_bits() == y.to_bits(),
            "param{} differs: {x} vs {y}",
            i + 1
        );
    }
}

#[test]
fn command_long_fly_trajectory_round_trip() {
    let data = fly_trajectory();
    let (_, back, wire) = enum_round_trip(&MavMessage::COMMAND_LONG(data.clone()));
    let MavMessage::COMMAND_LONG(back) = back else {
        panic!("wrong message {back:?}");
    };
    assert_command_eq(&back, &data);
    assert_eq!(back.command as u32, 31100);
    assert_eq!(
        smh_dialect::MAV_CMD_SMH_FLY_TRAJECTORY_ID as u32,
        MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY as u32
    );
    assert!(back.param3.is_nan());
    // The command id sits little-endian at payload offset 28 (after the seven floats).
    let payload = &wire[10..10 + wire[1] as usize];
    assert_eq!(u16::from_le_bytes([payload[28], payload[29]]), 31100);
    assert_command_eq(&raw_round_trip(&data), &data);
}

#[test]
fn truncated_payload_is_zero_filled() {
    // MAVLink 2 strips trailing zeros: a COMMAND_LONG with confirmation 0 and target 0/0
    // arrives short. deser must zero-fill it.
    let mut data = fly_trajectory();
    data.target_system = 0;
    data.target_component = 0;
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(HEADER, &data);
    assert!((raw.payload_length() as usize) < COMMAND_LONG_DATA::ENCODED_LEN);
    let back = COMMAND_LONG_DATA::deser(MavlinkVersion::V2, raw.payload()).unwrap();
    assert_command_eq(&back, &data);
}

/// Trap for the node: `COMMAND_LONG_DATA::command` is the `MavCmd` enum, so a command id the
/// dialect does not know fails to decode (`InvalidEnum`) instead of giving a value to answer
/// UNSUPPORTED to. A node must read the id from payload bytes 28..30 itself in that case.
#[test]
fn unknown_command_id_does_not_decode() {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(HEADER, &fly_trajectory());
    let mut payload = [0u8; COMMAND_LONG_DATA::ENCODED_LEN];
    let len = raw.payload().len();
    payload[..len].copy_from_slice(raw.payload());
    payload[28..30].copy_from_slice(&12_345u16.to_le_bytes());
    let err = COMMAND_LONG_DATA::deser(MavlinkVersion::V2, &payload).unwrap_err();
    assert!(matches!(err, ParserError::InvalidEnum { .. }), "{err:?}");
}

#[test]
fn corrupted_frame_is_rejected() {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(HEADER, &actuators());
    let mut bytes = raw.raw_bytes().to_vec();
    bytes[12] ^= 0x01; // flip a payload bit
    let mut check = MAVLinkV2MessageRaw::new();
    check.as_mut_slice()[..bytes.len()].copy_from_slice(&bytes);
    assert!(!check.has_valid_crc::<MavMessage>());
    // CRC covers header and payload (without the magic byte) plus CRC_EXTRA.
    let body_end = bytes.len() - 2;
    let crc = u16::from_le_bytes([bytes[body_end], bytes[body_end + 1]]);
    assert_ne!(
        calculate_crc(&bytes[1..body_end], SMH_ACTUATORS_DATA::EXTRA_CRC),
        crc
    );
    // The reader skips the bad frame and finds the good one after it.
    let mut stream = bytes.clone();
    stream.extend_from_slice(raw.raw_bytes());
    let mut reader = MavlinkReader::new(&stream[..]);
    let (_, msg) = reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .unwrap();
    assert_eq!(msg, MavMessage::SMH_ACTUATORS(actuators()));
}

#[test]
fn dialect_contains_common() {
    assert_eq!(MavMessage::message_id_from_name("HEARTBEAT"), Some(0));
    assert_eq!(
        MavMessage::message_id_from_name("SET_POSITION_TARGET_LOCAL_NED"),
        Some(84)
    );
    assert_eq!(
        MavMessage::message_id_from_name("SMH_CONTROLLER"),
        Some(52801)
    );
    assert!(MavMessage::default_message_from_id(52800).is_some());
}
