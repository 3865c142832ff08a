//! SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT -> an offboard setpoint in
//! the paper frame; MANUAL_CONTROL -> the stick input.
//!
//! Frames, as PX4 reads them: LOCAL_NED (1) as is; LOCAL_OFFSET_NED (7) a position relative to
//! where the vehicle is; BODY_NED (8) and BODY_OFFSET_NED (9) position, velocity and
//! acceleration in the heading frame (forward, right, down), the position relative to where the
//! vehicle is. Yaw and yaw rate are always the local frame's. SET_POSITION_TARGET_GLOBAL_INT
//! (the same layout, x/y latitude/longitude in 1e-7 deg): GLOBAL (0) / GLOBAL_INT (5) altitude
//! AMSL, GLOBAL_RELATIVE_ALT (3) / _INT (6) above home; velocity and acceleration NED.
//!
//! Read from the raw payload so that an unknown frame or mask value is refused by us, counted,
//! and never half-decoded. A setpoint is validated whole before the flight manager sees it.

use super::outbox::Outbox;
use super::payload::{f32_at, i32_at};

use crate::flight::{
    AttitudeSetpoint, FlightManager, OffboardSetpoint, Refusal, StickInput, StickLimits,
};
use crate::frames;
use crate::frames::GeoOrigin;
use crate::link::Frame;
use crate::{AttitudeDemand, VehicleState};
use nalgebra::Vector3;
use smh_dialect::smh::{
    AttitudeTargetTypemask, MavSeverity, MANUAL_CONTROL_DATA, SET_ATTITUDE_TARGET_DATA,
};

/// type_mask bits (1 = ignore the field).
const IGNORE_POS: u16 = 0b111;
const IGNORE_VEL: u16 = 0b111 << 3;
const IGNORE_ACC: u16 = 0b111 << 6;
const FORCE: u16 = 1 << 9;
const IGNORE_YAW: u16 = 1 << 10;
const IGNORE_YAW_RATE: u16 = 1 << 11;
const MAV_FRAME_LOCAL_NED: u8 = 1;
const MAV_FRAME_LOCAL_OFFSET_NED: u8 = 7;
const MAV_FRAME_BODY_NED: u8 = 8;
const MAV_FRAME_BODY_OFFSET_NED: u8 = 9;

/// Why a setpoint was rejected (counted in `NodeStats::setpoints_rejected`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SetpointError {
    Frame,
    /// A triple only partly used, or acceleration given as force.
    Mask,
    NotFinite,
    Empty,
}

/// What a setpoint's position is relative to.
pub enum SetpointFrame<'a> {
    /// SET_POSITION_TARGET_LOCAL_NED: the vehicle's state (offset and body frames).
    Local(&'a VehicleState),
    /// SET_POSITION_TARGET_GLOBAL_INT: the geodetic origin and home's height (paper z).
    Global {
        origin: &'a GeoOrigin,
        home_z: f32,
        here: &'a VehicleState,
    },
}

/// Decodes the payload of a SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT (as `frame_of` says)
/// into a paper-frame setpoint. Returns the target ids too, for addressing.
pub fn decode(
    p: &[u8],
    frame_of: &SetpointFrame,
) -> Result<(u8, u8, OffboardSetpoint), SetpointError> {
    let mask = u16::from_le_bytes([p[48], p[49]]);
    let (target_system, target_component, frame) = (p[50], p[51], p[52]);
    // (offset, body, global relative altitude)
    let (offset, body, relative) = match (frame_of, frame) {
        (SetpointFrame::Local(_), MAV_FRAME_LOCAL_NED) => (false, false, false),
        (SetpointFrame::Local(_), MAV_FRAME_LOCAL_OFFSET_NED) => (true, false, false),
        (SetpointFrame::Local(_), MAV_FRAME_BODY_NED | MAV_FRAME_BODY_OFFSET_NED) => {
            (true, true, false)
        }
        (SetpointFrame::Global { .. }, 0 | 5) => (false, false, false),
        (SetpointFrame::Global { .. }, 3 | 6) => (false, false, true),
        _ => return Err(SetpointError::Frame),
    };
    let here = match frame_of {
        SetpointFrame::Local(h) | SetpointFrame::Global { here: h, .. } => *h,
    };
    // Heading frame (forward, right, down) -> NED: a rotation about down by the NED yaw.
    let (sn, cs) = crate::trig::sin_cos(frames::ned_yaw_from_paper(here.eta.z));
    let to_ned = |v: Vector3<f32>| {
        if body {
            Vector3::new(cs * v.x - sn * v.y, sn * v.x + cs * v.y, v.z)
        } else {
            v
        }
    };
    if mask & FORCE != 0 {
        return Err(SetpointError::Mask);
    }
    let triple = |bits: u16, at: usize| -> Result<Option<Vector3<f32>>, SetpointError> {
        match mask & bits {
            0 => {
                let v = Vector3::new(f32_at(p, at), f32_at(p, at + 4), f32_at(p, at + 8));
                if v.iter().all(|c| c.is_finite()) {
                    Ok(Some(frames::paper_from_ned(&to_ned(v))))
                } else {
                    Err(SetpointError::NotFinite)
                }
            }
            b if b == bits => Ok(None),
            _ => Err(SetpointError::Mask),
        }
    };
    let scalar = |bit: u16, at: usize| -> Result<Option<f32>, SetpointError> {
        if mask & bit != 0 {
            return Ok(None);
        }
        let v = f32_at(p, at);
        if v.is_finite() {
            Ok(Some(v))
        } else {
            Err(SetpointError::NotFinite)
        }
    };
    let pos = match frame_of {
        SetpointFrame::Local(_) => {
            triple(IGNORE_POS, 4)?.map(|d| if offset { here.pos + d } else { d })
        }
        SetpointFrame::Global { origin, home_z, .. } => match mask & IGNORE_POS {
            0 => {
                let (lat, lon) = (i32_at(p, 4), i32_at(p, 8));
                let alt = f32_at(p, 12);
                let ok = frames::lat_lon_valid(lat, lon) && alt.is_finite();
                if !ok {
                    return Err(SetpointError::NotFinite);
                }
                let (x, y) = origin.paper_xy_from_global(lat, lon);
                let z = if relative {
                    home_z + alt
                } else {
                    origin.paper_z_from_amsl(alt)
                };
                Some(Vector3::new(x, y, z))
            }
            b if b == IGNORE_POS => None,
            _ => return Err(SetpointError::Mask),
        },
    };
    let sp = OffboardSetpoint {
        pos,
        vel: triple(IGNORE_VEL, 16)?,
        acc: triple(IGNORE_ACC, 28)?,
        yaw: scalar(IGNORE_YAW, 40)?.map(frames::paper_yaw_from_ned),
        yaw_rate: scalar(IGNORE_YAW_RATE, 44)?.map(frames::paper_yaw_rate_from_ned),
    };
    if sp.pos.is_none() && sp.vel.is_none() && sp.acc.is_none() {
        return Err(SetpointError::Empty);
    }
    Ok((target_system, target_component, sp))
}

/// MANUAL_CONTROL scaled as PX4 reads a ground station's: x (forward), y (right), r (yaw
/// clockwise) over `[-1000, 1000]`, z (throttle) over `[0, 1000]`; INT16_MAX (the spec's
/// "invalid") is a centred stick. `None` when an axis is out of its range.
pub fn stick_input(m: &MANUAL_CONTROL_DATA) -> Option<StickInput> {
    let axis = |v: i16, centre: f32| {
        if v == i16::MAX {
            Some(centre)
        } else {
            let f = v as f32 / 1000.0;
            (f.abs() <= 1.0).then_some(f)
        }
    };
    let input = StickInput {
        pitch: axis(m.x, 0.0)?,
        roll: axis(m.y, 0.0)?,
        throttle: axis(m.z, 0.5)?,
        yaw: axis(m.r, 0.0)?,
    };
    input.is_valid().then_some(input)
}

/// The offboard setpoint input: what it remembers between frames.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct SetpointInput {
    /// When a refused setpoint was last reported (STATUSTEXT at most 1 Hz).
    last_text_us: Option<u64>,
}

impl SetpointInput {
    pub(super) const fn new() -> Self {
        SetpointInput { last_text_us: None }
    }

    /// MANUAL_CONTROL to us: the stick input for POSCTL and STABILIZED (scaled there to
    /// `limits`); an axis out of range is refused, counted with the setpoints, and reported
    /// once a second.
    pub(super) fn handle_sticks(
        &mut self,
        f: &Frame,
        out: &mut Outbox,
        flight: &mut FlightManager,
        limits: StickLimits,
    ) {
        let Some(m) = f.decode::<MANUAL_CONTROL_DATA>() else {
            return;
        };
        if m.target != out.sysid() {
            out.count_not_for_us();
            return;
        }
        let now = out.now_us;
        let accepted =
            stick_input(&m).is_some_and(|i| flight.manual_control(now, i, limits).is_ok());
        if !accepted {
            self.refused(out, "Manual control refused: ", "axis out of range");
        }
    }

    /// A refused stick input or attitude setpoint: counted with the setpoints, and reported
    /// as `what` + `why` at most once a second (a stream of them would flood the link).
    fn refused(&mut self, out: &mut Outbox, what: &str, why: &str) {
        out.stats.setpoints_rejected = out.stats.setpoints_rejected.wrapping_add(1);
        let now = out.now_us;
        let quiet = self
            .last_text_us
            .is_some_and(|t| now.saturating_sub(t) < 1_000_000);
        if !quiet {
            self.last_text_us = Some(now);
            let mut text: heapless::String<50> = heapless::String::new();
            let _ = text.push_str(what);
            let _ = text.push_str(why);
            out.status_text(MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
    }

    /// SET_ATTITUDE_TARGET to us: the quaternion (NED/FRD) and the collective thrust
    /// normalised to 0..1 of `thrust_max` [N] (so 0.5 hovers, as PX4's default
    /// MPC_THR_HOVER), the body yaw rate fed forward unless ignored; or, with
    /// ATTITUDE_IGNORE, the FRD body rates (an ignored one is 0) that the flight manager
    /// integrates. THROTTLE_IGNORE and THRUST_BODY_SET are refused. A refused one is counted
    /// with the setpoints and reported once a second.
    pub(super) fn handle_attitude(
        &mut self,
        f: &Frame,
        out: &mut Outbox,
        flight: &mut FlightManager,
        (thrust_max, tilt_max): (f32, f32),
    ) {
        let Some(m) = f.decode::<SET_ATTITUDE_TARGET_DATA>() else {
            return;
        };
        if !out.for_us(m.target_system, m.target_component) {
            return;
        }
        let now = out.now_us;
        let result = match attitude_setpoint(&m, thrust_max, tilt_max) {
            Ok(d) => flight
                .offboard_attitude(now, d, thrust_max)
                .map_err(|_| "out of range"),
            Err(why) => Err(why),
        };
        if let Err(why) = result {
            self.refused(out, "Attitude setpoint refused: ", why);
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT to us: decoded (relative to `frame_of`),
    /// then given to the flight manager.
    pub(super) fn handle(
        &mut self,
        f: &Frame,
        out: &mut Outbox,
        flight: &mut FlightManager,
        frame_of: &SetpointFrame,
    ) {
        let p = &f.payload;
        if !out.for_us(p[50], p[51]) {
            return;
        }
        let now = out.now_us;
        let result = match decode(p, frame_of) {
            Ok((_, _, sp)) => flight.offboard_setpoint(now, sp),
            Err(_) => Err(Refusal::InvalidSetpoint),
        };
        if result.is_err() {
            out.stats.setpoints_rejected = out.stats.setpoints_rejected.wrapping_add(1);
        }
    }
}

/// The attitude setpoint of a SET_ATTITUDE_TARGET (see [`SetpointInput::handle_attitude`]),
/// or why it is refused.
fn attitude_setpoint(
    m: &SET_ATTITUDE_TARGET_DATA,
    thrust_max: f32,
    tilt_max: f32,
) -> Result<AttitudeSetpoint, &'static str> {
    use AttitudeTargetTypemask as T;
    let mask = m.type_mask;
    if mask.intersects(
        T::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE | T::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET,
    ) {
        return Err("no collective thrust");
    }
    if !m.thrust.is_finite() || !(0.0..=1.0).contains(&m.thrust) {
        return Err("thrust not in 0..1");
    }
    let thrust = m.thrust * thrust_max;
    // An ignored rate is zero.
    let rate = |bit: T, v: f32| if mask.contains(bit) { 0.0 } else { v };
    let frd = Vector3::new(
        rate(
            T::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            m.body_roll_rate,
        ),
        rate(
            T::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
            m.body_pitch_rate,
        ),
        rate(
            T::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            m.body_yaw_rate,
        ),
    );
    if mask.contains(T::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        return Ok(AttitudeSetpoint::Rates {
            omega: frames::flu_from_frd(&frd),
            thrust,
            tilt_max,
        });
    }
    let q = m.q;
    let norm2: f32 = q.iter().map(|c| c * c).sum();
    if !norm2.is_finite() || !(0.81..=1.21).contains(&norm2) {
        return Err("quaternion not unit");
    }
    let eta = frames::paper_eta_from_ned_quat(&q);
    Ok(AttitudeSetpoint::Angles(AttitudeDemand {
        phi: eta.x,
        theta: eta.y,
        psi: eta.z,
        psi_rate: frames::paper_yaw_rate_from_ned(frd.z),
        thrust,
    }))
}
