//! End-to-end tests: the real binaries (`dcm-ingest`, `dcm-controller`, `dcm-bridge`,
//! `dcm-fleet`) as separate processes on one machine, each stack with its own iceoryx2
//! service prefix, UDP ports and state directory; faults are injected with signals.
//! The test process observes the stack through iceoryx2 (controller status, model snapshots,
//! robot states, commands) and through the fleet's ground-truth record (`truth.csv`).
//!
//! The stacks run one at a time (a lock): each one alone uses both cores of a small machine.

mod common;
use dcm_bench::stack::Proc;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::types::{CommandMode, ControllerStatus, ModelSnapshot, RobotStates, WheelCommands};
use dcm_msgs::{monotonic_ns, services::unique_prefix};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

use common::ROOT;
const N: usize = 5;

/// Builds the four binaries with this test's profile and returns their folder.
fn bins() -> PathBuf {
    common::built_bins(&["dcm-ingest", "dcm-controller", "dcm-bridge", "dcm-fleet"])
}

struct Stack {
    dir: PathBuf,
    site: PathBuf,
    prefix: String,
    base: u16,
    procs: Vec<Proc>,
    /// Extra arguments of `dcm-fleet` (fault injection).
    fleet_extra: Vec<String>,
}

impl Stack {
    fn new(tag: &str) -> Stack {
        let dir = std::env::temp_dir().join(format!("dcm-e2e-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let prefix = unique_prefix(tag);
        let base = common::free_udp_block(N as u16 + 1, 0);
        let site = common::loopback_site(
            &format!("e2e-{tag}"),
            &dir,
            &prefix,
            base + 1,
            N,
            std::net::SocketAddr::from(([127, 0, 0, 1], base)),
        );
        let path = dir.join("site.toml");
        std::fs::write(&path, site).unwrap();
        // Protocol v2: the robots' keys in the site's default key folder, <state_dir>/keys.
        common::provision_keys(&dir, N);
        Stack {
            dir,
            site: path,
            prefix,
            base,
            procs: vec![],
            fleet_extra: vec![],
        }
    }

    fn start(&mut self, name: &'static str) {
        let log = common::log_file(&self.dir, name);
        let args = if name == "dcm-fleet" {
            common::fleet_args(
                &format!("127.0.0.1:{}", self.base),
                self.base + 1,
                &self.dir,
                &self.dir.join("state/keys"),
            )
            .into_iter()
            .chain(self.fleet_extra.iter().cloned())
            .collect()
        } else {
            vec!["--site".to_string(), self.site.display().to_string()]
        };
        let p = Proc::start(&bins(), name, &args, log).unwrap();
        self.procs.retain(|q| q.name != name);
        self.procs.push(p);
    }

    fn proc(&mut self, name: &str) -> &mut Proc {
        self.procs.iter_mut().find(|p| p.name == name).unwrap()
    }

    fn start_all(&mut self) {
        for p in ["dcm-ingest", "dcm-controller", "dcm-bridge", "dcm-fleet"] {
            self.start(p);
        }
    }

    /// SIGTERM and wait; the exit code (-1 when a signal ended it), None when it had to be
    /// killed after 10 s.
    fn term(&mut self, name: &str) -> Option<i32> {
        self.proc(name).terminate(Duration::from_secs(10)).ok()
    }

    fn kill9(&mut self, name: &str) {
        let p = self.proc(name);
        let _ = p.signal(libc::SIGKILL);
        let _ = p.child.wait();
    }

    fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{name}.log"))).unwrap_or_default()
    }

    fn truth(&self) -> Vec<Vec<f64>> {
        let text = std::fs::read_to_string(self.dir.join("fleet/truth.csv")).unwrap_or_default();
        let mut lines = text.lines();
        let cols = lines.next().map_or(0, |h| h.split(',').count());
        lines
            .map(|l| {
                l.split(',')
                    .filter_map(|v| v.parse::<f64>().ok())
                    .collect::<Vec<f64>>()
            })
            .filter(|v| v.len() == cols && cols > 0)
            .collect()
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        for p in self.procs.iter_mut() {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

/// truth.csv columns: t, min_dist, min_clearance, lambda2_smooth, lambda2_nearest, then per
/// robot x, y, theta, px, py, left, right, stopped, cmd_age_ms.
fn robot_col(i: usize, k: usize) -> usize {
    5 + 9 * i + k
}

fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

fn lock() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn stack_keeps_the_team_connected_safe_and_moving() {
    let _g = lock();
    let mut s = Stack::new("run");
    s.start_all();
    let node = DcmNode::new("e2e-run", &s.prefix).unwrap();
    let mut status = node.latest::<ControllerStatus>().unwrap();
    let mut model = node.latest::<ModelSnapshot>().unwrap();
    let q_at = |model: &mut dcm_msgs::ports::Latest<ModelSnapshot>| {
        let _ = model.poll();
        model.get().and_then(|m| m.q().ok()).unwrap_or(0)
    };
    std::thread::sleep(Duration::from_secs(6));
    let q_early = q_at(&mut model);
    let _ = status.poll();
    let first = status.get().map(|st| (st.tick, st.deadline_misses));
    std::thread::sleep(Duration::from_secs(18));
    let q_late = q_at(&mut model);
    let _ = status.poll();
    let last = status
        .get()
        .map(|st| (st.tick, st.deadline_misses, st.qp_failures));
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    let rows = s.truth();
    assert!(rows.len() > 1000, "truth rows: {}", rows.len());
    let t_end = rows.last().unwrap()[0];
    assert!(t_end >= 20.0, "ran {t_end} s");
    // The true graph stays strongly connected (smooth truth) and nobody collides.
    let min_l2 = rows.iter().map(|r| r[3]).fold(f64::INFINITY, f64::min);
    let min_d = rows.iter().map(|r| r[1]).fold(f64::INFINITY, f64::min);
    assert!(min_l2 > 0.0, "lambda_2 reached {min_l2}");
    // R_s = 0.28 m; the sampled-data bound (dt (2 alpha)^2 / gamma on h) and unicycle tracking
    // of the control point allow a couple of centimetres.
    assert!(min_d > 0.25, "min distance {min_d}");
    // Progress toward the task places.
    let s0 = dcm_config::Site::load(&s.site).unwrap();
    let goals = s0.scenario.goals();
    let dist = |r: &Vec<f64>| {
        (0..N)
            .map(|i| {
                ((r[robot_col(i, 3)] - goals[i].x).powi(2)
                    + (r[robot_col(i, 4)] - goals[i].y).powi(2))
                .sqrt()
            })
            .sum::<f64>()
            / N as f64
    };
    let (d0, d1) = (dist(&rows[0]), dist(rows.last().unwrap()));
    assert!(
        d1 < d0 - 0.3,
        "mean distance to task places {d0:.2} -> {d1:.2}"
    );
    // The GP grows; the loop keeps its deadlines.
    assert!(
        q_late > q_early && q_early > 0,
        "GP size {q_early} -> {q_late}"
    );
    let (t0, m0) = first.expect("controller status");
    let (t1, m1, _) = last.expect("controller status");
    let ticks = t1 - t0;
    assert!(ticks > 300, "ticks {ticks}");
    // A gross-failure guard, not a latency measurement (that is `dcm-bench`'s job): a
    // controller whose ticks routinely overran would stop the team. Measured here: 1-5 misses
    // per ~350 ticks on a loaded 2-core machine; the bound leaves 7x headroom.
    assert!(
        (m1 - m0) * 10 < ticks,
        "deadline misses {} of {ticks}",
        m1 - m0
    );
    eprintln!(
        "e2e run: {t_end:.1} s, min lambda2 {min_l2:.3}, min distance {min_d:.3} m, distance to task places {d0:.2} -> {d1:.2} m, GP {q_early} -> {q_late}, deadline misses {} / {ticks}",
        m1 - m0
    );
}

#[test]
fn killing_ingest_keeps_the_loop_and_a_restart_reloads_the_samples() {
    let _g = lock();
    let mut s = Stack::new("ingest");
    s.start_all();
    let node = DcmNode::new("e2e-ingest", &s.prefix).unwrap();
    let mut status = node.latest::<ControllerStatus>().unwrap();
    let mut model = node.latest::<ModelSnapshot>().unwrap();
    let mut cmds = node.latest::<WheelCommands>().unwrap();
    std::thread::sleep(Duration::from_secs(8));
    let _ = model.poll();
    let q_before = model.get().and_then(|m| m.q().ok()).unwrap_or(0);
    assert!(q_before > 0, "no model before the kill");
    s.kill9("dcm-ingest");
    let _ = status.poll();
    let tick0 = status.get().map_or(0, |st| st.tick);
    std::thread::sleep(Duration::from_secs(3));
    let _ = status.poll();
    let tick1 = status.get().map_or(0, |st| st.tick);
    assert!(
        tick1 >= tick0 + 40,
        "controller stalled without ingest: {tick0} -> {tick1}"
    );
    let _ = cmds.poll();
    let normal = cmds
        .get()
        .is_some_and(|c| c.mode().ok() == Some(CommandMode::Normal));
    assert!(normal, "controller stopped commanding without ingest");
    // Restart: the new ingest replays its log and publishes a model at least as large.
    let seq_before = model.get().map_or(0, |m| m.header.seq);
    s.start("dcm-ingest");
    let q_after = wait_for(Duration::from_secs(20), || {
        let _ = model.poll();
        model
            .get()
            .filter(|m| m.header.seq != seq_before)
            .and_then(|m| m.q().ok())
    })
    .expect("no model from the restarted ingest");
    assert!(
        q_after >= q_before,
        "restarted ingest lost data: {q_before} -> {q_after}"
    );
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    eprintln!(
        "e2e ingest restart: GP {q_before} before kill -9, {q_after} after restart; controller ticks {tick0} -> {tick1} while ingest was down"
    );
}

#[test]
fn killing_the_controller_stops_every_robot_within_250_ms_of_the_last_command() {
    let _g = lock();
    let mut s = Stack::new("ctl");
    s.start_all();
    let node = DcmNode::new("e2e-ctl", &s.prefix).unwrap();
    let mut cmds = node.latest::<WheelCommands>().unwrap();
    let mut states = node.latest::<RobotStates>().unwrap();
    std::thread::sleep(Duration::from_secs(6));
    let moving = |states: &mut dcm_msgs::ports::Latest<RobotStates>| {
        let _ = states.poll();
        states.get().and_then(|m| m.as_slice().ok()).map(|rs| {
            rs.iter()
                .filter(|r| r.v.abs() > 1e-4 || r.w.abs() > 1e-4)
                .count()
        })
    };
    assert!(
        moving(&mut states).unwrap_or(0) > 0,
        "robots not moving before the kill"
    );
    // Track the newest command up to the kill.
    let _ = cmds.poll();
    s.kill9("dcm-controller");
    let _ = cmds.poll();
    let last_cmd = cmds.get().map(|c| c.header.stamp_ns).expect("commands");
    let stopped_at = wait_for(Duration::from_secs(3), || {
        let _ = states.poll();
        let m = states.get()?;
        let rs = m.as_slice().ok()?;
        (rs.len() == N
            && rs
                .iter()
                .all(|r| r.v.abs() < 1e-6 && r.w.abs() < 1e-6 && r.stamp_ns > last_cmd))
        .then(|| rs.iter().map(|r| r.stamp_ns).max().unwrap_or(0))
    })
    .expect("robots never stopped after the controller died");
    let dt_ms = (stopped_at.saturating_sub(last_cmd)) as f64 / 1e6;
    // The bridge stops the robots 250 ms after the last fresh command; what we can observe is
    // the telemetry that shows it: + one bridge period (20 ms) + one telemetry period (50 ms)
    // + one physics tick (10 ms), + 100 ms for one stall of this shared VM (the host takes a
    // vCPU away for up to ~100 ms a few times a minute: `dcm-bench report`'s stall probe) in
    // any of the three processes on the way. A missing gate would show 3 s (the wait) here.
    eprintln!("e2e controller kill: robots stopped {dt_ms:.0} ms after the last command");
    assert!(
        dt_ms <= 250.0 + 20.0 + 50.0 + 10.0 + 100.0,
        "robots stopped {dt_ms:.0} ms after the last command"
    );
    let now = monotonic_ns();
    assert!(now > last_cmd);
    for p in ["dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    eprintln!(
        "e2e controller kill: all robots stopped (observed in telemetry) {dt_ms:.0} ms after the last command"
    );
}

#[test]
fn sigterm_stops_the_robots_and_every_process_exits_zero() {
    let _g = lock();
    let mut s = Stack::new("term");
    s.start_all();
    std::thread::sleep(Duration::from_secs(6));
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(
        s.term("dcm-fleet"),
        Some(0),
        "fleet exit; log:\n{}",
        s.log("dcm-fleet")
    );
    let rows = s.truth();
    let last = rows.last().expect("truth rows");
    for i in 0..N {
        assert_eq!(
            last[robot_col(i, 7)],
            1.0,
            "robot {i} still driving at the end"
        );
    }
    assert!(
        s.log("dcm-bridge").to_lowercase().contains("stop"),
        "bridge log does not mention stopping"
    );
}

/// Polls `status` until its tick has moved past `after`; the tick.
fn status_tick_after(
    status: &mut dcm_msgs::ports::Latest<ControllerStatus>,
    after: u64,
    timeout: Duration,
) -> Option<u64> {
    wait_for(timeout, || {
        let _ = status.poll();
        status.get().map(|st| st.tick).filter(|&t| t > after)
    })
}

#[test]
fn a_second_controller_is_refused_and_the_first_keeps_commanding() {
    let _g = lock();
    let mut s = Stack::new("dup");
    s.start_all();
    let node = DcmNode::new("e2e-dup", &s.prefix).unwrap();
    let mut status = node.latest::<ControllerStatus>().unwrap();
    let mut cmds = node.inbox::<WheelCommands>().unwrap();
    let mut states = node.latest::<RobotStates>().unwrap();
    status_tick_after(&mut status, 20, Duration::from_secs(20))
        .expect("the first controller never ticked");
    std::thread::sleep(Duration::from_secs(2));
    let tick0 = status_tick_after(&mut status, 0, Duration::from_secs(1)).unwrap_or(0);
    let _ = cmds.drain(usize::MAX, |_| {});

    // The second controller, same site and therefore the same prefix.
    let log2 = s.dir.join("dcm-controller-2.log");
    let log = std::fs::File::create(&log2).unwrap();
    let args = ["--site".to_string(), s.site.display().to_string()];
    let mut second = Proc::start(&bins(), "dcm-controller", &args, log).unwrap();
    let t_start = Instant::now();
    // Meanwhile every command must come from the first controller: one unbroken sequence, in
    // normal mode (a second writer would restart the sequence; its shutdown would stop all).
    let mut seqs = vec![];
    let mut modes = vec![];
    let code = wait_for(Duration::from_secs(30), || {
        let _ = cmds.drain(usize::MAX, |c| {
            seqs.push(c.header.seq);
            modes.push(c.mode().ok());
        });
        second
            .child
            .try_wait()
            .ok()
            .flatten()
            .map(|st| st.code().unwrap_or(-1))
    });
    let refused_in = t_start.elapsed();
    let text = std::fs::read_to_string(&log2).unwrap_or_default();
    let Some(code) = code else {
        let _ = second.child.kill();
        panic!("the second controller kept running; log:\n{text}");
    };
    assert_ne!(code, 0, "the second controller exited 0; log:\n{text}");
    let expected = format!("another controller is running on prefix \"{}\"", s.prefix);
    assert!(text.contains(&expected), "no clear error; log:\n{text}");
    let service = format!("{}/dcm/commands", s.prefix);
    assert!(
        text.contains(&service) && text.contains("accepts one publisher"),
        "the error does not name the service; log:\n{text}"
    );
    let first_pid = s.proc("dcm-controller").child.id();
    assert!(
        text.contains(&format!("pid {first_pid}")),
        "the error does not name the running controller (pid {first_pid}); log:\n{text}"
    );

    // The first one is unaffected: it keeps ticking and commanding, robots keep moving.
    // (The inbox holds 2 commands: drain it often.)
    let t_after = Instant::now();
    while t_after.elapsed() < Duration::from_secs(3) {
        let _ = cmds.drain(usize::MAX, |c| {
            seqs.push(c.header.seq);
            modes.push(c.mode().ok());
        });
        std::thread::sleep(Duration::from_millis(5));
    }
    let tick1 = status_tick_after(&mut status, tick0, Duration::from_secs(1)).unwrap_or(0);
    assert!(
        tick1 >= tick0 + 40,
        "the first controller stalled: tick {tick0} -> {tick1}"
    );
    assert!(
        seqs.len() > 40,
        "only {} commands in the window",
        seqs.len()
    );
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "the command sequence was broken: a second writer? {seqs:?}"
    );
    assert!(
        modes.iter().all(|m| *m != Some(CommandMode::ShutdownStop)),
        "a shutdown stop was published while the first controller runs"
    );
    let _ = states.poll();
    let moving = states
        .get()
        .and_then(|m| m.as_slice().ok())
        .map_or(0, |rs| {
            rs.iter()
                .filter(|r| r.v.abs() > 1e-4 || r.w.abs() > 1e-4)
                .count()
        });
    assert!(moving > 0, "robots stopped after the refused start");
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    eprintln!(
        "e2e second controller: refused in {:.2} s (exit {code}), first ticked {tick0} -> {tick1}, {} commands in one sequence",
        refused_in.as_secs_f64(),
        seqs.len()
    );
}

#[test]
fn a_controller_killed_with_sigkill_is_replaced_by_a_restarted_one() {
    let _g = lock();
    let mut s = Stack::new("respawn");
    s.start_all();
    let node = DcmNode::new("e2e-respawn", &s.prefix).unwrap();
    let mut status = node.latest::<ControllerStatus>().unwrap();
    let mut cmds = node.latest::<WheelCommands>().unwrap();
    let mut states = node.latest::<RobotStates>().unwrap();
    status_tick_after(&mut status, 20, Duration::from_secs(20))
        .expect("the first controller never ticked");
    s.kill9("dcm-controller");
    let killed_at = monotonic_ns();
    // Its publisher slot lingers in the single-writer commands service until cleaned up.
    s.start("dcm-controller");
    let t_restart = Instant::now();
    let first_new = wait_for(Duration::from_secs(20), || {
        let _ = cmds.poll();
        cmds.get()
            .filter(|c| c.header.stamp_ns > killed_at && c.mode().ok() == Some(CommandMode::Normal))
            .map(|c| c.header.seq)
    });
    let restarted_log = s.log("dcm-controller");
    let first_new = first_new.unwrap_or_else(|| {
        panic!("no commands from the restarted controller; log:\n{restarted_log}")
    });
    let commanding_after = t_restart.elapsed();
    assert!(
        !restarted_log.contains("another controller is running"),
        "the restart was refused; log:\n{restarted_log}"
    );
    // It keeps publishing, and the robots move on its commands.
    std::thread::sleep(Duration::from_secs(3));
    let _ = cmds.poll();
    let last_seq = cmds.get().map_or(0, |c| c.header.seq);
    assert!(
        last_seq >= first_new + 40,
        "the restarted controller stalled: seq {first_new} -> {last_seq}"
    );
    let moving = wait_for(Duration::from_secs(5), || {
        let _ = states.poll();
        let rs = states.get()?.as_slice().ok()?;
        let n = rs
            .iter()
            .filter(|r| r.stamp_ns > killed_at && (r.v.abs() > 1e-4 || r.w.abs() > 1e-4))
            .count();
        (n > 0).then_some(n)
    });
    assert!(
        moving.is_some(),
        "robots do not move on the restarted controller"
    );
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    eprintln!(
        "e2e controller kill -9 + restart: commanding again {:.2} s after the restart",
        commanding_after.as_secs_f64()
    );
}

/// Graceful degradation (issue 12): robot 2 of 5 falls silent from 8 s to 16 s of simulated
/// time (its uplink is down: no telemetry, no heartbeats). The other four keep moving, no
/// one comes within R_s of the silent robot, the four stay connected among themselves in the
/// true field, and robot 2 rejoins when it speaks again. Oracles: the fleet's own truth
/// record (positions) and the smooth truth evaluated on the four's positions.
#[test]
fn a_silent_robot_is_avoided_and_the_others_go_on_connected() {
    let _g = lock();
    let mut s = Stack::new("silent");
    s.fleet_extra = vec!["--silence".into(), "2@8-16".into()];
    s.start_all();
    std::thread::sleep(Duration::from_secs(24));
    for p in ["dcm-controller", "dcm-bridge", "dcm-ingest", "dcm-fleet"] {
        assert_eq!(s.term(p), Some(0), "{p} exit; log:\n{}", s.log(p));
    }
    let log = s.log("dcm-controller");
    assert!(log.contains("robot 2 is silent"), "controller log:\n{log}");
    assert!(
        log.contains("robot 2 reports again"),
        "controller log:\n{log}"
    );
    let rows = s.truth();
    assert!(rows.len() > 1000, "truth rows: {}", rows.len());
    let world = dcm_fleet::FleetWorld::load(std::path::Path::new(&format!("{ROOT}/data/dcm-rssi")))
        .unwrap();
    let site = dcm_config::Site::load(&s.site).unwrap();
    let eps = site.scenario.data.eps;
    let r_s = site.scenario.control.r_s;
    let goals = site.scenario.goals();
    let point =
        |r: &Vec<f64>, i: usize| dcm_core::Vec2::new(r[robot_col(i, 3)], r[robot_col(i, 4)]);
    // The silence as the controller sees it: from when the bridge calls the state stale
    // (300 ms) to a little after it reports again.
    let during: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] > 8.5 && r[0] < 16.0).collect();
    assert!(
        during.len() > 500,
        "rows during the silence: {}",
        during.len()
    );
    let others = [0usize, 1, 3, 4];
    let mut adj = Vec::new();
    let mut min_to_silent = f64::INFINITY;
    for r in &during {
        let x2 = point(r, 2);
        for &i in &others {
            min_to_silent = min_to_silent.min((point(r, i) - x2).norm());
        }
        let pts: Vec<dcm_core::Vec2> = others.iter().map(|&i| point(r, i)).collect();
        dcm_world::scenario::strong_adjacency(&pts, &world.smooth, eps, &mut adj);
        let l2 = dcm_core::graph::algebraic_connectivity(pts.len(), &adj);
        assert!(l2 > 0.0, "t = {:.2}: the four are disconnected", r[0]);
    }
    assert!(
        min_to_silent >= r_s - 0.02,
        "closest to the silent robot: {min_to_silent}"
    );
    // The silent robot stood (it heard zero commands), the others moved on.
    let (a, b) = (during[0], during[during.len() - 1]);
    assert!(
        (point(a, 2) - point(b, 2)).norm() < 0.05,
        "the silent robot moved"
    );
    let dist = |r: &Vec<f64>| -> f64 {
        others
            .iter()
            .map(|&i| (point(r, i) - goals[i]).norm())
            .sum::<f64>()
            / 4.0
    };
    let moved: f64 = others
        .iter()
        .map(|&i| (point(a, i) - point(b, i)).norm())
        .sum();
    assert!(
        moved > 0.2,
        "the four moved {moved:.2} m in all during the silence"
    );
    eprintln!(
        "e2e silent: the four moved {moved:.2} m, distance to task places {:.2} -> {:.2} m, closest to the silent robot {min_to_silent:.3} m",
        dist(a),
        dist(b)
    );
}
