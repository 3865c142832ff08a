//! The flight controller as the SITL loop sees it: linked in (SITL) or behind a serial line
//! (HIL, `crate::hil`). Either way it is the firmware's node: MAVLink bytes in and out, one
//! lockstep tick per 10 ms of simulated time.

use crate::ftp_files::DirFiles;
use crate::simulated::closed_loop::{StateSource, VehicleInput};
use crate::simulated::sensors::Reading;
use nalgebra::Vector3;
use smh_firmware::estimator::Estimator;
use smh_firmware::ftp::NoFiles;
use smh_firmware::link::ParserStats;
use smh_firmware::node::failure::{InjectError, Injection, Sensor, TYPE_NAMES, UNIT_NAMES};
use smh_firmware::node::sensors::Measurement;
use smh_firmware::node::{ActuatorOutput, GeoOrigin, Node, NodeStats};
use smh_firmware::params::Settings;
use smh_firmware::{estimator, ReferenceSample, TickOutput, VehicleState};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// No method has a default: a wrapper (`PersistentVehicle`) that forgot to pass one through
/// would silently answer the default instead of the vehicle's (it happened once).
pub trait Vehicle {
    /// A datagram from a ground-station link (index into the UDP links).
    fn receive(&mut self, link: usize, datagram: &[u8], now_us: u64);
    /// One lockstep controller tick at `input.now_us`: the vehicle flies on the truth or on
    /// its estimator fed with `input.readings`, as it was built to.
    fn tick(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String>;
    /// Moves outgoing MAVLink bytes (whole frames) into `out`; returns the bytes written
    /// (0 = nothing pending). `out` is at least 1500 bytes.
    fn transmit(&mut self, out: &mut [u8]) -> usize;
    /// The frames `transmit` wrote (for link 0) made ready for another `link` (signed again
    /// with that link's id when the vehicle signs); returns the bytes written into `out`
    /// (as long as `frames`). A HIL board signs for its one link itself: [`copy_frames`].
    fn reseal(&mut self, link: usize, frames: &[u8], out: &mut [u8]) -> usize;
    /// The reference and controller signals of the last tick, when the controller runs in this
    /// process (for the logs; a HIL vehicle reports them only through its telemetry).
    fn signals(&self) -> Option<(ReferenceSample, TickOutput)>;
    /// The state estimate the last tick flew on, when the vehicle runs in this process and
    /// flies on its estimator (for the logs, beside the truth).
    fn estimate(&self) -> Option<VehicleState>;
    /// The node's counters and its parsers' (summed over the links), when the node runs in
    /// this process (a HIL board reports its drops only through SYS_STATUS).
    fn counters(&self) -> Option<(NodeStats, ParserStats)>;
    /// Bytes of lockstep input written to the flight controller (states or sensor frames),
    /// when it is on a serial line (a HIL board).
    fn lockstep_bytes(&self) -> Option<u64>;
    /// Injects a failure as the operator (`--fault`), whatever `SYS_FAILURE_EN` says; only a
    /// vehicle in this process can (a board takes MAV_CMD_INJECT_FAILURE over its link).
    fn inject_failure(&mut self, injection: &Injection) -> Result<(), String>;
}

/// [`Vehicle::reseal`] of a vehicle that does not sign per link: `frames` copied into `out`.
pub fn copy_frames(frames: &[u8], out: &mut [u8]) -> usize {
    let n = frames.len().min(out.len());
    out[..n].copy_from_slice(&frames[..n]);
    n
}

/// A failure injected at a simulated time: `--fault UNIT:TYPE[:INSTANCE]@T_S` in PX4's
/// `failure` command vocabulary, e.g. `gps:off@12`, `motor:off:1@5`, `servo:stuck:2@20`,
/// `vio:ok@30`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultEvent {
    /// Simulated time from the start of the session [us].
    pub at_us: u64,
    pub injection: Injection,
}

/// `--fault` events not yet injected, taken in time order.
#[derive(Clone, Debug, Default)]
pub struct PendingFaults {
    /// Latest first: the next one due is at the end.
    events: Vec<FaultEvent>,
}

impl PendingFaults {
    pub fn new(events: &[FaultEvent]) -> Self {
        let mut events = events.to_vec();
        events.sort_by_key(|e| std::cmp::Reverse(e.at_us));
        PendingFaults { events }
    }

    /// The next injection due at `now_us` (call until `None`).
    pub fn next_due(&mut self, now_us: u64) -> Option<Injection> {
        if self.events.last()?.at_us <= now_us {
            self.events.pop().map(|e| e.injection)
        } else {
            None
        }
    }
}

impl FaultEvent {
    pub fn parse(s: &str) -> Result<FaultEvent, String> {
        let names =
            |table: &[(&str, u8)]| table.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ");
        let (what, at) = s.split_once('@').ok_or_else(|| {
            format!("expected UNIT:TYPE[:INSTANCE]@SECONDS (e.g. gps:off@12), got `{s}`")
        })?;
        let t: f64 = at
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0 && *t < 1e9)
            .ok_or_else(|| format!("time `{at}` is not a number of seconds >= 0"))?;
        let parts: Vec<&str> = what.split(':').map(str::trim).collect();
        let (unit, kind, instance) = match parts[..] {
            [u, k] => (u, k, 0),
            [u, k, i] => (
                u,
                k,
                i.parse::<u8>()
                    .map_err(|_| format!("instance `{i}` is not a number 0-255"))?,
            ),
            _ => return Err(format!("expected UNIT:TYPE[:INSTANCE]@SECONDS, got `{s}`")),
        };
        let injection = match Injection::from_names(unit, kind, instance) {
            None if !UNIT_NAMES.iter().any(|(n, _)| *n == unit) => {
                return Err(format!(
                    "unknown unit `{unit}` (units: {})",
                    names(&UNIT_NAMES)
                ))
            }
            None => {
                return Err(format!(
                    "unknown type `{kind}` (types: {})",
                    names(&TYPE_NAMES)
                ))
            }
            Some(Err(InjectError::Unsupported)) => {
                return Err(format!(
                    "`{unit}:{kind}` is not a failure this vehicle simulates"
                ))
            }
            Some(Err(InjectError::BadInstance)) => {
                return Err(format!("`{unit}` has no instance {instance}"))
            }
            Some(Ok(i)) => i,
        };
        Ok(FaultEvent {
            at_us: (t * 1e6).round() as u64,
            injection,
        })
    }
}

/// The firmware's node linked into the simulator.
///
/// Clocks: the node's flight logic runs on simulated time (`now_us`); the link clock given to
/// its offboard watchdog is the wall clock since start, so a client streaming setpoints on the
/// wall clock does not trip the failsafe when the simulation runs faster than real time.
pub struct InProcess {
    pub node: Node,
    wall_start: Instant,
    source: StateSource,
    measurements: Vec<Measurement>,
    /// What the node was built with, for a reboot.
    boot: (u8, GeoOrigin, Settings),
    /// An accepted PREFLIGHT_REBOOT_SHUTDOWN: the node is rebuilt once its queue (the ACK,
    /// "Rebooting") has gone out.
    pending_reboot: bool,
    /// The MAVLink FTP root (the data directory); none: an empty, read-only root.
    files: Option<DirFiles>,
}

impl InProcess {
    /// A vehicle flying on the truth.
    pub fn new(sysid: u8, origin: GeoOrigin, settings: Settings) -> Self {
        Self::with_state(sysid, origin, settings, StateSource::Truth)
    }

    /// A vehicle flying on the truth or on its estimator.
    pub fn with_state(
        sysid: u8,
        origin: GeoOrigin,
        settings: Settings,
        source: StateSource,
    ) -> Self {
        InProcess {
            node: Self::boot_node(sysid, origin, settings, source),
            wall_start: Instant::now(),
            source,
            measurements: Vec::new(),
            boot: (sysid, origin, settings),
            files: None,
            pending_reboot: false,
        }
    }

    fn boot_node(sysid: u8, origin: GeoOrigin, settings: Settings, source: StateSource) -> Node {
        let mut node = Node::new(sysid, origin, settings);
        if source == StateSource::Estimated {
            node.fly_on_estimator();
        }
        // PREFLIGHT_REBOOT_SHUTDOWN: this host rebuilds the node (`reboot`).
        node.enable_reboot();
        node
    }

    /// Reboots the flight controller: a new node as at boot (what it had in RAM is gone; a
    /// `PersistentVehicle` loads its records into it again).
    pub fn reboot(&mut self) {
        let (sysid, origin, settings) = self.boot;
        self.node = Self::boot_node(sysid, origin, settings, self.source);
    }

    /// Whether a reboot is due now (accepted, and the old node's queue sent); once.
    pub fn take_due_reboot(&mut self) -> bool {
        let due = self.pending_reboot && !self.node.has_output();
        if due {
            self.pending_reboot = false;
        }
        due
    }

    /// MAVLink FTP serves `root` from now on.
    pub fn serve_files(&mut self, root: &std::path::Path) {
        self.files = Some(DirFiles::new(root));
    }

    /// One tick, without acting on a reboot request (see `Vehicle::tick`).
    pub fn step(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String> {
        let out = self.step_node(input);
        match self.files.as_mut() {
            Some(files) => self.node.serve_ftp(files),
            None => self.node.serve_ftp(&mut NoFiles),
        }
        out
    }

    fn step_node(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String> {
        self.link_clock();
        if let Some(b) = input.battery {
            self.node
                .push_battery(b.voltage_v as f32, b.current_a as f32);
        }
        match self.source {
            StateSource::Truth => Ok(self.node.tick(input.now_us, &input.truth)),
            StateSource::Estimated => {
                for r in &input.readings {
                    self.measurements.clear();
                    measurements_of(r, &mut self.measurements);
                    for m in &self.measurements {
                        self.node.push_measurement(sensor_of(r), m);
                    }
                }
                Ok(self.node.tick_estimated(input.now_us, input.truth.servo))
            }
        }
    }

    fn link_clock(&mut self) {
        let us = self.wall_start.elapsed().as_micros() as u64;
        self.node.set_link_clock(us);
        // The host's real time keeps the signing clock with the clients' (pymavlink and
        // MAVProxy sign with the Unix time).
        self.node.set_signing_time(unix_now_us());
    }
}

impl Vehicle for InProcess {
    fn receive(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        self.link_clock();
        self.node.receive_datagram(link, datagram, now_us);
    }

    fn tick(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String> {
        let out = self.step(input);
        // The tick's ACK and "Rebooting" go out with the old node's queue first.
        if self.node.take_reboot_request() {
            self.pending_reboot = true;
        }
        out
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        let n = self.node.transmit(out);
        if n == 0 && self.take_due_reboot() {
            self.reboot();
        }
        n
    }

    fn reseal(&mut self, link: usize, frames: &[u8], out: &mut [u8]) -> usize {
        self.node.reseal(link, frames, out)
    }

    fn signals(&self) -> Option<(ReferenceSample, TickOutput)> {
        let f = self.node.last_flight_output()?;
        Some((f.reference, *self.node.last_tick()?))
    }

    fn estimate(&self) -> Option<VehicleState> {
        self.node.flies_estimated().then(|| *self.node.last_state())
    }

    fn counters(&self) -> Option<(NodeStats, ParserStats)> {
        Some((self.node.stats(), self.node.link_stats()))
    }

    fn lockstep_bytes(&self) -> Option<u64> {
        None
    }
    fn inject_failure(&mut self, injection: &Injection) -> Result<(), String> {
        self.node.inject_failure(injection);
        Ok(())
    }
}

/// Microseconds since the Unix epoch, now (0 if the system clock is before 1970): the
/// signing clock, and the tlogs' timestamps.
pub fn unix_now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// The sensor a simulated reading comes from (what an injected failure acts on).
pub fn sensor_of(r: &Reading) -> Sensor {
    match r {
        Reading::Imu(_) => Sensor::Imu,
        Reading::Mocap { .. } => Sensor::Vio,
        Reading::Gps { .. } => Sensor::Gps,
        Reading::Baro { .. } => Sensor::Baro,
        Reading::Mag { .. } => Sensor::Mag,
    }
}

/// A simulated sensor reading as the vehicle's drivers deliver it to the estimator (f32,
/// paper frame, stamped when taken): one reading may be several samples (motion capture:
/// position and yaw; GNSS: position and velocity).
pub fn measurements_of(r: &Reading, out: &mut Vec<Measurement>) {
    let v = |x: &Vector3<f64>| x.map(|c| c as f32);
    match r {
        Reading::Imu(s) => out.push(Measurement::Imu(estimator::ImuSample {
            t_us: s.t_us,
            gyro: v(&s.gyro),
            accel: v(&s.accel),
        })),
        Reading::Mocap {
            t_us,
            pos,
            yaw,
            pos_sigma,
            yaw_sigma,
        } => {
            out.push(Measurement::Position(estimator::PositionFix {
                t_us: *t_us,
                pos: v(pos),
                sigma: Vector3::repeat(*pos_sigma as f32),
            }));
            out.push(Measurement::Yaw(estimator::YawFix {
                t_us: *t_us,
                psi: *yaw as f32,
                sigma: *yaw_sigma as f32,
            }));
        }
        Reading::Gps {
            t_us,
            pos,
            vel,
            h_sigma,
            v_sigma,
            vel_sigma,
        } => {
            let (h, vs) = (*h_sigma as f32, *v_sigma as f32);
            out.push(Measurement::Position(estimator::PositionFix {
                t_us: *t_us,
                pos: v(pos),
                sigma: Vector3::new(h, h, vs),
            }));
            out.push(Measurement::Velocity(estimator::VelocityFix {
                t_us: *t_us,
                vel: v(vel),
                sigma: Vector3::repeat(*vel_sigma as f32),
            }));
        }
        Reading::Baro {
            t_us,
            height,
            sigma,
        } => out.push(Measurement::Height(estimator::HeightFix {
            t_us: *t_us,
            z: *height as f32,
            sigma: *sigma as f32,
        })),
        Reading::Mag { t_us, field } => out.push(Measurement::Mag(estimator::MagSample {
            t_us: *t_us,
            field: v(field),
        })),
    }
}

/// The estimator's counters as JSON (reports, `--json`).
pub fn estimator_counters(e: &Estimator) -> serde_json::Value {
    let s = e.status();
    let fix = |c: &estimator::FixCounters| {
        serde_json::json!({
            "accepted": c.accepted, "refused": c.refused, "dropped": c.dropped,
            "fused": c.fused, "rejected": c.rejected, "resets": c.resets,
        })
    };
    let v3 = |v: &Vector3<f32>| [v.x as f64, v.y as f64, v.z as f64];
    serde_json::json!({
        "imu": {
            "accepted": s.imu.accepted,
            "refused_non_finite": s.imu.refused_non_finite,
            "refused_time_order": s.imu.refused_time_order,
            "refused_frozen": s.imu.refused_frozen,
            "gaps": s.imu.gaps,
            "clipped": s.imu.clipped,
        },
        "position": fix(&s.pos),
        "velocity": fix(&s.vel),
        "yaw": fix(&s.yaw),
        "height": fix(&s.height),
        "mag": fix(&s.mag),
        "numerical_resets": s.numerical_resets,
        "alignments": s.alignments,
        "gyro_bias_rad_s": v3(&s.gyro_bias),
        "accel_bias_m_s2": v3(&s.accel_bias),
    })
}
