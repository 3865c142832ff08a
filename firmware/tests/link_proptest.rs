//! Property tests of the link parser.
//!
//! What is asserted, and why it is exactly what holds:
//!
//! 1. Any byte stream, in any chunking: no panic; chunking does not change the result; every
//!    input byte is accounted for exactly once (accepted frames' wire bytes + discarded bytes +
//!    pending candidate = input length, pending 0 after `finish`); each accepted or rejected
//!    candidate starts at a distinct start byte, so `frames_ok + drops() <= #(0xFD|0xFE)`.
//! 2. Garbage *without* 0xFD/0xFE before, between and after valid frames (v1, v2, signed v2,
//!    zero-truncated, with start bytes anywhere inside them): exactly the valid frames are
//!    decoded, equal to what was sent, no drop counted.
//! 3. *Arbitrary* garbage, then valid frames that contain no start byte except their first:
//!    every frame starting at least 279 bytes after the end of the garbage is decoded. Nothing
//!    stronger holds: a false candidate starting in the garbage (up to 280 bytes long) that
//!    happens to pass the checks (known id, valid flags, 16-bit CRC: about 2^-16 per candidate,
//!    or deliberately crafted) swallows whatever it covers, so frames right after garbage can be
//!    lost, and a frame that itself contains a stray start byte can be a resync point for
//!    another (equally improbable) false candidate. Frames after 279 bytes are out of reach of
//!    any candidate that starts in the garbage, and a candidate starting at a real start byte
//!    is always accepted.
//! 4. Arbitrary garbage (biased towards start bytes, plausible headers and cut-off real frames),
//!    then valid frames F1..Fn: either the decoded frames end with exactly F1..Fn, or some
//!    decoded frame is not one of the Fi (a false candidate passed the checks). That is the
//!    resynchronisation guarantee itself: unless a false candidate is *accepted*, no false
//!    start byte, bad CRC or partial frame makes the parser lose a following good frame.

use proptest::collection::vec;
use proptest::prelude::*;
use smh_dialect::calculate_crc;
use smh_firmware::link::{Encoder, Frame, Parser, MESSAGES};

#[derive(Debug, Clone, PartialEq)]
struct Expected {
    version: u8,
    seq: u8,
    sysid: u8,
    compid: u8,
    msg_id: u32,
    payload: Vec<u8>,
}

impl Expected {
    fn matches(&self, f: &Frame) -> bool {
        f.version == self.version
            && f.seq == self.seq
            && f.sysid == self.sysid
            && f.compid == self.compid
            && f.msg_id == self.msg_id
            && f.payload() == &self.payload[..]
            && f.payload[self.payload.len()..].iter().all(|&b| b == 0)
    }
}

#[derive(Debug, Clone)]
struct FrameSpec {
    kind: u8, // 0, 1: v2 via the encoder; 2: signed v2; 3: v1
    table: usize,
    payload: Vec<u8>,
    seq: u8,
    sysid: u8,
    compid: u8,
    cflags: u8,
    signature: [u8; 13],
}

fn frame_spec() -> impl Strategy<Value = FrameSpec> {
    (
        0u8..4,
        0..MESSAGES.len(),
        vec(any::<u8>(), 0..=255),
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        any::<[u8; 13]>(),
    )
        .prop_map(
            |(kind, table, payload, seq, sysid, compid, cflags, signature)| FrameSpec {
                kind,
                table,
                payload,
                seq,
                sysid,
                compid,
                cflags,
                signature,
            },
        )
}

/// Wire bytes and the frame the parser must report.
fn build(s: &FrameSpec) -> (Vec<u8>, Expected) {
    let m = MESSAGES[s.table];
    let v1 = s.kind == 3 && m.id <= 255;
    if v1 {
        let mut f = vec![
            0xFE,
            s.payload.len() as u8,
            s.seq,
            s.sysid,
            s.compid,
            m.id as u8,
        ];
        f.extend_from_slice(&s.payload);
        let crc = calculate_crc(&f[1..], m.crc_extra);
        f.extend_from_slice(&crc.to_le_bytes());
        let e = Expected {
            version: 1,
            seq: s.seq,
            sysid: s.sysid,
            compid: s.compid,
            msg_id: m.id,
            payload: s.payload.clone(),
        };
        return (f, e);
    }
    if s.kind == 2 {
        let id = m.id.to_le_bytes();
        let mut f = vec![
            0xFD,
            s.payload.len() as u8,
            0x01,
            s.cflags,
            s.seq,
            s.sysid,
            s.compid,
            id[0],
            id[1],
            id[2],
        ];
        f.extend_from_slice(&s.payload);
        let crc = calculate_crc(&f[1..], m.crc_extra);
        f.extend_from_slice(&crc.to_le_bytes());
        f.extend_from_slice(&s.signature);
        let e = Expected {
            version: 2,
            seq: s.seq,
            sysid: s.sysid,
            compid: s.compid,
            msg_id: m.id,
            payload: s.payload.clone(),
        };
        return (f, e);
    }
    let mut enc = Encoder {
        sysid: s.sysid,
        compid: s.compid,
        seq: s.seq,
        signed: false,
    };
    let mut buf = [0u8; 300];
    let n = enc
        .encode_payload(m.id, m.crc_extra, &s.payload, &mut buf)
        .expect("fits");
    let plen = usize::from(buf[1]);
    let e = Expected {
        version: 2,
        seq: s.seq,
        sysid: s.sysid,
        compid: s.compid,
        msg_id: m.id,
        payload: buf[10..10 + plen].to_vec(),
    };
    (buf[..n].to_vec(), e)
}

fn no_stx(b: u8) -> u8 {
    if b >= 0xFD {
        b - 3
    } else {
        b
    }
}

fn garbage_without_stx(max: usize) -> impl Strategy<Value = Vec<u8>> {
    vec(any::<u8>().prop_map(no_stx), 0..max)
}

/// Runs `bytes` through a fresh parser in the given chunk sizes (cycled), then `finish`.
fn run(bytes: &[u8], chunks: &[usize]) -> (Vec<Frame>, Parser, usize) {
    let mut p = Parser::new();
    let mut out = Vec::new();
    let mut rest = bytes;
    let mut i = 0;
    let mut max_pending = 0;
    while !rest.is_empty() {
        let n = chunks
            .get(i % chunks.len().max(1))
            .copied()
            .unwrap_or(1)
            .clamp(1, rest.len());
        p.push_slice(&rest[..n], |f| out.push(f.clone()));
        max_pending = max_pending.max(p.pending());
        rest = &rest[n..];
        i += 1;
    }
    let before_finish = out.len();
    let wire: usize = out.iter().map(Frame::wire_len).sum();
    assert_eq!(
        wire + p.stats().bytes_discarded as usize + p.pending(),
        bytes.len(),
        "byte accounting before finish"
    );
    p.finish(|f| out.push(f.clone()));
    assert!(out.len() >= before_finish);
    (out, p, max_pending)
}

#[derive(Debug, Clone)]
enum Piece {
    Bytes(Vec<u8>),
    /// A start byte and a short, plausible header.
    Header(u8, u8, u8, u8),
    /// The first `cut` bytes of a real frame.
    Prefix(FrameSpec, usize),
}

fn piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        vec(any::<u8>(), 0..30).prop_map(Piece::Bytes),
        (
            prop_oneof![Just(0xFDu8), Just(0xFEu8)],
            0u8..60,
            0u8..2,
            any::<u8>()
        )
            .prop_map(|(a, b, c, d)| Piece::Header(a, b, c, d)),
        (frame_spec(), 1usize..300).prop_map(|(f, cut)| Piece::Prefix(f, cut)),
    ]
}

fn render(pieces: &[Piece]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in pieces {
        match p {
            Piece::Bytes(b) => out.extend_from_slice(b),
            // Known ids (the table's) in the id byte, so candidates get to the CRC check.
            Piece::Header(stx, len, flags, id) => {
                let id = MESSAGES[usize::from(*id) % MESSAGES.len()].id.to_le_bytes();
                if *stx == 0xFD {
                    out.extend_from_slice(&[0xFD, *len, *flags, 0, 0, 1, 1, id[0], id[1], id[2]]);
                } else {
                    out.extend_from_slice(&[0xFE, *len, 0, 1, 1, id[0]]);
                }
            }
            Piece::Prefix(spec, cut) => {
                let (wire, _) = build(spec);
                let cut = (*cut).min(wire.len() - 1);
                out.extend_from_slice(&wire[..cut]);
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_are_accounted_for(
        bytes in vec(any::<u8>(), 0..3000),
        chunks in vec(1usize..300, 1..8),
        stx_heavy in any::<bool>(),
    ) {
        // Half the cases bias the input towards start bytes and small lengths.
        let bytes: Vec<u8> = if stx_heavy {
            bytes.iter().map(|&b| match b % 4 { 0 => 0xFD, 1 => 0xFE, _ => b % 16 }).collect()
        } else {
            bytes
        };
        let (frames, p, max_pending) = run(&bytes, &chunks);
        let s = *p.stats();
        prop_assert_eq!(p.pending(), 0);
        prop_assert!(max_pending < 280);
        prop_assert_eq!(s.frames_ok as usize, frames.len());
        let wire: usize = frames.iter().map(Frame::wire_len).sum();
        prop_assert_eq!(wire + s.bytes_discarded as usize, bytes.len());
        let stx = bytes.iter().filter(|&&b| b == 0xFD || b == 0xFE).count();
        prop_assert!(s.frames_ok as usize + s.drops() as usize <= stx);
        // Chunking does not matter.
        let (frames1, p1, _) = run(&bytes, &[1]);
        prop_assert_eq!(frames1, frames);
        prop_assert_eq!(*p1.stats(), s);
    }

    #[test]
    fn valid_frames_in_stx_free_garbage_are_all_found(
        parts in vec((garbage_without_stx(40), frame_spec()), 0..12),
        tail in garbage_without_stx(40),
        chunks in vec(1usize..100, 1..6),
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        for (g, spec) in &parts {
            stream.extend_from_slice(g);
            let (wire, e) = build(spec);
            stream.extend_from_slice(&wire);
            expected.push(e);
        }
        stream.extend_from_slice(&tail);
        let (frames, p, _) = run(&stream, &chunks);
        prop_assert_eq!(frames.len(), expected.len(), "{:?}", p.stats());
        for (f, e) in frames.iter().zip(&expected) {
            prop_assert!(e.matches(f), "{:?} vs {:?}", f, e);
        }
        prop_assert_eq!(p.stats().drops(), 0);
    }

    #[test]
    fn after_any_garbage_frames_beyond_279_bytes_are_found(
        garbage in vec(any::<u8>(), 0..700),
        specs in vec((0..MESSAGES.len(), vec(any::<u8>().prop_map(no_stx), 1..200), any::<u8>()), 1..6),
        chunks in vec(1usize..300, 1..6),
    ) {
        // Frames whose only start byte is their first one.
        let mut frames = Vec::new();
        for (table, payload, seq0) in &specs {
            let m = MESSAGES[*table];
            let mut found = None;
            for k in 0..=255u8 {
                let seq = seq0.wrapping_add(k);
                let mut enc = Encoder { sysid: 1, compid: 1, seq, signed: false };
                let mut buf = [0u8; 300];
                let n = enc.encode_payload(m.id, m.crc_extra, payload, &mut buf).unwrap();
                if buf[1..n].iter().all(|&b| b != 0xFD && b != 0xFE) {
                    found = Some(buf[..n].to_vec());
                    break;
                }
            }
            prop_assume!(found.is_some());
            frames.push(found.unwrap());
        }
        let mut stream = garbage.clone();
        let g = stream.len();
        // Cycle through the frames until 279 bytes past the garbage, then all of them once.
        let mut i = 0;
        while stream.len() < g + 279 {
            stream.extend_from_slice(&frames[i % frames.len()]);
            i += 1;
        }
        let tail_start = stream.len();
        for f in &frames {
            stream.extend_from_slice(f);
        }
        let (got, p, _) = run(&stream, &chunks);
        prop_assert!(tail_start >= g + 279);
        prop_assert!(got.len() >= frames.len(), "{:?}", p.stats());
        let got_tail: Vec<Vec<u8>> = got[got.len() - frames.len()..]
            .iter()
            .map(|f| {
                let mut enc = Encoder { sysid: f.sysid, compid: f.compid, seq: f.seq, signed: false };
                let m = smh_firmware::link::lookup(f.msg_id).unwrap();
                let mut buf = [0u8; 300];
                let n = enc.encode_payload(f.msg_id, m.crc_extra, f.payload(), &mut buf).unwrap();
                buf[..n].to_vec()
            })
            .collect();
        prop_assert_eq!(got_tail, frames);
    }

    #[test]
    fn no_good_frame_is_lost_unless_a_false_candidate_is_accepted(
        pieces in vec(piece(), 0..8),
        specs in vec(frame_spec(), 1..5),
        chunks in vec(1usize..300, 1..6),
    ) {
        let mut stream = render(&pieces);
        let mut expected = Vec::new();
        for spec in &specs {
            let (wire, e) = build(spec);
            stream.extend_from_slice(&wire);
            expected.push(e);
        }
        let (got, p, _) = run(&stream, &chunks);
        let is_sent = |f: &Frame| expected.iter().any(|e| e.matches(f));
        let false_accept = got.iter().any(|f| !is_sent(f));
        if !false_accept {
            prop_assert!(got.len() >= expected.len(), "lost a frame: {:?}", p.stats());
            let tail = &got[got.len() - expected.len()..];
            for (f, e) in tail.iter().zip(&expected) {
                prop_assert!(e.matches(f), "{:?} vs {:?}", f, e);
            }
        }
    }
}
