//! The parameter table: unique short names, round trips, PX4's bytewise INT32, validation.

use smh_firmware::params::*;

#[test]
fn names_are_unique_at_most_16_chars_and_found_nul_padded() {
    for (i, p) in PARAMS.iter().enumerate() {
        assert!(p.name.len() <= 16 && !p.name.is_empty(), "{}", p.name);
        assert!(
            PARAMS.iter().filter(|q| q.name == p.name).count() == 1,
            "duplicate {}",
            p.name
        );
        let mut padded = [0u8; 16];
        padded[..p.name.len()].copy_from_slice(p.name.as_bytes());
        assert_eq!(find(&padded), Some(i));
        assert_eq!(find(p.name.as_bytes()), Some(i));
    }
    assert_eq!(find(b"NOT_A_PARAM"), None);
    assert_eq!(find(b""), None);
}

#[test]
fn defaults_are_within_their_own_ranges_and_set_to_themselves() {
    let mut s = Settings::default();
    for (i, p) in PARAMS.iter().enumerate() {
        let v = s.get(i).unwrap();
        assert!(
            v >= p.min && v <= p.max,
            "{} = {v} outside [{}, {}]",
            p.name,
            p.min,
            p.max
        );
        assert_eq!(
            s.set(i, to_wire(p, v), p.kind.mav_type()),
            Ok(v),
            "{}",
            p.name
        );
    }
    assert_eq!(s, Settings::default());
}

#[test]
fn int32_values_travel_bytewise() {
    let i = find(b"SMH_YAW_MODE").unwrap();
    let def = &PARAMS[i];
    assert_eq!(to_wire(def, 2.0).to_bits(), 2);
    let mut s = Settings::default();
    assert_eq!(s.set(i, f32::from_bits(1), MAV_PARAM_TYPE_INT32), Ok(1.0));
    assert_eq!(s.controller.yaw_mode, smh_firmware::YawMode::Heading);
    // A float 1.0 sent as INT32 is the integer 1065353216: out of range, refused.
    assert_eq!(
        s.set(i, 1.0, MAV_PARAM_TYPE_INT32),
        Err(ParamError::OutOfRange)
    );
}

#[test]
fn bad_sets_are_refused_and_change_nothing() {
    let mut s = Settings::default();
    let before = s;
    let kp = find(b"SMH_KP_X").unwrap();
    assert_eq!(
        s.set(kp, f32::NAN, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::NotFinite)
    );
    assert_eq!(
        s.set(kp, f32::INFINITY, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::NotFinite)
    );
    assert_eq!(
        s.set(kp, -1.0, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::OutOfRange)
    );
    assert_eq!(
        s.set(kp, 0.0, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::OutOfRange)
    );
    assert_eq!(
        s.set(kp, 1.0, MAV_PARAM_TYPE_INT32),
        Err(ParamError::WrongType)
    );
    assert_eq!(
        s.set(PARAMS.len(), 1.0, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::UnknownName)
    );
    let tmin = find(b"SMH_THR_MIN").unwrap();
    assert_eq!(
        s.set(tmin, 24.0, MAV_PARAM_TYPE_REAL32),
        Err(ParamError::Inconsistent)
    );
    assert_eq!(s, before);
    // A good one changes exactly its field.
    assert_eq!(s.set(kp, 1.25, MAV_PARAM_TYPE_REAL32), Ok(1.25));
    assert_eq!(s.controller.gains.kp[0], 1.25);
    let tilt = find(b"SMH_TILT_MAX").unwrap();
    assert!((s.set(tilt, 20.0, MAV_PARAM_TYPE_REAL32).unwrap() - 20.0).abs() < 1e-4);
    assert!((s.controller.limits.tilt_max - 20f32.to_radians()).abs() < 1e-6);
}
