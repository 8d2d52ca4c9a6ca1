//! Benchmark 4: IPC between two processes — one hop and a state -> command round trip over
//! iceoryx2 (the dcm-msgs ports: a `RobotStates` of 7200 bytes one way, a `WheelCommands` of
//! 1576 bytes back, 1064 before session 16), with a UDP-over-loopback round trip of the same
//! payload sizes in the same run as the reference.
//!
//! The peer is this program itself, started as a separate process with the hidden
//! subcommand [`PEER_ARG`] (one peer per phase; phases alternate so that drift of the machine
//! load hits every method alike). Four receive modes:
//! - `iox-spin`: both sides busy-poll `receive()` (a core each): the lowest latency, what a
//!   hard loop that polls at its tick sees as pure transport cost;
//! - `iox-block`: both sides sleep on the same-named event service (`notify()` after each
//!   send, `Listener::timed_wait`): no CPU while idle, a futex/socket wake-up per hop;
//! - `udp-block`: blocking `recv` on a loopback socket (the bridge's mode);
//! - `udp-spin`: non-blocking `recv` in a loop.
//!
//! One-way hops are measured with `CLOCK_MONOTONIC` stamps written by the sender just before
//! sending (system-wide clock, so valid across processes); round trips on the sender's clock.
//! Between round trips the sender sleeps 1 ms (the receiver is idle when a message arrives,
//! as in the stack).

use std::io::{BufRead, BufReader, Write};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use dcm_msgs::ports::{DcmNode, Qos};
use dcm_msgs::{CommandMode, RobotStates, WheelCommand, WheelCommands, monotonic_ns, services};

use crate::stats::Summary;

/// The hidden subcommand that makes this program the peer.
pub const PEER_ARG: &str = "__ipc-peer";

/// Size of the state message (and of the UDP request).
pub const STATE_BYTES: usize = std::mem::size_of::<RobotStates>();
/// Size of the command message (and of the UDP reply).
pub const COMMAND_BYTES: usize = std::mem::size_of::<WheelCommands>();

/// A transport and receive mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// iceoryx2, busy-polling receivers.
    IoxSpin,
    /// iceoryx2, receivers blocking on an event listener.
    IoxBlock,
    /// UDP loopback, blocking receive.
    UdpBlock,
    /// UDP loopback, non-blocking receive in a loop.
    UdpSpin,
}

impl Mode {
    /// Every mode, in phase order.
    pub const ALL: [Mode; 4] = [Mode::IoxSpin, Mode::IoxBlock, Mode::UdpBlock, Mode::UdpSpin];

    /// Name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Mode::IoxSpin => "iceoryx2, spin",
            Mode::IoxBlock => "iceoryx2, block (event)",
            Mode::UdpBlock => "UDP loopback, block",
            Mode::UdpSpin => "UDP loopback, spin",
        }
    }

    fn arg(self) -> &'static str {
        match self {
            Mode::IoxSpin => "iox-spin",
            Mode::IoxBlock => "iox-block",
            Mode::UdpBlock => "udp-block",
            Mode::UdpSpin => "udp-spin",
        }
    }

    fn parse(s: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.arg() == s)
    }

    fn iox(self) -> bool {
        matches!(self, Mode::IoxSpin | Mode::IoxBlock)
    }

    fn spins(self) -> bool {
        matches!(self, Mode::IoxSpin | Mode::UdpSpin)
    }
}

/// Samples of one phase: hops, hops back, round trips (us), lost round trips.
type PhaseSamples = (Vec<f64>, Vec<f64>, Vec<f64>, usize);

/// The results of one mode (microseconds).
#[derive(Debug, Clone)]
pub struct ModeResult {
    /// The mode.
    pub mode: Mode,
    /// State message, sender -> peer.
    pub hop: Summary,
    /// Command message, peer -> sender.
    pub hop_back: Summary,
    /// State -> command round trip on the sender's clock.
    pub round_trip: Summary,
    /// Round trips that timed out (1 s).
    pub lost: usize,
}

/// Runs `samples` round trips per mode, split into `rounds` alternating phases.
pub fn run(
    samples: usize,
    rounds: usize,
    mut on_mode: impl FnMut(&ModeResult),
) -> Result<Vec<ModeResult>> {
    let exe = peer_exe()?;
    let rounds = rounds.max(1);
    let per = samples.div_ceil(rounds);
    let mut acc: Vec<PhaseSamples> = Mode::ALL
        .iter()
        .map(|_| (vec![], vec![], vec![], 0))
        .collect();
    crate::machine::pin_to_cpu(0);
    for _ in 0..rounds {
        for (k, &mode) in Mode::ALL.iter().enumerate() {
            let (hop, back, rtt, lost) = phase(&exe, mode, per)?;
            acc[k].0.extend(hop);
            acc[k].1.extend(back);
            acc[k].2.extend(rtt);
            acc[k].3 += lost;
        }
    }
    let mut out = vec![];
    for (k, &mode) in Mode::ALL.iter().enumerate() {
        let r = ModeResult {
            mode,
            hop: Summary::of(&acc[k].0),
            hop_back: Summary::of(&acc[k].1),
            round_trip: Summary::of(&acc[k].2),
            lost: acc[k].3,
        };
        on_mode(&r);
        out.push(r);
    }
    Ok(out)
}

/// The program to start as the peer: this executable (the `dcm-bench` binary or the
/// `cargo bench` harness, both dispatch [`PEER_ARG`] to [`peer_main`]).
fn peer_exe() -> Result<std::path::PathBuf> {
    std::env::current_exe().context("locating the running executable")
}

fn phase(exe: &std::path::Path, mode: Mode, samples: usize) -> Result<PhaseSamples> {
    let prefix = services::unique_prefix("dcm-bench-ipc");
    let mut child = Command::new(exe)
        .args([PEER_ARG, mode.arg(), &prefix])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the peer {}", exe.display()))?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no peer stdout"))?;
    let mut lines = BufReader::new(stdout).lines();
    let first = lines
        .next()
        .ok_or_else(|| anyhow!("the peer exited before it was ready"))??;
    let port: u16 = first
        .strip_prefix("READY ")
        .and_then(|p| p.trim().parse().ok())
        .ok_or_else(|| anyhow!("unexpected peer line {first:?}"))?;
    let warmup = 200.min(samples / 5 + 10);
    let (mut rtt, mut back) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    let mut lost = 0usize;
    if mode.iox() {
        let node = DcmNode::new("dcm-bench-ipc-main", &prefix)?;
        let notify = mode == Mode::IoxBlock;
        let mut out = node.outbox_on::<RobotStates>("ipc/states", &Qos::STATES, notify)?;
        let mut inbox = node.latest_on::<WheelCommands>("ipc/commands", &Qos::COMMANDS, notify)?;
        let mut seq = 0u64;
        let deadline = Instant::now() + Duration::from_secs(10);
        // Wait for the peer's subscriber: resend until a reply arrives.
        loop {
            seq += 1;
            out.publish_in_place(|m| fill_states(m, seq, false))?;
            if wait_reply_iox(&mut inbox, seq, mode, Duration::from_millis(50))?.is_some() {
                break;
            }
            if Instant::now() > deadline {
                bail!("the peer did not answer ({})", mode.name());
            }
        }
        for k in 0..warmup + samples {
            std::thread::sleep(Duration::from_millis(1));
            seq += 1;
            let t0 = monotonic_ns();
            out.publish_in_place(|m| fill_states(m, seq, false))?;
            match wait_reply_iox(&mut inbox, seq, mode, Duration::from_secs(1))? {
                Some((t1, stamp)) if k >= warmup => {
                    rtt.push((t1 - t0) as f64 * 1e-3);
                    back.push(t1.saturating_sub(stamp) as f64 * 1e-3);
                }
                Some(_) => {}
                None => lost += 1,
            }
        }
        out.publish_in_place(|m| fill_states(m, seq + 1, true))?;
    } else {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        sock.connect(("127.0.0.1", port))?;
        if mode.spins() {
            sock.set_nonblocking(true)?;
        } else {
            sock.set_read_timeout(Some(Duration::from_secs(1)))?;
        }
        let mut buf = vec![0u8; STATE_BYTES];
        let mut rbuf = vec![0u8; 65536];
        let mut seq = 0u64;
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            seq += 1;
            put_stamp(&mut buf, seq, monotonic_ns(), 0);
            sock.send(&buf)?;
            if wait_reply_udp(&sock, &mut rbuf, seq, mode, Duration::from_millis(50))?.is_some() {
                break;
            }
            if Instant::now() > deadline {
                bail!("the peer did not answer ({})", mode.name());
            }
        }
        for k in 0..warmup + samples {
            std::thread::sleep(Duration::from_millis(1));
            seq += 1;
            let t0 = monotonic_ns();
            put_stamp(&mut buf, seq, t0, 0);
            sock.send(&buf)?;
            match wait_reply_udp(&sock, &mut rbuf, seq, mode, Duration::from_secs(1))? {
                Some((t1, stamp)) if k >= warmup => {
                    rtt.push((t1 - t0) as f64 * 1e-3);
                    back.push(t1.saturating_sub(stamp) as f64 * 1e-3);
                }
                Some(_) => {}
                None => lost += 1,
            }
        }
        put_stamp(&mut buf, seq + 1, monotonic_ns(), 1);
        sock.send(&buf)?;
    }
    // The peer prints its one-way hops (ns) of the measured messages, then exits.
    let mut hops = vec![];
    for line in lines {
        let line = line?;
        if let Some(rest) = line.strip_prefix("HOPS ") {
            hops = rest
                .split_whitespace()
                .filter_map(|v| v.parse::<f64>().ok())
                .map(|v| v * 1e-3)
                .collect();
        }
    }
    let st = child.wait()?;
    if !st.success() {
        bail!("the {} peer exited with {st}", mode.name());
    }
    let skip = hops.len().saturating_sub(samples);
    Ok((hops.split_off(skip), back, rtt, lost))
}

fn fill_states(m: &mut RobotStates, seq: u64, stop: bool) -> Result<(), dcm_msgs::MsgError> {
    m.count = if stop { 0 } else { dcm_msgs::MAX_ROBOTS as u32 };
    for (i, r) in m.robots.iter_mut().enumerate() {
        r.id = i as u16;
        r.x = seq as f64;
    }
    Ok(())
}

fn wait_reply_iox(
    inbox: &mut dcm_msgs::ports::Latest<WheelCommands>,
    seq: u64,
    mode: Mode,
    timeout: Duration,
) -> Result<Option<(u64, u64)>> {
    let t0 = Instant::now();
    loop {
        let got = if mode.spins() {
            inbox.poll()?
        } else {
            inbox.wait_and_poll(timeout.saturating_sub(t0.elapsed()))?
        };
        if got
            && let Some(m) = inbox.get()
            && reply_seq(m) == seq
        {
            return Ok(Some((monotonic_ns(), m.header.stamp_ns)));
        }
        if t0.elapsed() >= timeout {
            return Ok(None);
        }
    }
}

fn reply_seq(m: &WheelCommands) -> u64 {
    let c = m.cmds[0];
    (u64::from(c.left as u16) << 16) | u64::from(c.right as u16)
}

fn put_stamp(buf: &mut [u8], seq: u64, stamp: u64, stop: u8) {
    buf[0..8].copy_from_slice(&seq.to_le_bytes());
    buf[8..16].copy_from_slice(&stamp.to_le_bytes());
    buf[16] = stop;
}

fn get_stamp(buf: &[u8]) -> (u64, u64, u8) {
    let mut a = [0u8; 8];
    a.copy_from_slice(&buf[0..8]);
    let mut b = [0u8; 8];
    b.copy_from_slice(&buf[8..16]);
    (u64::from_le_bytes(a), u64::from_le_bytes(b), buf[16])
}

fn wait_reply_udp(
    sock: &UdpSocket,
    buf: &mut [u8],
    seq: u64,
    mode: Mode,
    timeout: Duration,
) -> Result<Option<(u64, u64)>> {
    let t0 = Instant::now();
    loop {
        match sock.recv(buf) {
            Ok(len) if len >= 17 => {
                let (s, stamp, _) = get_stamp(buf);
                if s == seq {
                    return Ok(Some((monotonic_ns(), stamp)));
                }
            }
            Ok(_) => {}
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut =>
            {
                if !mode.spins() {
                    return Ok(None);
                }
            }
            Err(e) => return Err(e.into()),
        }
        if t0.elapsed() >= timeout {
            return Ok(None);
        }
    }
}

/// The peer process: `PEER_ARG <mode> <prefix>`. Answers every state message with a command
/// message, records the one-way hop of each, prints `READY <udp port>` first and
/// `HOPS <ns> ...` at the end.
pub fn peer_main(args: &[String]) -> Result<()> {
    let mode = args
        .first()
        .and_then(|m| Mode::parse(m))
        .ok_or_else(|| anyhow!("peer: unknown mode {:?}", args.first()))?;
    let prefix = args.get(1).ok_or_else(|| anyhow!("peer: no prefix"))?;
    crate::machine::pin_to_cpu(1);
    let mut hops: Vec<u64> = Vec::with_capacity(1 << 16);
    let stdout = std::io::stdout();
    if mode.iox() {
        let node = DcmNode::new("dcm-bench-ipc-peer", prefix)?;
        let notify = mode == Mode::IoxBlock;
        let mut inbox = node.latest_on::<RobotStates>("ipc/states", &Qos::STATES, notify)?;
        let mut out = node.outbox_on::<WheelCommands>("ipc/commands", &Qos::COMMANDS, notify)?;
        writeln!(stdout.lock(), "READY 0")?;
        stdout.lock().flush()?;
        let mut last = Instant::now();
        loop {
            let got = if mode.spins() {
                inbox.poll()?
            } else {
                inbox.wait_and_poll(Duration::from_millis(200))?
            };
            if !got {
                if last.elapsed() > Duration::from_secs(20) {
                    bail!("peer: no message for 20 s");
                }
                continue;
            }
            let now = monotonic_ns();
            last = Instant::now();
            let Some(m) = inbox.get() else { continue };
            if m.count == 0 {
                break;
            }
            hops.push(now.saturating_sub(m.header.stamp_ns));
            let seq = m.robots[0].x as u64;
            out.publish_in_place(|c| {
                c.set_mode(CommandMode::Normal);
                c.valid_for_ms = 250;
                c.push(WheelCommand {
                    id: 0,
                    left: (seq >> 16) as u16 as i16,
                    right: seq as u16 as i16,
                    flags: 0,
                    state_seq: 0,
                })
            })?;
        }
    } else {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        let port = sock.local_addr()?.port();
        if mode.spins() {
            sock.set_nonblocking(true)?;
        } else {
            sock.set_read_timeout(Some(Duration::from_secs(20)))?;
        }
        writeln!(stdout.lock(), "READY {port}")?;
        stdout.lock().flush()?;
        let mut buf = vec![0u8; 65536];
        let mut reply = vec![0u8; COMMAND_BYTES];
        let mut last = Instant::now();
        loop {
            match sock.recv_from(&mut buf) {
                Ok((len, src)) if len >= 17 => {
                    last = Instant::now();
                    let now = monotonic_ns();
                    let (seq, stamp, stop) = get_stamp(&buf);
                    if stop != 0 {
                        break;
                    }
                    hops.push(now.saturating_sub(stamp));
                    put_stamp(&mut reply, seq, monotonic_ns(), 0);
                    sock.send_to(&reply, src)?;
                }
                Ok(_) => {}
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    if last.elapsed() > Duration::from_secs(20) {
                        bail!("peer: no message for 20 s");
                    }
                }
                Err(e) => return Err(anyhow!("peer: recv: {e}")),
            }
        }
    }
    let mut line = String::with_capacity(hops.len() * 8 + 8);
    line.push_str("HOPS");
    for h in &hops {
        line.push(' ');
        line.push_str(&h.to_string());
    }
    let mut lock = stdout.lock();
    writeln!(lock, "{line}")?;
    lock.flush()?;
    Ok(())
}
