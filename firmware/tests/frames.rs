//! The paper (NWU, FLU) <-> MAVLink (NED, FRD) conversion, checked against the geometry.

use nalgebra::{Matrix3, Vector3};
use smh_firmware::frames::*;
use smh_firmware::model::{self, Trig};

fn rx_pi() -> Matrix3<f32> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

#[test]
fn positions_map_north_west_up_to_north_east_down_and_back() {
    let p = Vector3::new(1.0, 2.0, 3.0);
    assert_eq!(ned_from_paper(&p), Vector3::new(1.0, -2.0, -3.0));
    assert_eq!(paper_from_ned(&ned_from_paper(&p)), p);
    // The same map is the rotation Rx(pi).
    assert_eq!(rx_pi() * p, ned_from_paper(&p));
}

#[test]
fn yaw_flips_sense_and_wraps() {
    use core::f32::consts::{FRAC_PI_2, PI};
    // Facing West in the paper frame (psi = +90 deg) is yaw = -90 deg in NED (West).
    assert!((ned_yaw_from_paper(FRAC_PI_2) + FRAC_PI_2).abs() < 1e-6);
    assert!((ned_yaw_from_paper(-3.0 * FRAC_PI_2) + FRAC_PI_2).abs() < 1e-5);
    assert!((paper_yaw_from_ned(PI) - PI).abs() < 1e-6);
    for psi in [-3.0f32, -1.0, 0.0, 0.5, 2.9] {
        assert!((paper_yaw_from_ned(ned_yaw_from_paper(psi)) - psi).abs() < 1e-6);
    }
}

/// The NED attitude built from the mapped angles is `Rx(pi) R_paper Rx(pi)`, i.e. the same
/// physical orientation seen in the other frame (spec 9's identity).
#[test]
fn attitude_angles_describe_the_same_rotation() {
    for eta in [
        Vector3::new(0.3f32, -0.2, 1.0),
        Vector3::new(-0.7, 0.5, -2.5),
        Vector3::new(0.1, 1.2, 3.0),
    ] {
        let a = ned_attitude_from_paper(&eta, &Vector3::zeros());
        let r_paper = model::rotation(&Trig::new(&eta));
        let r_ned = model::rotation(&Trig::new(&Vector3::new(a.roll, a.pitch, a.yaw)));
        let d = (r_ned - rx_pi() * r_paper * rx_pi()).amax();
        assert!(d < 1e-5, "{eta:?}: rotation mismatch {d}");
    }
}

#[test]
fn attitude_rates_are_frd_body_rates_and_round_trip() {
    let eta = Vector3::new(0.2f32, -0.3, 0.8);
    let eta_dot = Vector3::new(0.5f32, -0.4, 0.3);
    let a = ned_attitude_from_paper(&eta, &eta_dot);
    let omega_flu = model::euler_w(&Trig::new(&eta)) * eta_dot;
    assert_eq!(
        (a.rollspeed, a.pitchspeed, a.yawspeed),
        (omega_flu.x, -omega_flu.y, -omega_flu.z)
    );
    // FRD body rates are Rx(pi) of the FLU ones.
    assert!(
        (rx_pi() * omega_flu - Vector3::new(a.rollspeed, a.pitchspeed, a.yawspeed)).amax() < 1e-7
    );
    let (eta2, eta_dot2) = paper_attitude_from_ned(&a);
    assert!((eta2 - eta).amax() < 1e-6 && (eta_dot2 - eta_dot).amax() < 1e-5);
    // Level, pure yaw rate: a counter-clockwise (paper) turn is a negative NED yaw rate.
    let a = ned_attitude_from_paper(&Vector3::zeros(), &Vector3::new(0.0, 0.0, 0.5));
    assert_eq!(a.yawspeed, -0.5);
}

#[test]
fn an_ned_quaternion_gives_back_the_paper_angles_it_was_made_of() {
    for &(phi, theta, psi) in &[
        (0.0f32, 0.0f32, 0.0f32),
        (0.17, 0.0, 0.0),
        (0.0, -0.3, 0.0),
        (0.2, 0.1, 2.5),
        (-0.4, 0.35, -3.0),
        (0.05, -0.05, 3.1),
    ] {
        let eta = Vector3::new(phi, theta, psi);
        let q = ned_quat_from_paper(&eta);
        let back = paper_eta_from_ned_quat(&q);
        assert!((back.x - phi).abs() < 1e-5, "{eta:?} -> {back:?}");
        assert!((back.y - theta).abs() < 1e-5, "{eta:?} -> {back:?}");
        assert!(
            smh_firmware::control::wrap_pi(back.z - psi).abs() < 1e-5,
            "{eta:?} -> {back:?}"
        );
        // A non-unit quaternion of the same rotation reads the same.
        let scaled = q.map(|c| 1.08 * c);
        let b2 = paper_eta_from_ned_quat(&scaled);
        assert!((b2 - back).norm() < 1e-5, "{b2:?} vs {back:?}");
    }
    // NED roll 10 deg right is the paper's phi = 10 deg; NED pitch up is theta < 0.
    let e = paper_eta_from_ned_quat(&ned_quat_from_paper(&Vector3::new(0.0, -0.2, 0.0)));
    assert!((e.y + 0.2).abs() < 1e-6);
}
