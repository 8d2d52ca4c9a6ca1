//! Properties of the pure parts: arbitrary network input never panics and every datagram is
//! counted exactly once; the gate never lets a command outlive its message.

use std::net::SocketAddr;

use dcm_bridge::{CommandGate, GateDecision, Ingress, RobotAction, RobotTable};
use dcm_config::RobotEntry;
use dcm_msgs::{CommandMode, Header, Message, WheelCommand, WheelCommands};
use dcm_wire::{MAX_PACKET, Packet, PeerRssi, Telemetry, encode};
use proptest::prelude::*;

const MS: u64 = 1_000_000;

fn table() -> RobotTable {
    let e: Vec<RobotEntry> = (0..4)
        .map(|i| RobotEntry {
            id: i,
            addr: SocketAddr::from(([10, 0, 0, 1 + i as u8], 47801)),
        })
        .collect();
    RobotTable::new(&e)
}

fn valid(id: u16, seq: u32, peers: u8) -> Vec<u8> {
    let t = Telemetry {
        x_m: 1.0,
        peers: (0..peers)
            .map(|p| PeerRssi {
                peer_id: u16::from(p),
                rssi_ddbm: -500,
                age_ms: 3,
            })
            .collect(),
        ..Telemetry::default()
    };
    let p = Packet::new(
        dcm_wire::Header {
            robot_id: id,
            seq,
            ..Default::default()
        },
        dcm_wire::Message::Telemetry(t),
    );
    let mut buf = [0u8; MAX_PACKET];
    let n = encode(&p, &mut buf).expect("encode");
    buf[..n].to_vec()
}

proptest! {
    #[test]
    fn every_datagram_is_accepted_or_counted_once(
        datagrams in proptest::collection::vec(
            (0u8..6, 0u16..6, any::<u32>(), 0u8..8, proptest::collection::vec(any::<u8>(), 0..600),
             0usize..4),
            1..60,
        )
    ) {
        let mut t = table();
        let mut accepted = 0u64;
        for (k, (host, id, seq, peers, noise, mode)) in datagrams.iter().enumerate() {
            let src = SocketAddr::from(([10, 0, 0, *host], 47801));
            let bytes = match mode {
                // Pure noise.
                0 => noise.clone(),
                // A valid packet with some bytes flipped.
                1 => {
                    let mut b = valid(*id, *seq, *peers);
                    for (i, x) in noise.iter().enumerate().take(4) {
                        let at = usize::from(*x) % b.len();
                        b[at] ^= (i as u8).wrapping_add(1);
                    }
                    b
                }
                // A valid packet, truncated.
                2 => {
                    let b = valid(*id, *seq, *peers);
                    let cut = noise.len() % (b.len() + 1);
                    b[..cut].to_vec()
                }
                _ => valid(*id, *seq, *peers),
            };
            match t.on_datagram(&bytes, src, (k as u64) * MS) {
                Ingress::Telemetry {
                    index, telemetry, ..
                } => {
                    accepted += 1;
                    prop_assert_eq!(t.robots()[index].addr, src);
                    prop_assert!(telemetry.x_m.is_finite());
                }
                Ingress::Heartbeat { .. } => accepted += 1,
                Ingress::Dropped(_) => {}
            }
        }
        let rx = t.rx();
        prop_assert_eq!(rx.accepted, accepted);
        prop_assert_eq!(rx.accepted + rx.rejected(), datagrams.len() as u64);
    }

    #[test]
    fn forwarded_commands_never_outlive_their_message(
        stamp_ms in 0u64..10_000,
        now_ms in 0u64..10_000,
        now_sub_ms in 0u64..MS,
        timeout_ms in 1u64..2_000,
        own_ms in 0u32..3_000,
        max_validity_ms in 0u16..3_000,
        mode in 0u32..4,
    ) {
        let mut b = Box::<WheelCommands>::new_uninit();
        WheelCommands::init_in_place(&mut b);
        // SAFETY: init_in_place initialised every field.
        let mut m = unsafe { b.assume_init() };
        m.header = Header::new(1, stamp_ms * MS);
        m.valid_for_ms = own_ms;
        m.mode = mode;
        m.push(WheelCommand { id: 0, left: 10, right: 20, flags: 0, state_seq: 0 }).expect("push");
        let now = now_ms * MS + now_sub_ms;
        let gate = CommandGate::new(timeout_ms, max_validity_ms);
        let d = gate.decide(now, Some(&m));
        let deadline = stamp_ms * MS + timeout_ms.min(u64::from(own_ms)) * MS;
        match d {
            GateDecision::Forward { .. } => {
                prop_assert_eq!(m.mode(), Ok(CommandMode::Normal));
                prop_assert!(now < deadline);
                match d.action_for(0, now) {
                    RobotAction::Drive { left, right, validity_ms, state_echo } => {
                        prop_assert_eq!((left, right), (10, 20));
                        prop_assert_eq!(state_echo, None);
                        prop_assert!(validity_ms >= 1);
                        if max_validity_ms > 0 {
                            prop_assert!(validity_ms <= max_validity_ms);
                        }
                        // Rounded up to whole ms, never more than 1 ms past the deadline.
                        prop_assert!(now + u64::from(validity_ms) * MS < deadline + MS);
                    }
                    RobotAction::Stop(c) => prop_assert!(false, "fresh robot stopped: {:?}", c),
                }
                prop_assert!(matches!(d.action_for(1, now), RobotAction::Stop(_)));
            }
            GateDecision::StopAll(_) => {
                prop_assert!(
                    now >= deadline || mode != 0 || stamp_ms * MS > now + dcm_bridge::gate::FUTURE_TOLERANCE_NS
                );
            }
        }
    }
}
