//! The headset link's messages, version 1 (plain Rust, no Bevy types). The same messages go
//! over every transport that can carry them; the WebSocket carries them as below (documented
//! in the crate README).
//!
//! Control messages are JSON text frames with a `"type"`; the bulky ones are binary frames
//! whose first byte is their kind:
//!
//! | from | message | frame |
//! |---|---|---|
//! | client | `hello {version, token}` | text, first; a wrong token closes the connection |
//! | client | `pose {t, p: [x,y,z], q: [x,y,z,w]}` | text: the viewer's pose in the headset's own frame, `t` on the client's clock (s) |
//! | client | `refresh {}` | text: send the whole texture again (after a gap in `seq`) |
//! | client | `clock {id, t}` | text: a clock probe, `t` on the client's clock (s); answered at once by the connection's thread |
//! | client | `anchor {uuid, p, q, restored}` | text, about once a second: the page's spatial anchor, its pose in the headset's frame; `restored` from an earlier session |
//! | client | `session {mode, blend, space, features, note}` | text: what the page entered (`mode` `null` when it cannot enter; `note` says why not the others) |
//! | server | `welcome {version, atlas: [w, h], session}` | text, after a good hello |
//! | server | mesh | binary: `0x01`, u32 vertex count n, u32 index count m, n×3 f32 positions, n×2 f32 uvs, m u32 indices (mannequin frame, metres) |
//! | server | texels | binary: `0x02`, u32 seq, u16 x, u16 y, u16 w, u16 h, w·h·3 bytes RGB (sRGB), row-major: the rectangle of the atlas that changed |
//! | server | `clock {id, t, server}` | text: the probe's `id` and `t` back, with the server's clock (s) when it answered |
//! | server | `poses {t, registered, mannequin, robot, nozzle, target}` | text: each body `{p, q, t, v, w}` in the headset's frame (through `T_ho⁻¹`) once `registered`, in the mocap frame before: `t` the time the pose is from on the server's clock (the one `clock` answers with), `v` its velocity (m/s) and `w` its angular velocity (rad/s), both in the same frame, for the client to carry the pose to its display time; `target` (the placement check's hologram: `{p, q, size: [x,y,z], number, of}`, the box's edges in metres) only while a target is shown |
//! | server | `poses … aim, gantry` | `aim` (`{aim, ring}`: the aim point and the footprint ring in the mannequin's frame) and `gantry` (`{offset, planned, travel}`) when the view shows them |
//! | server | `status {t, mode, phase, score, coverage, registered, prompt, line}` | text; `prompt`: what the wearer is asked to do now, when anything; `line`: the status line to show in view |
//!
//! All binary numbers little-endian. `seq` counts texel messages from 1 per connection; a
//! full refresh is a texel message covering the whole atlas.

use holospray::domain::dose_texture::CellRect;
use serde::{Deserialize, Serialize};

/// The protocol's version.
pub const VERSION: u32 = 1;

/// The largest message a client may send, bytes (a pose is ~150).
pub const MAX_CLIENT_MESSAGE: usize = 4096;

pub const KIND_MESH: u8 = 1;
pub const KIND_TEXELS: u8 = 2;

/// A pose: position (m) and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WirePose {
    pub p: [f32; 3],
    pub q: [f32; 4],
}

/// A tracked body's pose as the server sends it: the pose, the time it is from on the
/// server's clock, and its velocities (all in the frame of the pose), so that a client can
/// carry it to its display time: `p(t') = p + v·(t' − t)`, `q(t') = exp(w·(t' − t)/2)·q`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireBody {
    pub p: [f32; 3],
    pub q: [f32; 4],
    /// When the pose is from, server clock (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Linear velocity, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<[f32; 3]>,
    /// Angular velocity, rad/s (the axis times the rate, in the pose's frame of reference).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub w: Option<[f32; 3]>,
}

impl WireBody {
    /// The pose alone.
    #[must_use]
    pub fn pose(&self) -> WirePose {
        WirePose { p: self.p, q: self.q }
    }
}

/// Where the spray is aimed: the axis's hit on the mannequin and a ring of the spray's
/// footprint around it ([`holospray::domain::spray::SprayModel::footprint`]), in the
/// mannequin's frame (metres; drawn with the mannequin's pose), each point a few millimetres
/// off the surface toward the nozzle; `null` where a direction misses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireAim {
    pub aim: [f32; 3],
    pub ring: Vec<Option<[f32; 3]>>,
}

/// The gantry: its present offset and the one the mode plans, along the robot's +Y from the
/// gantry's centre, and its full travel (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireGantry {
    pub offset: f32,
    pub planned: f32,
    pub travel: f32,
}

/// What a page entered (or why it could not): the `session` message.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionReport {
    /// `immersive-ar`, `immersive-vr`, or none (it cannot enter).
    pub mode: Option<String>,
    /// The session's `environmentBlendMode` (`alpha-blend`, `additive`, `opaque`).
    #[serde(default)]
    pub blend: Option<String>,
    /// The reference space granted (`local-floor`, `local`).
    #[serde(default)]
    pub space: Option<String>,
    /// The optional features the session has (of those the page asked for).
    #[serde(default)]
    pub features: Vec<String>,
    /// Why not the others, in plain words.
    #[serde(default)]
    pub note: String,
}

impl std::fmt::Display for SessionReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.mode {
            None => write!(f, "cannot enter: {}", self.note),
            Some(mode) => {
                write!(f, "entered {mode}")?;
                if let Some(b) = &self.blend {
                    write!(f, " ({b})")?;
                }
                if let Some(s) = &self.space {
                    write!(f, " in {s}")?;
                }
                if !self.features.is_empty() {
                    write!(f, ", with {}", self.features.join(", "))?;
                }
                if !self.note.is_empty() {
                    write!(f, "; {}", self.note)?;
                }
                Ok(())
            }
        }
    }
}

/// The placement check's target hologram: the object's box at a pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireTarget {
    pub p: [f32; 3],
    pub q: [f32; 4],
    /// Edge lengths, metres.
    pub size: [f32; 3],
    /// The target's number from 1, of how many.
    pub number: usize,
    pub of: usize,
}

/// What a client sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    Hello {
        version: u32,
        token: String,
    },
    Pose {
        t: f64,
        p: [f32; 3],
        q: [f32; 4],
    },
    Refresh {},
    Clock {
        id: u32,
        t: f64,
    },
    Session(SessionReport),
    /// The page's spatial anchor: its persistent id and its pose in the headset's frame now;
    /// `restored`: from an earlier session (else made in this one).
    Anchor {
        uuid: String,
        p: [f32; 3],
        q: [f32; 4],
        restored: bool,
    },
}

/// Why a client's message was refused (the connection is closed with this as the reason).
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    TooLarge(usize),
    Binary,
    Malformed(String),
    NotFinite,
    TooLong,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::TooLarge(n) => {
                write!(f, "message of {n} bytes, over the limit of {MAX_CLIENT_MESSAGE}")
            }
            Refusal::Binary => f.write_str("clients send text messages only"),
            Refusal::Malformed(e) => write!(f, "malformed or unknown message: {e}"),
            Refusal::NotFinite => f.write_str("a pose with a non-finite number"),
            Refusal::TooLong => f.write_str("a session report or anchor id of the wrong length"),
        }
    }
}

/// Parses a client's text message (limits checked; a pose must be finite with a quaternion
/// of about unit length).
pub fn parse_client(text: &str) -> Result<ClientMessage, Refusal> {
    if text.len() > MAX_CLIENT_MESSAGE {
        return Err(Refusal::TooLarge(text.len()));
    }
    let m: ClientMessage = serde_json::from_str(text).map_err(|e| {
        // Keep the reason short: it goes into a close frame (≤ 123 bytes).
        let mut s = e.to_string();
        s.truncate(80);
        Refusal::Malformed(s)
    })?;
    match &m {
        ClientMessage::Pose { t, p, q } => {
            let finite = t.is_finite() && p.iter().chain(q).all(|x| x.is_finite());
            let norm = q.iter().map(|x| x * x).sum::<f32>().sqrt();
            if !finite || !(0.5..2.0).contains(&norm) {
                return Err(Refusal::NotFinite);
            }
        }
        ClientMessage::Clock { t, .. } if !t.is_finite() => return Err(Refusal::NotFinite),
        ClientMessage::Anchor { uuid, p, q, .. } => {
            let norm = q.iter().map(|x| x * x).sum::<f32>().sqrt();
            if !p.iter().chain(q).all(|x| x.is_finite()) || !(0.5..2.0).contains(&norm) {
                return Err(Refusal::NotFinite);
            }
            if uuid.is_empty() || uuid.len() > 64 {
                return Err(Refusal::TooLong);
            }
        }
        ClientMessage::Session(s) => {
            let short = |x: &Option<String>| x.as_ref().is_none_or(|x| x.len() <= 32);
            if !(short(&s.mode) && short(&s.blend) && short(&s.space))
                || s.features.len() > 16
                || s.features.iter().any(|f| f.len() > 32)
                || s.note.len() > 512
            {
                return Err(Refusal::TooLong);
            }
        }
        _ => {}
    }
    Ok(m)
}

/// What the server sends as text.
// Made, serialised and dropped one at a time (a client keeps two): the size is no matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    Welcome {
        version: u32,
        atlas: [u32; 2],
        session: String,
    },
    Poses {
        t: f64,
        registered: bool,
        #[serde(skip_serializing_if = "Option::is_none")]
        mannequin: Option<WireBody>,
        #[serde(skip_serializing_if = "Option::is_none")]
        robot: Option<WireBody>,
        #[serde(skip_serializing_if = "Option::is_none")]
        nozzle: Option<WireBody>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target: Option<WireTarget>,
        /// The aim point and footprint ring (`view.aim_ring`), while the nozzle is tracked
        /// and aimed at the mannequin.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        aim: Option<WireAim>,
        /// The gantry's planned offset (`view.gantry_plan`), for a mode that moves it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gantry: Option<WireGantry>,
    },
    Status {
        t: f64,
        mode: String,
        phase: String,
        score: f64,
        coverage: f64,
        registered: bool,
        /// What the wearer is asked to do now (`HeadsetPrompt`), when anything.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        prompt: Option<String>,
        /// The status line to show in view (`view.status`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        line: Option<String>,
    },
    /// The answer to a client's `clock` probe: its `id` and `t`, and the server's clock.
    Clock {
        id: u32,
        t: f64,
        server: f64,
    },
}

impl ServerMessage {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// The mesh message.
pub fn encode_mesh(positions: &[[f32; 3]], uvs: &[[f32; 2]], indices: &[u32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(9 + positions.len() * 20 + indices.len() * 4);
    out.push(KIND_MESH);
    out.extend_from_slice(&(positions.len() as u32).to_le_bytes());
    out.extend_from_slice(&(indices.len() as u32).to_le_bytes());
    for p in positions {
        for x in p {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    for uv in uvs.iter().take(positions.len()) {
        for x in uv {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    for i in indices {
        out.extend_from_slice(&i.to_le_bytes());
    }
    out
}

/// A texel rectangle: `rgb` is `w·h·3` bytes, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct TexelRect {
    pub seq: u32,
    pub x: u16,
    pub y: u16,
    pub w: u16,
    pub h: u16,
    pub rgb: Vec<u8>,
}

impl TexelRect {
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(13 + self.rgb.len());
        out.push(KIND_TEXELS);
        out.extend_from_slice(&self.seq.to_le_bytes());
        for v in [self.x, self.y, self.w, self.h] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.rgb);
        out
    }

    /// Parses a texel message (what a client does; the tests use it).
    pub fn decode(b: &[u8]) -> Option<Self> {
        if b.len() < 13 || b[0] != KIND_TEXELS {
            return None;
        }
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let seq = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
        let (x, y, w, h) = (u16_at(5), u16_at(7), u16_at(9), u16_at(11));
        let rgb = b[13..].to_vec();
        (rgb.len() == w as usize * h as usize * 3).then_some(Self { seq, x, y, w, h, rgb })
    }
}

/// A mesh message, decoded.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshMessage {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub indices: Vec<u32>,
}

/// Parses a mesh message (what a client does); `None` if it is not one or its lengths do not
/// add up.
pub fn decode_mesh(b: &[u8]) -> Option<MeshMessage> {
    if b.len() < 9 || b[0] != KIND_MESH {
        return None;
    }
    let word = |i: usize| -> [u8; 4] { [b[i], b[i + 1], b[i + 2], b[i + 3]] };
    let n = u32::from_le_bytes(word(1)) as usize;
    let m = u32::from_le_bytes(word(5)) as usize;
    let expected = n.checked_mul(20).and_then(|x| x.checked_add(m.checked_mul(4)?))?;
    if b.len() != 9 + expected {
        return None;
    }
    let f = |i: usize| f32::from_le_bytes(word(i));
    let positions = (0..n).map(|k| 9 + 12 * k).map(|o| [f(o), f(o + 4), f(o + 8)]).collect();
    let uvs_at = 9 + 12 * n;
    let uvs = (0..n).map(|k| uvs_at + 8 * k).map(|o| [f(o), f(o + 4)]).collect();
    let idx_at = uvs_at + 8 * n;
    let indices = (0..m).map(|k| u32::from_le_bytes(word(idx_at + 4 * k))).collect();
    let mesh = MeshMessage { positions, uvs, indices };
    mesh.indices.iter().all(|&i| (i as usize) < n).then_some(mesh)
}

/// What a client holds of the scene, built from the server's messages alone: the reference
/// client in Rust (the page does the same in JavaScript). The simulated headset keeps one,
/// and the tests read a real connection into one.
#[derive(Debug, Clone, Default)]
pub struct ClientView {
    /// From the welcome: the protocol version, the atlas size, the session name.
    pub version: Option<u32>,
    pub atlas: [u32; 2],
    pub session: String,
    pub mesh: Option<MeshMessage>,
    /// The atlas as the client has it, RGB row-major (`atlas` w × h).
    pub rgb: Vec<u8>,
    /// The last texel message's `seq`, texel messages received, gaps seen.
    pub seq: u32,
    pub texel_messages: u64,
    pub gaps: u64,
    /// The last `poses` and `status` messages.
    pub poses: Option<ServerMessage>,
    pub status: Option<ServerMessage>,
}

impl ClientView {
    /// A text message. An unknown or malformed one is an error (the client's own, not the
    /// server's: it says what it could not read).
    pub fn text(&mut self, text: &str) -> Result<(), String> {
        let m: ServerMessage = serde_json::from_str(text)
            .map_err(|e| format!("unreadable server message ({e}): {text:.80}"))?;
        match &m {
            ServerMessage::Welcome { version, atlas, session } => {
                self.version = Some(*version);
                self.atlas = *atlas;
                self.session = session.clone();
                self.rgb = vec![0; atlas[0] as usize * atlas[1] as usize * 3];
                self.seq = 0;
            }
            ServerMessage::Poses { .. } => self.poses = Some(m),
            ServerMessage::Status { .. } => self.status = Some(m),
            ServerMessage::Clock { .. } => {}
        }
        Ok(())
    }

    /// A binary message. `Ok(true)`: a texel message after a gap in `seq` (ask for a
    /// refresh).
    pub fn binary(&mut self, b: &[u8]) -> Result<bool, String> {
        match b.first() {
            Some(&KIND_MESH) => {
                self.mesh = Some(decode_mesh(b).ok_or("a mesh message whose lengths are wrong")?);
                Ok(false)
            }
            Some(&KIND_TEXELS) => {
                let r = TexelRect::decode(b).ok_or("a texel message whose size is wrong")?;
                let [aw, ah] = self.atlas;
                let (x, y, w, h) = (r.x as u32, r.y as u32, r.w as u32, r.h as u32);
                if x + w > aw || y + h > ah {
                    return Err(format!(
                        "texels {w}×{h} at ({x}, {y}) outside the {aw}×{ah} atlas"
                    ));
                }
                let full = (x, y, w, h) == (0, 0, aw, ah);
                let gap = self.seq != 0 && r.seq != self.seq.wrapping_add(1) && !full;
                self.gaps += gap as u64;
                self.seq = r.seq;
                self.texel_messages += 1;
                for row in 0..h {
                    let dst = (((y + row) * aw + x) * 3) as usize;
                    let src = (row * w * 3) as usize;
                    self.rgb[dst..dst + (w * 3) as usize]
                        .copy_from_slice(&r.rgb[src..src + (w * 3) as usize]);
                }
                Ok(gap)
            }
            Some(k) => Err(format!("a binary message of unknown kind {k}")),
            None => Err("an empty binary message".into()),
        }
    }

    /// The pose of `which` (`mannequin`, `robot`, `nozzle`) in the last `poses`, with whether
    /// the poses were in the headset's frame (registered).
    pub fn pose(&self, which: &str) -> Option<(WirePose, bool)> {
        let Some(ServerMessage::Poses { registered, mannequin, robot, nozzle, .. }) = &self.poses
        else {
            return None;
        };
        let p = match which {
            "mannequin" => mannequin,
            "robot" => robot,
            "nozzle" => nozzle,
            _ => &None,
        };
        p.map(|p| (p.pose(), *registered))
    }
}

/// The rectangle `rect` of an RGB image `width` texels wide.
pub fn cut_rect(rgb: &[u8], width: u32, rect: CellRect, seq: u32) -> TexelRect {
    let CellRect { x, y, width: w, height: h } = rect;
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for row in y..y + h {
        let start = ((row * width + x) * 3) as usize;
        out.extend_from_slice(&rgb[start..start + (w * 3) as usize]);
    }
    TexelRect { seq, x: x as u16, y: y as u16, w: w as u16, h: h as u16, rgb: out }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn client_messages_parse_and_bad_ones_are_refused_with_a_reason() {
        let hello = parse_client(r#"{"type":"hello","version":1,"token":"abc"}"#).unwrap();
        assert_eq!(hello, ClientMessage::Hello { version: 1, token: "abc".into() });
        let pose = parse_client(r#"{"type":"pose","t":1.5,"p":[0,1.6,0],"q":[0,0,0,1]}"#).unwrap();
        assert_eq!(
            pose,
            ClientMessage::Pose { t: 1.5, p: [0.0, 1.6, 0.0], q: [0.0, 0.0, 0.0, 1.0] }
        );
        assert_eq!(parse_client(r#"{"type":"refresh"}"#).unwrap(), ClientMessage::Refresh {});
        for bad in [
            r#"{"type":"teleport"}"#,
            r#"{"type":"pose","t":1,"p":[0,0],"q":[0,0,0,1]}"#,
            r#"{"type":"hello","version":1,"token":"a","extra":1}"#,
            "not json",
            "",
        ] {
            assert!(matches!(parse_client(bad), Err(Refusal::Malformed(_))), "{bad}");
        }
        let clock = parse_client(r#"{"type":"clock","id":7,"t":12.5}"#).unwrap();
        assert_eq!(clock, ClientMessage::Clock { id: 7, t: 12.5 });
        let session = parse_client(
            r#"{"type":"session","mode":"immersive-vr","blend":"additive","space":"local",
                "features":["anchors"],"note":"immersive-ar not offered"}"#,
        )
        .unwrap();
        let ClientMessage::Session(s) = &session else { panic!("{session:?}") };
        assert_eq!(
            s.to_string(),
            "entered immersive-vr (additive) in local, with anchors; immersive-ar not offered"
        );
        let cannot = parse_client(r#"{"type":"session","mode":null,"note":"no WebXR"}"#).unwrap();
        let ClientMessage::Session(s) = &cannot else { panic!("{cannot:?}") };
        assert_eq!(s.to_string(), "cannot enter: no WebXR");
        let long = format!(r#"{{"type":"session","mode":null,"note":"{}"}}"#, "x".repeat(600));
        assert_eq!(parse_client(&long), Err(Refusal::TooLong));
        assert!(matches!(
            parse_client(r#"{"type":"session","mode":null,"colour":1}"#),
            Err(Refusal::Malformed(_))
        ));
        let anchor =
            r#"{"type":"anchor","uuid":"ab-12","p":[0,1,0],"q":[0,0,0,1],"restored":true}"#;
        assert!(matches!(parse_client(anchor), Ok(ClientMessage::Anchor { restored: true, .. })));
        let no_id = r#"{"type":"anchor","uuid":"","p":[0,1,0],"q":[0,0,0,1],"restored":true}"#;
        assert_eq!(parse_client(no_id), Err(Refusal::TooLong));
        let zero_q = r#"{"type":"pose","t":1,"p":[0,0,0],"q":[0,0,0,0]}"#;
        assert_eq!(parse_client(zero_q), Err(Refusal::NotFinite));
        let big = format!(r#"{{"type":"hello","version":1,"token":"{}"}}"#, "x".repeat(5000));
        assert!(matches!(parse_client(&big), Err(Refusal::TooLarge(_))));
        // The reasons fit a WebSocket close frame (123 bytes).
        for r in [Refusal::Malformed("x".repeat(80)), Refusal::TooLarge(99999), Refusal::Binary] {
            assert!(r.to_string().len() <= 123, "{r}");
        }
    }

    #[test]
    fn texel_rects_round_trip_and_cut_the_right_bytes() {
        // A 4 × 3 image whose texel (x, y) holds (x, y, 7).
        let width = 4;
        let rgb: Vec<u8> =
            (0..3).flat_map(|y| (0..4).flat_map(move |x| [x as u8, y as u8, 7])).collect();
        let r = cut_rect(&rgb, width, CellRect { x: 1, y: 1, width: 2, height: 2 }, 9);
        assert_eq!(r.rgb, vec![1, 1, 7, 2, 1, 7, 1, 2, 7, 2, 2, 7]);
        let bytes = r.encode();
        assert_eq!(bytes.len(), 13 + 12);
        assert_eq!(TexelRect::decode(&bytes), Some(r));
        assert_eq!(TexelRect::decode(&bytes[..20]), None, "short");
        assert_eq!(TexelRect::decode(&[]), None);
    }

    #[test]
    fn the_mesh_message_has_the_documented_layout() {
        let b = encode_mesh(
            &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            &[[0.5, 0.25], [1.0, 0.0]],
            &[0, 1, 1],
        );
        assert_eq!(b[0], KIND_MESH);
        assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(b[5..9].try_into().unwrap()), 3);
        assert_eq!(b.len(), 9 + 2 * 12 + 2 * 8 + 3 * 4);
        assert_eq!(f32::from_le_bytes(b[9..13].try_into().unwrap()), 1.0);
        assert_eq!(f32::from_le_bytes(b[33..37].try_into().unwrap()), 0.5, "uvs after positions");
        assert_eq!(u32::from_le_bytes(b[b.len() - 4..].try_into().unwrap()), 1);
        let m = decode_mesh(&b).unwrap();
        assert_eq!(m.positions[1], [4.0, 5.0, 6.0]);
        assert_eq!(m.uvs[0], [0.5, 0.25]);
        assert_eq!(m.indices, vec![0, 1, 1]);
        assert_eq!(decode_mesh(&b[..b.len() - 1]), None, "short");
        let mut bad = b.clone();
        bad[b.len() - 4] = 2; // index 2 of 2 vertices
        assert_eq!(decode_mesh(&bad), None, "index out of range");
        let mut huge = b.clone();
        huge[1..5].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(decode_mesh(&huge), None, "lengths that overflow");
    }

    #[test]
    fn the_reference_client_applies_texels_and_sees_gaps() {
        let mut v = ClientView::default();
        v.text(r#"{"type":"welcome","version":1,"atlas":[4,3],"session":"s"}"#).unwrap();
        let rgb: Vec<u8> = (0..36).collect();
        let full = cut_rect(&rgb, 4, CellRect::whole(4, 3), 1).encode();
        assert_eq!(v.binary(&full), Ok(false));
        assert_eq!(v.rgb, rgb);
        let patch = TexelRect { seq: 2, x: 3, y: 2, w: 1, h: 1, rgb: vec![9, 9, 9] };
        assert_eq!(v.binary(&patch.encode()), Ok(false));
        assert_eq!(&v.rgb[33..36], &[9, 9, 9]);
        let skipped = TexelRect { seq: 4, ..patch.clone() };
        assert_eq!(v.binary(&skipped.encode()), Ok(true), "seq 3 never came");
        let refresh = cut_rect(&rgb, 4, CellRect::whole(4, 3), 5).encode();
        assert_eq!(v.binary(&refresh), Ok(false));
        assert_eq!((v.gaps, v.texel_messages, v.rgb.clone()), (1, 4, rgb));
        let outside = TexelRect { seq: 6, x: 3, y: 2, w: 2, h: 1, rgb: vec![0; 6] };
        assert!(v.binary(&outside.encode()).unwrap_err().contains("outside"));
        assert!(v.binary(&[7, 1]).is_err());
        assert!(v.text("{\"type\":\"nope\"}").is_err());
        v.text(
            r#"{"type":"poses","t":1.0,"registered":true,"nozzle":{"p":[1,2,3],"q":[0,0,0,1]}}"#,
        )
        .unwrap();
        assert_eq!(v.pose("nozzle").map(|(p, r)| (p.p, r)), Some(([1.0, 2.0, 3.0], true)));
        assert_eq!(v.pose("robot"), None);
        // A body with its time and velocities; the clock answer is read and kept out of view.
        v.text(
            r#"{"type":"poses","t":2.0,"registered":false,
                "robot":{"p":[0,0,0],"q":[0,0,0,1],"t":10.25,"v":[0.5,0,0],"w":[0,0,1]}}"#,
        )
        .unwrap();
        let Some(ServerMessage::Poses { robot: Some(r), .. }) = &v.poses else { panic!() };
        assert_eq!((r.t, r.v, r.w), (Some(10.25), Some([0.5, 0.0, 0.0]), Some([0.0, 0.0, 1.0])));
        v.text(r#"{"type":"clock","id":3,"t":1.0,"server":5.0}"#).unwrap();
        let answer = ServerMessage::Clock { id: 3, t: 1.0, server: 5.0 }.to_json();
        assert_eq!(answer, r#"{"type":"clock","id":3,"t":1.0,"server":5.0}"#);
    }
}
