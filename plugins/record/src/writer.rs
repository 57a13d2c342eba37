//! Writing an MCAP: channels made on first use, zstd chunks, finished explicitly.

use crate::format::{PROFILE, json_schema};
use foxglove::Encode;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// What went wrong writing a recording.
#[derive(Debug)]
pub struct RecordError(pub String);

impl std::fmt::Display for RecordError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RecordError {}

/// An MCAP being written.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    path: PathBuf,
    buf: Vec<u8>,
}

impl Recorder {
    /// Creates (or replaces) the file at `path`.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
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
            .chunk_size(Some(1 << 20))
            .create(BufWriter::new(file))
            .map_err(|e| RecordError(format!("{}: {e}", path.display())))?;
        Ok(Self {
            writer,
            channels: BTreeMap::new(),
            sequence: 0,
            path: path.to_path_buf(),
            buf: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: (&str, &str, &[u8]),
        message_encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let err = |e: mcap::McapError| RecordError(format!("{topic}: {e}"));
        let schema_id = self.writer.add_schema(schema.0, schema.1, schema.2).map_err(err)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(err)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, channel_id: u16, log_ns: u64, publish_ns: u64) -> Result<(), RecordError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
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
        let js = json_schema(schema);
        let id = self.channel(topic, (schema, "jsonschema", js.as_bytes()), "json")?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value)
            .map_err(|e| RecordError(format!("{topic}: {e}")))?;
        self.write(id, log_ns, log_ns)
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
                let schema =
                    T::get_schema().ok_or_else(|| RecordError(format!("{topic}: no schema")))?;
                let encoding = T::get_message_encoding();
                self.channel(topic, (&schema.name, &schema.encoding, &schema.data), &encoding)?
            }
        };
        self.buf.clear();
        value.encode(&mut self.buf).map_err(|e| RecordError(format!("{topic}: {e}")))?;
        self.write(id, log_ns, publish_ns)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer.finish().map_err(|e| RecordError(format!("{}: {e}", self.path.display())))?;
        Ok(self.path)
    }
}
