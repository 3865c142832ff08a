//! Logs, tables and plots of a run.

use crate::runs::scenario::{ControllerKind, RunSummary, TickRecord};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Every controller tick of a run, kept for the CSV and the plot.
#[derive(Default)]
pub struct RunLog {
    pub ticks: Vec<TickRecord>,
}

/// Columns of the CSV: time, true state, reference, controller signals, command (paper frame).
pub const CSV_HEADER: &[&str] = &[
    "t_s",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "phi",
    "theta",
    "psi",
    "phi_dot",
    "theta_dot",
    "psi_dot",
    "servo_lx",
    "servo_ly",
    "x_ref",
    "y_ref",
    "z_ref",
    "vx_ref",
    "vy_ref",
    "vz_ref",
    "ax_ref",
    "ay_ref",
    "az_ref",
    "phi_ref",
    "theta_ref",
    "psi_ref",
    "t1",
    "lx",
    "ly",
    "m_psi",
    "flags",
    "zeta1",
    "zeta2",
    "zeta3",
    "zeta4",
    "zeta5",
    "zeta6",
    // What the controller flew on when it was the estimate (empty on the truth).
    "x_est",
    "y_est",
    "z_est",
    "vx_est",
    "vy_est",
    "vz_est",
    "phi_est",
    "theta_est",
    "psi_est",
    "phi_dot_est",
    "theta_dot_est",
    "psi_dot_est",
];

impl RunLog {
    pub fn push(&mut self, r: &TickRecord) {
        self.ticks.push(*r);
    }

    pub fn write_csv(&self, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
        let mut w = CsvLog::create(path)?;
        for r in &self.ticks {
            w.push(r)?;
        }
        w.flush()?;
        Ok(())
    }
}

/// A CSV of controller ticks written as they happen (the SITL log may run for hours).
pub struct CsvLog {
    w: csv::Writer<std::fs::File>,
}

impl CsvLog {
    pub fn create(path: &Path) -> Result<Self, csv::Error> {
        let mut w = csv::Writer::from_path(path)?;
        w.write_record(CSV_HEADER)?;
        Ok(CsvLog { w })
    }

    pub fn push(&mut self, r: &TickRecord) -> Result<(), csv::Error> {
        let s = &r.state;
        let rf = &r.reference;
        let o = &r.output;
        let c = &o.command;
        let mut row: Vec<String> = Vec::with_capacity(CSV_HEADER.len());
        row.push(format!("{:.3}", r.t_us as f64 * 1e-6));
        for v in s
            .pos
            .iter()
            .chain(&s.vel)
            .chain(&s.eta)
            .chain(&s.eta_dot)
            .chain(&s.servo)
        {
            row.push(format!("{v:.7e}"));
        }
        for v in rf
            .pos
            .iter()
            .chain(&rf.vel)
            .chain(&rf.acc)
            .chain(&o.attitude_ref)
        {
            row.push(format!("{v:.7e}"));
        }
        for v in [c.thrust, c.l_x, c.l_y, c.m_psi] {
            row.push(format!("{v:.7e}"));
        }
        row.push(o.flags.0.to_string());
        for v in o.zeta {
            row.push(format!("{v:.7e}"));
        }
        match &r.estimate {
            Some(e) => {
                for v in e.pos.iter().chain(&e.vel).chain(&e.eta).chain(&e.eta_dot) {
                    row.push(format!("{v:.7e}"));
                }
            }
            None => row.extend(std::iter::repeat_n(String::new(), 12)),
        }
        self.w.write_record(&row)
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

pub fn run_title(s: &RunSummary) -> String {
    format!(
        "{:?} / {:?} controller / {:?} plant / {:?} decoupling",
        s.scenario, s.controller, s.plant, s.decoupling
    )
}

pub fn text_summary(s: &RunSummary) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "scenario {:?}, controller {:?}, plant {:?}, decoupling {:?}",
        s.scenario, s.controller, s.plant, s.decoupling
    );
    let s = &s.stats;
    if s.diverged {
        let _ = writeln!(o, "DIVERGED: {}", s.divergence.as_deref().unwrap_or("?"));
    }
    let _ = writeln!(
        o,
        "RMSE [m]      x {:.4}  y {:.4}  z {:.4}",
        s.rmse.x, s.rmse.y, s.rmse.z
    );
    let _ = writeln!(
        o,
        "final error   {:.4} m (max over the last 5 s)",
        s.final_error_m
    );
    let _ = writeln!(
        o,
        "inputs        T1 in [{:.3}, {:.3}] N, |l_x| <= {:.3e} m, |l_y| <= {:.3e} m, |M_psi| <= {:.3e} N m",
        s.t1_min, s.t1_max, s.max_abs_lx, s.max_abs_ly, s.max_abs_mpsi
    );
    let _ = writeln!(
        o,
        "max tilt      {:.2} deg; saturated ticks {}",
        s.max_tilt_deg, s.saturated_ticks
    );
    let _ = writeln!(
        o,
        "time          {:.2} s simulated in {:.4} s wall ({:.0}x real time)",
        s.sim_seconds, s.wall_seconds, s.real_time_factor
    );
    o
}

/// The paper's Table 1 (scenario B, the helix): RMSE x, y, z [m] of `c`.
pub fn paper_helix_rmse(c: ControllerKind) -> [f64; 3] {
    match c {
        ControllerKind::Robust => [0.2022, 0.1410, 0.0604],
        ControllerKind::IdaPbc => [1.3338, 0.2719, 0.0950],
    }
}

/// The paper's Table 1 (scenario B) and ours side by side.
pub fn table1(runs: &[RunSummary]) -> String {
    let paper = paper_helix_rmse;
    let mut o = String::new();
    if let Some(first) = runs.first() {
        let _ = writeln!(
            o,
            "scenario {:?}, plant {:?}, decoupling {:?}",
            first.scenario, first.plant, first.decoupling
        );
    }
    let _ = writeln!(
        o,
        "RMSE [m]        |   ours x    y      z     | paper x    y      z"
    );
    let _ = writeln!(
        o,
        "----------------+---------------------------+---------------------"
    );
    for s in runs {
        let name = match s.controller {
            ControllerKind::Robust => "Robust IDA-PBC",
            ControllerKind::IdaPbc => "IDA-PBC",
        };
        let p = paper(s.controller);
        let ours = if s.stats.diverged {
            "   diverged               ".to_string()
        } else {
            format!(
                " {:.4} {:.4} {:.4}",
                s.stats.rmse.x, s.stats.rmse.y, s.stats.rmse.z
            )
        };
        let _ = writeln!(
            o,
            "{name:<15} | {ours:<25} | {:.4} {:.4} {:.4}",
            p[0], p[1], p[2]
        );
    }
    if runs
        .first()
        .is_some_and(|s| s.scenario != crate::runs::scenario::ScenarioKind::Helix)
    {
        let _ = writeln!(o, "(the paper's numbers are for scenario B, the helix)");
    }
    o
}

pub(crate) type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// Draws the paper's panels: Figs. 4/7 (x, y, z, phi, theta, psi: reference against actual),
/// Figs. 5/9 (T1, l_x, l_y, M_psi) and a top view of the path, in one SVG.
pub fn plot_run(log: &RunLog, title: &str, path: &Path) -> PlotResult {
    let root = SVGBackend::new(path, (1500, 1600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22))?;
    let panels = body.split_evenly((4, 3));
    let t: Vec<f64> = log.ticks.iter().map(|r| r.t_us as f64 * 1e-6).collect();
    let series = |f: &dyn Fn(&TickRecord) -> f64| -> Vec<f64> { log.ticks.iter().map(f).collect() };

    let state_panels: [(&str, Vec<f64>, Vec<f64>); 6] = [
        (
            "x [m]",
            series(&|r| r.state.pos.x),
            series(&|r| r.reference.pos.x as f64),
        ),
        (
            "y [m]",
            series(&|r| r.state.pos.y),
            series(&|r| r.reference.pos.y as f64),
        ),
        (
            "z [m]",
            series(&|r| r.state.pos.z),
            series(&|r| r.reference.pos.z as f64),
        ),
        (
            "phi [deg]",
            series(&|r| r.state.eta.x.to_degrees()),
            series(&|r| (r.output.attitude_ref.x as f64).to_degrees()),
        ),
        (
            "theta [deg]",
            series(&|r| r.state.eta.y.to_degrees()),
            series(&|r| (r.output.attitude_ref.y as f64).to_degrees()),
        ),
        (
            "psi [deg]",
            series(&|r| r.state.eta.z.to_degrees()),
            series(&|r| (r.output.attitude_ref.z as f64).to_degrees()),
        ),
    ];
    for (i, (name, actual, reference)) in state_panels.iter().enumerate() {
        time_panel(
            &panels[i],
            name,
            &t,
            &[("actual", actual, &BLUE), ("reference", reference, &RED)],
        )?;
    }
    let input_panels: [(&str, Vec<f64>); 4] = [
        ("T1 [N]", series(&|r| r.output.command.thrust as f64)),
        ("l_x [m]", series(&|r| r.output.command.l_x as f64)),
        ("l_y [m]", series(&|r| r.output.command.l_y as f64)),
        ("M_psi [N m]", series(&|r| r.output.command.m_psi as f64)),
    ];
    for (i, (name, v)) in input_panels.iter().enumerate() {
        time_panel(&panels[6 + i], name, &t, &[("command", v, &BLACK)])?;
    }
    let path_xy: Vec<(f64, f64)> = log
        .ticks
        .iter()
        .map(|r| (r.state.pos.x, r.state.pos.y))
        .collect();
    let ref_xy: Vec<(f64, f64)> = log
        .ticks
        .iter()
        .map(|r| (r.reference.pos.x as f64, r.reference.pos.y as f64))
        .collect();
    let (x0, x1) = bounds(path_xy.iter().chain(&ref_xy).map(|p| p.0));
    line_panel(
        &panels[10],
        "top view: y [m] against x [m]",
        None,
        (x0, x1),
        &[("actual", BLUE, path_xy), ("reference", RED, ref_xy)],
    )?;
    root.present()?;
    Ok(())
}

/// The axis range of a signal: its finite values' span padded by 5 %.
pub(crate) fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    // A flat signal (e.g. roll during a vertical climb) gets a readable unit span.
    if hi - lo < 1e-9 + 1e-6 * hi.abs().max(lo.abs()) {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// A line of a panel: label, colour, (x, y) points.
pub(crate) type Line<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// One panel of lines over `x_range`, the y axis fitted to the lines' finite values; a line
/// without points is left out, a legend is drawn where two or more lines are drawn.
pub(crate) fn line_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    x_desc: Option<&str>,
    (x0, x1): (f64, f64),
    lines: &[Line],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (y0, y1) = bounds(lines.iter().flat_map(|l| l.2.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    if let Some(desc) = x_desc {
        mesh.x_desc(desc);
    }
    mesh.light_line_style(WHITE).draw()?;
    let mut drawn = 0;
    for (label, color, points) in lines {
        if points.is_empty() {
            continue;
        }
        let color = *color;
        chart
            .draw_series(LineSeries::new(points.iter().copied(), color))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        drawn += 1;
    }
    if drawn > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// A panel of signals sampled at the times `t`, over 0..the last time.
fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    name: &str,
    t: &[f64],
    lines: &[(&str, &Vec<f64>, &RGBColor)],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let t1 = t.last().copied().unwrap_or(1.0).max(1e-3);
    let lines: Vec<Line> = lines
        .iter()
        .map(|(label, v, color)| {
            (
                *label,
                **color,
                t.iter().copied().zip(v.iter().copied()).collect(),
            )
        })
        .collect();
    line_panel(area, name, Some("t [s]"), (0.0, t1), &lines)
}
