//! The actuator output stage: the controller's [`Command`] as four PWM pulse widths, PX4
//! style (an output function per channel, per-channel min/max/disarmed pulses, a reverse
//! bitmask, one PWM rate for the group).
//!
//! The SMH has a coaxial rotor and two swash-mass pairs (`docs/model.md` section 2):
//!
//! - the two rotors share the thrust `T1` and make the yaw torque from their difference,
//!   `M_psi = kq (T_upper - T_lower)`, so `T_upper = T1/2 + M_psi/(2 kq)` and
//!   `T_lower = T1/2 - M_psi/(2 kq)`, each clamped to `[0, t_max]`; an ESC's throttle is
//!   `sqrt(T / t_max)` (static thrust grows with the square of the throttle);
//! - each swash-mass servo drives one pair, its position `l / L` in `[-1, 1]` spanning the
//!   channel's pulse range around its centre.
//!
//! Hardware independent: the board writes the pulses to its timers ([`ticks_for_pulse`]).
//! Whatever the command (NaN, infinities, out-of-range values), an enabled channel's pulse is
//! within its `[min, max]` when armed and its disarmed pulse otherwise; a disabled channel
//! outputs 0 (no pulse).

use crate::control::{Command, SatFlags};
use crate::model::Params;

/// The actuator command the node wants applied until the next tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorOutput {
    pub command: Command,
    /// False when disarmed: the caller cuts the rotor (the command is then idle).
    pub motors_on: bool,
    pub flags: SatFlags,
}

/// Number of output channels (PX4's `PWM_MAIN` group 1..=4).
pub const CHANNELS: usize = 4;
/// Range of every pulse parameter [us].
pub const PULSE_MIN_US: u16 = 500;
pub const PULSE_MAX_US: u16 = 2500;
/// Range of the PWM rate [Hz].
pub const RATE_MIN_HZ: u16 = 50;
pub const RATE_MAX_HZ: u16 = 400;

/// What a channel drives; the numbers are PX4's output functions (`PWM_MAIN_FUNCn`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OutputFunction {
    /// 0: no output (the channel's pulse is 0).
    #[default]
    Disabled,
    /// 101 (PX4 Motor1): the ESC of the upper rotor, the one whose thrust makes `+M_psi`.
    RotorUpper,
    /// 102 (PX4 Motor2): the ESC of the lower rotor.
    RotorLower,
    /// 201 (PX4 Servo1): the servo of the `l_x` swash pair.
    MassX,
    /// 202 (PX4 Servo2): the servo of the `l_y` swash pair.
    MassY,
}

impl OutputFunction {
    /// The PX4 function number.
    pub const fn px4(self) -> i32 {
        match self {
            OutputFunction::Disabled => 0,
            OutputFunction::RotorUpper => 101,
            OutputFunction::RotorLower => 102,
            OutputFunction::MassX => 201,
            OutputFunction::MassY => 202,
        }
    }

    /// The function of a PX4 number, if this vehicle has it.
    pub const fn from_px4(v: i32) -> Option<Self> {
        match v {
            0 => Some(OutputFunction::Disabled),
            101 => Some(OutputFunction::RotorUpper),
            102 => Some(OutputFunction::RotorLower),
            201 => Some(OutputFunction::MassX),
            202 => Some(OutputFunction::MassY),
            _ => None,
        }
    }

    /// An ESC (rotor) channel.
    pub const fn is_motor(self) -> bool {
        matches!(
            self,
            OutputFunction::RotorUpper | OutputFunction::RotorLower
        )
    }

    /// A swash-mass servo channel.
    pub const fn is_servo(self) -> bool {
        matches!(self, OutputFunction::MassX | OutputFunction::MassY)
    }
}

/// One output channel (`PWM_MAIN_FUNCn`, `PWM_MAIN_MINn`, `PWM_MAIN_MAXn`, `PWM_MAIN_DISn`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputChannel {
    pub function: OutputFunction,
    /// Pulse at zero throttle (motor) or at one end of the travel (servo) [us].
    pub min_us: u16,
    /// Pulse at full throttle (motor) or at the other end of the travel (servo) [us].
    pub max_us: u16,
    /// Pulse while disarmed (and at boot, on panic, on link loss) [us].
    pub disarmed_us: u16,
}

impl OutputChannel {
    /// The middle of the range: what a servo outputs for `l = 0`.
    pub fn centre_us(&self) -> f32 {
        0.5 * (f32::from(self.min_us) + f32::from(self.max_us))
    }
}

/// The output map, the PWM rate and the mixer constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputParams {
    /// Channels 1..=4 (index 0..=3).
    pub channels: [OutputChannel; CHANNELS],
    /// `PWM_MAIN_REV`: bit `n-1` reverses servo channel `n` (`+L` at min, `-L` at max). A
    /// motor channel is never reversed (an ESC at max while idle would run away):
    /// [`OutputParams::validate`] refuses the bit there and the outputs ignore it.
    pub reverse: u8,
    /// `PWM_MAIN_TIM0`: the PWM rate of the group [Hz], 50..=400.
    pub rate_hz: u16,
    /// `SMH_MIX_KQ`: yaw torque per unit rotor thrust difference [m],
    /// `M_psi = kq (T_upper - T_lower)`.
    pub kq: f32,
    /// `SMH_MIX_TMAX`: thrust of one rotor at full throttle [N].
    pub t_max: f32,
    /// Stroke limit `L` [m]: `l = +-L` is the end of a servo's travel (the model's stroke,
    /// not the controller's possibly smaller `SMH_L_MAX`, which only limits the command).
    pub stroke_m: f32,
}

impl Default for OutputParams {
    /// Ch1 upper rotor, ch2 lower rotor, ch3 `l_x` servo, ch4 `l_y` servo; 1000..2000 us
    /// (the usual ESC and servo range), motors disarmed at 1000 us (ESC off), servos
    /// disarmed at their centre 1500 us (masses centred, no moment); 400 Hz (the fastest
    /// standard PWM; a 50 Hz analogue servo needs `PWM_MAIN_TIM0` = 50); `kq = 0.05 m`;
    /// `t_max = 20 N`, so the paper's vehicle hovers at `m g / 2 = 5.9 N` per rotor, 54 %
    /// throttle, leaving room for climb and yaw.
    fn default() -> Self {
        let motor = |function| OutputChannel {
            function,
            min_us: 1000,
            max_us: 2000,
            disarmed_us: 1000,
        };
        let servo = |function| OutputChannel {
            function,
            min_us: 1000,
            max_us: 2000,
            disarmed_us: 1500,
        };
        OutputParams {
            channels: [
                motor(OutputFunction::RotorUpper),
                motor(OutputFunction::RotorLower),
                servo(OutputFunction::MassX),
                servo(OutputFunction::MassY),
            ],
            reverse: 0,
            rate_hz: RATE_MAX_HZ,
            kq: 0.05,
            t_max: 20.0,
            stroke_m: Params::<f32>::paper().stroke,
        }
    }
}

impl OutputParams {
    /// The PWM period [us].
    pub fn period_us(&self) -> u32 {
        1_000_000 / u32::from(self.rate_hz.max(1))
    }

    /// Whether channel `i` (0-based) is reversed.
    pub fn is_reversed(&self, i: usize) -> bool {
        i < CHANNELS && self.reverse & (1 << i) != 0
    }

    /// A usable configuration: per channel `min < max`, every pulse in `[500, 2500]` us and
    /// shorter than the PWM period (a pulse must end within its period); on a motor channel
    /// the disarmed pulse at or below `min` (a disarmed ESC must not spin) and no reverse
    /// bit; only channels 1..=4 in the reverse mask; the rate within 50..=400 Hz; `kq`,
    /// `t_max` and the stroke finite and positive.
    ///
    /// Each check that can refuse a single change depends only on values that can be changed
    /// first without a cycle (a servo channel becomes a motor once its disarmed pulse is at or
    /// below its min and its reverse bit is clear; a faster rate once the pulses are shorter),
    /// so PARAM_SETs in the right order, and the parameter record's retry passes, reach any
    /// valid configuration from any other. That is why a servo's disarmed pulse is not tied to
    /// its travel (PX4 does not tie it either): a motor disarmed below its min could then not
    /// become a servo disarmed within its travel by single changes.
    pub fn validate(&self) -> bool {
        let period = self.period_us();
        let channels_ok = self.channels.iter().enumerate().all(|(i, c)| {
            let range = PULSE_MIN_US..=PULSE_MAX_US;
            let pulses_ok = range.contains(&c.min_us)
                && range.contains(&c.max_us)
                && range.contains(&c.disarmed_us)
                && c.min_us < c.max_us
                && u32::from(c.max_us) < period
                && u32::from(c.disarmed_us) < period;
            let motor_ok =
                !c.function.is_motor() || (c.disarmed_us <= c.min_us && !self.is_reversed(i));
            pulses_ok && motor_ok
        });
        let positive = |v: f32| v.is_finite() && v > 0.0;
        channels_ok
            && self.reverse < (1 << CHANNELS)
            && (RATE_MIN_HZ..=RATE_MAX_HZ).contains(&self.rate_hz)
            && positive(self.kq)
            && positive(self.t_max)
            && positive(self.stroke_m)
    }
}

/// Rotor thrusts and servo positions for a command: `(T_upper, T_lower, pos_x, pos_y)`, the
/// thrusts in `[0, t_max]` [N], the positions in `[-1, 1]`. A non-finite field of the command
/// counts as its neutral value (no thrust, no yaw torque, mass centred).
pub fn mix(cmd: &Command, p: &OutputParams) -> (f32, f32, f32, f32) {
    let thrust = finite_or_zero(cmd.thrust);
    let m_psi = finite_or_zero(cmd.m_psi);
    let half = 0.5 * thrust;
    let split = m_psi / (2.0 * p.kq);
    let t_upper = clamp(half + split, 0.0, p.t_max);
    let t_lower = clamp(half - split, 0.0, p.t_max);
    let pos = |l: f32| clamp(finite_or_zero(l) / p.stroke_m, -1.0, 1.0);
    (t_upper, t_lower, pos(cmd.l_x), pos(cmd.l_y))
}

/// Throttle of one rotor, `sqrt(T / t_max)` in `[0, 1]`.
pub fn throttle(thrust: f32, p: &OutputParams) -> f32 {
    let ratio = clamp(thrust / p.t_max, 0.0, 1.0);
    clamp(nalgebra::ComplexField::sqrt(ratio), 0.0, 1.0)
}

/// The four pulse widths [us] for the node's output. Not `armed`: the safe pulses
/// ([`safe_pulses_us`]). Armed with the motors off: motors at their disarmed pulse, servos
/// following the command. Armed with the motors on: motors at `min + (max - min) * throttle`,
/// servos at `centre + (max - min) / 2 * l / L` (mirrored when reversed). Disabled channels
/// 0. `p` should be valid ([`OutputParams::validate`]); with invalid parameters the armed
/// pulses are still clamped to each channel's range and a motor is never reversed.
pub fn pulses_us(out: &ActuatorOutput, armed: bool, p: &OutputParams) -> [u16; CHANNELS] {
    if !armed {
        return safe_pulses_us(p);
    }
    let (t_upper, t_lower, pos_x, pos_y) = mix(&out.command, p);
    core::array::from_fn(|i| {
        let c = &p.channels[i];
        let rev = p.is_reversed(i);
        match c.function {
            OutputFunction::Disabled => 0,
            OutputFunction::RotorUpper | OutputFunction::RotorLower if !out.motors_on => {
                c.disarmed_us
            }
            OutputFunction::RotorUpper => motor_pulse(c, throttle(t_upper, p)),
            OutputFunction::RotorLower => motor_pulse(c, throttle(t_lower, p)),
            OutputFunction::MassX => servo_pulse(c, rev, pos_x),
            OutputFunction::MassY => servo_pulse(c, rev, pos_y),
        }
    })
}

/// The safe output (boot, disarmed, panic, link loss): every enabled channel at its disarmed
/// pulse (by default motors at 1000 us, ESC off, and servos centred), disabled channels 0.
pub fn safe_pulses_us(p: &OutputParams) -> [u16; CHANNELS] {
    core::array::from_fn(|i| match p.channels[i].function {
        OutputFunction::Disabled => 0,
        _ => p.channels[i].disarmed_us,
    })
}

/// Timer ticks for a pulse of `pulse_us` at a timer clock of `timer_hz`, rounded to the
/// nearest tick (no overflow for any arguments).
pub fn ticks_for_pulse(pulse_us: u16, timer_hz: u32) -> u32 {
    let ticks = (u64::from(pulse_us) * u64::from(timer_hz) + 500_000) / 1_000_000;
    ticks as u32
}

fn motor_pulse(c: &OutputChannel, throttle: f32) -> u16 {
    let span = f32::from(c.max_us) - f32::from(c.min_us);
    to_pulse(c, f32::from(c.min_us) + span * throttle)
}

fn servo_pulse(c: &OutputChannel, reversed: bool, pos: f32) -> u16 {
    let half_span = 0.5 * (f32::from(c.max_us) - f32::from(c.min_us));
    let pos = if reversed { -pos } else { pos };
    to_pulse(c, c.centre_us() + half_span * pos)
}

/// Rounded to the nearest microsecond and clamped to the channel's range (NaN: min).
fn to_pulse(c: &OutputChannel, us: f32) -> u16 {
    let lo = c.min_us.min(c.max_us);
    let hi = c.min_us.max(c.max_us);
    let us = clamp(us + 0.5, f32::from(lo), f32::from(hi));
    // In range of u16 after the clamp; `as` truncates the +0.5 into a rounding.
    (us as u16).clamp(lo, hi)
}

fn finite_or_zero(v: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

/// `v` clamped to `[lo, hi]`; NaN gives `lo`.
fn clamp(v: f32, lo: f32, hi: f32) -> f32 {
    if v >= lo {
        if v <= hi {
            v
        } else {
            hi
        }
    } else {
        lo
    }
}
