//! ULog, PX4's flight-log format, written into a bounded sink with no heap: the file header,
//! the flag bits, formats, information, parameters, subscriptions, data, logged strings and
//! dropouts, little endian, as PX4's documentation of the format gives them (version 1).
//!
//! A message is written whole or not at all: a sink without room refuses it, the writer counts
//! it, and the next message that fits is preceded by a dropout message ('O') with the time lost,
//! as PX4's logger reports its own buffer overruns. [`topics`] is what the vehicle logs.

pub mod policy;
pub mod topics;

/// Where the bytes go (a file, a RAM ring, a flash region).
pub trait Sink {
    /// Takes all of `bytes`, or none of them (false: no room).
    fn write(&mut self, bytes: &[u8]) -> bool;
}

/// The ULog file magic and version 1.
pub const MAGIC: [u8; 8] = [b'U', b'L', b'o', b'g', 0x01, 0x12, 0x35, 0x01];
/// The largest message this writer builds (header + payload) [bytes].
pub const MAX_MESSAGE: usize = 512;

/// A ULog stream being written into `S`.
pub struct Writer<S: Sink> {
    sink: S,
    /// Messages refused by the sink, and their bytes.
    pub dropped_messages: u32,
    pub dropped_bytes: u32,
    /// Time of the first message refused since the last one written [us].
    dropping_since_us: Option<u64>,
    /// Messages too large for [`MAX_MESSAGE`] (a bug of the caller, counted not written).
    pub oversized: u32,
}

impl<S: Sink> Writer<S> {
    /// Starts a log: the header stamped `t_us` (the vehicle's clock) and the flag bits.
    pub fn start(sink: S, t_us: u64) -> Self {
        let mut w = Writer {
            sink,
            dropped_messages: 0,
            dropped_bytes: 0,
            dropping_since_us: None,
            oversized: 0,
        };
        let mut header = [0u8; 16];
        header[..8].copy_from_slice(&MAGIC);
        header[8..].copy_from_slice(&t_us.to_le_bytes());
        if !w.sink.write(&header) {
            w.dropped_messages += 1;
        }
        // 'B': compat flags, incompat flags (none: no appended data), three appended offsets.
        w.message(b'B', &[&[0u8; 40]], None);
        w
    }

    pub fn sink(&self) -> &S {
        &self.sink
    }

    pub fn sink_mut(&mut self) -> &mut S {
        &mut self.sink
    }

    pub fn into_sink(self) -> S {
        self.sink
    }

    /// One message of type `kind` whose payload is `parts` in order; `t_us` (data and
    /// logged strings) closes a dropout with its length first.
    fn message(&mut self, kind: u8, parts: &[&[u8]], t_us: Option<u64>) -> bool {
        let len: usize = parts.iter().map(|p| p.len()).sum();
        if len + 3 > MAX_MESSAGE || len > u16::MAX as usize {
            self.oversized = self.oversized.wrapping_add(1);
            return false;
        }
        if let (Some(since), Some(now)) = (self.dropping_since_us, t_us) {
            let ms = (now.saturating_sub(since) / 1000).min(u16::MAX as u64) as u16;
            let mut o = [0u8; 5];
            o[..2].copy_from_slice(&2u16.to_le_bytes());
            o[2] = b'O';
            o[3..].copy_from_slice(&ms.to_le_bytes());
            if self.sink.write(&o) {
                self.dropping_since_us = None;
            }
        }
        let mut buf = [0u8; MAX_MESSAGE];
        buf[..2].copy_from_slice(&(len as u16).to_le_bytes());
        buf[2] = kind;
        let mut at = 3;
        for p in parts {
            buf[at..at + p.len()].copy_from_slice(p);
            at += p.len();
        }
        if self.sink.write(&buf[..at]) {
            return true;
        }
        self.dropped_messages = self.dropped_messages.wrapping_add(1);
        self.dropped_bytes = self.dropped_bytes.wrapping_add(at as u32);
        if self.dropping_since_us.is_none() {
            self.dropping_since_us = t_us;
        }
        false
    }

    /// 'F': a format, `name:type field;type field;...`.
    pub fn format(&mut self, definition: &str) -> bool {
        self.message(b'F', &[definition.as_bytes()], None)
    }

    /// 'I': information, `key` as `type name` (`char[8] sys_name`, `uint32_t ver_sw_release`).
    pub fn info(&mut self, key: &str, value: &[u8]) -> bool {
        let k = key.as_bytes();
        self.message(b'I', &[&[k.len() as u8], k, value], None)
    }

    /// 'I' with a string value (`char[len] key`).
    pub fn info_str(&mut self, name: &str, value: &str) -> bool {
        let mut key = [0u8; 64];
        let n = key_of("char", Some(value.len()), name, &mut key);
        let k = core::str::from_utf8(&key[..n]).unwrap_or("");
        self.info(k, value.as_bytes())
    }

    /// 'P': a float parameter.
    pub fn param_f32(&mut self, name: &str, v: f32) -> bool {
        let mut key = [0u8; 64];
        let n = key_of("float", None, name, &mut key);
        self.message(b'P', &[&[n as u8], &key[..n], &v.to_le_bytes()], None)
    }

    /// 'P': an integer parameter.
    pub fn param_i32(&mut self, name: &str, v: i32) -> bool {
        let mut key = [0u8; 64];
        let n = key_of("int32_t", None, name, &mut key);
        self.message(b'P', &[&[n as u8], &key[..n], &v.to_le_bytes()], None)
    }

    /// 'A': subscribes `msg_id` to the format `name` (instance `multi_id`).
    pub fn add_logged(&mut self, msg_id: u16, multi_id: u8, name: &str) -> bool {
        self.message(
            b'A',
            &[&[multi_id], &msg_id.to_le_bytes(), name.as_bytes()],
            None,
        )
    }

    /// 'D': one sample of subscription `msg_id` (its first field the timestamp `t_us`).
    pub fn data(&mut self, msg_id: u16, t_us: u64, payload: &[u8]) -> bool {
        self.message(b'D', &[&msg_id.to_le_bytes(), payload], Some(t_us))
    }

    /// 'L': a logged string at syslog level `level` (0 emergency .. 7 debug).
    pub fn logged_string(&mut self, level: u8, t_us: u64, text: &str) -> bool {
        let n = text.len().min(MAX_MESSAGE - 16);
        let text = &text.as_bytes()[..n];
        self.message(
            b'L',
            &[&[b'0' + level.min(7)], &t_us.to_le_bytes(), text],
            Some(t_us),
        )
    }

    /// 'S': the sync marker (lets a reader find the next message in a damaged log).
    pub fn sync(&mut self) -> bool {
        self.message(
            b'S',
            &[&[0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12]],
            None,
        )
    }
}

/// `type[len] name` or `type name` into `out`; its length.
fn key_of(ty: &str, len: Option<usize>, name: &str, out: &mut [u8; 64]) -> usize {
    let mut n = 0;
    let mut put = |b: &[u8]| {
        let k = b.len().min(out.len() - n);
        out[n..n + k].copy_from_slice(&b[..k]);
        n += k;
    };
    put(ty.as_bytes());
    if let Some(l) = len {
        put(b"[");
        let mut digits = [0u8; 10];
        let mut i = digits.len();
        let mut v = l;
        loop {
            i -= 1;
            digits[i] = b'0' + (v % 10) as u8;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        put(&digits[i..]);
        put(b"]");
    }
    put(b" ");
    put(name.as_bytes());
    n
}
