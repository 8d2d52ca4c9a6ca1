//! Shared test helpers: the world (built once per test binary), a tiny fake base station
//! speaking the wire protocol through dcm-wire, and a truth.csv reader.

#![allow(dead_code)]

use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dcm_fleet::{Fleet, FleetConfig, FleetSummary, FleetWorld, StatusHandle};
use dcm_wire::{Command, Header, MAX_PACKET, Message, Packet, decode, encode};
use dcm_world::scenario::Scenario;

/// The tests' own 5-robot scenario (`tests/data/team5.toml`).
pub fn team5_path() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/team5.toml"
    ))
}

/// The tests' 5-robot scenario, parsed.
pub fn team5() -> Scenario {
    Scenario::load(&team5_path()).expect("team5.toml")
}

/// The scenario the binary runs by default (`config/paper-5.toml`).
pub fn default_scenario() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/paper-5.toml"
    )))
    .expect("config/paper-5.toml")
}

/// The world of the shipped dataset, built once.
pub fn world() -> Arc<FleetWorld> {
    static WORLD: OnceLock<Arc<FleetWorld>> = OnceLock::new();
    WORLD
        .get_or_init(|| Arc::new(FleetWorld::load(&dcm_world::default_world_dir()).expect("world")))
        .clone()
}

/// A fresh temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "dcm-fleet-{tag}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// A tiny base station: one socket, per-robot command sequence numbers.
pub struct FakeBase {
    pub socket: UdpSocket,
    seq: HashMap<u16, u32>,
}

/// A packet the fake base received, with its arrival time.
pub struct Received {
    pub at: Instant,
    pub from: SocketAddr,
    pub packet: Packet,
}

impl FakeBase {
    /// Binds 127.0.0.1:0.
    pub fn new() -> FakeBase {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind base");
        socket
            .set_read_timeout(Some(Duration::from_millis(2)))
            .expect("timeout");
        FakeBase {
            socket,
            seq: HashMap::new(),
        }
    }

    pub fn addr(&self) -> SocketAddr {
        self.socket.local_addr().expect("base addr")
    }

    /// Encodes a packet to `robot`, with the next sequence number of that robot's stream.
    pub fn packet(&mut self, robot: u16, timestamp_us: u64, message: Message) -> Vec<u8> {
        let seq = self.seq.entry(robot).or_insert(100);
        *seq = seq.wrapping_add(1);
        let header = Header {
            robot_id: robot,
            flags: 0,
            seq: *seq,
            timestamp_us,
        };
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&Packet::new(header, message), &mut buf).expect("encode");
        buf[..n].to_vec()
    }

    /// Sends a wheel command to `robot` at `to`.
    pub fn command(&mut self, robot: u16, to: SocketAddr, left: i16, right: i16) {
        self.command_ts(robot, to, left, right, 0);
    }

    /// Sends a wheel command with a given header timestamp.
    pub fn command_ts(&mut self, robot: u16, to: SocketAddr, left: i16, right: i16, ts: u64) {
        let bytes = self.packet(
            robot,
            ts,
            Message::Command(Command {
                left,
                right,
                validity_ms: 0,
                stop: false,
                state_echo: None,
            }),
        );
        self.socket.send_to(&bytes, to).expect("send command");
    }

    /// Receives whatever arrives within `dur` (datagrams that do not decode are counted in
    /// the second value).
    pub fn collect(&self, dur: Duration) -> (Vec<Received>, usize) {
        let end = Instant::now() + dur;
        let mut out = vec![];
        let mut bad = 0;
        while Instant::now() < end {
            self.poll_into(&mut out, &mut bad);
        }
        (out, bad)
    }

    /// One receive attempt (waits at most the socket's read timeout).
    pub fn poll_into(&self, out: &mut Vec<Received>, bad: &mut usize) {
        let mut buf = [0u8; MAX_PACKET + 1];
        if let Ok((n, from)) = self.socket.recv_from(&mut buf) {
            match decode(&buf[..n]) {
                Ok(packet) => out.push(Received {
                    at: Instant::now(),
                    from,
                    packet,
                }),
                Err(_) => *bad += 1,
            }
        }
    }
}

/// A fleet running on its own thread.
pub struct Running {
    pub addrs: Vec<SocketAddr>,
    pub status: StatusHandle,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<FleetSummary, dcm_fleet::FleetError>>>,
}

impl Running {
    pub fn start(cfg: FleetConfig) -> Running {
        let fleet = Fleet::with_world(cfg, world()).expect("fleet");
        let addrs = fleet.robot_addrs().to_vec();
        let status = fleet.status();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::spawn(move || fleet.run(&flag));
        Running {
            addrs,
            status,
            stop,
            handle: Some(handle),
        }
    }

    /// Stops the fleet and returns its summary.
    pub fn finish(mut self) -> FleetSummary {
        self.stop.store(true, Ordering::Relaxed);
        self.handle
            .take()
            .expect("handle")
            .join()
            .expect("fleet thread")
            .expect("fleet run")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// truth.csv as column names and rows of numbers (complete lines only).
pub struct TruthCsv {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl TruthCsv {
    pub fn read(path: &Path) -> TruthCsv {
        let text = std::fs::read_to_string(path).expect("truth.csv");
        let complete = match text.rfind('\n') {
            Some(i) => &text[..=i],
            None => "",
        };
        let mut lines = complete.lines();
        let columns: Vec<String> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| {
                let r: Vec<f64> = l.split(',').map(|v| v.parse().expect("number")).collect();
                assert_eq!(r.len(), columns.len(), "row length");
                r
            })
            .collect();
        TruthCsv { columns, rows }
    }

    pub fn col(&self, name: &str) -> usize {
        self.columns
            .iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    }
}
