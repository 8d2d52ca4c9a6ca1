//! The robot loop (`dcm_robot::run`) on a thread with a SimBackend, driven over loopback UDP.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use dcm_robot::{NodeStats, RunConfig, SharedBackend, SimBackend, SimConfig, run};
use dcm_wire::{Command, Header, MAX_PACKET, Message, Packet, Telemetry, decode, encode};

const ID: u16 = 4;
const TIMEOUT: Duration = Duration::from_millis(250);
const LOOP: Duration = Duration::from_millis(10);
/// Scheduling allowance for this test process on a loaded 2-core CI machine (the robot wakes
/// at the watchdog deadline itself; this covers the observer's polling and thread wake-ups).
const SLACK: Duration = Duration::from_millis(30);

type Sim = SharedBackend<SimBackend>;

struct Robot {
    addr: SocketAddr,
    sim: Sim,
    shutdown: Arc<AtomicBool>,
    handle: JoinHandle<Result<(Sim, NodeStats), dcm_robot::RunError>>,
}

impl Robot {
    fn start(base: SocketAddr) -> Robot {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind robot");
        let addr = socket.local_addr().expect("robot addr");
        let sim = SharedBackend::new(SimBackend::new(SimConfig::default()));
        let shutdown = Arc::new(AtomicBool::new(false));
        let mut cfg = RunConfig::new(ID, base);
        cfg.node.timeout = TIMEOUT;
        cfg.loop_period = LOOP;
        let (backend, flag) = (sim.clone(), Arc::clone(&shutdown));
        let handle = thread::spawn(move || run(&cfg, &socket, backend, &flag));
        Robot {
            addr,
            sim,
            shutdown,
            handle,
        }
    }

    fn wheels(&self) -> (i16, i16) {
        self.sim.with(|s| s.wheel_speeds()).expect("lock")
    }

    fn x(&self) -> f64 {
        self.sim.with(|s| s.pose().x).expect("lock")
    }

    fn finish(self) -> NodeStats {
        self.shutdown.store(true, Ordering::Relaxed);
        let (_, stats) = self
            .handle
            .join()
            .expect("robot thread")
            .expect("robot loop");
        stats
    }
}

fn command(seq: u32, left: i16, right: i16) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET];
    let header = Header {
        robot_id: ID,
        flags: 0,
        seq,
        timestamp_us: u64::from(seq),
    };
    let msg = Message::Command(Command {
        left,
        right,
        validity_ms: 0,
        stop: false,
        state_echo: None,
    });
    let n = encode(&Packet::new(header, msg), &mut buf).expect("encode");
    buf[..n].to_vec()
}

fn base_socket() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind base");
    s.set_read_timeout(Some(Duration::from_millis(5)))
        .expect("timeout");
    s
}

/// Every Telemetry received so far on the base socket.
fn drain_telemetry(base: &UdpSocket) -> Vec<Telemetry> {
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_PACKET + 1];
    while let Ok(n) = base.recv(&mut buf) {
        if let Ok(Packet {
            header,
            message: Message::Telemetry(t),
        }) = decode(&buf[..n])
        {
            assert_eq!(header.robot_id, ID);
            out.push(t);
        }
    }
    out
}

#[test]
fn commands_move_the_robot_and_silence_stops_it_within_timeout_plus_one_period() {
    let base = base_socket();
    let robot = Robot::start(base.local_addr().expect("addr"));
    let mut seq = 0u32;
    let mut last_send = (Instant::now(), Instant::now());
    let drive_until = Instant::now() + Duration::from_millis(400);
    while Instant::now() < drive_until {
        seq += 1;
        let before = Instant::now();
        base.send_to(&command(seq, 500, 500), robot.addr)
            .expect("send");
        last_send = (before, Instant::now());
        thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(
        robot.wheels(),
        (500, 500),
        "the sim wheels follow the command"
    );
    assert!(robot.x() > 0.05, "the robot moved: x = {}", robot.x());
    let moving = drain_telemetry(&base);
    assert!(moving.len() >= 5, "telemetry arrives at 20 Hz");
    assert!(moving.iter().any(|t| t.left_speed == 500 && t.x_m > 0.0));

    // Stop sending: the watchdog must stop the motors within timeout + one loop period.
    let stopped_at = loop {
        if robot.wheels() == (0, 0) {
            break Instant::now();
        }
        assert!(
            last_send.1.elapsed() < Duration::from_secs(2),
            "never stopped"
        );
        thread::sleep(Duration::from_micros(500));
    };
    let since_before = stopped_at - last_send.0;
    let since_after = stopped_at - last_send.1;
    eprintln!("stop latency after the last command: {since_after:?}");
    assert!(since_before >= TIMEOUT, "stopped early: {since_before:?}");
    assert!(
        since_after <= TIMEOUT + LOOP + SLACK,
        "stopped late: {since_after:?}"
    );
    let x_at_stop = robot.x();
    thread::sleep(Duration::from_millis(100));
    assert_eq!(robot.x(), x_at_stop, "no motion after the stop");
    let after = drain_telemetry(&base);
    assert!(
        after
            .last()
            .is_some_and(|t| t.left_speed == 0 && t.right_speed == 0)
    );

    let stats = robot.finish();
    assert_eq!(stats.watchdog_stops, 1);
    assert_eq!(stats.rx.accepted, u64::from(seq));
    assert_eq!(stats.rx.rejected(), 0);
}

#[test]
fn malformed_packets_are_counted_and_do_not_move_the_robot() {
    let base = base_socket();
    let robot = Robot::start(base.local_addr().expect("addr"));
    let good = command(1, 600, 600);
    let mut bad_crc = good.clone();
    bad_crc[22] ^= 1;
    let mut bad_version = good.clone();
    bad_version[2] = 9;
    let oversized = vec![0u8; 2000];
    let datagrams: Vec<&[u8]> = vec![
        &good[..10],
        &bad_crc,
        &bad_version,
        &oversized,
        b"garbage that is long enough to be a header",
    ];
    for d in &datagrams {
        base.send_to(d, robot.addr).expect("send");
    }
    // A valid command from a foreign address (127.0.0.2 is loopback too, but not the base).
    let stranger = UdpSocket::bind("127.0.0.2:0").expect("bind 127.0.0.2");
    stranger.send_to(&good, robot.addr).expect("send");
    thread::sleep(Duration::from_millis(150));
    assert_eq!(robot.wheels(), (0, 0));
    assert_eq!(robot.x(), 0.0);
    let stats = robot.finish();
    let rx = stats.rx;
    assert_eq!(rx.truncated, 1);
    assert_eq!(rx.bad_crc, 1);
    assert_eq!(rx.wrong_version, 1);
    assert_eq!(rx.oversized, 1);
    assert_eq!(rx.foreign_source, 1);
    assert_eq!(rx.rejected(), 6, "{rx:?}");
    assert_eq!(rx.accepted, 0);
    assert_eq!(stats.commands_applied, 0);
}
