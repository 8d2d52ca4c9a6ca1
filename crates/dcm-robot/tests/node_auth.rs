//! An authenticated (protocol v2) RobotNode: forged, replayed and reflected packets never move
//! the motors or the replay window; a base reboot resynchronises through a higher session only
//! when that session is authenticated; a silence does not open the window to replays.

use std::time::Duration;

use dcm_robot::{NodeConfig, RobotNode, SimBackend, SimConfig};
use dcm_wire::{
    Command, Direction, Header, Kind, LinkKey, MAX_PACKET, Message, Packet, Stop, StopReason,
    decode_v2, encode_v2,
};

const ID: u16 = 3;
const KEY: [u8; 32] = [0x11; 32];
const FORGER: [u8; 32] = [0x22; 32];

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn frame(key: &[u8; 32], dir: Direction, session: u32, seq: u32, message: Message) -> Vec<u8> {
    let header = Header {
        robot_id: ID,
        flags: 0,
        seq,
        timestamp_us: u64::from(seq) * 1000,
    };
    let mut buf = [0u8; MAX_PACKET];
    let n = encode_v2(
        &Packet::new(header, message),
        dir,
        session,
        &LinkKey::from_bytes(key),
        &mut buf,
    )
    .expect("encodes");
    buf[..n].to_vec()
}

fn drive(left: i16, right: i16) -> Message {
    Message::Command(Command {
        left,
        right,
        validity_ms: 0,
        stop: false,
        state_echo: None,
    })
}

fn command(key: &[u8; 32], session: u32, seq: u32, left: i16) -> Vec<u8> {
    frame(key, Direction::ToRobot, session, seq, drive(left, left))
}

fn node() -> RobotNode<SimBackend> {
    RobotNode::authenticated(
        NodeConfig::new(ID),
        SimBackend::new(SimConfig::default()),
        LinkKey::from_bytes(&KEY),
        77,
    )
}

#[test]
fn genuine_commands_drive_and_the_robot_signs_its_packets() {
    let mut n = node();
    assert_eq!(
        n.on_datagram(ms(0), &command(&KEY, 5, 0, 200)),
        Some(Kind::Command)
    );
    assert_eq!(n.backend().wheel_speeds(), (200, 200));
    let mut sent = vec![];
    n.on_tick(ms(1), &mut |b: &[u8]| {
        sent.push(b.to_vec());
        Ok(())
    });
    assert!(!sent.is_empty());
    for (k, b) in sent.iter().enumerate() {
        let (p, dir, session) = decode_v2(b, &LinkKey::from_bytes(&KEY)).expect("signed");
        assert_eq!(
            (dir, session, p.header.seq),
            (Direction::ToBase, 77, k as u32)
        );
    }
}

#[test]
fn forged_packets_move_nothing_even_with_the_sequence_pushed_ahead() {
    let mut n = node();
    n.on_datagram(ms(0), &command(&KEY, 5, 10, 100));
    let window = *n.replay_window();
    // Wrong key, sequence 2^30 ahead, and a session far ahead.
    for (session, seq) in [(5, 10 + (1 << 30)), (u32::MAX, 0), (6, 0), (5, 11)] {
        assert_eq!(
            n.on_datagram(ms(1), &command(&FORGER, session, seq, -500)),
            None
        );
    }
    // A genuine packet with a flipped bit (tag intact) is forged too.
    let mut b = command(&KEY, 5, 1 << 30, -500);
    b[12] ^= 0x40;
    assert_eq!(n.on_datagram(ms(1), &b), None);
    let mut b = command(&KEY, 5, 11, 100);
    let last = b.len() - 1;
    b[last] ^= 1;
    assert_eq!(n.on_datagram(ms(1), &b), None);
    assert_eq!(n.stats().rx.bad_tag, 6);
    assert_eq!(
        *n.replay_window(),
        window,
        "a forged packet moved the window"
    );
    assert_eq!(n.backend().wheel_speeds(), (100, 100));
    // The real base's next command is taken as if nothing had happened.
    assert_eq!(
        n.on_datagram(ms(2), &command(&KEY, 5, 11, 150)),
        Some(Kind::Command)
    );
    assert_eq!(n.backend().wheel_speeds(), (150, 150));
    assert_eq!(n.stats().commands_applied, 2);
}

#[test]
fn replays_are_refused_also_after_a_silence() {
    let mut n = node();
    let captured = command(&KEY, 5, 1, 300);
    n.on_datagram(ms(0), &captured);
    n.on_datagram(ms(20), &command(&KEY, 5, 2, 0));
    assert_eq!(n.on_datagram(ms(30), &captured), None);
    // v1 forgot a stream after 1 s of silence; v2 does not.
    assert_eq!(n.on_datagram(ms(10_000), &captured), None);
    assert_eq!(n.stats().rx.old, 2);
    assert_eq!(n.backend().wheel_speeds(), (0, 0));
    assert_eq!(n.stats().commands_applied, 2);
}

#[test]
fn reboot_resync_needs_an_authenticated_higher_session() {
    let mut n = node();
    n.on_datagram(ms(0), &command(&KEY, 5, 1000, 100));
    // A forged "rebooted base" (higher session, wrong key) is refused ...
    assert_eq!(n.on_datagram(ms(1), &command(&FORGER, 6, 0, -400)), None);
    assert_eq!(n.replay_window().newest(), Some((5, 1000)));
    // ... the genuine rebooted base (higher session, sequence restarted) is taken at once ...
    assert_eq!(
        n.on_datagram(ms(2), &command(&KEY, 6, 0, 120)),
        Some(Kind::Command)
    );
    assert_eq!(n.backend().wheel_speeds(), (120, 120));
    assert_eq!(n.stats().rx.new_sessions, 1);
    // ... and nothing from before the reboot is accepted any more.
    assert_eq!(n.on_datagram(ms(3), &command(&KEY, 5, 5000, -400)), None);
    assert_eq!(n.stats().rx.old_session, 1);
    assert_eq!(n.backend().wheel_speeds(), (120, 120));
}

#[test]
fn reflected_and_v1_packets_are_dropped() {
    let mut n = node();
    // The robot's own kind of packet, signed with its key but travelling robot -> base.
    let reflected = frame(&KEY, Direction::ToBase, 5, 0, drive(300, 300));
    assert_eq!(n.on_datagram(ms(0), &reflected), None);
    assert_eq!(n.stats().rx.bad_direction, 1);
    // A frame for another robot is dropped before its tag is even checked.
    let mut other = command(&KEY, 5, 0, 300);
    other[4] = 4;
    assert_eq!(n.on_datagram(ms(0), &other), None);
    assert_eq!((n.stats().rx.wrong_robot, n.stats().rx.bad_tag), (1, 0));
    let mut buf = [0u8; MAX_PACKET];
    let v1 = Packet::new(
        Header {
            robot_id: ID,
            ..Header::default()
        },
        drive(300, 300),
    );
    let len = dcm_wire::encode(&v1, &mut buf).unwrap();
    assert_eq!(n.on_datagram(ms(0), &buf[..len]), None);
    // Shorter than any v2 frame (34 < 42 bytes): truncated, before the version is read.
    assert_eq!(n.stats().rx.truncated + n.stats().rx.wrong_version, 1);
    assert_eq!(n.backend().wheel_speeds(), (0, 0));
}

#[test]
fn an_authenticated_stop_is_honoured_even_when_old() {
    let mut n = node();
    let stop = |seq| {
        frame(
            &KEY,
            Direction::ToRobot,
            5,
            seq,
            Message::Stop(Stop {
                reason: StopReason::Safety,
            }),
        )
    };
    let old_stop = stop(3);
    n.on_datagram(ms(0), &old_stop);
    n.on_datagram(ms(1), &command(&KEY, 5, 4, 200));
    assert!(n.backend().is_moving());
    assert_eq!(n.on_datagram(ms(2), &old_stop), Some(Kind::Stop));
    assert!(!n.backend().is_moving());
    assert_eq!(n.replay_window().newest(), Some((5, 4)));
    // A forged Stop is not honoured.
    n.on_datagram(ms(3), &command(&KEY, 5, 5, 200));
    let forged = frame(
        &FORGER,
        Direction::ToRobot,
        5,
        6,
        Message::Stop(Stop {
            reason: StopReason::Safety,
        }),
    );
    assert_eq!(n.on_datagram(ms(4), &forged), None);
    assert!(n.backend().is_moving());
}
