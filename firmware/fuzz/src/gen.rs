//! Payloads shaped from fuzz input: raw bytes, then (most of the time) the fields the node
//! dispatches on set to values that reach its handlers: our system id, the commands it
//! implements, PX4 mode numbers, parameter names, mission items near the home position.

use crate::input::Input;
use crate::sim::{COMPID, SYSID};
use crate::wire::{id, off, Payload};
use smh_firmware::link::{lookup, MsgSpec};
use smh_firmware::mission::{cmd, frame};
use smh_firmware::node::{GeoOrigin, PX4_MODES};
use smh_firmware::params::{self, ParamKind, PARAMS};

/// `(target_system, target_component)`: mostly us, sometimes broadcast, the mission planner
/// id, or anything.
pub fn target(input: &mut Input) -> (u8, u8) {
    match input.u8() % 10 {
        0..=4 => (SYSID, COMPID),
        5 => (0, 0),
        6 => (SYSID, 0),
        7 => (0, COMPID),
        8 => (SYSID, 190),
        _ => (input.u8(), input.u8()),
    }
}

/// The MAV_CMDs the node implements (and a few it does not).
pub const COMMANDS: [u16; 25] = [
    400, // COMPONENT_ARM_DISARM
    176, // DO_SET_MODE
    22,  // NAV_TAKEOFF
    21,  // NAV_LAND
    20,  // NAV_RETURN_TO_LAUNCH
    511, // SET_MESSAGE_INTERVAL
    510, // GET_MESSAGE_INTERVAL
    512, // REQUEST_MESSAGE
    520, // REQUEST_AUTOPILOT_CAPABILITIES
    519, // REQUEST_PROTOCOL_VERSION
    410, // GET_HOME_POSITION
    224, // DO_SET_MISSION_CURRENT
    300, // MISSION_START
    smh_firmware::mission::cmd::SMH_FLY_TRAJECTORY,
    179, // DO_SET_HOME
    16,  // NAV_WAYPOINT (not a command: unsupported)
    246, // PREFLIGHT_REBOOT_SHUTDOWN
    241, // PREFLIGHT_CALIBRATION
    192, // DO_REPOSITION
    34,  // DO_ORBIT
    178, // DO_CHANGE_SPEED
    185, // DO_FLIGHTTERMINATION
    186, // DO_CHANGE_ALTITUDE
    420, // INJECT_FAILURE
    0xFFFF,
];

/// Message ids a REQUEST_MESSAGE / SET_MESSAGE_INTERVAL names (the streams and the replies).
pub const MESSAGE_IDS: [f32; 24] = [
    0.0, 1.0, 2.0, 24.0, 26.0, 30.0, 31.0, 32.0, 33.0, 36.0, 74.0, 85.0, 105.0, 141.0, 148.0,
    241.0, 242.0, 245.0, 300.0, 331.0, 360.0, 375.0, 395.0, 397.0,
];

/// A command's seven parameters, biased per command.
pub fn command_params(input: &mut Input, command: u16) -> [f32; 7] {
    let mut p: [f32; 7] = core::array::from_fn(|_| f32::NAN);
    let shaped = !input.u8().is_multiple_of(4);
    if !shaped {
        return core::array::from_fn(|_| input.f32());
    }
    match command {
        400 => {
            p[0] = input.pick(&[1.0, 0.0, 1.0, 0.0, 2.0, f32::NAN]);
            p[1] = input.pick(&[0.0, 21196.0, f32::NAN]);
        }
        176 => {
            let m = &PX4_MODES[input.below(PX4_MODES.len())];
            p[0] = input.pick(&[1.0, 1.0, 0.0, 129.0]);
            p[1] = m.main as f32;
            p[2] = m.sub as f32;
        }
        510..=512 => {
            p[0] = input.pick(&MESSAGE_IDS);
            p[1] = input.pick(&[0.0, -1.0, 1000.0, 100_000.0, 1e6, 1e9, f32::NAN]);
        }
        224 | 300 => {
            p[0] = f32::from(input.u8() % 8);
            p[1] = f32::from(input.u8() % 8);
        }
        // DO_ORBIT / DO_REPOSITION: radii, speeds, yaw behaviours, turns or yaw, and a point
        // near the default origin (degrees in COMMAND_LONG), with the edge values among them.
        34 | 192 => {
            p[0] = input.pick(&[10.0, -5.0, 1.0, 0.5, 2.0, -1.0, f32::NAN]);
            p[1] = input.pick(&[2.0, 1.0, 0.0, -1.0, 50.0, f32::NAN]);
            p[2] = input.pick(&[0.0, 1.0, 2.0, 3.0, 4.0, 7.0, f32::NAN]);
            p[3] = input.pick(&[0.0, 1.0, 1.57, -1.0, f32::NAN]);
            p[4] = input.pick(&[47.397_74, 47.3978, 0.0, 91.0, f32::NAN]);
            p[5] = input.pick(&[8.545_594, 8.5457, 0.0, f32::NAN]);
            p[6] = input.pick(&[490.0, 5.0, 1e9, f32::NAN]);
        }
        // INJECT_FAILURE: every unit the vehicle has and a few it has not, every type, the
        // instances either side of the two rotors and swash pairs.
        420 => {
            p[0] = input.pick(&[
                0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 101.0, 102.0, 104.0, 105.0, 5.0, 100.0,
            ]);
            p[1] = f32::from(input.u8() % 9);
            p[2] = input.pick(&[0.0, 1.0, 2.0, 3.0, f32::NAN, 0.5]);
        }
        178 | 186 => {
            p[0] = input.pick(&[0.0, 1.0, 2.0, 3.0, 5.0, f32::NAN]);
            p[1] = input.pick(&[1.0, 0.05, -1.0, -2.0, 0.0, 6.0, 1e9, f32::NAN]);
        }
        cmd::SMH_FLY_TRAJECTORY => {
            for v in p.iter_mut() {
                *v = input.f32();
            }
            p[0] = f32::from(input.u8() % 4);
        }
        _ => {
            for v in p.iter_mut() {
                *v = input.f32();
            }
        }
    }
    p
}

/// One of the PX4 custom_mode values (`main << 16 | sub << 24`), or anything.
pub fn custom_mode(input: &mut Input) -> u32 {
    if input.u8().is_multiple_of(4) {
        return input.u32();
    }
    let m = &PX4_MODES[input.below(PX4_MODES.len())];
    (m.main << 16) | (m.sub << 24)
}

/// A parameter name for PARAM_SET / PARAM_REQUEST_READ: a real one, a real one mangled
/// (truncated, lower-cased, garbage after the NUL, 16 bytes without NUL) or any bytes.
pub fn param_name(input: &mut Input) -> ([u8; 16], Option<usize>) {
    let mut id = [0u8; 16];
    let sel = input.u8();
    let index = input.below(PARAMS.len());
    let name = PARAMS[index].name.as_bytes();
    id[..name.len()].copy_from_slice(name);
    match sel % 12 {
        0..=6 => (id, Some(index)),
        7 => {
            // Garbage after the terminating NUL: still the same parameter.
            if name.len() < 15 {
                let g = input.bytes(15 - name.len());
                id[name.len() + 1..name.len() + 1 + g.len()].copy_from_slice(g);
            }
            (id, Some(index))
        }
        8 => {
            let n = input.below(name.len().max(1));
            id[n..].fill(0);
            (id, params::find(&id))
        }
        9 => {
            id.iter_mut().for_each(|b| *b = b.to_ascii_lowercase());
            (id, params::find(&id))
        }
        10 => {
            // 16 bytes, no NUL.
            for (i, b) in id.iter_mut().enumerate().skip(name.len()) {
                *b = b'A' + (i as u8 % 26);
            }
            (id, params::find(&id))
        }
        _ => {
            let g = input.bytes(16);
            id = [0; 16];
            id[..g.len()].copy_from_slice(g);
            (id, params::find(&id))
        }
    }
}

/// A PARAM_SET value for parameter `index` (as it goes on the wire for its type, or not):
/// inside the range, at and just past its ends, specials (NaN, infinities, subnormals, huge).
pub fn param_value(input: &mut Input, index: Option<usize>) -> (f32, u8) {
    let Some(def) = index.and_then(|i| PARAMS.get(i)) else {
        return (input.f32(), input.pick(&[6, 9, 0, 1, 10]));
    };
    let right_type = def.kind.mav_type();
    let ty = match input.u8() % 10 {
        0..=7 => right_type,
        8 => input.pick(&[params::MAV_PARAM_TYPE_INT32, params::MAV_PARAM_TYPE_REAL32]),
        _ => input.u8(),
    };
    let value = match input.u8() % 8 {
        0..=2 => input.f32_in(def.min, def.max),
        3 => def.min,
        4 => def.max,
        5 => {
            let v = input.pick(&[def.min, def.max]);
            let step = input.pick(&[-1i32, 1, -2, 2]);
            f32::from_bits((v.to_bits() as i32).wrapping_add(step) as u32)
        }
        6 => input.f32(),
        _ => return (f32::from_bits(input.u32()), ty),
    };
    let value = match def.kind {
        // An integer parameter goes bytewise (PX4), rounded to a whole number; sometimes as a
        // plain float (a client that gets it wrong).
        ParamKind::Int if !input.u8().is_multiple_of(4) => {
            let whole = if value.is_finite() {
                value.round()
            } else {
                value
            };
            params::to_wire(def, whole)
        }
        _ => value,
    };
    (value, ty)
}

/// The mission types on the wire: mission, fence, rally, "all" (clear), or any value.
pub fn mission_type(input: &mut Input) -> u8 {
    match input.u8() % 16 {
        0..=6 => 0,
        7..=9 => 1,
        10..=12 => 2,
        13 => 255,
        _ => input.u8(),
    }
}

/// A mission item of plan type `t` (0 mission, 1 fence, 2 rally, else anything), valid when
/// the input has run out (all zeros): a waypoint 5 m up, a 100 m inclusion circle, a rally
/// point at home.
pub struct ItemFields {
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
    pub command: u16,
    pub frame: u8,
    pub autocontinue: u8,
}

pub fn item(input: &mut Input, t: u8, seq: u16) -> ItemFields {
    let origin = GeoOrigin::default();
    let command = item_command(input, t);
    let frame = match input.u8() % 10 {
        0..=4 => frame::GLOBAL_RELATIVE_ALT_INT,
        5 => frame::GLOBAL_INT,
        6 => frame::GLOBAL_RELATIVE_ALT,
        7 => frame::MISSION,
        8 => frame::GLOBAL,
        _ => input.u8(),
    };
    // About 1 cm per unit of 1e-7 degree: up to some 3 km from home, spread by seq.
    let spread = i32::from(seq % 8) * 2000;
    let (x, y) = match input.u8() % 8 {
        0..=5 => (
            origin.lat_e7 + i32::from(input.i16()) * 10 + spread,
            origin.lon_e7 + i32::from(input.i16()) * 10 - spread,
        ),
        6 => (0, 0),
        _ => (input.u32() as i32, input.u32() as i32),
    };
    let z = match input.u8() % 4 {
        0 | 1 => 5.0 + f32::from(input.u8() % 50),
        2 => input.f32_in(-10.0, 200.0),
        _ => input.f32(),
    };
    let params = item_params(input, command);
    let autocontinue = if input.u8() % 8 == 7 { 0 } else { 1 };
    ItemFields {
        params,
        x,
        y,
        z,
        command,
        frame,
        autocontinue,
    }
}

/// The command of an item of plan type `t`: mostly the ones that type takes, sometimes
/// anything.
fn item_command(input: &mut Input, t: u8) -> u16 {
    let sel = input.u8();
    match t {
        0 => match sel % 16 {
            0..=5 => cmd::NAV_WAYPOINT,
            6 => cmd::NAV_TAKEOFF,
            7 => cmd::NAV_LAND,
            8 => cmd::NAV_RETURN_TO_LAUNCH,
            9 => cmd::NAV_LOITER_TIME,
            10 => cmd::NAV_LOITER_UNLIM,
            11 => cmd::NAV_DELAY,
            12 => cmd::DO_JUMP,
            13 => cmd::DO_CHANGE_SPEED,
            14 => cmd::SMH_FLY_TRAJECTORY,
            _ => input.u16(),
        },
        1 => match sel % 8 {
            0..=2 => cmd::NAV_FENCE_CIRCLE_INCLUSION,
            3 => cmd::NAV_FENCE_CIRCLE_EXCLUSION,
            4 | 5 => cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            6 => cmd::NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            _ => input.u16(),
        },
        2 => match sel % 8 {
            0..=6 => cmd::NAV_RALLY_POINT,
            _ => input.u16(),
        },
        _ => input.u16(),
    }
}

/// The four parameters of an item: shaped for the fence shapes and DO_JUMP, else zeros or
/// anything.
fn item_params(input: &mut Input, command: u16) -> [f32; 4] {
    let mut params = [0.0f32; 4];
    match command {
        cmd::NAV_FENCE_CIRCLE_INCLUSION | cmd::NAV_FENCE_CIRCLE_EXCLUSION => {
            params[0] = match input.u8() % 4 {
                0..=2 => 100.0 + f32::from(input.u8()),
                _ => input.f32(),
            };
        }
        cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION | cmd::NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
            params[0] = match input.u8() % 4 {
                0..=2 => f32::from(3 + input.u8() % 4),
                _ => input.f32(),
            };
        }
        cmd::DO_JUMP => {
            params[0] = f32::from(input.u8() % 8);
            params[1] = f32::from(input.u8() % 4);
        }
        _ => {
            if input.u8() % 2 == 1 {
                for p in params.iter_mut() {
                    *p = input.f32();
                }
            }
        }
    }
    params
}

/// A MISSION_ITEM_INT (or, `legacy`, MISSION_ITEM with float degrees) payload.
pub fn item_payload(
    item: &ItemFields,
    seq: u16,
    t: u8,
    to: (u8, u8),
    legacy: bool,
    current: u8,
) -> Payload {
    let mut p = Payload::new(38);
    for (i, v) in item.params.iter().enumerate() {
        p.f32(off::ITEM_PARAMS + 4 * i, *v);
    }
    if legacy {
        let scale = if frame::is_global(item.frame) {
            1e-7
        } else {
            1.0
        };
        p.f32(off::ITEM_X, (f64::from(item.x) * scale) as f32);
        p.f32(off::ITEM_Y, (f64::from(item.y) * scale) as f32);
    } else {
        p.i32(off::ITEM_X, item.x);
        p.i32(off::ITEM_Y, item.y);
    }
    p.f32(off::ITEM_Z, item.z);
    p.u16(off::ITEM_SEQ, seq);
    p.u16(off::ITEM_COMMAND, item.command);
    p.target(off::ITEM_TARGET, to);
    p.u8(off::ITEM_FRAME, item.frame);
    p.u8(off::ITEM_CURRENT, current);
    p.u8(off::ITEM_AUTOCONTINUE, item.autocontinue);
    p.u8(off::ITEM_TYPE, t);
    p
}

/// A COMMAND_LONG (or COMMAND_INT) payload for `command` to `to`.
pub fn command_payload(command: u16, params: &[f32; 7], to: (u8, u8), int: bool) -> Payload {
    let mut p = Payload::new(if int { 35 } else { 33 });
    if int {
        for (i, v) in params[..4].iter().enumerate() {
            p.f32(4 * i, *v);
        }
        // x, y in 1e-4 m (local frame), z as is.
        let to_i = |v: f32| if v.is_finite() { (v * 1e4) as i32 } else { 0 };
        p.i32(16, to_i(params[4]));
        p.i32(20, to_i(params[5]));
        p.f32(24, params[6]);
        p.u8(off::CMD_INT_FRAME, 1);
    } else {
        for (i, v) in params.iter().enumerate() {
            p.f32(4 * i, *v);
        }
    }
    p.u16(off::CMD_COMMAND, command);
    p.target(off::CMD_TARGET, to);
    p
}

/// `time_usec` for a sample: now (the vehicle's clock in lockstep), a little off, or anything.
pub fn sample_time(input: &mut Input, now_us: u64) -> u64 {
    use smh_firmware::node::sensors::{STAMP_AHEAD_US, STAMP_BEHIND_US};
    // Either side of the node's stamp bounds, by a few microseconds.
    let edge = |input: &mut Input| u64::from(input.u8() % 16);
    match input.u8() % 10 {
        0..=4 => now_us,
        5 => now_us.saturating_sub(u64::from(input.u16())),
        6 => now_us.saturating_add(u64::from(input.u16())),
        7 => now_us
            .saturating_add(STAMP_AHEAD_US)
            .saturating_sub(8)
            .saturating_add(edge(input)),
        8 => now_us
            .saturating_sub(STAMP_BEHIND_US + 8)
            .saturating_add(edge(input)),
        _ => input.u64(),
    }
}

/// A payload for any accepted message, from raw bytes, with the fields the node dispatches on
/// shaped most of the time.
pub fn shaped(input: &mut Input, spec: &MsgSpec, now_us: u64) -> Payload {
    let p = raw_payload(input, spec);
    if input.u8().is_multiple_of(8) {
        return p; // unshaped
    }
    match spec.id {
        id::HEARTBEAT | id::SET_MODE | id::PING | id::TIMESYNC => shape_link(input, spec.id, p),
        id::PARAM_REQUEST_LIST | id::PARAM_REQUEST_READ | id::PARAM_SET => {
            shape_param(input, spec.id, p)
        }
        id::MISSION_COUNT
        | id::MISSION_ITEM
        | id::MISSION_ITEM_INT
        | id::MISSION_REQUEST
        | id::MISSION_REQUEST_INT
        | id::MISSION_REQUEST_LIST
        | id::MISSION_CLEAR_ALL
        | id::MISSION_ACK
        | id::MISSION_SET_CURRENT => shape_mission(input, spec.id, p),
        id::COMMAND_LONG | id::COMMAND_INT => shape_command(input, spec.id),
        id::SET_POSITION_TARGET_LOCAL_NED => shape_setpoint(input, p),
        id::SET_ATTITUDE_TARGET => shape_attitude(input, p),
        _ => shape_sample(input, spec.id, now_us, p),
    }
}

/// The payload before shaping: the message's length (mostly), raw bytes or floats.
fn raw_payload(input: &mut Input, spec: &MsgSpec) -> Payload {
    let full = usize::from(spec.len);
    let len = match input.u8() % 8 {
        0..=4 => full,
        5 => input.below(full + 1),
        6 => full + input.below(256 - full),
        _ => input.below(256),
    };
    let mut p = Payload::new(len);
    if input.bool() {
        let raw = input.bytes(len);
        p.bytes[..raw.len()].copy_from_slice(raw);
    } else {
        // Floats everywhere (most of these messages are float vectors).
        for at in (0..len).step_by(4) {
            let v = input.f32().to_le_bytes();
            let n = (len - at).min(4);
            p.bytes[at..at + n].copy_from_slice(&v[..n]);
        }
    }
    p
}

/// HEARTBEAT (mostly from a GCS), SET_MODE, PING, TIMESYNC.
fn shape_link(input: &mut Input, msg_id: u32, mut p: Payload) -> Payload {
    match msg_id {
        // The guards read the input only for their own message.
        id::HEARTBEAT if !input.u8().is_multiple_of(4) => {
            p.u8(off::HEARTBEAT_TYPE, 6); // MAV_TYPE_GCS
        }
        id::SET_MODE => {
            let m = custom_mode(input);
            p.u32(off::SET_MODE_CUSTOM, m);
            p.u8(off::SET_MODE_TARGET, target(input).0);
            p.u8(off::SET_MODE_BASE, input.pick(&[1, 1, 0, 129, 217]));
        }
        id::PING => {
            let t = if input.bool() { (0, 0) } else { target(input) };
            p.target(off::PING_TARGET, t);
        }
        id::TIMESYNC if input.bool() => {
            p.put(0, &[0; 8]); // tc1 = 0: a request
        }
        _ => {}
    }
    p
}

/// The parameter protocol: names the node knows (or not), values of their type (or not).
fn shape_param(input: &mut Input, msg_id: u32, mut p: Payload) -> Payload {
    match msg_id {
        id::PARAM_REQUEST_LIST => p.target(off::PRL_TARGET, target(input)),
        id::PARAM_REQUEST_READ => {
            let (name, index) = param_name(input);
            let i = match input.u8() % 4 {
                0 | 1 => -1,
                2 => index.map_or(-1, |i| i as i16),
                _ => input.i16(),
            };
            p.i16(off::PRR_INDEX, i);
            p.target(off::PRR_TARGET, target(input));
            p.put(off::PRR_ID, &name);
        }
        id::PARAM_SET => {
            let (name, index) = param_name(input);
            let (v, ty) = param_value(input, index);
            p.f32(off::PS_VALUE, v);
            p.target(off::PS_TARGET, target(input));
            p.put(off::PS_ID, &name);
            p.u8(off::PS_TYPE, ty);
        }
        _ => {}
    }
    p
}

/// The mission protocol: small counts and sequence numbers, items of the plan types.
fn shape_mission(input: &mut Input, msg_id: u32, mut p: Payload) -> Payload {
    match msg_id {
        id::MISSION_COUNT => {
            let count = match input.u8() % 4 {
                0 | 1 => u16::from(input.u8() % 8),
                2 => u16::from(input.u8()),
                _ => input.u16(),
            };
            p.u16(off::COUNT_COUNT, count);
            p.target(off::COUNT_TARGET, target(input));
            p.u8(off::COUNT_TYPE, mission_type(input));
        }
        id::MISSION_ITEM | id::MISSION_ITEM_INT => {
            let t = mission_type(input);
            let seq = u16::from(input.u8() % 8);
            let it = item(input, t, seq);
            let legacy = msg_id == id::MISSION_ITEM;
            p = item_payload(&it, seq, t, target(input), legacy, input.u8() % 2);
        }
        id::MISSION_REQUEST | id::MISSION_REQUEST_INT => {
            p.u16(off::REQ_SEQ, u16::from(input.u8() % 8));
            p.target(off::REQ_TARGET, target(input));
            p.u8(off::REQ_TYPE, mission_type(input));
        }
        id::MISSION_REQUEST_LIST | id::MISSION_CLEAR_ALL => {
            p.target(off::LIST_TARGET, target(input));
            p.u8(off::LIST_TYPE, mission_type(input));
        }
        id::MISSION_ACK => {
            p.target(off::ACK_TARGET, target(input));
            p.u8(off::ACK_RESULT, input.u8() % 16);
            p.u8(off::ACK_TYPE, mission_type(input));
        }
        id::MISSION_SET_CURRENT => {
            p.u16(off::SETCUR_SEQ, u16::from(input.u8() % 8));
            p.target(off::SETCUR_TARGET, target(input));
        }
        _ => {}
    }
    p
}

/// COMMAND_LONG and COMMAND_INT: mostly the commands the node handles, shaped parameters (a
/// payload of its own: the raw one is dropped).
fn shape_command(input: &mut Input, msg_id: u32) -> Payload {
    let c = if input.u8().is_multiple_of(8) {
        input.u16()
    } else {
        input.pick(&COMMANDS)
    };
    let params = command_params(input, c);
    let int = msg_id == id::COMMAND_INT;
    let mut q = command_payload(c, &params, target(input), int);
    if int && input.u8().is_multiple_of(8) {
        q.u8(off::CMD_INT_FRAME, input.u8());
    }
    q
}

/// SET_POSITION_TARGET_LOCAL_NED: the type masks the node takes, values of a few metres.
fn shape_setpoint(input: &mut Input, mut p: Payload) -> Payload {
    let mask: u16 = match input.u8() % 8 {
        0 => 0,
        1 | 2 => 0x0DF8, // position only
        3 => 0x0DC7,     // velocity only
        4 => 0x09F8,     // position and yaw
        5 => 0x0FFF,     // nothing
        _ => input.u16(),
    };
    if input.bool() {
        for k in 0..11 {
            p.f32(off::SPT_FLOATS + 4 * k, input.f32_in(-20.0, 20.0));
        }
    }
    p.u16(off::SPT_MASK, mask);
    p.target(off::SPT_TARGET, target(input));
    p.u8(
        off::SPT_FRAME,
        if input.u8().is_multiple_of(8) {
            input.u8()
        } else {
            1
        },
    );
    p
}

/// SET_ATTITUDE_TARGET: MAVSDK's masks (7 attitude, 128 rates only) or any, a quaternion
/// near unit (or any floats), a thrust around 0..1.
fn shape_attitude(input: &mut Input, mut p: Payload) -> Payload {
    let mask = match input.u8() % 4 {
        0 | 1 => 7,
        2 => 128,
        _ => input.u8(),
    };
    if input.bool() {
        let half = |input: &mut Input| input.f32_in(-0.3, 0.3);
        let (x, y, z) = (half(input), half(input), half(input));
        let w = (1.0 - (x * x + y * y + z * z)).max(0.0).sqrt();
        for (k, v) in [w, x, y, z].into_iter().enumerate() {
            p.f32(off::SAT_Q + 4 * k, v);
        }
    }
    if input.bool() {
        p.f32(off::SAT_THRUST, input.f32_in(-0.2, 1.2));
    }
    p.u8(off::SAT_MASK, mask);
    p.target(off::SAT_TARGET, target(input));
    p
}

/// The sensor and state messages: a time stamp near ours (most start with one), a few
/// fields shaped.
fn shape_sample(input: &mut Input, msg_id: u32, now_us: u64, mut p: Payload) -> Payload {
    match msg_id {
        id::HIL_SENSOR => {
            p.u64(off::TIME_USEC, sample_time(input, now_us));
            if input.bool() {
                p.f32(off::HIL_SENSOR_ACC, 0.0);
                p.f32(off::HIL_SENSOR_ACC + 4, 0.0);
                p.f32(off::HIL_SENSOR_ACC + 8, -9.81);
            }
            p.u32(
                off::HIL_SENSOR_FIELDS,
                input.pick(&[0x1FFF, 0x003F, 0x01FF, 0x0800, 0]),
            );
        }
        id::SMH_HIL_SENSORS => {
            // Mostly one tick of a 500 Hz IMU at rest; sometimes counts, periods, resolutions
            // and ages at their edges (the raw payload's).
            p.u64(off::TIME_USEC, sample_time(input, now_us));
            if input.bool() {
                p.f32(off::HILS_LSB, 1.065e-3);
                p.f32(off::HILS_LSB + 4, 4.79e-3);
                p.u16(off::HILS_PERIOD, 2_000);
                // Each sample's accelerometer z: -2048 counts, -9.81 m/s^2 (FRD at rest).
                for k in 0..5 {
                    p.u16(off::HILS_GYRO + 30 + 6 * k + 4, (-2048i16) as u16);
                }
            }
            p.u8(off::HILS_COUNT, input.pick(&[5, 5, 1, 0, 6, 255]));
            if input.bool() {
                p.f32(off::HILS_BATTERY, input.f32_in(-1.0, 30.0));
                p.f32(off::HILS_BATTERY + 4, input.f32_in(-5.0, 60.0));
            }
            p.u8(off::HILS_FLAGS, input.u8() & 0x1F);
        }
        id::HIL_GPS => {
            let o = GeoOrigin::default();
            p.u64(off::TIME_USEC, sample_time(input, now_us));
            p.i32(off::GPS_LAT, o.lat_e7 + i32::from(input.i16()));
            p.i32(off::GPS_LON, o.lon_e7 + i32::from(input.i16()));
            p.i32(off::GPS_ALT, o.alt_mm + i32::from(input.i16()));
            p.u8(off::GPS_FIX, input.pick(&[3, 3, 0, 2, 6]));
        }
        id::ATT_POS_MOCAP => {
            p.u64(off::TIME_USEC, sample_time(input, now_us));
            if input.bool() {
                p.put(off::MOCAP_Q, &[0; 16]);
                p.f32(off::MOCAP_Q, 1.0);
            }
        }
        id::ODOMETRY => {
            p.u64(off::TIME_USEC, sample_time(input, now_us));
            p.u8(off::ODOM_FRAME, input.pick(&[1, 20, 0, 8]));
        }
        _ => {
            // SMH_HIL_STATE, HIL_STATE_QUATERNION, VISION_POSITION_ESTIMATE, ...: a time stamp
            // near ours when the message starts with one.
            if p.len >= 8 && input.bool() {
                p.u64(off::TIME_USEC, sample_time(input, now_us));
            }
        }
    }
    p
}

/// `MESSAGES[i]`, looked up by id (for the targets that name messages).
pub fn spec(msg_id: u32) -> &'static MsgSpec {
    lookup(msg_id).expect("an accepted message")
}
