//! Errors of the fleet library.

use std::path::PathBuf;

/// Why a fleet could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// A configuration value is out of range.
    #[error("invalid configuration `{field}`: {reason}")]
    Config {
        /// The offending field (named as on the command line, without `--`).
        field: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// The world folder (dataset, map) could not be loaded or a truth field not be built.
    #[error("world: {0}")]
    World(#[from] dcm_world::WorldError),
    /// A robot socket could not be bound or configured.
    #[error("socket {addr}: {source}")]
    Socket {
        /// The address being bound (port 0 = ephemeral).
        addr: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A record or ports file could not be written.
    #[error("{}: {source}", path.display())]
    File {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl FleetError {
    /// A [`FleetError::Config`].
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        FleetError::Config {
            field,
            reason: reason.into(),
        }
    }

    /// A [`FleetError::File`].
    pub(crate) fn file(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        FleetError::File {
            path: path.into(),
            source,
        }
    }
}
