#![doc = include_str!("../README.md")]

use std::io::{Cursor, Read, Write};

/// A decoder under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The motion capture's VRPN TCP stream: cookie, messages, descriptions, tracker reports.
    Vrpn,
    /// The robot's serial frames (device → host), as the link reads them.
    Robot,
    /// hl2ss Spatial Input packets (head poses), the version answer and PNG headers.
    Hl2ss,
    /// A WebSocket connection to the headset link: frames after a valid upgrade request,
    /// through tungstenite with the server's limits, each text message parsed.
    Websocket,
    /// One text message from a headset client (`parse_client`).
    HeadsetMessage,
    /// An MCAP recording, as `replay` reads it.
    Mcap,
    /// A calibration walk's `poses.csv`.
    PosesCsv,
    /// A `holospray.toml` (with its `[lab]` tables), parsed and validated.
    Config,
    /// A target mask PNG, fitted to an atlas.
    MaskPng,
    /// A Wavefront OBJ mannequin, parsed, checked and given its atlas and collision mesh.
    MeshObj,
    /// A glTF 2.0 mannequin (JSON or GLB), as for OBJ.
    MeshGltf,
}

impl Target {
    pub const ALL: [Target; 11] = [
        Target::Vrpn,
        Target::Robot,
        Target::Hl2ss,
        Target::Websocket,
        Target::HeadsetMessage,
        Target::Mcap,
        Target::PosesCsv,
        Target::Config,
        Target::MaskPng,
        Target::MeshObj,
        Target::MeshGltf,
    ];

    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Target::Vrpn => "vrpn",
            Target::Robot => "robot",
            Target::Hl2ss => "hl2ss",
            Target::Websocket => "websocket",
            Target::HeadsetMessage => "headset_message",
            Target::Mcap => "mcap",
            Target::PosesCsv => "poses_csv",
            Target::Config => "config",
            Target::MaskPng => "mask_png",
            Target::MeshObj => "mesh_obj",
            Target::MeshGltf => "mesh_gltf",
        }
    }

    /// The target of that name.
    pub fn from_name(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|t| t.name() == name).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|t| t.name()).collect();
            format!("no fuzz target `{name}`: the targets are {}", names.join(", "))
        })
    }

    /// Runs one input through the target.
    pub fn run(self, data: &[u8]) {
        match self {
            Target::Vrpn => vrpn(data),
            Target::Robot => robot(data),
            Target::Hl2ss => hl2ss(data),
            Target::Websocket => websocket(data),
            Target::HeadsetMessage => headset_message(data),
            Target::Mcap => mcap(data),
            Target::PosesCsv => poses_csv(data),
            Target::Config => config(data),
            Target::MaskPng => mask_png(data),
            Target::MeshObj => mesh_obj(data),
            Target::MeshGltf => mesh_gltf(data),
        }
    }
}

/// The input cut into pieces of `1 + data[0] % 61` bytes (as a socket might hand them over),
/// from the second byte on.
fn pieces(data: &[u8]) -> (usize, &[u8]) {
    match data.split_first() {
        Some((first, rest)) => (1 + *first as usize % 61, rest),
        None => (1, data),
    }
}

fn vrpn(data: &[u8]) {
    use holospray_lab::vrpn::{self, Decoder, Event, JumpFilter, Names};
    let (piece, stream) = pieces(data);
    // All at once, and piece by piece: the same messages.
    let whole = {
        let mut d = Decoder::new();
        d.push(stream);
        let mut out = Vec::new();
        while let Ok(Some(m)) = d.next_message() {
            out.push(m);
        }
        out
    };
    let mut d = Decoder::new();
    let (mut names, mut filter) = (Names::new(), JumpFilter::new(5.0, 30.0, 0.5));
    let mut split = Vec::new();
    'read: for chunk in stream.chunks(piece) {
        d.push(chunk);
        loop {
            match d.next_message() {
                Ok(Some(m)) => {
                    if let Event::Report { t, report, .. } = names.handle(&m) {
                        assert!(t.is_finite() && t >= 0.0, "report time {t}");
                        let offset = nalgebra::Isometry3::identity();
                        for up in [vrpn::Up::Y, vrpn::Up::Z] {
                            if let Some(pose) = vrpn::to_world(up, report.p, report.q, &offset) {
                                assert!(pose.translation.vector.iter().all(|v| v.is_finite()));
                                let n = pose.rotation.quaternion().norm();
                                assert!((n - 1.0).abs() < 1e-9, "rotation of norm {n}");
                                if up == vrpn::Up::Z {
                                    filter.keep(t, &pose);
                                }
                            }
                        }
                    }
                    split.push(m);
                }
                Ok(None) => break,
                Err(_) => break 'read,
            }
        }
    }
    assert_eq!(whole, split, "the messages depend on how the bytes arrived");
}

fn robot(data: &[u8]) {
    use holospray_lab::robot::Reader;
    let (piece, stream) = pieces(data);
    let mut whole = Reader::new();
    whole.push(stream);
    let mut a = Vec::new();
    while let Some(f) = whole.next_frame() {
        a.push(f);
    }
    let mut split = Reader::new();
    let mut b = Vec::new();
    for chunk in stream.chunks(piece) {
        split.push(chunk);
        while let Some(f) = split.next_frame() {
            b.push(f);
        }
    }
    // The reader keeps at most 4 KiB; only a stream longer than that may lose frames whole.
    if stream.len() <= 4096 {
        assert_eq!(a, b, "the frames depend on how the bytes arrived");
    }
}

fn hl2ss(data: &[u8]) {
    use holospray_headset::hl2ss;
    if let Some(answer) = data.get(..8) {
        let v = hl2ss::parse_version(answer.try_into().expect("8 bytes"));
        let _ = hl2ss::version_text(v);
        let rate = hl2ss::si_rate_hz(v);
        assert!(rate.is_finite() && rate > 0.0, "SI rate {rate}");
    }
    if let Some((w, h)) = hl2ss::png_size(data) {
        let _ = hl2ss::texture_cost(w.min(1 << 15), h.min(1 << 15));
    }
    // After the version answer, the SI stream.
    let mut buf = data.get(8..).unwrap_or_default();
    while let Ok(Some((frame, used))) = hl2ss::parse_si(buf) {
        assert!(used > 0 && used <= buf.len());
        assert!(frame.seconds().is_finite());
        if let Some(head) = frame.head {
            let q = head.rotation();
            let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!(q.iter().all(|v| v.is_finite()) && (n - 1.0).abs() < 1e-3, "{head:?}: {q:?}");
        }
        buf = &buf[used..];
    }
}

/// An in-memory connection: reads the request, then (in later reads, as a browser sends its
/// frames only after the server's answer) the input; writes go nowhere.
struct Duplex {
    request: Cursor<&'static [u8]>,
    input: Cursor<Vec<u8>>,
}

impl Read for Duplex {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self.request.read(buf)? {
            0 => self.input.read(buf),
            n => Ok(n),
        }
    }
}

impl Write for Duplex {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A browser's upgrade request to the link, as Chromium sends it.
pub const UPGRADE: &[u8] = b"GET /link HTTP/1.1\r\nHost: 127.0.0.1:8443\r\nConnection: Upgrade\r\n\
Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n";

fn websocket(data: &[u8]) {
    let stream = Duplex { request: Cursor::new(UPGRADE), input: Cursor::new(data.to_vec()) };
    let mut ws =
        match tungstenite::accept_with_config(stream, Some(holospray_headset::server::ws_config()))
        {
            Ok(ws) => ws,
            Err(e) => panic!("the upgrade request was refused: {e}"),
        };
    for _ in 0..10_000 {
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) => {
                let _ = holospray_headset::protocol::parse_client(t.as_str());
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
}

fn headset_message(data: &[u8]) {
    use holospray_headset::protocol::{self, ClientMessage};
    let Ok(text) = std::str::from_utf8(data) else { return };
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    match protocol::parse_client(text) {
        Ok(ClientMessage::Pose { t, p, q }) => {
            assert!(t.is_finite() && finite(&p) && finite(&q), "{t} {p:?} {q:?}")
        }
        Ok(ClientMessage::Anchor { p, q, .. }) => assert!(finite(&p) && finite(&q)),
        Ok(ClientMessage::Clock { t, .. }) => assert!(t.is_finite()),
        Ok(_) | Err(_) => {}
    }
}

fn mcap(data: &[u8]) {
    if let Ok(rec) = holospray_record::Recording::read(data) {
        let _ = rec.final_doses();
        let _ = rec.is_complete();
    }
}

fn poses_csv(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    if let Ok((headset, mocap)) = holospray_calibration::poses_csv::read(&text) {
        for s in headset.iter().chain(&mocap) {
            assert!(s.t.is_finite());
            let n = s.pose.rotation.quaternion().norm();
            assert!((n - 1.0).abs() < 1e-9, "rotation of norm {n}");
            assert!(s.pose.translation.vector.iter().all(|v| v.is_finite()));
        }
        for stream in [&headset, &mocap] {
            assert!(stream.windows(2).all(|w| w[0].t <= w[1].t), "not sorted by time");
        }
        // What it read, written and read again, is what it read.
        let again = holospray_calibration::poses_csv::write(&headset, &mocap);
        let (h2, m2) = holospray_calibration::poses_csv::read(&again).expect("its own file");
        for (a, b) in headset.iter().chain(&mocap).zip(h2.iter().chain(&m2)) {
            assert_eq!(a.t.to_bits(), b.t.to_bits());
            assert_eq!(a.pose.translation, b.pose.translation);
            assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-7);
        }
        assert_eq!((h2.len(), m2.len()), (headset.len(), mocap.len()));
    }
}

fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(c) = holospray::config::Config::from_toml_str(text) {
        let dt = c.dt();
        assert!(dt.is_finite() && dt > 0.0, "step {dt}");
    }
}

fn mask_png(data: &[u8]) {
    use holospray::domain::mask::TargetMask;
    let Some((&size, png)) = data.split_first() else { return };
    // Atlas sides the program uses: 16 … 256 (a few shapes, for the aspect check).
    let (w, h) = match size % 4 {
        0 => (64, 64),
        1 => (256, 256),
        2 => (16, 16),
        _ => (128, 64),
    };
    if let Ok(mask) = TargetMask::from_png(png, w, h) {
        let back = TargetMask::from_png(&mask.to_png(), w, h).expect("its own PNG");
        assert!((0..h).all(|y| (0..w).all(|x| back.is_target(x, y) == mask.is_target(x, y))));
    }
}

/// The atlas side the mesh targets build (small: the work is the mesh's, not the atlas's).
const MESH_ATLAS: u32 = 32;

fn surface(mesh: holospray::domain::mesh::SurfaceMesh) {
    let n = mesh.positions.len();
    assert_eq!(mesh.uvs.len(), n);
    assert!(mesh.triangles.iter().flatten().all(|&i| (i as usize) < n), "index out of range");
    if let Some(normals) = &mesh.normals {
        assert_eq!(normals.len(), n);
    }
    let _ = holospray::domain::surface::Surface::new(mesh, MESH_ATLAS);
}

fn mesh_obj(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    if let Ok(mesh) = holospray::domain::mesh_io::parse_obj(&text) {
        surface(mesh);
    }
}

fn mesh_gltf(data: &[u8]) {
    // No directory: a target must not read files (an external buffer is refused as missing).
    if let Ok(mesh) = holospray::domain::mesh_io::parse_gltf(data, None) {
        surface(mesh);
    }
}
