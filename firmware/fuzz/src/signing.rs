//! The `signing` target: a keyed node fed frames whose CRC and signature are fixed up, so they
//! reach the signature and stream checks (and, when valid, the handlers), mixed with frames
//! signed with a wrong key, tampered after signing, replayed, stale, far in the future,
//! unsigned, and SETUP_SIGNING changing or removing the key; on several links, as datagrams
//! and as streams, with ticks.
//!
//! Checked after every step, against what the harness knows without re-implementing the
//! checks: a frame that is not validly signed with the key in force never raises the
//! accepted count; an exact replay of an accepted frame never does; every frame the node
//! sends while keyed is signed, carries the link's id, verifies with the key and has a
//! timestamp above every earlier one of its link.

use crate::input::Input;
use crate::wire::{self, Payload, Version};
use smh_firmware::link::signing::signature;
use smh_firmware::link::{Encoder, SecretKey, MESSAGES};
use smh_firmware::node::{GeoOrigin, Node};
use smh_firmware::params::Settings;
use smh_firmware::VehicleState;

/// Datagram links 0..LINKS; the stream link after them.
const LINKS: usize = 3;
const STREAM_LINK: usize = LINKS;
const T0: u64 = 600_000_000_000;

fn key_of(b: u8) -> SecretKey {
    let mut k = [0u8; 32];
    k[0] = b;
    k[31] = 0x5a;
    SecretKey::new(k)
}

/// Recomputes the CRC of the MAVLink 2 frame starting `f` (header and payload as they are).
fn fix_crc(f: &mut [u8]) {
    let crc_at = 10 + usize::from(f[1]);
    let id = u32::from_le_bytes([f[7], f[8], f[9], 0]);
    let extra = smh_firmware::link::lookup(id).map_or(0, |s| s.crc_extra);
    let crc = smh_dialect::calculate_crc(&f[1..crc_at], extra);
    f[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
}

/// `frame` (unsigned MAVLink 2 from `wire::frame`) flagged, CRC fixed and signed.
fn sign(frame: &[u8], key: &SecretKey, link_id: u8, ts: u64) -> Vec<u8> {
    let mut f = frame.to_vec();
    f[2] |= smh_firmware::link::IFLAG_SIGNED;
    fix_crc(&mut f);
    let sig = signature(key, &f, link_id, ts);
    f.push(link_id);
    f.extend_from_slice(&ts.to_le_bytes()[..6]);
    f.extend_from_slice(&sig);
    f
}

struct Harness {
    node: Node<16>,
    now_us: u64,
    key: Option<SecretKey>,
    accepted: Vec<Vec<u8>>,
    last_out_ts: [u64; LINKS],
    enc: Encoder,
}

impl Harness {
    /// Delivers `f` as a datagram on `link` (returns true) or as stream bytes in two parts on
    /// [`STREAM_LINK`] (false: a stream parser may still hold bytes of an earlier frame, so
    /// what it completes is not attributable to `f` alone; datagram links never hold bytes).
    fn deliver(&mut self, input: &mut Input, link: usize, f: &[u8]) -> bool {
        let datagram = input.bool();
        if datagram {
            self.node.receive_datagram(link, f, self.now_us);
        } else {
            let cut = input.below(f.len() + 1);
            self.node
                .receive_stream(STREAM_LINK, &f[..cut], self.now_us);
            self.node
                .receive_stream(STREAM_LINK, &f[cut..], self.now_us);
        }
        // Any SETUP_SIGNING (also one drawn from MESSAGES) may have changed the key.
        self.key = self.node.signing_record().map(|r| r.key);
        datagram
    }

    /// Delivers `f` and checks the accepted count moved only if `may_accept`.
    fn expect(&mut self, input: &mut Input, link: usize, f: Vec<u8>, may_accept: bool) {
        let before = self.node.signing_stats().accepted;
        let was_keyed = self.node.signing_enabled();
        let datagram = self.deliver(input, link, &f);
        let after = self.node.signing_stats().accepted;
        if was_keyed && !may_accept && datagram {
            assert_eq!(before, after, "an invalid frame was accepted: {f:02x?}");
        }
        // Only a datagram's acceptance is `f`'s: a stream parser may have completed another
        // frame from bytes it held (a replay of `f` then looked like a second acceptance).
        if after != before && datagram {
            self.accepted.push(f);
        }
    }

    fn transmit_and_check(&mut self) {
        let mut a = [0u8; 1500];
        let n = self.node.transmit_on(0, &mut a);
        for link in 0..LINKS {
            let mut b = [0u8; 1500];
            let bytes: &[u8] = if link == 0 {
                &a[..n]
            } else {
                let m = self.node.reseal(link, &a[..n], &mut b);
                assert!(m <= n, "reseal grew the datagram");
                &b[..m]
            };
            let Some(key) = self.key else { continue };
            let mut at = 0;
            while at < bytes.len() {
                let w = &bytes[at..];
                let body = 10 + usize::from(w[1]) + 2;
                if w[0] != 0xFD || w[2] & 1 == 0 {
                    // Queued before the key was set: sent unsigned, once.
                    at += body;
                    continue;
                }
                let t = &w[body..body + 13];
                assert_eq!(usize::from(t[0]), link, "link id");
                let mut tb = [0u8; 8];
                tb[..6].copy_from_slice(&t[1..7]);
                let ts = u64::from_le_bytes(tb);
                assert!(
                    ts > self.last_out_ts[link],
                    "outgoing timestamps must increase"
                );
                self.last_out_ts[link] = ts;
                assert_eq!(
                    signature(&key, &w[..body], t[0], ts),
                    t[7..13],
                    "bad signature out"
                );
                at += body + 13;
            }
        }
    }

    /// SETUP_SIGNING: a new key, the zero key, signed with the key in force or not.
    fn setup_signing(&mut self, input: &mut Input, link: usize, clock: u64) {
        let new = if input.bool() {
            [0u8; 32]
        } else {
            *key_of(input.u8()).bytes()
        };
        let mut p = Payload::new(42);
        p.u64(0, clock.saturating_sub(input.below(1000) as u64));
        p.target(8, (if input.bool() { 1 } else { input.u8() }, 1));
        p.put(10, &new);
        let f = wire::frame(&mut self.enc, 256, &p, Version::V2);
        let signed_ok = input.bool();
        let f = match (signed_ok, self.key) {
            (true, Some(k)) => sign(&f, &k, link as u8, clock + 1 + input.below(100) as u64),
            _ => f,
        };
        let _ = self.deliver(input, link, &f);
    }

    /// Any accepted message, signed with the key in force (`k` 3..=5), with another key (6),
    /// tampered after signing (7) or unsigned.
    fn other_message(&mut self, input: &mut Input, link: usize, clock: u64, k: usize) {
        let spec = MESSAGES[input.below(MESSAGES.len())];
        let len = input.below(usize::from(spec.len) + 1);
        let p = Payload::from_slice(input.bytes(len));
        let f = wire::frame(&mut self.enc, spec.id, &p, Version::V2);
        let link_id = if input.bool() { link as u8 } else { input.u8() };
        let ts = match input.below(4) {
            0 => clock + 1 + input.below(1_000) as u64,
            1 => clock.saturating_sub(input.u32() as u64),
            2 => clock + input.u64() % (1 << 40),
            _ => input.u64() & ((1 << 48) - 1),
        };
        let Some(current) = self.key else {
            // Unkeyed: everything passes; just deliver.
            let _ = self.deliver(input, link, &f);
            return;
        };
        match k {
            3..=5 => {
                let g = sign(&f, &current, link_id, ts);
                self.expect(input, link, g, true);
            }
            6 => {
                let wrong = key_of(input.u8().wrapping_add(2));
                let g = sign(&f, &wrong, link_id, ts);
                let may = wrong == current;
                self.expect(input, link, g, may);
            }
            7 => {
                // Tampered after signing: one bit anywhere but the magic, the length
                // and the flags (those change what the parser reads).
                // Header and payload bits get their CRC fixed up, so they reach
                // the signature check.
                let mut g = sign(&f, &current, link_id, ts);
                let at = 3 + input.below(g.len() - 3);
                g[at] ^= 1 << input.below(8);
                if at < 10 + usize::from(g[1]) {
                    fix_crc(&mut g);
                }
                self.expect(input, link, g, false);
            }
            _ => {
                // Unsigned: only HEARTBEAT and RADIO_STATUS may pass (not counted as
                // accepted either way).
                self.expect(input, link, f, false);
            }
        }
    }
}

/// The `signing` target (see the module documentation).
pub fn signing(data: &[u8]) {
    let mut input = Input::new(data);
    let mut node = Node::<16>::with_queue(1, GeoOrigin::default(), Settings::default());
    let key = key_of(1);
    node.set_signing_key(Some(key), T0);
    let mut h = Harness {
        node,
        now_us: 0,
        key: Some(key),
        accepted: Vec::new(),
        last_out_ts: [0; LINKS],
        enc: Encoder::new(255, 190),
    };
    let state = VehicleState::at_rest(nalgebra::Vector3::zeros(), 0.0);
    let mut steps = 0;
    while !input.is_empty() && steps < 200 {
        steps += 1;
        let link = input.below(LINKS);
        let clock = h.node.signing_record().map_or(T0, |r| r.timestamp);
        match input.below(10) {
            0 => {
                h.now_us += 1 + input.below(50_000) as u64;
                h.node.tick(h.now_us, &state);
                h.transmit_and_check();
            }
            1 => {
                // Replay of an accepted frame, on any link.
                if !h.accepted.is_empty() {
                    let f = h.accepted[input.below(h.accepted.len())].clone();
                    h.expect(&mut input, link, f, false);
                }
            }
            2 => h.setup_signing(&mut input, link, clock),
            k => h.other_message(&mut input, link, clock, k),
        }
    }
    h.transmit_and_check();
}
