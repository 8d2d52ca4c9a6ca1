//! A lockstep run of one scenario with one method: each step the simulated robots read every
//! directed link (smooth truth + the real data's noise), DCM learns from the readings, the
//! planner computes the controls, the single integrators move, and the metrics are taken
//! against the TRUE strong-connectivity graph under both truths.

use dcm_core::Vec2;
use dcm_core::data::{DataRuleExt, IngestCounts};
use dcm_core::gp::OnlineGp;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::graph::algebraic_connectivity;
use dcm_core::link::{GpLinkModel, LinkModel};
use dcm_core::policy::{
    Method, MethodSpec, ModelInput, Planner, Policy, PolicyInput, Snapshot, link_batch,
};
use dcm_core::qp::QpOutcome;
use dcm_core::step::StepReport;
use dcm_ingest::merge::{LinkMerger, SimReading};
use dcm_world::scenario::{Scenario, strong_adjacency};
use dcm_world::{NearestTruth, OccupancyMap, ReadingModel, RssiField, SmoothTruth};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// The method of one run: the method, MCCST's range, and DCM's planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunMethod {
    /// DCM, MCCST or the oracle (the diagnostic upper bound, not a deployable method: the
    /// barrier is the smooth truth itself, h = R(x_i -> x_j) - eps - 0.5 dB, with
    /// central-difference gradients).
    pub method: Method,
    /// MCCST's R_c (m; ignored by the others).
    pub range: f64,
    /// DCM's planner: the deployed one (the controller's), or the exact online GP.
    pub planner: Planner,
}

impl RunMethod {
    /// DCM with the deployed planner.
    pub const DCM: RunMethod = RunMethod {
        method: Method::Dcm,
        range: 0.0,
        planner: Planner::Deployed,
    };
    /// DCM with the exact online GP everywhere (for comparison).
    pub const DCM_EXACT: RunMethod = RunMethod {
        method: Method::Dcm,
        range: 0.0,
        planner: Planner::Exact,
    };
    /// The truth oracle.
    pub const ORACLE: RunMethod = RunMethod {
        method: Method::Oracle,
        range: 0.0,
        planner: Planner::Deployed,
    };

    /// MCCST with range R_c.
    pub fn mccst(range: f64) -> RunMethod {
        RunMethod {
            method: Method::Mccst,
            range,
            planner: Planner::Deployed,
        }
    }

    /// MCCST with the largest safe disc of the scenario, found by [`largest_safe_disc`]
    /// (range 0 stands for "search").
    pub const MCCST_SAFE: RunMethod = RunMethod {
        method: Method::Mccst,
        range: 0.0,
        planner: Planner::Deployed,
    };

    /// A label such as `dcm`, `dcm-exact`, `oracle`, `mccst-0.7` or `mccst-safe`.
    pub fn label(&self) -> String {
        match (self.method, self.planner) {
            (Method::Dcm, Planner::Deployed) => "dcm".into(),
            (Method::Dcm, Planner::Exact) => "dcm-exact".into(),
            (Method::Mccst, _) if self.range == 0.0 => "mccst-safe".into(),
            (Method::Mccst, _) => format!("mccst-{}", self.range),
            (Method::Oracle, _) => "oracle".into(),
        }
    }

    /// Parses a label of [`RunMethod::label`].
    pub fn parse(label: &str) -> Option<RunMethod> {
        match label {
            "dcm" => Some(Self::DCM),
            "dcm-exact" => Some(Self::DCM_EXACT),
            "oracle" => Some(Self::ORACLE),
            "mccst-safe" => Some(Self::MCCST_SAFE),
            _ => {
                let r: f64 = label.strip_prefix("mccst-")?.parse().ok()?;
                (r.is_finite() && r > 0.0).then(|| Self::mccst(r))
            }
        }
    }

    /// The scenario's own method (DCM with the deployed planner, or MCCST with its range).
    pub fn of(s: &Scenario) -> RunMethod {
        match s.method {
            Method::Dcm => Self::DCM,
            Method::Mccst => Self::mccst(s.mccst.range),
            Method::Oracle => Self::ORACLE,
        }
    }

    /// The policy's specification for `scenario` with this method.
    pub fn spec(&self, scenario: &Scenario) -> MethodSpec {
        let mut spec = scenario.method_spec(self.planner);
        spec.method = self.method;
        if self.method == Method::Mccst {
            spec.mccst.range = self.range;
        }
        spec
    }
}

/// The ingest's default model publish rate (`ingest.publish_hz` of the site file): the
/// simulator publishes its learner's GP to the deployed planner at this rate in simulated
/// time.
pub const DEFAULT_PUBLISH_HZ: f64 = 2.0;

/// The simulator's default learning rate (GP updates per simulated second): what the ingest
/// process learns at Q = 1000 on the 2-core reference machine (1,100-1,600 samples/s measured
/// by `dcm-bench ingest-throughput`, the lower end rounded down). Readings that arrive faster
/// wait in the ingest's per-link slots and are merged there ([`dcm_ingest::merge`]), exactly
/// as in the deployed ingest; a team whose accepted readings fit in the rate (5 robots: at
/// most 20 per step, 50 allowed at 20 Hz) learns every reading unmerged, in order.
pub const DEFAULT_LEARN_RATE: f64 = 1000.0;

/// How the simulated ingest feeds the planner: the model publish rate, and the learning rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimIngest {
    /// Model snapshots per simulated second (the site's `ingest.publish_hz`).
    pub publish_hz: f64,
    /// GP updates per simulated second (0: every accepted reading is learned at once, the
    /// learner never falls behind).
    pub learn_rate: f64,
}

impl Default for SimIngest {
    fn default() -> Self {
        Self {
            publish_hz: DEFAULT_PUBLISH_HZ,
            learn_rate: DEFAULT_LEARN_RATE,
        }
    }
}

impl SimIngest {
    /// Checks the rates.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.publish_hz.is_finite() && self.publish_hz > 0.0,
            "publish rate must be > 0"
        );
        anyhow::ensure!(
            self.learn_rate.is_finite() && self.learn_rate >= 0.0,
            "learning rate must be >= 0 (0: unlimited)"
        );
        Ok(())
    }
}

/// The learning budget of the simulated ingest: a credit of GP updates that grows by
/// `learn_rate * dt` per step and is spent one per merged sample learned; unspent credit
/// carries over by at most one update (an idle learner does not bank a burst).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LearnBudget {
    per_step: f64,
    credit: f64,
}

impl LearnBudget {
    /// The budget of `rate` updates per second at step `dt` (rate 0: unlimited).
    pub fn new(rate: f64, dt: f64) -> Self {
        Self {
            per_step: if rate > 0.0 { rate * dt } else { f64::INFINITY },
            credit: 0.0,
        }
    }

    /// Starts a step.
    pub fn start_step(&mut self) {
        self.credit = self.credit.min(1.0) + self.per_step;
    }

    /// Takes one update if the credit allows it.
    pub fn take(&mut self) -> bool {
        if self.credit >= 1.0 {
            self.credit -= 1.0;
            true
        } else {
            false
        }
    }
}

/// What the world provides to a run (built once, shared by every run).
pub struct Env {
    /// The occupancy map.
    pub map: OccupancyMap,
    /// The smooth truth (also what readings scatter around).
    pub smooth: SmoothTruth,
    /// The paper's nearest-point truth.
    pub nearest: NearestTruth,
    /// The noisy reading model.
    pub reading: ReadingModel,
}

/// One step's record.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// Step index.
    pub step: usize,
    /// Positions at the start of the step.
    pub x: Vec<Vec2>,
    /// Nominal controls.
    pub u_ref: Vec<Vec2>,
    /// Applied controls.
    pub u: Vec<Vec2>,
    /// Smallest robot-robot distance.
    pub d_min_robots: f64,
    /// Smallest robot-to-occupied-cell distance.
    pub d_min_obstacles: f64,
    /// lambda_2 of the true graph under the smooth truth.
    pub lambda2_smooth: f64,
    /// lambda_2 of the true graph under the nearest truth.
    pub lambda2_nearest: f64,
    /// (1/N) sum ||u_i - u_ref_i||^2.
    pub perturbation: f64,
    /// GP active-set size after this step's data (0 for MCCST).
    pub gp_size: usize,
    /// Samples offered so far (readings >= psi).
    pub samples_total: u64,
    /// The planner's report.
    pub report: StepReport,
    /// Time of the GP update (s).
    pub t_gp: f64,
    /// Mean distance to the task places.
    pub goal_dist: f64,
    /// Smallest smooth-truth margin R - eps over both directions of the tree edges.
    pub tree_truth_margin: f64,
    /// Tree edges the model certified (h >= 0 both ways) whose smooth truth is < eps in a
    /// direction: the model's overconfidence.
    pub false_certified: usize,
}

/// A finished run.
pub struct RunResult {
    /// The method.
    pub method: RunMethod,
    /// Every step.
    pub records: Vec<StepRecord>,
    /// The GP after the first step's data and at the end (DCM only), for the contour plot.
    pub gp_first: Option<OnlineGp>,
    /// The GP at the end.
    pub gp_last: Option<OnlineGp>,
    /// Final positions.
    pub final_x: Vec<Vec2>,
    /// The disc radius of a [`RunMethod::MCCST_SAFE`] run that kept the true graph (None:
    /// no disc did, or another method).
    pub safe_range: Option<f64>,
}

/// Summary metrics of a run (the sweep's table).
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    /// Smallest D_min over the run (robots and obstacles).
    pub d_min: f64,
    /// Smallest lambda_2 (smooth truth).
    pub min_lambda2_smooth: f64,
    /// Smallest lambda_2 (nearest truth).
    pub min_lambda2_nearest: f64,
    /// Steps with lambda_2 = 0 (smooth).
    pub disconnected_steps_smooth: usize,
    /// Steps with lambda_2 = 0 (nearest).
    pub disconnected_steps_nearest: usize,
    /// First step with lambda_2 = 0 (smooth), if any.
    pub first_loss_smooth: Option<usize>,
    /// Mean of the per-step average control perturbation.
    pub mean_perturbation: f64,
    /// Mean distance to the task places at the start and the end.
    pub goal_dist_start: f64,
    /// Mean distance to the task places at the end.
    pub goal_dist_end: f64,
    /// Steps per QP outcome: solved, recovered, failed (stop).
    pub outcomes: [usize; 3],
    /// Largest GP size.
    pub gp_max: usize,
    /// Steps with a falsely certified tree edge.
    pub false_certified_steps: usize,
    /// Disconnected steps (smooth) while every tree link was certified (h >= 0).
    pub lost_while_certified: usize,
    /// Steps whose tree had an uncertified link (h < 0).
    pub uncertified_steps: usize,
    /// The tree was never certified: every step had a tree link with h < 0.
    pub never_certified: bool,
    /// Median and max step time (s).
    pub step_time_median: f64,
    /// Largest step time (s).
    pub step_time_max: f64,
    /// The safe disc radius of an `mccst-safe` run (NaN: none, or another method).
    pub safe_range: f64,
}

impl Summary {
    /// The fraction of the way to the task places the team went: 1 - end / start of the mean
    /// distance (0 when it started there).
    pub fn progress(&self) -> f64 {
        if self.goal_dist_start > 0.0 {
            1.0 - self.goal_dist_end / self.goal_dist_start
        } else {
            0.0
        }
    }
}

impl RunResult {
    /// The summary metrics.
    pub fn summary(&self) -> Summary {
        let r = &self.records;
        let mut s = Summary {
            d_min: f64::INFINITY,
            min_lambda2_smooth: f64::INFINITY,
            min_lambda2_nearest: f64::INFINITY,
            ..Summary::default()
        };
        let mut times = vec![];
        for rec in r {
            s.d_min = s.d_min.min(rec.d_min_robots).min(rec.d_min_obstacles);
            s.min_lambda2_smooth = s.min_lambda2_smooth.min(rec.lambda2_smooth);
            s.min_lambda2_nearest = s.min_lambda2_nearest.min(rec.lambda2_nearest);
            if rec.lambda2_smooth <= 0.0 {
                s.disconnected_steps_smooth += 1;
                s.first_loss_smooth.get_or_insert(rec.step);
            }
            if rec.lambda2_nearest <= 0.0 {
                s.disconnected_steps_nearest += 1;
            }
            s.mean_perturbation += rec.perturbation / r.len().max(1) as f64;
            match rec.report.outcome {
                Some(QpOutcome::Solved) => s.outcomes[0] += 1,
                Some(QpOutcome::Recovered) => s.outcomes[1] += 1,
                _ => s.outcomes[2] += 1,
            }
            s.gp_max = s.gp_max.max(rec.gp_size);
            if rec.false_certified > 0 {
                s.false_certified_steps += 1;
            }
            let certified = rec.report.min_tree_h >= 0.0;
            if !certified {
                s.uncertified_steps += 1;
            }
            if certified && rec.lambda2_smooth <= 0.0 {
                s.lost_while_certified += 1;
            }
            let t = &rec.report.times;
            times.push(t.links + t.tree + t.qp + rec.t_gp);
        }
        s.never_certified = !r.is_empty() && s.uncertified_steps == r.len();
        s.safe_range = self.safe_range.unwrap_or(f64::NAN);
        times.sort_by(f64::total_cmp);
        s.step_time_median = times.get(times.len() / 2).copied().unwrap_or(0.0);
        s.step_time_max = times.last().copied().unwrap_or(0.0);
        s.goal_dist_start = r.first().map_or(0.0, |x| x.goal_dist);
        s.goal_dist_end = r.last().map_or(0.0, |x| x.goal_dist);
        s
    }
}

/// The policy the simulator runs for `scenario` with `method`: the controller's step with
/// the scenario's parameters, and a QP time limit of at least 1 s (offline runs are
/// lockstep: a wall-clock limit would make results depend on the machine's load; the
/// iteration limit still applies, the daemon uses the configured limit).
pub fn sim_policy(env: &Env, scenario: &Scenario, method: RunMethod) -> Policy {
    let obstacles = env.map.obstacle_spheres(scenario.obstacles.spacing);
    policy_with(scenario, method, obstacles)
}

/// [`sim_policy`] among given obstacle spheres (a replay rebuilds the policy from the
/// recorded ones, without the world).
pub fn policy_with(scenario: &Scenario, method: RunMethod, obstacles: Vec<Vec2>) -> Policy {
    let n = scenario.robots.len();
    let mut spec = method.spec(scenario);
    spec.control.qp.time_limit = spec.control.qp.time_limit.max(1.0);
    Policy::new(spec, n, obstacles, link_batch(n))
}

/// What a run shows a [`StepSink`] of one step.
pub struct StepView<'a> {
    /// The step's time (ns).
    pub now_ns: u64,
    /// The readings the step used (`[i * n + j]`, dB).
    pub readings: &'a [f64],
    /// Task places.
    pub goals: &'a [Vec2],
    /// Identity of the snapshot the step used, if it used one.
    pub model: Option<(u64, u64)>,
    /// The step's record (positions, u_ref, u, the planner's report, the metrics).
    pub record: &'a StepRecord,
}

/// Receives a run as it goes (a recording): every snapshot published to the deployed
/// planner, and every step.
pub trait StepSink {
    /// A snapshot `(seq, stamp_ns)` was published.
    fn snapshot(
        &mut self,
        id: (u64, u64),
        gp: &dcm_core::gp_view::PackedGp<'_>,
    ) -> anyhow::Result<()>;
    /// A step finished.
    fn step(&mut self, view: &StepView<'_>) -> anyhow::Result<()>;
}

/// A sink that drops everything.
pub struct NoSink;

impl StepSink for NoSink {
    fn snapshot(
        &mut self,
        _id: (u64, u64),
        _gp: &dcm_core::gp_view::PackedGp<'_>,
    ) -> anyhow::Result<()> {
        Ok(())
    }
    fn step(&mut self, _view: &StepView<'_>) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Runs `scenario` with `method` for `scenario.steps` steps; DCM's deployed planner gets
/// its learner's GP as a snapshot [`DEFAULT_PUBLISH_HZ`] times per simulated second.
pub fn run(env: &Env, scenario: &Scenario, method: RunMethod) -> anyhow::Result<RunResult> {
    run_with(env, scenario, method, SimIngest::default())
}

/// [`run`] with the simulated ingest's rates.
pub fn run_with(
    env: &Env,
    scenario: &Scenario,
    method: RunMethod,
    ingest: SimIngest,
) -> anyhow::Result<RunResult> {
    run_recorded(env, scenario, method, ingest, &mut NoSink)
}

/// [`run_with`], showing every snapshot and step to `sink`.
pub fn run_recorded(
    env: &Env,
    scenario: &Scenario,
    method: RunMethod,
    ingest: SimIngest,
    sink: &mut dyn StepSink,
) -> anyhow::Result<RunResult> {
    ingest.validate()?;
    let publish_hz = ingest.publish_hz;
    let n = scenario.robots.len();
    let mut x = scenario.starts();
    let goals = scenario.goals();
    let eps = scenario.data.eps;
    let max_q = n * (n - 1);
    let mut policy = sim_policy(env, scenario, method);
    // The learner (DCM): the same data rule and online GP as the ingest process.
    let mut learner = match method.method {
        Method::Dcm => Some(
            GpLinkModel::new(
                OnlineGp::new(scenario.gp, max_q.max(1))?,
                scenario.barrier,
                max_q.max(1),
            )
            .with_prior(scenario.data.prior, scenario.data.eps),
        ),
        Method::Mccst | Method::Oracle => None,
    };
    // The ingest's reading-rate policy: accepted readings wait in per-link slots, and the
    // learner takes at most its rate of merged samples per simulated second.
    let mut merger = LinkMerger::<SimReading>::new(n, scenario.gp.merge_radius)
        .with_noise_estimate(scenario.gp.noise_estimate);
    let mut budget = LearnBudget::new(ingest.learn_rate, scenario.dt);
    let mut snapshot = PackedGpBuf::default();
    let mut snapshot_seq = 0u64;
    let mut snapshot_stamp = 0u64;
    let dt_ns = (scenario.dt * 1e9).round() as u64;
    let publish_ns = (1e9 / publish_hz).round() as u64;
    let mut next_publish = 0u64;
    let mut oracle = OracleLinkModel {
        truth: &env.smooth,
        eps,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
    let mut readings = vec![f64::NAN; n * n];
    let mut adj = vec![];
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut u = vec![Vec2::zeros(); n];
    let mut counts = IngestCounts::default();
    let mut records = Vec::with_capacity(scenario.steps);
    let mut gp_first = None;
    for step in 0..scenario.steps {
        let now_ns = step as u64 * dt_ns;
        // 1. Every robot reads every peer.
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    readings[i * n + j] = match scenario.truth {
                        // The paper's simulation: the value of the nearest real sample.
                        dcm_world::TruthKind::Nearest => env.nearest.rssi(x[i], x[j]),
                        // The smooth field plus a residual of the real samples nearby.
                        dcm_world::TruthKind::Smooth => env.reading.reading(x[i], x[j], &mut rng),
                    };
                }
            }
        }
        // 2. Data (DCM): the learner, and its publication to the deployed planner.
        let t_gp0 = Instant::now();
        if let Some(m) = learner.as_mut() {
            // The data rule first (the ingest's `Learner::admit`), then the slots.
            for i in 0..n {
                for j in 0..n {
                    let r = readings[i * n + j];
                    if i == j {
                        continue;
                    }
                    if scenario.data.admits(r, &mut counts) {
                        let (tx, rx) = (x[i], x[j]);
                        merger.offer(&SimReading {
                            tx: u16::try_from(i).unwrap_or(u16::MAX),
                            rx: u16::try_from(j).unwrap_or(u16::MAX),
                            stamp_ns: now_ns,
                            rssi: r,
                            input: [tx.x, tx.y, rx.x, rx.y],
                        });
                    }
                }
            }
            budget.start_step();
            while merger.ready_links() > 0 && budget.take() {
                let Some((s, weight)) = merger.pop_weighted() else {
                    break;
                };
                let [a, b, c, d] = s.input;
                let read_var = merger.reading_noise(s.tx, s.rx, scenario.gp.noise_var);
                scenario.data.offer_with_noise(
                    &mut m.gp,
                    Vec2::new(a, b),
                    Vec2::new(c, d),
                    s.rssi,
                    weight,
                    read_var,
                    &mut counts,
                )?;
            }
            m.gp.refresh();
            if step == 0 {
                gp_first = Some(m.gp.clone());
            }
            if method.planner == Planner::Deployed && now_ns >= next_publish {
                snapshot.fill(&mut m.gp);
                snapshot_seq += 1;
                snapshot_stamp = now_ns;
                next_publish = now_ns + publish_ns;
                sink.snapshot((snapshot_seq, snapshot_stamp), &snapshot.view())?;
            }
        }
        let t_gp = t_gp0.elapsed().as_secs_f64();

        // 3. The method's step (the controller's code).
        let mut model_id = None;
        let model = match (method.method, method.planner, learner.as_mut()) {
            (Method::Oracle, _, _) => ModelInput::Truth(&mut oracle),
            (Method::Dcm, Planner::Exact, Some(m)) => ModelInput::Online(m),
            (Method::Dcm, Planner::Deployed, Some(_)) if snapshot_seq > 0 => {
                model_id = Some((snapshot_seq, snapshot_stamp));
                ModelInput::Snapshot(Snapshot {
                    gp: snapshot.view(),
                    form: scenario.barrier,
                    id: (snapshot_seq, snapshot_stamp),
                })
            }
            _ => ModelInput::None,
        };
        policy.step(
            &PolicyInput {
                now_ns,
                x: &x,
                readings: &readings,
                goals: &goals,
            },
            model,
            &mut u_ref,
            &mut u,
        );
        let report = policy.report().clone();

        // 4. Metrics on the state this step acted on.
        let mut d_rr = f64::INFINITY;
        for i in 0..n {
            for j in 0..i {
                d_rr = d_rr.min((x[i] - x[j]).norm());
            }
        }
        let d_ro = x
            .iter()
            .map(|p| env.map.clearance(*p))
            .fold(f64::INFINITY, f64::min);
        strong_adjacency(&x, &env.smooth, eps, &mut adj);
        let l2s = algebraic_connectivity(n, &adj);
        strong_adjacency(&x, &env.nearest, eps, &mut adj);
        let l2n = algebraic_connectivity(n, &adj);
        let pert = u
            .iter()
            .zip(&u_ref)
            .map(|(a, b)| (a - b).norm_squared())
            .sum::<f64>()
            / n as f64;
        let mut tree_truth_margin = f64::INFINITY;
        let mut false_certified = 0;
        for (e, (hab, hba)) in report.tree.iter().zip(&report.tree_h) {
            let m =
                (env.smooth.rssi(x[e.a], x[e.b]) - eps).min(env.smooth.rssi(x[e.b], x[e.a]) - eps);
            tree_truth_margin = tree_truth_margin.min(m);
            if *hab >= 0.0 && *hba >= 0.0 && m < 0.0 {
                false_certified += 1;
            }
        }
        let goal_dist = x
            .iter()
            .zip(&goals)
            .map(|(a, g)| (a - g).norm())
            .sum::<f64>()
            / n as f64;
        records.push(StepRecord {
            step,
            x: x.clone(),
            u_ref: u_ref.clone(),
            u: u.clone(),
            d_min_robots: d_rr,
            d_min_obstacles: d_ro,
            lambda2_smooth: l2s,
            lambda2_nearest: l2n,
            perturbation: pert,
            gp_size: learner.as_ref().map_or(0, |m| m.gp.len()),
            samples_total: counts.merged + counts.appended,
            report,
            t_gp,
            goal_dist,
            tree_truth_margin,
            false_certified,
        });
        if let Some(record) = records.last() {
            sink.step(&StepView {
                now_ns,
                readings: &readings,
                goals: &goals,
                model: model_id,
                record,
            })?;
        }
        // 5. Move.
        for i in 0..n {
            x[i] += u[i] * scenario.dt;
        }
    }
    Ok(RunResult {
        method,
        records,
        gp_first,
        gp_last: learner.map(|m| m.gp),
        final_x: x,
        safe_range: None,
    })
}

/// The disc radii [`largest_safe_disc`] tries, largest first (m).
pub const DISC_SEARCH: [f64; 11] = [1.2, 1.1, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2];

/// Runs `method` on `scenario`; MCCST with range 0 ([`RunMethod::MCCST_SAFE`]) is the
/// largest safe disc of [`largest_safe_disc`], else the smallest disc tried.
pub fn run_method(
    env: &Env,
    scenario: &Scenario,
    method: RunMethod,
    ingest: SimIngest,
) -> anyhow::Result<RunResult> {
    if method.method == Method::Mccst && method.range == 0.0 {
        return largest_safe_disc(env, scenario).map(|(_, r)| r);
    }
    run_with(env, scenario, method, ingest)
}

/// The restated comparison of the paper's MCCST (issue "progress where it is safe"): the
/// largest R_c of [`DISC_SEARCH`] whose run keeps the true graph (smooth truth) connected at
/// every step, with that run; `None` and the smallest disc's run where no disc does.
pub fn largest_safe_disc(
    env: &Env,
    scenario: &Scenario,
) -> anyhow::Result<(Option<f64>, RunResult)> {
    let mut last = None;
    for r in DISC_SEARCH {
        let mut run = run_with(env, scenario, RunMethod::mccst(r), SimIngest::default())?;
        let safe = run.summary().disconnected_steps_smooth == 0;
        run.method = RunMethod::MCCST_SAFE;
        run.safe_range = safe.then_some(r);
        if safe {
            return Ok((Some(r), run));
        }
        last = Some(run);
    }
    let run = last.ok_or_else(|| anyhow::anyhow!("no disc radius to search"))?;
    Ok((None, run))
}

/// Builds the environment of a world folder.
pub fn build_env(world: &dcm_world::World) -> anyhow::Result<Env> {
    build_env_with(world, dcm_world::SmoothConfig::default())
}

/// [`build_env`] with another interpolation of the same data as the smooth truth (kernel
/// bandwidths `truth.bw_tx`, `truth.bw_rx`): the readings, the oracle, the random teams' starts
/// and the judge all use it, so a run is judged by the field its readings come from.
pub fn build_env_with(
    world: &dcm_world::World,
    truth: dcm_world::SmoothConfig,
) -> anyhow::Result<Env> {
    let smooth = SmoothTruth::new(&world.dataset, &world.map, truth)?;
    let nearest = NearestTruth::new(&world.dataset)?;
    let reading = ReadingModel::new(&world.dataset, smooth.clone(), dcm_world::DEFAULT_READING_K)?;
    Ok(Env {
        map: world.map.clone(),
        smooth,
        nearest,
        reading,
    })
}

/// The truth a scenario validates against.
pub fn truth_of<'a>(env: &'a Env, s: &Scenario) -> &'a dyn RssiField {
    match s.truth {
        dcm_world::TruthKind::Smooth => &env.smooth,
        dcm_world::TruthKind::Nearest => &env.nearest,
    }
}

/// The oracle's margin (dB): a discrete-time step over the truth's raster kinks can overshoot
/// an exact h = 0 boundary by a few tenths of a dB.
const ORACLE_MARGIN: f64 = 0.5;

/// The diagnostic oracle of [`Method::Oracle`] (`RunMethod::ORACLE`).
struct OracleLinkModel<'a> {
    truth: &'a SmoothTruth,
    eps: f64,
}

impl LinkModel for OracleLinkModel<'_> {
    fn eval(
        &mut self,
        queries: &[dcm_core::link::LinkQuery],
        out: &mut [dcm_core::link::LinkEval],
    ) {
        let d = 1e-3;
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let f = |tx: Vec2, rx: Vec2| self.truth.rssi(tx, rx) - self.eps;
            let ex = Vec2::new(d, 0.0);
            let ey = Vec2::new(0.0, d);
            o.h = f(q.tx, q.rx) - ORACLE_MARGIN;
            o.grad_tx = Vec2::new(
                (f(q.tx + ex, q.rx) - f(q.tx - ex, q.rx)) / (2.0 * d),
                (f(q.tx + ey, q.rx) - f(q.tx - ey, q.rx)) / (2.0 * d),
            );
            o.grad_rx = Vec2::new(
                (f(q.tx, q.rx + ex) - f(q.tx, q.rx - ex)) / (2.0 * d),
                (f(q.tx, q.rx + ey) - f(q.tx, q.rx - ey)) / (2.0 * d),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: the number of updates a budget allows in each of `steps` steps when
    /// `demand` samples wait in every step.
    fn allowed(rate: f64, dt: f64, demand: usize, steps: usize) -> Vec<usize> {
        let mut b = LearnBudget::new(rate, dt);
        (0..steps)
            .map(|_| {
                b.start_step();
                (0..demand).take_while(|_| b.take()).count()
            })
            .collect()
    }

    #[test]
    fn the_learning_budget_is_its_rate_over_time_without_bursts() {
        // 1000 /s at 20 Hz: 50 per step whatever waits beyond.
        assert!(allowed(1000.0, 0.05, 2450, 20).iter().all(|&k| k == 50));
        // A demand below the budget is learned whole.
        assert!(allowed(1000.0, 0.05, 20, 20).iter().all(|&k| k == 20));
        // A fractional rate averages out: 7.5 per step -> 7, 8, 7, 8, ...
        let a = allowed(150.0, 0.05, 100, 40);
        assert_eq!(a.iter().sum::<usize>(), 300);
        assert!(a.iter().all(|&k| k == 7 || k == 8));
        // Idle steps do not bank a burst: after 10 idle steps, one step's worth (+1 carry).
        let mut b = LearnBudget::new(1000.0, 0.05);
        for _ in 0..10 {
            b.start_step();
        }
        b.start_step();
        assert_eq!((0..1000).take_while(|_| b.take()).count(), 51);
        // Rate 0: unlimited.
        assert!(allowed(0.0, 0.05, 5000, 3).iter().all(|&k| k == 5000));
    }

    #[test]
    fn bad_rates_are_refused() {
        for (p, l) in [
            (0.0, 1.0),
            (f64::NAN, 1.0),
            (2.0, -1.0),
            (2.0, f64::INFINITY),
        ] {
            let ingest = SimIngest {
                publish_hz: p,
                learn_rate: l,
            };
            assert!(ingest.validate().is_err(), "{p} {l}");
        }
        assert!(SimIngest::default().validate().is_ok());
    }
}
