//! A tick's sensor readings as the frames the HIL bridge writes to a board flying on its
//! estimator, in the vehicle's NED/FRD frames (through `smh_firmware::frames`).
//!
//! Two encodings ([`SensorEncoding`]):
//! - **Standard**: the messages a PX4 simulator sends: a HIL_SENSOR per IMU sample and per
//!   magnetometer or barometer sample, ATT_POS_MOCAP, HIL_GPS; 497 B a tick with the default
//!   motion-capture profile (five IMU HIL_SENSORs of 73 B, the motion capture 132 B with its
//!   covariance).
//! - **Batched** (the default): one SMH_HIL_SENSORS per tick, 146 B, with the IMU samples as
//!   the sensor's 16-bit counts, at most one motion capture, magnetometer and barometer
//!   sample, and the power module's voltage and current (the standard messages have none); anything it cannot carry (GNSS, a second sample of a kind, an IMU sample that is
//!   not a whole count) goes as the standard messages. QEMU's UARTs hand the firmware one byte
//!   at a time, each a round trip between QEMU's threads, so the bytes per tick set the
//!   board's speed (docs/hil.md has the figures).
//!
//! Either way the IMU sample stamped on the tick goes last: it starts the board's tick.

use crate::simulated::battery::BatteryReading;
use crate::simulated::sensors::Reading;
use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_firmware::frames;
use smh_firmware::node::GeoOrigin;

/// How the bridge sends a tick's readings (`sim-bridge hil --hil-sensors`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SensorEncoding {
    /// One SMH_HIL_SENSORS per tick (the standard messages for what it cannot carry).
    #[default]
    Batched,
    /// PX4's messages: HIL_SENSOR per sample, ATT_POS_MOCAP, HIL_GPS.
    Standard,
}

/// IMU samples one SMH_HIL_SENSORS holds.
const BATCH_SAMPLES: usize = 5;

/// The messages for one tick's `readings`, in the order they go on the line.
pub fn tick_messages(
    readings: &[Reading],
    now_us: u64,
    origin: &GeoOrigin,
    encoding: SensorEncoding,
    battery: Option<BatteryReading>,
) -> Vec<HilMessage> {
    if encoding == SensorEncoding::Batched {
        if let Some((mut batch, rest)) = batch(readings, now_us, origin) {
            // PX4's HIL messages have no power module: only the batch carries it.
            if let Some(b) = battery {
                batch.battery_voltage = b.voltage_v as f32;
                batch.battery_current = b.current_a as f32;
                batch.flags |= SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BATTERY;
            }
            let mut out: Vec<HilMessage> =
                rest.into_iter().map(|r| hil_message(r, origin)).collect();
            out.push(HilMessage::Batch(Box::new(batch)));
            return out;
        }
    }
    let is_tick = |r: &Reading| matches!(r, Reading::Imu(s) if s.t_us == now_us);
    readings
        .iter()
        .filter(|r| !is_tick(r))
        .chain(readings.iter().filter(|r| is_tick(r)))
        .map(|r| hil_message(r, origin))
        .collect()
}

/// The tick's SMH_HIL_SENSORS and the readings left for standard messages; `None` when the IMU
/// samples do not fit one (not 1-5 of them, not evenly spaced up to the tick's, not whole
/// counts of one resolution within 16 bits: a saturated or failed sensor, a profile without
/// quantisation).
fn batch<'a>(
    readings: &'a [Reading],
    now_us: u64,
    origin: &GeoOrigin,
) -> Option<(SMH_HIL_SENSORS_DATA, Vec<&'a Reading>)> {
    let imu: Vec<_> = readings
        .iter()
        .filter_map(|r| match r {
            Reading::Imu(s) => Some(s),
            _ => None,
        })
        .collect();
    let last = imu.last()?;
    if imu.len() > BATCH_SAMPLES || last.t_us != now_us {
        return None;
    }
    let period = match imu.as_slice() {
        [a, b, ..] => b.t_us.checked_sub(a.t_us)?,
        _ => 0,
    };
    let period_us = u16::try_from(period).ok()?;
    let [gyro_lsb, accel_lsb] = last.lsb;
    let mut m = SMH_HIL_SENSORS_DATA {
        time_usec: now_us,
        gyro_lsb: gyro_lsb as f32,
        accel_lsb: accel_lsb as f32,
        period_us,
        count: imu.len() as u8,
        ..Default::default()
    };
    for (i, s) in imu.iter().enumerate() {
        let back = (imu.len() - 1 - i) as u64 * period;
        if s.t_us + back != now_us || s.lsb != last.lsb {
            return None;
        }
        let g = counts(&frames::frd_from_flu(&s.gyro), gyro_lsb)?;
        let a = counts(&frames::frd_from_flu(&s.accel), accel_lsb)?;
        m.gyro[3 * i..3 * i + 3].copy_from_slice(&g);
        m.accel[3 * i..3 * i + 3].copy_from_slice(&a);
    }
    let mut rest = Vec::new();
    let mut flags = SmhHilSensorsFlags::empty();
    // The age of a reading of kind `flag`, claiming the batch's slot for it; `None` when the
    // slot is taken or the reading is too old (or stamped ahead) for a u16 age.
    let mut slot = |flag: SmhHilSensorsFlags, t_us: u64| {
        let age = now_us.checked_sub(t_us).and_then(|a| u16::try_from(a).ok());
        let age = age.filter(|_| !flags.contains(flag))?;
        flags |= flag;
        Some(age)
    };
    for r in readings {
        match *r {
            Reading::Imu(_) => {}
            Reading::Mocap {
                t_us,
                pos,
                yaw,
                pos_sigma,
                yaw_sigma,
            } => match slot(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MOCAP, t_us) {
                Some(age) => {
                    m.mocap_age_us = age;
                    m.mocap_pos = frames::ned_from_paper(&pos.map(|c| c as f32)).into();
                    m.mocap_yaw = frames::ned_yaw_from_paper(yaw as f32);
                    m.mocap_pos_sigma = pos_sigma as f32;
                    m.mocap_yaw_sigma = yaw_sigma as f32;
                }
                None => rest.push(r),
            },
            Reading::Mag { t_us, field } => {
                match slot(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MAG, t_us) {
                    Some(age) => {
                        m.mag_age_us = age;
                        m.mag = frames::frd_from_flu(&field.map(|c| c as f32)).into();
                    }
                    None => rest.push(r),
                }
            }
            Reading::Baro { t_us, height, .. } => {
                match slot(SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BARO, t_us) {
                    Some(age) => {
                        m.baro_age_us = age;
                        m.pressure_alt = pressure_alt(origin, height);
                    }
                    None => rest.push(r),
                }
            }
            Reading::Gps { .. } => rest.push(r),
        }
    }
    m.flags = flags;
    Some((m, rest))
}

/// HIL_SENSOR's pressure altitude [m] (AMSL) of a barometric height above `origin`.
fn pressure_alt(origin: &GeoOrigin, height: f64) -> f32 {
    (origin.alt_mm as f64 * 1e-3 + height) as f32
}

/// A vector of whole multiples of `lsb` as its 16-bit counts (`None` if any is not one).
fn counts(v: &Vector3<f64>, lsb: f64) -> Option<[i16; 3]> {
    if lsb.is_nan() || lsb <= 0.0 || lsb as f32 <= 0.0 {
        return None;
    }
    let mut c = [0i16; 3];
    for (k, x) in c.iter_mut().zip(v.iter()) {
        let n = (x / lsb).round();
        // The sensor model quantises as `(x / lsb).round() * lsb`: a whole count is that
        // product exactly.
        if n * lsb != *x || n.abs() > i16::MAX as f64 {
            return None;
        }
        *k = n as i16;
    }
    Some(c)
}

/// A sensor reading as the standard HIL message a PX4 simulator sends.
pub enum HilMessage {
    Sensor(HIL_SENSOR_DATA),
    Mocap(ATT_POS_MOCAP_DATA),
    Gps(HIL_GPS_DATA),
    /// One tick's IMU samples with a motion capture, magnetometer and barometer sample.
    Batch(Box<SMH_HIL_SENSORS_DATA>),
}

/// HIL_SENSOR_UPDATED_FLAGS bits: accelerometer and gyro (0-5), magnetometer (6-8),
/// pressure altitude (11).
const HIL_IMU_BITS: u32 = 0x3F;
const HIL_MAG_BITS: u32 = 0x7 << 6;
const HIL_BARO_BITS: u32 = 1 << 11;

/// One reading in the vehicle's (NED, FRD) frames. Motion capture measures position and yaw
/// here (the quaternion carries the yaw; roll and pitch zero, their variance NaN: unmeasured).
pub fn hil_message(r: &Reading, origin: &GeoOrigin) -> HilMessage {
    let v = |x: &Vector3<f64>| x.map(|c| c as f32);
    let sensor = |t_us: u64, bits: u32| HIL_SENSOR_DATA {
        time_usec: t_us,
        fields_updated: HilSensorUpdatedFlags::from_bits_truncate(bits),
        ..Default::default()
    };
    match r {
        Reading::Imu(s) => {
            let a = frames::frd_from_flu(&v(&s.accel));
            let g = frames::frd_from_flu(&v(&s.gyro));
            HilMessage::Sensor(HIL_SENSOR_DATA {
                xacc: a.x,
                yacc: a.y,
                zacc: a.z,
                xgyro: g.x,
                ygyro: g.y,
                zgyro: g.z,
                ..sensor(s.t_us, HIL_IMU_BITS)
            })
        }
        Reading::Mag { t_us, field } => {
            let m = frames::frd_from_flu(&v(field));
            HilMessage::Sensor(HIL_SENSOR_DATA {
                xmag: m.x,
                ymag: m.y,
                zmag: m.z,
                ..sensor(*t_us, HIL_MAG_BITS)
            })
        }
        Reading::Baro { t_us, height, .. } => HilMessage::Sensor(HIL_SENSOR_DATA {
            pressure_alt: pressure_alt(origin, *height),
            ..sensor(*t_us, HIL_BARO_BITS)
        }),
        Reading::Mocap {
            t_us,
            pos,
            yaw,
            pos_sigma,
            yaw_sigma,
        } => {
            let ned = frames::ned_from_paper(&v(pos));
            let mut covariance = [0.0f32; 21];
            let pv = (*pos_sigma * *pos_sigma) as f32;
            covariance[0] = pv;
            covariance[6] = pv;
            covariance[11] = pv;
            covariance[15] = f32::NAN;
            covariance[18] = f32::NAN;
            covariance[20] = (*yaw_sigma * *yaw_sigma) as f32;
            HilMessage::Mocap(ATT_POS_MOCAP_DATA {
                time_usec: *t_us,
                q: frames::ned_quat_from_paper(&Vector3::new(0.0, 0.0, *yaw as f32)),
                x: ned.x,
                y: ned.y,
                z: ned.z,
                covariance,
            })
        }
        Reading::Gps {
            t_us,
            pos,
            vel,
            h_sigma,
            v_sigma,
            ..
        } => {
            let ned = frames::ned_from_paper(&v(pos));
            let (lat, lon) = origin.global_from_ned(ned.x, ned.y);
            let vn = frames::ned_from_paper(&v(vel));
            let cm = |x: f32| (x * 100.0).round().clamp(-32_000.0, 32_000.0) as i16;
            HilMessage::Gps(HIL_GPS_DATA {
                time_usec: *t_us,
                fix_type: 3,
                lat,
                lon,
                alt: origin
                    .alt_mm
                    .saturating_add((-ned.z * 1000.0).round() as i32),
                // The 1-sigma errors [cm] (the field is a DOP * 100 elsewhere; the bridge and
                // the firmware agree on this use).
                eph: (h_sigma * 100.0).round().clamp(1.0, 65_534.0) as u16,
                epv: (v_sigma * 100.0).round().clamp(1.0, 65_534.0) as u16,
                vel: (vn.xy().norm() * 100.0).round().min(65_534.0) as u16,
                vn: cm(vn.x),
                ve: cm(vn.y),
                vd: cm(vn.z),
                cog: 65_535,
                satellites_visible: 12,
                ..Default::default()
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulated::sensors::ImuReading;
    use smh_firmware::link::Encoder;

    const LSB: [f64; 2] = [
        2000.0 * std::f64::consts::PI / 180.0 / 32768.0,
        16.0 * 9.80665 / 32768.0,
    ];
    const TICK: u64 = 1_000_000;

    /// Sample `i` of the tick (i = 4 is the tick's), whole counts of [`LSB`].
    fn imu(i: u64) -> Reading {
        let c = |n: f64, lsb: f64| n * lsb;
        Reading::Imu(ImuReading {
            t_us: TICK - (4 - i) * 2_000,
            gyro: Vector3::new(c(3.0 + i as f64, LSB[0]), c(-7.0, LSB[0]), c(0.0, LSB[0])),
            accel: Vector3::new(
                c(1.0, LSB[1]),
                c(-2.0, LSB[1]),
                c(2048.0 + i as f64, LSB[1]),
            ),
            lsb: LSB,
        })
    }

    fn tick_readings() -> Vec<Reading> {
        let mut r: Vec<_> = (0..4).map(imu).collect();
        r.push(Reading::Mocap {
            t_us: TICK - 8_000,
            pos: Vector3::new(1.0, -2.0, 3.0),
            yaw: -0.5,
            pos_sigma: 0.001,
            yaw_sigma: 0.01,
        });
        r.push(Reading::Mag {
            t_us: TICK - 4_000,
            field: Vector3::new(0.21, 0.0, -0.42),
        });
        r.push(Reading::Baro {
            t_us: TICK - 6_000,
            height: 2.5,
            sigma: 0.1,
        });
        r.push(imu(4));
        r
    }

    fn only_batch(m: &[HilMessage]) -> &SMH_HIL_SENSORS_DATA {
        match m {
            [HilMessage::Batch(b)] => b,
            _ => panic!("not one batch: {} messages", m.len()),
        }
    }

    #[test]
    fn a_default_tick_is_one_146_byte_frame_carrying_every_sample() {
        let origin = GeoOrigin::default();
        let msgs = tick_messages(
            &tick_readings(),
            TICK,
            &origin,
            SensorEncoding::Batched,
            Some(BatteryReading {
                voltage_v: 12.25,
                current_a: 11.5,
            }),
        );
        let b = only_batch(&msgs);
        let mut out = [0u8; 300];
        assert_eq!(Encoder::new(250, 1).encode(b, &mut out), Some(146));
        assert_eq!((b.battery_voltage, b.battery_current), (12.25, 11.5));
        assert_eq!((b.time_usec, b.count, b.period_us), (TICK, 5, 2_000));
        // FRD counts: y and z flipped from FLU.
        assert_eq!(b.gyro[..3], [3, 7, 0]);
        assert_eq!(b.gyro[12..], [7, 7, 0]);
        assert_eq!(b.accel[12..], [1, 2, -2052]);
        assert_eq!((b.gyro_lsb, b.accel_lsb), (LSB[0] as f32, LSB[1] as f32));
        assert_eq!(b.flags.bits(), 15);
        assert_eq!(
            (b.mocap_age_us, b.mag_age_us, b.baro_age_us),
            (8_000, 4_000, 6_000)
        );
        assert_eq!(b.mocap_pos, [1.0, 2.0, -3.0]);
        assert_eq!(b.mocap_yaw, 0.5);
        assert_eq!(b.mag, [0.21, 0.0, 0.42]);
        assert_eq!(b.pressure_alt, (origin.alt_mm as f64 * 1e-3 + 2.5) as f32);
        // The standard encoding of the same tick: eight messages, 490 B, the tick's IMU last.
        let std = tick_messages(
            &tick_readings(),
            TICK,
            &origin,
            SensorEncoding::Standard,
            None,
        );
        let sizes: Vec<usize> = std
            .iter()
            .map(|m| match m {
                HilMessage::Sensor(m) => Encoder::new(250, 1).encode(m, &mut out).unwrap(),
                HilMessage::Mocap(m) => Encoder::new(250, 1).encode(m, &mut out).unwrap(),
                _ => panic!("standard messages only"),
            })
            .collect();
        // Five IMU HIL_SENSORs (73 B: the zero id and flag bytes trimmed), the motion capture
        // with its covariance, the magnetometer and the barometer.
        assert_eq!(sizes, [73, 73, 73, 73, 132, 74, 74, 73]);
        assert!(matches!(std.last(), Some(HilMessage::Sensor(s)) if s.time_usec == TICK));
    }

    #[test]
    fn what_a_batch_cannot_carry_goes_first_as_the_standard_messages() {
        let mut r = tick_readings();
        // A second motion-capture fix and a GNSS fix.
        r.insert(
            1,
            Reading::Mocap {
                t_us: TICK - 3_000,
                pos: Vector3::zeros(),
                yaw: 0.0,
                pos_sigma: 0.001,
                yaw_sigma: 0.01,
            },
        );
        r.push(Reading::Gps {
            t_us: TICK - 100_000,
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            h_sigma: 0.5,
            v_sigma: 0.8,
            vel_sigma: 0.1,
        });
        let msgs = tick_messages(
            &r,
            TICK,
            &GeoOrigin::default(),
            SensorEncoding::Batched,
            None,
        );
        assert_eq!(msgs.len(), 3);
        // The first fix to arrive in the batch (3 ms old), the other two before it.
        assert!(matches!(&msgs[0], HilMessage::Mocap(m) if m.time_usec == TICK - 8_000));
        assert!(matches!(&msgs[1], HilMessage::Gps(_)));
        assert!(matches!(&msgs[2], HilMessage::Batch(b) if b.mocap_age_us == 3_000));
    }

    #[test]
    fn imu_samples_that_are_not_whole_counts_within_16_bits_go_as_hil_sensor() {
        let origin = GeoOrigin::default();
        let standard = |r: &[Reading]| {
            let m = tick_messages(r, TICK, &origin, SensorEncoding::Batched, None);
            !m.iter().any(|m| matches!(m, HilMessage::Batch(_)))
        };
        assert!(!standard(&tick_readings()));
        let with = |f: &dyn Fn(&mut ImuReading)| {
            let mut r = tick_readings();
            if let Reading::Imu(s) = &mut r[2] {
                f(s);
            }
            r
        };
        // Off the grid, unquantised, NaN, saturated (+full range is count 32768).
        assert!(standard(&with(&|s| s.gyro.x += 1e-6)));
        assert!(standard(&with(&|s| s.lsb = [0.0, 0.0])));
        assert!(standard(&with(&|s| s.accel.y = f64::NAN)));
        assert!(standard(&with(&|s| s.accel.z = 32768.0 * LSB[1])));
        // Uneven spacing; six samples; no sample at the tick's time.
        assert!(standard(&with(&|s| s.t_us += 1)));
        let mut six = tick_readings();
        six.insert(0, imu(0));
        if let Reading::Imu(s) = &mut six[0] {
            s.t_us -= 2_000;
        }
        assert!(standard(&six));
        let m = tick_messages(
            &tick_readings(),
            TICK + 10_000,
            &origin,
            SensorEncoding::Batched,
            None,
        );
        assert!(!m.iter().any(|m| matches!(m, HilMessage::Batch(_))));
        // Fewer samples than five (a lost IMU sample) still fit, evenly spaced up to the tick.
        let r: Vec<_> = tick_readings().into_iter().skip(2).collect();
        let b = tick_messages(&r, TICK, &origin, SensorEncoding::Batched, None);
        assert_eq!(
            b.iter()
                .filter(|m| matches!(m, HilMessage::Batch(b) if b.count == 3))
                .count(),
            1
        );
    }
}
