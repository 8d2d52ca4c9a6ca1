//! The fleet in-process on loopback UDP, driven by a tiny fake base station that speaks the
//! wire protocol through dcm-wire only.

mod common;

use std::collections::{BTreeSet, HashMap};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::{FakeBase, Received, Running, TruthCsv, team5, temp_dir, world};
use dcm_core::Vec2;
use dcm_fleet::FleetConfig;
use dcm_wire::{Message, NodeState, Telemetry};
use dcm_world::RssiField;
use dcm_world::scenario::ScenarioExt;

const D: f64 = 0.05;
const TIMEOUT_MS: f64 = 250.0;
const TICK_MS: f64 = 10.0;
const TELEMETRY_MS: f64 = 50.0;
/// Scheduling allowance for the observer (this test) on a loaded CI machine.
const SLACK_MS: f64 = 60.0;

fn telemetry(rx: &[Received]) -> Vec<(Instant, u16, &Telemetry)> {
    rx.iter()
        .filter_map(|r| match &r.packet.message {
            Message::Telemetry(t) => Some((r.at, r.packet.header.robot_id, t)),
            _ => None,
        })
        .collect()
}

fn control_point(t: &Telemetry) -> Vec2 {
    let (x, y, th) = (f64::from(t.x_m), f64::from(t.y_m), f64::from(t.theta_rad));
    Vec2::new(x + D * th.cos(), y + D * th.sin())
}

#[test]
fn telemetry_rssi_commands_and_the_watchdog() {
    let world = world();
    let scenario = team5();
    let n = scenario.robots.len();
    let starts = scenario.starts();
    scenario
        .validate(&world.map, &world.smooth)
        .expect("a valid team");
    let dir = temp_dir("loopback");
    let mut base = FakeBase::new();
    let mut cfg = FleetConfig::new(scenario.clone(), base.addr());
    cfg.record = Some(dir.clone());
    cfg.seed = 11;
    let fleet = Running::start(cfg);

    // Phase A: nobody is commanded for 2 s; the robots report.
    let (rx, bad) = base.collect(Duration::from_secs(2));
    assert_eq!(bad, 0, "every datagram from the fleet decodes");
    let tm = telemetry(&rx);
    let mut per_pair: HashMap<(u16, u16), Vec<f64>> = HashMap::new();
    for id in 0..n as u16 {
        let mine: Vec<_> = tm.iter().filter(|t| t.1 == id).collect();
        assert!(
            mine.len() >= 30,
            "robot {id}: {} telemetry in 2 s at 20 Hz",
            mine.len()
        );
        for (_, _, t) in mine {
            // The control point sits at the scenario start (f32 on the wire).
            let p = control_point(t);
            assert!(
                (p - starts[usize::from(id)]).norm() < 1e-5,
                "robot {id} at {p:?}"
            );
            assert_eq!(
                t.peers.len(),
                n - 1,
                "robot {id}: one entry per other robot"
            );
            let ids: BTreeSet<u16> = t.peers.iter().map(|p| p.peer_id).collect();
            let want: BTreeSet<u16> = (0..n as u16).filter(|&j| j != id).collect();
            assert_eq!(ids, want);
            for e in &t.peers {
                assert_eq!(e.age_ms, 0);
                per_pair
                    .entry((id, e.peer_id))
                    .or_default()
                    .push(f64::from(e.rssi_dbm()));
            }
        }
    }
    // Robot i reports R(tx = peer j, rx = i) at the control points: readings scatter around
    // the smooth truth there, and every reading minus the truth is one residual of the real
    // samples near that pair (dcm-world may centre the pool on its mean: both are accepted).
    let mut spread = 0;
    for (&(i, j), v) in &per_pair {
        let (rx_p, tx_p) = (starts[usize::from(i)], starts[usize::from(j)]);
        let truth = world.smooth.rssi(tx_p, rx_p);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        assert!(
            (mean - truth).abs() < 4.0,
            "pair rx {i} tx {j}: mean {mean:.2} vs truth {truth:.2}"
        );
        let pool = world.reading.residual_pool(tx_p, rx_p);
        let pool_mean = pool.iter().sum::<f64>() / pool.len() as f64;
        let from_pool = |offset: f64| {
            v.iter()
                .all(|x| pool.iter().any(|e| (x - truth + offset - e).abs() <= 0.06))
        };
        assert!(
            from_pool(0.0) || from_pool(pool_mean),
            "pair rx {i} tx {j}: readings {v:?} are not truth {truth:.2} + a residual of {pool:?}"
        );
        spread += usize::from(var.sqrt() > 0.1);
    }
    assert_eq!(per_pair.len(), n * (n - 1));
    assert!(
        spread >= per_pair.len() / 2,
        "non-zero spread for only {spread} pairs"
    );

    // Phase B: drive every robot straight ahead at 300 units (0.2034 m/s) for 1.5 s.
    let first = tm
        .iter()
        .find(|t| t.1 == 0)
        .map(|t| t.2.clone())
        .expect("robot 0 telemetry");
    let mut rx = vec![];
    let mut bad = 0;
    let t0 = Instant::now();
    let mut sent = 0u64;
    let mut last_send = t0;
    while t0.elapsed() < Duration::from_millis(1500) {
        for (id, &addr) in fleet.addrs.iter().enumerate() {
            base.command(id as u16, addr, 300, 300);
        }
        sent += 1;
        last_send = Instant::now();
        let next = last_send + Duration::from_millis(30);
        while Instant::now() < next {
            base.poll_into(&mut rx, &mut bad);
        }
    }
    // Phase C: silence. Every robot stops by its own watchdog.
    let (rx_c, _) = base.collect(Duration::from_millis(800));
    rx.extend(rx_c);
    let tm = telemetry(&rx);
    for id in 0..n as u16 {
        let stop_seen = tm
            .iter()
            .filter(|t| t.1 == id && t.0 > last_send && t.2.left_speed == 0 && t.2.right_speed == 0)
            .map(|t| t.0)
            .next()
            .unwrap_or_else(|| panic!("robot {id} never reported stopped wheels"));
        let ms = (stop_seen - last_send).as_secs_f64() * 1e3;
        assert!(
            ms <= TIMEOUT_MS + TICK_MS + TELEMETRY_MS + SLACK_MS,
            "robot {id}: stopped wheels seen {ms:.0} ms after the last command"
        );
        let moving_before = tm
            .iter()
            .any(|t| t.1 == id && t.0 < last_send && t.2.left_speed == 300);
        assert!(
            moving_before,
            "robot {id} reported the commanded speed while driven"
        );
    }
    let hb_idle = rx
        .iter()
        .filter(|r| r.at > last_send + Duration::from_millis(400))
        .any(|r| matches!(r.packet.message, Message::Heartbeat(h) if h.state == NodeState::Idle));
    assert!(hb_idle, "heartbeats report Idle after the watchdog stop");
    // Robot 0 moved straight along its start heading (it faces its goal).
    let last = tm
        .iter()
        .rev()
        .find(|t| t.1 == 0)
        .map(|t| t.2)
        .expect("robot 0");
    let moved = Vec2::new(
        f64::from(last.x_m - first.x_m),
        f64::from(last.y_m - first.y_m),
    );
    let heading = f64::from(first.theta_rad);
    let along = moved.dot(&Vec2::new(heading.cos(), heading.sin()));
    assert!(
        along > 0.99 * moved.norm(),
        "moved {moved:?} vs heading {heading}"
    );
    // 0.2034 m/s for (1.5 s of commands + 0.25 s of watchdog) ~ 0.356 m.
    assert!(
        (0.30..0.42).contains(&moved.norm()),
        "moved {:.3} m",
        moved.norm()
    );
    let g = scenario.goals()[0] - starts[0];
    assert!(
        (g.y.atan2(g.x) - heading).abs() < 1e-5,
        "starts facing the goal"
    );

    // The library's state agrees, and truth.csv is readable while the fleet runs.
    let snap = fleet.status.snapshot();
    assert!(snap.robots.iter().all(|r| r.stopped), "{:?}", snap.robots);
    let live = TruthCsv::read(&dir.join("truth.csv"));
    let t_col = live.col("t_s");
    let newest = live.rows.last().map_or(0.0, |r| r[t_col]);
    assert!(
        newest >= 2.5,
        "truth.csv flushed up to {newest} s while running"
    );

    let summary = fleet.finish();
    for r in &summary.robots {
        assert_eq!(
            r.stats.rx.accepted, sent,
            "robot {}: every command accepted",
            r.id
        );
        assert_eq!(r.stats.rx.rejected(), 0);
        assert_eq!(r.stats.watchdog_stops, 1, "robot {}", r.id);
    }
    let text = std::fs::read_to_string(dir.join("summary.txt")).expect("summary.txt");
    assert!(text.starts_with(&summary.to_string()));

    // truth.csv: a robot never drives longer than timeout + one tick after its last command,
    // and every robot's stop came from the watchdog exactly at that deadline (sim time).
    let csv = TruthCsv::read(&dir.join("truth.csv"));
    for i in 0..n {
        let (st, age) = (
            csv.col(&format!("stopped{i}")),
            csv.col(&format!("cmd_age_ms{i}")),
        );
        let mut stops = vec![];
        for w in csv.rows.windows(2) {
            if w[1][st] == 0.0 {
                assert!(
                    w[1][age] >= 0.0 && w[1][age] <= TIMEOUT_MS + TICK_MS,
                    "robot {i} moving at age {}",
                    w[1][age]
                );
            }
            if w[0][st] == 0.0 && w[1][st] == 1.0 {
                stops.push(w[1][age]);
            }
        }
        assert_eq!(stops.len(), 1, "robot {i}: one stop");
        assert!(
            stops[0] >= TIMEOUT_MS && stops[0] <= TIMEOUT_MS + TICK_MS,
            "robot {i} stopped at {}",
            stops[0]
        );
        assert_eq!(csv.rows.last().map(|r| r[st]), Some(1.0));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_packets_are_dropped_and_counted_without_effect() {
    let scenario = team5();
    let mut base = FakeBase::new();
    let cfg = FleetConfig::new(scenario, base.addr());
    let fleet = Running::start(cfg);
    let to = fleet.addrs[1];
    let good = base.packet(
        1,
        0,
        Message::Command(dcm_wire::Command {
            left: 500,
            right: 500,
            validity_ms: 0,
            stop: false,
            state_echo: None,
        }),
    );
    let mut bad_crc = good.clone();
    bad_crc[23] ^= 0x40;
    let wrong_robot = base.packet(
        3,
        0,
        Message::Command(dcm_wire::Command {
            left: 500,
            right: 500,
            validity_ms: 0,
            stop: false,
            state_echo: None,
        }),
    );
    let telemetry = base.packet(1, 0, Message::Telemetry(Telemetry::default()));
    for d in [
        &bad_crc[..],
        &good[..10],
        &[0u8; dcm_wire::MAX_PACKET + 88][..],
        b"hello",
        &wrong_robot,
        &telemetry,
    ] {
        base.socket.send_to(d, to).expect("send");
    }
    // A valid command from a foreign IP (127.0.0.2 is loopback on Linux).
    let foreign = UdpSocket::bind("127.0.0.2:0").ok();
    if let Some(s) = &foreign {
        s.send_to(&good, to).expect("send foreign");
    }
    let (rx, _) = base.collect(Duration::from_millis(500));
    assert!(telemetry_count(&rx, 1) >= 5, "robot 1 keeps reporting");
    let summary = fleet.finish();
    let r = &summary.robots[1];
    let c = r.stats.rx;
    assert_eq!(c.accepted, 0);
    assert_eq!(
        (c.bad_crc, c.truncated, c.oversized, c.bad_magic),
        (1, 2, 1, 0),
        "{c:?}"
    );
    assert_eq!((c.wrong_robot, c.unexpected_kind), (1, 1));
    assert_eq!(c.foreign_source, u64::from(foreign.is_some()));
    assert_eq!(r.stats.commands_applied, 0);
    assert_eq!(summary.robots[0].stats.rx.rejected(), 0);
}

fn telemetry_count(rx: &[Received], id: u16) -> usize {
    telemetry(rx).iter().filter(|t| t.1 == id).count()
}
