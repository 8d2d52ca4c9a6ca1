//! Test harness: temporary site files, fake robots on UDP sockets, a bridge loop on a thread.
#![allow(dead_code)]

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use dcm_bridge::{Bridge, BridgeCounters, BridgeSettings, FlagLifecycle};
use dcm_msgs::ports::Outbox;
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{CommandMode, MsgError, WheelCommand, WheelCommands, monotonic_ns};
use dcm_wire::{Header, MAX_PACKET, Message, Packet, Telemetry, decode, encode};

/// Nanoseconds per millisecond.
pub const MS: u64 = 1_000_000;
/// The test sites' loop period (50 Hz).
pub const PERIOD_NS: u64 = 20 * MS;
/// Slack for scheduling only: the machine is shared with parallel tests and builds, so the
/// bridge thread may get the CPU tens of ms late (no real-time priority in tests). Used only in
/// "how soon" bounds; the exact guarantees (no Command sent at or after the message deadline,
/// no validity reaching past it) are asserted without slack, from the packets' own send stamps.
pub const TOLERANCE_NS: u64 = 50 * MS;
/// Robots in config/paper-5.toml.
pub const N: usize = 5;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .canonicalize()
        .expect("repo root")
}

/// A fresh temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dcm-bridge-{}", unique_prefix(tag)));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// The text of a site file for `robots` (paper-5 scenario, absolute paths).
pub fn site_text(
    dir: &Path,
    prefix: &str,
    listen: SocketAddr,
    robots: &[SocketAddr],
    bridge_extra: &str,
    command_timeout_ms: u64,
) -> String {
    let root = repo();
    let mut s = format!(
        "name = \"bridge-test\"\nscenario = \"{}\"\nworld = \"{}\"\nstate_dir = \"{}\"\n\
         ipc_prefix = \"{prefix}\"\n",
        root.join("config/paper-5.toml").display(),
        root.join("data/dcm-rssi").display(),
        dir.join("state").display(),
    );
    for (i, a) in robots.iter().enumerate() {
        s.push_str(&format!("\n[[robots]]\nid = {i}\naddr = \"{a}\"\n"));
    }
    s.push_str(&format!(
        "\n[bridge]\nlisten = \"{listen}\"\ncommand_timeout_ms = {command_timeout_ms}\n\
         command_validity_ms = 250\nstale_after_ms = 300\nrate_hz = 50.0\n{bridge_extra}\n"
    ));
    s
}

/// One received packet with the test's receive time.
#[derive(Debug, Clone)]
pub struct Rx {
    /// `monotonic_ns()` when the test read it.
    pub at: u64,
    /// The packet.
    pub packet: Packet,
}

/// When the bridge sent `r` (its header timestamp, us -> ns).
pub fn sent_ns(r: &Rx) -> u64 {
    r.packet.header.timestamp_us.saturating_mul(1_000)
}

/// A robot played by the test: one UDP socket.
#[derive(Debug)]
pub struct FakeRobot {
    /// Robot id.
    pub id: u16,
    /// Its socket (non-blocking).
    pub sock: UdpSocket,
    /// Next sequence number.
    pub seq: u32,
    /// Everything received so far.
    pub log: Vec<Rx>,
    /// Datagrams that did not decode.
    pub garbage: usize,
}

impl FakeRobot {
    /// Binds an ephemeral port.
    pub fn bind(id: u16) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind robot");
        sock.set_nonblocking(true).expect("nonblocking");
        Self {
            id,
            sock,
            seq: 1,
            log: Vec::new(),
            garbage: 0,
        }
    }

    /// The socket's address.
    pub fn addr(&self) -> SocketAddr {
        self.sock.local_addr().expect("addr")
    }

    /// Sends `message` with this robot's id and the next sequence number.
    pub fn send(&mut self, to: SocketAddr, message: Message) {
        let id = self.id;
        self.send_as(to, id, message);
    }

    /// Sends `message` with header robot id `id`.
    pub fn send_as(&mut self, to: SocketAddr, id: u16, message: Message) {
        let p = Packet::new(
            Header {
                robot_id: id,
                flags: 0,
                seq: self.seq,
                timestamp_us: monotonic_ns() / 1_000,
            },
            message,
        );
        self.seq = self.seq.wrapping_add(1);
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&p, &mut buf).expect("encode");
        self.sock.send_to(&buf[..n], to).expect("send");
    }

    /// Sends a Telemetry.
    pub fn telemetry(&mut self, to: SocketAddr, t: Telemetry) {
        self.send(to, Message::Telemetry(t));
    }

    /// Reads every waiting datagram into the log.
    pub fn drain(&mut self) {
        let mut buf = [0u8; MAX_PACKET + 1];
        loop {
            match self.sock.recv_from(&mut buf) {
                Ok((n, _)) => {
                    let at = monotonic_ns();
                    match decode(&buf[..n]) {
                        Ok(packet) => self.log.push(Rx { at, packet }),
                        Err(_) => self.garbage += 1,
                    }
                }
                Err(_) => return,
            }
        }
    }

    /// Received Commands: (bridge send time, left, right, validity). The send time is the
    /// packet's header timestamp: the bridge stamps it with its `CLOCK_MONOTONIC` (us), the
    /// clock of this test, so it does not depend on when the test got round to reading.
    pub fn commands(&self) -> Vec<(u64, i16, i16, u16)> {
        self.log
            .iter()
            .filter_map(|r| match &r.packet.message {
                Message::Command(c) => Some((sent_ns(r), c.left, c.right, c.validity_ms)),
                _ => None,
            })
            .collect()
    }

    /// Stops: (bridge send time, reason byte).
    pub fn stops(&self) -> Vec<(u64, u8)> {
        self.log
            .iter()
            .filter_map(|r| match &r.packet.message {
                Message::Stop(s) => Some((sent_ns(r), s.reason.as_u8())),
                _ => None,
            })
            .collect()
    }
}

/// A bridge loop on its own thread, with fake robots and a temporary site file.
pub struct Harness {
    /// Temporary folder.
    pub dir: PathBuf,
    /// The site file.
    pub site: PathBuf,
    /// IPC prefix of this stack.
    pub prefix: String,
    /// The robots.
    pub robots: Vec<FakeRobot>,
    /// Where the bridge listens.
    pub bridge: SocketAddr,
    /// Control flags.
    pub life: FlagLifecycle,
    handle: Option<JoinHandle<Result<BridgeCounters, String>>>,
}

impl Harness {
    /// Starts a bridge with `command_timeout_ms` (and extra `[bridge]` lines) on an ephemeral
    /// port and waits until it is ready.
    pub fn start(tag: &str, command_timeout_ms: u64) -> Self {
        let dir = temp_dir(tag);
        let prefix = unique_prefix(tag);
        let robots: Vec<FakeRobot> = (0..N as u16).map(FakeRobot::bind).collect();
        let addrs: Vec<SocketAddr> = robots.iter().map(FakeRobot::addr).collect();
        let site = dir.join("site.toml");
        let listen: SocketAddr = "127.0.0.1:0".parse().expect("addr");
        std::fs::write(
            &site,
            site_text(&dir, &prefix, listen, &addrs, "", command_timeout_ms),
        )
        .expect("write site");
        let life = FlagLifecycle::new();
        let (tx, rx) = std::sync::mpsc::channel();
        let thread_life = life.clone();
        let thread_site = site.clone();
        let handle = std::thread::spawn(move || -> Result<BridgeCounters, String> {
            let mut settings = BridgeSettings::load(&thread_site).map_err(|e| e.to_string())?;
            // The fake robots of these tests speak v1 (tests/auth.rs at the root covers v2).
            settings.insecure = true;
            let mut bridge = Bridge::start(settings).map_err(|e| e.to_string())?;
            let _ = tx.send(bridge.local_addr());
            let mut life = thread_life;
            bridge.run(&mut life).map_err(|e| e.to_string())
        });
        let bridge = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("bridge did not start");
        let deadline = monotonic_ns() + 20_000 * MS;
        while !life.ready.load(Ordering::Relaxed) {
            assert!(monotonic_ns() < deadline, "bridge not ready");
            std::thread::sleep(Duration::from_millis(1));
        }
        Self {
            dir,
            site,
            prefix,
            robots,
            bridge,
            life,
            handle: Some(handle),
        }
    }

    /// Drains every robot's socket.
    pub fn drain(&mut self) {
        for r in &mut self.robots {
            r.drain();
        }
    }

    /// Drains the sockets for `ns`, calling `each` about every millisecond.
    pub fn pump_for(&mut self, ns: u64, mut each: impl FnMut(&mut Self)) {
        let end = monotonic_ns() + ns;
        while monotonic_ns() < end {
            self.drain();
            each(self);
            std::thread::sleep(Duration::from_millis(1));
        }
        self.drain();
    }

    /// Asks the bridge to shut down and returns its counters.
    pub fn stop(&mut self) -> BridgeCounters {
        self.life.shutdown.store(true, Ordering::Relaxed);
        let h = self.handle.take().expect("running");
        let c = h
            .join()
            .expect("bridge thread panicked")
            .expect("bridge failed");
        // Give the last datagrams a moment to land.
        std::thread::sleep(Duration::from_millis(20));
        self.drain();
        c
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        self.life.shutdown.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Publishes one WheelCommands message in `mode` with `(id, left, right)` entries.
pub fn publish(
    out: &mut Outbox<WheelCommands>,
    mode: CommandMode,
    cmds: &[(u16, i16, i16)],
) -> Result<usize, MsgError> {
    out.publish_in_place(|m| {
        m.valid_for_ms = 250;
        m.set_mode(mode);
        for &(id, left, right) in cmds {
            m.push(WheelCommand {
                id,
                left,
                right,
                flags: 0,
                state_seq: 0,
            })?;
        }
        Ok(())
    })
}

/// The commands used by the tests: robot i gets (100 + i, -50 - i).
pub fn team_commands() -> Vec<(u16, i16, i16)> {
    (0..N as i16)
        .map(|i| (i as u16, 100 + i, -50 - i))
        .collect()
}
