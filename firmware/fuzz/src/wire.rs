//! MAVLink on the harness side: valid frames built from fuzzed payloads (the CRC fixed up with
//! the message's CRC_EXTRA, as PX4's fuzz tests do, so inputs reach the handlers), payload
//! offsets of the fields the node looks at, and a checker for what the node transmits.

use smh_dialect::smh::MavMessage;
use smh_dialect::{calculate_crc, Message};
use smh_firmware::link::{lookup, Encoder, MAX_PAYLOAD_LEN, SIGNATURE_LEN, STX_V1, STX_V2};

/// Payload offsets (MAVLink wire order: fields sorted by size) of the fields the harnesses
/// set on purpose. `tests::offsets_match_the_dialect` checks each against the dialect's
/// serializer.
pub mod off {
    /// HEARTBEAT.type
    pub const HEARTBEAT_TYPE: usize = 4;
    /// SET_MODE: custom_mode u32, target_system, base_mode.
    pub const SET_MODE_CUSTOM: usize = 0;
    pub const SET_MODE_TARGET: usize = 4;
    pub const SET_MODE_BASE: usize = 5;
    /// PING: time_usec u64, seq u32, target_system, target_component.
    pub const PING_TARGET: usize = 12;
    /// PARAM_REQUEST_READ: param_index i16, target_system, target_component, param_id[16].
    pub const PRR_INDEX: usize = 0;
    pub const PRR_TARGET: usize = 2;
    pub const PRR_ID: usize = 4;
    /// PARAM_REQUEST_LIST: target_system, target_component.
    pub const PRL_TARGET: usize = 0;
    /// PARAM_SET: param_value f32, target_system, target_component, param_id[16], param_type.
    pub const PS_VALUE: usize = 0;
    pub const PS_TARGET: usize = 4;
    pub const PS_ID: usize = 6;
    pub const PS_TYPE: usize = 22;
    /// PARAM_VALUE (sent by the node): param_value f32, count u16, index u16, param_id[16].
    pub const PV_VALUE: usize = 0;
    pub const PV_INDEX: usize = 6;
    /// MISSION_COUNT: count u16, target_system, target_component, mission_type, opaque_id u32.
    pub const COUNT_COUNT: usize = 0;
    pub const COUNT_TARGET: usize = 2;
    pub const COUNT_TYPE: usize = 4;
    /// MISSION_ITEM(_INT): param1..4, x, y, z, seq u16, command u16, target_system,
    /// target_component, frame, current, autocontinue, mission_type.
    pub const ITEM_PARAMS: usize = 0;
    pub const ITEM_X: usize = 16;
    pub const ITEM_Y: usize = 20;
    pub const ITEM_Z: usize = 24;
    pub const ITEM_SEQ: usize = 28;
    pub const ITEM_COMMAND: usize = 30;
    pub const ITEM_TARGET: usize = 32;
    pub const ITEM_FRAME: usize = 34;
    pub const ITEM_CURRENT: usize = 35;
    pub const ITEM_AUTOCONTINUE: usize = 36;
    pub const ITEM_TYPE: usize = 37;
    /// MISSION_REQUEST(_INT): seq u16, target_system, target_component, mission_type.
    pub const REQ_SEQ: usize = 0;
    pub const REQ_TARGET: usize = 2;
    pub const REQ_TYPE: usize = 4;
    /// MISSION_REQUEST_LIST and MISSION_CLEAR_ALL: target_system, target_component, type.
    pub const LIST_TARGET: usize = 0;
    pub const LIST_TYPE: usize = 2;
    /// MISSION_ACK: target_system, target_component, result, mission_type, opaque_id u32.
    pub const ACK_TARGET: usize = 0;
    pub const ACK_RESULT: usize = 2;
    pub const ACK_TYPE: usize = 3;
    /// MISSION_SET_CURRENT: seq u16, target_system, target_component.
    pub const SETCUR_SEQ: usize = 0;
    pub const SETCUR_TARGET: usize = 2;
    /// COMMAND_LONG / COMMAND_INT: params (COMMAND_INT: 4 floats, x i32, y i32, z f32),
    /// command u16, target_system, target_component, then confirmation / frame.
    pub const CMD_COMMAND: usize = 28;
    pub const CMD_TARGET: usize = 30;
    pub const CMD_INT_FRAME: usize = 32;
    /// SET_POSITION_TARGET_LOCAL_NED: time_boot_ms, x..yaw_rate (11 floats), type_mask u16,
    /// target_system, target_component, coordinate_frame.
    pub const SPT_FLOATS: usize = 4;
    pub const SPT_MASK: usize = 48;
    pub const SPT_TARGET: usize = 50;
    pub const SPT_FRAME: usize = 52;
    /// SET_ATTITUDE_TARGET: time_boot_ms, q[4], body rates (3), thrust, target_system,
    /// target_component, type_mask u8.
    pub const SAT_Q: usize = 4;
    pub const SAT_THRUST: usize = 32;
    pub const SAT_TARGET: usize = 36;
    pub const SAT_MASK: usize = 38;
    /// COMMAND_ACK (sent by the node): command u16, result u8.
    pub const ACK_COMMAND: usize = 0;
    /// Time stamps (u64 at 0) of HIL_SENSOR, HIL_GPS, ATT_POS_MOCAP, ODOMETRY, SMH_HIL_STATE.
    pub const TIME_USEC: usize = 0;
    /// HIL_SENSOR: time_usec, xacc..zgyro (6 floats), xmag..zmag, abs_pressure, diff_pressure,
    /// pressure_alt, temperature, fields_updated u32.
    pub const HIL_SENSOR_ACC: usize = 8;
    pub const HIL_SENSOR_GYRO: usize = 20;
    pub const HIL_SENSOR_MAG: usize = 32;
    pub const HIL_SENSOR_ALT: usize = 52;
    pub const HIL_SENSOR_FIELDS: usize = 60;
    /// SMH_HIL_SENSORS: time_usec, gyro_lsb, accel_lsb, mocap_pos[3], mocap_yaw, two sigmas,
    /// mag[3], pressure_alt, battery voltage and current, gyro[15] and accel[15] (i16),
    /// period_us and three ages (u16), count, flags.
    pub const HILS_LSB: usize = 8;
    pub const HILS_BATTERY: usize = 56;
    pub const HILS_GYRO: usize = 64;
    pub const HILS_PERIOD: usize = 124;
    pub const HILS_COUNT: usize = 132;
    pub const HILS_FLAGS: usize = 133;
    /// ATT_POS_MOCAP: time_usec, q[4], x, y, z, covariance[21].
    pub const MOCAP_Q: usize = 8;
    pub const MOCAP_POS: usize = 24;
    /// HIL_GPS: time_usec, lat i32, lon i32, alt i32, eph, epv, vel, vn, ve, vd, cog (u16 / i16),
    /// fix_type u8.
    pub const GPS_LAT: usize = 8;
    pub const GPS_LON: usize = 12;
    pub const GPS_ALT: usize = 16;
    pub const GPS_FIX: usize = 34;
    /// ODOMETRY: time_usec, x, y, z, q[4], vx..yawspeed, pose_covariance[21],
    /// velocity_covariance[21], frame_id.
    pub const ODOM_FRAME: usize = 228;
}

/// Message ids (the dialect's) the harnesses name.
#[allow(deprecated)]
pub mod id {
    use smh_dialect::smh::*;
    use smh_dialect::MessageData;
    pub const HEARTBEAT: u32 = HEARTBEAT_DATA::ID;
    pub const SET_MODE: u32 = SET_MODE_DATA::ID;
    pub const PING: u32 = PING_DATA::ID;
    pub const PARAM_REQUEST_READ: u32 = PARAM_REQUEST_READ_DATA::ID;
    pub const PARAM_REQUEST_LIST: u32 = PARAM_REQUEST_LIST_DATA::ID;
    pub const PARAM_VALUE: u32 = PARAM_VALUE_DATA::ID;
    pub const PARAM_ERROR: u32 = PARAM_ERROR_DATA::ID;
    pub const PARAM_SET: u32 = PARAM_SET_DATA::ID;
    pub const MISSION_ITEM: u32 = MISSION_ITEM_DATA::ID;
    pub const MISSION_REQUEST: u32 = MISSION_REQUEST_DATA::ID;
    pub const MISSION_SET_CURRENT: u32 = MISSION_SET_CURRENT_DATA::ID;
    pub const MISSION_REQUEST_LIST: u32 = MISSION_REQUEST_LIST_DATA::ID;
    pub const MISSION_COUNT: u32 = MISSION_COUNT_DATA::ID;
    pub const MISSION_CLEAR_ALL: u32 = MISSION_CLEAR_ALL_DATA::ID;
    pub const MISSION_ACK: u32 = MISSION_ACK_DATA::ID;
    pub const MISSION_REQUEST_INT: u32 = MISSION_REQUEST_INT_DATA::ID;
    pub const MISSION_ITEM_INT: u32 = MISSION_ITEM_INT_DATA::ID;
    pub const COMMAND_INT: u32 = COMMAND_INT_DATA::ID;
    pub const COMMAND_LONG: u32 = COMMAND_LONG_DATA::ID;
    pub const COMMAND_ACK: u32 = COMMAND_ACK_DATA::ID;
    pub const SET_POSITION_TARGET_LOCAL_NED: u32 = SET_POSITION_TARGET_LOCAL_NED_DATA::ID;
    pub const SET_ATTITUDE_TARGET: u32 = SET_ATTITUDE_TARGET_DATA::ID;
    pub const HIL_SENSOR: u32 = HIL_SENSOR_DATA::ID;
    pub const TIMESYNC: u32 = TIMESYNC_DATA::ID;
    pub const HIL_GPS: u32 = HIL_GPS_DATA::ID;
    pub const ATT_POS_MOCAP: u32 = ATT_POS_MOCAP_DATA::ID;
    pub const ODOMETRY: u32 = ODOMETRY_DATA::ID;
    pub const SMH_HIL_STATE: u32 = SMH_HIL_STATE_DATA::ID;
    pub const SMH_HIL_SENSORS: u32 = SMH_HIL_SENSORS_DATA::ID;
}

/// How a frame goes on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    /// MAVLink 2, unsigned (what the encoder writes).
    V2,
    /// MAVLink 2 with the signed flag and a 13-byte trailer (not verified by the parser).
    V2Signed([u8; SIGNATURE_LEN]),
    /// MAVLink 1 (ids below 256 only; otherwise sent as V2).
    V1,
}

/// A payload builder: 255 zero-filled bytes, of which the first `len` go on the wire.
#[derive(Clone, Debug)]
pub struct Payload {
    pub bytes: [u8; MAX_PAYLOAD_LEN],
    pub len: usize,
}

impl Payload {
    /// An all-zero payload of `len` bytes.
    pub fn new(len: usize) -> Self {
        Payload {
            bytes: [0; MAX_PAYLOAD_LEN],
            len: len.min(MAX_PAYLOAD_LEN),
        }
    }

    /// `data` as the payload (at most 255 bytes).
    pub fn from_slice(data: &[u8]) -> Self {
        let mut p = Payload::new(data.len());
        p.bytes[..p.len].copy_from_slice(&data[..p.len]);
        p
    }

    /// Writes `v` at `at`, growing the length to cover it.
    pub fn put(&mut self, at: usize, v: &[u8]) {
        let end = (at + v.len()).min(MAX_PAYLOAD_LEN);
        if at < end {
            self.bytes[at..end].copy_from_slice(&v[..end - at]);
            self.len = self.len.max(end);
        }
    }

    pub fn u8(&mut self, at: usize, v: u8) {
        self.put(at, &[v]);
    }
    pub fn u16(&mut self, at: usize, v: u16) {
        self.put(at, &v.to_le_bytes());
    }
    pub fn i16(&mut self, at: usize, v: i16) {
        self.put(at, &v.to_le_bytes());
    }
    pub fn u32(&mut self, at: usize, v: u32) {
        self.put(at, &v.to_le_bytes());
    }
    pub fn i32(&mut self, at: usize, v: i32) {
        self.put(at, &v.to_le_bytes());
    }
    pub fn u64(&mut self, at: usize, v: u64) {
        self.put(at, &v.to_le_bytes());
    }
    pub fn f32(&mut self, at: usize, v: f32) {
        self.put(at, &v.to_le_bytes());
    }
    /// target_system, target_component at `at`, `at + 1`.
    pub fn target(&mut self, at: usize, (sys, comp): (u8, u8)) {
        self.put(at, &[sys, comp]);
    }
}

/// A valid frame of message `msg_id` (which must be one the parser accepts, for its
/// CRC_EXTRA; others get CRC_EXTRA 0) from `enc`'s identity. MAVLink 2 frames have their
/// trailing zeros truncated, as the encoder writes them.
pub fn frame(enc: &mut Encoder, msg_id: u32, payload: &Payload, version: Version) -> Vec<u8> {
    let crc_extra = lookup(msg_id).map_or(0, |s| s.crc_extra);
    let body = &payload.bytes[..payload.len];
    match version {
        Version::V1 if msg_id < 256 => {
            let n = body.len().max(1);
            let mut f = Vec::with_capacity(8 + n);
            f.extend_from_slice(&[
                STX_V1,
                n as u8,
                enc.seq,
                enc.sysid,
                enc.compid,
                msg_id as u8,
            ]);
            f.extend_from_slice(&payload.bytes[..n]);
            let crc = calculate_crc(&f[1..], crc_extra);
            f.extend_from_slice(&crc.to_le_bytes());
            enc.seq = enc.seq.wrapping_add(1);
            f
        }
        _ => {
            let mut buf = [0u8; 300];
            let n = enc
                .encode_payload(msg_id, crc_extra, body, &mut buf)
                .expect("a 255-byte payload fits");
            let mut f = buf[..n].to_vec();
            if let Version::V2Signed(sig) = version {
                f[2] |= smh_firmware::link::IFLAG_SIGNED;
                let crc = calculate_crc(&f[1..n - 2], crc_extra);
                f[n - 2..].copy_from_slice(&crc.to_le_bytes());
                f.extend_from_slice(&sig);
            }
            f
        }
    }
}

/// A frame the node sent.
#[derive(Clone, Debug)]
pub struct OutFrame {
    pub msg_id: u32,
    pub sysid: u8,
    pub compid: u8,
    pub payload: Payload,
}

impl OutFrame {
    pub fn u16_at(&self, at: usize) -> u16 {
        u16::from_le_bytes([self.payload.bytes[at], self.payload.bytes[at + 1]])
    }
    pub fn f32_at(&self, at: usize) -> f32 {
        let b = &self.payload.bytes;
        f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
    }
}

/// Checks one chunk the node transmitted: whole MAVLink 2 frames only, each with a valid CRC
/// (the dialect's CRC_EXTRA), from `sysid` / component 1. Calls `each` for every frame.
///
/// Panics (a fuzzing failure) on a malformed chunk: the node's output must always be clean.
pub fn check_output(chunk: &[u8], sysid: u8, mut each: impl FnMut(OutFrame)) {
    let mut at = 0;
    while at < chunk.len() {
        let rest = &chunk[at..];
        assert_eq!(rest[0], STX_V2, "output: a frame must start at byte {at}");
        assert!(rest.len() >= 12, "output: a truncated header at byte {at}");
        let len = usize::from(rest[1]);
        let iflags = rest[2];
        assert_eq!(
            iflags & !smh_firmware::link::IFLAG_SIGNED,
            0,
            "output: unknown incompat_flags"
        );
        let signed = iflags & smh_firmware::link::IFLAG_SIGNED != 0;
        let total = 10 + len + 2 + if signed { SIGNATURE_LEN } else { 0 };
        assert!(
            rest.len() >= total,
            "output: a truncated frame at byte {at}"
        );
        let msg_id = u32::from_le_bytes([rest[7], rest[8], rest[9], 0]);
        let crc = calculate_crc(&rest[1..10 + len], MavMessage::extra_crc(msg_id));
        assert_eq!(
            crc.to_le_bytes(),
            [rest[10 + len], rest[11 + len]],
            "output: bad CRC on message {msg_id}"
        );
        assert_eq!((rest[5], rest[6]), (sysid, 1), "output: wrong sender ids");
        each(OutFrame {
            msg_id,
            sysid: rest[5],
            compid: rest[6],
            payload: Payload::from_slice(&rest[10..10 + len]),
        });
        at += total;
    }
}

#[cfg(test)]
mod tests {
    #![allow(deprecated)]
    use super::*;
    use smh_dialect::smh::*;
    use smh_dialect::{MavlinkVersion, MessageData};

    fn ser<M: MessageData>(m: &M) -> Vec<u8> {
        let mut b = [0u8; 255];
        let n = m.ser(MavlinkVersion::V2, &mut b);
        let _ = n;
        b[..M::ENCODED_LEN].to_vec()
    }

    #[test]
    fn offsets_match_the_dialect() {
        const A: u8 = 0xA5;
        const B: u8 = 0x5A;
        let m = ser(&HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        });
        assert_eq!(m[off::HEARTBEAT_TYPE], MavType::MAV_TYPE_GCS as u8);
        let m = ser(&SET_MODE_DATA {
            custom_mode: 0x0403_0201,
            target_system: A,
            base_mode: MavModeFlag::from_bits_truncate(B),
        });
        assert_eq!(
            &m[off::SET_MODE_CUSTOM..off::SET_MODE_CUSTOM + 4],
            &[1, 2, 3, 4]
        );
        assert_eq!(m[off::SET_MODE_TARGET], A);
        assert_eq!(
            m[off::SET_MODE_BASE],
            MavModeFlag::from_bits_truncate(B).bits()
        );
        let m = ser(&PING_DATA {
            target_system: A,
            target_component: B,
            ..Default::default()
        });
        assert_eq!(m[off::PING_TARGET..off::PING_TARGET + 2], [A, B]);
        let m = ser(&PARAM_REQUEST_READ_DATA {
            param_index: 0x0102,
            target_system: A,
            target_component: B,
            param_id: (*b"ABCDEFGHIJKLMNOP").into(),
        });
        assert_eq!(m[off::PRR_INDEX..off::PRR_INDEX + 2], [2, 1]);
        assert_eq!(m[off::PRR_TARGET..off::PRR_TARGET + 2], [A, B]);
        assert_eq!(&m[off::PRR_ID..off::PRR_ID + 16], b"ABCDEFGHIJKLMNOP");
        let m = ser(&PARAM_REQUEST_LIST_DATA {
            target_system: A,
            target_component: B,
        });
        assert_eq!(m[off::PRL_TARGET..off::PRL_TARGET + 2], [A, B]);
        let m = ser(&PARAM_SET_DATA {
            param_value: 1.5,
            target_system: A,
            target_component: B,
            param_id: (*b"ABCDEFGHIJKLMNOP").into(),
            param_type: MavParamType::MAV_PARAM_TYPE_INT32,
        });
        assert_eq!(m[off::PS_VALUE..off::PS_VALUE + 4], 1.5f32.to_le_bytes());
        assert_eq!(m[off::PS_TARGET..off::PS_TARGET + 2], [A, B]);
        assert_eq!(&m[off::PS_ID..off::PS_ID + 16], b"ABCDEFGHIJKLMNOP");
        assert_eq!(m[off::PS_TYPE], 6);
        let m = ser(&PARAM_VALUE_DATA {
            param_value: 2.5,
            param_index: 0x0304,
            ..Default::default()
        });
        assert_eq!(m[off::PV_VALUE..off::PV_VALUE + 4], 2.5f32.to_le_bytes());
        assert_eq!(m[off::PV_INDEX..off::PV_INDEX + 2], [4, 3]);
        let m = ser(&MISSION_COUNT_DATA {
            count: 0x0102,
            target_system: A,
            target_component: B,
            mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
            opaque_id: 0,
        });
        assert_eq!(m[off::COUNT_COUNT..off::COUNT_COUNT + 2], [2, 1]);
        assert_eq!(m[off::COUNT_TARGET..off::COUNT_TARGET + 2], [A, B]);
        assert_eq!(m[off::COUNT_TYPE], 2);
        let m = ser(&MISSION_ITEM_INT_DATA {
            param1: 1.0,
            param4: 4.0,
            x: 0x0102_0304,
            y: 0x0506_0708,
            z: 9.0,
            seq: 0x0a0b,
            command: MavCmd::MAV_CMD_NAV_LAND,
            target_system: A,
            target_component: B,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            current: 7,
            autocontinue: 8,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        });
        assert_eq!(
            m[off::ITEM_PARAMS..off::ITEM_PARAMS + 4],
            1.0f32.to_le_bytes()
        );
        assert_eq!(
            m[off::ITEM_PARAMS + 12..off::ITEM_PARAMS + 16],
            4.0f32.to_le_bytes()
        );
        assert_eq!(
            m[off::ITEM_X..off::ITEM_X + 4],
            0x0102_0304i32.to_le_bytes()
        );
        assert_eq!(
            m[off::ITEM_Y..off::ITEM_Y + 4],
            0x0506_0708i32.to_le_bytes()
        );
        assert_eq!(m[off::ITEM_Z..off::ITEM_Z + 4], 9.0f32.to_le_bytes());
        assert_eq!(m[off::ITEM_SEQ..off::ITEM_SEQ + 2], [0x0b, 0x0a]);
        assert_eq!(
            m[off::ITEM_COMMAND..off::ITEM_COMMAND + 2],
            21u16.to_le_bytes()
        );
        assert_eq!(m[off::ITEM_TARGET..off::ITEM_TARGET + 2], [A, B]);
        assert_eq!(m[off::ITEM_FRAME], 6);
        assert_eq!(m[off::ITEM_CURRENT], 7);
        assert_eq!(m[off::ITEM_AUTOCONTINUE], 8);
        assert_eq!(m[off::ITEM_TYPE], 1);
        let legacy = ser(&MISSION_ITEM_DATA {
            x: 1.25,
            seq: 3,
            target_system: A,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        });
        assert_eq!(legacy[off::ITEM_X..off::ITEM_X + 4], 1.25f32.to_le_bytes());
        assert_eq!(legacy[off::ITEM_SEQ], 3);
        assert_eq!(legacy[off::ITEM_TARGET], A);
        assert_eq!(legacy[off::ITEM_TYPE], 1);
        let m = ser(&MISSION_REQUEST_INT_DATA {
            seq: 0x0102,
            target_system: A,
            target_component: B,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        });
        assert_eq!(m[off::REQ_SEQ..off::REQ_SEQ + 2], [2, 1]);
        assert_eq!(m[off::REQ_TARGET..off::REQ_TARGET + 2], [A, B]);
        assert_eq!(m[off::REQ_TYPE], 1);
        let m = ser(&MISSION_REQUEST_DATA {
            seq: 0x0102,
            target_system: A,
            target_component: B,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        });
        assert_eq!(m[off::REQ_SEQ..off::REQ_SEQ + 2], [2, 1]);
        assert_eq!(m[off::REQ_TARGET..off::REQ_TARGET + 2], [A, B]);
        assert_eq!(m[off::REQ_TYPE], 1);
        let m = ser(&MISSION_REQUEST_LIST_DATA {
            target_system: A,
            target_component: B,
            mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
        });
        assert_eq!(m[off::LIST_TARGET..off::LIST_TARGET + 2], [A, B]);
        assert_eq!(m[off::LIST_TYPE], 2);
        let m = ser(&MISSION_CLEAR_ALL_DATA {
            target_system: A,
            target_component: B,
            mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
        });
        assert_eq!(m[off::LIST_TARGET..off::LIST_TARGET + 2], [A, B]);
        assert_eq!(m[off::LIST_TYPE], 2);
        let m = ser(&MISSION_ACK_DATA {
            target_system: A,
            target_component: B,
            mavtype: MavMissionResult::MAV_MISSION_DENIED,
            mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
            opaque_id: 0,
        });
        assert_eq!(m[off::ACK_TARGET..off::ACK_TARGET + 2], [A, B]);
        assert_eq!(
            m[off::ACK_RESULT],
            MavMissionResult::MAV_MISSION_DENIED as u8
        );
        assert_eq!(m[off::ACK_TYPE], 2);
        let m = ser(&MISSION_SET_CURRENT_DATA {
            seq: 0x0102,
            target_system: A,
            target_component: B,
        });
        assert_eq!(m[off::SETCUR_SEQ..off::SETCUR_SEQ + 2], [2, 1]);
        assert_eq!(m[off::SETCUR_TARGET..off::SETCUR_TARGET + 2], [A, B]);
        let m = ser(&COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: A,
            target_component: B,
            ..Default::default()
        });
        assert_eq!(
            m[off::CMD_COMMAND..off::CMD_COMMAND + 2],
            400u16.to_le_bytes()
        );
        assert_eq!(m[off::CMD_TARGET..off::CMD_TARGET + 2], [A, B]);
        let m = ser(&COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: A,
            target_component: B,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        assert_eq!(
            m[off::CMD_COMMAND..off::CMD_COMMAND + 2],
            400u16.to_le_bytes()
        );
        assert_eq!(m[off::CMD_TARGET..off::CMD_TARGET + 2], [A, B]);
        assert_eq!(m[off::CMD_INT_FRAME], 1);
        let m = ser(&SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 1.5,
            type_mask: PositionTargetTypemask::from_bits_truncate(0x0102),
            target_system: A,
            target_component: B,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        assert_eq!(
            m[off::SPT_FLOATS..off::SPT_FLOATS + 4],
            1.5f32.to_le_bytes()
        );
        assert_eq!(m[off::SPT_MASK..off::SPT_MASK + 2], [2, 1]);
        assert_eq!(m[off::SPT_TARGET..off::SPT_TARGET + 2], [A, B]);
        assert_eq!(m[off::SPT_FRAME], 1);
        let m = ser(&SET_ATTITUDE_TARGET_DATA {
            q: [0.5, 0.0, 0.0, 0.0],
            thrust: 0.25,
            target_system: A,
            target_component: B,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
            ..Default::default()
        });
        assert_eq!(m[off::SAT_Q..off::SAT_Q + 4], 0.5f32.to_le_bytes());
        assert_eq!(
            m[off::SAT_THRUST..off::SAT_THRUST + 4],
            0.25f32.to_le_bytes()
        );
        assert_eq!(m[off::SAT_TARGET..off::SAT_TARGET + 2], [A, B]);
        assert_eq!(m[off::SAT_MASK], 7);
        let m = ser(&COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            ..Default::default()
        });
        assert_eq!(
            m[off::ACK_COMMAND..off::ACK_COMMAND + 2],
            400u16.to_le_bytes()
        );
        let m = ser(&HIL_SENSOR_DATA {
            time_usec: 0x0102,
            xacc: 1.5,
            xgyro: 2.5,
            xmag: 3.5,
            pressure_alt: 4.5,
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x0804),
            ..Default::default()
        });
        assert_eq!(m[off::TIME_USEC..off::TIME_USEC + 2], [2, 1]);
        assert_eq!(
            m[off::HIL_SENSOR_ACC..off::HIL_SENSOR_ACC + 4],
            1.5f32.to_le_bytes()
        );
        assert_eq!(
            m[off::HIL_SENSOR_GYRO..off::HIL_SENSOR_GYRO + 4],
            2.5f32.to_le_bytes()
        );
        assert_eq!(
            m[off::HIL_SENSOR_MAG..off::HIL_SENSOR_MAG + 4],
            3.5f32.to_le_bytes()
        );
        assert_eq!(
            m[off::HIL_SENSOR_ALT..off::HIL_SENSOR_ALT + 4],
            4.5f32.to_le_bytes()
        );
        assert_eq!(
            m[off::HIL_SENSOR_FIELDS..off::HIL_SENSOR_FIELDS + 2],
            [4, 8]
        );
        let mut hils = SMH_HIL_SENSORS_DATA {
            time_usec: 0x0102,
            gyro_lsb: 1.5,
            period_us: 0x0304,
            count: 5,
            flags: SmhHilSensorsFlags::from_bits_truncate(6),
            ..Default::default()
        };
        hils.gyro[0] = 0x0506;
        hils.accel[14] = 0x0708;
        hils.battery_voltage = 2.5;
        let m = ser(&hils);
        assert_eq!(m.len(), 134);
        assert_eq!(
            m[off::HILS_BATTERY..off::HILS_BATTERY + 4],
            2.5f32.to_le_bytes()
        );
        assert_eq!(m[off::TIME_USEC..off::TIME_USEC + 2], [2, 1]);
        assert_eq!(m[off::HILS_LSB..off::HILS_LSB + 4], 1.5f32.to_le_bytes());
        assert_eq!(m[off::HILS_GYRO..off::HILS_GYRO + 2], [6, 5]);
        assert_eq!(m[off::HILS_GYRO + 58..off::HILS_GYRO + 60], [8, 7]);
        assert_eq!(m[off::HILS_PERIOD..off::HILS_PERIOD + 2], [4, 3]);
        assert_eq!(m[off::HILS_COUNT], 5);
        assert_eq!(m[off::HILS_FLAGS], 6);
        let m = ser(&ATT_POS_MOCAP_DATA {
            q: [1.5, 0.0, 0.0, 0.0],
            x: 2.5,
            ..Default::default()
        });
        assert_eq!(m[off::MOCAP_Q..off::MOCAP_Q + 4], 1.5f32.to_le_bytes());
        assert_eq!(m[off::MOCAP_POS..off::MOCAP_POS + 4], 2.5f32.to_le_bytes());
        let m = ser(&HIL_GPS_DATA {
            lat: 0x0102,
            lon: 0x0304,
            alt: 0x0506,
            fix_type: 3,
            ..Default::default()
        });
        assert_eq!(m[off::GPS_LAT..off::GPS_LAT + 2], [2, 1]);
        assert_eq!(m[off::GPS_LON..off::GPS_LON + 2], [4, 3]);
        assert_eq!(m[off::GPS_ALT..off::GPS_ALT + 2], [6, 5]);
        assert_eq!(m[off::GPS_FIX], 3);
        let m = ser(&ODOMETRY_DATA {
            frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
            ..Default::default()
        });
        assert_eq!(m[off::ODOM_FRAME], MavFrame::MAV_FRAME_LOCAL_FRD as u8);
    }

    #[test]
    fn built_frames_parse() {
        let mut enc = Encoder::new(245, 190);
        for (i, spec) in smh_firmware::link::MESSAGES.iter().enumerate() {
            let mut p = Payload::new(usize::from(spec.len));
            p.bytes[..usize::from(spec.len)].fill(i as u8 + 1);
            let sig = [7u8; SIGNATURE_LEN];
            for v in [Version::V2, Version::V2Signed(sig), Version::V1] {
                let f = frame(&mut enc, spec.id, &p, v);
                let mut n = 0;
                smh_firmware::link::Parser::new().parse_datagram(&f, |fr| {
                    assert_eq!(fr.msg_id, spec.id);
                    assert_eq!(fr.wire_len(), f.len());
                    n += 1;
                });
                assert_eq!(n, 1, "{v:?} frame of {}", spec.id);
            }
        }
    }
}
