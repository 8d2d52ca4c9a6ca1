//! Bounded disk: the sample log compacts (oldest records first, every removal counted) at
//! `ingest.max_log_mb`, and `dcm-ingest prune` removes a robot's or a time range's samples
//! atomically.

mod common;

use std::process::Command;

use common::Stack;
use dcm_core::data::DataRule;
use dcm_ingest::samplelog::{HEADER_LEN, LogRecord, RECORD_LEN, SampleLog, rewrite};

fn rule() -> DataRule {
    DataRule {
        eps: -25.0,
        psi: -30.0,
        ..DataRule::default()
    }
}

fn rec(k: u64, tx: u16, rx: u16) -> LogRecord {
    LogRecord {
        stamp_ns: 1_000 + k,
        tx,
        rx,
        rssi_db: -20.0 - (k % 9) as f32,
        tx_pos: [-3.0 + 1e-4 * k as f64, 1.0],
        rx_pos: [-2.0, 0.5],
    }
}

#[test]
fn the_log_stays_under_its_bound_and_counts_every_compacted_record() {
    let dir = tempfile::tempdir().unwrap();
    let max = (HEADER_LEN + 100 * RECORD_LEN) as u64;
    let (mut log, _) = SampleLog::open(dir.path(), &rule(), false, |_| {}).unwrap();
    log.set_max_bytes(Some(max));
    let mut peak = 0u64;
    for k in 0..1000u64 {
        log.append(&rec(k, (k % 3) as u16, 3));
        if k % 7 == 6 {
            log.flush().unwrap();
            peak = peak.max(std::fs::metadata(log.path()).unwrap().len());
        }
    }
    log.sync().unwrap();
    let c = *log.counters();
    peak = peak.max(std::fs::metadata(log.path()).unwrap().len());
    assert!(peak <= max, "peak {peak} > bound {max}");
    assert!(c.compactions >= 10, "{c:?}");
    assert_eq!(c.dropped, 0);
    drop(log);
    let mut back = vec![];
    let (_, rep) = SampleLog::open(dir.path(), &rule(), false, |r| back.push(*r)).unwrap();
    // Every appended record is either in the file or counted as compacted.
    assert_eq!(rep.records() + c.compacted, 1000, "{c:?}");
    assert_eq!(rep.corrupt_records(), 0);
    // The newest ones, in order.
    let n = back.len() as u64;
    assert!(
        back.iter()
            .zip(1000 - n..)
            .all(|(r, k)| r.stamp_ns == 1_000 + k)
    );
}

#[test]
fn a_minute_at_20_robots_stays_within_the_bound() {
    // 20 robots x 19 peers x 20 Hz = 7600 samples/s, one flush per 50 ms loop.
    let dir = tempfile::tempdir().unwrap();
    let max = 8u64 << 20;
    let (mut log, _) = SampleLog::open(dir.path(), &rule(), false, |_| {}).unwrap();
    log.set_max_bytes(Some(max));
    let mut peak = 0;
    let mut k = 0u64;
    for _loop in 0..(60 * 20) {
        for _ in 0..380 {
            log.append(&rec(k, (k % 20) as u16, ((k + 1) % 20) as u16));
            k += 1;
        }
        log.flush().unwrap();
        peak = peak.max(log.good_len());
    }
    let c = *log.counters();
    assert_eq!(k, 456_000);
    assert!(peak <= max, "{peak}");
    let in_file = (log.good_len() - HEADER_LEN as u64) / RECORD_LEN as u64;
    assert_eq!(in_file + c.compacted, k, "{c:?}");
    assert_eq!(std::fs::metadata(log.path()).unwrap().len(), log.good_len());
}

#[test]
fn rewrite_keeps_what_it_is_told_and_prune_removes_a_robot() {
    let stack = Stack::new("prune");
    let state = stack.dir.path().join("state");
    {
        let (mut log, _) = SampleLog::open(&state, &rule(), false, |_| {}).unwrap();
        for k in 0..300u64 {
            log.append(&rec(k, (k % 3) as u16, ((k + 1) % 3) as u16));
        }
        log.sync().unwrap();
    }
    // Robot 2 is tx or rx in 2 of every 3 records.
    let out = Command::new(env!("CARGO_BIN_EXE_dcm-ingest"))
        .arg("--site")
        .arg(&stack.site_path)
        .args(["prune", "--robot", "2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{out:?}");
    assert!(
        stdout.contains("removed 200 of 300 records, kept 100"),
        "{stdout}"
    );
    let mut back = vec![];
    let (_, rep) = SampleLog::open(&state, &rule(), false, |r| back.push(*r)).unwrap();
    assert_eq!(rep.records(), 100);
    assert!(back.iter().all(|r| r.tx != 2 && r.rx != 2));
    // A time range: stamps [1000 + 30, 1000 + 60) of robots 0 -> 1 (k % 3 == 0).
    let out = Command::new(env!("CARGO_BIN_EXE_dcm-ingest"))
        .arg("--site")
        .arg(&stack.site_path)
        .args(["prune", "--from-ns", "1030", "--to-ns", "1060"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("removed 10 of 100 records, kept 90"),
        "{stdout}"
    );
    // No filter: refused, file untouched.
    let out = Command::new(env!("CARGO_BIN_EXE_dcm-ingest"))
        .arg("--site")
        .arg(&stack.site_path)
        .arg("prune")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let rep = rewrite(&state.join("samples.log"), |_, _| true, &[]).unwrap();
    assert_eq!((rep.read, rep.kept, rep.removed), (90, 90, 0));
    assert!(!state.join("samples.log.tmp").exists());
}
