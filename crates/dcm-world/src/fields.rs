//! Field parsers shared by the text loaders: each error names file, line and field.

use std::path::Path;

use crate::error::WorldError;

/// Where a field comes from, for error messages.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FieldAt<'a> {
    /// The file being parsed.
    pub file: &'a Path,
    /// 1-based line number.
    pub line: usize,
    /// Field name.
    pub field: &'static str,
}

impl FieldAt<'_> {
    fn parse_error(&self, reason: String) -> WorldError {
        WorldError::Parse {
            file: self.file.to_path_buf(),
            line: self.line,
            field: self.field,
            reason,
        }
    }
}

/// Parses a finite `f64`; NaN and infinities are rejected with [`WorldError::NonFinite`].
pub(crate) fn parse_f64(at: FieldAt<'_>, text: &str) -> Result<f64, WorldError> {
    let text = text.trim();
    let value: f64 = text
        .parse()
        .map_err(|_| at.parse_error(format!("not a number: {text:?}")))?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(WorldError::NonFinite {
            file: at.file.to_path_buf(),
            line: at.line,
            field: at.field,
            value: text.to_string(),
        })
    }
}

/// Parses a non-negative integer.
pub(crate) fn parse_u32(at: FieldAt<'_>, text: &str) -> Result<u32, WorldError> {
    let text = text.trim();
    text.parse()
        .map_err(|_| at.parse_error(format!("not a non-negative integer: {text:?}")))
}

/// Builds a [`WorldError::Parse`] at `at` with a free-form reason.
pub(crate) fn invalid(at: FieldAt<'_>, reason: impl Into<String>) -> WorldError {
    at.parse_error(reason.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at() -> FieldAt<'static> {
        FieldAt {
            file: Path::new("f.txt"),
            line: 3,
            field: "rssi",
        }
    }

    #[test]
    fn parses_plain_numbers() {
        assert_eq!(parse_f64(at(), " -31.5 ").ok(), Some(-31.5));
        assert_eq!(parse_f64(at(), "1e-3").ok(), Some(0.001));
        assert_eq!(parse_u32(at(), "10").ok(), Some(10));
    }

    #[test]
    fn rejects_non_numbers_and_non_finite() {
        let e = parse_f64(at(), "abc").map(|_| ()).unwrap_err().to_string();
        assert_eq!(e, "f.txt:3: field `rssi`: not a number: \"abc\"");
        for bad in ["NaN", "inf", "-infinity"] {
            let e = parse_f64(at(), bad).map(|_| ()).unwrap_err();
            assert!(matches!(e, WorldError::NonFinite { .. }), "{bad}: {e}");
            assert!(e.to_string().contains("field `rssi`"));
        }
        assert!(parse_u32(at(), "-1").is_err());
        assert!(parse_u32(at(), "1.5").is_err());
    }
}
