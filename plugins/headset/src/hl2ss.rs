//! hl2ss wire layouts (the HoloLens 2 streaming server; `../shared/protocols/hl2ss.md`
//! summarises them from its repository, which is the reference: the Python client
//! `viewer/hl2ss.py`, `viewer/hl2ss_rus.py`). Plain Rust, no Bevy types, no sockets: the
//! layouts only, pinned by unit tests against bytes packed as the reference packs them
//! (Python `struct`, little-endian).
//!
//! Targeted layout: the Spatial Input stream in stream mode 0 (no pose after the payload) with
//! the 1936-byte payload below, and the Unity Message Queue commands of Remote Unity Scene as
//! listed in the summary (ids 0–8, 16–20).

/// Spatial Input (head pose, eye ray, hands), TCP; the headset is the server.
pub const SI_PORT: u16 = 3812;
/// Unity Message Queue (Remote Unity Scene commands), TCP.
pub const UMQ_PORT: u16 = 3816;

/// SI payload: `u32 valid`, head position, forward, up (9 f32), eye ray origin and direction
/// (6 f32), 2 hands × 26 joints × (orientation 4 f32, position 3 f32, radius f32, accuracy i32).
pub const SI_PAYLOAD: usize = 4 + 9 * 4 + 6 * 4 + 2 * 26 * 9 * 4;
/// The stream packet header: `u64` timestamp (100 ns ticks), `u32` payload size.
pub const PACKET_HEADER: usize = 12;
/// hl2ss timestamps tick at 100 ns.
pub const TICKS_PER_SECOND: f64 = 1e7;

/// Why bytes from an hl2ss stream were refused.
#[derive(Debug, Clone, PartialEq)]
pub enum Hl2ssError {
    /// A packet whose payload size is not the SI payload's (another stream or version).
    PayloadSize { got: u32, want: usize },
    /// A number that is not finite in the head pose.
    NotFinite,
}

impl std::fmt::Display for Hl2ssError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hl2ssError::PayloadSize { got, want } => write!(
                f,
                "a Spatial Input packet of {got} bytes, not {want}: is port {SI_PORT} another \
                 hl2ss version's? (this build speaks the layout in the README)"
            ),
            Hl2ssError::NotFinite => f.write_str("a head pose with a non-finite number"),
        }
    }
}

/// The head in the app's right-handed world frame (y up), as SI reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadPose {
    pub position: [f32; 3],
    pub forward: [f32; 3],
    pub up: [f32; 3],
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalized(a: [f32; 3]) -> [f32; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-12);
    a.map(|x| x / n)
}

impl HeadPose {
    /// The head's orientation as a unit quaternion (x, y, z, w): its x = right =
    /// `up × (−forward)`, y = up, z = −forward (hl2ss's convention).
    pub fn rotation(&self) -> [f32; 4] {
        let z = normalized(self.forward.map(|v| -v));
        let x = normalized(cross(self.up, z));
        let y = cross(z, x);
        // Rotation matrix with columns x, y, z → quaternion (Shepperd).
        let (m00, m11, m22) = (x[0], y[1], z[2]);
        let tr = m00 + m11 + m22;
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [(y[2] - z[1]) / s, (z[0] - x[2]) / s, (x[1] - y[0]) / s, 0.25 * s]
        } else if m00 > m11 && m00 > m22 {
            let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
            [0.25 * s, (y[0] + x[1]) / s, (z[0] + x[2]) / s, (y[2] - z[1]) / s]
        } else if m11 > m22 {
            let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
            [(y[0] + x[1]) / s, 0.25 * s, (z[1] + y[2]) / s, (z[0] - x[2]) / s]
        } else {
            let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
            [(z[0] + x[2]) / s, (z[1] + y[2]) / s, 0.25 * s, (x[1] - y[0]) / s]
        };
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        q.map(|v| v / n)
    }
}

/// One Spatial Input sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiFrame {
    /// The device clock, 100 ns ticks.
    pub timestamp: u64,
    pub valid: u32,
    /// The head, when bit 0 of `valid` says it is valid.
    pub head: Option<HeadPose>,
}

impl SiFrame {
    pub fn seconds(&self) -> f64 {
        self.timestamp as f64 / TICKS_PER_SECOND
    }
}

/// The next SI packet at the front of `buf`: `Ok(None)` until it has all arrived, else the
/// frame and the bytes it took.
pub fn parse_si(buf: &[u8]) -> Result<Option<(SiFrame, usize)>, Hl2ssError> {
    if buf.len() < PACKET_HEADER {
        return Ok(None);
    }
    let timestamp = u64::from_le_bytes(buf[0..8].try_into().expect("8 bytes"));
    let size = u32::from_le_bytes(buf[8..12].try_into().expect("4 bytes"));
    if size as usize != SI_PAYLOAD {
        return Err(Hl2ssError::PayloadSize { got: size, want: SI_PAYLOAD });
    }
    let end = PACKET_HEADER + SI_PAYLOAD;
    if buf.len() < end {
        return Ok(None);
    }
    let p = &buf[PACKET_HEADER..end];
    let f = |i: usize| f32::from_le_bytes(p[4 + i * 4..8 + i * 4].try_into().expect("4 bytes"));
    let valid = u32::from_le_bytes(p[0..4].try_into().expect("4 bytes"));
    let head = (valid & 1 != 0).then(|| HeadPose {
        position: [f(0), f(1), f(2)],
        forward: [f(3), f(4), f(5)],
        up: [f(6), f(7), f(8)],
    });
    if let Some(h) = head
        && !h.position.iter().chain(&h.forward).chain(&h.up).all(|v| v.is_finite())
    {
        return Err(Hl2ssError::NotFinite);
    }
    Ok(Some((SiFrame { timestamp, valid, head }, end)))
}

/// A pose from the right-handed frame (y up) into Unity's left-handed one: position
/// `(x, y, −z)`, quaternion `(−x, −y, z, w)`. Done once, here, at the transport boundary.
pub fn to_unity(p: [f32; 3], q: [f32; 4]) -> ([f32; 3], [f32; 4]) {
    ([p[0], p[1], -p[2]], [-q[0], -q[1], q[2], q[3]])
}

/// Remote Unity Scene's primitives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    Sphere = 0,
    Capsule = 1,
    Cylinder = 2,
    Cube = 3,
    Plane = 4,
    Quad = 5,
}

/// A Remote Unity Scene command (on the UMQ, each `u32 id, u32 size, payload`).
#[derive(Debug, Clone, PartialEq)]
pub enum RusCommand {
    CreatePrimitive(Primitive),
    SetActive {
        key: u32,
        active: bool,
    },
    /// Unity's frame (see [`to_unity`]).
    SetWorldTransform {
        key: u32,
        position: [f32; 3],
        rotation: [f32; 4],
        scale: [f32; 3],
    },
    SetColor {
        key: u32,
        rgba: [f32; 4],
    },
    /// A whole PNG or JPEG file.
    SetTexture {
        key: u32,
        image: Vec<u8>,
    },
    CreateText,
    SetText {
        key: u32,
        font_size: f32,
        rgba: [f32; 4],
        text: String,
    },
    Remove(u32),
    RemoveAll,
    BeginDisplayList,
    EndDisplayList,
    /// 0: commands name their key; 1: they act on the last created object.
    SetTargetMode(u32),
}

impl RusCommand {
    pub fn id(&self) -> u32 {
        match self {
            RusCommand::CreatePrimitive(_) => 0,
            RusCommand::SetActive { .. } => 1,
            RusCommand::SetWorldTransform { .. } => 2,
            RusCommand::SetColor { .. } => 4,
            RusCommand::SetTexture { .. } => 5,
            RusCommand::CreateText => 6,
            RusCommand::SetText { .. } => 7,
            RusCommand::Remove(_) => 16,
            RusCommand::RemoveAll => 17,
            RusCommand::BeginDisplayList => 18,
            RusCommand::EndDisplayList => 19,
            RusCommand::SetTargetMode(_) => 20,
        }
    }

    /// Appends `u32 id, u32 size, payload`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let mut p = Vec::new();
        let u = |p: &mut Vec<u8>, v: u32| p.extend_from_slice(&v.to_le_bytes());
        let f = |p: &mut Vec<u8>, v: &[f32]| {
            v.iter().for_each(|x| p.extend_from_slice(&x.to_le_bytes()))
        };
        match self {
            RusCommand::CreatePrimitive(t) => u(&mut p, *t as u32),
            RusCommand::SetActive { key, active } => {
                u(&mut p, *key);
                u(&mut p, *active as u32);
            }
            RusCommand::SetWorldTransform { key, position, rotation, scale } => {
                u(&mut p, *key);
                f(&mut p, position);
                f(&mut p, rotation);
                f(&mut p, scale);
            }
            RusCommand::SetColor { key, rgba } => {
                u(&mut p, *key);
                f(&mut p, rgba);
            }
            RusCommand::SetTexture { key, image } => {
                u(&mut p, *key);
                p.extend_from_slice(image);
            }
            RusCommand::SetText { key, font_size, rgba, text } => {
                u(&mut p, *key);
                f(&mut p, &[*font_size]);
                f(&mut p, rgba);
                p.extend_from_slice(text.as_bytes());
            }
            RusCommand::Remove(key) | RusCommand::SetTargetMode(key) => u(&mut p, *key),
            RusCommand::CreateText
            | RusCommand::RemoveAll
            | RusCommand::BeginDisplayList
            | RusCommand::EndDisplayList => {}
        }
        out.extend_from_slice(&self.id().to_le_bytes());
        out.extend_from_slice(&(p.len() as u32).to_le_bytes());
        out.extend_from_slice(&p);
    }
}

/// Splits a UMQ byte stream into commands `(id, payload)` (what the headset side does: the
/// test emulator uses it). `Ok(None)` until a whole command is there.
pub fn split_command(buf: &[u8], max_size: usize) -> Result<Option<(u32, &[u8], usize)>, String> {
    if buf.len() < 8 {
        return Ok(None);
    }
    let id = u32::from_le_bytes(buf[0..4].try_into().expect("4 bytes"));
    let size = u32::from_le_bytes(buf[4..8].try_into().expect("4 bytes")) as usize;
    if size > max_size {
        return Err(format!("command {id} of {size} bytes, over {max_size}"));
    }
    if buf.len() < 8 + size {
        return Ok(None);
    }
    Ok(Some((id, &buf[8..8 + size], 8 + size)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    /// Bytes from Python's `struct.pack`, as `hl2ss_rus.py` packs each command:
    /// `struct.pack('<II', id, len(p)) + p` with `p = struct.pack('<Iffffffffff', 7, 1, 2, -3,
    /// 0, 0, 0, 1, .5, .5, .5)` (set world transform), `struct.pack('<I', 3)` (create a cube),
    /// `struct.pack('<Iffff', 7, 1, .5, .25, 1)` (set colour).
    #[test]
    fn rus_commands_are_packed_as_the_reference_packs_them() {
        let mut b = Vec::new();
        RusCommand::SetWorldTransform {
            key: 7,
            position: [1.0, 2.0, -3.0],
            rotation: [0.0, 0.0, 0.0, 1.0],
            scale: [0.5; 3],
        }
        .encode(&mut b);
        assert_eq!(
            b,
            hex(
                "020000002c000000070000000000803f00000040000040c00000000000000000000000000000803f0000003f0000003f0000003f"
            )
        );
        let mut b = Vec::new();
        RusCommand::CreatePrimitive(Primitive::Cube).encode(&mut b);
        assert_eq!(b, hex("000000000400000003000000"));
        let mut b = Vec::new();
        RusCommand::SetColor { key: 7, rgba: [1.0, 0.5, 0.25, 1.0] }.encode(&mut b);
        assert_eq!(b, hex("0400000014000000070000000000803f0000003f0000803e0000803f"));
        let mut b = Vec::new();
        RusCommand::RemoveAll.encode(&mut b);
        assert_eq!(b, hex("1100000000000000"));
        let (id, payload, used) = split_command(&b, 16).unwrap().unwrap();
        assert_eq!((id, payload.len(), used), (17, 0, 8));
        assert_eq!(split_command(&b[..5], 16), Ok(None));
        let mut big = Vec::new();
        RusCommand::SetTexture { key: 1, image: vec![0; 100] }.encode(&mut big);
        assert!(split_command(&big, 50).is_err());
    }

    /// An SI packet as `struct.pack('<QI', 123456789, 1936)` + `struct.pack('<I', 1)` + head
    /// position (0.1, 1.6, −0.2), forward (0, 0, −1), up (0, 1, 0), a zero eye ray and 52 joints.
    #[test]
    fn si_packets_parse_with_the_head_pose_and_bad_ones_are_refused() {
        let head = hex(
            "15cd5b07000000009007000001000000cdcccc3dcdcccc3fcdcc4cbe0000000000000000000080bf000000000000803f00000000",
        );
        let mut pkt = head.clone();
        pkt.resize(PACKET_HEADER + SI_PAYLOAD, 0);
        assert_eq!(SI_PAYLOAD, 1936);
        assert_eq!(parse_si(&pkt[..100]), Ok(None), "incomplete");
        let (frame, used) = parse_si(&pkt).unwrap().unwrap();
        assert_eq!(used, pkt.len());
        assert_eq!(frame.timestamp, 123456789);
        assert!((frame.seconds() - 12.3456789).abs() < 1e-9);
        let h = frame.head.unwrap();
        assert_eq!(h.position, [0.1, 1.6, -0.2]);
        // Looking along −z with y up: the identity rotation.
        let q = h.rotation();
        assert!((q[3] - 1.0).abs() < 1e-6 && q[..3].iter().all(|v| v.abs() < 1e-6), "{q:?}");
        // Head invalid: no pose.
        let mut invalid = pkt.clone();
        invalid[12] = 0;
        assert_eq!(parse_si(&invalid).unwrap().unwrap().0.head, None);
        // Another payload size.
        let mut other = pkt.clone();
        other[8..12].copy_from_slice(&100u32.to_le_bytes());
        assert!(matches!(parse_si(&other), Err(Hl2ssError::PayloadSize { got: 100, .. })));
        let mut nan = pkt.clone();
        nan[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(parse_si(&nan), Err(Hl2ssError::NotFinite));
    }

    #[test]
    fn a_turned_head_and_the_unity_frame() {
        // Looking along −x (turned 90° left about y).
        let h = HeadPose { position: [0.0; 3], forward: [-1.0, 0.0, 0.0], up: [0.0, 1.0, 0.0] };
        let q = h.rotation();
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!((q[1] - s).abs() < 1e-6 && (q[3] - s).abs() < 1e-6, "{q:?}");
        // To Unity and back is the identity; z flips.
        let (p, r) = to_unity([1.0, 2.0, 3.0], q);
        assert_eq!(p, [1.0, 2.0, -3.0]);
        assert_eq!(to_unity(p, r), ([1.0, 2.0, 3.0], q));
        // The mirror S·R·S: a vector turned in the right-handed frame and then mirrored equals the
        // mirrored vector turned by the converted rotation.
        let rot = |q: [f32; 4], v: [f32; 3]| {
            let (u, w) = ([q[0], q[1], q[2]], q[3]);
            let t = cross(u, v).map(|x| 2.0 * x);
            let c = cross(u, t);
            [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
        };
        let v = [0.3, -0.2, 0.9];
        let a = rot(q, v);
        let b = rot(r, [v[0], v[1], -v[2]]);
        for i in 0..3 {
            let want = if i == 2 { -a[i] } else { a[i] };
            assert!((b[i] - want).abs() < 1e-6, "{a:?} {b:?}");
        }
    }
}

/// The hl2ss transport: holospray is the client of the headset's Spatial Input stream (head
/// poses in) and of its Unity Message Queue (Remote Unity Scene commands out). Each runs on its
/// own thread and reconnects with back-off; the frame loop only exchanges messages with them.
pub mod link {
    use super::*;
    use std::io::{Read, Write};
    use std::net::{SocketAddr, TcpStream};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    /// Where the headset is.
    #[derive(Debug, Clone)]
    pub struct Hl2ssConfig {
        pub si: SocketAddr,
        pub umq: SocketAddr,
    }

    /// What the scene on the headset should show now (the RUS thread turns it into commands:
    /// objects created on first use, then moved). Poses in the right-handed headset frame.
    #[derive(Debug, Clone, Default)]
    pub struct SceneUpdate {
        /// The mannequin stands in for itself as a capsule (RUS has no mesh command).
        pub mannequin: Option<([f32; 3], [f32; 4])>,
        pub robot: Option<([f32; 3], [f32; 4])>,
        pub nozzle: Option<([f32; 3], [f32; 4])>,
        /// The dose atlas as a PNG, on a quad above the mannequin.
        pub dose_png: Option<Vec<u8>>,
    }

    /// A head pose from SI: the device's seconds and the pose (right-handed, y up).
    pub type HeadSample = (f64, [f32; 3], [f32; 4]);

    #[derive(Default)]
    struct Shared {
        heads: Mutex<Vec<HeadSample>>,
        log: Mutex<Vec<String>>,
        stop: AtomicBool,
    }

    /// The running link (its threads stop when dropped).
    pub struct Hl2ssLink {
        shared: Arc<Shared>,
        scene: SyncSender<SceneUpdate>,
    }

    impl Hl2ssLink {
        pub fn start(config: Hl2ssConfig) -> Self {
            let shared = Arc::new(Shared::default());
            let (tx, rx) = sync_channel(4);
            let s = shared.clone();
            let si = config.si;
            let _ = std::thread::Builder::new()
                .name("hl2ss-si".into())
                .spawn(move || reconnecting(&s, "Spatial Input", si, si_loop));
            let s = shared.clone();
            let umq = config.umq;
            let rx = Arc::new(Mutex::new(rx));
            let _ = std::thread::Builder::new().name("hl2ss-rus".into()).spawn(move || {
                reconnecting(&s, "Unity Message Queue", umq, |st, s| rus_loop(st, s, &rx))
            });
            Self { shared, scene: tx }
        }

        /// Head samples since the last call.
        pub fn heads(&self) -> Vec<HeadSample> {
            self.shared.heads.lock().map(|mut h| std::mem::take(&mut *h)).unwrap_or_default()
        }

        /// What happened (connections, refusals), since the last call.
        pub fn log(&self) -> Vec<String> {
            self.shared.log.lock().map(|mut l| std::mem::take(&mut *l)).unwrap_or_default()
        }

        /// Hands the scene to the RUS thread; never blocks (a busy headset misses updates).
        pub fn update(&self, scene: SceneUpdate) -> bool {
            !matches!(self.scene.try_send(scene), Err(TrySendError::Full(_)))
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
        }
    }

    fn note(shared: &Shared, s: String) {
        if let Ok(mut l) = shared.log.lock() {
            l.push(s);
        }
    }

    /// Connects, runs `body` until it fails, and connects again after a back-off (0.25 s
    /// doubling to 4 s), until the link is dropped.
    fn reconnecting(
        shared: &Shared,
        what: &str,
        addr: SocketAddr,
        body: impl Fn(&mut TcpStream, &Shared) -> Result<(), String>,
    ) {
        let mut wait = Duration::from_millis(250);
        while !shared.stop.load(Ordering::Relaxed) {
            match TcpStream::connect_timeout(&addr, Duration::from_secs(2)) {
                Ok(mut stream) => {
                    let _ = stream.set_nodelay(true);
                    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
                    note(shared, format!("hl2ss {what}: connected to {addr}"));
                    wait = Duration::from_millis(250);
                    if let Err(e) = body(&mut stream, shared) {
                        note(shared, format!("hl2ss {what}: {e}; reconnecting"));
                    }
                }
                Err(e) => note(shared, format!("hl2ss {what}: cannot connect to {addr}: {e}")),
            }
            let mut slept = Duration::ZERO;
            while slept < wait && !shared.stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
                slept += Duration::from_millis(20);
            }
            wait = (wait * 2).min(Duration::from_secs(4));
        }
    }

    fn timed_out(e: &std::io::Error) -> bool {
        matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut)
    }

    fn si_loop(stream: &mut TcpStream, shared: &Shared) -> Result<(), String> {
        let mut buf = Vec::new();
        let mut chunk = [0u8; 8192];
        while !shared.stop.load(Ordering::Relaxed) {
            match stream.read(&mut chunk) {
                Ok(0) => return Err("the headset closed the stream".into()),
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e) if timed_out(&e) => continue,
                Err(e) => return Err(e.to_string()),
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
                    heads.push((frame.seconds(), h.position, h.rotation()));
                }
            }
        }
        Ok(())
    }

    /// The objects on the headset, by their RUS keys.
    #[derive(Default)]
    struct Objects {
        mannequin: Option<u32>,
        robot: Option<u32>,
        nozzle: Option<u32>,
        dose: Option<u32>,
    }

    /// Sends `commands` as one batch and reads one `u32` result per command.
    fn batch(stream: &mut TcpStream, commands: &[RusCommand]) -> Result<Vec<u32>, String> {
        let mut out = Vec::new();
        for c in commands {
            c.encode(&mut out);
        }
        stream.write_all(&out).map_err(|e| e.to_string())?;
        let mut results = Vec::with_capacity(commands.len());
        let mut word = [0u8; 4];
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        for _ in commands {
            let mut got = 0;
            while got < 4 {
                match stream.read(&mut word[got..]) {
                    Ok(0) => return Err("the headset closed the queue".into()),
                    Ok(n) => got += n,
                    Err(e) if timed_out(&e) && std::time::Instant::now() < deadline => {}
                    Err(e) => return Err(format!("no result from the headset: {e}")),
                }
            }
            results.push(u32::from_le_bytes(word));
        }
        Ok(results)
    }

    fn rus_loop(
        stream: &mut TcpStream,
        shared: &Shared,
        rx: &Mutex<Receiver<SceneUpdate>>,
    ) -> Result<(), String> {
        let mut objects = Objects::default();
        while !shared.stop.load(Ordering::Relaxed) {
            let scene = {
                let rx = rx.lock().map_err(|_| "lock".to_string())?;
                match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(s) => s,
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                    Err(_) => return Ok(()),
                }
            };
            // Objects not made yet: created first (their keys come back as the results).
            let wanted = [
                (scene.mannequin.is_some() && objects.mannequin.is_none(), Primitive::Capsule, 0),
                (scene.robot.is_some() && objects.robot.is_none(), Primitive::Cube, 1),
                (scene.nozzle.is_some() && objects.nozzle.is_none(), Primitive::Cylinder, 2),
                (scene.dose_png.is_some() && objects.dose.is_none(), Primitive::Quad, 3),
            ];
            let create: Vec<_> = wanted.iter().filter(|w| w.0).collect();
            if !create.is_empty() {
                let cmds: Vec<_> =
                    create.iter().map(|w| RusCommand::CreatePrimitive(w.1)).collect();
                let keys = batch(stream, &cmds)?;
                for (w, key) in create.iter().zip(keys) {
                    if key == 0 {
                        return Err(format!("the headset could not create a {:?}", w.1));
                    }
                    let slot = match w.2 {
                        0 => &mut objects.mannequin,
                        1 => &mut objects.robot,
                        2 => &mut objects.nozzle,
                        _ => &mut objects.dose,
                    };
                    *slot = Some(key);
                }
            }
            let mut cmds = Vec::new();
            let mut place =
                |key: Option<u32>, pose: Option<([f32; 3], [f32; 4])>, scale: [f32; 3]| {
                    if let (Some(key), Some((p, q))) = (key, pose) {
                        let (position, rotation) = to_unity(p, q);
                        cmds.push(RusCommand::SetWorldTransform { key, position, rotation, scale });
                    }
                };
            // A capsule the bust's size (Unity's capsule is 1 × 2 × 1 at scale 1), centred on
            // the chest.
            place(
                objects.mannequin,
                scene.mannequin.map(|(p, q)| ([p[0], p[1] + 0.3, p[2]], q)),
                [0.36, 0.4, 0.24],
            );
            place(objects.robot, scene.robot, [0.05, 0.2, 0.05]);
            place(objects.nozzle, scene.nozzle, [0.016, 0.015, 0.016]);
            place(
                objects.dose,
                scene.mannequin.map(|(p, q)| ([p[0], p[1] + 1.05, p[2]], q)),
                [0.4, 0.4, 1.0],
            );
            if let (Some(key), Some(png)) = (objects.dose, scene.dose_png) {
                cmds.push(RusCommand::SetTexture { key, image: png });
            }
            if !cmds.is_empty() {
                batch(stream, &cmds)?;
            }
        }
        Ok(())
    }
}
