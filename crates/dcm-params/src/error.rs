//! The one error type of the parameter files (a scenario, the daemons' site file), and the
//! reading and parsing both kinds of file share.

use serde::de::DeserializeOwned;
use std::path::Path;

/// An error in a parameter file. Every message names the file and, for a value out of range,
/// the key, so an operator can fix the file from the message alone.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax, a wrong type or an unknown key (toml's message names the key and the
    /// line).
    #[error("{file}: {message}")]
    Toml {
        /// The file.
        file: String,
        /// toml's message.
        message: String,
    },
    /// A value out of range.
    #[error("{file}: `{key}`: {reason}")]
    Invalid {
        /// The file; a scenario checked after loading (against a world, or one built in
        /// memory by the sweep) names itself by its `name` key instead.
        file: String,
        /// The offending key.
        key: String,
        /// Why.
        reason: String,
    },
    /// A file that this one names is invalid (the site file's `scenario`).
    #[error("{file}: `{key}`: {source}")]
    Referenced {
        /// The naming file.
        file: String,
        /// The key that names the other file.
        key: String,
        /// The other file's error.
        source: Box<FileError>,
    },
}

impl FileError {
    /// A [`FileError::Invalid`].
    pub fn invalid(
        file: impl Into<String>,
        key: impl Into<String>,
        reason: impl Into<String>,
    ) -> FileError {
        FileError::Invalid {
            file: file.into(),
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Reads a parameter file; the error names it.
pub fn read_file(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|source| FileError::Io {
        file: path.display().to_string(),
        source,
    })
}

/// Parses the TOML text of a parameter file (`file` names it in errors).
pub fn parse_toml<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, FileError> {
    toml::from_str(text).map_err(|e| FileError::Toml {
        file: file.to_string(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_file_and_the_key() {
        let e = FileError::invalid("site.toml", "bridge.rate_hz", "must be > 0");
        assert_eq!(e.to_string(), "site.toml: `bridge.rate_hz`: must be > 0");
        let e = read_file(Path::new("/nonexistent/dcm-params.toml")).unwrap_err();
        assert!(matches!(e, FileError::Io { .. }));
        let nested = FileError::Referenced {
            file: "site.toml".into(),
            key: "scenario".into(),
            source: Box::new(e),
        };
        let m = nested.to_string();
        assert!(
            m.starts_with("site.toml: `scenario`: /nonexistent/dcm-params.toml: "),
            "{m}"
        );
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct T {
            #[allow(dead_code)]
            a: u32,
        }
        let m = parse_toml::<T>("t.toml", "b = 1").unwrap_err().to_string();
        assert!(m.starts_with("t.toml: ") && m.contains('b'), "{m}");
    }
}
