//! The bridge loop as a library call on a thread, with fake robots (UDP sockets in the test)
//! and a test publisher/subscriber on the bridge's iceoryx2 services (unique prefix per test).

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;

use common::*;
use dcm_config::Implausible;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{CommandMode, RobotStates, RssiBatch, WheelCommands, monotonic_ns, robot_flags};
use dcm_wire::{
    Heartbeat, MAX_PACKET, Message, NodeState, PeerRssi, StopReason, Telemetry, encode,
};

const SAFETY: u8 = 2;

fn test_node(h: &Harness) -> DcmNode {
    DcmNode::new("bridge-test", &h.prefix).expect("test node")
}

fn plain_telemetry(x: f32) -> Telemetry {
    Telemetry {
        x_m: x,
        ..Telemetry::default()
    }
}

#[test]
fn commands_reach_the_robots_and_stop_within_the_timeout() {
    let mut h = Harness::start("cmd", 250);
    let node = test_node(&h);
    let mut out = node.outbox::<WheelCommands>().expect("outbox");
    let cmds = team_commands();

    // Before any command the robots are held.
    h.pump_for(100 * MS, |_| {});
    for r in &h.robots {
        assert!(
            r.commands().is_empty(),
            "robot {}: command before any",
            r.id
        );
        let stops = r.stops();
        assert!(stops.len() >= 2, "robot {}: {} stops", r.id, stops.len());
        assert!(stops.iter().all(|&(_, reason)| reason == SAFETY));
    }

    // Drive for 0.6 s with the controller at 20 Hz.
    let drive_start = monotonic_ns();
    let mut next = drive_start;
    let (mut last_before, mut last_after) = (0, 0);
    h.pump_for(600 * MS, |_| {
        let now = monotonic_ns();
        if now >= next {
            last_before = monotonic_ns();
            publish(&mut out, CommandMode::Normal, &cmds).expect("publish");
            last_after = monotonic_ns();
            next += 50 * MS;
        }
    });
    // Then the controller "dies": nothing more is published. The last message's stamp lies in
    // [last_before, last_after], so its 250 ms deadline lies in [deadline_lo, deadline].
    h.pump_for(600 * MS, |_| {});
    let deadline_lo = last_before + 250 * MS;
    let deadline = last_after + 250 * MS;

    for (i, r) in h.robots.iter().enumerate() {
        let got = r.commands();
        let driving: Vec<_> = got.iter().filter(|c| c.0 >= drive_start).collect();
        // 50 Hz re-sending for ~0.85 s (0.6 s driving + 0.25 s timeout): ~42, fewer under load.
        assert!(driving.len() >= 20, "robot {i}: {} commands", driving.len());
        for &&(sent, left, right, validity) in &driving {
            assert_eq!((left, right), (100 + i as i16, -50 - i as i16), "robot {i}");
            assert!((1..=250).contains(&validity), "validity {validity}");
            assert!(
                sent < deadline,
                "robot {i}: command sent after the deadline"
            );
            // The robot's own watchdog would stop it by the message deadline too (validity is
            // rounded up to whole ms).
            assert!(
                sent + u64::from(validity) * MS <= deadline + MS,
                "robot {i}: command sent at {sent} valid {validity} ms beyond {deadline}"
            );
        }
        let last_cmd = driving.last().map(|c| c.0).unwrap_or(0);
        // Re-sent until close to the deadline (not stopped early).
        assert!(
            last_cmd + 2 * PERIOD_NS + TOLERANCE_NS >= deadline_lo,
            "robot {i}: last command {} ms before the deadline",
            deadline_lo.saturating_sub(last_cmd) / MS
        );
        let first_stop = r
            .stops()
            .into_iter()
            .find(|&(at, _)| at > last_cmd)
            .unwrap_or_else(|| panic!("robot {i}: no stop after the last command"));
        assert_eq!(first_stop.1, SAFETY);
        eprintln!(
            "robot {i}: first stop {:.1} ms after the last fresh command was published",
            (first_stop.0 - last_before) as f64 / 1e6
        );
        assert!(
            first_stop.0 <= deadline + PERIOD_NS + TOLERANCE_NS,
            "robot {i}: stop {} ms after the last fresh command",
            (first_stop.0 - last_before) / MS
        );
    }
    let c = h.stop();
    assert!(c.commands_sent >= 100, "{c:?}");
    // ~350 ms of stale commands after the deadline at 50 Hz: ~17 rounds; leave room for load.
    assert!(c.stops(dcm_bridge::StopCause::Stale) >= 5 * 8, "{c:?}");
    assert!(c.stops(dcm_bridge::StopCause::NoCommands) >= 5 * 2);
    assert_eq!(c.commands_rejected, 0);
}

#[test]
fn telemetry_becomes_states_and_every_rssi_entry_a_sample() {
    let mut h = Harness::start("tele", 250);
    let node = test_node(&h);
    let mut states = node.latest::<RobotStates>().expect("states");
    let mut rssi = node.inbox::<RssiBatch>().expect("rssi");
    let bridge = h.bridge;
    // send_times[i][k]: when robot i sent its k-th telemetry.
    let mut send_times: Vec<Vec<u64>> = vec![Vec::new(); N];
    // sent_seqs[i][k]: the header sequence number of that telemetry.
    let mut sent_seqs: Vec<Vec<u32>> = vec![Vec::new(); N];
    let mut samples = Vec::new();
    let mut next = monotonic_ns();
    h.pump_for(700 * MS, |h| {
        if monotonic_ns() >= next {
            next += 50 * MS;
            for (i, r) in h.robots.iter_mut().enumerate() {
                let k = send_times[i].len() as i16;
                let peers: Vec<PeerRssi> = (0..N as u16)
                    .filter(|&j| j != i as u16)
                    .map(|j| PeerRssi {
                        peer_id: j,
                        // Encodes the telemetry index; age tells the peer apart.
                        rssi_ddbm: -(100 + 10 * k + i as i16),
                        age_ms: 20 + j,
                    })
                    .chain(std::iter::once(PeerRssi {
                        peer_id: 40,
                        rssi_ddbm: -500,
                        age_ms: 0,
                    }))
                    // Implausible readings of a known peer: +3276.7 dBm, and 5 s old.
                    .chain([
                        PeerRssi {
                            peer_id: ((i + 1) % N) as u16,
                            rssi_ddbm: i16::MAX,
                            age_ms: 0,
                        },
                        PeerRssi {
                            peer_id: ((i + 1) % N) as u16,
                            rssi_ddbm: -500,
                            age_ms: 5000,
                        },
                    ])
                    .collect();
                let t = Telemetry {
                    x_m: i as f32 + 0.5,
                    y_m: -(i as f32) * 0.25,
                    theta_rad: 0.125 * i as f32,
                    left_speed: 100,
                    right_speed: 200,
                    battery_mv: Some(7400),
                    peers,
                };
                send_times[i].push(monotonic_ns());
                sent_seqs[i].push(r.seq);
                r.telemetry(bridge, t);
            }
        }
        rssi.drain(64, |b| {
            samples.extend_from_slice(b.as_slice().expect("valid"))
        })
        .expect("drain");
    });
    states.poll().expect("poll");
    let s = states.get().expect("states published");
    let robots = s.as_slice().expect("valid");
    assert_eq!(robots.len(), N);
    // Hand-computed: v = 150 units * 0.6781 mm/s, w = 100 units * 0.6781 mm/s / 0.1054 m.
    let v = 0.101_715;
    let w = 0.067_81 / 0.1054;
    for (i, r) in robots.iter().enumerate() {
        assert_eq!(r.id, i as u16);
        assert_eq!(
            r.flags,
            robot_flags::ALIVE | robot_flags::ENABLED | robot_flags::TELEMETRY_SEQ,
            "robot {i}"
        );
        // The state names the telemetry its pose came from: the last or the one before.
        let seq = r.telemetry_seq().expect("a telemetry seq");
        assert!(
            sent_seqs[i].iter().rev().take(2).any(|&s| s == seq),
            "robot {i}: {seq}"
        );
        assert_eq!(r.x, i as f64 + 0.5);
        assert_eq!(r.y, -(i as f64) * 0.25);
        assert_eq!(r.theta, 0.125 * i as f64);
        assert!((r.v - v).abs() < 1e-12 && (r.w - w).abs() < 1e-12, "{r:?}");
        let last_sent = *send_times[i].last().expect("sent");
        assert!(r.stamp_ns >= send_times[i][0] && r.stamp_ns <= monotonic_ns());
        // The pose of the last or the one-before-last telemetry (50 ms apart).
        assert!(
            r.stamp_ns + 50 * MS + PERIOD_NS + TOLERANCE_NS >= last_sent,
            "pose not the newest"
        );
    }
    let c = h.stop();
    rssi.drain(1024, |b| {
        samples.extend_from_slice(b.as_slice().expect("valid"))
    })
    .expect("drain");
    // Every entry of every accepted telemetry: 4 known peers each; the unknown one counted;
    // the two implausible ones counted by the gate (under the reporting robot), not forwarded.
    assert!(c.telemetry >= (N * 10) as u64, "{c:?}");
    assert_eq!(c.rssi_samples, 4 * c.telemetry);
    assert_eq!(c.rssi_rejected, c.telemetry);
    assert_eq!(
        c.gated_readings.reason_total(Implausible::RssiRange),
        c.telemetry
    );
    assert_eq!(
        c.gated_readings.reason_total(Implausible::TooOld),
        c.telemetry
    );
    assert_eq!(c.gated_readings.total(), 2 * c.telemetry);
    for i in 0..N as u16 {
        assert!(c.gated_readings.get(i, Implausible::RssiRange) >= 10, "{i}");
    }
    assert_eq!(c.gated_poses.total(), 0);
    assert_eq!(c.rssi_lost, 0);
    assert_eq!(
        samples.len() as u64,
        c.rssi_samples,
        "samples lost between bridge and test"
    );
    for s in &samples {
        assert_ne!(s.tx, s.rx);
        assert!(usize::from(s.tx) < N && usize::from(s.rx) < N);
        // The value encodes who reported it and in which telemetry: -(100 + 10 k + i) / 10.
        let code = (-s.rssi_db * 10.0).round() as usize - 100;
        let (k, reporter) = (code / 10, code % 10);
        assert_eq!(
            usize::from(s.rx),
            reporter,
            "rx must be the reporting robot: {s:?}"
        );
        let sent = send_times[reporter][k];
        let age = (20 + u64::from(s.tx)) * MS;
        // stamp = bridge receive time - age; the bridge reads within about one loop period.
        assert!(
            s.stamp_ns + age >= sent && s.stamp_ns + age <= sent + PERIOD_NS + TOLERANCE_NS,
            "{s:?}: sent at {sent}"
        );
    }
}

#[test]
fn fallback_mode_stops_every_robot_at_once() {
    let mut h = Harness::start("fallback", 250);
    let node = test_node(&h);
    let mut out = node.outbox::<WheelCommands>().expect("outbox");
    let cmds = team_commands();
    let mut next = monotonic_ns();
    h.pump_for(300 * MS, |_| {
        if monotonic_ns() >= next {
            publish(&mut out, CommandMode::Normal, &cmds).expect("publish");
            next += 50 * MS;
        }
    });
    let t_before = monotonic_ns();
    publish(&mut out, CommandMode::FallbackStop, &cmds).expect("publish");
    let t_fallback = monotonic_ns();
    let mut next = t_fallback + 50 * MS;
    h.pump_for(300 * MS, |_| {
        if monotonic_ns() >= next {
            publish(&mut out, CommandMode::FallbackStop, &cmds).expect("publish");
            next += 50 * MS;
        }
    });
    for r in &h.robots {
        assert!(!r.commands().is_empty(), "robot {} never driven", r.id);
        let late_cmd = r
            .commands()
            .iter()
            .filter(|c| c.0 > t_fallback + PERIOD_NS + TOLERANCE_NS)
            .count();
        assert_eq!(late_cmd, 0, "robot {}: commands after FallbackStop", r.id);
        let stop = r
            .stops()
            .into_iter()
            .find(|&(at, _)| at >= t_before)
            .expect("stop after fallback");
        assert!(stop.0 <= t_fallback + PERIOD_NS + TOLERANCE_NS);
        assert_eq!(stop.1, SAFETY);
    }
    let c = h.stop();
    assert!(
        c.stops(dcm_bridge::StopCause::FallbackStop) >= 5 * 3,
        "{c:?}"
    );
}

#[test]
fn a_restarted_controller_drives_again() {
    let mut h = Harness::start("restart", 250);
    let cmds = team_commands();
    for round in 0..2 {
        // A new node and publisher each round, as a restarted controller process would have.
        let node = test_node(&h);
        let mut out = node.outbox::<WheelCommands>().expect("outbox");
        let start = monotonic_ns();
        let mut next = start;
        h.pump_for(300 * MS, |_| {
            if monotonic_ns() >= next {
                publish(&mut out, CommandMode::Normal, &cmds).expect("publish");
                next += 50 * MS;
            }
        });
        drop(out);
        drop(node);
        h.pump_for(400 * MS, |_| {});
        for r in &h.robots {
            let n = r.commands().iter().filter(|c| c.0 >= start).count();
            assert!(n >= 8, "round {round}: robot {} got {n} commands", r.id);
            let last = r.log.last().expect("packets");
            assert!(
                matches!(
                    last.packet.message,
                    Message::Stop(_) | Message::Heartbeat(_)
                ),
                "round {round}: robot {} not stopped: {:?}",
                r.id,
                last.packet.message
            );
        }
    }
    h.stop();
}

#[test]
fn foreign_sources_wrong_ids_and_garbage_are_dropped_and_counted() {
    let mut h = Harness::start("reject", 250);
    let node = test_node(&h);
    let mut states = node.latest::<RobotStates>().expect("states");
    let bridge = h.bridge;
    let mut stranger = FakeRobot::bind(0);
    h.pump_for(300 * MS, |h| {
        // Robot 0's id from an unknown address; robot 1 claiming to be robot 3; bytes that are
        // not a packet from robot 2; a Command sent by robot 4.
        stranger.telemetry(bridge, plain_telemetry(9.0));
        h.robots[1].send_as(bridge, 3, Message::Telemetry(plain_telemetry(9.0)));
        h.robots[2]
            .sock
            .send_to(b"definitely not a packet, though long enough", bridge)
            .expect("send");
        h.robots[4].send(bridge, Message::Command(dcm_wire::Command::default()));
        // Robot 3 behaves.
        h.robots[3].telemetry(bridge, plain_telemetry(3.0));
        std::thread::sleep(std::time::Duration::from_millis(9));
    });
    states.poll().expect("poll");
    let s = states.get().expect("states");
    let robots = s.as_slice().expect("valid");
    for r in robots {
        if r.id == 3 {
            assert!(r.has(robot_flags::ALIVE));
            assert_eq!(r.x, 3.0);
        } else {
            assert!(
                r.has(robot_flags::STALE) && !r.has(robot_flags::ALIVE),
                "{r:?}"
            );
            assert_eq!(r.x, 0.0, "a rejected datagram moved robot {}", r.id);
        }
    }
    let c = h.stop();
    assert!(c.rx.foreign_source >= 5, "{c:?}");
    assert!(c.rx.wrong_robot >= 5, "{c:?}");
    assert!(c.rx.bad_magic >= 5, "{c:?}");
    assert!(c.rx.unexpected_kind >= 5, "{c:?}");
    assert_eq!(c.rx.accepted, c.telemetry);
    assert!(c.telemetry >= 5);
}

#[test]
fn oversized_datagram_is_rejected_not_truncated_into_a_packet() {
    let mut h = Harness::start("oversize", 250);
    let bridge = h.bridge;
    // A valid telemetry followed by junk: longer than any datagram a receiver accepts.
    let p = dcm_wire::Packet::new(
        dcm_wire::Header {
            robot_id: 0,
            seq: 1,
            ..Default::default()
        },
        Message::Telemetry(plain_telemetry(1.0)),
    );
    let mut buf = [0u8; MAX_PACKET + 88];
    let n = encode(&p, &mut buf[..MAX_PACKET]).expect("encode");
    assert!(n < MAX_PACKET);
    h.robots[0].sock.send_to(&buf, bridge).expect("send");
    h.pump_for(100 * MS, |_| {});
    let c = h.stop();
    assert_eq!(c.rx.oversized, 1, "{c:?}");
    assert_eq!(c.telemetry, 0);
}

#[test]
fn shutdown_sends_stop_three_times_and_a_last_heartbeat() {
    let mut h = Harness::start("shutdown", 250);
    let node = test_node(&h);
    let mut out = node.outbox::<WheelCommands>().expect("outbox");
    let mut states = node.latest::<RobotStates>().expect("states");
    let cmds = team_commands();
    let mut next = monotonic_ns();
    h.pump_for(200 * MS, |_| {
        if monotonic_ns() >= next {
            publish(&mut out, CommandMode::Normal, &cmds).expect("publish");
            next += 50 * MS;
        }
        states.poll().expect("poll");
    });
    let before = monotonic_ns();
    let c = h.stop();
    for r in &h.robots {
        let after: Vec<_> = r.log.iter().filter(|x| x.at >= before).collect();
        let stops = after
            .iter()
            .filter(|x| {
                matches!(x.packet.message, Message::Stop(s) if s.reason == StopReason::Shutdown)
            })
            .count();
        assert_eq!(stops, 3, "robot {}", r.id);
        let last = after.last().expect("packets after shutdown");
        assert_eq!(
            last.packet.message,
            Message::Heartbeat(Heartbeat {
                state: NodeState::ShuttingDown,
                echo_timestamp_us: 0
            })
        );
        assert!(
            !after
                .iter()
                .any(|x| matches!(x.packet.message, Message::Command(_))
                    && sent_ns(x) > before + PERIOD_NS + TOLERANCE_NS)
        );
    }
    assert_eq!(c.stops(dcm_bridge::StopCause::BridgeShutdown), 3 * N as u64);
    assert_eq!(
        c.stops_sent[dcm_bridge::StopCause::BridgeShutdown.index()],
        15
    );
    // The newest state is the last one counted: nothing is published during the shutdown.
    states.poll().expect("poll");
    assert_eq!(states.get().map(|s| s.header.seq), Some(c.states_published));
}

#[test]
fn sighup_reload_applies_a_shorter_timeout_and_keeps_the_socket() {
    let mut h = Harness::start("reload", 250);
    // Rewrite the site: timeout 100 ms (applied), another listen address (needs a restart).
    let addrs: Vec<SocketAddr> = h.robots.iter().map(FakeRobot::addr).collect();
    let other: SocketAddr = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("addr");
    std::fs::write(
        &h.site,
        site_text(&h.dir, &h.prefix, other, &addrs, "", 100),
    )
    .expect("rewrite site");
    h.life.reload.store(true, Ordering::Relaxed);
    h.pump_for(100 * MS, |_| {});
    assert!(!h.life.reload.load(Ordering::Relaxed), "reload not taken");
    let node = test_node(&h);
    let mut out = node.outbox::<WheelCommands>().expect("outbox");
    let before = monotonic_ns();
    publish(&mut out, CommandMode::Normal, &team_commands()).expect("publish");
    let after = monotonic_ns();
    h.pump_for(300 * MS, |_| {});
    for r in &h.robots {
        let cmds = r.commands();
        let driven: Vec<_> = cmds.iter().filter(|c| c.0 >= before).collect();
        assert!(
            !driven.is_empty(),
            "robot {}: no command at the old address",
            r.id
        );
        for c in &driven {
            assert!(c.3 <= 100, "validity {} beyond the new timeout", c.3);
        }
        let last = driven.last().map(|c| c.0).unwrap_or(0);
        let stop = r
            .stops()
            .into_iter()
            .find(|&(at, _)| at > last)
            .expect("stop");
        assert!(
            stop.0 <= after + 100 * MS + PERIOD_NS + TOLERANCE_NS,
            "robot {}: stopped {} ms after the command",
            r.id,
            stop.0.saturating_sub(before) / MS
        );
    }
    let c = h.stop();
    assert_eq!((c.reloads, c.reload_errors), (1, 0));
}

#[test]
fn broken_site_on_reload_keeps_running() {
    let mut h = Harness::start("badreload", 250);
    std::fs::write(&h.site, "this is = = not toml").expect("write");
    h.life.reload.store(true, Ordering::Relaxed);
    h.pump_for(100 * MS, |_| {});
    let c = h.stop();
    assert_eq!((c.reloads, c.reload_errors), (0, 1));
    assert!(c.ticks >= 3);
}

#[test]
fn readings_received_just_before_shutdown_are_published_not_lost() {
    let mut h = Harness::start("flush", 250);
    let node = test_node(&h);
    let mut rssi = node.inbox::<RssiBatch>().expect("rssi");
    let bridge = h.bridge;
    h.pump_for(100 * MS, |_| {});
    // One telemetry per robot, then the shutdown request 2 ms later: the bridge takes the
    // datagrams at once, and its next publish would come up to a loop period (20 ms) later.
    for (i, r) in h.robots.iter_mut().enumerate() {
        let peers = (0..N as u16)
            .filter(|&j| j != i as u16)
            .map(|j| PeerRssi {
                peer_id: j,
                rssi_ddbm: -500,
                age_ms: 0,
            })
            .collect();
        r.telemetry(
            bridge,
            Telemetry {
                x_m: i as f32,
                peers,
                ..Telemetry::default()
            },
        );
    }
    std::thread::sleep(std::time::Duration::from_millis(2));
    let c = h.stop();
    let mut samples = Vec::new();
    rssi.drain(1024, |b| {
        samples.extend_from_slice(b.as_slice().expect("valid"))
    })
    .expect("drain");
    // Every entry of every telemetry the bridge took is published (4 peers each), and the
    // test receives them all.
    assert!(c.telemetry >= N as u64, "telemetry {}", c.telemetry);
    assert_eq!(c.rssi_lost, 0);
    assert_eq!(
        c.rssi_samples,
        4 * c.telemetry,
        "samples published of {} telemetry",
        c.telemetry
    );
    assert_eq!(samples.len() as u64, c.rssi_samples);
}
