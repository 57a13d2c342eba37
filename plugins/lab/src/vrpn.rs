//! The VRPN wire protocol, client side, as far as trackers need it (plain Rust, no Bevy
//! types). Written from VRPN's `Format_Of_Protocol.txt` and `vrpn_Connection.C`
//! (`marshall_message`, `getOneTCPMessage`, `write_vrpn_cookie`, the description packers) and
//! `vrpn_Tracker.C` (`encode_to`):
//!
//! - On connecting, each side sends a 24-byte cookie: `"vrpn: ver. 07.38  L"` (`L` the remote
//!   log mode, `'0'`), NUL-padded. Versions agree when everything up to the last `.` matches.
//! - Then messages, all integers big-endian: a 24-byte header (`u32` length = 24 + payload
//!   length, unpadded; `u32` seconds, `u32` microseconds; `i32` sender; `i32` type; `u32`
//!   sequence number, which is padding to the receiver), then the payload padded with zeros to
//!   a multiple of 8.
//! - Negative types are the connection's own: −1 a sender description, −2 a type description
//!   (the id described is in the header's sender field; the payload is `u32` n, then n bytes
//!   of name with its NUL), −3 the UDP port to use, −4 logging. Ids of senders and types are
//!   the sender's own, so the client maps them by name.
//! - `"vrpn_Tracker Pos_Quat"`: `i32` sensor, `i32` (the sensor again, padding), 3 × `f64`
//!   position, 4 × `f64` quaternion (x, y, z, w), 64 bytes; the header's time is the report's.
//!
//! A client that never sends a UDP description gets everything over the TCP connection (the
//! server's endpoint sends over UDP only to a peer that described a UDP port).

/// The cookie this client sends (VRPN 07.38; any 07.xx server accepts it).
pub const COOKIE: &[u8; 24] = b"vrpn: ver. 07.38  0\0\0\0\0\0";
/// Bytes of a cookie.
pub const COOKIE_LEN: usize = 24;
/// Bytes of a message header.
pub const HEADER_LEN: usize = 24;
/// The largest payload accepted (VRPN's own buffers are 64 KiB).
pub const MAX_PAYLOAD: usize = 65_536;

pub const SENDER_DESCRIPTION: i32 = -1;
pub const TYPE_DESCRIPTION: i32 = -2;
/// The type name of tracker pose reports.
pub const POS_QUAT: &str = "vrpn_Tracker Pos_Quat";

/// Checks a peer's cookie: a VRPN 07 connection (the major version must match).
pub fn check_cookie(c: &[u8]) -> Result<(), String> {
    let text: String = c.iter().take_while(|&&b| b != 0).map(|&b| b as char).collect();
    if c.len() < COOKIE_LEN || !text.starts_with("vrpn: ver. 07.") {
        return Err(format!(
            "not a VRPN 07 server (it said {:?}): is this the mocap's VRPN port (3883)?",
            text.chars().take(24).collect::<String>()
        ));
    }
    Ok(())
}

/// One message off the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// The header's time, seconds (sender's clock).
    pub t: f64,
    pub sender: i32,
    pub kind: i32,
    pub payload: Vec<u8>,
}

/// Why a stream cannot be read on (the connection is then dropped and made again).
#[derive(Debug, Clone, PartialEq)]
pub enum StreamError {
    BadLength(u32),
    BadCookie(String),
}

impl std::fmt::Display for StreamError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StreamError::BadLength(n) => write!(
                f,
                "a message header says {n} bytes (not 24 + at most {MAX_PAYLOAD}): the stream is \
                 out of step"
            ),
            StreamError::BadCookie(e) => f.write_str(e),
        }
    }
}

/// Splits a byte stream into the cookie and then messages, however the bytes arrive.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    cookie_seen: bool,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds bytes read from the socket.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole message, `Ok(None)` until enough bytes are there.
    pub fn next_message(&mut self) -> Result<Option<Message>, StreamError> {
        if !self.cookie_seen {
            if self.buf.len() < COOKIE_LEN {
                return Ok(None);
            }
            check_cookie(&self.buf[..COOKIE_LEN]).map_err(StreamError::BadCookie)?;
            self.buf.drain(..COOKIE_LEN);
            self.cookie_seen = true;
        }
        if self.buf.len() < HEADER_LEN {
            return Ok(None);
        }
        let u32_at = |i: usize| {
            u32::from_be_bytes([self.buf[i], self.buf[i + 1], self.buf[i + 2], self.buf[i + 3]])
        };
        let len = u32_at(0);
        if (len as usize) < HEADER_LEN || len as usize - HEADER_LEN > MAX_PAYLOAD {
            return Err(StreamError::BadLength(len));
        }
        let payload_len = len as usize - HEADER_LEN;
        let padded = payload_len.div_ceil(8) * 8;
        if self.buf.len() < HEADER_LEN + padded {
            return Ok(None);
        }
        // On the nanosecond grid (what a recording stores gives the same f64 back).
        let ns = u32_at(4) as i64 * 1_000_000_000 + u32_at(8).min(999_999) as i64 * 1000;
        let t = holospray::components::seconds_from_ns(ns);
        let (sender, kind) = (u32_at(12) as i32, u32_at(16) as i32);
        let payload = self.buf[HEADER_LEN..HEADER_LEN + payload_len].to_vec();
        self.buf.drain(..HEADER_LEN + padded);
        Ok(Some(Message { t, sender, kind, payload }))
    }
}

/// The name in a sender or type description; `None` if the payload is not one.
pub fn description_name(payload: &[u8]) -> Option<String> {
    let n = u32::from_be_bytes(payload.get(..4)?.try_into().ok()?) as usize;
    let name = payload.get(4..4 + n)?;
    let name = name.strip_suffix(&[0]).unwrap_or(name);
    (!name.is_empty() && name.len() < 128 && !name.contains(&0))
        .then(|| String::from_utf8_lossy(name).into_owned())
}

/// A tracker report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosQuat {
    pub sensor: i32,
    pub p: [f64; 3],
    /// x, y, z, w.
    pub q: [f64; 4],
}

/// Decodes a `Pos_Quat` payload; `None` if it is not 64 bytes or more.
pub fn pos_quat(payload: &[u8]) -> Option<PosQuat> {
    if payload.len() < 64 {
        return None;
    }
    let f = |i: usize| f64::from_be_bytes(payload[i..i + 8].try_into().unwrap_or([0; 8]));
    let sensor = i32::from_be_bytes(payload[0..4].try_into().ok()?);
    Some(PosQuat { sensor, p: [f(8), f(16), f(24)], q: [f(32), f(40), f(48), f(56)] })
}

/// The most senders, and the most types, a connection's server may name: a capture system
/// with a thousand rigid bodies is far beyond a lab's; a stream that describes ever new ids
/// would otherwise grow the maps for as long as it runs. Names past it are not kept (their
/// reports are passed over, as a sender never described).
pub const MAX_NAMES: usize = 1024;

/// Names the server's senders and types as it describes them, and reads its tracker reports.
#[derive(Debug, Default, Clone)]
pub struct Names {
    senders: std::collections::HashMap<i32, String>,
    types: std::collections::HashMap<i32, String>,
}

/// What a message meant.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A tracker report from the device named `device`.
    Report { device: String, t: f64, report: PosQuat },
    /// A message this client does not use (descriptions, other types, reports from senders
    /// not yet described).
    Other,
}

impl Names {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn handle(&mut self, m: &Message) -> Event {
        match m.kind {
            SENDER_DESCRIPTION => {
                if let Some(n) = description_name(&m.payload) {
                    named(&mut self.senders, m.sender, n);
                }
                Event::Other
            }
            TYPE_DESCRIPTION => {
                if let Some(n) = description_name(&m.payload) {
                    named(&mut self.types, m.sender, n);
                }
                Event::Other
            }
            k if k >= 0 && self.types.get(&k).is_some_and(|n| n == POS_QUAT) => {
                match (self.senders.get(&m.sender), pos_quat(&m.payload)) {
                    (Some(device), Some(report)) => {
                        Event::Report { device: device.clone(), t: m.t, report }
                    }
                    _ => Event::Other,
                }
            }
            _ => Event::Other,
        }
    }
}

/// Keeps `id`'s name, up to [`MAX_NAMES`] ids (an id already named may be named again).
fn named(map: &mut std::collections::HashMap<i32, String>, id: i32, name: String) {
    if map.len() < MAX_NAMES || map.contains_key(&id) {
        map.insert(id, name);
    }
}

pub use holospray::config::Up;

/// The farthest a report may put a body from the motion capture's origin, metres, on any axis.
/// A capture volume is a room; a coordinate of 10⁶ m or 10³⁰⁰ m is a broken stream, and
/// rotating it into the world frame could overflow to infinity (found by the `vrpn` fuzz
/// target).
pub const MAX_POSITION_M: f64 = 1000.0;

/// A report in the world frame: `world_T_body = C · mocap_T_body · C⁻¹ · offset`; `None` for a
/// report with a number that is not finite, a position beyond [`MAX_POSITION_M`] or a
/// quaternion far from unit length.
pub fn to_world(
    up: Up,
    p: [f64; 3],
    q: [f64; 4],
    offset: &nalgebra::Isometry3<f64>,
) -> Option<nalgebra::Isometry3<f64>> {
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
    if !p.iter().chain(&q).all(|x| x.is_finite()) || p.iter().any(|x| x.abs() > MAX_POSITION_M) {
        return None;
    }
    let raw = Quaternion::new(q[3], q[0], q[1], q[2]);
    let n = raw.norm();
    if !(0.5..2.0).contains(&n) {
        return None;
    }
    let pose = Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::new_normalize(raw),
    );
    let c = match up {
        Up::Y => return Some(pose * offset),
        Up::Z => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2),
        ),
    };
    Some(c * pose * c.inverse() * offset)
}

/// Drops reports that cannot be a rigid body's motion: faster than `max_speed` (m/s) or
/// turning faster than `max_turn` (rad/s) since the last report kept. After a gap of
/// `relock_s` without a kept report, the next one is kept whatever it is (the body was lost
/// and found again elsewhere).
#[derive(Debug, Clone)]
pub struct JumpFilter {
    pub max_speed: f64,
    pub max_turn: f64,
    pub relock_s: f64,
    last: Option<(f64, nalgebra::Isometry3<f64>)>,
    pub dropped: u64,
}

impl JumpFilter {
    pub fn new(max_speed: f64, max_turn: f64, relock_s: f64) -> Self {
        Self { max_speed, max_turn, relock_s, last: None, dropped: 0 }
    }

    /// Forgets the last report kept: the next one is kept whatever it is. For a new connection,
    /// whose clock may have started again (a restarted server), so that its reports are not
    /// all dropped as coming before the old connection's last one.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Whether to keep the report at `t` (source clock).
    pub fn keep(&mut self, t: f64, pose: &nalgebra::Isometry3<f64>) -> bool {
        if let Some((t0, p0)) = self.last {
            let dt = t - t0;
            if dt <= 0.0 {
                // Not after the last one: out of order or repeated.
                self.dropped += 1;
                return false;
            }
            if dt < self.relock_s {
                let d = (pose.translation.vector - p0.translation.vector).norm();
                let a = (p0.rotation.inverse() * pose.rotation).angle();
                // A little slack for the mocap's own noise between close samples.
                if d > self.max_speed * dt + 0.002 || a > self.max_turn * dt + 0.01 {
                    self.dropped += 1;
                    return false;
                }
            }
        }
        self.last = Some((t, *pose));
        true
    }
}

pub use holospray::domain::clock_sync::ClockSync;

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes as a VRPN server writes them (laid out by hand from `marshall_message`).
    fn message(t: (u32, u32), sender: i32, kind: i32, payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&(24 + payload.len() as u32).to_be_bytes());
        b.extend_from_slice(&t.0.to_be_bytes());
        b.extend_from_slice(&t.1.to_be_bytes());
        b.extend_from_slice(&sender.to_be_bytes());
        b.extend_from_slice(&kind.to_be_bytes());
        b.extend_from_slice(&7u32.to_be_bytes()); // sequence number
        b.extend_from_slice(payload);
        while b.len() % 8 != 0 {
            b.push(0);
        }
        b
    }

    fn description(name: &str) -> Vec<u8> {
        let mut p = ((name.len() + 1) as u32).to_be_bytes().to_vec();
        p.extend_from_slice(name.as_bytes());
        p.push(0);
        p
    }

    #[test]
    fn the_cookie_is_vrpn_07s_and_others_are_refused() {
        assert_eq!(&COOKIE[..19], b"vrpn: ver. 07.38  0");
        assert_eq!(COOKIE.len(), 16 + 8, "vrpn_MAGICLEN + vrpn_ALIGN");
        check_cookie(b"vrpn: ver. 07.35  0\0\0\0\0\0").unwrap();
        let e = check_cookie(b"vrpn: ver. 06.01  0\0\0\0\0\0").unwrap_err();
        assert!(e.contains("not a VRPN 07 server"), "{e}");
        assert!(check_cookie(b"HTTP/1.1 400 Bad Request").is_err());
    }

    #[test]
    fn messages_split_however_the_bytes_arrive_and_reports_decode() {
        let mut stream = b"vrpn: ver. 07.35  0\0\0\0\0\0".to_vec();
        stream.extend(message((1, 0), 4, SENDER_DESCRIPTION, &description("Robot")));
        stream.extend(message((1, 0), 9, TYPE_DESCRIPTION, &description(POS_QUAT)));
        stream.extend(message((1, 0), 2, TYPE_DESCRIPTION, &description("vrpn_Tracker Velocity")));
        let mut report = Vec::new();
        report.extend_from_slice(&3i32.to_be_bytes());
        report.extend_from_slice(&3i32.to_be_bytes());
        for x in [
            0.5f64,
            1.25,
            -2.0,
            0.0,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        ] {
            report.extend_from_slice(&x.to_be_bytes());
        }
        assert_eq!(report.len(), 64);
        assert_eq!(pos_quat(&report[..63]), None, "short");
        stream.extend(message((1_700_000_000, 250_000), 4, 9, &report));
        stream.extend(message((1_700_000_000, 260_000), 4, 2, &[0; 40])); // a velocity
        // Fed one byte at a time.
        let (mut d, mut names, mut events) = (Decoder::new(), Names::new(), Vec::new());
        for b in &stream {
            d.push(&[*b]);
            while let Some(m) = d.next_message().unwrap() {
                events.push(names.handle(&m));
            }
        }
        let reports: Vec<_> = events.iter().filter(|e| **e != Event::Other).collect();
        assert_eq!(reports.len(), 1, "{events:?}");
        let Event::Report { device, t, report } = reports[0] else { unreachable!() };
        assert_eq!(device, "Robot");
        assert!((t - 1_700_000_000.25).abs() < 1e-6);
        assert_eq!(report.sensor, 3);
        assert_eq!(report.p, [0.5, 1.25, -2.0]);
        assert_eq!(report.q[3], std::f64::consts::FRAC_1_SQRT_2, "w last");
        // A length that cannot be: the stream is out of step.
        let mut d = Decoder::new();
        d.push(COOKIE);
        d.push(&[0, 0, 0, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(d.next_message(), Err(StreamError::BadLength(3)));
        assert_eq!(description_name(&[0, 0, 0, 200, b'x']), None, "a length past the end");
    }

    #[test]
    fn a_server_naming_ever_new_senders_is_kept_to_max_names() {
        let mut names = Names::new();
        let describe = |id: i32, name: &str| {
            let mut p = ((name.len() + 1) as u32).to_be_bytes().to_vec();
            p.extend_from_slice(name.as_bytes());
            p.push(0);
            Message { t: 0.0, sender: id, kind: SENDER_DESCRIPTION, payload: p }
        };
        for id in 0..(3 * MAX_NAMES as i32) {
            names.handle(&describe(id, &format!("body{id}")));
        }
        assert_eq!(names.senders.len(), MAX_NAMES);
        // One already named may be renamed.
        names.handle(&describe(5, "Robot"));
        assert_eq!(names.senders[&5], "Robot");
    }

    #[test]
    fn z_up_poses_turn_into_y_up_and_bad_ones_are_refused() {
        let id = nalgebra::Isometry3::identity();
        // Up in a Z-up system is up in holospray's; its y (forward, away) is holospray's −z.
        let w = to_world(Up::Z, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], &id).unwrap();
        assert!((w.translation.vector - nalgebra::Vector3::new(1.0, 3.0, -2.0)).norm() < 1e-12);
        assert!(w.rotation.angle() < 1e-12, "an unturned body stays unturned");
        // A body turned 90° about the mocap's up (z) is turned 90° about holospray's up (y).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let w = to_world(Up::Z, [0.0; 3], [0.0, 0.0, s, s], &id).unwrap();
        let axis = w.rotation.axis().unwrap();
        assert!(
            (axis.y - 1.0).abs() < 1e-9
                && (w.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-6
        );
        assert!(to_world(Up::Y, [f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], &id).is_none());
        assert!(to_world(Up::Y, [0.0; 3], [0.0; 4], &id).is_none(), "no rotation in a zero q");
        // Far beyond any room: refused, where turning it into the world frame gave infinity.
        assert!(to_world(Up::Z, [1e308, 0.0, -1e308], [0.0, 0.0, 0.0, 1.0], &id).is_none());
        assert!(to_world(Up::Z, [0.0, 0.0, MAX_POSITION_M], [0.0, 0.0, 0.0, 1.0], &id).is_some());
    }

    #[test]
    fn impossible_jumps_are_dropped_and_a_lost_body_relocks() {
        let mut f = JumpFilter::new(10.0, 50.0, 0.1);
        let at = |x: f64| nalgebra::Isometry3::translation(x, 1.0, 0.0);
        assert!(f.keep(0.0, &at(0.0)));
        assert!(f.keep(1.0 / 360.0, &at(0.01)), "3.6 m/s");
        assert!(!f.keep(2.0 / 360.0, &at(1.0)), "356 m/s");
        assert!(!f.keep(1.0 / 360.0, &at(0.01)), "not after the last kept");
        assert!(f.keep(3.0 / 360.0, &at(0.02)));
        assert!(!f.keep(0.05, &at(2.0)));
        assert!(f.keep(0.2, &at(2.0)), "after the relock gap the new place is taken");
        assert_eq!(f.dropped, 3);
        // A restarted server's clock starts again: after a reset its first report is kept.
        assert!(!f.keep(0.001, &at(2.0)), "before the last kept");
        f.reset();
        assert!(f.keep(0.001, &at(2.0)) && f.keep(0.002, &at(2.001)));
    }

    #[test]
    fn the_clock_offset_is_the_fastest_arrival_and_follows_drift() {
        let mut c = ClockSync::new(2.0);
        // Source clock 100 s ahead; arrivals 1–5 ms late.
        let mut off = 0.0;
        for k in 0..1000 {
            let t_sim = k as f64 * 0.01;
            let late = 0.001 + 0.004 * ((k * 7919) % 13) as f64 / 12.0;
            off = c.observe(t_sim - late + 100.0, t_sim);
        }
        assert!((off - (100.0 - 0.001)).abs() < 1e-9, "the fastest arrival's: {off}");
        // The source clock then runs 1 % slow: the estimate follows within a window or two.
        for k in 1000..2000 {
            let t_sim = k as f64 * 0.01;
            let src = 100.0 + 10.0 + (t_sim - 10.0) * 0.99;
            off = c.observe(src - 0.001, t_sim);
        }
        let expect = 110.0 + 10.0 * 0.99 - 20.0 - 0.001;
        assert!((off - expect).abs() < 0.05, "{off} vs {expect}");
        // A source clock running fast is followed at once (the largest grows).
        let t_sim = 20.0;
        assert!((c.observe(200.0, t_sim) - 180.0).abs() < 1e-9);
    }
}
