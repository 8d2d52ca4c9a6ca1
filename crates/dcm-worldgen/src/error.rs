//! The error type of the library.

use std::path::{Path, PathBuf};

use dcm_world::WorldError;

/// Everything that can go wrong while reading a layout, generating a world, writing it or
/// computing its statistics.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// Reading or writing a file failed.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file or folder.
        file: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// The layout is not valid TOML or does not match the schema.
    #[error("{}: {source}", file.display())]
    Toml {
        /// The layout file.
        file: PathBuf,
        /// The parser's error (names the line and key).
        #[source]
        source: Box<toml::de::Error>,
    },

    /// A layout value is out of range or inconsistent.
    #[error("layout key `{field}`: {reason}")]
    Layout {
        /// The key, e.g. `wall[2].thickness`.
        field: String,
        /// What is wrong.
        reason: String,
    },

    /// The generated world does not have what a world needs.
    #[error("generated world: {0}")]
    Empty(String),

    /// The output folder cannot be used.
    #[error("{}: {reason}", dir.display())]
    OutDir {
        /// The folder.
        dir: PathBuf,
        /// Why not.
        reason: String,
    },

    /// A dataset cannot be summarised.
    #[error("statistics of {}: {reason}", dir.display())]
    Stats {
        /// The dataset folder.
        dir: PathBuf,
        /// Why not.
        reason: String,
    },

    /// Loading or checking a world with `dcm-world` failed.
    #[error(transparent)]
    World(#[from] WorldError),
}

impl GenError {
    /// An I/O error on `file`.
    pub fn io(file: &Path, source: std::io::Error) -> GenError {
        GenError::Io {
            file: file.to_path_buf(),
            source,
        }
    }
}
