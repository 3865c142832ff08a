//! MAVLink 2 signing: the core against pymavlink's test vector, and the node's rules (trust on
//! first use, signed-only with a key, replay, stale, table full, key change and removal).

#![allow(deprecated)] // PING

mod common;

use common::{command_long, Gcs, GCS_COMP, GCS_SYS};
use sha2::{Digest, Sha256};
use smh_dialect::smh::*;
use smh_dialect::{calculate_crc, MavlinkReader, MavlinkVersion};
use smh_firmware::link::signing::{signature, timestamp_from_unix_us, Refusal, STALE_LIMIT};
use smh_firmware::link::{lookup, Parser, SecretKey, Signing};

fn passphrase_key(pass: &str) -> SecretKey {
    SecretKey::new(Sha256::digest(pass.as_bytes()).into())
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// pymavlink 2.4.50: key = sha256("passphrase"), HEARTBEAT from 255/190 signed on link 1 at
/// timestamp 0x123456789A (docs/signing.md).
const VECTOR: &str = "fd09010000ffbe000000000000000608000003bbd3019a785634120063dc2e4a232d";

fn parse_one(bytes: &[u8]) -> smh_firmware::link::Frame {
    let mut p = Parser::new();
    let mut out = Vec::new();
    p.parse_datagram(bytes, |f| out.push(f.clone()));
    assert_eq!(out.len(), 1, "one frame in {bytes:02x?}");
    out.pop().unwrap()
}

#[test]
fn pymavlink_test_vector_signature_and_check() {
    let key = passphrase_key("passphrase");
    assert_eq!(
        &key.bytes()[..4],
        &[0x1e, 0x08, 0x9e, 0x3c],
        "sha256(passphrase) starts 1e089e3c"
    );
    let wire = hex(VECTOR);
    let body = &wire[..wire.len() - 13];
    assert_eq!(
        signature(&key, body, 1, 0x12_3456_789A),
        wire[wire.len() - 6..],
        "our signature of the frame equals pymavlink's"
    );
    let f = parse_one(&wire);
    let mut s = Signing::new();
    s.set_key(Some(key), 0);
    assert_eq!(s.admit(&f), Ok(()));
    assert_eq!(s.admit(&f), Err(Refusal::Replay), "the same frame again");
    let mut other = Signing::new();
    other.set_key(Some(passphrase_key("another")), 0);
    assert_eq!(other.admit(&f), Err(Refusal::BadSignature), "wrong key");
}

#[test]
fn a_flipped_bit_anywhere_in_the_signed_part_fails() {
    let key = passphrase_key("passphrase");
    let wire = hex(VECTOR);
    let n = wire.len();
    let crc_at = n - 13 - 2;
    for byte in 1..n {
        for bit in 0..8 {
            let mut w = wire.clone();
            w[byte] ^= 1 << bit;
            if byte == 2 {
                continue; // the flags byte: unsigned or unknown flags (parser's job)
            }
            if byte < crc_at + 2 {
                // Header, payload or CRC: fix up the CRC so the frame reaches the check.
                let extra = lookup(0).unwrap().crc_extra;
                if byte < crc_at {
                    let crc = calculate_crc(&w[1..crc_at], extra);
                    w[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
                }
            }
            let mut p = Parser::new();
            let mut frames = Vec::new();
            p.parse_datagram(&w, |f| frames.push(f.clone()));
            let mut s = Signing::new();
            s.set_key(Some(key), 0);
            for f in &frames {
                assert_ne!(
                    s.admit(f),
                    Ok(()),
                    "byte {byte} bit {bit} flipped was accepted"
                );
            }
        }
    }
}

#[test]
fn timestamps_count_10_us_since_2015() {
    assert_eq!(timestamp_from_unix_us(1_420_070_400_000_000), 0);
    assert_eq!(timestamp_from_unix_us(1_420_070_401_000_000), 100_000);
    assert_eq!(timestamp_from_unix_us(0), 0);
}

// ------------------------------------------------------------------ the node's rules

/// A ground station that signs: frames from mavlink-core's writer, flagged, re-CRC'd and
/// signed with `key` on `link_id` at `ts`.
fn sign(wire: &[u8], key: &SecretKey, link_id: u8, ts: u64) -> Vec<u8> {
    let mut w = wire.to_vec();
    w[2] |= 0x01;
    let id = u32::from_le_bytes([w[7], w[8], w[9], 0]);
    let crc_at = w.len() - 2;
    let crc = calculate_crc(&w[1..crc_at], lookup(id).unwrap().crc_extra);
    w[crc_at..].copy_from_slice(&crc.to_le_bytes());
    let sig = signature(key, &w, link_id, ts);
    w.push(link_id);
    w.extend_from_slice(&ts.to_le_bytes()[..6]);
    w.extend_from_slice(&sig);
    w
}

fn setup_signing(g: &mut Gcs, key: [u8; 32], ts: u64, target: u8) -> Vec<u8> {
    g.frame(&MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        initial_timestamp: ts,
        target_system: target,
        target_component: 1,
        secret_key: key,
    }))
}

fn arm_frame(g: &mut Gcs) -> Vec<u8> {
    g.frame(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        1,
        1,
    ))
}

/// A command that is always answered and never arms (key changes are refused while armed).
fn disarm_frame(g: &mut Gcs) -> Vec<u8> {
    g.frame(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0; 7],
        1,
        1,
    ))
}

fn acks(g: &mut Gcs) -> Vec<MavResult> {
    g.take_inbox()
        .into_iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .collect()
}

fn texts(g: &Gcs) -> Vec<String> {
    g.messages(|m| match m {
        MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
        _ => None,
    })
}

const T0: u64 = 500_000_000_000; // about 2031 in signing time

/// A vehicle keyed (trust on first use) with sha256("passphrase") at T0.
/// A PING to everyone: a frame that changes nothing, to open streams with.
fn ping_frame(g: &mut Gcs) -> Vec<u8> {
    g.frame(&MavMessage::PING(PING_DATA {
        time_usec: 1,
        seq: 1,
        target_system: 0,
        target_component: 0,
    }))
}

fn keyed() -> (Gcs, SecretKey) {
    let mut g = Gcs::new();
    let key = passphrase_key("passphrase");
    let f = setup_signing(&mut g, *key.bytes(), T0, 1);
    g.send_bytes(&f);
    assert!(
        g.node.signing_enabled(),
        "unsigned SETUP_SIGNING with no key sets it"
    );
    assert!(texts(&g).iter().any(|t| t == "Signing key set"));
    g.take_inbox();
    (g, key)
}

#[test]
fn with_a_key_unsigned_commands_are_refused_and_signed_ones_run() {
    let (mut g, key) = keyed();
    let arm = arm_frame(&mut g);
    g.send_bytes(&arm);
    assert!(acks(&mut g).is_empty(), "unsigned arm got an answer");
    assert_eq!(g.node.signing_stats().unsigned_refused, 1);
    assert!(!g.node.flight().armed());
    g.send_bytes(&sign(&arm, &key, 0, T0 + 1));
    assert_eq!(acks(&mut g), vec![MavResult::MAV_RESULT_ACCEPTED]);
    assert!(g.node.flight().armed());
    // Unsigned HEARTBEAT still passes (the link-loss failsafe needs it).
    let hb = g.frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    }));
    g.send_bytes(&hb);
    assert_eq!(g.node.signing_stats().unsigned_allowed, 1);
    g.tick();
    let sys = g
        .messages(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.errors_count1),
            _ => None,
        })
        .pop();
    assert!(
        sys.is_none() || sys == Some(1),
        "SYS_STATUS errors_count1 = refused"
    );
}

#[test]
fn everything_the_vehicle_sends_is_signed_per_link_with_increasing_timestamps() {
    let (mut g, key) = keyed();
    g.ticks(120);
    let mut gcs_side = Signing::new();
    gcs_side.set_key(Some(key), 0);
    let (mut last_ts, mut frames) = ([0u64; 2], 0);
    for _ in 0..30 {
        g.now_us += 10_000;
        let state = g.state;
        g.node.tick(g.now_us, &state);
        let mut a = [0u8; 1500];
        let n = g.node.transmit_on(0, &mut a);
        let mut b = [0u8; 1500];
        let m = g.node.reseal(1, &a[..n], &mut b);
        assert_eq!(m, n);
        for (link, bytes) in [(0usize, &a[..n]), (1, &b[..m])] {
            // Walk the frames (telemetry ids are unknown to the vehicle's own parser).
            let mut at = 0;
            while at < bytes.len() {
                let w = &bytes[at..];
                assert_eq!(w[0], 0xFD);
                assert_eq!(w[2] & 0x01, 0x01, "unsigned frame out");
                let body = 10 + usize::from(w[1]) + 2;
                let t = &w[body..body + 13];
                assert_eq!(t[0], link as u8, "link id");
                let mut tb = [0u8; 8];
                tb[..6].copy_from_slice(&t[1..7]);
                let ts = u64::from_le_bytes(tb);
                assert!(ts > last_ts[link], "timestamps increase on link {link}");
                assert!(ts >= T0);
                assert_eq!(signature(&key, &w[..body], t[0], ts), t[7..13], "signature");
                last_ts[link] = ts;
                frames += 1;
                at += body + 13;
            }
            // mavlink-core's reader reads them all.
            let mut r = MavlinkReader::new(bytes);
            let mut read = 0;
            while r.read_message::<MavMessage>(MavlinkVersion::V2).is_ok() {
                read += 1;
            }
            assert!(read > 0 || bytes.is_empty());
        }
        // HEARTBEATs verify with the key (links 0 and 1 are two streams).
        let mut p = Parser::new();
        p.parse_datagram(&a[..n], |f| {
            if f.msg_id == 0 {
                assert_eq!(gcs_side.admit(f), Ok(()));
            }
        });
    }
    assert!(frames > 30, "{frames} frames");
    assert!(g.node.signing_stats().signed_out > 30);
}

#[test]
fn replay_on_the_same_and_on_another_link_is_refused() {
    let (mut g, key) = keyed();
    let arm = sign(&arm_frame(&mut g), &key, 0, T0 + 10);
    g.send_bytes(&arm);
    assert_eq!(acks(&mut g).len(), 1);
    g.send_bytes(&arm);
    assert!(acks(&mut g).is_empty());
    assert_eq!(g.node.signing_stats().replay, 1);
    // The same bytes on another link: the stream (sys, comp, link id 0) is shared.
    g.node.receive_datagram(1, &arm, g.now_us);
    g.collect();
    assert!(acks(&mut g).is_empty());
    assert_eq!(g.node.signing_stats().replay, 2);
    // A tampered link id breaks the signature.
    let mut t = arm.clone();
    let at = t.len() - 13;
    t[at] = 5;
    g.send_bytes(&t);
    assert_eq!(g.node.signing_stats().bad_signature, 1);
}

#[test]
fn a_forged_future_timestamp_does_not_lock_out_the_real_stream() {
    let (mut g, key) = keyed();
    let wrong = passphrase_key("attacker");
    let forged = sign(&arm_frame(&mut g), &wrong, 0, T0 + 1_000_000_000);
    g.send_bytes(&forged);
    assert_eq!(g.node.signing_stats().bad_signature, 1);
    let real = sign(&arm_frame(&mut g), &key, 0, T0 + 5);
    g.send_bytes(&real);
    assert_eq!(acks(&mut g), vec![MavResult::MAV_RESULT_ACCEPTED]);
}

#[test]
fn a_stale_new_stream_is_refused_and_a_recent_one_accepted() {
    let (mut g, key) = keyed();
    let stale = sign(&arm_frame(&mut g), &key, 3, T0 - STALE_LIMIT - 100);
    g.send_bytes(&stale);
    assert_eq!(g.node.signing_stats().stale, 1);
    assert!(acks(&mut g).is_empty());
    let recent = sign(&arm_frame(&mut g), &key, 3, T0 - STALE_LIMIT + 100);
    g.send_bytes(&recent);
    assert_eq!(acks(&mut g).len(), 1);
}

#[test]
fn a_full_stream_table_refuses_new_streams_but_serves_known_ones() {
    let (mut g, key) = keyed();
    for link in 0..16u8 {
        let f = sign(&ping_frame(&mut g), &key, link, T0 + 1);
        g.send_bytes(&f);
    }
    assert_eq!(g.node.signing_stats().accepted, 16);
    let f = sign(&ping_frame(&mut g), &key, 200, T0 + 2);
    g.send_bytes(&f);
    assert_eq!(g.node.signing_stats().table_full, 1);
    let f = sign(&ping_frame(&mut g), &key, 7, T0 + 3);
    g.send_bytes(&f);
    assert_eq!(g.node.signing_stats().accepted, 17);
}

#[test]
fn unknown_incompat_flags_and_a_truncated_trailer_are_dropped_by_the_parser() {
    let (mut g, key) = keyed();
    let arm = sign(&arm_frame(&mut g), &key, 0, T0 + 1);
    let mut flags = arm.clone();
    flags[2] |= 0x04;
    g.send_bytes(&flags);
    g.send_bytes(&arm[..arm.len() - 4]);
    assert!(acks(&mut g).is_empty());
    let s = g.node.link_stats();
    assert_eq!((s.bad_flags, s.truncated), (1, 1));
    assert_eq!(g.node.signing_stats().accepted, 0);
}

#[test]
fn setup_signing_rules() {
    let (mut g, key) = keyed();
    let new_key = passphrase_key("new");
    // Unsigned change while keyed: refused.
    let f = setup_signing(&mut g, *new_key.bytes(), T0, 1);
    g.send_bytes(&f);
    assert_eq!(g.node.signing_record().unwrap().key, key);
    // Signed, but to another system: ignored.
    let f = sign(
        &setup_signing(&mut g, *new_key.bytes(), T0, 7),
        &key,
        0,
        T0 + 1,
    );
    g.send_bytes(&f);
    assert_eq!(g.node.signing_record().unwrap().key, key);
    // Signed while armed: refused.
    let arm = sign(&arm_frame(&mut g), &key, 0, T0 + 2);
    g.send_bytes(&arm);
    assert!(g.node.flight().armed());
    g.take_inbox();
    let f = sign(
        &setup_signing(&mut g, *new_key.bytes(), T0, 1),
        &key,
        0,
        T0 + 3,
    );
    g.send_bytes(&f);
    assert_eq!(g.node.signing_record().unwrap().key, key);
    assert!(texts(&g).iter().any(|t| t.contains("refused while armed")));
    let disarm = g.frame(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0; 7],
        1,
        1,
    ));
    g.send_bytes(&sign(&disarm, &key, 0, T0 + 4));
    assert!(!g.node.flight().armed());
    // Signed with the current key, disarmed: changed.
    let f = sign(
        &setup_signing(&mut g, *new_key.bytes(), T0, 1),
        &key,
        0,
        T0 + 5,
    );
    g.send_bytes(&f);
    assert_eq!(g.node.signing_record().unwrap().key, new_key);
    // The old key no longer works.
    let arm = sign(&arm_frame(&mut g), &key, 0, T0 + 6);
    g.send_bytes(&arm);
    assert!(!g.node.flight().armed());
    // Removal: all-zero key, signed with the current key.
    let f = sign(&setup_signing(&mut g, [0; 32], 0, 1), &new_key, 0, T0 + 7);
    g.send_bytes(&f);
    assert!(!g.node.signing_enabled());
    let arm = arm_frame(&mut g);
    g.send_bytes(&arm);
    assert!(g.node.flight().armed(), "unsigned works again");
    let _ = (GCS_SYS, GCS_COMP);
}

#[test]
fn a_restart_keeps_the_key_and_refuses_frames_from_before_it() {
    let (mut g, key) = keyed();
    let old = sign(&arm_frame(&mut g), &key, 0, T0 + 50);
    g.send_bytes(&old);
    assert_eq!(acks(&mut g).len(), 1);
    let disarm = g.frame(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0; 7],
        1,
        1,
    ));
    g.send_bytes(&sign(&disarm, &key, 0, T0 + 60));
    let record = g.node.signing_record().unwrap();
    // Reboot on the saved record, with a 1 s save interval.
    let mut h = Gcs::new();
    h.node.restore_signing(
        &record,
        smh_firmware::node::signing::restore_margin(1_000_000),
    );
    assert!(h.node.signing_enabled());
    h.send_bytes(&old);
    assert!(acks(&mut h).is_empty(), "a frame from before the restart");
    assert_eq!(h.node.signing_stats().stale, 1);
    // A client on the real clock (past the restored one) gets through.
    let now = h.node.signing_record().unwrap().timestamp;
    let fresh = sign(&arm_frame(&mut h), &key, 0, now);
    h.send_bytes(&fresh);
    assert_eq!(acks(&mut h).len(), 1);
}

#[test]
fn the_key_is_not_in_debug_output() {
    let key = passphrase_key("passphrase");
    let text = format!("{key:?}");
    assert!(!text.contains("1e") && text.contains(".."), "{text}");
}

#[test]
fn the_signing_record_round_trips_and_a_restored_vehicle_refuses_old_frames() {
    use smh_firmware::storage::{RecordKind, SIGNING_RECORD_LEN};
    let (mut g, key) = keyed();
    let old = sign(&arm_frame(&mut g), &key, 0, T0 + 50);
    g.send_bytes(&old);
    assert_eq!(acks(&mut g).len(), 1);
    let mut rec = [0u8; SIGNING_RECORD_LEN];
    let n = g.node.save_record(RecordKind::Signing, &mut rec).unwrap();
    assert_eq!(n, SIGNING_RECORD_LEN);
    // A flipped bit: refused, the vehicle stays unkeyed.
    let mut bad = rec;
    bad[20] ^= 4;
    let mut h = Gcs::new();
    assert!(h.node.load_record(RecordKind::Signing, &bad).is_err());
    assert!(!h.node.signing_enabled());
    h.node.load_record(RecordKind::Signing, &rec).unwrap();
    assert_eq!(h.node.signing_record().unwrap().key, key);
    h.send_bytes(&old);
    assert!(acks(&mut h).is_empty(), "replay from before the restart");
    let ts = h.node.signing_record().unwrap().timestamp;
    assert!(ts > T0 + 50 + STALE_LIMIT, "restored clock {ts}");
    // Removing the key persists as "off".
    let off = sign(&setup_signing(&mut h, [0; 32], 0, 1), &key, 0, ts + 1);
    h.send_bytes(&off);
    assert!(!h.node.signing_enabled());
    let n = h.node.save_record(RecordKind::Signing, &mut rec).unwrap();
    let mut k = Gcs::new();
    k.node.load_record(RecordKind::Signing, &rec[..n]).unwrap();
    assert!(!k.node.signing_enabled());
}

#[test]
fn a_timestamp_near_the_48_bit_end_is_refused_so_the_clock_can_always_advance() {
    use smh_firmware::link::signing::MAX_ACCEPTED_TIMESTAMP;
    let (mut g, key) = keyed();
    let f = sign(&arm_frame(&mut g), &key, 9, MAX_ACCEPTED_TIMESTAMP + 1);
    g.send_bytes(&f);
    assert_eq!(g.node.signing_stats().far_future, 1);
    assert!(acks(&mut g).is_empty());
    let f = sign(&arm_frame(&mut g), &key, 9, MAX_ACCEPTED_TIMESTAMP);
    g.send_bytes(&f);
    assert_eq!(acks(&mut g).len(), 1, "the last accepted timestamp");
    // The vehicle still signs with increasing timestamps.
    g.ticks(3);
    assert_eq!(g.node.signing_stats().clock_exhausted, 0);
}

#[test]
fn setting_the_same_key_again_does_not_reopen_replays() {
    let (mut g, key) = keyed();
    let arm = sign(&arm_frame(&mut g), &key, 0, T0 + 10);
    g.send_bytes(&arm);
    assert_eq!(acks(&mut g).len(), 1);
    // MAVProxy's `signing setup` sent again: the same key, signed with it.
    let again = sign(
        &setup_signing(&mut g, *key.bytes(), T0, 1),
        &key,
        0,
        T0 + 11,
    );
    g.send_bytes(&again);
    g.take_inbox();
    g.send_bytes(&arm);
    assert!(
        acks(&mut g).is_empty(),
        "replayed after the key was set again"
    );
    assert_eq!(g.node.signing_stats().replay, 1);
}

#[test]
fn a_client_that_restarts_its_clock_at_a_key_change_is_not_refused() {
    let (mut g, key) = keyed();
    // The client's last frame under the old key carries a timestamp 1 s ahead of the one it
    // starts the new key with (its clock had been pulled ahead by the vehicle's).
    let cmd = sign(&disarm_frame(&mut g), &key, 0, T0 + 100_000);
    g.send_bytes(&cmd);
    assert_eq!(acks(&mut g).len(), 1);
    let key2 = SecretKey::new([0x5A; 32]);
    let change = sign(
        &setup_signing(&mut g, *key2.bytes(), T0, 1),
        &key,
        0,
        T0 + 100_001,
    );
    g.send_bytes(&change);
    g.take_inbox();
    let cmd2 = sign(&disarm_frame(&mut g), &key2, 0, T0 + 10);
    g.send_bytes(&cmd2);
    assert_eq!(acks(&mut g).len(), 1, "the first frame under the new key");
    assert_eq!(g.node.signing_stats().replay, 0);
    // Replay protection holds under the new key.
    g.send_bytes(&cmd2);
    assert!(acks(&mut g).is_empty());
    assert_eq!(g.node.signing_stats().replay, 1);
    // The old key's frames no longer pass at all.
    let old = sign(&disarm_frame(&mut g), &key, 0, T0 + 200_000);
    g.send_bytes(&old);
    assert!(acks(&mut g).is_empty());
}

#[test]
fn a_frame_replayed_after_the_key_went_away_and_came_back_is_refused() {
    // Found by the `signing` fuzz target: a key change emptied the stream table, so A, B, A
    // let a frame signed under the first A through again within the 60 s staleness window.
    let (mut g, key) = keyed();
    // A command that leaves the vehicle disarmed (key changes are refused while armed).
    let cmd = sign(&disarm_frame(&mut g), &key, 0, T0 + 10);
    g.send_bytes(&cmd);
    assert_eq!(acks(&mut g).len(), 1);
    let key2 = SecretKey::new([0x5A; 32]);
    let to_b = sign(
        &setup_signing(&mut g, *key2.bytes(), T0, 1),
        &key,
        0,
        T0 + 11,
    );
    g.send_bytes(&to_b);
    let back = sign(
        &setup_signing(&mut g, *key.bytes(), T0, 1),
        &key2,
        0,
        T0 + 12,
    );
    g.send_bytes(&back);
    g.take_inbox();
    assert_eq!(g.node.signing_record().map(|r| r.key), Some(key));
    g.send_bytes(&cmd);
    assert!(acks(&mut g).is_empty(), "replayed after A, B, A");
    assert_eq!(g.node.signing_stats().replay, 1);
    // Off and on again (the zero key, then the key, both unsigned while off): still refused.
    let off = sign(&setup_signing(&mut g, [0; 32], 0, 1), &key, 0, T0 + 13);
    g.send_bytes(&off);
    assert!(!g.node.signing_enabled());
    let on = setup_signing(&mut g, *key.bytes(), T0, 1);
    g.send_bytes(&on);
    g.take_inbox();
    g.send_bytes(&cmd);
    assert!(acks(&mut g).is_empty(), "replayed after off and on");
    assert_eq!(g.node.signing_stats().replay, 2);
}

#[test]
fn a_full_table_of_another_keys_streams_makes_room_for_the_new_key() {
    let (mut g, key) = keyed();
    for link in 0..16u8 {
        let f = sign(&ping_frame(&mut g), &key, link, T0 + 1 + u64::from(link));
        g.send_bytes(&f);
    }
    let key2 = SecretKey::new([0x5A; 32]);
    let change = sign(
        &setup_signing(&mut g, *key2.bytes(), T0, 1),
        &key,
        0,
        T0 + 100,
    );
    g.send_bytes(&change);
    g.take_inbox();
    let before = g.node.signing_stats().accepted;
    for link in 0..16u8 {
        let f = sign(&ping_frame(&mut g), &key2, link, T0 + 200);
        g.send_bytes(&f);
    }
    assert_eq!(g.node.signing_stats().accepted, before + 16);
    assert_eq!(g.node.signing_stats().table_full, 0);
}

#[test]
fn a_setup_signing_initial_timestamp_cannot_pin_the_clock_at_its_end() {
    let (mut g, key) = keyed();
    let f = sign(
        &setup_signing(&mut g, *key.bytes(), u64::MAX, 1),
        &key,
        0,
        T0 + 1,
    );
    g.send_bytes(&f);
    g.ticks(5);
    assert_eq!(g.node.signing_stats().clock_exhausted, 0);
    assert!(g.node.signing_stats().signed_out > 0);
}

#[test]
fn the_signing_record_is_written_rarely_and_a_crash_restart_still_refuses_replays() {
    use smh_firmware::node::signing::PERSIST_INTERVAL;
    use smh_firmware::storage::{RecordKind, SIGNING_RECORD_LEN};
    let (mut g, key) = keyed();
    // The signing clock on the Unix clock, 1 s past T0.
    let unix0 = 1_420_070_400_000_000 + T0 * 10 + 1_000_000;
    let record = |g: &Gcs| {
        let mut rec = [0u8; SIGNING_RECORD_LEN];
        let n = g.node.save_record(RecordKind::Signing, &mut rec).unwrap();
        rec[..n].to_vec()
    };
    g.node.set_signing_time(unix0);
    g.tick();
    let first = record(&g);
    // Disarmed for 4 min 59 s with the clock running (the board polls its records every
    // second): the record's bytes do not change, so nothing is written.
    let mut writes = 0;
    let mut last = first.clone();
    for s in 1..300u64 {
        g.node.set_signing_time(unix0 + s * 1_000_000);
        g.tick();
        let r = record(&g);
        if r != last {
            writes += 1;
            last = r;
        }
    }
    assert_eq!(writes, 0, "no write within the 5 min");
    // A frame accepted just before a crash, stamped with the running clock.
    let late = sign(&arm_frame(&mut g), &key, 0, g.node.signing_clock());
    g.send_bytes(&late);
    assert_eq!(acks(&mut g).len(), 1);
    let crashed = record(&g);
    assert_eq!(crashed, first, "still the record of 5 min ago");
    // The crash: reboot on that record (no clean shutdown). The restored clock covers the
    // 5 min the record was behind, so the late frame is stale.
    let mut h = Gcs::new();
    h.node.load_record(RecordKind::Signing, &crashed).unwrap();
    h.send_bytes(&late);
    assert!(
        acks(&mut h).is_empty(),
        "a frame from before the crash was replayed"
    );
    assert_eq!(h.node.signing_stats().stale, 1);

    // On the old vehicle: armed since the frame; at 5 min the record is due, then at the
    // disarm, at a clean shutdown (with the exact clock).
    g.node.set_signing_time(unix0 + 300 * 1_000_000);
    g.tick();
    let at_5_min = record(&g);
    assert_ne!(
        at_5_min, first,
        "due after PERSIST_INTERVAL ({PERSIST_INTERVAL})"
    );
    g.node.set_signing_time(unix0 + 301 * 1_000_000);
    g.tick();
    assert_eq!(record(&g), at_5_min);
    let disarm = sign(&disarm_frame(&mut g), &key, 0, g.node.signing_clock());
    g.send_bytes(&disarm);
    g.node.set_signing_time(unix0 + 302 * 1_000_000);
    g.tick();
    assert!(!g.node.flight().armed());
    assert_ne!(record(&g), at_5_min, "due at the disarm");
    g.node.set_signing_time(unix0 + 303 * 1_000_000);
    g.tick();
    g.node.prepare_shutdown();
    assert_eq!(
        g.node.signing_record().unwrap().timestamp,
        g.node.signing_clock(),
        "a clean shutdown keeps the exact clock"
    );
}
