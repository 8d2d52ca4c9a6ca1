//! A recording written with the recorder is read back with the `mcap` reader: every topic,
//! counts, order, exact floats, rotation, and a corrupt file is an error.

use dcm_record::foxglove::messages::{PosesInFrame, SceneUpdate, log::Level};
use dcm_record::reader::{read, read_parts};
use dcm_record::scene::{self, RobotPose};
use dcm_record::topics::{self, Status, TreeEdge};
use dcm_record::{Compression, RecordOptions, Recorder, part_path};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("dcm-record-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn status(k: u64, lambda2: f64) -> Status {
    Status {
        t_ns: k * 50_000_000,
        tick: k,
        outcome: "solved".into(),
        lambda2: topics::finite(lambda2),
        d_min: Some(0.3 + k as f64 * 1e-3),
        perturbation: Some(1.0 / 3.0 * k as f64),
        tick_us: 812.5,
        slack: None,
        min_tree_h: Some(-0.1),
        gp_size: 10,
        model_seq: 1,
        warming_up: false,
        task_held: false,
        states_seq: 0,
        rssi_seq: 0,
        rssi_batches: 0,
        clock_stop: None,
    }
}

#[test]
fn every_topic_reads_back_in_order_with_exact_values() {
    let dir = tmp("all");
    let path = dir.join("run.mcap");
    let mut r = Recorder::new(Some(RecordOptions {
        path: path.clone(),
        max_bytes: 0,
        compression: Default::default(),
    }))
    .unwrap();
    let robots = [
        RobotPose {
            id: 0,
            x: 0.1,
            y: 0.2,
            theta: 0.3,
        },
        RobotPose {
            id: 1,
            x: 1.0 / 7.0,
            y: -2.5,
            theta: -1.0,
        },
    ];
    let steps = 25u64;
    for k in 0..steps {
        let t = k * 50_000_000;
        r.tf(t, &scene::frame_transforms(t, &robots)).unwrap();
        r.robots(t, &scene::poses(t, &robots)).unwrap();
        let tree = [TreeEdge {
            a: 0,
            b: 1,
            h_ab: Some(1.5),
            h_ba: Some(-0.25),
        }];
        r.scene(t, &scene::scene(t, &robots, &tree, &[(0, 1)], &[]))
            .unwrap();
        // A NaN lambda_2 is recorded as null.
        let l2 = if k == 3 { f64::NAN } else { 0.1 * k as f64 };
        r.json(topics::STATUS, t, &status(k, l2)).unwrap();
        if k % 5 == 0 {
            r.log_line(t, Level::Info, "test", &format!("step {k}"))
                .unwrap();
        }
    }
    let files = r.close().unwrap();
    assert_eq!(files, vec![path.clone()]);

    let rec = read(&path).unwrap();
    let c = rec.counts();
    assert_eq!(c[topics::TF], steps);
    assert_eq!(c[topics::ROBOTS], steps);
    assert_eq!(c[topics::SCENE], steps);
    assert_eq!(c[topics::STATUS], steps);
    assert_eq!(c[topics::LOG], 5);
    // The writer's own summary agrees with what the reader found.
    assert_eq!(rec.summary_counts.get(topics::STATUS), Some(&steps));
    for t in [topics::TF, topics::ROBOTS, topics::SCENE, topics::STATUS] {
        let times: Vec<u64> = rec.topic(t).map(|m| m.log_time).collect();
        let expect: Vec<u64> = (0..steps).map(|k| k * 50_000_000).collect();
        assert_eq!(times, expect, "{t}");
    }
    let statuses: Vec<Status> = rec
        .topic(topics::STATUS)
        .map(|m| m.json().unwrap())
        .collect();
    for (k, s) in statuses.iter().enumerate() {
        let l2 = if k == 3 { f64::NAN } else { 0.1 * k as f64 };
        assert_eq!(*s, status(k as u64, l2));
        // Bit-exact doubles through JSON.
        assert_eq!(
            s.perturbation.unwrap().to_bits(),
            (1.0 / 3.0 * k as f64).to_bits()
        );
    }
    assert_eq!(statuses[3].lambda2, None);
    let p: PosesInFrame = rec.topic(topics::ROBOTS).next().unwrap().proto().unwrap();
    assert_eq!(p.poses.len(), 2);
    assert_eq!(p.poses[1].position.unwrap().x, 1.0 / 7.0);
    let s: SceneUpdate = rec.topic(topics::SCENE).next().unwrap().proto().unwrap();
    assert!(s.entities.iter().any(|e| e.id == "tree"));
    let schema = &rec.topic(topics::SCENE).next().unwrap().schema;
    assert_eq!(schema, "foxglove.SceneUpdate");
}

#[test]
fn rotation_bounds_each_part_and_keeps_every_message() {
    let dir = tmp("rot");
    let path = dir.join("run.mcap");
    // A stale part of an earlier recording is removed at start.
    std::fs::write(part_path(&path, 7), b"old").unwrap();
    std::fs::write(part_path(&path, 1), b"old").unwrap();
    let mut r = Recorder::new(Some(RecordOptions {
        path: path.clone(),
        max_bytes: 20_000,
        compression: Default::default(),
    }))
    .unwrap();
    let n = 400u64;
    let mut bytes = 0;
    for k in 0..n {
        let s = status(k, 0.5);
        bytes += serde_json::to_vec(&s).unwrap().len();
        r.json(topics::STATUS, k, &s).unwrap();
    }
    let files = r.close().unwrap();
    assert!(
        files.len() >= bytes / 20_000,
        "{} parts for {bytes} bytes",
        files.len()
    );
    assert_eq!(files[1], part_path(&path, 1));
    for f in &files {
        // Each part: the message bytes bound plus the MCAP records around them.
        let len = std::fs::metadata(f).unwrap().len();
        assert!(len < 20_000 + 12_000, "{} is {len} bytes", f.display());
        // Every part stands alone (its own schema, channel and index).
        assert!(read(f).unwrap().messages.len() > 10);
    }
    let rec = read_parts(&path).unwrap();
    assert_eq!(rec.files.len(), files.len());
    let ticks: Vec<u64> = rec
        .topic(topics::STATUS)
        .map(|m| m.json::<Status>().unwrap().tick)
        .collect();
    assert_eq!(ticks, (0..n).collect::<Vec<_>>());
}

#[test]
fn a_corrupt_file_is_an_error_not_a_panic() {
    let dir = tmp("bad");
    let path = dir.join("run.mcap");
    let mut r = Recorder::new(Some(RecordOptions {
        path: path.clone(),
        max_bytes: 0,
        // Uncompressed: the flipped bytes land in the messages' framing or payload (in a
        // compressed file the middle may be the index; the chunk CRC covers the rest).
        compression: Compression::None,
    }))
    .unwrap();
    for k in 0..50 {
        r.json(topics::STATUS, k, &status(k, 0.5)).unwrap();
    }
    r.close().unwrap();
    let good = std::fs::read(&path).unwrap();
    let bad = dir.join("bad.mcap");
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    for b in &mut flipped[mid - 40..mid] {
        *b ^= 0xA5;
    }
    for data in [
        &good[..good.len() / 2],
        &b"not an mcap at all"[..],
        &flipped[..],
    ] {
        std::fs::write(&bad, data).unwrap();
        match read(&bad) {
            Err(e) => assert!(e.to_string().contains("bad.mcap"), "{e}"),
            // A flip inside a message payload may leave the framing valid; the payload
            // then fails to decode instead.
            Ok(rec) => assert!(
                rec.messages.len() < 50
                    || rec
                        .topic(topics::STATUS)
                        .any(|m| m.json::<Status>().is_err())
            ),
        }
    }
    assert!(read(&dir.join("missing.mcap")).is_err());
}

/// The same messages written with each chunk compression read back identical (the oracle:
/// the uncompressed file's messages); the compressed files are smaller.
#[test]
fn compressed_recordings_read_back_the_same_messages() {
    let dir = tmp("compression");
    let mut sizes = vec![];
    let mut reads = vec![];
    for (k, c) in [Compression::None, Compression::Zstd, Compression::Lz4]
        .into_iter()
        .enumerate()
    {
        let path = dir.join(format!("run-{k}.mcap"));
        let mut r = Recorder::new(Some(RecordOptions {
            path: path.clone(),
            max_bytes: 0,
            compression: c,
        }))
        .unwrap();
        for i in 0..400u64 {
            r.json(topics::STATUS, i * 1000, &status(i, 0.5 + i as f64 * 1e-3))
                .unwrap();
            let p = [RobotPose {
                id: 0,
                x: i as f64 * 0.01,
                y: 0.0,
                theta: 0.0,
            }];
            r.robots(i * 1000, &scene::poses(i * 1000, &p)).unwrap();
        }
        r.close().unwrap();
        sizes.push(std::fs::metadata(&path).unwrap().len());
        let rec = read(&path).unwrap();
        reads.push(
            rec.messages
                .iter()
                .map(|m| (m.topic.clone(), m.log_time, m.data.clone()))
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(reads[0].len(), 800);
    assert_eq!(reads[1], reads[0], "zstd");
    assert_eq!(reads[2], reads[0], "lz4");
    assert!(
        sizes[1] < sizes[0] && sizes[2] < sizes[0],
        "sizes none/zstd/lz4: {sizes:?}"
    );
    assert_eq!("zstd".parse::<Compression>(), Ok(Compression::Zstd));
    assert!("gzip".parse::<Compression>().is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}
