//! `dcm-stack run` with its monitor: the run writes `run.mcap`, which read back with the
//! `mcap` reader holds every topic with the counts the stack's own sequence numbers and tick
//! counter say it sent (nothing lost), in time order; during the run a WebSocket client
//! speaking the Foxglove protocol receives the robots' poses from the live view; replaying the
//! recording through the controller's tick reproduces its commands.

mod common;
use common::ROOT;
use dcm_record::foxglove::messages::{Grid, PosesInFrame, SceneUpdate};
use dcm_record::reader::read_parts;
use dcm_record::topics::{self, Commands, States, Status};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

const N: usize = 5;

fn bins() -> PathBuf {
    common::built_bins(&[
        "dcm-stack",
        "dcm-monitor",
        "dcm-ingest",
        "dcm-controller",
        "dcm-bridge",
        "dcm-fleet",
    ])
}

#[test]
fn stack_run_records_every_topic_and_serves_the_live_view() {
    let bins = bins();
    let dir = std::env::temp_dir().join(format!("dcm-monitor-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = dcm_msgs::services::unique_prefix("mon");
    let base = common::free_udp_block(N as u16 + 1, 3);
    let port = common::free_tcp_port();
    let mut site = common::loopback_site(
        "monitor-e2e",
        &dir,
        &prefix,
        base + 1,
        N,
        std::net::SocketAddr::from(([127, 0, 0, 1], base)),
    );
    site.push_str(&format!("[monitor]\nws_listen = \"127.0.0.1:{port}\"\n"));
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let starts = dcm_config::Site::load(&site_path)
        .unwrap()
        .scenario
        .starts();
    let out = dir.join("out");
    let duration_s = 14.0;
    let mut stack = Command::new(bins.join("dcm-stack"))
        .current_dir(ROOT)
        .env_remove("CARGO")
        .args(["run", "--site"])
        .arg(&site_path)
        .args(["--duration-s", &duration_s.to_string(), "--out"])
        .arg(&out)
        .stdout(std::fs::File::create(dir.join("stack.log")).unwrap())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap();
    // A failing assertion must not leave the stack running: SIGTERM makes dcm-stack stop
    // its processes in order.
    struct Term(u32);
    impl Drop for Term {
        fn drop(&mut self) {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(self.0 as i32, libc::SIGTERM) };
        }
    }
    let _term = Term(stack.id());

    // The live view during the run: the robots where the team starts (it waits 2 s, then
    // moves at most 0.2 m/s).
    let live = common::live_poses(port, N, 60, Duration::from_secs(20));
    assert!(
        live.len() >= 20,
        "{} poses messages from the live view",
        live.len()
    );
    for w in live.windows(2) {
        assert!(w[1].0 >= w[0].0, "live log times go back");
    }
    // Only robots heard from are shown; once all are, every pose is near its start.
    let (_, first) = live
        .iter()
        .find(|(_, p)| p.poses.len() == N)
        .expect("a live poses message with every robot");
    for (p, s) in first.poses.iter().zip(&starts) {
        let q = p.position.unwrap();
        // The axle is 0.05 m behind the control point the scenario's start is.
        let d = (q.x - s.x).hypot(q.y - s.y);
        assert!(d < 1.0, "live pose {q:?} is {d} m from the start {s:?}");
    }

    let st = stack.wait().unwrap();
    assert!(
        st.success(),
        "dcm-stack run failed: {}",
        std::fs::read_to_string(dir.join("stack.log")).unwrap_or_default()
    );

    let rec = read_parts(&out.join("run.mcap")).unwrap();
    let c = rec.counts();
    for t in [
        topics::TF,
        topics::ROBOTS,
        topics::SCENE,
        topics::LOG,
        topics::STATUS,
        topics::TREE,
        topics::READINGS,
        topics::SETUP,
        topics::MODEL,
        topics::COMMANDS,
        topics::STATES,
    ] {
        assert!(c.get(t).copied().unwrap_or(0) > 0, "{t} missing: {c:?}");
    }
    assert_eq!(
        rec.summary_counts, c,
        "the file's summary disagrees with its messages"
    );
    // One pose message and one frame message per states message, and no states message lost:
    // the bridge's sequence numbers are consecutive.
    let states: Vec<States> = rec
        .topic(topics::STATES)
        .map(|m| m.json().unwrap())
        .collect();
    let heard = states
        .iter()
        .filter(|s| {
            s.robots
                .iter()
                .any(|r| r.flags & dcm_msgs::robot_flags::ALIVE != 0)
        })
        .count() as u64;
    assert_eq!(c[topics::TF], states.len() as u64);
    assert_eq!(c[topics::ROBOTS], states.len() as u64);
    assert!(heard > states.len() as u64 / 2);
    for w in states.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "a states message was lost");
        assert!(w[1].t_ns >= w[0].t_ns);
    }
    // The bridge publishes at 50 Hz for about the run's duration.
    let n_states = states.len() as f64;
    assert!(
        n_states > 40.0 * (duration_s - 4.0) && n_states < 50.0 * (duration_s + 4.0),
        "{n_states} states"
    );
    // One status, tree and scene per controller tick, every tick.
    let status: Vec<Status> = rec
        .topic(topics::STATUS)
        .map(|m| m.json().unwrap())
        .collect();
    assert_eq!(c[topics::TREE], status.len() as u64);
    assert_eq!(c[topics::SCENE], status.len() as u64);
    for w in status.windows(2) {
        // The shutdown status repeats the last tick's counters.
        if w[1].outcome == "shutdown" {
            assert_eq!(w[1].tick, w[0].tick);
        } else {
            assert_eq!(w[1].tick, w[0].tick + 1, "a status was lost");
            assert!(w[1].t_ns > w[0].t_ns);
        }
    }
    assert_eq!(status.last().unwrap().outcome, "shutdown");
    // Commands: one per tick (the same publisher, same loop), consecutive.
    let cmds: Vec<Commands> = rec
        .topic(topics::COMMANDS)
        .map(|m| m.json().unwrap())
        .collect();
    for w in cmds.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "a commands message was lost");
    }
    assert!((cmds.len() as i64 - status.len() as i64).abs() <= 2);
    assert_eq!(cmds.last().unwrap().mode, "shutdown_stop");
    // Solved ticks carry a finite perturbation and the tree spans the team.
    let solved: Vec<&Status> = status.iter().filter(|s| s.outcome == "solved").collect();
    let mut outcomes = std::collections::BTreeMap::<&str, usize>::new();
    for s in &status {
        *outcomes.entry(s.outcome.as_str()).or_default() += 1;
    }
    // Before the first states and snapshot arrive (the start-up, longer on a loaded
    // machine) the ticks have no input; from then on most are solved.
    let started = status
        .iter()
        .filter(|s| s.outcome != "shutdown")
        .skip_while(|s| s.outcome == "no_input")
        .count();
    assert!(
        solved.len() as f64 > 0.8 * started as f64 && started as f64 > 0.5 * status.len() as f64,
        "outcomes {outcomes:?}"
    );
    assert!(
        solved
            .iter()
            .all(|s| s.perturbation.is_some_and(f64::is_finite))
    );
    let last_scene: SceneUpdate = rec.topic(topics::SCENE).last().unwrap().proto().unwrap();
    let tree = last_scene.entities.iter().find(|e| e.id == "tree").unwrap();
    assert_eq!(tree.lines[0].points.len(), 2 * (N - 1));
    // Model snapshots: each new one once, seq increasing, about 2 Hz.
    let models = c[topics::MODEL] as f64;
    assert!(
        models > 2.0 * (duration_s - 5.0) && models < 2.0 * (duration_s + 3.0),
        "{models} models"
    );
    let mut last_seq = 0;
    for m in rec.topic(topics::MODEL) {
        let s = dcm_record::snapshot::decode(&m.data).unwrap();
        assert!(s.seq > last_seq);
        last_seq = s.seq;
        assert_eq!(s.alpha.len(), s.x.len());
    }
    // The replay through the controller's own tick reproduces the commands and trees of
    // every tick from the first, bit for bit: each status pins the states, the snapshot and
    // the RSSI batches (by seq) the tick used, and a tick the controller stopped by a clock
    // (its deadline, its QP's time limit: the status's `clock_stop`) is stopped in the
    // replay too.
    let site = dcm_config::Site::load(&site_path).unwrap();
    let r = dcm_sim::replay_stack::replay_stack(&rec, &site).unwrap();
    assert_eq!(r.first_tick, 1, "{r:?}");
    assert_eq!((r.missing_inputs, r.unpaired), (0, 0), "{r:?}");
    let ticks = status.iter().filter(|s| s.outcome != "shutdown").count();
    assert_eq!(r.ticks, ticks, "{r:?}");
    assert!(r.readings_pinned, "{r:?}");
    assert_eq!((r.readings_unpinned, r.racing), (0, 0), "{r:?}");
    assert_eq!((r.identical, r.differing), (r.ticks, 0), "{r:?}");
    assert!(r.explained());
    // Without the snapshots the same replay differs (the comparison can fail).
    let mut no_model = rec.clone();
    no_model.messages.retain(|m| m.topic != topics::MODEL);
    let r = dcm_sim::replay_stack::replay_stack(&no_model, &site).unwrap();
    assert!(
        r.missing_inputs > 0 && r.differing > 0 && !r.explained(),
        "{r:?}"
    );
    println!("{r:?}");

    // The learned map around robot 0 (`monitor.map_hz` 1): at most one grid per second of
    // the run, and each grid's cells equal the GP of the newest snapshot logged before the
    // grid's stamp, evaluated directly (its own posterior and barrier) for robot 0's control
    // point in the `/robots` message of that stamp.
    let maps: Vec<Grid> = rec.topic(topics::MAP).map(|m| m.proto().unwrap()).collect();
    assert!(
        !maps.is_empty() && maps.len() as f64 <= duration_s + 2.0,
        "{} maps",
        maps.len()
    );
    let models: Vec<(u64, dcm_record::snapshot::SnapshotRecord)> = rec
        .topic(topics::MODEL)
        .map(|m| (m.log_time, dcm_record::snapshot::decode(&m.data).unwrap()))
        .collect();
    let eps = site.scenario.data.eps;
    let d = dcm_core::unicycle::DriveParams::default().projection;
    for g in [&maps[0], &maps[maps.len() / 2], &maps[maps.len() - 1]] {
        let t = g.timestamp.unwrap().total_nanos();
        let poses: PosesInFrame = rec
            .topic(topics::ROBOTS)
            .find(|m| m.log_time == t)
            .expect("the poses the map used")
            .proto()
            .unwrap();
        let p = &poses.poses[0];
        let (pos, q) = (p.position.unwrap(), p.orientation.unwrap());
        let theta = 2.0 * q.z.atan2(q.w);
        let robot = [pos.x + d * theta.cos(), pos.y + d * theta.sin()];
        let s = &models.iter().rev().find(|(lt, _)| *lt <= t).unwrap().1;
        let gp = dcm_core::gp_view::PackedGp {
            x: &s.x,
            alpha: &s.alpha,
            chol: &s.chol,
            sigma_f: s.sigma_f,
            length: s.length,
        };
        let form = match s.lcb {
            None => dcm_core::link::BarrierForm::Paper,
            Some((beta, margin)) => dcm_core::link::BarrierForm::Lcb { beta, margin },
        };
        let cols = g.column_count as usize;
        let rows = g.data.len() / g.row_stride as usize;
        let origin = g.pose.unwrap().position.unwrap();
        let cell = g.cell_size.unwrap().x;
        for (c, r) in [(0, 0), (cols / 2, rows / 2), (cols - 1, rows - 1)] {
            let x = [
                origin.x + (c as f64 + 0.5) * cell,
                origin.y + (r as f64 + 0.5) * cell,
            ];
            let qs = [
                [x[0], x[1], robot[0], robot[1]],
                [robot[0], robot[1], x[0], x[1]],
            ];
            let mut post = [dcm_core::gp::Posterior::default(); 2];
            gp.posterior_batch(&qs, &mut vec![0.0; gp.scratch_len(2)], &mut post);
            let h = dcm_core::link::form_barrier(&form, &post[0])
                .0
                .min(dcm_core::link::form_barrier(&form, &post[1]).0);
            let (m, hh) = dcm_monitor::map::cell_values(g, c, r).unwrap();
            let close = |a: f32, b: f64| (f64::from(a) - b).abs() <= 1e-4 * b.abs().max(1.0);
            assert!(
                close(m, post[0].mean + eps),
                "cell {c},{r}: r_mean {m} vs {}",
                post[0].mean + eps
            );
            assert!(close(hh, h), "cell {c},{r}: h {hh} vs {h}");
        }
    }

    // The whole file in log-time order (one writer).
    let mut prev = 0;
    for m in &rec.messages {
        assert!(m.log_time >= prev, "{} goes back in time", m.topic);
        prev = m.log_time;
    }
    let _ = std::fs::remove_dir_all(&dir);
}
