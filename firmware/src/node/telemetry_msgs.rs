//! The telemetry messages' contents, built from the node's state (all frame conversions
//! through [`crate::frames`]); [`super::telemetry`] says which go out when.

use super::constants::FLIGHT_SW_VERSION;
use super::modes::px4_custom_mode;
use super::telemetry::Stream;
use super::Node;
use crate::control::clampf;
use crate::flight::{BatteryWarning, LandedState};
use crate::frames;
use crate::link::Priority;
use crate::trajectory::ReferenceSample;
use nalgebra::ComplexField;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::MessageData;

/// Standard gravity [m/s^2]: SCALED_IMU counts acceleration in thousandths of it.
const STANDARD_GRAVITY: f32 = 9.806_65;

/// Nearest whole number (no_std: through nalgebra's libm).
fn round(x: f32) -> f32 {
    ComplexField::round(x)
}

/// The message builders of the streams (and of the one-shot replies that share them).
impl<const Q: usize> Node<Q> {
    pub(super) fn send_stream(&mut self, s: Stream, prio: Priority) {
        match s {
            Stream::Heartbeat => self.emit(prio, Some(self.heartbeat())),
            Stream::SysStatus => self.emit(prio, Some(self.sys_status())),
            Stream::ExtendedSysState => self.emit(prio, Some(self.extended_sys_state())),
            Stream::Attitude => self.emit(prio, Some(self.attitude())),
            Stream::LocalPosition => self.emit(prio, Some(self.local_position())),
            Stream::GlobalPosition => self.emit(prio, Some(self.global_position())),
            Stream::PositionTarget => self.emit(prio, self.position_target()),
            Stream::HomePosition => self.emit(prio, Some(self.home_position())),
            Stream::SmhActuators => self.emit(prio, Some(self.smh_actuators())),
            Stream::SmhController => self.emit(prio, Some(self.smh_controller())),
            Stream::MissionCurrent => self.send_mission_current(),
            Stream::GpsRawInt => self.emit(prio, Some(self.gps_raw_int())),
            Stream::HighresImu => self.emit(prio, self.highres_imu()),
            Stream::AttitudeQuaternion => self.emit(prio, Some(self.attitude_quaternion())),
            Stream::VfrHud => self.emit(prio, Some(self.vfr_hud())),
            Stream::OrbitStatus => self.emit(prio, self.orbit_status()),
            Stream::Altitude => self.emit(prio, Some(self.altitude())),
            Stream::ScaledImu => self.emit(prio, self.scaled_imu()),
            Stream::ServoOutputRaw => self.emit(prio, Some(self.servo_output_raw())),
            Stream::ActuatorOutputStatus => self.emit(prio, Some(self.actuator_output_status())),
            Stream::SystemTime => self.emit(
                prio,
                Some(SYSTEM_TIME_DATA {
                    time_unix_usec: 0,
                    time_boot_ms: self.time_boot_ms(),
                }),
            ),
            Stream::Vibration => self.emit(prio, self.vibration()),
            Stream::Odometry => self.emit(prio, Some(self.odometry())),
            Stream::BatteryStatus => self.emit(prio, self.battery_status()),
            Stream::EstimatorStatus => {
                let m = self
                    .sensors
                    .flies_estimated()
                    .then(|| self.estimator_status());
                self.emit(prio, m)
            }
        }
    }

    /// Queues `msg` at `prio`, if there is one.
    fn emit<M: MessageData>(&mut self, prio: Priority, msg: Option<M>) {
        if let Some(m) = msg {
            self.push_with(prio, &m);
        }
    }

    fn extended_sys_state(&self) -> EXTENDED_SYS_STATE_DATA {
        let landed = match self.last.flight.as_ref().map(|f| f.landed) {
            Some(LandedState::InAir) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            Some(LandedState::Takeoff) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            Some(LandedState::Landing) => MavLandedState::MAV_LANDED_STATE_LANDING,
            _ => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        };
        EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: landed,
        }
    }

    fn attitude(&self) -> ATTITUDE_DATA {
        let a = frames::ned_attitude_from_paper(&self.last.state.eta, &self.last.state.eta_dot);
        ATTITUDE_DATA {
            time_boot_ms: self.time_boot_ms(),
            roll: a.roll,
            pitch: a.pitch,
            yaw: a.yaw,
            rollspeed: a.rollspeed,
            pitchspeed: a.pitchspeed,
            yawspeed: a.yawspeed,
        }
    }

    /// The last GNSS fix as a receiver reports it (position, 1-sigma accuracies, ground
    /// speed and course; satellites unknown: 255); with none, PX4's "no GPS" (fix type 0, no
    /// satellites).
    fn gps_raw_int(&self) -> GPS_RAW_INT_DATA {
        let Some((p, v)) = self.sensors.last.gnss else {
            return GPS_RAW_INT_DATA {
                time_usec: self.now_us,
                eph: u16::MAX,
                epv: u16::MAX,
                vel: u16::MAX,
                cog: u16::MAX,
                fix_type: GpsFixType::GPS_FIX_TYPE_NO_GPS,
                satellites_visible: 0,
                ..Default::default()
            };
        };
        let ned = frames::ned_from_paper(&p.pos);
        let (lat, lon) = self.origin.global_from_ned(ned.x, ned.y);
        let alt = self.origin.alt_mm.saturating_add((-ned.z * 1000.0) as i32);
        let vel = frames::ned_from_paper(&v.vel);
        let cm = |x: f32| clampf(x * 100.0 + 0.5, 0.0, 65_534.0) as u16;
        let cog_deg = nalgebra::RealField::atan2(vel.y, vel.x).to_degrees();
        let cog_deg = if cog_deg < 0.0 {
            cog_deg + 360.0
        } else {
            cog_deg
        };
        GPS_RAW_INT_DATA {
            time_usec: p.t_us,
            lat,
            lon,
            alt,
            eph: cm(p.sigma.x),
            epv: cm(p.sigma.z),
            vel: cm(vel.xy().norm()),
            cog: clampf(cog_deg * 100.0, 0.0, 35_999.0) as u16,
            fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: u8::MAX,
            h_acc: (p.sigma.x * 1000.0).max(0.0) as u32,
            v_acc: (p.sigma.z * 1000.0).max(0.0) as u32,
            vel_acc: (v.sigma.x * 1000.0).max(0.0) as u32,
            ..Default::default()
        }
    }

    /// The last IMU, magnetometer and barometer samples (FRD body axes, as HIL_SENSOR).
    /// The last IMU sample the estimator took (FLU body frame), if any.
    pub fn last_imu(&self) -> Option<crate::estimator::ImuSample> {
        self.sensors.last.imu
    }

    fn highres_imu(&self) -> Option<HIGHRES_IMU_DATA> {
        let last = &self.sensors.last;
        let imu = last.imu?;
        let acc = frames::frd_from_flu(&imu.accel);
        let gyro = frames::frd_from_flu(&imu.gyro);
        // HIGHRES_IMU_UPDATED_FLAGS: bits 0-5 accelerometer and gyro, 6-8 magnetometer, 11
        // pressure altitude.
        let mut flags = 0x3Fu16;
        let mag = match last.mag {
            Some(m) => {
                flags |= 0x7 << 6;
                frames::frd_from_flu(&m.field)
            }
            None => Vector3::zeros(),
        };
        let pressure_alt = match last.height {
            Some(h) => {
                flags |= 1 << 11;
                h.z + self.origin.alt_mm as f32 * 1e-3
            }
            None => 0.0,
        };
        Some(HIGHRES_IMU_DATA {
            time_usec: imu.t_us,
            xacc: acc.x,
            yacc: acc.y,
            zacc: acc.z,
            xgyro: gyro.x,
            ygyro: gyro.y,
            zgyro: gyro.z,
            xmag: mag.x,
            ymag: mag.y,
            zmag: mag.z,
            pressure_alt,
            fields_updated: HighresImuUpdatedFlags::from_bits_truncate(flags),
            ..Default::default()
        })
    }

    /// SCALED_IMU: HIGHRES_IMU's last IMU and magnetometer sample in its integer units (mG,
    /// mrad/s, mgauss; saturated at the i16 range), no temperature (0).
    fn scaled_imu(&self) -> Option<SCALED_IMU_DATA> {
        let h = self.highres_imu()?;
        let i16_of = |v: f32| clampf(v, -32_767.0, 32_767.0) as i16;
        let mg = |a: f32| i16_of(a / STANDARD_GRAVITY * 1000.0);
        let milli = |v: f32| i16_of(v * 1000.0);
        Some(SCALED_IMU_DATA {
            time_boot_ms: (h.time_usec / 1000) as u32,
            xacc: mg(h.xacc),
            yacc: mg(h.yacc),
            zacc: mg(h.zacc),
            xgyro: milli(h.xgyro),
            ygyro: milli(h.ygyro),
            zgyro: milli(h.zgyro),
            xmag: milli(h.xmag),
            ymag: milli(h.ymag),
            zmag: milli(h.zmag),
            temperature: 0,
        })
    }

    /// BATTERY_STATUS as PX4 fills it without cell voltages: the pack voltage split evenly over
    /// `BAT1_N_CELLS` cells (the rest UINT16_MAX), current in cA, consumed mAh, remaining
    /// percent and seconds, the warning level as the charge state; none without a power module.
    fn battery_status(&self) -> Option<BATTERY_STATUS_DATA> {
        let b = self.battery.state()?;
        let cells = self.settings.battery.cells.clamp(1, 10) as usize;
        let per_cell = round(b.voltage_v / cells as f32 * 1000.0);
        let mut voltages = [u16::MAX; 10];
        for v in voltages.iter_mut().take(cells) {
            *v = clampf(per_cell, 0.0, 65_534.0) as u16;
        }
        Some(BATTERY_STATUS_DATA {
            current_consumed: round(b.consumed_mah) as i32,
            energy_consumed: -1,
            temperature: i16::MAX,
            voltages,
            current_battery: clampf(b.current_a * 100.0, -32_000.0, 32_000.0) as i16,
            id: 0,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: round(b.remaining * 100.0) as i8,
            time_remaining: b.time_remaining_s.map_or(0, |t| round(t) as i32),
            fault_bitmask: MavBatteryFault::empty(),
            charge_state: match b.warning {
                BatteryWarning::None => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                BatteryWarning::Low => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
                BatteryWarning::Critical => {
                    MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
                }
                BatteryWarning::Emergency => {
                    MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY
                }
            },
            ..Default::default()
        })
    }

    /// VIBRATION: the accelerometer's vibration levels per FRD axis ([`super::sensors`]) and
    /// the samples the estimator counted as clipped (one IMU: clipping_0); none before an IMU
    /// sample.
    fn vibration(&self) -> Option<VIBRATION_DATA> {
        let imu = self.sensors.last.imu?;
        let v = self.sensors.vibration.levels();
        Some(VIBRATION_DATA {
            time_usec: imu.t_us,
            // Levels are magnitudes: FLU to FRD changes no sign that matters.
            vibration_x: v.x,
            vibration_y: v.y,
            vibration_z: v.z,
            clipping_0: self.sensors.estimator.status().imu.clipped,
            clipping_1: 0,
            clipping_2: 0,
        })
    }

    /// ODOMETRY as PX4 sends it: pose in MAV_FRAME_LOCAL_NED, velocity and rates in the body
    /// (MAV_FRAME_BODY_FRD), the variances on the diagonals: the estimator's 1-sigma squared,
    /// 0 on the given state (a simulator's truth is exact); the rates' variance is not
    /// estimated (0). Estimator type: AUTOPILOT (8, as PX4 marks its EKF's) or NAIVE (1) on the
    /// given state.
    fn odometry(&self) -> ODOMETRY_DATA {
        let s = &self.last.state;
        let p = frames::ned_from_paper(&s.pos);
        let q = frames::ned_quat_from_paper(&s.eta);
        let att = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        let v_body = att.inverse_transform_vector(&frames::ned_from_paper(&s.vel));
        let a = self.attitude();
        let (mut pose, mut twist) = ([0.0f32; 21], [0.0f32; 21]);
        let estimated = self.sensors.flies_estimated();
        if estimated {
            let st = self.sensors.estimator.status();
            // Upper-triangle indices of the diagonal of a 6x6: 0, 6, 11, 15, 18, 20.
            let diag = [0, 6, 11, 15, 18, 20];
            let sq = |x: f32| x * x;
            let (ps, vs, at) = (st.pos_sigma, st.vel_sigma, st.att_sigma);
            for (i, var) in diag.iter().zip([ps.x, ps.y, ps.z, at.x, at.y, at.z]) {
                pose[*i] = sq(var);
            }
            for (i, var) in diag.iter().take(3).zip([vs.x, vs.y, vs.z]) {
                twist[*i] = sq(var);
            }
        }
        let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
        ODOMETRY_DATA {
            time_usec: self.now_us,
            x: p.x,
            y: p.y,
            z: p.z,
            q,
            vx: v_body.x,
            vy: v_body.y,
            vz: v_body.z,
            rollspeed: a.rollspeed,
            pitchspeed: a.pitchspeed,
            yawspeed: a.yawspeed,
            pose_covariance: pose.map(finite),
            velocity_covariance: twist.map(finite),
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter: 0,
            estimator_type: if estimated {
                MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT
            } else {
                MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE
            },
            quality: 0,
        }
    }

    /// ALTITUDE from the state estimate: AMSL (and monotonic: no barometer offset is kept
    /// apart), above the local origin, above home; terrain and clearance unknown (the values
    /// the message defines for that: below -1000, negative).
    fn altitude(&self) -> ALTITUDE_DATA {
        let up = -frames::ned_from_paper(&self.last.state.pos).z;
        let home_up = -frames::ned_from_paper(&self.flight.home()).z;
        let amsl = self.origin.alt_mm as f32 * 1e-3 + up;
        ALTITUDE_DATA {
            time_usec: self.now_us,
            altitude_monotonic: amsl,
            altitude_amsl: amsl,
            altitude_local: up,
            altitude_relative: up - home_up,
            altitude_terrain: -1001.0,
            bottom_clearance: -1.0,
        }
    }

    /// The pulses [us] the outputs are driven with ([`crate::outputs::pulses_us`]: the safe
    /// pulses while disarmed), channels 1-4 in PWM_MAIN order.
    pub fn actuator_pulses(&self) -> [u16; crate::outputs::CHANNELS] {
        self.output_pulses()
    }

    fn output_pulses(&self) -> [u16; crate::outputs::CHANNELS] {
        crate::outputs::pulses_us(
            &self.last.output,
            self.flight.armed(),
            &self.settings.outputs,
        )
    }

    fn servo_output_raw(&self) -> SERVO_OUTPUT_RAW_DATA {
        let p = self.output_pulses();
        SERVO_OUTPUT_RAW_DATA {
            time_usec: self.now_us as u32,
            servo1_raw: p[0],
            servo2_raw: p[1],
            servo3_raw: p[2],
            servo4_raw: p[3],
            port: 0,
            ..Default::default()
        }
    }

    /// As PX4: the output values (here the pulses [us]) of the active channels.
    fn actuator_output_status(&self) -> ACTUATOR_OUTPUT_STATUS_DATA {
        let p = self.output_pulses();
        let mut actuator = [0.0; 32];
        for (a, us) in actuator.iter_mut().zip(p) {
            *a = us as f32;
        }
        ACTUATOR_OUTPUT_STATUS_DATA {
            time_usec: self.now_us,
            active: p.len() as u32,
            actuator,
        }
    }

    /// The orbit being flown as PX4 reports it: the radius signed (positive clockwise), the
    /// centre in MAV_FRAME_GLOBAL (latitude/longitude 1e-7 deg, altitude AMSL).
    fn orbit_status(&self) -> Option<ORBIT_EXECUTION_STATUS_DATA> {
        let (o, _) = self.flight.orbit_status()?;
        let c = frames::ned_from_paper(&Vector3::new(o.centre.x, o.centre.y, o.z));
        let (x, y) = self.origin.global_from_ned(c.x, c.y);
        Some(ORBIT_EXECUTION_STATUS_DATA {
            time_usec: self.now_us,
            radius: if o.clockwise { o.radius } else { -o.radius },
            x,
            y,
            z: self.origin.alt_mm as f32 * 1e-3 - c.z,
            frame: MavFrame::MAV_FRAME_GLOBAL,
        })
    }

    fn attitude_quaternion(&self) -> ATTITUDE_QUATERNION_DATA {
        let a = self.attitude();
        let q = frames::ned_quat_from_paper(&self.last.state.eta);
        ATTITUDE_QUATERNION_DATA {
            time_boot_ms: a.time_boot_ms,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            rollspeed: a.rollspeed,
            pitchspeed: a.pitchspeed,
            yawspeed: a.yawspeed,
            // No rotation between the attitude's frame and the vehicle's.
            repr_offset_q: [1.0, 0.0, 0.0, 0.0],
        }
    }

    /// VFR_HUD as a multicopter fills it: ground speed for both speeds, heading, throttle
    /// (rotor thrust over its maximum), altitude AMSL and climb rate.
    fn vfr_hud(&self) -> VFR_HUD_DATA {
        let ned_vel = frames::ned_from_paper(&self.last.state.vel);
        let speed = ned_vel.xy().norm();
        let g = self.global_position();
        let thr_max = self.settings.controller.limits.thrust_max.max(1e-3);
        VFR_HUD_DATA {
            airspeed: speed,
            groundspeed: speed,
            alt: g.alt as f32 * 1e-3,
            climb: -ned_vel.z,
            heading: (g.hdg / 100).min(359) as i16,
            throttle: clampf(
                self.last.output.command.thrust / thr_max * 100.0,
                0.0,
                100.0,
            ) as u16,
        }
    }

    fn local_position(&self) -> LOCAL_POSITION_NED_DATA {
        let p = frames::ned_from_paper(&self.last.state.pos);
        let v = frames::ned_from_paper(&self.last.state.vel);
        LOCAL_POSITION_NED_DATA {
            time_boot_ms: self.time_boot_ms(),
            x: p.x,
            y: p.y,
            z: p.z,
            vx: v.x,
            vy: v.y,
            vz: v.z,
        }
    }

    /// The reference the controller tracks (none before the first tick).
    fn position_target(&self) -> Option<POSITION_TARGET_LOCAL_NED_DATA> {
        let r = self.last.flight.as_ref()?.reference;
        Some(position_target(&r, self.time_boot_ms()))
    }

    /// Hardware in the loop: queues the reply to a lockstep tick, SMH_ACTUATORS (Critical) with
    /// the output of the last [`Node::tick`] as applied (`t1`, `l_x`, `l_y`, `m_psi`), the
    /// controller's command in the `*_cmd` fields, `time_boot_ms` = tick time / 1000 and
    /// `SMH_LIMIT_FLAGS_HIL_REPLY` set (it tells the reply from the SMH_ACTUATORS stream) and
    /// `SMH_LIMIT_FLAGS_MOTORS_OFF` set when the rotor is off.
    pub fn queue_hil_reply(&mut self) {
        let o = self.last.output;
        let cmd = self.last.tick.map(|t| t.command).unwrap_or(o.command);
        let mut limits = SmhLimitFlags::from_bits_truncate(o.flags.0 as _)
            | SmhLimitFlags::SMH_LIMIT_FLAGS_HIL_REPLY;
        if !o.motors_on {
            limits |= SmhLimitFlags::SMH_LIMIT_FLAGS_MOTORS_OFF;
        }
        let m = SMH_ACTUATORS_DATA {
            time_boot_ms: self.time_boot_ms(),
            t1_cmd: cmd.thrust,
            t1: o.command.thrust,
            l_x_cmd: cmd.l_x,
            l_x: o.command.l_x,
            l_y_cmd: cmd.l_y,
            l_y: o.command.l_y,
            m_psi_cmd: cmd.m_psi,
            m_psi: o.command.m_psi,
            limits,
        };
        self.push_with(Priority::Critical, &m);
    }

    /// ESTIMATOR_STATUS from the estimator's health and innovation test ratios (PX4's
    /// meaning: a ratio above 1 is a rejected fix).
    pub fn estimator_status(&self) -> ESTIMATOR_STATUS_DATA {
        use EstimatorStatusFlags as F;
        let h = self.sensors.estimator().health();
        let st = self.sensors.estimator().status();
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
        let (mode, armed, failsafe) = match &self.last.flight {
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
        // GYRO|ACCEL|MAG|ABS_PRESSURE|GPS|AHRS|BATTERY|PREARM_CHECK (docs/mavlink-wire.md section
        // 4): on the truth all healthy; on the estimate, health from the estimator's; the
        // battery unhealthy from the critical level on.
        let sensors = MavSysStatusSensor::from_bits_truncate(0x1220_002F);
        let mut health = if self.sensors.flies_estimated() {
            self.estimator_health_bits(sensors)
        } else {
            sensors
        };
        let battery = self.battery.state();
        if battery.is_some_and(|b| b.warning >= BatteryWarning::Critical) {
            health.remove(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY);
        }
        let link = self.link_stats();
        let drops = link.drops();
        let total = link.frames_ok.saturating_add(drops).max(1);
        SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: sensors,
            onboard_control_sensors_health: health,
            load: 100,
            // Unknown (UINT16_MAX, -1, -1) without a power module.
            voltage_battery: battery.map_or(u16::MAX, |b| {
                clampf(b.voltage_v * 1000.0, 0.0, 65_534.0) as u16
            }),
            current_battery: battery
                .map_or(-1, |b| clampf(b.current_a * 100.0, -1.0, 32_000.0) as i16),
            battery_remaining: battery.map_or(-1, |b| round(b.remaining * 100.0) as i8),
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
        let h = self.sensors.estimator().health();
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
        let ned = frames::ned_from_paper(&self.last.state.pos);
        let vel = frames::ned_from_paper(&self.last.state.vel);
        let (lat, lon) = self.geo_offset(ned.x, ned.y);
        let yaw = frames::ned_yaw_from_paper(self.last.state.eta.z).to_degrees();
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
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_FTP,
            // "SMH" in the top bytes, then the system id: unique per vehicle of a fleet.
            uid: 0x534D_4800_0000_0000 | self.sysid() as u64,
            flight_sw_version: FLIGHT_SW_VERSION,
            middleware_sw_version: FLIGHT_SW_VERSION,
            product_id: 0x5348,
            ..Default::default()
        }
    }

    pub(super) fn smh_actuators(&self) -> SMH_ACTUATORS_DATA {
        let o = &self.last.output;
        let cmd = self.last.tick.map(|t| t.command).unwrap_or(o.command);
        SMH_ACTUATORS_DATA {
            time_boot_ms: self.time_boot_ms(),
            t1_cmd: cmd.thrust,
            t1: o.command.thrust,
            l_x_cmd: cmd.l_x,
            l_x: self.last.state.servo.map(|s| s.x).unwrap_or(o.command.l_x),
            l_y_cmd: cmd.l_y,
            l_y: self.last.state.servo.map(|s| s.y).unwrap_or(o.command.l_y),
            m_psi_cmd: cmd.m_psi,
            m_psi: o.command.m_psi,
            limits: SmhLimitFlags::from_bits_truncate(o.flags.0 as _),
        }
    }

    pub(super) fn smh_controller(&self) -> SMH_CONTROLLER_DATA {
        let (zeta, error, att) = match &self.last.tick {
            Some(t) => (t.zeta, t.error, t.attitude_ref),
            None => ([0.0; 6], [0.0; 6], Vector3::zeros()),
        };
        let (traj_id, traj_progress) = match self
            .last
            .flight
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
