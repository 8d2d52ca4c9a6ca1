//! The model snapshot's binary record ([`crate::topics::MODEL`]): what the policy evaluates,
//! exactly (little-endian `f64` bits), so a replay loads the same snapshot the run loaded.
//!
//! Layout: magic `DCMGP001`, then `u64` seq, stamp_ns, q, form tag (0 paper, 1 lcb), then `f64`
//! beta, margin, sigma_f, length, then q inputs of 4 `f64`, q alphas, and q (q + 1) / 2
//! packed Cholesky entries (row-major lower triangle).

use crate::RecordError;

const MAGIC: &[u8; 8] = b"DCMGP001";
/// Largest Q a record may claim (a corrupt count must not allocate without bound).
pub const MAX_Q: u64 = 100_000;

/// A decoded (or to-be-encoded) snapshot, owned.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SnapshotRecord {
    /// The snapshot's sequence number.
    pub seq: u64,
    /// Its publish stamp (ns).
    pub stamp_ns: u64,
    /// Barrier form: `None` is the paper's h = mu - sigma^2, `Some((beta, margin))` the LCB.
    pub lcb: Option<(f64, f64)>,
    /// Kernel sigma_f (dB).
    pub sigma_f: f64,
    /// Kernel length (m).
    pub length: f64,
    /// Inputs (Q).
    pub x: Vec<[f64; 4]>,
    /// alpha (Q).
    pub alpha: Vec<f64>,
    /// Packed L (Q (Q + 1) / 2).
    pub chol: Vec<f64>,
}

/// Encodes a snapshot from borrowed arrays (no intermediate copy).
#[allow(clippy::too_many_arguments)]
pub fn encode(
    seq: u64,
    stamp_ns: u64,
    lcb: Option<(f64, f64)>,
    sigma_f: f64,
    length: f64,
    x: &[[f64; 4]],
    alpha: &[f64],
    chol: &[f64],
    out: &mut Vec<u8>,
) {
    out.clear();
    out.reserve(8 * (9 + 4 * x.len() + alpha.len() + chol.len()));
    out.extend_from_slice(MAGIC);
    let (tag, beta, margin) = match lcb {
        None => (0u64, 0.0, 0.0),
        Some((b, m)) => (1, b, m),
    };
    for v in [seq, stamp_ns, x.len() as u64, tag] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [beta, margin, sigma_f, length] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for p in x {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for v in alpha.iter().chain(chol) {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

struct Cursor<'a> {
    buf: &'a [u8],
}

impl Cursor<'_> {
    fn word(&mut self) -> Result<[u8; 8], RecordError> {
        let (head, rest) = self
            .buf
            .split_first_chunk::<8>()
            .ok_or(RecordError::Snapshot("record too short"))?;
        self.buf = rest;
        Ok(*head)
    }
    fn u64(&mut self) -> Result<u64, RecordError> {
        Ok(u64::from_le_bytes(self.word()?))
    }
    fn f64(&mut self) -> Result<f64, RecordError> {
        Ok(f64::from_le_bytes(self.word()?))
    }
}

/// Decodes a record; a wrong magic, a count past [`MAX_Q`] or a length that disagrees with Q
/// is an error.
pub fn decode(buf: &[u8]) -> Result<SnapshotRecord, RecordError> {
    let Some((magic, rest)) = buf.split_first_chunk::<8>() else {
        return Err(RecordError::Snapshot("record too short"));
    };
    if magic != MAGIC {
        return Err(RecordError::Snapshot("not a dcm GP snapshot record"));
    }
    let mut c = Cursor { buf: rest };
    let seq = c.u64()?;
    let stamp_ns = c.u64()?;
    let q = c.u64()?;
    let tag = c.u64()?;
    if q > MAX_Q {
        return Err(RecordError::Snapshot("snapshot claims too many points"));
    }
    let q = q as usize;
    let words = 4 * q + q + q * (q + 1) / 2;
    if c.buf.len() != 8 * (4 + words) {
        return Err(RecordError::Snapshot(
            "snapshot record length disagrees with its point count",
        ));
    }
    let beta = c.f64()?;
    let margin = c.f64()?;
    let lcb = match tag {
        0 => None,
        1 => Some((beta, margin)),
        _ => return Err(RecordError::Snapshot("unknown barrier form")),
    };
    let sigma_f = c.f64()?;
    let length = c.f64()?;
    let mut x = Vec::with_capacity(q);
    for _ in 0..q {
        x.push([c.f64()?, c.f64()?, c.f64()?, c.f64()?]);
    }
    let mut alpha = Vec::with_capacity(q);
    for _ in 0..q {
        alpha.push(c.f64()?);
    }
    let n = q * (q + 1) / 2;
    let mut chol = Vec::with_capacity(n);
    for _ in 0..n {
        chol.push(c.f64()?);
    }
    Ok(SnapshotRecord {
        seq,
        stamp_ns,
        lcb,
        sigma_f,
        length,
        x,
        alpha,
        chol,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SnapshotRecord {
        SnapshotRecord {
            seq: 7,
            stamp_ns: 123_456_789,
            lcb: Some((2.0, 1.0)),
            sigma_f: 5.0,
            length: 0.4,
            x: vec![
                [0.1, -0.2, 1.0 / 3.0, 4.0],
                [f64::MIN_POSITIVE, 2.0, 3.0, -0.0],
            ],
            alpha: vec![0.5, -1e-300],
            chol: vec![1.0, 0.25, std::f64::consts::PI],
        }
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let s = sample();
        let mut buf = vec![];
        encode(
            s.seq, s.stamp_ns, s.lcb, s.sigma_f, s.length, &s.x, &s.alpha, &s.chol, &mut buf,
        );
        assert_eq!(buf.len(), 8 * (9 + 8 + 2 + 3));
        let d = decode(&buf).unwrap();
        assert_eq!(d, s);
        assert_eq!(d.x[1][3].to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn corrupt_records_are_errors() {
        let s = sample();
        let mut buf = vec![];
        encode(
            s.seq, s.stamp_ns, None, s.sigma_f, s.length, &s.x, &s.alpha, &s.chol, &mut buf,
        );
        assert!(decode(&buf[..buf.len() - 1]).is_err());
        assert!(decode(&buf[..5]).is_err());
        let mut bad = buf.clone();
        bad[0] = b'X';
        assert!(decode(&bad).is_err());
        // A huge point count is refused before allocating.
        let mut huge = buf.clone();
        huge[24..32].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(decode(&huge).is_err());
        let mut tag = buf;
        tag[32..40].copy_from_slice(&9u64.to_le_bytes());
        assert!(decode(&tag).is_err());
    }
}
