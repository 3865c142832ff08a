//! Single-precision sine and cosine that stay in f32.
//!
//! On the Cortex-M4F the FPU is single precision only, and `libm`'s `sinf`/`cosf`/`sincosf`
//! (what nalgebra's `ComplexField` calls in `no_std`) evaluate their kernels in f64: soft-float,
//! about 2,100 instructions per `sin_cos` on the target. [`sin_cos`] reduces the argument by
//! multiples of pi/2 in f32 (pi/2 split in three parts, Cody-Waite, exact for |x| < 1e4) and
//! evaluates Taylor polynomials on [-pi/4, pi/4]: within 2 ulp of the correctly rounded value
//! there (tests/trig.rs), for a few tens of instructions. Larger or non-finite arguments go to
//! `libm` unchanged.

use nalgebra::ComplexField;

/// `sin_cos` that is cheap for `f32` and the usual one for `f64` (the f64 plant shares the
/// model code with the f32 controller).
pub trait SinCos: Copy {
    fn sin_cos_f(self) -> (Self, Self);
}

impl SinCos for f32 {
    fn sin_cos_f(self) -> (f32, f32) {
        sin_cos(self)
    }
}

impl SinCos for f64 {
    fn sin_cos_f(self) -> (f64, f64) {
        ComplexField::sin_cos(self)
    }
}

const FRAC_2_PI: f32 = core::f32::consts::FRAC_2_PI;
/// pi/2 = PIO2_1 + PIO2_2 + PIO2_3, the first two with few significant bits so that `k * PIO2_i`
/// is exact for |k| < 2^13.
const PIO2_1: f32 = 1.570_312_5;
const PIO2_2: f32 = 4.837_513e-4;
const PIO2_3: f32 = 7.549_79e-8;
/// Beyond this |x| the reduction above is not exact: libm does it.
const REDUCE_MAX: f32 = 1.0e4;

/// `(sin x, cos x)`.
pub fn sin_cos(x: f32) -> (f32, f32) {
    if x.is_nan() || x.abs() > REDUCE_MAX {
        return ComplexField::sin_cos(x);
    }
    let half = if x >= 0.0 { 0.5 } else { -0.5 };
    let k = (x * FRAC_2_PI + half) as i32;
    let kf = k as f32;
    let r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3;
    let r2 = r * r;
    // Taylor to r^9 and r^10: truncation below 3e-8 for |r| <= pi/4.
    let s = r + r
        * r2
        * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40_320.0 + r2 * (-1.0 / 3_628_800.0)))));
    match k & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `sin x`.
pub fn sin(x: f32) -> f32 {
    sin_cos(x).0
}

/// `cos x`.
pub fn cos(x: f32) -> f32 {
    sin_cos(x).1
}
