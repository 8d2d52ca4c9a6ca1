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
            let before = own.then(|| gp.clone());
            let t = Instant::now();
            let adm = gp.add(link_input(a, b), r - rule.eps)?;
            let el = t.elapsed().as_secs_f64() * 1e6;
            match adm {
                Admission::AppendedWithEviction => {
                    ae.push(el);
                    if let Some(before) = &before {
                        let mut best = el;
                        for _ in 0..OWN_REPEATS {
                            let mut again = before.clone();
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
