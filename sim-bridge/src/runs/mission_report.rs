//! `sim-bridge mission`: flies a mission closed loop (firmware node in process, the plant in
//! lockstep with ground contact, everything over MAVLink bytes) and measures how precisely it
//! is flown: the tracking RMSE against the firmware's own reference and the closest approach
//! to every waypoint. Two ways of flying the same waypoints:
//!
//! - `smooth`: the mission uploaded with the mission protocol and flown in AUTO.MISSION, i.e.
//!   one C² path through all waypoints ([`smh_firmware::mission::path`]);
//! - `steps`: the PX4-style chain of steps, for comparison: a client streams each waypoint as
//!   an OFFBOARD position setpoint (the jerk-limited shaper re-targeted) and moves on when the
//!   vehicle is within the acceptance radius, as PX4's navigator does.

use crate::runs::harness::{advance_plant, Gcs};
use crate::simulated::closed_loop::{ClosedLoop, LoopConfig};
use crate::simulated::plant::{PlantKind, TrueState};
use crate::simulated::sensors::SensorProfile;
use crate::simulated::CONTROL_PERIOD_US;
use crate::vehicle::Vehicle;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_firmware::frames::{self, GeoOrigin};

/// A built-in test mission.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum MissionKind {
    /// A 20 m square at 5 m, back to the start.
    Square,
    /// Six 10 m zig-zag legs (+-5 m across) at 5 m.
    Zigzag,
}

/// How the waypoints are flown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum FlyMode {
    /// AUTO.MISSION: one smooth path.
    Smooth,
    /// A chain of OFFBOARD position steps switched at the acceptance radius (PX4-like).
    Steps,
}

/// Waypoints (NED offsets from home [m], altitude above home [m]).
pub fn waypoints(kind: MissionKind) -> Vec<Vector3<f64>> {
    let h = 5.0;
    match kind {
        MissionKind::Square => vec![
            Vector3::new(0.0, 0.0, h),
            Vector3::new(20.0, 0.0, h),
            Vector3::new(20.0, 20.0, h),
            Vector3::new(0.0, 20.0, h),
            Vector3::new(0.0, 0.0, h),
        ],
        MissionKind::Zigzag => (0..=6)
            .map(|i| {
                let e = if i % 2 == 0 { -5.0 } else { 5.0 };
                Vector3::new(10.0 * i as f64, if i == 0 { 0.0 } else { e }, h)
            })
            .collect(),
    }
}

/// What one flight measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MissionFlight {
    pub mission: MissionKind,
    pub mode: FlyMode,
    pub plant: PlantKind,
    pub acceptance_radius_m: f64,
    /// RMSE of the true position against the firmware's reference, per NED axis, from the
    /// start of the first leg to the end [m].
    pub tracking_rmse_m: [f64; 3],
    pub tracking_max_error_m: f64,
    /// Closest 3-D distance of the true position to each waypoint [m].
    pub closest_approach_m: Vec<f64>,
    /// The largest of those: how far the vehicle passed from its worst waypoint [m].
    pub largest_waypoint_distance_m: f64,
    /// From the start of the first leg (vehicle at the first waypoint) to the end [s].
    pub duration_s: f64,
    pub max_speed_m_s: f64,
    pub wall_seconds: f64,
}

fn mission_item(seq: u16, ll: (i32, i32), alt: f32, radius: f32) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: radius,
        param3: 0.0,
        param4: f32::NAN,
        x: ll.0,
        y: ll.1,
        z: alt,
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        #[allow(deprecated)]
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: (seq == 0) as u8,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

fn position_setpoint(ned: &Vector3<f64>) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: ned.x as f32,
        y: ned.y as f32,
        z: ned.z as f32,
        // Position only (yaw and rates ignored).
        type_mask: PositionTargetTypemask::from_bits_truncate(0x0DF8),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// Where a mission flight is, from the client's side.
#[derive(PartialEq, Debug, Clone, Copy)]
enum Phase {
    Setup,
    Upload,
    Start,
    /// Steps mode: take off, then fly setpoints.
    Arm,
    Takeoff,
    Climb,
    Offboard,
    /// Flying; the index of the waypoint being flown to (steps) or 0.
    Flying(usize),
    Done,
}

/// The ground station of a mission flight: the frames it sends each tick and the phase it
/// reads from the replies.
struct MissionClient {
    gcs: Gcs,
    mode: FlyMode,
    acceptance_radius_m: f64,
    /// The waypoints as the vehicle stores them (1e-7 deg, altitude).
    items: Vec<((i32, i32), f32)>,
    /// Their local NED positions.
    wp_ned: Vec<Vector3<f64>>,
    phase: Phase,
    /// When the last command or upload start went out (resent after a second).
    sent_at: u64,
}

impl MissionClient {
    fn new(kind: MissionKind, mode: FlyMode, acceptance_radius_m: f64) -> Self {
        let origin = GeoOrigin::default();
        let items: Vec<((i32, i32), f32)> = waypoints(kind)
            .iter()
            .map(|w| (origin.global_from_ned(w.x as f32, w.y as f32), w.z as f32))
            .collect();
        let wp_ned = items
            .iter()
            .map(|((lat, lon), alt)| {
                let (n, e) = origin.ned_from_global(*lat, *lon);
                Vector3::new(n as f64, e as f64, -(*alt as f64))
            })
            .collect();
        MissionClient {
            gcs: Gcs::default(),
            mode,
            acceptance_radius_m,
            items,
            wp_ned,
            phase: Phase::Setup,
            sent_at: 0,
        }
    }

    /// The client's frames for the tick at `now`.
    fn frames(&mut self, now: u64) -> Vec<Vec<u8>> {
        let gcs = &mut self.gcs;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let resend = now >= self.sent_at + 1_000_000;
        let idle = gcs.pending.is_none() || resend;
        match self.phase {
            Phase::Setup if idle => {
                frames.push(gcs.command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [85.0, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                ));
                self.sent_at = now;
            }
            Phase::Upload => {
                if let Some(seq) = gcs.mission_requests.pop() {
                    gcs.mission_requests.clear();
                    let (ll, alt) = self.items[seq as usize];
                    let radius = self.acceptance_radius_m as f32;
                    frames.push(gcs.encode(&mission_item(seq, ll, alt, radius)));
                } else if resend {
                    frames.push(gcs.encode(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: self.items.len() as u16,
                        target_system: 1,
                        target_component: 1,
                        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                        opaque_id: 0,
                    })));
                    self.sent_at = now;
                }
            }
            Phase::Start if idle => {
                frames.push(gcs.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]));
                self.sent_at = now;
            }
            Phase::Arm if idle => {
                frames.push(gcs.command(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                ));
                self.sent_at = now;
            }
            Phase::Takeoff if idle => {
                frames.push(gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]));
                self.sent_at = now;
            }
            Phase::Offboard => {
                frames.push(gcs.encode(&position_setpoint(&self.wp_ned[0])));
                if idle {
                    frames.push(gcs.command(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    ));
                    self.sent_at = now;
                }
            }
            Phase::Flying(i) if self.mode == FlyMode::Steps => {
                frames.push(gcs.encode(&position_setpoint(&self.wp_ned[i])));
            }
            _ => {}
        }
        frames
    }

    /// Distance of the vehicle at `ned` to waypoint `i` [m].
    fn distance(&self, ned: &Vector3<f64>, i: usize) -> f64 {
        (ned - self.wp_ned[i]).norm()
    }

    /// Moves on to the next phase on what came back and where the vehicle is (`ned`, at
    /// `speed`); starts the tally at the first pass by the first waypoint.
    fn advance(
        &mut self,
        now: u64,
        ned: &Vector3<f64>,
        speed: f64,
        tally: &mut Tally,
    ) -> Result<(), String> {
        let radius = self.acceptance_radius_m;
        let gcs = &mut self.gcs;
        self.phase = match self.phase {
            Phase::Setup if gcs.take_ack(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) => match self.mode {
                FlyMode::Smooth => {
                    self.sent_at = 0;
                    Phase::Upload
                }
                FlyMode::Steps => Phase::Arm,
            },
            Phase::Upload
                if gcs
                    .mission_acks
                    .contains(&MavMissionResult::MAV_MISSION_ACCEPTED) =>
            {
                Phase::Start
            }
            Phase::Upload if !gcs.mission_acks.is_empty() => {
                return Err(format!("upload refused: {:?}", gcs.mission_acks));
            }
            Phase::Start if gcs.take_ack(MavCmd::MAV_CMD_MISSION_START) => Phase::Flying(0),
            Phase::Arm if gcs.take_ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => Phase::Takeoff,
            Phase::Takeoff if gcs.take_ack(MavCmd::MAV_CMD_NAV_TAKEOFF) => Phase::Climb,
            Phase::Climb if gcs.takeoff_complete() => Phase::Offboard,
            Phase::Offboard if gcs.take_ack(MavCmd::MAV_CMD_DO_SET_MODE) => Phase::Flying(0),
            Phase::Flying(i) => {
                // Measure from the first pass by the first waypoint on (the takeoffs differ
                // between the modes).
                if tally.measure_from.is_none() && self.distance(ned, 0) <= radius {
                    tally.measure_from = Some(now);
                }
                let done = match self.mode {
                    FlyMode::Smooth => self.gcs.mission_current.is_some_and(|(_, s)| s == 5),
                    FlyMode::Steps => {
                        let last = self.wp_ned.len() - 1;
                        if i < last && self.distance(ned, i) <= radius {
                            self.phase = Phase::Flying(i + 1);
                            return Ok(());
                        }
                        i == last && self.distance(ned, i) < 0.05 && speed < 0.05
                    }
                };
                if done {
                    tally.end_us = now;
                    Phase::Done
                } else {
                    self.phase
                }
            }
            p => p,
        };
        Ok(())
    }
}

/// What a mission flight measures, from the first pass by the first waypoint on.
struct Tally {
    measure_from: Option<u64>,
    end_us: u64,
    /// Sum of the squared NED tracking errors, and their count.
    sq: Vector3<f64>,
    n: u64,
    max_err: f64,
    closest: Vec<f64>,
    max_speed: f64,
}

impl Tally {
    fn new(waypoints: usize) -> Self {
        Tally {
            measure_from: None,
            end_us: 0,
            sq: Vector3::zeros(),
            n: 0,
            max_err: 0.0,
            closest: vec![f64::MAX; waypoints],
            max_speed: 0.0,
        }
    }

    /// One tick: the truth, where it is in NED, and the reference the vehicle last reported.
    fn observe(&mut self, now: u64, truth: &TrueState, ned: &Vector3<f64>, client: &MissionClient) {
        if self.measure_from.is_none() {
            return;
        }
        for (i, c) in self.closest.iter_mut().enumerate() {
            *c = c.min(client.distance(ned, i));
        }
        self.max_speed = self.max_speed.max(truth.vel.norm());
        let reference = client.gcs.reference;
        if let Some(r) = reference.filter(|(ms, _)| *ms == (now / 1000) as u32) {
            let e = truth.pos - r.1;
            let e_ned = frames::ned_from_paper(&e);
            self.sq += e_ned.component_mul(&e_ned);
            self.n += 1;
            self.max_err = self.max_err.max(e.norm());
        }
    }
}

/// Flies `kind` on `vehicle` (a fresh node: on the ground at home, disarmed) in `mode`.
pub fn fly_mission(
    vehicle: &mut dyn Vehicle,
    kind: MissionKind,
    mode: FlyMode,
    plant_kind: PlantKind,
    acceptance_radius_m: f64,
    sensors: Option<(SensorProfile, u64)>,
) -> Result<MissionFlight, String> {
    let wall = std::time::Instant::now();
    let start = TrueState::at_rest(Vector3::zeros(), Vector3::zeros());
    let mut sim = ClosedLoop::new(&LoopConfig::on_ground(plant_kind, start, sensors))?;
    let mut client = MissionClient::new(kind, mode, acceptance_radius_m);
    let mut tally = Tally::new(client.wp_ned.len());
    let mut out = vec![0u8; 1500];
    let max_ticks = 600 * 100u64;
    for k in 0..max_ticks {
        let now = k * CONTROL_PERIOD_US;
        let truth = sim.truth();
        for f in &client.frames(now) {
            vehicle.receive(0, f, now);
        }
        let output = client.gcs.tick(vehicle, &mut sim, &mut out)?;
        client.gcs.check_panic()?;
        let ned = frames::ned_from_paper(&truth.pos);
        client.advance(now, &ned, truth.vel.norm(), &mut tally)?;
        tally.observe(now, &truth, &ned, &client);
        if client.phase == Phase::Done {
            break;
        }
        advance_plant(&mut sim, &output, now)?;
    }
    if client.phase != Phase::Done {
        return Err(format!(
            "the mission did not finish (stuck in {:?}; messages: {:?})",
            client.phase, client.gcs.texts
        ));
    }
    let rmse = (tally.sq / tally.n.max(1) as f64).map(f64::sqrt);
    let closest = tally.closest;
    Ok(MissionFlight {
        mission: kind,
        mode,
        plant: plant_kind,
        acceptance_radius_m,
        tracking_rmse_m: rmse.into(),
        tracking_max_error_m: tally.max_err,
        largest_waypoint_distance_m: closest.iter().cloned().fold(0.0, f64::max),
        closest_approach_m: closest,
        duration_s: tally.end_us.saturating_sub(tally.measure_from.unwrap_or(0)) as f64 * 1e-6,
        max_speed_m_s: tally.max_speed,
        wall_seconds: wall.elapsed().as_secs_f64(),
    })
}
