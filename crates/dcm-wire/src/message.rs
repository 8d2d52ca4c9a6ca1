//! The decoded form of packets: header fields and the four message kinds.

use crate::layout::{
    COMMAND_LEN, HEARTBEAT_LEN, OVERHEAD, PEER_ENTRY_LEN, STOP_LEN, TELEMETRY_FIXED_LEN,
};

/// Message kind, the header byte at offset 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Base -> robot: wheel speeds. Kind byte 1.
    Command,
    /// Robot -> base: odometry, measured wheel speeds, battery, per-peer RSSI. Kind byte 2.
    Telemetry,
    /// Both ways: liveness and node state. Kind byte 3.
    Heartbeat,
    /// Base -> robot: stop the motors now. Kind byte 4.
    Stop,
}

impl Kind {
    /// The kind byte on the wire.
    pub const fn as_u8(self) -> u8 {
        match self {
            Kind::Command => 1,
            Kind::Telemetry => 2,
            Kind::Heartbeat => 3,
            Kind::Stop => 4,
        }
    }

    /// Parses a kind byte; `None` for values this version does not define.
    pub const fn from_u8(v: u8) -> Option<Kind> {
        match v {
            1 => Some(Kind::Command),
            2 => Some(Kind::Telemetry),
            3 => Some(Kind::Heartbeat),
            4 => Some(Kind::Stop),
            _ => None,
        }
    }
}

/// The per-packet header fields a sender chooses (magic, version, kind and length are implied).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Header {
    /// Base -> robot: the addressed robot (or [`crate::BROADCAST_ID`]); robot -> base: the sender.
    pub robot_id: u16,
    /// Header flags. None are defined in version 1: senders write 0, receivers ignore them.
    pub flags: u16,
    /// Sequence number, one counter per sender and direction, incremented by one per packet and
    /// wrapping from `u32::MAX` to 0.
    pub seq: u32,
    /// Sender clock when the packet was built, microseconds, epoch chosen by the sender
    /// (monotonic clock recommended).
    pub timestamp_us: u64,
}

/// Base -> robot wheel command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    /// Left wheel speed, Khepera units (1 unit = [`crate::SPEED_UNIT_MM_S`] mm/s, positive =
    /// forward).
    pub left: i16,
    /// Right wheel speed, Khepera units (1 unit = [`crate::SPEED_UNIT_MM_S`] mm/s, positive =
    /// forward).
    pub right: i16,
    /// How long the robot may apply this command after receiving it, ms. 0 = only the robot's
    /// own watchdog timeout applies; otherwise the robot uses min(validity, its timeout).
    pub validity_ms: u16,
    /// Brake: stop the motors; the speeds are ignored (senders should write 0).
    pub stop: bool,
    /// State echo: the low 8 bits of the header sequence number of the newest Telemetry of
    /// this robot whose pose the command was computed from (command flags bit 1 set, payload
    /// byte 7), or `None` (bit 1 clear, byte 7 written 0) for a brake or a command computed
    /// without a Telemetry of this robot. Informational: a robot may measure the age of the
    /// state behind a command with it, and must not change what it does.
    pub state_echo: Option<u8>,
}

/// One per-peer RSSI reading inside Telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PeerRssi {
    /// Robot id of the peer whose frames were measured.
    pub peer_id: u16,
    /// Received signal strength, tenths of a dBm (-452 = -45.2 dBm).
    pub rssi_ddbm: i16,
    /// Age of the reading when the Telemetry was built, ms (saturates at 65535).
    pub age_ms: u16,
}

impl PeerRssi {
    /// Builds an entry from dBm, rounding to 0.1 dB and saturating to the i16 range; a NaN
    /// RSSI becomes the most negative value.
    pub fn from_dbm(peer_id: u16, rssi_dbm: f32, age_ms: u32) -> Self {
        let scaled = (rssi_dbm * 10.0).round();
        let rssi_ddbm = if scaled.is_nan() {
            i16::MIN
        } else {
            // `as` saturates for out-of-range floats.
            scaled as i16
        };
        Self {
            peer_id,
            rssi_ddbm,
            age_ms: u16::try_from(age_ms).unwrap_or(u16::MAX),
        }
    }

    /// The RSSI in dBm.
    pub fn rssi_dbm(&self) -> f32 {
        f32::from(self.rssi_ddbm) / 10.0
    }
}

/// Robot -> base state report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Telemetry {
    /// Odometry x in the robot's odometry frame, metres.
    pub x_m: f32,
    /// Odometry y in the robot's odometry frame, metres.
    pub y_m: f32,
    /// Odometry heading, radians, counter-clockwise from +x, in (-pi, pi].
    pub theta_rad: f32,
    /// Measured left wheel speed, Khepera units ([`crate::SPEED_UNIT_MM_S`] mm/s).
    pub left_speed: i16,
    /// Measured right wheel speed, Khepera units ([`crate::SPEED_UNIT_MM_S`] mm/s).
    pub right_speed: i16,
    /// Battery voltage in mV, `None` if not measured. `Some(65535)` cannot be encoded.
    pub battery_mv: Option<u16>,
    /// Per-peer RSSI readings, at most [`crate::MAX_PEERS`].
    pub peers: Vec<PeerRssi>,
}

/// State of the sender of a Heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeState {
    /// 0: robot: no command in force, motors stopped. Base: running, not commanding this robot.
    Idle,
    /// 1: robot: driving under a valid command. Base: commanding.
    Active,
    /// 2: robot: halted by a Stop packet, waits for a new Command. Base: all robots held.
    Stopped,
    /// 3: the sender's hardware or control failed (robot: a motor call failed).
    Fault,
    /// 4: the sender is exiting (robot: motors already stopped).
    ShuttingDown,
    /// Any other byte value (received from a newer peer); kept as-is.
    Other(u8),
}

impl NodeState {
    /// The state byte on the wire.
    pub const fn as_u8(self) -> u8 {
        match self {
            NodeState::Idle => 0,
            NodeState::Active => 1,
            NodeState::Stopped => 2,
            NodeState::Fault => 3,
            NodeState::ShuttingDown => 4,
            NodeState::Other(v) => v,
        }
    }

    /// Parses a state byte; unknown values become [`NodeState::Other`].
    pub const fn from_u8(v: u8) -> Self {
        match v {
            0 => NodeState::Idle,
            1 => NodeState::Active,
            2 => NodeState::Stopped,
            3 => NodeState::Fault,
            4 => NodeState::ShuttingDown,
            other => NodeState::Other(other),
        }
    }
}

/// Liveness message, sent both ways.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// The sender's state.
    pub state: NodeState,
    /// Header timestamp of the newest packet the sender accepted from the other side (0 if none),
    /// echoed so that the other side can measure the round trip on its own clock.
    pub echo_timestamp_us: u64,
}

/// Why the base asked for a stop (informational; a robot stops whatever the reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopReason {
    /// 0: not given.
    Unspecified,
    /// 1: an operator asked for it.
    Operator,
    /// 2: the safety layer (e.g. infeasible QP, robot too close).
    Safety,
    /// 3: the base station is shutting down.
    Shutdown,
    /// Any other byte value; the robot still stops.
    Other(u8),
}

impl StopReason {
    /// The reason byte on the wire.
    pub const fn as_u8(self) -> u8 {
        match self {
            StopReason::Unspecified => 0,
            StopReason::Operator => 1,
            StopReason::Safety => 2,
            StopReason::Shutdown => 3,
            StopReason::Other(v) => v,
        }
    }

    /// Parses a reason byte; unknown values become [`StopReason::Other`].
    pub const fn from_u8(v: u8) -> Self {
        match v {
            0 => StopReason::Unspecified,
            1 => StopReason::Operator,
            2 => StopReason::Safety,
            3 => StopReason::Shutdown,
            other => StopReason::Other(other),
        }
    }
}

/// Base -> robot: stop the motors now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stop {
    /// Why.
    pub reason: StopReason,
}

/// One message body.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// See [`Command`].
    Command(Command),
    /// See [`Telemetry`].
    Telemetry(Telemetry),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// See [`Stop`].
    Stop(Stop),
}

impl Message {
    /// The kind byte this body is sent with.
    pub fn kind(&self) -> Kind {
        match self {
            Message::Command(_) => Kind::Command,
            Message::Telemetry(_) => Kind::Telemetry,
            Message::Heartbeat(_) => Kind::Heartbeat,
            Message::Stop(_) => Kind::Stop,
        }
    }

    /// Payload length in bytes of this body on the wire.
    pub fn payload_len(&self) -> usize {
        match self {
            Message::Command(_) => COMMAND_LEN,
            Message::Telemetry(t) => TELEMETRY_FIXED_LEN + PEER_ENTRY_LEN * t.peers.len(),
            Message::Heartbeat(_) => HEARTBEAT_LEN,
            Message::Stop(_) => STOP_LEN,
        }
    }
}

/// A whole packet: header fields plus body. `decode(encode(p)) == p` for every encodable `p`
/// (unknown enum values aside, which decode canonically).
#[derive(Debug, Clone, PartialEq)]
pub struct Packet {
    /// Header fields.
    pub header: Header,
    /// Body.
    pub message: Message,
}

impl Packet {
    /// Builds a packet.
    pub fn new(header: Header, message: Message) -> Self {
        Self { header, message }
    }

    /// Total encoded length in bytes (header, payload, CRC).
    pub fn encoded_len(&self) -> usize {
        OVERHEAD + self.message.payload_len()
    }
}
