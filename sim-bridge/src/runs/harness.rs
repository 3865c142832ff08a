//! The scripted ground station and flight that the HIL tests, the mission report and the
//! HIL-against-SITL comparison drive over any [`Vehicle`] (in process or on a board): MAVLink
//! frames out, the replies decoded, the plant in lockstep through [`ClosedLoop`].

use crate::gcs_frames;
use crate::simulated::closed_loop::{ClosedLoop, LoopConfig};
use crate::simulated::plant::{PlantKind, TrueState};
use crate::simulated::sensors::SensorProfile;
use crate::vehicle::Vehicle;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::{MavlinkReader, MavlinkVersion};
use smh_firmware::frames;
use smh_firmware::node::{ActuatorOutput, FORCE_MAGIC};
use std::time::Instant;

/// What [`fly_helix`] measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct HelixFlight {
    /// RMSE of the position against the firmware's own reference (POSITION_TARGET_LOCAL_NED
    /// at 100 Hz), per paper axis, over the measured segment [m].
    pub rmse: [f64; 3],
    pub max_error_m: f64,
    /// Simulated time at which the helix was accepted [s].
    pub helix_start_s: f64,
    /// Length of the measured segment [s].
    pub segment_s: f64,
    pub ticks: u64,
    pub wall_seconds: f64,
    /// Final position (paper frame) [m].
    pub final_position: [f64; 3],
}

/// The flight: on the ground at the origin with scenario B's yaw, it asks for the reference
/// at 100 Hz, arms, takes off, waits for the hover to settle, starts the built-in helix
/// (MAV_CMD_SMH_FLY_TRAJECTORY) and measures `segment_s` seconds of it. All through MAVLink,
/// ticks in lockstep on the paper plant with ground contact.
pub fn fly_helix(vehicle: &mut dyn Vehicle, segment_s: f64) -> Result<HelixFlight, String> {
    fly_helix_with(vehicle, segment_s, None)
}

/// Where [`fly_helix`] is.
#[derive(PartialEq, Debug)]
enum HelixPhase {
    Interval,
    Arm,
    Takeoff,
    Climbing,
    Settling(u64),
    Helix,
    Measuring(u64),
}

impl HelixPhase {
    /// The command the phase waits for the ack of.
    fn command(&self) -> Option<(MavCmd, [f32; 7])> {
        match self {
            HelixPhase::Interval => Some((
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [85.0, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )),
            HelixPhase::Arm => Some(ARM),
            HelixPhase::Takeoff => Some(TAKEOFF),
            HelixPhase::Helix => Some((
                MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY,
                [1.0, 0.0, f32::NAN, f32::NAN, 0.0, 0.0, 0.0],
            )),
            _ => None,
        }
    }
}

/// Arm the motors.
const ARM: (MavCmd, [f32; 7]) = (
    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
);
/// Take off to MIS_TAKEOFF_ALT.
const TAKEOFF: (MavCmd, [f32; 7]) = (
    MavCmd::MAV_CMD_NAV_TAKEOFF,
    [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
);

/// [`fly_helix`] with simulated sensors (seeded) for a vehicle that flies on its estimator.
pub fn fly_helix_with(
    vehicle: &mut dyn Vehicle,
    segment_s: f64,
    sensors: Option<(SensorProfile, u64)>,
) -> Result<HelixFlight, String> {
    let wall = Instant::now();
    let start = TrueState::at_rest(
        Vector3::zeros(),
        Vector3::new(0.0, 0.0, core::f64::consts::FRAC_PI_3),
    );
    let period_us = crate::simulated::CONTROL_PERIOD_US;
    let mut sim = ClosedLoop::new(&LoopConfig::on_ground(PlantKind::Paper, start, sensors))?;
    let mut gcs = Gcs::default();
    let mut out = vec![0u8; 1500];
    let mut phase = HelixPhase::Interval;
    let mut sent_at = 0u64;
    let mut sq = Vector3::<f64>::zeros();
    let mut n = 0u64;
    let mut max_err = 0.0f64;
    let mut helix_start = 0u64;
    let max_ticks = ((segment_s + 60.0) * 1e6 / period_us as f64) as u64;
    for k in 0..max_ticks {
        let now = k * period_us;
        gcs.send_command(vehicle, phase.command(), now, &mut sent_at);
        let truth = sim.truth();
        let output = gcs.tick(vehicle, &mut sim, &mut out)?;
        phase = match phase {
            HelixPhase::Interval if gcs.take_ack(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) => {
                HelixPhase::Arm
            }
            HelixPhase::Arm if gcs.take_ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => {
                HelixPhase::Takeoff
            }
            HelixPhase::Takeoff if gcs.take_ack(MavCmd::MAV_CMD_NAV_TAKEOFF) => {
                HelixPhase::Climbing
            }
            HelixPhase::Climbing if gcs.takeoff_complete() => HelixPhase::Settling(now),
            HelixPhase::Settling(t0) if now >= t0 + 2_000_000 && truth.vel.norm() < 0.02 => {
                HelixPhase::Helix
            }
            HelixPhase::Helix if gcs.take_ack(MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY) => {
                helix_start = now;
                HelixPhase::Measuring(now)
            }
            p => p,
        };
        gcs.check_panic()?;
        if let HelixPhase::Measuring(t0) = phase {
            // The reference of this very tick (streamed at 100 Hz).
            if let Some(r) = gcs.reference.filter(|(ms, _)| *ms == (now / 1000) as u32) {
                let e = truth.pos - r.1;
                sq += e.component_mul(&e);
                n += 1;
                max_err = max_err.max(e.norm());
            }
            if now >= t0 + (segment_s * 1e6) as u64 {
                let rmse = (sq / n.max(1) as f64).map(f64::sqrt);
                return Ok(HelixFlight {
                    rmse: rmse.into(),
                    max_error_m: max_err,
                    helix_start_s: helix_start as f64 * 1e-6,
                    segment_s,
                    ticks: n,
                    wall_seconds: wall.elapsed().as_secs_f64(),
                    final_position: truth.pos.into(),
                });
            }
        }
        advance_plant(&mut sim, &output, now)?;
    }
    Err(format!(
        "the flight did not reach the measured segment (stuck in {phase:?}; messages: {:?})",
        gcs.texts
    ))
}

/// What [`fly_hover`] saw.
#[derive(Clone, Debug, serde::Serialize)]
pub struct HoverFlight {
    /// RMS distance from the hover point over the hover, measured on the truth [m].
    pub hover_rmse_m: f64,
    pub hover_max_error_m: f64,
    /// Every STATUSTEXT the vehicle sent, in order.
    pub texts: Vec<String>,
    /// Whether every actuator command was finite.
    pub commands_finite: bool,
    /// When the hover began [s] and when the flight ended [s].
    pub hover_start_s: f64,
    pub end_s: f64,
    /// The vehicle was on the ground, disarmed, at the end.
    pub landed_and_disarmed: bool,
    pub final_position: [f64; 3],
}

/// Arms, takes off (MIS_TAKEOFF_ALT) and hovers for `hover_s`, then keeps flying (and
/// recording) until `end_s` of simulated time, or until the vehicle landed and disarmed by
/// itself (a failsafe). Over MAVLink, the plant in lockstep with ground contact.
pub fn fly_hover(
    vehicle: &mut dyn Vehicle,
    hover_s: f64,
    end_s: f64,
    sensors: Option<(SensorProfile, u64)>,
) -> Result<HoverFlight, String> {
    let start = TrueState::at_rest(Vector3::zeros(), Vector3::zeros());
    let mut sim = ClosedLoop::new(&LoopConfig::on_ground(PlantKind::Paper, start, sensors))?;
    let mut gcs = Gcs::default();
    let mut out = vec![0u8; 1500];
    /// Where the hover flight is.
    #[derive(PartialEq, Debug)]
    enum Phase {
        Arm,
        Takeoff,
        Climbing,
        Hover(u64, Vector3<f64>),
        After,
    }
    let mut phase = Phase::Arm;
    let mut sent_at = 0u64;
    let (mut sq, mut n, mut max_err) = (0.0f64, 0u64, 0.0f64);
    let mut finite = true;
    let mut hover_start = 0u64;
    let mut armed_seen = false;
    let mut motors_on = false;
    let end_us = (end_s * 1e6) as u64;
    let mut now = 0;
    while now <= end_us {
        now = sim.now_us();
        let want = match phase {
            Phase::Arm => Some(ARM),
            Phase::Takeoff => Some(TAKEOFF),
            _ => None,
        };
        gcs.send_command(vehicle, want, now, &mut sent_at);
        let truth = sim.truth();
        let output = gcs.tick(vehicle, &mut sim, &mut out)?;
        let c = &output.command;
        finite &= [c.thrust, c.l_x, c.l_y, c.m_psi]
            .iter()
            .all(|v| v.is_finite());
        armed_seen |= output.motors_on;
        motors_on = output.motors_on;
        phase = match phase {
            Phase::Arm if gcs.take_ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => Phase::Takeoff,
            Phase::Takeoff if gcs.take_ack(MavCmd::MAV_CMD_NAV_TAKEOFF) => Phase::Climbing,
            Phase::Climbing if gcs.takeoff_complete() => {
                hover_start = now;
                Phase::Hover(now, truth.pos)
            }
            Phase::Hover(t0, p) => {
                let e = (truth.pos - p).norm();
                sq += e * e;
                n += 1;
                max_err = max_err.max(e);
                if now >= t0 + (hover_s * 1e6) as u64 {
                    Phase::After
                } else {
                    Phase::Hover(t0, p)
                }
            }
            p => p,
        };
        if phase == Phase::After && armed_seen && !output.motors_on && sim.on_ground() {
            break;
        }
        advance_plant(&mut sim, &output, now)?;
    }
    let last = sim.truth();
    Ok(HoverFlight {
        hover_rmse_m: (sq / n.max(1) as f64).sqrt(),
        hover_max_error_m: max_err,
        texts: gcs.texts.clone(),
        commands_finite: finite,
        hover_start_s: hover_start as f64 * 1e-6,
        end_s: sim.now_us() as f64 * 1e-6,
        landed_and_disarmed: sim.on_ground() && armed_seen && !motors_on,
        final_position: last.pos.into(),
    })
}

/// The ground-station side of [`fly_helix`] and of the mission report
/// ([`crate::runs::mission_report`]): frames out, what came back.
#[derive(Default)]
pub(crate) struct Gcs {
    seq: u8,
    pub(crate) pending: Option<MavCmd>,
    pub(crate) acks: Vec<(MavCmd, MavResult)>,
    pub(crate) texts: Vec<String>,
    /// Latest POSITION_TARGET_LOCAL_NED: (time_boot_ms, paper position).
    pub(crate) reference: Option<(u32, Vector3<f64>)>,
    /// Mission protocol: requested seqs, acks, the last MISSION_CURRENT (seq, state).
    pub(crate) mission_requests: Vec<u16>,
    pub(crate) mission_acks: Vec<MavMissionResult>,
    pub(crate) mission_current: Option<(u16, u8)>,
}

impl Gcs {
    /// A frame of ours (sysid 245, compid 190, as a ground station).
    pub(crate) fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        gcs_frames::encode(msg, (245, 190), seq)
    }

    pub(crate) fn command(&mut self, command: MavCmd, mut p: [f32; 7]) -> Vec<u8> {
        if command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && p[1] != 0.0 {
            p[1] = FORCE_MAGIC;
        }
        let msg = gcs_frames::command_long(command, p);
        self.pending = Some(command);
        self.encode(&msg)
    }

    pub(crate) fn see(&mut self, bytes: &[u8]) {
        let mut r = MavlinkReader::new(bytes);
        while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
            match m {
                MavMessage::COMMAND_ACK(a) => self.acks.push((a.command, a.result)),
                MavMessage::STATUSTEXT(t) => self.texts.push(
                    String::from_utf8_lossy(&t.text[..])
                        .trim_end_matches('\0')
                        .to_string(),
                ),
                MavMessage::POSITION_TARGET_LOCAL_NED(p) => {
                    let ned = Vector3::new(p.x, p.y, p.z);
                    self.reference = Some((
                        p.time_boot_ms,
                        frames::paper_from_ned(&ned).map(|c| c as f64),
                    ));
                }
                MavMessage::MISSION_REQUEST_INT(r) => self.mission_requests.push(r.seq),
                MavMessage::MISSION_ACK(a) => self.mission_acks.push(a.mavtype),
                MavMessage::MISSION_CURRENT(c) => {
                    self.mission_current = Some((c.seq, c.mission_state as u8))
                }
                _ => {}
            }
        }
    }

    /// Whether `cmd` was acknowledged ACCEPTED (a refusal is forgotten: the phase re-sends).
    /// Sends `want` (a command and its parameters) unless it already waits for its ack; again
    /// a second after it last went out (`sent_at`).
    fn send_command(
        &mut self,
        vehicle: &mut dyn Vehicle,
        want: Option<(MavCmd, [f32; 7])>,
        now: u64,
        sent_at: &mut u64,
    ) {
        if let Some((cmd, p)) = want {
            if self.pending != Some(cmd) || now >= *sent_at + 1_000_000 {
                let f = self.command(cmd, p);
                vehicle.receive(0, &f, now);
                *sent_at = now;
            }
        }
    }

    /// One lockstep tick of `vehicle` on `sim`'s input; reads everything it sent back.
    pub(crate) fn tick(
        &mut self,
        vehicle: &mut dyn Vehicle,
        sim: &mut ClosedLoop,
        out: &mut [u8],
    ) -> Result<ActuatorOutput, String> {
        let input = sim.input();
        let output = vehicle.tick(&input)?;
        loop {
            let m = vehicle.transmit(out);
            if m == 0 {
                break;
            }
            self.see(&out[..m]);
        }
        Ok(output)
    }

    /// The firmware's panic message, as an error, if it sent one.
    pub(crate) fn check_panic(&self) -> Result<(), String> {
        match self.texts.iter().find(|t| t.starts_with("PANIC")) {
            Some(text) => Err(format!("the firmware panicked: {text}")),
            None => Ok(()),
        }
    }

    /// Whether the vehicle said its takeoff is complete.
    pub(crate) fn takeoff_complete(&self) -> bool {
        self.texts.iter().any(|t| t.contains("Takeoff complete"))
    }

    pub(crate) fn take_ack(&mut self, cmd: MavCmd) -> bool {
        let hit = self
            .acks
            .iter()
            .any(|(c, r)| *c == cmd && *r == MavResult::MAV_RESULT_ACCEPTED);
        self.acks.retain(|(c, _)| *c != cmd);
        if hit {
            self.pending = None;
        }
        hit
    }
}

/// Advances the plant by the tick at `now` under `output`; an error if it diverged.
pub(crate) fn advance_plant(
    sim: &mut ClosedLoop,
    output: &ActuatorOutput,
    now: u64,
) -> Result<(), String> {
    let applied = sim.actuation(output);
    sim.advance(&applied);
    if !sim.truth().is_finite() {
        return Err(format!(
            "the plant diverged at t = {:.2} s",
            now as f64 * 1e-6
        ));
    }
    Ok(())
}
