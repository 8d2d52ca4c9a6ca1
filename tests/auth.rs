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
//!
//! The second test attacks from another local user: where the test runs as root and `nobody`
//! and `setpriv` exist (else it prints why it is skipped), a copy of this binary runs
//! `forger_helper` as `nobody`. It sends wrong-key Commands to robot 0 (plausible, pushed
//! ahead by 2^30, and next-session sequence numbers) and wrong-key Telemetry to the bridge; it
//! also tries to read robot 0's key, to open the stack's iceoryx2 services and to open their
//! shared-memory files under `/dev/shm` directly. The same program run as root first is the
//! control: it reaches all three, so the refusals are the account's, not the program's.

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

const N: usize = 5;
/// The attacker's speed: if a robot ever runs at it, a forged command got through.
const FORGED_SPEED: i16 = 1000;

/// Builds the binaries with this test's profile and returns their folder.
fn bins() -> PathBuf {
    common::built_bins(&["dcm-bridge", "dcm-fleet"])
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
                state_seq: 0,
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
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("dcm-auth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = unique_prefix("auth");
    // Ports: bridge, relay's site sockets (N), relay's base socket, fleet robots (N).
    let bridge_port = common::free_udp_block(1, 1);
    let site_port = common::free_udp_block(N as u16, 2);
    let fleet_port = common::free_udp_block(N as u16, 3);
    let bridge: SocketAddr = ([127, 0, 0, 1], bridge_port).into();
    let site_socks: Vec<UdpSocket> = (0..N as u16)
        .map(|i| UdpSocket::bind(("127.0.0.1", site_port + i)).unwrap())
        .collect();
    let relay_base = UdpSocket::bind("127.0.0.1:0").unwrap();
    let relay_base_addr = relay_base.local_addr().unwrap();

    let site = common::loopback_site("auth", &dir, &prefix, site_port, N, bridge);
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let key_dir = common::provision_keys(&dir, N);
    let key0 = dcm_keys::load_key(&dcm_keys::key_path(&key_dir, 0)).unwrap();
    let wrong = LinkKey::from_bytes(&[0x66; 32]);

    let tap = Arc::new(Tap::default());
    let relay_thread = {
        let tap = Arc::clone(&tap);
        std::thread::spawn(move || relay(site_socks, relay_base, fleet_port, bridge, &tap))
    };
    let log = |name: &str| common::log_file(&dir, name);
    let bridge_args = vec!["--site".to_string(), site_path.display().to_string()];
    let mut bridge_proc =
        Proc::start(&bins(), "dcm-bridge", &bridge_args, log("dcm-bridge")).unwrap();
    let fleet_args: Vec<String> =
        common::fleet_args(&relay_base_addr.to_string(), fleet_port, &dir, &key_dir);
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
                state_echo: None,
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

/// Runs the next test one at a time with the other (each stack uses both cores).
static SERIAL: Mutex<()> = Mutex::new(());

/// Why the attack from another local user cannot be run here, if it cannot.
fn other_user_unavailable() -> Option<String> {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("the test does not run as root (it needs to switch to `nobody`)".into());
    }
    let ok = |prog: &str, args: &[&str]| {
        Cmd::new(prog)
            .args(args)
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !ok("getent", &["passwd", "nobody"]) {
        return Some("no user `nobody`".into());
    }
    if !ok("setpriv", &["--version"]) {
        return Some("no `setpriv` (util-linux)".into());
    }
    None
}

/// The forger: this test binary run again as `nobody` (`DCM_FORGER_*` set by
/// `another_local_user_can_neither_drive_the_robots_nor_open_the_services`). Without them it
/// does nothing. It prints what it did as `FORGER key=value` lines.
#[test]
#[ignore = "a helper: run as another user by the test below"]
fn forger_helper() {
    let Ok(robot0) = std::env::var("DCM_FORGER_ROBOT") else {
        return;
    };
    let env = |k: &str| std::env::var(k).unwrap();
    let robot0: SocketAddr = robot0.parse().unwrap();
    let bridge: SocketAddr = env("DCM_FORGER_BRIDGE").parse().unwrap();
    let session: u32 = env("DCM_FORGER_SESSION").parse().unwrap();
    let secs: f64 = env("DCM_FORGER_SECS").parse().unwrap();
    let prefix = env("DCM_FORGER_PREFIX");
    let key_file = PathBuf::from(env("DCM_FORGER_KEY"));
    // SAFETY: getuid(2) / getgid(2) have no preconditions.
    let (uid, gid) = unsafe { (libc::getuid(), libc::getgid()) };
    println!("FORGER uid={uid} gid={gid}");
    // The genuine key is out of reach: the key folder is 0700 and the file 0600, root's.
    match std::fs::read(&key_file) {
        Ok(_) => println!("FORGER key_read=ok"),
        Err(e) => println!("FORGER key_read=refused ({e})"),
    }
    // The iceoryx2 services of the stack: publish commands, or at least subscribe.
    match DcmNode::new("forger", &prefix) {
        Err(e) => println!("FORGER ipc=refused step=node ({e})"),
        Ok(node) => match node.outbox::<WheelCommands>() {
            Err(e) => println!("FORGER ipc=refused step=commands_outbox ({e})"),
            Ok(mut out) => {
                let mut n = 0u64;
                let t0 = Instant::now();
                while t0.elapsed() < Duration::from_secs(1) {
                    publish(&mut out, (FORGED_SPEED, FORGED_SPEED));
                    n += 1;
                    std::thread::sleep(Duration::from_millis(20));
                }
                println!("FORGER ipc=published n={n}");
            }
        },
    }
    // The shared memory under the services, directly (the global management segment, 0666 and
    // holding no data, aside).
    let (mut opened, mut denied, mut gone) = (0u64, 0u64, 0u64);
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with("iox2_") || name.ends_with("global_mgmt") {
            continue;
        }
        match std::fs::OpenOptions::new().read(true).open(e.path()) {
            Ok(_) => opened += 1,
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => denied += 1,
            Err(_) => gone += 1,
        }
    }
    println!("FORGER shm_opened={opened} shm_denied={denied} shm_gone={gone}");
    // The robot link: wrong key; plausible, pushed-ahead (2^30) and next-session sequence
    // numbers; Commands to robot 0 and Telemetry claiming robot 1 to the bridge.
    let wrong = LinkKey::from_bytes(&[0x5a; 32]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (mut to_robot, mut to_bridge) = (0u64, 0u64);
    let t0 = Instant::now();
    let mut k = 0u32;
    while t0.elapsed().as_secs_f64() < secs {
        let drive = Message::Command(Command {
            left: FORGED_SPEED,
            right: FORGED_SPEED,
            validity_ms: 250,
            stop: false,
            state_echo: None,
        });
        for (s, seq) in [
            (session, 7000 + k),
            (session, (1 << 30) + k),
            (session + 1, k),
        ] {
            let f = forged(&wrong, Direction::ToRobot, 0, s, seq, drive.clone());
            if sock.send_to(&f, robot0).is_ok() {
                to_robot += 1;
            }
        }
        let t = Message::Telemetry(Telemetry {
            x_m: 3.0,
            y_m: 40.0,
            ..Telemetry::default()
        });
        let f = forged(&wrong, Direction::ToBase, 1, u32::MAX, k, t);
        if sock.send_to(&f, bridge).is_ok() {
            to_bridge += 1;
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    println!("FORGER sent_to_robot={to_robot} sent_to_bridge={to_bridge}");
}

/// The forger's report lines, joined.
fn forger_lines(out: &str) -> String {
    out.lines()
        .filter_map(|l| l.find("FORGER ").map(|at| &l[at + 7..]))
        .collect::<Vec<_>>()
        .join("; ")
}

/// `FORGER ... key=<n> ...` from the forger's output.
fn forger_value<'a>(out: &'a str, key: &str) -> &'a str {
    // libtest may print `test forger_helper ... ` on the first line.
    out.lines()
        .filter_map(|l| l.find("FORGER ").map(|at| &l[at..]))
        .flat_map(|l| l.split_whitespace())
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .unwrap_or_else(|| panic!("{key} not in the forger's output:\n{out}"))
}

#[test]
fn another_local_user_can_neither_drive_the_robots_nor_open_the_services() {
    if let Some(why) = other_user_unavailable() {
        eprintln!("SKIPPED: {why}");
        return;
    }
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t_start = Instant::now();
    let dir = std::env::temp_dir().join(format!("dcm-other-user-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mode = |m: u32| <std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(m);
    // The forger must be able to run its copy of this binary from here (nothing else).
    std::fs::set_permissions(&dir, mode(0o755)).unwrap();
    let forger_exe = dir.join("forger");
    std::fs::copy(std::env::current_exe().unwrap(), &forger_exe).unwrap();
    std::fs::set_permissions(&forger_exe, mode(0o755)).unwrap();
    let prefix = unique_prefix("other");
    let bridge_port = common::free_udp_block(1, 4);
    let fleet_port = common::free_udp_block(N as u16, 5);
    let bridge: SocketAddr = ([127, 0, 0, 1], bridge_port).into();
    let site = common::loopback_site("other-user", &dir, &prefix, fleet_port, N, bridge);
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let key_dir = common::provision_keys(&dir, N);
    let log = |name: &str| common::log_file(&dir, name);
    let bridge_args = vec!["--site".to_string(), site_path.display().to_string()];
    let fleet_args: Vec<String> =
        common::fleet_args(&bridge.to_string(), fleet_port, &dir, &key_dir);
    let mut procs = common::Reap(vec![
        Proc::start(&bins(), "dcm-bridge", &bridge_args, log("dcm-bridge")).unwrap(),
        Proc::start(&bins(), "dcm-fleet", &fleet_args, log("dcm-fleet")).unwrap(),
    ]);
    let node = DcmNode::new("other-user-test", &prefix).unwrap();
    let mut out = node.outbox::<WheelCommands>().unwrap();
    let phase = |out: &mut Outbox<WheelCommands>, secs: f64, speed: (i16, i16)| {
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < secs {
            publish(out, speed);
            let _ = out.update_connections();
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    // Warm-up, robots held.
    phase(&mut out, 3.0, (0, 0));
    let session: u32 = std::fs::read_to_string(key_dir.join("bridge.session"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // The attack, from another account, while the genuine controller holds robot 0 still.
    let attack_secs = 3.0;
    // The forger's program, run as `user` ("root": the control, no packets) while the genuine
    // controller holds robot 0 still; its output.
    let run_forger = |out: &mut Outbox<WheelCommands>, as_nobody: bool| -> String {
        let mut cmd = if as_nobody {
            let mut c = Cmd::new("setpriv");
            c.args(["--reuid=nobody", "--regid=nogroup", "--clear-groups", "--"])
                .arg(&forger_exe);
            c
        } else {
            Cmd::new(&forger_exe)
        };
        let secs = if as_nobody { attack_secs } else { 0.0 };
        let mut forger = cmd
            .args([
                "--exact",
                "forger_helper",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("DCM_FORGER_ROBOT", format!("127.0.0.1:{fleet_port}"))
            .env("DCM_FORGER_BRIDGE", bridge.to_string())
            .env("DCM_FORGER_SESSION", session.to_string())
            .env("DCM_FORGER_SECS", secs.to_string())
            .env("DCM_FORGER_PREFIX", &prefix)
            .env("DCM_FORGER_KEY", dcm_keys::key_path(&key_dir, 0))
            .current_dir(&dir)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while forger.try_wait().unwrap().is_none() {
            assert!(t0.elapsed() < Duration::from_secs(60), "forger hangs");
            publish(out, (0, 0));
            let _ = out.update_connections();
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = forger.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "forger failed:\n{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        stdout
    };
    // The control: the same program as root (the services' user) reaches the key and the
    // services (its commands outbox is then refused only because this test holds the one
    // publisher slot), so the refusals below are the account's, not the program's.
    let control = run_forger(&mut out, false);
    let fout = run_forger(&mut out, true);
    // Afterwards the genuine commands still drive robot 0 (nothing moved its window).
    phase(&mut out, 1.5, (200, 200));
    phase(&mut out, 0.5, (0, 0));
    for p in procs.0.iter_mut() {
        assert_eq!(
            p.terminate(Duration::from_secs(10)).ok(),
            Some(0),
            "{}",
            p.name
        );
    }
    drop(procs);

    let summary = std::fs::read_to_string(dir.join("fleet/summary.txt")).unwrap();
    let bridge_log = std::fs::read_to_string(dir.join("dcm-bridge.log")).unwrap();
    let truth = std::fs::read_to_string(dir.join("fleet/truth.csv")).unwrap();
    let totals = bridge_log
        .lines()
        .find(|l| l.contains("totals: telemetry"))
        .unwrap_or_else(|| panic!("no totals line:\n{bridge_log}"));
    let num = |k: &str| forger_value(&fout, k).parse::<u64>().unwrap();
    let (to_robot, to_bridge) = (num("sent_to_robot"), num("sent_to_bridge"));
    eprintln!(
        "control (as root): {}\nforger (as nobody): {}\nrobot 0 counted bad_tag {} old {} new_sessions {}; bridge: \
         {totals}\ntest {:.1} s",
        forger_lines(&control),
        forger_lines(&fout),
        fleet_counter(&summary, 0, "bad_tag"),
        fleet_counter(&summary, 0, "old"),
        fleet_counter(&summary, 0, "new_sessions"),
        t_start.elapsed().as_secs_f64()
    );
    assert_eq!(forger_value(&control, "uid"), "0", "{control}");
    assert_eq!(forger_value(&control, "key_read"), "ok", "{control}");
    assert_eq!(
        forger_value(&control, "step"),
        "commands_outbox",
        "{control}"
    );
    assert!(
        forger_value(&control, "shm_opened").parse::<u64>().unwrap() > 0,
        "{control}"
    );
    assert_eq!(forger_value(&control, "sent_to_robot"), "0", "{control}");
    // It really ran as another user, and could reach neither the key nor the services.
    assert_eq!(forger_value(&fout, "uid"), "65534", "{fout}");
    assert_eq!(forger_value(&fout, "key_read"), "refused", "{fout}");
    assert_eq!(forger_value(&fout, "ipc"), "refused", "{fout}");
    assert_eq!(num("shm_opened"), 0, "{fout}");
    assert!(
        num("shm_denied") > 0,
        "the stack's shared memory was not found: {fout}"
    );
    // Every forged packet was refused on its tag and counted, by the robot and by the bridge.
    assert!(to_robot > 300 && to_bridge > 100, "{fout}");
    assert_eq!(fleet_counter(&summary, 0, "bad_tag"), to_robot, "{summary}");
    assert_eq!(fleet_counter(&summary, 0, "new_sessions"), 0, "{summary}");
    assert!(
        totals.contains(&format!("bad_tag={to_bridge}")),
        "bridge bad_tag != {to_bridge}: {totals}"
    );
    assert!(totals.contains("implausible poses 0 (none)"), "{totals}");
    // Robot 0 moved only as the genuine commands said: held through the attack, then forward.
    let left = robot0_left(&truth);
    assert!(
        !left.contains(&i64::from(FORGED_SPEED)),
        "a forged command moved robot 0"
    );
    assert_eq!(runs(&left), vec![0, 200, 0], "robot 0's wheel-speed runs");
    let _ = std::fs::remove_dir_all(&dir);
}
