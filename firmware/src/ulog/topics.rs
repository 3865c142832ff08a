//! What the vehicle logs: PX4's uORB topics where the same quantity exists (named and laid
//! out as PX4's, a subset of their fields, so Flight Review's and PlotJuggler's plots of those
//! fields work), and the SMH's own at the control rate. Rates as PX4's default logger profile
//! (`logged_topics.cpp`): attitude 20 Hz, local position and its setpoint 10 Hz, status and
//! battery 5 Hz.
//!
//! Frames: PX4's, so NED and FRD, converted by [`crate::frames`]; the SMH topics keep the
//! paper's z-up frame, as SMH_CONTROLLER does.

use super::policy::{
    PROFILE_DEFAULT, PROFILE_ESTIMATOR_REPLAY, PROFILE_HIGH_RATE, PROFILE_SYSTEM_ID,
};
use super::{Sink, Writer};
use crate::flight::{BatteryWarning, FlightMode, LandedState, MissionState};
use crate::frames;
use crate::node::Node;

/// A logged topic: its subscription id, format and logging period.
pub struct Topic {
    pub id: u16,
    pub name: &'static str,
    /// The 'F' definition, `name:fields`.
    pub format: &'static str,
    /// Its period in the default set.
    pub period_us: u64,
    /// The SDLOG_PROFILE bits that log it every control tick instead.
    pub fast_in: u16,
}

const FAST: u16 = PROFILE_SYSTEM_ID | PROFILE_HIGH_RATE;
/// The control rate's period: what "every tick" means.
const EVERY_TICK_US: u64 = 10_000;

impl Topic {
    /// This topic's logging period under `profile` (SDLOG_PROFILE); `None`: not logged.
    pub fn period_under(&self, profile: u16) -> Option<u64> {
        if profile & self.fast_in != 0 {
            Some(EVERY_TICK_US)
        } else {
            (profile & PROFILE_DEFAULT != 0).then_some(self.period_us)
        }
    }
}

pub const TOPICS: [Topic; 14] = [
    Topic {
        id: 0,
        name: "vehicle_attitude",
        format: "vehicle_attitude:uint64_t timestamp;uint64_t timestamp_sample;float[4] q",
        period_us: 50_000,
        fast_in: FAST,
    },
    Topic {
        id: 1,
        name: "vehicle_local_position",
        format: "vehicle_local_position:uint64_t timestamp;uint64_t timestamp_sample;\
                 bool xy_valid;bool z_valid;bool v_xy_valid;bool v_z_valid;\
                 float x;float y;float z;float vx;float vy;float vz;float heading",
        period_us: 100_000,
        fast_in: 0,
    },
    Topic {
        id: 2,
        name: "vehicle_local_position_setpoint",
        format: "vehicle_local_position_setpoint:uint64_t timestamp;float x;float y;float z;\
                 float yaw;float yawspeed;float vx;float vy;float vz;float[3] acceleration",
        period_us: 100_000,
        fast_in: 0,
    },
    Topic {
        id: 3,
        name: "vehicle_status",
        format: "vehicle_status:uint64_t timestamp;uint8_t arming_state;uint8_t nav_state;\
                 bool failsafe",
        period_us: 200_000,
        fast_in: 0,
    },
    Topic {
        id: 4,
        name: "battery_status",
        format: "battery_status:uint64_t timestamp;bool connected;float voltage_v;\
                 float current_a;float discharged_mah;float remaining;float time_remaining_s;\
                 uint8_t cell_count;uint8_t warning",
        period_us: 200_000,
        fast_in: 0,
    },
    Topic {
        id: 5,
        name: "smh_swash",
        format: "smh_swash:uint64_t timestamp;float l_x;float l_y;float stroke_limit;\
                 float thrust;float m_psi;uint8_t sat_flags",
        period_us: 10_000,
        fast_in: 0,
    },
    Topic {
        id: 6,
        name: "smh_controller",
        format: "smh_controller:uint64_t timestamp;float[6] zeta;float[6] error;\
                 float[3] attitude_ref;float[3] reference_pos",
        period_us: 10_000,
        fast_in: 0,
    },
    Topic {
        id: 7,
        name: "vehicle_land_detected",
        // `landed` as PX4's; landed_state as EXTENDED_SYS_STATE (1 on the ground, 2 in the
        // air, 3 taking off, 4 landing). PX4's stages (ground_contact, maybe_landed) are not
        // this detector's.
        format: "vehicle_land_detected:uint64_t timestamp;bool landed;uint8_t landed_state",
        period_us: 100_000,
        fast_in: 0,
    },
    Topic {
        id: 8,
        name: "estimator_status",
        // PX4's test ratios (above 1: a rejected fix), accuracies [m] and
        // solution_status_flags (ESTIMATOR_STATUS_FLAGS bits).
        format: "estimator_status:uint64_t timestamp;float vel_test_ratio;float pos_test_ratio;\
                 float hgt_test_ratio;float hdg_test_ratio;float pos_horiz_accuracy;\
                 float pos_vert_accuracy;uint16_t solution_status_flags",
        period_us: 200_000,
        fast_in: PROFILE_ESTIMATOR_REPLAY,
    },
    Topic {
        id: 9,
        name: "vehicle_attitude_setpoint",
        // The attitude loop's reference (NED, Hamilton w x y z) and the thrust normalised by
        // the thrust limit along body -z, as PX4's.
        format: "vehicle_attitude_setpoint:uint64_t timestamp;float[4] q_d;float[3] thrust_body",
        period_us: 50_000,
        fast_in: FAST,
    },
    Topic {
        id: 10,
        name: "actuator_outputs",
        // The PWM pulses [us] of the four outputs, PWM_MAIN order.
        format: "actuator_outputs:uint64_t timestamp;uint32_t noutputs;float[16] output",
        period_us: 100_000,
        fast_in: FAST,
    },
    Topic {
        id: 11,
        name: "sensor_combined",
        // The last IMU sample the estimator took, FRD body frame, as PX4's (flying on the
        // estimator only: on the truth there is no IMU).
        format: "sensor_combined:uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2",
        period_us: 50_000,
        fast_in: FAST | PROFILE_ESTIMATOR_REPLAY,
    },
    Topic {
        id: 12,
        name: "manual_control_setpoint",
        // The last MANUAL_CONTROL, PX4's ranges (throttle -1..1 too), from the time it came
        // (timestamp_sample); valid while it is younger than COM_RC_LOSS_T. Data source 2:
        // PX4's SOURCE_MAVLINK_0. Logged once sticks have been heard.
        format: "manual_control_setpoint:uint64_t timestamp;uint64_t timestamp_sample;bool valid;\
                 uint8_t data_source;float roll;float pitch;float yaw;float throttle",
        period_us: 200_000,
        fast_in: 0,
    },
    Topic {
        id: 13,
        name: "mission_result",
        // The plan's and the fence's opaque ids (MISSION_ACK's), the item reached last (-1:
        // none yet), the current item and the count; valid with a mission, finished when
        // it is complete.
        format: "mission_result:uint64_t timestamp;uint32_t mission_id;uint32_t geofence_id;\
                 int32_t seq_reached;uint16_t seq_current;uint16_t seq_total;bool valid;\
                 bool finished",
        period_us: 200_000,
        fast_in: 0,
    },
];

/// PX4's `vehicle_status.nav_state` of a mode (NAVIGATION_STATE_*).
pub fn nav_state(m: FlightMode) -> u8 {
    match m {
        FlightMode::Hold => 4,
        FlightMode::Takeoff => 17,
        FlightMode::Land => 18,
        FlightMode::Offboard => 14,
        FlightMode::Rtl => 5,
        // The built-in trajectories run as an auto mode.
        FlightMode::Trajectory | FlightMode::Mission => 3,
        FlightMode::Posctl => 2,
        FlightMode::Orbit => 21,
        FlightMode::FollowMe => 19,
        FlightMode::Stabilized => 15,
        FlightMode::Altctl => 1,
        FlightMode::Acro => 10,
    }
}

/// Little-endian fields in order.
struct Fields {
    buf: [u8; 160],
    n: usize,
}

impl Fields {
    fn new(t_us: u64) -> Self {
        let mut f = Fields {
            buf: [0; 160],
            n: 0,
        };
        f.put(&t_us.to_le_bytes());
        f
    }
    fn put(&mut self, b: &[u8]) -> &mut Self {
        self.buf[self.n..self.n + b.len()].copy_from_slice(b);
        self.n += b.len();
        self
    }
    fn f32s(&mut self, v: &[f32]) -> &mut Self {
        for x in v {
            self.put(&x.to_le_bytes());
        }
        self
    }
    fn bytes(&self) -> &[u8] {
        &self.buf[..self.n]
    }
}

/// Writes the topics of a vehicle: the definitions once, then each topic when its period has
/// passed. The caller owns the clock and the sink (a file on the host, a flash ring on a board).
pub struct Logger {
    next_us: [u64; TOPICS.len()],
    /// Each topic's period in this log (SDLOG_PROFILE when it started); `None`: not logged.
    periods: [Option<u64>; TOPICS.len()],
}

impl Default for Logger {
    fn default() -> Self {
        Self::new()
    }
}

impl Logger {
    pub const fn new() -> Self {
        Logger {
            next_us: [0; TOPICS.len()],
            periods: [None; TOPICS.len()],
        }
    }

    /// The definitions: information (`sys_name`, `ver_sw`, `sys_uuid`, the UTC time of the
    /// start), the formats, every parameter, the subscriptions.
    pub fn start<S: Sink, const Q: usize>(
        &mut self,
        w: &mut Writer<S>,
        node: &Node<Q>,
        utc_us: u64,
    ) {
        w.info_str("sys_name", "SMH");
        w.info_str("ver_hw", "SMH_SITL");
        w.info_str("ver_sw", env!("CARGO_PKG_VERSION"));
        w.info(
            "uint32_t ver_sw_release",
            &crate::node::FLIGHT_SW_VERSION.to_le_bytes(),
        );
        let mut uuid = [b'0'; 8];
        let id = node.sysid();
        uuid[6] = b'0' + id / 10 % 10;
        uuid[7] = b'0' + id % 10;
        w.info_str("sys_uuid", core::str::from_utf8(&uuid).unwrap_or("0"));
        w.info("uint64_t time_ref_utc", &utc_us.to_le_bytes());
        let profile = node.settings().logging.profile;
        for (period, t) in self.periods.iter_mut().zip(&TOPICS) {
            *period = t.period_under(profile);
            if period.is_some() {
                w.format(t.format);
            }
        }
        for p in crate::params::PARAMS {
            let v = (p.get)(node.settings());
            match p.kind {
                crate::params::ParamKind::Int => w.param_i32(p.name, v as i32),
                crate::params::ParamKind::Real => w.param_f32(p.name, v),
            };
        }
        for (period, t) in self.periods.iter().zip(&TOPICS) {
            if period.is_some() {
                w.add_logged(t.id, 0, t.name);
            }
        }
        self.next_us = [node.now_us(); TOPICS.len()];
    }

    /// The topics due at the node's time.
    pub fn tick<S: Sink, const Q: usize>(&mut self, w: &mut Writer<S>, node: &Node<Q>) {
        let now = node.now_us();
        for (i, t) in TOPICS.iter().enumerate() {
            let Some(period_us) = self.periods[i] else {
                continue;
            };
            if now < self.next_us[i] {
                continue;
            }
            self.next_us[i] = now.max(self.next_us[i].saturating_add(period_us));
            if let Some(f) = sample(t.id, node) {
                w.data(t.id, now, f.bytes());
            }
        }
    }
}

fn sample<const Q: usize>(id: u16, node: &Node<Q>) -> Option<Fields> {
    let now = node.now_us();
    let s = node.last_state();
    let mut f = Fields::new(now);
    match id {
        0 => {
            f.put(&now.to_le_bytes())
                .f32s(&frames::ned_quat_from_paper(&s.eta));
        }
        1 => {
            let p = frames::ned_from_paper(&s.pos);
            let v = frames::ned_from_paper(&s.vel);
            f.put(&now.to_le_bytes())
                .put(&[1, 1, 1, 1])
                .f32s(&[p.x, p.y, p.z, v.x, v.y, v.z])
                .f32s(&[frames::ned_yaw_from_paper(s.eta.z)]);
        }
        2 => {
            let r = node.last_flight_output()?.reference;
            let p = frames::ned_from_paper(&r.pos);
            let v = frames::ned_from_paper(&r.vel);
            let a = frames::ned_from_paper(&r.acc);
            f.f32s(&[p.x, p.y, p.z])
                .f32s(&[
                    frames::ned_yaw_from_paper(r.yaw),
                    frames::ned_yaw_rate_from_paper(r.yaw_rate),
                ])
                .f32s(&[v.x, v.y, v.z, a.x, a.y, a.z]);
        }
        3 => {
            let flight = node.flight();
            // PX4 ARMING_STATE_DISARMED 1, ARMED 2.
            let arming = if flight.armed() { 2 } else { 1 };
            let failsafe = node.last_flight_output().is_some_and(|o| o.failsafe);
            f.put(&[arming, nav_state(flight.mode()), failsafe as u8]);
        }
        4 => {
            let b = node.battery()?;
            f.put(&[1])
                .f32s(&[b.voltage_v, b.current_a, b.consumed_mah, b.remaining])
                .f32s(&[b.time_remaining_s.unwrap_or(f32::NAN)])
                .put(&[
                    node.settings().battery.cells.min(255) as u8,
                    match b.warning {
                        BatteryWarning::None => 0,
                        BatteryWarning::Low => 1,
                        BatteryWarning::Critical => 2,
                        BatteryWarning::Emergency => 3,
                    },
                ]);
        }
        5 => {
            let t = node.last_tick()?;
            let c = &t.command;
            f.f32s(&[c.l_x, c.l_y, node.settings().controller.params.stroke])
                .f32s(&[c.thrust, c.m_psi])
                .put(&[t.flags.0]);
        }
        6 => {
            let t = node.last_tick()?;
            let r = node.last_flight_output()?.reference;
            f.f32s(&t.zeta)
                .f32s(&t.error)
                .f32s(&[t.attitude_ref.x, t.attitude_ref.y, t.attitude_ref.z])
                .f32s(&[r.pos.x, r.pos.y, r.pos.z]);
        }
        7..=10 => sample_status(id, node, &mut f)?,
        12 | 13 => sample_commands(id, node, &mut f)?,
        11 => {
            let imu = node.last_imu()?;
            f.f32s(frames::frd_from_flu(&imu.gyro).as_slice())
                .f32s(frames::frd_from_flu(&imu.accel).as_slice());
        }
        _ => return None,
    }
    Some(f)
}

/// What the vehicle was told (the sticks, the mission's progress) into `f`.
fn sample_commands<const Q: usize>(id: u16, node: &Node<Q>, f: &mut Fields) -> Option<()> {
    match id {
        12 => {
            let (s, at_us, fresh) = node.flight().last_sticks(node.now_us())?;
            f.put(&at_us.to_le_bytes()).put(&[fresh as u8, 2]).f32s(&[
                s.roll,
                s.pitch,
                s.yaw,
                2.0 * s.throttle - 1.0,
            ]);
        }
        13 => {
            let run = node.flight().mission();
            let fence_id = node.missions().plans().fence.opaque_id;
            let reached = run.last_reached().map_or(-1, i32::from);
            f.put(&run.opaque_id().to_le_bytes())
                .put(&fence_id.to_le_bytes())
                .put(&reached.to_le_bytes())
                .put(&run.current().to_le_bytes())
                .put(&run.total().to_le_bytes())
                .put(&[
                    (run.state() != MissionState::NoMission) as u8,
                    (run.state() == MissionState::Complete) as u8,
                ]);
        }
        _ => return None,
    }
    Some(())
}

/// The status topics (land detector, estimator, attitude setpoint, outputs) into `f`.
fn sample_status<const Q: usize>(id: u16, node: &Node<Q>, f: &mut Fields) -> Option<()> {
    match id {
        7 => {
            let landed = node.flight().landed_state();
            let code = match landed {
                LandedState::OnGround => 1,
                LandedState::InAir => 2,
                LandedState::Takeoff => 3,
                LandedState::Landing => 4,
            };
            f.put(&[(landed == LandedState::OnGround) as u8, code]);
        }
        8 => {
            let e = node.estimator_status();
            f.f32s(&[
                e.vel_ratio,
                e.pos_horiz_ratio,
                e.pos_vert_ratio,
                e.mag_ratio,
                e.pos_horiz_accuracy,
                e.pos_vert_accuracy,
            ])
            .put(&e.flags.bits().to_le_bytes());
        }
        9 => {
            let t = node.last_tick()?;
            let thrust_max = node.settings().controller.limits.thrust_max;
            let norm = if thrust_max > 0.0 {
                t.command.thrust / thrust_max
            } else {
                0.0
            };
            f.f32s(&frames::ned_quat_from_paper(&t.attitude_ref))
                .f32s(&[0.0, 0.0, -norm]);
        }
        10 => {
            let p = node.actuator_pulses();
            let mut out = [0.0f32; 16];
            for (o, us) in out.iter_mut().zip(p) {
                *o = us as f32;
            }
            f.put(&(p.len() as u32).to_le_bytes()).f32s(&out);
        }
        _ => return None,
    }
    Some(())
}
