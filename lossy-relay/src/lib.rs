//! A seeded, lossy UDP relay for testing MAVLink clients on bad links (`lossy-relay`).
//!
//! The relay sits between one link of the SITL and one client:
//!
//! ```text
//!  SITL link            vehicle side                  client side              client
//!  (bound 14580) <----> [listen 127.0.0.1:14540]  [client_bind 127.0.0.1:0] <----> udpin:14541
//!                       to-client pipe --------------------------------->
//!                       <--------------------------------- to-vehicle pipe
//! ```
//!
//! - The SITL sends to the relay's **vehicle-side** socket (`listen`: the address the SITL's
//!   link sends to, e.g. its default remote `127.0.0.1:14540`). What arrives there goes through
//!   the *to-client* pipe and leaves from the **client-side** socket to the client (`client`,
//!   e.g. the port a MAVSDK `udpin://` or pymavlink `udpin:` connection listens on).
//! - The client answers to the source it learned (the client-side socket); that goes through
//!   the *to-vehicle* pipe and leaves from the vehicle-side socket to the SITL link's bound
//!   port (`vehicle`), so the SITL sees its default remote answering and learns no new peer.
//! - `vehicle` and `client` may be left out: each is then learned from the last source heard
//!   on its side (a client in `udpout` mode sending to the client-side port, a vehicle sending
//!   to the vehicle-side port). Until it is known, datagrams for that side are counted as
//!   `unroutable` and dropped.
//!
//! Each direction is a [`Pipe`] with its own [`Impairment`] and its own random stream (seeded
//! from the relay's seed and the direction, see [`direction_seed`]). Every datagram draws the
//! same number of random numbers whatever happens to it, so the decisions (drop, corrupt which
//! bit, duplicate, hold back, delay) of the n-th datagram of a direction depend only on the
//! seed, n and the datagram's length ([`Decider`]). What reaches the client may still differ
//! in timing between runs (delays, and a held datagram that no other one passes within
//! `reorder_max` is released by the clock), but never in which datagrams, copies and bits.
//!
//! In a pipe, for each datagram, in this order:
//! 1. **loss**: dropped with probability `loss` (nothing else applies);
//! 2. **corrupt**: with probability `corrupt` one bit, uniform over the datagram, is flipped;
//! 3. **duplicate**: with probability `duplicate` a second copy (of the possibly corrupted
//!    bytes) is sent right after the first;
//! 4. **reorder**: with probability `reorder` the datagram (and its copy) is held back until
//!    `reorder_gap` later datagrams have been forwarded, then sent right after the last of
//!    them; if the pipe goes quiet it is released after `reorder_max`;
//! 5. **delay**: every datagram waits a delay drawn uniformly in `[min, max]` (fixed when
//!    `min == max`); a range therefore reorders too, as a real network path does.
//!
//! Standard library only; one thread per direction.

use std::cmp::Ordering as CmpOrdering;
use std::collections::BinaryHeap;
use std::fmt;
use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Most datagrams a pipe keeps waiting (delayed or held back); beyond that it drops them and
/// counts them as `overflow`.
pub const MAX_PENDING: usize = 100_000;
/// The longest a pipe thread blocks in `recv` before it looks at its clock and the stop flag.
const POLL: Duration = Duration::from_millis(20);
/// The shortest read timeout (a zero timeout means "block forever" to the OS).
const MIN_WAIT: Duration = Duration::from_micros(100);
/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;

// --------------------------------------------------------------------------- random numbers

/// A small deterministic generator (SplitMix64): the same seed gives the same stream on every
/// platform and with every version of every crate.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The two directions of the relay.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Vehicle -> client (telemetry, ACKs, PARAM_VALUE, mission requests).
    ToClient,
    /// Client -> vehicle (commands, setpoints, requests).
    ToVehicle,
}

impl Direction {
    pub fn name(self) -> &'static str {
        match self {
            Direction::ToClient => "to-client",
            Direction::ToVehicle => "to-vehicle",
        }
    }
}

/// The seed of one direction's random stream, derived from the relay's seed: the two
/// directions are independent streams, and seeds 1 and 2 do not share their streams shifted.
pub fn direction_seed(seed: u64, dir: Direction) -> u64 {
    let salt = match dir {
        Direction::ToClient => 0x746F_2D63_6C69_656E, // "to-clien"
        Direction::ToVehicle => 0x746F_2D76_6568_6963, // "to-vehic"
    };
    mix64(mix64(seed) ^ salt)
}

// --------------------------------------------------------------------------- settings

/// A probability option value: a number in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd)]
pub struct Probability(f64);

impl Probability {
    pub const ZERO: Probability = Probability(0.0);

    pub fn new(p: f64) -> Result<Self, String> {
        if p.is_finite() && (0.0..=1.0).contains(&p) {
            Ok(Probability(p))
        } else {
            Err(format!("{p} is not a probability (0 to 1)"))
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

impl FromStr for Probability {
    type Err = String;

    /// `0.2`, or a percentage `20%`.
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        let (num, scale) = match t.strip_suffix('%') {
            Some(n) => (n.trim(), 0.01),
            None => (t, 1.0),
        };
        let v: f64 = num
            .parse()
            .map_err(|_| format!("'{s}' is not a number (a probability 0 to 1, or 0% to 100%)"))?;
        Probability::new(v * scale)
            .map_err(|_| format!("{s} is outside 0..1 (a probability 0 to 1, or 0% to 100%)"))
    }
}

impl fmt::Display for Probability {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// A delay range: `50` (fixed 50 ms) or `20-80` (uniform in [20, 80] ms); milliseconds,
/// fractions allowed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Delay {
    pub min: Duration,
    pub max: Duration,
}

impl Delay {
    pub const NONE: Delay = Delay {
        min: Duration::ZERO,
        max: Duration::ZERO,
    };

    pub fn fixed(d: Duration) -> Self {
        Delay { min: d, max: d }
    }

    /// min + (max - min) * u for u in [0, 1).
    fn at(&self, u: f64) -> Duration {
        let span = self.max.saturating_sub(self.min);
        self.min + Duration::from_nanos((span.as_nanos() as f64 * u) as u64)
    }
}

fn parse_ms(s: &str) -> Result<Duration, String> {
    let t = s.trim();
    let t = t.strip_suffix("ms").unwrap_or(t).trim();
    let v: f64 = t
        .parse()
        .map_err(|_| format!("'{s}' is not a number of milliseconds"))?;
    if !v.is_finite() || !(0.0..=3_600_000.0).contains(&v) {
        return Err(format!("{s} ms is outside 0..3600000"));
    }
    Ok(Duration::from_nanos((v * 1e6).round() as u64))
}

impl FromStr for Delay {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        // "20-80"; a leading '-' is a negative number, refused by parse_ms.
        match s
            .trim()
            .split_once('-')
            .filter(|(a, _)| !a.trim().is_empty())
        {
            Some((a, b)) => {
                let (min, max) = (parse_ms(a)?, parse_ms(b)?);
                if min > max {
                    return Err(format!("'{s}': the minimum is above the maximum"));
                }
                Ok(Delay { min, max })
            }
            None => Ok(Delay::fixed(parse_ms(s)?)),
        }
    }
}

impl fmt::Display for Delay {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        if self.min == self.max {
            write!(f, "{} ms", ms(self.min))
        } else {
            write!(f, "{}-{} ms", ms(self.min), ms(self.max))
        }
    }
}

/// What one direction does to its datagrams.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Impairment {
    pub loss: Probability,
    pub duplicate: Probability,
    pub reorder: Probability,
    pub corrupt: Probability,
    pub delay: Delay,
    /// How many later datagrams pass a held-back one (at least 1).
    pub reorder_gap: u32,
    /// The longest a held-back datagram waits for them.
    pub reorder_max: Duration,
}

impl Default for Impairment {
    /// A clean pipe.
    fn default() -> Self {
        Impairment {
            loss: Probability::ZERO,
            duplicate: Probability::ZERO,
            reorder: Probability::ZERO,
            corrupt: Probability::ZERO,
            delay: Delay::NONE,
            reorder_gap: 1,
            reorder_max: Duration::from_millis(100),
        }
    }
}

impl fmt::Display for Impairment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "loss {}, duplicate {}, reorder {} (gap {}, max {} ms), corrupt {}, delay {}",
            self.loss,
            self.duplicate,
            self.reorder,
            self.reorder_gap,
            self.reorder_max.as_millis(),
            self.corrupt,
            self.delay
        )
    }
}

// --------------------------------------------------------------------------- decisions

/// What happens to one datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    pub drop: bool,
    /// The bit flipped (index from the first byte's least significant bit).
    pub corrupt_bit: Option<usize>,
    pub duplicate: bool,
    pub hold: bool,
    pub delay: Duration,
}

/// Draws the decisions of one direction: six numbers per datagram, whatever is decided.
#[derive(Clone, Debug)]
pub struct Decider {
    rng: Rng,
    imp: Impairment,
}

impl Decider {
    pub fn new(imp: Impairment, seed: u64) -> Self {
        Decider {
            rng: Rng::new(seed),
            imp,
        }
    }

    pub fn decide(&mut self, len: usize) -> Decision {
        let u_loss = self.rng.next_f64();
        let u_corrupt = self.rng.next_f64();
        let bit = self.rng.next_u64();
        let u_dup = self.rng.next_f64();
        let u_hold = self.rng.next_f64();
        let u_delay = self.rng.next_f64();
        let drop = u_loss < self.imp.loss.get();
        if drop {
            return Decision {
                drop,
                corrupt_bit: None,
                duplicate: false,
                hold: false,
                delay: Duration::ZERO,
            };
        }
        let bits = len as u64 * 8;
        Decision {
            drop,
            corrupt_bit: (bits > 0 && u_corrupt < self.imp.corrupt.get())
                .then(|| (bit % bits) as usize),
            duplicate: u_dup < self.imp.duplicate.get(),
            hold: u_hold < self.imp.reorder.get(),
            delay: self.imp.delay.at(u_delay),
        }
    }
}

// --------------------------------------------------------------------------- one direction

/// Counts of one direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PipeStats {
    /// Datagrams received.
    pub received: u64,
    /// Datagrams sent on (copies included).
    pub forwarded: u64,
    /// Datagrams dropped by the loss setting.
    pub dropped: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Datagrams held back for reordering.
    pub reordered: u64,
    /// Datagrams with a flipped bit.
    pub corrupted: u64,
    /// Datagrams dropped because too many were waiting.
    pub overflow: u64,
    /// Datagrams dropped because the destination was not known yet.
    pub unroutable: u64,
    /// Sends that failed (the datagram is lost).
    pub send_errors: u64,
    /// Datagrams still waiting when the pipe stopped.
    pub pending: u64,
}

impl PipeStats {
    /// The fields in the order of the JSON file and the exit line.
    pub fn fields(&self) -> [(&'static str, u64); 10] {
        [
            ("in", self.received),
            ("forwarded", self.forwarded),
            ("dropped", self.dropped),
            ("duplicated", self.duplicated),
            ("reordered", self.reordered),
            ("corrupted", self.corrupted),
            ("overflow", self.overflow),
            ("unroutable", self.unroutable),
            ("send_errors", self.send_errors),
            ("pending", self.pending),
        ]
    }

    pub fn to_json(&self) -> String {
        let body: Vec<String> = self
            .fields()
            .iter()
            .map(|(k, v)| format!("\"{k}\": {v}"))
            .collect();
        format!("{{{}}}", body.join(", "))
    }
}

impl fmt::Display for PipeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let body: Vec<String> = self
            .fields()
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        write!(f, "{}", body.join(", "))
    }
}

/// A datagram waiting for its release time; equal times go out in arrival order.
struct Scheduled {
    at: Instant,
    order: u64,
    data: Vec<u8>,
}

impl PartialEq for Scheduled {
    fn eq(&self, other: &Self) -> bool {
        self.at == other.at && self.order == other.order
    }
}

impl Eq for Scheduled {}

impl PartialOrd for Scheduled {
    fn partial_cmp(&self, other: &Self) -> Option<CmpOrdering> {
        Some(self.cmp(other))
    }
}

impl Ord for Scheduled {
    /// Reversed: the earliest first out of a max-heap.
    fn cmp(&self, other: &Self) -> CmpOrdering {
        (other.at, other.order).cmp(&(self.at, self.order))
    }
}

/// A datagram held back until `left` more datagrams have passed it.
struct Held {
    copies: Vec<Vec<u8>>,
    delay: Duration,
    since: Instant,
    left: u32,
}

/// One direction of the relay, without sockets: datagrams in ([`Pipe::push`]), datagrams due
/// out ([`Pipe::pop_due`]).
pub struct Pipe {
    decider: Decider,
    imp: Impairment,
    queue: BinaryHeap<Scheduled>,
    held: Vec<Held>,
    order: u64,
    stats: PipeStats,
}

impl Pipe {
    pub fn new(imp: Impairment, seed: u64) -> Self {
        Pipe {
            decider: Decider::new(imp, seed),
            imp,
            queue: BinaryHeap::new(),
            held: Vec::new(),
            order: 0,
            stats: PipeStats::default(),
        }
    }

    pub fn stats(&self) -> PipeStats {
        let mut s = self.stats;
        s.pending = self.pending() as u64;
        s
    }

    /// Datagrams waiting (delayed or held back).
    pub fn pending(&self) -> usize {
        self.queue.len() + self.held.iter().map(|h| h.copies.len()).sum::<usize>()
    }

    fn schedule(&mut self, at: Instant, data: Vec<u8>) {
        self.order += 1;
        self.queue.push(Scheduled {
            at,
            order: self.order,
            data,
        });
    }

    /// A datagram arrived at `now`; returns its decision.
    pub fn push(&mut self, now: Instant, data: &[u8]) -> Decision {
        self.stats.received += 1;
        let d = self.decider.decide(data.len());
        if d.drop {
            self.stats.dropped += 1;
            return d;
        }
        let copies = if d.duplicate { 2 } else { 1 };
        if self.pending() + copies > MAX_PENDING {
            self.stats.overflow += 1;
            return d;
        }
        let mut bytes = data.to_vec();
        if let Some(bit) = d.corrupt_bit {
            bytes[bit / 8] ^= 1 << (bit % 8);
            self.stats.corrupted += 1;
        }
        let mut out = vec![bytes];
        if d.duplicate {
            out.push(out[0].clone());
            self.stats.duplicated += 1;
        }
        if d.hold {
            self.stats.reordered += 1;
            self.held.push(Held {
                copies: out,
                delay: d.delay,
                since: now,
                left: self.imp.reorder_gap.max(1),
            });
            return d;
        }
        let at = now + d.delay;
        for c in out {
            self.schedule(at, c);
        }
        // This one passes every held datagram: those it was the last to pass go right after.
        let mut released = Vec::new();
        self.held.retain_mut(|h| {
            h.left -= 1;
            if h.left == 0 {
                released.push(std::mem::take(&mut h.copies));
                false
            } else {
                true
            }
        });
        for copies in released {
            for c in copies {
                self.schedule(at, c);
            }
        }
        d
    }

    /// Releases the held-back datagrams that waited `reorder_max` (at their own delay).
    pub fn expire(&mut self, now: Instant) {
        let max = self.imp.reorder_max;
        let mut released = Vec::new();
        self.held.retain_mut(|h| {
            if now.saturating_duration_since(h.since) >= max {
                released.push((h.delay, std::mem::take(&mut h.copies)));
                false
            } else {
                true
            }
        });
        for (delay, copies) in released {
            for c in copies {
                self.schedule(now + delay, c);
            }
        }
    }

    /// The next datagram due at `now`, counted as forwarded.
    pub fn pop_due(&mut self, now: Instant) -> Option<Vec<u8>> {
        if self.queue.peek().is_some_and(|s| s.at <= now) {
            self.stats.forwarded += 1;
            self.queue.pop().map(|s| s.data)
        } else {
            None
        }
    }

    /// When something is next due (a release or a held datagram's expiry).
    pub fn next_due(&self) -> Option<Instant> {
        let q = self.queue.peek().map(|s| s.at);
        let h = self
            .held
            .iter()
            .map(|h| h.since + self.imp.reorder_max)
            .min();
        match (q, h) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn count_send_error(&mut self) {
        self.stats.send_errors += 1;
    }

    fn count_unroutable(&mut self) {
        // It was counted as forwarded by pop_due; it was not.
        self.stats.forwarded -= 1;
        self.stats.unroutable += 1;
    }
}

// --------------------------------------------------------------------------- the relay

/// Where the relay listens and sends, and what each direction does.
#[derive(Clone, Debug)]
pub struct RelayConfig {
    /// Vehicle-side socket: the address the vehicle's link sends to.
    pub listen: SocketAddr,
    /// The vehicle link's bound address (None: learned from what arrives on `listen`).
    pub vehicle: Option<SocketAddr>,
    /// Client-side socket (port 0: any free port).
    pub client_bind: SocketAddr,
    /// The client's address (None: learned from what arrives on `client_bind`).
    pub client: Option<SocketAddr>,
    pub to_client: Impairment,
    pub to_vehicle: Impairment,
    pub seed: u64,
    /// Per-direction seeds overriding the ones derived from `seed`.
    pub to_client_seed: Option<u64>,
    pub to_vehicle_seed: Option<u64>,
}

impl RelayConfig {
    /// A clean relay on loopback: listen at `listen`, client side on a free port.
    pub fn new(
        listen: SocketAddr,
        vehicle: Option<SocketAddr>,
        client: Option<SocketAddr>,
    ) -> Self {
        RelayConfig {
            listen,
            vehicle,
            client_bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0),
            client,
            to_client: Impairment::default(),
            to_vehicle: Impairment::default(),
            seed: 0,
            to_client_seed: None,
            to_vehicle_seed: None,
        }
    }

    pub fn seed_of(&self, dir: Direction) -> u64 {
        let given = match dir {
            Direction::ToClient => self.to_client_seed,
            Direction::ToVehicle => self.to_vehicle_seed,
        };
        given.unwrap_or_else(|| direction_seed(self.seed, dir))
    }
}

/// The counts of both directions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RelayStats {
    pub to_client: PipeStats,
    pub to_vehicle: PipeStats,
}

impl RelayStats {
    pub fn to_json(&self, seed: u64) -> String {
        format!(
            "{{\n  \"seed\": {seed},\n  \"to_client\": {},\n  \"to_vehicle\": {}\n}}\n",
            self.to_client.to_json(),
            self.to_vehicle.to_json()
        )
    }
}

/// A relay with its sockets bound, not running yet.
pub struct Relay {
    config: RelayConfig,
    vehicle_sock: UdpSocket,
    client_sock: UdpSocket,
}

fn bind(addr: SocketAddr, what: &str) -> io::Result<UdpSocket> {
    UdpSocket::bind(addr).map_err(|e| io::Error::new(e.kind(), format!("{what} {addr}: {e}")))
}

impl Relay {
    pub fn bind(config: RelayConfig) -> io::Result<Relay> {
        let vehicle_sock = bind(config.listen, "cannot bind the vehicle side (--listen)")?;
        let client_sock = bind(
            config.client_bind,
            "cannot bind the client side (--client-bind)",
        )?;
        Ok(Relay {
            config,
            vehicle_sock,
            client_sock,
        })
    }

    /// Where the vehicle sends to.
    pub fn vehicle_side_addr(&self) -> io::Result<SocketAddr> {
        self.vehicle_sock.local_addr()
    }

    /// Where the client's datagrams come from (and where it answers to).
    pub fn client_side_addr(&self) -> io::Result<SocketAddr> {
        self.client_sock.local_addr()
    }

    /// Starts both directions; they run until [`RelayHandle::stop`] or the stop flag is set.
    pub fn spawn(self, stop: Arc<AtomicBool>) -> io::Result<RelayHandle> {
        let vehicle_addr = Arc::new(Mutex::new(self.config.vehicle));
        let client_addr = Arc::new(Mutex::new(self.config.client));
        let stats = Arc::new(Mutex::new(RelayStats::default()));
        let down = Worker {
            dir: Direction::ToClient,
            recv: self.vehicle_sock.try_clone()?,
            send: self.client_sock.try_clone()?,
            source: vehicle_addr.clone(),
            learn_source: self.config.vehicle.is_none(),
            dest: client_addr.clone(),
            pipe: Pipe::new(
                self.config.to_client,
                self.config.seed_of(Direction::ToClient),
            ),
            stop: stop.clone(),
            stats: stats.clone(),
        };
        let up = Worker {
            dir: Direction::ToVehicle,
            recv: self.client_sock,
            send: self.vehicle_sock,
            source: client_addr,
            learn_source: self.config.client.is_none(),
            dest: vehicle_addr,
            pipe: Pipe::new(
                self.config.to_vehicle,
                self.config.seed_of(Direction::ToVehicle),
            ),
            stop: stop.clone(),
            stats: stats.clone(),
        };
        let threads = vec![
            std::thread::Builder::new()
                .name("relay-to-client".into())
                .spawn(move || down.run())?,
            std::thread::Builder::new()
                .name("relay-to-vehicle".into())
                .spawn(move || up.run())?,
        ];
        Ok(RelayHandle {
            stop,
            stats,
            threads,
        })
    }
}

/// A running relay.
pub struct RelayHandle {
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<RelayStats>>,
    threads: Vec<JoinHandle<()>>,
}

impl RelayHandle {
    /// The counts so far.
    pub fn stats(&self) -> RelayStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether both directions still run.
    pub fn running(&self) -> bool {
        self.threads.iter().all(|t| !t.is_finished())
    }

    /// Waits until the stop flag is set and both directions ended; the final counts.
    pub fn wait(self) -> RelayStats {
        for t in self.threads {
            let _ = t.join();
        }
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the stop flag and waits.
    pub fn stop(self) -> RelayStats {
        self.stop.store(true, Ordering::Relaxed);
        self.wait()
    }
}

/// One direction's thread.
struct Worker {
    dir: Direction,
    recv: UdpSocket,
    send: UdpSocket,
    /// The sender on the receiving side (learned unless fixed).
    source: Arc<Mutex<Option<SocketAddr>>>,
    learn_source: bool,
    /// Where this direction sends (fixed, or learned by the other direction).
    dest: Arc<Mutex<Option<SocketAddr>>>,
    pipe: Pipe,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<RelayStats>>,
}

impl Worker {
    fn publish(&self) {
        let s = self.pipe.stats();
        let mut all = self.stats.lock().unwrap_or_else(|e| e.into_inner());
        match self.dir {
            Direction::ToClient => all.to_client = s,
            Direction::ToVehicle => all.to_vehicle = s,
        }
    }

    fn release(&mut self, now: Instant) {
        self.pipe.expire(now);
        while let Some(data) = self.pipe.pop_due(now) {
            let dest = *self.dest.lock().unwrap_or_else(|e| e.into_inner());
            match dest {
                Some(to) => {
                    if self.send.send_to(&data, to).is_err() {
                        self.pipe.count_send_error();
                    }
                }
                None => self.pipe.count_unroutable(),
            }
        }
    }

    fn run(mut self) {
        let mut buf = vec![0u8; MAX_DATAGRAM];
        let mut last_wait = Duration::ZERO;
        while !self.stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            self.release(now);
            let wait = self
                .pipe
                .next_due()
                .map(|t| t.saturating_duration_since(now))
                .unwrap_or(POLL)
                .clamp(MIN_WAIT, POLL);
            if wait != last_wait {
                if self.recv.set_read_timeout(Some(wait)).is_err() {
                    break;
                }
                last_wait = wait;
            }
            match self.recv.recv_from(&mut buf) {
                Ok((n, from)) => {
                    if self.learn_source {
                        *self.source.lock().unwrap_or_else(|e| e.into_inner()) = Some(from);
                    }
                    self.pipe.push(Instant::now(), &buf[..n]);
                    // Zero-delay datagrams leave at once, before the next wait.
                    self.release(Instant::now());
                }
                Err(e) => match e.kind() {
                    io::ErrorKind::WouldBlock
                    | io::ErrorKind::TimedOut
                    | io::ErrorKind::Interrupted
                    | io::ErrorKind::ConnectionRefused
                    | io::ErrorKind::ConnectionReset => {}
                    _ => std::thread::sleep(POLL),
                },
            }
            self.publish();
        }
        self.publish();
    }
}

// --------------------------------------------------------------------------- addresses

/// An address option: `HOST:PORT` with an IP literal or `localhost`, `[v6]:PORT`, or a bare
/// `PORT` on 127.0.0.1.
pub fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    let t = s.trim();
    if let Ok(port) = t.parse::<u16>() {
        return Ok(SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port));
    }
    if let Ok(a) = t.parse::<SocketAddr>() {
        return Ok(a);
    }
    if let Some(port) = t.strip_prefix("localhost:") {
        if let Ok(port) = port.parse::<u16>() {
            return Ok(SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port));
        }
    }
    Err(format!(
        "'{s}' is not an address (HOST:PORT with an IP literal or localhost, [IPv6]:PORT, or PORT)"
    ))
}

/// A destination address: as [`parse_addr`], port not 0.
pub fn parse_remote(s: &str) -> Result<SocketAddr, String> {
    let a = parse_addr(s)?;
    if a.port() == 0 {
        return Err(format!("'{s}': a destination port may not be 0"));
    }
    Ok(a)
}

// --------------------------------------------------------------------------- tests

#[cfg(test)]
mod tests {
    use super::*;

    fn lo() -> SocketAddr {
        SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0)
    }

    fn prob(p: f64) -> Probability {
        Probability::new(p).unwrap()
    }

    /// A relay on ephemeral ports between a fake vehicle socket and a fake client socket, the
    /// given impairment on the to-client direction.
    struct Rig {
        vehicle: UdpSocket,
        client: UdpSocket,
        relay_vehicle_side: SocketAddr,
        relay_client_side: SocketAddr,
        handle: RelayHandle,
    }

    impl Rig {
        fn new(down: Impairment, up: Impairment, seed: u64) -> Rig {
            let vehicle = UdpSocket::bind(lo()).unwrap();
            let client = UdpSocket::bind(lo()).unwrap();
            let mut cfg = RelayConfig::new(
                lo(),
                Some(vehicle.local_addr().unwrap()),
                Some(client.local_addr().unwrap()),
            );
            cfg.to_client = down;
            cfg.to_vehicle = up;
            cfg.seed = seed;
            let relay = Relay::bind(cfg).unwrap();
            let relay_vehicle_side = relay.vehicle_side_addr().unwrap();
            let relay_client_side = relay.client_side_addr().unwrap();
            let handle = relay.spawn(Arc::new(AtomicBool::new(false))).unwrap();
            for s in [&vehicle, &client] {
                s.set_read_timeout(Some(Duration::from_millis(500)))
                    .unwrap();
            }
            Rig {
                vehicle,
                client,
                relay_vehicle_side,
                relay_client_side,
                handle,
            }
        }

        /// Sends `n` numbered datagrams vehicle -> client in windows small enough for the
        /// socket buffers, draining what arrives; returns what the client received in order.
        fn send_down(&self, n: u32, window: u32, payload: usize) -> Vec<Vec<u8>> {
            let mut got = Vec::new();
            let mut sent = 0u32;
            let mut buf = [0u8; 2048];
            while sent < n {
                let batch = window.min(n - sent);
                for i in sent..sent + batch {
                    let d = payload_of(i, payload);
                    self.vehicle.send_to(&d, self.relay_vehicle_side).unwrap();
                }
                sent += batch;
                // Wait until the relay has taken all of them and let out what it will.
                let deadline = Instant::now() + Duration::from_secs(10);
                loop {
                    let s = self.handle.stats().to_client;
                    if s.received == sent as u64 && s.pending == 0 {
                        break;
                    }
                    assert!(Instant::now() < deadline, "relay stalled: {s}");
                    std::thread::sleep(Duration::from_micros(200));
                }
                let expect = self.handle.stats().to_client.forwarded;
                while (got.len() as u64) < expect {
                    let (k, from) = self.client.recv_from(&mut buf).expect("datagram lost");
                    assert_eq!(from, self.relay_client_side);
                    got.push(buf[..k].to_vec());
                }
            }
            got
        }
    }

    /// Datagram i: its number twice (so that one flipped bit leaves one copy), then filler.
    fn payload_of(i: u32, len: usize) -> Vec<u8> {
        let mut d = [i.to_le_bytes(), i.to_le_bytes()].concat();
        d.resize(len.max(8), (i % 251) as u8);
        d
    }

    fn seq_of(d: &[u8]) -> u32 {
        u32::from_le_bytes([d[0], d[1], d[2], d[3]])
    }

    #[test]
    fn options_parse_and_refuse_bad_values() {
        assert_eq!("0.2".parse::<Probability>().unwrap().get(), 0.2);
        assert_eq!("20%".parse::<Probability>().unwrap().get(), 0.2);
        assert_eq!("1".parse::<Probability>().unwrap().get(), 1.0);
        for bad in ["1.5", "-0.1", "nan", "inf", "abc", "120%", ""] {
            assert!(bad.parse::<Probability>().is_err(), "{bad}");
        }
        assert_eq!(
            "50".parse::<Delay>().unwrap(),
            Delay::fixed(Duration::from_millis(50))
        );
        assert_eq!(
            "20-80".parse::<Delay>().unwrap(),
            Delay {
                min: Duration::from_millis(20),
                max: Duration::from_millis(80)
            }
        );
        assert_eq!(
            "0.5ms".parse::<Delay>().unwrap().max,
            Duration::from_micros(500)
        );
        for bad in ["-5", "80-20", "x", "5-", "1e12"] {
            assert!(bad.parse::<Delay>().is_err(), "{bad}");
        }
        assert_eq!(
            parse_addr("127.0.0.1:14540").unwrap(),
            "127.0.0.1:14540".parse().unwrap()
        );
        assert_eq!(
            parse_addr("localhost:5").unwrap(),
            "127.0.0.1:5".parse().unwrap()
        );
        assert_eq!(
            parse_addr("14541").unwrap(),
            "127.0.0.1:14541".parse().unwrap()
        );
        assert_eq!(parse_addr("[::1]:7").unwrap(), "[::1]:7".parse().unwrap());
        for bad in ["127.0.0.1", "127.0.0.1:99999", "host:1", "1.2.3:4", ""] {
            assert!(parse_addr(bad).is_err(), "{bad}");
        }
        assert!(parse_remote("127.0.0.1:0").is_err());
    }

    #[test]
    fn same_seed_same_decisions_other_seed_others() {
        let imp = Impairment {
            loss: prob(0.2),
            duplicate: prob(0.05),
            reorder: prob(0.1),
            corrupt: prob(0.01),
            delay: "1-30".parse().unwrap(),
            ..Impairment::default()
        };
        let run = |seed| {
            let mut d = Decider::new(imp, seed);
            (0..5000)
                .map(|i| d.decide(20 + i % 300))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        // The directions get different streams from one seed.
        assert_ne!(
            direction_seed(7, Direction::ToClient),
            direction_seed(7, Direction::ToVehicle)
        );
        // A decision depends on the datagram's rank, not on what happened to the ones before:
        // the same stream with a different loss setting keeps the other choices where the
        // datagram survives both.
        let mut a = Decider::new(imp, 3);
        let mut b = Decider::new(
            Impairment {
                loss: prob(0.0),
                ..imp
            },
            3,
        );
        for _ in 0..1000 {
            let (x, y) = (a.decide(100), b.decide(100));
            if !x.drop {
                assert_eq!(x, y);
            }
        }
    }

    #[test]
    fn loss_rate_over_10000_datagrams_is_the_setting() {
        let p = 0.2;
        let rig = Rig::new(
            Impairment {
                loss: prob(p),
                ..Impairment::default()
            },
            Impairment::default(),
            11,
        );
        let n = 10_000u32;
        let got = rig.send_down(n, 50, 32);
        let stats = rig.handle.stop();
        let s = stats.to_client;
        assert_eq!(s.received, n as u64, "{s}");
        assert_eq!(s.forwarded + s.dropped, n as u64, "{s}");
        assert_eq!(got.len() as u64, s.forwarded, "{s}");
        // Clean and in order otherwise.
        let seqs: Vec<u32> = got.iter().map(|d| seq_of(d)).collect();
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "out of order");
        let lost = n as f64 - got.len() as f64;
        let sigma = (n as f64 * p * (1.0 - p)).sqrt(); // 40
        assert!(
            (lost - n as f64 * p).abs() < 4.0 * sigma,
            "lost {lost} of {n}, expected {} +- {}",
            n as f64 * p,
            4.0 * sigma
        );
        assert_eq!(stats.to_vehicle, PipeStats::default());
    }

    #[test]
    fn duplicates_and_reordering_are_observable() {
        let rig = Rig::new(
            Impairment {
                duplicate: prob(0.1),
                reorder: prob(0.1),
                ..Impairment::default()
            },
            Impairment::default(),
            5,
        );
        let n = 2000u32;
        let got = rig.send_down(n, 50, 16);
        let s = rig.handle.stop().to_client;
        assert_eq!(s.dropped, 0);
        assert_eq!(s.forwarded, n as u64 + s.duplicated, "{s}");
        assert_eq!(got.len() as u64, s.forwarded);
        let seqs: Vec<u32> = got.iter().map(|d| seq_of(d)).collect();
        // Every datagram arrives, the duplicated ones twice, back to back.
        let mut count = vec![0u32; n as usize];
        for &q in &seqs {
            count[q as usize] += 1;
        }
        assert!(count.iter().all(|&c| c == 1 || c == 2));
        let dups = count.iter().filter(|&&c| c == 2).count() as u64;
        assert_eq!(dups, s.duplicated);
        assert!(
            (120..=280).contains(&dups),
            "{dups} duplicated of {n} at 10 %"
        );
        for q in (0..n).filter(|&q| count[q as usize] == 2) {
            let i = seqs.iter().position(|&x| x == q).unwrap();
            assert_eq!(seqs[i + 1], q, "the copy of {q} is not right after it");
        }
        // A held datagram arrives right after the next one (gap 1): count the datagrams
        // that come after a later one.
        let mut unique = seqs.clone();
        unique.dedup();
        let late = unique.windows(2).filter(|w| w[1] < w[0]).count() as u64;
        assert!(s.reordered > 120, "{s}");
        // Held datagrams in a row are passed by the same datagram; each is still late.
        let mut max_seen = 0u32;
        let mut behind = 0u64;
        for &q in &unique {
            if q < max_seen {
                behind += 1;
            }
            max_seen = max_seen.max(q);
        }
        assert!(late > 0 && behind >= late, "late {late} behind {behind}");
        // A datagram held at the end of a window of 50 is released by the clock, in order;
        // all others are passed by the next datagram that is not held.
        assert!(
            behind * 2 >= s.reordered && behind <= s.reordered,
            "{behind} datagrams arrived behind a later one, {} held",
            s.reordered
        );
    }

    #[test]
    fn same_seed_gives_the_same_datagrams_through_sockets() {
        let imp = Impairment {
            loss: prob(0.3),
            duplicate: prob(0.1),
            reorder: prob(0.1),
            corrupt: prob(0.2),
            ..Impairment::default()
        };
        let run = |seed| {
            let rig = Rig::new(imp, Impairment::default(), seed);
            let mut got = rig.send_down(1500, 50, 24);
            let s = rig.handle.stop();
            got.sort();
            (got, s)
        };
        let (a, sa) = run(99);
        let (b, sb) = run(99);
        assert_eq!(sa, sb);
        assert!(a == b, "same seed, different datagrams");
        assert!(sa.to_client.corrupted > 0 && sa.to_client.dropped > 0);
        // Corrupted copies differ from the original in exactly one bit.
        let mut flipped = 0;
        for d in &a {
            let diff = |q: u32| -> u32 {
                d.iter()
                    .zip(&payload_of(q, 24))
                    .map(|(x, y)| (x ^ y).count_ones())
                    .sum()
            };
            let bits = diff(seq_of(d)).min(diff(seq_of(&d[4..])));
            assert!(bits <= 1, "{bits} bits differ in {d:?}");
            flipped += bits;
        }
        assert!(flipped > 0);
        let (c, _) = run(100);
        assert!(a != c, "another seed gave the same datagrams");
    }

    #[test]
    fn both_directions_and_learned_peers() {
        // No fixed addresses: the relay learns the vehicle from what it sends and the client
        // from its first datagram to the client side (udpout style).
        let vehicle = UdpSocket::bind(lo()).unwrap();
        let client = UdpSocket::bind(lo()).unwrap();
        for s in [&vehicle, &client] {
            s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        }
        let relay = Relay::bind(RelayConfig::new(lo(), None, None)).unwrap();
        let vside = relay.vehicle_side_addr().unwrap();
        let cside = relay.client_side_addr().unwrap();
        let handle = relay.spawn(Arc::new(AtomicBool::new(false))).unwrap();
        let mut buf = [0u8; 64];
        // Nothing known yet: to-vehicle traffic is unroutable.
        client.send_to(b"early", cside).unwrap();
        let deadline = Instant::now() + Duration::from_secs(2);
        while handle.stats().to_vehicle.unroutable == 0 {
            assert!(Instant::now() < deadline);
            std::thread::sleep(Duration::from_millis(1));
        }
        // The vehicle speaks: now known, and the client (learned above) gets it.
        vehicle.send_to(b"hello", vside).unwrap();
        let (n, from) = client.recv_from(&mut buf).unwrap();
        assert_eq!((&buf[..n], from), (&b"hello"[..], cside));
        client.send_to(b"back", cside).unwrap();
        let (n, from) = vehicle.recv_from(&mut buf).unwrap();
        assert_eq!((&buf[..n], from), (&b"back"[..], vside));
        let s = handle.stop();
        assert_eq!(s.to_client.forwarded, 1);
        assert_eq!(s.to_vehicle.forwarded, 1);
        assert_eq!(s.to_vehicle.unroutable, 1);
    }

    #[test]
    fn delays_hold_datagrams_back() {
        let rig = Rig::new(
            Impairment::default(),
            Impairment {
                delay: Delay::fixed(Duration::from_millis(60)),
                ..Impairment::default()
            },
            1,
        );
        let t0 = Instant::now();
        rig.client.send_to(b"x", rig.relay_client_side).unwrap();
        let mut buf = [0u8; 8];
        let (n, _) = rig.vehicle.recv_from(&mut buf).unwrap();
        let dt = t0.elapsed();
        assert_eq!(&buf[..n], b"x");
        assert!(
            dt >= Duration::from_millis(60) && dt < Duration::from_millis(400),
            "{dt:?}"
        );
        // A held datagram with no traffic after it goes out after reorder_max.
        let mut p = Pipe::new(
            Impairment {
                reorder: prob(1.0),
                ..Impairment::default()
            },
            0,
        );
        let now = Instant::now();
        p.push(now, b"a");
        assert!(p.pop_due(now).is_none());
        assert_eq!(p.next_due(), Some(now + Duration::from_millis(100)));
        p.expire(now + Duration::from_millis(100));
        assert_eq!(
            p.pop_due(now + Duration::from_millis(100)).as_deref(),
            Some(&b"a"[..])
        );
        rig.handle.stop();
    }

    #[test]
    fn reorder_gap_lets_several_pass() {
        let mut p = Pipe::new(
            Impairment {
                reorder_gap: 3,
                ..Impairment::default()
            },
            0,
        );
        // The first datagram is held (reorder 1), the next ones are not (reorder 0).
        let now = Instant::now();
        p.imp.reorder = prob(1.0);
        p.decider.imp.reorder = prob(1.0);
        p.push(now, b"0");
        p.imp.reorder = prob(0.0);
        p.decider.imp.reorder = prob(0.0);
        for d in [b"1", b"2", b"3", b"4"] {
            p.push(now, d);
        }
        let out: Vec<Vec<u8>> = std::iter::from_fn(|| p.pop_due(now)).collect();
        assert_eq!(out, [b"1", b"2", b"3", b"0", b"4"].map(|d| d.to_vec()));
        assert_eq!(p.stats().reordered, 1);
    }
}
