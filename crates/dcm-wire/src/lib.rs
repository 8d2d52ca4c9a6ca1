//! The dcm wire protocol: binary, versioned, CRC-protected UDP datagrams between the base-station
//! bridge and the robots (Khepera IV). The normative description is `docs/PROTOCOL.md`; this
//! crate is its reference implementation.
//!
//! * [`encode`] writes a [`Packet`] into a caller-provided buffer without allocating.
//! * [`decode`] parses and validates one datagram; every malformed input is rejected with a
//!   specific [`DecodeError`] and never panics.
//! * [`SeqTracker`] / [`SeqTable`] reject duplicate and old packets (RFC 1982 serial-number
//!   arithmetic) and count gaps as lost; [`RxCounters`] counts every accept and reject reason.
//!
//! No I/O happens here.

#![warn(missing_docs)]

mod bytes;
mod codec;
mod counters;
mod error;
pub mod layout;
mod message;
mod seq;

pub use codec::{decode, encode};
pub use counters::RxCounters;
pub use error::{DecodeError, EncodeError};
pub use layout::{
    BROADCAST_ID, CRC_LEN, HEADER_LEN, MAGIC, MAX_PACKET, MAX_PAYLOAD, MAX_PEERS, SPEED_UNIT_MM_S,
    VERSION,
};
pub use message::{
    Command, Header, Heartbeat, Kind, Message, NodeState, Packet, PeerRssi, Stop, StopReason,
    Telemetry,
};
pub use seq::{SeqTable, SeqTracker, SeqVerdict, seq_newer};
