//! The worked examples of docs/PROTOCOL.md, typed in byte by byte from its tables.

use dcm_wire::{
    BROADCAST_ID, Command, Header, MAX_PACKET, Message, Packet, Stop, StopReason, decode, encode,
};

/// PROTOCOL.md, "Worked example": Command to robot 3, seq 42, t = 1 s, left +300, right -300,
/// validity 250 ms.
const COMMAND_EXAMPLE: [u8; 34] = [
    0x44, 0x4b, // magic "DK"
    0x01, // version 1
    0x01, // kind Command
    0x03, 0x00, // robot id 3
    0x00, 0x00, // flags
    0x2a, 0x00, 0x00, 0x00, // seq 42
    0x40, 0x42, 0x0f, 0x00, 0x00, 0x00, 0x00, 0x00, // timestamp 1_000_000 us
    0x08, 0x00, // payload length 8
    0x2c, 0x01, // left +300
    0xd4, 0xfe, // right -300
    0xfa, 0x00, // validity 250 ms
    0x00, // command flags
    0x00, // reserved
    0xd4, 0x3a, 0xd5, 0x27, // CRC-32 0x27D53AD4, little-endian
];

/// PROTOCOL.md, second example: broadcast Stop, reason Safety, seq 7, t = 2.5 s.
const STOP_EXAMPLE: [u8; 28] = [
    0x44, 0x4b, 0x01, 0x04, 0xff, 0xff, 0x00, 0x00, 0x07, 0x00, 0x00, 0x00, 0xa0, 0x25, 0x26, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x02, 0x00, 0x02, 0x00, 0x61, 0x9f, 0x08, 0x4b,
];

fn check(bytes: &[u8], expected: Packet) {
    assert_eq!(decode(bytes), Ok(expected.clone()));
    let mut buf = [0u8; MAX_PACKET];
    let n = encode(&expected, &mut buf).expect("encodes");
    assert_eq!(&buf[..n], bytes);
}

#[test]
fn command_example_from_the_protocol_document() {
    check(
        &COMMAND_EXAMPLE,
        Packet::new(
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
    );
}

#[test]
fn stop_example_from_the_protocol_document() {
    check(
        &STOP_EXAMPLE,
        Packet::new(
            Header {
                robot_id: BROADCAST_ID,
                flags: 0,
                seq: 7,
                timestamp_us: 2_500_000,
            },
            Message::Stop(Stop {
                reason: StopReason::Safety,
            }),
        ),
    );
}

#[test]
fn the_document_contains_the_same_bytes() {
    // Keep docs/PROTOCOL.md and this test in step: the hex dump in the doc must be these bytes.
    let doc = include_str!("../../../docs/PROTOCOL.md");
    let hex: Vec<String> = COMMAND_EXAMPLE.iter().map(|b| format!("{b:02x}")).collect();
    let line = hex.join(" ");
    assert!(doc.contains(&line), "PROTOCOL.md lacks the hex line {line}");
    let hex: Vec<String> = STOP_EXAMPLE.iter().map(|b| format!("{b:02x}")).collect();
    let line = hex.join(" ");
    assert!(doc.contains(&line), "PROTOCOL.md lacks the hex line {line}");
}
