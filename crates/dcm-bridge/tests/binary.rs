//! The `dcm-bridge` binary as a process: `--check-config`, systemd notifications, commands
//! from another process, and SIGTERM -> Stop to every robot, exit 0.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{CommandMode, WheelCommands, monotonic_ns};
use dcm_wire::{Message, StopReason};

const BIN: &str = env!("CARGO_BIN_EXE_dcm-bridge");

fn free_udp_port() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("free port")
}

#[test]
fn check_config_accepts_the_shipped_site() {
    let out = Command::new(BIN)
        .arg("--site")
        .arg(repo().join("config/site.toml"))
        .arg("--check-config")
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{out:?}");
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.starts_with("dcm-bridge: config OK: site \"sim-lab\": 5 robots"),
        "{stdout}"
    );
}

#[test]
fn check_config_errors_name_the_key() {
    let dir = temp_dir("check");
    let robots: Vec<SocketAddr> = (0..N as u16)
        .map(|i| SocketAddr::from(([127, 0, 0, 1], 47801 + i)))
        .collect();
    let listen: SocketAddr = "127.0.0.1:47800".parse().expect("addr");
    let good = site_text(&dir, "p", listen, &robots, "", 250);
    let cases = [
        (
            good.replace("rate_hz = 50.0", "rate_hz = 0.0"),
            "bridge.rate_hz",
        ),
        (
            good.replace("command_validity_ms = 250", "command_validity_ms = 10"),
            "bridge.command_validity_ms",
        ),
        (
            good.replace("stale_after_ms = 300", "stale_after_ms = 300\ncolour = 1"),
            "colour",
        ),
        (
            good.replace("command_timeout_ms = 250", "command_timeout_ms = 0"),
            "bridge.command_timeout_ms",
        ),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad-{i}.toml"));
        std::fs::write(&path, text).expect("write");
        let out = Command::new(BIN)
            .arg("--site")
            .arg(&path)
            .arg("--check-config")
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "case {key}: accepted");
        assert!(stderr.contains(key), "case {key}: {stderr}");
    }
    let missing = Command::new(BIN)
        .args(["--site", "/nonexistent/site.toml", "--check-config"])
        .output()
        .expect("run");
    assert!(!missing.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_stops_every_robot_and_exits_zero() {
    let dir = temp_dir("bin");
    let prefix = unique_prefix("bin");
    let mut robots: Vec<FakeRobot> = (0..N as u16).map(FakeRobot::bind).collect();
    let addrs: Vec<SocketAddr> = robots.iter().map(FakeRobot::addr).collect();
    let listen = free_udp_port();
    let site = dir.join("site.toml");
    std::fs::write(&site, site_text(&dir, &prefix, listen, &addrs, "", 250)).expect("site");
    let notify_path = dir.join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).expect("notify socket");
    notify
        .set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    // Read the notify socket all the time, as systemd does: dcm-daemon's SdNotify sends on a
    // blocking socket, so an unread queue would stall the bridge loop (reported upstream).
    let notes = Arc::new(Mutex::new(Vec::<String>::new()));
    let done = Arc::new(AtomicBool::new(false));
    let reader = {
        let notes = Arc::clone(&notes);
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let mut b = [0u8; 256];
            while !done.load(Ordering::Relaxed) {
                if let Ok(n) = notify.recv(&mut b)
                    && let Ok(mut v) = notes.lock()
                {
                    v.push(String::from_utf8_lossy(&b[..n]).into_owned());
                }
            }
        })
    };
    let has_note = |what: &str| {
        notes
            .lock()
            .map(|v| v.iter().any(|n| n == what))
            .unwrap_or(false)
    };
    let log = std::fs::File::create(dir.join("stderr.log")).expect("log");
    let mut child = Command::new(BIN)
        .arg("--site")
        .arg(&site)
        // The fake robots speak v1; the root's tests/auth.rs runs the bridge with keys.
        .arg("--insecure")
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "200000")
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn");
    let stderr = || std::fs::read_to_string(dir.join("stderr.log")).unwrap_or_default();

    // Up: READY=1, and the robots are held (no controller yet).
    let t0 = Instant::now();
    while !has_note("READY=1") {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no READY=1: {}",
            stderr()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // Telemetry from every robot until the once-per-second summary counts them all.
    let up = Instant::now();
    while up.elapsed() < Duration::from_millis(300) || !stderr().contains("robots alive 5/5") {
        assert!(
            up.elapsed() < Duration::from_secs(5),
            "no summary: {}",
            stderr()
        );
        for r in &mut robots {
            r.drain();
            r.telemetry(listen, dcm_wire::Telemetry::default());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for r in &robots {
        assert!(
            !r.stops().is_empty(),
            "robot {}: not held: {}",
            r.id,
            stderr()
        );
        assert!(r.commands().is_empty());
    }

    // Commands from this process reach the robots through the bridge process.
    let node = DcmNode::new("bridge-bin-test", &prefix).expect("node");
    let mut out = node.outbox::<WheelCommands>().expect("outbox");
    let start = monotonic_ns();
    while monotonic_ns() < start + 300 * MS {
        publish(&mut out, CommandMode::Normal, &team_commands()).expect("publish");
        for r in &mut robots {
            r.drain();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for (i, r) in robots.iter().enumerate() {
        let c = r.commands();
        assert!(
            c.len() >= 5,
            "robot {i}: {} commands: {}",
            c.len(),
            stderr()
        );
        assert!(
            c.iter()
                .all(|c| (c.1, c.2) == (100 + i as i16, -50 - i as i16))
        );
    }

    // SIGTERM: Stop x3 to every robot, exit 0.
    let before = monotonic_ns();
    // SAFETY: kill(2) with the child's pid and a valid signal number.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let t_kill = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if t_kill.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("bridge did not exit on SIGTERM: {}", stderr());
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(status.success(), "exit {status:?}: {}", stderr());
    std::thread::sleep(Duration::from_millis(20));
    for r in &mut robots {
        r.drain();
        let shutdown_stops = r
            .log
            .iter()
            .filter(|x| {
                x.at >= before
                    && matches!(x.packet.message, Message::Stop(s) if s.reason == StopReason::Shutdown)
            })
            .count();
        assert_eq!(shutdown_stops, 3, "robot {}: {}", r.id, stderr());
    }
    std::thread::sleep(Duration::from_millis(30));
    done.store(true, Ordering::Relaxed);
    reader.join().expect("reader");
    assert!(has_note("WATCHDOG=1"), "{notes:?}");
    assert!(has_note("STOPPING=1"), "{notes:?}");
    assert!(stderr().contains("bridge stopped"), "{}", stderr());
    let _ = std::fs::remove_dir_all(&dir);
}
