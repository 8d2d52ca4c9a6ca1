//! Implausible telemetry and RSSI never reach the GP or the sample log: the real learner with
//! the real log, live and on the replay of an old log holding forged records.

use dcm_config::{Implausible, PlausibilityConfig};
use dcm_core::data::DataRule;
use dcm_core::gp::GpParams;
use dcm_ingest::gate::{LiveGate, RecordGate, map_bounds};
use dcm_ingest::learner::{Learner, Verdict};
use dcm_ingest::samplelog::{LogRecord, SampleLog};
use dcm_msgs::RssiSample;
use dcm_world::OccupancyMap;
use proptest::prelude::*;

fn rule() -> DataRule {
    DataRule {
        eps: -25.0,
        psi: -30.0,
        ..DataRule::default()
    }
}

fn bounds() -> [f64; 4] {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/dcm-rssi");
    map_bounds(&OccupancyMap::load_dir(&dir).expect("shipped map"))
}

fn gated() -> Learner {
    Learner::new(rule(), GpParams::default())
        .expect("params")
        .with_gate(RecordGate::new(
            &PlausibilityConfig::default(),
            Some(bounds()),
            0.05,
        ))
}

fn rec(k: u64, rssi: f32, x: f64) -> LogRecord {
    LogRecord {
        stamp_ns: 1_000 + k,
        tx: (k % 2) as u16,
        rx: 1 - (k % 2) as u16,
        rssi_db: rssi,
        tx_pos: [x, 1.0 + 0.01 * k as f64],
        rx_pos: [-2.0, 0.5],
    }
}

fn good(k: u64) -> LogRecord {
    rec(k, -20.0 - (k % 7) as f32, -3.0 + 0.02 * k as f64)
}

#[test]
fn implausible_samples_reach_neither_the_log_nor_the_gp() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut l = gated();
    let (mut log, _) = SampleLog::open(dir.path(), &rule(), false, |_| {}).expect("open");
    let mut goods = 0u64;
    for k in 0..60 {
        let r = match k % 3 {
            0 => rec(k, 3276.7, -3.0), // the measured attack: +3276.7 dBm
            1 => rec(k, -40.0, 25.0),  // a position far off the map
            _ => {
                goods += 1;
                good(k)
            }
        };
        let v = l.ingest_record(&r, &mut log);
        match k % 3 {
            0 => assert_eq!(v, Verdict::Implausible(Implausible::RssiRange)),
            1 => assert_eq!(v, Verdict::Implausible(Implausible::OffMap)),
            _ => assert_eq!(v, Verdict::Learned),
        }
    }
    log.sync().expect("sync");
    assert_eq!(l.samples_total(), goods);
    assert_eq!(l.gated_live().reason_total(Implausible::RssiRange), 20);
    assert_eq!(l.gated_live().reason_total(Implausible::OffMap), 20);
    assert!(
        l.gp().labels().iter().all(|y| y.abs() < 10.0),
        "{:?}",
        l.gp().labels()
    );
    // The log holds exactly the plausible ones.
    let mut back = vec![];
    let (_, rep) = SampleLog::open(dir.path(), &rule(), false, |r| back.push(*r)).expect("reopen");
    assert_eq!(rep.records(), goods);
    assert!(back.iter().all(|r| r.rssi_db <= 0.0 && r.tx_pos[0] < 0.0));
}

#[test]
fn forged_records_of_an_old_log_are_dropped_and_counted_on_replay() {
    let dir = tempfile::tempdir().expect("tempdir");
    // An old log written without the gates: 100 good records and 28 forged +3276.7 dBm.
    {
        let (mut log, _) = SampleLog::open(dir.path(), &rule(), false, |_| {}).expect("open");
        for k in 0..128u64 {
            let r = if k % 4 == 1 && k / 4 < 28 {
                rec(k, 3276.7, -3.0)
            } else {
                good(k)
            };
            log.append(&r);
        }
        log.sync().expect("sync");
    }
    let mut l = gated();
    let mut verdicts = vec![];
    let (_, rep) =
        SampleLog::open(dir.path(), &rule(), false, |r| verdicts.push(l.replay(r))).expect("open");
    l.refresh();
    assert_eq!(rep.records(), 128, "every record is read");
    assert_eq!(l.gated_replay().reason_total(Implausible::RssiRange), 28);
    assert_eq!(l.gated_replay().total(), 28);
    assert_eq!(l.replayed(), 100);
    assert_eq!(l.samples_total(), 100);
    assert_eq!(
        verdicts
            .iter()
            .filter(|v| matches!(v, Verdict::Implausible(_)))
            .count(),
        28
    );
    // Not one label of a forged record: +3276.7 - eps would be ~3300.
    assert!(l.gp().labels().iter().all(|y| y.abs() < 10.0));
    // The same learner without the forged records has the same GP.
    let mut clean = gated();
    let mut sink: Vec<LogRecord> = vec![];
    for k in 0..128u64 {
        if !(k % 4 == 1 && k / 4 < 28) {
            clean.ingest_record(&good(k), &mut sink);
        }
    }
    clean.refresh();
    assert_eq!(clean.gp().labels(), l.gp().labels());
    assert_eq!(clean.gp().inputs(), l.gp().inputs());
}

#[test]
fn live_gate_drops_jumping_poses_and_impossible_readings() {
    let mut g = LiveGate::new(&PlausibilityConfig::default(), 2, Some(bounds()));
    let now = 100_000_000_000u64;
    let ms = 1_000_000u64;
    assert!(g.pose(0, now - 100 * ms, -2.0, 1.0, now).is_ok());
    // 3 m in 50 ms: 60 m/s.
    assert_eq!(
        g.pose(0, now - 50 * ms, 1.0, 1.0, now),
        Err(Implausible::OffMap)
    );
    assert_eq!(
        g.pose(0, now - 40 * ms, -2.0, 3.0, now),
        Err(Implausible::Jump)
    );
    assert!(g.pose(0, now - 30 * ms, -2.0, 1.05, now).is_ok());
    assert_eq!(
        g.pose(1, now + 10_000 * ms, -2.0, 1.0, now),
        Err(Implausible::Future)
    );
    assert_eq!(g.pose_counts().total(), 3);
    let s = RssiSample {
        tx: 1,
        rx: 0,
        rssi_db: 3276.7,
        stamp_ns: now,
    };
    assert_eq!(g.reading(&s, now), Err(Implausible::RssiRange));
    assert_eq!(g.reading_counts().get(0, Implausible::RssiRange), 1);
}

proptest! {
    #[test]
    fn a_record_is_learned_iff_its_rssi_is_in_range(rssi in -400.0f32..4000.0, x in -6.0f64..1.0) {
        let mut l = gated();
        let mut sink: Vec<LogRecord> = vec![];
        let r = rec(2, rssi, x);
        let v = l.ingest_record(&r, &mut sink);
        let b = bounds();
        let on_map = x >= b[0] - 0.1 && x <= b[2] + 0.1;
        let in_range = (-100.0..=0.0).contains(&f64::from(rssi));
        if !in_range || !on_map {
            prop_assert!(matches!(v, Verdict::Implausible(_)), "{v:?}");
            prop_assert!(sink.is_empty());
            prop_assert_eq!(l.gp().len(), 0);
        } else {
            prop_assert!(!matches!(v, Verdict::Implausible(_)), "{v:?}");
        }
        prop_assert_eq!(l.gated_live().total() + sink.len() as u64 + l.counts().below_psi, 1);
    }
}
