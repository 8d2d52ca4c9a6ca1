//! [`SampleLog`]: the append-only `samples.log` in the state directory.
//!
//! Opening checks the header against the scenario's data rule, replays every valid record
//! through a callback (the caller feeds them to the GP), cuts a truncated or damaged tail, and
//! positions the writer after the last good record. Appends go to an in-memory buffer that
//! [`SampleLog::flush`] writes at the end of the good part of the file; a failed write is
//! undone (the file is cut back) and retried at the next flush, so a write error never leaves
//! a half record in the middle of the file.

use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use dcm_core::data::DataRule;

use super::format::{HEADER_LEN, HeaderError, LogHeader, LogRecord, RECORD_LEN};
use super::scan::{ScanReport, scan};

/// File name of the log inside the state directory.
pub const LOG_FILE: &str = "samples.log";

/// Records held in memory at most while the disk refuses writes (~3.7 MB); beyond this,
/// appended records are counted as [`LogCounters::dropped`] (they are still learned).
pub const MAX_BUFFERED_RECORDS: usize = 65_536;

/// Errors of the sample log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// A file operation failed.
    #[error("{path}: {op}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The cause.
        source: io::Error,
    },
    /// The header is unreadable or of another format.
    #[error(
        "{path}: {reason}; refusing to use it (start with --discard-state to move it aside and begin a new log)"
    )]
    BadHeader {
        /// The log.
        path: PathBuf,
        /// What is wrong.
        reason: HeaderError,
    },
    /// The log was written under another data rule.
    #[error(
        "{path}: written for eps = {file_eps} dB, psi = {file_psi} dB, but the scenario has eps = {eps} dB, psi = {psi} dB; its labels R - eps would be wrong. Refusing to use it (start with --discard-state to move it aside and begin a new log)"
    )]
    RuleMismatch {
        /// The log.
        path: PathBuf,
        /// eps in the file.
        file_eps: f64,
        /// psi in the file.
        file_psi: f64,
        /// eps of the scenario.
        eps: f64,
        /// psi of the scenario.
        psi: f64,
    },
}

/// What opening the log found and did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// The log file.
    pub path: PathBuf,
    /// A new log was started (no file, an empty one, or an incomplete header).
    pub created: bool,
    /// The file existed with an incomplete header (a crash while creating it); rewritten.
    pub partial_header_bytes: u64,
    /// An incompatible log was moved here (`--discard-state`).
    pub discarded_to: Option<PathBuf>,
    /// What the record scan found.
    pub scan: ScanReport,
    /// Bytes cut from the end of the file (truncated or damaged tail).
    pub cut_bytes: u64,
}

impl LoadReport {
    /// Records replayed.
    pub fn records(&self) -> u64 {
        self.scan.records
    }

    /// Damaged records skipped in the middle or lost at the end.
    pub fn corrupt_records(&self) -> u64 {
        self.scan.corrupt_records + self.scan.corrupt_tail_records()
    }

    /// True when the last record was cut short (crash mid-write).
    pub fn truncated_record(&self) -> bool {
        self.scan.truncated_record()
    }
}

/// Counters of the writer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogCounters {
    /// Records appended to the buffer.
    pub appended: u64,
    /// Records written to the file.
    pub written: u64,
    /// Records not persisted because the buffer was full (disk failing for a long time).
    pub dropped: u64,
    /// Failed writes (each retried at the next flush).
    pub write_errors: u64,
    /// Successful flushes that wrote something.
    pub flushes: u64,
    /// Successful fsyncs.
    pub syncs: u64,
    /// Compactions (the log reached `ingest.max_log_mb`).
    pub compactions: u64,
    /// Records removed by compaction, oldest first (each one counted; none silently).
    pub compacted: u64,
}

/// The open log (see the module docs).
#[derive(Debug)]
pub struct SampleLog {
    file: File,
    path: PathBuf,
    /// Encoded records not yet written.
    buf: Vec<u8>,
    /// Length of the file up to the last record known to be written completely.
    good_len: u64,
    last_flush: Instant,
    counters: LogCounters,
    /// Most bytes of the file (`ingest.max_log_mb`); `None`: unbounded.
    max_bytes: Option<u64>,
}

/// What a [`rewrite`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RewriteReport {
    /// Valid records read.
    pub read: u64,
    /// Records written to the new file.
    pub kept: u64,
    /// Records removed.
    pub removed: u64,
    /// Damaged records of the old file (not copied).
    pub corrupt: u64,
    /// Bytes of the new file.
    pub bytes: u64,
}

/// Rewrites the log at `path` keeping the valid records for which `keep(index, record)` is
/// true (index: position among the valid records, oldest 0) and appending `extra` (encoded
/// records), atomically: the new log is written to `<path>.tmp`, fsynced and renamed over the
/// old one, so a crash leaves either the old or the new file. The header is kept as is and
/// must be valid.
pub fn rewrite(
    path: &Path,
    mut keep: impl FnMut(u64, &LogRecord) -> bool,
    extra: &[u8],
) -> Result<RewriteReport, LogError> {
    let io = |op: &'static str| {
        let path = path.to_path_buf();
        move |source| LogError::Io { path, op, source }
    };
    let mut old = File::open(path).map_err(io("open"))?;
    let mut hb = [0u8; HEADER_LEN];
    old.read_exact(&mut hb).map_err(io("read header"))?;
    LogHeader::decode(&hb).map_err(|reason| LogError::BadHeader {
        path: path.to_path_buf(),
        reason,
    })?;
    let tmp = path.with_extension("log.tmp");
    let mut out = io::BufWriter::with_capacity(
        1 << 20,
        File::create(&tmp).map_err(io("create the rewrite"))?,
    );
    let mut rep = RewriteReport::default();
    let mut werr: Option<io::Error> = None;
    out.write_all(&hb).map_err(io("write the rewrite"))?;
    let scanned = scan(&old, |r| {
        let i = rep.read;
        rep.read += 1;
        if keep(i, r) {
            rep.kept += 1;
            if werr.is_none()
                && let Err(e) = out.write_all(&r.encode())
            {
                werr = Some(e);
            }
        } else {
            rep.removed += 1;
        }
    })
    .map_err(io("read records"))?;
    if let Some(e) = werr {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("write the rewrite")(e));
    }
    rep.corrupt = scanned.corrupt_records + scanned.corrupt_tail_records();
    out.write_all(extra).map_err(io("write the rewrite"))?;
    let file = out
        .into_inner()
        .map_err(|e| io("write the rewrite")(e.into_error()))?;
    file.sync_all().map_err(io("fsync the rewrite"))?;
    rep.bytes = file.metadata().map_err(io("stat"))?.len();
    drop(file);
    std::fs::rename(&tmp, path).map_err(io("rename the rewrite"))?;
    if let Some(dir) = path.parent() {
        sync_dir(dir);
    }
    Ok(rep)
}

impl SampleLog {
    /// Opens (or creates) `<dir>/samples.log` for `rule`, calling `replay` on every valid
    /// record in order. With `discard_state`, a log of another format or rule is renamed to
    /// `samples.log.discarded-<unix seconds>` and a new one is started; without it, such a
    /// log is an error.
    pub fn open(
        dir: &Path,
        rule: &DataRule,
        discard_state: bool,
        replay: impl FnMut(&LogRecord),
    ) -> Result<(SampleLog, LoadReport), LogError> {
        std::fs::create_dir_all(dir).map_err(|source| LogError::Io {
            path: dir.to_path_buf(),
            op: "create state directory",
            source,
        })?;
        let path = dir.join(LOG_FILE);
        let mut report = LoadReport {
            path: path.clone(),
            ..LoadReport::default()
        };
        let io = |op: &'static str| {
            let path = path.clone();
            move |source| LogError::Io { path, op, source }
        };
        let mut file = open_rw(&path).map_err(io("open"))?;
        let len = file.metadata().map_err(io("stat"))?.len();
        if len < HEADER_LEN as u64 {
            report.created = true;
            report.partial_header_bytes = len;
            write_header(&mut file, rule).map_err(io("write header"))?;
            sync_dir(dir);
        } else {
            let mut hb = [0u8; HEADER_LEN];
            file.seek(SeekFrom::Start(0)).map_err(io("seek"))?;
            file.read_exact(&mut hb).map_err(io("read header"))?;
            let problem = match LogHeader::decode(&hb) {
                Err(reason) => Some(LogError::BadHeader {
                    path: path.clone(),
                    reason,
                }),
                Ok(h) if !h.same_rule(rule.eps, rule.psi) => Some(LogError::RuleMismatch {
                    path: path.clone(),
                    file_eps: h.eps,
                    file_psi: h.psi,
                    eps: rule.eps,
                    psi: rule.psi,
                }),
                Ok(_) => None,
            };
            if let Some(err) = problem {
                if !discard_state {
                    return Err(err);
                }
                drop(file);
                let aside = discard(&path).map_err(io("move the old log aside"))?;
                report.discarded_to = Some(aside);
                report.created = true;
                file = open_rw(&path).map_err(io("create"))?;
                write_header(&mut file, rule).map_err(io("write header"))?;
                sync_dir(dir);
            }
        }
        if !report.created {
            // The file is positioned just after the header.
            report.scan = scan(&file, replay).map_err(io("read records"))?;
        }
        let good_len = HEADER_LEN as u64 + report.scan.good_end;
        let len = file.metadata().map_err(io("stat"))?.len();
        if len > good_len {
            file.set_len(good_len)
                .map_err(io("truncate the damaged tail"))?;
            file.sync_all().map_err(io("fsync"))?;
            report.cut_bytes = len - good_len;
        }
        file.seek(SeekFrom::Start(good_len)).map_err(io("seek"))?;
        Ok((
            SampleLog {
                file,
                path,
                buf: Vec::with_capacity(RECORD_LEN * 8192),
                good_len,
                last_flush: Instant::now(),
                counters: LogCounters::default(),
                max_bytes: None,
            },
            report,
        ))
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The writer's counters.
    pub fn counters(&self) -> &LogCounters {
        &self.counters
    }

    /// Records buffered and not yet written.
    pub fn buffered(&self) -> usize {
        self.buf.len() / RECORD_LEN
    }

    /// Bytes of the file that hold complete records (header included).
    pub fn good_len(&self) -> u64 {
        self.good_len
    }

    /// Buffers one record (written by the next [`SampleLog::flush`]). Never fails: when the
    /// buffer is full the record is counted as dropped.
    pub fn append(&mut self, rec: &LogRecord) {
        self.counters.appended += 1;
        if self.buf.len() >= MAX_BUFFERED_RECORDS * RECORD_LEN {
            self.counters.dropped += 1;
            return;
        }
        self.buf.extend_from_slice(&rec.encode());
    }

    /// Bounds the file to `max_bytes` (`ingest.max_log_mb`): when a flush would pass it, the
    /// log is compacted to at most half of it, oldest records first ([`SampleLog::compact`]).
    pub fn set_max_bytes(&mut self, max_bytes: Option<u64>) {
        self.max_bytes = max_bytes.map(|m| m.max((HEADER_LEN + 2 * RECORD_LEN) as u64));
    }

    /// Rewrites the log (atomically) with only the newest records, buffered ones included,
    /// that fit in `target` bytes; every removed record is counted in
    /// [`LogCounters::compacted`]. The GP in memory is not touched: it keeps what it learned;
    /// a restart replays the newest records (the GP's active set is far smaller than the
    /// bound and evicts the least recently used points, so it forgets the oldest first too).
    pub fn compact(&mut self, target: u64) -> Result<(), LogError> {
        let rl = RECORD_LEN as u64;
        let keep_total = target.saturating_sub(HEADER_LEN as u64) / rl;
        let buffered = (self.buf.len() / RECORD_LEN) as u64;
        let drop_buf = buffered.saturating_sub(keep_total);
        let file_records = self.good_len.saturating_sub(HEADER_LEN as u64) / rl;
        let file_keep = keep_total.saturating_sub(buffered).min(file_records);
        // Records at the end of the file are whole (the writer only appends whole records);
        // count the valid ones first so "the newest file_keep" is exact even after damage.
        let mut valid = 0u64;
        self.file
            .seek(SeekFrom::Start(HEADER_LEN as u64))
            .map_err(|source| LogError::Io {
                path: self.path.clone(),
                op: "seek",
                source,
            })?;
        scan(&self.file, |_| valid += 1).map_err(|source| LogError::Io {
            path: self.path.clone(),
            op: "read records",
            source,
        })?;
        let first = valid.saturating_sub(file_keep);
        let extra_from = (drop_buf as usize) * RECORD_LEN;
        let extra = self.buf.get(extra_from..).unwrap_or(&[]);
        let rep = rewrite(&self.path, |i, _| i >= first, extra)?;
        let file = open_rw(&self.path).map_err(|source| LogError::Io {
            path: self.path.clone(),
            op: "reopen after compaction",
            source,
        })?;
        self.file = file;
        self.good_len = rep.bytes;
        self.file
            .seek(SeekFrom::Start(self.good_len))
            .map_err(|source| LogError::Io {
                path: self.path.clone(),
                op: "seek",
                source,
            })?;
        self.counters.written += buffered - drop_buf;
        self.counters.compacted += rep.removed + drop_buf;
        self.counters.compactions += 1;
        self.counters.flushes += 1;
        self.buf.clear();
        Ok(())
    }

    /// Writes the buffered records. On failure the file is cut back to the last complete
    /// record and the records stay buffered for the next attempt. A flush that would pass
    /// the bound ([`SampleLog::set_max_bytes`]) compacts the log instead.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.last_flush = Instant::now();
        if self.buf.is_empty() {
            return Ok(());
        }
        if let Some(max) = self.max_bytes
            && self.good_len + self.buf.len() as u64 > max
        {
            return self.compact(max / 2);
        }
        let result = self
            .file
            .seek(SeekFrom::Start(self.good_len))
            .and_then(|_| self.file.write_all(&self.buf));
        match result {
            Ok(()) => {
                let n = self.buf.len();
                self.good_len += n as u64;
                self.counters.written += (n / RECORD_LEN) as u64;
                self.counters.flushes += 1;
                self.buf.clear();
                Ok(())
            }
            Err(source) => {
                self.counters.write_errors += 1;
                // Best effort: remove a partial write so the file keeps whole records.
                let _ = self.file.set_len(self.good_len);
                Err(LogError::Io {
                    path: self.path.clone(),
                    op: "append records",
                    source,
                })
            }
        }
    }

    /// Flushes when `every` has passed since the last flush.
    pub fn flush_if_due(&mut self, every: Duration) -> Result<(), LogError> {
        if self.last_flush.elapsed() >= every {
            self.flush()
        } else {
            Ok(())
        }
    }

    /// Flushes and fsyncs (at shutdown).
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.flush()?;
        self.file.sync_all().map_err(|source| LogError::Io {
            path: self.path.clone(),
            op: "fsync",
            source,
        })?;
        self.counters.syncs += 1;
        Ok(())
    }
}

fn open_rw(path: &Path) -> io::Result<File> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
}

/// Makes a new directory entry durable (best effort: not every file system supports it).
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

fn write_header(file: &mut File, rule: &DataRule) -> io::Result<()> {
    file.set_len(0)?;
    file.seek(SeekFrom::Start(0))?;
    file.write_all(&LogHeader::new(rule.eps, rule.psi).encode())?;
    file.sync_all()
}

/// Renames the log to a free `samples.log.discarded-<secs>[-<n>]` name.
fn discard(path: &Path) -> io::Result<PathBuf> {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let mut n = 0u32;
    loop {
        let name = if n == 0 {
            format!("{LOG_FILE}.discarded-{secs}")
        } else {
            format!("{LOG_FILE}.discarded-{secs}-{n}")
        };
        let aside = path.with_file_name(name);
        if !aside.exists() {
            std::fs::rename(path, &aside)?;
            return Ok(aside);
        }
        n += 1;
    }
}
