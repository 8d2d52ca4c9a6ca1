//! Pairing at 50 robots x 49 links x 20 Hz (~49,000 readings/s), issue 11.
//!
//! A pure model of the stack's timing: every robot sends Telemetry every 50 ms (its own phase,
//! +-3 ms jitter) with one reading per peer, stamped when the bridge receives it (age 0-4 ms);
//! the bridge's 50 Hz loop publishes the newest pose of every robot (`RobotStates`, a
//! latest-value service that keeps only its newest **two** messages) and the loop's readings;
//! ingest's loop takes the states still in the service, then the readings, then resolves held
//! ones. Each paired reading is checked against a brute-force pairing over *every* pose the
//! robots ever sent: the two poses around its stamp, interpolated (position linearly, heading on
//! the circle), control point 0.05 m ahead.
//!
//! - a loop iteration of 10-20 ms (learning bounded by `ingest.learn_budget_ms`): < 1 % of the
//!   readings dropped, every paired reading at its brute-force position;
//! - a loop iteration of 150 ms (learning every reading inside the loop, as before the fix):
//!   the service overwrites poses, the histories get holes and most readings are dropped as
//!   `gap`, which is what the 50-robot stack run measured (94 %); the rest are interpolated
//!   across the holes, off the poses nearest in time.

use std::collections::VecDeque;

use dcm_core::Vec2;
use dcm_ingest::history::StampedPose;
use dcm_ingest::pairing::{DropReason, PairKind, PairedSample, Pairer, PairingConfig};
use dcm_msgs::RssiSample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const MS: u64 = 1_000_000;
const N: usize = 50;
const D: f64 = 0.05;
const T0: u64 = 1_000 * MS;

/// Robot i drives a circle of radius 0.5 m at 0.3 rad/s (0.15 m/s), heading along it.
fn true_pose(i: usize, t_ns: u64) -> (f64, f64, f64) {
    let t = t_ns as f64 * 1e-9;
    let (cx, cy) = ((i % 10) as f64 * 1.2, (i / 10) as f64 * 1.2);
    let a = 0.3 * t + i as f64;
    (
        cx + 0.5 * a.cos(),
        cy + 0.5 * a.sin(),
        a + std::f64::consts::FRAC_PI_2,
    )
}

/// Brute force: the control point of robot `id` at `t` from all its poses (sorted by stamp).
fn brute_force(poses: &[StampedPose], t: u64) -> Option<Vec2> {
    let before = poses.iter().rev().find(|p| p.stamp_ns <= t)?;
    let after = poses.iter().find(|p| p.stamp_ns >= t)?;
    let span = after.stamp_ns - before.stamp_ns;
    let f = if span == 0 {
        0.0
    } else {
        (t - before.stamp_ns) as f64 / span as f64
    };
    let (a, b) = (before.pose, after.pose);
    let pos = a.pos + f * (b.pos - a.pos);
    let mut dth = (b.theta - a.theta) % std::f64::consts::TAU;
    if dth > std::f64::consts::PI {
        dth -= std::f64::consts::TAU;
    } else if dth < -std::f64::consts::PI {
        dth += std::f64::consts::TAU;
    }
    let th = a.theta + f * dth;
    Some(pos + D * Vec2::new(th.cos(), th.sin()))
}

struct Outcome {
    offered: u64,
    dropped: u64,
    gap: u64,
    too_old: u64,
    paired: u64,
    held_newest: u64,
    worst_error_m: f64,
}

/// Runs `seconds` of the model with ingest loop iterations of `loop_ms` (+-20 % jitter).
fn run(seconds: u64, loop_ms: (u64, u64), seed: u64) -> Outcome {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cfg = PairingConfig {
        max_gap_ns: 100 * MS,
        pending_capacity: 8192,
        projection: D,
    };
    let mut pairer = Pairer::new(cfg, N, 256);
    // Telemetry arrivals at the bridge: (time, robot), in time order.
    let phase: Vec<u64> = (0..N).map(|_| rng.random_range(0..50 * MS)).collect();
    let mut arrivals: Vec<(u64, usize)> = vec![];
    let end = T0 + seconds * 1_000 * MS;
    for (i, ph) in phase.iter().enumerate() {
        let mut k = 0u64;
        loop {
            let t = T0 + ph + k * 50 * MS + rng.random_range(0..6 * MS) - 3 * MS;
            if t >= end {
                break;
            }
            arrivals.push((t, i));
            k += 1;
        }
    }
    arrivals.sort();
    // Every pose ever sent, per robot (the brute force's input).
    let mut all_poses: Vec<Vec<StampedPose>> = vec![vec![]; N];
    // The bridge's state: newest pose per robot, readings of the current loop.
    let mut newest: Vec<Option<StampedPose>> = vec![None; N];
    let mut tick_readings: Vec<RssiSample> = vec![];
    // The iceoryx2 services: states keep the newest two messages, RSSI batches 32.
    let mut states: VecDeque<Vec<(usize, StampedPose)>> = VecDeque::new();
    let mut batches: VecDeque<Vec<RssiSample>> = VecDeque::new();
    let mut out: Vec<PairedSample> = Vec::with_capacity(1 << 16);
    let mut checked = 0u64;
    let mut held_newest = 0u64;
    let mut worst = 0.0f64;
    let mut next_arrival = 0usize;
    let mut next_tick = T0;
    let mut next_loop = T0 + 5 * MS;
    let mut check = |out: &mut Vec<PairedSample>, all: &[Vec<StampedPose>]| {
        for p in out.drain(..) {
            let s = p.sample;
            // A reading held until the timeout (max_pairing_gap_ms after its stamp) took the
            // newest pose then: counted, not compared (the brute force knows later poses).
            if p.kind == PairKind::HeldNewest {
                held_newest += 1;
                continue;
            }
            let (Some(tx), Some(rx)) = (
                brute_force(&all[usize::from(s.tx)], s.stamp_ns),
                brute_force(&all[usize::from(s.rx)], s.stamp_ns),
            ) else {
                continue;
            };
            worst = worst
                .max((tx - p.tx_pos).norm())
                .max((rx - p.rx_pos).norm());
            checked += 1;
        }
    };
    while next_tick < end || next_loop < end {
        let t_event = next_tick.min(next_loop);
        // Telemetry arriving before the next event.
        while let Some(&(t, i)) = arrivals.get(next_arrival) {
            if t > t_event {
                break;
            }
            next_arrival += 1;
            let (x, y, th) = true_pose(i, t);
            let p = StampedPose::new(t, x, y, th);
            all_poses[i].push(p);
            newest[i] = Some(p);
            for j in (0..N).filter(|&j| j != i) {
                let age = rng.random_range(0..5 * MS);
                tick_readings.push(RssiSample {
                    tx: j as u16,
                    rx: i as u16,
                    rssi_db: -30.0,
                    stamp_ns: t - age,
                });
            }
        }
        if next_tick <= next_loop {
            // Bridge loop: publish the states and the batch.
            let msg: Vec<(usize, StampedPose)> = newest
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.map(|p| (i, p)))
                .collect();
            states.push_back(msg);
            while states.len() > 2 {
                states.pop_front();
            }
            batches.push_back(std::mem::take(&mut tick_readings));
            while batches.len() > 32 {
                batches.pop_front();
            }
            next_tick += 20 * MS;
        } else {
            // Ingest loop iteration at `now`: states, readings, held readings.
            let now = next_loop;
            for msg in states.drain(..) {
                for (i, p) in msg {
                    pairer.push_pose(i as u16, p);
                }
            }
            for b in batches.drain(..) {
                for s in b {
                    pairer.offer(s, now, &mut out);
                }
            }
            pairer.poll(now, &mut out);
            check(&mut out, &all_poses);
            let (lo, hi) = loop_ms;
            next_loop += rng.random_range(lo * MS..=hi * MS);
        }
    }
    pairer.poll(u64::MAX, &mut out);
    check(&mut out, &all_poses);
    let c = *pairer.counts();
    assert_eq!(c.accounted(pairer.pending_len()), c.offered);
    Outcome {
        offered: c.offered,
        dropped: c.dropped_total(),
        gap: c.dropped_for(DropReason::GapTooLarge),
        too_old: c.dropped_for(DropReason::TooOld),
        paired: checked,
        held_newest,
        worst_error_m: worst,
    }
}

#[test]
fn fifty_robots_at_20_hz_pair_with_under_one_percent_dropped() {
    let o = run(10, (10, 20), 7);
    // ~49,000 readings/s for 10 s.
    assert!(o.offered > 480_000, "{}", o.offered);
    assert!(
        (o.dropped as f64) < 0.01 * o.offered as f64,
        "dropped {} of {}",
        o.dropped,
        o.offered
    );
    // The only drops are at start-up: readings stamped before the first pose of one of their
    // robots (too_old; each robot's first Telemetry alone carries 49 taken before its own
    // first pose: 2450 for the team).
    assert!(o.dropped - o.too_old < 10, "{} {}", o.dropped, o.too_old);
    assert!(o.too_old <= 2 * 2450, "{}", o.too_old);
    assert!(o.paired as f64 > 0.98 * o.offered as f64, "{}", o.paired);
    assert!(
        (o.held_newest as f64) < 0.01 * o.offered as f64,
        "{}",
        o.held_newest
    );
    eprintln!(
        "offered {} dropped {} (too_old {}) paired at the brute-force position {} held to the timeout {} worst {:.1e} m",
        o.offered, o.dropped, o.too_old, o.paired, o.held_newest, o.worst_error_m
    );
    assert!(o.worst_error_m < 1e-9, "worst {} m", o.worst_error_m);
}

#[test]
fn a_loop_slower_than_the_states_service_depth_loses_poses_and_drops_as_gap() {
    let o = run(5, (140, 160), 7);
    assert!(
        o.gap as f64 > 0.5 * o.offered as f64,
        "gap {} of {}",
        o.gap,
        o.offered
    );
    // And what is still paired is interpolated across the holes: off its brute-force position.
    assert!(o.worst_error_m > 1e-6, "worst {} m", o.worst_error_m);
}
