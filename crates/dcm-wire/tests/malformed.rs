//! Every malformed class is rejected with its specific error; no corruption decodes to Ok.

mod common;

use common::{raw_packet, telemetry_payload};
use dcm_wire::{
    Command, DecodeError, EncodeError, HEADER_LEN, Header, Heartbeat, Kind, MAX_PACKET,
    MAX_PAYLOAD, MAX_PEERS, Message, NodeState, Packet, PeerRssi, Stop, StopReason, Telemetry,
    decode, encode,
};

fn header() -> Header {
    Header {
        robot_id: 7,
        flags: 0,
        seq: 0xDEAD_BEEF,
        timestamp_us: 123_456_789,
    }
}

/// One valid packet of each kind (Telemetry with and without peers).
fn samples() -> Vec<Vec<u8>> {
    let messages = vec![
        Message::Command(Command {
            left: -120,
            right: 300,
            validity_ms: 100,
            stop: false,
            state_echo: None,
        }),
        Message::Telemetry(Telemetry {
            x_m: 1.5,
            y_m: -0.25,
            theta_rad: 3.0,
            left_speed: 5,
            right_speed: -5,
            battery_mv: None,
            peers: vec![],
        }),
        Message::Telemetry(Telemetry {
            x_m: 0.0,
            y_m: 2.0,
            theta_rad: -1.0,
            left_speed: 1,
            right_speed: 2,
            battery_mv: Some(7_400),
            peers: (0..3)
                .map(|i| PeerRssi {
                    peer_id: i,
                    rssi_ddbm: -600 + i as i16,
                    age_ms: 10 * i,
                })
                .collect(),
        }),
        Message::Heartbeat(Heartbeat {
            state: NodeState::Active,
            echo_timestamp_us: 42,
        }),
        Message::Stop(Stop {
            reason: StopReason::Safety,
        }),
    ];
    messages
        .into_iter()
        .map(|m| {
            let mut buf = [0u8; MAX_PACKET];
            let n = encode(&Packet::new(header(), m), &mut buf).expect("sample encodes");
            buf[..n].to_vec()
        })
        .collect()
}

#[test]
fn truncation_at_every_length_is_truncated() {
    for bytes in samples() {
        assert!(decode(&bytes).is_ok());
        for n in 0..bytes.len() {
            match decode(&bytes[..n]) {
                Err(DecodeError::Truncated { got, .. }) => assert_eq!(got, n),
                other => panic!("prefix of {n} bytes gave {other:?}"),
            }
        }
    }
}

#[test]
fn every_byte_corruption_is_rejected_with_the_error_of_its_field() {
    for bytes in samples() {
        for i in 0..bytes.len() {
            for x in 1..=255u8 {
                let mut b = bytes.clone();
                b[i] ^= x;
                let r = decode(&b);
                match i {
                    0 | 1 => assert!(matches!(r, Err(DecodeError::BadMagic { .. })), "{i}: {r:?}"),
                    2 => assert_eq!(r, Err(DecodeError::WrongVersion { got: 1 ^ x })),
                    20 | 21 => assert!(
                        matches!(
                            r,
                            Err(DecodeError::Oversized { .. }
                                | DecodeError::Truncated { .. }
                                | DecodeError::LengthMismatch { .. })
                        ),
                        "{i}: {r:?}"
                    ),
                    _ => assert!(matches!(r, Err(DecodeError::BadCrc { .. })), "{i}: {r:?}"),
                }
            }
        }
    }
}

#[test]
fn wrong_version_is_reported_even_with_a_good_crc() {
    for v in [0u8, 2, 255] {
        let raw = raw_packet(v, 4, 1, 1, 1, &[0, 0]);
        assert_eq!(decode(&raw), Err(DecodeError::WrongVersion { got: v }));
    }
}

#[test]
fn bad_magic() {
    let mut raw = raw_packet(1, 4, 1, 1, 1, &[0, 0]);
    raw[0] = b'X';
    assert_eq!(
        decode(&raw),
        Err(DecodeError::BadMagic { got: [b'X', b'K'] })
    );
}

#[test]
fn oversized_datagram_and_oversized_declared_length() {
    let big = vec![0u8; MAX_PACKET + 1];
    assert_eq!(
        decode(&big),
        Err(DecodeError::Oversized {
            len: MAX_PACKET + 1
        })
    );
    // A header declaring a payload longer than MAX_PAYLOAD (by one byte).
    let mut raw = raw_packet(1, 2, 1, 1, 1, &[0u8; 20]);
    let declared = u16::try_from(MAX_PAYLOAD + 1).unwrap();
    raw[20..22].copy_from_slice(&declared.to_le_bytes());
    assert_eq!(
        decode(&raw),
        Err(DecodeError::Oversized {
            len: MAX_PAYLOAD + 1 + 26
        })
    );
}

#[test]
fn trailing_bytes_are_a_length_mismatch() {
    let mut raw = raw_packet(1, 4, 1, 1, 1, &[0, 0]);
    raw.push(0);
    assert_eq!(
        decode(&raw),
        Err(DecodeError::LengthMismatch {
            declared: 28,
            actual: 29
        })
    );
}

#[test]
fn unknown_kinds() {
    for k in [0u8, 5, 200, 255] {
        let raw = raw_packet(1, k, 1, 1, 1, &[0, 0]);
        assert_eq!(decode(&raw), Err(DecodeError::UnknownKind { got: k }));
    }
}

#[test]
fn payload_length_must_fit_the_kind() {
    let cases: [(u8, Kind, usize); 6] = [
        (1, Kind::Command, 7),
        (1, Kind::Command, 9),
        (3, Kind::Heartbeat, 9),
        (4, Kind::Stop, 3),
        (4, Kind::Stop, 0),
        (2, Kind::Telemetry, 19),
    ];
    for (byte, kind, len) in cases {
        let raw = raw_packet(1, byte, 1, 1, 1, &vec![0u8; len]);
        assert_eq!(
            decode(&raw),
            Err(DecodeError::BadPayloadLength { kind, len })
        );
    }
    // Telemetry whose count byte says 2 but carries 3 entries.
    let p = telemetry_payload(0.0, 0.0, 0.0, 2, 3);
    let raw = raw_packet(1, 2, 1, 1, 1, &p);
    assert_eq!(
        decode(&raw),
        Err(DecodeError::BadPayloadLength {
            kind: Kind::Telemetry,
            len: 20 + 18
        })
    );
}

#[test]
fn too_many_peers() {
    let n = MAX_PEERS + 1;
    let p = telemetry_payload(0.0, 0.0, 0.0, n as u8, n);
    let raw = raw_packet(1, 2, 1, 1, 1, &p);
    assert_eq!(decode(&raw), Err(DecodeError::TooManyPeers { count: n }));
    // Exactly MAX_PEERS is fine.
    let p = telemetry_payload(0.0, 0.0, 0.0, MAX_PEERS as u8, MAX_PEERS);
    let ok = decode(&raw_packet(1, 2, 1, 1, 1, &p)).expect("64 peers decode");
    let Message::Telemetry(t) = ok.message else {
        panic!("not telemetry")
    };
    assert_eq!(t.peers.len(), MAX_PEERS);
    assert_eq!(t.battery_mv, Some(7400));
}

#[test]
fn non_finite_floats() {
    let cases = [
        (f32::NAN, 0.0, 0.0, "x"),
        (0.0, f32::INFINITY, 0.0, "y"),
        (0.0, 0.0, f32::NEG_INFINITY, "theta"),
    ];
    for (x, y, th, field) in cases {
        let raw = raw_packet(1, 2, 1, 1, 1, &telemetry_payload(x, y, th, 0, 0));
        assert_eq!(decode(&raw), Err(DecodeError::NonFinite { field }));
        let t = Telemetry {
            x_m: x,
            y_m: y,
            theta_rad: th,
            ..Telemetry::default()
        };
        let mut buf = [0u8; MAX_PACKET];
        assert_eq!(
            encode(&Packet::new(header(), Message::Telemetry(t)), &mut buf),
            Err(EncodeError::NonFinite { field })
        );
    }
}

#[test]
fn encode_refuses_what_decode_would_reject() {
    let mut buf = [0u8; MAX_PACKET];
    let t = Telemetry {
        peers: vec![PeerRssi::default(); MAX_PEERS + 1],
        ..Telemetry::default()
    };
    assert_eq!(
        encode(&Packet::new(header(), Message::Telemetry(t)), &mut buf),
        Err(EncodeError::TooManyPeers {
            count: MAX_PEERS + 1
        })
    );
    let t = Telemetry {
        battery_mv: Some(0xFFFF),
        ..Telemetry::default()
    };
    assert!(matches!(
        encode(&Packet::new(header(), Message::Telemetry(t)), &mut buf),
        Err(EncodeError::ReservedValue { .. })
    ));
}

#[test]
fn encode_into_every_too_small_buffer_fails_cleanly() {
    let p = Packet::new(
        header(),
        Message::Telemetry(Telemetry {
            peers: vec![PeerRssi::default(); 5],
            ..Telemetry::default()
        }),
    );
    let needed = p.encoded_len();
    assert_eq!(needed, HEADER_LEN + 20 + 30 + 4);
    for len in 0..needed {
        let mut buf = vec![0u8; len];
        assert_eq!(
            encode(&p, &mut buf),
            Err(EncodeError::BufferTooSmall { needed, got: len })
        );
    }
    let mut buf = vec![0u8; needed];
    assert_eq!(encode(&p, &mut buf), Ok(needed));
}

#[test]
fn reserved_bits_and_bytes_are_ignored() {
    // Command flags byte 0xFD: stop bit set, echo-valid bit (1) clear, bits 2-7 ignored; the
    // echo byte 0xAA is then reserved and ignored.
    let raw = raw_packet(1, 1, 1, 1, 1, &[1, 0, 2, 0, 3, 0, 0xFD, 0xAA]);
    let p = decode(&raw).expect("decodes");
    assert_eq!(
        p.message,
        Message::Command(Command {
            left: 1,
            right: 2,
            validity_ms: 3,
            stop: true,
            state_echo: None
        })
    );
    // Every bit set: the echo is valid and is byte 7; bits 2-7 still ignored.
    let raw = raw_packet(1, 1, 1, 1, 1, &[1, 0, 2, 0, 3, 0, 0xFF, 0xAA]);
    let Message::Command(c) = decode(&raw).expect("decodes").message else {
        panic!("not a Command");
    };
    assert_eq!((c.stop, c.state_echo), (true, Some(0xAA)));
}

/// A Command from a sender predating the state echo (flags bit 1 never set) decodes to "no
/// echo" whatever it left in byte 7, and an echo of 0 is a valid echo, distinct from none.
#[test]
fn state_echo_needs_its_flag_bit() {
    for byte7 in [0u8, 1, 0x7F, 0xFF] {
        let raw = raw_packet(
            1,
            1,
            1,
            1,
            1,
            &[0x2c, 0x01, 0xd4, 0xfe, 0xfa, 0x00, 0x00, byte7],
        );
        let Message::Command(c) = decode(&raw).expect("decodes").message else {
            panic!("not a Command");
        };
        assert_eq!(
            c,
            Command {
                left: 300,
                right: -300,
                validity_ms: 250,
                stop: false,
                state_echo: None
            }
        );
    }
    let raw = raw_packet(
        1,
        1,
        1,
        1,
        1,
        &[0x2c, 0x01, 0xd4, 0xfe, 0xfa, 0x00, 0x02, 0x00],
    );
    let Message::Command(c) = decode(&raw).expect("decodes").message else {
        panic!("not a Command");
    };
    assert_eq!(c.state_echo, Some(0));
}

/// The encoder writes exactly the documented bytes: flags bit 1 and byte 7 for an echo, both
/// zero without (hand-built payload bytes as the oracle).
#[test]
fn state_echo_bytes_on_the_wire() {
    let mut buf = [0u8; MAX_PACKET];
    for (stop, echo, flags, byte7) in [
        (false, None, 0x00u8, 0x00u8),
        (true, None, 0x01, 0x00),
        (false, Some(0u8), 0x02, 0x00),
        (false, Some(0xC3), 0x02, 0xC3),
        (true, Some(9), 0x03, 0x09),
    ] {
        let p = Packet::new(
            header(),
            Message::Command(Command {
                left: -2,
                right: 513,
                validity_ms: 0x1234,
                stop,
                state_echo: echo,
            }),
        );
        let n = encode(&p, &mut buf).expect("encodes");
        assert_eq!(n, HEADER_LEN + 8 + 4);
        assert_eq!(
            &buf[HEADER_LEN..HEADER_LEN + 8],
            &[0xFE, 0xFF, 0x01, 0x02, 0x34, 0x12, flags, byte7],
            "{stop} {echo:?}"
        );
        assert_eq!(decode(&buf[..n]).expect("decodes"), p);
    }
}
