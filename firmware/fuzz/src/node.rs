//! `node` and `node_frames`: the whole node driven through its public interface, as the SITL
//! bridge and the board drive it, by a program decoded from the input.
//!
//! `node` sends raw bytes (datagrams and stream chunks on every link); `node_frames` sends
//! valid MAVLink frames of the accepted messages with shaped payloads, so the handlers run.
//! Both tick the node (on the bench's state, on any state, on its estimate, in the board's HIL
//! loop) and drain it. Checked: no panic, the output is whole CRC-valid frames from us, a
//! disarmed tick commands idle.

use crate::gen;
use crate::input::Input;
use crate::sim::{Motion, Sim, LINKS, PEERS, SYSID};
use crate::wire::{self, id, off, Payload, Version};
use nalgebra::Vector2;
use smh_firmware::link::MESSAGES;
use smh_firmware::node::{GeoOrigin, TICK_US};

/// Operations one input may run.
const MAX_OPS: usize = 512;

fn raw_len(input: &mut Input) -> usize {
    match input.u8() % 4 {
        0 => usize::from(input.u8() % 16),
        1 | 2 => usize::from(input.u8()),
        _ => usize::from(input.u16()) % 1024,
    }
}

fn servo(input: &mut Input) -> Option<Vector2<f32>> {
    input.bool().then(|| Vector2::new(input.f32(), input.f32()))
}

/// Ticks, time steps and the board loop, shared by both targets (`sel` picks one).
fn clock_op<const Q: usize>(sim: &mut Sim<Q>, input: &mut Input, sel: u8) {
    if !sim.can_tick() {
        return;
    }
    match sel % 6 {
        0 | 1 => {
            let dt = Sim::<Q>::dt(input);
            let n = 1 + input.u8() % 16;
            for _ in 0..n {
                if !sim.can_tick() {
                    break;
                }
                sim.tick(dt, Motion::Follow);
            }
        }
        2 => {
            let dt = Sim::<Q>::dt(input);
            let s = sim.any_state(input);
            sim.tick_with(dt, &s);
        }
        3 => {
            let dt = Sim::<Q>::dt(input);
            let s = servo(input);
            sim.tick_estimated(dt, s);
        }
        4 => sim.hil_step(),
        _ => {
            let dt = Sim::<Q>::dt(input);
            sim.tick(dt, Motion::Rest);
        }
    }
}

fn misc_op<const Q: usize>(sim: &mut Sim<Q>, input: &mut Input, sel: u8) {
    match sel % 4 {
        0 => {
            let size = 280 + input.below(1200);
            sim.transmit(size);
        }
        1 => sim.drain(),
        2 => sim.auto_drain = !sim.auto_drain,
        _ => {
            let offset = i64::from(input.u32() as i32) * 1000;
            sim.set_link_clock(offset);
        }
    }
}

pub fn node(data: &[u8]) {
    let mut input = Input::new(data);
    // A board that drains every tick may use a small queue (Node::with_queue).
    if input.u8().is_multiple_of(4) {
        run_node::<3>(&mut input);
    } else {
        run_node::<32>(&mut input);
    }
}

fn run_node<const Q: usize>(input: &mut Input) {
    let mut sim = Sim::<Q>::new();
    sim.auto_drain = input.bool();
    let mut ops = 0;
    while !input.is_empty() && ops < MAX_OPS {
        ops += 1;
        let op = input.u8();
        let link = usize::from(op >> 5) % LINKS;
        match op % 8 {
            0 | 1 => {
                let n = raw_len(input);
                let bytes = input.bytes(n);
                sim.datagram(link, bytes);
            }
            2 | 3 => {
                let n = raw_len(input);
                let bytes = input.bytes(n);
                sim.stream(link, bytes, input);
            }
            4..=6 => clock_op(&mut sim, input, op >> 3),
            _ => misc_op(&mut sim, input, op >> 3),
        }
    }
    sim.finish();
}

pub fn node_frames(data: &[u8]) {
    run_frames(data);
}

/// [`node_frames()`], returning the bench for inspection (the seed tests).
pub fn run_frames(data: &[u8]) -> Sim {
    let mut input = Input::new(data);
    let mut sim = Sim::<32>::new();
    let input = &mut input;
    let mut ops = 0;
    while !input.is_empty() && ops < MAX_OPS {
        ops += 1;
        let op = input.u8();
        let peer = usize::from(op >> 6);
        match op % 16 {
            0..=6 => {
                let spec = &MESSAGES[input.below(MESSAGES.len())];
                let p = gen::shaped(input, spec, sim.now_us);
                sim.send(input, peer, spec.id, &p);
            }
            7 | 8 => command(&mut sim, input, peer),
            9..=11 => clock_op(&mut sim, input, op >> 4),
            12 => {
                let n = 1 + input.u8() % 32;
                sensors(&mut sim, input, n);
            }
            13 => {
                // A lockstep tick of hardware in the loop: SMH_HIL_STATE, then the board loop.
                let t = gen::sample_time(input, sim.now_us.saturating_add(TICK_US));
                let s = sim.any_state(input);
                let mut p = Payload::new(8 + 14 * 4);
                p.u64(0, t);
                let floats = [s.pos, s.vel, s.eta, s.eta_dot];
                for (k, v) in floats.iter().flat_map(|v| v.iter()).enumerate() {
                    p.f32(8 + 4 * k, *v);
                }
                let servo = s.servo.unwrap_or(Vector2::new(f32::NAN, f32::NAN));
                p.f32(56, servo.x);
                p.f32(60, servo.y);
                let f = wire::frame(&mut sim.peers[peer], id::SMH_HIL_STATE, &p, Version::V2);
                sim.stream(0, &f, input);
                sim.hil_step();
            }
            14 => {
                let n = raw_len(input) % 64;
                let bytes = input.bytes(n);
                sim.stream(usize::from(op >> 6), bytes, input);
            }
            _ => misc_op(&mut sim, input, op >> 4),
        }
    }
    sim.finish();
    sim
}

/// A well-formed COMMAND_LONG or COMMAND_INT to us, of a command the node implements.
pub fn command<const Q: usize>(sim: &mut Sim<Q>, input: &mut Input, peer: usize) {
    let c = input.pick(&gen::COMMANDS);
    let params = gen::command_params(input, c);
    let to = if input.u8().is_multiple_of(8) {
        gen::target(input)
    } else {
        (SYSID, 1)
    };
    let int = input.u8().is_multiple_of(4);
    let p = gen::command_payload(c, &params, to, int);
    let msg = if int {
        id::COMMAND_INT
    } else {
        id::COMMAND_LONG
    };
    sim.send(input, peer % PEERS.len(), msg, &p);
}

/// `n` ticks of a vehicle at rest seen through its sensors: HIL_SENSOR stamped on the tick
/// (IMU, magnetometer, barometer), motion capture every few ticks, then the tick on the
/// estimate (the board's loop or `tick_estimated`). Small noise from the input.
pub fn sensors<const Q: usize>(sim: &mut Sim<Q>, input: &mut Input, n: u8) {
    let board = input.bool();
    let mocap_every = 1 + input.u8() % 8;
    let origin = GeoOrigin::default();
    for k in 0..n {
        if !sim.can_tick() {
            return;
        }
        let t = (sim.now_us / TICK_US)
            .saturating_add(1)
            .saturating_mul(TICK_US);
        let noise = |input: &mut Input| f32::from(input.u8() as i8) * 1e-3;
        let mut p = Payload::new(65);
        p.u64(off::TIME_USEC, t);
        let acc = [noise(input), noise(input), -9.81 + noise(input)];
        let gyro = [noise(input), noise(input), noise(input)];
        for i in 0..3 {
            p.f32(off::HIL_SENSOR_ACC + 4 * i, acc[i]);
            p.f32(off::HIL_SENSOR_GYRO + 4 * i, gyro[i]);
        }
        p.f32(off::HIL_SENSOR_MAG, 0.21);
        p.f32(off::HIL_SENSOR_MAG + 4, 0.01);
        p.f32(off::HIL_SENSOR_MAG + 8, 0.42);
        let alt = origin.alt_mm as f32 * 1e-3 + sim.state.pos.z + noise(input);
        p.f32(off::HIL_SENSOR_ALT, alt);
        p.u32(off::HIL_SENSOR_FIELDS, 0x1FFF);
        let f = wire::frame(&mut sim.peers[0], id::HIL_SENSOR, &p, Version::V2);
        sim.datagram(0, &f);
        if k % mocap_every == 0 {
            let s = sim.state;
            let mut m = Payload::new(36);
            m.u64(off::TIME_USEC, t);
            // Identity attitude; NED position from the paper frame (North, West, Up).
            m.f32(off::MOCAP_Q, 1.0);
            m.f32(off::MOCAP_POS, s.pos.x + noise(input));
            m.f32(off::MOCAP_POS + 4, -s.pos.y);
            m.f32(off::MOCAP_POS + 8, -s.pos.z);
            let f = wire::frame(&mut sim.peers[3], id::ATT_POS_MOCAP, &m, Version::V2);
            sim.datagram(1, &f);
        }
        if board {
            sim.hil_step();
        } else {
            let dt = t - sim.now_us;
            sim.tick_estimated(dt, None);
        }
    }
}
