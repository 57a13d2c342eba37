//! A scripted lab for the live tests, on generators of the tests' own (not holospray's
//! simulator): a person's head walking and looking about, its headset's WebXR client on the
//! headset's own clock, and the robot's firmware on a pty.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub type Iso = Isometry3<f64>;

/// The truth: the headset's world frame in the mocap frame (`T_ho`), and its optical centre in
/// the marker's frame (`T_ro`).
pub fn truth() -> (Iso, Iso) {
    let t_ho = Iso::from_parts(
        Translation3::new(0.4, 0.1, -0.3),
        UnitQuaternion::from_euler_angles(0.05, 0.7, -0.03),
    );
    let t_ro = Iso::from_parts(
        Translation3::new(0.0, -0.05, 0.08),
        UnitQuaternion::from_euler_angles(0.1, 0.0, 0.02),
    );
    (t_ho, t_ro)
}

/// The head (its optical centre, mocap frame, Y up) at `t`: turning about three axes at three
/// rates while stepping about, as a person walking and looking around.
pub fn head(t: f64) -> Iso {
    let p = Vector3::new(
        0.5 + 0.3 * (1.1 * t).sin(),
        1.6 + 0.05 * (1.7 * t).sin(),
        0.8 + 0.25 * (0.9 * t).sin(),
    );
    let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.6 * (1.5 * t).sin())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.35 * (2.1 * t + 0.4).sin())
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.25 * (2.6 * t + 1.0).sin());
    Iso::from_parts(Translation3::from(p), r)
}

/// A Y-up pose as a Z-up motion capture reports it.
pub fn z_up(x: &Iso) -> ([f64; 3], [f64; 4]) {
    let (p, q) = (x.translation.vector, x.rotation.quaternion().coords);
    ([p.x, -p.z, p.y], [q.x, -q.z, q.y, q.w])
}

/// The headset's browser on the link at `addr` (`host:port`) with `token`: its poses in its
/// own frame (`P_h = T_ho⁻¹ · head`) on its own clock (`5000 + t`, `t` from `t0`), 60 Hz; the
/// last `poses` message it was sent kept in `last_poses`. Ends when `stop` is set.
pub fn webxr_headset(
    addr: String,
    token: &'static str,
    t0: Instant,
    stop: Arc<AtomicBool>,
    last_poses: Arc<Mutex<Option<serde_json::Value>>>,
) -> std::thread::JoinHandle<()> {
    let (t_ho, _) = truth();
    std::thread::spawn(move || {
        let (mut ws, _) = tungstenite::connect(format!("ws://{addr}/link")).unwrap();
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_millis(2))).unwrap();
        }
        let hello = serde_json::json!({"type": "hello", "version": 1, "token": token});
        ws.send(tungstenite::Message::text(hello.to_string())).unwrap();
        let mut k = 0u64;
        while !stop.load(Ordering::Relaxed) {
            let t = k as f64 / 60.0;
            if t0.elapsed().as_secs_f64() >= t {
                let p_h = t_ho.inverse() * head(t);
                let (p, q) = (p_h.translation.vector, p_h.rotation.quaternion().coords);
                let msg = serde_json::json!({"type": "pose", "t": 5000.0 + t,
                    "p": [p.x, p.y, p.z], "q": [q.x, q.y, q.z, q.w]});
                if ws.send(tungstenite::Message::text(msg.to_string())).is_err() {
                    return;
                }
                k += 1;
            }
            match ws.read() {
                Ok(tungstenite::Message::Text(m)) => {
                    let v: serde_json::Value = serde_json::from_str(&m).unwrap();
                    if v["type"] == "poses" {
                        *last_poses.lock().unwrap() = Some(v);
                    }
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => return,
            }
        }
    })
}

/// Steps `app` at about real time for `seconds`, or until `done`.
pub fn real_time(
    app: &mut bevy::app::App,
    seconds: f64,
    mut done: impl FnMut(&bevy::app::App) -> bool,
) {
    let dt = app.world().resource::<holospray::components::TrialClock>().dt;
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed().as_secs_f64() < seconds && !done(app) {
        if steps as f64 * dt <= start.elapsed().as_secs_f64() {
            app.update();
            steps += 1;
        } else {
            std::thread::sleep(Duration::from_micros(300));
        }
    }
}

/// The firmware on a pty in this process (what `holospray-robot-emu` runs).
pub struct Emulator {
    pub input: std::sync::mpsc::Sender<String>,
    pub events: Arc<Mutex<Vec<serde_json::Value>>>,
    stop: Arc<AtomicBool>,
    pub port: String,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Emulator {
    pub fn start() -> Self {
        let pty = holospray_lab::emulator::open_pty().unwrap();
        let port = pty.name.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let events = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (e, s) = (events.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            holospray_lab::emulator::serve(&pty, 0.025, 0.1, &rx, &s, &mut |v| {
                e.lock().unwrap().push(v)
            });
        });
        Self { input: tx, events, stop, port, thread: Some(thread) }
    }

    pub fn events(&self, kind: &str) -> Vec<serde_json::Value> {
        self.events.lock().unwrap().iter().filter(|v| v["event"] == kind).cloned().collect()
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
