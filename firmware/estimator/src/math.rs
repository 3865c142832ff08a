//! Small f32 helpers: sine and cosine from the control core's f32 kernel, the rest of libm
//! through nalgebra's traits (no_std), and a unit quaternion.

use nalgebra::{ComplexField, Matrix3, RealField, Vector3};

pub type V3 = Vector3<f32>;

#[inline]
pub fn sqrt(x: f32) -> f32 {
    ComplexField::sqrt(x)
}
/// The control core's f32 kernel: libm's `sinf`/`cosf` compute in f64, in software on the
/// M4F's single-precision FPU (about 2,100 instructions a pair against 62).
#[inline]
pub fn sin_cos(x: f32) -> (f32, f32) {
    smh_control::trig::sin_cos(x)
}
#[inline]
pub fn atan2(y: f32, x: f32) -> f32 {
    RealField::atan2(y, x)
}
#[inline]
pub fn asin(x: f32) -> f32 {
    ComplexField::asin(x)
}
/// `f32::clamp` without its panic path (which would link core::fmt's float formatting).
pub use smh_control::control::clampf;
#[inline]
pub fn absf(x: f32) -> f32 {
    if x < 0.0 {
        -x
    } else {
        x
    }
}

pub const PI: f32 = core::f32::consts::PI;

/// Wraps an angle to `(-pi, pi]` (finite input; NaN stays NaN for the caller to check).
pub fn wrap_pi(a: f32) -> f32 {
    if !a.is_finite() {
        return a;
    }
    let two_pi = 2.0 * PI;
    let mut x = a;
    if x > PI || x <= -PI {
        x %= two_pi; // (-2 pi, 2 pi), same sign as a
        if x > PI {
            x -= two_pi;
        } else if x <= -PI {
            x += two_pi;
        }
    }
    x
}

#[inline]
pub fn v3_finite(v: &V3) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

#[inline]
pub fn v3_bits(v: &V3) -> [u32; 3] {
    [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
}

/// `[v]x`, the cross-product matrix.
#[inline]
pub fn skew(v: &V3) -> Matrix3<f32> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Hamilton quaternion `w + xi + yj + zk`; as attitude, body -> world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quat {
    pub w: f32,
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl Quat {
    pub const IDENTITY: Quat = Quat {
        w: 1.0,
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };

    #[inline]
    pub fn mul(&self, o: &Quat) -> Quat {
        Quat {
            w: self.w * o.w - self.x * o.x - self.y * o.y - self.z * o.z,
            x: self.w * o.x + self.x * o.w + self.y * o.z - self.z * o.y,
            y: self.w * o.y - self.x * o.z + self.y * o.w + self.z * o.x,
            z: self.w * o.z + self.x * o.y - self.y * o.x + self.z * o.w,
        }
    }

    /// `exp(v / 2)`: the rotation by the rotation vector `v` [rad].
    pub fn from_rotvec(v: &V3) -> Quat {
        let h = v * 0.5;
        let h2 = h.norm_squared();
        let (w, s) = if h2 < 1.0e-3 {
            // Series (|v| < 0.063 rad): error below 1e-9, no trigonometry.
            (
                1.0 - h2 * 0.5 + h2 * h2 * (1.0 / 24.0),
                1.0 - h2 * (1.0 / 6.0) + h2 * h2 * (1.0 / 120.0),
            )
        } else {
            let a = sqrt(h2);
            let (sa, ca) = sin_cos(a);
            (ca, sa / a)
        };
        Quat {
            w,
            x: h.x * s,
            y: h.y * s,
            z: h.z * s,
        }
    }

    /// The rotation vector of this (unit) quaternion [rad], angle in `[0, pi]`.
    pub fn to_rotvec(self) -> V3 {
        let (w, v) = if self.w < 0.0 {
            (-self.w, V3::new(-self.x, -self.y, -self.z))
        } else {
            (self.w, V3::new(self.x, self.y, self.z))
        };
        let s = v.norm();
        if s < 1.0e-4 {
            // angle / s = 2 atan2(s, w) / s ~ (2 / w) (1 - s^2 / (3 w^2)).
            let wi = 1.0 / w.max(1.0e-6);
            v * (2.0 * wi * (1.0 - s * s * wi * wi * (1.0 / 3.0)))
        } else {
            v * (2.0 * atan2(s, w) / s)
        }
    }

    pub fn norm_squared(&self) -> f32 {
        self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z
    }

    /// Normalised; `None` if the norm is zero or not finite.
    pub fn normalized(&self) -> Option<Quat> {
        let n2 = self.norm_squared();
        if !(n2 > 1.0e-12 && n2.is_finite()) {
            return None;
        }
        let k = 1.0 / sqrt(n2);
        Some(Quat {
            w: self.w * k,
            x: self.x * k,
            y: self.y * k,
            z: self.z * k,
        })
    }

    pub fn is_finite(&self) -> bool {
        self.w.is_finite() && self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// The rotation matrix (body -> world for an attitude).
    pub fn rot(&self) -> Matrix3<f32> {
        let (w, x, y, z) = (self.w, self.x, self.y, self.z);
        let (xx, yy, zz) = (x * x, y * y, z * z);
        let (xy, xz, yz) = (x * y, x * z, y * z);
        let (wx, wy, wz) = (w * x, w * y, w * z);
        Matrix3::new(
            1.0 - 2.0 * (yy + zz),
            2.0 * (xy - wz),
            2.0 * (xz + wy),
            2.0 * (xy + wz),
            1.0 - 2.0 * (xx + zz),
            2.0 * (yz - wx),
            2.0 * (xz - wy),
            2.0 * (yz + wx),
            1.0 - 2.0 * (xx + yy),
        )
    }

    /// Rotates `v` by this quaternion.
    #[inline]
    pub fn rotate(&self, v: &V3) -> V3 {
        let u = V3::new(self.x, self.y, self.z);
        let t = u.cross(v) * 2.0;
        v + t * self.w + u.cross(&t)
    }

    /// ZYX Euler angles `(phi, theta, psi)` of `R = Rz(psi) Ry(theta) Rx(phi)`.
    pub fn euler(&self) -> V3 {
        let (w, x, y, z) = (self.w, self.x, self.y, self.z);
        let r20 = 2.0 * (x * z - w * y);
        let r21 = 2.0 * (y * z + w * x);
        let r22 = 1.0 - 2.0 * (x * x + y * y);
        let r10 = 2.0 * (x * y + w * z);
        let r00 = 1.0 - 2.0 * (y * y + z * z);
        let phi = atan2(r21, r22);
        let theta = asin((-r20).clamp(-1.0, 1.0));
        let psi = atan2(r10, r00);
        V3::new(phi, theta, if psi <= -PI { PI } else { psi })
    }

    /// The quaternion of `Rz(psi) Ry(theta) Rx(phi)`.
    pub fn from_euler(phi: f32, theta: f32, psi: f32) -> Quat {
        let (sf, cf) = sin_cos(phi * 0.5);
        let (st, ct) = sin_cos(theta * 0.5);
        let (sp, cp) = sin_cos(psi * 0.5);
        Quat {
            w: cp * ct * cf + sp * st * sf,
            x: cp * ct * sf - sp * st * cf,
            y: cp * st * cf + sp * ct * sf,
            z: sp * ct * cf - cp * st * sf,
        }
    }
}
