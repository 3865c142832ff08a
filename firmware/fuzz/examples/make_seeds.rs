//! Writes the committed seed corpus, `seeds/<target>/<name>`: a few inputs per target that
//! already reach deep states (an armed takeoff, an uploaded and flown mission, a parameter
//! listing, good frames amid garbage), so a fuzzing run starts from there.
//!
//!     cargo run --example make_seeds
//!
//! The bytes follow each harness's decoding (src/*.rs); after a change to a decoder, run this
//! again. `cargo test` replays every seed.

use smh_firmware::link::{Encoder, MESSAGES};
use smh_firmware_fuzz::wire::{self, id, off, Payload, Version};
use std::fs;
use std::path::PathBuf;

fn write(target: &str, name: &str, data: &[u8]) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("seeds")
        .join(target);
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join(name), data).unwrap();
    println!("seeds/{target}/{name}: {} bytes", data.len());
}

fn heartbeat(enc: &mut Encoder, version: Version) -> Vec<u8> {
    let mut p = Payload::new(9);
    p.u8(off::HEARTBEAT_TYPE, 6);
    p.u8(8, 3);
    wire::frame(enc, id::HEARTBEAT, &p, version)
}

fn arm_payload(arm: f32) -> Payload {
    smh_firmware_fuzz::gen::command_payload(
        400,
        &[arm, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        (1, 1),
        false,
    )
}

/// Sim::send's transport byte: plain MAVLink 2, a datagram on link 0.
const V2_DATAGRAM: u8 = 0x40;

/// node_frames / mission / params: a command op as `node::command` decodes it: the command's
/// index in gen::COMMANDS, "shaped" parameters, to (1, 1), COMMAND_LONG, a plain datagram.
fn command(op: u8, index: u8, shaped_params: &[u8]) -> Vec<u8> {
    let mut v = vec![op, index, 1];
    v.extend_from_slice(shaped_params);
    v.extend_from_slice(&[1, 1, V2_DATAGRAM]);
    v
}

fn main() {
    // One encoder for the parser and node seeds: their frames' sequence numbers run on.
    let mut enc = Encoder::new(245, 190);
    parser_seeds(&mut enc);
    node_seeds(&mut enc);
    node_frames_seeds();
    mission_seeds();
    params_seeds();
}

/// The `parser` target's seeds.
fn parser_seeds(enc: &mut Encoder) {
    // parser: split point, then good frames of every version amid garbage and false starts.
    let mut s = vec![40, 0];
    s.extend(heartbeat(enc, Version::V2));
    s.extend_from_slice(&[0x00, 0xFD, 0x03, 0x55, 0xFE, 0x11]);
    s.extend(heartbeat(enc, Version::V1));
    s.extend(heartbeat(enc, Version::V2Signed([7; 13])));
    let cmd = arm_payload(1.0);
    s.extend(wire::frame(enc, id::COMMAND_LONG, &cmd, Version::V2));
    let mut truncated = wire::frame(enc, id::COMMAND_LONG, &cmd, Version::V2);
    truncated.truncate(20);
    s.extend(truncated);
    write("parser", "mixed-frames", &s);
    let mut all = vec![0, 1];
    for (i, spec) in MESSAGES.iter().enumerate() {
        let mut p = Payload::new(usize::from(spec.len));
        p.bytes[..usize::from(spec.len)].fill(i as u8);
        all.extend(wire::frame(enc, spec.id, &p, Version::V2));
    }
    write("parser", "every-message", &all);
}

/// The `node` target's seeds.
fn node_seeds(enc: &mut Encoder) {
    // node: a 32-frame queue, auto drain; heartbeat and arm as datagrams, ticks, a stream.
    let mut n = vec![1, 1];
    for f in [
        heartbeat(enc, Version::V2),
        wire::frame(enc, id::COMMAND_LONG, &arm_payload(1.0), Version::V2),
    ] {
        n.extend_from_slice(&[0x00, 0x01, f.len() as u8]);
        n.extend(f);
        n.extend_from_slice(&[0x04, 0x00, 15]); // 16 ticks of 10 ms
    }
    let f = heartbeat(enc, Version::V2);
    n.extend_from_slice(&[0x02, 0x01, f.len() as u8]);
    n.extend(f);
    n.extend_from_slice(&[0x01]); // stream chunking: one byte at a time
    write("node", "heartbeat-arm-ticks", &n);
}

/// The `node_frames` target's seeds.
fn node_frames_seeds() {
    // node_frames: arm, take off, tick until airborne, land.
    let mut nf = Vec::new();
    nf.extend(command(0x07, 0, &[0, 0])); // ARM (1.0, 0.0)
    nf.extend(command(0x07, 2, &[0; 7])); // NAV_TAKEOFF, seven 0.0 parameters
    for _ in 0..12 {
        nf.extend_from_slice(&[0x09, 0x00, 15]); // 16 ticks following the reference
    }
    nf.extend(command(0x07, 3, &[0; 7])); // NAV_LAND
    for _ in 0..12 {
        nf.extend_from_slice(&[0x09, 0x00, 15]);
    }
    write("node_frames", "arm-takeoff-land", &nf);
    // node_frames: the estimator on HIL_SENSOR + motion capture, through the board loop.
    let mut est = Vec::new();
    for _ in 0..4 {
        est.extend_from_slice(&[0x0C, 31, 1, 2]); // 32 sensor ticks, board loop, mocap / 3
                                                  // Noise bytes (a few mm/s^2, mrad/s: a frozen IMU is refused): 7 per tick, one more
                                                  // per motion-capture fix (11 of 32 ticks).
        est.extend((0..32 * 7 + 11).map(|i: u32| ((i * 37 % 11) as u8).wrapping_sub(5)));
    }
    est.extend(command(0x07, 0, &[0, 0]));
    write("node_frames", "sensors-estimator", &est);
}

/// The `mission` target's seeds.
fn mission_seeds() {
    // mission: auto-answering partner; upload 5 waypoints, arm, MISSION_START, fly. The
    // padding is 0x01: as item bytes it makes valid items, as an op it is "answer" (nothing
    // pending: a no-op).
    let mut m = vec![0]; // partner 0 answers automatically
    m.extend_from_slice(&[0x0F, 0, 0, 4]); // whole upload: type mission, 1 + 4 items
    m.extend(std::iter::repeat_n(1, 5 * 64));
    m.extend(command(0x0A, 0, &[0, 0])); // ARM
    m.extend(command(0x0A, 12, &[0, 0])); // MISSION_START 0 0
    for _ in 0..10 {
        m.extend_from_slice(&[0x0B, 63]); // 64 ticks
    }
    write("mission", "upload-arm-fly", &m);
    // mission: a fence (one circle), a rally point, then a download of the mission.
    let mut f = vec![0];
    f.extend_from_slice(&[0x0F, 7, 0, 0]); // whole upload: type fence, 1 item
    f.extend(std::iter::repeat_n(1, 64));
    f.extend_from_slice(&[0x0F, 10, 0, 0]); // whole upload: type rally, 1 item
    f.extend(std::iter::repeat_n(1, 64));
    f.extend_from_slice(&[0x0F, 0, 0, 2]); // mission of 3 items
    f.extend(std::iter::repeat_n(1, 3 * 64));
    f.extend_from_slice(&[0x05, 1, 0, V2_DATAGRAM]); // MISSION_REQUEST_LIST (mission)
    f.extend(std::iter::repeat_n(1, 64));
    write("mission", "fence-rally-download", &f);
}

/// The `params` target's seeds.
fn params_seeds() {
    // params: list, read, set in range, read back and write again, tick.
    let mut p = vec![0x00, 0, V2_DATAGRAM]; // PARAM_REQUEST_LIST to (1, 1)
    for _ in 0..8 {
        p.extend_from_slice(&[0x05, 15]); // 16 ticks: the listing goes out
    }
    p.extend_from_slice(&[0x01, 0, 24, 0, 0, V2_DATAGRAM]); // PARAM_REQUEST_READ by name
    p.extend_from_slice(&[0x02, 0, 22, 0, 2, 0x00, 0x01, V2_DATAGRAM]); // SMH_THR_MIN = min
    p.extend_from_slice(&[0x06, 24, V2_DATAGRAM]); // read back, write again
    write("params", "list-read-set-roundtrip", &p);
}
