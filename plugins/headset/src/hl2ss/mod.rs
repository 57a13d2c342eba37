//! hl2ss, the HoloLens 2 streaming server (`../shared/protocols/hl2ss.md` summarises it from
//! its repository, which is the reference: the Python client `viewer/hl2ss.py` and
//! `viewer/hl2ss_rus.py`, the server's `hl2ss/hl2ss/ipc_mq.cpp`, `message_queue.cpp` and
//! `ipc_rc.cpp`, and the Unity script `hl2ss_unity/Assets/Scripts/RemoteUnityScene.cs`).
//! Targeted: hl2ss v1.0.25.0 and later, checked against upstream commit 9a70fad.
//!
//! - This module: the wire layouts, plain Rust, no Bevy types, no sockets, pinned by unit
//!   tests against bytes packed as the reference packs them (Python `struct`, little-endian):
//!   the Spatial Input stream in stream mode 0 (no pose after the payload) with the 1936-byte
//!   payload, the Remote Unity Scene commands of the Unity Message Queue (ids 0–8, 16–20), the
//!   application-version query of the remote configuration port, the meaning of a result.
//! - [`patches`]: the dose as coloured quads on the mannequin's surface (pure).
//! - [`link`]: the threads that talk to the headset.
//! - [`emulator`]: a HoloLens 2 with hl2ss and Remote Unity Scene, written from their sources,
//!   for the tests and for `holospray-hl2ss-emu`.
//!
//! # What Remote Unity Scene does that the layouts do not show
//!
//! Read from `RemoteUnityScene.cs` and the server's queue, and what the link does about it:
//!
//! - A created object starts hidden (`SetActive(false)`): the link sends set active after
//!   every create.
//! - Unity's `Update` runs `while (GetMessage() && m_loop);`: one command a frame, except
//!   between begin (18) and end (19) display list, which run in one frame as far as their bytes
//!   have arrived. The link wraps every batch in a display list, and keeps the batches that
//!   change what the wearer sees small (poses and colours: a few hundred bytes), so each lands
//!   on one frame. Only the batch that builds the scene is large; what it creates shows on the
//!   frame that runs its last byte, or the next.
//! - Objects outlive a connection, and the commands still queued when it drops are still run:
//!   the link sends remove all (17) first on each new connection.
//! - Set texture (5) makes a new `Texture2D` every call and nothing frees one (no command does,
//!   and removing the object leaves its texture): see [`texture_cost`] and [`link`]'s budget.
//! - The standalone hl2ss app (no Unity app) answers every command `0xFFFFFFFF`
//!   ([`RusResult::NotRunning`]); Remote Unity Scene answers 0 for a failure, 1 for success and
//!   the new key for a create. Keys are Unity instance ids cast to `u32` (negative for objects
//!   made at run time, so large numbers): nothing here assumes a small key.

/// Spatial Input (head pose, eye ray, hands), TCP; the headset is the server.
pub const SI_PORT: u16 = 3812;
/// Unity Message Queue (Remote Unity Scene commands), TCP.
pub const UMQ_PORT: u16 = 3816;
/// Remote configuration (here only its application-version query), TCP.
pub const RC_PORT: u16 = 3809;
/// The oldest hl2ss whose layouts this module speaks (the SI payload's `valid` became a `u32`).
pub const MIN_VERSION: [u16; 4] = [1, 0, 25, 0];
/// From this version on, Spatial Input streams at 60 Hz (30 Hz before).
pub const SI_60HZ_VERSION: [u16; 4] = [1, 0, 34, 0];

/// The remote configuration's "get application version" command (`ipc_rc`'s
/// `_CMD_EE_GET_APPLICATION_VERSION`): one byte; the answer is four `u16`.
pub const RC_GET_APPLICATION_VERSION: u8 = 0x00;

/// The application version from its 8-byte answer: major, minor, build, revision.
#[must_use]
pub fn parse_version(answer: [u8; 8]) -> [u16; 4] {
    [0, 1, 2, 3].map(|i| u16::from_le_bytes([answer[2 * i], answer[2 * i + 1]]))
}

/// `1.0.34.0`.
#[must_use]
pub fn version_text(v: [u16; 4]) -> String {
    format!("{}.{}.{}.{}", v[0], v[1], v[2], v[3])
}

/// The head pose rate of an hl2ss version, Hz.
#[must_use]
pub fn si_rate_hz(v: [u16; 4]) -> f64 {
    if v >= SI_60HZ_VERSION { 60.0 } else { 30.0 }
}

/// What a Remote Unity Scene result means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RusResult {
    /// `0xFFFFFFFF`: no Remote Unity Scene answered (the standalone hl2ss app, without the
    /// Unity app, answers every command so), or the queue's disconnect marker.
    NotRunning,
    /// 0: the command failed (an unknown key, a short payload, a text command on a primitive).
    Failed,
    /// Anything else: success; for a create, the new object's key.
    Ok(u32),
}

impl RusResult {
    #[must_use]
    pub fn of(word: u32) -> Self {
        match word {
            u32::MAX => RusResult::NotRunning,
            0 => RusResult::Failed,
            k => RusResult::Ok(k),
        }
    }
}

/// What a texture costs on the headset for good: `LoadImage` into a `new Texture2D(2, 2)`
/// (RGBA32 with a mipmap chain) of a `width × height` image, bytes: `Σ_levels 4·w_l·h_l` with
/// `w_l = max(1, ⌊w / 2^l⌋)`, about 4/3 of `4·w·h`.
///
/// ```
/// assert_eq!(holospray_headset::hl2ss::texture_cost(2, 2), 4 * (4 + 1));
/// assert_eq!(holospray_headset::hl2ss::texture_cost(128, 128), 87_380);
/// ```
#[must_use]
pub fn texture_cost(width: u32, height: u32) -> u64 {
    let (mut w, mut h, mut total) = (width.max(1) as u64, height.max(1) as u64, 0);
    loop {
        total += 4 * w * h;
        if w == 1 && h == 1 {
            return total;
        }
        w = (w / 2).max(1);
        h = (h / 2).max(1);
    }
}

/// A PNG's size from its header (`IHDR` width and height), if the bytes are a PNG.
#[must_use]
pub fn png_size(png: &[u8]) -> Option<(u32, u32)> {
    if png.len() < 24 || &png[..8] != b"\x89PNG\r\n\x1a\n" || &png[12..16] != b"IHDR" {
        return None;
    }
    let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().expect("4 bytes"));
    Some((be(16), be(20)))
}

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
    /// Unity's frame, relative to the object Remote Unity Scene runs on (the sample scene's
    /// camera: the object follows the head).
    SetLocalTransform {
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
    /// The command's name in `hl2ss_rus.py`.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            RusCommand::CreatePrimitive(_) => "create_primitive",
            RusCommand::SetActive { .. } => "set_active",
            RusCommand::SetWorldTransform { .. } => "set_world_transform",
            RusCommand::SetLocalTransform { .. } => "set_local_transform",
            RusCommand::SetColor { .. } => "set_color",
            RusCommand::SetTexture { .. } => "set_texture",
            RusCommand::CreateText => "create_text",
            RusCommand::SetText { .. } => "set_text",
            RusCommand::Remove(_) => "remove",
            RusCommand::RemoveAll => "remove_all",
            RusCommand::BeginDisplayList => "begin_display_list",
            RusCommand::EndDisplayList => "end_display_list",
            RusCommand::SetTargetMode(_) => "set_target_mode",
        }
    }

    pub fn id(&self) -> u32 {
        match self {
            RusCommand::CreatePrimitive(_) => 0,
            RusCommand::SetActive { .. } => 1,
            RusCommand::SetWorldTransform { .. } => 2,
            RusCommand::SetLocalTransform { .. } => 3,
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
            RusCommand::SetWorldTransform { key, position, rotation, scale }
            | RusCommand::SetLocalTransform { key, position, rotation, scale } => {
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

pub mod emulator;
pub mod link;
pub mod patches;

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

    /// `struct.pack('<HHHH', 1, 0, 34, 2)` as `ipc_rc.cpp` answers the version query; a result
    /// word as `hl2ss_rus.py` reads it.
    #[test]
    fn the_version_answer_results_and_png_sizes() {
        let v = parse_version(hex("0100000022000200").try_into().unwrap());
        assert_eq!(v, [1, 0, 34, 2]);
        assert_eq!(version_text(v), "1.0.34.2");
        assert_eq!(si_rate_hz(v), 60.0);
        assert_eq!(si_rate_hz([1, 0, 33, 9]), 30.0);
        assert!(
            [1, 0, 24, 9] < MIN_VERSION
                && [1, 0, 25, 0] >= MIN_VERSION
                && [2, 0, 0, 0] > MIN_VERSION
        );
        assert_eq!(RusResult::of(0xFFFF_FFFF), RusResult::NotRunning);
        assert_eq!(RusResult::of(0), RusResult::Failed);
        // A key: an instance id of −1012 as u32.
        assert_eq!(RusResult::of((-1012i32) as u32), RusResult::Ok(0xFFFF_FC0C));
        let png = holospray::domain::dose_image::RgbImage::new(7, 3, [1, 2, 3]).to_png();
        assert_eq!(png_size(&png), Some((7, 3)));
        assert_eq!(png_size(b"not a png at all, not at all"), None);
        assert_eq!(texture_cost(1, 1), 4);
        assert_eq!(texture_cost(4, 1), 4 * (4 + 2 + 1));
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
        let rot = patches::rotate;
        let v = [0.3, -0.2, 0.9];
        let a = rot(q, v);
        let b = rot(r, [v[0], v[1], -v[2]]);
        for i in 0..3 {
            let want = if i == 2 { -a[i] } else { a[i] };
            assert!((b[i] - want).abs() < 1e-6, "{a:?} {b:?}");
        }
    }
}
