//! Reading a recording back: every message with its topic and log time, in file order (the
//! order they were written), across rotation parts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::RecordError;
use crate::writer::part_path;

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// Topic.
    pub topic: String,
    /// Schema name (`foxglove.SceneUpdate`, `dcm.Status`, ... ; empty: none).
    pub schema: String,
    /// Message encoding (`protobuf`, `json`, ...).
    pub encoding: String,
    /// Log time (ns).
    pub log_time: u64,
    /// The payload.
    pub data: Vec<u8>,
}

impl RecordedMessage {
    /// Decodes a JSON message.
    pub fn json<T: DeserializeOwned>(&self) -> Result<T, RecordError> {
        serde_json::from_slice(&self.data).map_err(|e| RecordError::Decode {
            topic: self.topic.clone(),
            log_time: self.log_time,
            reason: e.to_string(),
        })
    }

    /// Decodes a Foxglove well-known (protobuf) message.
    pub fn proto<T: foxglove::Decode>(&self) -> Result<T, RecordError> {
        T::decode(&self.data[..]).map_err(|e| RecordError::Decode {
            topic: self.topic.clone(),
            log_time: self.log_time,
            reason: e.to_string(),
        })
    }
}

/// A recording read into memory.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The files read, in order.
    pub files: Vec<PathBuf>,
    /// Every message, file order.
    pub messages: Vec<RecordedMessage>,
    /// The per-topic message counts the writer put in each file's summary section, summed
    /// over the files (absent for a file without a summary).
    pub summary_counts: BTreeMap<String, u64>,
}

impl Recording {
    /// The messages of `topic`, in order.
    pub fn topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }

    /// Messages per topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let mut c = BTreeMap::new();
        for m in &self.messages {
            *c.entry(m.topic.clone()).or_default() += 1;
        }
        c
    }
}

fn read_file(path: &Path, rec: &mut Recording) -> Result<(), RecordError> {
    let bytes = std::fs::read(path).map_err(|e| RecordError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let bad = |e: mcap::McapError| RecordError::Mcap {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    for m in mcap::MessageStream::new(&bytes).map_err(bad)? {
        let m = m.map_err(bad)?;
        rec.messages.push(RecordedMessage {
            topic: m.channel.topic.clone(),
            schema: m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            encoding: m.channel.message_encoding.clone(),
            log_time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    if let Some(summary) = mcap::Summary::read(&bytes).map_err(bad)?
        && let Some(stats) = &summary.stats
    {
        for (id, n) in &stats.channel_message_counts {
            if let Some(ch) = summary.channels.get(id) {
                *rec.summary_counts.entry(ch.topic.clone()).or_default() += n;
            }
        }
    }
    rec.files.push(path.to_path_buf());
    Ok(())
}

/// Reads one MCAP file.
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    let mut rec = Recording::default();
    read_file(path, &mut rec)?;
    Ok(rec)
}

/// Reads a recording and its rotation parts (`run.mcap`, `run.1.mcap`, ...).
pub fn read_parts(first: &Path) -> Result<Recording, RecordError> {
    let mut rec = Recording::default();
    read_file(first, &mut rec)?;
    for k in 1.. {
        let p = part_path(first, k);
        if !p.exists() {
            break;
        }
        read_file(&p, &mut rec)?;
    }
    Ok(rec)
}
