//! Benchmark 2: GP ingest — one sample appended with the least recently updated point evicted
//! (`OnlineGp::add` on a full active set: O(Q^2) Cholesky row append and rank-one update)
//! versus refactorising K + diag(noise) from scratch with faer (`Mat::llt`, O(Q^3)); the
//! alpha refresh; and publishing the model snapshot in place (`Outbox::publish_in_place` of
//! `ModelSnapshot` filled by ingest's own `SnapshotWriter`), with the controller-side check of
//! a new snapshot and its copy into the controller's evaluation layout
//! (`dcm_core::gp_dense::DenseGp::load`, what `Tick::prepare` runs after publishing).

use std::time::Instant;

use anyhow::{Result, anyhow};
use dcm_core::gp::{Admission, OnlineGp};
use dcm_core::link::link_input;
use dcm_ingest::snapshot::{SnapshotMeta, SnapshotWriter};
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{MAX_GP_POINTS, ModelSnapshot, services};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::{self, Env};
use crate::stats::Summary;

/// One Q of the ingest benchmark (times in us).
#[derive(Debug, Clone)]
pub struct IngestResult {
    /// Active points.
    pub q: usize,
    /// `add` of a sample that is appended with an eviction.
    pub append_evict: Summary,
    /// Its own time: the minimum of the add and [`OWN_REPEATS`] repeats of the same add on a
    /// copy of the GP it started from (the work without the machine's stalls; Q <= 2000).
    pub append_evict_own: Option<Summary>,
    /// `add` of a sample merged into an existing point.
    pub merge: Summary,
    /// `refresh` (alpha = K^-1 y) after one add.
    pub refresh: Summary,
    /// Kernel matrix + faer `llt` + alpha from scratch.
    pub refactor: Summary,
    /// Snapshot `publish_in_place` (loan, fill, validate, send), if Q fits the snapshot.
    pub publish: Option<Summary>,
    /// Controller: `check_snapshot` of a new snapshot (O(Q^2) scan).
    pub check: Option<Summary>,
    /// Controller: the copy of a new snapshot into its evaluation layout
    /// (`DenseGp::load`: U = L^T column-major, labels, noise, grid), once per snapshot.
    pub unpack: Option<Summary>,
}

/// Repetitions per Q.
#[derive(Debug, Clone, Copy)]
pub struct IngestBudget {
    /// Append+evict samples.
    pub adds: usize,
    /// Refactorisations (Q <= 1000; fewer above).
    pub refactors: usize,
    /// Snapshot publishes.
    pub publishes: usize,
}

impl IngestBudget {
    /// Full suite.
    pub const FULL: IngestBudget = IngestBudget {
        adds: 300,
        refactors: 10,
        publishes: 60,
    };
    /// Quick suite.
    pub const QUICK: IngestBudget = IngestBudget {
        adds: 60,
        refactors: 3,
        publishes: 15,
    };
}

/// K + diag(noise) of the active set, factorised from scratch, and alpha.
pub fn refactor(gp: &OnlineGp) -> Result<Vec<f64>> {
    let q = gp.len();
    let x = gp.inputs();
    let mut k = Mat::<f64>::zeros(q, q);
    for j in 0..q {
        for i in j..q {
            let v = gp.kernel(&x[i], &x[j]);
            k[(i, j)] = v;
            k[(j, i)] = v;
        }
        k[(j, j)] += gp.point_noise(j);
    }
    let llt = k
        .llt(Side::Lower)
        .map_err(|e| anyhow!("refactorisation failed: {e:?}"))?;
    let y = Mat::<f64>::from_fn(q, 1, |i, _| gp.labels()[i]);
    let a = llt.solve(&y);
    Ok((0..q).map(|i| a[(i, 0)]).collect())
}

/// Runs the ingest benchmark for every Q of `gp_sizes`.
/// Repeats of each timed append + evict on a copy of the GP it started from.
pub const OWN_REPEATS: usize = 2;

/// Runs the ingest benchmark for each Q.
pub fn run(
    env: &Env,
    gp_sizes: &[usize],
    budget: IngestBudget,
    mut on_q: impl FnMut(&IngestResult),
) -> Result<Vec<IngestResult>> {
    let team = scene::team(env, 20, 20_007);
    let prefix = services::unique_prefix("dcm-bench-ingest");
    let node = DcmNode::new("dcm-bench-ingest", &prefix)?;
    let mut outbox = node.outbox::<ModelSnapshot>()?;
    let mut latest = node.latest::<ModelSnapshot>()?;
    let mut results = vec![];
    for &q in gp_sizes {
        let (mut gp, _) = scene::filled_gp(env, &team, q, 91 + q as u64)?;
        let mut rng = ChaCha8Rng::seed_from_u64(q as u64);
        let pairs = scene::near_pairs(&team.x, scene::PAIR_RANGE);
        let rule = env.scenario.data;
        let (mut ae, mut mg, mut rf) = (vec![], vec![], vec![]);
        let mut ae_own = vec![];
        let own = q <= 2000;
        let mut spare = own.then(|| (gp.clone(), gp.clone()));
        let mut tries = 0usize;
        while ae.len() < budget.adds && tries < 200 * budget.adds {
            tries += 1;
            let (i, j) = pairs[rng.random_range(0..pairs.len())];
            let jit = |p: dcm_core::Vec2, rng: &mut ChaCha8Rng| {
                p + dcm_core::Vec2::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6))
            };
            let (a, b) = (jit(team.x[i], &mut rng), jit(team.x[j], &mut rng));
            let r = env.reading.reading(a, b, &mut rng);
            if !(r.is_finite() && r >= rule.psi) {
                continue;
            }
            // The state before the add, for the own-time repeats: copied into storage
            // allocated once (`OnlineGp::copy_from`: only the active factor moves, so the
            // copy does not flush the caches the add works in, as a fresh clone of the whole
            // buffer and scratch did).
            if let Some((before, _)) = spare.as_mut() {
                before.copy_from(&gp);
            }
            let t = Instant::now();
            let adm = gp.add(link_input(a, b), r - rule.eps)?;
            let el = t.elapsed().as_secs_f64() * 1e6;
            match adm {
                Admission::AppendedWithEviction => {
                    ae.push(el);
                    if let Some((before, again)) = spare.as_mut() {
                        let mut best = el;
                        for _ in 0..OWN_REPEATS {
                            again.copy_from(before);
                            let t = Instant::now();
                            again.add(link_input(a, b), r - rule.eps)?;
                            best = best.min(t.elapsed().as_secs_f64() * 1e6);
                        }
                        ae_own.push(best);
                    }
                }
                Admission::Merged(_) => mg.push(el),
                Admission::Appended => {}
            }
            let t = Instant::now();
            gp.refresh();
            rf.push(t.elapsed().as_secs_f64() * 1e6);
        }
        // Merges: offer a sample again at an active point (within the merge radius).
        for k in 0..budget.adds.min(gp.len()) {
            let idx = (k * 7919) % gp.len();
            let x = gp.inputs()[idx];
            let y = gp.labels()[idx];
            let t = Instant::now();
            gp.add(x, y + 0.5)?;
            mg.push(t.elapsed().as_secs_f64() * 1e6);
        }
        gp.refresh();
        let reps = if q >= 4000 {
            budget.refactors.min(3)
        } else if q >= 2000 {
            budget.refactors.min(5)
        } else {
            budget.refactors
        };
        let mut rfac = vec![];
        for _ in 0..reps.max(1) {
            let t = Instant::now();
            let a = refactor(&gp)?;
            rfac.push(t.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(a);
        }
        let (publish, check, unpack) = if q <= MAX_GP_POINTS {
            let meta = SnapshotMeta {
                sigma_f: gp.params().sigma_f,
                length: gp.params().length,
                eps: rule.eps,
                barrier: env.scenario.barrier,
            };
            let mut writer = SnapshotWriter::new(meta, q);
            let (mut pubs, mut checks, mut unpacks) = (vec![], vec![], vec![]);
            let mut dense = dcm_core::gp_dense::DenseGp::new(q, 1);
            for k in 0..budget.publishes {
                let t = Instant::now();
                outbox.publish_in_place(|m| writer.fill(&mut gp, k as u64, m))?;
                pubs.push(t.elapsed().as_secs_f64() * 1e6);
                if latest.poll()?
                    && let Some(s) = latest.get()
                {
                    let t = Instant::now();
                    dcm_controller::model::check_snapshot(s, rule.eps, MAX_GP_POINTS)
                        .map_err(|e| anyhow!("snapshot rejected: {e}"))?;
                    checks.push(t.elapsed().as_secs_f64() * 1e6);
                    let view = dcm_controller::model::ModelRef::of(s)
                        .map_err(|e| anyhow!("snapshot view: {e}"))?;
                    let t = Instant::now();
                    dense
                        .load(&view.gp)
                        .map_err(|e| anyhow!("snapshot copy: {e}"))?;
                    unpacks.push(t.elapsed().as_secs_f64() * 1e6);
                }
            }
            latest.clear();
            (
                Some(Summary::of(&pubs)),
                Some(Summary::of(&checks)),
                Some(Summary::of(&unpacks)),
            )
        } else {
            (None, None, None)
        };
        let r = IngestResult {
            q,
            append_evict: Summary::of(&ae),
            append_evict_own: own.then(|| Summary::of(&ae_own)),
            merge: Summary::of(&mg),
            refresh: Summary::of(&rf),
            refactor: Summary::of(&rfac),
            publish,
            check,
            unpack,
        };
        on_q(&r);
        results.push(r);
    }
    Ok(results)
}

/// One team size of the ingest throughput benchmark: the whole per-reading path of
/// `dcm-ingest` (pairing with interpolated poses, the data rule, the per-link merger), then
/// the GP learning the merged samples, on a team of stationary robots reporting every link at
/// 20 Hz with readings from the arena's reading model.
#[derive(Debug, Clone, Copy)]
pub struct ThroughputResult {
    /// Team size.
    pub n: usize,
    /// Readings the team produces per second (N (N - 1) x 20 Hz).
    pub demand: f64,
    /// Readings per second through pairing, the data rule and the merger (one core).
    pub path_per_s: f64,
    /// Merged samples per second the GP learns one by one, at the GP size this team's data
    /// reach (Q = the budget from ~25 robots on; a small team's few links stay a small GP).
    pub gp_per_s: f64,
    /// Share of the readings dropped by pairing (not by the data rule).
    pub dropped_share: f64,
}

/// Runs the throughput benchmark for each team size: `seconds` of 20 Hz telemetry.
pub fn throughput(env: &Env, sizes: &[usize], seconds: u64) -> Result<Vec<ThroughputResult>> {
    use dcm_ingest::history::StampedPose;
    use dcm_ingest::learner::Learner;
    use dcm_ingest::merge::LinkMerger;
    use dcm_ingest::pairing::{PairedSample, Pairer, PairingConfig};
    use dcm_ingest::samplelog::LogRecord;
    use dcm_msgs::RssiSample;
    const MS: u64 = 1_000_000;
    let mut out = vec![];
    for &n in sizes {
        let team = scene::team(env, n, 11);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cfg = PairingConfig {
            max_gap_ns: 100 * MS,
            pending_capacity: 1 << 16,
            projection: 0.05,
        };
        let mut pairer = Pairer::new(cfg, n, 256);
        let mut learner = Learner::new(env.scenario.data, env.scenario.gp)
            .map_err(|e| anyhow!("learner: {e}"))?;
        let mut merger = LinkMerger::new(n, env.scenario.gp.merge_radius);
        let mut sink: Vec<LogRecord> = Vec::with_capacity(1 << 20);
        let mut paired: Vec<PairedSample> = Vec::with_capacity(1 << 16);
        // The readings (truth at the team's places plus the real data's noise), drawn first.
        let steps = seconds * 20;
        let mut readings: Vec<RssiSample> = Vec::with_capacity((steps as usize) * n * n);
        for k in 0..steps {
            let t = 1_000 * MS + k * 50 * MS;
            for rx in 0..n {
                for tx in (0..n).filter(|&tx| tx != rx) {
                    let r = env.reading.reading(team.x[tx], team.x[rx], &mut rng);
                    readings.push(RssiSample {
                        tx: tx as u16,
                        rx: rx as u16,
                        rssi_db: if r.is_finite() { r as f32 } else { -90.0 },
                        stamp_ns: t + rx as u64 * 50_000,
                    });
                }
            }
        }
        // A pose before the first readings (no start-up drops).
        for (i, x) in team.x.iter().enumerate() {
            pairer.push_pose(i as u16, StampedPose::new(990 * MS, x.x, x.y, 0.0));
        }
        let t0 = Instant::now();
        let per_step = n * (n - 1);
        for (k, chunk) in readings.chunks(per_step.max(1)).enumerate() {
            let t = 1_000 * MS + k as u64 * 50 * MS;
            for (i, x) in team.x.iter().enumerate() {
                pairer.push_pose(i as u16, StampedPose::new(t + 40 * MS, x.x, x.y, 0.0));
            }
            for s in chunk {
                pairer.offer(*s, t + 45 * MS, &mut paired);
            }
            pairer.poll(t + 45 * MS, &mut paired);
            for p in paired.drain(..) {
                if let Ok(rec) = learner.admit(&p) {
                    merger.offer(&rec);
                }
            }
        }
        let path_s = t0.elapsed().as_secs_f64();
        let c = *pairer.counts();
        // The GP: learn merged samples for up to 2 s (or until none is left).
        let t1 = Instant::now();
        let mut learned = 0u64;
        while t1.elapsed().as_secs_f64() < 2.0 {
            let Some((rec, weight)) = merger.pop_weighted() else {
                break;
            };
            learner.learn_weighted(&rec, weight, &mut sink);
            learned += 1;
        }
        let gp_s = t1.elapsed().as_secs_f64();
        out.push(ThroughputResult {
            n,
            demand: (n * (n - 1) * 20) as f64,
            path_per_s: c.offered as f64 / path_s.max(1e-9),
            gp_per_s: learned as f64 / gp_s.max(1e-9),
            dropped_share: c.dropped_total() as f64 / (c.offered.max(1)) as f64,
        });
    }
    Ok(out)
}
