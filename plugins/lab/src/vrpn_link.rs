//! The VRPN connection: a thread that connects to the server over TCP, reads its stream,
//! turns the configured trackers' reports into world poses, and reconnects with back-off when
//! the connection is lost (plain Rust, no Bevy types).

use crate::vrpn::{self, Decoder, Event, JumpFilter, Names, Up};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One tracked body to read from the server.
#[derive(Debug, Clone)]
pub struct TrackerSpec {
    /// The VRPN device name (`Robot` of `Robot@host`).
    pub device: String,
    /// Its sensor number.
    pub sensor: i32,
    /// `body_T_rigidbody⁻¹`: applied on the right of the converted pose.
    pub offset: nalgebra::Isometry3<f64>,
}

/// What the link is told.
#[derive(Debug, Clone)]
pub struct VrpnLinkConfig {
    /// `host:port` (3883 is VRPN's).
    pub server: String,
    pub up: Up,
    pub trackers: Vec<TrackerSpec>,
    /// Fastest plausible motion: m/s and rad/s.
    pub max_speed: f64,
    pub max_turn: f64,
    /// After this long without a kept report, a body's next report is taken wherever it is.
    pub relock_s: f64,
    /// Longest wait between reconnection attempts, s.
    pub max_backoff_s: f64,
}

/// A report for tracker `index` (of the configuration's list).
#[derive(Debug, Clone, Copy)]
pub struct Report {
    pub index: usize,
    /// The server's time of the report, s (its clock, on a nanosecond grid).
    pub t_source: f64,
    pub pose: nalgebra::Isometry3<f64>,
    /// When it was read off the socket.
    pub arrived: Instant,
}

/// Counts and state, for the mirror, the logger and the run's summary.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct VrpnStats {
    pub connected: bool,
    /// Connections made (a reconnection counts).
    pub connections: u32,
    pub reports_kept: u64,
    /// Reports with a number that is not finite, a position beyond [`vrpn::MAX_POSITION_M`] or
    /// a zero quaternion.
    pub dropped_invalid: u64,
    /// Reports that moved faster than a body can.
    pub dropped_jumps: u64,
    /// Tracker reports for devices or sensors not configured.
    pub other_reports: u64,
    pub bytes: u64,
    /// What happened to the connection: `(seconds since start, text)`.
    pub log: Vec<(f64, String)>,
}

struct Shared {
    stop: AtomicBool,
    reports: Mutex<Vec<Report>>,
    stats: Mutex<VrpnStats>,
    started: Instant,
}

impl Shared {
    fn log(&self, text: String) {
        if let Ok(mut s) = self.stats.lock() {
            crate::worker::push_log(&mut s.log, self.started, text);
        }
    }
}

/// A running link (its thread stops when this is dropped).
pub struct VrpnLink {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub config: VrpnLinkConfig,
    /// The server's clock on the process's wall clock, by the reports' arrivals: kept by the
    /// link, so that every trial on it maps the clock the same way.
    clock: Mutex<holospray::domain::clock_sync::ClockSync>,
}

impl VrpnLink {
    /// Starts connecting (in the background: the server may come up later).
    pub fn start(config: VrpnLinkConfig) -> Self {
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            reports: Mutex::new(Vec::new()),
            stats: Mutex::new(VrpnStats::default()),
            started: Instant::now(),
        });
        let (s, c) = (shared.clone(), config.clone());
        let thread =
            std::thread::Builder::new().name("vrpn".into()).spawn(move || run(&s, &c)).ok();
        let clock = Mutex::new(holospray::domain::clock_sync::ClockSync::new(
            holospray::domain::clock_sync::WINDOW_S,
        ));
        Self { shared, thread, config, clock }
    }

    /// A report stamped `t_source` (the server's clock) read off the socket at `arrived`:
    /// observed, and the offset that takes the server's clock onto the process's wall clock
    /// now ([`holospray::domain::clock_sync::wall_seconds`]).
    pub fn map_clock(&self, t_source: f64, arrived: Instant) -> f64 {
        let wall = holospray::domain::clock_sync::wall_seconds(arrived);
        match self.clock.lock() {
            Ok(mut c) => c.observe(t_source, wall),
            Err(_) => t_source - wall,
        }
    }

    /// Reports since the last call, in arrival order.
    pub fn take(&self) -> Vec<Report> {
        self.shared.reports.lock().map(|mut r| std::mem::take(&mut *r)).unwrap_or_default()
    }

    pub fn stats(&self) -> VrpnStats {
        self.shared.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

impl Drop for VrpnLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn resolve(server: &str) -> Result<SocketAddr, String> {
    holospray::net::with_default_port(server, 3883)
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve the VRPN server {server}: {e}"))?
        .next()
        .ok_or_else(|| format!("the VRPN server {server} has no address"))
}

fn run(shared: &Shared, config: &VrpnLinkConfig) {
    let mut filters: Vec<JumpFilter> = config
        .trackers
        .iter()
        .map(|_| JumpFilter::new(config.max_speed, config.max_turn, config.relock_s))
        .collect();
    let mut backoff = crate::worker::Backoff::new(config.max_backoff_s);
    while !shared.stop.load(Ordering::Relaxed) {
        let outcome = resolve(&config.server).and_then(|addr| {
            let s = TcpStream::connect_timeout(&addr, Duration::from_secs(1))
                .map_err(|e| format!("cannot connect to {addr}: {e}"))?;
            Ok((addr, s))
        });
        let (addr, stream) = match outcome {
            Ok(x) => x,
            Err(e) => {
                shared.log(format!("{e}; again in {:.2} s", backoff.next));
                backoff.wait(&shared.stop);
                continue;
            }
        };
        shared.log(format!("connected to {addr}"));
        if let Ok(mut s) = shared.stats.lock() {
            s.connected = true;
            s.connections += 1;
        }
        filters.iter_mut().for_each(JumpFilter::reset);
        let (why, reported) = session(shared, config, stream, &mut filters);
        if let Ok(mut s) = shared.stats.lock() {
            s.connected = false;
        }
        if reported {
            backoff.reset();
        }
        if shared.stop.load(Ordering::Relaxed) {
            break;
        }
        shared.log(format!("connection to {addr} ended: {why}; again in {:.2} s", backoff.next));
        backoff.wait(&shared.stop);
    }
}

/// One connection, until it ends: why, and whether it delivered any report.
fn session(
    shared: &Shared,
    config: &VrpnLinkConfig,
    mut stream: TcpStream,
    filters: &mut [JumpFilter],
) -> (String, bool) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(20)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
    if let Err(e) = stream.write_all(vrpn::COOKIE) {
        return (format!("cannot send the cookie: {e}"), false);
    }
    let (mut decoder, mut names) = (Decoder::new(), Names::new());
    let mut buf = vec![0u8; 65536];
    let mut reported = false;
    let mut last_byte = Instant::now();
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            return ("stopped".into(), reported);
        }
        match stream.read(&mut buf) {
            Ok(0) => return ("closed by the server".into(), reported),
            Ok(n) => {
                last_byte = Instant::now();
                decoder.push(&buf[..n]);
                if let Ok(mut s) = shared.stats.lock() {
                    s.bytes += n as u64;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                // A server that says nothing for long is gone (a tracker reports at tens of Hz
                // or more; the descriptions come at once).
                if last_byte.elapsed() > Duration::from_secs(5) {
                    return ("nothing from the server for 5 s".into(), reported);
                }
                continue;
            }
            Err(e) => return (format!("read failed: {e}"), reported),
        }
        let arrived = Instant::now();
        let mut out = Vec::new();
        loop {
            let m = match decoder.next_message() {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(e) => return (e.to_string(), reported),
            };
            let Event::Report { device, t, report } = names.handle(&m) else { continue };
            let index = config
                .trackers
                .iter()
                .position(|s| s.device == device && s.sensor == report.sensor);
            let Some(index) = index else {
                if let Ok(mut s) = shared.stats.lock() {
                    s.other_reports += 1;
                }
                continue;
            };
            let Some(pose) =
                vrpn::to_world(config.up, report.p, report.q, &config.trackers[index].offset)
            else {
                if let Ok(mut s) = shared.stats.lock() {
                    s.dropped_invalid += 1;
                }
                continue;
            };
            if !filters[index].keep(t, &pose) {
                if let Ok(mut s) = shared.stats.lock() {
                    s.dropped_jumps += 1;
                }
                continue;
            }
            out.push(Report { index, t_source: t, pose, arrived });
        }
        if !out.is_empty() {
            reported = true;
            if let Ok(mut s) = shared.stats.lock() {
                s.reports_kept += out.len() as u64;
            }
            if let Ok(mut r) = shared.reports.lock() {
                // Bounded: if nobody takes them (a stalled frame loop), the oldest go.
                if r.len() > 100_000 {
                    r.drain(..50_000);
                }
                r.extend(out);
            }
        }
    }
}
