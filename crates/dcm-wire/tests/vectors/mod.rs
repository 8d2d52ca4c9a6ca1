//! The v2 test vectors of docs/PROTOCOL.md section 7: what each one decodes to.
#![allow(dead_code)]

use dcm_wire::{
    Command, Direction, Header, Heartbeat, KEY_LEN, Message, NodeState, Packet, PeerRssi, Stop,
    StopReason, Telemetry,
};

/// The key of every vector: bytes 0x00, 0x01, ..., 0x1f.
pub fn key_bytes() -> [u8; KEY_LEN] {
    let mut k = [0u8; KEY_LEN];
    for (i, b) in k.iter_mut().enumerate() {
        *b = i as u8;
    }
    k
}

/// One vector: its name in the document, the packet, direction and session.
pub struct Vector {
    /// The name after `vector` in the document.
    pub name: &'static str,
    /// The decoded packet.
    pub packet: Packet,
    /// Its direction.
    pub dir: Direction,
    /// The sender's session.
    pub session: u32,
}

/// Every vector the document must contain, in order.
pub fn vectors() -> Vec<Vector> {
    vec![
        Vector {
            name: "command",
            packet: Packet::new(
                Header {
                    robot_id: 3,
                    flags: 0,
                    seq: 42,
                    timestamp_us: 1_000_000,
                },
                Message::Command(Command {
                    left: 300,
                    right: -300,
                    validity_ms: 250,
                    stop: false,
                    state_echo: None,
                }),
            ),
            dir: Direction::ToRobot,
            session: 5,
        },
        Vector {
            name: "telemetry",
            packet: Packet::new(
                Header {
                    robot_id: 3,
                    flags: 0,
                    seq: 7,
                    timestamp_us: 2_000_000,
                },
                Message::Telemetry(Telemetry {
                    x_m: 1.5,
                    y_m: -0.25,
                    theta_rad: 0.5,
                    left_speed: 100,
                    right_speed: -100,
                    battery_mv: Some(7400),
                    peers: vec![
                        PeerRssi {
                            peer_id: 1,
                            rssi_ddbm: -452,
                            age_ms: 20,
                        },
                        PeerRssi {
                            peer_id: 4,
                            rssi_ddbm: -610,
                            age_ms: 120,
                        },
                    ],
                }),
            ),
            dir: Direction::ToBase,
            session: 9,
        },
        Vector {
            name: "heartbeat",
            packet: Packet::new(
                Header {
                    robot_id: 3,
                    flags: 0,
                    seq: 8,
                    timestamp_us: 2_050_000,
                },
                Message::Heartbeat(Heartbeat {
                    state: NodeState::Active,
                    echo_timestamp_us: 1_000_000,
                }),
            ),
            dir: Direction::ToBase,
            session: 9,
        },
        Vector {
            name: "stop",
            packet: Packet::new(
                Header {
                    robot_id: 3,
                    flags: 0,
                    seq: 43,
                    timestamp_us: 2_500_000,
                },
                Message::Stop(Stop {
                    reason: StopReason::Safety,
                }),
            ),
            dir: Direction::ToRobot,
            session: 5,
        },
        Vector {
            name: "command-echo",
            packet: Packet::new(
                Header {
                    robot_id: 3,
                    flags: 0,
                    seq: 44,
                    timestamp_us: 1_050_000,
                },
                Message::Command(Command {
                    left: 300,
                    right: 280,
                    validity_ms: 100,
                    stop: false,
                    state_echo: Some(7),
                }),
            ),
            dir: Direction::ToRobot,
            session: 5,
        },
    ]
}
