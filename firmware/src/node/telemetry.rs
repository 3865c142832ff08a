//! Telemetry: which messages go out how often, their scheduling on the caller's clock, and
//! the builders of their contents from the node's state (all frame conversions through
//! [`crate::frames`]).

use super::{px4_custom_mode, Node, FLIGHT_SW_VERSION};
use crate::flight::LandedState;
use crate::frames;
use crate::link::Priority;
use crate::params::TelemetryRates;
use crate::trajectory::ReferenceSample;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::MessageData;

/// The periodic messages, in the order they are emitted within a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Heartbeat,
    SysStatus,
    ExtendedSysState,
    Attitude,
    LocalPosition,
    GlobalPosition,
    PositionTarget,
    HomePosition,
    SmhActuators,
    SmhController,
    /// MISSION_CURRENT, 1 Hz (and on every change).
    MissionCurrent,
    /// ESTIMATOR_STATUS, 1 Hz while the vehicle flies on its estimator.
    EstimatorStatus,
}

pub const STREAMS: [Stream; 12] = [
    Stream::Heartbeat,
    Stream::SysStatus,
    Stream::ExtendedSysState,
    Stream::Attitude,
    Stream::LocalPosition,
    Stream::GlobalPosition,
    Stream::PositionTarget,
    Stream::HomePosition,
    Stream::SmhActuators,
    Stream::SmhController,
    Stream::MissionCurrent,
    Stream::EstimatorStatus,
];

impl Stream {
    pub fn msg_id(self) -> u32 {
        match self {
            Stream::Heartbeat => HEARTBEAT_DATA::ID,
            Stream::SysStatus => SYS_STATUS_DATA::ID,
            Stream::ExtendedSysState => EXTENDED_SYS_STATE_DATA::ID,
            Stream::Attitude => ATTITUDE_DATA::ID,
            Stream::LocalPosition => LOCAL_POSITION_NED_DATA::ID,
            Stream::GlobalPosition => GLOBAL_POSITION_INT_DATA::ID,
            Stream::PositionTarget => POSITION_TARGET_LOCAL_NED_DATA::ID,
            Stream::HomePosition => HOME_POSITION_DATA::ID,
            Stream::SmhActuators => SMH_ACTUATORS_DATA::ID,
            Stream::SmhController => SMH_CONTROLLER_DATA::ID,
            Stream::MissionCurrent => MISSION_CURRENT_DATA::ID,
            Stream::EstimatorStatus => ESTIMATOR_STATUS_DATA::ID,
        }
    }

    pub fn from_msg_id(id: u32) -> Option<Stream> {
        STREAMS.iter().copied().find(|s| s.msg_id() == id)
    }

    fn index(self) -> usize {
        STREAMS.iter().position(|s| *s == self).unwrap_or(0)
    }

    /// Default interval [us] from the rate parameters (HEARTBEAT is fixed at 1 Hz).
    pub fn default_interval_us(self, rates: &TelemetryRates) -> Option<u64> {
        let hz = match self {
            Stream::Heartbeat | Stream::MissionCurrent | Stream::EstimatorStatus => 1.0,
            Stream::SysStatus => rates.sys_status_hz,
            Stream::ExtendedSysState => rates.extended_sys_state_hz,
            Stream::Attitude => rates.attitude_hz,
            Stream::LocalPosition => rates.local_position_hz,
            Stream::GlobalPosition => rates.global_position_hz,
            Stream::PositionTarget => rates.position_target_hz,
            Stream::HomePosition => rates.home_position_hz,
            Stream::SmhActuators => rates.smh_actuators_hz,
            Stream::SmhController => rates.smh_controller_hz,
        };
        hz_to_interval_us(hz)
    }
}

/// `None` (off) for 0 Hz or anything not a positive finite rate.
pub fn hz_to_interval_us(hz: f32) -> Option<u64> {
    if hz.is_finite() && hz > 0.0 {
        Some(((1e6 / hz) as u64).max(1))
    } else {
        None
    }
}

/// What SET_MESSAGE_INTERVAL said about a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Override {
    /// Use the rate parameter.
    Default,
    Off,
    Interval(u64),
}

/// Per-stream schedule on the caller's clock.
#[derive(Clone, Debug)]
pub struct Scheduler {
    overrides: [Override; STREAMS.len()],
    next_due_us: [u64; STREAMS.len()],
}

impl Default for Scheduler {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Scheduler {
    /// Every stream at its rate parameter, none due yet (a constant: the node writes it in
    /// place, see `Node::init_in`).
    pub const EMPTY: Scheduler = Scheduler {
        overrides: [Override::Default; STREAMS.len()],
        next_due_us: [0; STREAMS.len()],
    };

    /// The interval in force [us], or `None` when the stream is off.
    pub fn interval_us(&self, s: Stream, rates: &TelemetryRates) -> Option<u64> {
        match self.overrides[s.index()] {
            Override::Default => s.default_interval_us(rates),
            Override::Off => None,
            Override::Interval(i) => Some(i),
        }
    }

    /// Applies SET_MESSAGE_INTERVAL; HEARTBEAT cannot be switched off or slowed below 1 Hz
    /// (clients declare the link lost after 3 s without one).
    pub fn set(&mut self, s: Stream, o: Override, now_us: u64) -> bool {
        if s == Stream::Heartbeat {
            match o {
                Override::Off => return false,
                Override::Interval(i) if i > 1_000_000 => return false,
                _ => {}
            }
        }
        self.overrides[s.index()] = o;
        self.next_due_us[s.index()] = now_us;
        true
    }

    /// Streams due at `now_us`, marking them sent. The next deadline advances by whole
    /// intervals so the average rate is exact; after a long gap it restarts from now.
    pub fn due(&mut self, now_us: u64, rates: &TelemetryRates, mut emit: impl FnMut(Stream)) {
        for s in STREAMS {
            let Some(interval) = self.interval_us(s, rates) else {
                continue;
            };
            let i = s.index();
            if now_us >= self.next_due_us[i] {
                emit(s);
                let next = self.next_due_us[i].saturating_add(interval);
                self.next_due_us[i] = if next <= now_us {
                    now_us.saturating_add(interval)
                } else {
                    next
                };
            }
        }
    }

    /// Sends the stream again at the next opportunity (an extra HEARTBEAT after a mode change).
    pub fn expedite(&mut self, s: Stream, now_us: u64) {
        self.next_due_us[s.index()] = now_us;
    }
}

/// The message builders of the streams (and of the one-shot replies that share them).
impl<const Q: usize> Node<Q> {
    pub(super) fn send_stream(&mut self, s: Stream, prio: Priority) {
        match s {
            Stream::Heartbeat => {
                let m = self.heartbeat();
                self.push_with(prio, &m);
            }
            Stream::SysStatus => {
                let m = self.sys_status();
                self.push_with(prio, &m);
            }
            Stream::ExtendedSysState => {
                let landed = match self.last_flight.as_ref().map(|f| f.landed) {
                    Some(LandedState::InAir) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    Some(LandedState::Takeoff) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    Some(LandedState::Landing) => MavLandedState::MAV_LANDED_STATE_LANDING,
                    _ => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                };
                let m = EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: landed,
                };
                self.push_with(prio, &m);
            }
            Stream::Attitude => {
                let a = frames::ned_attitude_from_paper(&self.state.eta, &self.state.eta_dot);
                let m = ATTITUDE_DATA {
                    time_boot_ms: self.time_boot_ms(),
                    roll: a.roll,
                    pitch: a.pitch,
                    yaw: a.yaw,
                    rollspeed: a.rollspeed,
                    pitchspeed: a.pitchspeed,
                    yawspeed: a.yawspeed,
                };
                self.push_with(prio, &m);
            }
            Stream::LocalPosition => {
                let p = frames::ned_from_paper(&self.state.pos);
                let v = frames::ned_from_paper(&self.state.vel);
                let m = LOCAL_POSITION_NED_DATA {
                    time_boot_ms: self.time_boot_ms(),
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    vx: v.x,
                    vy: v.y,
                    vz: v.z,
                };
                self.push_with(prio, &m);
            }
            Stream::GlobalPosition => {
                let m = self.global_position();
                self.push_with(prio, &m);
            }
            Stream::PositionTarget => {
                let Some(r) = self.last_flight.as_ref().map(|f| f.reference) else {
                    return;
                };
                let m = position_target(&r, self.time_boot_ms());
                self.push_with(prio, &m);
            }
            Stream::HomePosition => {
                let m = self.home_position();
                self.push_with(prio, &m);
            }
            Stream::SmhActuators => {
                let m = self.smh_actuators();
                self.push_with(prio, &m);
            }
            Stream::SmhController => {
                let m = self.smh_controller();
                self.push_with(prio, &m);
            }
            Stream::MissionCurrent => self.send_mission_current(),
            Stream::EstimatorStatus => {
                if self.estimated {
                    let m = self.estimator_status();
                    self.push_with(prio, &m);
                }
            }
        }
    }

    /// ESTIMATOR_STATUS from the estimator's health and innovation test ratios (PX4's
    /// meaning: a ratio above 1 is a rejected fix).
    pub(super) fn estimator_status(&self) -> ESTIMATOR_STATUS_DATA {
        use EstimatorStatusFlags as F;
        let h = self.estimator.health();
        let st = self.estimator.status();
        let mut flags = F::empty();
        let mut set = |ok: bool, f: F| {
            if ok {
                flags |= f;
            }
        };
        set(h.attitude_valid, F::ESTIMATOR_ATTITUDE);
        set(h.velocity_valid, F::ESTIMATOR_VELOCITY_HORIZ);
        set(h.velocity_valid, F::ESTIMATOR_VELOCITY_VERT);
        set(h.position_valid, F::ESTIMATOR_POS_HORIZ_REL);
        set(h.position_valid, F::ESTIMATOR_POS_HORIZ_ABS);
        set(h.position_valid, F::ESTIMATOR_POS_VERT_ABS);
        set(h.position_valid, F::ESTIMATOR_PRED_POS_HORIZ_REL);
        set(h.position_valid, F::ESTIMATOR_PRED_POS_HORIZ_ABS);
        set(h.imu_stuck, F::ESTIMATOR_ACCEL_ERROR);
        let r = st.test_ratio;
        ESTIMATOR_STATUS_DATA {
            time_usec: self.now_us,
            vel_ratio: r.vel,
            pos_horiz_ratio: r.pos_horiz,
            pos_vert_ratio: r.pos_vert.max(r.height),
            mag_ratio: r.yaw.max(r.mag),
            hagl_ratio: 0.0,
            tas_ratio: 0.0,
            pos_horiz_accuracy: st.pos_sigma.x.max(st.pos_sigma.y),
            pos_vert_accuracy: st.pos_sigma.z,
            flags,
        }
    }

    pub(super) fn heartbeat(&self) -> HEARTBEAT_DATA {
        let (mode, armed, failsafe) = match &self.last_flight {
            Some(f) => (f.mode, f.armed, f.failsafe),
            None => (self.flight.mode(), self.flight.armed(), false),
        };
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let status = match (armed, failsafe) {
            (true, true) => MavState::MAV_STATE_CRITICAL,
            (true, false) => MavState::MAV_STATE_ACTIVE,
            _ => MavState::MAV_STATE_STANDBY,
        };
        HEARTBEAT_DATA {
            custom_mode: px4_custom_mode(mode),
            mavtype: MavType::MAV_TYPE_HELICOPTER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        }
    }

    pub(super) fn sys_status(&self) -> SYS_STATUS_DATA {
        // GYRO|ACCEL|MAG|ABS_PRESSURE|GPS|AHRS|BATTERY|PREARM_CHECK (mavlink-wire.md section
        // 4): on the truth all healthy; on the estimate, health from the estimator's.
        let sensors = MavSysStatusSensor::from_bits_truncate(0x1220_002F);
        let health = if self.estimated {
            self.estimator_health_bits(sensors)
        } else {
            sensors
        };
        let link = self.link_stats();
        let drops = link.drops();
        let total = link.frames_ok.saturating_add(drops).max(1);
        SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: sensors,
            onboard_control_sensors_health: health,
            load: 100,
            voltage_battery: 16_000,
            current_battery: -1,
            battery_remaining: 100,
            // Percent * 100 of the frames received that were dropped.
            drop_rate_comm: ((drops as u64 * 10_000) / total as u64).min(10_000) as u16,
            errors_comm: drops.min(u16::MAX as u32) as u16,
            // Frames refused by signing (unsigned, bad signature, replay, stale, table full).
            errors_count1: self.signing.stats().refused().min(u16::MAX as u32) as u16,
            ..Default::default()
        }
    }

    /// SYS_STATUS health bits from the estimator: IMU (gyro, accel), attitude (AHRS, mag),
    /// position (GPS: clients read it as "global position ok"), pre-arm (a valid estimate).
    fn estimator_health_bits(&self, present: MavSysStatusSensor) -> MavSysStatusSensor {
        use MavSysStatusSensor as S;
        let h = self.estimator.health();
        let mut bits = present;
        let mut clear = |ok: bool, b: S| {
            if !ok {
                bits.remove(b);
            }
        };
        let imu_ok = !h.imu_lost && !h.imu_stuck;
        clear(imu_ok, S::MAV_SYS_STATUS_SENSOR_3D_GYRO);
        clear(imu_ok, S::MAV_SYS_STATUS_SENSOR_3D_ACCEL);
        clear(h.attitude_valid, S::MAV_SYS_STATUS_AHRS);
        clear(h.attitude_valid, S::MAV_SYS_STATUS_SENSOR_3D_MAG);
        clear(h.position_valid, S::MAV_SYS_STATUS_SENSOR_GPS);
        clear(self.flight.navigation_ok(), S::MAV_SYS_STATUS_PREARM_CHECK);
        bits
    }

    pub(super) fn global_position(&self) -> GLOBAL_POSITION_INT_DATA {
        let ned = frames::ned_from_paper(&self.state.pos);
        let vel = frames::ned_from_paper(&self.state.vel);
        let (lat, lon) = self.geo_offset(ned.x, ned.y);
        let yaw = frames::ned_yaw_from_paper(self.state.eta.z).to_degrees();
        let hdg = if yaw < 0.0 { yaw + 360.0 } else { yaw };
        let cm = |v: f32| (v * 100.0).clamp(-32_000.0, 32_000.0) as i16;
        GLOBAL_POSITION_INT_DATA {
            time_boot_ms: self.time_boot_ms(),
            lat,
            lon,
            alt: self.origin.alt_mm.saturating_add((-ned.z * 1000.0) as i32),
            relative_alt: (-ned.z * 1000.0) as i32,
            vx: cm(vel.x),
            vy: cm(vel.y),
            vz: cm(vel.z),
            hdg: ((hdg * 100.0) as u16).min(35_999),
        }
    }

    /// Latitude/longitude [1e-7 deg] of a local NED offset.
    pub(super) fn geo_offset(&self, north_m: f32, east_m: f32) -> (i32, i32) {
        self.origin.global_from_ned(north_m, east_m)
    }

    pub(super) fn home_position(&self) -> HOME_POSITION_DATA {
        let home = frames::ned_from_paper(&self.flight.home());
        let (lat, lon) = self.geo_offset(home.x, home.y);
        HOME_POSITION_DATA {
            latitude: lat,
            longitude: lon,
            altitude: self.origin.alt_mm.saturating_add((-home.z * 1000.0) as i32),
            x: home.x,
            y: home.y,
            z: home.z,
            q: [1.0, 0.0, 0.0, 0.0],
            // No approach vector (MAVLink allows NaN here; we publish no NaN anywhere).
            approach_x: 0.0,
            approach_y: 0.0,
            approach_z: 0.0,
            time_usec: self.now_us,
        }
    }

    pub(super) fn autopilot_version(&self) -> AUTOPILOT_VERSION_DATA {
        AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            // "SMH" in the top bytes, then the system id: unique per vehicle of a fleet.
            uid: 0x534D_4800_0000_0000 | self.sysid as u64,
            flight_sw_version: FLIGHT_SW_VERSION,
            middleware_sw_version: FLIGHT_SW_VERSION,
            product_id: 0x5348,
            ..Default::default()
        }
    }

    pub(super) fn smh_actuators(&self) -> SMH_ACTUATORS_DATA {
        let o = &self.last_output;
        let cmd = self.last_tick.map(|t| t.command).unwrap_or(o.command);
        SMH_ACTUATORS_DATA {
            time_boot_ms: self.time_boot_ms(),
            t1_cmd: cmd.thrust,
            t1: o.command.thrust,
            l_x_cmd: cmd.l_x,
            l_x: self.state.servo.map(|s| s.x).unwrap_or(o.command.l_x),
            l_y_cmd: cmd.l_y,
            l_y: self.state.servo.map(|s| s.y).unwrap_or(o.command.l_y),
            m_psi_cmd: cmd.m_psi,
            m_psi: o.command.m_psi,
            limits: SmhLimitFlags::from_bits_truncate(o.flags.0 as _),
        }
    }

    pub(super) fn smh_controller(&self) -> SMH_CONTROLLER_DATA {
        let (zeta, error, att) = match &self.last_tick {
            Some(t) => (t.zeta, t.error, t.attitude_ref),
            None => ([0.0; 6], [0.0; 6], Vector3::zeros()),
        };
        let (traj_id, traj_progress) = match self
            .last_flight
            .as_ref()
            .and_then(|f| f.trajectory_progress)
        {
            Some((kind, p)) => (trajectory_id(kind), p),
            None => (SmhTrajectory::SMH_TRAJECTORY_NONE, 0.0),
        };
        SMH_CONTROLLER_DATA {
            time_boot_ms: self.time_boot_ms(),
            zeta,
            error,
            phi_ref: att.x,
            theta_ref: att.y,
            psi_ref: att.z,
            traj_progress,
            robust: self.settings.controller.robust as u8,
            decoupling: match self.settings.controller.decoupling {
                crate::control::Decoupling::Paper => SmhDecouplingMode::SMH_DECOUPLING_MODE_PAPER,
                crate::control::Decoupling::Body => SmhDecouplingMode::SMH_DECOUPLING_MODE_BODY,
            },
            traj_id,
        }
    }
}

fn trajectory_id(kind: crate::flight::BuiltInKind) -> SmhTrajectory {
    match kind {
        crate::flight::BuiltInKind::Helix => SmhTrajectory::SMH_TRAJECTORY_HELIX,
        crate::flight::BuiltInKind::RestToRest => SmhTrajectory::SMH_TRAJECTORY_REST_TO_REST,
    }
}

/// POSITION_TARGET_LOCAL_NED echoing the reference the controller tracks.
fn position_target(r: &ReferenceSample, time_boot_ms: u32) -> POSITION_TARGET_LOCAL_NED_DATA {
    let p = frames::ned_from_paper(&r.pos);
    let v = frames::ned_from_paper(&r.vel);
    let a = frames::ned_from_paper(&r.acc);
    POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: p.x,
        y: p.y,
        z: p.z,
        vx: v.x,
        vy: v.y,
        vz: v.z,
        afx: a.x,
        afy: a.y,
        afz: a.z,
        yaw: frames::ned_yaw_from_paper(r.yaw),
        yaw_rate: frames::ned_yaw_rate_from_paper(r.yaw_rate),
        type_mask: PositionTargetTypemask::empty(),
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    }
}
