//! Errors of [`crate::encode`] and [`crate::decode`].

use crate::message::Kind;

/// Why a datagram was rejected. Checks run in the order of the variants below, except that
/// the payload checks (last five) only run once magic, version, length and CRC (v1) or tag
/// (v2) are good.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The datagram is longer than [`crate::MAX_PACKET`], or its header declares a payload longer
    /// than [`crate::MAX_PAYLOAD`].
    #[error("oversized packet: {len} bytes")]
    Oversized {
        /// The datagram length, or the length its header declares.
        len: usize,
    },
    /// Fewer bytes than the header (or the header's payload length) requires.
    #[error("truncated packet: need {needed} bytes, got {got}")]
    Truncated {
        /// Bytes required.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first two bytes are not `"DK"`.
    #[error("bad magic {got:02x?}")]
    BadMagic {
        /// The two bytes found.
        got: [u8; 2],
    },
    /// The version byte is not the one this receiver speaks ([`crate::VERSION`] for v1,
    /// [`crate::VERSION_V2`] for v2).
    #[error("unsupported protocol version {got}")]
    WrongVersion {
        /// The version byte found.
        got: u8,
    },
    /// The datagram has bytes after the CRC the header's payload length implies.
    #[error("length mismatch: header implies {declared} bytes, datagram has {actual}")]
    LengthMismatch {
        /// Length implied by the header.
        declared: usize,
        /// Length of the datagram.
        actual: usize,
    },
    /// The CRC-32 does not match header + payload.
    #[error("bad crc: computed {computed:#010x}, received {received:#010x}")]
    BadCrc {
        /// CRC computed over header + payload.
        computed: u32,
        /// CRC carried by the packet.
        received: u32,
    },
    /// v2: the authentication tag does not match header + payload under the link key (forged,
    /// corrupted, or sent with another robot's key).
    #[error("bad authentication tag")]
    BadTag,
    /// v2: the direction byte is not the one this receiver takes (a reflected packet) or not
    /// defined. Checked after the tag.
    #[error("wrong direction byte {got}")]
    BadDirection {
        /// The direction byte found.
        got: u8,
    },
    /// The kind byte is not defined in this version.
    #[error("unknown message kind {got}")]
    UnknownKind {
        /// The kind byte found.
        got: u8,
    },
    /// The payload length does not fit the kind (Telemetry: 20 + 6 x peer count).
    #[error("payload length {len} invalid for {kind:?}")]
    BadPayloadLength {
        /// The packet's kind.
        kind: Kind,
        /// The payload length found.
        len: usize,
    },
    /// A Telemetry packet lists more than [`crate::MAX_PEERS`] peers.
    #[error("too many peers: {count}")]
    TooManyPeers {
        /// The peer count found.
        count: usize,
    },
    /// A float field is NaN or infinite.
    #[error("non-finite value in field {field}")]
    NonFinite {
        /// The field's name.
        field: &'static str,
    },
}

/// Why a packet could not be encoded. Nothing is written that the decoder would reject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The output buffer is smaller than [`crate::Packet::encoded_len`].
    #[error("buffer too small: need {needed} bytes, have {got}")]
    BufferTooSmall {
        /// Bytes required.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
    /// A Telemetry has more than [`crate::MAX_PEERS`] peers.
    #[error("too many peers: {count}")]
    TooManyPeers {
        /// The peer count.
        count: usize,
    },
    /// A float field is NaN or infinite.
    #[error("non-finite value in field {field}")]
    NonFinite {
        /// The field's name.
        field: &'static str,
    },
    /// A field holds a value reserved on the wire (battery `Some(65535)`), or does not fit its
    /// v2 field (header flags above 0xFF).
    #[error("reserved value in field {field}")]
    ReservedValue {
        /// The field's name.
        field: &'static str,
    },
}
