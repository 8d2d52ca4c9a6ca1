//! The controller over real iceoryx2 shared memory, with a unique service prefix per test and
//! a temporary site file pointing at the shipped paper-5 scenario and DCM-RSSI world:
//! - the library loop on a thread: commands at the configured rate, a stop within
//!   `max_state_age_ms` + one period after the states stop, the last model kept when its
//!   publisher goes away, `ShutdownStop` on shutdown;
//! - the binary as a process: `--check-config`, SIGHUP reload, SIGTERM -> `ShutdownStop`,
//!   exit 0.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::{axle_for, fill_snapshot, trained_gp_at};
use dcm_config::Site;
use dcm_controller::logger::spawn_logger;
use dcm_controller::{Controller, ControllerSetup};
use dcm_core::Vec2;
use dcm_daemon::SdNotify;
use dcm_msgs::ports::{DcmNode, Inbox, Latest, Outbox};
use dcm_msgs::{
    CommandMode, ControllerStatus, ModelSnapshot, RobotState, RobotStates, WheelCommands,
    monotonic_ns, robot_flags,
};
use dcm_world::OccupancyMap;

const PERIOD_MS: u64 = 50;
const MAX_STATE_AGE_MS: u64 = 200;

fn repo() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .canonicalize()
        .unwrap()
}

/// A temporary folder with a site file for the stack `prefix`.
fn temp_site(prefix: &str, controller: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("dcm-controller-test-{prefix}"));
    std::fs::create_dir_all(&dir).unwrap();
    let repo = repo();
    let mut robots = String::new();
    for id in 0..5 {
        robots.push_str(&format!(
            "[[robots]]\nid = {id}\naddr = \"127.0.0.1:{}\"\n",
            47801 + id
        ));
    }
    let text = format!(
        "name = \"ipc-test\"\nscenario = \"{}\"\nworld = \"{}\"\nstate_dir = \"{}\"\n\
         ipc_prefix = \"{prefix}\"\n{robots}\n[controller]\n{controller}\n",
        repo.join("config/paper-5.toml").display(),
        repo.join("data/dcm-rssi").display(),
        dir.join("state").display(),
    );
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

const CONTROLLER: &str =
    "rate_hz = 20.0\ndeadline_ms = 40.0\nmax_state_age_ms = 200\ncommand_validity_ms = 250";

fn load(path: &Path) -> (Site, ControllerSetup) {
    let site = Site::load(path).unwrap();
    let map = OccupancyMap::load_dir(&site.config.world).unwrap();
    let setup = ControllerSetup::from_site(&site, &map).unwrap();
    (site, setup)
}

/// Publishes the team at the scenario's start points (heading 0), stamped now.
fn publish_states(out: &mut Outbox<RobotStates>, starts: &[Vec2]) -> u64 {
    let now = monotonic_ns();
    out.publish_in_place(|m| {
        for (i, p) in starts.iter().enumerate() {
            let pose = axle_for(*p, 0.0);
            m.push(RobotState {
                id: i as u16,
                flags: robot_flags::ALIVE | robot_flags::ENABLED,
                telemetry_seq: 0,
                x: pose.pos.x,
                y: pose.pos.y,
                theta: 0.0,
                v: 0.0,
                w: 0.0,
                stamp_ns: now,
            })?;
        }
        Ok(())
    })
    .unwrap();
    now
}

fn publish_model(out: &mut Outbox<ModelSnapshot>, starts: &[Vec2]) {
    // A small model (~60 points): the test also runs unoptimised, where the GP evaluation
    // is ~50x slower than in release.
    let mut gp = trained_gp_at(starts, 3);
    out.publish_in_place(|m| {
        fill_snapshot(m, &mut gp);
        Ok(())
    })
    .unwrap();
}

/// Every command received so far.
fn drain(inbox: &mut Inbox<WheelCommands>, got: &mut Vec<WheelCommands>) {
    inbox.drain(64, |m| got.push(*m)).unwrap();
}

/// Runs `step` every 10 ms until it returns true or `timeout` passes.
fn until(timeout: Duration, mut step: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if step() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

#[test]
fn library_loop_runs_at_rate_stops_on_stale_states_keeps_the_model_and_shuts_down() {
    let prefix = dcm_msgs::services::unique_prefix("ctl-lib");
    let (dir, path) = temp_site(&prefix, CONTROLLER);
    let (site, setup) = load(&path);
    let starts = site.scenario.starts();
    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&shutdown);
    let thread_prefix = prefix.clone();
    let loop_thread = std::thread::spawn(move || {
        // iceoryx2 ports are not Send: the controller lives on its thread.
        let (log, log_thread) = spawn_logger().unwrap();
        let mut ctl = Controller::new(&setup, &thread_prefix, log, None).unwrap();
        let mut sd = SdNotify::from_env();
        ctl.run(&flag, &mut sd);
        ctl.shutdown(3);
        let counters = (*ctl.tick_core().counters(), ctl.overruns());
        drop(ctl);
        log_thread.join().unwrap();
        counters
    });

    let node = DcmNode::new("ctl-test", &prefix).unwrap();
    let mut states = node.outbox::<RobotStates>().unwrap();
    let mut commands = node.inbox::<WheelCommands>().unwrap();
    let mut status = node.latest::<ControllerStatus>().unwrap();
    // The model comes from its own node, like ingest, so it can "die" on its own.
    let ingest = DcmNode::new("ctl-test-ingest", &prefix).unwrap();
    let mut model = Some(ingest.outbox::<ModelSnapshot>().unwrap());
    if let Some(m) = model.as_mut() {
        publish_model(m, &starts);
    }

    // Phase A: fresh states at 50 Hz; commands flow at 20 Hz.
    let mut got = Vec::new();
    let t0 = Instant::now();
    let mut last_state = 0;
    while t0.elapsed() < Duration::from_millis(2000) {
        // iceoryx2 hands its history (the one model sample) to a subscriber that connected
        // after the publish only when the publisher updates its connections; ingest does so
        // by publishing periodically, this test by updating them (the controller thread
        // creates its ports concurrently with the first publish).
        if let Some(m) = model.as_ref() {
            m.update_connections().unwrap();
        }
        last_state = publish_states(&mut states, &starts);
        drain(&mut commands, &mut got);
        std::thread::sleep(Duration::from_millis(20));
    }
    drain(&mut commands, &mut got);
    let normal: Vec<&WheelCommands> = got
        .iter()
        .filter(|m| m.mode() == Ok(CommandMode::Normal))
        .collect();
    assert!(normal.len() >= 10, "only {} normal commands", normal.len());
    // The rate: over the last second of phase A, one command per period and no drift.
    let window: Vec<u64> = got
        .iter()
        .map(|m| m.header.stamp_ns)
        .filter(|&s| s + 1_000_000_000 >= last_state)
        .collect();
    let span = (window[window.len() - 1] - window[0]) as f64 / (window.len() - 1) as f64;
    println!(
        "phase A: {} commands ({} normal), {} in the last second, mean period {:.2} ms",
        got.len(),
        normal.len(),
        window.len(),
        span * 1e-6
    );
    let gaps: Vec<u64> = window
        .windows(2)
        .map(|w| (w[1] - w[0]) / 1_000_000)
        .collect();
    println!("gaps (ms): {gaps:?}");
    // The rate, not latency: a double-ticking pacer shows 40 ticks or 25 ms gaps, a drifting
    // one a median gap off by several ms. Single late ticks are normal on a loaded machine,
    // and this VM's host also stalls a vCPU for up to ~100 ms a few times a minute (skipping
    // a tick or two), so the count has room below and the period is the median gap.
    assert!((15..=22).contains(&window.len()), "{}", window.len());
    let mut sorted = gaps.clone();
    sorted.sort_unstable();
    let median = sorted[sorted.len() / 2];
    assert!(
        (48..=52).contains(&median),
        "median period {median} ms, gaps {gaps:?}"
    );
    // Sequence numbers are consecutive: no tick was skipped and nothing was lost.
    for w in got.windows(2) {
        assert_eq!(w[1].header.seq, w[0].header.seq + 1);
    }
    let last = normal[normal.len() - 1];
    assert_eq!(last.as_slice().unwrap().len(), 5);
    assert_eq!(last.valid_for_ms, 250);
    status.poll().unwrap();
    let st = status.get().unwrap();
    assert_eq!(st.model_seq, 1, "the published model is in use");
    assert!(st.tick >= 30);

    // Phase B: states stop. The first stop comes once they are older than max_state_age_ms,
    // and at most one period later.
    got.clear();
    let stop = until(Duration::from_secs(2), || {
        drain(&mut commands, &mut got);
        got.iter()
            .any(|m| m.mode() == Ok(CommandMode::FallbackStop))
    });
    assert!(stop, "no FallbackStop after the states stopped");
    // A few more periods, so a lasting stop is told from a one-tick one.
    std::thread::sleep(Duration::from_millis(4 * PERIOD_MS));
    drain(&mut commands, &mut got);
    // The stale-state stop lasts (no new states come); a single tick that overran its
    // deadline on a loaded test machine also publishes FallbackStop, but the next tick is
    // normal again. So the stop that counts starts the final run of stops.
    let is_stop = |m: &&WheelCommands| m.mode() == Ok(CommandMode::FallbackStop);
    let tail = got.iter().rev().take_while(is_stop).count();
    assert!(tail > 0, "the last command is not a stop");
    let first_stop = &got[got.len() - tail];
    let after_ms = (first_stop.header.stamp_ns - last_state) as f64 * 1e-6;
    println!("phase B: FallbackStop {after_ms:.1} ms after the last state");
    assert!(after_ms > MAX_STATE_AGE_MS as f64, "{after_ms}");
    // + one period, + the tick's own work before publishing.
    assert!(
        after_ms <= (MAX_STATE_AGE_MS + PERIOD_MS) as f64 + 15.0,
        "{after_ms}"
    );
    assert!(
        first_stop
            .as_slice()
            .unwrap()
            .iter()
            .all(|c| c.left == 0 && c.right == 0)
    );

    // Phase C: "ingest dies" (its publisher and node go away); states come back. The loop
    // keeps the last model and commands resume.
    drop(model.take());
    drop(ingest);
    got.clear();
    let resumed = until(Duration::from_secs(3), || {
        publish_states(&mut states, &starts);
        drain(&mut commands, &mut got);
        got.iter()
            .filter(|m| m.mode() == Ok(CommandMode::Normal))
            .count()
            >= 5
    });
    assert!(resumed, "commands did not resume");
    status.poll().unwrap();
    assert_eq!(status.get().unwrap().model_seq, 1, "last model kept");

    // Phase D: shutdown -> ShutdownStop.
    shutdown.store(true, Ordering::Relaxed);
    got.clear();
    let stopped = until(Duration::from_secs(2), || {
        drain(&mut commands, &mut got);
        got.iter()
            .any(|m| m.mode() == Ok(CommandMode::ShutdownStop))
    });
    assert!(stopped, "no ShutdownStop");
    let counters = loop_thread.join().unwrap();
    println!("counters: {counters:?}");
    assert!(counters.0.stale_states > 0);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn binary_checks_config_reloads_and_stops_the_team_on_sigterm() {
    let bin = env!("CARGO_BIN_EXE_dcm-controller");
    let prefix = dcm_msgs::services::unique_prefix("ctl-bin");
    let (dir, path) = temp_site(&prefix, CONTROLLER);

    // --check-config: ok, and a broken site fails naming the key.
    let ok = Command::new(bin)
        .args(["--site", path.to_str().unwrap(), "--check-config"])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("ok"));
    let (_, bad) = temp_site(
        &format!("{prefix}-bad"),
        "rate_hz = 20.0\ndeadline_ms = 90.0",
    );
    let out = Command::new(bin)
        .args(["--site", bad.to_str().unwrap(), "--check-config"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.deadline_ms"));

    // Run it.
    let log_path = dir.join("controller.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = Command::new(bin)
        .args(["--site", path.to_str().unwrap()])
        .env("RUST_LOG", "info")
        .env_remove("NOTIFY_SOCKET")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    let site = Site::load(&path).unwrap();
    let starts = site.scenario.starts();
    let node = DcmNode::new("ctl-bin-test", &prefix).unwrap();
    let mut states = node.outbox::<RobotStates>().unwrap();
    let mut commands = node.inbox::<WheelCommands>().unwrap();
    let mut status: Latest<ControllerStatus> = node.latest().unwrap();
    let mut got = Vec::new();
    let normal = until(Duration::from_secs(20), || {
        publish_states(&mut states, &starts);
        drain(&mut commands, &mut got);
        got.iter()
            .filter(|m| m.mode() == Ok(CommandMode::Normal))
            .count()
            >= 5
    });
    assert!(normal, "the binary sent no normal commands");
    // Run long enough for a per-second summary line.
    let t_run = Instant::now();
    while t_run.elapsed() < Duration::from_millis(1500) {
        publish_states(&mut states, &starts);
        drain(&mut commands, &mut got);
        std::thread::sleep(Duration::from_millis(20));
    }
    status.poll().unwrap();
    assert!(status.get().is_some());

    // SIGHUP: the reload thread re-reads the (unchanged) site and the loop applies it.
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    // SAFETY: plain kill(2) on our child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGHUP) }, 0);
    let reloaded = until(Duration::from_secs(5), || {
        publish_states(&mut states, &starts);
        drain(&mut commands, &mut got);
        std::fs::read_to_string(&log_path).is_ok_and(|t| t.contains("reload applied"))
    });
    assert!(reloaded, "{}", std::fs::read_to_string(&log_path).unwrap());

    // SIGTERM: ShutdownStop published, exit 0.
    got.clear();
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let t0 = Instant::now();
    let code = loop {
        drain(&mut commands, &mut got);
        if let Some(code) = child.try_wait().unwrap() {
            break code;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "did not exit");
        std::thread::sleep(Duration::from_millis(5));
    };
    drain(&mut commands, &mut got);
    let text = std::fs::read_to_string(&log_path).unwrap();
    assert!(code.success(), "exit {code:?}\n{text}");
    let shutdown_stops = got
        .iter()
        .filter(|m| m.mode() == Ok(CommandMode::ShutdownStop))
        .count();
    assert!(shutdown_stops >= 1, "no ShutdownStop\n{text}");
    let last = got.last().unwrap();
    assert_eq!(last.mode(), Ok(CommandMode::ShutdownStop));
    assert!(
        last.as_slice()
            .unwrap()
            .iter()
            .all(|c| c.left == 0 && c.right == 0)
    );
    assert!(text.contains("Hz |"), "a summary line was logged:\n{text}");
    println!("{text}");
    let _ = std::fs::remove_dir_all(dir);
}
