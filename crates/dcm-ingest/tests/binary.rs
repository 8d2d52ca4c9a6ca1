//! The `dcm-ingest` binary as a process: `--check-config`, SIGKILL and restart (same model from
//! the log), SIGTERM exits 0 with the log synced, an incompatible log refused.

mod common;

use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use common::*;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{ModelSnapshot, monotonic_ns};

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        // Only when a test failed before the process exited.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn command(site: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dcm-ingest"));
    c.arg("--site")
        .arg(site)
        .args(extra)
        .env("RUST_LOG", "info");
    c
}

fn spawn(stack: &Stack, extra: &[&str], log_name: &str) -> Guard {
    let log = std::fs::File::create(stack.dir.path().join(log_name)).unwrap();
    let child = command(&stack.site_path, extra)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn dcm-ingest");
    Guard(child)
}

fn signal(child: &Child, sig: i32) {
    let pid = i32::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0);
}

fn wait_exit(child: &mut Child, limit: Duration) -> ExitStatus {
    let end = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < end,
            "dcm-ingest did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr_of(stack: &Stack, name: &str) -> String {
    std::fs::read_to_string(stack.dir.path().join(name)).unwrap_or_default()
}

#[test]
fn check_config_validates_and_exits() {
    let stack = Stack::new("ingest-check");
    let out: Output = command(&stack.site_path, &["--check-config"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(": ok:") && stdout.contains("5 robots"),
        "{stdout}"
    );
    // Nothing was started: no state written.
    assert!(!stack.log_path().exists());
    let bad = command(&stack.dir.path().join("missing.toml"), &["--check-config"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
}

#[test]
fn sigkill_and_restart_publish_the_same_model_and_sigterm_exits_0() {
    let stack = Stack::new("ingest-bin");
    let site = stack.site();
    let ctl = DcmNode::new("test-controller", &stack.prefix).unwrap();
    let mut latest = ctl.latest::<ModelSnapshot>().unwrap();
    let mut bridge = Bridge::new(&stack.prefix);

    let mut g = spawn(&stack, &[], "run1.log");
    wait_model(&mut latest, Duration::from_secs(30), |_| true)
        .unwrap_or_else(|| panic!("first model; stderr:\n{}", stderr_of(&stack, "run1.log")));
    bridge.publish_poses(0, 400);
    let sent = bridge.publish_readings(50, 12, 0);
    let n_acc = accepted(&site, &sent);
    let model = wait_model(&mut latest, Duration::from_secs(30), |m| {
        m.samples_total == n_acc
    })
    .unwrap_or_else(|| panic!("full model; stderr:\n{}", stderr_of(&stack, "run1.log")));
    assert_matches_oracle(&model, &mut oracle(&site, &sent), &queries(&sent));
    // Flushes happen at least every 200 ms; then die without any clean-up.
    std::thread::sleep(Duration::from_millis(600));
    g.0.kill().unwrap();
    let status = wait_exit(&mut g.0, Duration::from_secs(10));
    assert!(!status.success());
    let len = std::fs::metadata(stack.log_path()).unwrap().len();
    assert_eq!(
        len,
        40 + 56 * n_acc,
        "every accepted sample reached the file"
    );

    let t_restart = monotonic_ns();
    let mut g = spawn(&stack, &[], "run2.log");
    let after = wait_model(&mut latest, Duration::from_secs(30), |m| {
        m.header.stamp_ns > t_restart
    })
    .unwrap_or_else(|| {
        panic!(
            "model after restart; stderr:\n{}",
            stderr_of(&stack, "run2.log")
        )
    });
    assert_eq!(after.x.len(), model.x.len(), "same q");
    assert_eq!(after.x, model.x, "same inputs");
    assert_eq!(after.alpha, model.alpha);
    assert_eq!(after.samples_total, model.samples_total);

    signal(&g.0, libc::SIGTERM);
    let status = wait_exit(&mut g.0, Duration::from_secs(10));
    assert!(status.success(), "SIGTERM exit: {status:?}");
    let err = stderr_of(&stack, "run2.log");
    assert!(err.contains("sample log replayed"), "{err}");
    assert!(err.contains("shutting down"), "{err}");
    assert_eq!(std::fs::metadata(stack.log_path()).unwrap().len(), len);
}

#[test]
fn an_incompatible_log_is_refused_unless_discarded() {
    let stack = Stack::new("ingest-refuse");
    let state = stack.dir.path().join("state");
    std::fs::create_dir_all(&state).unwrap();
    std::fs::write(stack.log_path(), [7u8; 100]).unwrap();
    let out = command(&stack.site_path, &[]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--discard-state"), "{err}");
    assert_eq!(std::fs::read(stack.log_path()).unwrap(), vec![7u8; 100]);

    let ctl = DcmNode::new("test-controller", &stack.prefix).unwrap();
    let mut latest = ctl.latest::<ModelSnapshot>().unwrap();
    let mut g = spawn(&stack, &["--discard-state"], "run.log");
    wait_model(&mut latest, Duration::from_secs(30), |_| true)
        .unwrap_or_else(|| panic!("model; stderr:\n{}", stderr_of(&stack, "run.log")));
    signal(&g.0, libc::SIGINT);
    assert!(wait_exit(&mut g.0, Duration::from_secs(10)).success());
    let aside: Vec<_> = std::fs::read_dir(&state)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("discarded"))
        .collect();
    assert_eq!(aside.len(), 1);
    assert_eq!(std::fs::read(aside[0].path()).unwrap(), vec![7u8; 100]);
    assert_eq!(std::fs::metadata(stack.log_path()).unwrap().len(), 40);
}
