//! `dcm-sim experiment` writes an MCAP recording next to its CSV: read back with the `mcap`
//! reader it holds every topic with one message per step (snapshots at the publish rate),
//! timestamps in order, values that agree with the CSV (written by separate code), and
//! `dcm-sim replay` reproduces its commands bit for bit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use dcm_record::reader::{Recording, read_parts};
use dcm_record::topics::{self, Input, Output, Setup, Status};

const STEPS: usize = 120;
const DT_NS: u64 = 50_000_000;

fn out_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("dcm-sim-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sim() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dcm-sim"));
    c.current_dir(root());
    c
}

/// The CSV's columns by name, one map per row.
fn csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn num(row: &BTreeMap<String, String>, k: &str) -> f64 {
    row[k].parse().unwrap()
}

fn check_recording(rec: &Recording, csv_rows: &[BTreeMap<String, String>], snapshots: u64) {
    let c = rec.counts();
    for t in [
        topics::TF,
        topics::ROBOTS,
        topics::SCENE,
        topics::STATUS,
        topics::TREE,
        topics::READINGS,
        topics::INPUT,
        topics::OUTPUT,
    ] {
        assert_eq!(c.get(t), Some(&(STEPS as u64)), "{t}: {c:?}");
        let times: Vec<u64> = rec.topic(t).map(|m| m.log_time).collect();
        let expect: Vec<u64> = (0..STEPS as u64).map(|k| k * DT_NS).collect();
        assert_eq!(times, expect, "{t}");
    }
    assert_eq!(c.get(topics::SETUP), Some(&1));
    assert_eq!(c.get(topics::MODEL).copied().unwrap_or(0), snapshots);
    assert!(c.get(topics::LOG).copied().unwrap_or(0) >= 1);
    // Every topic in time order, and the file's own summary counts what the reader read.
    let mut last: BTreeMap<&str, u64> = BTreeMap::new();
    for m in &rec.messages {
        let l = last.entry(m.topic.as_str()).or_default();
        assert!(m.log_time >= *l, "{} goes back in time", m.topic);
        *l = m.log_time;
    }
    assert_eq!(rec.summary_counts, c);
    // The well-known schemas.
    assert_eq!(
        rec.topic(topics::SCENE).next().unwrap().schema,
        "foxglove.SceneUpdate"
    );
    assert_eq!(
        rec.topic(topics::TF).next().unwrap().schema,
        "foxglove.FrameTransforms"
    );
    // Values against the CSV (5 decimals there).
    assert_eq!(csv_rows.len(), STEPS);
    let n = 5;
    for ((s, (i, o)), row) in rec
        .topic(topics::STATUS)
        .zip(rec.topic(topics::INPUT).zip(rec.topic(topics::OUTPUT)))
        .zip(csv_rows)
    {
        let s: Status = s.json().unwrap();
        let i: Input = i.json().unwrap();
        let o: Output = o.json().unwrap();
        assert_eq!(s.tick.to_string(), row["step"]);
        assert!((s.lambda2.unwrap() - num(row, "lambda2_smooth")).abs() < 1e-5);
        assert!((s.perturbation.unwrap() - num(row, "perturbation")).abs() < 1e-6);
        assert_eq!(s.outcome, row["qp_outcome"]);
        for k in 0..n {
            assert!((i.x[k][0] - num(row, &format!("x{k}"))).abs() < 1e-5);
            assert!((o.u[k][1] - num(row, &format!("u_y{k}"))).abs() < 1e-5);
            assert!((o.u_ref[k][0] - num(row, &format!("uref_x{k}"))).abs() < 1e-5);
        }
    }
}

#[test]
fn experiment_recording_holds_every_topic_and_replays_bit_identically() {
    let out = out_dir();
    let st = sim()
        .args(["experiment", "--methods", "dcm,mccst-0.7", "--steps"])
        .arg(STEPS.to_string())
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());

    // DCM: 120 steps of 0.05 s, snapshots at 2 Hz of simulated time from t = 0: 12.
    let dcm = read_parts(&out.join("dcm.mcap")).unwrap();
    check_recording(&dcm, &csv(&out.join("dcm.csv")), 12);
    let setup: Setup = dcm.topic(topics::SETUP).next().unwrap().json().unwrap();
    assert_eq!(setup.method, "dcm");
    assert_eq!(setup.steps, Some(STEPS));
    // MCCST publishes no model.
    let mccst = read_parts(&out.join("mccst-0.7.mcap")).unwrap();
    check_recording(&mccst, &csv(&out.join("mccst-0.7.csv")), 0);

    // The replay through the policy, in the library ...
    for rec in [&dcm, &mccst] {
        let r = dcm_sim::replay::replay(rec, Default::default()).unwrap();
        assert_eq!(r.steps, STEPS);
        assert_eq!(r.mismatched_steps, 0, "{r:?}");
        assert_eq!(r.max_abs_diff, 0.0);
    }
    // ... and from the command line; without the snapshots the commands differ once the
    // warm-up (2 s = step 40) is over, so the comparison can fail.
    let ok = sim()
        .arg("replay")
        .arg(out.join("dcm.mcap"))
        .output()
        .unwrap();
    assert!(ok.status.success());
    assert!(String::from_utf8_lossy(&ok.stdout).contains("0 steps differ"));
    let bad = sim()
        .args(["replay", "--drop-models"])
        .arg(out.join("dcm.mcap"))
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let r = dcm_sim::replay::replay(&dcm, dcm_sim::replay::ReplayOptions { drop_models: true })
        .unwrap();
    assert!(
        r.mismatched_steps > 0 && r.first_mismatch >= Some(40),
        "{r:?}"
    );

    // The recording drawn from above (the README's picture).
    let png = out.join("render.png");
    let st = sim()
        .arg("render")
        .arg(out.join("dcm.mcap"))
        .arg("--out")
        .arg(&png)
        .status()
        .unwrap();
    assert!(st.success());
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);

    // A corrupt recording is a clear error.
    let bad_file = out.join("bad.mcap");
    let bytes = std::fs::read(out.join("dcm.mcap")).unwrap();
    std::fs::write(&bad_file, &bytes[..bytes.len() / 3]).unwrap();
    let e = sim().arg("replay").arg(&bad_file).output().unwrap();
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("bad.mcap"));

    // --mcap names the file; --no-mcap writes none.
    let one = out.join("one");
    let st = sim()
        .args([
            "experiment",
            "--methods",
            "mccst-1.2",
            "--steps",
            "10",
            "--out",
        ])
        .arg(&one)
        .arg("--mcap")
        .arg(one.join("x.mcap"))
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(
        read_parts(&one.join("x.mcap")).unwrap().counts()[topics::OUTPUT],
        10
    );
    let none = out.join("none");
    let st = sim()
        .args([
            "experiment",
            "--methods",
            "mccst-1.2",
            "--steps",
            "5",
            "--no-mcap",
            "--out",
        ])
        .arg(&none)
        .status()
        .unwrap();
    assert!(st.success());
    assert!(!none.join("mccst-1.2.mcap").exists());
    // The shipped Foxglove layout plots fields the recording has.
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("config/foxglove-layout.json")).unwrap(),
    )
    .unwrap();
    let status = serde_json::to_value(
        dcm.topic(topics::STATUS)
            .nth(60)
            .unwrap()
            .json::<Status>()
            .unwrap(),
    )
    .unwrap();
    let mut plotted = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            let field = path
                .strip_prefix("/dcm/status.")
                .unwrap_or_else(|| panic!("{id}: {path}"));
            assert!(
                status[field].is_number(),
                "{id}: {path} is not a number in {status}"
            );
            plotted += 1;
        }
        // `/dcm/map` is the monitor's (it needs the daemons' snapshots): tests/monitor.rs.
        for t in panel["topics"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(t, _)| t)
            .filter(|t| *t != topics::MAP)
        {
            assert!(
                dcm.topic(t).next().is_some(),
                "{id}: topic {t} is not recorded"
            );
        }
        if let Some(t) = panel["topicPath"].as_str() {
            assert!(
                dcm.topic(t).next().is_some(),
                "{id}: topic {t} is not recorded"
            );
        }
    }
    assert_eq!(plotted, 5);
    let _ = std::fs::remove_dir_all(&out);
}
