//! `params`: the parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET) with
//! names that are mostly real ([`PARAMS`]), values at and around every range's ends and special
//! floats (NaN, infinities, subnormals, huge), right and wrong types, between ticks and while
//! flying.
//!
//! Checked after every operation: every parameter reads back finite, within its declared
//! range and whole for an integer, the settings are consistent (thrust floor below the
//! ceiling, gains valid, flight parameters valid) and they are the flight parameters the flight
//! manager flies; every PARAM_VALUE sent names a parameter and carries its current value; a
//! value read back and sent again is accepted and reads back the same (a ground station
//! restoring saved parameters).

use crate::gen;
use crate::input::Input;
use crate::node::command;
use crate::sim::{Motion, Sim, SYSID};
use crate::wire::{id, off, Payload};
use smh_firmware::node::TICK_US;
use smh_firmware::params::{self, ParamKind, PARAMS};

const MAX_OPS: usize = 256;

/// The invariants of the settings in force.
pub fn check_settings(sim: &Sim) {
    let s = sim.node.settings();
    for (i, def) in PARAMS.iter().enumerate() {
        let v = s.get(i).expect("every parameter reads");
        assert!(
            v.is_finite() && v >= def.min && v <= def.max,
            "{} = {v} outside [{}, {}]",
            def.name,
            def.min,
            def.max
        );
        if def.kind == ParamKind::Int {
            assert_eq!(v, v.trunc(), "{} = {v} is not whole", def.name);
        }
    }
    let l = &s.controller.limits;
    assert!(l.thrust_min < l.thrust_max, "thrust floor {l:?}");
    assert!(
        s.controller.gains.is_valid(),
        "gains {:?}",
        s.controller.gains
    );
    assert!(s.flight.validate(), "flight parameters {:?}", s.flight);
    assert!(s.outputs.validate(), "output parameters {:?}", s.outputs);
    assert_eq!(
        sim.node.flight().params(),
        &s.flight,
        "accepted flight parameters are not the ones in force"
    );
}

/// Every PARAM_VALUE the node sent names a parameter and carries its value now (they are sent
/// within the call that changes or reads them, so "now" is right for all that were recorded
/// since the last operation).
fn check_values(sim: &mut Sim) {
    let s = *sim.node.settings();
    for f in sim.inbox.drain(..) {
        if f.msg_id != id::PARAM_VALUE {
            continue;
        }
        let index = usize::from(f.u16_at(off::PV_INDEX));
        let def = PARAMS.get(index).expect("PARAM_VALUE of an existing index");
        let wire = f.f32_at(off::PV_VALUE);
        let v = params::from_wire(def, wire);
        let now = s.get(index).unwrap();
        assert!(
            v == now || (v.is_nan() && now.is_nan()),
            "PARAM_VALUE {} = {v}, in force {now}",
            def.name
        );
    }
}

fn name_of(index: usize) -> [u8; 16] {
    let mut id = [0u8; 16];
    let n = PARAMS[index].name.as_bytes();
    id[..n.len()].copy_from_slice(n);
    id
}

fn param_set(sim: &mut Sim, input: &mut Input, peer: usize, name: [u8; 16], v: f32, ty: u8) {
    let mut p = Payload::new(23);
    p.f32(off::PS_VALUE, v);
    let to = if input.u8().is_multiple_of(8) {
        gen::target(input)
    } else {
        (SYSID, 1)
    };
    p.target(off::PS_TARGET, to);
    p.put(off::PS_ID, &name);
    p.u8(off::PS_TYPE, ty);
    sim.send(input, peer, id::PARAM_SET, &p);
}

/// PARAM_REQUEST_READ of a name the node knows (or not), by name or index.
fn request_read(sim: &mut Sim, input: &mut Input, peer: usize) {
    let (name, index) = gen::param_name(input);
    let i = match input.u8() % 4 {
        0 | 1 => -1,
        2 => index.map_or(0, |i| i as i16),
        _ => input.i16(),
    };
    let mut p = Payload::new(20);
    p.i16(off::PRR_INDEX, i);
    p.target(off::PRR_TARGET, gen::target(input));
    p.put(off::PRR_ID, &name);
    sim.send(input, peer, id::PARAM_REQUEST_READ, &p);
}

/// A value read back and written again: must be accepted and change nothing.
fn write_back(sim: &mut Sim, input: &mut Input, peer: usize) {
    let index = input.below(PARAMS.len());
    let def = &PARAMS[index];
    let before = *sim.node.settings();
    let v = before.get(index).unwrap();
    let rejected = sim.node.stats().params_rejected;
    let mut p = Payload::new(23);
    p.f32(off::PS_VALUE, params::to_wire(def, v));
    p.target(off::PS_TARGET, (SYSID, 1));
    p.put(off::PS_ID, &name_of(index));
    p.u8(off::PS_TYPE, def.kind.mav_type());
    sim.send(input, peer, id::PARAM_SET, &p);
    assert_eq!(
        sim.node.stats().params_rejected,
        rejected,
        "{} = {v} read back is refused",
        def.name
    );
    let after = *sim.node.settings();
    for (i, d) in PARAMS.iter().enumerate() {
        assert_eq!(
            after.get(i).map(f32::to_bits),
            before.get(i).map(f32::to_bits),
            "{} = {v} written back changed {}",
            def.name,
            d.name
        );
    }
}

pub fn params(data: &[u8]) {
    run(data);
}

/// [`params()`], returning the bench for inspection (the seed tests).
pub fn run(data: &[u8]) -> Sim {
    let mut input = Input::new(data);
    let input = &mut input;
    let mut sim = Sim::<32>::new();
    sim.record = true;
    check_settings(&sim);
    let mut ops = 0;
    while !input.is_empty() && ops < MAX_OPS {
        ops += 1;
        let op = input.u8();
        let peer = usize::from(op >> 6);
        match op % 8 {
            0 => {
                let mut p = Payload::new(2);
                p.target(off::PRL_TARGET, gen::target(input));
                sim.send(input, peer, id::PARAM_REQUEST_LIST, &p);
            }
            1 => request_read(&mut sim, input, peer),
            2..=4 => {
                let (name, index) = gen::param_name(input);
                let (v, ty) = gen::param_value(input, index);
                param_set(&mut sim, input, peer, name, v, ty);
            }
            5 => {
                let n = 1 + input.u8() % 16;
                for _ in 0..n {
                    if sim.can_tick() {
                        sim.tick(TICK_US, Motion::Follow);
                    }
                }
            }
            6 => write_back(&mut sim, input, peer),
            _ => {
                command(&mut sim, input, peer);
            }
        }
        check_settings(&sim);
        check_values(&mut sim);
    }
    sim.finish();
    check_settings(&sim);
    sim
}
