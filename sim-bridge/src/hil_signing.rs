//! The key a HIL bridge signs its own frames with, so that a keyed board takes its lockstep
//! input: learnt from the SETUP_SIGNING a ground station sends the board through the bridge,
//! in force once the board says it took it ("Signing key set" / "Signing key changed"; the
//! board may refuse the setup), dropped when it says "Signing disabled". The board's replay
//! rules apply to the bridge as to any sender: its timestamps start at the setup's (or now,
//! if later) and run on the wall clock, strictly increasing.

use smh_dialect::smh::SETUP_SIGNING_DATA;
use smh_firmware::link::signing::timestamp_from_unix_us;
use smh_firmware::link::{Parser, SecretKey, Signing};
use std::time::Instant;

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
        let board = self.board_sysid;
        let candidate = &mut self.candidate;
        Parser::new().parse_datagram(datagram, |f| {
            if let Some(m) = f.decode::<SETUP_SIGNING_DATA>() {
                if m.target_system == board {
                    *candidate = Some((SecretKey::new(m.secret_key), m.initial_timestamp));
                }
            }
        });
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
