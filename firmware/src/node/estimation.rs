//! The node's sensing methods for its host: samples in, the on-board estimator, and the
//! controller tick flown on the estimate ([`super::sensors`] holds the sensing path itself).

use super::failure::Sensor;
use super::sensors::{Estimator, Measurement, SampleCheck};
use super::Node;
use crate::flight::GroundHint;
use crate::outputs::ActuatorOutput;
use crate::VehicleState;
use nalgebra::{Vector2, Vector3};

impl<const Q: usize> Node<Q> {
    /// One power-module sample (pack voltage [V], current [A]) at the node's time, to the
    /// battery monitor and its warning level to the flight manager; false when ignored (not
    /// finite, or not after the last).
    pub fn push_battery(&mut self, voltage: f32, current: f32) -> bool {
        super::battery::feed(
            &mut self.battery,
            &mut self.flight,
            &self.settings.battery,
            self.now_us,
            (voltage, current),
            self.failures.of(super::failure::Unit::Battery).is_some(),
        )
    }

    /// The battery monitor's state, once a power module has reported.
    pub fn battery(&self) -> Option<&super::battery::BatteryState> {
        self.battery.state()
    }

    /// Feeds one sample of `sensor` to the estimator, as an injected failure of the sensor
    /// leaves it (`None`: the failed sensor delivered nothing); refusals (NaN, frozen, out of
    /// order) are counted by the estimator and reported at most once a second as a STATUSTEXT.
    pub fn push_measurement(&mut self, sensor: Sensor, m: &Measurement) -> Option<SampleCheck> {
        let mut out = self.out.outbox(self.now_us);
        self.sensors.push(sensor, m, &mut self.failures, &mut out)
    }

    /// The on-board estimator (status, health).
    pub fn estimator(&self) -> &Estimator {
        &self.sensors.estimator
    }

    /// The estimator itself (a board's boot benchmark; tests).
    pub fn estimator_mut(&mut self) -> &mut Estimator {
        &mut self.sensors.estimator
    }

    /// From now on the vehicle flies on its estimator: arming waits for a valid estimate. Called
    /// by a caller that knows it (SITL); a board switches on its first HIL_SENSOR.
    pub fn fly_on_estimator(&mut self) {
        if self.sensors.start_estimating() {
            self.flight.require_navigation();
        }
    }

    /// Whether the last tick flew on the estimate (rather than on a given state).
    pub fn flies_estimated(&self) -> bool {
        self.sensors.estimated
    }

    /// One controller tick on the estimate: the estimator predicts with the IMU samples pushed
    /// since the last tick and fuses the fixes, its health goes to the flight manager (no valid
    /// estimate: arming refused, landing if in the air), then [`Node::tick`] with it. `servo`
    /// is the servo-position measurement, if the hardware has one.
    pub fn tick_estimated(&mut self, now_us: u64, servo: Option<Vector2<f32>>) -> ActuatorOutput {
        self.fly_on_estimator();
        let estimator = &mut self.sensors.estimator;
        estimator.update(now_us);
        let nav_ok = !estimator.failsafe() && estimator.estimate().is_some();
        self.flight.set_navigation(now_us, nav_ok);
        let hint = self.ground_hint(now_us);
        self.flight.set_ground_hint(hint);
        let state = match self.sensors.estimator.estimate() {
            Some(e) => VehicleState {
                pos: e.pos,
                vel: e.vel,
                eta: e.eta,
                eta_dot: e.eta_dot,
                servo,
            },
            // Not aligned yet (or lost): the last state, at rest; the flight manager keeps the
            // vehicle disarmed or lands it.
            None => VehicleState {
                vel: Vector3::zeros(),
                eta_dot: Vector3::zeros(),
                servo,
                ..self.last.state
            },
        };
        self.tick(now_us, &state)
    }

    /// The IMU's view of ground contact ([`GroundHint`]): from the latest accepted sample if
    /// it is at most 50 ms old, and the thrust the last tick commanded.
    fn ground_hint(&self, now_us: u64) -> Option<GroundHint> {
        let imu = self.sensors.last.imu?;
        if now_us.saturating_sub(imu.t_us) > 50_000 {
            return None;
        }
        let g = self.settings.controller.params.gravity;
        let hover = self.settings.controller.params.hover_thrust();
        let f = imu.accel.norm();
        let resting = (f - g).abs() < 0.15 * g
            && imu.gyro.norm() < 0.35
            && self.last.output.command.thrust < 0.85 * hover;
        Some(if resting {
            GroundHint::Resting
        } else {
            GroundHint::Moving
        })
    }

    /// Hardware in the loop with sensors: the time of the lockstep tick that the last
    /// HIL_SENSOR completed (the IMU sample stamped on a tick boundary), once.
    pub fn take_hil_sensor_tick(&mut self) -> Option<u64> {
        self.sensors.hil_sensor_tick.take()
    }

    /// Hardware in the loop: the simulated time [us] and true state of the latest SMH_HIL_STATE
    /// received since the last call (a newer one replaces an untaken one). The board calls
    /// [`Node::tick`] with them, then [`Node::queue_hil_reply`].
    pub fn take_hil_state(&mut self) -> Option<(u64, VehicleState)> {
        self.sensors.hil_state.take()
    }
}
