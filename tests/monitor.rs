//! `dcm-stack run` with its monitor: the run writes `run.mcap`, which read back with the
//! `mcap` reader holds every topic with the counts the stack's own sequence numbers and tick
//! counter say it sent (nothing lost), in time order; during the run a WebSocket client
//! speaking the Foxglove protocol receives the robots' poses from the live view; replaying the
//! recording through the controller's tick reproduces its commands.

mod common;
use common::ROOT;
use dcm_record::foxglove::Decode;
use dcm_record::foxglove::messages::{PosesInFrame, SceneUpdate};
use dcm_record::reader::read_parts;
use dcm_record::topics::{self, Commands, States, Status};
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, http::HeaderValue};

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

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// Connects to the live view, subscribes to `/robots` and returns the poses messages with
/// their log times until `want` of them show every robot.
fn live_poses(port: u16, want: usize, timeout: Duration) -> Vec<(u64, PosesInFrame)> {
    let t0 = Instant::now();
    let mut ws = loop {
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static("foxglove.sdk.v1"),
        );
        match tungstenite::connect(req) {
            Ok((ws, _)) => break ws,
            Err(_) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => panic!("no live view on port {port}: {e}"),
        }
    };
    let mut robots_channel = None;
    let mut out = vec![];
    while out
        .iter()
        .filter(|(_, p): &&(u64, PosesInFrame)| p.poses.len() == N)
        .count()
        < want
        && t0.elapsed() < timeout
    {
        match ws.read().unwrap() {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for ch in v["channels"].as_array().unwrap() {
                        assert_ne!(
                            ch["topic"],
                            topics::MODEL,
                            "the live view carries no snapshots"
                        );
                        if ch["topic"] == topics::ROBOTS {
                            assert_eq!(ch["schemaName"], "foxglove.PosesInFrame");
                            robots_channel = ch["id"].as_u64();
                        }
                    }
                    if let Some(id) = robots_channel {
                        let sub = format!(
                            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{id}}}]}}"#
                        );
                        ws.send(Message::Text(sub.into())).unwrap();
                    }
                }
            }
            // Opcode 1 (message data), subscription id, log time, payload.
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                out.push((t, PosesInFrame::decode(&b[13..]).unwrap()));
            }
            _ => {}
        }
    }
    out
}

#[test]
fn stack_run_records_every_topic_and_serves_the_live_view() {
    let bins = bins();
    let dir = std::env::temp_dir().join(format!("dcm-monitor-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = dcm_msgs::services::unique_prefix("mon");
    let base = common::free_udp_block(N as u16 + 1, 3);
    let port = free_tcp_port();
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
    let live = live_poses(port, 60, Duration::from_secs(20));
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
    assert!(solved.len() as f64 > 0.8 * status.len() as f64);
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
    // every tick from the first, bit for bit (a tick may differ only when an RSSI batch was
    // published within 2 ms of its clock: the one input whose timing the recording cannot
    // pin; none did in our runs).
    let site = dcm_config::Site::load(&site_path).unwrap();
    let r = dcm_sim::replay_stack::replay_stack(&rec, &site).unwrap();
    assert_eq!(r.first_tick, 1, "{r:?}");
    assert_eq!((r.missing_inputs, r.unpaired), (0, 0), "{r:?}");
    let ticks = status.iter().filter(|s| s.outcome != "shutdown").count();
    assert_eq!(r.ticks, ticks, "{r:?}");
    assert!(r.differing <= r.racing, "{r:?}");
    assert!(r.identical as f64 >= 0.95 * r.ticks as f64, "{r:?}");
    // Without the snapshots the same replay differs (the comparison can fail).
    let mut no_model = rec.clone();
    no_model.messages.retain(|m| m.topic != topics::MODEL);
    let r = dcm_sim::replay_stack::replay_stack(&no_model, &site).unwrap();
    assert!(r.missing_inputs > 0 && r.differing > r.racing, "{r:?}");
    println!("{r:?}");

    // The whole file in log-time order (one writer).
    let mut prev = 0;
    for m in &rec.messages {
        assert!(m.log_time >= prev, "{} goes back in time", m.topic);
        prev = m.log_time;
    }
    let _ = std::fs::remove_dir_all(&dir);
}
