//! The ingest loop (library call on a thread) against a fake bridge and a fake controller over
//! real iceoryx2 services with a unique prefix: the published model equals a GP built directly
//! from the same readings, and a restart publishes the same model.

mod common;

use std::thread::JoinHandle;
use std::time::Duration;

use common::*;
use dcm_core::link::BarrierForm;
use dcm_daemon::{FlagLifecycle, Lifecycle};
use dcm_ingest::pairing::DropReason;
use dcm_ingest::{IngestError, RunOptions, RunReport, run};
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{BarrierKind, ModelSnapshot, monotonic_ns};

fn spawn(stack: &Stack) -> (FlagLifecycle, JoinHandle<Result<RunReport, IngestError>>) {
    let site = stack.site();
    let stop = FlagLifecycle::new();
    let mut life = stop.clone();
    let h = std::thread::spawn(move || run(&site, &RunOptions::default(), &mut life));
    (stop, h)
}

#[test]
fn learns_from_published_readings_and_a_restart_publishes_the_same_model() {
    let stack = Stack::new("ingest-ipc");
    let site = stack.site();
    let ctl = DcmNode::new("test-controller", &stack.prefix).unwrap();
    let mut latest = ctl.latest::<ModelSnapshot>().unwrap();
    let mut bridge = Bridge::new(&stack.prefix);

    let (stop, h) = spawn(&stack);
    // The first snapshot (empty model) means the ports are up.
    let first = wait_model(&mut latest, Duration::from_secs(20), |_| true).expect("first model");
    assert_eq!(first.x.len(), 0);
    assert_eq!(first.samples_total, 0);

    bridge.publish_poses(0, 400);
    let sent = bridge.publish_readings(50, 12, 0);
    let n_acc = accepted(&site, &sent);
    assert!(n_acc > 150, "{n_acc}");
    let model = wait_model(&mut latest, Duration::from_secs(20), |m| {
        m.samples_total == n_acc
    })
    .expect("model with every accepted reading");

    // Scenario parameters.
    let sc = &site.scenario;
    assert_eq!(model.sigma_f, sc.gp.sigma_f);
    assert_eq!(model.length, sc.gp.length);
    assert_eq!(model.eps, sc.data.eps);
    assert_eq!(model.kind, BarrierKind::Lcb as u32);
    let BarrierForm::Lcb { beta, margin } = sc.barrier else {
        panic!("the shipped scenario uses the lcb barrier");
    };
    assert_eq!((model.beta, model.margin), (beta, margin));

    // The oracle: a GP fed the same readings at hand-computed control points.
    let mut gp = oracle(&site, &sent);
    assert!(gp.len() > 10, "{}", gp.len());
    let qs = queries(&sent);
    assert_matches_oracle(&model, &mut gp, &qs);

    stop.request_shutdown();
    let report = h.join().unwrap().unwrap();
    let s = report.stats;
    assert_eq!(s.loop_.samples_received, sent.len() as u64 + 3);
    assert_eq!(s.loop_.batches_lost, 0);
    assert_eq!(s.pairing.dropped_for(DropReason::UnknownRobot), 1);
    assert_eq!(s.pairing.dropped_for(DropReason::SameRobot), 1);
    assert_eq!(s.pairing.dropped_for(DropReason::TooOld), 1);
    assert_eq!(s.pairing.dropped_total(), 3);
    assert_eq!(s.pairing.paired(), sent.len() as u64);
    assert_eq!(s.accepted, n_acc);
    assert_eq!(s.learn.below_psi, sent.len() as u64 - n_acc);
    assert_eq!(s.log.written, n_acc);
    assert_eq!(s.gp_errors, 0);
    let len = std::fs::metadata(stack.log_path()).unwrap().len();
    assert_eq!(len, 40 + 56 * n_acc);

    // Restart: the first snapshot after the replay is the same model.
    let t_restart = monotonic_ns();
    let (stop, h) = spawn(&stack);
    let after = wait_model(&mut latest, Duration::from_secs(20), |m| {
        m.header.stamp_ns > t_restart
    })
    .expect("model after restart");
    assert_eq!(after.x, model.x, "same inputs");
    assert_eq!(after.alpha, model.alpha, "same alpha");
    assert_eq!(after.chol, model.chol, "same factor");
    assert_eq!(after.samples_total, model.samples_total);

    // It keeps learning after the restart (its pose history starts empty: new poses first).
    bridge.publish_poses(420, 600);
    let more = bridge.publish_readings(450, 2, 10_000);
    let mut all = sent.clone();
    all.extend_from_slice(&more);
    let n_all = accepted(&site, &all);
    let model2 = wait_model(&mut latest, Duration::from_secs(20), |m| {
        m.samples_total == n_all
    })
    .expect("model after more readings");
    assert_matches_oracle(&model2, &mut oracle(&site, &all), &queries(&all));
    stop.request_shutdown();
    let report = h.join().unwrap().unwrap();
    assert_eq!(report.load.records(), n_acc);
    assert_eq!(report.stats.replayed, n_acc);
}

#[test]
fn readings_ahead_of_the_poses_wait_for_them() {
    // This test stamps its data up to 150 ms ahead of "now" (below), so the site admits
    // stamps up to 1 s in the future (the bound); the future gate itself is tested in gates.rs.
    let stack = Stack::with_plausibility("ingest-hold", "max_future_ms = 1000\n");
    let site = stack.site();
    let ctl = DcmNode::new("test-controller", &stack.prefix).unwrap();
    let mut latest = ctl.latest::<ModelSnapshot>().unwrap();
    let mut bridge = Bridge::new(&stack.prefix);
    let (stop, h) = spawn(&stack);
    wait_model(&mut latest, Duration::from_secs(20), |_| true).expect("first model");
    // Poses up to 100 ms, readings at 110 ms: held until the poses at 120 ms arrive. Stamps
    // are ~50 ms in the future when the readings go out, so the hold timeout (100 ms after
    // the stamp) is far enough away.
    bridge.base = monotonic_ns() - 10 * MS;
    bridge.publish_poses(0, 100);
    let sent = bridge.publish_readings(110, 1, 1);
    std::thread::sleep(Duration::from_millis(20));
    bridge.publish_poses(120, 160);
    let n_acc = accepted(&site, &sent);
    let model = wait_model(&mut latest, Duration::from_secs(20), |m| {
        m.samples_total == n_acc
    })
    .expect("model");
    assert_matches_oracle(&model, &mut oracle(&site, &sent), &queries(&sent));
    stop.request_shutdown();
    let s = h.join().unwrap().unwrap().stats;
    assert_eq!(s.pairing.held, sent.len() as u64);
    assert_eq!(s.pairing.paired_late, sent.len() as u64);
}

#[test]
fn one_loop_takes_at_most_the_cap_and_leaves_the_rest_queued() {
    use dcm_ingest::Ingest;
    let stack = Stack::new("ingest-cap");
    let site = stack.site();
    let mut bridge = Bridge::new(&stack.prefix);
    let opts = RunOptions {
        max_samples_per_loop: 20,
        ..RunOptions::default()
    };
    // Driven step by step on this thread.
    let mut ingest = Ingest::start(&site, &opts).unwrap();
    // Nobody drains the 2-deep pose queue while this thread publishes: step after each.
    for t in (0..=200).step_by(20) {
        bridge.publish_poses(t, t);
        ingest.step();
    }
    // Five batches of 20 readings (23 in the first, with the bad ones).
    let sent = bridge.publish_readings(50, 5, 0);
    assert!(ingest.step(), "stopped at the cap");
    let s = ingest.stats();
    assert_eq!(s.loop_.batches, 1, "a batch of 23 reaches the cap of 20");
    assert_eq!(s.loop_.samples_received, 23);
    let mut steps = 1;
    while ingest.step() {
        steps += 1;
        assert!(steps < 10);
    }
    let s = ingest.stats();
    assert_eq!(s.loop_.batches, 5);
    assert_eq!(s.loop_.samples_received, sent.len() as u64 + 3);
    assert_eq!(s.accepted, accepted(&site, &sent));
    // Every batch reached the cap (the last one too, although nothing was left).
    assert_eq!(s.loop_.capped_loops, 5);
    let report = ingest.finish().unwrap();
    assert_eq!(report.stats.log.written, accepted(&site, &sent));
}
