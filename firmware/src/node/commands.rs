//! COMMAND_LONG / COMMAND_INT: every command addressed to us is acked exactly once per
//! reception, within the call that received it. Handling is idempotent (a retry of an
//! accepted command is accepted again).

use super::constants::FORCE_MAGIC;
use super::failure::{Failures, InjectError, Injection};
use super::payload::{f32_at, i32_at};
use super::telemetry::{Override, Stream};
use super::Node;
use crate::flight::{BuiltIn, FlightMode, Refusal};
use crate::frames;
use crate::link::{Frame, Priority};
use crate::params::is_whole;
use nalgebra::Vector3;
use smh_dialect::smh::{
    MavSeverity, AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA, HOME_POSITION_DATA,
    MESSAGE_INTERVAL_DATA,
};
use smh_dialect::MessageData;

/// MAV_RESULT values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum CmdResult {
    Accepted = 0,
    TemporarilyRejected = 1,
    Denied = 2,
    Unsupported = 3,
    Failed = 4,
}

/// MAV_CMD ids the node handles.
pub mod cmd {
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const DO_SET_MODE: u16 = 176;
    pub const GET_HOME_POSITION: u16 = 410;
    pub const COMPONENT_ARM_DISARM: u16 = 400;
    pub const GET_MESSAGE_INTERVAL: u16 = 510;
    pub const SET_MESSAGE_INTERVAL: u16 = 511;
    pub const REQUEST_MESSAGE: u16 = 512;
    pub const REQUEST_AUTOPILOT_CAPABILITIES: u16 = 520;
    pub const SMH_FLY_TRAJECTORY: u16 = smh_dialect::MAV_CMD_SMH_FLY_TRAJECTORY_ID;
    pub const DO_SET_MISSION_CURRENT: u16 = 224;
    pub const MISSION_START: u16 = 300;
    pub const REQUEST_PROTOCOL_VERSION: u16 = 519;
    pub const DO_CHANGE_SPEED: u16 = 178;
    pub const DO_FLIGHTTERMINATION: u16 = 185;
    pub const DO_CHANGE_ALTITUDE: u16 = 186;
    pub const DO_REPOSITION: u16 = 192;
    pub const DO_ORBIT: u16 = 34;
    pub const INJECT_FAILURE: u16 = super::super::failure::INJECT_FAILURE;
    pub const PREFLIGHT_REBOOT_SHUTDOWN: u16 = 246;
}

/// Message ids of REQUEST_MESSAGE answers beyond the streams.
const PROTOCOL_VERSION_ID: f32 = 300.0;
const COMPONENT_INFORMATION_ID: f32 = 395.0;
const COMPONENT_METADATA_ID: f32 = 397.0;

/// A command's parameters as read from the raw payload (so that ids and frames the dialect's
/// enums do not know still reach us). COMMAND_INT's x, y arrive as integers and z as a float.
struct Params([f32; 7]);

/// How a command's position came: COMMAND_LONG (p5, p6 floats) or COMMAND_INT (its frame and
/// the integers x, y, kept whole: 1e-7 degree in an f32 would lose up to 0.4 m).
pub(super) enum CommandAt {
    Long,
    Int { frame: u8, x: i32, y: i32 },
}

/// A required parameter: finite, or the command is DENIED.
pub(super) fn required(v: f32) -> Result<f32, CmdResult> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(CmdResult::Denied)
    }
}

/// An optional parameter: NaN means "not set" (MAVSDK sends NaN for unused params); an
/// infinity is refused.
pub(super) fn optional(v: f32) -> Result<Option<f32>, CmdResult> {
    if v.is_nan() {
        Ok(None)
    } else if v.is_finite() {
        Ok(Some(v))
    } else {
        Err(CmdResult::Denied)
    }
}

impl<const Q: usize> Node<Q> {
    pub(super) fn handle_command_frame(&mut self, f: &Frame) {
        let p = &f.payload;
        let target_system = p[30];
        let target_component = p[31];
        if !self.outbox().for_us(target_system, target_component) {
            return;
        }
        let Some(id) = f.command_id() else {
            return;
        };
        let at = if f.msg_id == COMMAND_INT_DATA::ID {
            CommandAt::Int {
                frame: p[32],
                x: i32_at(p, 16),
                y: i32_at(p, 20),
            }
        } else {
            CommandAt::Long
        };
        let params = if f.msg_id == COMMAND_INT_DATA::ID {
            // x, y: local positions in 1e-4 m for local frames (we support LOCAL_NED only).
            let frame = p[32];
            let xy_scale = if frame == 1 { 1e-4 } else { f32::NAN };
            Params([
                f32_at(p, 0),
                f32_at(p, 4),
                f32_at(p, 8),
                f32_at(p, 12),
                i32_at(p, 16) as f32 * xy_scale,
                i32_at(p, 20) as f32 * xy_scale,
                f32_at(p, 24),
            ])
        } else {
            Params(core::array::from_fn(|i| f32_at(p, 4 * i)))
        };
        self.out.stats.commands = self.out.stats.commands.wrapping_add(1);
        let result = match self.run_command(id, &params.0, &at) {
            Ok(()) => CmdResult::Accepted,
            Err(r) => r,
        };
        self.send_ack(id, result, f.sysid, f.compid);
        // What a client sees in the next HEARTBEAT must reflect an accepted command.
        self.scheduler.expedite(Stream::Heartbeat, self.now_us);
    }

    fn send_ack(&mut self, command: u16, result: CmdResult, to_system: u8, to_component: u8) {
        // command u16, result u8, progress u8, result_param2 i32, target_system, target_component
        let mut payload = [0u8; 10];
        payload[..2].copy_from_slice(&command.to_le_bytes());
        payload[2] = result as u8;
        payload[8] = to_system;
        payload[9] = to_component;
        self.push_raw(
            Priority::Critical,
            COMMAND_ACK_DATA::ID,
            COMMAND_ACK_DATA::EXTRA_CRC,
            &payload,
        );
    }

    pub(super) fn flight_result(&mut self, r: Result<(), Refusal>) -> Result<(), CmdResult> {
        r.map_err(|e| {
            self.status_text(MavSeverity::MAV_SEVERITY_WARNING, e.text());
            // PX4 answers DENIED to refused arming, disarming and mode changes; only what a
            // retry in a moment may fix is TEMPORARILY_REJECTED. MAVSDK maps both to "denied".
            match e {
                Refusal::NoOffboardSignal | Refusal::NoStickInput | Refusal::Moving => {
                    CmdResult::TemporarilyRejected
                }
                _ => CmdResult::Denied,
            }
        })
    }

    fn run_command(&mut self, id: u16, p: &[f32; 7], at: &CommandAt) -> Result<(), CmdResult> {
        let now = self.now_us;
        self.sync_mission();
        match id {
            cmd::COMPONENT_ARM_DISARM => self.arm_disarm(p),
            cmd::DO_SET_MODE => self.do_set_mode(p[0], p[1], p[2]),
            cmd::NAV_TAKEOFF => {
                // PX4: climbs to MIS_TAKEOFF_ALT; a finite p7 (AMSL altitude) is not used here.
                let r = self.flight.takeoff(now);
                self.flight_result(r)
            }
            cmd::NAV_LAND => {
                let r = self.flight.land(now);
                self.flight_result(r)
            }
            cmd::NAV_RETURN_TO_LAUNCH => {
                let r = self.flight.set_mode(now, FlightMode::Rtl);
                self.flight_result(r)
            }
            cmd::SET_MESSAGE_INTERVAL => self.set_message_interval(p),
            cmd::GET_MESSAGE_INTERVAL => self.get_message_interval(p),
            cmd::REQUEST_MESSAGE => self.send_requested(required(p[0])?),
            cmd::REQUEST_AUTOPILOT_CAPABILITIES => {
                let m = self.autopilot_version();
                self.push(&m);
                Ok(())
            }
            cmd::GET_HOME_POSITION => {
                let m = self.home_position();
                self.push(&m);
                Ok(())
            }
            cmd::SMH_FLY_TRAJECTORY => self.fly_trajectory(p),
            cmd::MISSION_START => self.mission_start(p),
            cmd::DO_SET_MISSION_CURRENT => self.set_mission_current(p),
            cmd::REQUEST_PROTOCOL_VERSION => {
                self.send_protocol_version();
                Ok(())
            }
            cmd::DO_REPOSITION => self.reposition(p, at),
            cmd::DO_ORBIT => self.do_orbit(p, at),
            cmd::DO_CHANGE_ALTITUDE => self.change_altitude(p),
            cmd::DO_CHANGE_SPEED => self.change_speed(p),
            cmd::DO_FLIGHTTERMINATION => self.flight_termination(p),
            cmd::INJECT_FAILURE => self.inject_failure_command(p),
            cmd::PREFLIGHT_REBOOT_SHUTDOWN => self.reboot_command(p),
            _ => Err(CmdResult::Unsupported),
        }
    }

    /// INJECT_FAILURE: p1 = FAILURE_UNIT, p2 = FAILURE_TYPE, p3 = instance (0 all). DENIED while
    /// `SYS_FAILURE_EN` is 0 (PX4); UNSUPPORTED for what [`super::failure`] does not build, and
    /// for a sensor failure while the vehicle flies on a given state rather than its sensors.
    fn inject_failure_command(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if !self.settings.failure_injection {
            self.status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Failure injection disabled (SYS_FAILURE_EN)",
            );
            return Err(CmdResult::Denied);
        }
        let inj = Injection::parse(p[0], p[1], p[2]).map_err(|e| match e {
            InjectError::Unsupported => CmdResult::Unsupported,
            InjectError::BadInstance => CmdResult::Denied,
        })?;
        if inj.unit.is_sensor() && !self.sensors.flies_estimated() {
            self.status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Sensor failure: vehicle flies on a given state",
            );
            return Err(CmdResult::Unsupported);
        }
        self.inject_failure(&inj);
        Ok(())
    }

    /// Injects a failure, whatever `SYS_FAILURE_EN` says (the simulator's `--fault`, tests),
    /// with a STATUSTEXT naming it as PX4's "Failure injected" does.
    pub fn inject_failure(&mut self, inj: &Injection) {
        self.failures.apply(inj);
        let text = if inj.kind.is_some() {
            "Failure injected"
        } else {
            "Failure injection ended"
        };
        self.status_text(MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    /// PREFLIGHT_REBOOT_SHUTDOWN: p1 = 1 reboots the autopilot (0: nothing for it), as PX4:
    /// refused while armed, and UNSUPPORTED unless the host can reboot ([`Node::enable_reboot`])
    /// and for shutdown (2) and the bootloader (3). The host takes the request after the tick.
    fn reboot_command(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if !self.reboot.supported {
            return Err(CmdResult::Unsupported);
        }
        let what = required(p[0])?;
        if what == 0.0 {
            Ok(())
        } else if what != 1.0 {
            Err(CmdResult::Unsupported)
        } else if self.flight.armed() {
            self.status_text(MavSeverity::MAV_SEVERITY_WARNING, "Reboot denied: armed");
            Err(CmdResult::Denied)
        } else {
            self.reboot.requested = true;
            self.status_text(MavSeverity::MAV_SEVERITY_INFO, "Rebooting");
            Ok(())
        }
    }

    /// Says the host can reboot the node (rebuild it, its records loaded again): a
    /// PREFLIGHT_REBOOT_SHUTDOWN then is accepted and [`Node::take_reboot_request`] returns it.
    pub fn enable_reboot(&mut self) {
        self.reboot.supported = true;
    }

    /// An accepted reboot request, once.
    pub fn take_reboot_request(&mut self) -> bool {
        core::mem::take(&mut self.reboot.requested)
    }

    /// The injected failures.
    pub fn failures(&self) -> &Failures {
        &self.failures
    }

    /// COMPONENT_ARM_DISARM: p1 = 1 arm, 0 disarm; p2 = [`FORCE_MAGIC`] forces it.
    fn arm_disarm(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        let (now, state) = (self.now_us, self.last.state);
        let arm = required(p[0])?;
        let force = p[1] == FORCE_MAGIC;
        let r = if arm == 1.0 {
            self.flight.arm(now, &state, force)
        } else if arm == 0.0 {
            self.flight.disarm(now, force)
        } else {
            return Err(CmdResult::Denied);
        };
        self.flight_result(r)
    }

    /// SET_MESSAGE_INTERVAL: p1 = message id, p2 = interval [us] (-1 off, 0 the default).
    fn set_message_interval(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        let msg_id = required(p[0])?;
        let interval = required(p[1])?;
        let stream = stream_of(msg_id).ok_or(CmdResult::Unsupported)?;
        let o = if interval == -1.0 {
            Override::Off
        } else if interval == 0.0 {
            Override::Default
        } else if interval > 0.0 && interval < 100e6 {
            Override::Interval(interval as u64)
        } else {
            return Err(CmdResult::Denied);
        };
        if self.scheduler.set(stream, o, self.now_us) {
            Ok(())
        } else {
            Err(CmdResult::Denied)
        }
    }

    /// GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL with the interval in force (-1: off).
    fn get_message_interval(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        let msg_id = required(p[0])?;
        let stream = stream_of(msg_id).ok_or(CmdResult::Unsupported)?;
        let interval_us = match self.scheduler.interval_us(stream, &self.settings.telemetry) {
            Some(i) => i.min(i32::MAX as u64) as i32,
            None => -1,
        };
        let m = MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id: stream.msg_id() as u16,
        };
        self.push(&m);
        Ok(())
    }

    /// MISSION_START: p1 = first item (NaN / -1: the current one); p2 (last item) is not used.
    fn mission_start(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        if self.missions.plans().mission.is_empty() {
            // Refused with its reason ("no valid mission") before p1 is looked at.
            return self.start_mission();
        }
        if let Some(first) = optional(p[0])?.filter(|f| *f >= 0.0) {
            if !is_whole(first) || !self.flight.set_mission_current(first as u16, false) {
                self.status_text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "Denied: mission item out of range",
                );
                return Err(CmdResult::Denied);
            }
        }
        self.start_mission()?;
        if !self.flight.armed() {
            // PX4 switches to AUTO.MISSION and arms.
            let (now, state) = (self.now_us, self.last.state);
            let r = self.flight.arm(now, &state, false);
            self.flight_result(r)?;
        }
        Ok(())
    }

    /// DO_SET_MISSION_CURRENT: p1 = seq (-1 or NaN keeps it), p2 = 1 resets the DO_JUMP
    /// counters. The mode does not change.
    fn set_mission_current(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        let seq = optional(p[0])?.unwrap_or(-1.0);
        let reset = optional(p[1])?.is_some_and(|r| r == 1.0);
        let seq = if seq == -1.0 {
            self.flight.mission().current() as f32
        } else {
            seq
        };
        if !is_whole(seq) || seq < 0.0 || seq > u16::MAX as f32 {
            return Err(CmdResult::Failed);
        }
        if !self.flight.set_mission_current(seq as u16, reset) {
            return Err(CmdResult::Failed);
        }
        self.send_mission_current();
        Ok(())
    }

    /// DO_SET_MODE (and legacy SET_MODE): p1 = base mode flags (must hold
    /// CUSTOM_MODE_ENABLED; the SAFETY_ARMED bit is ignored, it is no arm request),
    /// p2 = PX4 main mode, p3 = sub mode.
    pub(super) fn do_set_mode(&mut self, base: f32, main: f32, sub: f32) -> Result<(), CmdResult> {
        let base = required(base)?;
        let main = required(main)?;
        let sub = optional(sub)?.unwrap_or(0.0);
        if !(0.0..=255.0).contains(&base) || (base as u32) & 1 == 0 {
            return Err(CmdResult::Denied);
        }
        if !is_whole(main) || !is_whole(sub) {
            return Err(CmdResult::Denied);
        }
        // ALTCTL, ACRO and the other modes not in the table are not flown here.
        let mode = super::modes::mode_from_px4(main as u32, sub as u32).ok_or(CmdResult::Denied)?;
        if mode == FlightMode::Mission {
            return self.start_mission();
        }
        let r = self.flight.set_mode(self.now_us, mode);
        self.flight_result(r)
    }

    /// Tells the flight manager which mission is in force (before a mission command).
    pub(super) fn sync_mission(&mut self) {
        let input = Self::mission_input(&self.missions, self.origin);
        self.flight.sync_mission(&input);
    }

    /// AUTO.MISSION with the mission in force (refusals explained in a STATUSTEXT).
    fn start_mission(&mut self) -> Result<(), CmdResult> {
        let input = Self::mission_input(&self.missions, self.origin);
        let r = self.flight.start_mission(self.now_us, &input);
        self.flight_result(r)
    }

    /// PROTOCOL_VERSION: MAVLink 2 (QGroundControl drops to MAVLink 1 without it; the
    /// message is deprecated in common.xml, QGC still asks for it).
    #[allow(deprecated)]
    fn send_protocol_version(&mut self) {
        let m = smh_dialect::smh::PROTOCOL_VERSION_DATA {
            version: 200,
            min_version: 100,
            max_version: 200,
            ..Default::default()
        };
        self.push_with(Priority::High, &m);
    }

    fn send_requested(&mut self, msg_id: f32) -> Result<(), CmdResult> {
        if msg_id == AUTOPILOT_VERSION_DATA::ID as f32 {
            let m = self.autopilot_version();
            self.push(&m);
        } else if msg_id == HOME_POSITION_DATA::ID as f32 {
            let m = self.home_position();
            self.push(&m);
        } else if msg_id == PROTOCOL_VERSION_ID {
            self.send_protocol_version();
        } else if msg_id == COMPONENT_INFORMATION_ID || msg_id == COMPONENT_METADATA_ID {
            // No component metadata: QGroundControl falls back to its built-in PX4 metadata.
            return Err(CmdResult::Unsupported);
        } else if let Some(s) = stream_of(msg_id) {
            self.send_stream(s, Priority::High);
        } else {
            return Err(CmdResult::Denied);
        }
        Ok(())
    }

    /// MAV_CMD_SMH_FLY_TRAJECTORY: p1 = 1 helix (scenario B's curve from the current hover),
    /// 2 rest-to-rest to (p5, p6, p7) LOCAL_NED over p2 seconds (NaN/0: 10 s), p4 = yaw
    /// (NED, NaN keeps the current one).
    fn fly_trajectory(&mut self, p: &[f32; 7]) -> Result<(), CmdResult> {
        let kind = required(p[0])?;
        let built_in = if kind == 1.0 {
            BuiltIn::Helix
        } else if kind == 2.0 {
            let duration_s = optional(p[1])?.filter(|d| *d != 0.0).unwrap_or(10.0);
            if !(0.5..=3600.0).contains(&duration_s) {
                return Err(CmdResult::Denied);
            }
            let target_ned = Vector3::new(required(p[4])?, required(p[5])?, required(p[6])?);
            let yaw = optional(p[3])?.map(frames::paper_yaw_from_ned);
            BuiltIn::RestToRest {
                target: frames::paper_from_ned(&target_ned),
                duration_us: (duration_s * 1e6) as u64,
                yaw,
            }
        } else {
            return Err(CmdResult::Denied);
        };
        let (now, state) = (self.now_us, self.last.state);
        let r = self.flight.fly_trajectory(now, &state, built_in);
        self.flight_result(r)
    }
}

fn stream_of(msg_id: f32) -> Option<Stream> {
    if !(0.0..=16_777_215.0).contains(&msg_id) || !is_whole(msg_id) {
        return None;
    }
    Stream::from_msg_id(msg_id as u32)
}
