//! Persistence of every accepted sample: the append-only, checksummed `samples.log` (layout in
//! the crate documentation), its streaming reader with damage recovery, and the writer.

mod file;
mod format;
mod scan;

pub use file::{
    LOG_FILE, LoadReport, LogCounters, LogError, MAX_BUFFERED_RECORDS, RewriteReport, SampleLog,
    rewrite,
};
pub use format::{
    FILE_MAGIC, FORMAT_VERSION, HEADER_LEN, HeaderError, LogHeader, LogRecord, RECORD_LEN,
    RECORD_TAG,
};
pub use scan::{ScanReport, scan};
