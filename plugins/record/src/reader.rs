//! Reading a holospray MCAP back: the run, every input by the step it drove, and how far the
//! file goes (a file cut short by a killed process is read up to its last whole chunk).

use crate::format::*;
use bevy::math::{Isometry3d, Quat, Vec3A};
use foxglove::Decode;
use foxglove::messages::PoseInFrame;
use std::collections::BTreeMap;

/// Why a file cannot be replayed. Each says what is wrong and what to do.
#[derive(Debug, Clone, PartialEq)]
pub enum ReadError {
    Io(String),
    NotMcap(String),
    NotHolospray { topics: Vec<String> },
    BadRun(String),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Io(e) => f.write_str(e),
            ReadError::NotMcap(e) => {
                write!(f, "not an MCAP file ({e}): give a .mcap that holospray recorded")
            }
            ReadError::NotHolospray { topics } => write!(
                f,
                "this MCAP was not recorded by holospray: it has no {RUN} channel (its topics: {}); \
                 replay needs holospray's own recordings",
                if topics.is_empty() { "none".to_string() } else { topics.join(", ") }
            ),
            ReadError::BadRun(e) => write!(f, "the recording's {RUN} message cannot be read: {e}"),
        }
    }
}

impl std::error::Error for ReadError {}

/// One recorded sample: the step it arrived at, its source time, the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    pub step: u64,
    pub t_source: f64,
    pub pose: Isometry3d,
}

/// A recording, read back.
#[derive(Debug, Clone)]
pub struct Recording {
    pub run: Run,
    /// Mocap samples per body id.
    pub mocap: BTreeMap<u32, Vec<Arrival>>,
    /// The headset's own reports.
    pub headset: Vec<Arrival>,
    pub triggers: Vec<TriggerMsg>,
    pub modes: Vec<ModeMsg>,
    /// The researcher's pauses and resumes, in order.
    pub pauses: Vec<PauseMsg>,
    pub stop: Option<StopMsg>,
    /// The final metrics as recorded (`None` if the file was cut short before them).
    pub metrics: Option<serde_json::Value>,
    /// The last dose snapshot (at the trial's end when the file is complete), undecoded.
    pub last_doses: Option<DosesMsg>,
    /// Messages read.
    pub messages: usize,
    /// The last step any input was recorded at.
    pub last_step: u64,
    /// Why reading stopped early (a file cut short, a damaged chunk), if it did.
    pub cut_short: Option<String>,
}

fn pose_of(p: &PoseInFrame) -> Option<Isometry3d> {
    let pose = p.pose.as_ref()?;
    let (t, q) = (pose.position.as_ref()?, pose.orientation.as_ref()?);
    let v = [t.x, t.y, t.z, q.x, q.y, q.z, q.w];
    if !v.iter().all(|c| c.is_finite()) {
        return None;
    }
    Some(Isometry3d {
        translation: Vec3A::new(t.x as f32, t.y as f32, t.z as f32),
        rotation: Quat::from_xyzw(q.x as f32, q.y as f32, q.z as f32, q.w as f32),
    })
}

fn stamp_ns(p: &PoseInFrame) -> Option<i64> {
    let t = p.timestamp.as_ref()?;
    Some(t.sec() as i64 * 1_000_000_000 + t.nsec() as i64)
}

/// The longest record, and the largest chunk uncompressed, that a holospray recording holds,
/// bytes. Its largest message is a dose snapshot, a PNG in base64 of at most the largest atlas
/// (4096² RGB: 48 MiB stored uncompressed, 64 MiB in base64); four times that. A length over it is damage (or a file made to ask for gigabytes), refused
/// before the MCAP reader is asked to make room for it.
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// The length the `mcap` writer puts in a chunk's header until the chunk is finished (and in
/// its uncompressed size): a process killed mid-chunk leaves it in the file's last chunk.
const UNFINISHED: u64 = !0;

/// Walks the file's top-level records and refuses one whose length, or a chunk whose
/// uncompressed size, is over [`MAX_RECORD_BYTES`]. Returns how many bytes the reader is given:
/// all of them, or up to a chunk still marked unfinished ([`UNFINISHED`] as its length or its
/// uncompressed size), the tail of a recording cut short (the reader is not handed its
/// placeholder sizes to make room for).
fn check_lengths(bytes: &[u8]) -> Result<usize, ReadError> {
    use mcap::records::op::{CHUNK, FOOTER};
    let u64_at = |i: usize| bytes.get(i..i + 8).map(|b| u64::from_le_bytes(b.try_into().unwrap()));
    let mib = |n: u64| n as f64 / (1u64 << 20) as f64;
    let mut at = 8usize;
    while let (Some(&op), Some(len)) = (bytes.get(at), u64_at(at + 1)) {
        if op == CHUNK && (len == UNFINISHED || u64_at(at + 9 + 16) == Some(UNFINISHED)) {
            return Ok(at);
        }
        if len > MAX_RECORD_BYTES {
            return Err(ReadError::NotMcap(format!(
                "its record at byte {at} (opcode 0x{op:02x}) says it is {:.0} MiB long, over the \
                 {} MiB a holospray recording's longest is: the file is damaged",
                mib(len),
                MAX_RECORD_BYTES >> 20
            )));
        }
        // A chunk: message start and end times, then its uncompressed size.
        if op == CHUNK
            && let Some(size) = u64_at(at + 9 + 16)
            && size > MAX_RECORD_BYTES
        {
            return Err(ReadError::NotMcap(format!(
                "its chunk at byte {at} says it holds {:.0} MiB uncompressed, over the {} MiB a \
                 holospray recording's largest is: the file is damaged",
                mib(size),
                MAX_RECORD_BYTES >> 20
            )));
        }
        if op == FOOTER {
            break; // the footer: the summary's end
        }
        match at.checked_add(9).and_then(|a| a.checked_add(len as usize)) {
            Some(next) => at = next,
            None => break,
        }
    }
    Ok(bytes.len())
}

/// A message off the file.
struct Msg {
    topic: std::rc::Rc<str>,
    log_time: u64,
    data: Vec<u8>,
}

/// The file's messages in file order, chunks unpacked: `mcap`'s sans-I/O reader with a record
/// length limit of [`MAX_RECORD_BYTES`], chunk CRCs checked, the end magic not required. (Its
/// `MessageStream` sets no limit: a record inside a chunk that says it is exabytes long would
/// be made room for. Found by the `mcap` fuzz target.)
struct Messages<'a> {
    buf: &'a [u8],
    reader: mcap::sans_io::LinearReader,
    topics: std::collections::HashMap<u16, std::rc::Rc<str>>,
}

impl<'a> Messages<'a> {
    fn new(buf: &'a [u8]) -> Self {
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_BYTES as usize)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true);
        let reader = mcap::sans_io::LinearReader::new_with_options(options);
        Self { buf, reader, topics: Default::default() }
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<Msg, String>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::records::Record;
        use mcap::sans_io::LinearReadEvent;
        let Self { buf, reader, topics } = self;
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(buf.len());
                    reader.insert(len).copy_from_slice(&buf[..len]);
                    reader.notify_read(len);
                    *buf = &buf[len..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    // Only channels and messages are read: every other record is passed over
                    // unparsed.
                    use mcap::records::op::{CHANNEL, MESSAGE};
                    if opcode == CHANNEL && !channel_fits(data) {
                        return Some(Err(
                            "a channel record whose strings run past its end".to_string()
                        ));
                    }
                    if opcode != CHANNEL && opcode != MESSAGE {
                        continue;
                    }
                    match mcap::parse_record(opcode, data) {
                        Ok(Record::Channel(c)) => {
                            topics.insert(c.id, c.topic.as_str().into());
                        }
                        Ok(Record::Message { header, data }) => {
                            let Some(topic) = topics.get(&header.channel_id) else {
                                return Some(Err(format!(
                                    "a message on channel {} before the channel's record",
                                    header.channel_id
                                )));
                            };
                            let (topic, log_time) = (topic.clone(), header.log_time);
                            return Some(Ok(Msg { topic, log_time, data: data.into_owned() }));
                        }
                        Ok(_) => {}
                        Err(e) => return Some(Err(e.to_string())),
                    }
                }
                Err(e) => return Some(Err(e.to_string())),
            }
        }
        None
    }
}

/// Whether every length-prefixed field of a channel record (`u16` id, `u16` schema id, topic,
/// message encoding, then a metadata map of `u32` byte length and string pairs) lies inside
/// the record. The `mcap` crate makes room for a string's stated length before reading it: a
/// record of 30 bytes whose topic says 4 GiB would ask for 4 GiB (found by the `mcap` fuzz
/// target).
fn channel_fits(body: &[u8]) -> bool {
    let u32_at = |at: usize| {
        body.get(at..at.checked_add(4)?).map(|b| u32::from_le_bytes(b.try_into().unwrap()))
    };
    let skip = |at: usize| -> Option<usize> {
        let next = at.checked_add(4)?.checked_add(u32_at(at)? as usize)?;
        (next <= body.len()).then_some(next)
    };
    let fits = || -> Option<()> {
        let at = skip(skip(4)?)?;
        let end = at.checked_add(4)?.checked_add(u32_at(at)? as usize)?;
        if end > body.len() {
            return None;
        }
        let mut at = at + 4;
        while at < end {
            at = skip(skip(at)?)?;
        }
        (at == end).then_some(())
    };
    fits().is_some()
}

impl Recording {
    /// Reads a recording from its bytes.
    pub fn read(bytes: &[u8]) -> Result<Self, ReadError> {
        if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
            return Err(ReadError::NotMcap("it does not start with the MCAP magic".into()));
        }
        let readable = check_lengths(bytes)?;
        let stream = Messages::new(&bytes[..readable]);
        let mut run: Option<Run> = None;
        let mut topics: Vec<String> = Vec::new();
        let mut by_topic: BTreeMap<String, Vec<Arrival>> = BTreeMap::new();
        let (mut triggers, mut modes, mut stop, mut metrics) = (Vec::new(), Vec::new(), None, None);
        let mut pauses = Vec::new();
        let mut last_doses = None;
        let (mut messages, mut last_step, mut cut_short) = (0usize, 0u64, None);
        let mut headset = Vec::new();
        for item in stream {
            let m = match item {
                Ok(m) => m,
                Err(e) => {
                    cut_short = Some(e);
                    break;
                }
            };
            messages += 1;
            let topic = &*m.topic;
            if !topics.iter().any(|t| t == topic) {
                topics.push(topic.to_string());
            }
            if topic == RUN {
                let mut r: Run = serde_json::from_slice(&m.data)
                    .map_err(|e| ReadError::BadRun(e.to_string()))?;
                // In memory the participant is an index from 0, as the simulation uses it.
                r.participant = match (r.format, r.participant) {
                    (1, p) => p,
                    (FORMAT, p) if p >= 1 => p - 1,
                    (FORMAT, _) => {
                        return Err(ReadError::BadRun(
                            "participant 0 in a format-2 recording, whose participants start at 1"
                                .into(),
                        ));
                    }
                    (f, _) => {
                        return Err(ReadError::BadRun(format!(
                            "format {f}, which this holospray {} does not know (it reads 1 and \
                             {FORMAT}): replay it with the holospray that recorded it",
                            holospray::VERSION
                        )));
                    }
                };
                run = Some(r);
                continue;
            }
            let Some(r) = run.as_ref() else { continue };
            let step = ns_step(m.log_time, r.dt);
            let json = |data: &[u8]| serde_json::from_slice::<serde_json::Value>(data).ok();
            match topic {
                TRIGGER => {
                    if let Ok(t) = serde_json::from_slice::<TriggerMsg>(&m.data) {
                        last_step = last_step.max(t.step);
                        triggers.push(t);
                    }
                }
                MODE => {
                    if let Ok(x) = serde_json::from_slice::<ModeMsg>(&m.data) {
                        last_step = last_step.max(x.step);
                        modes.push(x);
                    }
                }
                PAUSE => {
                    if let Ok(x) = serde_json::from_slice::<PauseMsg>(&m.data) {
                        last_step = last_step.max(x.step);
                        pauses.push(x);
                    }
                }
                STOP => stop = serde_json::from_slice::<StopMsg>(&m.data).ok(),
                METRICS => metrics = json(&m.data),
                DOSE => {
                    if let Ok(d) = serde_json::from_slice::<DosesMsg>(&m.data) {
                        last_doses = Some(d);
                    }
                }
                t if t == HEADSET || t.starts_with(MOCAP_PREFIX) => {
                    if let Ok(p) = PoseInFrame::decode(&m.data[..])
                        && let (Some(pose), Some(ns)) = (pose_of(&p), stamp_ns(&p))
                    {
                        last_step = last_step.max(step);
                        let a = Arrival {
                            step,
                            t_source: holospray::components::seconds_from_ns(ns),
                            pose,
                        };
                        if t == HEADSET {
                            headset.push(a)
                        } else {
                            by_topic.entry(t.to_string()).or_default().push(a)
                        }
                    }
                }
                _ => {}
            }
        }
        if readable < bytes.len() && cut_short.is_none() {
            cut_short = Some(format!(
                "it ends in a chunk its writer never finished (at byte {readable}): the recording \
                 stopped while writing it"
            ));
        }
        let run = run.ok_or_else(|| match &cut_short {
            Some(why) => ReadError::NotMcap(format!("it cannot be read as far as its run: {why}")),
            None => ReadError::NotHolospray { topics: topics.clone() },
        })?;
        let mut mocap = BTreeMap::new();
        for body in &run.bodies {
            mocap.insert(body.id, by_topic.remove(&body.topic).unwrap_or_default());
        }
        Ok(Self {
            run,
            mocap,
            headset,
            triggers,
            modes,
            pauses,
            stop,
            metrics,
            last_doses,
            messages,
            last_step,
            cut_short,
        })
    }

    /// Reads a recording from a file.
    pub fn open(path: &std::path::Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ReadError::Io(format!("cannot read {}: {e}", path.display())))?;
        Self::read(&bytes)
    }

    /// The doses of the last snapshot, per texel in atlas order, with the atlas's width and
    /// height; `None` when the recording has none, an error when it cannot be decoded.
    pub fn final_doses(&self) -> Option<Result<(u32, u32, Vec<f32>), String>> {
        use base64::Engine as _;
        let d = self.last_doses.as_ref()?;
        let decoded = base64::engine::general_purpose::STANDARD
            .decode(&d.doses_f32le_base64)
            .map_err(|e| format!("its dose snapshot is not base64 ({e})"))
            .and_then(|raw| {
                if raw.len() != d.texels * 4 {
                    return Err(format!(
                        "its dose snapshot has {} bytes for {} texels",
                        raw.len(),
                        d.texels
                    ));
                }
                let doses = raw
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                Ok((d.width, d.height, doses))
            });
        Some(decoded)
    }

    /// Whether the file holds the whole trial (its final metrics were written).
    pub fn is_complete(&self) -> bool {
        self.metrics.is_some() && self.cut_short.is_none()
    }
}
