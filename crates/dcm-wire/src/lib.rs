//! The dcm wire protocol: binary, versioned UDP datagrams between the base-station bridge and
//! the robots (Khepera IV). The normative description is `docs/PROTOCOL.md`; this crate is its
//! reference implementation.
//!
//! * **v2** (the default): authenticated frames. [`encode_v2`] / [`decode_v2`] tag every packet
//!   with HMAC-SHA-256 (truncated to 16 bytes) under the robot's [`LinkKey`]; [`ReplayWindow`]
//!   orders each sender's packets by `(session, sequence)` and is moved only by authenticated
//!   packets. [`Security`] picks v2 or, explicitly, the insecure v1.
//! * **v1** (insecure, bench only): [`encode`] / [`decode`], CRC-32 only.
//!
//! * [`encode`] writes a [`Packet`] into a caller-provided buffer without allocating.
//! * [`decode`] parses and validates one datagram; every malformed input is rejected with a
//!   specific [`DecodeError`] and never panics.
//! * [`SeqTracker`] / [`SeqTable`] reject duplicate and old packets (RFC 1982 serial-number
//!   arithmetic) and count gaps as lost; [`RxCounters`] counts every accept and reject reason.
//!
//! No I/O happens here.

#![warn(missing_docs)]

mod auth;
mod bytes;
mod codec;
mod counters;
mod error;
pub mod layout;
mod message;
mod replay;
mod seq;

pub use auth::{Direction, Frame, LinkKey, Security, Unverified, decode_v2, encode_v2, peek_v2};
pub use codec::{decode, encode};
pub use counters::RxCounters;
pub use error::{DecodeError, EncodeError};
pub use layout::{
    BROADCAST_ID, CRC_LEN, HEADER_LEN, KEY_LEN, MAGIC, MAX_PACKET, MAX_PAYLOAD, MAX_PEERS,
    SPEED_UNIT_MM_S, TAG_LEN, V2_HEADER_LEN, V2_MAX_PAYLOAD, V2_OVERHEAD, VERSION, VERSION_V2,
};
pub use message::{
    Command, Header, Heartbeat, Kind, Message, NodeState, Packet, PeerRssi, Stop, StopReason,
    Telemetry,
};
pub use replay::{ReplayVerdict, ReplayWindow, TxCounter};
pub use seq::{SeqTable, SeqTracker, SeqVerdict, seq_newer};
