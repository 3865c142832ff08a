//! `sim-bridge log`: the flight-log tools' command line (the tools are
//! `sim_bridge::logtool`).

use sim_bridge::log_report::report_html;
use sim_bridge::logtool::{
    dump, flight_panels, flight_series, parse_types, plot_flight, read_file, stats, stats_text,
    vehicle_sysid, DumpFormat, FlightSeries,
};
use sim_bridge::{ulog_reader, ulog_tool};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct LogArgs {
    #[command(subcommand)]
    pub command: LogCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum LogCommand {
    /// Messages per type and their rates, frames, sequence losses and gaps per component,
    /// damaged records; of a ULog: its topics and their rates, information, parameters,
    /// logged strings, dropouts.
    Stats {
        /// The tlog (8-byte big-endian timestamp [us] before every MAVLink 1/2 frame) or the
        /// ULog (.ulg, told by its header).
        file: PathBuf,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The decoded messages with timestamp, sysid, compid and fields (of a ULog: every
    /// sample with its timestamp and topic, in time order).
    Dump {
        file: PathBuf,
        /// Only these message types (comma-separated names, e.g. HEARTBEAT,ATTITUDE); of a
        /// ULog, these topics (e.g. vehicle_local_position,smh_swash).
        #[arg(long, value_delimiter = ',', value_name = "T,...")]
        types: Option<Vec<String>>,
        #[arg(long, value_enum, default_value = "text")]
        format: DumpFormat,
    },
    /// The paper-style panels of a recorded flight into an SVG (of a ULog: from the
    /// vehicle's own topics).
    Plot {
        file: PathBuf,
        /// The SVG to write.
        #[arg(long, value_name = "FILE.svg")]
        out: PathBuf,
        /// The vehicle to plot [default: the first vehicle HEARTBEAT's system id].
        #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
        sysid: Option<u8>,
    },
    /// One self-contained HTML file of a recorded flight (tlog or ULog), as Flight Review's:
    /// the log's summary (`log stats`) and the paper-style panels, each an inline SVG.
    Report {
        file: PathBuf,
        /// The HTML file to write.
        #[arg(long, short = 'o', value_name = "FILE.html")]
        out: PathBuf,
        /// The vehicle of a tlog [default: the first vehicle HEARTBEAT's system id].
        #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
        sysid: Option<u8>,
    },
}

/// A failure of a `log` command: the message and the exit code (1: the file, 2: arguments).
#[derive(Debug)]
pub struct LogError {
    pub message: String,
    pub code: u8,
}

fn file_error(message: String) -> LogError {
    LogError { message, code: 1 }
}

/// Runs a `log` subcommand; prints errors on stderr.
pub fn run(args: &LogArgs) -> ExitCode {
    match run_inner(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim-bridge log: {}", e.message);
            ExitCode::from(e.code)
        }
    }
}

/// The end of stdout (`| head`) is a normal end, not an error.
fn stdout_result<T>(r: io::Result<T>) -> Result<Option<T>, LogError> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(None),
        Err(e) => Err(file_error(format!("stdout: {e}"))),
    }
}

fn run_inner(args: &LogArgs) -> Result<(), LogError> {
    let file = match &args.command {
        LogCommand::Stats { file, .. }
        | LogCommand::Dump { file, .. }
        | LogCommand::Plot { file, .. }
        | LogCommand::Report { file, .. } => file,
    };
    let buf = read_file(file).map_err(file_error)?;
    if ulog_reader::is_ulog(&buf) {
        return run_ulog(args, file, &buf);
    }
    match &args.command {
        LogCommand::Stats { file, json } => {
            let st = stats(&file.display().to_string(), &buf);
            let text = if *json {
                serde_json::to_string(&st).map_err(|e| file_error(e.to_string()))? + "\n"
            } else {
                stats_text(&st)
            };
            stdout_result(io::stdout().lock().write_all(text.as_bytes()))?;
            Ok(())
        }
        LogCommand::Dump {
            file,
            types,
            format,
        } => {
            let ids = match types {
                Some(t) => Some(parse_types(t).map_err(|message| LogError { message, code: 2 })?),
                None => None,
            };
            let mut out = io::BufWriter::with_capacity(1 << 16, io::stdout().lock());
            if let Some(c) = stdout_result(dump(&buf, ids.as_deref(), *format, &mut out))? {
                let d = &c.damage;
                eprintln!(
                    "{}: {} messages written; {} undecodable, {} unknown ids, {} damaged records ({} bytes skipped)",
                    file.display(),
                    c.written,
                    c.undecodable,
                    c.unknown_id,
                    d.records(),
                    d.skipped_bytes
                );
            }
            Ok(())
        }
        LogCommand::Plot { file, out, sysid } => {
            let (s, sysid) = tlog_series(file, &buf, *sysid)?;
            let title = format!("{} (system {sysid})", file.display());
            plot_flight(&s, &title, out)
                .map_err(|e| file_error(format!("--out {}: {e}", out.display())))?;
            Ok(())
        }
        LogCommand::Report { file, out, sysid } => {
            let (s, sysid) = tlog_series(file, &buf, *sysid)?;
            let summary = stats_text(&stats(&file.display().to_string(), &buf));
            let title = format!("{} (system {sysid})", file.display());
            write_report(&s, &title, &summary, out)
        }
    }
}

/// A tlog's flight of vehicle `sysid` (or the first vehicle's), refused when there is
/// nothing to draw.
fn tlog_series(file: &Path, buf: &[u8], sysid: Option<u8>) -> Result<(FlightSeries, u8), LogError> {
    let Some(sysid) = sysid.or_else(|| vehicle_sysid(buf)) else {
        return Err(file_error(format!(
            "{}: no vehicle HEARTBEAT or LOCAL_POSITION_NED: nothing to plot",
            file.display()
        )));
    };
    let s = flight_series(buf, sysid);
    if s.pos.is_empty() && s.eta.is_empty() && s.inputs.is_empty() {
        return Err(file_error(format!(
            "{}: no LOCAL_POSITION_NED, ATTITUDE or SMH_ACTUATORS from system {sysid}: nothing to plot",
            file.display()
        )));
    }
    Ok((s, sysid))
}

/// `log report`'s file: the summary and the panels of `s`.
fn write_report(s: &FlightSeries, title: &str, summary: &str, out: &Path) -> Result<(), LogError> {
    let html = report_html(title, summary, &flight_panels(s)).map_err(file_error)?;
    std::fs::write(out, html).map_err(|e| file_error(format!("--out {}: {e}", out.display())))
}

/// The same commands on a ULog.
fn run_ulog(args: &LogArgs, file: &Path, buf: &[u8]) -> Result<(), LogError> {
    let log = ulog_reader::read(buf).map_err(|e| file_error(format!("{}: {e}", file.display())))?;
    match &args.command {
        LogCommand::Stats { json, .. } => {
            let st = ulog_tool::stats(&file.display().to_string(), buf.len(), &log);
            let text = if *json {
                serde_json::to_string(&st).map_err(|e| file_error(e.to_string()))? + "\n"
            } else {
                ulog_tool::stats_text(&st)
            };
            stdout_result(io::stdout().lock().write_all(text.as_bytes()))?;
        }
        LogCommand::Dump { types, format, .. } => {
            let topics = ulog_tool::select(&log, types.as_deref())
                .map_err(|message| LogError { message, code: 2 })?;
            let mut out = io::BufWriter::with_capacity(1 << 16, io::stdout().lock());
            let written = stdout_result(
                ulog_tool::dump(&topics, *format, &mut out).and_then(|n| out.flush().map(|_| n)),
            )?;
            if let Some(n) = written {
                eprintln!("{}: {n} samples written", file.display());
            }
        }
        LogCommand::Plot { out, sysid, .. } => {
            let s = ulog_series(file, &log, *sysid)?;
            let title = format!("{} (the vehicle's ULog)", file.display());
            plot_flight(&s, &title, out)
                .map_err(|e| file_error(format!("--out {}: {e}", out.display())))?;
        }
        LogCommand::Report { out, sysid, .. } => {
            let s = ulog_series(file, &log, *sysid)?;
            let summary = ulog_tool::stats_text(&ulog_tool::stats(
                &file.display().to_string(),
                buf.len(),
                &log,
            ));
            let title = format!("{} (the vehicle's ULog)", file.display());
            write_report(&s, &title, &summary, out)?;
        }
    }
    Ok(())
}

/// A ULog's flight, refused when there is nothing to draw.
fn ulog_series(
    file: &Path,
    log: &ulog_reader::ULog,
    sysid: Option<u8>,
) -> Result<FlightSeries, LogError> {
    let s = ulog_tool::flight_series(log, sysid.unwrap_or(1));
    if s.pos.is_empty() && s.eta.is_empty() && s.inputs_cmd.is_empty() {
        return Err(file_error(format!(
            "{}: no vehicle_local_position, vehicle_attitude or smh_swash: nothing to plot",
            file.display()
        )));
    }
    Ok(s)
}
