//! SET_POSITION_TARGET_LOCAL_NED -> an offboard setpoint in the paper frame.
//!
//! Read from the raw payload so that an unknown frame or mask value is refused by us, counted,
//! and never half-decoded. A setpoint is validated whole before the flight manager sees it.

use super::{f32_at, Node};
use crate::flight::OffboardSetpoint;
use crate::frames;
use crate::link::Frame;
use nalgebra::Vector3;

/// type_mask bits (1 = ignore the field).
const IGNORE_POS: u16 = 0b111;
const IGNORE_VEL: u16 = 0b111 << 3;
const IGNORE_ACC: u16 = 0b111 << 6;
const FORCE: u16 = 1 << 9;
const IGNORE_YAW: u16 = 1 << 10;
const IGNORE_YAW_RATE: u16 = 1 << 11;
const MAV_FRAME_LOCAL_NED: u8 = 1;

/// Why a setpoint was rejected (counted in `NodeStats::setpoints_rejected`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SetpointError {
    Frame,
    /// A triple only partly used, or acceleration given as force.
    Mask,
    NotFinite,
    Empty,
}

/// Decodes the payload of a SET_POSITION_TARGET_LOCAL_NED into a paper-frame setpoint.
/// Returns the target ids too, for addressing.
pub fn decode(p: &[u8]) -> Result<(u8, u8, OffboardSetpoint), SetpointError> {
    let mask = u16::from_le_bytes([p[48], p[49]]);
    let (target_system, target_component, frame) = (p[50], p[51], p[52]);
    if frame != MAV_FRAME_LOCAL_NED {
        return Err(SetpointError::Frame);
    }
    if mask & FORCE != 0 {
        return Err(SetpointError::Mask);
    }
    let triple = |bits: u16, at: usize| -> Result<Option<Vector3<f32>>, SetpointError> {
        match mask & bits {
            0 => {
                let v = Vector3::new(f32_at(p, at), f32_at(p, at + 4), f32_at(p, at + 8));
                if v.iter().all(|c| c.is_finite()) {
                    Ok(Some(frames::paper_from_ned(&v)))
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
    let sp = OffboardSetpoint {
        pos: triple(IGNORE_POS, 4)?,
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

impl<const Q: usize> Node<Q> {
    pub(super) fn handle_setpoint_frame(&mut self, f: &Frame) {
        let p = &f.payload;
        if !self.for_us(p[50], p[51]) {
            return;
        }
        let result = match decode(p) {
            Ok((_, _, sp)) => self.flight.offboard_setpoint(self.now_us, sp),
            Err(_) => Err(crate::flight::Refusal::InvalidSetpoint),
        };
        if let Err(e) = result {
            self.stats.setpoints_rejected = self.stats.setpoints_rejected.wrapping_add(1);
            // A stream of refused setpoints says so once a second, not at the stream's rate.
            let quiet = self
                .last_refusal_text_us
                .is_some_and(|t| self.now_us.saturating_sub(t) < 1_000_000);
            if e == crate::flight::Refusal::OutsideFence && !quiet {
                self.last_refusal_text_us = Some(self.now_us);
                self.status_text(
                    smh_dialect::smh::MavSeverity::MAV_SEVERITY_WARNING,
                    "Setpoint refused: outside the geofence",
                );
            }
        }
    }
}
