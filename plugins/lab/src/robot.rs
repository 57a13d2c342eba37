//! The robot link's frames, version 1, and the firmware's side of it (plain Rust, no Bevy
//! types). The host (holospray) commands the valve and the gantry; the device reports its
//! trigger button, valve and gantry. Every command is also the heartbeat: the device shuts the
//! valve when no good command has come for [`HEARTBEAT_S`], so a crashed or stalled holospray
//! never leaves it spraying.
//!
//! A frame, all numbers little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 1 | `0xA5`, the start |
//! | 1 | version, `1` |
//! | 1 | kind: `0x01` command (host → device), `0x81` state (device → host) |
//! | 1 | sequence number (wraps at 255) |
//! | 1 | payload length n (≤ 16) |
//! | n | payload |
//! | 2 | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of version … payload |
//!
//! Command payload (3 bytes): `u8` valve (0 shut, 1 open), `i16` gantry set-point in 0.1 mm
//! from centre. State payload (8 bytes): `u8` flags (bit 0 trigger pressed, bit 1 valve open,
//! bit 2 the heartbeat shut the valve since the last command), `i16` gantry position in 0.1 mm,
//! `u8` the last command's sequence number, `u32` the device's clock in ms.
//!
//! A reader looks for `0xA5`, checks the length and the CRC, and on a mismatch drops one byte
//! and looks again (so a corrupted frame costs that frame, never the stream).

/// The frame version.
pub const VERSION: u8 = 1;
pub const START: u8 = 0xA5;
pub const KIND_COMMAND: u8 = 0x01;
pub const KIND_STATE: u8 = 0x81;
/// The longest payload.
pub const MAX_PAYLOAD: usize = 16;
/// The device shuts the valve when no command has come for this long, seconds: 90 ms, so that
/// a holospray killed at any moment is answered within 100 ms, however soon after a command it
/// died (commands come every step, 8.3 ms at 120 Hz) and however late the device wakes (a
/// margin of 10 ms). Measured with the emulator before this margin: 94.8–99.7 ms from the kill
/// with a 100 ms heartbeat, too close to the limit.
pub const HEARTBEAT_S: f64 = 0.090;

/// CRC-16/CCITT-FALSE.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x1021 } else { crc << 1 };
        }
    }
    crc
}

/// A frame's bytes.
pub fn frame(kind: u8, seq: u8, payload: &[u8]) -> Vec<u8> {
    let mut b = vec![START, VERSION, kind, seq, payload.len() as u8];
    b.extend_from_slice(payload);
    let crc = crc16(&b[1..]);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// Host → device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub valve: bool,
    /// Gantry set-point from centre, metres.
    pub gantry_m: f32,
}

/// Device → host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub trigger: bool,
    pub valve: bool,
    /// The heartbeat shut the valve since the last command.
    pub heartbeat_tripped: bool,
    /// Gantry position from centre, metres.
    pub gantry_m: f32,
    /// The sequence number of the last command the device took.
    pub last_seq: u8,
    /// The device's clock, ms.
    pub device_ms: u32,
}

fn tenth_mm(m: f32) -> i16 {
    (m * 1e4).round().clamp(i16::MIN as f32, i16::MAX as f32) as i16
}

impl Command {
    pub fn encode(&self, seq: u8) -> Vec<u8> {
        let g = tenth_mm(self.gantry_m).to_le_bytes();
        frame(KIND_COMMAND, seq, &[self.valve as u8, g[0], g[1]])
    }

    fn decode(p: &[u8]) -> Option<Self> {
        (p.len() == 3 && p[0] <= 1).then(|| Command {
            valve: p[0] == 1,
            gantry_m: i16::from_le_bytes([p[1], p[2]]) as f32 * 1e-4,
        })
    }
}

impl State {
    pub fn encode(&self, seq: u8) -> Vec<u8> {
        let flags =
            self.trigger as u8 | (self.valve as u8) << 1 | (self.heartbeat_tripped as u8) << 2;
        let g = tenth_mm(self.gantry_m).to_le_bytes();
        let mut p = vec![flags, g[0], g[1], self.last_seq];
        p.extend_from_slice(&self.device_ms.to_le_bytes());
        frame(KIND_STATE, seq, &p)
    }

    fn decode(p: &[u8]) -> Option<Self> {
        (p.len() == 8 && p[0] < 8).then(|| State {
            trigger: p[0] & 1 != 0,
            valve: p[0] & 2 != 0,
            heartbeat_tripped: p[0] & 4 != 0,
            gantry_m: i16::from_le_bytes([p[1], p[2]]) as f32 * 1e-4,
            last_seq: p[3],
            device_ms: u32::from_le_bytes([p[4], p[5], p[6], p[7]]),
        })
    }
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Frame {
    Command { seq: u8, command: Command },
    State { seq: u8, state: State },
}

/// Reads frames out of a byte stream.
#[derive(Debug, Default)]
pub struct Reader {
    buf: Vec<u8>,
    /// Frames refused (a bad CRC, version, kind or payload) and bytes skipped looking for a
    /// start.
    pub rejected: u64,
    pub skipped: u64,
}

impl Reader {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
        // Never hoard: a stream of garbage with no start byte is dropped as it comes.
        if self.buf.len() > 4096 {
            let cut = self.buf.len() - 4096;
            self.skipped += cut as u64;
            self.buf.drain(..cut);
        }
    }

    /// The next good frame, `None` until one is whole.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let start = self.buf.iter().position(|&b| b == START);
            let Some(start) = start else {
                self.skipped += self.buf.len() as u64;
                self.buf.clear();
                return None;
            };
            self.skipped += start as u64;
            self.buf.drain(..start);
            if self.buf.len() < 5 {
                return None;
            }
            let n = self.buf[4] as usize;
            if n > MAX_PAYLOAD || self.buf[1] != VERSION {
                self.reject();
                continue;
            }
            if self.buf.len() < 5 + n + 2 {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[5 + n], self.buf[6 + n]]);
            if crc != crc16(&self.buf[1..5 + n]) {
                self.reject();
                continue;
            }
            let (kind, seq) = (self.buf[2], self.buf[3]);
            let p = &self.buf[5..5 + n];
            let f = match kind {
                KIND_COMMAND => Command::decode(p).map(|command| Frame::Command { seq, command }),
                KIND_STATE => State::decode(p).map(|state| Frame::State { seq, state }),
                _ => None,
            };
            match f {
                Some(f) => {
                    self.buf.drain(..5 + n + 2);
                    return Some(f);
                }
                None => self.reject(),
            }
        }
    }

    fn reject(&mut self) {
        self.rejected += 1;
        self.buf.drain(..1);
    }
}

/// The firmware's logic (what the emulator runs; a microcontroller would run the same):
/// commands in, the heartbeat, the gantry moving to its set-point at its speed.
#[derive(Debug, Clone)]
pub struct Firmware {
    pub valve: bool,
    pub trigger: bool,
    pub gantry_m: f32,
    pub setpoint_m: f32,
    /// Gantry half-travel, m, and speed, m/s.
    pub half_travel_m: f32,
    pub speed_m_per_s: f32,
    last_command_t: Option<f64>,
    last_seq: u8,
    tripped: bool,
    last_t: f64,
    /// Frames taken and refused.
    pub commands: u64,
}

/// What the firmware did, for its log.
#[derive(Debug, Clone, PartialEq)]
pub enum FirmwareEvent {
    /// The valve opened or shut; `heartbeat`: shut because no command came in time.
    Valve { open: bool, heartbeat: bool },
}

impl Firmware {
    /// A device started at `t0` (s, its clock), valve shut, gantry centred.
    pub fn new(half_travel_m: f32, speed_m_per_s: f32, t0: f64) -> Self {
        Self {
            valve: false,
            trigger: false,
            gantry_m: 0.0,
            setpoint_m: 0.0,
            half_travel_m,
            speed_m_per_s,
            last_command_t: None,
            last_seq: 0,
            tripped: false,
            last_t: t0,
            commands: 0,
        }
    }

    /// A good command at time `t` (s, the device's clock).
    pub fn command(&mut self, t: f64, seq: u8, c: Command) -> Option<FirmwareEvent> {
        self.commands += 1;
        self.last_command_t = Some(t);
        self.last_seq = seq;
        self.tripped = false;
        self.setpoint_m = c.gantry_m.clamp(-self.half_travel_m, self.half_travel_m);
        (self.valve != c.valve).then(|| {
            self.valve = c.valve;
            FirmwareEvent::Valve { open: c.valve, heartbeat: false }
        })
    }

    /// When the heartbeat would shut the valve (if it is open).
    pub fn deadline(&self) -> Option<f64> {
        self.valve.then(|| self.last_command_t.unwrap_or(0.0) + HEARTBEAT_S)
    }

    /// Time passes to `t`: the heartbeat, the gantry.
    pub fn tick(&mut self, t: f64) -> Option<FirmwareEvent> {
        let dt = (t - self.last_t).max(0.0) as f32;
        self.last_t = t;
        let step = self.speed_m_per_s * dt;
        self.gantry_m += (self.setpoint_m - self.gantry_m).clamp(-step, step);
        let late = self.last_command_t.is_none_or(|c| t - c >= HEARTBEAT_S - 1e-9);
        if self.valve && late {
            self.valve = false;
            self.tripped = true;
            return Some(FirmwareEvent::Valve { open: false, heartbeat: true });
        }
        None
    }

    pub fn state(&self, t: f64) -> State {
        State {
            trigger: self.trigger,
            valve: self.valve,
            heartbeat_tripped: self.tripped,
            gantry_m: self.gantry_m,
            last_seq: self.last_seq,
            device_ms: (t * 1000.0) as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_ccitt_false_and_frames_have_the_documented_layout() {
        assert_eq!(crc16(b"123456789"), 0x29B1, "the standard check value");
        let b = Command { valve: true, gantry_m: -0.0123 }.encode(7);
        assert_eq!(&b[..5], &[0xA5, 1, 0x01, 7, 3]);
        assert_eq!(b[5], 1);
        assert_eq!(i16::from_le_bytes([b[6], b[7]]), -123);
        assert_eq!(u16::from_le_bytes([b[8], b[9]]), crc16(&b[1..8]));
        let s = State {
            trigger: true,
            valve: false,
            heartbeat_tripped: true,
            gantry_m: 0.02,
            last_seq: 7,
            device_ms: 123_456,
        };
        let mut r = Reader::new();
        r.push(&s.encode(3));
        assert_eq!(r.next_frame(), Some(Frame::State { seq: 3, state: s }));
    }

    #[test]
    fn corrupted_frames_are_rejected_by_their_crc_and_the_stream_resyncs() {
        let good = Command { valve: true, gantry_m: 0.01 };
        let mut stream = b"noise".to_vec();
        let mut bad = good.encode(1);
        bad[6] ^= 0x10; // one bit of the payload
        stream.extend(&bad);
        stream.extend(good.encode(2));
        let mut truncated = good.encode(3);
        truncated.truncate(6);
        stream.extend(&truncated);
        stream.extend(good.encode(4));
        let mut r = Reader::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(3) {
            r.push(chunk);
            while let Some(f) = r.next_frame() {
                got.push(f);
            }
        }
        let seqs: Vec<u8> = got
            .iter()
            .map(|f| match f {
                Frame::Command { seq, .. } | Frame::State { seq, .. } => *seq,
            })
            .collect();
        assert_eq!(seqs, vec![2, 4], "the flipped and the truncated frames are lost, no more");
        assert!(r.rejected >= 2, "{}", r.rejected);
    }

    #[test]
    fn the_heartbeat_shuts_the_valve_90_ms_after_the_last_command() {
        let mut fw = Firmware::new(0.025, 0.1, 1.0);
        let open = Command { valve: true, gantry_m: 0.05 };
        assert_eq!(
            fw.command(1.0, 1, open),
            Some(FirmwareEvent::Valve { open: true, heartbeat: false })
        );
        assert_eq!(fw.setpoint_m, 0.025, "clamped to the travel");
        assert_eq!(fw.deadline(), Some(1.0 + HEARTBEAT_S));
        assert_eq!(fw.tick(1.05), None);
        assert!(fw.valve);
        assert_eq!(fw.command(1.05, 2, open), None, "a command is a heartbeat");
        assert_eq!(fw.tick(1.139), None);
        assert_eq!(fw.tick(1.14), Some(FirmwareEvent::Valve { open: false, heartbeat: true }));
        assert!(!fw.valve && fw.state(1.14).heartbeat_tripped);
        assert!((fw.gantry_m - 0.014).abs() < 1e-6, "0.1 m/s for 0.14 s: {}", fw.gantry_m);
        fw.command(1.2, 3, Command { valve: false, gantry_m: 0.0 });
        assert!(!fw.state(1.2).heartbeat_tripped, "cleared by the next command");
    }
}
