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
