//! Monte-Carlo robustness sweeps: many closed-loop runs of one scenario from one description.
//!
//! A [`SweepSpec`] (base run, controllers, varied parameters with a distribution each, run
//! count, seed) determines every run on its own: run `i`'s random draws come from an RNG seeded
//! by `(seed, i, parameter name)` only, so the rows do not depend on threads or shards. The
//! controllers fly the same draws. Rows go to a CSV whose first line names the sweep (a hash of
//! its description), which is what lets `merge` check that shards belong together.

use crate::runs::report::PlotResult;
use crate::runs::scenario::{self, ControllerKind, Flight, FlightStats, RunSpec, SensorNoise};
use crate::simulated::closed_loop::StateSource;
use crate::simulated::plant::{DisturbanceStep, PlantKind};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The parameters with a name of their own, as `--vary` spells them (the CSV column): the one
/// list `Param::parse`, `Param::name` and the error message read.
const NAMED_PARAMS: [(&str, Param); 14] = [
    ("mass", Param::Mass),
    ("mass_swash", Param::MassSwash),
    ("stroke", Param::Stroke),
    ("ixx", Param::Inertia(0)),
    ("iyy", Param::Inertia(1)),
    ("izz", Param::Inertia(2)),
    ("thrust_gain", Param::ThrustGain),
    ("yaw_gain", Param::YawGain),
    ("servo_tau", Param::ServoTau),
    ("l_max", Param::LMax),
    ("disturbance", Param::Disturbance),
    ("disturbance_time", Param::DisturbanceTime),
    ("disturbance_axis", Param::DisturbanceAxis),
    ("noise", Param::Noise),
];

/// The gains, as `gains.NAME[.AXIS]` spells them.
const GAIN_NAMES: [(&str, GainKind); 3] = [
    ("kp", GainKind::Kp),
    ("kd", GainKind::Kd),
    ("ki", GainKind::Ki),
];

/// The names `--vary` accepts, as listed in error messages.
pub fn param_names() -> String {
    let named: Vec<&str> = NAMED_PARAMS.iter().map(|(n, _)| *n).collect();
    let gains: Vec<&str> = GAIN_NAMES.iter().map(|(n, _)| *n).collect();
    let gains = gains.join("|");
    format!(
        "{}, gains.{gains} (factor on all six), gains.{gains}.{}",
        named.join(", "),
        AXES.join("|")
    )
}

const AXES: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];

/// A parameter a sweep can vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    /// Plant total mass [kg].
    Mass,
    /// Plant swash mass [kg] (one of four).
    MassSwash,
    /// Plant stroke: the masses' spacing and the physical travel [m].
    Stroke,
    /// Factor on the plant inertia `Ixx`, `Iyy`, `Izz` (0, 1, 2).
    Inertia(usize),
    /// Rotor thrust per thrust commanded.
    ThrustGain,
    /// Rotor yaw moment per yaw moment commanded.
    YawGain,
    /// Servo time constant of the rigid plant [s].
    ServoTau,
    /// The controller's stroke limit [m].
    LMax,
    /// Disturbance step value.
    Disturbance,
    /// Disturbance start [s].
    DisturbanceTime,
    /// Which channel the disturbance acts on (categorical).
    DisturbanceAxis,
    /// Sensor noise standard deviation (as `--noise`).
    Noise,
    /// A controller gain: `axis` None is a factor on all six channels, Some the value of one.
    Gain { kind: GainKind, axis: Option<usize> },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GainKind {
    Kp,
    Kd,
    Ki,
}

impl Param {
    pub fn parse(name: &str) -> Result<Param, String> {
        if let Some((_, p)) = NAMED_PARAMS.iter().find(|(n, _)| *n == name) {
            return Ok(*p);
        }
        let unknown = || format!("unknown parameter `{name}`; valid: {}", param_names());
        let rest = name.strip_prefix("gains.").ok_or_else(unknown)?;
        let (kind, axis) = match rest.split_once('.') {
            Some((k, a)) => (k, Some(a)),
            None => (rest, None),
        };
        let (_, kind) = GAIN_NAMES
            .iter()
            .find(|(n, _)| *n == kind)
            .ok_or_else(unknown)?;
        let axis = match axis {
            None => None,
            Some(a) => Some(AXES.iter().position(|n| *n == a).ok_or_else(unknown)?),
        };
        Ok(Param::Gain { kind: *kind, axis })
    }

    /// The name as `--vary` spells it (the CSV column).
    pub fn name(&self) -> String {
        if let Param::Gain { kind, axis } = self {
            let k = GAIN_NAMES
                .iter()
                .find(|(_, g)| g == kind)
                .map_or("", |(n, _)| *n);
            return match axis {
                None => format!("gains.{k}"),
                Some(a) => format!("gains.{k}.{}", AXES.get(*a).unwrap_or(&"")),
            };
        }
        NAMED_PARAMS
            .iter()
            .find(|(_, p)| p == self)
            .map_or_else(String::new, |(n, _)| (*n).to_string())
    }

    /// The value in the base run, which `%` is relative to (None: categorical).
    fn nominal(&self, base: &RunSpec) -> Option<f64> {
        let m = &base.model;
        let gains = base.controller_config().gains;
        Some(match self {
            Param::Mass => m.params.mass_total,
            Param::MassSwash => m.params.mass_swash,
            Param::Stroke => m.params.stroke,
            Param::Inertia(i) => m.inertia_scale[*i],
            Param::ThrustGain => m.thrust_gain,
            Param::YawGain => m.yaw_moment_gain,
            Param::ServoTau => m.servo_tau_s,
            Param::LMax => base.controller_config().limits.l_max as f64,
            Param::Disturbance => base.disturbance.map_or(0.0, |d| d.value),
            Param::DisturbanceTime => base.disturbance.map_or(0.0, |d| d.start_s),
            Param::DisturbanceAxis => return None,
            Param::Noise => base.noise.pos_m,
            Param::Gain { axis: None, .. } => 1.0,
            Param::Gain {
                kind,
                axis: Some(a),
            } => gain_array(&gains, *kind)[*a] as f64,
        })
    }
}

fn gain_array(g: &smh_firmware::Gains, kind: GainKind) -> &[f32; 6] {
    match kind {
        GainKind::Kp => &g.kp,
        GainKind::Kd => &g.kd,
        GainKind::Ki => &g.ki,
    }
}

fn gain_array_mut(g: &mut smh_firmware::Gains, kind: GainKind) -> &mut [f32; 6] {
    match kind {
        GainKind::Kp => &mut g.kp,
        GainKind::Kd => &mut g.kd,
        GainKind::Ki => &mut g.ki,
    }
}

/// A drawn value: a number, or a disturbance axis (index into `x..psi`, 6 = all).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    Num(f64),
    Axis(usize),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // Rust's f64 Display is the shortest text that parses back to the same number.
            Value::Num(v) => write!(f, "{v}"),
            Value::Axis(6) => f.write_str("all"),
            Value::Axis(a) => f.write_str(AXES[*a]),
        }
    }
}

/// How a parameter varies over the runs (bounds already resolved from `%`).
#[derive(Clone, Debug, PartialEq)]
pub enum Dist {
    Const(Value),
    Uniform(f64, f64),
    Normal(f64, f64),
    /// Enumerated values (`grid:` or `values:`): the runs take the cartesian product.
    Points(Vec<Value>),
}

/// One `--vary NAME=DIST`.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    pub param: Param,
    pub dist: Dist,
}

impl Vary {
    /// Parses `NAME=DIST` against the base run (`%` is relative to its nominal value).
    pub fn parse(s: &str, base: &RunSpec) -> Result<Vary, String> {
        let (name, dist) = s
            .split_once('=')
            .ok_or_else(|| format!("expected NAME=DISTRIBUTION, got `{s}`"))?;
        let param = Param::parse(name.trim())?;
        let dist = dist.trim();
        let nominal = param.nominal(base);
        let num = |t: &str| parse_number(t.trim(), nominal, &param);
        let nums = |t: &str, n: Option<usize>, form: &str| -> Result<Vec<f64>, String> {
            let v = t.split(',').map(num).collect::<Result<Vec<_>, _>>()?;
            match n {
                Some(n) if v.len() != n => Err(format!("expected {form}, got `{dist}`")),
                _ => Ok(v),
            }
        };
        let categorical = param == Param::DisturbanceAxis;
        let d = if let Some(rest) = dist.strip_prefix("values:") {
            let v: Vec<Value> = if categorical {
                rest.split(',').map(parse_axis).collect::<Result<_, _>>()?
            } else {
                nums(rest, None, "")?.into_iter().map(Value::Num).collect()
            };
            Dist::Points(v)
        } else if categorical {
            if dist.contains(':') {
                return Err(format!(
                    "disturbance_axis takes a name or values:NAME,... (x, y, z, phi, theta, psi, all), got `{dist}`"
                ));
            }
            Dist::Const(parse_axis(dist)?)
        } else if let Some(rest) = dist.strip_prefix("uniform:") {
            let v = nums(rest, Some(2), "uniform:A,B")?;
            if v[0] > v[1] {
                return Err(format!("uniform:A,B needs A <= B, got `{dist}`"));
            }
            Dist::Uniform(v[0], v[1])
        } else if let Some(rest) = dist.strip_prefix("normal:") {
            let parts: Vec<&str> = rest.split(',').collect();
            let [mean, sd] = parts[..] else {
                return Err(format!("expected normal:MEAN,SD, got `{dist}`"));
            };
            let mean = num(mean)?;
            let sd = parse_spread(sd.trim(), nominal, &param)?;
            Dist::Normal(mean, sd)
        } else if let Some(rest) = dist.strip_prefix("grid:") {
            let parts: Vec<&str> = rest.split(',').collect();
            let [a, b, n] = parts[..] else {
                return Err(format!("expected grid:A,B,N, got `{dist}`"));
            };
            let (a, b) = (num(a)?, num(b)?);
            let n: usize = n
                .trim()
                .parse()
                .ok()
                .filter(|n| (1..=100_000).contains(n))
                .ok_or_else(|| format!("grid:A,B,N needs N in 1..=100000, got `{n}`"))?;
            Dist::Points(
                (0..n)
                    .map(|k| {
                        let v = match k {
                            0 => a,
                            k if k == n - 1 => b,
                            k => a + (b - a) * k as f64 / (n - 1) as f64,
                        };
                        Value::Num(v)
                    })
                    .collect(),
            )
        } else if dist.contains(':') {
            return Err(format!(
                "unknown distribution `{dist}`; valid: uniform:A,B, normal:MEAN,SD, grid:A,B,N, values:A,B,..., or a constant (a `%` suffix is relative to the nominal value)"
            ));
        } else {
            Dist::Const(Value::Num(num(dist)?))
        };
        Ok(Vary { param, dist: d })
    }
}

fn parse_axis(s: &str) -> Result<Value, String> {
    let s = s.trim();
    if s == "all" {
        return Ok(Value::Axis(6));
    }
    AXES.iter()
        .position(|a| *a == s)
        .map(Value::Axis)
        .ok_or_else(|| {
            format!("unknown disturbance axis `{s}`; valid: x, y, z, phi, theta, psi, all")
        })
}

/// A number, or `P%`: `nominal * (1 + P/100)`.
fn parse_number(t: &str, nominal: Option<f64>, param: &Param) -> Result<f64, String> {
    let (v, relative) = match t.strip_suffix('%') {
        Some(p) => (p, true),
        None => (t, false),
    };
    let x: f64 = v
        .trim()
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite())
        .ok_or_else(|| format!("`{t}` is not a finite number"))?;
    if !relative {
        return Ok(x);
    }
    let n = relative_base(nominal, param)?;
    Ok(n * (1.0 + x / 100.0))
}

/// A spread (normal's SD): a number, or `P%` of the nominal value.
fn parse_spread(t: &str, nominal: Option<f64>, param: &Param) -> Result<f64, String> {
    let sd = match t.strip_suffix('%') {
        Some(p) => {
            let x: f64 = p
                .trim()
                .parse()
                .map_err(|_| format!("`{t}` is not a number"))?;
            relative_base(nominal, param)?.abs() * x / 100.0
        }
        None => t.parse().map_err(|_| format!("`{t}` is not a number"))?,
    };
    if sd.is_finite() && sd >= 0.0 {
        Ok(sd)
    } else {
        Err(format!(
            "normal's SD must be a finite number >= 0, got `{t}`"
        ))
    }
}

fn relative_base(nominal: Option<f64>, param: &Param) -> Result<f64, String> {
    match nominal {
        Some(n) if n != 0.0 => Ok(n),
        _ => Err(format!(
            "`%` is relative to the nominal {}, which is 0 here: give absolute values",
            param.name()
        )),
    }
}

/// `K/N`: the K-th (1-based) of N disjoint slices of the runs (run i belongs to i % N == K-1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl Shard {
    pub const WHOLE: Shard = Shard { k: 1, n: 1 };

    pub fn parse(s: &str) -> Result<Shard, String> {
        let bad = || format!("expected K/N with 1 <= K <= N (e.g. 2/8), got `{s}`");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        if k == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    pub fn contains(&self, run: usize) -> bool {
        run % self.n == self.k - 1
    }

    /// The run indices of this shard among `total`, in order.
    pub fn runs(&self, total: usize) -> impl Iterator<Item = usize> {
        (self.k - 1..total).step_by(self.n)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// A whole sweep: everything that determines its rows.
#[derive(Clone, Debug)]
pub struct SweepSpec {
    /// The run every variation starts from (its `controller` is replaced per controller).
    pub base: RunSpec,
    pub controllers: Vec<ControllerKind>,
    pub vary: Vec<Vary>,
    pub runs: usize,
    pub seed: u64,
}

/// The most runs one sweep may have (every run's values are checked before any flies).
pub const MAX_RUNS: usize = 10_000_000;

/// The values and seeds of one run index (shared by all controllers).
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    pub values: Vec<Value>,
    pub noise_seed: u64,
    pub sensor_seed: u64,
}

/// SplitMix64's first output for the seed `z` (the generator lossy-relay draws from): a
/// well-mixed u64 from any u64.
fn mix(z: u64) -> u64 {
    let z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a 64: a stable hash of text (names, the description).
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The seed of one stream: (sweep seed, run index, stream name) and nothing else.
fn stream_seed(seed: u64, run: usize, name: &str) -> u64 {
    mix(mix(mix(seed) ^ run as u64) ^ fnv1a(name))
}

/// One flight's result.
#[derive(Clone, Debug)]
pub struct Row {
    pub run: usize,
    pub controller: ControllerKind,
    pub draw: Draw,
    pub stats: FlightStats,
}

/// One figure of a row: its CSV column and how it is written.
type Figure = (&'static str, fn(&FlightStats) -> String);

/// The figures of a row after the varied values (deterministic ones only: no wall time), in
/// column order: the header and [`Row::fields`] both read this one list.
pub const FIGURES: [Figure; 16] = [
    ("rmse_x", |s| s.rmse.x.to_string()),
    ("rmse_y", |s| s.rmse.y.to_string()),
    ("rmse_z", |s| s.rmse.z.to_string()),
    ("final_error_m", |s| s.final_error_m.to_string()),
    ("max_abs_lx", |s| s.max_abs_lx.to_string()),
    ("max_abs_ly", |s| s.max_abs_ly.to_string()),
    ("t1_min", |s| s.t1_min.to_string()),
    ("t1_max", |s| s.t1_max.to_string()),
    ("max_abs_mpsi", |s| s.max_abs_mpsi.to_string()),
    ("max_tilt_deg", |s| s.max_tilt_deg.to_string()),
    ("saturated_ticks", |s| s.saturated_ticks.to_string()),
    ("input_fault_ticks", |s| s.input_fault_ticks.to_string()),
    ("ticks", |s| s.ticks.to_string()),
    ("sim_seconds", |s| s.sim_seconds.to_string()),
    ("diverged", |s| s.diverged.to_string()),
    ("divergence", |s| s.divergence.clone().unwrap_or_default()),
];

pub fn controller_name(c: ControllerKind) -> &'static str {
    match c {
        ControllerKind::Robust => "robust",
        ControllerKind::IdaPbc => "ida-pbc",
    }
}

impl SweepSpec {
    /// How many points the enumerated (`grid:`/`values:`) parameters span together.
    /// (Saturating: `validate` refuses more than [`MAX_RUNS`].)
    pub fn grid_points(&self) -> usize {
        self.vary
            .iter()
            .map(|v| match &v.dist {
                Dist::Points(p) => p.len(),
                _ => 1,
            })
            .fold(1usize, usize::saturating_mul)
    }

    /// The values and seeds of run `run`: grid point `run % grid_points()` (the last grid
    /// parameter varies fastest), random draws from that run's own streams.
    pub fn draw(&self, run: usize) -> Draw {
        let mut g = run % self.grid_points().max(1);
        let mut values = vec![Value::Num(0.0); self.vary.len()];
        for (i, v) in self.vary.iter().enumerate().rev() {
            values[i] = match &v.dist {
                Dist::Const(c) => *c,
                Dist::Points(p) => {
                    let x = p[g % p.len()];
                    g /= p.len();
                    x
                }
                Dist::Uniform(a, b) => {
                    let mut rng =
                        StdRng::seed_from_u64(stream_seed(self.seed, run, &v.param.name()));
                    let u: f64 = rng.random();
                    Value::Num(a + (b - a) * u)
                }
                Dist::Normal(m, sd) => {
                    let mut rng =
                        StdRng::seed_from_u64(stream_seed(self.seed, run, &v.param.name()));
                    let n = Normal::new(*m, *sd).expect("SD checked finite and >= 0");
                    Value::Num(n.sample(&mut rng))
                }
            };
        }
        Draw {
            values,
            noise_seed: stream_seed(self.seed, run, "#noise"),
            sensor_seed: stream_seed(self.seed, run, "#sensors"),
        }
    }

    /// The flight of run `run` for `controller`; the error names the parameter and the run.
    pub fn flight(&self, run: usize, controller: ControllerKind) -> Result<(Draw, Flight), String> {
        let draw = self.draw(run);
        let mut spec = self.base.clone();
        spec.controller = controller;
        spec.noise.seed = draw.noise_seed;
        spec.sensor_seed = draw.sensor_seed;
        let mut dist = spec
            .disturbance
            .unwrap_or(DisturbanceStep::uniform(0.0, 0.0));
        let mut dist_varied = false;
        for (v, value) in self.vary.iter().zip(&draw.values) {
            let x = match value {
                Value::Num(x) => *x,
                Value::Axis(_) => 0.0,
            };
            let m = &mut spec.model;
            match v.param {
                Param::Mass => m.params.mass_total = x,
                Param::MassSwash => m.params.mass_swash = x,
                Param::Stroke => m.params.stroke = x,
                Param::Inertia(i) => m.inertia_scale[i] = x,
                Param::ThrustGain => m.thrust_gain = x,
                Param::YawGain => m.yaw_moment_gain = x,
                Param::ServoTau => m.servo_tau_s = x,
                Param::Disturbance => {
                    dist.value = x;
                    dist_varied = true;
                }
                Param::DisturbanceTime => {
                    dist.start_s = x;
                    dist_varied = true;
                }
                Param::DisturbanceAxis => {
                    if let Value::Axis(a) = value {
                        dist.channels = [0.0; 6];
                        match a {
                            6 => dist.channels = DisturbanceStep::ALL,
                            a => dist.channels[*a] = 1.0,
                        }
                    }
                    dist_varied = true;
                }
                Param::Noise => {
                    if !(x.is_finite() && x >= 0.0) {
                        return Err(format!("run {run}: noise must be >= 0, got {x}"));
                    }
                    spec.noise = SensorNoise::from_sd(x, spec.noise.seed);
                }
                Param::LMax | Param::Gain { .. } => {}
            }
        }
        if dist_varied {
            spec.disturbance = Some(dist);
        }
        spec.validate()
            .map_err(|e| format!("run {run} ({}): {e}", describe(&self.vary, &draw)))?;
        let mut flight = spec.flight();
        let c = &mut flight.controller;
        for (v, value) in self.vary.iter().zip(&draw.values) {
            let Value::Num(x) = *value else { continue };
            match v.param {
                Param::LMax => c.limits.l_max = x as f32,
                Param::Gain { kind, axis: None } => {
                    for g in gain_array_mut(&mut c.gains, kind) {
                        *g = (*g as f64 * x) as f32;
                    }
                }
                Param::Gain {
                    kind,
                    axis: Some(a),
                } => gain_array_mut(&mut c.gains, kind)[a] = x as f32,
                _ => {}
            }
        }
        if !c.gains.is_valid() {
            return Err(format!(
                "run {run} ({}): every gain must be finite and > 0",
                describe(&self.vary, &draw)
            ));
        }
        if !(c.limits.l_max.is_finite() && c.limits.l_max > 0.0) {
            return Err(format!(
                "run {run}: l_max must be > 0, got {}",
                c.limits.l_max
            ));
        }
        Ok((draw, flight))
    }

    /// Checks the description and every run's values before anything flies.
    pub fn validate(&self) -> Result<(), String> {
        if self.controllers.is_empty() {
            return Err("--controller: at least one controller".into());
        }
        for (i, c) in self.controllers.iter().enumerate() {
            if self.controllers[..i].contains(c) {
                return Err(format!("--controller: {} given twice", controller_name(*c)));
            }
        }
        for (i, v) in self.vary.iter().enumerate() {
            if self.vary[..i].iter().any(|w| w.param == v.param) {
                return Err(format!("--vary: {} given twice", v.param.name()));
            }
            if v.param == Param::ServoTau && self.base.plant != PlantKind::Rigid {
                return Err("--vary servo_tau: the servo lag is on the rigid plant only (add --plant rigid)".into());
            }
            if v.param == Param::Noise && self.base.state == StateSource::Estimated {
                return Err(
                    "--vary noise adds noise to the truth; with --state estimated use --sensor"
                        .into(),
                );
            }
        }
        let g = self.grid_points();
        if self.runs == 0 {
            return Err("--runs must be at least 1".into());
        }
        if self.runs > MAX_RUNS || g > MAX_RUNS {
            return Err(format!(
                "--runs / the grid: at most {MAX_RUNS} runs in one sweep, got {} runs over {g} grid points",
                self.runs
            ));
        }
        if !self.runs.is_multiple_of(g) {
            return Err(format!(
                "--runs {} is not a multiple of the {g} grid points (the grid/values parameters' product)",
                self.runs
            ));
        }
        self.base.validate()?;
        for run in 0..self.runs {
            self.flight(run, self.controllers[0])?;
        }
        Ok(())
    }

    /// The CSV header: run, controller, the varied parameters, the seeds, the figures.
    pub fn header(&self) -> Vec<String> {
        let mut h = vec!["run".to_string(), "controller".into()];
        h.extend(self.vary.iter().map(|v| v.param.name()));
        h.extend(["noise_seed".into(), "sensor_seed".into()]);
        h.extend(FIGURES.iter().map(|(name, _)| name.to_string()));
        h
    }

    /// A stable id of the description (what decides the rows), for merge's checks.
    pub fn id(&self) -> String {
        let names: Vec<_> = self
            .controllers
            .iter()
            .map(|c| controller_name(*c))
            .collect();
        let text = format!(
            "{:?}|{:?}|{:?}|{}|{}",
            self.base, names, self.vary, self.runs, self.seed
        );
        format!("{:016x}", fnv1a(&text))
    }

    pub fn meta(&self, shard: Shard) -> Meta {
        Meta {
            id: self.id(),
            runs: self.runs,
            controllers: self
                .controllers
                .iter()
                .map(|c| controller_name(*c).to_string())
                .collect(),
            shard,
        }
    }
}

fn describe(vary: &[Vary], draw: &Draw) -> String {
    vary.iter()
        .zip(&draw.values)
        .map(|(v, x)| format!("{}={x}", v.param.name()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Flies the runs of `shard` on the current rayon pool (use `ThreadPool::install` to pick
/// one), in run order, every controller per run; `progress` is called after each flight.
pub fn run(
    spec: &SweepSpec,
    shard: Shard,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Row>, String> {
    let runs: Vec<usize> = shard.runs(spec.runs).collect();
    let per_run: Vec<Vec<Row>> = runs
        .par_iter()
        .map(|&run| {
            spec.controllers
                .iter()
                .map(|&controller| {
                    let (draw, flight) = spec.flight(run, controller)?;
                    let stats = scenario::fly(&flight, |_| {});
                    progress();
                    Ok(Row {
                        run,
                        controller,
                        draw,
                        stats,
                    })
                })
                .collect::<Result<Vec<_>, String>>()
        })
        .collect::<Result<_, String>>()?;
    Ok(per_run.into_iter().flatten().collect())
}

impl Row {
    /// The CSV fields, in [`SweepSpec::header`]'s order.
    pub fn fields(&self) -> Vec<String> {
        let mut f = vec![
            self.run.to_string(),
            controller_name(self.controller).into(),
        ];
        f.extend(self.draw.values.iter().map(|v| v.to_string()));
        f.push(self.draw.noise_seed.to_string());
        f.push(self.draw.sensor_seed.to_string());
        f.extend(FIGURES.iter().map(|(_, write)| write(&self.stats)));
        f
    }
}

/// What the CSV's first line says about the sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Meta {
    pub id: String,
    pub runs: usize,
    pub controllers: Vec<String>,
    pub shard: Shard,
}

const META_PREFIX: &str = "# sim-bridge sweep";

impl Meta {
    /// `# sim-bridge sweep id=... runs=... controllers=a,b [shard=K/N]` (no shard when whole).
    pub fn line(&self) -> String {
        let mut s = format!(
            "{META_PREFIX} id={} runs={} controllers={}",
            self.id,
            self.runs,
            self.controllers.join(",")
        );
        if self.shard != Shard::WHOLE {
            let _ = write!(s, " shard={}", self.shard);
        }
        s
    }

    pub fn parse(line: &str) -> Result<Meta, String> {
        let rest = line
            .strip_prefix(META_PREFIX)
            .ok_or("the first line is not a `# sim-bridge sweep` header: not a sweep CSV")?;
        let (mut id, mut runs, mut controllers, mut shard) = (None, None, None, Shard::WHOLE);
        for kv in rest.split_whitespace() {
            match kv.split_once('=') {
                Some(("id", v)) => id = Some(v.to_string()),
                Some(("runs", v)) => runs = v.parse().ok(),
                Some(("controllers", v)) => {
                    controllers = Some(v.split(',').map(str::to_string).collect())
                }
                Some(("shard", v)) => shard = Shard::parse(v)?,
                _ => return Err(format!("unknown header field `{kv}`")),
            }
        }
        match (id, runs, controllers) {
            (Some(id), Some(runs), Some(controllers)) => Ok(Meta {
                id,
                runs,
                controllers,
                shard,
            }),
            _ => Err("the header line lacks id, runs or controllers".into()),
        }
    }
}

/// A sweep CSV as text fields: what is written, merged, summarised and plotted.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub meta: Meta,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn from_rows(spec: &SweepSpec, shard: Shard, rows: &[Row]) -> Table {
        Table {
            meta: spec.meta(shard),
            header: spec.header(),
            rows: rows.iter().map(Row::fields).collect(),
        }
    }

    /// The CSV bytes: the header line, the column names, one line per row.
    pub fn to_csv(&self) -> Vec<u8> {
        let mut out = self.meta.line().into_bytes();
        out.push(b'\n');
        let mut w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(out);
        // Writing into a Vec cannot fail.
        let _ = w.write_record(&self.header);
        for r in &self.rows {
            let _ = w.write_record(r);
        }
        w.into_inner().unwrap_or_default()
    }

    pub fn parse(text: &str) -> Result<Table, String> {
        let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
        let meta = Meta::parse(first.trim_end_matches('\r'))?;
        let mut r = csv::ReaderBuilder::new()
            .has_headers(true)
            .from_reader(rest.as_bytes());
        let header: Vec<String> = r
            .headers()
            .map_err(|e| format!("column names: {e}"))?
            .iter()
            .map(str::to_string)
            .collect();
        if header.first().map(String::as_str) != Some("run") {
            return Err("the column names do not start with `run`".into());
        }
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| format!("{e}"))?;
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(Table { meta, header, rows })
    }

    fn column(&self, name: &str) -> Result<usize, String> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("no column `{name}`"))
    }

    fn run_of(row: &[String]) -> Result<usize, String> {
        row.first()
            .and_then(|r| r.parse().ok())
            .ok_or_else(|| format!("bad run index in row `{}`", row.join(",")))
    }

    /// The numbers of a column (a categorical axis as its index; unparsable as NaN).
    fn numbers(&self, col: usize) -> Vec<f64> {
        self.rows
            .iter()
            .map(|r| {
                let s = r.get(col).map(String::as_str).unwrap_or("");
                s.parse()
                    .ok()
                    .or_else(|| {
                        parse_axis(s).ok().map(|v| match v {
                            Value::Axis(a) => a as f64,
                            Value::Num(x) => x,
                        })
                    })
                    .unwrap_or(f64::NAN)
            })
            .collect()
    }
}

/// Joins shard tables into the table the unsharded run writes. Refuses tables of different
/// sweeps, a missing or repeated shard, and missing or repeated runs.
pub fn merge(tables: &[(String, Table)]) -> Result<Table, String> {
    let Some((first_name, first)) = tables.first() else {
        return Err("merge needs at least one file".into());
    };
    let n = first.meta.shard.n;
    let mut seen: Vec<Option<&str>> = vec![None; n];
    for (name, t) in tables {
        let m = &t.meta;
        if m.id != first.meta.id
            || m.runs != first.meta.runs
            || m.controllers != first.meta.controllers
            || t.header != first.header
        {
            return Err(format!(
                "{name} is from another sweep than {first_name} (id {} vs {}, runs {} vs {})",
                m.id, first.meta.id, m.runs, first.meta.runs
            ));
        }
        if m.shard.n != n {
            return Err(format!(
                "{name} is shard {} but {first_name} is of {n} shards",
                m.shard
            ));
        }
        if let Some(other) = seen[m.shard.k - 1] {
            return Err(format!("shard {} given twice: {other} and {name}", m.shard));
        }
        seen[m.shard.k - 1] = Some(name);
    }
    if let Some(k) = seen.iter().position(Option::is_none) {
        return Err(format!("shard {}/{n} is missing", k + 1));
    }
    let controllers = &first.meta.controllers;
    let c_col = 1;
    let mut rows: Vec<(usize, usize, &Vec<String>)> = Vec::new();
    for (name, t) in tables {
        for r in &t.rows {
            let run = Table::run_of(r)?;
            let c = r
                .get(c_col)
                .and_then(|c| controllers.iter().position(|x| x == c))
                .ok_or_else(|| format!("{name}: run {run} has an unknown controller"))?;
            if run >= first.meta.runs || !t.meta.shard.contains(run) {
                return Err(format!(
                    "{name}: run {run} does not belong to shard {}",
                    t.meta.shard
                ));
            }
            if r.len() != first.header.len() {
                return Err(format!(
                    "{name}: run {run} has {} fields, not {}",
                    r.len(),
                    first.header.len()
                ));
            }
            rows.push((run, c, r));
        }
    }
    rows.sort_by_key(|(run, c, _)| (*run, *c));
    let mut expect = (0..first.meta.runs).flat_map(|r| (0..controllers.len()).map(move |c| (r, c)));
    for (run, c, _) in &rows {
        match expect.next() {
            Some(e) if e == (*run, *c) => {}
            Some((r, c2)) => {
                return Err(if (r, c2) < (*run, *c) {
                    format!("run {r} ({}) is missing", controllers[c2])
                } else {
                    format!("run {run} ({}) appears twice", controllers[*c])
                })
            }
            None => return Err(format!("run {run} ({}) appears twice", controllers[*c])),
        }
    }
    if let Some((r, c)) = expect.next() {
        return Err(format!("run {r} ({}) is missing", controllers[c]));
    }
    Ok(Table {
        meta: Meta {
            shard: Shard::WHOLE,
            ..first.meta.clone()
        },
        header: first.header.clone(),
        rows: rows.into_iter().map(|(_, _, r)| r.clone()).collect(),
    })
}

/// p50, p95 and max (nearest rank: each is one of the values).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

fn percentiles(v: &mut [f64]) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Some(Percentiles {
        p50: rank(0.5),
        p95: rank(0.95),
        max: v[v.len() - 1],
    })
}

/// One controller's share of a sweep.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ControllerSummary {
    pub controller: String,
    pub runs: usize,
    pub diverged: usize,
    /// Runs that did not diverge and stayed below the threshold on all three axes.
    pub within_threshold: usize,
    /// Per-axis RMSE over the runs that did not diverge (null when all diverged).
    pub rmse_x: Option<Percentiles>,
    pub rmse_y: Option<Percentiles>,
    pub rmse_z: Option<Percentiles>,
}

struct Figures {
    controller: Vec<String>,
    rmse: [Vec<f64>; 3],
    diverged: Vec<bool>,
}

fn figures(t: &Table) -> Result<Figures, String> {
    let cc = t.column("controller")?;
    let dc = t.column("diverged")?;
    let rmse = [
        t.numbers(t.column("rmse_x")?),
        t.numbers(t.column("rmse_y")?),
        t.numbers(t.column("rmse_z")?),
    ];
    Ok(Figures {
        controller: t
            .rows
            .iter()
            .map(|r| r.get(cc).cloned().unwrap_or_default())
            .collect(),
        rmse,
        diverged: t
            .rows
            .iter()
            .map(|r| r.get(dc).map(String::as_str) != Some("false"))
            .collect(),
    })
}

impl Figures {
    fn holds(&self, i: usize, threshold: &[f64; 3]) -> bool {
        !self.diverged[i] && (0..3).all(|a| self.rmse[a][i] < threshold[a])
    }
}

/// Per controller: runs, diverged, within the threshold, RMSE percentiles (non-diverged runs).
pub fn summarize(t: &Table, threshold: &[f64; 3]) -> Result<Vec<ControllerSummary>, String> {
    let f = figures(t)?;
    let mut out = Vec::new();
    for c in &t.meta.controllers {
        let idx: Vec<usize> = (0..t.rows.len())
            .filter(|&i| &f.controller[i] == c)
            .collect();
        let ok: Vec<usize> = idx.iter().copied().filter(|&i| !f.diverged[i]).collect();
        let axis =
            |a: usize| percentiles(&mut ok.iter().map(|&i| f.rmse[a][i]).collect::<Vec<_>>());
        out.push(ControllerSummary {
            controller: c.clone(),
            runs: idx.len(),
            diverged: idx.len() - ok.len(),
            within_threshold: idx.iter().filter(|&&i| f.holds(i, threshold)).count(),
            rmse_x: axis(0),
            rmse_y: axis(1),
            rmse_z: axis(2),
        });
    }
    Ok(out)
}

/// A short text table of a summary.
pub fn summary_text(s: &[ControllerSummary], threshold: &[f64; 3]) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "controller  runs diverged below({}/{}/{})  RMSE [m] p50 / p95 / max (runs that did not diverge)",
        threshold[0], threshold[1], threshold[2]
    );
    for c in s {
        let _ = writeln!(
            o,
            "{:<10} {:>5} {:>8} {:>6}",
            c.controller, c.runs, c.diverged, c.within_threshold
        );
        for (name, p) in [("x", c.rmse_x), ("y", c.rmse_y), ("z", c.rmse_z)] {
            match p {
                Some(p) => {
                    let _ = writeln!(o, "    {name}: {:.4} / {:.4} / {:.4}", p.p50, p.p95, p.max);
                }
                None => {
                    let _ = writeln!(o, "    {name}: - (every run diverged)");
                }
            }
        }
    }
    o
}

/// A colour for `t` in [0, 1]: dark blue - teal - green - yellow (viridis-like).
fn colour(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let l = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(l(a.0, b.0), l(a.1, b.1), l(a.2, b.2))
}

/// A label with three significant digits (log axes otherwise print 0.7000000000000001).
fn significant(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let decimals = (2 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

/// A deterministic jitter in [-1, 1] for a row (strip plots).
fn jitter(i: usize) -> f64 {
    (mix(i as u64) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// `rmse.svg`: per axis, each controller's RMSE of every run that did not diverge (a strip,
/// log scale), its p50 (thick) and p95 (thin) marks, the threshold as a red line.
pub fn plot_rmse(t: &Table, threshold: &[f64; 3], path: &Path) -> PlotResult {
    let f = figures(t)?;
    let controllers = &t.meta.controllers;
    let root = SVGBackend::new(path, (1500, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let diverged = f.diverged.iter().filter(|d| **d).count();
    let (top, body) = root.split_vertically(40);
    top.titled(
        &format!(
            "RMSE per run ({} rows, {diverged} diverged and not shown); red: threshold",
            t.rows.len()
        ),
        ("sans-serif", 20),
    )?;
    let panels = body.split_evenly((1, 3));
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        let vals: Vec<f64> = (0..t.rows.len())
            .filter(|&i| !f.diverged[i] && f.rmse[a][i] > 0.0)
            .map(|i| f.rmse[a][i])
            .chain([threshold[a]])
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min) / 1.5;
        let hi = vals.iter().copied().fold(0.0, f64::max) * 1.5;
        let mut chart = ChartBuilder::on(&panels[a])
            .caption(format!("RMSE {name} [m]"), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..controllers.len() as f64, (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .y_label_formatter(&|v| significant(*v))
            .x_labels(controllers.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 1e-6 {
                    controllers.get(i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .draw()?;
        for (ci, c) in controllers.iter().enumerate() {
            let x0 = ci as f64 + 0.5;
            let mut v: Vec<f64> = Vec::new();
            let points: Vec<(f64, f64)> = (0..t.rows.len())
                .filter(|&i| &f.controller[i] == c && !f.diverged[i] && f.rmse[a][i] > 0.0)
                .map(|i| {
                    v.push(f.rmse[a][i]);
                    (x0 + 0.3 * jitter(i), f.rmse[a][i])
                })
                .collect();
            chart.draw_series(
                points
                    .iter()
                    .map(|p| Circle::new(*p, 2, BLUE.mix(0.5).filled())),
            )?;
            if let Some(p) = percentiles(&mut v) {
                chart.draw_series(LineSeries::new(
                    [(x0 - 0.38, p.p50), (x0 + 0.38, p.p50)],
                    BLACK.stroke_width(3),
                ))?;
                chart.draw_series(LineSeries::new(
                    [(x0 - 0.3, p.p95), (x0 + 0.3, p.p95)],
                    BLACK.stroke_width(1),
                ))?;
            }
        }
        chart.draw_series(LineSeries::new(
            [
                (0.0, threshold[a]),
                (controllers.len() as f64, threshold[a]),
            ],
            RED.stroke_width(1),
        ))?;
    }
    root.present()?;
    Ok(())
}

/// `map.svg`: per controller, the 3-D RMSE over two varied parameters (colour, log scale,
/// the worst run at each point), a black cross where a run diverged and a white dot where
/// every run there stayed below the threshold on all axes.
pub fn plot_map(t: &Table, p1: &str, p2: &str, threshold: &[f64; 3], path: &Path) -> PlotResult {
    let f = figures(t)?;
    let grid = MapGrid::new(t, &f, p1, p2)?;
    let shade = LogShade::of(&grid.r3, &f);
    let (ex, ey) = (&grid.ex, &grid.ey);
    let controllers = &t.meta.controllers;
    let root =
        SVGBackend::new(path, (620 * controllers.len() as u32 + 120, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(50);
    top.titled(
        &format!(
            "3-D RMSE over {p1} x {p2}: worst run per point; X diverged, white dot: all below {}/{}/{} m",
            threshold[0], threshold[1], threshold[2]
        ),
        ("sans-serif", 18),
    )?;
    let (maps, bar) = body.split_horizontally(620 * controllers.len() as u32);
    let panels = maps.split_evenly((1, controllers.len()));
    for (ci, c) in controllers.iter().enumerate() {
        let mut chart = ChartBuilder::on(&panels[ci])
            .caption(c, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(ex[0]..ex[ex.len() - 1], ey[0]..ey[ey.len() - 1])?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(p1)
            .y_desc(p2)
            .draw()?;
        let rows: Vec<usize> = (0..t.rows.len())
            .filter(|&i| &f.controller[i] == c)
            .collect();
        let map = MapPanel {
            grid: &grid,
            figures: &f,
            rows: &rows,
            shade,
            threshold,
        };
        if grid.cells {
            map.draw_cells(&mut chart)?;
        } else {
            map.draw_points(&mut chart)?;
        }
    }
    shade.draw_bar(&bar)?;
    root.present()?;
    Ok(())
}

/// The two parameters of a map: each row's values, their distinct values and cell edges,
/// and each row's 3-D RMSE.
struct MapGrid {
    xs: Vec<f64>,
    ys: Vec<f64>,
    ux: Vec<f64>,
    uy: Vec<f64>,
    ex: Vec<f64>,
    ey: Vec<f64>,
    r3: Vec<f64>,
    /// Cells on a grid (few distinct values), points otherwise (random draws).
    cells: bool,
}

impl MapGrid {
    fn new(t: &Table, f: &Figures, p1: &str, p2: &str) -> Result<Self, String> {
        let xs = t.numbers(
            t.column(p1)
                .map_err(|e| format!("--map: {e} (varied parameters only)"))?,
        );
        let ys = t.numbers(
            t.column(p2)
                .map_err(|e| format!("--map: {e} (varied parameters only)"))?,
        );
        let r3: Vec<f64> = (0..t.rows.len())
            .map(|i| (0..3).map(|a| f.rmse[a][i].powi(2)).sum::<f64>().sqrt())
            .collect();
        let (ux, uy) = (distinct(&xs), distinct(&ys));
        if ux.is_empty() || uy.is_empty() {
            return Err("--map: the parameters have no numeric values".into());
        }
        let cells = ux.len() <= 60 && uy.len() <= 60;
        let (ex, ey) = (cell_edges(&ux), cell_edges(&uy));
        Ok(MapGrid {
            xs,
            ys,
            ux,
            uy,
            ex,
            ey,
            r3,
            cells,
        })
    }
}

/// The distinct finite values of `v`, sorted.
fn distinct(v: &[f64]) -> Vec<f64> {
    let mut u: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    u.sort_by(f64::total_cmp);
    u.dedup();
    u
}

/// The edges of the cells around sorted distinct values (not empty): half-way between
/// neighbours, half a step beyond the ends.
fn cell_edges(u: &[f64]) -> Vec<f64> {
    let half = if u.len() > 1 {
        (u[1] - u[0]) * 0.5
    } else {
        u[0].abs().max(1.0) * 0.05
    };
    let last = if u.len() > 1 {
        (u[u.len() - 1] - u[u.len() - 2]) * 0.5
    } else {
        half
    };
    let mut e = vec![u[0] - half];
    e.extend(u.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    e.push(u[u.len() - 1] + last);
    e
}

/// The map's colour scale: log10 of the smallest and largest 3-D RMSE of the runs that
/// did not diverge.
#[derive(Clone, Copy)]
struct LogShade {
    c0: f64,
    c1: f64,
}

impl LogShade {
    fn of(r3: &[f64], f: &Figures) -> Self {
        let ok: Vec<f64> = (0..r3.len())
            .filter(|&i| !f.diverged[i] && r3[i] > 0.0)
            .map(|i| r3[i].log10())
            .collect();
        LogShade {
            c0: ok.iter().copied().fold(f64::INFINITY, f64::min),
            c1: ok.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    fn at(&self, r: f64) -> RGBColor {
        let (c0, c1) = (self.c0, self.c1);
        colour(if c1 > c0 {
            (r.log10() - c0) / (c1 - c0)
        } else {
            0.5
        })
    }

    /// The colour bar: 3-D RMSE [m], log scale (nothing without a finite range).
    fn draw_bar<DB: DrawingBackend>(
        &self,
        bar: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> PlotResult
    where
        DB::ErrorType: 'static,
    {
        let (c0, c1) = (self.c0, self.c1);
        if !(c1.is_finite() && c0.is_finite()) {
            return Ok(());
        }
        let (lo, hi) = (10f64.powf(c0), 10f64.powf(c1).max(10f64.powf(c0) * 1.0001));
        let mut cb = ChartBuilder::on(bar)
            .margin_top(30)
            .margin_bottom(50)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1.0, (lo..hi).log_scale())?;
        cb.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_style(("sans-serif", 14))
            .y_label_formatter(&|v| significant(*v))
            .y_desc("3-D RMSE [m]")
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
        let n = 100;
        cb.draw_series((0..n).map(|k| {
            let a = lo * (hi / lo).powf(k as f64 / n as f64);
            let b = lo * (hi / lo).powf((k + 1) as f64 / n as f64);
            Rectangle::new([(0.0, a), (1.0, b)], self.at(a).filled())
        }))?;
        Ok(())
    }
}

/// The chart of one map panel.
type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// One controller's panel of the map: its rows on the grid.
struct MapPanel<'a> {
    grid: &'a MapGrid,
    figures: &'a Figures,
    rows: &'a [usize],
    shade: LogShade,
    threshold: &'a [f64; 3],
}

impl MapPanel<'_> {
    /// One cell per grid point, coloured by its worst run; X: a run diverged, white dot: all
    /// runs hold the threshold.
    fn draw_cells<DB: DrawingBackend>(&self, chart: &mut MapChart<'_, DB>) -> PlotResult
    where
        DB::ErrorType: 'static,
    {
        let (g, f) = (self.grid, self.figures);
        let (ux, uy, ex, ey) = (&g.ux, &g.uy, &g.ex, &g.ey);
        // Each row's cell, found once (not a scan of all rows per cell).
        let slot = |u: &[f64], v: f64| {
            let k = u.partition_point(|w| *w < v);
            (k < u.len() && u[k] == v).then_some(k)
        };
        let mut at_cell: Vec<Vec<usize>> = vec![Vec::new(); ux.len() * uy.len()];
        for &i in self.rows {
            if let (Some(ix), Some(iy)) = (slot(ux, g.xs[i]), slot(uy, g.ys[i])) {
                at_cell[ix * uy.len() + iy].push(i);
            }
        }
        for (ix, x) in ux.iter().enumerate() {
            for (iy, y) in uy.iter().enumerate() {
                let at = &at_cell[ix * uy.len() + iy];
                if at.is_empty() {
                    continue;
                }
                let div = at.iter().any(|&i| f.diverged[i]);
                let worst = at
                    .iter()
                    .filter(|&&i| !f.diverged[i])
                    .map(|&i| g.r3[i])
                    .fold(0.0, f64::max);
                let rect = [(ex[ix], ey[iy]), (ex[ix + 1], ey[iy + 1])];
                let fill = if div && worst == 0.0 {
                    RGBColor(200, 200, 200)
                } else {
                    self.shade.at(worst)
                };
                chart.draw_series([Rectangle::new(rect, fill.filled())])?;
                let centre = (*x, *y);
                if div {
                    chart.draw_series([Cross::new(centre, 6, BLACK.stroke_width(2))])?;
                } else if at.iter().all(|&i| f.holds(i, self.threshold)) {
                    chart.draw_series([Circle::new(centre, 4, WHITE.filled())])?;
                }
            }
        }
        Ok(())
    }

    /// One point per run (random draws).
    fn draw_points<DB: DrawingBackend>(&self, chart: &mut MapChart<'_, DB>) -> PlotResult
    where
        DB::ErrorType: 'static,
    {
        let (g, f) = (self.grid, self.figures);
        for &i in self.rows {
            let p = (g.xs[i], g.ys[i]);
            if f.diverged[i] {
                chart.draw_series([Cross::new(p, 4, BLACK.stroke_width(1))])?;
            } else {
                chart.draw_series([Circle::new(p, 3, self.shade.at(g.r3[i]).filled())])?;
                if f.holds(i, self.threshold) {
                    chart.draw_series([Circle::new(p, 1, WHITE.filled())])?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_name_parses_back_to_itself() {
        let gains = GAIN_NAMES.iter().flat_map(|&(_, kind)| {
            std::iter::once(Param::Gain { kind, axis: None }).chain((0..AXES.len()).map(move |a| {
                Param::Gain {
                    kind,
                    axis: Some(a),
                }
            }))
        });
        for p in NAMED_PARAMS.iter().map(|&(_, p)| p).chain(gains) {
            assert_eq!(Param::parse(&p.name()), Ok(p), "{}", p.name());
        }
        let e = Param::parse("gains.kq").unwrap_err();
        assert!(
            e.contains("`gains.kq`") && e.ends_with(&param_names()),
            "{e}"
        );
        assert_eq!(
            param_names(),
            "mass, mass_swash, stroke, ixx, iyy, izz, thrust_gain, yaw_gain, servo_tau, l_max, \
             disturbance, disturbance_time, disturbance_axis, noise, gains.kp|kd|ki (factor on \
             all six), gains.kp|kd|ki.x|y|z|phi|theta|psi"
        );
    }
}
