//! The one place where the paper's frame meets MAVLink's (spec section 9).
//!
//! Paper frame: x North, y West, z Up (NWU), FLU body, ZYX Euler angles `(phi, theta, psi)`.
//! MAVLink LOCAL_NED: x North, y East, z Down, FRD body. `NED = Rx(pi) NWU` and
//! `FRD = Rx(pi) FLU`, and `Rx(pi) Rz(psi) Ry(theta) Rx(phi) Rx(pi) = Rz(-psi) Ry(-theta) Rx(phi)`,
//! so the ZYX angles map one to one: roll = phi, pitch = -theta, yaw = -psi.

use crate::control::wrap_pi;
use crate::model::{self, Trig};
use nalgebra::Vector3;

/// A position or velocity: paper (x, y, z) -> NED (x, -y, -z). Its own inverse.
pub fn ned_from_paper(v: &Vector3<f32>) -> Vector3<f32> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A position or velocity: NED -> paper. The same map as [`ned_from_paper`].
pub fn paper_from_ned(v: &Vector3<f32>) -> Vector3<f32> {
    ned_from_paper(v)
}

/// A yaw angle (heading): paper `psi` (counter-clockwise from North) -> NED yaw (clockwise),
/// wrapped into `(-pi, pi]`.
pub fn ned_yaw_from_paper(psi: f32) -> f32 {
    wrap_pi(-psi)
}

/// A yaw angle: NED -> paper, wrapped into `(-pi, pi]`.
pub fn paper_yaw_from_ned(yaw: f32) -> f32 {
    wrap_pi(-yaw)
}

/// Attitude as MAVLink's ATTITUDE message carries it: angles [rad] and FRD **body** rates
/// [rad/s] (not Euler-angle rates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NedAttitude {
    pub roll: f32,
    pub pitch: f32,
    pub yaw: f32,
    pub rollspeed: f32,
    pub pitchspeed: f32,
    pub yawspeed: f32,
}

/// Paper `(eta, eta')` -> ATTITUDE fields: angles `(phi, -theta, wrap(-psi))`, body rates
/// `(p, -q, -r)` with `(p, q, r) = W(phi, theta) eta'`.
pub fn ned_attitude_from_paper(eta: &Vector3<f32>, eta_dot: &Vector3<f32>) -> NedAttitude {
    let omega = model::euler_w(&Trig::new(eta)) * eta_dot;
    NedAttitude {
        roll: eta.x,
        pitch: -eta.y,
        yaw: ned_yaw_from_paper(eta.z),
        rollspeed: omega.x,
        pitchspeed: -omega.y,
        yawspeed: -omega.z,
    }
}

/// ATTITUDE fields -> paper `(eta, eta')`: `phi = roll`, `theta = -pitch`, `psi = -yaw`,
/// `eta' = E(phi, theta) (rollspeed, -pitchspeed, -yawspeed)`.
pub fn paper_attitude_from_ned(a: &NedAttitude) -> (Vector3<f32>, Vector3<f32>) {
    let eta = Vector3::new(a.roll, -a.pitch, paper_yaw_from_ned(a.yaw));
    let omega = Vector3::new(a.rollspeed, -a.pitchspeed, -a.yawspeed);
    let eta_dot = model::euler_e(&Trig::new(&eta)) * omega;
    (eta, eta_dot)
}
