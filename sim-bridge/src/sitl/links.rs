//! UDP links of the SITL vehicle, following PX4 SITL conventions (docs/mavlink-wire.md section 0).
//!
//! Each link is one UDP socket bound to a local address, with
//!
//! - an optional **default remote**: where the vehicle sends from boot, whether or not anybody
//!   listens (a client in `udpin` mode, e.g. `udpin:0.0.0.0:14540`, learns our address from our
//!   first datagram);
//! - **learned peers**: every source address that sends a datagram to the bound port (a client
//!   in `udpout` mode, e.g. `udpout:127.0.0.1:14580`) is added and then receives everything
//!   the link sends. At most [`MAX_PEERS_PER_LINK`] peers per link; when the table is full the
//!   peer heard from least recently is replaced. A peer is forgotten after
//!   [`PEER_TIMEOUT`] (10 s, as MAVSDK does for its side) of silence, measured on the **wall
//!   clock** (`std::time::Instant`), not on simulated time: the silence is a property of the
//!   client process, which lives in real time, and a sim-time timeout would drop clients within
//!   a fraction of a second at `--speed max`. A source equal to the default remote is not
//!   added as a peer (it already gets everything).
//!
//! Send errors (e.g. `ECONNREFUSED` reported by the kernel after an ICMP port-unreachable, or
//! `EWOULDBLOCK` when the socket buffer is full) are ignored and counted; they never stop the
//! vehicle. The sockets are non-blocking; [`UdpLinks::wait_readable`] blocks (without spinning)
//! until a datagram is waiting or a timeout passes.
//!
//! # Link syntax on the command line ([`LinkSpec::parse`])
//!
//! | form                              | bind                         | default remote        |
//! |-----------------------------------|------------------------------|-----------------------|
//! | `BIND_PORT:REMOTE_HOST:REMOTE_PORT` | `--bind` address : BIND_PORT | REMOTE_HOST:REMOTE_PORT |
//! | `BIND_PORT`                       | `--bind` address : BIND_PORT | none (learned peers only) |
//! | `BIND_ADDR:BIND_PORT,REMOTE_ADDR:REMOTE_PORT` | as given (ignores `--bind`) | as given |
//! | `BIND_ADDR:BIND_PORT` or `BIND_ADDR:BIND_PORT,` | as given              | none                  |
//!
//! REMOTE_HOST is an IP literal or `localhost` (= 127.0.0.1); IPv6 addresses go in brackets
//! (`14580:[::1]:14540`). No name resolution is done. BIND_PORT may be 0 (the OS picks a free
//! port, see [`UdpLinks::local_addr`]); a remote port may not be 0. Defaults:
//! [`LinkSpec::gcs`] (`18570:127.0.0.1:14550`) and [`LinkSpec::api`] (`14580:127.0.0.1:14540`).

use nix::poll::{ppoll, PollFd, PollFlags};
use nix::sys::time::TimeSpec;
use std::fmt;
use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

/// Default local address the links bind to (`--bind` widens it, e.g. to 0.0.0.0).
pub const DEFAULT_BIND_IP: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
/// GCS link (QGroundControl, MAVProxy): binds 18570, sends to 127.0.0.1:14550.
pub const GCS_BIND_PORT: u16 = 18570;
pub const GCS_REMOTE_PORT: u16 = 14550;
/// API link (MAVSDK, pymavlink scripts): binds 14580, sends to 127.0.0.1:14540.
pub const API_BIND_PORT: u16 = 14580;
pub const API_REMOTE_PORT: u16 = 14540;
/// How many learned peers a link keeps.
pub const MAX_PEERS_PER_LINK: usize = 8;
/// Wall-clock silence after which a learned peer is forgotten.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(10);
/// At most this many datagrams are read from one socket per [`UdpLinks::recv`] call, so that a
/// flooding client cannot stall the simulation loop.
pub const MAX_DATAGRAMS_PER_RECV: usize = 1024;

/// One link: a name (for the console), a local address to bind, an optional default remote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LinkSpec {
    pub name: String,
    pub bind: SocketAddr,
    pub remote: Option<SocketAddr>,
}

impl LinkSpec {
    pub fn new(name: impl Into<String>, bind: SocketAddr, remote: Option<SocketAddr>) -> Self {
        LinkSpec {
            name: name.into(),
            bind,
            remote,
        }
    }

    /// The PX4 GCS link: `bind_ip:18570` -> `127.0.0.1:14550`.
    pub fn gcs(bind_ip: IpAddr) -> Self {
        Self::new(
            "gcs",
            SocketAddr::new(bind_ip, GCS_BIND_PORT),
            Some(SocketAddr::new(Ipv4Addr::LOCALHOST.into(), GCS_REMOTE_PORT)),
        )
    }

    /// The PX4 API/offboard link: `bind_ip:14580` -> `127.0.0.1:14540`.
    pub fn api(bind_ip: IpAddr) -> Self {
        Self::new(
            "api",
            SocketAddr::new(bind_ip, API_BIND_PORT),
            Some(SocketAddr::new(Ipv4Addr::LOCALHOST.into(), API_REMOTE_PORT)),
        )
    }

    /// Parses a link given on the command line (syntax in the module docs); `bind_ip` is the
    /// `--bind` address used by the forms that give only a port. Errors name the string.
    pub fn parse(name: impl Into<String>, spec: &str, bind_ip: IpAddr) -> Result<Self, String> {
        let bad = |why: &str| {
            format!(
                "invalid UDP link {spec:?}: {why} (expected BIND_PORT:REMOTE_HOST:REMOTE_PORT, \
                 BIND_PORT, or BIND_ADDR:PORT,REMOTE_ADDR:PORT)"
            )
        };
        let s = spec.trim();
        if s.is_empty() {
            return Err(bad("empty"));
        }
        let (bind, remote) = if let Some((b, r)) = s.split_once(',') {
            let bind = parse_socket_addr(b.trim()).ok_or_else(|| bad("bad bind address"))?;
            let r = r.trim();
            let remote = if r.is_empty() {
                None
            } else {
                Some(parse_socket_addr(r).ok_or_else(|| bad("bad remote address"))?)
            };
            (bind, remote)
        } else if let Ok(port) = s.parse::<u16>() {
            (SocketAddr::new(bind_ip, port), None)
        } else if let Ok(bind) = s.parse::<SocketAddr>() {
            (bind, None)
        } else {
            let (port, rest) = s.split_once(':').ok_or_else(|| bad("no remote"))?;
            let port = port.parse::<u16>().map_err(|_| bad("bad bind port"))?;
            let remote = parse_socket_addr(rest).ok_or_else(|| bad("bad remote address"))?;
            (SocketAddr::new(bind_ip, port), Some(remote))
        };
        if let Some(r) = remote {
            if r.port() == 0 {
                return Err(bad("remote port 0"));
            }
            if r.ip().is_unspecified() {
                return Err(bad("remote address unspecified (0.0.0.0 or ::)"));
            }
        }
        Ok(LinkSpec::new(name, bind, remote))
    }
}

impl LinkSpec {
    /// This link for instance `i` (0-based) of a session of several vehicles, PX4's rule: the
    /// bind port + i and, with `shift_remote`, the remote port + i (the GCS link keeps its
    /// remote: every vehicle reports to the one ground station). A bind port 0 stays 0 (the
    /// OS picks one per socket). The error names the port that would pass 65535.
    pub fn for_instance(&self, i: u16, shift_remote: bool) -> Result<LinkSpec, String> {
        let shift = |port: u16, what: &str| {
            port.checked_add(i).ok_or_else(|| {
                format!("{what} port {port} + instance {i} is past 65535 (lower the port or --instances)")
            })
        };
        let mut out = self.clone();
        if self.bind.port() != 0 {
            out.bind.set_port(shift(self.bind.port(), "bind")?);
        }
        if let (true, Some(r)) = (shift_remote, out.remote.as_mut()) {
            r.set_port(shift(r.port(), "remote")?);
        }
        Ok(out)
    }
}

impl fmt::Display for LinkSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.remote {
            Some(r) => write!(f, "{} {} -> {}", self.name, self.bind, r),
            None => write!(f, "{} {} (peers only)", self.name, self.bind),
        }
    }
}

/// Parses the `--bind` address (an IP literal or `localhost`); the error names the string.
pub fn parse_bind_ip(s: &str) -> Result<IpAddr, String> {
    let s = s.trim();
    if s.eq_ignore_ascii_case("localhost") {
        return Ok(Ipv4Addr::LOCALHOST.into());
    }
    s.trim_start_matches('[')
        .trim_end_matches(']')
        .parse()
        .map_err(|_| format!("invalid bind address {s:?}: expected an IP address such as 0.0.0.0"))
}

/// `HOST:PORT` with HOST an IP literal (IPv6 in brackets) or `localhost`.
fn parse_socket_addr(s: &str) -> Option<SocketAddr> {
    if let Ok(a) = s.parse() {
        return Some(a);
    }
    let (host, port) = s.rsplit_once(':')?;
    if host.eq_ignore_ascii_case("localhost") {
        return Some(SocketAddr::new(
            Ipv4Addr::LOCALHOST.into(),
            port.parse().ok()?,
        ));
    }
    None
}

/// Traffic counters of one link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub datagrams_in: u64,
    pub bytes_in: u64,
    pub datagrams_out: u64,
    pub bytes_out: u64,
    /// Failed `send_to` calls (ignored otherwise).
    pub send_errors: u64,
    /// Failed `recv_from` calls other than "nothing to read" (ignored otherwise).
    pub recv_errors: u64,
    /// Peers ever learned (new source addresses).
    pub peers_learned: u64,
    /// Peers forgotten after the silence timeout.
    pub peers_forgotten: u64,
    /// Peers replaced because the table was full.
    pub peers_evicted: u64,
}

impl std::ops::AddAssign for LinkStats {
    fn add_assign(&mut self, o: Self) {
        self.datagrams_in += o.datagrams_in;
        self.bytes_in += o.bytes_in;
        self.datagrams_out += o.datagrams_out;
        self.bytes_out += o.bytes_out;
        self.send_errors += o.send_errors;
        self.recv_errors += o.recv_errors;
        self.peers_learned += o.peers_learned;
        self.peers_forgotten += o.peers_forgotten;
        self.peers_evicted += o.peers_evicted;
    }
}

#[derive(Clone, Copy, Debug)]
struct Peer {
    addr: SocketAddr,
    last_heard: Instant,
}

#[derive(Debug)]
struct Link {
    name: String,
    socket: UdpSocket,
    local: SocketAddr,
    remote: Option<SocketAddr>,
    peers: Vec<Peer>,
    stats: LinkStats,
    last_send_error: Option<io::ErrorKind>,
}

impl Link {
    fn forget_silent(&mut self, now: Instant, timeout: Duration) {
        let before = self.peers.len();
        self.peers
            .retain(|p| now.saturating_duration_since(p.last_heard) < timeout);
        self.stats.peers_forgotten += (before - self.peers.len()) as u64;
    }

    fn heard(&mut self, from: SocketAddr, now: Instant, max_peers: usize) {
        if Some(from) == self.remote || max_peers == 0 {
            return;
        }
        if let Some(p) = self.peers.iter_mut().find(|p| p.addr == from) {
            p.last_heard = now;
            return;
        }
        if self.peers.len() >= max_peers {
            let stalest = (0..self.peers.len())
                .min_by_key(|&i| self.peers[i].last_heard)
                .expect("table is full, so not empty");
            self.peers.swap_remove(stalest);
            self.stats.peers_evicted += 1;
        }
        self.peers.push(Peer {
            addr: from,
            last_heard: now,
        });
        self.stats.peers_learned += 1;
    }

    fn send(&mut self, to: SocketAddr, datagram: &[u8]) {
        match self.socket.send_to(datagram, to) {
            Ok(n) => {
                self.stats.datagrams_out += 1;
                self.stats.bytes_out += n as u64;
            }
            Err(e) => {
                self.stats.send_errors += 1;
                self.last_send_error = Some(e.kind());
            }
        }
    }
}

/// A set of UDP links (see the module docs).
#[derive(Debug)]
pub struct UdpLinks {
    links: Vec<Link>,
    peer_timeout: Duration,
    max_peers: usize,
}

impl UdpLinks {
    /// Binds every link (non-blocking sockets). The error names the link and the address that
    /// failed to bind.
    pub fn open(specs: &[LinkSpec]) -> io::Result<Self> {
        let mut links = Vec::with_capacity(specs.len());
        for spec in specs {
            let ctx = |e: io::Error| {
                io::Error::new(
                    e.kind(),
                    format!("UDP link {:?}: cannot bind {}: {e}", spec.name, spec.bind),
                )
            };
            let socket = UdpSocket::bind(spec.bind).map_err(ctx)?;
            socket.set_nonblocking(true).map_err(ctx)?;
            let local = socket.local_addr().map_err(ctx)?;
            links.push(Link {
                name: spec.name.clone(),
                socket,
                local,
                remote: spec.remote,
                peers: Vec::new(),
                stats: LinkStats::default(),
                last_send_error: None,
            });
        }
        Ok(UdpLinks {
            links,
            peer_timeout: PEER_TIMEOUT,
            max_peers: MAX_PEERS_PER_LINK,
        })
    }

    /// Changes the silence after which learned peers are forgotten (default [`PEER_TIMEOUT`]).
    pub fn set_peer_timeout(&mut self, timeout: Duration) {
        self.peer_timeout = timeout;
    }

    /// Changes how many peers a link keeps (default [`MAX_PEERS_PER_LINK`]; 0 disables learning).
    pub fn set_max_peers(&mut self, max_peers: usize) {
        self.max_peers = max_peers;
        for l in &mut self.links {
            if l.peers.len() > max_peers {
                let n = l.peers.len() - max_peers;
                l.peers.sort_by_key(|p| std::cmp::Reverse(p.last_heard));
                l.peers.truncate(max_peers);
                l.stats.peers_evicted += n as u64;
            }
        }
    }

    pub fn len(&self) -> usize {
        self.links.len()
    }

    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
    }

    pub fn name(&self, link: usize) -> &str {
        &self.links[link].name
    }

    /// The address a link is bound to (useful after binding port 0).
    pub fn local_addr(&self, link: usize) -> SocketAddr {
        self.links[link].local
    }

    pub fn remote(&self, link: usize) -> Option<SocketAddr> {
        self.links[link].remote
    }

    /// Sends one datagram on every link, to its default remote and to its learned peers.
    /// Errors are counted in [`LinkStats::send_errors`] and otherwise ignored.
    pub fn send_all(&mut self, datagram: &[u8]) {
        for link in 0..self.links.len() {
            self.send_on(link, datagram);
        }
    }

    /// Sends one datagram on one link (default remote and learned peers).
    pub fn send_on(&mut self, link: usize, datagram: &[u8]) {
        let now = Instant::now();
        let timeout = self.peer_timeout;
        let l = &mut self.links[link];
        l.forget_silent(now, timeout);
        if let Some(r) = l.remote {
            l.send(r, datagram);
        }
        for i in 0..l.peers.len() {
            let to = l.peers[i].addr;
            l.send(to, datagram);
        }
    }

    /// Sends one datagram to one address through a link's socket (e.g. a reply to the sender).
    pub fn send_to(&mut self, link: usize, to: SocketAddr, datagram: &[u8]) {
        self.links[link].send(to, datagram);
    }

    /// Reads every waiting datagram of every link without blocking, learning peers, and calls
    /// `on_datagram(link_index, bytes)` for each. A datagram longer than `buf` is truncated
    /// (MAVLink frames are at most 280 bytes; 64 KiB holds any datagram). Returns how many
    /// datagrams were read.
    pub fn recv(&mut self, buf: &mut [u8], mut on_datagram: impl FnMut(usize, &[u8])) -> usize {
        let now = Instant::now();
        let (timeout, max_peers) = (self.peer_timeout, self.max_peers);
        let mut count = 0;
        for (i, l) in self.links.iter_mut().enumerate() {
            l.forget_silent(now, timeout);
            for _ in 0..MAX_DATAGRAMS_PER_RECV {
                match l.socket.recv_from(buf) {
                    Ok((n, from)) => {
                        l.stats.datagrams_in += 1;
                        l.stats.bytes_in += n as u64;
                        l.heard(from, now, max_peers);
                        count += 1;
                        on_datagram(i, &buf[..n]);
                    }
                    Err(e) if is_empty(&e) => break,
                    // ECONNREFUSED/ECONNRESET left by an earlier send, and the like: the
                    // error is consumed by this call, so read on.
                    Err(_) => l.stats.recv_errors += 1,
                }
            }
        }
        count
    }

    /// Blocks until a datagram is waiting on some link or `timeout` has passed; returns whether
    /// one is waiting. Sleeps in the kernel on all sockets at once (no busy loop).
    pub fn wait_readable(&mut self, timeout: Duration) -> io::Result<bool> {
        wait_readable_any([&*self], timeout)
    }

    /// Learned peers of all links, for the console: `(link name, address)`.
    pub fn peers(&self) -> Vec<(&str, SocketAddr)> {
        self.links
            .iter()
            .flat_map(|l| l.peers.iter().map(move |p| (l.name.as_str(), p.addr)))
            .collect()
    }

    /// Learned peers of one link.
    pub fn link_peers(&self, link: usize) -> Vec<SocketAddr> {
        self.links[link].peers.iter().map(|p| p.addr).collect()
    }

    pub fn stats(&self, link: usize) -> LinkStats {
        self.links[link].stats
    }

    /// Counters summed over all links.
    pub fn total_stats(&self) -> LinkStats {
        let mut t = LinkStats::default();
        for l in &self.links {
            t += l.stats;
        }
        t
    }

    /// The kind of the last failed send on a link, for diagnostics.
    pub fn last_send_error(&self, link: usize) -> Option<io::ErrorKind> {
        self.links[link].last_send_error
    }
}

/// [`UdpLinks::wait_readable`] on several sets of links at once (one per vehicle of a
/// session): blocks until a datagram is waiting on any of their sockets or `timeout` passed.
pub fn wait_readable_any<'a>(
    sets: impl IntoIterator<Item = &'a UdpLinks>,
    timeout: Duration,
) -> io::Result<bool> {
    let links: Vec<&Link> = sets.into_iter().flat_map(|s| s.links.iter()).collect();
    if links.iter().any(|l| readable(&l.socket)) {
        return Ok(true);
    }
    if links.is_empty() {
        std::thread::sleep(timeout);
        return Ok(false);
    }
    // ppoll on every socket at once: wakes the moment any of them has a datagram, with a
    // nanosecond timeout (a socket read timeout is rounded up to the kernel tick, 4 ms
    // here, which put half a tick into every command round trip).
    let mut fds: Vec<PollFd> = links
        .iter()
        .map(|l| PollFd::new(l.socket.as_fd(), PollFlags::POLLIN))
        .collect();
    let ts = TimeSpec::from_duration(timeout);
    match ppoll(&mut fds, Some(ts), None) {
        Ok(n) => Ok(n > 0),
        Err(nix::errno::Errno::EINTR) => Ok(false),
        Err(e) => Err(io::Error::from(e)),
    }
}

fn is_empty(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// Whether a read would return something now (a datagram or a pending error), per the
/// socket's current blocking mode and read timeout.
fn readable(s: &UdpSocket) -> bool {
    let mut one = [0u8; 1];
    match s.peek_from(&mut one) {
        Ok(_) => true,
        Err(e) => !is_empty(&e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LO: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

    fn sa(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn px4_form() {
        let l = LinkSpec::parse("gcs", "18570:127.0.0.1:14550", LO).unwrap();
        assert_eq!(l, LinkSpec::gcs(LO));
        let wide = LinkSpec::parse("x", "14580:localhost:14540", "0.0.0.0".parse().unwrap());
        assert_eq!(wide.unwrap().bind, sa("0.0.0.0:14580"));
        let v6 = LinkSpec::parse("x", "14580:[::1]:14540", LO).unwrap();
        assert_eq!(v6.remote, Some(sa("[::1]:14540")));
    }

    #[test]
    fn full_and_listen_only_forms() {
        let l = LinkSpec::parse("u", "127.0.0.1:0,127.0.0.1:9", LO).unwrap();
        assert_eq!(
            (l.bind, l.remote),
            (sa("127.0.0.1:0"), Some(sa("127.0.0.1:9")))
        );
        let l = LinkSpec::parse("u", "15000", LO).unwrap();
        assert_eq!((l.bind, l.remote), (sa("127.0.0.1:15000"), None));
        let l = LinkSpec::parse("u", "0.0.0.0:15000", LO).unwrap();
        assert_eq!((l.bind, l.remote), (sa("0.0.0.0:15000"), None));
        let l = LinkSpec::parse("u", "127.0.0.1:15000,", LO).unwrap();
        assert_eq!(l.remote, None);
    }

    #[test]
    fn instance_ports_follow_px4() {
        let gcs = LinkSpec::gcs(LO).for_instance(2, false).unwrap();
        assert_eq!(
            (gcs.bind, gcs.remote),
            (sa("127.0.0.1:18572"), Some(sa("127.0.0.1:14550")))
        );
        let api = LinkSpec::api(LO).for_instance(2, true).unwrap();
        assert_eq!(
            (api.bind, api.remote),
            (sa("127.0.0.1:14582"), Some(sa("127.0.0.1:14542")))
        );
        let any = LinkSpec::new("u", sa("127.0.0.1:0"), None)
            .for_instance(3, true)
            .unwrap();
        assert_eq!((any.bind, any.remote), (sa("127.0.0.1:0"), None));
        let high = LinkSpec::new("u", sa("127.0.0.1:65534"), None);
        assert!(high.for_instance(1, true).is_ok());
        assert!(high
            .for_instance(2, true)
            .unwrap_err()
            .contains("65534 + instance 2"));
        let far = LinkSpec::new("u", sa("127.0.0.1:1000"), Some(sa("127.0.0.1:65535")));
        assert!(far.for_instance(1, false).is_ok());
        assert!(far
            .for_instance(1, true)
            .unwrap_err()
            .contains("remote port 65535"));
    }

    #[test]
    fn bind_ip() {
        assert_eq!(parse_bind_ip("0.0.0.0").unwrap(), sa("0.0.0.0:1").ip());
        assert_eq!(parse_bind_ip("localhost").unwrap(), LO);
        assert_eq!(parse_bind_ip("[::1]").unwrap(), sa("[::1]:1").ip());
        assert!(parse_bind_ip("nowhere")
            .unwrap_err()
            .contains("\"nowhere\""));
    }
}
