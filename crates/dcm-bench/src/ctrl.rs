//! Benchmark 1: the controller step — everything the hard loop's core does per tick
//! ([`dcm_controller::Tick::run`]: state check, control points, measured graph, u_ref, the
//! candidate edges ranked by local GPs, MST, exact evaluation of the tree links on the
//! controller's layout of the snapshot, re-choice of the tree while an exact class disagrees,
//! CBF rows, clarabel QP with its pre-check, wheel mapping) on realistic states, on one core.
//!
//! The team moves between ticks by its own controls (the control point integrates u over
//! dt = 0.05 s, headings fixed), so successive ticks see different states, as in a run. The
//! GP is fixed for the cell: one snapshot identity, copied into the evaluation layout before
//! the ticks (the daemon copies a new snapshot after publishing, outside the tick; that copy,
//! `Tick::prepare`, is timed separately).
//!
//! The comparison ([`run_cell_exact_ranking`]) is the same `StepPlanner` on the same model
//! with every candidate edge evaluated exactly ([`ExactRanking`]): what the ranking
//! approximation buys.

use std::time::{Duration, Instant};

use dcm_controller::model::ModelRef;
use dcm_controller::readings::ReadingTable;
use dcm_controller::setup::{ControllerSetup, Timing};
use dcm_controller::{Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp::OnlineGp;
use dcm_core::gp_dense::DenseGpLinkModel;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::link::{LinkEval, LinkModel, LinkQuery};
use dcm_core::policy::{Method, Planner};
use dcm_core::qp::QpOutcome;
use dcm_core::step::{StageTimes, StepPlanner, StepReport, goal_seeking};
use dcm_core::unicycle::{DriveParams, WheelCommand, wheel_command};
use dcm_msgs::{RobotState, RssiSample, monotonic_ns, robot_flags};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::machine;
use crate::scene::{self, Env, Team};
use crate::stats::Summary;

/// Repeats of each production tick from the state it started from, for its own time.
pub const OWN_REPEATS: usize = 2;

/// Limits of one (N, Q) cell.
#[derive(Debug, Clone, Copy)]
pub struct CellBudget {
    /// Recorded ticks at most.
    pub max_ticks: usize,
    /// Recorded ticks at least (unless one tick alone exceeds the time budget).
    pub min_ticks: usize,
    /// Stop recording after this much wall time (s).
    pub time_s: f64,
    /// Unrecorded ticks first.
    pub warmup: usize,
}

impl CellBudget {
    /// The full suite.
    pub const FULL: CellBudget = CellBudget {
        max_ticks: 1000,
        min_ticks: 20,
        time_s: 20.0,
        warmup: 3,
    };
    /// `cargo bench` and `--quick`.
    pub const QUICK: CellBudget = CellBudget {
        max_ticks: 200,
        min_ticks: 5,
        time_s: 3.0,
        warmup: 2,
    };
}

/// Snapshot copies timed per cell (each with a fresh identity), before the ticks.
pub const PREPARES: usize = 5;

/// Floating-point operations of the exact evaluation of one directed link on Q points: two
/// triangular solves with L (Q^2 each); the kernel vector and the dot products are O(Q).
pub fn exact_flops(q: usize) -> f64 {
    2.0 * (q as f64) * (q as f64)
}

/// What one (N, Q) cell measured. Times in microseconds.
#[derive(Debug, Clone)]
pub struct CellResult {
    /// Team size.
    pub n: usize,
    /// GP active points.
    pub q: usize,
    /// How the team was placed.
    pub placement: &'static str,
    /// Whole step (wall clock).
    pub total: Summary,
    /// The tick's own time: the minimum of the tick and [`OWN_REPEATS`] repeats from a copy of
    /// the state it started from (the same work without the machine's stalls; production only,
    /// the comparison repeats nothing).
    pub own: Summary,
    /// Whole step, CPU time of the thread (what the work costs without preemption).
    pub total_cpu: Summary,
    /// CPUs' worth of other processes' work while the cell ran (0..cores).
    pub others: f64,
    /// Link evaluation: ranking of the candidate edges and exact evaluation of the tree links.
    pub links: Summary,
    /// Weights and MST (every round).
    pub tree: Summary,
    /// Rows and QP.
    pub qp: Summary,
    /// The rest of the step (states, measured graph, u_ref, wheel mapping).
    pub other: Summary,
    /// Ticks solved / recovered / stopped.
    pub outcomes: [usize; 3],
    /// Mean rows per tick: collision, obstacle, connectivity.
    pub rows: [f64; 3],
    /// Directed pairs of the team, N (N - 1).
    pub queries: usize,
    /// Copy of a new snapshot into the evaluation layout (`Tick::prepare`, or
    /// `DenseGp::load` for the comparison), [`PREPARES`] times; the first copy writes fresh
    /// pages.
    pub prepare: Summary,
    /// Mean candidate edges per tick.
    pub candidates: f64,
    /// Mean directed links evaluated exactly per tick by the planner.
    pub exact_links: f64,
    /// Mean tree rounds per tick.
    pub rounds: f64,
    /// Exact evaluation per tick. Production: the 2 (N - 1) directed links of the tick's
    /// final tree evaluated again, after the tick, on a second copy of the snapshot (the
    /// tick does not expose its split of `links`); comparison: every exact evaluation of the
    /// tick.
    pub exact: Summary,
    /// Mean directed links in `exact` per tick.
    pub exact_timed_links: f64,
    /// Ranking of the candidate edges per tick. Production: `eval_ranking` of the tick's
    /// ranked pairs (measured, previous tree, closer than `candidate_range`; both directions)
    /// again after the tick, on the second copy; comparison: the same as `exact`.
    pub ranking: Summary,
    /// Mean directed links in `ranking` per tick.
    pub ranked_links: f64,
    /// Mean directed links the tick itself ranked afresh (the amortized ranking,
    /// `control.ranking_budget`; the others carried their last ranking).
    pub tick_ranked_links: f64,
    /// Achieved GFLOP/s of the exact evaluation: [`exact_flops`] x links / time, over all
    /// ticks.
    pub exact_gflops: f64,
}

/// The controller set-up for `team` with the shipped scenario's parameters; the deadline is
/// effectively off so every tick runs to the wheel mapping.
pub fn setup(env: &Env, team: &Team, max_gp_points: usize) -> ControllerSetup {
    let s = &env.scenario;
    let mut spec = s.method_spec(Planner::Deployed);
    spec.method = Method::Dcm;
    spec.task.warmup_s = 0.0;
    spec.task.warmup_still = false;
    spec.max_gp_points = max_gp_points;
    ControllerSetup {
        ids: (0..team.len() as u16).collect(),
        spec,
        goals: team.goals.clone(),
        obstacles: env.obstacles.clone(),
        drive: DriveParams::default(),
        timing: Timing {
            period_ns: 50_000_000,
            deadline_ns: u64::MAX / 4,
            max_state_age_ns: u64::MAX / 4,
            command_validity_ms: 250,
            command_latency_ns: 0,
            reading_max_age_ns: 1_000_000_000,
            reading_future_ns: 100_000_000,
        },
    }
}

/// The controller's link model for `setup` (the same construction as `Tick::new`), loaded
/// with `packed`.
pub fn link_model(setup: &ControllerSetup, packed: &Packed) -> DenseGpLinkModel {
    let spec = &setup.spec;
    let mut m = DenseGpLinkModel::new(spec.barrier, spec.max_gp_points.max(1), setup.link_chunk())
        .with_prior(spec.prior, spec.eps)
        .with_evaluation(spec.evaluation);
    m.gp.load(&packed.view())
        .expect("the layout is sized for the snapshot");
    m
}

/// The packed arrays the controller reads from the snapshot.
pub type Packed = PackedGpBuf;

/// Exports `gp` as ingest does.
pub fn packed_of(gp: &mut OnlineGp) -> Packed {
    let mut p = PackedGpBuf::default();
    p.fill(gp);
    p
}

/// A link model whose ranking is the exact posterior (every candidate edge evaluated
/// exactly, `ranking_is_exact() = true`), over the production [`DenseGpLinkModel`]; it also
/// counts and times its exact evaluations.
pub struct ExactRanking<'a> {
    /// The production model.
    pub model: &'a mut DenseGpLinkModel,
    /// Directed links evaluated since construction.
    pub links: usize,
    /// Time spent evaluating (s).
    pub secs: f64,
}

impl<'a> ExactRanking<'a> {
    /// Wraps `model`.
    pub fn new(model: &'a mut DenseGpLinkModel) -> Self {
        Self {
            model,
            links: 0,
            secs: 0.0,
        }
    }
}

impl LinkModel for ExactRanking<'_> {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let t = Instant::now();
        self.model.eval(queries, out);
        self.secs += t.elapsed().as_secs_f64();
        self.links += queries.len();
    }

    fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        self.eval(queries, out);
    }

    fn ranking_is_exact(&self) -> bool {
        true
    }
}

/// One tick as the driver records it.
struct Sample {
    wall_us: f64,
    cpu_us: f64,
    /// The minimum of the tick and its repeats from the same state (production only).
    own_us: f64,
    times: StageTimes,
    /// 0 solved, 1 recovered, 2 stopped.
    class: usize,
    rows: [usize; 3],
    candidates: usize,
    exact_links: usize,
    rounds: usize,
    exact_us: f64,
    exact_timed_links: usize,
    ranking_us: f64,
    ranked_links: usize,
    tick_ranked: usize,
}

fn class(outcome: Option<QpOutcome>, stopped: bool) -> usize {
    match outcome {
        Some(QpOutcome::Solved) if !stopped => 0,
        Some(QpOutcome::Recovered) if !stopped => 1,
        _ => 2,
    }
}

/// Runs ticks of `step` on a moving team within `budget`: `step(x, readings, now, u)` runs
/// one tick on control points `x` with the readings of every directed pair (`reads[i n + j]`,
/// tx i, rx j) and writes the applied controls to `u` (zero when stopped).
fn drive(
    env: &Env,
    team: &Team,
    q: usize,
    budget: CellBudget,
    seed: u64,
    prepare: Summary,
    mut step: impl FnMut(&[Vec2], &[f64], u64, &mut [Vec2]) -> Sample,
) -> CellResult {
    let n = team.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = team.x.clone();
    let mut u = vec![Vec2::zeros(); n];
    let mut reads = vec![];
    let (mut total, mut total_cpu, mut links, mut tree, mut qp, mut other, mut exact) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut own = vec![];
    let mut ranking = vec![];
    let mut ranked = 0.0;
    let mut tick_ranked = 0.0;
    let mut outcomes = [0usize; 3];
    let mut rows = [0.0f64; 3];
    let (mut cand, mut exl, mut rounds, mut timed) = (0.0, 0.0, 0.0, 0.0);
    let mut cpu_mark = machine::CpuSnapshot::now();
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let t_start = Instant::now();
    let mut k = 0usize;
    let mut warmup = budget.warmup;
    loop {
        // Warm-up ticks are skipped once ticks take long (a slow cell spends its time
        // measuring).
        if warmup == budget.warmup
            && k < warmup
            && k > 0
            && t_start.elapsed() > Duration::from_secs(1)
        {
            warmup = k;
        }
        let recorded = k.saturating_sub(warmup);
        if k >= warmup
            && (recorded >= budget.max_ticks
                || (recorded >= budget.min_ticks
                    && t_start.elapsed() > Duration::from_secs_f64(budget.time_s))
                || (recorded >= 1
                    && t_start.elapsed() > Duration::from_secs_f64(budget.time_s * 4.0)))
        {
            break;
        }
        let now = monotonic_ns();
        scene::readings(env, &x, &mut rng, &mut reads);
        let s = step(&x, &reads, now, &mut u);
        if k >= warmup {
            if k == warmup {
                cpu_mark = machine::CpuSnapshot::now();
            }
            let t = s.times;
            total.push(s.wall_us);
            total_cpu.push(s.cpu_us);
            own.push(s.own_us);
            links.push(t.links * 1e6);
            tree.push(t.tree * 1e6);
            qp.push(t.qp * 1e6);
            other.push(s.wall_us - (t.links + t.tree + t.qp) * 1e6);
            exact.push(s.exact_us);
            ranking.push(s.ranking_us);
            ranked += s.ranked_links as f64;
            tick_ranked += s.tick_ranked as f64;
            outcomes[s.class] += 1;
            for (r, c) in rows.iter_mut().zip(s.rows) {
                *r += c as f64;
            }
            cand += s.candidates as f64;
            exl += s.exact_links as f64;
            rounds += s.rounds as f64;
            timed += s.exact_timed_links as f64;
        }
        // The team moves by its own controls (zero when stopped).
        for (xi, ui) in x.iter_mut().zip(&u) {
            *xi += ui * 0.05;
        }
        k += 1;
    }
    let m = total.len().max(1) as f64;
    let exact_s: f64 = exact.iter().sum::<f64>() * 1e-6;
    CellResult {
        n,
        q,
        placement: team.placement.name(),
        total: Summary::of(&total),
        total_cpu: Summary::of(&total_cpu),
        own: Summary::of(&own),
        others: cpu_mark.others_since(&machine::CpuSnapshot::now(), cores),
        links: Summary::of(&links),
        tree: Summary::of(&tree),
        qp: Summary::of(&qp),
        other: Summary::of(&other),
        outcomes,
        rows: rows.map(|r| r / m),
        queries: n * n.saturating_sub(1),
        prepare,
        candidates: cand / m,
        exact_links: exl / m,
        rounds: rounds / m,
        exact: Summary::of(&exact),
        exact_timed_links: timed / m,
        ranking: Summary::of(&ranking),
        ranked_links: ranked / m,
        tick_ranked_links: tick_ranked / m,
        exact_gflops: if exact_s > 0.0 {
            exact_flops(q) * timed / exact_s * 1e-9
        } else {
            f64::NAN
        },
    }
}

/// Headings (fixed for the cell): each robot faces its task place.
fn headings(team: &Team) -> Vec<f64> {
    team.x
        .iter()
        .zip(&team.goals)
        .map(|(x, g)| (g.y - x.y).atan2(g.x - x.x))
        .collect()
}

/// Runs one cell of the production step: `Tick::run` on a team of `team.len()` robots with
/// the GP `packed` (one snapshot identity for every tick).
pub fn run_cell(
    env: &Env,
    team: &Team,
    packed: &Packed,
    budget: CellBudget,
    seed: u64,
) -> CellResult {
    let n = team.len();
    let q = packed.x.len();
    let setup = setup(env, team, q.max(1));
    let mut tick = Tick::new(&setup);
    let mut out = TickOutput::new(&setup.ids);
    let mut out2 = TickOutput::new(&setup.ids);
    let mut table = ReadingTable::new(&setup.ids);
    let d = setup.drive.projection;
    let theta = headings(team);
    let mut states = vec![
        RobotState {
            id: 0,
            flags: robot_flags::ALIVE | robot_flags::ENABLED,
            telemetry_seq: 0,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            v: 0.0,
            w: 0.0,
            stamp_ns: 0,
        };
        n
    ];
    let form = env.scenario.barrier;
    // The snapshot copy, as the daemon runs it after publishing: a fresh identity each time.
    let stamp = monotonic_ns();
    let model_ref = |seq: u64| ModelRef {
        gp: packed.view(),
        form,
        seq,
        stamp_ns: stamp,
    };
    let mut prep = vec![];
    for k in 0..PREPARES {
        let t = Instant::now();
        let copied = tick.prepare(Some(model_ref(k as u64 + 1)));
        prep.push(t.elapsed().as_secs_f64() * 1e6);
        assert!(copied, "a new identity copies the snapshot");
    }
    // Every tick sees the identity of the last copy: no reload inside the ticks.
    let model = model_ref(PREPARES as u64);
    // The rows' evaluation of the final tree (`eval`: the conservative bound, or the exact
    // posterior with `evaluation.row_points = 0`), timed outside the tick on a second copy.
    let mut probe = link_model(&setup, packed);
    let mut pq: Vec<LinkQuery> = Vec::with_capacity(2 * n);
    let mut pe: Vec<LinkEval> = Vec::with_capacity(2 * n);
    let mut rq: Vec<LinkQuery> = Vec::with_capacity(n * n);
    let mut re: Vec<LinkEval> = Vec::with_capacity(n * n);
    let mut prev_tree = vec![false; n * n];
    let range2 = setup.spec.control.candidate_range.powi(2);
    let mut samples = Vec::with_capacity(n * n);
    let mut result = drive(
        env,
        team,
        q,
        budget,
        seed,
        Summary::of(&prep),
        |x, reads, now, u| {
            // What the bridge would have published: one reading per directed pair, the poses.
            samples.clear();
            for i in 0..n {
                for j in 0..n {
                    if i != j && reads[i * n + j].is_finite() {
                        samples.push(RssiSample {
                            tx: i as u16,
                            rx: j as u16,
                            rssi_db: reads[i * n + j] as f32,
                            stamp_ns: now,
                        });
                    }
                }
            }
            table.ingest(&samples, now, setup.timing.reading_future_ns);
            for (i, s) in states.iter_mut().enumerate() {
                let axle = x[i] - d * Vec2::new(theta[i].cos(), theta[i].sin());
                *s = RobotState {
                    id: i as u16,
                    x: axle.x,
                    y: axle.y,
                    theta: theta[i],
                    stamp_ns: now,
                    ..*s
                };
            }
            // The state the tick starts from, for the own-time repeats (copied untimed).
            let snap = tick.clone();
            let cpu0 = machine::thread_cpu_s();
            let started = Instant::now();
            let input = TickInput {
                now_ns: now,
                started,
                states: Some(&states),
                model: Some(model),
                readings: &table,
                goals: &setup.goals,
            };
            tick.run(&input, &mut out);
            let wall_us = started.elapsed().as_secs_f64() * 1e6;
            let cpu_us = (machine::thread_cpu_s() - cpu0) * 1e6;
            let mut own_us = wall_us;
            for _ in 0..OWN_REPEATS {
                let mut again = snap.clone();
                let started = Instant::now();
                again.run(&TickInput { started, ..input }, &mut out2);
                own_us = own_us.min(started.elapsed().as_secs_f64() * 1e6);
            }
            debug_assert_eq!(out2.u, out.u, "a repeated tick does the same work");
            let rep = tick.report();
            pq.clear();
            for e in &rep.tree {
                pq.push(LinkQuery::at(x[e.a], x[e.b]));
                pq.push(LinkQuery::at(x[e.b], x[e.a]));
            }
            pe.clear();
            pe.resize(pq.len(), LinkEval::default());
            let t = Instant::now();
            probe.eval(&pq, &mut pe);
            let exact_us = t.elapsed().as_secs_f64() * 1e6;
            // The pairs this tick ranked (StepPlanner's rule), ranked again.
            let measured = tick.measured();
            rq.clear();
            for i in 0..n {
                for j in i + 1..n {
                    let k = i * n + j;
                    if measured[k] || prev_tree[k] || (x[i] - x[j]).norm_squared() <= range2 {
                        rq.push(LinkQuery::at(x[i], x[j]));
                        rq.push(LinkQuery::at(x[j], x[i]));
                    }
                }
            }
            re.clear();
            re.resize(rq.len(), LinkEval::default());
            let t = Instant::now();
            probe.eval_ranking(&rq, &mut re);
            let ranking_us = t.elapsed().as_secs_f64() * 1e6;
            prev_tree.fill(false);
            for e in &rep.tree {
                prev_tree[e.a.min(e.b) * n + e.a.max(e.b)] = true;
            }
            u.copy_from_slice(&out.u);
            Sample {
                wall_us,
                cpu_us,
                own_us,
                times: out.times,
                class: class(out.qp, out.stop.is_some()),
                rows: out.rows,
                candidates: rep.candidates,
                exact_links: rep.exact_links,
                rounds: rep.rounds,
                exact_us,
                exact_timed_links: pq.len(),
                ranking_us,
                ranked_links: rq.len(),
                tick_ranked: rep.ranked_links,
            }
        },
    );
    if setup.spec.evaluation.row_points > 0 {
        // The rows' bound is O(Q) + O(m^3) per link: no 2 Q^2-flop throughput to report.
        result.exact_gflops = f64::NAN;
    }
    result
}

/// The measured graph (both readings >= eps) and u_ref, as `Tick::run` forms them.
fn plan_inputs(
    env: &Env,
    team: &Team,
    x: &[Vec2],
    reads: &[f64],
    measured: &mut [bool],
    u_ref: &mut [Vec2],
) {
    let n = x.len();
    let s = &env.scenario;
    let eps = s.data.eps;
    for i in 0..n {
        for j in 0..n {
            measured[i * n + j] = i != j && reads[i * n + j] >= eps && reads[j * n + i] >= eps;
        }
        u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, s.control.alpha);
    }
}

/// The comparison cell: the same `StepPlanner` on the controller's model, every candidate
/// edge evaluated exactly ([`ExactRanking`]); the pre- and post-processing of `Tick::run`
/// (measured graph, u_ref, wheel mapping) are replicated and timed.
pub fn run_cell_exact_ranking(
    env: &Env,
    team: &Team,
    packed: &Packed,
    budget: CellBudget,
    seed: u64,
) -> CellResult {
    let n = team.len();
    let q = packed.x.len();
    let setup = setup(env, team, q.max(1));
    let mut model = link_model(&setup, packed);
    // The all-exact reference: rows from the exact posterior too.
    model.local.row_points = 0;
    let mut prep = vec![];
    for _ in 0..PREPARES {
        let t = Instant::now();
        model
            .gp
            .load(&packed.view())
            .expect("the layout is sized for the snapshot");
        prep.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let mut planner = StepPlanner::new(n);
    let mut report = StepReport::default();
    let theta = headings(team);
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut measured = vec![false; n * n];
    let mut cmds = vec![WheelCommand::default(); n];
    let res = drive(
        env,
        team,
        q,
        budget,
        seed,
        Summary::of(&prep),
        |x, reads, _now, u| {
            let cpu0 = machine::thread_cpu_s();
            let started = Instant::now();
            plan_inputs(env, team, x, reads, &mut measured, &mut u_ref);
            let mut m = ExactRanking::new(&mut model);
            planner.step(
                &mut m,
                x,
                &u_ref,
                &measured,
                &setup.obstacles,
                &setup.spec.control,
                u,
                &mut report,
            );
            let usable = report.outcome.is_some_and(QpOutcome::is_usable);
            if usable {
                for i in 0..n {
                    cmds[i] = wheel_command(u[i], theta[i], &setup.drive);
                }
            }
            let wall_us = started.elapsed().as_secs_f64() * 1e6;
            let cpu_us = (machine::thread_cpu_s() - cpu0) * 1e6;
            if !usable {
                u.fill(Vec2::zeros());
            }
            Sample {
                wall_us,
                cpu_us,
                own_us: f64::NAN,
                times: report.times,
                class: class(report.outcome, false),
                rows: report.rows,
                candidates: report.candidates,
                exact_links: m.links,
                rounds: report.rounds,
                exact_us: m.secs * 1e6,
                exact_timed_links: m.links,
                ranking_us: m.secs * 1e6,
                ranked_links: m.links,
                tick_ranked: m.links,
            }
        },
    );
    std::hint::black_box(&cmds);
    res
}

/// Team sizes of the sweep.
pub const SIZES: [usize; 5] = [5, 10, 20, 50, 100];
/// GP sizes of the sweep.
pub const GP_SIZES: [usize; 5] = [250, 500, 1000, 2000, 4000];

/// How the production planner's trees compare with the exact-ranking planner's on the same
/// states.
#[derive(Debug, Clone)]
pub struct QualityResult {
    /// Team size.
    pub n: usize,
    /// GP points.
    pub q: usize,
    /// Ticks compared.
    pub ticks: usize,
    /// Ticks whose trees have the same edges.
    pub same_tree: usize,
    /// Mean fraction of the exact-ranking tree's edges that the production tree also has.
    pub edge_overlap: f64,
    /// Tree links (directed) with exact h < 0 per tick: exact ranking, production.
    pub uncertified: (f64, f64),
    /// Largest |u_production - u_exact| over robots and ticks (m/s), and its median over
    /// ticks.
    pub du: (f64, f64),
    /// Production: mean directed links evaluated exactly and tree rounds per tick.
    pub exact_links: f64,
    /// See `exact_links`.
    pub rounds: f64,
}

/// Runs the production `StepPlanner` (ranking by local GPs) and the exact-ranking one side by
/// side on the states the exact-ranking planner produces, and compares their trees and
/// controls. Both evaluate their tree links exactly, so each tree's uncertified links come
/// from its own report.
pub fn quality(env: &Env, team: &Team, packed: &Packed, ticks: usize, seed: u64) -> QualityResult {
    let n = team.len();
    let setup = setup(env, team, packed.x.len().max(1));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut model = link_model(&setup, packed);
    let mut exact_model = link_model(&setup, packed);
    exact_model.local.row_points = 0;
    let (mut reference, mut production) = (StepPlanner::new(n), StepPlanner::new(n));
    let (mut rep_e, mut rep_p) = (StepReport::default(), StepReport::default());
    let mut x = team.x.clone();
    let (mut u, mut u2) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut measured = vec![false; n * n];
    let mut reads = vec![];
    let (mut same, mut overlap, mut unc_e, mut unc_p) = (0usize, 0.0, 0.0, 0.0);
    let (mut exl, mut rounds) = (0.0, 0.0);
    let mut du_ticks = vec![];
    let unc = |r: &StepReport| {
        r.tree_h
            .iter()
            .map(|(a, b)| usize::from(*a < 0.0) + usize::from(*b < 0.0))
            .sum::<usize>() as f64
    };
    for _ in 0..ticks {
        scene::readings(env, &x, &mut rng, &mut reads);
        plan_inputs(env, team, &x, &reads, &mut measured, &mut u_ref);
        reference.step(
            &mut ExactRanking::new(&mut exact_model),
            &x,
            &u_ref,
            &measured,
            &setup.obstacles,
            &setup.spec.control,
            &mut u,
            &mut rep_e,
        );
        production.step(
            &mut model,
            &x,
            &u_ref,
            &measured,
            &setup.obstacles,
            &setup.spec.control,
            &mut u2,
            &mut rep_p,
        );
        let key = |a: usize, b: usize| (a.min(b), a.max(b));
        let te: Vec<(usize, usize)> = rep_e.tree.iter().map(|e| key(e.a, e.b)).collect();
        let tp: Vec<(usize, usize)> = rep_p.tree.iter().map(|e| key(e.a, e.b)).collect();
        let common = te.iter().filter(|e| tp.contains(e)).count();
        if common == te.len() && te.len() == tp.len() {
            same += 1;
        }
        overlap += common as f64 / te.len().max(1) as f64;
        unc_e += unc(&rep_e);
        unc_p += unc(&rep_p);
        exl += rep_p.exact_links as f64;
        rounds += rep_p.rounds as f64;
        let d = u
            .iter()
            .zip(&u2)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0f64, f64::max);
        du_ticks.push(d);
        for (xi, ui) in x.iter_mut().zip(&u) {
            *xi += ui * 0.05;
        }
    }
    let m = ticks.max(1) as f64;
    let du = Summary::of(&du_ticks);
    QualityResult {
        n,
        q: packed.x.len(),
        ticks,
        same_tree: same,
        edge_overlap: overlap / m,
        uncertified: (unc_e / m, unc_p / m),
        du: (du.max, du.p50),
        exact_links: exl / m,
        rounds: rounds / m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_runs_its_ticks_through_both_variants() {
        let env = Env::load().unwrap();
        let team = scene::team(&env, 5, 11);
        let (mut gp, _) = scene::filled_gp(&env, &team, 80, 2).unwrap();
        let packed = packed_of(&mut gp);
        let budget = CellBudget {
            max_ticks: 4,
            min_ticks: 4,
            time_s: 60.0,
            warmup: 1,
        };
        let r = run_cell(&env, &team, &packed, budget, 1);
        assert_eq!(r.total.n, 4);
        assert_eq!(r.outcomes.iter().sum::<usize>(), 4);
        assert_eq!(r.queries, 20);
        assert_eq!(r.prepare.n, PREPARES);
        assert!(r.rounds >= 1.0);
        // Every tree link is evaluated exactly: 2 (N - 1) per tick when the tree spans.
        assert!(r.exact_links >= r.exact_timed_links);
        let e = run_cell_exact_ranking(&env, &team, &packed, budget, 1);
        assert_eq!(e.total.n, 4);
        assert_eq!(e.outcomes.iter().sum::<usize>(), 4);
        // Exact ranking: one round, no separate verification, every candidate exact.
        assert_eq!(e.rounds, 1.0);
        assert!(e.exact_links >= 2.0 * e.candidates);
    }

    #[test]
    fn quality_compares_the_two_planners_on_the_same_states() {
        let env = Env::load().unwrap();
        let team = scene::team(&env, 8, 3);
        let (mut gp, _) = scene::filled_gp(&env, &team, 120, 4).unwrap();
        let packed = packed_of(&mut gp);
        let r = quality(&env, &team, &packed, 3, 2);
        assert_eq!(r.ticks, 3);
        assert!((0.0..=1.0).contains(&r.edge_overlap));
        assert!(r.rounds >= 1.0);
    }
}
