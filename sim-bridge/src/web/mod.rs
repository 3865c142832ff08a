//! The SITL's live view in the browser: a page compiled into the binary (no build step, no
//! CDN), the vehicle's telemetry pushed to it as server-sent events, and a few controls that
//! go to the vehicle as MAVLink from a ground station of its own.
//!
//! Why these pieces: `tiny_http`, a blocking server on its own thread, with a thread per
//! event stream, because a few browsers on loopback need nothing more and it keeps the
//! lockstep loop free of an async runtime. The loop never waits for a browser: it puts its
//! latest snapshot into one slot ([`WebView::publish`], a `try_lock`: if a stream is reading
//! the slot, this update is dropped), and each stream sends whatever is in the slot at 25 Hz.
//! A slow, paused or stalled browser only misses updates.

mod commands;
mod plan;
mod telemetry;

pub use telemetry::PageState;

use std::io::Write;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The page: one HTML file with its script and style.
const PAGE: &str = include_str!("page.html");
/// How often an event stream sends the latest snapshot.
const STREAM_PERIOD: Duration = Duration::from_millis(40);

/// The latest snapshot (JSON) and its number.
type Slot = Arc<Mutex<(u64, Arc<String>)>>;
/// The vehicle's last HOME_POSITION, the reference the plans are drawn about.
type Home = Arc<Mutex<Option<smh_dialect::smh::HOME_POSITION_DATA>>>;

/// A running web view.
pub struct WebView {
    slot: Slot,
    home: Home,
    /// Bytes sent to browsers so far.
    pub bytes_sent: Arc<AtomicU64>,
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
}

impl WebView {
    /// Serves the page on `addr` (port 0: any free port); its controls send to the vehicle's
    /// GCS link at `vehicle`.
    pub fn start(addr: SocketAddr, vehicle: SocketAddr) -> Result<WebView, String> {
        let server = tiny_http::Server::http(addr).map_err(|e| format!("--web {addr}: {e}"))?;
        let addr = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| format!("--web {addr}: not an IP address"))?;
        let slot: Slot = Arc::new(Mutex::new((0, Arc::new("{}".to_string()))));
        let stop = Arc::new(AtomicBool::new(false));
        let bytes_sent = Arc::new(AtomicU64::new(0));
        let gcs = commands::Gcs::new(vehicle).map_err(|e| format!("--web: {e}"))?;
        let home: Home = Arc::new(Mutex::new(None));
        let (s, h, st, b) = (slot.clone(), home.clone(), stop.clone(), bytes_sent.clone());
        std::thread::Builder::new()
            .name("web".into())
            .spawn(move || serve(server, s, h, st, b, gcs))
            .map_err(|e| format!("--web: {e}"))?;
        Ok(WebView {
            slot,
            home,
            bytes_sent,
            addr,
            stop,
        })
    }

    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// The vehicle's HOME_POSITION, for the plans the page asks for (`/api/plan`).
    pub fn set_home(&self, home: &smh_dialect::smh::HOME_POSITION_DATA) {
        if let Ok(mut g) = self.home.try_lock() {
            *g = Some(home.clone());
        }
    }

    /// Offers the latest snapshot; dropped (never waited for) when a stream holds the slot.
    pub fn publish(&self, json: String) {
        if let Ok(mut g) = self.slot.try_lock() {
            g.0 += 1;
            g.1 = Arc::new(json);
        }
    }
}

impl Drop for WebView {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn serve(
    server: tiny_http::Server,
    slot: Slot,
    home: Home,
    stop: Arc<AtomicBool>,
    bytes: Arc<AtomicU64>,
    gcs: commands::Gcs,
) {
    let gcs = Arc::new(Mutex::new(gcs));
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(req)) = server.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let url = req.url().to_string();
        let path = url.split('?').next().unwrap_or("");
        match (req.method(), path) {
            (tiny_http::Method::Get, "/") | (tiny_http::Method::Get, "/index.html") => {
                let _ = req.respond(
                    tiny_http::Response::from_string(PAGE)
                        .with_header(header("Content-Type", "text/html; charset=utf-8")),
                );
            }
            (tiny_http::Method::Get, "/api/state") => {
                let json = slot.lock().map(|g| g.1.clone()).unwrap_or_default();
                let _ = req.respond(json_response(json.as_str()));
            }
            (tiny_http::Method::Get, "/events") => {
                let (slot, stop, bytes) = (slot.clone(), stop.clone(), bytes.clone());
                let _ = std::thread::Builder::new()
                    .name("web-events".into())
                    .spawn(move || stream(req, slot, stop, bytes));
            }
            (tiny_http::Method::Get, "/api/plan") => {
                let (gcs, home) = (gcs.clone(), home.clone());
                // A download is a few round trips of the vehicle's ticks: not on this thread.
                let _ = std::thread::Builder::new()
                    .name("web-plan".into())
                    .spawn(move || {
                        let body = download_plans(&gcs, &home)
                            .unwrap_or_else(|e| serde_json::json!({ "error": e }));
                        let _ = req.respond(json_response(&body.to_string()));
                    });
            }
            (tiny_http::Method::Post, p) if p.starts_with("/api/command/") => {
                let name = p["/api/command/".len()..].to_string();
                let gcs = gcs.clone();
                // An ACK can take a second: not on the server's thread.
                let _ = std::thread::Builder::new()
                    .name("web-command".into())
                    .spawn(move || {
                        let answer = match gcs.lock() {
                            Ok(mut g) => g.command(&name),
                            Err(_) => Err("busy".into()),
                        };
                        let body = match answer {
                            Ok(result) => serde_json::json!({"command": name, "result": result}),
                            Err(e) => serde_json::json!({"command": name, "error": e}),
                        };
                        let _ = req.respond(json_response(&body.to_string()));
                    });
            }
            _ => {
                let _ = req
                    .respond(tiny_http::Response::from_string("not found").with_status_code(404));
            }
        }
    }
}

/// The mission, the geofence and the rally points, downloaded and placed about home.
fn download_plans(gcs: &Mutex<commands::Gcs>, home: &Home) -> Result<serde_json::Value, String> {
    use smh_dialect::smh::MavMissionType as T;
    let home = home
        .lock()
        .ok()
        .and_then(|h| h.clone())
        .ok_or("no HOME_POSITION from the vehicle yet")?;
    let mut gcs = gcs.lock().map_err(|_| "busy")?;
    let mission = gcs.download(T::MAV_MISSION_TYPE_MISSION)?;
    let fence = gcs.download(T::MAV_MISSION_TYPE_FENCE)?;
    let rally = gcs.download(T::MAV_MISSION_TYPE_RALLY)?;
    Ok(plan::plan_json(&home, &mission, &fence, &rally))
}

fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("a valid header")
}

fn json_response(body: &str) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    tiny_http::Response::from_string(body)
        .with_header(header("Content-Type", "application/json"))
        .with_header(header("Cache-Control", "no-store"))
}

/// One browser's event stream: the latest snapshot whenever it changed, at most every
/// [`STREAM_PERIOD`], until the browser goes away or the session ends.
fn stream(req: tiny_http::Request, slot: Slot, stop: Arc<AtomicBool>, bytes: Arc<AtomicU64>) {
    let mut w = req.into_writer();
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n\
                Connection: keep-alive\r\n\r\n";
    if w.write_all(head.as_bytes())
        .and_then(|_| w.flush())
        .is_err()
    {
        return;
    }
    let mut sent = 0u64;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(STREAM_PERIOD);
        let (n, json) = match slot.lock() {
            Ok(g) => (g.0, g.1.clone()),
            Err(_) => return,
        };
        if n == sent {
            continue;
        }
        sent = n;
        let msg = format!("data: {json}\n\n");
        if w.write_all(msg.as_bytes()).and_then(|_| w.flush()).is_err() {
            return;
        }
        bytes.fetch_add(msg.len() as u64, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufRead, BufReader, Read};
    use std::net::TcpStream;

    fn get(addr: SocketAddr, path: &str) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out
    }

    #[test]
    fn serves_the_page_the_state_and_an_event_stream_on_real_sockets() {
        let vehicle: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let w = WebView::start("127.0.0.1:0".parse().unwrap(), vehicle).unwrap();
        let addr: SocketAddr = w.url()["http://".len()..]
            .trim_end_matches('/')
            .parse()
            .unwrap();
        assert!(get(addr, "/").contains("data-field=\"LOCAL_POSITION_NED.x\""));
        assert!(get(addr, "/nothing").starts_with("HTTP/1.1 404"));
        w.publish("{\"t\":1}".into());
        assert!(get(addr, "/api/state").ends_with("{\"t\":1}"));
        // The stream: the latest snapshot, then the next one published.
        let s = TcpStream::connect(addr).unwrap();
        let mut r = BufReader::new(s.try_clone().unwrap());
        write!(&s, "GET /events HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut lines = Vec::new();
        for _ in 0..40 {
            let mut line = String::new();
            if r.read_line(&mut line).unwrap() == 0 {
                break;
            }
            if line.starts_with("data:") {
                lines.push(line.trim().to_string());
                if lines.len() == 1 {
                    w.publish("{\"t\":2}".into());
                } else {
                    break;
                }
            }
        }
        assert_eq!(lines, ["data: {\"t\":1}", "data: {\"t\":2}"]);
        assert!(w.bytes_sent.load(Ordering::Relaxed) > 0);
        // A second server on the same port: refused, naming the address.
        let e = WebView::start(addr, vehicle).err().unwrap();
        assert!(e.contains(&addr.to_string()), "{e}");
    }
}
