//! The robot's serial link, host side: a thread that owns the port, writes the command the
//! frame loop left for it, and reads the device's state frames (plain Rust, no Bevy types).
//!
//! The frame loop leaves one command per step in a slot; the thread writes it once and takes
//! it out. It never repeats a command by itself: if the frame loop stalls or holospray dies,
//! commands stop, and the device's heartbeat shuts the valve ([`crate::robot::HEARTBEAT_S`]).

use crate::robot::{Command, Frame, Reader, State};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counts and state of the link.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RobotStats {
    pub connected: bool,
    pub opens: u32,
    pub commands_sent: u64,
    pub states_in: u64,
    /// Frames the reader refused (bad CRC, length, version, kind), bytes it skipped.
    pub rejected: u64,
    pub skipped_bytes: u64,
    /// Times the device said its heartbeat shut the valve.
    pub heartbeat_trips: u64,
    pub log: Vec<(f64, String)>,
}

struct Shared {
    stop: AtomicBool,
    pending: Mutex<Option<Command>>,
    latest: Mutex<Option<(State, Instant)>>,
    stats: Mutex<RobotStats>,
    started: Instant,
}

impl Shared {
    fn log(&self, text: String) {
        if let Ok(mut s) = self.stats.lock() {
            crate::worker::push_log(&mut s.log, self.started, text);
        }
    }
}

/// The running link (its thread stops, and the port closes, when this is dropped).
pub struct RobotLink {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub port: String,
}

impl RobotLink {
    /// Opens `port` at `baud` in the background (and again, with back-off, when it fails).
    pub fn start(port: &str, baud: u32) -> Self {
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            pending: Mutex::new(None),
            latest: Mutex::new(None),
            stats: Mutex::new(RobotStats::default()),
            started: Instant::now(),
        });
        let (s, p) = (shared.clone(), port.to_string());
        let thread = std::thread::Builder::new()
            .name("robot-link".into())
            .spawn(move || run(&s, &p, baud))
            .ok();
        Self { shared, thread, port: port.to_string() }
    }

    /// The command for this step (replaces one not yet written).
    pub fn send(&self, c: Command) {
        if let Ok(mut p) = self.shared.pending.lock() {
            *p = Some(c);
        }
    }

    /// The device's last state and when it came.
    pub fn latest(&self) -> Option<(State, Instant)> {
        self.shared.latest.lock().ok().and_then(|l| *l)
    }

    pub fn stats(&self) -> RobotStats {
        self.shared.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

impl Drop for RobotLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(shared: &Shared, port: &str, baud: u32) {
    let mut backoff = crate::worker::Backoff::new(4.0);
    while !shared.stop.load(Ordering::Relaxed) {
        let opened = serialport::new(port, baud)
            .timeout(Duration::from_millis(1))
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .open();
        let mut p = match opened {
            Ok(p) => p,
            Err(e) => {
                shared.log(format!("cannot open {port}: {e}; again in {:.2} s", backoff.next));
                backoff.wait(&shared.stop);
                continue;
            }
        };
        backoff.reset();
        shared.log(format!("opened {port} at {baud} baud"));
        if let Ok(mut s) = shared.stats.lock() {
            s.connected = true;
            s.opens += 1;
        }
        let why = session(shared, &mut *p);
        if let Ok(mut s) = shared.stats.lock() {
            s.connected = false;
        }
        if let Ok(mut l) = shared.latest.lock() {
            *l = None;
        }
        if shared.stop.load(Ordering::Relaxed) {
            break;
        }
        shared.log(format!("{port}: {why}; opening it again"));
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn session(shared: &Shared, port: &mut dyn serialport::SerialPort) -> String {
    let mut reader = Reader::new();
    let mut seq: u8 = 0;
    let mut buf = [0u8; 256];
    let mut last_state = Instant::now();
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            // Shut the valve on the way out (the heartbeat would anyway).
            let _ = port.write_all(&Command { valve: false, gantry_m: 0.0 }.encode(seq));
            return "stopped".into();
        }
        let command = shared.pending.lock().ok().and_then(|mut p| p.take());
        if let Some(c) = command {
            seq = seq.wrapping_add(1);
            if let Err(e) = port.write_all(&c.encode(seq)) {
                return format!("write failed: {e}");
            }
            if let Ok(mut s) = shared.stats.lock() {
                s.commands_sent += 1;
            }
        }
        match port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => reader.push(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => return format!("read failed: {e}"),
        }
        let mut got = None;
        while let Some(f) = reader.next_frame() {
            if let Frame::State { state, .. } = f {
                got = Some(state);
                if let Ok(mut s) = shared.stats.lock() {
                    s.states_in += 1;
                    s.heartbeat_trips += state.heartbeat_tripped as u64;
                }
            }
        }
        if let Ok(mut s) = shared.stats.lock() {
            s.rejected = reader.rejected;
            s.skipped_bytes = reader.skipped;
        }
        if let Some(state) = got {
            last_state = Instant::now();
            if let Ok(mut l) = shared.latest.lock() {
                *l = Some((state, last_state));
            }
        } else if last_state.elapsed() > Duration::from_secs(2) {
            // A device reports at 100 Hz: silent for 2 s, it is not there (unplugged, the
            // emulator gone); open the port again.
            return "no state from the device for 2 s".into();
        }
    }
}
