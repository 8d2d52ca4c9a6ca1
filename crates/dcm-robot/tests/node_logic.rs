//! RobotNode with an injected clock and SimBackend: no sockets, fully deterministic.

use std::time::Duration;

use dcm_robot::{
    BackendError, NodeConfig, Odometry, RobotBackend, RobotNode, SimBackend, SimConfig,
};
use dcm_wire::{
    BROADCAST_ID, Command, Header, Heartbeat, Kind, MAX_PACKET, MAX_PEERS, Message, NodeState,
    Packet, PeerRssi, Stop, StopReason, Telemetry, decode, encode,
};

const ID: u16 = 3;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn bytes(robot_id: u16, seq: u32, ts: u64, message: Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET];
    let header = Header {
        robot_id,
        flags: 0,
        seq,
        timestamp_us: ts,
    };
    let n = encode(&Packet::new(header, message), &mut buf).expect("encodes");
    buf[..n].to_vec()
}

fn command(seq: u32, left: i16, right: i16, validity_ms: u16) -> Vec<u8> {
    bytes(
        ID,
        seq,
        u64::from(seq) * 1000,
        Message::Command(Command {
            left,
            right,
            validity_ms,
            stop: false,
            state_echo: None,
        }),
    )
}

fn stop(robot_id: u16, seq: u32) -> Vec<u8> {
    bytes(
        robot_id,
        seq,
        0,
        Message::Stop(Stop {
            reason: StopReason::Operator,
        }),
    )
}

fn node() -> RobotNode<SimBackend> {
    RobotNode::new(NodeConfig::new(ID), SimBackend::new(SimConfig::default()))
}

fn tick<B: RobotBackend>(n: &mut RobotNode<B>, now: Duration) -> Vec<Packet> {
    let mut out = Vec::new();
    n.on_tick(now, &mut |b: &[u8]| {
        out.push(decode(b).expect("robot sends valid packets"));
        Ok(())
    });
    out
}

#[test]
fn command_drives_and_the_watchdog_stops_exactly_at_the_timeout() {
    let mut n = node();
    tick(&mut n, ms(0));
    assert_eq!(
        n.on_datagram(ms(100), &command(1, 200, 200, 0)),
        Some(Kind::Command)
    );
    assert_eq!(n.backend().wheel_speeds(), (200, 200));
    assert_eq!(n.state(), NodeState::Active);
    assert_eq!(n.next_wakeup(), ms(50).min(ms(350)));
    tick(&mut n, ms(349));
    assert!(n.backend().is_moving());
    tick(&mut n, ms(350));
    assert!(!n.backend().is_moving());
    assert_eq!(n.state(), NodeState::Idle);
    assert_eq!(n.stats().watchdog_stops, 1);
    // It moved for exactly the 250 ms the command was in force.
    let x = n.backend().pose().x;
    assert!((x - 200.0 * 0.6781e-3 * 0.250).abs() < 1e-9, "{x}");
}

#[test]
fn short_validity_wins_over_the_timeout() {
    let mut n = node();
    n.on_datagram(ms(0), &command(1, 100, 100, 40));
    tick(&mut n, ms(39));
    assert!(n.backend().is_moving());
    tick(&mut n, ms(40));
    assert!(!n.backend().is_moving());
}

#[test]
fn steady_commands_keep_driving() {
    let mut n = node();
    for k in 0..50u32 {
        let t = u64::from(k) * 30;
        n.on_datagram(ms(t), &command(k + 1, 100, 120, 0));
        tick(&mut n, ms(t + 29));
        assert!(n.backend().is_moving(), "stopped at {t}");
    }
    assert_eq!(n.stats().watchdog_stops, 0);
    assert_eq!(n.stats().commands_applied, 50);
}

#[test]
fn malformed_and_misaddressed_packets_are_counted_and_do_not_move_the_robot() {
    let mut n = node();
    let good = command(10, 500, 500, 0);
    let mut bad_crc = good.clone();
    bad_crc[23] ^= 0x40;
    let mut bad_version = good.clone();
    bad_version[2] = 2;
    let mut bad_magic = good.clone();
    bad_magic[0] = 0;
    let mut trailing = good.clone();
    trailing.push(0);
    let oversized = vec![0x44u8; MAX_PACKET + 1];
    let wrong_robot = bytes(
        ID + 1,
        11,
        0,
        Message::Command(Command {
            left: 500,
            right: 500,
            validity_ms: 0,
            stop: false,
            state_echo: None,
        }),
    );
    let broadcast_command = bytes(
        BROADCAST_ID,
        12,
        0,
        Message::Command(Command {
            left: 500,
            right: 500,
            validity_ms: 0,
            stop: false,
            state_echo: None,
        }),
    );
    let telemetry = bytes(ID, 13, 0, Message::Telemetry(Telemetry::default()));
    let inputs: Vec<&[u8]> = vec![
        &[],
        b"d 100 100\n",
        &good[..good.len() - 1],
        &bad_crc,
        &bad_version,
        &bad_magic,
        &trailing,
        &oversized,
        &wrong_robot,
        &broadcast_command,
        &telemetry,
    ];
    for (i, input) in inputs.iter().enumerate() {
        assert_eq!(n.on_datagram(ms(i as u64), input), None, "input {i}");
        tick(&mut n, ms(i as u64));
        assert_eq!(
            n.backend().wheel_speeds(),
            (0, 0),
            "input {i} moved the robot"
        );
    }
    let rx = n.stats().rx;
    assert_eq!(rx.truncated, 3, "empty, ascii, cut");
    assert_eq!(rx.bad_crc, 1);
    assert_eq!(rx.wrong_version, 1);
    assert_eq!(rx.bad_magic, 1);
    assert_eq!(rx.length_mismatch, 1);
    assert_eq!(rx.oversized, 1);
    assert_eq!(rx.wrong_robot, 2);
    assert_eq!(rx.unexpected_kind, 1);
    assert_eq!(rx.accepted, 0);
    assert_eq!(rx.rejected(), inputs.len() as u64);
    assert_eq!(n.backend().pose().x, 0.0);
    assert_eq!(n.stats().commands_applied, 0);

    // Then the good one moves it, and its replay and an older one are rejected.
    assert_eq!(n.on_datagram(ms(20), &good), Some(Kind::Command));
    assert!(n.backend().is_moving());
    n.backend_mut().stop().ok();
    assert_eq!(n.on_datagram(ms(21), &good), None);
    assert_eq!(n.on_datagram(ms(22), &command(9, 500, 500, 0)), None);
    assert!(
        !n.backend().is_moving(),
        "a replayed command moved the robot"
    );
    let rx = n.stats().rx;
    assert_eq!((rx.accepted, rx.duplicate, rx.old), (1, 1, 1));
}

#[test]
fn stop_packets_stop_at_once_even_when_old_or_broadcast() {
    let mut n = node();
    n.on_datagram(ms(0), &command(5, 300, 300, 0));
    assert!(n.backend().is_moving());
    assert_eq!(n.on_datagram(ms(1), &stop(ID, 6)), Some(Kind::Stop));
    assert!(!n.backend().is_moving());
    assert_eq!(n.state(), NodeState::Stopped);

    n.on_datagram(ms(2), &command(7, 300, 300, 0));
    assert!(n.backend().is_moving());
    // An old sequence number: still honoured.
    assert_eq!(n.on_datagram(ms(3), &stop(ID, 2)), Some(Kind::Stop));
    assert!(!n.backend().is_moving());

    n.on_datagram(ms(4), &command(8, 300, 300, 0));
    assert_eq!(
        n.on_datagram(ms(5), &stop(BROADCAST_ID, 123_456)),
        Some(Kind::Stop)
    );
    assert!(!n.backend().is_moving());
    // A Stop for another robot is not ours.
    n.on_datagram(ms(6), &command(9, 300, 300, 0));
    assert_eq!(n.on_datagram(ms(7), &stop(ID + 1, 10)), None);
    assert!(n.backend().is_moving());
    assert_eq!(n.stats().stops_commanded, 3);
    // No watchdog stop after an explicit stop.
    n.on_datagram(ms(8), &stop(ID, 11));
    tick(&mut n, ms(1000));
    assert_eq!(n.stats().watchdog_stops, 0);
}

#[test]
fn brake_flag_stops() {
    let mut n = node();
    n.on_datagram(ms(0), &command(1, 300, 300, 0));
    let brake = bytes(
        ID,
        2,
        0,
        Message::Command(Command {
            left: 300,
            right: 300,
            validity_ms: 0,
            stop: true,
            state_echo: None,
        }),
    );
    assert_eq!(n.on_datagram(ms(1), &brake), Some(Kind::Command));
    assert!(!n.backend().is_moving());
    assert_eq!(n.state(), NodeState::Idle);
}

#[test]
fn speed_limit_is_applied_before_the_backend() {
    let mut cfg = NodeConfig::new(ID);
    cfg.max_wheel = 295;
    let mut n = RobotNode::new(cfg, SimBackend::new(SimConfig::default()));
    n.on_datagram(ms(0), &command(1, 1000, 500, 0));
    assert_eq!(n.backend().wheel_speeds(), (295, 147));
}

#[test]
fn sequence_resyncs_after_a_second_of_silence() {
    let mut n = node();
    n.on_datagram(ms(0), &command(1000, 100, 100, 0));
    // Base restarts with seq 0: rejected as old while the stream is fresh...
    assert_eq!(n.on_datagram(ms(500), &command(0, 100, 100, 0)), None);
    // ...accepted once nothing was accepted for 1 s.
    assert_eq!(
        n.on_datagram(ms(1000), &command(1, 100, 100, 0)),
        Some(Kind::Command)
    );
    assert_eq!(n.stats().rx.old, 1);
}

#[test]
fn telemetry_and_heartbeats_at_their_rates_with_one_sequence_counter() {
    let mut cfg = NodeConfig::new(ID);
    cfg.initial_seq = u32::MAX - 3;
    let sim = SimBackend::new(SimConfig::default()).with_rssi_source(Box::new(|pose, out| {
        out.push(PeerRssi::from_dbm(7, -40.0 - 10.0 * pose.x as f32, 12));
    }));
    let mut n = RobotNode::new(cfg, sim);
    let mut sent = Vec::new();
    let mut seq = 1u32;
    for t in (0..1000).step_by(10) {
        if t % 30 == 0 {
            n.on_datagram(ms(t), &command(seq, 400, 400, 0));
            seq += 1;
        }
        sent.extend(tick(&mut n, ms(t)));
    }
    let telemetry: Vec<&Telemetry> = sent
        .iter()
        .filter_map(|p| match &p.message {
            Message::Telemetry(t) => Some(t),
            _ => None,
        })
        .collect();
    let heartbeats = sent.len() - telemetry.len();
    assert_eq!(telemetry.len(), 20, "20 Hz over 1 s");
    assert_eq!(heartbeats, 5, "5 Hz over 1 s");
    for (i, p) in sent.iter().enumerate() {
        assert_eq!(p.header.robot_id, ID);
        assert_eq!(
            p.header.seq,
            (u32::MAX - 3).wrapping_add(i as u32),
            "one counter, wrapping"
        );
    }
    assert!(telemetry.windows(2).all(|w| w[1].x_m > w[0].x_m));
    let last = telemetry[telemetry.len() - 1];
    assert_eq!((last.left_speed, last.right_speed), (400, 400));
    assert_eq!(last.peers.len(), 1);
    assert_eq!(last.peers[0].peer_id, 7);
    assert_eq!(last.battery_mv, None);
    // Heartbeats report Active and echo the timestamp of the newest accepted command, which
    // was sent at the last multiple of 30 ms with seq = t / 30 + 1 (timestamp = seq * 1000).
    let mut checked = 0;
    for p in &sent {
        if let Message::Heartbeat(hb) = &p.message {
            let t_ms = p.header.timestamp_us / 1000;
            assert_eq!(hb.state, NodeState::Active);
            assert_eq!(
                hb.echo_timestamp_us,
                (t_ms / 30 + 1) * 1000,
                "heartbeat at {t_ms} ms"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 5);
}

#[test]
fn base_heartbeat_is_accepted_but_does_not_feed_the_watchdog() {
    let mut n = node();
    n.on_datagram(ms(0), &command(1, 100, 100, 0));
    for k in 0..10u32 {
        let hb = bytes(
            ID,
            2 + k,
            0,
            Message::Heartbeat(Heartbeat {
                state: NodeState::Active,
                echo_timestamp_us: 0,
            }),
        );
        assert_eq!(
            n.on_datagram(ms(u64::from(k) * 40), &hb),
            Some(Kind::Heartbeat)
        );
        tick(&mut n, ms(u64::from(k) * 40));
    }
    assert!(!n.backend().is_moving());
    assert_eq!(n.base_state(), Some(NodeState::Active));
}

#[test]
fn more_than_max_peers_keeps_the_freshest() {
    // More peers than one Telemetry carries, the oldest readings first.
    const PEERS: u16 = MAX_PEERS as u16 + 36;
    let sim = SimBackend::new(SimConfig::default()).with_rssi_source(Box::new(|_, out| {
        for i in 0..PEERS {
            out.push(PeerRssi {
                peer_id: i,
                rssi_ddbm: -500,
                age_ms: 1000 - i,
            });
        }
    }));
    let mut n = RobotNode::new(NodeConfig::new(ID), sim);
    let sent = tick(&mut n, ms(0));
    let t = sent
        .iter()
        .find_map(|p| match &p.message {
            Message::Telemetry(t) => Some(t.clone()),
            _ => None,
        })
        .expect("telemetry");
    assert_eq!(t.peers.len(), MAX_PEERS);
    assert!(
        t.peers
            .iter()
            .all(|p| p.peer_id >= PEERS - MAX_PEERS as u16)
    );
}

#[test]
fn shutdown_stops_and_says_goodbye() {
    let mut n = node();
    n.on_datagram(ms(0), &command(1, 100, 100, 0));
    let mut out = Vec::new();
    n.shutdown(ms(5), &mut |b: &[u8]| {
        out.push(decode(b).expect("valid"));
        Ok(())
    })
    .expect("sim stops");
    assert!(!n.backend().is_moving());
    assert!(matches!(
        out.as_slice(),
        [Packet {
            message: Message::Heartbeat(Heartbeat {
                state: NodeState::ShuttingDown,
                ..
            }),
            ..
        }]
    ));
}

/// A backend whose calls fail on demand.
#[derive(Default)]
struct Flaky {
    fail_set: bool,
    fail_stop: u32,
    stops: u32,
    speeds: (i16, i16),
}

impl RobotBackend for Flaky {
    fn set_wheel_speeds(&mut self, left: i16, right: i16) -> Result<(), BackendError> {
        if self.fail_set {
            return Err(BackendError::Hardware {
                call: "set",
                code: -1,
            });
        }
        self.speeds = (left, right);
        Ok(())
    }
    fn stop(&mut self) -> Result<(), BackendError> {
        self.stops += 1;
        if self.fail_stop > 0 {
            self.fail_stop -= 1;
            return Err(BackendError::Hardware {
                call: "stop",
                code: -2,
            });
        }
        self.speeds = (0, 0);
        Ok(())
    }
    fn read_odometry(&mut self) -> Result<Odometry, BackendError> {
        Err(BackendError::Hardware {
            call: "odo",
            code: -3,
        })
    }
    fn read_peer_rssi(&mut self, out: &mut Vec<PeerRssi>) -> Result<(), BackendError> {
        out.clear();
        Ok(())
    }
}

#[test]
fn failing_hardware_reports_fault_and_retries_the_stop() {
    let mut n = RobotNode::new(
        NodeConfig::new(ID),
        Flaky {
            fail_set: true,
            fail_stop: 2,
            ..Flaky::default()
        },
    );
    n.on_datagram(ms(0), &command(1, 100, 100, 0));
    assert_eq!(n.state(), NodeState::Fault);
    assert_eq!(n.backend().stops, 1);
    let sent = tick(&mut n, ms(10)); // retry fails again; odometry fails: no telemetry
    assert_eq!(n.backend().stops, 2);
    assert!(
        sent.iter()
            .all(|p| !matches!(p.message, Message::Telemetry(_)))
    );
    assert!(matches!(
        sent.as_slice(),
        [Packet {
            message: Message::Heartbeat(Heartbeat {
                state: NodeState::Fault,
                ..
            }),
            ..
        }]
    ));
    tick(&mut n, ms(20)); // retry succeeds
    assert_eq!(n.backend().stops, 3);
    assert_eq!(
        n.state(),
        NodeState::Fault,
        "the failed set leaves Fault until the next good command"
    );
    tick(&mut n, ms(30));
    assert_eq!(n.backend().stops, 3, "no more retries");
    // set, stop, stop retry, read_odometry.
    assert_eq!(n.stats().backend_errors, 4);
}

proptest::proptest! {
    /// Random datagrams never panic and never move the robot.
    #[test]
    fn random_datagrams_never_move_the_robot(data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600)) {
        let mut n = node();
        let mut d = data;
        if d.len() >= 4 {
            d[0] = b'D';
            d[1] = b'K';
            d[2] = 1;
            d[3] = 1;
        }
        proptest::prop_assert_eq!(n.on_datagram(ms(0), &d), None);
        tick(&mut n, ms(10));
        proptest::prop_assert!(!n.backend().is_moving());
        proptest::prop_assert_eq!(n.stats().rx.rejected(), 1);
    }
}

fn command_echo(seq: u32, left: i16, right: i16, state_echo: Option<u8>) -> Vec<u8> {
    bytes(
        ID,
        seq,
        0,
        Message::Command(Command {
            left,
            right,
            validity_ms: 0,
            stop: false,
            state_echo,
        }),
    )
}

/// The state age of a Command's echo is its receive time minus the send time of the robot's
/// Telemetry whose sequence number ends in the echo (the oracle: the Telemetry packets the
/// node actually sent, read back off the wire); the echo changes nothing the robot does.
#[test]
fn state_echo_is_matched_to_the_telemetry_it_names() {
    let mut cfg = NodeConfig::new(ID);
    // Sequence numbers cross 2^32 during the test: the match is on the low 8 bits.
    cfg.initial_seq = 0xFFFF_FFFA;
    let mut n = RobotNode::new(cfg, SimBackend::new(SimConfig::default()));
    let mut sent = vec![];
    for t in (0..=500).step_by(10) {
        for p in tick(&mut n, ms(t)) {
            if matches!(p.message, Message::Telemetry(_)) {
                sent.push((p.header.seq, t));
            }
        }
    }
    assert_eq!(sent.len(), 11, "20 Hz for 0.5 s: {sent:?}");
    assert!(sent.iter().any(|&(s, _)| s < 10) && sent.iter().any(|&(s, _)| s > 0xFFFF_FF00));
    // Echo of the Telemetry sent at 450 ms, received at 530 ms: 80 ms old.
    let (seq450, _) = sent.iter().copied().find(|&(_, t)| t == 450).unwrap();
    n.on_datagram(
        ms(530),
        &command_echo(1, 100, 120, Some((seq450 & 0xFF) as u8)),
    );
    assert_eq!(n.backend().wheel_speeds(), (100, 120));
    // Echo of the first Telemetry (0 ms), received at 540 ms.
    let (seq0, t0) = sent[0];
    assert_eq!(t0, 0);
    n.on_datagram(
        ms(540),
        &command_echo(2, 100, 120, Some((seq0 & 0xFF) as u8)),
    );
    // No echo, and an echo of a sequence number never sent: counted, still applied.
    n.on_datagram(ms(550), &command_echo(3, 90, 110, None));
    assert_eq!(n.backend().wheel_speeds(), (90, 110));
    let never = (sent.last().unwrap().0.wrapping_add(100) & 0xFF) as u8;
    n.on_datagram(ms(560), &command_echo(4, 80, 100, Some(never)));
    assert_eq!(n.backend().wheel_speeds(), (80, 100));
    let s = n.stats();
    assert_eq!(s.commands_applied, 4);
    assert_eq!(
        (s.echoes_matched, s.echoes_absent, s.echoes_unmatched),
        (2, 1, 1)
    );
    assert_eq!(s.state_age_last_us, 540_000);
    assert_eq!(s.state_age_max_us, 540_000);
    assert_eq!(s.state_age_sum_us, 80_000 + 540_000);
    assert_eq!(s.state_age_mean_us(), Some(310_000));
}

/// After more than [`dcm_robot::ECHO_HISTORY`] reports the oldest is forgotten: its echo
/// is unmatched rather than mistaken for a newer one.
#[test]
fn an_echo_older_than_the_history_is_unmatched() {
    let mut n = node();
    let mut sent = vec![];
    let reports = dcm_robot::ECHO_HISTORY as u64 + 2;
    for t in (0..reports * 50).step_by(10) {
        for p in tick(&mut n, ms(t)) {
            if matches!(p.message, Message::Telemetry(_)) {
                sent.push(p.header.seq);
            }
        }
    }
    assert_eq!(sent.len() as u64, reports);
    n.on_datagram(ms(5000), &command_echo(1, 10, 10, Some(sent[0] as u8)));
    n.on_datagram(ms(5001), &command_echo(2, 10, 10, Some(sent[2] as u8)));
    assert_eq!(
        (n.stats().echoes_unmatched, n.stats().echoes_matched),
        (1, 1)
    );
}
