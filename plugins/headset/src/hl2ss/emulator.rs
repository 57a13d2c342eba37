//! An emulated HoloLens 2 running hl2ss and its Unity app's Remote Unity Scene, written from
//! their sources (upstream commit 9a70fad), not from holospray's client (the tests' headset, and
//! the `holospray-hl2ss-emu` program to try the link without one):
//!
//! - the Unity Message Queue server (`hl2ss/hl2ss/ipc_mq.cpp`, `message_queue.cpp`): one client
//!   at a time; each command `u32 id, u32 size, payload` is queued as it arrives; results go back
//!   as Unity pushes them. When the client goes, a marker (`0xFFFFFFFF`) is queued after what is
//!   still queued (which Unity still runs), and no new client is served until Unity has taken
//!   the marker (`MessageQueue_Server_WaitForRestart`); the results not yet sent are dropped
//!   (`MessageQueue_Server_Restart`).
//! - Remote Unity Scene (`hl2ss_unity/Assets/Scripts/RemoteUnityScene.cs`): each emulated 60 Hz
//!   frame runs `while (GetMessage() && m_loop);`, so one command a frame outside a display
//!   list; created objects start hidden; keys are instance ids, negative for objects made at
//!   run time, cast to `u32`; target mode "last created"; every set texture makes a texture
//!   that is never freed (remove and remove all leave it), counted with its decoded size
//!   (RGBA32 with mipmaps); each command's payload checks and results as in the script.
//! - The standalone hl2ss app without the Unity app (`hl2ss/hl2ss/ipl.cpp`,
//!   `HL2SS_Process_MQ`): every command answered `0xFFFFFFFF` (the debug message 0), one a frame.
//! - The remote configuration port (`ipc_rc.cpp`): command 0x00 answers the application
//!   version as four `u16`.
//! - Spatial Input (`stream_si.cpp`, `hl2ss.py`): packets `u64` timestamp, `u32` size, payload of
//!   1936 bytes (1933 before v1.0.25, `valid` a `u8`), at 60 Hz from v1.0.34 and 30 Hz before.
//!
//! One idealisation: the commands that one socket read brings are queued together, where the
//! real server queues each as it finishes reading it, microseconds apart.
//!
//! Time runs `speed` times faster than the wall clock (frames, SI packets), so a long trial
//! can be emulated in less time; the trial is paced to the same factor by the test.
//!
//! What a person would see is reported frame by frame ([`FrameReport`]: what ran, which objects
//! changed and how: each object's text as set text gives it, and whether set local transform
//! placed it, which parents it to the script's object, or set world transform, which unparents
//! it), and as the visible objects now ([`Hl2ssEmu::visible`]).

use std::collections::{BTreeMap, VecDeque};
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct EmuOptions {
    pub version: [u16; 4],
    /// The standalone hl2ss app: no Unity app, no Remote Unity Scene.
    pub standalone: bool,
    /// Emulated seconds per wall second.
    pub speed: f64,
    /// Listen on the standard ports of this address; `None`: on free ports of loopback.
    pub listen: Option<std::net::IpAddr>,
}

impl Default for EmuOptions {
    fn default() -> Self {
        Self { version: [1, 0, 34, 0], standalone: false, speed: 1.0, listen: None }
    }
}

/// A Unity object made by Remote Unity Scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Obj {
    /// 0 sphere … 5 quad; 6: text.
    pub kind: u32,
    /// Its place among the objects created since the last remove all.
    pub serial: u32,
    pub active: bool,
    /// Unity's frame (left-handed).
    pub position: [f32; 3],
    pub rotation: [f32; 4],
    pub scale: [f32; 3],
    pub colour: [f32; 4],
    /// The texture's number (textures are numbered as made).
    pub texture: Option<u64>,
    /// Placed relative to the object Remote Unity Scene runs on (set local transform), not in
    /// the world (set world transform).
    pub local: bool,
    /// A text object's text and font size (set text).
    pub text: Option<(String, f32)>,
}

/// A command Unity ran.
#[derive(Debug, Clone)]
pub struct Ran {
    /// The client connection it came on (1, 2, …).
    pub conn: u32,
    pub id: u32,
    /// The display list it ran in (numbered over the emulator's life), if any.
    pub list: Option<u64>,
    pub result: u32,
}

/// One emulated frame in which anything ran.
#[derive(Debug, Clone)]
pub struct FrameReport {
    pub frame: u64,
    pub wall: Instant,
    pub ran: Vec<Ran>,
    /// The objects changed in this frame: their state at its end (`None`: removed).
    pub changed: Vec<(u32, Option<Obj>)>,
}

enum Item {
    Command { conn: u32, id: u32, data: Vec<u8> },
    Marker,
}

#[derive(Default)]
struct Unity {
    objects: BTreeMap<i32, Obj>,
    m_loop: bool,
    m_mode: bool,
    m_last_key: i32,
    next_id: i32,
    serial: u32,
    textures: u64,
    texture_bytes: u64,
    list: Option<u64>,
    lists: u64,
}

fn f32_at(d: &[u8], i: usize) -> f32 {
    f32::from_le_bytes(d[i..i + 4].try_into().unwrap())
}

fn i32_at(d: &[u8], i: usize) -> i32 {
    i32::from_le_bytes(d[i..i + 4].try_into().unwrap())
}

/// Bytes a `LoadImage` texture takes: RGBA32 and its mipmap chain. A file `LoadImage` cannot
/// read leaves the 2 × 2 texture.
fn texture_bytes(image: &[u8]) -> u64 {
    let (mut w, mut h) = match image::load_from_memory(image) {
        Ok(i) => (i.width() as u64, i.height() as u64),
        Err(_) => (2, 2),
    };
    let mut total = 0;
    loop {
        total += 4 * w * h;
        if w == 1 && h == 1 {
            return total;
        }
        w = (w / 2).max(1);
        h = (h / 2).max(1);
    }
}

impl Unity {
    fn key(&self, data: &[u8]) -> i32 {
        if self.m_mode { self.m_last_key } else { i32_at(data, 0) }
    }

    fn add(&mut self, kind: u32, changed: &mut Vec<i32>) -> u32 {
        // Instance ids of objects made at run time are negative; a primitive's components take
        // ids of their own, so they go down by more than one.
        self.next_id -= 12;
        let key = self.next_id;
        self.objects.insert(
            key,
            Obj {
                kind,
                serial: self.serial,
                active: false,
                position: [0.0; 3],
                rotation: [0.0, 0.0, 0.0, 1.0],
                scale: [1.0; 3],
                colour: [1.0; 4],
                texture: None,
                local: false,
                text: None,
            },
        );
        self.serial += 1;
        self.m_last_key = key;
        changed.push(key);
        key as u32
    }

    /// `ProcessMessage`.
    fn process(&mut self, id: u32, d: &[u8], changed: &mut Vec<i32>) -> u32 {
        let mut with = |this: &mut Self, min: usize, f: &mut dyn FnMut(&mut Obj)| -> u32 {
            if d.len() < min {
                return 0;
            }
            let key = this.key(d);
            match this.objects.get_mut(&key) {
                Some(o) => {
                    f(o);
                    changed.push(key);
                    1
                }
                None => 0,
            }
        };
        match id {
            0 => {
                if d.len() < 4 {
                    return 0;
                }
                let t = u32::from_le_bytes(d[0..4].try_into().unwrap()).min(5);
                let mut c = Vec::new();
                let k = self.add(t, &mut c);
                changed.extend(c);
                k
            }
            1 => with(self, 8, &mut |o| o.active = i32_at(d, 4) != 0),
            2 | 3 => with(self, 44, &mut |o| {
                // MSG_SetWorldTransform unparents the object; MSG_SetLocalTransform parents it
                // to the script's object.
                o.local = id == 3;
                o.position = [f32_at(d, 4), f32_at(d, 8), f32_at(d, 12)];
                o.rotation = [f32_at(d, 16), f32_at(d, 20), f32_at(d, 24), f32_at(d, 28)];
                o.scale = [f32_at(d, 32), f32_at(d, 36), f32_at(d, 40)];
            }),
            4 => with(self, 20, &mut |o| {
                o.colour = [f32_at(d, 4), f32_at(d, 8), f32_at(d, 12), f32_at(d, 16)]
            }),
            5 => {
                if d.len() < 4 || !self.objects.contains_key(&self.key(d)) {
                    return 0;
                }
                let texture = (d.len() > 4).then(|| {
                    self.textures += 1;
                    self.texture_bytes += texture_bytes(&d[4..]);
                    self.textures
                });
                with(self, 4, &mut |o| o.texture = texture)
            }
            6 => {
                let mut c = Vec::new();
                let k = self.add(6, &mut c);
                changed.extend(c);
                k
            }
            7 => {
                if d.len() < 24 {
                    return 0;
                }
                let key = self.key(d);
                let Some(o) = self.objects.get_mut(&key).filter(|o| o.kind == 6) else { return 0 };
                // Encoding.UTF8 replaces bytes that are not UTF-8 (its default fallback), so
                // the try in MSG_SetText never catches.
                let text = String::from_utf8_lossy(&d[24..]).into_owned();
                o.text = Some((text, f32_at(d, 4)));
                o.colour = [f32_at(d, 8), f32_at(d, 12), f32_at(d, 16), f32_at(d, 20)];
                changed.push(key);
                1
            }
            8 => 1,
            16 => {
                if d.len() < 4 {
                    return 0;
                }
                let key = self.key(d);
                if self.objects.remove(&key).is_some() {
                    changed.push(key);
                    1
                } else {
                    0
                }
            }
            17 => {
                changed.extend(self.objects.keys().copied());
                self.objects.clear();
                self.serial = 0;
                1
            }
            18 => {
                self.m_loop = true;
                self.lists += 1;
                self.list = Some(self.lists);
                1
            }
            19 => {
                self.m_loop = false;
                1
            }
            20 => {
                if d.len() < 4 {
                    return 0;
                }
                self.m_mode = u32::from_le_bytes(d[0..4].try_into().unwrap()) != 0;
                1
            }
            u32::MAX => {
                self.m_loop = false;
                self.m_mode = false;
                self.m_last_key = 0;
                u32::MAX
            }
            _ => 0,
        }
    }
}

struct State {
    options: EmuOptions,
    epoch: Instant,
    queue: Mutex<VecDeque<Item>>,
    unity: Mutex<Unity>,
    frames: Mutex<Vec<FrameReport>>,
    /// The current client's socket, for the results.
    client: Mutex<Option<TcpStream>>,
    restarted: (Mutex<bool>, Condvar),
    stop: AtomicBool,
    connections: Mutex<u32>,
}

impl State {
    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64() * self.options.speed
    }

    fn sleep_until(&self, t: f64) {
        let wall = t / self.options.speed;
        let ahead = wall - self.epoch.elapsed().as_secs_f64();
        if ahead > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(ahead));
        }
    }
}

/// The emulated headset; its threads stop when it is dropped.
pub struct Hl2ssEmu {
    pub si: SocketAddr,
    pub umq: SocketAddr,
    pub rc: SocketAddr,
    state: Arc<State>,
}

impl Drop for Hl2ssEmu {
    fn drop(&mut self) {
        self.state.stop.store(true, Ordering::Relaxed);
        if let Ok(mut c) = self.state.client.lock()
            && let Some(s) = c.take()
        {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

impl Hl2ssEmu {
    /// Starts the emulator (its listening sockets bound before it returns).
    pub fn start(options: EmuOptions) -> std::io::Result<Self> {
        let ip = options.listen.unwrap_or(std::net::Ipv4Addr::LOCALHOST.into());
        let port = |p: u16| if options.listen.is_some() { p } else { 0 };
        let listen = |p: u16| TcpListener::bind((ip, port(p)));
        let (si, umq, rc) =
            (listen(super::SI_PORT)?, listen(super::UMQ_PORT)?, listen(super::RC_PORT)?);
        let state = Arc::new(State {
            options,
            epoch: Instant::now(),
            queue: Mutex::default(),
            unity: Mutex::new(Unity { next_id: -1000, ..Default::default() }),
            frames: Mutex::default(),
            client: Mutex::default(),
            restarted: (Mutex::new(false), Condvar::new()),
            stop: AtomicBool::new(false),
            connections: Mutex::new(0),
        });
        let emu = Self {
            si: si.local_addr()?,
            umq: umq.local_addr()?,
            rc: rc.local_addr()?,
            state: state.clone(),
        };
        let s = state.clone();
        std::thread::spawn(move || rc_server(&s, rc));
        let s = state.clone();
        std::thread::spawn(move || si_server(&s, si));
        let s = state.clone();
        std::thread::spawn(move || umq_server(&s, umq));
        std::thread::spawn(move || unity_frames(&state));
        Ok(emu)
    }

    /// The link's configuration for this emulator.
    pub fn config(&self, budget: u64) -> super::link::Hl2ssConfig {
        super::link::Hl2ssConfig {
            host: "the emulated HoloLens".into(),
            si: self.si,
            umq: self.umq,
            rc: self.rc,
            texture_budget_bytes: budget,
        }
    }

    /// The frames since the last call.
    pub fn frames(&self) -> Vec<FrameReport> {
        std::mem::take(&mut *self.state.frames.lock().unwrap())
    }

    /// The objects a person would see now, by key.
    pub fn visible(&self) -> BTreeMap<u32, Obj> {
        let u = self.state.unity.lock().unwrap();
        u.objects.iter().filter(|(_, o)| o.active).map(|(k, o)| (*k as u32, o.clone())).collect()
    }

    /// Every object, shown or not.
    pub fn objects(&self) -> usize {
        self.state.unity.lock().unwrap().objects.len()
    }

    /// Textures made (never freed) and their bytes.
    pub fn textures(&self) -> (u64, u64) {
        let u = self.state.unity.lock().unwrap();
        (u.textures, u.texture_bytes)
    }

    /// Clients served on the queue so far.
    pub fn connections(&self) -> u32 {
        *self.state.connections.lock().unwrap()
    }

    /// What a person would see now, and the counts, as JSON (the program's status lines).
    pub fn status(&self) -> serde_json::Value {
        let names = ["sphere", "capsule", "cylinder", "cube", "plane", "quad", "text"];
        let mut visible = BTreeMap::new();
        for o in self.visible().values() {
            *visible.entry(names[o.kind.min(6) as usize]).or_insert(0u32) += 1;
        }
        let (textures, texture_bytes) = self.textures();
        serde_json::json!({
            "connections": self.connections(),
            "objects": self.objects(),
            "visible": visible,
            "textures": textures,
            "texture_bytes": texture_bytes,
        })
    }

    /// Drops the current queue client, as a Wi-Fi drop-out would.
    pub fn drop_client(&self) {
        if let Some(s) = self.state.client.lock().unwrap().take() {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

fn rc_server(state: &Arc<State>, listener: TcpListener) {
    for stream in listener.incoming() {
        if state.stop.load(Ordering::Relaxed) {
            return;
        }
        let Ok(mut s) = stream else { continue };
        let version = state.options.version;
        std::thread::spawn(move || {
            let mut cmd = [0u8; 1];
            while let Ok(1) = s.read(&mut cmd) {
                if cmd[0] != 0x00 {
                    return;
                }
                let mut v = Vec::new();
                for x in version {
                    v.extend_from_slice(&x.to_le_bytes());
                }
                if s.write_all(&v).is_err() {
                    return;
                }
            }
        });
    }
}

/// The emulated wearer's head: standing 1.5 m in front of the origin, swaying.
pub fn head_at(t: f64) -> ([f32; 3], [f32; 3], [f32; 3]) {
    let sway = (0.05 * (t * 0.7).sin()) as f32;
    ([sway, 1.6, 1.5], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0])
}

fn si_server(state: &Arc<State>, listener: TcpListener) {
    let v = state.options.version;
    let rate = if v >= [1, 0, 34, 0] { 60.0 } else { 30.0 };
    let old = v < [1, 0, 25, 0];
    for stream in listener.incoming() {
        if state.stop.load(Ordering::Relaxed) {
            return;
        }
        let Ok(mut s) = stream else { continue };
        let state = state.clone();
        std::thread::spawn(move || {
            let mut k = (state.now() * rate).ceil() as u64;
            while !state.stop.load(Ordering::Relaxed) {
                let t = k as f64 / rate;
                state.sleep_until(t);
                let (p, f, u) = head_at(t);
                let mut payload = Vec::new();
                if old {
                    payload.push(1u8);
                } else {
                    payload.extend_from_slice(&1u32.to_le_bytes());
                }
                for x in p.iter().chain(&f).chain(&u) {
                    payload.extend_from_slice(&x.to_le_bytes());
                }
                payload.resize(if old { 1933 } else { 1936 }, 0);
                let mut pkt = Vec::new();
                pkt.extend_from_slice(&((t * 1e7) as u64 + 1_000_000_000).to_le_bytes());
                pkt.extend_from_slice(&(payload.len() as u32).to_le_bytes());
                pkt.extend_from_slice(&payload);
                if s.write_all(&pkt).is_err() {
                    return;
                }
                k += 1;
            }
        });
    }
}

fn umq_server(state: &Arc<State>, listener: TcpListener) {
    let mut conn = 0;
    for stream in listener.incoming() {
        if state.stop.load(Ordering::Relaxed) {
            return;
        }
        let Ok(mut s) = stream else { continue };
        conn += 1;
        *state.connections.lock().unwrap() = conn;
        let _ = s.set_nodelay(true);
        *state.client.lock().unwrap() = s.try_clone().ok();
        let mut buf = Vec::new();
        let mut chunk = vec![0u8; 1 << 20];
        loop {
            let n = match s.read(&mut chunk) {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            buf.extend_from_slice(&chunk[..n]);
            let mut items = Vec::new();
            let mut at = 0;
            while buf.len() - at >= 8 {
                let id = u32::from_le_bytes(buf[at..at + 4].try_into().unwrap());
                let size = u32::from_le_bytes(buf[at + 4..at + 8].try_into().unwrap()) as usize;
                if buf.len() - at - 8 < size {
                    break;
                }
                items.push(Item::Command { conn, id, data: buf[at + 8..at + 8 + size].to_vec() });
                at += 8 + size;
            }
            buf.drain(..at);
            state.queue.lock().unwrap().extend(items);
        }
        // The client is gone: the marker, then no one is served until Unity has taken it.
        *state.client.lock().unwrap() = None;
        let (lock, cv) = &state.restarted;
        *lock.lock().unwrap() = false;
        state.queue.lock().unwrap().push_back(Item::Marker);
        let mut done = lock.lock().unwrap();
        while !*done && !state.stop.load(Ordering::Relaxed) {
            done = cv.wait_timeout(done, Duration::from_millis(50)).unwrap().0;
        }
    }
}

fn unity_frames(state: &Arc<State>) {
    let mut frame = 0u64;
    while !state.stop.load(Ordering::Relaxed) {
        frame += 1;
        state.sleep_until(frame as f64 / 60.0);
        let mut ran = Vec::new();
        let mut changed = Vec::new();
        let mut unity = state.unity.lock().unwrap();
        loop {
            let Some(item) = state.queue.lock().unwrap().pop_front() else { break };
            match item {
                Item::Command { conn, id, data } => {
                    let result = if state.options.standalone {
                        if id == 0xFFFF_FFFE { 0 } else { u32::MAX }
                    } else {
                        unity.process(id, &data, &mut changed)
                    };
                    ran.push(Ran { conn, id, list: unity.list, result });
                    if id == 19 {
                        unity.list = None;
                    }
                    if let Some(c) = state.client.lock().unwrap().as_mut() {
                        let _ = c.write_all(&result.to_le_bytes());
                    }
                }
                Item::Marker => {
                    if !state.options.standalone {
                        unity.process(u32::MAX, &[], &mut changed);
                    }
                    unity.list = None;
                    let (lock, cv) = &state.restarted;
                    *lock.lock().unwrap() = true;
                    cv.notify_all();
                    break;
                }
            }
            if state.options.standalone || !unity.m_loop {
                break;
            }
        }
        if !ran.is_empty() || !changed.is_empty() {
            changed.sort_unstable();
            changed.dedup();
            let changed =
                changed.iter().map(|k| (*k as u32, unity.objects.get(k).cloned())).collect();
            let report = FrameReport { frame, wall: Instant::now(), ran, changed };
            state.frames.lock().unwrap().push(report);
        }
    }
}
