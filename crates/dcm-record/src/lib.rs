//! Recordings of dcm runs: one MCAP file per run (`dcm-sim experiment`, and the daemons
//! through `dcm-monitor`), written with the Foxglove SDK, so the Foxglove app opens them
//! as they are.
//!
//! * [`topics`]: the topics and our own JSON messages (Foxglove's well-known protobuf schemas
//!   for the frames, poses, scene and log lines);
//! * [`scene`]: the team as frame transforms, poses and a scene (links coloured by h);
//! * [`snapshot`]: the model snapshot's exact binary record (replay loads what the run
//!   loaded);
//! * [`Recorder`]: writes them, size-bounded with rotation ([`RecordOptions::max_bytes`]);
//! * [`reader`]: reads a recording back (every message in log-time order), with clear errors
//!   for a corrupt file.

pub mod reader;
pub mod scene;
pub mod snapshot;
pub mod topics;
mod writer;

pub use foxglove;
pub use writer::{Compression, RecordOptions, Recorder, part_path};

use std::path::PathBuf;

/// Errors of recording and reading.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file could not be created, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The Foxglove SDK refused (a channel, the MCAP writer).
    #[error("foxglove: {0}")]
    Foxglove(#[from] foxglove::FoxgloveError),
    /// The file is not a readable MCAP.
    #[error("{path}: not a readable MCAP file: {reason}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// A message could not be encoded.
    #[error("encoding a message: {0}")]
    Encode(String),
    /// A message of a topic could not be decoded.
    #[error("decoding a message of {topic} at {log_time} ns: {reason}")]
    Decode {
        /// The topic.
        topic: String,
        /// Its log time.
        log_time: u64,
        /// Why.
        reason: String,
    },
    /// A model snapshot record is corrupt.
    #[error("model snapshot record: {0}")]
    Snapshot(&'static str),
    /// A topic this recorder does not have.
    #[error("unknown topic {0}")]
    UnknownTopic(&'static str),
}
