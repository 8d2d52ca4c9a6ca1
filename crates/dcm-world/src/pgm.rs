//! Binary greyscale PGM (`P5`) reader, 8-bit only.

use std::path::Path;

use crate::error::WorldError;

/// An 8-bit greyscale image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pgm {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Maximum grey value declared in the header (1..=255).
    pub maxval: u8,
    /// `width * height` pixels, row-major, row 0 at the top of the image.
    pub pixels: Vec<u8>,
}

impl Pgm {
    /// Reads a PGM file.
    pub fn load(path: &Path) -> Result<Pgm, WorldError> {
        let bytes = std::fs::read(path).map_err(|e| WorldError::io(path, e))?;
        Pgm::parse(path, &bytes)
    }

    /// Parses PGM bytes (`path` only names the source in errors).
    ///
    /// Accepts the `P5` magic, whitespace and `#` comments between header tokens, a maxval
    /// of 1..=255, and exactly one whitespace byte before the pixel data. Bytes after the
    /// pixels are ignored.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Pgm, WorldError> {
        let header = |reason: String| WorldError::PgmHeader {
            file: path.to_path_buf(),
            reason,
        };
        let magic = bytes.get(..2).unwrap_or(bytes);
        if magic != b"P5" {
            return Err(header(format!(
                "bad magic number {:?}: expected \"P5\" (binary greymap)",
                String::from_utf8_lossy(magic)
            )));
        }
        let mut cursor = Cursor { bytes, pos: 2 };
        let width = cursor.number(&header, "width")?;
        let height = cursor.number(&header, "height")?;
        let maxval = cursor.number(&header, "maxval")?;
        if width == 0 || height == 0 {
            return Err(header(format!("empty image {width} x {height}")));
        }
        let maxval = match u8::try_from(maxval) {
            Ok(m) if m > 0 => m,
            _ => {
                return Err(header(format!(
                    "maxval {maxval} unsupported: need 1..=255 (8-bit)"
                )));
            }
        };
        match bytes.get(cursor.pos) {
            Some(b) if b.is_ascii_whitespace() => cursor.pos += 1,
            _ => return Err(header("no whitespace after maxval".into())),
        }
        let expected = width
            .checked_mul(height)
            .ok_or_else(|| header(format!("image size {width} x {height} overflows")))?;
        let data = &bytes[cursor.pos..];
        if data.len() < expected {
            return Err(WorldError::PgmTruncated {
                file: path.to_path_buf(),
                expected,
                found: data.len(),
            });
        }
        Ok(Pgm {
            width,
            height,
            maxval,
            pixels: data[..expected].to_vec(),
        })
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    /// Skips whitespace and comments, then reads a decimal number.
    fn number(
        &mut self,
        header: &impl Fn(String) -> WorldError,
        what: &str,
    ) -> Result<usize, WorldError> {
        loop {
            match self.bytes.get(self.pos) {
                Some(b) if b.is_ascii_whitespace() => self.pos += 1,
                Some(b'#') => {
                    while let Some(&b) = self.bytes.get(self.pos) {
                        self.pos += 1;
                        if b == b'\n' || b == b'\r' {
                            break;
                        }
                    }
                }
                _ => break,
            }
        }
        let start = self.pos;
        while self.bytes.get(self.pos).is_some_and(u8::is_ascii_digit) {
            self.pos += 1;
        }
        let digits = &self.bytes[start..self.pos];
        if digits.is_empty() {
            let found = match self.bytes.get(self.pos) {
                Some(&b) => format!("{:?}", b as char),
                None => "end of file".to_string(),
            };
            return Err(header(format!("expected {what}, found {found}")));
        }
        std::str::from_utf8(digits)
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| header(format!("{what} too large")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(bytes: &[u8]) -> Result<Pgm, WorldError> {
        Pgm::parse(Path::new("m.pgm"), bytes)
    }

    #[test]
    fn parses_with_comments() {
        let mut b = b"P5\n# made by hand\n3 # width\n2\n255\n".to_vec();
        b.extend_from_slice(&[0, 1, 2, 3, 4, 5, 99]);
        let p = parse(&b).unwrap();
        assert_eq!((p.width, p.height, p.maxval), (3, 2, 255));
        assert_eq!(p.pixels, vec![0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn rejects_bad_headers() {
        let e = parse(b"P2\n1 1\n255\n0").unwrap_err().to_string();
        assert!(e.contains("m.pgm: PGM header: bad magic"), "{e}");
        let e = parse(b"P5\n2 x\n255\n").unwrap_err().to_string();
        assert!(e.contains("expected height"), "{e}");
        let e = parse(b"P5 1 1 65535\n00").unwrap_err().to_string();
        assert!(e.contains("maxval 65535"), "{e}");
        assert!(parse(b"P5 0 1 255\n").is_err());
        assert!(parse(b"").is_err());
        let e = parse(b"P5 2 2 255\n\x01\x02\x03").unwrap_err();
        assert!(matches!(
            e,
            WorldError::PgmTruncated {
                expected: 4,
                found: 3,
                ..
            }
        ));
    }
}
