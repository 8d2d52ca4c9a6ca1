//! The error type of the ingest library.

use dcm_core::gp::GpError;
use dcm_msgs::MsgError;

use crate::samplelog::LogError;

/// Why ingest could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The scenario's GP parameters are invalid.
    #[error("scenario GP parameters: {0}")]
    Gp(#[from] GpError),
    /// The world's map could not be loaded (the pose gate needs its bounds).
    #[error("world: {0}")]
    World(#[from] dcm_world::WorldError),
    /// The sample log could not be opened, read or written.
    #[error("sample log: {0}")]
    Log(#[from] LogError),
    /// An iceoryx2 node, service or port could not be created.
    #[error("{what}: {source}")]
    Ipc {
        /// What was being set up.
        what: &'static str,
        /// The cause.
        source: MsgError,
    },
}
