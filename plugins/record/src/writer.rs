//! Writing an MCAP: channels made on first use, zstd chunks, finished explicitly.
//!
//! The frame loop only serialises each message (a few hundred bytes of protobuf or JSON) and
//! hands it to a writer thread, which owns the file: chunking, zstd, CRCs and I/O happen
//! there, and so does whatever a [`Recorder::deferred`] job does (the dose snapshots: PNG and
//! raw doses). The thread takes the messages in the order they were given, so a run's file is
//! the same bytes every time. A killed process leaves the chunks the thread finished.

use crate::format::{PROFILE, json_schema};
use foxglove::Encode;
use holospray::threads::{Background, Worker};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// What went wrong writing a recording.
#[derive(Debug, Clone)]
pub struct RecordError(pub String);

impl std::fmt::Display for RecordError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RecordError {}

/// A job run on the writer thread, in order with the messages around it.
pub type Job = Box<dyn FnOnce(&mut Sink) -> Result<(), RecordError> + Send + Sync>;

enum Cmd {
    Channel {
        id: u16,
        topic: String,
        schema: Schema,
        message_encoding: String,
    },
    Message {
        id: u16,
        log_ns: u64,
        publish_ns: u64,
        data: Vec<u8>,
    },
    Pose {
        id: u16,
        log_ns: u64,
        publish_ns: u64,
        pose: PoseRecord,
    },
    Job(Job),
    /// The commands of one step (one hand-over to the writer per step, not per message).
    Batch(Vec<Cmd>),
}

/// A channel's schema: its name, its encoding and the schema itself.
pub struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

impl Schema {
    /// One of holospray's own JSON schemas, by name (see [`json_schema`]).
    fn json(name: &str) -> Self {
        Schema {
            name: name.into(),
            encoding: "jsonschema".into(),
            data: json_schema(name).into_bytes(),
        }
    }
}

/// A pose sample, written as a `foxglove.PoseInFrame` (encoded on the writer thread: a
/// trial has several per step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRecord {
    pub frame: &'static str,
    /// Time of the pose on its source's clock, ns.
    pub ns: i64,
    pub translation: [f32; 3],
    /// x, y, z, w.
    pub rotation: [f32; 4],
}

/// Seconds and nanoseconds of a time in ns (negative times are clamped to 0).
pub fn timestamp(ns: i64) -> foxglove::messages::Timestamp {
    let ns = ns.max(0);
    foxglove::messages::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// The Foxglove message of a pose.
pub fn pose_in_frame(p: &PoseRecord) -> foxglove::messages::PoseInFrame {
    use foxglove::messages::{Pose, Quaternion, Vector3};
    let [x, y, z] = p.translation.map(f64::from);
    let [qx, qy, qz, qw] = p.rotation.map(f64::from);
    foxglove::messages::PoseInFrame {
        timestamp: Some(timestamp(p.ns)),
        frame_id: p.frame.into(),
        pose: Some(Pose {
            position: Some(Vector3 { x, y, z }),
            orientation: Some(Quaternion { x: qx, y: qy, z: qz, w: qw }),
        }),
    }
}

/// Steps queued before the frame loop waits for the writer (several seconds of a trial).
const QUEUE: usize = 1 << 10;

/// An MCAP being written (the frame loop's end of it).
pub struct Recorder {
    writer: Option<Background<WriterThread>>,
    channels: BTreeMap<String, u16>,
    path: PathBuf,
    /// Commands not yet handed over (see [`Recorder::flush`]).
    pending: Vec<Cmd>,
}

impl Recorder {
    /// Creates (or replaces) the file at `path` and starts its writer thread.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let sink = Sink::create(path)?;
        let writer =
            Background::start("mcap writer", QUEUE, WriterThread { sink, ids: Vec::new() })
                .map_err(|e| RecordError(format!("cannot start the recording's writer: {e}")))?;
        Ok(Self {
            writer: Some(writer),
            channels: BTreeMap::new(),
            path: path.to_path_buf(),
            pending: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn send(&mut self, cmd: Cmd) -> Result<(), RecordError> {
        self.pending.push(cmd);
        Ok(())
    }

    /// Hands what was given since the last call to the writer (the recorder calls it once per
    /// step). Reports the writer's first error.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let Some(writer) = &self.writer else {
            return Err(RecordError(format!("{}: already closed", self.path.display())));
        };
        if let Some(e) = writer.error() {
            return Err(e);
        }
        if self.pending.is_empty() {
            return Ok(());
        }
        if writer.send(Cmd::Batch(std::mem::take(&mut self.pending))) {
            Ok(())
        } else {
            Err(writer.error().unwrap_or_else(|| {
                RecordError(format!("{}: the writer stopped", self.path.display()))
            }))
        }
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: impl FnOnce() -> Result<Schema, RecordError>,
        message_encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let id = self.channels.len() as u16;
        let cmd = Cmd::Channel {
            id,
            topic: topic.to_string(),
            schema: schema()?,
            message_encoding: message_encoding.into(),
        };
        self.send(cmd)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes one of holospray's own JSON messages.
    pub fn json<T: serde::Serialize>(
        &mut self,
        topic: &str,
        schema: &str,
        log_ns: u64,
        value: &T,
    ) -> Result<(), RecordError> {
        let id = self.channel(topic, || Ok(Schema::json(schema)), "json")?;
        let data = serde_json::to_vec(value).map_err(|e| RecordError(format!("{topic}: {e}")))?;
        self.send(Cmd::Message { id, log_ns, publish_ns: log_ns, data })
    }

    /// Writes a Foxglove message (protobuf); `publish_ns` is the time of its source.
    pub fn proto<T: Encode>(
        &mut self,
        topic: &str,
        log_ns: u64,
        publish_ns: u64,
        value: &T,
    ) -> Result<(), RecordError> {
        let id = self.channel(topic, proto_schema::<T>(topic), &T::get_message_encoding())?;
        let mut data = Vec::with_capacity(128);
        value.encode(&mut data).map_err(|e| RecordError(format!("{topic}: {e}")))?;
        self.send(Cmd::Message { id, log_ns, publish_ns, data })
    }

    /// Writes a pose as `foxglove.PoseInFrame`; `publish_ns` is the time of its source.
    pub fn pose(
        &mut self,
        topic: &str,
        log_ns: u64,
        publish_ns: u64,
        pose: PoseRecord,
    ) -> Result<(), RecordError> {
        use foxglove::messages::PoseInFrame;
        let encoding = PoseInFrame::get_message_encoding();
        let id = self.channel(topic, proto_schema::<PoseInFrame>(topic), &encoding)?;
        self.send(Cmd::Pose { id, log_ns, publish_ns, pose })
    }

    /// Runs `job` on the writer thread after the messages given so far (heavy encoding that
    /// must not hold up the frame loop).
    pub fn deferred(&mut self, job: Job) -> Result<(), RecordError> {
        self.send(Cmd::Job(job))
    }

    /// Writes the summary and closes the file; waits for the writer.
    pub fn finish(self) -> Result<PathBuf, RecordError> {
        self.finish_in_background().wait()
    }

    /// Hands over what is pending and tells the writer to write the summary and close the
    /// file, without waiting for it: the trial's last frame does not wait for the writer's
    /// last chunk. [`Closing::wait`] collects the result.
    pub fn finish_in_background(mut self) -> Closing {
        self.close()
    }

    fn close(&mut self) -> Closing {
        let flushed = self.flush();
        let closing = self.writer.take().map(Background::finish_in_background);
        Closing { path: self.path.clone(), closing, flushed }
    }
}

impl Drop for Recorder {
    /// A recorder dropped without [`Recorder::finish`] still finishes its file.
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.close().wait();
        }
    }
}

/// A recording whose writer was told to finish (see [`Recorder::finish_in_background`]).
/// Dropped without [`Closing::wait`], the file is still finished before the handle goes.
pub struct Closing {
    path: PathBuf,
    closing: Option<holospray::threads::Closing<WriterThread>>,
    /// The result of the last hand-over.
    flushed: Result<(), RecordError>,
}

impl Closing {
    /// Waits for the writer to close the file; its path, or the first error.
    pub fn wait(self) -> Result<PathBuf, RecordError> {
        match self.closing.map(holospray::threads::Closing::wait) {
            Some(Ok(result)) => self.flushed.and(result),
            Some(Err(_)) => Err(RecordError(format!("{}: the writer failed", self.path.display()))),
            None => Err(RecordError(format!("{}: already closed", self.path.display()))),
        }
    }
}

fn proto_schema<T: Encode>(topic: &str) -> impl FnOnce() -> Result<Schema, RecordError> + '_ {
    move || {
        let s = T::get_schema().ok_or_else(|| RecordError(format!("{topic}: no schema")))?;
        Ok(Schema {
            name: s.name.to_string(),
            encoding: s.encoding.to_string(),
            data: s.data.to_vec(),
        })
    }
}

/// The writer thread's side: the file, and the writer's channel id of each of the recorder's.
struct WriterThread {
    sink: Sink,
    ids: Vec<u16>,
}

impl Worker for WriterThread {
    type Item = Cmd;
    type Error = RecordError;
    type Output = Result<PathBuf, RecordError>;

    fn take(&mut self, cmd: Cmd) -> Result<(), RecordError> {
        let (sink, ids) = (&mut self.sink, &mut self.ids);
        match cmd {
            Cmd::Batch(cmds) => {
                for c in cmds {
                    self.take(c)?;
                }
            }
            Cmd::Channel { id, topic, schema, message_encoding } => {
                let wid = sink.channel(&topic, &schema, &message_encoding)?;
                if ids.len() <= id as usize {
                    ids.resize(id as usize + 1, 0);
                }
                ids[id as usize] = wid;
            }
            Cmd::Message { id, log_ns, publish_ns, data } => {
                let wid = ids.get(id as usize).copied().unwrap_or(0);
                sink.write(wid, log_ns, publish_ns, &data)?;
            }
            Cmd::Pose { id, log_ns, publish_ns, pose } => {
                let wid = ids.get(id as usize).copied().unwrap_or(0);
                let mut buf = std::mem::take(&mut sink.buf);
                buf.clear();
                let encoded = pose_in_frame(&pose)
                    .encode(&mut buf)
                    .map_err(|e| RecordError(format!("pose: {e}")));
                let r = encoded.and_then(|()| sink.write(wid, log_ns, publish_ns, &buf));
                sink.buf = buf;
                r?;
            }
            Cmd::Job(job) => job(sink)?,
        }
        Ok(())
    }

    /// Writes the summary and closes the file (after an error, the chunks written so far are
    /// what the file keeps).
    fn close(self, result: Result<(), RecordError>) -> Result<PathBuf, RecordError> {
        result?;
        self.sink.finish()
    }
}

/// How often, in recorded time, the writer finishes its chunk and hands the file to the
/// operating system: a process killed mid-trial (SIGKILL, a power cut of the process) leaves
/// a file readable up to the last mark, not only to the last full chunk of
/// [`CHUNK_BYTES`] (several seconds of a trial). By recorded time, not wall time, so that
/// the same trial makes the same bytes.
pub const FLUSH_EVERY_NS: u64 = 500_000_000;

/// The most uncompressed bytes in one chunk.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// The MCAP file itself (on the writer thread).
pub struct Sink {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    /// The recorded time at which the chunk is next finished ([`FLUSH_EVERY_NS`]).
    next_flush_ns: u64,
    path: PathBuf,
    buf: Vec<u8>,
}

impl Sink {
    fn create(path: &Path) -> Result<Self, RecordError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| RecordError(format!("cannot create {}: {e}", dir.display())))?;
        }
        let file = File::create(path)
            .map_err(|e| RecordError(format!("cannot create {}: {e}", path.display())))?;
        let writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("holospray {}", holospray::VERSION))
            .compression(Some(mcap::Compression::Zstd))
            // zstd on this thread (its worker threads would compete with the frame loop).
            .compression_threads(0)
            .compression_level(1)
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))
            .map_err(|e| RecordError(format!("{}: {e}", path.display())))?;
        Ok(Self {
            writer,
            channels: BTreeMap::new(),
            sequence: 0,
            next_flush_ns: FLUSH_EVERY_NS,
            path: path.to_path_buf(),
            buf: Vec::new(),
        })
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: &Schema,
        message_encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let err = |e: mcap::McapError| RecordError(format!("{topic}: {e}"));
        let schema_id =
            self.writer.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(err)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(err)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(
        &mut self,
        channel_id: u16,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        if log_ns >= self.next_flush_ns {
            self.writer
                .flush()
                .map_err(|e| RecordError(format!("{}: {e}", self.path.display())))?;
            self.next_flush_ns = (log_ns / FLUSH_EVERY_NS + 1) * FLUSH_EVERY_NS;
        }
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| RecordError(format!("{}: {e}", self.path.display())))
    }

    /// Writes one of holospray's own JSON messages.
    pub fn json<T: serde::Serialize>(
        &mut self,
        topic: &str,
        schema: &str,
        log_ns: u64,
        value: &T,
    ) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = serde_json::to_writer(&mut buf, value)
            .map_err(|e| RecordError(format!("{topic}: {e}")))
            .and_then(|()| self.json_bytes(topic, schema, log_ns, &buf));
        self.buf = buf;
        r
    }

    /// Writes one of holospray's own JSON messages, already serialised.
    pub fn json_bytes(
        &mut self,
        topic: &str,
        schema: &str,
        log_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => self.channel(topic, &Schema::json(schema), "json")?,
        };
        self.write(id, log_ns, log_ns, data)
    }

    /// Writes a Foxglove message (protobuf); `publish_ns` is the time of its source.
    pub fn proto<T: Encode>(
        &mut self,
        topic: &str,
        log_ns: u64,
        publish_ns: u64,
        value: &T,
    ) -> Result<(), RecordError> {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema = proto_schema::<T>(topic)()?;
                self.channel(topic, &schema, &T::get_message_encoding())?
            }
        };
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = value
            .encode(&mut buf)
            .map_err(|e| RecordError(format!("{topic}: {e}")))
            .and_then(|()| self.write(id, log_ns, publish_ns, &buf));
        self.buf = buf;
        r
    }

    fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer.finish().map_err(|e| RecordError(format!("{}: {e}", self.path.display())))?;
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer that is never closed (its process killed: no summary, no drop, the chunk
    /// being filled never finished) leaves a file readable up to its last flush mark.
    #[test]
    fn a_writer_killed_mid_trial_leaves_every_message_before_its_last_mark() {
        let path = std::env::temp_dir()
            .join(format!("holospray-killed-writer-{}.mcap", std::process::id()));
        let mut sink = Sink::create(&path).unwrap();
        let schema =
            Schema { name: "x".into(), encoding: "jsonschema".into(), data: b"{}".to_vec() };
        let id = sink.channel("/x", &schema, "json").unwrap();
        // 2.2 s of 240 Hz messages: marks at 0.5, 1.0, 1.5 and 2.0 s.
        let dt_ns = 1_000_000_000 / 240;
        for k in 0..(2.2 * 240.0) as u64 {
            sink.write(id, k * dt_ns, k * dt_ns, br#"{"a":1}"#).unwrap();
        }
        // Killed: nothing more runs, not even the drop.
        std::mem::forget(sink);
        let bytes = std::fs::read(&path).unwrap();
        let options = mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs;
        let mut read = Vec::new();
        for m in mcap::MessageStream::new_with_options(&bytes, options).unwrap() {
            match m {
                Ok(m) => read.push(m.log_time),
                Err(_) => break,
            }
        }
        // Every message before the 2.0 s mark (the chunk after it was being filled).
        let before = (0..(2.2 * 240.0) as u64).filter(|k| k * dt_ns < 2_000_000_000).count();
        assert_eq!(read.len(), before, "{} of {before} readable", read.len());
        assert_eq!(read.last().copied(), Some((before as u64 - 1) * dt_ns));
        let _ = std::fs::remove_file(&path);
    }
}
