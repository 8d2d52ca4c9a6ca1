//! Tick time at n = 5 on the shipped paper-5 site (256 obstacle spheres), for GP snapshots of
//! several sizes: the pure core and the whole IPC tick. A measurement, not a check; run with
//! `cargo test --release -p dcm-controller --test timing -- --ignored --nocapture`.

mod common;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use common::{axle_for, fill_snapshot, gp_params, readings};
use dcm_config::Site;
use dcm_controller::logger::LogSender;
use dcm_controller::model::ModelSlot;
use dcm_controller::readings::ReadingTable;
use dcm_controller::{Controller, ControllerSetup, Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp::{GpParams, OnlineGp};
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{
    CommandMode, MAX_GP_POINTS, ModelSnapshot, RobotState, RobotStates, RssiBatch, monotonic_ns,
    robot_flags,
};
use dcm_world::OccupancyMap;

fn site() -> (Site, ControllerSetup) {
    let path = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/site.toml"
    ));
    let site = Site::load(&path).unwrap();
    let map = OccupancyMap::load_dir(&site.config.world).unwrap();
    let setup = ControllerSetup::from_site(&site, &map).unwrap();
    (site, setup)
}

/// A GP with about `q` points spread around the team's start points.
fn gp_of(starts: &[Vec2], q: usize) -> OnlineGp {
    let mut gp = OnlineGp::new(
        GpParams {
            budget: q.max(1),
            merge_radius: 0.0,
            ..gp_params()
        },
        16,
    )
    .unwrap();
    let n = starts.len();
    let mut k = 0usize;
    while gp.len() < q {
        let (a, b) = (k % n, (k / n + 1 + k % n) % n);
        k += 1;
        if a == b {
            continue;
        }
        let t = k as f64 * 0.37;
        let xa = starts[a] + 0.3 * Vec2::new(t.cos(), (1.7 * t).sin());
        let xb = starts[b] + 0.3 * Vec2::new((0.9 * t).sin(), (1.3 * t).cos());
        gp.add([xa.x, xa.y, xb.x, xb.y], 12.0 - 10.0 * (xa - xb).norm())
            .unwrap();
    }
    gp.refresh();
    gp
}

fn states_at(starts: &[Vec2], stamp: u64) -> Vec<RobotState> {
    starts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let pose = axle_for(*p, 0.4 * i as f64);
            RobotState {
                id: i as u16,
                flags: robot_flags::ALIVE,
                telemetry_seq: 0,
                x: pose.pos.x,
                y: pose.pos.y,
                theta: pose.theta,
                v: 0.0,
                w: 0.0,
                stamp_ns: stamp,
            }
        })
        .collect()
}

fn pct(v: &mut [u32]) -> (u32, u32, u32) {
    v.sort_unstable();
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (at(0.5), at(0.99), v[v.len() - 1])
}

#[test]
#[ignore = "measurement; run in release with --ignored --nocapture"]
fn tick_time_at_five_robots() {
    let (site, mut setup) = site();
    setup.spec.task.warmup_s = 0.0;
    let starts = site.scenario.starts();
    println!(
        "n = {}, {} obstacle spheres, release = {}",
        setup.n(),
        setup.obstacles.len(),
        !cfg!(debug_assertions)
    );
    for q in [0usize, 100, 500, 1000] {
        let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(setup.spec.eps, MAX_GP_POINTS);
        if q > 0 {
            let mut gp = gp_of(&starts, q);
            let mut m = ModelSnapshot::boxed();
            fill_snapshot(&mut m, &mut gp);
            m.eps = setup.spec.eps;
            m.header = dcm_msgs::Header::new(1, 1);
            let t = Instant::now();
            let _ = slot.offer(m);
            println!("  q = {q}: snapshot check {:?}", t.elapsed());
        }
        let mut tick = Tick::new(&setup);
        let mut out = TickOutput::new(&setup.ids);
        let mut table = ReadingTable::new(&setup.ids);
        let mut times = vec![];
        let mut links = vec![];
        let mut qp = vec![];
        for k in 0..600u64 {
            let now = 1_000_000_000 + k * 50_000_000;
            let mut rs = readings(now);
            for r in &mut rs {
                r.rssi_db = -15.0;
            }
            table.ingest(&rs, now, 100_000_000);
            let st = states_at(&starts, now);
            let input = TickInput {
                now_ns: now,
                started: Instant::now(),
                states: Some(&st),
                model: slot.view(),
                readings: &table,
                goals: &setup.goals,
            };
            tick.run(&input, &mut out);
            if k >= 100 {
                times.push(out.work_us);
                links.push((out.times.links * 1e6) as u32);
                qp.push((out.times.qp * 1e6) as u32);
            }
        }
        let (p50, p99, max) = pct(&mut times);
        let (l50, _, _) = pct(&mut links);
        let (q50, _, _) = pct(&mut qp);
        println!(
            "  core tick, q = {q:4}: p50 {p50} us, p99 {p99} us, max {max} us (links p50 {l50} us, rows+QP p50 {q50} us), last outcome {:?}, rows {:?}",
            out.qp, out.rows
        );
    }

    // The whole IPC tick (poll + core + publish) with a 500-point model.
    let prefix = dcm_msgs::services::unique_prefix("ctl-timing");
    let mut ctl = Controller::new(&setup, &prefix, LogSender::disabled(), None).unwrap();
    let node = DcmNode::new("timing-test", &prefix).unwrap();
    let mut states_out = node.outbox::<RobotStates>().unwrap();
    let mut model_out = node.outbox::<ModelSnapshot>().unwrap();
    let mut rssi_out = node.outbox::<RssiBatch>().unwrap();
    let mut gp = gp_of(&starts, 500);
    model_out
        .publish_in_place(|m| {
            fill_snapshot(m, &mut gp);
            m.eps = setup.spec.eps;
            Ok(())
        })
        .unwrap();
    let mut total = vec![];
    let mut poll = vec![];
    let mut publish = vec![];
    for k in 0..400 {
        let now = monotonic_ns();
        states_out
            .publish_in_place(|m| {
                for r in states_at(&starts, now) {
                    m.push(r)?;
                }
                Ok(())
            })
            .unwrap();
        rssi_out
            .publish_in_place(|m| {
                for mut r in readings(now) {
                    r.rssi_db = -15.0;
                    m.push(r)?;
                }
                Ok(())
            })
            .unwrap();
        let out = ctl.tick_once();
        if out.mode != CommandMode::Normal {
            println!("  tick {k}: {:?} ({:?})", out.mode, out.stop);
        }
        if k >= 50 {
            let t = ctl.times();
            total.push(t.total_us);
            poll.push(t.poll_us);
            publish.push(t.publish_us);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (p50, p99, max) = pct(&mut total);
    println!(
        "  IPC tick, q = 500: p50 {p50} us, p99 {p99} us, max {max} us (poll p50 {} us, publish p50 {} us)",
        pct(&mut poll).0,
        pct(&mut publish).0
    );
}
