//! The hl2ss transport: holospray is the client of the headset's Spatial Input stream (head
//! poses in), of its remote configuration port (the version, at each connection) and of its
//! Unity Message Queue (Remote Unity Scene commands out). Spatial Input and the scene each run
//! on a thread of their own and reconnect with back-off; the frame loop only hands the newest
//! scene to a slot and takes the head poses, the log and the counts.
//!
//! The scene thread, at each connection to the queue:
//!
//! 1. asks the version on [`RC_PORT`] and refuses one before [`MIN_VERSION`] (the link stops,
//!    with a message that says to update hl2ss);
//! 2. builds the scene in one display list: remove all (the ghosts of an earlier connection),
//!    then, in target mode "last created", each object created, set active, placed and
//!    coloured: the body (a capsule inside the mannequin), the robot (a cube), the nozzle (a
//!    cylinder), the atlas quad, the placement check's target (a cube, active while a target
//!    is shown) and one quad per surface patch ([`super::patches`]);
//! 3. then for each scene it takes from the slot, one display list: the robot and the nozzle
//!    placed, the target placed where it changed (hidden when none is shown), the patches whose colour moved by [`COLOUR_STEP`] or more recoloured, and the
//!    mannequin's objects placed again when the mannequin moved by [`MOVE_M`] or more;
//! 4. the atlas picture (a PNG, when the frame loop sends one) in a display list of its own,
//!    while the textures sent over the link's life stay within the budget
//!    ([`Hl2ssConfig::texture_budget_bytes`]; [`super::texture_cost`] each, never freed); past it
//!    the atlas quad is hidden, since a frozen picture would mislead, and the patches go on.
//!
//! Every result is read and checked: a 0 is counted as a failure of that command (a transform
//! that failed means the objects are gone, and the scene is built again); `0xFFFFFFFF` means
//! Remote Unity Scene is not running (the standalone hl2ss app): the scene thread ends with a
//! message saying so, and head poses go on coming in.

use super::patches::{PatchLayout, compose, facing, rotate};
use super::*;
use holospray::domain::colour::Srgb8;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

mod scene;

use scene::{Scene, run_scene};

/// A patch is recoloured when a channel of its colour moved by this much (of 255) from what the
/// headset shows.
pub const COLOUR_STEP: u8 = 3;
/// The mannequin's objects are placed again when a point of the mannequin moved this far,
/// metres (the frame loop smooths the mannequin's pose first).
pub const MOVE_M: f32 = 0.003;
/// The default budget of textures sent to the headset over the link's life, bytes.
pub const DEFAULT_TEXTURE_BUDGET: u64 = 64 << 20;

/// Where the headset is.
#[derive(Debug, Clone)]
pub struct Hl2ssConfig {
    /// The headset's name or address, for messages.
    pub host: String,
    pub si: SocketAddr,
    pub umq: SocketAddr,
    pub rc: SocketAddr,
    /// Textures (as [`super::texture_cost`] counts them) the link may leave on the headset.
    pub texture_budget_bytes: u64,
}

impl Hl2ssConfig {
    /// The standard ports of `host` (resolved), the default budget.
    pub fn standard(host: &str) -> Result<Self, String> {
        let resolve = |port: u16| {
            std::net::ToSocketAddrs::to_socket_addrs(&(host, port))
                .ok()
                .and_then(|mut a| a.next())
                .ok_or_else(|| format!("cannot resolve the HoloLens address `{host}`"))
        };
        Ok(Self {
            host: host.to_string(),
            si: resolve(SI_PORT)?,
            umq: resolve(UMQ_PORT)?,
            rc: resolve(RC_PORT)?,
            texture_budget_bytes: DEFAULT_TEXTURE_BUDGET,
        })
    }
}

/// A pose: position and rotation (x, y, z, w), right-handed, y up.
pub type Pose = ([f32; 3], [f32; 4]);

/// What the headset should show now, in the headset's right-handed frame.
#[derive(Debug, Clone, Default)]
pub struct SceneUpdate {
    pub mannequin: Option<Pose>,
    pub robot: Option<Pose>,
    pub nozzle: Option<Pose>,
    /// The placement check's target hologram: its pose and the box's edge lengths (metres),
    /// while a target is shown.
    pub target: Option<(Pose, [f32; 3])>,
    /// The surface patches (the same `Arc` for a trial; another layout builds the scene anew).
    pub layout: Option<Arc<PatchLayout>>,
    /// Each patch's colour now, and the trial time of the doses they show.
    pub colours: Option<(f64, Arc<Vec<Srgb8>>)>,
    /// The atlas as a PNG, for the atlas quad.
    pub atlas_png: Option<Vec<u8>>,
    /// The status line (`view.status`), shown as text fixed in view.
    pub status: Option<String>,
    /// The spray's footprint (`view.aim_ring`): a disc at the aim point facing the nozzle (its
    /// pose, the disc's axis its local +y) and its diameter, metres.
    pub aim: Option<(Pose, f32)>,
}

/// A head pose from SI: the device's seconds, the pose (right-handed, y up), and when it was
/// read off the connection.
pub type HeadSample = (f64, [f32; 3], [f32; 4], std::time::Instant);

/// What the link did, for `headset_link.json` and the mirror.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Hl2ssStats {
    /// The headset's hl2ss version, once asked.
    pub version: Option<String>,
    /// Why the link stopped for good (a version too old, no Remote Unity Scene).
    pub stopped: Option<String>,
    /// Remote Unity Scene did not answer (every command came back `0xFFFFFFFF`).
    pub standalone: bool,
    pub si_connections: u32,
    pub umq_connections: u32,
    pub head_poses: u64,
    /// The scene was built (once per connection, and again after failed transforms).
    pub scenes_built: u32,
    pub display_lists: u64,
    pub commands: u64,
    /// Results that were 0, by command.
    pub failed: BTreeMap<String, u64>,
    /// Objects on the headset now, of which patches.
    pub objects: usize,
    pub patches: usize,
    /// Scenes replaced in the slot by a newer one before the thread took them.
    pub scenes_superseded: u64,
    pub colour_changes: u64,
    pub textures_sent: u64,
    /// What the textures sent over the link's life hold on the headset (never freed), bytes.
    pub texture_bytes: u64,
    pub texture_budget_bytes: u64,
    /// The atlas quad was hidden because a further texture would pass the budget.
    pub atlas_over_budget: bool,
    /// The trial time of the doses the headset's patches show, once confirmed by its results.
    pub picture_t: Option<f64>,
}

impl Hl2ssStats {
    /// All failed results.
    #[must_use]
    pub fn failures(&self) -> u64 {
        self.failed.values().sum()
    }
}

#[derive(Default)]
struct Shared {
    heads: Mutex<Vec<HeadSample>>,
    log: Mutex<Vec<String>>,
    stats: Mutex<Hl2ssStats>,
    slot: Mutex<Option<SceneUpdate>>,
    wake: Condvar,
    stop: AtomicBool,
    /// The scene thread has ended for good (not running, refused).
    scene_done: AtomicBool,
}

/// The running link (its threads stop when dropped).
pub struct Hl2ssLink {
    shared: Arc<Shared>,
    /// The device's clock on the process's wall clock, by its head poses' arrivals: kept by
    /// the link, so that every trial on it maps the clock the same way.
    clock: std::sync::Mutex<holospray::domain::clock_sync::ClockSync>,
}

impl Hl2ssLink {
    pub fn start(config: Hl2ssConfig) -> Self {
        let shared = Arc::new(Shared::default());
        if let Ok(mut s) = shared.stats.lock() {
            s.texture_budget_bytes = config.texture_budget_bytes;
        }
        let s = shared.clone();
        let si = config.si;
        let _ = std::thread::Builder::new()
            .name("hl2ss-si".into())
            .spawn(move || reconnecting(&s, "Spatial Input", si, si_loop));
        let s = shared.clone();
        let _ = std::thread::Builder::new()
            .name("hl2ss-rus".into())
            .spawn(move || scene_thread(&s, &config));
        let clock = std::sync::Mutex::new(holospray::domain::clock_sync::ClockSync::new(
            crate::HEADSET_CLOCK_WINDOW_S,
        ));
        Self { shared, clock }
    }

    /// The offset that takes the device's clock onto the process's wall clock, after
    /// observing `heads` (their times and arrivals).
    pub fn map_clock(&self, heads: &[HeadSample]) -> f64 {
        match self.clock.lock() {
            Ok(mut c) => c.observe_batch(heads.iter().map(|h| (h.0, h.3))),
            Err(_) => 0.0,
        }
    }

    /// Head samples since the last call.
    pub fn heads(&self) -> Vec<HeadSample> {
        self.shared.heads.lock().map(|mut h| std::mem::take(&mut *h)).unwrap_or_default()
    }

    /// What happened (connections, refusals), since the last call.
    pub fn log(&self) -> Vec<String> {
        self.shared.log.lock().map(|mut l| std::mem::take(&mut *l)).unwrap_or_default()
    }

    /// The counts so far.
    pub fn stats(&self) -> Hl2ssStats {
        self.shared.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// The scene thread has ended for good (see [`Hl2ssStats::stopped`]).
    pub fn scene_stopped(&self) -> bool {
        self.shared.scene_done.load(Ordering::Relaxed)
    }

    /// Hands the scene to the scene thread; never blocks. A scene not yet taken is replaced
    /// (keeping its atlas picture when the new one has none).
    pub fn update(&self, mut scene: SceneUpdate) {
        if let Ok(mut slot) = self.shared.slot.lock() {
            if let Some(old) = slot.take() {
                if scene.atlas_png.is_none() {
                    scene.atlas_png = old.atlas_png;
                }
                if scene.colours.is_none() {
                    scene.colours = old.colours;
                }
                if scene.layout.is_none() {
                    scene.layout = old.layout;
                }
                stat(&self.shared, |s| s.scenes_superseded += 1);
            }
            *slot = Some(scene);
            self.shared.wake.notify_one();
        }
    }
}

impl std::fmt::Debug for Hl2ssLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Hl2ssLink")
    }
}

impl Drop for Hl2ssLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.wake.notify_all();
    }
}

fn note(shared: &Shared, s: String) {
    if let Ok(mut l) = shared.log.lock() {
        if l.len() > 1000 {
            l.remove(0);
        }
        l.push(s);
    }
}

fn stat(shared: &Shared, f: impl FnOnce(&mut Hl2ssStats)) {
    if let Ok(mut s) = shared.stats.lock() {
        f(&mut s);
    }
}

fn sleep_unless_stopped(shared: &Shared, wait: Duration) {
    let mut slept = Duration::ZERO;
    while slept < wait && !shared.stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
        slept += Duration::from_millis(20);
    }
}

/// Why a connection ended.
enum End {
    /// Try again after the back-off.
    Retry(String),
    /// Stop for good (the message says why and what to do).
    Stop(String),
}

impl From<String> for End {
    fn from(s: String) -> Self {
        End::Retry(s)
    }
}

fn connect(addr: SocketAddr) -> std::io::Result<TcpStream> {
    let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    Ok(stream)
}

/// Connects, runs `body` until it fails, and connects again after a back-off (0.25 s doubling
/// to 4 s), until the link is dropped or `body` says stop.
fn reconnecting(
    shared: &Shared,
    what: &str,
    addr: SocketAddr,
    body: impl Fn(&mut TcpStream, &Shared) -> Result<(), End>,
) {
    let mut wait = Duration::from_millis(250);
    while !shared.stop.load(Ordering::Relaxed) {
        match connect(addr) {
            Ok(mut stream) => {
                note(shared, format!("hl2ss {what}: connected to {addr}"));
                wait = Duration::from_millis(250);
                match body(&mut stream, shared) {
                    Ok(()) => {}
                    Err(End::Retry(e)) => note(shared, format!("hl2ss {what}: {e}; reconnecting")),
                    Err(End::Stop(e)) => {
                        note(shared, format!("hl2ss {what}: {e}"));
                        return;
                    }
                }
            }
            Err(e) => note(shared, format!("hl2ss {what}: cannot connect to {addr}: {e}")),
        }
        sleep_unless_stopped(shared, wait);
        wait = (wait * 2).min(Duration::from_secs(4));
    }
}

fn timed_out(e: &std::io::Error) -> bool {
    matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut)
}

fn si_loop(stream: &mut TcpStream, shared: &Shared) -> Result<(), End> {
    stat(shared, |s| s.si_connections += 1);
    let mut buf = Vec::new();
    let mut chunk = [0u8; 8192];
    while !shared.stop.load(Ordering::Relaxed) {
        match stream.read(&mut chunk) {
            Ok(0) => return Err("the headset closed the stream".to_string().into()),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if timed_out(&e) => continue,
            Err(e) => return Err(e.to_string().into()),
        }
        // Every whole packet; a bad one ends this connection (the stream is out of step).
        while let Some((frame, used)) = parse_si(&buf).map_err(|e| e.to_string())? {
            buf.drain(..used);
            if let Some(h) = frame.head
                && let Ok(mut heads) = shared.heads.lock()
            {
                if heads.len() > 10_000 {
                    heads.remove(0);
                }
                heads.push((frame.seconds(), h.position, h.rotation(), std::time::Instant::now()));
                drop(heads);
                stat(shared, |s| s.head_poses += 1);
            }
        }
    }
    Ok(())
}

/// Reads exactly `buf.len()` bytes before `deadline`.
fn read_exact_by(
    stream: &mut TcpStream,
    buf: &mut [u8],
    deadline: std::time::Instant,
) -> Result<(), String> {
    let mut got = 0;
    while got < buf.len() {
        match stream.read(&mut buf[got..]) {
            Ok(0) => return Err("the headset closed the connection".into()),
            Ok(n) => got += n,
            Err(e) if timed_out(&e) && std::time::Instant::now() < deadline => {}
            Err(e) => return Err(format!("no answer from the headset: {e}")),
        }
    }
    Ok(())
}

/// Asks the headset's hl2ss version on the remote configuration port.
fn ask_version(addr: SocketAddr) -> Result<[u16; 4], String> {
    let mut s = connect(addr).map_err(|e| format!("cannot connect to {addr}: {e}"))?;
    s.write_all(&[RC_GET_APPLICATION_VERSION]).map_err(|e| e.to_string())?;
    let mut answer = [0u8; 8];
    read_exact_by(&mut s, &mut answer, std::time::Instant::now() + Duration::from_secs(3))?;
    Ok(parse_version(answer))
}

fn scene_thread(shared: &Shared, config: &Hl2ssConfig) {
    let not_running = format!(
        "the hl2ss Unity app's Remote Unity Scene is not running on {} (every command came back \
         0xFFFFFFFF: the standalone hl2ss app answers so); nothing is shown on the headset, head \
         poses still come in. Start the Unity app that has Remote Unity Scene, then restart the \
         link",
        config.host
    );
    let body = |stream: &mut TcpStream, shared: &Shared| -> Result<(), End> {
        let version =
            ask_version(config.rc).map_err(|e| End::Retry(format!("the version: {e}")))?;
        if version < MIN_VERSION {
            let msg = format!(
                "hl2ss {} on {} is older than {}, the oldest whose layouts this build speaks: \
                 install a newer hl2ss on the headset",
                version_text(version),
                config.host,
                version_text(MIN_VERSION)
            );
            stat(shared, |s| s.stopped = Some(msg.clone()));
            shared.stop.store(true, Ordering::Relaxed);
            return Err(End::Stop(msg));
        }
        let first = shared.stats.lock().map(|s| s.version.is_none()).unwrap_or(false);
        stat(shared, |s| {
            s.version = Some(version_text(version));
            s.umq_connections += 1;
        });
        if first {
            note(shared, format!("hl2ss: the headset runs hl2ss {}", version_text(version)));
        }
        let mut scene = Scene::default();
        match run_scene(stream, shared, config, &mut scene) {
            Err(Fail::NotRunning) => {
                stat(shared, |s| {
                    s.standalone = true;
                    s.stopped = Some(not_running.clone());
                    s.objects = 0;
                    s.patches = 0;
                });
                Err(End::Stop(not_running.clone()))
            }
            Err(Fail::Io(e)) => Err(End::Retry(e)),
            Ok(()) => Ok(()),
        }
    };
    reconnecting(shared, "Unity Message Queue", config.umq, body);
    shared.scene_done.store(true, Ordering::Relaxed);
}

enum Fail {
    NotRunning,
    Io(String),
}

impl From<String> for Fail {
    fn from(s: String) -> Self {
        Fail::Io(s)
    }
}
