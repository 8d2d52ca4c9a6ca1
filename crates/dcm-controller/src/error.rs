//! The error type of the library modules, [`ControllerError`].

use dcm_msgs::MsgError;

/// What can go wrong while setting up or running the controller.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// A configuration value the controller cannot run with; `key` names it.
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The offending key (site or scenario).
        key: String,
        /// Why.
        reason: String,
    },
    /// The site file could not be loaded.
    #[error(transparent)]
    Config(#[from] dcm_config::ConfigError),
    /// The world folder could not be loaded.
    #[error("world {path}: {source}")]
    World {
        /// The folder.
        path: String,
        /// The cause.
        source: dcm_world::WorldError,
    },
    /// The commands service of this prefix already has its one publisher: another controller
    /// (or another process publishing commands) is running on the same ipc prefix. Nothing was
    /// published; the running one is unaffected.
    #[error(
        "another controller is running on prefix {prefix:?} (stop it first, or give this one \
         its own `ipc_prefix`): {taken}"
    )]
    AnotherController {
        /// The site's ipc prefix.
        prefix: String,
        /// [`MsgError::WriterTaken`], naming the service and the holder (in the message, not as
        /// a `source`, so an error chain does not print it twice).
        taken: MsgError,
    },
    /// Creating or using an iceoryx2 port failed.
    #[error(transparent)]
    Ipc(#[from] MsgError),
    /// Spawning a helper thread failed.
    #[error("spawning thread {name}: {source}")]
    Thread {
        /// The thread's name.
        name: &'static str,
        /// The cause.
        source: std::io::Error,
    },
}

impl ControllerError {
    /// An [`ControllerError::Invalid`] error.
    pub fn invalid(key: impl Into<String>, reason: impl Into<String>) -> Self {
        ControllerError::Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }
}
