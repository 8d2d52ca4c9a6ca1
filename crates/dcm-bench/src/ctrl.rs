//! Benchmark 1: the controller step — everything the hard loop's core does per tick
//! ([`dcm_controller::Tick::run`]: state check, control points, measured graph, u_ref, link
//! evaluation of h and its gradient in place on the packed GP snapshot for every candidate
//! pair, weights, MST, CBF rows, clarabel QP, wheel mapping) on realistic states, on one core.
//!
//! The team moves between ticks by its own controls (the control point integrates u over
//! dt = 0.05 s, headings fixed), so successive ticks see different states, as in a run. The
//! GP is fixed for the cell (the controller evaluates the same snapshot between publishes).

use std::time::{Duration, Instant};

use anyhow::Result;
use dcm_controller::model::ModelRef;
use dcm_controller::readings::ReadingTable;
use dcm_controller::setup::{ControllerSetup, GpPrior, Method, Timing};
use dcm_controller::{Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp::OnlineGp;
use dcm_core::gp_view::PackedGp;
use dcm_core::qp::QpOutcome;
use dcm_core::unicycle::DriveParams;
use dcm_msgs::{RobotState, RssiSample, monotonic_ns, robot_flags};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::machine;
use crate::scene::{self, Env, Team};
use crate::stats::Summary;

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

/// What one (N, Q) cell measured. Times in microseconds.
#[derive(Debug, Clone)]
pub struct CellResult {
    /// Team size.
    pub n: usize,
    /// GP active points.
    pub q: usize,
    /// How the team was placed.
    pub placement: &'static str,
    /// Whole `Tick::run` (wall clock).
    pub total: Summary,
    /// Whole `Tick::run`, CPU time of the thread (what the work costs without preemption).
    pub total_cpu: Summary,
    /// CPUs' worth of other processes' work while the cell ran (0..cores).
    pub others: f64,
    /// Link evaluation (h and gradient of every candidate edge).
    pub links: Summary,
    /// Weights and MST.
    pub tree: Summary,
    /// Rows and QP.
    pub qp: Summary,
    /// The rest of the tick (states, measured graph, u_ref, wheel mapping).
    pub other: Summary,
    /// Ticks solved / recovered / stopped.
    pub outcomes: [usize; 3],
    /// Mean rows per tick: collision, obstacle, connectivity.
    pub rows: [f64; 3],
    /// Directed link queries per tick.
    pub queries: usize,
}

/// The controller set-up for `team` with the shipped scenario's parameters; the deadline is
/// effectively off so every tick runs to the wheel mapping.
pub fn setup(env: &Env, team: &Team, max_gp_points: usize) -> ControllerSetup {
    let s = &env.scenario;
    let mut control = s.control;
    control.r_obs = s.obstacle_radius();
    ControllerSetup {
        ids: (0..team.len() as u16).collect(),
        method: Method::Dcm,
        control,
        gain: s.task.gain,
        warmup_ns: 0,
        goals: team.goals.clone(),
        obstacles: env.obstacles.clone(),
        eps: s.data.eps,
        prior: GpPrior {
            sigma_f: s.gp.sigma_f,
            length: s.gp.length,
            form: s.barrier,
            mean: s.data.prior,
        },
        drive: DriveParams::default(),
        timing: Timing {
            period_ns: 50_000_000,
            deadline_ns: u64::MAX / 4,
            max_state_age_ns: u64::MAX / 4,
            command_validity_ms: 250,
            reading_max_age_ns: 1_000_000_000,
            reading_future_ns: 100_000_000,
        },
        max_gp_points,
    }
}

/// The packed arrays the controller reads from the snapshot.
pub struct Packed {
    /// Inputs.
    pub x: Vec<[f64; 4]>,
    /// alpha.
    pub alpha: Vec<f64>,
    /// Packed L.
    pub chol: Vec<f64>,
    /// Kernel sigma_f.
    pub sigma_f: f64,
    /// Kernel length.
    pub length: f64,
}

impl Packed {
    /// Exports `gp` as ingest does.
    pub fn of(gp: &mut OnlineGp) -> Packed {
        let mut chol = vec![];
        gp.export_packed(&mut chol);
        Packed {
            x: gp.inputs().to_vec(),
            alpha: gp.alpha().to_vec(),
            chol,
            sigma_f: gp.params().sigma_f,
            length: gp.params().length,
        }
    }

    /// The view.
    pub fn view(&self) -> PackedGp<'_> {
        PackedGp {
            x: &self.x,
            alpha: &self.alpha,
            chol: &self.chol,
            sigma_f: self.sigma_f,
            length: self.length,
        }
    }
}

/// Runs one cell: team of `team.len()` robots, GP `packed`.
pub fn run_cell(
    env: &Env,
    team: &Team,
    packed: &Packed,
    budget: CellBudget,
    seed: u64,
) -> CellResult {
    let n = team.len();
    let setup = setup(env, team, packed.x.len().max(1));
    let mut tick = Tick::new(&setup);
    let mut out = TickOutput::new(&setup.ids);
    let mut table = ReadingTable::new(&setup.ids);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = setup.drive.projection;
    let theta: Vec<f64> = team
        .x
        .iter()
        .zip(&team.goals)
        .map(|(x, g)| (g.y - x.y).atan2(g.x - x.x))
        .collect();
    let mut x = team.x.clone();
    let mut states = vec![
        RobotState {
            id: 0,
            flags: robot_flags::ALIVE | robot_flags::ENABLED,
            _reserved: 0,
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
    let mut reads = vec![];
    let mut samples = Vec::with_capacity(n * n);
    let (mut total, mut links, mut tree, mut qp, mut other) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut outcomes = [0usize; 3];
    let mut rows = [0.0f64; 3];
    let mut total_cpu = vec![];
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
        // What the bridge would have published: one reading per directed pair, the poses.
        let now = monotonic_ns();
        scene::readings(env, &x, &mut rng, &mut reads);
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
        let model = ModelRef {
            gp: packed.view(),
            form,
            seq: 1,
            stamp_ns: now,
        };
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
        let el = started.elapsed().as_secs_f64() * 1e6;
        let cpu = (machine::thread_cpu_s() - cpu0) * 1e6;
        if k >= warmup {
            if k == warmup {
                cpu_mark = machine::CpuSnapshot::now();
            }
            let t = out.times;
            total.push(el);
            total_cpu.push(cpu);
            links.push(t.links * 1e6);
            tree.push(t.tree * 1e6);
            qp.push(t.qp * 1e6);
            other.push(el - (t.links + t.tree + t.qp) * 1e6);
            match out.qp {
                Some(QpOutcome::Solved) if out.stop.is_none() => outcomes[0] += 1,
                Some(QpOutcome::Recovered) if out.stop.is_none() => outcomes[1] += 1,
                _ => outcomes[2] += 1,
            }
            for (r, c) in rows.iter_mut().zip(out.rows) {
                *r += c as f64;
            }
        }
        // The team moves by its own controls (zero when stopped).
        for (xi, ui) in x.iter_mut().zip(&out.u) {
            *xi += ui * 0.05;
        }
        k += 1;
    }
    let m = total.len().max(1) as f64;
    CellResult {
        n,
        q: packed.x.len(),
        placement: team.placement.name(),
        total: Summary::of(&total),
        total_cpu: Summary::of(&total_cpu),
        others: cpu_mark.others_since(&machine::CpuSnapshot::now(), cores),
        links: Summary::of(&links),
        tree: Summary::of(&tree),
        qp: Summary::of(&qp),
        other: Summary::of(&other),
        outcomes,
        rows: rows.map(|r| r / m),
        queries: n * n.saturating_sub(1),
    }
}

/// Team sizes of the sweep.
pub const SIZES: [usize; 5] = [5, 10, 20, 50, 100];
/// GP sizes of the sweep.
pub const GP_SIZES: [usize; 5] = [250, 500, 1000, 2000, 4000];

/// Runs every (N, Q) cell of `sizes` x `gp_sizes`, printing one line per cell.
pub fn run_grid(
    env: &Env,
    sizes: &[usize],
    gp_sizes: &[usize],
    budget: CellBudget,
    mut on_cell: impl FnMut(&CellResult),
) -> Result<Vec<CellResult>> {
    let mut results = vec![];
    for &n in sizes {
        let team = scene::team(env, n, 1000 * n as u64 + 7);
        for &q in gp_sizes {
            let (mut gp, _) = scene::filled_gp(env, &team, q, 17 + q as u64)?;
            let packed = Packed::of(&mut gp);
            drop(gp);
            let r = run_cell(env, &team, &packed, budget, 5 + n as u64);
            on_cell(&r);
            results.push(r);
        }
    }
    Ok(results)
}

/// What the prototype of the recommended change measured in one cell (times in us).
#[derive(Debug, Clone)]
pub struct ProposalResult {
    /// Team size.
    pub n: usize,
    /// GP points.
    pub q: usize,
    /// Whole step (measured graph, u_ref, weights, tree, exact links, rows, QP, wheels).
    pub total: Summary,
    /// The same, CPU time of the thread.
    pub total_cpu: Summary,
    /// CPUs' worth of other processes' work while the cell ran.
    pub others: f64,
    /// Candidate selection and local-GP weights.
    pub weights: Summary,
    /// Exact evaluation of the tree links.
    pub exact: Summary,
    /// MST rounds.
    pub tree: Summary,
    /// Rows and QP.
    pub qp: Summary,
    /// Unpacking a new snapshot (once per snapshot, not per tick).
    pub load_us: f64,
    /// Mean candidate pairs per tick.
    pub candidates: f64,
    /// Mean directed links evaluated exactly per tick.
    pub exact_links: f64,
    /// Mean MST rounds per tick.
    pub rounds: f64,
    /// Ticks solved / recovered / stopped.
    pub outcomes: [usize; 3],
    /// Ticks where the pre-check skipped the hard QP.
    pub prechecked: usize,
    /// Tree edges whose approximate class the exact evaluation corrected, per tick.
    pub corrected: f64,
}

/// The same cell as [`run_cell`] with [`crate::proposal::ProposalPlanner`] in place of
/// `StepPlanner` (the pre- and post-processing of `Tick::run` are replicated and timed).
pub fn run_cell_proposal(
    env: &Env,
    team: &Team,
    packed: &Packed,
    budget: CellBudget,
    seed: u64,
) -> ProposalResult {
    use crate::proposal::{DenseGp, ProposalParams, ProposalPlanner};
    use dcm_core::step::goal_seeking;
    use dcm_core::unicycle::wheel_command;
    let n = team.len();
    let s = &env.scenario;
    let mut control = s.control;
    control.r_obs = s.obstacle_radius();
    let drive = DriveParams::default();
    let eps = s.data.eps;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = Instant::now();
    let mut dense = DenseGp::new(packed.x.len().max(1), 2 * n.max(1));
    dense.load(&packed.view());
    let load_us = t.elapsed().as_secs_f64() * 1e6;
    let mut planner = ProposalPlanner::new(n, ProposalParams::default());
    let theta: Vec<f64> = team
        .x
        .iter()
        .zip(&team.goals)
        .map(|(x, g)| (g.y - x.y).atan2(g.x - x.x))
        .collect();
    let mut x = team.x.clone();
    let mut u = vec![Vec2::zeros(); n];
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut measured = vec![false; n * n];
    let mut reads = vec![];
    let mut cmds = vec![dcm_core::unicycle::WheelCommand::default(); n];
    let (mut total, mut weights, mut exact, mut tree, mut qp) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut cand, mut links, mut rounds, mut corrected) = (0.0, 0.0, 0.0, 0.0);
    let mut outcomes = [0usize; 3];
    let mut prechecked = 0usize;
    let mut total_cpu = vec![];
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
        scene::readings(env, &x, &mut rng, &mut reads);
        let cpu0 = machine::thread_cpu_s();
        let started = Instant::now();
        for i in 0..n {
            for j in 0..n {
                measured[i * n + j] = i != j && reads[i * n + j] >= eps && reads[j * n + i] >= eps;
            }
        }
        for i in 0..n {
            u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, control.alpha);
        }
        let (outcome, _slack, _rows, times) = planner.step(
            &mut dense,
            &s.barrier,
            &x,
            &u_ref,
            &measured,
            &env.obstacles,
            &control,
            &mut u,
        );
        if outcome.is_usable() {
            for i in 0..n {
                cmds[i] = wheel_command(u[i], theta[i], &drive);
            }
        }
        let el = started.elapsed().as_secs_f64() * 1e6;
        let cpu = (machine::thread_cpu_s() - cpu0) * 1e6;
        if k >= warmup {
            if k == warmup {
                cpu_mark = machine::CpuSnapshot::now();
            }
            total.push(el);
            total_cpu.push(cpu);
            weights.push(times.weights * 1e6);
            exact.push(times.exact * 1e6);
            tree.push(times.tree * 1e6);
            qp.push(times.qp * 1e6);
            cand += times.candidates as f64;
            links += times.exact_links as f64;
            rounds += times.rounds as f64;
            corrected += times.corrected as f64;
            prechecked += usize::from(times.precheck_infeasible);
            match outcome {
                QpOutcome::Solved => outcomes[0] += 1,
                QpOutcome::Recovered => outcomes[1] += 1,
                _ => outcomes[2] += 1,
            }
        }
        if outcome.is_usable() {
            for (xi, ui) in x.iter_mut().zip(&u) {
                *xi += ui * 0.05;
            }
        }
        k += 1;
    }
    std::hint::black_box(&cmds);
    let m = total.len().max(1) as f64;
    ProposalResult {
        n,
        q: packed.x.len(),
        total: Summary::of(&total),
        total_cpu: Summary::of(&total_cpu),
        others: cpu_mark.others_since(&machine::CpuSnapshot::now(), cores),
        weights: Summary::of(&weights),
        exact: Summary::of(&exact),
        tree: Summary::of(&tree),
        qp: Summary::of(&qp),
        load_us,
        candidates: cand / m,
        exact_links: links / m,
        rounds: rounds / m,
        outcomes,
        prechecked,
        corrected: corrected / m,
    }
}

/// How the prototype's trees compare with the exact planner's on the same states.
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
    /// Mean fraction of the exact planner's tree edges that the prototype's tree also has.
    pub edge_overlap: f64,
    /// Tree links (directed) with exact h < 0 per tick: exact planner, prototype.
    pub uncertified: (f64, f64),
    /// Largest |u_prototype - u_exact| over robots and ticks (m/s), and its median over ticks.
    pub du: (f64, f64),
}

/// Runs `StepPlanner` (exact h of every pair, as the controller does) and the prototype side
/// by side on the states the exact planner produces, and compares their trees and controls.
pub fn quality(env: &Env, team: &Team, packed: &Packed, ticks: usize, seed: u64) -> QualityResult {
    use crate::proposal::{DenseGp, ProposalParams, ProposalPlanner};
    use dcm_core::gp_view::PackedGpLinkModel;
    use dcm_core::step::{StepPlanner, StepReport, goal_seeking};
    let n = team.len();
    let s = &env.scenario;
    let mut control = s.control;
    control.r_obs = s.obstacle_radius();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut exact = StepPlanner::new(n);
    let mut model = PackedGpLinkModel::new(s.barrier, packed.x.len().max(1), 64);
    let mut report = StepReport::default();
    let mut dense = DenseGp::new(packed.x.len().max(1), 2 * n.max(1));
    dense.load(&packed.view());
    let mut prop = ProposalPlanner::new(n, ProposalParams::default());
    let mut x = team.x.clone();
    let (mut u, mut u2) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut measured = vec![false; n * n];
    let mut reads = vec![];
    let (mut same, mut overlap, mut unc_e, mut unc_p) = (0usize, 0.0, 0.0, 0.0);
    let mut du_ticks = vec![];
    for _ in 0..ticks {
        scene::readings(env, &x, &mut rng, &mut reads);
        for i in 0..n {
            for j in 0..n {
                measured[i * n + j] =
                    i != j && reads[i * n + j] >= s.data.eps && reads[j * n + i] >= s.data.eps;
            }
            u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, control.alpha);
        }
        let mut bound = model.bind(packed.view());
        exact.step(
            &mut bound,
            &x,
            &u_ref,
            &measured,
            &env.obstacles,
            &control,
            &mut u,
            &mut report,
        );
        prop.step(
            &mut dense,
            &s.barrier,
            &x,
            &u_ref,
            &measured,
            &env.obstacles,
            &control,
            &mut u2,
        );
        let key = |a: usize, b: usize| (a.min(b), a.max(b));
        let te: Vec<(usize, usize)> = report.tree.iter().map(|e| key(e.a, e.b)).collect();
        let tp: Vec<(usize, usize)> = prop.tree().iter().map(|e| key(e.a, e.b)).collect();
        let common = te.iter().filter(|e| tp.contains(e)).count();
        if common == te.len() && te.len() == tp.len() {
            same += 1;
        }
        overlap += common as f64 / te.len().max(1) as f64;
        unc_e += report
            .tree_h
            .iter()
            .map(|(a, b)| usize::from(*a < 0.0) + usize::from(*b < 0.0))
            .sum::<usize>() as f64;
        // The prototype's tree links, evaluated exactly by the packed view.
        let qs: Vec<dcm_core::link::LinkQuery> = tp
            .iter()
            .flat_map(|&(a, b)| {
                [
                    dcm_core::link::LinkQuery { tx: x[a], rx: x[b] },
                    dcm_core::link::LinkQuery { tx: x[b], rx: x[a] },
                ]
            })
            .collect();
        let mut ev = vec![dcm_core::link::LinkEval::default(); qs.len()];
        let mut bound = model.bind(packed.view());
        dcm_core::link::LinkModel::eval(&mut bound, &qs, &mut ev);
        unc_p += ev.iter().filter(|e| e.h < 0.0).count() as f64;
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
    }
}

/// Columns of the dense batch (bounds the scratch: Q x this).
pub const DENSE_BATCH: usize = 512;

/// The unchanged `StepPlanner` (every pair evaluated exactly) with the link evaluation done by
/// faer's blocked solves on a column-major copy of the snapshot
/// ([`crate::proposal::DenseLinkModel`]) — the lossless part of the recommended change. The
/// pre- and post-processing of `Tick::run` are replicated and timed.
pub fn run_cell_dense(
    env: &Env,
    team: &Team,
    packed: &Packed,
    budget: CellBudget,
    seed: u64,
) -> CellResult {
    use crate::proposal::{DenseGp, DenseLinkModel};
    use dcm_core::step::{StepPlanner, StepReport, goal_seeking};
    use dcm_core::unicycle::wheel_command;
    let n = team.len();
    let s = &env.scenario;
    let mut control = s.control;
    control.r_obs = s.obstacle_radius();
    let drive = DriveParams::default();
    let eps = s.data.eps;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut dense = DenseGp::new(packed.x.len().max(1), DENSE_BATCH.min((n * n).max(1)));
    dense.load(&packed.view());
    let mut planner = StepPlanner::new(n);
    let mut report = StepReport::default();
    let theta: Vec<f64> = team
        .x
        .iter()
        .zip(&team.goals)
        .map(|(x, g)| (g.y - x.y).atan2(g.x - x.x))
        .collect();
    let mut x = team.x.clone();
    let mut u = vec![Vec2::zeros(); n];
    let mut u_ref = vec![Vec2::zeros(); n];
    let mut measured = vec![false; n * n];
    let mut reads = vec![];
    let mut cmds = vec![dcm_core::unicycle::WheelCommand::default(); n];
    let (mut total, mut total_cpu, mut links, mut tree, mut qp, mut other) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut outcomes = [0usize; 3];
    let mut rows = [0.0f64; 3];
    let mut cpu_mark = machine::CpuSnapshot::now();
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let t_start = Instant::now();
    let mut k = 0usize;
    let mut warmup = budget.warmup;
    loop {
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
        scene::readings(env, &x, &mut rng, &mut reads);
        let cpu0 = machine::thread_cpu_s();
        let started = Instant::now();
        for i in 0..n {
            for j in 0..n {
                measured[i * n + j] = i != j && reads[i * n + j] >= eps && reads[j * n + i] >= eps;
            }
        }
        for i in 0..n {
            u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, control.alpha);
        }
        let mut model = DenseLinkModel::new(&mut dense, s.barrier);
        planner.step(
            &mut model,
            &x,
            &u_ref,
            &measured,
            &env.obstacles,
            &control,
            &mut u,
            &mut report,
        );
        let usable = report.outcome.is_some_and(QpOutcome::is_usable);
        if usable {
            for i in 0..n {
                cmds[i] = wheel_command(u[i], theta[i], &drive);
            }
        }
        let el = started.elapsed().as_secs_f64() * 1e6;
        let cpu = (machine::thread_cpu_s() - cpu0) * 1e6;
        if k >= warmup {
            if k == warmup {
                cpu_mark = machine::CpuSnapshot::now();
            }
            let t = report.times;
            total.push(el);
            total_cpu.push(cpu);
            links.push(t.links * 1e6);
            tree.push(t.tree * 1e6);
            qp.push(t.qp * 1e6);
            other.push(el - (t.links + t.tree + t.qp) * 1e6);
            match report.outcome {
                Some(QpOutcome::Solved) => outcomes[0] += 1,
                Some(QpOutcome::Recovered) => outcomes[1] += 1,
                _ => outcomes[2] += 1,
            }
            for (r, c) in rows.iter_mut().zip(report.rows) {
                *r += c as f64;
            }
        }
        if usable {
            for (xi, ui) in x.iter_mut().zip(&u) {
                *xi += ui * 0.05;
            }
        }
        k += 1;
    }
    std::hint::black_box(&cmds);
    let m = total.len().max(1) as f64;
    CellResult {
        n,
        q: packed.x.len(),
        placement: team.placement.name(),
        total: Summary::of(&total),
        total_cpu: Summary::of(&total_cpu),
        others: cpu_mark.others_since(&machine::CpuSnapshot::now(), cores),
        links: Summary::of(&links),
        tree: Summary::of(&tree),
        qp: Summary::of(&qp),
        other: Summary::of(&other),
        outcomes,
        rows: rows.map(|r| r / m),
        queries: n * n.saturating_sub(1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_runs_its_ticks_through_both_planners() {
        let env = Env::load().unwrap();
        let team = scene::team(&env, 5, 11);
        let (mut gp, _) = scene::filled_gp(&env, &team, 80, 2).unwrap();
        let packed = Packed::of(&mut gp);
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
        let p = run_cell_proposal(&env, &team, &packed, budget, 1);
        assert_eq!(p.total.n, 4);
        assert_eq!(p.outcomes.iter().sum::<usize>(), 4);
        // Every tree link is evaluated exactly: at least 2 (N - 1) per tick.
        assert!(p.exact_links >= 8.0);
    }
}
