//! [`Recorder`]: one MCAP file per run through the Foxglove SDK's context, size-bounded with
//! rotation; the same context can feed a live WebSocket server (dcm-monitor).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::messages::{FrameTransforms, Grid, Log, PosesInFrame, SceneUpdate, log::Level};
use foxglove::{
    Context, Encode, McapCompression, McapWriteOptions, McapWriter, PartialMetadata, RawChannel,
    Schema,
};
use serde::Serialize;

use crate::RecordError;
use crate::topics::{self, JSON_TOPICS};

/// Where and how large.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// The first file (`run.mcap`); later parts are `run.1.mcap`, `run.2.mcap`, ...
    pub path: PathBuf,
    /// Start a new part when the current one holds this many message bytes (0: never). A
    /// part ends up at most one message and the MCAP index larger.
    pub max_bytes: u64,
    /// Chunk compression.
    pub compression: Compression,
}

/// MCAP chunk compression (every reader of the format reads all three).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Compression {
    /// Chunks stored as they are.
    None,
    /// zstd (the MCAP CLI's default; the smallest files).
    #[default]
    Zstd,
    /// lz4 (faster, larger).
    Lz4,
}

impl std::str::FromStr for Compression {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "zstd" => Ok(Self::Zstd),
            "lz4" => Ok(Self::Lz4),
            _ => Err(format!("compression {s:?}: expected none, zstd or lz4")),
        }
    }
}

impl Compression {
    fn mcap(self) -> Option<McapCompression> {
        match self {
            Self::None => None,
            Self::Zstd => Some(McapCompression::Zstd),
            Self::Lz4 => Some(McapCompression::Lz4),
        }
    }
}

/// The path of part `k` of a recording whose first part is `path`.
pub fn part_path(path: &Path, k: u32) -> PathBuf {
    if k == 0 {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "mcap".into(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.{k}.{ext}"))
}

type Handle = foxglove::McapWriterHandle<BufWriter<File>>;

/// Writes the recording's topics (see [`crate::topics`]).
pub struct Recorder {
    ctx: Arc<Context>,
    options: Option<RecordOptions>,
    handle: Option<Handle>,
    part: u32,
    part_bytes: u64,
    files: Vec<PathBuf>,
    channels: BTreeMap<&'static str, Arc<RawChannel>>,
    counts: BTreeMap<&'static str, u64>,
    buf: Vec<u8>,
}

fn proto_channel<T: Encode>(
    ctx: &Arc<Context>,
    topic: &'static str,
) -> Result<Arc<RawChannel>, RecordError> {
    Ok(ctx
        .channel_builder(topic)
        .message_encoding(T::get_message_encoding())
        .schema(T::get_schema())
        .build_raw()?)
}

impl Recorder {
    /// A recorder on a new context writing `options` (`None`: no file, only the context's
    /// other sinks, e.g. a live server). Old rotation parts of the same name are removed.
    pub fn new(options: Option<RecordOptions>) -> Result<Self, RecordError> {
        Self::with_context(Context::new(), options)
    }

    /// [`Recorder::new`] on a given context (share it with a WebSocket server for the live
    /// view).
    pub fn with_context(
        ctx: Arc<Context>,
        options: Option<RecordOptions>,
    ) -> Result<Self, RecordError> {
        let mut channels = BTreeMap::new();
        channels.insert(
            topics::TF,
            proto_channel::<FrameTransforms>(&ctx, topics::TF)?,
        );
        channels.insert(
            topics::ROBOTS,
            proto_channel::<PosesInFrame>(&ctx, topics::ROBOTS)?,
        );
        channels.insert(
            topics::SCENE,
            proto_channel::<SceneUpdate>(&ctx, topics::SCENE)?,
        );
        channels.insert(topics::LOG, proto_channel::<Log>(&ctx, topics::LOG)?);
        channels.insert(topics::MAP, proto_channel::<Grid>(&ctx, topics::MAP)?);
        for t in JSON_TOPICS {
            let ch = ctx
                .channel_builder(t)
                .message_encoding("json")
                .schema(Schema::new(
                    topics::schema_name(t),
                    "jsonschema",
                    topics::json_schema(t).as_bytes(),
                ))
                .build_raw()?;
            channels.insert(t, ch);
        }
        let model = ctx
            .channel_builder(topics::MODEL)
            .message_encoding(topics::MODEL_ENCODING)
            .build_raw()?;
        channels.insert(topics::MODEL, model);
        let mut r = Self {
            ctx,
            options,
            handle: None,
            part: 0,
            part_bytes: 0,
            files: vec![],
            channels,
            counts: BTreeMap::new(),
            buf: Vec::with_capacity(4096),
        };
        if let Some(o) = &r.options {
            if let Some(dir) = o.path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| RecordError::Io {
                    path: dir.to_path_buf(),
                    source: e,
                })?;
            }
            // Parts of an earlier recording of the same name would read as this run's.
            for k in 1..10_000 {
                let p = part_path(&o.path, k);
                if !p.exists() {
                    break;
                }
                std::fs::remove_file(&p).map_err(|e| RecordError::Io { path: p, source: e })?;
            }
            r.open_part()?;
        }
        Ok(r)
    }

    fn open_part(&mut self) -> Result<(), RecordError> {
        let Some(o) = &self.options else {
            return Ok(());
        };
        let path = part_path(&o.path, self.part);
        let file = File::create(&path).map_err(|e| RecordError::Io {
            path: path.clone(),
            source: e,
        })?;
        let handle = McapWriter::with_options(
            McapWriteOptions::new()
                .library("dcm-record")
                .compression(o.compression.mcap()),
        )
        .context(&self.ctx)
        .create(BufWriter::new(file))?;
        self.handle = Some(handle);
        self.files.push(path);
        self.part_bytes = 0;
        Ok(())
    }

    fn rotate_if_full(&mut self, next: usize) -> Result<(), RecordError> {
        let Some(max) = self.options.as_ref().map(|o| o.max_bytes) else {
            return Ok(());
        };
        if max > 0 && self.part_bytes > 0 && self.part_bytes + next as u64 > max {
            if let Some(h) = self.handle.take() {
                h.close()?;
            }
            self.part += 1;
            self.open_part()?;
        }
        Ok(())
    }

    /// The context (add a WebSocket server to it for the live view).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// Logs raw bytes on `topic` at `t_ns` (the message's log time).
    pub fn raw(&mut self, topic: &'static str, t_ns: u64, bytes: &[u8]) -> Result<(), RecordError> {
        let ch = self
            .channels
            .get(topic)
            .ok_or(RecordError::UnknownTopic(topic))?
            .clone();
        self.rotate_if_full(bytes.len())?;
        ch.log_with_meta(
            bytes,
            PartialMetadata {
                log_time: Some(t_ns),
            },
        );
        self.part_bytes += bytes.len() as u64;
        *self.counts.entry(topic).or_default() += 1;
        Ok(())
    }

    fn proto<T: Encode>(
        &mut self,
        topic: &'static str,
        t_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.encoded(topic, t_ns, |buf| {
            msg.encode(buf)
                .map_err(|e| RecordError::Encode(e.to_string()))
        })
    }

    /// Encodes into the reused buffer with `encode`, then logs it on `topic`.
    fn encoded(
        &mut self,
        topic: &'static str,
        t_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), RecordError>,
    ) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = encode(&mut buf).and_then(|()| self.raw(topic, t_ns, &buf));
        self.buf = buf;
        r
    }

    /// `/tf`.
    pub fn tf(&mut self, t_ns: u64, msg: &FrameTransforms) -> Result<(), RecordError> {
        self.proto(topics::TF, t_ns, msg)
    }

    /// `/robots`.
    pub fn robots(&mut self, t_ns: u64, msg: &PosesInFrame) -> Result<(), RecordError> {
        self.proto(topics::ROBOTS, t_ns, msg)
    }

    /// `/scene`.
    pub fn scene(&mut self, t_ns: u64, msg: &SceneUpdate) -> Result<(), RecordError> {
        self.proto(topics::SCENE, t_ns, msg)
    }

    /// `/dcm/map`.
    pub fn grid(&mut self, t_ns: u64, msg: &Grid) -> Result<(), RecordError> {
        self.proto(topics::MAP, t_ns, msg)
    }

    /// `/log`: one line from `name` at `level`.
    pub fn log_line(
        &mut self,
        t_ns: u64,
        level: Level,
        name: &str,
        message: &str,
    ) -> Result<(), RecordError> {
        let msg = Log {
            timestamp: Some(crate::scene::timestamp(t_ns)),
            level: level as i32,
            message: message.into(),
            name: name.into(),
            file: String::new(),
            line: 0,
        };
        self.proto(topics::LOG, t_ns, &msg)
    }

    /// A JSON topic of [`crate::topics`].
    pub fn json<T: Serialize>(
        &mut self,
        topic: &'static str,
        t_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.encoded(topic, t_ns, |buf| {
            serde_json::to_writer(buf, msg).map_err(|e| RecordError::Encode(e.to_string()))
        })
    }

    /// Messages logged per topic so far.
    pub fn counts(&self) -> &BTreeMap<&'static str, u64> {
        &self.counts
    }

    /// The files written so far (the current part last).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Flushes the current part.
    pub fn flush(&self) -> Result<(), RecordError> {
        if let Some(h) = &self.handle {
            h.flush()?;
        }
        Ok(())
    }

    /// Finishes the current part (writes the MCAP index and footer); returns the files.
    pub fn close(mut self) -> Result<Vec<PathBuf>, RecordError> {
        if let Some(h) = self.handle.take() {
            h.close()?;
        }
        Ok(std::mem::take(&mut self.files))
    }
}
