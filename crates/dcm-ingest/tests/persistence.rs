//! The sample log against an independent oracle: a GP fed the same samples directly, never
//! through the log.

use std::fs;
use std::path::Path;

use dcm_core::data::DataRule;
use dcm_core::gp::GpParams;
use dcm_ingest::learner::{Learner, Verdict};
use dcm_ingest::samplelog::{HEADER_LEN, LOG_FILE, LogError, LogRecord, RECORD_LEN, SampleLog};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rule() -> DataRule {
    DataRule {
        eps: -25.0,
        psi: -30.0,
        ..DataRule::default()
    }
}

/// A small budget so that merges and evictions both happen.
fn params() -> GpParams {
    GpParams {
        sigma_f: 5.0,
        length: 0.4,
        noise_var: 6.0,
        budget: 40,
        merge_radius: 0.1,
        count_cap: 4,
        ..Default::default()
    }
}

/// Readings along a random walk of two robots (so that many land near earlier ones), some
/// below psi, one non-finite.
fn readings(n: usize, seed: u64) -> Vec<LogRecord> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut a, mut b) = ([0.0f64, 0.0], [1.0f64, 0.5]);
    (0..n)
        .map(|k| {
            for p in [&mut a, &mut b] {
                p[0] = (p[0] + rng.random_range(-0.08..0.08)).clamp(-2.0, 2.0);
                p[1] = (p[1] + rng.random_range(-0.08..0.08)).clamp(-2.0, 2.0);
            }
            let (tx, rx, tp, rp) = if k % 2 == 0 {
                (0, 1, a, b)
            } else {
                (1, 0, b, a)
            };
            LogRecord {
                stamp_ns: 1_000 + k as u64,
                tx,
                rx,
                rssi_db: if k == 7 {
                    f32::NAN
                } else {
                    rng.random_range(-34.0f32..-12.0)
                },
                tx_pos: tp,
                rx_pos: rp,
            }
        })
        .collect()
}

fn fresh() -> Learner {
    Learner::new(rule(), params()).unwrap()
}

/// The oracle: the same readings fed straight into a GP, no log involved.
fn oracle(recs: &[LogRecord]) -> Learner {
    let mut l = fresh();
    let mut sink: Vec<LogRecord> = vec![];
    for r in recs {
        l.ingest_record(r, &mut sink);
    }
    l
}

fn assert_same_model(got: &mut Learner, want: &mut Learner) {
    assert_eq!(got.gp().inputs(), want.gp().inputs(), "inputs");
    assert_eq!(got.gp().labels(), want.gp().labels(), "labels");
    assert_eq!(got.gp().counts(), want.gp().counts(), "per-point counts");
    let (g, w) = (got.counts(), want.counts());
    assert_eq!(
        (g.merged, g.appended, g.evicted),
        (w.merged, w.appended, w.evicted),
        "merge/append/evict counts"
    );
    assert_eq!(got.samples_total(), want.samples_total());
    assert_eq!(got.gp_mut().alpha(), want.gp_mut().alpha(), "alpha");
}

/// Writes `recs` through a learner into a new log in `dir`; returns the learner.
fn write_log(dir: &Path, recs: &[LogRecord]) -> Learner {
    let (mut log, rep) = SampleLog::open(dir, &rule(), false, |_| {}).unwrap();
    assert!(rep.created);
    let mut l = fresh();
    for r in recs {
        l.ingest_record(r, &mut log);
    }
    log.sync().unwrap();
    l
}

/// Opens the log in `dir` into a fresh learner.
fn reload(dir: &Path) -> (Learner, dcm_ingest::samplelog::LoadReport) {
    let mut l = fresh();
    let (_log, rep) = SampleLog::open(dir, &rule(), false, |r| {
        l.replay(r);
    })
    .unwrap();
    l.refresh();
    (l, rep)
}

/// The accepted readings (what the log holds), in order.
fn accepted(recs: &[LogRecord]) -> Vec<LogRecord> {
    let mut l = fresh();
    let mut sink = vec![];
    for r in recs {
        l.ingest_record(r, &mut sink);
    }
    sink
}

#[test]
fn reload_rebuilds_the_same_gp() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(400, 1);
    let mut written = write_log(dir.path(), &recs);
    let (mut loaded, rep) = reload(dir.path());
    let n = accepted(&recs).len();
    assert!(n > 250 && n < 400, "{n}");
    assert_eq!(rep.records(), n as u64);
    assert_eq!(rep.corrupt_records(), 0);
    assert!(!rep.truncated_record());
    let c = written.counts();
    assert!(c.merged > 20 && c.evicted > 20 && c.below_psi > 20, "{c:?}");
    assert_same_model(&mut loaded, &mut written);
    assert_same_model(&mut loaded, &mut oracle(&recs));
    let len = fs::metadata(dir.path().join(LOG_FILE)).unwrap().len();
    assert_eq!(len, (HEADER_LEN + n * RECORD_LEN) as u64);
}

#[test]
fn a_restart_continues_like_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(300, 2);
    // First run: 170 readings, then the process stops.
    write_log(dir.path(), &recs[..170]);
    // Second run: replay, then the rest live, appended to the same log.
    let mut l = fresh();
    let (mut log, rep) = SampleLog::open(dir.path(), &rule(), false, |r| {
        l.replay(r);
    })
    .unwrap();
    assert!(!rep.created);
    for r in &recs[170..] {
        l.ingest_record(r, &mut log);
    }
    log.sync().unwrap();
    assert_same_model(&mut l, &mut oracle(&recs));
    // And a third start sees all of it.
    let (mut again, rep) = reload(dir.path());
    assert_eq!(rep.records(), accepted(&recs).len() as u64);
    assert_same_model(&mut again, &mut oracle(&recs));
}

#[test]
fn truncating_the_last_record_anywhere_loses_only_that_record() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(60, 3);
    write_log(dir.path(), &recs);
    let acc = accepted(&recs);
    let n = acc.len();
    let path = dir.path().join(LOG_FILE);
    let full = fs::read(&path).unwrap();
    let last = HEADER_LEN + (n - 1) * RECORD_LEN;
    let mut want = oracle(&acc[..n - 1]);
    for k in 0..RECORD_LEN {
        fs::write(&path, &full[..last + k]).unwrap();
        let (mut l, rep) = reload(dir.path());
        assert_eq!(rep.records(), (n - 1) as u64, "cut at +{k}");
        assert_eq!(rep.truncated_record(), k > 0, "cut at +{k}");
        assert_eq!(rep.cut_bytes, k as u64);
        assert_eq!(rep.corrupt_records(), 0);
        // The file now ends at the last good record, ready for appends.
        assert_eq!(fs::metadata(&path).unwrap().len(), last as u64);
        assert_same_model(&mut l, &mut want);
    }
}

#[test]
fn a_flipped_byte_in_the_middle_skips_only_that_record() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(80, 4);
    write_log(dir.path(), &recs);
    let acc = accepted(&recs);
    let n = acc.len();
    let m = n / 2;
    let path = dir.path().join(LOG_FILE);
    let full = fs::read(&path).unwrap();
    let mut without_m: Vec<LogRecord> = acc.clone();
    without_m.remove(m);
    let mut want = oracle(&without_m);
    for byte in 0..RECORD_LEN {
        let mut bad = full.clone();
        bad[HEADER_LEN + m * RECORD_LEN + byte] ^= 0x10;
        fs::write(&path, &bad).unwrap();
        let (mut l, rep) = reload(dir.path());
        assert_eq!(rep.records(), (n - 1) as u64, "byte {byte}");
        assert_eq!(rep.corrupt_records(), 1, "byte {byte}");
        assert_eq!(rep.scan.corrupt_spans, 1);
        assert!(!rep.truncated_record());
        assert_eq!(rep.cut_bytes, 0, "a middle record is skipped, not cut");
        assert_same_model(&mut l, &mut want);
    }
}

#[test]
fn a_log_for_another_eps_is_refused_unless_discarded() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(30, 5);
    write_log(dir.path(), &recs);
    let path = dir.path().join(LOG_FILE);
    let before = fs::read(&path).unwrap();
    let other = DataRule {
        eps: -20.0,
        ..rule()
    };
    let err = SampleLog::open(dir.path(), &other, false, |_| {}).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, LogError::RuleMismatch { .. }), "{err:?}");
    assert!(
        msg.contains("eps = -25 dB") && msg.contains("eps = -20 dB"),
        "{msg}"
    );
    assert!(msg.contains("--discard-state"), "{msg}");
    assert_eq!(
        fs::read(&path).unwrap(),
        before,
        "refusal leaves the file alone"
    );
    // Another psi too.
    let other_psi = DataRule {
        psi: -35.0,
        ..rule()
    };
    assert!(matches!(
        SampleLog::open(dir.path(), &other_psi, false, |_| {}),
        Err(LogError::RuleMismatch { .. })
    ));
    // --discard-state: moved aside intact, a new empty log for the new rule.
    let mut replayed = 0;
    let (_log, rep) = SampleLog::open(dir.path(), &other, true, |_| replayed += 1).unwrap();
    assert_eq!(replayed, 0);
    assert!(rep.created);
    let aside = rep.discarded_to.unwrap();
    assert_eq!(fs::read(&aside).unwrap(), before);
    assert_eq!(fs::metadata(&path).unwrap().len(), HEADER_LEN as u64);
    let (_log, rep) = SampleLog::open(dir.path(), &other, false, |_| {}).unwrap();
    assert!(!rep.created && rep.records() == 0);
}

#[test]
fn damaged_or_foreign_headers_are_refused_and_partial_ones_restarted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(LOG_FILE);
    fs::write(&path, b"hello, this is not a sample log at all, no no").unwrap();
    let err = SampleLog::open(dir.path(), &rule(), false, |_| {}).unwrap_err();
    assert!(matches!(err, LogError::BadHeader { .. }), "{err:?}");
    assert!(err.to_string().contains("bad magic"), "{err}");
    // A header with a flipped bit.
    write_log(&dir.path().join("b"), &readings(5, 6));
    let pb = dir.path().join("b").join(LOG_FILE);
    let mut bytes = fs::read(&pb).unwrap();
    bytes[20] ^= 4;
    fs::write(&pb, &bytes).unwrap();
    let err = SampleLog::open(&dir.path().join("b"), &rule(), false, |_| {}).unwrap_err();
    assert!(err.to_string().contains("checksum"), "{err}");
    // A crash while creating the log: fewer bytes than a header. Nothing to lose: restarted.
    let pc = dir.path().join("c");
    fs::create_dir_all(&pc).unwrap();
    let header = fs::read(&pb).unwrap()[..HEADER_LEN - 3].to_vec();
    fs::write(pc.join(LOG_FILE), &header).unwrap();
    let (_log, rep) = SampleLog::open(&pc, &rule(), false, |_| {}).unwrap();
    assert!(rep.created);
    assert_eq!(rep.partial_header_bytes, (HEADER_LEN - 3) as u64);
    assert_eq!(
        fs::metadata(pc.join(LOG_FILE)).unwrap().len(),
        HEADER_LEN as u64
    );
}

#[test]
fn appends_after_a_cut_tail_follow_the_last_good_record() {
    let dir = tempfile::tempdir().unwrap();
    let recs = readings(40, 7);
    write_log(dir.path(), &recs[..20]);
    let path = dir.path().join(LOG_FILE);
    // A crash mid-write: half a record of garbage at the end.
    let mut f = fs::read(&path).unwrap();
    f.extend_from_slice(&[0xAB; RECORD_LEN / 2]);
    fs::write(&path, &f).unwrap();
    let mut l = fresh();
    let (mut log, rep) = SampleLog::open(dir.path(), &rule(), false, |r| {
        l.replay(r);
    })
    .unwrap();
    assert!(rep.truncated_record());
    for r in &recs[20..] {
        l.ingest_record(r, &mut log);
    }
    log.sync().unwrap();
    let (mut again, rep) = reload(dir.path());
    assert_eq!(rep.corrupt_records(), 0);
    assert!(!rep.truncated_record());
    assert_same_model(&mut again, &mut oracle(&recs));
    assert_same_model(&mut l, &mut oracle(&recs));
}

#[test]
fn only_accepted_samples_are_logged() {
    let dir = tempfile::tempdir().unwrap();
    let (mut log, _) = SampleLog::open(dir.path(), &rule(), false, |_| {}).unwrap();
    let mut l = fresh();
    let mut r = readings(1, 8)[0];
    r.rssi_db = -30.5;
    assert_eq!(l.ingest_record(&r, &mut log), Verdict::BelowPsi);
    r.rssi_db = f32::NAN;
    assert_eq!(l.ingest_record(&r, &mut log), Verdict::Rejected);
    r.rssi_db = -30.0;
    assert_eq!(l.ingest_record(&r, &mut log), Verdict::Learned);
    log.sync().unwrap();
    assert_eq!(log.counters().written, 1);
    let mut got = vec![];
    SampleLog::open(dir.path(), &rule(), false, |x| got.push(*x)).unwrap();
    assert_eq!(got, vec![r]);
}
