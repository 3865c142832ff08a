//! A node on a test bench: a clock that only goes forward, a vehicle that follows the
//! reference while the motors run (as the node tests' ground station does), the board's HIL
//! loop, and every transmitted byte checked.

use crate::input::Input;
use crate::wire::{self, OutFrame, Payload, Version};
use nalgebra::{Vector2, Vector3};
use smh_firmware::link::{Encoder, SIGNATURE_LEN};
use smh_firmware::node::{ActuatorOutput, GeoOrigin, Node, MAX_LINKS, TICK_US};
use smh_firmware::params::Settings;
use smh_firmware::VehicleState;
use std::hint::black_box;

/// Our system id (the node's).
pub const SYSID: u8 = 1;
/// Our component id.
pub const COMPID: u8 = 1;

/// Ticks one input may run in total (a tick runs the modes, the controller and telemetry: it
/// is what bounds the time of one execution).
pub const MAX_TICKS: u32 = 1500;

/// The ground stations and companions that talk to the node.
pub const PEERS: [(u8, u8); 4] = [
    (245, 190), // MAVSDK
    (255, 190), // QGroundControl
    (255, 230), // MAVProxy
    (1, 191),   // a companion computer on the vehicle (our own system id)
];

/// How the bench moves the vehicle at a tick.
#[derive(Clone, Copy, Debug)]
pub enum Motion {
    /// Onto the reference while the motors run (a perfect vehicle), the ground at z = 0.
    Follow,
    /// Stays where it is, at rest.
    Rest,
}

pub struct Sim<const Q: usize = 32> {
    pub node: Node<Q>,
    pub now_us: u64,
    /// The links' clock, once set (SITL: the wall clock).
    pub link_now_us: Option<u64>,
    pub state: VehicleState,
    pub ticks: u32,
    /// One encoder per peer (its own sequence numbers).
    pub peers: [Encoder; PEERS.len()],
    /// Frames the node sent since the harness last cleared it, when `record` is on.
    pub inbox: Vec<OutFrame>,
    pub record: bool,
    /// Drain the node's queue after every tick and every frame sent (a link with bandwidth to
    /// spare); off, the queue fills and drops.
    pub auto_drain: bool,
}

impl<const Q: usize> Default for Sim<Q> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const Q: usize> Sim<Q> {
    pub fn new() -> Self {
        Sim {
            // Failure injection enabled (SYS_FAILURE_EN = 1): INJECT_FAILURE reaches the
            // failures (DENIED while 0 is a node test).
            node: Node::<Q>::with_queue(
                SYSID,
                GeoOrigin::default(),
                Settings {
                    failure_injection: true,
                    ..Settings::default()
                },
            ),
            now_us: 0,
            link_now_us: None,
            state: VehicleState::at_rest(Vector3::zeros(), 0.0),
            ticks: 0,
            peers: PEERS.map(|(s, c)| Encoder::new(s, c)),
            inbox: Vec::new(),
            record: false,
            auto_drain: true,
        }
    }

    /// Whether the tick budget allows `n` more ticks.
    pub fn can_tick(&self) -> bool {
        self.ticks < MAX_TICKS
    }

    /// A datagram on `link` (any index: the node clamps it).
    pub fn datagram(&mut self, link: usize, bytes: &[u8]) {
        self.node.receive_datagram(link, bytes, self.now_us);
        if self.auto_drain {
            self.drain();
        }
    }

    /// Stream bytes on `link`, fed in chunks whose sizes come from `input`.
    pub fn stream(&mut self, link: usize, bytes: &[u8], input: &mut Input) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let n = match input.u8() % 4 {
                0 => rest.len(),
                1 => 1,
                _ => 1 + input.below(rest.len()),
            }
            .min(rest.len());
            self.node.receive_stream(link, &rest[..n], self.now_us);
            rest = &rest[n..];
        }
        if self.auto_drain {
            self.drain();
        }
    }

    /// A frame from peer `peer` as a datagram or a stream on a link chosen by `input`.
    pub fn send(&mut self, input: &mut Input, peer: usize, msg_id: u32, payload: &Payload) {
        let sel = input.u8();
        let version = match sel >> 5 {
            0 => {
                let mut sig = [0u8; SIGNATURE_LEN];
                let b = input.bytes(SIGNATURE_LEN);
                sig[..b.len()].copy_from_slice(b);
                Version::V2Signed(sig)
            }
            1 => Version::V1,
            _ => Version::V2,
        };
        let f = wire::frame(
            &mut self.peers[peer % PEERS.len()],
            msg_id,
            payload,
            version,
        );
        let link = usize::from(sel & 3);
        if sel & 4 == 0 {
            self.datagram(link, &f);
        } else {
            self.stream(link, &f, input);
        }
    }

    /// A time step: mostly one controller period, sometimes the mission protocol's retry and
    /// timeout periods or long silences.
    pub fn dt(input: &mut Input) -> u64 {
        match input.u8() % 16 {
            0..=9 => TICK_US,
            10 => u64::from(input.u8()) * 100,
            11 => 0,
            12 => 250_000 + u64::from(input.u8()) * 1000,
            13 => u64::from(input.u16()) * 1000,
            14 => 5_000_000 + u64::from(input.u16()) * 100,
            _ => u64::from(input.u32()) * 1000,
        }
    }

    fn advance(&mut self, dt: u64) {
        self.now_us = self.now_us.saturating_add(dt);
        if let Some(l) = self.link_now_us.as_mut() {
            *l = l.saturating_add(dt);
            self.node.set_link_clock(*l);
        }
    }

    /// Sets the links' clock apart from the flight clock (SITL faster or slower than real
    /// time), `offset` ahead of or behind the flight clock.
    pub fn set_link_clock(&mut self, offset: i64) {
        let l = self.now_us.saturating_add_signed(offset);
        self.link_now_us = Some(l);
        self.node.set_link_clock(l);
    }

    /// One tick with the state the bench keeps.
    pub fn tick(&mut self, dt: u64, motion: Motion) -> ActuatorOutput {
        self.advance(dt);
        self.ticks += 1;
        let out = self.node.tick(self.now_us, &self.state);
        self.check_actuators(&out);
        self.move_vehicle(&out, motion);
        if self.auto_drain {
            self.drain();
        }
        out
    }

    /// One tick with a state of the input's choosing (any floats: in hardware in the loop the
    /// state comes off the wire).
    pub fn tick_with(&mut self, dt: u64, state: &VehicleState) -> ActuatorOutput {
        self.advance(dt);
        self.ticks += 1;
        let out = self.node.tick(self.now_us, state);
        self.check_actuators(&out);
        if self.auto_drain {
            self.drain();
        }
        out
    }

    /// One tick on the node's estimate.
    pub fn tick_estimated(&mut self, dt: u64, servo: Option<Vector2<f32>>) -> ActuatorOutput {
        self.advance(dt);
        self.ticks += 1;
        let out = self.node.tick_estimated(self.now_us, servo);
        self.check_actuators(&out);
        if self.auto_drain {
            self.drain();
        }
        out
    }

    /// The board's lockstep loop (firmware/boards/bsp/src/lib.rs): a tick at the time of the
    /// latest SMH_HIL_STATE (on its state) or of the HIL_SENSOR that ended a tick (on the
    /// estimate), then the HIL reply. Both times come off the wire.
    pub fn hil_step(&mut self) {
        let tick = match self.node.take_hil_state() {
            Some((t, s)) => Some((t, Some(s))),
            None => self.node.take_hil_sensor_tick().map(|t| (t, None)),
        };
        if let Some((t, state)) = tick {
            // A HIL stamp moves the vehicle's clock by at most the bound, or to at most 30
            // days by the first stamp (the clock only moves forward: one stamped near
            // u64::MAX would have held it there for good).
            use smh_firmware::node::sensors::{FIRST_STAMP_MAX_US, STAMP_AHEAD_US};
            let bound = self
                .node
                .now_us()
                .saturating_add(STAMP_AHEAD_US)
                .max(FIRST_STAMP_MAX_US);
            assert!(
                t <= bound,
                "a lockstep tick at {t} us, beyond the stamp bound {bound}"
            );
            self.ticks += 1;
            self.now_us = self.now_us.max(t);
            let out = match state {
                Some(s) => self.node.tick(t, &s),
                None => self.node.tick_estimated(t, None),
            };
            self.check_actuators(&out);
            self.node.queue_hil_reply();
        }
        if self.auto_drain {
            self.drain();
        }
    }

    /// The documented contract of the output: disarmed means rotor off and an idle command.
    fn check_actuators(&self, out: &ActuatorOutput) {
        if !out.motors_on {
            let c = out.command;
            assert!(
                c.thrust == 0.0 && c.l_x == 0.0 && c.l_y == 0.0 && c.m_psi == 0.0,
                "motors off but a non-idle command {c:?}"
            );
        }
        black_box(out);
    }

    fn move_vehicle(&mut self, out: &ActuatorOutput, motion: Motion) {
        if let Motion::Follow = motion {
            if out.motors_on {
                if let Some(f) = self.node.last_flight_output() {
                    let r = f.reference;
                    self.state.pos = r.pos;
                    self.state.vel = r.vel;
                    self.state.eta.z = r.yaw;
                    self.state.eta_dot.z = r.yaw_rate;
                }
            }
        } else {
            self.state.vel = Vector3::zeros();
            self.state.eta_dot = Vector3::zeros();
        }
        if self.state.pos.z < 0.0 {
            self.state.pos.z = 0.0;
            self.state.vel.z = self.state.vel.z.max(0.0);
        }
    }

    /// One `transmit` into a buffer of `size` bytes (the node asks for at least 280).
    pub fn transmit(&mut self, size: usize) -> usize {
        let mut buf = [0u8; 2048];
        let size = size.clamp(280, buf.len());
        let n = self.node.transmit(&mut buf[..size]);
        assert!(n <= size, "transmit wrote {n} bytes into {size}");
        self.check(&buf[..n]);
        n
    }

    /// Empties the node's queue (one UDP datagram at a time).
    pub fn drain(&mut self) {
        for _ in 0..64 {
            if !self.node.has_output() {
                return;
            }
            if self.transmit(1400) == 0 {
                return;
            }
        }
        panic!("the queue did not empty in 64 transmits");
    }

    fn check(&mut self, chunk: &[u8]) {
        let record = self.record;
        let inbox = &mut self.inbox;
        wire::check_output(chunk, SYSID, |f| {
            if record && inbox.len() < 4096 {
                inbox.push(f);
            }
        });
    }

    /// A state from the input: near the vehicle's, or any floats at all.
    pub fn any_state(&self, input: &mut Input) -> VehicleState {
        let mut s = self.state;
        let sel = input.u8();
        let v = |input: &mut Input| Vector3::new(input.f32(), input.f32(), input.f32());
        if sel & 1 != 0 {
            s.pos = v(input);
        }
        if sel & 2 != 0 {
            s.vel = v(input);
        }
        if sel & 4 != 0 {
            s.eta = v(input);
        }
        if sel & 8 != 0 {
            s.eta_dot = v(input);
        }
        if sel & 16 != 0 {
            s.servo = Some(Vector2::new(input.f32(), input.f32()));
        }
        s
    }

    /// Drops recorded frames.
    pub fn clear_inbox(&mut self) {
        self.inbox.clear();
    }

    /// Sanity of the node's own counters and views after an input (cheap; keeps them alive).
    pub fn finish(&mut self) {
        self.drain();
        black_box(self.node.stats());
        black_box(self.node.link_stats());
        black_box(self.node.missions().stats());
        black_box(self.node.last_state());
    }
}

/// Links the benches use: every real one plus one past the end (the node clamps it).
pub const LINKS: usize = MAX_LINKS + 1;
