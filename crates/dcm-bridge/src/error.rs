//! The library's error type, [`BridgeError`]: everything that can stop the bridge from starting.
//! Once running, the loop never fails: network and IPC errors are counted and logged, and the
//! command gate stops the robots when commands stop arriving.

use std::net::SocketAddr;

use dcm_msgs::MsgError;

use crate::settings::SettingsError;

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The site file did not load, or a bridge setting is out of range (names the key).
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// A bridge setting is out of range (settings built by hand, not from a file).
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The offending key.
        key: &'static str,
        /// Why.
        reason: String,
    },
    /// The UDP socket could not be bound or configured.
    #[error("UDP socket {addr}: {source}")]
    Socket {
        /// `bridge.listen`.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// A robot's link key is missing, malformed, or not private to the running user (mode
    /// 0600). Generate them with `dcm-keys generate --site <site>`.
    #[error("link keys: {0} (generate them with `dcm-keys generate --site <site file>`)")]
    Keys(#[from] dcm_keys::KeyError),
    /// An iceoryx2 node, service or port could not be created.
    #[error("IPC: {0}")]
    Ipc(#[from] MsgError),
}
