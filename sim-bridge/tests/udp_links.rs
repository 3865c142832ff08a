//! The SITL UDP links on real loopback sockets (127.0.0.1 only, OS-chosen free ports). Every
//! wait is a socket read with a timeout, so a failing test ends within seconds.

use sim_bridge::sitl::links::{parse_bind_ip, LinkSpec, UdpLinks, DEFAULT_BIND_IP};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(2);

fn lo0() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// A client socket on a free loopback port, reads time out after [`WAIT`].
fn client() -> UdpSocket {
    let s = UdpSocket::bind(lo0()).unwrap();
    s.set_read_timeout(Some(WAIT)).unwrap();
    s
}

fn addr(s: &UdpSocket) -> SocketAddr {
    s.local_addr().unwrap()
}

/// A loopback address nobody listens on (bound, then released).
fn closed_port() -> SocketAddr {
    addr(&UdpSocket::bind(lo0()).unwrap())
}

fn link(remote: Option<SocketAddr>) -> LinkSpec {
    LinkSpec::new("test", lo0(), remote)
}

fn read(c: &UdpSocket) -> (Vec<u8>, SocketAddr) {
    let mut buf = [0u8; 2048];
    let (n, from) = c.recv_from(&mut buf).expect("datagram within the timeout");
    (buf[..n].to_vec(), from)
}

/// Waits (on the links' sockets) until `n` datagrams have been read, or [`WAIT`] passed.
fn drain(links: &mut UdpLinks, n: usize) -> Vec<(usize, Vec<u8>)> {
    let mut got = Vec::new();
    let mut buf = vec![0u8; 65536];
    let deadline = Instant::now() + WAIT;
    while got.len() < n {
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        links.wait_readable(deadline - now).unwrap();
        links.recv(&mut buf, |i, d| got.push((i, d.to_vec())));
    }
    got
}

#[test]
fn default_remote_receives_what_the_vehicle_sends_first() {
    // A client in `udpin` mode: it only listens, and learns the vehicle from its datagrams.
    let c = client();
    let mut links = UdpLinks::open(&[link(Some(addr(&c)))]).unwrap();
    links.send_all(b"heartbeat 0");
    let (d, from) = read(&c);
    assert_eq!(d, b"heartbeat 0");
    assert_eq!(from, links.local_addr(0));
    // It answers to the address it learned; the vehicle reads it.
    c.send_to(b"command", from).unwrap();
    assert_eq!(drain(&mut links, 1), [(0, b"command".to_vec())]);
    // The remote is not also a learned peer: the next datagram arrives once.
    assert!(links.peers().is_empty());
    links.send_all(b"heartbeat 1");
    links.send_all(b"heartbeat 2");
    assert_eq!(read(&c).0, b"heartbeat 1");
    assert_eq!(read(&c).0, b"heartbeat 2");
    let st = links.stats(0);
    assert_eq!((st.datagrams_out, st.bytes_out), (3, 33));
    assert_eq!((st.datagrams_in, st.bytes_in, st.send_errors), (1, 7, 0));
}

#[test]
fn a_client_that_sends_to_the_bound_port_is_learned() {
    // A client in `udpout` mode, e.g. `udpout:127.0.0.1:14580`; the default remote is elsewhere.
    let remote = client();
    let mut links = UdpLinks::open(&[link(Some(addr(&remote)))]).unwrap();
    links.send_all(b"before");
    assert_eq!(read(&remote).0, b"before");

    let c = client();
    c.send_to(b"hello", links.local_addr(0)).unwrap();
    assert_eq!(drain(&mut links, 1), [(0, b"hello".to_vec())]);
    assert_eq!(links.peers(), [("test", addr(&c))]);
    assert_eq!(links.stats(0).peers_learned, 1);

    links.send_all(b"after");
    assert_eq!(read(&c), (b"after".to_vec(), links.local_addr(0)));
    assert_eq!(read(&remote).0, b"after");
    // Hearing the same peer again does not add it twice.
    c.send_to(b"again", links.local_addr(0)).unwrap();
    assert_eq!(drain(&mut links, 1).len(), 1);
    assert_eq!(links.peers().len(), 1);
}

#[test]
fn several_datagrams_are_drained_in_order() {
    let mut links = UdpLinks::open(&[link(None)]).unwrap();
    let c = client();
    for i in 0..20u8 {
        c.send_to(&[i; 3], links.local_addr(0)).unwrap();
    }
    let got = drain(&mut links, 20);
    let want: Vec<_> = (0..20u8).map(|i| (0, vec![i; 3])).collect();
    assert_eq!(got, want);
    assert_eq!(links.stats(0).datagrams_in, 20);
    assert_eq!(links.stats(0).bytes_in, 60);
    // Nothing left: a non-blocking recv returns at once.
    let mut buf = [0u8; 64];
    assert_eq!(
        links.recv(&mut buf, |_, _| panic!("no datagram expected")),
        0
    );
}

#[test]
fn a_silent_peer_is_forgotten() {
    let mut links = UdpLinks::open(&[link(None)]).unwrap();
    links.set_peer_timeout(Duration::from_millis(150));
    let c = client();
    c.send_to(b"hi", links.local_addr(0)).unwrap();
    drain(&mut links, 1);
    links.send_all(b"one");
    assert_eq!(read(&c).0, b"one");

    // Silence: wait on the link's socket (nothing arrives) past the timeout.
    let t = Instant::now();
    assert!(!links.wait_readable(Duration::from_millis(250)).unwrap());
    assert!(t.elapsed() >= Duration::from_millis(150));
    links.send_all(b"lost");
    assert!(links.peers().is_empty());
    assert_eq!(links.stats(0).peers_forgotten, 1);
    assert_eq!(links.stats(0).datagrams_out, 1, "nobody to send to");

    // Speaking again brings it back; "lost" never reached it.
    c.send_to(b"back", links.local_addr(0)).unwrap();
    drain(&mut links, 1);
    links.send_all(b"two");
    assert_eq!(read(&c).0, b"two");
    assert_eq!(links.stats(0).peers_learned, 2);
}

#[test]
fn a_peer_that_keeps_talking_is_kept() {
    let mut links = UdpLinks::open(&[link(None)]).unwrap();
    links.set_peer_timeout(Duration::from_millis(200));
    let c = client();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(500) {
        c.send_to(b"ping", links.local_addr(0)).unwrap();
        assert_eq!(drain(&mut links, 1).len(), 1);
        links.send_all(b"pong");
        assert_eq!(read(&c).0, b"pong");
        links.wait_readable(Duration::from_millis(50)).unwrap();
    }
    assert_eq!(links.stats(0).peers_forgotten, 0);
}

#[test]
fn the_peer_table_is_bounded() {
    let mut links = UdpLinks::open(&[link(None)]).unwrap();
    let clients: Vec<_> = (0..10).map(|_| client()).collect();
    for (i, c) in clients.iter().enumerate() {
        c.send_to(&[i as u8], links.local_addr(0)).unwrap();
        // One at a time, so that "least recently heard" is well defined.
        assert_eq!(drain(&mut links, 1).len(), 1);
    }
    let peers = links.link_peers(0);
    assert_eq!(peers.len(), 8);
    assert_eq!(links.stats(0).peers_evicted, 2);
    // The two heard first were replaced.
    for c in &clients[..2] {
        assert!(!peers.contains(&addr(c)));
    }
    links.send_all(b"all");
    for c in &clients[2..] {
        assert_eq!(read(c).0, b"all");
    }
}

#[test]
fn send_errors_are_counted_and_not_fatal() {
    // A remote nobody listens on: loopback answers with ICMP port unreachable, which the
    // kernel may report as ECONNREFUSED on a later call. None of it may stop the link.
    let mut links = UdpLinks::open(&[link(Some(closed_port()))]).unwrap();
    let mut buf = [0u8; 512];
    for _ in 0..20 {
        links.send_all(b"into the void");
        links.recv(&mut buf, |_, _| {});
    }
    let st = links.stats(0);
    assert_eq!(st.datagrams_out + st.send_errors, 20, "{st:?}");

    // A destination the kernel rejects at once (port 0): every send fails, is counted.
    let mut bad = UdpLinks::open(&[link(Some("127.0.0.1:0".parse().unwrap()))]).unwrap();
    for _ in 0..5 {
        bad.send_all(b"x");
    }
    assert_eq!(bad.stats(0).send_errors, 5);
    assert_eq!(bad.stats(0).datagrams_out, 0);
    assert!(bad.last_send_error(0).is_some());

    // Both links still serve a client that talks to them.
    for l in [&mut links, &mut bad] {
        let c = client();
        c.send_to(b"hi", l.local_addr(0)).unwrap();
        assert_eq!(drain(l, 1).len(), 1);
        l.send_all(b"still here");
        assert_eq!(read(&c).0, b"still here");
    }
}

#[test]
fn send_all_reaches_every_link() {
    let (a, b) = (client(), client());
    let mut links = UdpLinks::open(&[
        LinkSpec::new("gcs", lo0(), Some(addr(&a))),
        LinkSpec::new("api", lo0(), Some(addr(&b))),
    ])
    .unwrap();
    assert_eq!(links.len(), 2);
    assert_ne!(links.local_addr(0), links.local_addr(1));
    links.send_all(b"both");
    assert_eq!(read(&a), (b"both".to_vec(), links.local_addr(0)));
    assert_eq!(read(&b), (b"both".to_vec(), links.local_addr(1)));
    // Each link reports its own index, and learns its own peers.
    let c = client();
    c.send_to(b"to api", links.local_addr(1)).unwrap();
    assert_eq!(drain(&mut links, 1), [(1, b"to api".to_vec())]);
    assert_eq!(links.peers(), [("api", addr(&c))]);
    links.send_on(0, b"gcs only");
    links.send_all(b"marker");
    assert_eq!(read(&c).0, b"marker");
    assert_eq!(read(&a).0, b"gcs only");
    assert_eq!(links.total_stats().datagrams_out, 2 + 1 + 3);
}

#[test]
fn wait_readable_wakes_on_any_link_and_times_out() {
    let mut links = UdpLinks::open(&[link(None), link(None)]).unwrap();
    let t = Instant::now();
    assert!(!links.wait_readable(Duration::from_millis(30)).unwrap());
    let waited = t.elapsed();
    assert!(
        waited >= Duration::from_millis(30) && waited < WAIT,
        "{waited:?}"
    );

    let c = client();
    for i in [1, 0] {
        c.send_to(b"wake", links.local_addr(i)).unwrap();
        let t = Instant::now();
        assert!(links.wait_readable(WAIT).unwrap());
        assert!(t.elapsed() < Duration::from_millis(500));
        let mut n = Vec::new();
        links.recv(&mut [0u8; 64], |l, _| n.push(l));
        assert_eq!(n, [i]);
    }
}

#[test]
fn a_datagram_longer_than_the_buffer_is_truncated_not_fatal() {
    let mut links = UdpLinks::open(&[link(None)]).unwrap();
    let c = client();
    c.send_to(&[7u8; 300], links.local_addr(0)).unwrap();
    c.send_to(b"next", links.local_addr(0)).unwrap();
    links.wait_readable(WAIT).unwrap();
    let mut got = Vec::new();
    let mut small = [0u8; 16];
    let deadline = Instant::now() + WAIT;
    while got.len() < 2 && Instant::now() < deadline {
        links.wait_readable(Duration::from_millis(100)).unwrap();
        links.recv(&mut small, |_, d| got.push(d.to_vec()));
    }
    assert_eq!(got, [vec![7u8; 16], b"next".to_vec()]);
}

#[test]
fn open_names_the_address_that_failed() {
    let taken = UdpSocket::bind(lo0()).unwrap();
    let at = addr(&taken);
    let err = UdpLinks::open(&[link(None), LinkSpec::new("api", at, None)]).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains(&at.to_string()) && msg.contains("api"),
        "{msg}"
    );
}

#[test]
fn defaults_follow_px4_sitl() {
    let gcs = LinkSpec::gcs(DEFAULT_BIND_IP);
    assert_eq!(gcs.bind, "127.0.0.1:18570".parse().unwrap());
    assert_eq!(gcs.remote, Some("127.0.0.1:14550".parse().unwrap()));
    let api = LinkSpec::api(DEFAULT_BIND_IP);
    assert_eq!(api.bind, "127.0.0.1:14580".parse().unwrap());
    assert_eq!(api.remote, Some("127.0.0.1:14540".parse().unwrap()));
    // `--bind 0.0.0.0` widens the bind address only; the remotes stay on loopback.
    let wide = LinkSpec::gcs(parse_bind_ip("0.0.0.0").unwrap());
    assert_eq!(wide.bind, "0.0.0.0:18570".parse().unwrap());
    assert_eq!(wide.remote, gcs.remote);
    assert_eq!(
        LinkSpec::parse("gcs", "18570:127.0.0.1:14550", DEFAULT_BIND_IP).unwrap(),
        gcs
    );
}

#[test]
fn bad_link_strings_are_rejected_by_name() {
    for bad in [
        "",
        "abc",
        "70000:127.0.0.1:14550",
        "14580:127.0.0.1:0",
        "14580:127.0.0.1:99999",
        "14580:example.com:14540",
        "14580:0.0.0.0:14540",
        "14580:127.0.0.1",
        "1:2:3:4",
        "127.0.0.1:14580,nonsense",
        "nonsense,127.0.0.1:14540",
        "-1",
    ] {
        let e = LinkSpec::parse("udp", bad, DEFAULT_BIND_IP).unwrap_err();
        assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
    }
    let e = parse_bind_ip("everywhere").unwrap_err();
    assert!(e.contains("\"everywhere\""), "{e}");
}
