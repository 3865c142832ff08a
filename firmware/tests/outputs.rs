//! The actuator output stage: the mixer (hover, yaw split, servo travel, reversal), the safe
//! outputs (disarmed, motors off, non-finite commands), the parameter checks, and the PWM_MAIN
//! / SMH_MIX parameters through the table and through a node (PARAM_SET, the stored record).

mod common;

use common::*;
use proptest::prelude::*;
use smh_firmware::node::ActuatorOutput;
use smh_firmware::outputs::*;
use smh_firmware::params::{self, ParamError, Settings, MAV_PARAM_TYPE_INT32, PARAMS};
use smh_firmware::storage::PARAMS_RECORD_MAX;
use smh_firmware::{Command, Params, SatFlags};

const RU: usize = 0; // channel 1: upper rotor
const RL: usize = 1; // channel 2: lower rotor
const SX: usize = 2; // channel 3: l_x servo
const SY: usize = 3; // channel 4: l_y servo

fn out(thrust: f32, l_x: f32, l_y: f32, m_psi: f32, motors_on: bool) -> ActuatorOutput {
    ActuatorOutput {
        command: Command {
            thrust,
            l_x,
            l_y,
            m_psi,
        },
        motors_on,
        flags: SatFlags::default(),
    }
}

fn paper() -> Params<f32> {
    Params::paper()
}

/// The throttle a motor pulse stands for, 0..=1.
fn throttle_of(pulse: u16, c: &OutputChannel) -> f32 {
    (f32::from(pulse) - f32::from(c.min_us)) / (f32::from(c.max_us) - f32::from(c.min_us))
}

#[test]
fn defaults_are_valid_and_the_documented_map() {
    let p = OutputParams::default();
    assert!(p.validate());
    let f: Vec<OutputFunction> = p.channels.iter().map(|c| c.function).collect();
    assert_eq!(
        f,
        [
            OutputFunction::RotorUpper,
            OutputFunction::RotorLower,
            OutputFunction::MassX,
            OutputFunction::MassY
        ]
    );
    let px4: Vec<i32> = f.iter().map(|f| f.px4()).collect();
    assert_eq!(px4, [101, 102, 201, 202]);
    for c in &p.channels {
        assert_eq!((c.min_us, c.max_us), (1000, 2000));
    }
    assert_eq!(
        [p.channels[0].disarmed_us, p.channels[1].disarmed_us],
        [1000, 1000]
    );
    assert_eq!(
        [p.channels[2].disarmed_us, p.channels[3].disarmed_us],
        [1500, 1500]
    );
    assert_eq!((p.reverse, p.rate_hz, p.kq, p.t_max), (0, 400, 0.05, 20.0));
    assert_eq!(p.stroke_m, paper().stroke);
    assert_eq!(p.period_us(), 2500);
    for v in [0, 101, 102, 201, 202] {
        assert_eq!(OutputFunction::from_px4(v).map(|f| f.px4()), Some(v));
    }
    for v in [-1, 1, 33, 100, 103, 200, 203, 1000] {
        assert_eq!(OutputFunction::from_px4(v), None, "{v}");
    }
}

#[test]
fn hover_runs_both_rotors_equal_at_45_to_65_percent() {
    let p = OutputParams::default();
    let hover = Command::safe(&paper());
    let o = ActuatorOutput {
        command: hover,
        motors_on: true,
        flags: SatFlags::default(),
    };
    let pulses = pulses_us(&o, true, &p);
    assert_eq!(pulses[RU], pulses[RL]);
    let thr = throttle_of(pulses[RU], &p.channels[RU]);
    assert!((0.45..=0.65).contains(&thr), "hover throttle {thr}");
    // sqrt(m g / 2 / t_max) = sqrt(5.886 / 20) = 0.5425.
    assert!((thr - 0.5425).abs() < 2e-3, "{thr}");
    assert_eq!([pulses[SX], pulses[SY]], [1500, 1500]);
    let (tu, tl, _, _) = mix(&hover, &p);
    assert!((tu + tl - paper().hover_thrust()).abs() < 1e-5);
}

#[test]
fn yaw_torque_splits_the_rotors_and_is_recovered_from_the_thrusts() {
    let p = OutputParams::default();
    let t1 = paper().hover_thrust();
    for m_psi in [0.3f32, 0.05, 0.01, -0.01, -0.05, -0.3] {
        let cmd = out(t1, 0.0, 0.0, m_psi, true);
        let (tu, tl, _, _) = mix(&cmd.command, &p);
        // Unclamped: the thrust is shared exactly and the torque comes back.
        assert!(tu > 0.0 && tu < p.t_max && tl > 0.0 && tl < p.t_max);
        assert!((tu + tl - t1).abs() < 1e-5, "{m_psi}: {tu} + {tl}");
        assert!(
            (p.kq * (tu - tl) - m_psi).abs() < 1e-6,
            "{m_psi}: kq (Tu - Tl) = {}",
            p.kq * (tu - tl)
        );
        // Positive torque: the upper rotor pulls harder.
        let pulses = pulses_us(&cmd, true, &p);
        assert_eq!(pulses[RU] > pulses[RL], m_psi > 0.0, "{m_psi}: {pulses:?}");
        // And from the pulses, within their 1 us quantisation.
        let thrust = |i: usize| p.t_max * throttle_of(pulses[i], &p.channels[i]).powi(2);
        let recovered = p.kq * (thrust(RU) - thrust(RL));
        assert!((recovered - m_psi).abs() < 3e-3, "{m_psi}: {recovered}");
    }
    // More than the rotors can give: each thrust clamps into [0, t_max].
    let (tu, tl, _, _) = mix(&out(t1, 0.0, 0.0, 10.0, true).command, &p);
    assert_eq!((tu, tl), (p.t_max, 0.0));
    let pulses = pulses_us(&out(t1, 0.0, 0.0, -10.0, true), true, &p);
    assert_eq!([pulses[RU], pulses[RL]], [1000, 2000]);
    // No thrust or negative thrust: idle; a huge one: full throttle.
    assert_eq!(
        pulses_us(&out(-5.0, 0.0, 0.0, 0.0, true), true, &p)[..2],
        [1000, 1000]
    );
    assert_eq!(
        pulses_us(&out(0.0, 0.0, 0.0, 0.0, true), true, &p)[..2],
        [1000, 1000]
    );
    assert_eq!(
        pulses_us(&out(1e30, 0.0, 0.0, 0.0, true), true, &p)[..2],
        [2000, 2000]
    );
    let full = pulses_us(&out(2.0 * p.t_max, 0.0, 0.0, 0.0, true), true, &p);
    assert_eq!([full[RU], full[RL]], [2000, 2000]);
}

#[test]
fn servo_extremes_centre_and_reversal() {
    let mut p = OutputParams::default();
    let l = p.stroke_m;
    let t1 = paper().hover_thrust();
    let at = |p: &OutputParams, l_x: f32, l_y: f32| {
        let pulses = pulses_us(&out(t1, l_x, l_y, 0.0, true), true, p);
        [pulses[SX], pulses[SY]]
    };
    assert_eq!(at(&p, l, -l), [2000, 1000]);
    assert_eq!(at(&p, -l, l), [1000, 2000]);
    assert_eq!(at(&p, 0.0, 0.0), [1500, 1500]);
    assert_eq!(at(&p, 0.5 * l, -0.25 * l), [1750, 1375]);
    // Beyond the stroke: the end of the travel.
    assert_eq!(at(&p, 3.0 * l, -1e9), [2000, 1000]);
    // Channel 3 reversed, channel 4 not.
    p.reverse = 1 << SX;
    assert!(p.validate());
    assert_eq!(at(&p, l, -l), [1000, 1000]);
    assert_eq!(at(&p, -l, l), [2000, 2000]);
    assert_eq!(at(&p, 0.5 * l, 0.0), [1250, 1500]);
    // A narrower, off-centre travel: centred at its middle.
    p.reverse = 0;
    p.channels[SY].min_us = 1100;
    p.channels[SY].max_us = 1700;
    assert!(p.validate());
    assert_eq!(at(&p, 0.0, 0.0)[1], 1400);
    assert_eq!(at(&p, 0.0, l)[1], 1700);
    assert_eq!(at(&p, 0.0, -l)[1], 1100);
    // A servo on the l_y function answers l_y only, whatever channel it is on.
    p = OutputParams::default();
    p.channels[SX].function = OutputFunction::MassY;
    p.channels[SY].function = OutputFunction::MassX;
    assert_eq!(at(&p, l, 0.0), [1500, 2000]);
}

#[test]
fn disarmed_and_motors_off_are_safe() {
    let p = OutputParams::default();
    let l = p.stroke_m;
    let safe = safe_pulses_us(&p);
    assert_eq!(safe, [1000, 1000, 1500, 1500]);
    // Not armed: safe on every channel, whatever the command says.
    for o in [
        out(20.0, l, -l, 0.5, true),
        out(20.0, l, -l, 0.5, false),
        out(f32::NAN, f32::NAN, f32::NAN, f32::NAN, true),
    ] {
        assert_eq!(pulses_us(&o, false, &p), safe, "{o:?}");
    }
    // Armed with the motors off: motors at their disarmed pulse, servos follow.
    let pulses = pulses_us(&out(20.0, l, -l, 0.5, false), true, &p);
    assert_eq!(pulses, [1000, 1000, 2000, 1000]);
    // What the node outputs while disarmed (rotor off, masses centred) is the safe output.
    assert_eq!(pulses_us(&out(0.0, 0.0, 0.0, 0.0, false), true, &p), safe);
    // A motor disarmed below its idle pulse (PX4's 900 us style).
    let mut q = p;
    q.channels[RU].disarmed_us = 900;
    q.channels[RL].disarmed_us = 950;
    assert!(q.validate());
    assert_eq!(safe_pulses_us(&q), [900, 950, 1500, 1500]);
    assert_eq!(
        pulses_us(&out(20.0, 0.0, 0.0, 0.0, false), true, &q)[..2],
        [900, 950]
    );
    // Armed and on, zero thrust: idle at min, not the disarmed pulse.
    assert_eq!(
        pulses_us(&out(0.0, 0.0, 0.0, 0.0, true), true, &q)[..2],
        [1000, 1000]
    );
}

#[test]
fn non_finite_commands_give_the_neutral_value_of_their_field() {
    let p = OutputParams::default();
    let t1 = paper().hover_thrust();
    let hover = pulses_us(&out(t1, 0.0, 0.0, 0.0, true), true, &p);
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        // Thrust: the rotors idle (a NaN never becomes full throttle), the rest as commanded.
        let pulses = pulses_us(&out(bad, 0.1, -0.1, 0.0, true), true, &p);
        assert_eq!(pulses, [1000, 1000, 1750, 1250], "thrust {bad}");
        // Yaw torque: no split, the thrust shared equally.
        let pulses = pulses_us(&out(t1, 0.0, 0.0, bad, true), true, &p);
        assert_eq!(pulses, hover, "m_psi {bad}");
        // A mass position: centred.
        let pulses = pulses_us(&out(t1, bad, bad, 0.0, true), true, &p);
        assert_eq!(pulses, hover, "l {bad}");
        // All of them.
        let pulses = pulses_us(&out(bad, bad, bad, bad, true), true, &p);
        assert_eq!(pulses, [1000, 1000, 1500, 1500], "all {bad}");
        let (tu, tl, px, py) = mix(&out(bad, bad, bad, bad, true).command, &p);
        assert_eq!((tu, tl, px, py), (0.0, 0.0, 0.0, 0.0));
    }
    // Subnormal and extreme finite values stay in range.
    for v in [f32::MIN_POSITIVE / 2.0, f32::MAX, f32::MIN, -0.0] {
        let pulses = pulses_us(&out(v, v, v, v, true), true, &p);
        for (i, c) in p.channels.iter().enumerate() {
            assert!(
                (c.min_us..=c.max_us).contains(&pulses[i]),
                "{v}: {pulses:?}"
            );
        }
    }
}

#[test]
fn disabled_channels_output_no_pulse() {
    let mut p = OutputParams::default();
    p.channels[RL].function = OutputFunction::Disabled;
    p.channels[SY].function = OutputFunction::Disabled;
    assert!(p.validate());
    let t1 = paper().hover_thrust();
    for (armed, on) in [(true, true), (true, false), (false, true), (false, false)] {
        let pulses = pulses_us(&out(t1, 0.1, 0.1, 0.1, on), armed, &p);
        assert_eq!([pulses[RL], pulses[SY]], [0, 0], "{armed} {on}");
        assert!(pulses[RU] >= 1000 && pulses[SX] >= 1000);
    }
    assert_eq!(safe_pulses_us(&p), [1000, 0, 1500, 0]);
}

#[test]
fn timer_ticks_round_to_the_nearest_tick() {
    assert_eq!(ticks_for_pulse(1500, 1_000_000), 1500);
    assert_eq!(ticks_for_pulse(1500, 84_000_000), 126_000);
    assert_eq!(ticks_for_pulse(1000, 168_000_000), 168_000);
    // 1 us at 1.5 MHz is 1.5 ticks, 1 us at 1.4 MHz 1.4.
    assert_eq!(ticks_for_pulse(1, 1_500_000), 2);
    assert_eq!(ticks_for_pulse(1, 1_400_000), 1);
    assert_eq!(ticks_for_pulse(0, u32::MAX), 0);
    assert_eq!(ticks_for_pulse(u16::MAX, 1_000_000), 65_535);
    // No overflow at the extremes (65535 us at 4.29 GHz is 281 million ticks).
    assert_eq!(ticks_for_pulse(u16::MAX, u32::MAX), 281_470_682);
}

#[test]
fn validate_refuses_unusable_configurations() {
    let ok = OutputParams::default();
    let valid = |f: &dyn Fn(&mut OutputParams)| {
        let mut p = ok;
        f(&mut p);
        p.validate()
    };
    assert!(!valid(&|p| p.channels[0].min_us = 2000)); // min == max
    assert!(!valid(&|p| p.channels[2].max_us = 900)); // max < min
    assert!(!valid(&|p| p.channels[2].disarmed_us = 499));
    assert!(!valid(&|p| p.channels[2].disarmed_us = 2501));
    assert!(!valid(&|p| p.channels[3].min_us = 400));
    assert!(!valid(&|p| p.channels[3].max_us = 2600));
    // A pulse as long as the period (400 Hz: 2500 us) never ends.
    assert!(!valid(&|p| p.channels[3].max_us = 2500));
    assert!(!valid(&|p| p.channels[2].disarmed_us = 2500));
    assert!(valid(&|p| {
        p.channels[3].max_us = 2500;
        p.rate_hz = 300;
    }));
    assert!(!valid(&|p| p.rate_hz = 49));
    assert!(!valid(&|p| p.rate_hz = 401));
    assert!(!valid(&|p| p.rate_hz = 0));
    assert!(valid(&|p| p.rate_hz = 50));
    for v in [0.0, -0.05, f32::NAN, f32::INFINITY] {
        assert!(!valid(&|p| p.kq = v), "kq {v}");
        assert!(!valid(&|p| p.t_max = v), "t_max {v}");
        assert!(!valid(&|p| p.stroke_m = v), "stroke {v}");
    }
    // A disarmed motor must not spin, and a motor is never reversed.
    assert!(!valid(&|p| p.channels[0].disarmed_us = 1001));
    assert!(!valid(&|p| p.reverse = 1 << 1));
    assert!(!valid(
        &|p| p.channels[2].function = OutputFunction::RotorUpper
    ));
    assert!(valid(&|p| {
        p.channels[2].function = OutputFunction::RotorUpper;
        p.channels[2].disarmed_us = 1000;
    }));
    assert!(!valid(&|p| p.reverse = 1 << 4));
    // A servo's or a disabled channel's disarmed pulse may be anywhere in [500, 2500).
    assert!(valid(&|p| p.channels[2].disarmed_us = 600));
    assert!(valid(&|p| p.reverse = 0b1100));
    assert!(valid(&|p| {
        p.channels[0].function = OutputFunction::Disabled;
        p.channels[0].disarmed_us = 2000;
        p.reverse = 1;
    }));
}

/// Any float, the special ones often.
fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -50.0f32..50.0,
        2 => proptest::num::f32::ANY,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(0.0f32),
        1 => Just(f32::MAX),
        1 => Just(-f32::MIN_POSITIVE / 4.0),
    ]
}

fn function() -> impl Strategy<Value = OutputFunction> {
    prop_oneof![
        Just(OutputFunction::Disabled),
        Just(OutputFunction::RotorUpper),
        Just(OutputFunction::RotorLower),
        Just(OutputFunction::MassX),
        Just(OutputFunction::MassY),
    ]
}

/// Valid output parameters, built from fractions so that every draw is valid.
fn valid_params() -> impl Strategy<Value = OutputParams> {
    let channel = (
        function(),
        any::<bool>(),
        0.0f64..1.0,
        0.0f64..1.0,
        0.0f64..1.0,
    );
    (
        proptest::array::uniform4(channel),
        50u16..=400,
        1e-3f32..1.0,
        0.5f32..200.0,
        0.01f32..0.5,
    )
        .prop_map(|(chans, rate_hz, kq, t_max, stroke_m)| {
            let period = 1_000_000 / u32::from(rate_hz);
            let top = (period - 1).min(2500) as f64; // longest pulse allowed
            let mut p = OutputParams {
                rate_hz,
                kq,
                t_max,
                stroke_m,
                reverse: 0,
                ..OutputParams::default()
            };
            for (i, (function, rev, a, b, d)) in chans.into_iter().enumerate() {
                let min = 500.0 + (a * (top - 501.0)).floor();
                let max = min + 1.0 + (b * (top - min - 1.0)).floor();
                let dis = if function.is_motor() {
                    500.0 + (d * (min - 500.0)).floor()
                } else {
                    500.0 + (d * (top - 500.0)).floor()
                };
                if rev && !function.is_motor() {
                    p.reverse |= 1 << i;
                }
                p.channels[i] = OutputChannel {
                    function,
                    min_us: min as u16,
                    max_us: max as u16,
                    disarmed_us: dis as u16,
                };
            }
            p
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Every pulse is 0 on a disabled channel; armed with the motors on it is within the
    /// channel's [min, max]; otherwise within it or the channel's disarmed pulse.
    #[test]
    fn every_pulse_is_off_in_range_or_disarmed(
        p in valid_params(),
        thrust in any_f32(), l_x in any_f32(), l_y in any_f32(), m_psi in any_f32(),
        armed in any::<bool>(), motors_on in any::<bool>(),
    ) {
        prop_assert!(p.validate(), "{:?}", p);
        let o = out(thrust, l_x, l_y, m_psi, motors_on);
        let pulses = pulses_us(&o, armed, &p);
        let safe = safe_pulses_us(&p);
        for (i, c) in p.channels.iter().enumerate() {
            let v = pulses[i];
            let in_range = (c.min_us..=c.max_us).contains(&v);
            match c.function {
                OutputFunction::Disabled => {
                    prop_assert_eq!(v, 0);
                    prop_assert_eq!(safe[i], 0);
                }
                _ => {
                    prop_assert_eq!(safe[i], c.disarmed_us);
                    if armed && motors_on {
                        prop_assert!(in_range, "ch{} = {} outside {:?}", i + 1, v, c);
                    } else {
                        prop_assert!(in_range || v == c.disarmed_us, "ch{} = {}", i + 1, v);
                    }
                    if !armed || (!motors_on && c.function.is_motor()) {
                        prop_assert_eq!(v, c.disarmed_us);
                    }
                    prop_assert!(u32::from(v) < p.period_us());
                }
            }
        }
        let (tu, tl, px, py) = mix(&o.command, &p);
        prop_assert!((0.0..=p.t_max).contains(&tu) && (0.0..=p.t_max).contains(&tl));
        prop_assert!((-1.0..=1.0).contains(&px) && (-1.0..=1.0).contains(&py));
    }

    /// Valid output parameters set as parameters into a node come back from its record in a
    /// fresh node (the record loader finds an order the checks accept).
    #[test]
    fn any_valid_outputs_survive_the_parameter_record(mut p in valid_params()) {
        // The stroke is the model's, not a parameter.
        p.stroke_m = OutputParams::default().stroke_m;
        let mut g = Gcs::new();
        let mut settings = *g.node.settings();
        settings.outputs = p;
        // Through the table's setters, as PARAM_SET would, in the table's order with retries.
        let mut s = *g.node.settings();
        for _ in 0..8 {
            for (i, def) in PARAMS.iter().enumerate() {
                let v = settings.get(i).unwrap();
                let _ = s.set(i, params::to_wire(def, v), def.kind.mav_type());
            }
        }
        prop_assert_eq!(s.outputs, p);
        g = Gcs::with(s);
        let mut buf = [0u8; PARAMS_RECORD_MAX];
        let n = g.node.save_params(&mut buf).unwrap();
        let mut fresh = Gcs::new();
        let r = fresh.node.load_params(&buf[..n]).unwrap();
        prop_assert_eq!(r.refused, 0);
        prop_assert_eq!(fresh.node.settings().outputs, p);
    }
}

fn idx(name: &str) -> usize {
    params::find(name.as_bytes()).unwrap_or_else(|| panic!("{name} missing"))
}

fn set_int(s: &mut Settings, name: &str, v: i32) -> Result<f32, ParamError> {
    s.set(idx(name), f32::from_bits(v as u32), MAV_PARAM_TYPE_INT32)
}

fn set_real(s: &mut Settings, name: &str, v: f32) -> Result<f32, ParamError> {
    s.set(idx(name), v, params::MAV_PARAM_TYPE_REAL32)
}

#[test]
fn output_parameters_have_px4_names_types_and_defaults() {
    let s = Settings::default();
    assert_eq!(s.outputs, OutputParams::default());
    let ints = [
        ("PWM_MAIN_FUNC1", 101.0),
        ("PWM_MAIN_FUNC2", 102.0),
        ("PWM_MAIN_FUNC3", 201.0),
        ("PWM_MAIN_FUNC4", 202.0),
        ("PWM_MAIN_MIN1", 1000.0),
        ("PWM_MAIN_MIN4", 1000.0),
        ("PWM_MAIN_MAX2", 2000.0),
        ("PWM_MAIN_MAX3", 2000.0),
        ("PWM_MAIN_DIS1", 1000.0),
        ("PWM_MAIN_DIS2", 1000.0),
        ("PWM_MAIN_DIS3", 1500.0),
        ("PWM_MAIN_DIS4", 1500.0),
        ("PWM_MAIN_REV", 0.0),
        ("PWM_MAIN_TIM0", 400.0),
    ];
    for (name, v) in ints {
        let i = idx(name);
        assert_eq!(PARAMS[i].kind, params::ParamKind::Int, "{name}");
        assert_eq!(s.get(i), Some(v), "{name}");
        // INT32 bytewise on the wire.
        assert_eq!(params::to_wire(&PARAMS[i], v).to_bits(), v as u32, "{name}");
    }
    for n in 1..=4 {
        for what in ["FUNC", "MIN", "MAX", "DIS"] {
            let name = format!("PWM_MAIN_{what}{n}");
            assert_eq!(PARAMS[idx(&name)].kind, params::ParamKind::Int, "{name}");
        }
    }
    for (name, v) in [("SMH_MIX_KQ", 0.05), ("SMH_MIX_TMAX", 20.0)] {
        let i = idx(name);
        assert_eq!(PARAMS[i].kind, params::ParamKind::Real, "{name}");
        assert_eq!(s.get(i), Some(v), "{name}");
    }
}

#[test]
fn output_parameters_round_trip_and_reach_the_settings() {
    let mut s = Settings::default();
    assert_eq!(set_int(&mut s, "PWM_MAIN_MIN1", 1100), Ok(1100.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_MAX1", 1900), Ok(1900.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_DIS1", 900), Ok(900.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_DIS3", 1450), Ok(1450.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_REV", 0b1000), Ok(8.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_TIM0", 50), Ok(50.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_MAX4", 2500), Ok(2500.0)); // fits 20 ms
    assert_eq!(set_int(&mut s, "PWM_MAIN_FUNC2", 0), Ok(0.0));
    assert_eq!(set_real(&mut s, "SMH_MIX_KQ", 0.03), Ok(0.03));
    assert_eq!(set_real(&mut s, "SMH_MIX_TMAX", 16.5), Ok(16.5));
    let o = s.outputs;
    assert_eq!(
        o.channels[0],
        OutputChannel {
            function: OutputFunction::RotorUpper,
            min_us: 1100,
            max_us: 1900,
            disarmed_us: 900
        }
    );
    assert_eq!(o.channels[1].function, OutputFunction::Disabled);
    assert_eq!(o.channels[2].disarmed_us, 1450);
    assert_eq!(o.channels[3].max_us, 2500);
    assert_eq!((o.reverse, o.rate_hz, o.kq, o.t_max), (8, 50, 0.03, 16.5));
    assert!(o.validate());
    // Read back and written again: accepted, unchanged (a ground station restoring a file).
    let before = s;
    for (i, def) in PARAMS.iter().enumerate() {
        let v = s.get(i).unwrap();
        assert_eq!(
            s.set(i, params::to_wire(def, v), def.kind.mav_type()),
            Ok(v),
            "{}",
            def.name
        );
    }
    assert_eq!(s, before);
    // Swapping the servo functions, and a servo channel turned into a motor in two steps.
    assert_eq!(set_int(&mut s, "PWM_MAIN_FUNC3", 202), Ok(202.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_FUNC4", 201), Ok(201.0));
    assert_eq!(
        set_int(&mut s, "PWM_MAIN_FUNC3", 102),
        Err(ParamError::Inconsistent),
        "disarmed at 1450 us, the ESC would spin"
    );
    assert_eq!(set_int(&mut s, "PWM_MAIN_DIS3", 1000), Ok(1000.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_FUNC3", 102), Ok(102.0));
    assert_eq!(s.outputs.channels[2].function, OutputFunction::RotorLower);
}

#[test]
fn invalid_output_parameters_are_refused_and_change_nothing() {
    let mut s = Settings::default();
    let before = s;
    let refused = [
        // Functions this vehicle does not have.
        ("PWM_MAIN_FUNC1", 1, ParamError::OutOfRange),
        ("PWM_MAIN_FUNC1", 103, ParamError::OutOfRange),
        ("PWM_MAIN_FUNC2", 150, ParamError::OutOfRange),
        ("PWM_MAIN_FUNC3", 203, ParamError::OutOfRange),
        ("PWM_MAIN_FUNC4", -1, ParamError::OutOfRange),
        // Pulses outside [500, 2500].
        ("PWM_MAIN_MIN1", 499, ParamError::OutOfRange),
        ("PWM_MAIN_MAX2", 2501, ParamError::OutOfRange),
        ("PWM_MAIN_DIS3", 0, ParamError::OutOfRange),
        ("PWM_MAIN_DIS4", 3000, ParamError::OutOfRange),
        // min >= max.
        ("PWM_MAIN_MIN3", 2000, ParamError::Inconsistent),
        ("PWM_MAIN_MAX4", 999, ParamError::Inconsistent),
        // A pulse of the whole 2500 us period at 400 Hz.
        ("PWM_MAIN_MAX1", 2500, ParamError::Inconsistent),
        ("PWM_MAIN_DIS3", 2500, ParamError::Inconsistent),
        // A disarmed ESC above its idle pulse; a reversed motor.
        ("PWM_MAIN_DIS1", 1001, ParamError::Inconsistent),
        ("PWM_MAIN_MIN2", 999, ParamError::Inconsistent),
        ("PWM_MAIN_REV", 0b0001, ParamError::Inconsistent),
        ("PWM_MAIN_REV", 16, ParamError::OutOfRange),
        ("PWM_MAIN_REV", -1, ParamError::OutOfRange),
        // Rates outside 50..=400 Hz (PX4's OneShot -1, DShot 600...).
        ("PWM_MAIN_TIM0", 49, ParamError::OutOfRange),
        ("PWM_MAIN_TIM0", 401, ParamError::OutOfRange),
        ("PWM_MAIN_TIM0", -1, ParamError::OutOfRange),
        ("PWM_MAIN_TIM0", 600, ParamError::OutOfRange),
    ];
    for (name, v, e) in refused {
        assert_eq!(set_int(&mut s, name, v), Err(e), "{name} = {v}");
        assert_eq!(s, before, "{name} = {v}");
    }
    // Wrong type: an INT32 parameter sent as REAL32, a float bit pattern as INT32.
    assert_eq!(
        set_real(&mut s, "PWM_MAIN_MIN1", 1100.0),
        Err(ParamError::WrongType)
    );
    assert_eq!(
        s.set(idx("PWM_MAIN_MIN1"), 1100.0, MAV_PARAM_TYPE_INT32),
        Err(ParamError::OutOfRange)
    );
    for (name, v, e) in [
        ("SMH_MIX_KQ", 0.0, ParamError::OutOfRange),
        ("SMH_MIX_KQ", -0.05, ParamError::OutOfRange),
        ("SMH_MIX_KQ", f32::NAN, ParamError::NotFinite),
        ("SMH_MIX_TMAX", 0.0, ParamError::OutOfRange),
        ("SMH_MIX_TMAX", f32::INFINITY, ParamError::NotFinite),
        ("SMH_MIX_TMAX", 1e6, ParamError::OutOfRange),
    ] {
        assert_eq!(set_real(&mut s, name, v), Err(e), "{name} = {v}");
    }
    assert_eq!(s, before);
    // A slower rate first, then the long pulse fits.
    assert_eq!(set_int(&mut s, "PWM_MAIN_TIM0", 300), Ok(300.0));
    assert_eq!(set_int(&mut s, "PWM_MAIN_MAX1", 2500), Ok(2500.0));
    assert_eq!(
        set_int(&mut s, "PWM_MAIN_TIM0", 400),
        Err(ParamError::Inconsistent)
    );
}

/// The PARAM_VALUE the node sent last for `name`, in the parameter's own type.
fn echo(g: &Gcs, name: &str) -> Option<f32> {
    let def = &PARAMS[idx(name)];
    g.messages(|m| match m {
        smh_dialect::smh::MavMessage::PARAM_VALUE(v) => {
            let end = v.param_id.iter().position(|&b| b == 0).unwrap_or(16);
            (v.param_id[..end] == *name.as_bytes()).then_some(v.param_value)
        }
        _ => None,
    })
    .pop()
    .map(|w| params::from_wire(def, w))
}

fn param_set(g: &mut Gcs, name: &str, v: i32) -> Option<f32> {
    use smh_dialect::smh::*;
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    g.inbox.clear();
    g.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(v as u32),
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    echo(g, name)
}

#[test]
fn param_set_over_mavlink_and_the_stored_record() {
    let mut g = Gcs::new();
    assert_eq!(param_set(&mut g, "PWM_MAIN_TIM0", 50), Some(50.0));
    assert_eq!(param_set(&mut g, "PWM_MAIN_MAX3", 2200), Some(2200.0));
    assert_eq!(param_set(&mut g, "PWM_MAIN_REV", 4), Some(4.0));
    assert_eq!(g.node.settings().outputs.rate_hz, 50);
    assert_eq!(g.node.settings().outputs.channels[2].max_us, 2200);
    assert_eq!(g.node.settings().outputs.reverse, 4);
    // Refused: the echo carries the value in force.
    assert_eq!(param_set(&mut g, "PWM_MAIN_FUNC1", 150), Some(101.0));
    assert_eq!(param_set(&mut g, "PWM_MAIN_DIS2", 1600), Some(1000.0));
    assert_eq!(g.node.settings().outputs.channels[1].disarmed_us, 1000);
    // Saved and loaded in a fresh node.
    let mut buf = [0u8; PARAMS_RECORD_MAX];
    let n = g.node.save_params(&mut buf).unwrap();
    let mut fresh = Gcs::new();
    let r = fresh.node.load_params(&buf[..n]).unwrap();
    assert_eq!(
        (r.applied as usize, r.refused, r.unknown),
        (PARAMS.len(), 0, 0)
    );
    assert_eq!(fresh.node.settings().outputs, g.node.settings().outputs);
}
