//! The key a HIL bridge signs its own frames with, so that a keyed board takes its lockstep
//! input: learnt from the SETUP_SIGNING a ground station sends the board through the bridge,
//! in force once the board says it took it ("Signing key set" / "Signing key changed"; the
//! board may refuse the setup), dropped when it says "Signing disabled". The board's replay
//! rules apply to the bridge as to any sender: its timestamps start at the setup's (or now,
//! if later) and run on the wall clock, strictly increasing.

use smh_dialect::smh::SETUP_SIGNING_DATA;
use smh_dialect::MessageData;
use smh_firmware::link::signing::{timestamp_from_unix_us, KEY_LEN};
use smh_firmware::link::{SecretKey, Signing};
use std::time::Instant;

/// MAVLink 2 framing the bridge reads: magic, the signed flag, the 13-byte signature.
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;
const HEADER_LEN: usize = 10;

/// What the bridge knows of the board's key.
pub struct BridgeSigning {
    /// The key in force (the board's frames verified with it) and its clock.
    signing: Signing,
    keyed: bool,
    /// A key a SETUP_SIGNING to the board carried, not yet seen in use, and its timestamp.
    candidate: Option<(SecretKey, u64)>,
    /// When the clock was last advanced.
    clock_at: Instant,
    board_sysid: u8,
    changes: u64,
}

impl BridgeSigning {
    pub fn new(board_sysid: u8) -> Self {
        BridgeSigning {
            signing: Signing::new(),
            keyed: false,
            candidate: None,
            clock_at: Instant::now(),
            board_sysid,
            changes: 0,
        }
    }

    /// Whether the bridge signs (the board's key is known and in use).
    pub fn keyed(&self) -> bool {
        self.keyed
    }

    /// A datagram a ground station sends the board: a SETUP_SIGNING to it is remembered.
    pub fn relayed(&mut self, datagram: &[u8]) {
        let mut at = 0;
        while let Some((start, len)) = next_frame(&datagram[at..]) {
            let f = &datagram[at + start..at + start + len];
            at += start + len;
            if msg_id(f) != SETUP_SIGNING_DATA::ID {
                continue;
            }
            let n = usize::from(f[1]);
            let mut payload = [0u8; SETUP_SIGNING_DATA::ENCODED_LEN];
            let m = n.min(payload.len());
            payload[..m].copy_from_slice(&f[HEADER_LEN..HEADER_LEN + m]);
            // initial_timestamp u64, target_system, target_component, secret_key[32].
            if payload[8] != self.board_sysid {
                continue;
            }
            let mut key = [0u8; KEY_LEN];
            key.copy_from_slice(&payload[10..10 + KEY_LEN]);
            let ts = u64::from_le_bytes(payload[..8].try_into().expect("8 bytes"));
            self.candidate = Some((SecretKey::new(key), ts));
        }
    }

    /// A STATUSTEXT from the board: its answer to a SETUP_SIGNING.
    pub fn board_said(&mut self, text: &str) {
        match text {
            "Signing key set" | "Signing key changed" => {
                if let Some((key, ts)) = self.candidate.take() {
                    let now = timestamp_from_unix_us(crate::vehicle::unix_now_us());
                    self.signing.set_key(Some(key), ts.max(now));
                    self.keyed = true;
                    self.clock_at = Instant::now();
                    self.changes += 1;
                }
            }
            "Signing disabled" => {
                self.signing.set_key(None, 0);
                self.keyed = false;
                self.candidate = None;
                self.changes += 1;
            }
            _ => {}
        }
    }

    /// How many times the key in force changed (a tick waiting for its reply sends its input
    /// again when this moves: the board refused the first copy).
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// Signs an encoded frame in place (`frame[..len]`, flagged signed by the encoder; `frame`
    /// has 13 bytes of room behind it); returns the signed length, or `len` unsigned.
    pub fn sign(&mut self, frame: &mut [u8], len: usize) -> usize {
        if !self.keyed {
            return len;
        }
        let dt = self.clock_at.elapsed();
        self.clock_at = Instant::now();
        self.signing.advance_by_us(dt.as_micros() as u64);
        self.signing.sign_in_place(frame, len, 0).unwrap_or(len)
    }
}

/// The message id of a MAVLink 2 frame.
fn msg_id(f: &[u8]) -> u32 {
    u32::from_le_bytes([f[7], f[8], f[9], 0])
}

/// The next whole MAVLink 2 frame in `bytes`: its start and length (CRC not checked: the board
/// checks it; the bridge only looks for a SETUP_SIGNING to learn from).
fn next_frame(bytes: &[u8]) -> Option<(usize, usize)> {
    let start = bytes.iter().position(|&b| b == STX_V2)?;
    let rest = &bytes[start..];
    if rest.len() < HEADER_LEN + 2 {
        return None;
    }
    let signed = if rest[2] & IFLAG_SIGNED != 0 {
        SIGNATURE_LEN
    } else {
        0
    };
    let len = HEADER_LEN + usize::from(rest[1]) + 2 + signed;
    (rest.len() >= len).then_some((start, len))
}
