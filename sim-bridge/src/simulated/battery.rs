//! The flight battery: a LiPo pack whose current follows the rotors' power and whose voltage
//! sags under it, so the thrust a command gives falls as the pack drains.
//!
//! Model (per pack of `cells` in series): terminal voltage `V = cells * ocv(soc) - I R`, with
//! `I = P / V` solved each step (`P` the electrical power), and `soc` falling by `I dt /
//! capacity`. The power is the hover power scaled by momentum theory, `P = P_hover (T /
//! T_hover)^1.5 + P_avionics`. The ESCs' thrust is calibrated at `v_ref` (the full pack at
//! hover, 12.31 V): a command gives `(V / v_ref)^2` of its thrust (rotor speed goes with the voltage a
//! throttle applies, thrust with its square), so a draining pack needs a rising command, which
//! the controller's robust loop supplies.

/// Open-circuit voltage of one LiPo cell [V] at state of charge 0, 0.05, 0.1, 0.2, ..., 1.0: a
/// typical low-rate discharge curve (the 3.27 V knee at empty, 3.84 V at half, 4.20 V full).
const OCV: [(f64, f64); 12] = [
    (0.00, 3.27),
    (0.05, 3.61),
    (0.10, 3.69),
    (0.20, 3.73),
    (0.30, 3.77),
    (0.40, 3.80),
    (0.50, 3.84),
    (0.60, 3.87),
    (0.70, 3.95),
    (0.80, 4.02),
    (0.90, 4.11),
    (1.00, 4.20),
];

/// The pack and its load. Defaults: a 3S 2,200 mAh LiPo (the usual pack of a 1.2 kg vehicle),
/// 25 mOhm (a 30C pack's typical internal resistance), 141 W at hover: the paper's 11.8 N on a
/// coaxial pair of 0.18 m rotors by momentum theory (2 x 28.7 W ideal, x1.28 for the coaxial
/// interference, / 0.65 figure of merit, / 0.8 motor and ESC efficiency), 2 W of avionics.
#[derive(Clone, Debug, PartialEq)]
pub struct BatteryParams {
    pub cells: u32,
    pub capacity_mah: f64,
    pub r_internal_ohm: f64,
    pub hover_power_w: f64,
    pub avionics_w: f64,
    /// State of charge at the start (0..1).
    pub initial_soc: f64,
    /// The pack does not drain below this state of charge (0..1): PX4's SIM_BAT_MIN_PCT, so a
    /// long SITL session keeps a usable battery. Default 0.5, as PX4's.
    pub min_soc: f64,
}

impl Default for BatteryParams {
    fn default() -> Self {
        BatteryParams {
            cells: 3,
            capacity_mah: 2200.0,
            r_internal_ohm: 0.025,
            hover_power_w: 141.0,
            avionics_w: 2.0,
            initial_soc: 1.0,
            min_soc: 0.5,
        }
    }
}

/// The `--battery` keys.
pub const KEYS: &[&str] = &[
    "cells",
    "capacity_mah",
    "r_internal_ohm",
    "hover_power_w",
    "avionics_w",
    "initial_pct",
    "min_pct",
];

impl BatteryParams {
    /// The default pack with `KEY=VALUE` overrides (`--battery`); `none` alone: no battery.
    /// The error names the key or value.
    pub fn from_args(args: &[String]) -> Result<Option<BatteryParams>, String> {
        if args.iter().any(|a| a == "none") {
            return if args.len() == 1 {
                Ok(None)
            } else {
                Err("`none` cannot be combined with other keys".into())
            };
        }
        let mut p = BatteryParams::default();
        for a in args {
            let (key, value) = a
                .split_once('=')
                .ok_or(format!("`{a}`: expected KEY=VALUE or none"))?;
            let v: f64 = value
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or(format!("{key} = `{value}` is not a number"))?;
            match key.trim() {
                "cells" if v.fract() == 0.0 && (1.0..=14.0).contains(&v) => p.cells = v as u32,
                "cells" => return Err(format!("cells = {v}: a whole number 1-14")),
                "capacity_mah" if v > 0.0 => p.capacity_mah = v,
                "r_internal_ohm" if v >= 0.0 => p.r_internal_ohm = v,
                "hover_power_w" if v >= 0.0 => p.hover_power_w = v,
                "avionics_w" if v >= 0.0 => p.avionics_w = v,
                "initial_pct" if (0.0..=100.0).contains(&v) => p.initial_soc = v / 100.0,
                "min_pct" if (0.0..=100.0).contains(&v) => p.min_soc = v / 100.0,
                k if KEYS.contains(&k) => return Err(format!("{k} = {v} is out of range")),
                k => return Err(format!("unknown key `{k}` (keys: {})", KEYS.join(", "))),
            }
        }
        Ok(Some(p))
    }
}

/// What the vehicle's power module measures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatteryReading {
    pub voltage_v: f64,
    pub current_a: f64,
}

pub struct Battery {
    p: BatteryParams,
    soc: f64,
    voltage: f64,
    current: f64,
    /// The terminal voltage the thrust is calibrated at (the full pack at hover).
    v_ref: f64,
}

/// Open-circuit voltage of one cell at `soc` (clamped to 0..1), linear between the table's
/// points.
pub fn cell_ocv(soc: f64) -> f64 {
    let s = soc.clamp(0.0, 1.0);
    for w in OCV.windows(2) {
        let ((s0, v0), (s1, v1)) = (w[0], w[1]);
        if s <= s1 {
            return v0 + (v1 - v0) * (s - s0) / (s1 - s0);
        }
    }
    OCV[OCV.len() - 1].1
}

impl Battery {
    pub fn new(p: &BatteryParams) -> Battery {
        let soc = p.initial_soc.clamp(0.0, 1.0);
        let full = Self::terminal(p, 1.0, p.hover_power_w + p.avionics_w).0;
        let (voltage, current) = Self::terminal(p, soc, p.avionics_w);
        Battery {
            p: p.clone(),
            soc,
            voltage,
            current,
            v_ref: full,
        }
    }

    /// Terminal voltage and current for `power` [W]: `V = E - I R`, `I = P / V`, the larger
    /// root of `R I^2 - E I + P = 0` (past the pack's maximum power the voltage collapses to
    /// half the open-circuit one).
    fn terminal(p: &BatteryParams, soc: f64, power: f64) -> (f64, f64) {
        let e = p.cells as f64 * cell_ocv(soc);
        let r = p.r_internal_ohm.max(1e-6);
        let disc = (e * e - 4.0 * r * power.max(0.0)).max(0.0);
        let current = (e - disc.sqrt()) / (2.0 * r);
        (e - current * r, current)
    }

    /// Electrical power for a total rotor thrust `thrust` [N] (0: rotors off).
    pub fn power_for(&self, thrust: f64, hover_thrust: f64) -> f64 {
        let rel = (thrust / hover_thrust).max(0.0);
        self.p.hover_power_w * rel.powf(1.5) + self.p.avionics_w
    }

    /// The fraction of a commanded thrust the rotors give at the present voltage.
    pub fn thrust_factor(&self) -> f64 {
        (self.voltage / self.v_ref).powi(2)
    }

    /// Draws `power` [W] for `dt` [s].
    pub fn step(&mut self, power: f64, dt: f64) {
        let (v, i) = Self::terminal(&self.p, self.soc, power);
        self.voltage = v;
        self.current = i;
        let drawn = i * dt / 3600.0 / (self.p.capacity_mah.max(1e-3) * 1e-3);
        self.soc = (self.soc - drawn).max(self.p.min_soc.min(self.soc));
    }

    pub fn soc(&self) -> f64 {
        self.soc
    }

    pub fn reading(&self) -> BatteryReading {
        BatteryReading {
            voltage_v: self.voltage,
            current_a: self.current,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOVER: f64 = 1.2 * 9.81;

    #[test]
    fn a_full_pack_at_hover_gives_the_commanded_thrust_and_about_12_a() {
        let mut b = Battery::new(&BatteryParams::default());
        let p = b.power_for(HOVER, HOVER);
        assert_eq!(p, 143.0);
        b.step(p, 0.001);
        let r = b.reading();
        // 12.6 V open-circuit less 11.6 A x 25 mOhm.
        assert!((r.voltage_v - 12.31).abs() < 0.01, "{r:?}");
        assert!((r.current_a - 11.6).abs() < 0.1, "{r:?}");
        assert!((b.thrust_factor() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn hovering_drains_the_pack_in_about_11_minutes_and_the_thrust_falls_with_the_voltage() {
        let mut b = Battery::new(&BatteryParams {
            min_soc: 0.0,
            ..Default::default()
        });
        let mut t = 0.0;
        let mut factor_at_half = 0.0;
        while b.soc() > 0.0 && t < 3600.0 {
            b.step(b.power_for(HOVER, HOVER), 0.1);
            t += 0.1;
            if factor_at_half == 0.0 && b.soc() <= 0.5 {
                factor_at_half = b.thrust_factor();
            }
        }
        assert!((600.0..720.0).contains(&t), "empty after {t} s");
        // 3 x 3.84 V at half charge, sagging 0.3 V at 12.5 A: 11.21 V against 12.31 V, 0.83.
        assert!((0.81..0.85).contains(&factor_at_half), "{factor_at_half}");
        assert!(b.thrust_factor() < 0.75);
    }

    #[test]
    fn battery_arguments_override_the_default_pack_and_bad_ones_are_named() {
        let args = |a: &[&str]| {
            BatteryParams::from_args(&a.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        };
        assert_eq!(args(&[]), Ok(Some(BatteryParams::default())));
        assert_eq!(args(&["none"]), Ok(None));
        let p = args(&["capacity_mah=300", "min_pct=20", "cells=4"])
            .unwrap()
            .unwrap();
        assert_eq!((p.capacity_mah, p.min_soc, p.cells), (300.0, 0.2, 4));
        for (bad, says) in [
            (&["none", "cells=3"][..], "none"),
            (&["cells=3.5"], "cells"),
            (&["capacity_mah=0"], "capacity_mah"),
            (&["min_pct=101"], "min_pct"),
            (&["volts=12"], "unknown key `volts`"),
            (&["capacity_mah=NaN"], "not a number"),
            (&["capacity_mah"], "KEY=VALUE"),
        ] {
            let e = args(bad).unwrap_err();
            assert!(e.contains(says), "{bad:?}: {e}");
        }
    }

    #[test]
    fn the_floor_holds_the_charge_and_the_curve_is_monotonic() {
        let p = BatteryParams {
            min_soc: 0.5,
            capacity_mah: 10.0,
            ..Default::default()
        };
        let mut b = Battery::new(&p);
        for _ in 0..10_000 {
            b.step(143.0, 0.01);
        }
        assert_eq!(b.soc(), 0.5);
        assert!(OCV.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 < w[1].1));
        assert_eq!(cell_ocv(-1.0), 3.27);
        assert_eq!(cell_ocv(2.0), 4.2);
        assert!((cell_ocv(0.45) - 3.82).abs() < 1e-9);
    }
}
