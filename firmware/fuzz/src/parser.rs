//! `parser`: arbitrary bytes through [`Parser`], checked against the parser's documented
//! contract and against a reference model written from that documentation alone.
//!
//! The input's first two bytes choose a split point; the rest is fed as a stream
//! (`push_slice` up to the split) and then a datagram (`parse_datagram`, which finishes the
//! stream), and separately as two independent datagrams. Checked:
//! - every byte is accounted for: the accepted frames' `wire_len` + `bytes_discarded` +
//!   `pending` equals the bytes fed, after the stream part and after the datagram;
//! - `frames_ok` counts the callbacks; an accepted frame has a known id, a version of 1 or 2,
//!   MAVLink 1 fields consistent, and zeros past its payload;
//! - the frames and every counter equal those of the reference scan: at each position, a start
//!   byte opens a candidate that is rejected (bad flags, unknown id, bad CRC, or truncated by
//!   the end of the input) or accepted, in that order of checks; a rejected candidate drops its
//!   start byte only, an accepted one its whole length; other bytes are discarded.

use smh_firmware::link::{
    lookup, Frame, Parser, ParserStats, CHECKSUM_LEN, IFLAG_SIGNED, MAX_FRAME_LEN, SIGNATURE_LEN,
    STX_V1, STX_V2, V1_HEADER_LEN, V2_HEADER_LEN,
};
use std::hint::black_box;

pub fn parser(data: &[u8]) {
    let (split, bytes) = match data {
        [a, b, rest @ ..] => (
            usize::from(u16::from_le_bytes([*a, *b])) % (rest.len() + 1),
            rest,
        ),
        _ => (0, data),
    };
    let (head, tail) = bytes.split_at(split);

    // One stream: push_slice up to the split, then the rest as a datagram (which finishes).
    let mut p = Parser::new();
    let mut frames = Vec::new();
    p.push_slice(head, |f| {
        check_frame(f);
        frames.push(Seen::of(f));
    });
    let pending = p.pending();
    assert!(pending < MAX_FRAME_LEN, "pending {pending}");
    account(&p, frames_wire(&frames), head.len(), frames.len());
    p.parse_datagram(tail, |f| {
        check_frame(f);
        frames.push(Seen::of(f));
    });
    assert_eq!(p.pending(), 0, "a datagram leaves nothing pending");
    account(&p, frames_wire(&frames), bytes.len(), frames.len());
    let expected = reference(&[bytes]);
    assert_eq!(frames, expected.frames, "frames differ from the reference");
    assert_eq!(
        *p.stats(),
        expected.stats,
        "counters differ from the reference"
    );

    // Two independent datagrams.
    let mut q = Parser::new();
    let mut frames2 = Vec::new();
    for d in [head, tail] {
        q.parse_datagram(d, |f| {
            check_frame(f);
            frames2.push(Seen::of(f));
        });
        assert_eq!(q.pending(), 0);
    }
    let expected = reference(&[head, tail]);
    assert_eq!(
        frames2, expected.frames,
        "datagram frames differ from the reference"
    );
    assert_eq!(*q.stats(), expected.stats, "datagram counters differ");
    account(&q, frames_wire(&frames2), bytes.len(), frames2.len());

    // reset() discards the pending candidate as discarded bytes.
    let mut r = Parser::new();
    r.push_slice(head, |f| {
        black_box(f);
    });
    let before = *r.stats();
    let pending = r.pending();
    r.reset();
    assert_eq!(r.pending(), 0);
    assert_eq!(
        r.stats().bytes_discarded,
        before.bytes_discarded.wrapping_add(pending as u32)
    );
    black_box(r.stats().drops());
}

fn frames_wire(frames: &[Seen]) -> usize {
    frames.iter().map(Seen::wire_len).sum()
}

/// Every byte fed is in an accepted frame, discarded, or pending.
fn account(p: &Parser, wire: usize, fed: usize, callbacks: usize) {
    let s = p.stats();
    assert_eq!(
        wire + s.bytes_discarded as usize + p.pending(),
        fed,
        "bytes unaccounted for: frames {wire} + discarded {} + pending {} != fed {fed}",
        s.bytes_discarded,
        p.pending()
    );
    assert_eq!(s.frames_ok as usize, callbacks, "frames_ok != callbacks");
}

fn check_frame(f: &Frame) {
    assert!(f.version == 1 || f.version == 2, "version {}", f.version);
    assert!(
        lookup(f.msg_id).is_some(),
        "unknown id {} accepted",
        f.msg_id
    );
    if f.version == 1 {
        assert!(f.msg_id < 256);
        assert_eq!((f.incompat_flags, f.compat_flags), (0, 0));
        assert!(!f.is_signed());
    } else {
        assert_eq!(f.incompat_flags & !IFLAG_SIGNED, 0);
    }
    assert!(
        f.payload[usize::from(f.payload_len)..]
            .iter()
            .all(|&b| b == 0),
        "payload not zero-filled"
    );
    assert_eq!(f.payload().len(), usize::from(f.payload_len));
    assert!(f.wire_len() <= MAX_FRAME_LEN);
    black_box(f.command_id());
}

/// What the harness compares of an accepted frame.
#[derive(Debug, PartialEq, Eq)]
struct Seen {
    version: u8,
    incompat_flags: u8,
    compat_flags: u8,
    seq: u8,
    sysid: u8,
    compid: u8,
    msg_id: u32,
    payload: Vec<u8>,
    checksum: u16,
    signature: [u8; SIGNATURE_LEN],
}

impl Seen {
    fn wire_len(&self) -> usize {
        let header = if self.version == 1 {
            V1_HEADER_LEN
        } else {
            V2_HEADER_LEN
        };
        let signed = self.version == 2 && self.incompat_flags & IFLAG_SIGNED != 0;
        header + self.payload.len() + CHECKSUM_LEN + if signed { SIGNATURE_LEN } else { 0 }
    }

    fn of(f: &Frame) -> Seen {
        Seen {
            version: f.version,
            incompat_flags: f.incompat_flags,
            compat_flags: f.compat_flags,
            seq: f.seq,
            sysid: f.sysid,
            compid: f.compid,
            msg_id: f.msg_id,
            payload: f.payload().to_vec(),
            checksum: f.checksum,
            signature: f.signature,
        }
    }
}

struct Expected {
    frames: Vec<Seen>,
    stats: ParserStats,
}

enum Decision {
    Accept(Box<Seen>, usize),
    BadFlags,
    UnknownId,
    Crc,
    Truncated,
}

/// The reference scan over independent inputs (datagrams), counters summed.
fn reference(inputs: &[&[u8]]) -> Expected {
    let mut frames = Vec::new();
    let mut s = ParserStats::default();
    for bytes in inputs {
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i] != STX_V1 && bytes[i] != STX_V2 {
                s.bytes_discarded += 1;
                i += 1;
                continue;
            }
            let counter = match decide(&bytes[i..]) {
                Decision::Accept(f, n) => {
                    s.frames_ok += 1;
                    frames.push(*f);
                    i += n;
                    continue;
                }
                Decision::BadFlags => &mut s.bad_flags,
                Decision::UnknownId => &mut s.unknown_id,
                Decision::Crc => &mut s.crc_errors,
                Decision::Truncated => &mut s.truncated,
            };
            *counter += 1;
            s.bytes_discarded += 1;
            i += 1;
        }
    }
    Expected { frames, stats: s }
}

/// The fate of the candidate starting `b` (`b[0]` is a start byte; `b` runs to the end of the
/// input).
fn decide(b: &[u8]) -> Decision {
    let v2 = b[0] == STX_V2;
    if v2 && b.len() > 2 && b[2] & !IFLAG_SIGNED != 0 {
        return Decision::BadFlags;
    }
    let header = if v2 { V2_HEADER_LEN } else { V1_HEADER_LEN };
    if b.len() < header {
        return Decision::Truncated;
    }
    let msg_id = if v2 {
        u32::from(b[7]) | u32::from(b[8]) << 8 | u32::from(b[9]) << 16
    } else {
        u32::from(b[5])
    };
    let Some(spec) = lookup(msg_id) else {
        return Decision::UnknownId;
    };
    let len = usize::from(b[1]);
    let signed = v2 && b[2] & IFLAG_SIGNED != 0;
    let total = header + len + CHECKSUM_LEN + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Decision::Truncated;
    }
    let crc = smh_dialect::calculate_crc(&b[1..header + len], spec.crc_extra);
    if crc.to_le_bytes() != [b[header + len], b[header + len + 1]] {
        return Decision::Crc;
    }
    let mut signature = [0u8; SIGNATURE_LEN];
    if signed {
        signature.copy_from_slice(&b[total - SIGNATURE_LEN..total]);
    }
    // seq, sysid, compid follow the flags in MAVLink 2, the length in MAVLink 1.
    let ids = if v2 { 4 } else { 2 };
    let f = Seen {
        version: if v2 { 2 } else { 1 },
        incompat_flags: if v2 { b[2] } else { 0 },
        compat_flags: if v2 { b[3] } else { 0 },
        seq: b[ids],
        sysid: b[ids + 1],
        compid: b[ids + 2],
        msg_id,
        payload: b[header..header + len].to_vec(),
        checksum: u16::from_le_bytes([b[header + len], b[header + len + 1]]),
        signature,
    };
    Decision::Accept(Box::new(f), total)
}
