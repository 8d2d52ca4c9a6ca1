//! The stack beyond one machine: `dcm-gateway serve` on the stack's host bridges the
//! controller's status, telemetry, readings and task places to Zenoh; `dcm-gateway remote` in
//! a second process, connected only through Zenoh (TCP on loopback, no scouting), receives
//! every status in order and sets the task places with a request signed by the operator's key
//! (an unsigned one is refused and changes nothing), which the controller then uses; a
//! `dcm-monitor --zenoh` in a third process, connected only through Zenoh, serves the robots'
//! poses live and writes a recording that the reader crate reads back with the poses and the
//! status in order. The gateway never opens the commands service: the bridge keeps receiving
//! the controller's commands.

mod common;
use dcm_bench::stack::Proc;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::types::{TaskPlaces, WheelCommands};
use dcm_record::foxglove::messages::PosesInFrame;
use dcm_record::reader::read_parts;
use dcm_record::topics::{self, States, Status, Tasks};
use std::net::TcpListener;
use std::time::{Duration, Instant};

const N: usize = 5;

#[test]
fn a_remote_monitor_through_zenoh_receives_the_status_and_sets_tasks() {
    let bins = common::built_bins(&[
        "dcm-gateway",
        "dcm-ingest",
        "dcm-controller",
        "dcm-bridge",
        "dcm-fleet",
        "dcm-monitor",
    ]);
    let dir = std::env::temp_dir().join(format!("dcm-zenoh-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = dcm_msgs::services::unique_prefix("zen");
    let base = common::free_udp_block(N as u16 + 1, 5);
    let site = common::loopback_site(
        "zenoh-e2e",
        &dir,
        &prefix,
        base + 1,
        N,
        std::net::SocketAddr::from(([127, 0, 0, 1], base)),
    );
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let key_dir = common::provision_keys(&dir, N);
    let zport = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{zport}");
    let operator_key = key_dir.join("operator.key");
    dcm_keys::provision_operator(&operator_key, false).unwrap();
    let op_arg = format!("--operator-key={}", operator_key.display());
    let site_args = vec!["--site".to_string(), site_path.display().to_string()];
    let mut procs = common::Reap(vec![]);
    for name in ["dcm-ingest", "dcm-controller", "dcm-bridge"] {
        let p = Proc::start(&bins, name, &site_args, common::log_file(&dir, name)).unwrap();
        procs.0.push(p);
    }
    let fleet = common::fleet_args(&format!("127.0.0.1:{base}"), base + 1, &dir, &key_dir);
    procs.0.push(
        Proc::start(
            &bins,
            "dcm-fleet",
            &fleet,
            common::log_file(&dir, "dcm-fleet"),
        )
        .unwrap(),
    );
    let mut gw_args = vec!["serve".to_string()];
    gw_args.extend(site_args.iter().cloned());
    // Telemetry faster than the bridge's 50 Hz: each bridge state must still reach the
    // remote once (the gateway once resent the latest state when nothing new had come).
    gw_args.extend([
        "--listen".to_string(),
        endpoint.clone(),
        op_arg.clone(),
        "--telemetry-hz=100".to_string(),
    ]);
    procs.0.push(
        Proc::start(
            &bins,
            "dcm-gateway",
            &gw_args,
            common::log_file(&dir, "dcm-gateway"),
        )
        .unwrap(),
    );
    // The remote monitor: its own process, given only the Zenoh endpoint and the prefix (the
    // site file for the team's ids and scenario; it opens no iceoryx2 service).
    let ws_port = common::free_tcp_port();
    let remote_mcap = dir.join("remote.mcap");
    let mon_args: Vec<String> = vec![
        "--site".into(),
        site_path.display().to_string(),
        "--zenoh".into(),
        endpoint.clone(),
        "--prefix".into(),
        prefix.clone(),
        "--mcap".into(),
        remote_mcap.display().to_string(),
        "--ws-listen".into(),
        format!("127.0.0.1:{ws_port}"),
    ];
    let mut monitor = common::Reap(vec![
        Proc::start(
            &bins,
            "dcm-monitor",
            &mon_args,
            common::log_file(&dir, "dcm-monitor"),
        )
        .unwrap(),
    ]);

    // New task places: each robot's start shifted by 0.1 m in x (valid, free, distinct from
    // the scenario's goals).
    let starts = dcm_config::Site::load(&site_path)
        .unwrap()
        .scenario
        .starts();
    let goals: Vec<[f64; 2]> = starts.iter().map(|s| [s.x + 0.1, s.y]).collect();
    let arg: String = goals
        .iter()
        .map(|g| format!("{},{}", g[0], g[1]))
        .collect::<Vec<_>>()
        .join(";");
    std::thread::sleep(Duration::from_secs(2));
    // The stack side, watched from this process over iceoryx2 while the remote runs (the
    // gateway holds the task places writer only around a publication).
    let node = DcmNode::new("zenoh-test", &prefix).unwrap();
    let mut tasks = node.latest::<TaskPlaces>().unwrap();
    // An unsigned request (whoever reaches the endpoint): refused with a reason, the stack's
    // task places untouched.
    let far: String = starts
        .iter()
        .map(|s| format!("{},{}", s.x + 0.3, s.y))
        .collect::<Vec<_>>()
        .join(";");
    // `dcm-gateway remote` on the stack's Zenoh endpoint and prefix, with `extra` arguments.
    let remote_cmd = |extra: &[&str]| {
        let mut c = std::process::Command::new(bins.join("dcm-gateway"));
        c.args(["remote", "--connect", &endpoint, "--prefix", &prefix])
            .args(extra);
        c
    };
    let unsigned = remote_cmd(&[
        "--watch-s",
        "1",
        "--unsigned",
        &format!("--set-tasks={far}"),
    ])
    .output()
    .unwrap();
    let so = String::from_utf8_lossy(&unsigned.stdout);
    assert!(
        !unsigned.status.success(),
        "an unsigned request went through: {so}"
    );
    assert!(
        so.contains("tasks ack id=1 accepted=false") && so.contains("unsigned"),
        "{so}\n{}",
        String::from_utf8_lossy(&unsigned.stderr)
    );
    assert!(
        !tasks.poll().unwrap_or(false),
        "the refused request changed the task places"
    );
    // The live view of the remote monitor: robot poses, through Zenoh only.
    let live = common::live_poses(ws_port, N, 10, Duration::from_secs(20));
    assert!(
        live.iter().filter(|(_, p)| p.poses.len() == N).count() >= 10,
        "{} poses messages from the remote live view",
        live.len()
    );
    for (p, s) in live
        .iter()
        .find(|(_, p)| p.poses.len() == N)
        .map(|(_, p): &(u64, PosesInFrame)| p.poses.clone())
        .unwrap()
        .iter()
        .zip(&starts)
    {
        let q = p.position.unwrap();
        assert!(
            (q.x - s.x).hypot(q.y - s.y) < 1.0,
            "remote live pose {q:?} vs start {s:?}"
        );
    }
    // `=`: the places start with a minus sign.
    let remote = remote_cmd(&["--watch-s", "6", &op_arg, &format!("--set-tasks={arg}")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut got: Option<Vec<[f64; 2]>> = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(15) {
        if tasks.poll().unwrap_or(false)
            && let Some(t) = tasks.get()
        {
            got = t.as_slice().ok().map(<[_]>::to_vec);
        }
        if got.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = remote.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "remote failed: {stdout}\n{}\ngateway log: {}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(dir.join("dcm-gateway.log")).unwrap_or_default()
    );
    let ticks: Vec<u64> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("status tick="))
        .filter_map(|l| l.split(' ').next()?.parse().ok())
        .collect();
    // 6 s at 20 Hz, every tick in order, none repeated or lost once connected.
    assert!(
        ticks.len() >= 80,
        "{} statuses through Zenoh:\n{stdout}",
        ticks.len()
    );
    for w in ticks.windows(2) {
        assert_eq!(w[1], w[0] + 1, "a status was lost or reordered");
    }
    assert!(stdout.contains("tasks ack id=1 accepted=true"), "{stdout}");
    let summary = stdout.lines().find(|l| l.starts_with("received")).unwrap();
    println!("{summary}");

    // The places reached the stack's task service, and the controller took them.
    assert_eq!(
        got.expect("task places on the stack's service"),
        goals.clone()
    );
    let t0 = Instant::now();
    let log = loop {
        let l = std::fs::read_to_string(dir.join("dcm-controller.log")).unwrap_or_default();
        if l.contains("task places seq") || t0.elapsed() > Duration::from_secs(3) {
            break l;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(
        log.contains("in use"),
        "the controller did not take the places: {log}"
    );
    // The command path is the controller's alone and still flowing.
    let mut cmds = node.latest::<WheelCommands>().unwrap();
    let seen = (0..100).any(|_| {
        std::thread::sleep(Duration::from_millis(10));
        cmds.poll().unwrap_or(false)
    });
    assert!(seen, "no commands after the remote's task change");

    // The remote monitor's recording: poses, status in order, the places the operator set.
    let code = monitor.0[0].terminate(Duration::from_secs(10)).unwrap();
    assert_eq!(
        code,
        0,
        "{}",
        std::fs::read_to_string(dir.join("dcm-monitor.log")).unwrap_or_default()
    );
    let rec = read_parts(&remote_mcap).unwrap();
    let c = rec.counts();
    assert_eq!(
        rec.summary_counts, c,
        "the file's summary disagrees with its messages"
    );
    for w in rec.messages.windows(2) {
        assert!(w[1].log_time >= w[0].log_time, "log times go back");
    }
    let states: Vec<States> = rec
        .topic(topics::STATES)
        .map(|m| m.json().unwrap())
        .collect();
    assert!(states.len() >= 20, "{c:?}");
    assert_eq!(c[topics::ROBOTS], states.len() as u64);
    assert_eq!(c[topics::TF], states.len() as u64);
    for w in states.windows(2) {
        assert!(
            w[1].seq > w[0].seq && w[1].t_ns >= w[0].t_ns,
            "telemetry out of order"
        );
    }
    let poses: Vec<PosesInFrame> = rec
        .topic(topics::ROBOTS)
        .map(|m| m.proto().unwrap())
        .collect();
    // Each /robots message is its telemetry message's alive robots (the oracle: the states).
    for (p, s) in poses.iter().zip(&states) {
        let alive: Vec<_> = s
            .robots
            .iter()
            .filter(|r| r.flags & dcm_msgs::robot_flags::ALIVE != 0)
            .collect();
        assert_eq!(p.poses.len(), alive.len());
        for (q, r) in p.poses.iter().zip(alive) {
            let q = q.position.unwrap();
            assert_eq!((q.x, q.y), (r.x, r.y));
        }
    }
    assert!(poses.iter().any(|p| p.poses.len() == N));
    let status: Vec<Status> = rec
        .topic(topics::STATUS)
        .map(|m| m.json().unwrap())
        .collect();
    assert!(
        status.len() >= 80,
        "{} statuses in the remote recording",
        status.len()
    );
    assert_eq!(c[topics::TREE], status.len() as u64);
    assert_eq!(c[topics::SCENE], status.len() as u64);
    for w in status.windows(2) {
        assert!(
            w[1].tick > w[0].tick && w[1].t_ns > w[0].t_ns,
            "status out of order"
        );
    }
    assert!(c.get(topics::READINGS).copied().unwrap_or(0) > 0, "{c:?}");
    assert!(
        !c.contains_key(topics::COMMANDS),
        "commands crossed Zenoh: {c:?}"
    );
    let set: Vec<Tasks> = rec
        .topic(topics::TASKS)
        .map(|m| m.json().unwrap())
        .collect();
    assert_eq!(set.last().map(|t| t.places.clone()), Some(goals));
    let _ = std::fs::remove_dir_all(&dir);
}
