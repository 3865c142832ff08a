//! The paper's SMH model (spec sections 1-3), written once for both float types.
//!
//! The controller (f32) inverts these functions and the simulator's paper plant (f64)
//! integrates them, so the two cannot drift apart.

use crate::trig::SinCos;
use nalgebra::{convert, Matrix3, RealField, Vector3};

/// Physical parameters (spec section 1). All SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params<T> {
    /// Total mass `m_t` [kg].
    pub mass_total: T,
    /// One swash mass `m` [kg] (four in total).
    pub mass_swash: T,
    /// Spacing of the two masses of a pair, and the stroke limit of `l_x`, `l_y` [m].
    pub stroke: T,
    /// Gravity [m/s^2].
    pub gravity: T,
}

impl<T: RealField + Copy> Params<T> {
    /// The paper's vehicle: `m_t = 1.2 kg`, `m = 0.1 kg`, `L = 0.2 m`, `g = 9.81 m/s^2`.
    pub fn paper() -> Self {
        Params {
            mass_total: convert(1.2),
            mass_swash: convert(0.1),
            stroke: convert(0.2),
            gravity: convert(9.81),
        }
    }

    /// Mass ratio `beta = m / m_t`: the CM moves by `beta * l` for a pair displacement `l`.
    pub fn beta(&self) -> T {
        self.mass_swash / self.mass_total
    }

    /// `k_J = m (1/2 - beta - 2 beta^2)`: the `l^2` coefficient of the paper's `Ixx`, `Iyy`.
    pub fn k_j(&self) -> T {
        let b = self.beta();
        let two: T = convert(2.0);
        self.mass_swash * (convert::<f64, T>(0.5) - b - two * b * b)
    }

    /// `m L^2 / 2`: roll and pitch inertia with the masses centred [kg m^2].
    pub fn i0(&self) -> T {
        self.mass_swash * self.stroke * self.stroke * convert(0.5)
    }

    /// Hover thrust `m_t g` [N].
    pub fn hover_thrust(&self) -> T {
        self.mass_total * self.gravity
    }

    /// Body inertia `J(l_x, l_y)` of the paper (spec 3.2), with `Ixy = m beta l_x l_y`.
    pub fn inertia(&self, l_x: T, l_y: T) -> Matrix3<T> {
        let kj = self.k_j();
        let ixx = self.i0() + kj * l_y * l_y;
        let iyy = self.i0() + kj * l_x * l_x;
        let ixy = self.mass_swash * self.beta() * l_x * l_y;
        Matrix3::new(
            ixx,
            ixy,
            T::zero(),
            ixy,
            iyy,
            T::zero(),
            T::zero(),
            T::zero(),
            ixx + iyy,
        )
    }
}

/// Sines and cosines of the Euler angles, computed once and shared by the matrices below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trig<T> {
    pub s_phi: T,
    pub c_phi: T,
    pub s_theta: T,
    pub c_theta: T,
    pub s_psi: T,
    pub c_psi: T,
}

impl<T: RealField + Copy + SinCos> Trig<T> {
    /// f32 (controller) through [`crate::trig`], f64 (plant) through `RealField::sin_cos`.
    pub fn new(eta: &Vector3<T>) -> Self {
        let (s_phi, c_phi) = eta.x.sin_cos_f();
        let (s_theta, c_theta) = eta.y.sin_cos_f();
        let (s_psi, c_psi) = eta.z.sin_cos_f();
        Trig {
            s_phi,
            c_phi,
            s_theta,
            c_theta,
            s_psi,
            c_psi,
        }
    }
}

/// Rotation body -> world, ZYX Euler angles `R = Rz(psi) Ry(theta) Rx(phi)` (spec 2).
pub fn rotation<T: RealField + Copy>(a: &Trig<T>) -> Matrix3<T> {
    let (sf, cf, st, ct, sp, cp) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta, a.s_psi, a.c_psi);
    Matrix3::new(
        cp * ct,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        sp * ct,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )
}

/// `E(phi, theta)`: body rates to Euler rates, `eta' = E omega`.
pub fn euler_e<T: RealField + Copy>(a: &Trig<T>) -> Matrix3<T> {
    let (sf, cf, ct) = (a.s_phi, a.c_phi, a.c_theta);
    let tt = a.s_theta / ct;
    let (z, o) = (T::zero(), T::one());
    Matrix3::new(o, sf * tt, cf * tt, z, cf, -sf, z, sf / ct, cf / ct)
}

/// `W(phi, theta) = E^-1`: Euler rates to body rates, `omega = W eta'`.
pub fn euler_w<T: RealField + Copy>(a: &Trig<T>) -> Matrix3<T> {
    let (sf, cf, st, ct) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta);
    let (z, o) = (T::zero(), T::one());
    Matrix3::new(o, z, -st, z, cf, sf * ct, z, -sf, cf * ct)
}

/// `E' = dE/dphi phi' + dE/dtheta theta'` (spec 3.3).
pub fn euler_e_dot<T: RealField + Copy>(a: &Trig<T>, phi_dot: T, theta_dot: T) -> Matrix3<T> {
    let (sf, cf, st, ct) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta);
    let tt = st / ct;
    let c2 = ct * ct;
    let z = T::zero();
    let d_phi = Matrix3::new(z, cf * tt, -sf * tt, z, -sf, -cf, z, cf / ct, -sf / ct);
    let d_theta = Matrix3::new(z, sf / c2, cf / c2, z, z, z, z, sf * st / c2, cf * st / c2);
    d_phi * phi_dot + d_theta * theta_dot
}

/// `W'` for the Body decoupling (spec 5.6).
pub fn euler_w_dot<T: RealField + Copy>(a: &Trig<T>, phi_dot: T, theta_dot: T) -> Matrix3<T> {
    let (sf, cf, st, ct) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta);
    let z = T::zero();
    Matrix3::new(
        z,
        z,
        -ct * theta_dot,
        z,
        -sf * phi_dot,
        cf * ct * phi_dot - sf * st * theta_dot,
        z,
        -cf * phi_dot,
        -sf * ct * phi_dot - cf * st * theta_dot,
    )
}

/// Solves `J x = b` for the block-diagonal `J` of this model (an `x-y` block and `Izz`).
/// `None` when `J` is singular.
pub fn solve_inertia<T: RealField + Copy>(j: &Matrix3<T>, b: &Vector3<T>) -> Option<Vector3<T>> {
    let det = j.m11 * j.m22 - j.m12 * j.m21;
    if det <= T::zero() || j.m33 <= T::zero() {
        return None;
    }
    Some(Vector3::new(
        (j.m22 * b.x - j.m12 * b.y) / det,
        (j.m11 * b.y - j.m21 * b.x) / det,
        b.z / j.m33,
    ))
}

/// Absolute inertia `I_dag = E^T J E` (spec 3.3).
pub fn inertia_absolute<T: RealField + Copy>(e: &Matrix3<T>, j: &Matrix3<T>) -> Matrix3<T> {
    e.transpose() * j * e
}

/// `I_dag' = E'^T J E + E^T J E'`, with `J' = 0` under the zero-order hold (spec 3.3).
pub fn inertia_absolute_dot<T: RealField + Copy>(
    e: &Matrix3<T>,
    e_dot: &Matrix3<T>,
    j: &Matrix3<T>,
) -> Matrix3<T> {
    let a = e_dot.transpose() * j * e;
    a + a.transpose()
}

/// Body torque components of the paper's input: `tau_B = (beta T1 l_x, -beta T1 l_y, M_psi)`.
/// The paper's `Mc tau` equals `R * tau_B` (spec 3.4).
pub fn swash_torque_body<T: RealField + Copy>(
    params: &Params<T>,
    thrust: T,
    l_x: T,
    l_y: T,
    m_psi: T,
) -> Vector3<T> {
    let k = params.beta() * thrust;
    Vector3::new(k * l_x, -k * l_y, m_psi)
}

/// The paper's generalised torque for Euler accelerations `a` (spec 4, Theorem 1):
/// `upsilon = I_dag a + I_dag' eta'`, evaluated as matrix-vector products
/// `E^T J (E a + E' eta') + E'^T J omega` with `omega = E eta'` (the same value as the matrix
/// form, a fraction of the work).
pub fn paper_generalised_torque<T: RealField + Copy>(
    a: &Trig<T>,
    j: &Matrix3<T>,
    eta_dot: &Vector3<T>,
    euler_accel: &Vector3<T>,
) -> Vector3<T> {
    let e = euler_e(a);
    let e_dot = euler_e_dot(a, eta_dot.x, eta_dot.y);
    let omega = e * eta_dot;
    e.tr_mul(&(j * (e * euler_accel + e_dot * eta_dot))) + e_dot.tr_mul(&(j * omega))
}

/// Euler accelerations of the paper plant (spec 3.5):
/// `eta'' = I_dag^-1 (R tau_B - I_dag' eta') + d_r`. With `I_dag = E^T J E` and `E^-1 = W`,
/// `I_dag^-1 v = W J^-1 W^T v`, and the `E^T J E' eta'` part of `I_dag' eta'` comes out as
/// `W E' eta'`:  `eta'' = W J^-1 W^T (R tau_B - E'^T J omega) - W E' eta' + d_r`.
/// Returns `None` where `I_dag` is singular (`theta = +-pi/2`, or a singular `J`).
#[allow(clippy::too_many_arguments)]
pub fn paper_euler_accel<T: RealField + Copy>(
    params: &Params<T>,
    a: &Trig<T>,
    eta_dot: &Vector3<T>,
    thrust: T,
    l_x: T,
    l_y: T,
    m_psi: T,
    d_r: &Vector3<T>,
) -> Option<Vector3<T>> {
    paper_euler_accel_with_inertia(
        params,
        &params.inertia(l_x, l_y),
        a,
        eta_dot,
        thrust,
        l_x,
        l_y,
        m_psi,
        d_r,
    )
}

/// [`paper_euler_accel`] with a given body inertia `j` (a simulated vehicle whose inertia is
/// off the model's: robustness sweeps).
#[allow(clippy::too_many_arguments)]
pub fn paper_euler_accel_with_inertia<T: RealField + Copy>(
    params: &Params<T>,
    j: &Matrix3<T>,
    a: &Trig<T>,
    eta_dot: &Vector3<T>,
    thrust: T,
    l_x: T,
    l_y: T,
    m_psi: T,
    d_r: &Vector3<T>,
) -> Option<Vector3<T>> {
    if a.c_theta == T::zero() {
        return None;
    }
    let j = *j;
    let e = euler_e(a);
    let e_dot = euler_e_dot(a, eta_dot.x, eta_dot.y);
    let w = euler_w(a);
    let omega = e * eta_dot;
    let torque = rotation(a) * swash_torque_body(params, thrust, l_x, l_y, m_psi);
    let v = w.tr_mul(&(torque - e_dot.tr_mul(&(j * omega))));
    solve_inertia(&j, &v).map(|x| w * (x - e_dot * eta_dot) + d_r)
}

/// Translational acceleration (spec 3.1): `p'' = (T1 R e3 + d_t) / m_t - g e3`.
pub fn translational_accel<T: RealField + Copy>(
    params: &Params<T>,
    trig: &Trig<T>,
    thrust: T,
    d_t: &Vector3<T>,
) -> Vector3<T> {
    let (sf, cf, st, ct, sp, cp) = (
        trig.s_phi,
        trig.c_phi,
        trig.s_theta,
        trig.c_theta,
        trig.s_psi,
        trig.c_psi,
    );
    let r_e3 = Vector3::new(cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf);
    (r_e3 * thrust + d_t) / params.mass_total - Vector3::new(T::zero(), T::zero(), params.gravity)
}
