//! Benchmark 5: end to end — from a robot's Telemetry packet arriving at the bridge to the
//! Command packet that answers it leaving the bridge, with the three daemons running
//! (`dcm-ingest`, `dcm-controller`, `dcm-bridge` on a private site) and this process playing
//! the robots on their UDP sockets (the real wire protocol).
//!
//! How an answer is recognised (session 16): every Command carries a **state echo**, the low
//! 8 bits of the sequence number of the robot's Telemetry whose pose the command was computed
//! from (docs/PROTOCOL.md section 2.3; the bridge puts the Telemetry's sequence number into
//! `RobotState::telemetry_seq`, the controller copies the one it used into
//! `WheelCommand::state_seq`, the bridge writes its low byte into the packet). Each robot here
//! keeps the send times of its last [`HISTORY`] Telemetry packets; a Command whose echo names
//! one of them for the first time is a sample. So every robot gives about one sample per
//! Telemetry (20 Hz) whatever its command does, at any team size. Dropped and counted: an echo
//! that names none of them (*unmatched*: older than the history, or never sent), one that
//! names more than one (*ambiguous*: impossible while the history spans fewer than 256
//! sequence numbers, checked anyway), a Command without an echo (*no echo*), and repeats (the
//! bridge forwards the newest `WheelCommands` at its own rate, so one controller tick reaches
//! a robot more than once; only the first Command with a given echo, or a newer one, counts).
//!
//! This replaces the heading-flip probe of sessions 13-15 (a robot at a time turned its
//! reported heading and waited for the sign of its commanded turn to flip): at 50 and 100
//! robots a robot's command changed by itself when its links were uncertified, so only part
//! of the team was usable and flips were missed (README, Latency benchmarks, Session 14). The
//! robots' control points still stand still, facing their task places (nothing here needs
//! them to move; the model holds one point per directed link, Q = N (N - 1)).
//!
//! Latency = receive time of the Command on the robot socket - send time of the Telemetry it
//! echoes, both on this process's CLOCK_MONOTONIC; two loopback UDP hops (~0.02-0.05 ms each,
//! see the IPC benchmark) are included. The breakdown uses the IPC stamps of the same run
//! (this process subscribes to `RobotStates` and `WheelCommands`, newest message only, polled
//! every loop of ~0.1 ms): *bridge in* until the first `RobotStates` carrying that Telemetry's
//! sequence number for the robot, *controller* until the first `WheelCommands` whose entry for
//! the robot has it as `state_seq` (the wait for the controller's next tick + the step),
//! *bridge out* until the Command packet arrived. A sample whose stamps are not in that order
//! (a message missed between two polls) is left out of the breakdown only.

use std::collections::VecDeque;
use std::net::UdpSocket;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use dcm_core::Vec2;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{RobotStates, WheelCommands, monotonic_ns};
use dcm_wire::{Direction, Header, Message, Packet, PeerRssi, Security, Telemetry};
use dcm_world::RssiField;
use dcm_world::scenario::RobotSpec;

use crate::scene::Env;
use crate::stack::{self, PrivateSite};
use crate::stats::Summary;

/// Telemetry packets (sequence number, send time) each robot remembers to match echoes
/// against: 1.6 s at 20 Hz, far fewer than the 256 sequence numbers an echo tells apart.
pub const HISTORY: usize = 32;

/// Telemetry period of the simulated robots.
const TELEMETRY_PERIOD: Duration = Duration::from_millis(50);

/// One team size (times in ms).
#[derive(Debug, Clone)]
pub struct E2eResult {
    /// Team size.
    pub n: usize,
    /// Telemetry sent -> Command echoing it received.
    pub total: Summary,
    /// Telemetry sent -> RobotStates with it published by the bridge.
    pub bridge_in: Summary,
    /// -> WheelCommands computed from it published by the controller.
    pub controller: Summary,
    /// -> Command packet received.
    pub bridge_out: Summary,
    /// Robots with at least one sample.
    pub robots_sampled: usize,
    /// Commands whose echo matched no remembered Telemetry (too old or never sent).
    pub unmatched: u64,
    /// Commands whose echo matched more than one remembered Telemetry.
    pub ambiguous: u64,
    /// Normal Commands without an echo.
    pub no_echo: u64,
    /// Commands repeating an echo already sampled (the bridge's re-sends).
    pub repeats: u64,
    /// Stop packets received during the measurement (the controller or the gate stopped).
    pub stops: u64,
    /// Controller step (ms) seen in its status during the run: median and max.
    pub step_ms: (f64, f64),
}

struct Robot {
    sock: UdpSocket,
    id: u16,
    /// Protocol v2 under this robot's link key (the keys the private site provisioned).
    sec: Security,
    /// This run's session number (the bridge's replay window).
    session: u32,
    /// The control point (fixed).
    cp: Vec2,
    /// The reported heading (towards the task place).
    theta: f64,
    seq: u32,
    next_tel: Instant,
    /// (sequence number, send time ns) of the newest Telemetry packets, oldest first.
    sent: VecDeque<(u32, u64)>,
    /// The newest Telemetry sequence number already sampled.
    sampled: Option<u32>,
    /// A Normal Command has arrived.
    commanded: bool,
    /// (Telemetry sequence number, first IPC stamp) of the states and the commands seen.
    state_seen: VecDeque<(u32, u64)>,
    cmd_seen: VecDeque<(u32, u64)>,
}

/// What one echo matched in a robot's history.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EchoMatch {
    /// Exactly one remembered Telemetry: its sequence number and send time.
    One(u32, u64),
    /// None.
    Unmatched,
    /// More than one.
    Ambiguous,
}

/// Matches a state echo against `sent` ((sequence number, send time) of the newest
/// Telemetry packets) on the low 8 bits.
pub fn match_echo(sent: &VecDeque<(u32, u64)>, echo: u8) -> EchoMatch {
    let mut hits = sent.iter().filter(|(s, _)| (s & 0xFF) as u8 == echo);
    match (hits.next(), hits.next()) {
        (Some(&(s, t)), None) => EchoMatch::One(s, t),
        (None, _) => EchoMatch::Unmatched,
        (Some(_), Some(_)) => EchoMatch::Ambiguous,
    }
}

fn remember(q: &mut VecDeque<(u32, u64)>, seq: u32, t: u64, cap: usize) {
    if q.back().is_some_and(|&(s, _)| s == seq) {
        return;
    }
    if q.len() == cap {
        q.pop_front();
    }
    q.push_back((seq, t));
}

fn stamp_of(q: &VecDeque<(u32, u64)>, seq: u32) -> Option<u64> {
    q.iter().find(|(s, _)| *s == seq).map(|&(_, t)| t)
}

/// Runs the measurement for team `robots` (control-point starts and goals) for `measure`
/// after the commands flow.
pub fn run_team(
    env: &Env,
    robots: &[RobotSpec],
    measure: Duration,
    dir: &Path,
) -> Result<E2eResult> {
    let n = robots.len();
    let site = PrivateSite::write(
        dir,
        &format!("dcm-bench-e2e{n}"),
        &env.world_dir,
        &env.scenario,
        robots,
    )?;
    let mut team: Vec<Robot> = vec![];
    let key_dir = site.dir.join("state").join("keys");
    let ids: Vec<u16> = (0..n).map(|i| i as u16).collect();
    let keys = dcm_keys::load_dir(&key_dir, &ids)
        .with_context(|| format!("loading the robots' keys from {}", key_dir.display()))?;
    let session = dcm_keys::next_session(&key_dir.join("e2e.session"))?;
    let now = Instant::now();
    for ((i, r), key) in robots.iter().enumerate().zip(keys) {
        let sock = UdpSocket::bind(site.robots[i])
            .with_context(|| format!("binding robot socket {}", site.robots[i]))?;
        sock.set_nonblocking(true)?;
        let cp = Vec2::new(r.start[0], r.start[1]);
        let g = Vec2::new(r.goal[0], r.goal[1]);
        team.push(Robot {
            sock,
            id: i as u16,
            sec: Security::Authenticated(key),
            session,
            cp,
            theta: (g.y - cp.y).atan2(g.x - cp.x),
            seq: 1,
            next_tel: now + Duration::from_millis((i as u64 * 50) / n.max(1) as u64),
            sent: VecDeque::with_capacity(HISTORY),
            sampled: None,
            commanded: false,
            state_seen: VecDeque::with_capacity(2 * HISTORY),
            cmd_seen: VecDeque::with_capacity(2 * HISTORY),
        });
    }
    let mut procs = stack::spawn_base(&site)?;
    let result = run_measurement(env, &site, &mut team, measure);
    let codes = stack::stop_all(&mut procs);
    let r = result?;
    if let Some((name, c)) = codes.iter().find(|(_, c)| *c != 0) {
        eprintln!(
            "e2e: {name} exited with {c} (logs in {})",
            site.dir.join("logs").display()
        );
    }
    Ok(r)
}

fn telemetry(env: &Env, team: &[Robot], k: usize, d: f64) -> Telemetry {
    let me = team[k].cp;
    let peers = team
        .iter()
        .filter(|o| o.id != team[k].id)
        .map(|o| PeerRssi::from_dbm(o.id, env.smooth.rssi(o.cp, me) as f32, 0))
        .collect();
    let th = team[k].theta;
    let axle = me - d * Vec2::new(th.cos(), th.sin());
    Telemetry {
        x_m: axle.x as f32,
        y_m: axle.y as f32,
        theta_rad: team[k].theta as f32,
        left_speed: 0,
        right_speed: 0,
        battery_mv: None,
        peers,
    }
}

fn send_telemetry(
    env: &Env,
    site: &PrivateSite,
    team: &mut [Robot],
    k: usize,
    d: f64,
    buf: &mut [u8],
) -> Result<()> {
    let tel = telemetry(env, team, k, d);
    let r = &mut team[k];
    let seq = r.seq;
    let p = Packet::new(
        Header {
            robot_id: r.id,
            flags: 0,
            seq,
            timestamp_us: monotonic_ns() / 1000,
        },
        Message::Telemetry(tel),
    );
    r.seq = r.seq.wrapping_add(1);
    let len = r
        .sec
        .seal(&p, Direction::ToBase, r.session, buf)
        .map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
    let t = monotonic_ns();
    r.sock.send_to(&buf[..len], site.bridge)?;
    remember(&mut r.sent, seq, t, HISTORY);
    Ok(())
}

/// Samples and counts of one run.
#[derive(Default)]
struct Tally {
    total: Vec<f64>,
    b_in: Vec<f64>,
    ctl: Vec<f64>,
    b_out: Vec<f64>,
    unmatched: u64,
    ambiguous: u64,
    no_echo: u64,
    repeats: u64,
    stops: u64,
    per_robot: Vec<u64>,
}

/// Receives what the bridge sent every robot; with `tally`, turns each Command into a sample
/// or a count.
fn drain_commands(team: &mut [Robot], buf: &mut [u8], mut tally: Option<&mut Tally>) {
    let ms = |a: u64, b: u64| a.saturating_sub(b) as f64 * 1e-6;
    for (k, r) in team.iter_mut().enumerate() {
        while let Ok((len, _)) = r.sock.recv_from(buf) {
            let t = monotonic_ns();
            let Ok(f) = r.sec.open(&buf[..len], Direction::ToRobot) else {
                continue;
            };
            let c = match f.packet.message {
                Message::Command(c) if !c.stop => c,
                Message::Stop(_) => {
                    if let Some(tl) = tally.as_deref_mut() {
                        tl.stops += 1;
                    }
                    continue;
                }
                _ => continue,
            };
            r.commanded = true;
            let Some(tl) = tally.as_deref_mut() else {
                continue;
            };
            let Some(echo) = c.state_echo else {
                tl.no_echo += 1;
                continue;
            };
            let (seq, t_sent) = match match_echo(&r.sent, echo) {
                EchoMatch::One(s, t) => (s, t),
                EchoMatch::Unmatched => {
                    tl.unmatched += 1;
                    continue;
                }
                EchoMatch::Ambiguous => {
                    tl.ambiguous += 1;
                    continue;
                }
            };
            if r.sampled.is_some_and(|s| s >= seq) {
                tl.repeats += 1;
                continue;
            }
            r.sampled = Some(seq);
            tl.total.push(ms(t, t_sent));
            if let Some(n) = tl.per_robot.get_mut(k) {
                *n += 1;
            }
            if let (Some(s), Some(cmd)) = (stamp_of(&r.state_seen, seq), stamp_of(&r.cmd_seen, seq))
                && s >= t_sent
                && cmd >= s
                && t >= cmd
            {
                tl.b_in.push(ms(s, t_sent));
                tl.ctl.push(ms(cmd, s));
                tl.b_out.push(ms(t, cmd));
            }
        }
    }
}

fn run_measurement(
    env: &Env,
    site: &PrivateSite,
    team: &mut [Robot],
    measure: Duration,
) -> Result<E2eResult> {
    let n = team.len();
    let d = dcm_core::unicycle::DriveParams::default().projection;
    let node = DcmNode::new("dcm-bench-e2e", &site.prefix)?;
    let mut states = node.latest::<RobotStates>()?;
    let mut cmds = node.latest::<WheelCommands>()?;
    let mut status = node.inbox::<dcm_msgs::ControllerStatus>()?;
    let mut buf = vec![0u8; 1024];
    let mut steps_us: Vec<f64> = vec![];
    let mut tally = Tally {
        per_robot: vec![0; n],
        ..Tally::default()
    };
    // Keeps every robot reporting at 20 Hz and records the IPC stamps; returns when `until`
    // holds or after `timeout`. With `sample`, every Command is a sample or a count.
    let mut pump = |team: &mut [Robot],
                    timeout: Duration,
                    sample: bool,
                    tally: &mut Tally,
                    steps_us: &mut Vec<f64>,
                    until: &dyn Fn(&[Robot]) -> bool|
     -> Result<bool> {
        let t0 = Instant::now();
        loop {
            let now = Instant::now();
            for k in 0..team.len() {
                if now >= team[k].next_tel {
                    send_telemetry(env, site, team, k, d, &mut buf)?;
                    team[k].next_tel += TELEMETRY_PERIOD;
                }
            }
            if states.poll().unwrap_or(false)
                && let Some(m) = states.get()
                && let Ok(list) = m.as_slice()
            {
                let stamp = m.header.stamp_ns;
                for s in list {
                    if let (Some(r), Some(seq)) =
                        (team.get_mut(usize::from(s.id)), s.telemetry_seq())
                    {
                        remember(&mut r.state_seen, seq, stamp, 2 * HISTORY);
                    }
                }
            }
            if cmds.poll().unwrap_or(false)
                && let Some(m) = cmds.get()
                && let Ok(list) = m.as_slice()
            {
                let stamp = m.header.stamp_ns;
                for c in list {
                    if let (Some(r), Some(seq)) = (team.get_mut(usize::from(c.id)), c.state_seq()) {
                        remember(&mut r.cmd_seen, seq, stamp, 2 * HISTORY);
                    }
                }
            }
            drain_commands(team, &mut buf, sample.then_some(&mut *tally));
            let _ = status.drain(64, |s| steps_us.push(f64::from(s.last_step_us)));
            if until(team) {
                return Ok(true);
            }
            if t0.elapsed() > timeout {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    };
    // 1. Commands flowing to every robot (after ingest's first model and the warm-up).
    let flowing = pump(
        team,
        Duration::from_secs(40),
        false,
        &mut tally,
        &mut steps_us,
        &|t: &[Robot]| t.iter().all(|r| r.commanded),
    )?;
    if !flowing {
        bail!(
            "no Normal commands for every robot within 40 s (logs in {})",
            site.dir.join("logs").display()
        );
    }
    // 2. Settle for a second (the controller's step times after the warm-up), then measure.
    pump(
        team,
        Duration::from_secs(1),
        false,
        &mut tally,
        &mut steps_us,
        &|_| false,
    )?;
    steps_us.clear();
    pump(team, measure, true, &mut tally, &mut steps_us, &|_| false)?;
    let st = Summary::of(&steps_us);
    Ok(E2eResult {
        n,
        total: Summary::of(&tally.total),
        bridge_in: Summary::of(&tally.b_in),
        controller: Summary::of(&tally.ctl),
        bridge_out: Summary::of(&tally.b_out),
        robots_sampled: tally.per_robot.iter().filter(|&&c| c > 0).count(),
        unmatched: tally.unmatched,
        ambiguous: tally.ambiguous,
        no_echo: tally.no_echo,
        repeats: tally.repeats,
        stops: tally.stops,
        step_ms: (st.p50 * 1e-3, st.max * 1e-3),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echoes_match_on_the_low_byte_once() {
        let mut q = VecDeque::new();
        for (i, seq) in (0xFFFF_FFF0u32..=0xFFFF_FFFF).chain(0..16).enumerate() {
            remember(&mut q, seq, 1000 + i as u64, HISTORY);
        }
        assert_eq!(q.len(), HISTORY);
        // Across the 2^32 wrap: 0x03 is the 20th packet, 0xF5 the 6th.
        assert_eq!(match_echo(&q, 0x03), EchoMatch::One(3, 1019));
        assert_eq!(match_echo(&q, 0xF5), EchoMatch::One(0xFFFF_FFF5, 1005));
        assert_eq!(match_echo(&q, 0x80), EchoMatch::Unmatched);
        // A history spanning more than 256 sequence numbers is ambiguous.
        let mut wide = VecDeque::new();
        remember(&mut wide, 5, 1, 4);
        remember(&mut wide, 261, 2, 4);
        assert_eq!(match_echo(&wide, 5), EchoMatch::Ambiguous);
        // The oldest falls out of a full history; a repeated sequence number is kept once.
        remember(&mut q, 16, 9999, HISTORY);
        remember(&mut q, 16, 10_000, HISTORY);
        assert_eq!(q.len(), HISTORY);
        assert_eq!(match_echo(&q, 0xF0), EchoMatch::Unmatched);
        assert_eq!(stamp_of(&q, 16), Some(9999));
    }
}
