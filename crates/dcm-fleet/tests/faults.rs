//! Fault injection seen from outside: loss in each direction (binomial bounds against the
//! robots' own send counters and the base's send count) and added delay (round trip).

mod common;

use std::time::{Duration, Instant};

use common::{FakeBase, Received, Running, world};
use dcm_fleet::{FleetConfig, FleetSummary};
use dcm_wire::Message;
use dcm_world::scenario::Scenario;

fn two_robots() -> Scenario {
    Scenario::parse(
        "two.toml",
        "name = \"two\"\n[[robots]]\nstart = [-2.60, 1.80]\ngoal = [-3.90, 3.90]\n\
         [[robots]]\nstart = [-2.15, 2.05]\ngoal = [-1.90, 4.00]\n",
    )
    .expect("scenario")
}

/// Runs two robots with `loss` for ~3 s while sending `per_robot` commands to each; returns
/// what the base received and the summary.
fn lossy_run(loss: f64, per_robot: u64) -> (Vec<Received>, FleetSummary) {
    let _ = world();
    let mut base = FakeBase::new();
    let mut cfg = FleetConfig::new(two_robots(), base.addr());
    cfg.loss = loss;
    cfg.seed = 42;
    let fleet = Running::start(cfg);
    let mut rx = vec![];
    let mut bad = 0;
    for _ in 0..per_robot {
        for (id, &addr) in fleet.addrs.iter().enumerate() {
            base.command(id as u16, addr, 100, 100);
        }
        let next = Instant::now() + Duration::from_millis(20);
        while Instant::now() < next {
            base.poll_into(&mut rx, &mut bad);
        }
    }
    let summary = fleet.finish();
    // The final Heartbeats (ShuttingDown) are sent at exit.
    let (late, late_bad) = base.collect(Duration::from_millis(200));
    rx.extend(late);
    assert_eq!(bad + late_bad, 0);
    (rx, summary)
}

/// |k - n p| <= 5 sd of Binomial(n, p).
fn within_binomial(k: u64, n: u64, p: f64) -> bool {
    let (mean, sd) = (n as f64 * p, (n as f64 * p * (1.0 - p)).sqrt());
    (k as f64 - mean).abs() <= 5.0 * sd
}

#[test]
fn full_loss_lets_nothing_through_either_way() {
    let (rx, summary) = lossy_run(1.0, 100);
    assert!(rx.is_empty(), "{} datagrams arrived", rx.len());
    for r in &summary.robots {
        assert_eq!(r.stats.rx.accepted, 0);
        assert_eq!(r.stats.commands_applied, 0);
        assert_eq!(r.inbound.dropped, 100);
        assert!(
            r.stats.telemetry_sent >= 40,
            "the robot still sends ({})",
            r.stats.telemetry_sent
        );
        assert_eq!(
            r.outbound.dropped,
            r.stats.telemetry_sent + r.stats.heartbeats_sent
        );
    }
}

#[test]
fn half_loss_passes_about_half_each_way() {
    let per_robot = 150;
    let (rx, summary) = lossy_run(0.5, per_robot);
    for r in &summary.robots {
        let sent = r.stats.telemetry_sent + r.stats.heartbeats_sent;
        let got = rx
            .iter()
            .filter(|p| p.packet.header.robot_id == r.id)
            .count() as u64;
        assert!(sent >= 60, "robot {} sent {sent}", r.id);
        assert!(
            within_binomial(got, sent, 0.5),
            "robot {}: {got} of {sent} arrived",
            r.id
        );
        let accepted = r.stats.rx.accepted;
        assert!(
            within_binomial(accepted, per_robot, 0.5),
            "robot {}: {accepted} of {per_robot} commands accepted",
            r.id
        );
        // Gaps in the command stream are the lost ones, as the robot's sequence check saw them.
        assert!(r.stats.rx.lost > 0 && r.stats.rx.lost + accepted <= per_robot);
    }
}

#[test]
fn delay_adds_to_the_round_trip_in_both_directions() {
    let _ = world();
    let mut base = FakeBase::new();
    let mut cfg = FleetConfig::new(two_robots(), base.addr());
    cfg.delay = Duration::from_millis(100);
    let fleet = Running::start(cfg);
    let to = fleet.addrs[0];
    let mut rtts = vec![];
    for k in 1..=3u64 {
        let ts = 1_000_000 * k;
        let sent = Instant::now();
        base.command_ts(0, to, 0, 0, ts);
        let mut rx = vec![];
        let mut bad = 0;
        let echoed = loop {
            base.poll_into(&mut rx, &mut bad);
            if let Some(r) = rx.iter().find(|r| {
                r.packet.header.robot_id == 0
                    && matches!(r.packet.message, Message::Heartbeat(h) if h.echo_timestamp_us == ts)
            }) {
                break Some(r.at);
            }
            if sent.elapsed() > Duration::from_secs(2) {
                break None;
            }
        };
        let at = echoed.unwrap_or_else(|| panic!("no heartbeat echoed {ts}"));
        rtts.push((at - sent).as_secs_f64() * 1e3);
    }
    let summary = fleet.finish();
    for rtt in &rtts {
        // >= 100 ms each way; at most + one heartbeat period (200 ms) + two ticks + slack.
        assert!(
            *rtt >= 200.0 && *rtt <= 200.0 + 200.0 + 20.0 + 80.0,
            "rtt {rtt:.0} ms ({rtts:?})"
        );
    }
    assert_eq!(summary.robots[0].stats.rx.accepted, 3);
}
