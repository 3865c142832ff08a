//! The go-to commands (PX4 flavour): DO_REPOSITION, DO_ORBIT, DO_CHANGE_ALTITUDE,
//! DO_CHANGE_SPEED, and DO_FLIGHTTERMINATION. `docs/mavlink-wire.md` section "Go to" lists how each field is read.

use super::commands::{optional, required, CmdResult, CommandAt};
use super::Node;
use crate::frames;
use nalgebra::Vector3;
use smh_dialect::smh::MavSeverity;

/// MAV_FRAME values a go-to's position may come in.
mod frame {
    pub const GLOBAL: u8 = 0;
    pub const LOCAL_NED: u8 = 1;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
}

/// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: switch to Hold and fly there.
const CHANGE_MODE: u32 = 1;

/// Whether altitudes in `f` are relative to home (else AMSL); `None`: not a global frame.
fn relative_alt(f: u8) -> Option<bool> {
    match f {
        frame::GLOBAL | frame::GLOBAL_INT => Some(false),
        frame::GLOBAL_RELATIVE_ALT | frame::GLOBAL_RELATIVE_ALT_INT => Some(true),
        _ => None,
    }
}

/// A command's point: horizontal (paper x, y) and height (paper z), each `None` when unset.
struct GlobalPoint {
    xy: Option<(f32, f32)>,
    z: Option<f32>,
}

impl<const Q: usize> Node<Q> {
    /// The point of a go-to or orbit command: COMMAND_INT x/y latitude/longitude [1e-7 deg]
    /// (INT32_MAX, or 0/0 as QGroundControl sends for "here": unset) and z AMSL or relative as
    /// its frame says (always AMSL with `amsl`); COMMAND_LONG p5/p6 in degrees (NaN: unset),
    /// p7 AMSL. `Ok(None)`: denied with a STATUSTEXT naming `what`.
    fn global_point(
        &mut self,
        p: &[f32; 7],
        at: &CommandAt,
        what: &str,
        amsl: bool,
    ) -> Result<Option<GlobalPoint>, CmdResult> {
        let z = optional(p[6])?;
        let (latlon, relative) = match at {
            CommandAt::Int { frame, x, y } => {
                let Some(relative) = relative_alt(*frame) else {
                    self.deny_what(what, "frame unsupported");
                    return Ok(None);
                };
                let unset = (*x == i32::MAX || *y == i32::MAX) || (*x == 0 && *y == 0);
                ((!unset).then_some((*x, *y)), relative)
            }
            CommandAt::Long => {
                let (lat, lon) = (optional(p[4])?, optional(p[5])?);
                let latlon = match (lat, lon) {
                    (Some(lat), Some(lon)) if lat.abs() <= 90.0 && lon.abs() <= 180.0 => {
                        Some(((lat * 1e7) as i32, (lon * 1e7) as i32))
                    }
                    (None, None) => None,
                    _ => {
                        self.deny_what(what, "position invalid");
                        return Ok(None);
                    }
                };
                (latlon, false)
            }
        };
        if let Some((lat, lon)) = latlon {
            if !frames::lat_lon_valid(lat, lon) {
                self.deny_what(what, "position invalid");
                return Ok(None);
            }
        }
        let xy = latlon.map(|(lat, lon)| self.origin.paper_xy_from_global(lat, lon));
        let z = z.map(|z| {
            if relative && !amsl {
                self.flight.home().z + z
            } else {
                self.origin.paper_z_from_amsl(z)
            }
        });
        Ok(Some(GlobalPoint { xy, z }))
    }

    /// "Denied: {what} {why}" as a STATUSTEXT.
    fn deny_what(&mut self, what: &str, why: &str) {
        let mut text: heapless::String<50> = heapless::String::new();
        let _ = text.push_str("Denied: ");
        let _ = text.push_str(what);
        let _ = text.push(' ');
        let _ = text.push_str(why);
        self.status_text(MavSeverity::MAV_SEVERITY_WARNING, &text);
    }

    fn deny(&mut self, text: &str) -> Result<(), CmdResult> {
        self.status_text(MavSeverity::MAV_SEVERITY_WARNING, text);
        Err(CmdResult::Denied)
    }

    /// DO_REPOSITION: p1 ground speed [m/s] (-1/NaN: default), p2 flags (bit 0: switch to
    /// Hold), p4 yaw [rad, NED; NaN: keep] (radians as PX4 and MAVSDK, not the degrees of
    /// common.xml), x/y latitude/longitude (unset: stay), z altitude (NaN: keep) AMSL or
    /// relative as the frame says. COMMAND_LONG: p5/p6 in degrees, p7 AMSL.
    pub(super) fn reposition(&mut self, p: &[f32; 7], at: &CommandAt) -> Result<(), CmdResult> {
        if p.iter().any(|v| v.is_infinite()) {
            return self.deny("Denied: reposition field infinite");
        }
        let speed = optional(p[0])?.filter(|v| *v != -1.0);
        let flags = optional(p[1])?.unwrap_or(0.0);
        let yaw = optional(p[3])?;
        if !(0.0..=255.0).contains(&flags) {
            return self.deny("Denied: reposition flags invalid");
        }
        let Some(target) = self.global_point(p, at, "reposition", false)? else {
            return Err(CmdResult::Denied);
        };
        let here = self.flight.reference().pos;
        let x = target.xy.map_or(here.x, |xy| xy.0);
        let y = target.xy.map_or(here.y, |xy| xy.1);
        let z = target.z.unwrap_or(here.z);
        if (flags as u32) & CHANGE_MODE == 0
            && self.flight.mode() != crate::flight::FlightMode::Hold
        {
            // PX4 accepts it and flies it only once in Hold; asking for Hold is explicit here.
            return self.deny("Denied: reposition outside Hold needs flag 1");
        }
        let yaw = yaw.map(frames::paper_yaw_from_ned);
        let r = self.flight.reposition(Vector3::new(x, y, z), yaw, speed);
        self.flight_result(r)
    }

    /// DO_ORBIT: p1 radius [m] (positive clockwise, negative counter-clockwise; NaN: the
    /// orbit's, else 10 m clockwise), p2 tangential speed [m/s] (NaN: the orbit's, else 1 m/s;
    /// negative reverses), p3 ORBIT_YAW_BEHAVIOUR (NaN: 0, front to the centre; 4, RC
    /// controlled, is flown as 2: no sticks), p4 turns (NaN or 0: until another mode), the
    /// centre as DO_REPOSITION's point (unset: the orbit's, else where the vehicle is), z
    /// AMSL in every frame (NaN: the orbit's, else the current height). PX4 reads z as AMSL
    /// whatever the frame, and MAVSDK's `do_orbit` sends its AMSL altitude in frame 3
    /// (GLOBAL_RELATIVE_ALT, the default of its COMMAND_INT).
    pub(super) fn do_orbit(&mut self, p: &[f32; 7], at: &CommandAt) -> Result<(), CmdResult> {
        use crate::flight::{OrbitRequest, OrbitYaw};
        if p.iter().any(|v| v.is_infinite()) {
            return self.deny("Denied: orbit field infinite");
        }
        let current = self.flight.orbit_status().map(|(o, _)| o);
        let radius = optional(p[0])?;
        let speed = optional(p[1])?;
        let y = optional(p[2])?.unwrap_or(0.0);
        let yaw = if y == 0.0 {
            OrbitYaw::FaceCentre
        } else if y == 1.0 {
            OrbitYaw::InitialHeading
        } else if y == 2.0 || y == 4.0 {
            OrbitYaw::Uncontrolled
        } else if y == 3.0 {
            OrbitYaw::Tangent
        } else {
            return self.deny("Denied: orbit yaw behaviour invalid");
        };
        let turns = optional(p[3])?.unwrap_or(0.0);
        let Some(point) = self.global_point(p, at, "orbit", true)? else {
            return Err(CmdResult::Denied);
        };
        let here = self.flight.reference().pos;
        let (r, cw) = match (radius, current) {
            (Some(r), _) => (r.abs(), r > 0.0),
            (None, Some(o)) => (o.radius, o.clockwise),
            (None, None) => (10.0, true),
        };
        let (v, reverse) = match (speed, current) {
            (Some(v), _) => (v.abs(), v < 0.0),
            (None, Some(o)) => (o.speed, false),
            (None, None) => (1.0, false),
        };
        let centre = match (point.xy, current) {
            (Some((x, y)), _) => nalgebra::Vector2::new(x, y),
            (None, Some(o)) => o.centre,
            (None, None) => here.xy(),
        };
        let z = match (point.z, current) {
            (Some(z), _) => z,
            (None, Some(o)) => o.z,
            (None, None) => here.z,
        };
        let req = OrbitRequest {
            centre,
            z,
            radius: r,
            clockwise: cw != reverse,
            speed: v,
            yaw,
            turns,
        };
        let r = self.flight.orbit(req);
        self.flight_result(r)
    }

    /// FOLLOW_TARGET (MAVSDK `follow_me.set_target_location`): latitude/longitude, altitude
    /// AMSL and the NED velocity when it is finite, as PX4 reads it (MAVSDK sends a velocity
    /// with est_capabilities 1, "position only"; NaN velocity: zero). A non-finite or absurd
    /// target is refused and counted with the setpoints.
    pub(super) fn handle_follow_target(&mut self, f: &crate::link::Frame) {
        use smh_dialect::smh::FOLLOW_TARGET_DATA;
        let Some(m) = f.decode::<FOLLOW_TARGET_DATA>() else {
            return;
        };
        let r = if frames::lat_lon_valid(m.lat, m.lon) {
            let (x, y) = self.origin.paper_xy_from_global(m.lat, m.lon);
            let vel = Vector3::from(m.vel);
            let vel = if vel.iter().all(|c| c.is_nan()) {
                Vector3::zeros()
            } else {
                frames::paper_from_ned(&vel)
            };
            let target = crate::flight::FollowTarget {
                pos: Vector3::new(x, y, self.origin.paper_z_from_amsl(m.alt)),
                vel,
            };
            self.flight.follow_target(self.now_us, target)
        } else {
            Err(crate::flight::Refusal::InvalidSetpoint)
        };
        if r.is_err() {
            self.out.stats.setpoints_rejected = self.out.stats.setpoints_rejected.wrapping_add(1);
        }
    }

    /// DO_CHANGE_ALTITUDE: p1 altitude [m], p2 its frame (global AMSL, relative to home, or
    /// LOCAL_NED down; NaN: AMSL).
    pub(super) fn change_altitude(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if !p[0].is_finite() || p[1].is_infinite() {
            return self.deny("Denied: altitude not finite");
        }
        let alt = required(p[0])?;
        let f = optional(p[1])?.unwrap_or(0.0);
        let z = if f == frame::LOCAL_NED as f32 {
            frames::paper_from_ned(&Vector3::new(0.0, 0.0, alt)).z
        } else if f == frame::GLOBAL as f32 || f == frame::GLOBAL_INT as f32 {
            self.origin.paper_z_from_amsl(alt)
        } else if f == frame::GLOBAL_RELATIVE_ALT as f32
            || f == frame::GLOBAL_RELATIVE_ALT_INT as f32
        {
            self.flight.home().z + alt
        } else {
            return self.deny("Denied: altitude frame unsupported");
        };
        let r = self.flight.change_altitude(z);
        self.flight_result(r)
    }

    /// DO_CHANGE_SPEED: p1 speed type (0 airspeed, 1 ground speed: both the horizontal speed;
    /// 2 climb and 3 descent are not supported), p2 speed [m/s] (-1: no change, -2 or 0 the
    /// default), p3 throttle (not used).
    pub(super) fn change_speed(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if !p[1].is_finite() || p[0].is_infinite() {
            return self.deny("Denied: speed not finite");
        }
        let kind = optional(p[0])?.unwrap_or(1.0);
        let speed = required(p[1])?;
        if kind != 0.0 && kind != 1.0 {
            return self.deny("Denied: only horizontal speed changes");
        }
        let r = if speed == -1.0 {
            return Ok(());
        } else if speed == -2.0 || speed == 0.0 {
            self.flight.change_speed(None)
        } else {
            self.flight.change_speed(Some(speed))
        };
        self.flight_result(r)
    }

    /// DO_FLIGHTTERMINATION: p1 > 0.5 stops the motors at once, in the air too (the SMH has no
    /// parachute; PX4 SITL does the same). p1 <= 0.5 is accepted and does nothing.
    pub(super) fn flight_termination(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if required(p[0])? <= 0.5 {
            return Ok(());
        }
        self.status_text(MavSeverity::MAV_SEVERITY_CRITICAL, "Flight termination");
        let r = self.flight.disarm(self.now_us, true);
        self.flight_result(r)
    }
}
