//! Reading the records of a log in order, streaming (the log can be far larger than memory),
//! with recovery from damage:
//! - a record whose tag or CRC does not match is skipped; the reader then looks for the next
//!   valid record byte by byte, so even a stretch of garbage of any length (or a record
//!   shifted by a torn write) costs only the records it overlaps;
//! - bytes after the last valid record are the *tail*: fewer than one record is a truncated
//!   last record (a crash mid-write); more is a damaged end. Either way the caller truncates
//!   the file to [`ScanReport::good_end`].

use std::io::{self, Read};

use super::format::{LogRecord, RECORD_LEN};

/// Bytes read from the file at a time.
const CHUNK: usize = 1 << 20;

/// What a scan found. Offsets are relative to the first record (just after the header).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScanReport {
    /// Valid records handed to the callback.
    pub records: u64,
    /// Damaged stretches between valid records (each reported once).
    pub corrupt_spans: u64,
    /// Records lost in those stretches: each stretch counts `ceil(bytes / RECORD_LEN)`.
    pub corrupt_records: u64,
    /// Bytes in those stretches.
    pub corrupt_bytes: u64,
    /// Bytes after the last valid record.
    pub tail_bytes: u64,
    /// End of the last valid record: where the file should end.
    pub good_end: u64,
}

impl ScanReport {
    /// True when the tail is shorter than one record: a truncated last record.
    pub fn truncated_record(&self) -> bool {
        self.tail_bytes > 0 && self.tail_bytes < RECORD_LEN as u64
    }

    /// Records probably lost in a damaged tail of at least one record's length.
    pub fn corrupt_tail_records(&self) -> u64 {
        if self.tail_bytes >= RECORD_LEN as u64 {
            self.tail_bytes.div_ceil(RECORD_LEN as u64)
        } else {
            0
        }
    }
}

/// Reads every valid record from `r` (positioned at the first record) and calls `f` on each,
/// in file order.
pub fn scan<R: Read>(mut r: R, mut f: impl FnMut(&LogRecord)) -> io::Result<ScanReport> {
    let mut rep = ScanReport::default();
    let mut buf = vec![0u8; CHUNK + RECORD_LEN];
    let mut have = 0usize; // valid bytes in buf
    let mut i = 0usize; // cursor in buf
    let mut base = 0u64; // offset of buf[0]
    let mut eof = false;
    let mut corrupt_from: Option<u64> = None;
    loop {
        if have - i < RECORD_LEN && !eof {
            buf.copy_within(i..have, 0);
            have -= i;
            base += i as u64;
            i = 0;
            while have < buf.len() {
                match r.read(&mut buf[have..]) {
                    Ok(0) => {
                        eof = true;
                        break;
                    }
                    Ok(n) => have += n,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) => return Err(e),
                }
            }
        }
        if have - i < RECORD_LEN {
            break;
        }
        let at = base + i as u64;
        match LogRecord::decode(&buf[i..i + RECORD_LEN]) {
            Some(rec) => {
                if let Some(from) = corrupt_from.take() {
                    let bytes = at - from;
                    rep.corrupt_spans += 1;
                    rep.corrupt_bytes += bytes;
                    rep.corrupt_records += bytes.div_ceil(RECORD_LEN as u64);
                }
                f(&rec);
                rep.records += 1;
                i += RECORD_LEN;
                rep.good_end = at + RECORD_LEN as u64;
            }
            None => {
                corrupt_from.get_or_insert(at);
                i += 1;
            }
        }
    }
    let end = base + have as u64;
    rep.tail_bytes = end - rep.good_end;
    Ok(rep)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(k: u64) -> LogRecord {
        LogRecord {
            stamp_ns: k,
            tx: (k % 5) as u16,
            rx: ((k + 1) % 5) as u16,
            rssi_db: -20.0 - k as f32 * 0.01,
            tx_pos: [k as f64, 1.0],
            rx_pos: [2.0, -(k as f64)],
        }
    }

    fn bytes(n: u64) -> Vec<u8> {
        (0..n).flat_map(|k| rec(k).encode()).collect()
    }

    fn stamps(b: &[u8]) -> (Vec<u64>, ScanReport) {
        let mut got = vec![];
        let rep = scan(b, |r| got.push(r.stamp_ns)).unwrap();
        (got, rep)
    }

    #[test]
    fn clean_log_reads_everything() {
        let (got, rep) = stamps(&bytes(100));
        assert_eq!(got, (0..100).collect::<Vec<_>>());
        assert_eq!(rep.records, 100);
        assert_eq!(rep.tail_bytes, 0);
        assert_eq!(rep.good_end, 100 * RECORD_LEN as u64);
        assert_eq!(stamps(&[]).1, ScanReport::default());
    }

    #[test]
    fn garbage_in_the_middle_costs_only_what_it_overlaps() {
        let mut b = bytes(10);
        // 30 bytes of garbage inside record 4 and 3 extra bytes shifting the rest.
        for x in &mut b[4 * RECORD_LEN + 5..4 * RECORD_LEN + 35] {
            *x ^= 0x5a;
        }
        b.splice(6 * RECORD_LEN..6 * RECORD_LEN, [1u8, 2, 3]);
        let (got, rep) = stamps(&b);
        assert_eq!(got, vec![0, 1, 2, 3, 5, 6, 7, 8, 9]);
        assert_eq!(rep.corrupt_spans, 2);
        assert_eq!(rep.corrupt_records, 2);
        assert_eq!(rep.corrupt_bytes, RECORD_LEN as u64 + 3);
        assert_eq!(rep.tail_bytes, 0);
    }

    #[test]
    fn reads_across_chunk_boundaries() {
        // More than one chunk, with damage straddling the first boundary.
        let n = (CHUNK / RECORD_LEN) as u64 * 2 + 7;
        let mut b = bytes(n);
        let k = CHUNK / RECORD_LEN; // record starting just before the boundary
        b[k * RECORD_LEN + 10] ^= 1;
        let (got, rep) = stamps(&b);
        assert_eq!(got.len() as u64, n - 1);
        assert!(!got.contains(&(k as u64)));
        assert_eq!(rep.corrupt_records, 1);
    }

    #[test]
    fn tails_are_reported() {
        let mut b = bytes(3);
        b.extend_from_slice(&rec(3).encode()[..20]);
        let (got, rep) = stamps(&b);
        assert_eq!(got.len(), 3);
        assert!(rep.truncated_record());
        assert_eq!(rep.tail_bytes, 20);
        assert_eq!(rep.good_end, 3 * RECORD_LEN as u64);
        // A zero-filled (torn) record and a half at the end: a damaged tail.
        let mut b = bytes(3);
        b.extend_from_slice(&[0u8; RECORD_LEN + 28]);
        let rep = stamps(&b).1;
        assert!(!rep.truncated_record());
        assert_eq!(rep.corrupt_tail_records(), 2);
        assert_eq!(rep.corrupt_spans, 0);
    }
}
