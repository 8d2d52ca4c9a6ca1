//! Sizes, offsets and constants of the wire format (see `docs/PROTOCOL.md`, section "Layout").
//! All multi-byte fields are little-endian.

/// The two magic bytes that start every packet: ASCII `"DK"` (0x44 0x4B).
pub const MAGIC: [u8; 2] = *b"DK";

/// The version byte of protocol v1 (CRC-protected, unauthenticated): spoken only when a link is
/// explicitly configured insecure ([`crate::Security::Insecure`]).
pub const VERSION: u8 = 1;

/// The version byte of protocol v2 (authenticated frames, `docs/PROTOCOL.md`).
pub const VERSION_V2: u8 = 2;

/// Size of the v2 header in bytes (magic through payload length).
pub const V2_HEADER_LEN: usize = 26;

/// Size of the v2 authentication tag: HMAC-SHA-256 truncated to its first 16 bytes.
pub const TAG_LEN: usize = 16;

/// Bytes a v2 packet carries besides its payload: header plus tag.
pub const V2_OVERHEAD: usize = V2_HEADER_LEN + TAG_LEN;

/// Largest payload length a v2 header may declare, in bytes.
pub const V2_MAX_PAYLOAD: usize = MAX_PACKET - V2_OVERHEAD;

/// Length of a link key in bytes (256 bits).
pub const KEY_LEN: usize = 32;

/// Size of the fixed header in bytes (magic through payload length).
pub const HEADER_LEN: usize = 22;

/// Size of the trailing CRC-32 in bytes.
pub const CRC_LEN: usize = 4;

/// Bytes that every packet carries besides its payload: header plus CRC.
pub const OVERHEAD: usize = HEADER_LEN + CRC_LEN;

/// Largest datagram any receiver accepts, in bytes. Longer datagrams are rejected as oversized.
/// Receivers should read into a buffer of at least `MAX_PACKET + 1` bytes so that an oversized
/// datagram is recognised rather than silently truncated by the socket.
pub const MAX_PACKET: usize = 1024;

/// Largest payload length a header may declare, in bytes.
pub const MAX_PAYLOAD: usize = MAX_PACKET - OVERHEAD;

/// Most per-peer RSSI entries one Telemetry packet may carry: every peer of a 128-robot team
/// (the IPC's `dcm_msgs::MAX_ROBOTS`). With 127 peers a v2 Telemetry is 824 bytes.
pub const MAX_PEERS: usize = 127;

/// Robot id meaning "every robot". Only Stop and Heartbeat packets may be addressed to it.
pub const BROADCAST_ID: u16 = 0xFFFF;

/// Unit of the Command and Telemetry wheel speeds, in mm/s per unit: the Khepera IV motor
/// controller's ([`dcm_robot_model::KheperaIv::WHEEL_UNIT_MM_S`], one encoder pulse per 10 ms).
pub const SPEED_UNIT_MM_S: f64 = dcm_robot_model::KheperaIv::WHEEL_UNIT_MM_S;

/// Byte offsets of the header fields from the start of the packet.
pub mod offset {
    /// Magic, 2 bytes.
    pub const MAGIC: usize = 0;
    /// Protocol version, u8.
    pub const VERSION: usize = 2;
    /// Message kind, u8.
    pub const KIND: usize = 3;
    /// Robot id, u16.
    pub const ROBOT_ID: usize = 4;
    /// Header flags, u16.
    pub const FLAGS: usize = 6;
    /// Sequence number, u32.
    pub const SEQ: usize = 8;
    /// Sender timestamp in microseconds, u64.
    pub const TIMESTAMP: usize = 12;
    /// Payload length in bytes, u16.
    pub const PAYLOAD_LEN: usize = 20;
}

/// Byte offsets of the v2 header fields from the start of the packet.
pub mod offset_v2 {
    /// Magic, 2 bytes.
    pub const MAGIC: usize = 0;
    /// Protocol version (2), u8.
    pub const VERSION: usize = 2;
    /// Message kind, u8.
    pub const KIND: usize = 3;
    /// Robot id, u16.
    pub const ROBOT_ID: usize = 4;
    /// Direction, u8: 0 base -> robot, 1 robot -> base.
    pub const DIRECTION: usize = 6;
    /// Header flags, u8.
    pub const FLAGS: usize = 7;
    /// Sender session (boot counter), u32.
    pub const SESSION: usize = 8;
    /// Sequence number within the session, u32.
    pub const SEQ: usize = 12;
    /// Sender timestamp in microseconds, u64.
    pub const TIMESTAMP: usize = 16;
    /// Payload length in bytes, u16.
    pub const PAYLOAD_LEN: usize = 24;
}

/// Payload length of a Command.
pub const COMMAND_LEN: usize = 8;
/// Payload length of a Telemetry packet without peer entries.
pub const TELEMETRY_FIXED_LEN: usize = 20;
/// Size of one per-peer RSSI entry inside Telemetry.
pub const PEER_ENTRY_LEN: usize = 6;
/// Payload length of a Heartbeat.
pub const HEARTBEAT_LEN: usize = 10;
/// Payload length of a Stop.
pub const STOP_LEN: usize = 2;

/// Bit 0 of the Command flags byte: brake (stop the motors, ignore the speeds).
pub const COMMAND_FLAG_STOP: u8 = 0x01;

/// Bit 1 of the Command flags byte: **echo valid**, the Command's byte 7 holds the state echo
/// (low 8 bits of the sequence number of the robot's Telemetry the command was computed from).
/// Clear: no echo, byte 7 is 0.
pub const COMMAND_FLAG_ECHO: u8 = 0x02;

/// Offset of the Command flags byte in the Command payload.
pub const COMMAND_FLAGS_OFFSET: usize = 6;

/// Offset of the state-echo byte in the Command payload (reserved before session 16).
pub const COMMAND_ECHO_OFFSET: usize = 7;

/// Battery field value meaning "not measured".
pub const BATTERY_UNKNOWN: u16 = 0xFFFF;
