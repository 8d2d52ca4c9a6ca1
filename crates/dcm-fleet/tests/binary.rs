//! The `dcm-fleet` binary as a process: ports on stdout and in the ports file, telemetry from
//! every robot's socket, a summary line and exit 0 after `--duration-s` or on SIGTERM.

mod common;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{FakeBase, TruthCsv, default_scenario, team5_path, temp_dir};
use dcm_fleet::net::parse_ports;
use dcm_wire::{Message, NodeState};

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        // Only if the test failed before the process exited.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(base: SocketAddr, dir: &std::path::Path, extra: &[&str]) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_dcm-fleet"))
        .args([
            "--base",
            &base.to_string(),
            "--base-port",
            "0",
            "--insecure",
        ])
        .args(["--record", dir.to_str().expect("utf-8 path")])
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn dcm-fleet");
    Guard(child)
}

fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let end = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        assert!(
            Instant::now() < end,
            "dcm-fleet did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn runs_for_its_duration_and_reports() {
    let base = FakeBase::new();
    let dir = temp_dir("bin-duration");
    let scenario = team5_path();
    let scenario = scenario.to_str().expect("utf-8 path");
    let mut g = spawn(
        base.addr(),
        &dir,
        &["--duration-s", "1.5", "--seed", "3", "--scenario", scenario],
    );
    let mut stdout = g.0.stdout.take().expect("stdout");
    // Listen while it runs (world loading first takes a few seconds in a debug build).
    let mut rx = vec![];
    let mut bad = 0;
    let end = Instant::now() + Duration::from_secs(60);
    while g.0.try_wait().expect("try_wait").is_none() && Instant::now() < end {
        base.poll_into(&mut rx, &mut bad);
    }
    let status = wait_exit(&mut g.0, Duration::from_secs(5));
    assert!(status.success(), "{status:?}");
    let mut out = String::new();
    stdout.read_to_string(&mut out).expect("read stdout");
    let lines: Vec<&str> = out.lines().collect();
    let announced: Vec<(u16, SocketAddr)> = lines
        .iter()
        .filter_map(|l| l.strip_prefix("robot "))
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    assert_eq!(announced.len(), 5, "{out}");
    let ports = std::fs::read_to_string(dir.join("ports.txt")).expect("ports.txt");
    assert_eq!(parse_ports(&ports), announced);
    let summary = lines.last().expect("summary line");
    assert!(
        summary.starts_with("dcm-fleet summary: t=1.500s ticks=151"),
        "{summary}"
    );
    let file = std::fs::read_to_string(dir.join("summary.txt")).expect("summary.txt");
    assert_eq!(file.lines().next(), Some(*summary));
    // Every robot reported from its announced socket.
    assert_eq!(bad, 0);
    let from: BTreeSet<(u16, SocketAddr)> = rx
        .iter()
        .map(|r| (r.packet.header.robot_id, r.from))
        .collect();
    assert_eq!(from, announced.iter().copied().collect());
    let csv = TruthCsv::read(&dir.join("truth.csv"));
    assert_eq!(csv.rows.len(), 151);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_stops_the_robots_and_exits_cleanly() {
    let mut base = FakeBase::new();
    let dir = temp_dir("bin-sigterm");
    // The default scenario (config/paper-5.toml).
    let n = default_scenario().robots.len();
    let mut g = spawn(base.addr(), &dir, &[]);
    let stdout = g.0.stdout.take().expect("stdout");
    let mut reader = BufReader::new(stdout);
    let mut addrs = vec![];
    while addrs.len() < n {
        let mut line = String::new();
        assert!(
            reader.read_line(&mut line).expect("read") > 0,
            "stdout closed early"
        );
        if let Some(rest) = line.trim().strip_prefix("robot ") {
            let addr: SocketAddr = rest
                .split_whitespace()
                .nth(1)
                .expect("addr")
                .parse()
                .expect("addr");
            addrs.push(addr);
        }
    }
    // Drive robot 0, then terminate while it is moving.
    let mut rx = vec![];
    let mut bad = 0;
    for _ in 0..20 {
        base.command(0, addrs[0], 400, 400);
        let next = Instant::now() + Duration::from_millis(25);
        while Instant::now() < next {
            base.poll_into(&mut rx, &mut bad);
        }
    }
    let pid = i32::try_from(g.0.id()).expect("pid");
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let status = wait_exit(&mut g.0, Duration::from_secs(5));
    assert!(status.success(), "{status:?}");
    let (late, _) = base.collect(Duration::from_millis(100));
    rx.extend(late);
    let moving = rx.iter().any(|r| {
        r.packet.header.robot_id == 0
            && matches!(&r.packet.message, Message::Telemetry(t) if t.left_speed == 400)
    });
    assert!(moving, "robot 0 drove before the signal");
    for id in 0..n as u16 {
        let bye = rx.iter().any(|r| {
            r.packet.header.robot_id == id
                && matches!(r.packet.message, Message::Heartbeat(h) if h.state == NodeState::ShuttingDown)
        });
        assert!(bye, "robot {id} said ShuttingDown");
    }
    let mut rest = String::new();
    reader.read_to_string(&mut rest).expect("read");
    assert!(
        rest.lines().any(|l| l.starts_with("dcm-fleet summary:")),
        "{rest}"
    );
    assert!(dir.join("summary.txt").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
