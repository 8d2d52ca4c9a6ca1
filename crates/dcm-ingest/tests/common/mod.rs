//! Shared by the IPC tests: a temporary site on the shipped paper-5 scenario with its own
//! service prefix and state directory, a fake bridge that publishes poses and readings, and an
//! oracle GP built straight from the same readings.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dcm_config::Site;
use dcm_core::data::DataRuleExt;
use dcm_core::gp::{GpInput, OnlineGp};
use dcm_core::gp_view::PackedGp;
use dcm_core::{Vec2, gp::Posterior};
use dcm_msgs::ports::{DcmNode, Latest, Outbox};
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{
    ModelSnapshot, RobotState, RobotStates, RssiBatch, RssiSample, monotonic_ns, robot_flags,
};

pub const MS: u64 = 1_000_000;
pub const N: usize = 5;
/// Control point distance, written down independently of dcm-core.
pub const D: f64 = 0.05;

/// A temporary stack: site file, state directory and service prefix.
pub struct Stack {
    pub dir: tempfile::TempDir,
    pub site_path: PathBuf,
    pub prefix: String,
}

impl Stack {
    pub fn new(tag: &str) -> Stack {
        Stack::with_plausibility(tag, "")
    }

    /// A stack whose site's `[plausibility]` table also holds `extra` (TOML lines).
    pub fn with_plausibility(tag: &str, extra: &str) -> Stack {
        let dir = tempfile::tempdir().expect("tempdir");
        let prefix = unique_prefix(tag);
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let root = root.canonicalize().expect("workspace root");
        let mut text = format!(
            "name = \"{tag}\"\nscenario = \"{}\"\nworld = \"{}\"\nstate_dir = \"{}\"\nipc_prefix = \"{prefix}\"\n",
            root.join("config/paper-5.toml").display(),
            root.join("data/dcm-rssi").display(),
            dir.path().join("state").display(),
        );
        for i in 0..N {
            text.push_str(&format!(
                "[[robots]]\nid = {i}\naddr = \"127.0.0.1:{}\"\n",
                48_801 + i
            ));
        }
        text.push_str(
            "[ingest]\npublish_hz = 20.0\nmax_pairing_gap_ms = 100\npose_history = 256\n",
        );
        // The fake bridge stamps its data 10 s in the past (so every stamp is older than
        // "now"): let the age gate admit it.
        text.push_str(&format!(
            "[plausibility]\nmax_reading_age_ms = 60000\n{extra}"
        ));
        let site_path = dir.path().join("site.toml");
        std::fs::write(&site_path, text).expect("write site");
        Stack {
            dir,
            site_path,
            prefix,
        }
    }

    pub fn site(&self) -> Site {
        Site::load(&self.site_path).expect("site loads")
    }

    pub fn log_path(&self) -> PathBuf {
        self.dir.path().join("state").join("samples.log")
    }
}

/// Robot i drives straight at a constant velocity and heading: axle at time t (s after the
/// base stamp).
pub fn axle(i: usize, t: f64) -> (f64, f64, f64) {
    let i_f = i as f64;
    let x = -2.5 + 0.3 * i_f + 0.4 * (i_f - 2.0) * t;
    let y = 1.5 + 0.2 * (i % 2) as f64 + 0.3 * t;
    // Some headings beyond pi, to exercise the wrap.
    let theta = 0.3 + 1.1 * i_f;
    (x, y, theta)
}

/// The control point, computed here by hand.
pub fn control_point(i: usize, t: f64) -> [f64; 2] {
    let (x, y, th) = axle(i, t);
    [x + D * th.cos(), y + D * th.sin()]
}

/// A reading for the link tx -> rx at time t: falls with distance; every fifth below psi.
pub fn reading(tx: usize, rx: usize, t: f64, k: usize) -> f32 {
    if k.is_multiple_of(5) {
        return -33.0;
    }
    let (a, b) = (control_point(tx, t), control_point(rx, t));
    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    (-18.0 - 6.0 * d + 0.7 * tx as f64 - 0.3 * rx as f64) as f32
}

/// The fake bridge: publishes poses and readings.
pub struct Bridge {
    pub node: DcmNode,
    pub states: Outbox<RobotStates>,
    pub rssi: Outbox<RssiBatch>,
    /// Stamp of t = 0.
    pub base: u64,
}

/// One reading as sent, with its stamp.
#[derive(Debug, Clone, Copy)]
pub struct Sent {
    pub sample: RssiSample,
    /// Seconds after the base stamp.
    pub t: f64,
}

impl Bridge {
    pub fn new(prefix: &str) -> Bridge {
        let node = DcmNode::new("test-bridge", prefix).expect("node");
        let states = node.outbox::<RobotStates>().expect("states outbox");
        let rssi = node.notifying_outbox::<RssiBatch>().expect("rssi outbox");
        Bridge {
            node,
            states,
            rssi,
            // Well in the past: every stamp is older than "now".
            base: monotonic_ns() - 10_000 * MS,
        }
    }

    pub fn stamp(&self, t: f64) -> u64 {
        self.base + (t * 1e9).round() as u64
    }

    /// Poses of all robots every 20 ms for t in [t0, t1], paced so that the 2-deep queue never
    /// overflows.
    pub fn publish_poses(&mut self, t0_ms: u64, t1_ms: u64) {
        let mut t_ms = t0_ms;
        while t_ms <= t1_ms {
            let t = t_ms as f64 / 1000.0;
            let stamp = self.stamp(t);
            self.states
                .publish_in_place(|m| {
                    for i in 0..N {
                        let (x, y, theta) = axle(i, t);
                        m.push(RobotState {
                            id: i as u16,
                            flags: robot_flags::ALIVE | robot_flags::ENABLED,
                            telemetry_seq: 0,
                            x,
                            y,
                            theta,
                            v: 0.0,
                            w: 0.0,
                            stamp_ns: stamp,
                        })?;
                    }
                    Ok(())
                })
                .expect("publish states");
            std::thread::sleep(Duration::from_millis(8));
            t_ms += 20;
        }
    }

    /// `batches` batches of every directed link, 25 ms apart from `t0_ms`, plus three bad
    /// readings in the first batch (unknown robot, tx == rx, older than every pose).
    pub fn publish_readings(&mut self, t0_ms: u64, batches: usize, k0: usize) -> Vec<Sent> {
        let mut sent = vec![];
        let mut k = k0;
        for b in 0..batches {
            let mut this = vec![];
            for tx in 0..N {
                for rx in 0..N {
                    if tx == rx {
                        continue;
                    }
                    let t =
                        (t0_ms as f64 + 25.0 * b as f64 + 0.3 * this.len() as f64 + 0.1) / 1000.0;
                    this.push(Sent {
                        sample: RssiSample {
                            tx: tx as u16,
                            rx: rx as u16,
                            rssi_db: reading(tx, rx, t, k),
                            stamp_ns: self.stamp(t),
                        },
                        t,
                    });
                    k += 1;
                }
            }
            let bad = if b == 0 {
                vec![
                    RssiSample {
                        tx: 9,
                        rx: 0,
                        rssi_db: -10.0,
                        stamp_ns: self.stamp(0.1),
                    },
                    RssiSample {
                        tx: 2,
                        rx: 2,
                        rssi_db: -10.0,
                        stamp_ns: self.stamp(0.1),
                    },
                    RssiSample {
                        tx: 0,
                        rx: 1,
                        rssi_db: -10.0,
                        stamp_ns: self.base - MS,
                    },
                ]
            } else {
                vec![]
            };
            self.rssi
                .publish_in_place(|m| {
                    for s in this.iter().map(|s| s.sample).chain(bad.iter().copied()) {
                        m.push(s)?;
                    }
                    Ok(())
                })
                .expect("publish rssi");
            sent.extend(this);
            std::thread::sleep(Duration::from_millis(3));
        }
        sent
    }
}

/// The oracle: the scenario's GP fed the accepted readings at the hand-computed positions.
pub fn oracle(site: &Site, sent: &[Sent]) -> OnlineGp {
    let sc = &site.scenario;
    let mut gp = OnlineGp::new(sc.gp, 1).expect("gp");
    let mut counts = Default::default();
    for s in sent {
        let tx = control_point(usize::from(s.sample.tx), s.t);
        let rx = control_point(usize::from(s.sample.rx), s.t);
        sc.data
            .offer(
                &mut gp,
                Vec2::new(tx[0], tx[1]),
                Vec2::new(rx[0], rx[1]),
                f64::from(s.sample.rssi_db),
                &mut counts,
            )
            .expect("offer");
    }
    gp.refresh();
    gp
}

pub fn accepted(site: &Site, sent: &[Sent]) -> u64 {
    sent.iter()
        .filter(|s| f64::from(s.sample.rssi_db) >= site.scenario.data.psi)
        .count() as u64
}

/// A copy of a received snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCopy {
    pub seq: u64,
    pub stamp_ns: u64,
    pub samples_total: u64,
    pub x: Vec<GpInput>,
    pub alpha: Vec<f64>,
    pub chol: Vec<f64>,
    pub sigma_f: f64,
    pub length: f64,
    pub eps: f64,
    pub kind: u32,
    pub beta: f64,
    pub margin: f64,
}

impl ModelCopy {
    pub fn of(m: &ModelSnapshot) -> ModelCopy {
        ModelCopy {
            seq: m.header.seq,
            stamp_ns: m.header.stamp_ns,
            samples_total: m.samples_total,
            x: m.inputs().expect("inputs").to_vec(),
            alpha: m.alphas().expect("alpha").to_vec(),
            chol: m.chol_packed().expect("chol").to_vec(),
            sigma_f: m.sigma_f,
            length: m.length,
            eps: m.eps,
            kind: m.barrier_kind,
            beta: m.barrier_beta,
            margin: m.barrier_margin,
        }
    }

    pub fn view(&self) -> PackedGp<'_> {
        PackedGp {
            x: &self.x,
            alpha: &self.alpha,
            chol: &self.chol,
            sigma_f: self.sigma_f,
            length: self.length,
        }
    }

    pub fn posterior(&self, q: &[GpInput]) -> Vec<Posterior> {
        let v = self.view();
        v.validate().expect("valid snapshot");
        let mut scratch = vec![0.0; v.scratch_len(q.len())];
        let mut out = vec![Posterior::default(); q.len()];
        v.posterior_batch(q, &mut scratch, &mut out);
        out
    }
}

/// Polls until the newest snapshot satisfies `pred`; returns a copy of it.
pub fn wait_model(
    latest: &mut Latest<ModelSnapshot>,
    limit: Duration,
    pred: impl Fn(&ModelSnapshot) -> bool,
) -> Option<ModelCopy> {
    let end = Instant::now() + limit;
    loop {
        let _ = latest.poll();
        if let Some(m) = latest.get()
            && pred(m)
        {
            return Some(ModelCopy::of(m));
        }
        if Instant::now() > end {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Query points near the data: the hand-computed inputs of some readings, nudged.
pub fn queries(sent: &[Sent]) -> Vec<GpInput> {
    sent.iter()
        .step_by(7)
        .map(|s| {
            let a = control_point(usize::from(s.sample.tx), s.t);
            let b = control_point(usize::from(s.sample.rx), s.t);
            [a[0] + 0.03, a[1] - 0.02, b[0], b[1] + 0.04]
        })
        .collect()
}

/// Asserts that the snapshot's posterior equals the oracle's at `qs`.
pub fn assert_matches_oracle(model: &ModelCopy, oracle: &mut OnlineGp, qs: &[GpInput]) {
    assert_eq!(model.x.len(), oracle.len(), "q");
    for (a, b) in model.x.iter().zip(oracle.inputs()) {
        for d in 0..4 {
            assert!((a[d] - b[d]).abs() < 1e-9, "input {a:?} vs {b:?}");
        }
    }
    let got = model.posterior(qs);
    let mut nontrivial = 0;
    for (q, g) in qs.iter().zip(&got) {
        let w = oracle.posterior(q);
        assert!(
            (g.mean - w.mean).abs() < 1e-7 * (1.0 + w.mean.abs()),
            "mean at {q:?}: {} vs {}",
            g.mean,
            w.mean
        );
        assert!(
            (g.var - w.var).abs() < 1e-7,
            "var at {q:?}: {} vs {}",
            g.var,
            w.var
        );
        if w.mean.abs() > 0.5 {
            nontrivial += 1;
        }
    }
    assert!(nontrivial > qs.len() / 2, "queries should be near data");
}
