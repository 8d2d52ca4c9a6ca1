//! Acceptance tests of protocol v2 (authenticated frames) with the real processes: `dcm-bridge`
//! and `dcm-fleet` as separate processes, keys made by `dcm-keys`' library as `dcm-stack run`
//! makes them. The test process drives the bridge through iceoryx2 (it publishes the
//! `WheelCommands` a controller would) and sits on the link as a relay (the site's robot
//! addresses are the relay's sockets), so it can capture genuine packets in both directions and
//! replay them; from another socket it sends forged packets (wrong key) and packets whose
//! sequence and session are pushed ahead (by 2^30) under a bad tag. Every attack packet must be
//! rejected and counted by the process it was sent to (the fleet's `summary.txt`, the bridge's
//! summary lines), and the robots must move only as the genuine commands say (the fleet's
//! ground truth `truth.csv`). Then the bridge restarts (a base "reboot"): the robots take its
//! higher session and move again.

mod common;
use dcm_bench::stack::Proc;
use dcm_msgs::ports::{DcmNode, Outbox};
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{CommandMode, WheelCommand, WheelCommands};
use dcm_wire::{
    Command, Direction, Header, LinkKey, MAX_PACKET, Message, Packet, Telemetry, encode_v2,
};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::Command as Cmd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::ROOT;
const N: usize = 5;
/// The attacker's speed: if a robot ever runs at it, a forged command got through.
const FORGED_SPEED: i16 = 1000;

/// Builds the binaries with this test's profile and returns their folder.
fn bins() -> PathBuf {
    common::built_bins(&["dcm-bridge", "dcm-fleet"])
}

/// `len` consecutive free UDP ports on 127.0.0.1.
fn free_udp_block(len: u16, salt: u32) -> u16 {
    for k in 0..400u32 {
        let base = 20000 + ((std::process::id() * 13 + salt * 977 + k * 101) % 30000) as u16;
        let ok = (0..len).all(|i| UdpSocket::bind(("127.0.0.1", base + i)).is_ok());
        if ok {
            return base;
        }
    }
    panic!("no free UDP port block");
}

/// What the relay saw, and what it is asked to do.
#[derive(Default)]
struct Tap {
    /// Genuine bridge -> robot 0 datagrams, in order.
    to_robot0: Mutex<Vec<Vec<u8>>>,
    /// Genuine robot 1 -> bridge datagrams, in order.
    from_robot1: Mutex<Vec<Vec<u8>>>,
    /// While set, each robot 1 datagram forwarded to the bridge is followed by a replay of the
    /// one 20 datagrams earlier, sent from the robot's own (site) address.
    replay_to_bridge: AtomicBool,
    /// Replays sent to the bridge.
    replays_sent: AtomicU64,
    stop: AtomicBool,
}

/// The man in the middle: socket `site[i]` is robot i's address in the site file (the bridge
/// sends there and takes robot i's packets only from there); `base` is the fleet's `--base`.
fn relay(site: Vec<UdpSocket>, base: UdpSocket, fleet_port0: u16, bridge: SocketAddr, tap: &Tap) {
    for s in site.iter().chain([&base]) {
        s.set_nonblocking(true).unwrap();
    }
    let mut buf = [0u8; MAX_PACKET + 1];
    while !tap.stop.load(Ordering::Relaxed) {
        let mut idle = true;
        for (i, s) in site.iter().enumerate() {
            while let Ok((n, _)) = s.recv_from(&mut buf) {
                idle = false;
                if i == 0 {
                    tap.to_robot0.lock().unwrap().push(buf[..n].to_vec());
                }
                let to = SocketAddr::from(([127, 0, 0, 1], fleet_port0 + i as u16));
                let _ = base.send_to(&buf[..n], to);
            }
        }
        while let Ok((n, from)) = base.recv_from(&mut buf) {
            idle = false;
            let i = usize::from(from.port().wrapping_sub(fleet_port0));
            let Some(s) = site.get(i) else { continue };
            let _ = s.send_to(&buf[..n], bridge);
            if i == 1 {
                let mut seen = tap.from_robot1.lock().unwrap();
                seen.push(buf[..n].to_vec());
                if tap.replay_to_bridge.load(Ordering::Relaxed) && seen.len() > 20 {
                    let old = seen[seen.len() - 21].clone();
                    drop(seen);
                    let _ = s.send_to(&old, bridge);
                    tap.replays_sent.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        if idle {
            std::thread::sleep(Duration::from_micros(300));
        }
    }
}

fn publish(out: &mut Outbox<WheelCommands>, robot0: (i16, i16)) {
    let _ = out.publish_in_place(|m| {
        m.valid_for_ms = 250;
        m.set_mode(CommandMode::Normal);
        for id in 0..N as u16 {
            let (left, right) = if id == 0 { robot0 } else { (0, 0) };
            m.push(WheelCommand {
                id,
                left,
                right,
                flags: 0,
            })?;
        }
        Ok(())
    });
}

fn forged(key: &LinkKey, dir: Direction, id: u16, session: u32, seq: u32, m: Message) -> Vec<u8> {
    let header = Header {
        robot_id: id,
        flags: 0,
        seq,
        timestamp_us: 1,
    };
    let mut buf = [0u8; MAX_PACKET];
    let n = encode_v2(&Packet::new(header, m), dir, session, key, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// `name: value` from the `rx=RxCounters { .. }` of robot `id` in the fleet's summary.txt.
fn fleet_counter(summary: &str, id: usize, name: &str) -> u64 {
    let line = summary
        .lines()
        .find(|l| l.starts_with(&format!("robot {id} addr=")))
        .unwrap_or_else(|| panic!("robot {id} not in summary.txt:\n{summary}"));
    let at = line
        .find(&format!(" {name}: "))
        .unwrap_or_else(|| panic!("{name} not in {line}"));
    line[at + name.len() + 3..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// The sum of `name=<n>` over the bridge's once-per-second summary lines (`name` whole: `old`
/// is not `too_old`).
fn bridge_counter(log: &str, name: &str) -> u64 {
    let key = format!("{name}=");
    log.lines()
        .filter(|l| l.contains("robots alive"))
        .filter_map(|l| {
            let at = l.match_indices(&key).find_map(|(at, _)| {
                let before = l[..at].chars().next_back();
                (!before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')).then_some(at)
            })?;
            l[at + key.len()..]
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse::<u64>()
                .ok()
        })
        .sum()
}

/// Robot 0's commanded wheel speed (truth.csv column `left` of robot 0), one per row.
fn robot0_left(truth: &str) -> Vec<i64> {
    let mut lines = truth.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "left0")
        .expect("truth.csv has left0");
    lines
        .filter_map(|l| l.split(',').nth(col)?.parse::<f64>().ok())
        .map(|v| v as i64)
        .collect()
}

/// The runs of equal values: [0, 0, 5, 5, 0] -> [0, 5, 0].
fn runs(v: &[i64]) -> Vec<i64> {
    let mut out: Vec<i64> = vec![];
    for &x in v {
        if out.last() != Some(&x) {
            out.push(x);
        }
    }
    out
}

#[test]
fn forged_replayed_and_pushed_ahead_packets_are_refused_and_counted() {
    let dir = std::env::temp_dir().join(format!("dcm-auth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = unique_prefix("auth");
    // Ports: bridge, relay's site sockets (N), relay's base socket, fleet robots (N).
    let bridge_port = free_udp_block(1, 1);
    let site_port = free_udp_block(N as u16, 2);
    let fleet_port = free_udp_block(N as u16, 3);
    let bridge: SocketAddr = ([127, 0, 0, 1], bridge_port).into();
    let site_socks: Vec<UdpSocket> = (0..N as u16)
        .map(|i| UdpSocket::bind(("127.0.0.1", site_port + i)).unwrap())
        .collect();
    let relay_base = UdpSocket::bind("127.0.0.1:0").unwrap();
    let relay_base_addr = relay_base.local_addr().unwrap();

    let mut site = format!(
        "name = \"auth\"\nscenario = \"{ROOT}/config/paper-5.toml\"\nworld = \"{ROOT}/data/dcm-rssi\"\nstate_dir = \"{}\"\nipc_prefix = \"{prefix}\"\n",
        dir.join("state").display()
    );
    for i in 0..N {
        site.push_str(&format!(
            "[[robots]]\nid = {i}\naddr = \"127.0.0.1:{}\"\n",
            site_port + i as u16
        ));
    }
    site.push_str(&format!("[bridge]\nlisten = \"{bridge}\"\n"));
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let key_dir = dir.join("state/keys");
    let ids: Vec<u16> = (0..N as u16).collect();
    dcm_keys::provision(&key_dir, &ids, false).unwrap();
    let key0 = dcm_keys::load_key(&dcm_keys::key_path(&key_dir, 0)).unwrap();
    let wrong = LinkKey::from_bytes(&[0x66; 32]);

    let tap = Arc::new(Tap::default());
    let relay_thread = {
        let tap = Arc::clone(&tap);
        std::thread::spawn(move || relay(site_socks, relay_base, fleet_port, bridge, &tap))
    };
    let log = |name: &str| {
        std::fs::File::options()
            .create(true)
            .append(true)
            .open(dir.join(format!("{name}.log")))
            .unwrap()
    };
    let bridge_args = vec!["--site".to_string(), site_path.display().to_string()];
    let mut bridge_proc =
        Proc::start(&bins(), "dcm-bridge", &bridge_args, log("dcm-bridge")).unwrap();
    let fleet_args: Vec<String> = vec![
        "--base".into(),
        relay_base_addr.to_string(),
        "--scenario".into(),
        format!("{ROOT}/config/paper-5.toml"),
        "--world".into(),
        format!("{ROOT}/data/dcm-rssi"),
        "--bind-ip".into(),
        "127.0.0.1".into(),
        "--base-port".into(),
        fleet_port.to_string(),
        "--record".into(),
        dir.join("fleet").display().to_string(),
        "--key-dir".into(),
        key_dir.display().to_string(),
    ];
    let mut fleet = Proc::start(&bins(), "dcm-fleet", &fleet_args, log("dcm-fleet")).unwrap();

    let node = DcmNode::new("auth-test", &prefix).unwrap();
    let mut out = node.outbox::<WheelCommands>().unwrap();
    let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
    let robot0: SocketAddr = ([127, 0, 0, 1], fleet_port).into();
    let session_of = |name: &str| -> u32 {
        std::fs::read_to_string(key_dir.join(name))
            .ok()
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or(0)
    };
    let mut forged_to_robot = 0u64;
    let mut pushed_to_robot = 0u64;
    let mut replayed_to_robot = 0u64;
    let mut forged_to_bridge = 0u64;

    // Phase by phase, publishing the commands every 20 ms as a controller would.
    let phase = |out: &mut Outbox<WheelCommands>,
                 secs: f64,
                 speed: (i16, i16),
                 each: &mut dyn FnMut(u64)| {
        let t0 = Instant::now();
        let mut k = 0u64;
        while t0.elapsed().as_secs_f64() < secs {
            publish(out, speed);
            let _ = out.update_connections();
            each(k);
            k += 1;
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    // Warm-up: both processes up, robots held (0 speed).
    phase(&mut out, 3.0, (0, 0), &mut |_| {});
    // A: robot 0 drives forward; the relay captures the genuine Commands.
    phase(&mut out, 1.5, (200, 200), &mut |_| {});
    // The genuine "drive forward" Commands the bridge sent robot 0.
    let captured: Vec<Vec<u8>> = tap
        .to_robot0
        .lock()
        .unwrap()
        .iter()
        .filter(|b| {
            matches!(
                dcm_wire::decode_v2(b, &key0),
                Ok((
                    Packet {
                        message: Message::Command(Command { left: 200, .. }),
                        ..
                    },
                    _,
                    _
                ))
            )
        })
        .cloned()
        .collect();
    assert!(captured.len() > 50, "captured {}", captured.len());
    let bridge_session = session_of("bridge.session");
    assert!(bridge_session > 0);
    // B: robot 0 held still while it is attacked.
    tap.replay_to_bridge.store(true, Ordering::Relaxed);
    phase(&mut out, 3.0, (0, 0), &mut |k| {
        for j in 0..4u32 {
            let seq = (k as u32) * 4 + j;
            let drive = Message::Command(Command {
                left: FORGED_SPEED,
                right: FORGED_SPEED,
                validity_ms: 250,
                stop: false,
            });
            // Wrong key, the bridge's own session, plausible sequence numbers.
            let f = forged(
                &wrong,
                Direction::ToRobot,
                0,
                bridge_session,
                5000 + seq,
                drive.clone(),
            );
            attacker.send_to(&f, robot0).unwrap();
            forged_to_robot += 1;
            // Sequence pushed ahead by 2^30 (and a session ahead), bad tag.
            let p = forged(
                &wrong,
                Direction::ToRobot,
                0,
                bridge_session,
                (1 << 30) + seq,
                drive.clone(),
            );
            attacker.send_to(&p, robot0).unwrap();
            let p = forged(
                &wrong,
                Direction::ToRobot,
                0,
                bridge_session + 1,
                seq,
                drive,
            );
            attacker.send_to(&p, robot0).unwrap();
            pushed_to_robot += 2;
            // Replays of the captured genuine "drive forward" packets.
            let r = &captured[(seq as usize) % captured.len()];
            attacker.send_to(r, robot0).unwrap();
            replayed_to_robot += 1;
            // Forged Telemetry claiming robot 1, to the bridge.
            let t = Message::Telemetry(Telemetry {
                x_m: 99.0,
                ..Telemetry::default()
            });
            let f = forged(&wrong, Direction::ToBase, 1, u32::MAX, seq, t);
            attacker.send_to(&f, bridge).unwrap();
            forged_to_bridge += 1;
        }
    });
    tap.replay_to_bridge.store(false, Ordering::Relaxed);
    // C: the genuine bridge still drives robot 0 (the windows did not move): backward.
    phase(&mut out, 1.5, (-150, -150), &mut |_| {});
    phase(&mut out, 0.5, (0, 0), &mut |_| {});
    // D: the base "reboots": a new bridge process, a higher session; robot 0 follows it.
    assert_eq!(bridge_proc.terminate(Duration::from_secs(10)).ok(), Some(0));
    let first_session = bridge_session;
    bridge_proc = Proc::start(&bins(), "dcm-bridge", &bridge_args, log("dcm-bridge")).unwrap();
    phase(&mut out, 2.0, (0, 0), &mut |_| {});
    assert!(session_of("bridge.session") > first_session);
    phase(&mut out, 1.5, (120, 120), &mut |_| {});
    phase(&mut out, 0.5, (0, 0), &mut |_| {});
    // A key file anyone can read is refused: a bridge started on it exits with an error.
    let loose = key_dir.join("robot-2.key");
    let mode = <std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(0o644);
    std::fs::set_permissions(&loose, mode).unwrap();

    assert_eq!(bridge_proc.terminate(Duration::from_secs(10)).ok(), Some(0));
    assert_eq!(fleet.terminate(Duration::from_secs(10)).ok(), Some(0));
    tap.stop.store(true, Ordering::Relaxed);
    relay_thread.join().unwrap();
    let refused = Cmd::new(bins().join("dcm-bridge"))
        .args(&bridge_args)
        .output()
        .unwrap();
    assert!(!refused.status.success(), "a bridge started on a 0644 key");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("0644") && err.contains("robot-2.key"), "{err}");

    let summary = std::fs::read_to_string(dir.join("fleet/summary.txt")).unwrap();
    let bridge_log = std::fs::read_to_string(dir.join("dcm-bridge.log")).unwrap();
    let truth = std::fs::read_to_string(dir.join("fleet/truth.csv")).unwrap();
    eprintln!(
        "sent to robot 0: forged {forged_to_robot}, pushed ahead {pushed_to_robot}, replayed \
         {replayed_to_robot}; to the bridge: forged {forged_to_bridge}, replayed {}; robot 0 \
         counted bad_tag {} old {} duplicate {} new_sessions {}; bridge counted bad_tag {} old {} \
         duplicate {}",
        tap.replays_sent.load(Ordering::Relaxed),
        fleet_counter(&summary, 0, "bad_tag"),
        fleet_counter(&summary, 0, "old"),
        fleet_counter(&summary, 0, "duplicate"),
        fleet_counter(&summary, 0, "new_sessions"),
        bridge_counter(&bridge_log, "bad_tag"),
        bridge_counter(&bridge_log, "old"),
        bridge_counter(&bridge_log, "duplicate"),
    );
    // Every forged packet was refused on its tag and counted, by the robot and by the bridge.
    let bad_tag = fleet_counter(&summary, 0, "bad_tag");
    assert_eq!(bad_tag, forged_to_robot + pushed_to_robot, "{summary}");
    assert!(
        bridge_counter(&bridge_log, "bad_tag") >= forged_to_bridge * 9 / 10,
        "bridge bad_tag {} of {forged_to_bridge}",
        bridge_counter(&bridge_log, "bad_tag")
    );
    // Every replay was refused as old (the robot) or old/duplicate (the bridge) and counted.
    let old = fleet_counter(&summary, 0, "old") + fleet_counter(&summary, 0, "duplicate");
    assert!(
        old >= replayed_to_robot,
        "old {old} < replays {replayed_to_robot}: {summary}"
    );
    let replays = tap.replays_sent.load(Ordering::Relaxed);
    assert!(replays > 10);
    let bridge_old = bridge_counter(&bridge_log, "old") + bridge_counter(&bridge_log, "duplicate");
    assert!(
        bridge_old >= replays * 9 / 10,
        "bridge old {bridge_old} of {replays} replays"
    );
    // The robot took the bridge's reboot (a new session) and never anything else's.
    assert!(fleet_counter(&summary, 0, "new_sessions") >= 1, "{summary}");
    // Robot 0 ran exactly as the genuine commands said: held, forward, held through the whole
    // attack, backward, held, (bridge restart) forward, held; never at the attacker's speed.
    let left = robot0_left(&truth);
    assert!(left.len() > 1000, "truth rows {}", left.len());
    assert!(
        !left.contains(&i64::from(FORGED_SPEED)),
        "a forged command moved robot 0"
    );
    let r: Vec<i64> = runs(&left).into_iter().collect();
    assert_eq!(
        r,
        vec![0, 200, 0, -150, 0, 120, 0],
        "robot 0's wheel-speed runs"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
