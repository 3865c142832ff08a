//! `mission`: the mission, fence and rally protocol through the node (so the node's decoding,
//! the fence and rally rebuilds and the mission's execution run too), from two partners.
//!
//! Each partner can answer what the node last sent it, as a ground station does: a
//! MISSION_REQUEST_INT with the requested item (now and then the wrong one, or the legacy
//! MISSION_ITEM), a MISSION_COUNT with the first request of a download, a downloaded item with
//! the next request or the final ACK. Items come from the input and are valid when it has run
//! out, so a short input already uploads and flies a plan. Ticks with the retry and timeout
//! periods, arming, takeoff, MISSION_START and mode changes fly it.
//!
//! Checked besides no panic: an upload the node acks as accepted put exactly the announced
//! number of items in force.

use crate::gen;
use crate::input::Input;
use crate::node::command;
use crate::sim::{Motion, Sim, PEERS, SYSID};
use crate::wire::{id, off, OutFrame, Payload};
use smh_firmware::node::TICK_US;

/// The two partners: MAVSDK and MAVProxy (indices into [`PEERS`]).
const PARTNERS: [usize; 2] = [0, 2];
const MAX_OPS: usize = 256;
/// Frames the partners may send in answers over one input.
const MAX_ANSWERS: usize = 2000;

#[derive(Default)]
struct Partner {
    /// The latest transfer message the node sent to this partner, not answered yet.
    pending: Option<OutFrame>,
    /// The count this partner announced per plan type (for the accepted-upload check).
    upload_count: [Option<u16>; 3],
    /// The count the node announced per plan type (downloads).
    download_count: [u16; 3],
    /// Set when the partner sent what should complete a transfer: (type, items expected).
    expect: Option<(u8, u16)>,
    auto: bool,
}

struct Bench {
    sim: Sim,
    partners: [Partner; 2],
    answers: usize,
}

/// Whether the mission handlers take a message with these targets.
fn for_us(to: (u8, u8)) -> bool {
    (to.0 == 0 || to.0 == SYSID) && matches!(to.1, 0 | 1 | 190)
}

fn plan_len(sim: &Sim, t: u8) -> usize {
    let plans = sim.node.missions().plans();
    match t {
        0 => plans.mission.len(),
        1 => plans.fence.len(),
        _ => plans.rally.len(),
    }
}

impl Bench {
    fn send(&mut self, input: &mut Input, who: usize, msg_id: u32, p: &Payload) {
        self.answers += 1;
        self.sim.send(input, PARTNERS[who], msg_id, p);
        self.sort_inbox();
    }

    /// The node's addressee of a mission frame it sent.
    fn addressee(f: &OutFrame) -> Option<(u8, u8)> {
        let at = match f.msg_id {
            id::MISSION_REQUEST_INT | id::MISSION_COUNT => off::REQ_TARGET,
            id::MISSION_ITEM_INT | id::MISSION_ITEM => off::ITEM_TARGET,
            id::MISSION_ACK => off::ACK_TARGET,
            _ => return None,
        };
        Some((f.payload.bytes[at], f.payload.bytes[at + 1]))
    }

    /// Hands the node's mission frames to their partners and checks completed uploads.
    fn sort_inbox(&mut self) {
        let inbox = std::mem::take(&mut self.sim.inbox);
        for f in inbox {
            let Some(to) = Self::addressee(&f) else {
                continue;
            };
            let Some(who) = PARTNERS.iter().position(|&p| PEERS[p] == to) else {
                continue;
            };
            if f.msg_id == id::MISSION_ACK {
                let result = f.payload.bytes[off::ACK_RESULT];
                let t = f.payload.bytes[off::ACK_TYPE];
                if let Some((et, n)) = self.partners[who].expect {
                    if result == 0 && et == t {
                        assert_eq!(
                            plan_len(&self.sim, t),
                            usize::from(n),
                            "an accepted upload of {n} items (type {t}) is not in force"
                        );
                    }
                }
                self.partners[who].pending = None;
            } else {
                if f.msg_id == id::MISSION_COUNT {
                    let t = f.payload.bytes[off::COUNT_TYPE];
                    if let Some(c) = self.partners[who].download_count.get_mut(usize::from(t)) {
                        *c = f.u16_at(off::COUNT_COUNT);
                    }
                }
                self.partners[who].pending = Some(f);
            }
        }
        for p in self.partners.iter_mut() {
            p.expect = None;
        }
    }

    /// Our ids as a mission target, mostly right.
    fn to(input: &mut Input) -> (u8, u8) {
        match input.u8() % 16 {
            0..=11 => (SYSID, 1),
            12 => (SYSID, 190),
            13 => (0, 0),
            _ => gen::target(input),
        }
    }

    /// Answers what the node last sent partner `who`; false if there was nothing.
    fn answer(&mut self, input: &mut Input, who: usize) -> bool {
        let Some(f) = self.partners[who].pending.take() else {
            return false;
        };
        let to = Self::to(input);
        match f.msg_id {
            id::MISSION_REQUEST_INT => {
                let t = f.payload.bytes[off::REQ_TYPE];
                let mut seq = f.u16_at(off::REQ_SEQ);
                if input.u8() % 16 == 15 {
                    seq = seq.wrapping_add(input.pick(&[1, u16::MAX, 2]));
                }
                let item = gen::item(input, t, seq);
                let legacy = input.u8() % 8 == 7;
                let p = gen::item_payload(&item, seq, t, to, legacy, 0);
                let complete = self.partners[who]
                    .upload_count
                    .get(usize::from(t))
                    .copied()
                    .flatten()
                    .is_some_and(|n| n == seq.wrapping_add(1));
                if complete && for_us(to) {
                    self.partners[who].expect = Some((t, seq.wrapping_add(1)));
                }
                let msg = if legacy {
                    id::MISSION_ITEM
                } else {
                    id::MISSION_ITEM_INT
                };
                self.send(input, who, msg, &p);
            }
            id::MISSION_COUNT | id::MISSION_ITEM_INT | id::MISSION_ITEM => {
                let (t, next) = if f.msg_id == id::MISSION_COUNT {
                    (f.payload.bytes[off::COUNT_TYPE], 0)
                } else {
                    let seq = f.u16_at(off::ITEM_SEQ);
                    (f.payload.bytes[off::ITEM_TYPE], seq.wrapping_add(1))
                };
                let count = self.partners[who]
                    .download_count
                    .get(usize::from(t))
                    .copied()
                    .unwrap_or(0);
                if next < count {
                    let mut p = Payload::new(5);
                    p.u16(off::REQ_SEQ, next);
                    p.target(off::REQ_TARGET, to);
                    p.u8(off::REQ_TYPE, t);
                    let msg = if input.u8() % 8 == 7 {
                        id::MISSION_REQUEST
                    } else {
                        id::MISSION_REQUEST_INT
                    };
                    self.send(input, who, msg, &p);
                } else {
                    self.ack(input, who, to, 0, t);
                }
            }
            _ => {}
        }
        true
    }

    fn ack(&mut self, input: &mut Input, who: usize, to: (u8, u8), result: u8, t: u8) {
        let mut p = Payload::new(8);
        p.target(off::ACK_TARGET, to);
        p.u8(off::ACK_RESULT, result);
        p.u8(off::ACK_TYPE, t);
        self.send(input, who, id::MISSION_ACK, &p);
    }

    fn count(&mut self, input: &mut Input, who: usize, t: u8, count: u16) {
        let to = Self::to(input);
        let mut p = Payload::new(9);
        p.u16(off::COUNT_COUNT, count);
        p.target(off::COUNT_TARGET, to);
        p.u8(off::COUNT_TYPE, t);
        p.u32(5, input.u32()); // opaque_id: ignored on upload
        if for_us(to) {
            if let Some(c) = self.partners[who].upload_count.get_mut(usize::from(t)) {
                *c = Some(count);
                if count == 0 {
                    self.partners[who].expect = Some((t, 0));
                }
            }
        }
        self.send(input, who, id::MISSION_COUNT, &p);
    }

    fn answer_all(&mut self, input: &mut Input, who: usize) {
        while self.answers < MAX_ANSWERS && self.answer(input, who) {}
    }

    fn ticks(&mut self, input: &mut Input, n: u32, dt: u64) {
        for _ in 0..n {
            if !self.sim.can_tick() {
                break;
            }
            self.sim.tick(dt, Motion::Follow);
            self.sort_inbox();
            for who in 0..2 {
                if self.partners[who].auto {
                    self.answer_all(input, who);
                }
            }
        }
    }

    /// MISSION_COUNT of a plan type, mostly small.
    fn upload_count(&mut self, input: &mut Input, who: usize) {
        let t = gen::mission_type(input);
        let n = match input.u8() % 8 {
            0..=4 => u16::from(input.u8() % 8),
            5 => u16::from(input.u8() % 128),
            6 => 0,
            _ => input.u16(),
        };
        self.count(input, who, t, n);
    }

    /// MISSION_ITEM_INT (or, `legacy`, MISSION_ITEM) of a plan type, mostly a small `seq`.
    fn send_item(&mut self, input: &mut Input, who: usize, legacy: bool) {
        let t = gen::mission_type(input);
        let seq = match input.u8() % 4 {
            0..=2 => u16::from(input.u8() % 8),
            _ => input.u16(),
        };
        let item = gen::item(input, t, seq);
        let to = Bench::to(input);
        let p = gen::item_payload(&item, seq, t, to, legacy, input.u8() % 2);
        let msg = if legacy {
            id::MISSION_ITEM
        } else {
            id::MISSION_ITEM_INT
        };
        self.send(input, who, msg, &p);
    }

    /// MISSION_REQUEST_LIST of a plan type.
    fn send_list_request(&mut self, input: &mut Input, who: usize) {
        let mut p = Payload::new(3);
        p.target(off::LIST_TARGET, Bench::to(input));
        p.u8(off::LIST_TYPE, gen::mission_type(input));
        self.send(input, who, id::MISSION_REQUEST_LIST, &p);
    }

    /// MISSION_REQUEST or MISSION_REQUEST_INT of a small `seq`.
    fn send_item_request(&mut self, input: &mut Input, who: usize) {
        let mut p = Payload::new(5);
        p.u16(off::REQ_SEQ, u16::from(input.u8() % 8));
        p.target(off::REQ_TARGET, Bench::to(input));
        p.u8(off::REQ_TYPE, gen::mission_type(input));
        let msg = if input.bool() {
            id::MISSION_REQUEST
        } else {
            id::MISSION_REQUEST_INT
        };
        self.send(input, who, msg, &p);
    }

    /// MISSION_CLEAR_ALL of a plan type; expects its ACK when addressed to the node.
    fn send_clear_all(&mut self, input: &mut Input, who: usize) {
        let mut p = Payload::new(3);
        let to = Bench::to(input);
        let t = gen::mission_type(input);
        p.target(off::LIST_TARGET, to);
        p.u8(off::LIST_TYPE, t);
        if t < 3 && for_us(to) {
            self.partners[who].expect = Some((t, 0));
        }
        self.send(input, who, id::MISSION_CLEAR_ALL, &p);
    }

    /// MISSION_SET_CURRENT of a small `seq`.
    fn send_set_current(&mut self, input: &mut Input, who: usize) {
        let mut p = Payload::new(4);
        p.u16(off::SETCUR_SEQ, u16::from(input.u8() % 8));
        p.target(off::SETCUR_TARGET, Bench::to(input));
        self.send(input, who, id::MISSION_SET_CURRENT, &p);
    }

    /// A whole upload: COUNT, then every request answered.
    fn whole_upload(&mut self, input: &mut Input, who: usize) {
        let t = gen::mission_type(input) % 3;
        let n = match input.u8() % 4 {
            0..=2 => 1 + u16::from(input.u8() % 16),
            _ => u16::from(input.u8() % 128),
        };
        self.count(input, who, t, n);
        self.answer_all(input, who);
    }
}

pub fn mission(data: &[u8]) {
    run(data);
}

/// [`mission()`], returning the bench's node for inspection (the seed tests).
pub fn run(data: &[u8]) -> Sim {
    let mut input = Input::new(data);
    let input = &mut input;
    let mut b = Bench {
        sim: Sim::new(),
        partners: Default::default(),
        answers: 0,
    };
    b.sim.record = true;
    b.partners[0].auto = !input.bool();
    let mut ops = 0;
    while !input.is_empty() && ops < MAX_OPS && b.answers < MAX_ANSWERS {
        ops += 1;
        let op = input.u8();
        let who = usize::from(op >> 7);
        match op % 16 {
            0 => b.upload_count(input, who),
            1 | 2 => {
                b.answer(input, who);
            }
            3 | 4 => b.send_item(input, who, op % 16 == 4),
            5 => b.send_list_request(input, who),
            6 => b.send_item_request(input, who),
            7 => {
                let to = Bench::to(input);
                let result = if input.bool() { 0 } else { input.u8() % 16 };
                let t = gen::mission_type(input);
                b.ack(input, who, to, result, t);
            }
            8 => b.send_clear_all(input, who),
            9 => b.send_set_current(input, who),
            10 => {
                command(&mut b.sim, input, PARTNERS[who]);
                b.sort_inbox();
            }
            11 | 12 => {
                let n = 1 + u32::from(input.u8() % 64);
                b.ticks(input, n, TICK_US);
            }
            13 => {
                let dt = Sim::<32>::dt(input);
                b.ticks(input, 1, dt);
            }
            14 => b.partners[who].auto = !b.partners[who].auto,
            _ => b.whole_upload(input, who),
        }
        if b.partners[who].auto {
            b.answer_all(input, who);
        }
    }
    b.sim.finish();
    b.sim
}
