//! `sim-bridge sweep`: the command line of the Monte-Carlo sweeps (the engine is
//! `sim_bridge::runs::sweep`). A `--config FILE.toml` is turned into the flags it stands for, placed
//! before the command line's own, so the command line overrides or adds to it.

use crate::flight_args::{spec_from, FlightArgs, SensingArgs};
use crate::usage::usage_error;
use clap::{Args, Parser, Subcommand};
use sim_bridge::runs::report;
use sim_bridge::runs::scenario::{ControllerKind, ScenarioKind};
use sim_bridge::runs::sweep::{self, Shard, SweepSpec, Table, Vary};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    args_override_self = true
)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Join the CSVs of `--shard K/N` runs into exactly the CSV the unsharded sweep writes.
    Merge(MergeArgs),
}

#[derive(Args)]
struct MergeArgs {
    /// The shards' CSV files (all N of one sweep, any order).
    #[arg(required = true, value_name = "FILES")]
    files: Vec<PathBuf>,
    /// Write the merged CSV here.
    #[arg(long, value_name = "FILE.csv")]
    out: Option<PathBuf>,
    #[command(flatten)]
    report: ReportArgs,
}

/// What is reported about the rows (the sweep's and merge's).
#[derive(Args, Clone)]
struct ReportArgs {
    /// Print the summary as one JSON object (runs, diverged, RMSE percentiles per controller).
    #[arg(long)]
    json: bool,
    /// Write rmse.svg (and map.svg with --map) into this folder.
    #[arg(long, value_name = "DIR")]
    plot_dir: Option<PathBuf>,
    /// Draw map.svg over these two varied parameters, e.g. mass,disturbance.
    #[arg(long, value_name = "P1,P2")]
    map: Option<String>,
    /// RMSE threshold per axis X,Y,Z [m] for "holds" [default: the paper's robust Table 1
    /// figures 0.2022,0.1410,0.0604].
    #[arg(long, value_name = "X,Y,Z")]
    threshold: Option<String>,
}

#[derive(Clone)]
struct Controllers(Vec<ControllerKind>);

fn parse_controllers(s: &str) -> Result<Controllers, String> {
    use clap::ValueEnum;
    s.split(',')
        .map(|c| {
            ControllerKind::from_str(c.trim(), false)
                .map_err(|_| format!("unknown controller `{c}`; valid: robust, ida-pbc"))
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Controllers)
}

#[derive(Args, Clone)]
struct RunArgs {
    /// Which scenario: rest-to-rest (paper's A) or helix (paper's B) [or `scenario` in --config].
    #[arg(value_enum)]
    scenario: Option<ScenarioKind>,
    /// A TOML description (keys as the long flags, `[vary]` NAME = "DIST"); flags given on the
    /// command line override or add to it. See tools/sweeps/.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Controller(s), comma separated: robust, ida-pbc; all fly the same draws.
    #[arg(long, value_name = "LIST", value_parser = parse_controllers)]
    controller: Option<Controllers>,
    /// Number of runs (draws) [default: the grid's point count, 1 without a grid].
    #[arg(long)]
    runs: Option<usize>,
    /// Seed of the sweep: run i's draws and sensor seeds derive from (seed, i) alone.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A varied parameter NAME=DIST (repeatable): uniform:A,B, normal:MEAN,SD, grid:A,B,N,
    /// values:A,B,..., or a constant; `%` is relative to the nominal value.
    #[arg(long = "vary", value_name = "NAME=DIST")]
    vary: Vec<String>,
    /// Run only the K-th of N disjoint slices of the runs (1-based; run i if i % N == K-1).
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Write one CSV row per run and controller here.
    #[arg(long, value_name = "FILE.csv")]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    report: ReportArgs,
    #[command(flatten)]
    flight: FlightArgs,
    #[command(flatten)]
    sensing: SensingArgs,
}

/// The sweep's arguments parsed again with the --config file's flags in front.
#[derive(Parser)]
#[command(name = "sim-bridge sweep", args_override_self = true)]
struct Reparse {
    #[command(flatten)]
    run: RunArgs,
}

pub fn run(args: SweepArgs) -> ExitCode {
    match args.command {
        Some(SweepCommand::Merge(m)) => run_merge(m),
        None => run_sweep(args.run),
    }
}

/// The entries of `t` under their dotted names: TOML reads `gains.kp.x = ...` as nested tables,
/// the sweep's names are the dotted keys.
fn dotted_entries<'a>(
    prefix: &str,
    t: &'a dyn toml_edit::TableLike,
    out: &mut Vec<(String, &'a toml_edit::Item)>,
) {
    for (name, item) in t.iter() {
        let name = format!("{prefix}{name}");
        match item.as_table_like() {
            Some(sub) => dotted_entries(&format!("{name}."), sub, out),
            None => out.push((name, item)),
        }
    }
}

/// The flags a TOML description stands for (`scenario` as the positional argument).
fn config_flags(path: &Path, with_scenario: bool) -> Result<Vec<String>, String> {
    use toml_edit::Value as V;
    let at = |e: String| format!("--config {}: {e}", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| at(e.to_string()))?;
    let doc: toml_edit::DocumentMut = text.parse().map_err(|e| at(format!("{e}")))?;
    let scalar = |key: &str, v: &V| -> Result<String, String> {
        Ok(match v {
            V::String(s) => s.value().clone(),
            V::Integer(i) => i.value().to_string(),
            V::Float(f) => f.value().to_string(),
            V::Array(a) => a
                .iter()
                .map(|x| match x {
                    V::String(s) => Ok(s.value().clone()),
                    V::Integer(i) => Ok(i.value().to_string()),
                    V::Float(f) => Ok(f.value().to_string()),
                    _ => Err(at(format!("`{key}`: arrays hold strings or numbers"))),
                })
                .collect::<Result<Vec<_>, _>>()?
                .join(","),
            _ => return Err(at(format!("`{key}`: expected a string, number or array"))),
        })
    };
    let mut flags = Vec::new();
    for (key, item) in doc.iter() {
        match key {
            "config" => return Err(at("`config` cannot name another file".into())),
            "scenario" => {
                if with_scenario {
                    let v = item
                        .as_value()
                        .ok_or_else(|| at("`scenario` is a string".into()))?;
                    flags.push(scalar(key, v)?);
                }
            }
            "vary" | "sensor" => {
                let t = item
                    .as_table_like()
                    .ok_or_else(|| at(format!("`{key}` is a table: NAME = \"...\"")))?;
                let mut entries = Vec::new();
                dotted_entries("", t, &mut entries);
                for (name, v) in entries {
                    let v = v
                        .as_value()
                        .ok_or_else(|| at(format!("`{key}.{name}` is not a value")))?;
                    let mut s = scalar(&name, v)?;
                    // An array of numbers under [vary] is the values: form.
                    if key == "vary" && v.is_array() {
                        s = format!("values:{s}");
                    }
                    flags.push(format!("--{key}={name}={s}"));
                }
            }
            _ => {
                let flag = key.replace('_', "-");
                match item.as_value() {
                    Some(V::Boolean(b)) => {
                        if *b.value() {
                            flags.push(format!("--{flag}"));
                        }
                    }
                    Some(v) => flags.push(format!("--{flag}={}", scalar(key, v)?)),
                    None => return Err(at(format!("`{key}` is not a value"))),
                }
            }
        }
    }
    Ok(flags)
}

fn reparse(path: &Path, cli_has_scenario: bool) -> Result<RunArgs, String> {
    let mut argv: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if argv.get(1).and_then(|a| a.to_str()) != Some("sweep") {
        return Err("--config: expected `sim-bridge sweep ...`".into());
    }
    let cli = argv.split_off(2);
    let mut all: Vec<std::ffi::OsString> = vec!["sim-bridge sweep".into()];
    all.extend(
        config_flags(path, !cli_has_scenario)?
            .into_iter()
            .map(Into::into),
    );
    all.extend(cli);
    Reparse::try_parse_from(all)
        .map(|r| r.run)
        .map_err(|e| format!("with --config {}: {}", path.display(), e.render()))
}

fn parse_threshold(r: &ReportArgs) -> Result<[f64; 3], String> {
    let Some(s) = &r.threshold else {
        return Ok(report::paper_helix_rmse(ControllerKind::Robust));
    };
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--threshold: expected X,Y,Z in metres, got `{s}`"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|t| t.is_finite() && *t > 0.0) => Ok([x, y, z]),
        _ => Err(format!(
            "--threshold: expected three numbers > 0, got `{s}`"
        )),
    }
}

/// The two --map parameters, checked against the CSV's varied columns.
fn parse_map(r: &ReportArgs, varied: &[String]) -> Result<Option<(String, String)>, String> {
    let Some(m) = &r.map else { return Ok(None) };
    if r.plot_dir.is_none() {
        return Err("--map draws into --plot-dir DIR: give it too".into());
    }
    let Some((a, b)) = m.split_once(',') else {
        return Err(format!("--map: expected P1,P2, got `{m}`"));
    };
    for p in [a, b] {
        if !varied.iter().any(|v| v == p) {
            return Err(format!(
                "--map: `{p}` is not a varied parameter (varied: {})",
                varied.join(", ")
            ));
        }
    }
    Ok(Some((a.to_string(), b.to_string())))
}

fn run_sweep(mut a: RunArgs) -> ExitCode {
    if let Some(path) = a.config.clone() {
        match reparse(&path, a.scenario.is_some()) {
            Ok(r) => a = r,
            Err(e) => return usage_error(&e),
        }
    }
    match prepare(&a) {
        Ok((spec, shard, threshold, map)) => fly(&a, &spec, shard, &threshold, map),
        Err(e) => usage_error(&e),
    }
}

type Prepared = (SweepSpec, Shard, [f64; 3], Option<(String, String)>);

fn prepare(a: &RunArgs) -> Result<Prepared, String> {
    let scenario = a.scenario.ok_or(
        "sweep needs a scenario (rest-to-rest or helix), on the command line or as `scenario` in --config",
    )?;
    let controllers = a
        .controller
        .clone()
        .map_or(vec![ControllerKind::Robust], |c| c.0);
    // Each run's noise seed is derived; the base seed is a placeholder.
    let base = spec_from(scenario, &a.flight, &a.sensing, controllers[0], 0)?;
    let mut vary: Vec<Vary> = Vec::new();
    for s in &a.vary {
        let v = Vary::parse(s, &base).map_err(|e| format!("--vary {s}: {e}"))?;
        // A later --vary of the same name (the command line after --config) replaces it.
        match vary.iter().position(|w| w.param == v.param) {
            Some(i) => vary[i] = v,
            None => vary.push(v),
        }
    }
    let mut spec = SweepSpec {
        base,
        controllers,
        vary,
        runs: 0,
        seed: a.seed,
    };
    spec.runs = a.runs.unwrap_or(spec.grid_points());
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).map_err(|e| format!("--shard: {e}"))?,
        None => Shard::WHOLE,
    };
    if a.threads == Some(0) {
        return Err("--threads must be at least 1".into());
    }
    let threshold = parse_threshold(&a.report)?;
    let varied: Vec<String> = spec.vary.iter().map(|v| v.param.name()).collect();
    let map = parse_map(&a.report, &varied)?;
    spec.validate()?;
    Ok((spec, shard, threshold, map))
}

fn fly(
    a: &RunArgs,
    spec: &SweepSpec,
    shard: Shard,
    threshold: &[f64; 3],
    map: Option<(String, String)>,
) -> ExitCode {
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: thread pool: {e}");
            return ExitCode::from(1);
        }
    };
    let runs = shard.runs(spec.runs).count();
    let flights = (runs * spec.controllers.len()) as u64;
    let bar = if a.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(flights)
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{bar:40} {pos}/{len} flights  {per_sec}  eta {eta}",
    ) {
        bar.set_style(style);
    }
    let t0 = Instant::now();
    let rows = pool.install(|| sweep::run(spec, shard, &|| bar.inc(1)));
    let wall = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let rows = match rows {
        Ok(r) => r,
        Err(e) => return usage_error(&e),
    };
    let table = Table::from_rows(spec, shard, &rows);
    if let Some(path) = &a.out {
        if let Err(e) = std::fs::write(path, table.to_csv()) {
            eprintln!("error: --out {}: {e}", path.display());
            return ExitCode::from(1);
        }
    }
    report(&table, &a.report, threshold, map, Some((wall, threads)))
}

fn report(
    table: &Table,
    r: &ReportArgs,
    threshold: &[f64; 3],
    map: Option<(String, String)>,
    timing: Option<(f64, usize)>,
) -> ExitCode {
    let summary = match sweep::summarize(table, threshold) {
        Ok(s) => s,
        Err(e) => return usage_error(&e),
    };
    if let Some(dir) = &r.plot_dir {
        let plots = std::fs::create_dir_all(dir)
            .map_err(|e| e.to_string())
            .and_then(|_| {
                sweep::plot_rmse(table, threshold, &dir.join("rmse.svg")).map_err(|e| e.to_string())
            })
            .and_then(|_| match &map {
                Some((p1, p2)) => sweep::plot_map(table, p1, p2, threshold, &dir.join("map.svg"))
                    .map_err(|e| e.to_string()),
                None => Ok(()),
            });
        if let Err(e) = plots {
            eprintln!("error: --plot-dir {}: {e}", dir.display());
            return ExitCode::from(1);
        }
    }
    let runs_here = table.rows.len() / table.meta.controllers.len().max(1);
    if r.json {
        let mut v = serde_json::json!({
            "id": table.meta.id,
            "runs": runs_here,
            "sweep_runs": table.meta.runs,
            "shard": table.meta.shard.to_string(),
            "flights": table.rows.len(),
            "threshold": threshold,
            "rmse_over": "runs that did not diverge",
            "controllers": summary,
        });
        if let Some((wall, threads)) = timing {
            v["wall_seconds"] = wall.into();
            v["runs_per_second"] = (runs_here as f64 / wall).into();
            v["flights_per_second"] = (table.rows.len() as f64 / wall).into();
            v["threads"] = threads.into();
        }
        println!("{v}");
    } else {
        print!("{}", sweep::summary_text(&summary, threshold));
        if let Some((wall, threads)) = timing {
            println!(
                "{} runs ({} flights) in {wall:.2} s on {threads} threads: {:.1} runs/s",
                runs_here,
                table.rows.len(),
                runs_here as f64 / wall
            );
        }
    }
    ExitCode::SUCCESS
}

fn run_merge(m: MergeArgs) -> ExitCode {
    let mut tables = Vec::new();
    for f in &m.files {
        let name = f.display().to_string();
        let parsed = std::fs::read_to_string(f)
            .map_err(|e| e.to_string())
            .and_then(|t| Table::parse(&t));
        match parsed {
            Ok(t) => tables.push((name, t)),
            Err(e) => return usage_error(&format!("{name}: {e}")),
        }
    }
    let merged = match sweep::merge(&tables) {
        Ok(t) => t,
        Err(e) => return usage_error(&format!("merge: {e}")),
    };
    let threshold = match parse_threshold(&m.report) {
        Ok(t) => t,
        Err(e) => return usage_error(&e),
    };
    // The varied columns sit between `controller` and `noise_seed`.
    let end = merged
        .header
        .iter()
        .position(|h| h == "noise_seed")
        .unwrap_or(2);
    let map = match parse_map(&m.report, &merged.header[2.min(end)..end]) {
        Ok(p) => p,
        Err(e) => return usage_error(&e),
    };
    if let Some(path) = &m.out {
        if let Err(e) = std::fs::write(path, merged.to_csv()) {
            eprintln!("error: --out {}: {e}", path.display());
            return ExitCode::from(1);
        }
    }
    report(&merged, &m.report, &threshold, map, None)
}
