//! The ULog writer: the file's layout message by message (read back with a small reader of
//! the format as PX4 documents it), a bounded sink that refuses whole messages and the dropout
//! that reports them, and the logger's topics from a flying node.

mod common;

use common::Gcs;
use smh_firmware::ulog::policy::{PROFILE_DEFAULT, PROFILE_HIGH_RATE};
use smh_firmware::ulog::topics::{Logger, TOPICS};
use smh_firmware::ulog::{Sink, Writer, MAGIC};

/// A sink of at most `cap` bytes.
struct Bounded {
    bytes: Vec<u8>,
    cap: usize,
}

impl Sink for Bounded {
    fn write(&mut self, b: &[u8]) -> bool {
        if self.bytes.len() + b.len() > self.cap {
            return false;
        }
        self.bytes.extend_from_slice(b);
        true
    }
}

fn sink(cap: usize) -> Bounded {
    Bounded {
        bytes: Vec::new(),
        cap,
    }
}

/// The messages after the 16-byte header: (type, payload).
fn messages(file: &[u8]) -> Vec<(u8, Vec<u8>)> {
    assert_eq!(file[..8], MAGIC);
    let mut out = Vec::new();
    let mut at = 16;
    while at < file.len() {
        let len = u16::from_le_bytes([file[at], file[at + 1]]) as usize;
        out.push((file[at + 2], file[at + 3..at + 3 + len].to_vec()));
        at += 3 + len;
    }
    assert_eq!(at, file.len(), "a message cut short");
    out
}

#[test]
fn a_log_starts_with_the_header_and_the_flag_bits_then_carries_each_message_type() {
    let mut w = Writer::start(sink(10_000), 1234);
    assert!(w.format("t:uint64_t timestamp;float x"));
    assert!(w.info_str("sys_name", "SMH"));
    assert!(w.param_f32("MPC_LAND_SPEED", 0.7));
    assert!(w.param_i32("COM_LOW_BAT_ACT", 3));
    assert!(w.add_logged(7, 0, "t"));
    let mut d = 5u64.to_le_bytes().to_vec();
    d.extend(1.5f32.to_le_bytes());
    assert!(w.data(7, 5, &d));
    assert!(w.logged_string(4, 9, "Low battery level!"));
    assert!(w.sync());
    let file = w.into_sink().bytes;
    assert_eq!(u64::from_le_bytes(file[8..16].try_into().unwrap()), 1234);
    let m = messages(&file);
    let kinds: Vec<u8> = m.iter().map(|(k, _)| *k).collect();
    assert_eq!(kinds, b"BFIPPADLS");
    assert_eq!(m[0].1, [0u8; 40]);
    assert_eq!(m[1].1, b"t:uint64_t timestamp;float x");
    assert_eq!(m[2].1, [&[16u8][..], b"char[3] sys_name", b"SMH"].concat());
    let mut p = vec![20u8];
    p.extend(b"float MPC_LAND_SPEED");
    p.extend(0.7f32.to_le_bytes());
    assert_eq!(m[3].1, p);
    assert_eq!(&m[4].1[..24], b"\x17int32_t COM_LOW_BAT_ACT");
    assert_eq!(m[5].1, [&[0u8, 7, 0][..], b"t"].concat());
    assert_eq!(m[6].1[..2], 7u16.to_le_bytes());
    assert_eq!(m[6].1[2..], d[..]);
    assert_eq!(m[7].1[0], b'4');
    assert_eq!(m[7].1[1..9], 9u64.to_le_bytes());
    assert_eq!(&m[7].1[9..], b"Low battery level!");
}

/// A sink that refuses while `refuse` is set.
struct Flaky {
    bytes: Vec<u8>,
    refuse: bool,
}

impl Sink for Flaky {
    fn write(&mut self, b: &[u8]) -> bool {
        if self.refuse {
            return false;
        }
        self.bytes.extend_from_slice(b);
        true
    }
}

#[test]
fn a_full_sink_refuses_whole_messages_and_the_next_one_that_fits_reports_the_dropout() {
    let d = 0u64.to_le_bytes();
    let mut w = Writer::start(
        Flaky {
            bytes: Vec::new(),
            refuse: false,
        },
        0,
    );
    assert!(w.data(1, 1_000, &d));
    w.sink_mut().refuse = true;
    assert!(!w.data(1, 21_000, &d));
    assert!(!w.data(1, 41_000, &d));
    // 3 + 2 + 8 bytes each.
    assert_eq!((w.dropped_messages, w.dropped_bytes), (2, 26));
    w.sink_mut().refuse = false;
    assert!(w.data(1, 61_000, &d));
    let m = messages(&w.into_sink().bytes);
    let kinds: Vec<u8> = m.iter().map(|(k, _)| *k).collect();
    assert_eq!(kinds, b"BDOD");
    // Lost from the first refused message to the one that went: 40 ms.
    assert_eq!(m[2].1, 40u16.to_le_bytes());
    // A bounded sink: what does not fit is refused whole, the file stays readable.
    let mut w = Writer::start(sink(16 + 43 + 13 + 6), 0);
    assert!(w.data(1, 1_000, &d));
    assert!(!w.data(1, 2_000, &d));
    assert_eq!(messages(&w.into_sink().bytes).len(), 2);
    // A message larger than the writer builds is counted, not written.
    let mut w = Writer::start(sink(10_000), 0);
    assert!(!w.data(1, 0, &[0u8; 600]));
    assert_eq!((w.oversized, w.dropped_messages), (1, 0));
}

#[test]
fn the_logger_writes_every_topic_of_a_flying_node_at_its_rate() {
    let m = one_second_log(Gcs::airborne());
    let count = |k: u8| m.iter().filter(|(t, _)| *t == k).count();
    assert_eq!(count(b'F'), TOPICS.len());
    assert_eq!(count(b'A'), TOPICS.len());
    assert!(count(b'P') > 50);
    let data_of = |id: u16| {
        m.iter()
            .filter(|(t, p)| *t == b'D' && p[..2] == id.to_le_bytes())
            .count()
    };
    // One second of ticks: the first tick logs every topic, then attitude at 20 Hz, position
    // at 10 Hz, the SMH topics at 100 Hz; no battery (no power module here).
    assert_eq!(data_of(0), 21);
    assert_eq!(data_of(1), 11);
    assert_eq!(data_of(5), 100);
    assert_eq!(data_of(4), 0);
    // Each data message is as long as its format says.
    for t in &TOPICS {
        let fields = t.format.split_once(':').unwrap().1;
        let size: usize = fields
            .split(';')
            .map(|f| {
                let ty = f.split(' ').next().unwrap();
                let (base, n) = match ty.split_once('[') {
                    Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().unwrap()),
                    None => (ty, 1),
                };
                n * match base {
                    "uint64_t" => 8,
                    "float" | "uint32_t" | "int32_t" => 4,
                    "uint16_t" => 2,
                    "uint8_t" | "bool" => 1,
                    other => panic!("type {other}"),
                }
            })
            .sum();
        let one = m
            .iter()
            .find(|(k, p)| *k == b'D' && p[..2] == t.id.to_le_bytes());
        if let Some((_, p)) = one {
            assert_eq!(p.len() - 2, size, "{}", t.name);
        }
    }
}

/// The messages of one second (100 ticks) of `g`'s log, none dropped.
fn one_second_log(mut g: Gcs) -> Vec<(u8, Vec<u8>)> {
    let mut w = Writer::start(sink(10_000_000), g.node.now_us());
    let mut logger = Logger::new();
    logger.start(&mut w, &g.node, 1_798_095_909_000_000);
    for _ in 0..100 {
        g.tick();
        logger.tick(&mut w, &g.node);
    }
    assert_eq!((w.dropped_messages, w.oversized), (0, 0));
    messages(&w.into_sink().bytes)
}

/// One second of a flying node's log under SDLOG_PROFILE `profile`: the subscribed topic
/// names and the data messages of each.
fn one_second_under(profile: u16) -> Vec<(String, usize)> {
    let mut settings = smh_firmware::params::Settings::default();
    settings.logging.profile = profile;
    let m = one_second_log(Gcs::airborne_with(settings));
    m.iter()
        .filter(|(t, _)| *t == b'A')
        .map(|(_, p)| {
            let id = &p[1..3];
            let name = String::from_utf8(p[3..].to_vec()).unwrap();
            let n = m
                .iter()
                .filter(|(t, d)| *t == b'D' && &d[..2] == id)
                .count();
            (name, n)
        })
        .collect()
}

#[test]
fn sdlog_profile_picks_the_topic_sets_and_their_rates() {
    let count =
        |log: &[(String, usize)], name: &str| log.iter().find(|(n, _)| n == name).map(|(_, k)| *k);
    // The default set: attitude at 20 Hz (21 with the first tick's), every topic subscribed.
    let default = one_second_under(PROFILE_DEFAULT);
    assert_eq!(default.len(), TOPICS.len());
    assert_eq!(count(&default, "vehicle_attitude"), Some(21));
    // High rate on top: attitude, its setpoint and the outputs every tick; the rest as before.
    let fast = one_second_under(PROFILE_DEFAULT | PROFILE_HIGH_RATE);
    assert_eq!(fast.len(), TOPICS.len());
    for t in [
        "vehicle_attitude",
        "vehicle_attitude_setpoint",
        "actuator_outputs",
    ] {
        assert_eq!(count(&fast, t), Some(100), "{t}");
    }
    assert_eq!(count(&fast, "vehicle_local_position"), Some(11));
    // Estimator replay alone: its two topics only, every tick (sensor_combined has nothing
    // on this node, which flies on the truth).
    let replay = one_second_under(1 << 1);
    let names: Vec<_> = replay.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["estimator_status", "sensor_combined"]);
    assert_eq!(count(&replay, "estimator_status"), Some(100));
    // 0: nothing subscribed (the file still has its definitions, parameters and strings).
    assert!(one_second_under(0).is_empty());
}
