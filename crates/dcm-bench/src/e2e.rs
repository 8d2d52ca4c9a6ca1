//! Benchmark 5: end to end — from a robot's Telemetry packet arriving at the bridge to the
//! Command packet that answers it leaving the bridge, with the three daemons running
//! (`dcm-ingest`, `dcm-controller`, `dcm-bridge` on a private site) and this process playing
//! the robots on their UDP sockets (the real wire protocol).
//!
//! How an answer is recognised: the robots' control points stand still (the reported axle
//! pose turns about the control point, so the controller sees the same positions and the same
//! model and computes the same velocity u; the GP gets no new inputs); each robot first faces
//! the u the controller commands it (read back from its Commands), then one robot at a time
//! turns its reported heading to +-0.7 rad about that direction. The same u maps to opposite
//! turn rates for the two headings, so the sign of (right - left) in the Command packets
//! flips: the first Command for that robot with the new sign answers the Telemetry that
//! carried the new heading. A calibration holds each heading first and keeps only robots
//! whose two signs differ.
//!
//! Latency = receive time of that Command on the robot socket - send time of the Telemetry,
//! both on this process's CLOCK_MONOTONIC; two loopback UDP hops (~0.02-0.05 ms each, see the
//! IPC benchmark) are included. The breakdown uses the IPC stamps of the same run (this
//! process subscribes to `RobotStates` and `WheelCommands`): bridge in (until the bridge
//! published a state with the new heading), controller (until the controller published the
//! flipped command), bridge out (until the Command packet arrived).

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
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::Env;
use crate::stack::{self, PrivateSite};
use crate::stats::Summary;

/// Heading offset of the two test headings (rad) about the commanded velocity's direction.
pub const FLIP: f64 = 0.7;

/// One team size (times in ms).
#[derive(Debug, Clone)]
pub struct E2eResult {
    /// Team size.
    pub n: usize,
    /// Telemetry in -> Command out.
    pub total: Summary,
    /// Telemetry sent -> RobotStates with it published by the bridge.
    pub bridge_in: Summary,
    /// -> WheelCommands with the answer published by the controller.
    pub controller: Summary,
    /// -> Command packet received.
    pub bridge_out: Summary,
    /// Robots usable for the measurement (their command sign follows the heading).
    pub usable: usize,
    /// Flips without an answer within 1 s.
    pub missed: usize,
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
    /// The control point (fixed: only the heading changes, so the controller sees the same
    /// positions, the same model and computes the same velocity).
    cp: Vec2,
    phi: f64,
    theta: f64,
    seq: u32,
    next_tel: Instant,
    last_sign: i32,
    last_diff: i32,
    last_lr: (i16, i16),
    /// A Normal (non-stop) Command has arrived (its turn may be zero: a robot already facing
    /// its commanded velocity gets equal wheel speeds).
    commanded: bool,
}

/// Commands received this iteration: (robot index, right - left, receive time ns).
type Received = [(usize, i32, u64)];

/// A stop condition of the telemetry pump.
type Until<'a> = dyn FnMut(&[Robot], &Received) -> bool + 'a;

fn sign(d: i32) -> i32 {
    d.signum()
}

/// Runs the measurement for team `robots` (control-point starts and goals), `flips` samples.
pub fn run_team(env: &Env, robots: &[RobotSpec], flips: usize, dir: &Path) -> Result<E2eResult> {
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
        let phi = (g.y - cp.y).atan2(g.x - cp.x);
        team.push(Robot {
            sock,
            id: i as u16,
            sec: Security::Authenticated(key),
            session,
            cp,
            phi,
            theta: phi,
            seq: 1,
            next_tel: now + Duration::from_millis((i as u64 * 50) / n.max(1) as u64),
            last_sign: 0,
            last_diff: 0,
            last_lr: (0, 0),
            commanded: false,
        });
    }
    let mut procs = stack::spawn_base(&site)?;
    let result = measure(env, &site, &mut team, flips);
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
) -> Result<u64> {
    let tel = telemetry(env, team, k, d);
    let r = &mut team[k];
    let p = Packet::new(
        Header {
            robot_id: r.id,
            flags: 0,
            seq: r.seq,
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
    Ok(t)
}

/// Receives what the bridge sent every robot; returns (robot, diff, receive time) of Commands.
fn drain_commands(team: &mut [Robot], buf: &mut [u8], got: &mut Vec<(usize, i32, u64)>) {
    got.clear();
    for (k, r) in team.iter_mut().enumerate() {
        while let Ok((len, _)) = r.sock.recv_from(buf) {
            let t = monotonic_ns();
            if let Ok(f) = r.sec.open(&buf[..len], Direction::ToRobot)
                && let Message::Command(c) = f.packet.message
                && !c.stop
            {
                let diff = i32::from(c.right) - i32::from(c.left);
                r.last_diff = diff;
                r.last_lr = (c.left, c.right);
                r.last_sign = sign(diff);
                r.commanded = true;
                got.push((k, diff, t));
            }
        }
    }
}

#[allow(clippy::too_many_lines)]
fn measure(env: &Env, site: &PrivateSite, team: &mut [Robot], flips: usize) -> Result<E2eResult> {
    let n = team.len();
    let d = dcm_core::unicycle::DriveParams::default().projection;
    let node = DcmNode::new("dcm-bench-e2e", &site.prefix)?;
    let mut states = node.latest::<RobotStates>()?;
    let mut cmds = node.latest::<WheelCommands>()?;
    let mut status = node.inbox::<dcm_msgs::ControllerStatus>()?;
    let mut buf = vec![0u8; 1024];
    let mut tbuf = vec![0u8; 1024];
    let mut got = vec![];
    let mut steps_us: Vec<f64> = vec![];
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    // Keeps every robot reporting at 20 Hz; returns when `until` returns true or on timeout.
    let mut pump = |team: &mut [Robot],
                    timeout: Duration,
                    until: &mut Until<'_>,
                    steps_us: &mut Vec<f64>|
     -> Result<bool> {
        let t0 = Instant::now();
        loop {
            let now = Instant::now();
            for k in 0..team.len() {
                if now >= team[k].next_tel {
                    send_telemetry(env, site, team, k, d, &mut buf)?;
                    team[k].next_tel += Duration::from_millis(50);
                }
            }
            drain_commands(team, &mut buf, &mut got);
            let _ = status.drain(64, |s| steps_us.push(f64::from(s.last_step_us)));
            if until(team, &got) {
                return Ok(true);
            }
            if t0.elapsed() > timeout {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    };
    // 1. Commands flowing to every robot (after ingest's first model and the warm-up).
    let t_start = Instant::now();
    let flowing = pump(
        team,
        Duration::from_secs(40),
        &mut |t: &[Robot], _| t.iter().all(|r| r.commanded),
        &mut steps_us,
    )?;
    if !flowing {
        bail!(
            "no Normal commands for every robot within 40 s (logs in {})",
            site.dir.join("logs").display()
        );
    }
    // 2. Face the commanded velocity: the controller's u (from the Command and the heading)
    //    is what the two test headings straddle. u settles within seconds of the warm-up
    //    (the model is still learning the constant readings): repeat until it moves less
    //    than 0.15 rad for every robot, at most 8 times.
    let drive = dcm_core::unicycle::DriveParams::default();
    pump(
        team,
        Duration::from_secs(4),
        &mut |_, _| false,
        &mut steps_us,
    )?;
    for _ in 0..8 {
        let mut moved = 0.0f64;
        for r in team.iter_mut() {
            let (l, rr) = r.last_lr;
            let (v, w) = dcm_core::unicycle::unicycle_from_wheels(
                f64::from(l) * drive.unit_speed,
                f64::from(rr) * drive.unit_speed,
                drive.axle,
            );
            let u = dcm_core::unicycle::unicycle_to_si(v, w, r.theta, d);
            if u.norm() > 1e-3 {
                let psi = u.y.atan2(u.x);
                moved = moved.max(dcm_core::unicycle::wrap_angle(psi - r.phi).abs());
                r.phi = psi;
            }
            r.theta = r.phi;
        }
        pump(
            team,
            Duration::from_millis(1000),
            &mut |_, _| false,
            &mut steps_us,
        )?;
        if moved < 0.15 {
            break;
        }
    }
    // 3. Calibration: each test heading held for 1.5 s; the sign of (right - left) under each.
    let mut signs = vec![[0i32; 2]; n];
    for (h, off) in [FLIP, -FLIP].into_iter().enumerate() {
        for r in team.iter_mut() {
            r.theta = r.phi + off;
        }
        pump(
            team,
            Duration::from_millis(1500),
            &mut |_, _| false,
            &mut steps_us,
        )?;
        for (k, r) in team.iter().enumerate() {
            signs[k][h] = if r.last_diff.abs() >= 20 {
                r.last_sign
            } else {
                0
            };
        }
    }
    let usable: Vec<usize> = (0..n)
        .filter(|&k| signs[k][0] != 0 && signs[k][1] != 0 && signs[k][0] != signs[k][1])
        .collect();
    if usable.is_empty() {
        bail!("no robot's command follows its heading (signs {signs:?})");
    }
    // 4. Flips, one robot at a time.
    let (mut total, mut b_in, mut ctl, mut b_out) = (vec![], vec![], vec![], vec![]);
    let mut missed = 0usize;
    let mut state_of = vec![1usize; n]; // all robots now hold heading index 1 (-FLIP)
    for f in 0..flips {
        let k = usable[f % usable.len()];
        let h = 1 - state_of[k];
        state_of[k] = h;
        let want = signs[k][h];
        let theta = team[k].phi + if h == 0 { FLIP } else { -FLIP };
        team[k].theta = theta;
        let t_sent = send_telemetry(env, site, team, k, d, &mut tbuf)?;
        team[k].next_tel = Instant::now() + Duration::from_millis(50);
        let id = team[k].id;
        let mut t_state = None;
        let mut t_cmd = None;
        let mut t_recv = None;
        let ok = pump(
            team,
            Duration::from_secs(1),
            &mut |_, got| {
                if t_state.is_none()
                    && states.poll().unwrap_or(false)
                    && let Some(s) = states.get()
                    && let Ok(Some(r)) = s.find(id)
                    && (r.theta - theta).abs() < 1e-3
                {
                    t_state = Some(s.header.stamp_ns);
                }
                if t_cmd.is_none()
                    && cmds.poll().unwrap_or(false)
                    && let Some(c) = cmds.get()
                    && let Ok(list) = c.as_slice()
                    && let Some(c) = list.iter().find(|c| c.id == id)
                    && sign(i32::from(c.right) - i32::from(c.left)) == want
                {
                    t_cmd = Some(cmds.get().map_or(0, |m| m.header.stamp_ns));
                }
                if let Some(&(_, diff, t)) = got.iter().find(|(kk, _, _)| *kk == k)
                    && sign(diff) == want
                {
                    t_recv = Some(t);
                    return true;
                }
                false
            },
            &mut steps_us,
        )?;
        match (ok, t_recv) {
            (true, Some(t)) => {
                let ms = |a: u64, b: u64| a.saturating_sub(b) as f64 * 1e-6;
                total.push(ms(t, t_sent));
                if let (Some(s), Some(c)) = (t_state, t_cmd)
                    && s >= t_sent
                    && c >= s
                    && t >= c
                {
                    b_in.push(ms(s, t_sent));
                    ctl.push(ms(c, s));
                    b_out.push(ms(t, c));
                }
            }
            _ => missed += 1,
        }
        // A random pause decorrelates the flips from the three loops' phases.
        let pause = Duration::from_millis(rng.random_range(80..220));
        pump(team, pause, &mut |_, _| false, &mut steps_us)?;
    }
    let _ = t_start;
    let st = Summary::of(&steps_us);
    Ok(E2eResult {
        n,
        total: Summary::of(&total),
        bridge_in: Summary::of(&b_in),
        controller: Summary::of(&ctl),
        bridge_out: Summary::of(&b_out),
        usable: usable.len(),
        missed,
        step_ms: (st.p50 * 1e-3, st.max * 1e-3),
    })
}
