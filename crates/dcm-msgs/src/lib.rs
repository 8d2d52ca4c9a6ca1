//! Shared-memory messages of the dcm base station.
//!
//! The three dcm processes — controller, ingest, bridge — exchange robot states, RSSI samples,
//! wheel commands, the GP model, task places and controller status through iceoryx2 shared
//! memory. This crate is the single definition of those payloads (a type defined separately in
//! each binary would get a different iceoryx2 type name and could not connect), of their
//! service names, and of the port settings every process uses.
//!
//! * [`types`]: the `#[repr(C)]` payloads, each starting with a checked [`Header`].
//! * [`services`]: service names with a configurable prefix.
//! * [`ports`]: nodes, services, publishers ([`ports::Outbox`]) and subscribers
//!   ([`ports::Latest`], [`ports::Inbox`]) with crash-tolerant retry.
//! * [`monotonic_ns`]: the clock of every stamp.
//!
//! The 16 MB [`ModelSnapshot`] must be written in place into loaned shared memory and read in
//! place from the received sample; see its type documentation.

#![warn(missing_docs)]

mod clock;
mod error;
pub mod ports;
pub mod services;
pub mod types;

pub use clock::{age_ns, monotonic_ns};
pub use error::MsgError;
pub use types::*;
