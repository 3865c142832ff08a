//! The one place where the paper's frame meets MAVLink's (spec section 9).
//!
//! Paper frame: x North, y West, z Up (NWU), FLU body, ZYX Euler angles `(phi, theta, psi)`.
//! MAVLink LOCAL_NED: x North, y East, z Down, FRD body. `NED = Rx(pi) NWU` and
//! `FRD = Rx(pi) FLU`, and `Rx(pi) Rz(psi) Ry(theta) Rx(phi) Rx(pi) = Rz(-psi) Ry(-theta) Rx(phi)`,
//! so the ZYX angles map one to one: roll = phi, pitch = -theta, yaw = -psi.

use crate::control::wrap_pi;
use crate::model::{self, Trig};
use nalgebra::Vector3;

/// A position or velocity: paper (x, y, z) -> NED (x, -y, -z). Its own inverse. Generic so
/// the f64 simulator side converts through the same function as the f32 vehicle.
pub fn ned_from_paper<T: nalgebra::Scalar + Copy + core::ops::Neg<Output = T>>(
    v: &Vector3<T>,
) -> Vector3<T> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A position or velocity: NED -> paper. The same map as [`ned_from_paper`].
pub fn paper_from_ned<T: nalgebra::Scalar + Copy + core::ops::Neg<Output = T>>(
    v: &Vector3<T>,
) -> Vector3<T> {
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

/// A yaw rate: paper (CCW) -> NED (CW), and back (the same map).
pub fn ned_yaw_rate_from_paper(rate: f32) -> f32 {
    -rate
}

/// A yaw rate: NED -> paper.
pub fn paper_yaw_rate_from_ned(rate: f32) -> f32 {
    -rate
}

/// A heading in degrees as mission items carry it (NED: clockwise from North) -> paper yaw
/// [rad].
pub fn paper_yaw_from_ned_deg(deg: f32) -> f32 {
    paper_yaw_from_ned(deg.to_radians())
}

/// Whether latitude and longitude [1e-7 deg] are on the globe (|lat| <= 90, |lon| <= 180 deg).
pub fn lat_lon_valid(lat_e7: i32, lon_e7: i32) -> bool {
    (-900_000_000..=900_000_000).contains(&lat_e7)
        && (-1_800_000_000..=1_800_000_000).contains(&lon_e7)
}

/// Where the local origin is on the globe, for GLOBAL_POSITION_INT, HOME_POSITION and the
/// latitude/longitude of mission, fence and rally items.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoOrigin {
    /// Latitude [1e-7 deg].
    pub lat_e7: i32,
    /// Longitude [1e-7 deg].
    pub lon_e7: i32,
    /// Altitude of the local origin [mm AMSL].
    pub alt_mm: i32,
}

impl Default for GeoOrigin {
    /// PX4 SITL's default home (Zurich).
    fn default() -> Self {
        GeoOrigin {
            lat_e7: 473_977_420,
            lon_e7: 85_455_940,
            alt_mm: 488_000,
        }
    }
}

/// Metres per 1e-7 degree of latitude on a spherical Earth (R = 6371 km): fine for the few
/// kilometres a flight spans (the projection is equirectangular about the origin).
const DEG_E7_PER_M: f32 = 1e7 * 180.0 / (core::f32::consts::PI * 6_371_000.0);

impl GeoOrigin {
    fn cos_lat(&self) -> f32 {
        // The project's f32 kernel: libm's cosf computes in f64, soft-float on the M4F.
        let lat0_rad = (self.lat_e7 as f32 * 1e-7).to_radians();
        crate::trig::cos(lat0_rad).abs().max(1e-3)
    }

    /// Latitude/longitude [1e-7 deg] of a local NED offset (north, east) [m].
    pub fn global_from_ned(&self, north_m: f32, east_m: f32) -> (i32, i32) {
        let dlat = (north_m * DEG_E7_PER_M) as i32;
        let dlon = (east_m * DEG_E7_PER_M / self.cos_lat()) as i32;
        (
            self.lat_e7.saturating_add(dlat),
            self.lon_e7.saturating_add(dlon),
        )
    }

    /// Local NED offset (north, east) [m] of a latitude/longitude [1e-7 deg]. The difference
    /// is taken in integers first, so nearby points keep their centimetres in f32.
    pub fn ned_from_global(&self, lat_e7: i32, lon_e7: i32) -> (f32, f32) {
        let dlat = (lat_e7 as i64 - self.lat_e7 as i64) as f32;
        let dlon = (lon_e7 as i64 - self.lon_e7 as i64) as f32;
        (dlat / DEG_E7_PER_M, dlon * self.cos_lat() / DEG_E7_PER_M)
    }

    /// Paper-frame horizontal position (x North, y West) of a latitude/longitude.
    pub fn paper_xy_from_global(&self, lat_e7: i32, lon_e7: i32) -> (f32, f32) {
        let (n, e) = self.ned_from_global(lat_e7, lon_e7);
        (n, -e)
    }

    /// Paper-frame z of an altitude AMSL [m].
    pub fn paper_z_from_amsl(&self, alt_m: f32) -> f32 {
        alt_m - self.alt_mm as f32 * 1e-3
    }
}

/// A body vector (angular rate, specific force, magnetic field): FRD (HIL_SENSOR) -> the
/// paper's FLU body, `(x, -y, -z)`. Its own inverse.
pub fn flu_from_frd<T: nalgebra::Scalar + Copy + core::ops::Neg<Output = T>>(
    v: &Vector3<T>,
) -> Vector3<T> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A body vector: FLU -> FRD. The same map as [`flu_from_frd`].
pub fn frd_from_flu<T: nalgebra::Scalar + Copy + core::ops::Neg<Output = T>>(
    v: &Vector3<T>,
) -> Vector3<T> {
    flu_from_frd(v)
}

/// The NED/FRD attitude quaternion `(w, x, y, z)` (ATT_POS_MOCAP, ODOMETRY) of paper Euler
/// angles: ZYX with roll = phi, pitch = -theta, yaw = -psi.
pub fn ned_quat_from_paper(eta: &Vector3<f32>) -> [f32; 4] {
    let half = |a: f32| (crate::trig::sin(0.5 * a), crate::trig::cos(0.5 * a));
    let (sr, cr) = half(eta.x);
    let (sp, cp) = half(-eta.y);
    let (sy, cy) = half(-eta.z);
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// The paper Euler angles `(phi, theta, psi)` of an NED/FRD attitude quaternion `(w, x, y,
/// z)` (SET_ATTITUDE_TARGET): ZYX roll, pitch, yaw, then `(roll, -pitch, -yaw)`. The inverse
/// of [`ned_quat_from_paper`] for pitch inside +-90 deg; `q` need not be normalised.
pub fn paper_eta_from_ned_quat(q: &[f32; 4]) -> Vector3<f32> {
    use nalgebra::RealField;
    let [w, x, y, z] = *q;
    let n2 = w * w + x * x + y * y + z * z;
    let s = if n2 > 0.0 { 2.0 / n2 } else { 0.0 };
    let roll = RealField::atan2(s * (w * x + y * z), 1.0 - s * (x * x + y * y));
    let pitch = <f32 as nalgebra::ComplexField>::asin(crate::control::clampf(
        s * (w * y - z * x),
        -1.0,
        1.0,
    ));
    let yaw = RealField::atan2(s * (w * z + x * y), 1.0 - s * (y * y + z * z));
    Vector3::new(roll, -pitch, paper_yaw_from_ned(yaw))
}

/// The paper yaw `psi` of an NED/FRD attitude quaternion `(w, x, y, z)`.
pub fn paper_yaw_from_ned_quat(q: &[f32; 4]) -> f32 {
    let [w, x, y, z] = *q;
    let yaw_ned = nalgebra::RealField::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    paper_yaw_from_ned(yaw_ned)
}
