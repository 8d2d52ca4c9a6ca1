//! v2 frames: the tag covers every byte (flip any bit of any packet -> rejected), truncation and
//! extension are rejected, and every kind round-trips through encode_v2 / decode_v2.

mod vectors;

use dcm_wire::{
    Command, DecodeError, Direction, Header, LinkKey, MAX_PACKET, Message, Packet, Security,
    V2_OVERHEAD, decode_v2, encode_v2,
};
use proptest::prelude::*;

fn key() -> LinkKey {
    LinkKey::from_bytes(&vectors::key_bytes())
}

fn frames() -> Vec<Vec<u8>> {
    vectors::vectors()
        .iter()
        .map(|v| {
            let mut buf = [0u8; MAX_PACKET];
            let n = encode_v2(&v.packet, v.dir, v.session, &key(), &mut buf).unwrap();
            buf[..n].to_vec()
        })
        .collect()
}

#[test]
fn flipping_any_bit_of_any_frame_is_rejected() {
    let key = key();
    let mut flips = 0;
    for frame in frames() {
        assert!(decode_v2(&frame, &key).is_ok());
        for byte in 0..frame.len() {
            for bit in 0..8 {
                let mut f = frame.clone();
                f[byte] ^= 1 << bit;
                let got = decode_v2(&f, &key);
                assert!(got.is_err(), "byte {byte} bit {bit} accepted: {got:?}");
                flips += 1;
            }
        }
    }
    assert!(flips > 1000);
}

#[test]
fn every_truncation_and_extension_is_rejected() {
    let key = key();
    for frame in frames() {
        for n in 0..frame.len() {
            assert!(decode_v2(&frame[..n], &key).is_err(), "prefix {n}");
        }
        let mut longer = frame.clone();
        longer.push(0);
        assert!(matches!(
            decode_v2(&longer, &key),
            Err(DecodeError::LengthMismatch { .. })
        ));
    }
}

#[test]
fn v1_packets_are_refused_by_an_authenticated_receiver() {
    let p = Packet::new(Header::default(), Message::Command(Command::default()));
    let mut buf = [0u8; MAX_PACKET];
    let n = dcm_wire::encode(&p, &mut buf).unwrap();
    let s = Security::Authenticated(key());
    assert!(matches!(
        s.open(&buf[..n], Direction::ToRobot),
        Err(DecodeError::WrongVersion { got: 1 } | DecodeError::Truncated { .. })
    ));
    // And v2 frames are refused by an insecure (v1) receiver.
    let n = encode_v2(&p, Direction::ToRobot, 0, &key(), &mut buf).unwrap();
    assert!(
        Security::Insecure
            .open(&buf[..n], Direction::ToRobot)
            .is_err()
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn commands_round_trip_and_any_flip_is_caught(
        left in any::<i16>(), right in any::<i16>(), validity in any::<u16>(),
        id in any::<u16>(), seq in any::<u32>(), ts in any::<u64>(), session in any::<u32>(),
        state_echo in any::<Option<u8>>(), flip in 0usize..(8 * (V2_OVERHEAD + 8)),
    ) {
        let p = Packet::new(
            Header { robot_id: id, flags: 0, seq, timestamp_us: ts },
            Message::Command(Command { left, right, validity_ms: validity, stop: false, state_echo }),
        );
        let mut buf = [0u8; MAX_PACKET];
        let n = encode_v2(&p, Direction::ToRobot, session, &key(), &mut buf).unwrap();
        prop_assert_eq!(decode_v2(&buf[..n], &key()), Ok((p, Direction::ToRobot, session)));
        buf[flip / 8] ^= 1 << (flip % 8);
        prop_assert!(decode_v2(&buf[..n], &key()).is_err());
    }
}
