//! The flight controller as the SITL loop sees it: linked in (SITL) or behind a serial line
//! (HIL, `crate::hil`). Either way it is the firmware's node: MAVLink bytes in and out, one
//! lockstep tick per 10 ms of simulated time.

use smh_firmware::node::{ActuatorOutput, GeoOrigin, Node};
use smh_firmware::params::Settings;
use smh_firmware::{ReferenceSample, TickOutput, VehicleState};
use std::time::Instant;

pub trait Vehicle {
    /// A datagram from a ground-station link (index into the UDP links).
    fn receive(&mut self, link: usize, datagram: &[u8], now_us: u64);
    /// One lockstep controller tick at simulated time `now_us` with the true state (paper frame).
    fn tick(&mut self, now_us: u64, state: &VehicleState) -> Result<ActuatorOutput, String>;
    /// Moves outgoing MAVLink bytes (whole frames) into `out`; returns the bytes written
    /// (0 = nothing pending). `out` is at least 1500 bytes.
    fn transmit(&mut self, out: &mut [u8]) -> usize;
    /// The reference and controller signals of the last tick, when the controller runs in this
    /// process (for the logs; a HIL vehicle reports them only through its telemetry).
    fn signals(&self) -> Option<(ReferenceSample, TickOutput)> {
        None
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
}

impl InProcess {
    pub fn new(sysid: u8, origin: GeoOrigin, settings: Settings) -> Self {
        InProcess {
            node: Node::new(sysid, origin, settings),
            wall_start: Instant::now(),
        }
    }

    fn link_clock(&mut self) {
        let us = self.wall_start.elapsed().as_micros() as u64;
        self.node.set_link_clock(us);
    }
}

impl Vehicle for InProcess {
    fn receive(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        self.link_clock();
        self.node.receive_datagram(link, datagram, now_us);
    }

    fn tick(&mut self, now_us: u64, state: &VehicleState) -> Result<ActuatorOutput, String> {
        self.link_clock();
        Ok(self.node.tick(now_us, state))
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.node.transmit(out)
    }

    fn signals(&self) -> Option<(ReferenceSample, TickOutput)> {
        let f = self.node.last_flight_output()?;
        Some((f.reference, *self.node.last_tick()?))
    }
}
