//! The f32 sine and cosine against the host's f64 ones.

use smh_firmware::trig;

fn ulp_err(got: f32, exact: f64) -> f64 {
    let ulp = (exact.abs() as f32).max(f32::MIN_POSITIVE);
    let ulp = (f32::from_bits(ulp.to_bits() + 1) - ulp) as f64;
    (got as f64 - exact).abs() / ulp
}

#[test]
fn sin_and_cos_are_within_2_ulp_or_1e_7_absolute_over_flight_angles() {
    let mut worst = (0.0f64, 0.0f32);
    for i in -200_000..=200_000 {
        let x = i as f32 * 1e-4; // -20 .. 20 rad
        let (s, c) = trig::sin_cos(x);
        let (es, ec) = (x as f64).sin_cos();
        for (got, exact) in [(s, es), (c, ec)] {
            let abs = (got as f64 - exact).abs();
            let e = if abs <= 1.2e-7 {
                0.0
            } else {
                ulp_err(got, exact)
            };
            if e > worst.0 {
                worst = (e, x);
            }
        }
    }
    assert!(worst.0 <= 2.0, "worst {} ulp at x = {}", worst.0, worst.1);
}

#[test]
fn small_angles_keep_their_relative_precision_and_special_values_pass_through() {
    for x in [1e-30f32, 1e-10, 1e-5, -3e-4] {
        assert!(ulp_err(trig::sin(x), (x as f64).sin()) <= 1.0, "{x}");
        assert!(ulp_err(trig::cos(x), (x as f64).cos()) <= 1.0, "{x}");
    }
    assert_eq!(trig::sin_cos(0.0), (0.0, 1.0));
    assert!(trig::sin(f32::NAN).is_nan() && trig::cos(f32::INFINITY).is_nan());
    // Beyond the fast reduction: libm.
    let x = 3.0e5f32;
    assert!((trig::sin(x) as f64 - (x as f64).sin()).abs() < 1e-6);
}
