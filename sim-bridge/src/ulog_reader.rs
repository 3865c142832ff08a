//! A ULog reader for `sim-bridge log` (the vehicle's own flight logs, and PX4's): the file
//! header, formats, information, parameters, subscriptions, data, logged strings and
//! dropouts of ULog version 1. Fields of the basic types and arrays of them are read into
//! columns (`q[0]`..`q[3]`); nested types are flattened (`esc[0].esc_rpm`). Damage ends the
//! reading where it is and is reported, never a panic.

use std::collections::HashMap;

/// The file magic without its version byte.
const MAGIC: &[u8; 7] = b"ULog\x01\x12\x35";
/// Nested formats deeper than this are refused (a loop in a damaged file).
const MAX_NESTING: usize = 8;

/// One subscription's samples: a column per basic field, a row per data message.
#[derive(Clone, Debug, Default)]
pub struct Topic {
    pub name: String,
    pub multi_id: u8,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Topic {
    /// The values of column `name` over the rows.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

/// A logged string ('L', or 'C' with its tag dropped).
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedString {
    pub t_us: u64,
    /// Syslog level, 0 emergency .. 7 debug.
    pub level: u8,
    pub text: String,
}

/// What a ULog file holds.
#[derive(Clone, Debug, Default)]
pub struct ULog {
    pub version: u8,
    /// The header's time stamp [us].
    pub start_us: u64,
    /// 'I' and 'M' messages: key name and value (text for `char[n]`, else a number).
    pub info: Vec<(String, serde_json::Value)>,
    /// 'P': the parameters at the start.
    pub params: Vec<(String, f64)>,
    pub strings: Vec<LoggedString>,
    /// 'O': the dropouts [ms].
    pub dropouts: Vec<u16>,
    pub topics: Vec<Topic>,
    /// Data messages of no subscription, or shorter than their format.
    pub bad_data: u64,
    /// Subscriptions whose format could not be read (their data counts as bad).
    pub bad_formats: Vec<String>,
    /// Why the reading stopped before the end of the file, if it did.
    pub damage: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Basic {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Basic {
    fn parse(s: &str) -> Option<Basic> {
        Some(match s {
            "int8_t" => Basic::I8,
            "uint8_t" => Basic::U8,
            "int16_t" => Basic::I16,
            "uint16_t" => Basic::U16,
            "int32_t" => Basic::I32,
            "uint32_t" => Basic::U32,
            "int64_t" => Basic::I64,
            "uint64_t" => Basic::U64,
            "float" => Basic::F32,
            "double" => Basic::F64,
            "bool" => Basic::Bool,
            "char" => Basic::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Basic::I8 | Basic::U8 | Basic::Bool | Basic::Char => 1,
            Basic::I16 | Basic::U16 => 2,
            Basic::I32 | Basic::U32 | Basic::F32 => 4,
            Basic::I64 | Basic::U64 | Basic::F64 => 8,
        }
    }

    fn read(self, b: &[u8]) -> f64 {
        let a = |n: usize| -> [u8; 8] {
            let mut out = [0u8; 8];
            out[..n].copy_from_slice(&b[..n]);
            out
        };
        match self {
            Basic::I8 => b[0] as i8 as f64,
            Basic::U8 | Basic::Bool | Basic::Char => b[0] as f64,
            Basic::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Basic::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Basic::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Basic::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Basic::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Basic::I64 => i64::from_le_bytes(a(8)) as f64,
            Basic::U64 => u64::from_le_bytes(a(8)) as f64,
            Basic::F64 => f64::from_le_bytes(a(8)),
        }
    }
}

/// `type[n]` or `type`: the type name and the count (1 for a scalar).
fn type_and_count(t: &str) -> Option<(&str, usize)> {
    match t.split_once('[') {
        Some((name, rest)) => Some((name, rest.strip_suffix(']')?.parse().ok()?)),
        None => Some((t, 1)),
    }
}

/// A flattened layout: (column name, offset, basic type) per basic value, and the size.
type Layout = (Vec<(String, usize, Basic)>, usize);

/// The layout of format `name` (its fields in order, nested formats flattened).
fn layout(formats: &HashMap<String, String>, name: &str, depth: usize) -> Result<Layout, String> {
    if depth > MAX_NESTING {
        return Err(format!("format {name}: nested too deep"));
    }
    let fields = formats
        .get(name)
        .ok_or_else(|| format!("no format {name}"))?;
    let mut cols = Vec::new();
    let mut at = 0usize;
    for f in fields.split(';').map(str::trim).filter(|f| !f.is_empty()) {
        let (ty, field) = f
            .split_once(' ')
            .ok_or_else(|| format!("format {name}: field {f:?}"))?;
        let (ty, count) = type_and_count(ty).ok_or_else(|| format!("format {name}: {f:?}"))?;
        for i in 0..count {
            let col = if count > 1 {
                format!("{field}[{i}]")
            } else {
                field.to_string()
            };
            match Basic::parse(ty) {
                Some(b) => {
                    if !field.starts_with("_padding") {
                        cols.push((col, at, b));
                    }
                    at += b.size();
                }
                None => {
                    let (inner, size) = layout(formats, ty, depth + 1)?;
                    cols.extend(
                        inner
                            .into_iter()
                            .map(|(c, o, b)| (format!("{col}.{c}"), at + o, b)),
                    );
                    at += size;
                }
            }
        }
    }
    Ok((cols, at))
}

/// The value of an 'I' or 'P' message: `key` is `type name`.
fn keyed_value(key: &str, value: &[u8]) -> Option<(String, serde_json::Value)> {
    let (ty, name) = key.split_once(' ')?;
    let (ty, count) = type_and_count(ty)?;
    let basic = Basic::parse(ty)?;
    let v = if basic == Basic::Char {
        let end = value.iter().position(|&b| b == 0).unwrap_or(value.len());
        serde_json::Value::String(String::from_utf8_lossy(&value[..end]).into_owned())
    } else if count == 1 && value.len() >= basic.size() {
        match basic {
            // Exact, not through f64 (a UTC time in us has 16 digits).
            Basic::U64 => serde_json::json!(u64::from_le_bytes(value[..8].try_into().ok()?)),
            Basic::I64 => serde_json::json!(i64::from_le_bytes(value[..8].try_into().ok()?)),
            Basic::F32 | Basic::F64 => serde_json::json!(basic.read(value)),
            _ => serde_json::json!(basic.read(value) as i64),
        }
    } else {
        let n = (value.len() / basic.size()).min(count);
        serde_json::json!((0..n)
            .map(|i| basic.read(&value[i * basic.size()..]))
            .collect::<Vec<_>>())
    };
    Some((name.to_string(), v))
}

/// Whether `buf` starts like a ULog file.
pub fn is_ulog(buf: &[u8]) -> bool {
    buf.len() >= 7 && &buf[..7] == MAGIC
}

/// Reads a whole ULog file.
pub fn read(buf: &[u8]) -> Result<ULog, String> {
    if !is_ulog(buf) || buf.len() < 16 {
        return Err("not a ULog file (no ULog header)".into());
    }
    let mut r = Reading {
        log: ULog {
            version: buf[7],
            start_us: u64::from_le_bytes(buf[8..16].try_into().unwrap_or([0; 8])),
            ..ULog::default()
        },
        formats: HashMap::new(),
        subs: HashMap::new(),
    };
    let mut at = 16usize;
    while at < buf.len() {
        if at + 3 > buf.len() {
            r.log.damage = Some(format!("a message header cut at byte {at}"));
            break;
        }
        let size = u16::from_le_bytes([buf[at], buf[at + 1]]) as usize;
        let kind = buf[at + 2];
        let Some(p) = buf.get(at + 3..at + 3 + size) else {
            r.log.damage = Some(format!(
                "message '{}' at byte {at} cut ({size} bytes announced)",
                kind as char
            ));
            break;
        };
        at += 3 + size;
        r.message(kind, p);
    }
    Ok(r.log)
}

/// A file being read: what it holds so far, its formats and subscriptions.
struct Reading {
    log: ULog,
    formats: HashMap<String, String>,
    /// msg_id -> (index into the topics, layout).
    subs: HashMap<u16, (usize, Layout)>,
}

/// An 'I' / 'P' payload: key length, key, value.
fn key_and_value(p: &[u8]) -> Option<(String, serde_json::Value)> {
    let (&n, rest) = p.split_first()?;
    let key = rest.get(..n as usize)?;
    let value = rest.get(n as usize..)?;
    keyed_value(&String::from_utf8_lossy(key), value)
}

impl Reading {
    fn message(&mut self, kind: u8, p: &[u8]) {
        let log = &mut self.log;
        match kind {
            b'F' => {
                let text = String::from_utf8_lossy(p);
                if let Some((name, fields)) = text.split_once(':') {
                    self.formats.insert(name.to_string(), fields.to_string());
                }
            }
            // 'M' has is_continued first.
            b'I' => log.info.extend(key_and_value(p)),
            b'M' => log.info.extend(key_and_value(p.get(1..).unwrap_or(&[]))),
            b'P' => {
                if let Some((name, v)) = key_and_value(p) {
                    log.params.push((name, v.as_f64().unwrap_or(f64::NAN)));
                }
            }
            b'A' if p.len() >= 3 => self.subscribe(p[0], u16::from_le_bytes([p[1], p[2]]), &p[3..]),
            b'D' if p.len() >= 2 => {
                let msg_id = u16::from_le_bytes([p[0], p[1]]);
                let data = &p[2..];
                match self.subs.get(&msg_id) {
                    Some((i, (cols, size))) if data.len() >= *size => {
                        let row = cols.iter().map(|(_, o, b)| b.read(&data[*o..])).collect();
                        log.topics[*i].rows.push(row);
                    }
                    _ => log.bad_data += 1,
                }
            }
            b'L' if p.len() >= 9 => log.strings.push(LoggedString {
                level: p[0].wrapping_sub(b'0'),
                t_us: u64::from_le_bytes(p[1..9].try_into().unwrap_or([0; 8])),
                text: String::from_utf8_lossy(&p[9..]).into_owned(),
            }),
            b'C' if p.len() >= 11 => log.strings.push(LoggedString {
                level: p[0].wrapping_sub(b'0'),
                t_us: u64::from_le_bytes(p[3..11].try_into().unwrap_or([0; 8])),
                text: String::from_utf8_lossy(&p[11..]).into_owned(),
            }),
            b'O' if p.len() >= 2 => log.dropouts.push(u16::from_le_bytes([p[0], p[1]])),
            // 'B' flag bits, 'Q' default parameters, 'R' unsubscriptions, 'S' sync: nothing
            // to keep.
            _ => {}
        }
    }

    /// 'A': topic `name` (instance `multi_id`) as `msg_id` from now on.
    fn subscribe(&mut self, multi_id: u8, msg_id: u16, name: &[u8]) {
        let name = String::from_utf8_lossy(name).into_owned();
        match layout(&self.formats, &name, 0) {
            Ok(lay) => {
                self.log.topics.push(Topic {
                    name,
                    multi_id,
                    columns: lay.0.iter().map(|c| c.0.clone()).collect(),
                    rows: Vec::new(),
                });
                self.subs.insert(msg_id, (self.log.topics.len() - 1, lay));
            }
            Err(e) => self.log.bad_formats.push(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_firmware::ulog::{Sink, Writer};

    struct Buf(Vec<u8>);
    impl Sink for Buf {
        fn write(&mut self, b: &[u8]) -> bool {
            self.0.extend_from_slice(b);
            true
        }
    }

    #[test]
    fn reads_back_what_the_firmware_writer_writes() {
        let mut w = Writer::start(Buf(Vec::new()), 1_000);
        w.info_str("sys_name", "SMH");
        w.format("inner:float a;uint8_t[2] b");
        w.format("t:uint64_t timestamp;float[2] q;inner[2] n;int16_t _padding0;int8_t k");
        w.param_f32("MPC_XY_VEL_MAX", 12.5);
        w.param_i32("SDLOG_MODE", -1);
        w.add_logged(3, 0, "t");
        let mut row = Vec::new();
        row.extend_from_slice(&7u64.to_le_bytes());
        row.extend_from_slice(&1.5f32.to_le_bytes());
        row.extend_from_slice(&(-2.0f32).to_le_bytes());
        for (a, b) in [(0.25f32, [1u8, 2]), (0.5, [3, 4])] {
            row.extend_from_slice(&a.to_le_bytes());
            row.extend_from_slice(&b);
        }
        row.extend_from_slice(&[0, 0, 0xFF]);
        w.data(3, 7, &row);
        w.data(9, 8, &row);
        w.logged_string(4, 9, "Low battery");
        let buf = w.into_sink().0;
        let log = read(&buf).unwrap();
        assert_eq!(log.start_us, 1_000);
        assert_eq!(log.info[0], ("sys_name".into(), serde_json::json!("SMH")));
        assert_eq!(
            log.params,
            [("MPC_XY_VEL_MAX".into(), 12.5), ("SDLOG_MODE".into(), -1.0)]
        );
        let t = &log.topics[0];
        assert_eq!(
            t.columns,
            [
                "timestamp",
                "q[0]",
                "q[1]",
                "n[0].a",
                "n[0].b[0]",
                "n[0].b[1]",
                "n[1].a",
                "n[1].b[0]",
                "n[1].b[1]",
                "k"
            ]
        );
        assert_eq!(
            t.rows,
            [vec![7.0, 1.5, -2.0, 0.25, 1.0, 2.0, 0.5, 3.0, 4.0, -1.0]]
        );
        assert_eq!(log.bad_data, 1, "data of no subscription");
        assert_eq!(
            log.strings,
            [LoggedString {
                t_us: 9,
                level: 4,
                text: "Low battery".into()
            }]
        );
        assert!(log.damage.is_none());
        // Cut anywhere: read up to there, the damage said, no panic.
        for n in 16..buf.len() {
            let cut = read(&buf[..n]);
            if let Ok(l) = cut {
                assert!(l.topics.len() <= 1);
            }
        }
        assert!(read(b"not a log").is_err());
    }
}
