//! The byte layout of `samples.log` (see the crate documentation for the table): a 40-byte
//! header and fixed-size 56-byte records, little-endian, each protected by a CRC-32
//! (IEEE 802.3, the polynomial of zlib / `crc32fast`).

use dcm_core::Vec2;

use crate::pairing::PairedSample;

/// First 8 bytes of the file.
pub const FILE_MAGIC: [u8; 8] = *b"DCMSMPL\n";
/// Version of this layout.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes of the header.
pub const HEADER_LEN: usize = 40;
/// First 4 bytes of every record; with the CRC it lets the reader find the next record after
/// a damaged stretch.
pub const RECORD_TAG: [u8; 4] = *b"SMP1";
/// Bytes of one record.
pub const RECORD_LEN: usize = 56;

/// The header: the data rule the samples were accepted under.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogHeader {
    /// Layout version ([`FORMAT_VERSION`]).
    pub version: u32,
    /// eps (dB) of the scenario that wrote the log.
    pub eps: f64,
    /// psi (dB) of the scenario that wrote the log.
    pub psi: f64,
}

/// Why a header was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    /// Not a dcm sample log.
    #[error("not a dcm sample log (bad magic)")]
    BadMagic,
    /// Written by another format version.
    #[error("format version {found}, this build reads version {FORMAT_VERSION}")]
    Version {
        /// The version found.
        found: u32,
    },
    /// Another record size than this version's.
    #[error("record length {found}, expected {RECORD_LEN}")]
    RecordLen {
        /// The length found.
        found: u32,
    },
    /// The header's checksum does not match.
    #[error("header checksum mismatch (corrupt header)")]
    BadCrc,
}

impl LogHeader {
    /// A header of this build's version.
    pub fn new(eps: f64, psi: f64) -> Self {
        Self {
            version: FORMAT_VERSION,
            eps,
            psi,
        }
    }

    /// The 40 header bytes.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(&FILE_MAGIC);
        b[8..12].copy_from_slice(&self.version.to_le_bytes());
        b[12..16].copy_from_slice(&(RECORD_LEN as u32).to_le_bytes());
        b[16..24].copy_from_slice(&self.eps.to_le_bytes());
        b[24..32].copy_from_slice(&self.psi.to_le_bytes());
        // 32..36 reserved, zero.
        let crc = crc32fast::hash(&b[0..36]);
        b[36..40].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Parses and checks the header bytes.
    pub fn decode(b: &[u8; HEADER_LEN]) -> Result<LogHeader, HeaderError> {
        if b[0..8] != FILE_MAGIC {
            return Err(HeaderError::BadMagic);
        }
        let version = u32_at(b, 8);
        if version != FORMAT_VERSION {
            return Err(HeaderError::Version { found: version });
        }
        if u32_at(b, 36) != crc32fast::hash(&b[0..36]) {
            return Err(HeaderError::BadCrc);
        }
        let record_len = u32_at(b, 12);
        if record_len as usize != RECORD_LEN {
            return Err(HeaderError::RecordLen { found: record_len });
        }
        Ok(LogHeader {
            version,
            eps: f64_at(b, 16),
            psi: f64_at(b, 24),
        })
    }

    /// True when this header was written for `eps` and `psi` (bit for bit).
    pub fn same_rule(&self, eps: f64, psi: f64) -> bool {
        self.eps.to_bits() == eps.to_bits() && self.psi.to_bits() == psi.to_bits()
    }
}

/// One accepted sample: the reading as received and the paired control points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRecord {
    /// Reading stamp (`CLOCK_MONOTONIC` ns of the run that wrote it; informational).
    pub stamp_ns: u64,
    /// Transmitting robot.
    pub tx: u16,
    /// Receiving robot.
    pub rx: u16,
    /// RSSI (dB), exactly as received (f32), so a replay computes the same label.
    pub rssi_db: f32,
    /// Transmitter's control point (m).
    pub tx_pos: [f64; 2],
    /// Receiver's control point (m).
    pub rx_pos: [f64; 2],
}

impl LogRecord {
    /// The record of a paired reading.
    pub fn from_paired(p: &PairedSample) -> Self {
        Self {
            stamp_ns: p.sample.stamp_ns,
            tx: p.sample.tx,
            rx: p.sample.rx,
            rssi_db: p.sample.rssi_db,
            tx_pos: [p.tx_pos.x, p.tx_pos.y],
            rx_pos: [p.rx_pos.x, p.rx_pos.y],
        }
    }

    /// The RSSI as the GP sees it.
    pub fn rssi(&self) -> f64 {
        f64::from(self.rssi_db)
    }

    /// Transmitter position.
    pub fn tx_vec(&self) -> Vec2 {
        Vec2::new(self.tx_pos[0], self.tx_pos[1])
    }

    /// Receiver position.
    pub fn rx_vec(&self) -> Vec2 {
        Vec2::new(self.rx_pos[0], self.rx_pos[1])
    }

    /// True when the reading and both positions are finite.
    pub fn is_finite(&self) -> bool {
        self.rssi_db.is_finite()
            && self
                .tx_pos
                .iter()
                .chain(&self.rx_pos)
                .all(|v| v.is_finite())
    }

    /// The 56 record bytes.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&RECORD_TAG);
        b[4..12].copy_from_slice(&self.stamp_ns.to_le_bytes());
        b[12..14].copy_from_slice(&self.tx.to_le_bytes());
        b[14..16].copy_from_slice(&self.rx.to_le_bytes());
        b[16..20].copy_from_slice(&self.rssi_db.to_bits().to_le_bytes());
        b[20..28].copy_from_slice(&self.tx_pos[0].to_le_bytes());
        b[28..36].copy_from_slice(&self.tx_pos[1].to_le_bytes());
        b[36..44].copy_from_slice(&self.rx_pos[0].to_le_bytes());
        b[44..52].copy_from_slice(&self.rx_pos[1].to_le_bytes());
        let crc = crc32fast::hash(&b[0..52]);
        b[52..56].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Parses a record; `None` unless the tag and the checksum match.
    pub fn decode(b: &[u8]) -> Option<LogRecord> {
        let b: &[u8; RECORD_LEN] = b.get(..RECORD_LEN)?.try_into().ok()?;
        if b[0..4] != RECORD_TAG || u32_at(b, 52) != crc32fast::hash(&b[0..52]) {
            return None;
        }
        Some(LogRecord {
            stamp_ns: u64::from_le_bytes(array(b, 4)),
            tx: u16::from_le_bytes(array(b, 12)),
            rx: u16::from_le_bytes(array(b, 14)),
            rssi_db: f32::from_bits(u32_at(b, 16)),
            tx_pos: [f64_at(b, 20), f64_at(b, 28)],
            rx_pos: [f64_at(b, 36), f64_at(b, 44)],
        })
    }
}

/// `N` bytes at `at` (callers index within fixed-size arrays; out of range gives zeros).
fn array<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    if let Some(s) = b.get(at..at + N) {
        out.copy_from_slice(s);
    }
    out
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(array(b, at))
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(array(b, at))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec() -> LogRecord {
        LogRecord {
            stamp_ns: 0x0102_0304_0506_0708,
            tx: 3,
            rx: 0x0a0b,
            rssi_db: -27.5,
            tx_pos: [1.25, -2.5],
            rx_pos: [0.1, 3.0e-3],
        }
    }

    #[test]
    fn crc32_is_the_ieee_polynomial() {
        // Check value of CRC-32/ISO-HDLC (the reader's oracle for the format description).
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn record_layout_is_pinned_byte_by_byte() {
        let b = rec().encode();
        assert_eq!(&b[0..4], b"SMP1");
        assert_eq!(&b[4..12], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&b[12..16], &[3, 0, 0x0b, 0x0a]);
        assert_eq!(&b[16..20], &(-27.5f32).to_le_bytes());
        assert_eq!(&b[20..28], &1.25f64.to_le_bytes());
        assert_eq!(&b[44..52], &3.0e-3f64.to_le_bytes());
        assert_eq!(
            u32::from_le_bytes(b[52..56].try_into().unwrap()),
            crc32fast::hash(&b[..52])
        );
        assert_eq!(LogRecord::decode(&b), Some(rec()));
    }

    #[test]
    fn any_flipped_bit_is_detected() {
        let b = rec().encode();
        for byte in 0..RECORD_LEN {
            for bit in 0..8 {
                let mut c = b;
                c[byte] ^= 1 << bit;
                assert_eq!(LogRecord::decode(&c), None, "byte {byte} bit {bit}");
            }
        }
        assert_eq!(LogRecord::decode(&b[..RECORD_LEN - 1]), None);
    }

    #[test]
    fn header_round_trip_and_errors() {
        let h = LogHeader::new(-25.0, -30.0);
        let b = h.encode();
        assert_eq!(&b[0..8], b"DCMSMPL\n");
        assert_eq!(LogHeader::decode(&b), Ok(h));
        assert!(h.same_rule(-25.0, -30.0));
        assert!(!h.same_rule(-20.0, -30.0));
        let mut c = b;
        c[0] = b'X';
        assert_eq!(LogHeader::decode(&c), Err(HeaderError::BadMagic));
        let mut c = b;
        c[8] = 9;
        assert_eq!(
            LogHeader::decode(&c),
            Err(HeaderError::Version { found: 9 })
        );
        let mut c = b;
        c[20] ^= 1;
        assert_eq!(LogHeader::decode(&c), Err(HeaderError::BadCrc));
    }
}
