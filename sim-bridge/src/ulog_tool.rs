//! `sim-bridge log stats / dump / plot` of a ULog (the vehicle's own flight log,
//! [`crate::ulog_reader`]): the topics and their rates, the information, parameters, logged
//! strings and dropouts; every sample as text, CSV or JSON; the paper-style panels from the
//! vehicle's own record.

use crate::logtool::{DumpFormat, FlightSeries, PlotLabels};
use crate::ulog_reader::{Topic, ULog};
use serde::Serialize;
use std::io::{self, Write};

#[derive(Clone, Debug, Serialize)]
pub struct TopicStats {
    pub name: String,
    pub multi_id: u8,
    pub samples: usize,
    /// Samples per second between the first and the last time stamp.
    pub rate_hz: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ULogStats {
    pub file: String,
    pub bytes: usize,
    pub version: u8,
    /// From the first to the last data time stamp [s].
    pub duration_s: f64,
    pub info: serde_json::Map<String, serde_json::Value>,
    pub parameters: usize,
    /// Logged strings per syslog level name.
    pub logged_strings: std::collections::BTreeMap<String, usize>,
    pub dropouts: usize,
    pub dropout_ms: u64,
    pub topics: Vec<TopicStats>,
    pub bad_data: u64,
    pub bad_formats: Vec<String>,
    pub damage: Option<String>,
}

/// PX4's names of the syslog levels.
pub fn level_name(level: u8) -> &'static str {
    match level {
        0 => "EMERGENCY",
        1 => "ALERT",
        2 => "CRITICAL",
        3 => "ERROR",
        4 => "WARNING",
        5 => "NOTICE",
        6 => "INFO",
        7 => "DEBUG",
        _ => "UNKNOWN",
    }
}

fn times(t: &Topic) -> Vec<f64> {
    t.column("timestamp").unwrap_or_default()
}

pub fn stats(file: &str, bytes: usize, log: &ULog) -> ULogStats {
    let mut first = f64::INFINITY;
    let mut last = f64::NEG_INFINITY;
    let topics = log
        .topics
        .iter()
        .map(|t| {
            let ts = times(t);
            if let (Some(a), Some(b)) = (ts.first(), ts.last()) {
                first = first.min(*a);
                last = last.max(*b);
            }
            let rate_hz = match (ts.first(), ts.last()) {
                (Some(a), Some(b)) if b > a => Some((ts.len() - 1) as f64 / ((b - a) * 1e-6)),
                _ => None,
            };
            TopicStats {
                name: t.name.clone(),
                multi_id: t.multi_id,
                samples: t.rows.len(),
                rate_hz,
            }
        })
        .collect();
    let mut logged_strings = std::collections::BTreeMap::new();
    for s in &log.strings {
        *logged_strings
            .entry(level_name(s.level).to_string())
            .or_insert(0) += 1;
    }
    ULogStats {
        file: file.to_string(),
        bytes,
        version: log.version,
        duration_s: if last > first {
            (last - first) * 1e-6
        } else {
            0.0
        },
        info: log.info.iter().cloned().collect(),
        parameters: log.params.len(),
        logged_strings,
        dropouts: log.dropouts.len(),
        dropout_ms: log.dropouts.iter().map(|&d| d as u64).sum(),
        topics,
        bad_data: log.bad_data,
        bad_formats: log.bad_formats.clone(),
        damage: log.damage.clone(),
    }
}

pub fn stats_text(st: &ULogStats) -> String {
    let mut s = format!(
        "{}: ULog v{}, {} bytes, {:.1} s of data, {} parameters, {} dropouts ({} ms)\n",
        st.file, st.version, st.bytes, st.duration_s, st.parameters, st.dropouts, st.dropout_ms
    );
    for (k, v) in &st.info {
        let v = match v {
            serde_json::Value::String(t) => t.clone(),
            other => other.to_string(),
        };
        s += &format!("  {k}: {v}\n");
    }
    s += &format!("{:<34} {:>8} {:>10}\n", "topic", "samples", "rate [Hz]");
    for t in &st.topics {
        let name = if t.multi_id > 0 {
            format!("{} [{}]", t.name, t.multi_id)
        } else {
            t.name.clone()
        };
        let rate = t.rate_hz.map_or("-".to_string(), |r| format!("{r:.1}"));
        s += &format!("{name:<34} {:>8} {rate:>10}\n", t.samples);
    }
    let strings: Vec<String> = st
        .logged_strings
        .iter()
        .map(|(k, v)| format!("{v} {k}"))
        .collect();
    s += &format!(
        "logged strings: {}\n",
        if strings.is_empty() {
            "none".to_string()
        } else {
            strings.join(", ")
        }
    );
    if st.bad_data > 0 || !st.bad_formats.is_empty() {
        s += &format!(
            "unreadable: {} data messages, formats: {}\n",
            st.bad_data,
            st.bad_formats.join("; ")
        );
    }
    if let Some(d) = &st.damage {
        s += &format!("damaged: {d}; read up to there\n");
    }
    s
}

/// The topics `names` selects (all when None); the error names those the log does not have.
pub fn select<'a>(log: &'a ULog, names: Option<&[String]>) -> Result<Vec<&'a Topic>, String> {
    let Some(names) = names else {
        return Ok(log.topics.iter().collect());
    };
    let missing: Vec<&str> = names
        .iter()
        .map(|n| n.trim())
        .filter(|n| !n.is_empty() && !log.topics.iter().any(|t| t.name == *n))
        .collect();
    if !missing.is_empty() {
        let have: Vec<&str> = log.topics.iter().map(|t| t.name.as_str()).collect();
        return Err(format!(
            "--types: topic(s) {} not in this ULog (it has {})",
            missing.join(", "),
            have.join(", ")
        ));
    }
    Ok(log
        .topics
        .iter()
        .filter(|t| names.iter().any(|n| n.trim() == t.name))
        .collect())
}

fn number(v: f64) -> serde_json::Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 {
        serde_json::json!(v as i64)
    } else {
        serde_json::json!(v)
    }
}

/// Every sample of `topics` in time order; the count written.
pub fn dump(topics: &[&Topic], format: DumpFormat, out: &mut impl Write) -> io::Result<u64> {
    let mut rows: Vec<(f64, usize, &Vec<f64>)> = Vec::new();
    for (k, t) in topics.iter().enumerate() {
        let ti = t.columns.iter().position(|c| c == "timestamp");
        for r in &t.rows {
            rows.push((ti.map_or(0.0, |i| r[i]), k, r));
        }
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut union: Vec<&str> = Vec::new();
    if format == DumpFormat::Csv {
        for t in topics {
            for c in &t.columns {
                if c != "timestamp" && !union.contains(&c.as_str()) {
                    union.push(c);
                }
            }
        }
        writeln!(out, "timestamp,topic,{}", union.join(","))?;
    }
    for (t_us, k, r) in &rows {
        let topic = topics[*k];
        let fields = || {
            topic
                .columns
                .iter()
                .zip(r.iter())
                .filter(|(c, _)| *c != "timestamp")
        };
        match format {
            DumpFormat::Text => {
                let f: Vec<String> = fields()
                    .map(|(c, v)| format!("{c}={}", number(*v)))
                    .collect();
                writeln!(out, "{} {} {}", *t_us as u64, topic.name, f.join(" "))?;
            }
            DumpFormat::Json => {
                let mut m = serde_json::Map::new();
                m.insert("timestamp".into(), number(*t_us));
                m.insert("topic".into(), topic.name.clone().into());
                for (c, v) in fields() {
                    m.insert(c.clone(), number(*v));
                }
                writeln!(out, "{}", serde_json::Value::Object(m))?;
            }
            DumpFormat::Csv => {
                let cells: Vec<String> = union
                    .iter()
                    .map(|u| {
                        fields()
                            .find(|(c, _)| c == u)
                            .map_or(String::new(), |(_, v)| number(*v).to_string())
                    })
                    .collect();
                writeln!(out, "{},{},{}", *t_us as u64, topic.name, cells.join(","))?;
            }
        }
    }
    Ok(rows.len() as u64)
}

/// The columns `names` of topic `topic` as `(t [s], values)` rows (empty if it is not there).
fn series<const N: usize>(log: &ULog, topic: &str, names: [&str; N]) -> Vec<(f64, [f64; N])> {
    let Some(t) = log
        .topics
        .iter()
        .find(|t| t.name == topic && t.multi_id == 0)
    else {
        return Vec::new();
    };
    let Some(ti) = t.columns.iter().position(|c| c == "timestamp") else {
        return Vec::new();
    };
    let Some(idx) = names
        .iter()
        .map(|n| t.columns.iter().position(|c| c == n))
        .collect::<Option<Vec<usize>>>()
    else {
        return Vec::new();
    };
    t.rows
        .iter()
        .map(|r| (r[ti] * 1e-6, std::array::from_fn(|k| r[idx[k]])))
        .collect()
}

/// The plot's series from the vehicle's own topics: vehicle_local_position and its setpoint,
/// vehicle_attitude (NED, turned into the paper's frame), smh_controller's attitude reference
/// and smh_swash's commands (paper frame already). The log has the commands, not the applied
/// positions.
pub fn flight_series(log: &ULog, sysid: u8) -> FlightSeries {
    use smh_firmware::frames::{paper_attitude_from_ned, paper_from_ned, NedAttitude};
    let paper = |v: [f64; 3]| {
        let p = paper_from_ned(&nalgebra::Vector3::new(
            v[0] as f32,
            v[1] as f32,
            v[2] as f32,
        ));
        [p.x as f64, p.y as f64, p.z as f64]
    };
    let pos = series(log, "vehicle_local_position", ["x", "y", "z"]);
    let sp = series(log, "vehicle_local_position_setpoint", ["x", "y", "z"]);
    let q = series(log, "vehicle_attitude", ["q[0]", "q[1]", "q[2]", "q[3]"]);
    let eta = q
        .iter()
        .map(|(t, [w, x, y, z])| {
            let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
            let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
            let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
            let (e, _) = paper_attitude_from_ned(&NedAttitude {
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
            });
            (*t, [e.x as f64, e.y as f64, e.z as f64])
        })
        .collect();
    FlightSeries {
        sysid,
        pos: pos.into_iter().map(|(t, v)| (t, paper(v))).collect(),
        setpoint: sp.into_iter().map(|(t, v)| (t, paper(v))).collect(),
        setpoint_source: Some("vehicle_local_position_setpoint"),
        eta,
        eta_ref: series(
            log,
            "smh_controller",
            ["attitude_ref[0]", "attitude_ref[1]", "attitude_ref[2]"],
        ),
        inputs: Vec::new(),
        inputs_cmd: series(log, "smh_swash", ["thrust", "l_x", "l_y", "m_psi"]),
        labels: PlotLabels {
            position: "vehicle_local_position",
            attitude: "vehicle_attitude",
            attitude_ref: "smh_controller attitude_ref",
            time: "t [s] (vehicle clock)",
        },
    }
}
