//! Every kind survives encode -> decode unchanged, for random field values.

mod common;

use dcm_robot_model::{KheperaIv, RobotModel};
use dcm_wire::{
    Command, Header, Heartbeat, MAX_PACKET, MAX_PEERS, Message, NodeState, Packet, PeerRssi,
    SPEED_UNIT_MM_S, Stop, StopReason, Telemetry, decode, encode,
};
use proptest::prelude::*;

fn header() -> impl Strategy<Value = Header> {
    (any::<u16>(), any::<u16>(), any::<u32>(), any::<u64>()).prop_map(
        |(robot_id, flags, seq, timestamp_us)| Header {
            robot_id,
            flags,
            seq,
            timestamp_us,
        },
    )
}

fn finite() -> impl Strategy<Value = f32> {
    any::<f32>().prop_filter("finite", |v| v.is_finite())
}

fn message() -> impl Strategy<Value = Message> {
    let command = (
        any::<i16>(),
        any::<i16>(),
        any::<u16>(),
        any::<bool>(),
        any::<Option<u8>>(),
    )
        .prop_map(|(left, right, validity_ms, stop, state_echo)| {
            Message::Command(Command {
                left,
                right,
                validity_ms,
                stop,
                state_echo,
            })
        });
    let peer =
        (any::<u16>(), any::<i16>(), any::<u16>()).prop_map(|(peer_id, rssi_ddbm, age_ms)| {
            PeerRssi {
                peer_id,
                rssi_ddbm,
                age_ms,
            }
        });
    let telemetry = (
        (finite(), finite(), finite()),
        (any::<i16>(), any::<i16>()),
        prop::option::of(0u16..u16::MAX),
        prop::collection::vec(peer, 0..=MAX_PEERS),
    )
        .prop_map(
            |((x_m, y_m, theta_rad), (left_speed, right_speed), battery_mv, peers)| {
                Message::Telemetry(Telemetry {
                    x_m,
                    y_m,
                    theta_rad,
                    left_speed,
                    right_speed,
                    battery_mv,
                    peers,
                })
            },
        );
    let heartbeat = (any::<u8>(), any::<u64>()).prop_map(|(s, echo_timestamp_us)| {
        Message::Heartbeat(Heartbeat {
            state: NodeState::from_u8(s),
            echo_timestamp_us,
        })
    });
    let stop = any::<u8>().prop_map(|r| {
        Message::Stop(Stop {
            reason: StopReason::from_u8(r),
        })
    });
    prop_oneof![command, telemetry, heartbeat, stop]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_kind_round_trips(header in header(), message in message()) {
        let packet = Packet::new(header, message);
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&packet, &mut buf).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(n, packet.encoded_len());
        let bytes = &buf[..n];
        // The trailer is the CRC of everything before it, by an independent implementation.
        let crc = u32::from_le_bytes([bytes[n - 4], bytes[n - 3], bytes[n - 2], bytes[n - 1]]);
        prop_assert_eq!(crc, common::crc32_bitwise(&bytes[..n - 4]));
        let decoded = decode(bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&decoded, &packet);
        // Re-encoding gives the same bytes.
        let mut again = [0u8; MAX_PACKET];
        let m = encode(&decoded, &mut again).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&again[..m], bytes);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode(&bytes);
    }

    #[test]
    fn framed_random_payloads_never_panic_and_reencode_stably(
        kind in 0u8..6,
        payload in prop::collection::vec(any::<u8>(), 0..420),
    ) {
        let raw = common::raw_packet(1, kind, 1, 2, 3, &payload);
        if let Ok(p) = decode(&raw) {
            prop_assert_eq!(p.message.kind().as_u8(), kind);
            let mut buf = [0u8; MAX_PACKET];
            let n = encode(&p, &mut buf).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(decode(&buf[..n]).ok(), Some(p));
        }
    }
}

#[test]
fn crc_oracle_matches_the_standard_check_value() {
    assert_eq!(common::crc32_bitwise(b"123456789"), 0xCBF4_3926);
    assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
}

#[test]
fn peer_rssi_dbm_conversion() {
    let p = PeerRssi::from_dbm(4, -45.26, 70_000);
    assert_eq!((p.peer_id, p.rssi_ddbm, p.age_ms), (4, -453, u16::MAX));
    assert!((p.rssi_dbm() + 45.3).abs() < 1e-4);
    assert_eq!(PeerRssi::from_dbm(1, f32::NAN, 0).rssi_ddbm, i16::MIN);
    assert_eq!(PeerRssi::from_dbm(1, 1e9, 0).rssi_ddbm, i16::MAX);
}

/// A wheel speed in m/s -> the robot model's units -> a Command on the wire -> decoded -> m/s
/// again: within half a unit, and the wire's unit is the model's.
#[test]
fn wheel_speeds_round_trip_through_the_model() {
    let k = KheperaIv;
    assert_eq!(SPEED_UNIT_MM_S, k.wheel_unit_mm_s());
    let mut buf = [0u8; MAX_PACKET];
    for i in -200..=200 {
        let v = f64::from(i) * 0.005; // -1 .. 1 m/s
        let units = k.units_from_m_s(v).round() as i16;
        let cmd = Command {
            left: units,
            right: -units,
            ..Command::default()
        };
        let n = encode(
            &Packet::new(Header::default(), Message::Command(cmd)),
            &mut buf,
        )
        .unwrap();
        let Message::Command(got) = decode(&buf[..n]).unwrap().message else {
            panic!("not a Command");
        };
        assert_eq!(got, cmd);
        let back = k.m_s_from_units(got.left);
        assert!(
            (back - v).abs() <= 0.5 * k.wheel_unit_m_s() + 1e-15,
            "{v} -> {back}"
        );
        assert_eq!(k.m_s_from_units(got.right), -back);
    }
}
