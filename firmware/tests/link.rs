//! Link layer: encoder -> parser round trips, MAVLink 1 input, zero truncation, resynchronisation
//! after garbage / false start bytes / bad CRCs / partial frames, flags, signing, command ids,
//! wire compatibility with the mavlink-core writer, and the outgoing queue's drop policy.
#![allow(deprecated)] // PING_DATA etc. are deprecated in common.xml but still on the wire.

use smh_dialect::smh::{
    self, MavAutopilot, MavCmd, MavModeFlag, MavResult, MavState, MavType, COMMAND_ACK_DATA,
    COMMAND_INT_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, PARAM_SET_DATA, PING_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, SMH_ACTUATORS_DATA, SMH_CONTROLLER_DATA, SYSTEM_TIME_DATA,
    TIMESYNC_DATA,
};
use smh_dialect::{
    calculate_crc, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, MessageData,
};
use smh_firmware::link::{
    lookup, Encoder, Frame, OutQueue, Parser, Priority, PushOutcome, TxQueue, MAX_FRAME_LEN,
    MESSAGES,
};

// ---------------------------------------------------------------------------------------------
// helpers

fn parse(parser: &mut Parser, bytes: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    parser.push_slice(bytes, |f| out.push(f.clone()));
    out
}

fn parse_all(bytes: &[u8]) -> (Vec<Frame>, Parser) {
    let mut p = Parser::new();
    let frames = parse(&mut p, bytes);
    (frames, p)
}

fn heartbeat(custom_mode: u32) -> HEARTBEAT_DATA {
    HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_HELICOPTER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    }
}

fn enc() -> Encoder {
    Encoder::new(1, 1)
}

fn frame_of<M: MessageData>(e: &mut Encoder, m: &M) -> Vec<u8> {
    e.encode_to_vec(m).expect("encodes").to_vec()
}

/// A MAVLink 1 frame built by hand: 0xFE len seq sys comp msgid payload crc.
fn v1_frame(seq: u8, sys: u8, comp: u8, msg_id: u8, crc_extra: u8, payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0xFE, payload.len() as u8, seq, sys, comp, msg_id];
    f.extend_from_slice(payload);
    let crc = calculate_crc(&f[1..], crc_extra);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// A MAVLink 2 frame built by hand (payload used as given, no truncation).
fn v2_frame(
    iflags: u8,
    cflags: u8,
    seq: u8,
    msg_id: u32,
    crc_extra: u8,
    payload: &[u8],
) -> Vec<u8> {
    let id = msg_id.to_le_bytes();
    let mut f = vec![
        0xFD,
        payload.len() as u8,
        iflags,
        cflags,
        seq,
        7,
        8,
        id[0],
        id[1],
        id[2],
    ];
    f.extend_from_slice(payload);
    let crc = calculate_crc(&f[1..], crc_extra);
    f.extend_from_slice(&crc.to_le_bytes());
    if iflags & 0x01 != 0 {
        f.extend_from_slice(&[0xA5; 13]); // link id, timestamp, signature: not verified
    }
    f
}

fn command_long(command: MavCmd, p1: f32) -> COMMAND_LONG_DATA {
    COMMAND_LONG_DATA {
        param1: p1,
        param2: f32::NAN,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    }
}

/// A simple deterministic generator (xorshift) for garbage and chunk sizes.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

// ---------------------------------------------------------------------------------------------
// table

#[test]
fn table_matches_the_dialect_and_has_the_required_ids() {
    let required = [
        0u32, 2, 4, 11, 20, 21, 23, 43, 66, 69, 75, 76, 84, 110, 111, 115, 52800,
    ];
    for id in required {
        assert!(lookup(id).is_some(), "id {id} missing from MESSAGES");
    }
    let hb = lookup(0).unwrap();
    assert_eq!((hb.crc_extra, hb.len), (50, 9));
    let act = lookup(smh_dialect::SMH_ACTUATORS_ID).unwrap();
    assert_eq!(act.crc_extra, SMH_ACTUATORS_DATA::EXTRA_CRC);
    assert_eq!(usize::from(act.len), SMH_ACTUATORS_DATA::ENCODED_LEN);
    // Each id once; CRC_EXTRA agrees with the dialect's own lookup (host side only).
    for (i, m) in MESSAGES.iter().enumerate() {
        assert!(
            MESSAGES[..i].iter().all(|o| o.id != m.id),
            "duplicate {}",
            m.id
        );
        assert_eq!(
            m.crc_extra,
            <smh::MavMessage as Message>::extra_crc(m.id),
            "id {}",
            m.id
        );
    }
    assert!(lookup(77).is_none(), "COMMAND_ACK is not accepted input");
}

// ---------------------------------------------------------------------------------------------
// round trips

#[test]
fn round_trip_several_message_types() {
    let mut e = enc();
    let hb = heartbeat(0x0006_0000);
    let act = SMH_ACTUATORS_DATA {
        time_boot_ms: 123_456,
        t1_cmd: 19.6,
        t1: 19.5,
        l_x_cmd: 0.01,
        l_x: 0.009,
        l_y_cmd: -0.02,
        l_y: -0.019,
        m_psi_cmd: 0.1,
        m_psi: 0.09,
        ..SMH_ACTUATORS_DATA::DEFAULT
    };
    let cmd = command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0);
    let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 42,
        x: 1.0,
        y: -2.0,
        z: -3.5,
        yaw: 0.25,
        target_system: 1,
        target_component: 1,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    };
    let ts = TIMESYNC_DATA {
        tc1: 0,
        ts1: 987_654_321,
        target_system: 245,
        target_component: 190,
    };
    let st = SYSTEM_TIME_DATA {
        time_unix_usec: 1_700_000_000_000_000,
        time_boot_ms: 5,
    };
    let mut stream = Vec::new();
    stream.extend(frame_of(&mut e, &hb));
    stream.extend(frame_of(&mut e, &act));
    stream.extend(frame_of(&mut e, &cmd));
    stream.extend(frame_of(&mut e, &sp));
    stream.extend(frame_of(&mut e, &ts));
    stream.extend(frame_of(&mut e, &st));
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 6);
    assert_eq!(p.stats().frames_ok, 6);
    assert_eq!(p.stats().drops(), 0);
    assert_eq!(p.stats().bytes_discarded, 0);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.version, 2);
        assert_eq!(f.seq, i as u8);
        assert_eq!((f.sysid, f.compid), (1, 1));
    }
    assert_eq!(frames[0].decode::<HEARTBEAT_DATA>(), Some(hb));
    assert_eq!(frames[1].decode::<SMH_ACTUATORS_DATA>(), Some(act));
    let got = frames[2].decode::<COMMAND_LONG_DATA>().unwrap();
    assert_eq!(got.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert!(got.param2.is_nan());
    assert_eq!(frames[2].command_id(), Some(400));
    assert_eq!(
        frames[3].decode::<SET_POSITION_TARGET_LOCAL_NED_DATA>(),
        Some(sp)
    );
    assert_eq!(frames[4].decode::<TIMESYNC_DATA>(), Some(ts));
    assert_eq!(frames[5].decode::<SYSTEM_TIME_DATA>(), Some(st));
    // Wrong type: None rather than garbage.
    assert_eq!(frames[0].decode::<SMH_ACTUATORS_DATA>(), None);
    assert_eq!(frames[0].command_id(), None);
}

#[test]
fn encoder_truncates_trailing_zeros_and_keeps_one_byte() {
    let mut e = enc();
    // All-zero payload: one byte left.
    let zero = SYSTEM_TIME_DATA {
        time_unix_usec: 0,
        time_boot_ms: 0,
    };
    let f = frame_of(&mut e, &zero);
    assert_eq!(f[1], 1);
    assert_eq!(f.len(), 10 + 1 + 2);
    // HEARTBEAT with mavlink_version 3 in the last byte: nothing to truncate.
    let f = frame_of(&mut e, &heartbeat(0));
    assert_eq!(f[1], 9);
    // Sequence numbers advance and wrap.
    let mut e = Encoder::new(1, 1);
    e.seq = 255;
    let a = frame_of(&mut e, &heartbeat(0));
    let b = frame_of(&mut e, &heartbeat(0));
    assert_eq!((a[4], b[4]), (255, 0));
    // Too small a buffer: None, seq unchanged.
    let mut small = [0u8; 12];
    assert_eq!(e.encode(&heartbeat(0), &mut small), None);
    assert_eq!(e.seq, 1);
}

#[test]
fn zero_truncated_v2_payload_is_zero_filled() {
    let mut e = enc();
    let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 7,
        x: 1.5,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    };
    let f = frame_of(&mut e, &sp);
    assert!(usize::from(f[1]) < SET_POSITION_TARGET_LOCAL_NED_DATA::ENCODED_LEN);
    let (frames, _) = parse_all(&f);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].payload_len, f[1]);
    assert!(frames[0].payload[usize::from(f[1])..]
        .iter()
        .all(|&b| b == 0));
    assert_eq!(
        frames[0].decode::<SET_POSITION_TARGET_LOCAL_NED_DATA>(),
        Some(sp)
    );

    // Hand-truncated heartbeat of 4 bytes (custom_mode only): other fields read as zero.
    let hb = v2_frame(0, 0, 0, 0, 50, &[1, 2, 3, 4]);
    let (frames, _) = parse_all(&hb);
    let got = frames[0].decode::<HEARTBEAT_DATA>().unwrap();
    assert_eq!(got.custom_mode, 0x0403_0201);
    assert_eq!(got.mavtype, MavType::MAV_TYPE_GENERIC);
    assert_eq!(got.mavlink_version, 0);
}

#[test]
fn longer_payload_than_known_is_accepted() {
    // Extra bytes beyond the known length (a newer sender's extensions): CRC-checked, kept.
    let mut payload = vec![0u8; 9];
    payload[8] = 3;
    payload.extend_from_slice(&[9, 9, 9]);
    let (frames, p) = parse_all(&v2_frame(0, 0, 0, 0, 50, &payload));
    assert_eq!(p.stats().frames_ok, 1);
    assert_eq!(frames[0].payload_len, 12);
    assert_eq!(
        frames[0]
            .decode::<HEARTBEAT_DATA>()
            .unwrap()
            .mavlink_version,
        3
    );
}

#[test]
fn v1_input_frames_are_accepted() {
    let mut payload = [0u8; 9];
    let mut tmp = [0u8; 255];
    let n = heartbeat(0x1234).ser(MavlinkVersion::V1, &mut tmp);
    payload.copy_from_slice(&tmp[..n]);
    let f = v1_frame(17, 255, 190, 0, HEARTBEAT_DATA::EXTRA_CRC, &payload);
    let (frames, p) = parse_all(&f);
    assert_eq!(frames.len(), 1, "{:?}", p.stats());
    let fr = &frames[0];
    assert_eq!(
        (fr.version, fr.seq, fr.sysid, fr.compid, fr.msg_id),
        (1, 17, 255, 190, 0)
    );
    assert_eq!(fr.wire_len(), f.len());
    assert_eq!(fr.decode::<HEARTBEAT_DATA>(), Some(heartbeat(0x1234)));

    // COMMAND_LONG in v1, as pymavlink sends before it has seen v2.
    let mut tmp = [0u8; 255];
    let cmd = command_long(MavCmd::MAV_CMD_DO_SET_MODE, 29.0);
    let n = cmd.ser(MavlinkVersion::V1, &mut tmp);
    assert_eq!(n, 33);
    let f = v1_frame(0, 255, 0, 76, COMMAND_LONG_DATA::EXTRA_CRC, &tmp[..n]);
    let (frames, _) = parse_all(&f);
    assert_eq!(frames[0].command_id(), Some(176));
    assert_eq!(
        frames[0].decode::<COMMAND_LONG_DATA>().unwrap().param1,
        29.0
    );

    // v1 with a wrong CRC_EXTRA: rejected.
    let bad = v1_frame(0, 255, 0, 0, HEARTBEAT_DATA::EXTRA_CRC ^ 1, &payload);
    let (frames, p) = parse_all(&bad);
    assert!(frames.is_empty());
    assert_eq!(p.stats().crc_errors, 1);
}

#[test]
fn wrong_crc_extra_is_rejected() {
    let mut e = enc();
    let good = frame_of(&mut e, &heartbeat(5));
    let mut wrong = vec![0u8; 300];
    let n = e
        .encode_payload(
            0,
            HEARTBEAT_DATA::EXTRA_CRC.wrapping_add(1),
            &good[10..19],
            &mut wrong,
        )
        .unwrap();
    let (frames, p) = parse_all(&wrong[..n]);
    assert!(frames.is_empty());
    assert_eq!(p.stats().crc_errors, 1);
    assert_eq!(p.stats().frames_ok, 0);
    assert_eq!(p.stats().bytes_discarded as usize, n);
    assert_eq!(p.pending(), 0);
}

// ---------------------------------------------------------------------------------------------
// resynchronisation

#[test]
fn garbage_prefix_is_skipped() {
    let mut e = enc();
    let f = frame_of(&mut e, &heartbeat(1));
    let mut stream: Vec<u8> = (0u8..200).filter(|&b| b != 0xFD && b != 0xFE).collect();
    let garbage = stream.len();
    stream.extend(&f);
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 1);
    assert_eq!(p.stats().bytes_discarded as usize, garbage);
    assert_eq!(p.stats().drops(), 0);
}

#[test]
fn false_start_in_garbage_followed_immediately_by_a_good_frame() {
    let mut e = enc();
    let f = frame_of(&mut e, &heartbeat(2));
    // 0xFD with a bogus length 200, valid-looking flags and a known id: the candidate would
    // swallow the good frame if the parser locked onto it.
    for garbage in [
        vec![0x11, 0x22, 0xFD, 200],
        vec![0x11, 0xFD, 200, 0, 0, 0, 1, 1, 0, 0],
        vec![0xFD],
        vec![0xFE, 0xFE, 0xFD, 0xFD],
        vec![0xFE, 50, 0, 1, 1, 0],
    ] {
        let mut stream = garbage.clone();
        stream.extend(&f);
        // The good frame completes inside the false candidate. As one datagram, `finish` drops
        // the unfinished false candidate and the re-scan delivers the good frame.
        let mut p = Parser::new();
        let mut got = Vec::new();
        p.parse_datagram(&stream, |fr| got.push(fr.clone()));
        assert_eq!(got.len(), 1, "garbage {garbage:02x?}: {:?}", p.stats());
        assert_eq!(got[0].decode::<HEARTBEAT_DATA>(), Some(heartbeat(2)));
        assert_eq!(p.pending(), 0);
        // Stream mode: the frame is found at the latest when the false candidate is decided
        // (the 300 trailing bytes complete it).
        let mut stream2 = stream.clone();
        stream2.extend(vec![0u8; 300]);
        let (frames, _) = parse_all(&stream2);
        assert_eq!(frames.len(), 1, "stream, garbage {garbage:02x?}");
    }
}

#[test]
fn false_start_byte_inside_a_candidate_header_resyncs_at_once() {
    // 0xFD with incompat flags 0xFD is rejected at byte 3; the good frame follows directly.
    let mut e = enc();
    let f = frame_of(&mut e, &heartbeat(3));
    let mut stream = vec![0xFD, 0x09];
    stream.extend(&f);
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 1, "{:?}", p.stats());
    assert_eq!(p.pending(), 0);
}

#[test]
fn frame_split_byte_by_byte_and_in_random_chunks() {
    let mut e = enc();
    let mut stream = Vec::new();
    let mut sent = Vec::new();
    for i in 0..20u32 {
        let m = heartbeat(i);
        stream.extend(frame_of(&mut e, &m));
        sent.push(m);
        let a = SMH_ACTUATORS_DATA {
            time_boot_ms: i,
            t1: i as f32,
            ..SMH_ACTUATORS_DATA::DEFAULT
        };
        stream.extend(frame_of(&mut e, &a));
    }
    // Byte by byte.
    let mut p = Parser::new();
    let mut got = Vec::new();
    for &b in &stream {
        p.push(b, |f| got.push(f.clone()));
    }
    assert_eq!(got.len(), 40);
    // Random chunks.
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    for _ in 0..50 {
        let mut p = Parser::new();
        let mut got2 = Vec::new();
        let mut rest = &stream[..];
        while !rest.is_empty() {
            let n = (1 + (rng.next() % 40) as usize).min(rest.len());
            p.push_slice(&rest[..n], |f| got2.push(f.clone()));
            rest = &rest[n..];
        }
        assert_eq!(got2, got);
    }
    let hbs: Vec<_> = got
        .iter()
        .filter_map(|f| f.decode::<HEARTBEAT_DATA>())
        .collect();
    assert_eq!(hbs, sent);
}

#[test]
fn two_frames_back_to_back_in_one_push() {
    let mut e = enc();
    let mut stream = frame_of(&mut e, &heartbeat(10));
    stream.extend(frame_of(&mut e, &heartbeat(11)));
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1].decode::<HEARTBEAT_DATA>(), Some(heartbeat(11)));
    assert_eq!(p.stats().bytes_discarded, 0);
}

#[test]
fn bad_crc_is_counted_and_the_next_frame_decoded() {
    let mut e = enc();
    let mut bad = frame_of(&mut e, &heartbeat(20));
    let last = bad.len() - 1;
    bad[last] ^= 0xFF;
    let good = frame_of(&mut e, &heartbeat(21));
    let mut stream = bad.clone();
    stream.extend(&good);
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].decode::<HEARTBEAT_DATA>(), Some(heartbeat(21)));
    assert_eq!(p.stats().crc_errors, 1);
    assert_eq!(p.stats().bytes_discarded as usize, bad.len());

    // Corrupted payload byte instead of CRC.
    let mut bad2 = frame_of(&mut e, &heartbeat(22));
    bad2[12] ^= 0x40;
    let mut stream = bad2;
    stream.extend(frame_of(&mut e, &heartbeat(23)));
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 1);
    assert_eq!(p.stats().crc_errors, 1);
}

#[test]
fn partial_frame_then_good_frame() {
    let mut e = enc();
    let partial = frame_of(&mut e, &heartbeat(30));
    let good = frame_of(&mut e, &heartbeat(31));
    for cut in 1..partial.len() {
        let mut stream = partial[..cut].to_vec();
        stream.extend(&good);
        // A datagram: the partial candidate swallows the good frame's bytes, fails, and the
        // re-scan (or finish) finds the good frame.
        let mut p = Parser::new();
        let mut got = Vec::new();
        p.parse_datagram(&stream, |f| got.push(f.clone()));
        assert_eq!(got.len(), 1, "cut {cut}: {:?}", p.stats());
        assert_eq!(got[0].decode::<HEARTBEAT_DATA>(), Some(heartbeat(31)));
    }
}

#[test]
fn one_false_candidate_can_hide_several_complete_frames() {
    // A false header claiming 250 payload bytes, then three heartbeats and a tail: all three
    // are delivered (from one push when the false candidate is decided).
    let mut e = enc();
    let mut stream = vec![0xFD, 250, 0, 0, 0, 1, 1, 0, 0, 0];
    let mut expect = Vec::new();
    for i in 0..3 {
        stream.extend(frame_of(&mut e, &heartbeat(40 + i)));
        expect.push(heartbeat(40 + i));
    }
    stream.extend(vec![0x55; 250]);
    let (frames, p) = parse_all(&stream);
    let got: Vec<_> = frames
        .iter()
        .filter_map(|f| f.decode::<HEARTBEAT_DATA>())
        .collect();
    assert_eq!(got, expect, "{:?}", p.stats());
    assert_eq!(p.stats().crc_errors, 1);
}

#[test]
fn a_frame_inside_a_valid_frames_payload_is_not_reported() {
    // The documented limit of resynchronisation: a candidate that passes every check wins.
    // Here a (genuinely valid) HEARTBEAT carries a whole heartbeat frame as its payload.
    let mut e = enc();
    let inner = frame_of(&mut e, &heartbeat(70));
    let outer = v2_frame(0, 0, 0, 0, HEARTBEAT_DATA::EXTRA_CRC, &inner);
    let (frames, p) = parse_all(&outer);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].payload(), &inner[..]);
    assert_eq!(p.stats().drops(), 0);
}

#[test]
fn unknown_id_is_counted() {
    // COMMAND_ACK (77) is not accepted input; nor is a made-up 24-bit id.
    let ack = v2_frame(0, 0, 0, 77, COMMAND_ACK_DATA::EXTRA_CRC, &[0x90, 0x01, 0]);
    let odd = v2_frame(0, 0, 0, 0x00AB_CDEF, 0, &[1, 2, 3]);
    let mut e = enc();
    let mut stream = ack.clone();
    stream.extend(&odd);
    stream.extend(frame_of(&mut e, &heartbeat(50)));
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 1);
    assert_eq!(p.stats().unknown_id, 2);
    assert_eq!(p.stats().frames_ok, 1);
}

#[test]
fn incompat_flag_0x02_is_dropped_unknown_compat_flags_ignored() {
    let mut payload = [0u8; 9];
    payload[8] = 3;
    let bad = v2_frame(0x02, 0, 0, 0, 50, &payload);
    let (frames, p) = parse_all(&bad);
    assert!(frames.is_empty());
    assert_eq!(p.stats().bad_flags, 1);
    let bad = v2_frame(0x81, 0, 0, 0, 50, &payload);
    let (frames, p) = parse_all(&bad);
    assert!(frames.is_empty());
    assert_eq!(p.stats().bad_flags, 1);

    let compat = v2_frame(0, 0xFF, 0, 0, 50, &payload);
    let (frames, p) = parse_all(&compat);
    assert_eq!(frames.len(), 1, "{:?}", p.stats());
    assert_eq!(frames[0].compat_flags, 0xFF);
}

#[test]
fn signed_frame_is_accepted_signature_skipped() {
    let mut payload = [0u8; 9];
    payload[8] = 3;
    let mut e = enc();
    let signed = v2_frame(0x01, 0, 9, 0, 50, &payload);
    assert_eq!(signed.len(), 10 + 9 + 2 + 13);
    let mut stream = signed.clone();
    stream.extend(frame_of(&mut e, &heartbeat(60)));
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 2, "{:?}", p.stats());
    assert!(frames[0].is_signed());
    assert_eq!(frames[0].wire_len(), signed.len());
    assert_eq!(frames[0].seq, 9);
    assert_eq!(frames[1].decode::<HEARTBEAT_DATA>(), Some(heartbeat(60)));
    assert_eq!(p.stats().bytes_discarded, 0);
    // A signed frame whose signature is cut off at the datagram end: dropped as truncated.
    let mut p = Parser::new();
    let mut n = 0;
    p.parse_datagram(&signed[..signed.len() - 1], |_| n += 1);
    assert_eq!(n, 0);
    assert_eq!(p.stats().truncated, 1);
}

#[test]
fn command_id_of_an_unknown_command() {
    // Command 31999 is not in the dialect: decode fails (InvalidEnum), command_id still works.
    let mut payload = [0u8; 33];
    payload[28..30].copy_from_slice(&31_999u16.to_le_bytes());
    payload[30] = 1;
    payload[31] = 1;
    let f = v2_frame(0, 0, 0, 76, COMMAND_LONG_DATA::EXTRA_CRC, &payload);
    let (frames, _) = parse_all(&f);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].command_id(), Some(31_999));
    assert!(frames[0].decode::<COMMAND_LONG_DATA>().is_none());
    // Same for COMMAND_INT (75), and a MAVSDK reboot (246, defined) truncated to 30 bytes.
    let mut payload = [0u8; 35];
    payload[28..30].copy_from_slice(&31_998u16.to_le_bytes());
    let f = v2_frame(0, 0, 0, 75, COMMAND_INT_DATA::EXTRA_CRC, &payload[..30]);
    let (frames, _) = parse_all(&f);
    assert_eq!(frames[0].command_id(), Some(31_998));
    assert!(frames[0].decode::<COMMAND_INT_DATA>().is_none());
    // The SMH trajectory command is defined.
    let mut e = enc();
    let mut cmd = command_long(MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY, 1.0);
    cmd.param2 = 0.0;
    let (frames, _) = parse_all(&frame_of(&mut e, &cmd));
    assert_eq!(
        frames[0].command_id(),
        Some(smh_dialect::MAV_CMD_SMH_FLY_TRAJECTORY_ID)
    );
}

#[test]
fn stats_drops_total() {
    let mut e = enc();
    let mut bad = frame_of(&mut e, &heartbeat(1));
    let l = bad.len() - 2;
    bad[l] ^= 1;
    let mut stream = bad;
    stream.extend(v2_frame(0x04, 0, 0, 0, 50, &[0; 9]));
    stream.extend(v2_frame(0, 0, 0, 999, 0, &[1]));
    stream.extend(frame_of(&mut e, &heartbeat(2)));
    let mut p = Parser::new();
    let mut n = 0;
    p.parse_datagram(&stream, |_| n += 1);
    let s = *p.stats();
    assert_eq!(n, 1);
    assert_eq!((s.crc_errors, s.bad_flags, s.unknown_id), (1, 1, 1));
    assert_eq!(s.drops(), 3);
    p.reset_stats();
    assert_eq!(p.stats().drops(), 0);
}

// ---------------------------------------------------------------------------------------------
// wire compatibility with mavlink-core's own writer

#[test]
fn frames_from_the_mavlink_core_writer_parse_and_ours_parse_there() {
    let header = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 77,
    };
    let msgs = [
        smh::MavMessage::HEARTBEAT(heartbeat(0x0004_0000)),
        smh::MavMessage::COMMAND_LONG(command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, f32::NAN)),
        smh::MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 2.5,
            target_system: 1,
            target_component: 1,
            param_id: "MIS_TAKEOFF_ALT".into(),
            ..PARAM_SET_DATA::DEFAULT
        }),
        smh::MavMessage::PING(PING_DATA {
            time_usec: 99,
            seq: 3,
            target_system: 0,
            target_component: 0,
        }),
        smh::MavMessage::SMH_ACTUATORS(SMH_ACTUATORS_DATA {
            t1: 19.6,
            ..SMH_ACTUATORS_DATA::DEFAULT
        }),
    ];
    let mut stream = Vec::new();
    for m in &msgs {
        let mut buf = [0u8; 300];
        let mut w: &mut [u8] = &mut buf;
        let n = smh_dialect::write_v2_msg(&mut w, header, m).unwrap();
        stream.extend_from_slice(&buf[..n]);
    }
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), msgs.len(), "{:?}", p.stats());
    for f in &frames {
        assert_eq!((f.sysid, f.compid, f.seq), (245, 190, 77));
    }
    assert_eq!(
        frames[0].decode::<HEARTBEAT_DATA>(),
        Some(heartbeat(0x0004_0000))
    );
    assert_eq!(
        frames[2].decode::<PARAM_SET_DATA>().unwrap().param_value,
        2.5
    );
    assert_eq!(frames[4].decode::<SMH_ACTUATORS_DATA>().unwrap().t1, 19.6);

    // Our encoder's bytes equal mavlink-core's for the same header and message.
    let mut e = Encoder::new(245, 190);
    e.seq = 77;
    for m in &msgs {
        let mut buf = [0u8; 300];
        let mut w: &mut [u8] = &mut buf;
        let n = smh_dialect::write_v2_msg(&mut w, header, m).unwrap();
        let ours = match m {
            smh::MavMessage::HEARTBEAT(d) => frame_of(&mut e, d),
            smh::MavMessage::COMMAND_LONG(d) => frame_of(&mut e, d),
            smh::MavMessage::PARAM_SET(d) => frame_of(&mut e, d),
            smh::MavMessage::PING(d) => frame_of(&mut e, d),
            smh::MavMessage::SMH_ACTUATORS(d) => frame_of(&mut e, d),
            _ => unreachable!(),
        };
        e.seq = 77;
        assert_eq!(ours, buf[..n].to_vec());
    }

    // And mavlink-core reads our frames.
    let mut e = Encoder::new(1, 1);
    let ack = COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        result: MavResult::MAV_RESULT_ACCEPTED,
        target_system: 245,
        target_component: 190,
        ..COMMAND_ACK_DATA::DEFAULT
    };
    let ctrl = SMH_CONTROLLER_DATA {
        time_boot_ms: 1,
        ..SMH_CONTROLLER_DATA::DEFAULT
    };
    for (bytes, want) in [
        (frame_of(&mut e, &ack), smh::MavMessage::COMMAND_ACK(ack)),
        (
            frame_of(&mut e, &ctrl),
            smh::MavMessage::SMH_CONTROLLER(ctrl),
        ),
    ] {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..bytes.len()].copy_from_slice(&bytes);
        assert!(raw.has_valid_crc::<smh::MavMessage>());
        assert_eq!((raw.system_id(), raw.component_id()), (1, 1));
        let m = <smh::MavMessage as Message>::parse(
            MavlinkVersion::V2,
            raw.message_id(),
            raw.payload(),
        )
        .expect("mavlink-core parses our frame");
        assert_eq!(m, want);
    }
}

// ---------------------------------------------------------------------------------------------
// queue

fn tagged(tag: u8, len: usize) -> Vec<u8> {
    let mut v = vec![tag; len];
    v[0] = 0xFD;
    v
}

#[test]
fn queue_fifo_and_drain_into() {
    let mut q: OutQueue<4> = OutQueue::new();
    assert!(q.is_empty());
    assert_eq!(
        q.push(Priority::Normal, &tagged(1, 100)),
        PushOutcome::Queued
    );
    assert_eq!(
        q.push(Priority::Critical, &tagged(2, 21)),
        PushOutcome::Queued
    );
    assert_eq!(q.push(Priority::Low, &tagged(3, 150)), PushOutcome::Queued);
    assert_eq!(q.len(), 3);
    // 280-byte datagram: frames 1 and 2 fit (121), 3 would make 271: fits too.
    let mut dgram = [0u8; 280];
    let n = q.drain_into(&mut dgram);
    assert_eq!(n, 271);
    assert_eq!(dgram[1], 1);
    assert_eq!(dgram[101], 2);
    assert_eq!(dgram[122], 3);
    assert!(q.is_empty());
    // Stops at the first frame that does not fit, keeping order.
    q.push(Priority::Low, &tagged(4, 200));
    q.push(Priority::Critical, &tagged(5, 100));
    let n = q.drain_into(&mut dgram);
    assert_eq!(n, 200);
    assert_eq!(
        q.front().map(|(b, p)| (b[1], p)),
        Some((5, Priority::Critical))
    );
    let mut out = [0u8; 50];
    assert_eq!(q.pop_into(&mut out), None, "too small: stays queued");
    assert_eq!(
        q.pop_with(|b, p| (b.len(), p)),
        Some((100, Priority::Critical))
    );
    assert_eq!(q.pop_with(|b, _| b.len()), None);
    // Oversized / empty frames refused.
    assert_eq!(q.push(Priority::High, &[]), PushOutcome::Invalid);
    assert_eq!(
        q.push(Priority::High, &[0u8; MAX_FRAME_LEN + 1]),
        PushOutcome::Invalid
    );
    assert_eq!(q.stats().invalid, 2);
    // A frame larger than drain_into's whole buffer is discarded, not blocking the queue.
    q.push(Priority::Normal, &tagged(6, 64));
    q.push(Priority::Normal, &tagged(7, 16));
    let mut tiny = [0u8; 32];
    assert_eq!(q.drain_into(&mut tiny), 16);
    assert_eq!(q.stats().unsendable, 1);
}

#[test]
fn queue_priority_drop_order() {
    let mut q: OutQueue<4> = OutQueue::new();
    q.push(Priority::Normal, &tagged(1, 10));
    q.push(Priority::Low, &tagged(2, 10));
    q.push(Priority::High, &tagged(3, 10));
    q.push(Priority::Low, &tagged(4, 10));
    assert!(q.is_full());
    // Full: a Normal frame drops the oldest Low (2).
    assert_eq!(
        q.push(Priority::Normal, &tagged(5, 10)),
        PushOutcome::Replaced(Priority::Low)
    );
    // Next the remaining Low (4).
    assert_eq!(
        q.push(Priority::Low, &tagged(6, 10)),
        PushOutcome::Replaced(Priority::Low)
    );
    // Now Normal 1, High 3, Normal 5, Low 6. A Low drops the Low 6 (equal priority, oldest).
    assert_eq!(
        q.push(Priority::Low, &tagged(7, 10)),
        PushOutcome::Replaced(Priority::Low)
    );
    // Critical drops the lowest: Low 7.
    assert_eq!(
        q.push(Priority::Critical, &tagged(8, 10)),
        PushOutcome::Replaced(Priority::Low)
    );
    // Now Normal 1, High 3, Normal 5, Critical 8. A Low is refused.
    assert_eq!(q.push(Priority::Low, &tagged(9, 10)), PushOutcome::Dropped);
    // High drops the oldest Normal (1).
    assert_eq!(
        q.push(Priority::High, &tagged(10, 10)),
        PushOutcome::Replaced(Priority::Normal)
    );
    let mut order = Vec::new();
    while let Some(t) = q.pop_with(|b, _| b[1]) {
        order.push(t);
    }
    assert_eq!(order, vec![3, 5, 8, 10], "FIFO of what remains");
    let s = q.stats();
    assert_eq!(s.dropped(Priority::Low), 5);
    assert_eq!(s.dropped(Priority::Normal), 1);
    assert_eq!(s.dropped(Priority::High), 0);
    assert_eq!(s.dropped(Priority::Critical), 0);
    assert_eq!(s.total_dropped(), 6);
    assert_eq!(s.queued, 9);
}

#[test]
fn heartbeat_never_dropped_under_a_flood() {
    let mut q = TxQueue::new();
    let mut e = Encoder::new(1, 1);
    let mut rng = Rng(12345);
    let mut heartbeats_pushed = 0u32;
    let mut heartbeats_sent = 0u32;
    let mut sent_seq = Vec::new();
    for i in 0..10_000u32 {
        if i % 100 == 0 {
            let out = q.push_message(Priority::Critical, &mut e, &heartbeat(i));
            assert!(out.is_queued());
            heartbeats_pushed += 1;
        }
        let out = if rng.next().is_multiple_of(2) {
            let c = SMH_CONTROLLER_DATA {
                time_boot_ms: i,
                ..SMH_CONTROLLER_DATA::DEFAULT
            };
            q.push_message(Priority::Low, &mut e, &c)
        } else {
            let a = SMH_ACTUATORS_DATA {
                time_boot_ms: i,
                ..SMH_ACTUATORS_DATA::DEFAULT
            };
            q.push_message(Priority::Normal, &mut e, &a)
        };
        assert_ne!(out, PushOutcome::Invalid);
        // The link drains one frame per 20 pushes: far too slow.
        if i % 20 == 0 {
            q.pop_with(|b, p| {
                if p == Priority::Critical {
                    heartbeats_sent += 1;
                    sent_seq.push(b[4]);
                }
            });
        }
    }
    assert_eq!(q.stats().dropped(Priority::Critical), 0);
    let queued_hb = q.count_of(Priority::Critical) as u32;
    assert_eq!(heartbeats_sent + queued_hb, heartbeats_pushed);
    assert!(q.stats().dropped(Priority::Low) + q.stats().dropped(Priority::Normal) > 5_000);
    // Everything left decodes, heartbeats included, in FIFO (sequence) order.
    let mut p = Parser::new();
    let mut hb = 0;
    let mut dgram = [0u8; 1500];
    loop {
        let n = q.drain_into(&mut dgram);
        if n == 0 {
            break;
        }
        p.parse_datagram(&dgram[..n], |f| {
            if f.msg_id == 0 {
                hb += 1;
            }
        });
    }
    assert_eq!(hb, queued_hb);
    assert_eq!(p.stats().drops(), 0);
}

#[test]
fn all_critical_queue_replaces_the_oldest_critical() {
    let mut q: OutQueue<2> = OutQueue::new();
    q.push(Priority::Critical, &tagged(1, 10));
    q.push(Priority::Critical, &tagged(2, 10));
    assert_eq!(q.push(Priority::High, &tagged(3, 10)), PushOutcome::Dropped);
    assert_eq!(
        q.push(Priority::Critical, &tagged(4, 10)),
        PushOutcome::Replaced(Priority::Critical)
    );
    assert_eq!(q.front().unwrap().0[1], 2);
    assert_eq!(q.stats().dropped(Priority::High), 1);
    assert_eq!(q.stats().dropped(Priority::Critical), 1);
}

#[test]
fn default_priorities() {
    assert_eq!(Priority::for_message(0), Priority::Critical);
    assert_eq!(Priority::for_message(77), Priority::Critical);
    assert_eq!(Priority::for_message(22), Priority::High);
    assert_eq!(Priority::for_message(253), Priority::High);
    assert_eq!(
        Priority::for_message(smh_dialect::SMH_CONTROLLER_ID),
        Priority::Low
    );
    assert_eq!(Priority::for_message(32), Priority::Normal);
    assert!(Priority::Low < Priority::Normal && Priority::High < Priority::Critical);
}

#[test]
fn ram_sizes() {
    use core::mem::size_of;
    let parser = size_of::<Parser>();
    let frame = size_of::<Frame>();
    let queue = size_of::<TxQueue>();
    println!(
        "size_of Parser = {parser}, Frame = {frame}, TxQueue = {queue}, Encoder = {}",
        size_of::<Encoder>()
    );
    assert!(parser <= 320, "Parser {parser}");
    assert!(frame <= 288, "Frame {frame}"); // payload 255 + header fields + CRC + signature trailer
    assert!(queue <= 32 * 284 + 32 + 64, "TxQueue {queue}");
}
