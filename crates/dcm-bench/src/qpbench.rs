//! Benchmark 3: the QP alone (clarabel, `dcm_core::qp`) at the controller's settings
//! (`QpParams::default()`: tolerance 1e-7, 50 iterations, 20 ms) versus team size, on the rows
//! of realistic ticks of a moving team driven by the production `StepPlanner` (local-GP
//! ranking, exact tree links on `DenseGpLinkModel`): the step's own rows
//! (`StepPlanner::rows`), solved again alone; counts, outcome and controls are checked
//! against the step's report.
//!
//! The backend comparison: every tick's rows are also solved by each other backend
//! (`QpParams::solver`, [`BACKENDS`]) at otherwise the same settings, timed the same way,
//! with the outcomes counted and the largest difference in u from clarabel's controls. On a
//! tick whose task the step held (u_ref = 0, every tick of this bench's scenes), each backend
//! also solves the same rows against the task's goal-seeking u_ref (`task`), the problem of
//! a team that moves, where the speed bound and the rows bind.

use std::time::Instant;

use anyhow::Result;
use dcm_core::Vec2;
use dcm_core::cbf::{CbfRow, RowKind};
use dcm_core::qp::{QpOutcome, QpParams, QpSolver, cannot_hold, solve, solve_relaxed};
use dcm_core::step::{StepPlanner, StepReport, goal_seeking};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::ctrl::{self, packed_of};
use crate::scene::{self, Env};
use crate::stats::Summary;

/// The backends the comparison runs, clarabel (the reference) first.
pub const BACKENDS: &[QpSolver] = if dcm_core::qp::solver_available(QpSolver::Quadprog) {
    &[QpSolver::Clarabel, QpSolver::Quadprog]
} else {
    &[QpSolver::Clarabel]
};

/// One backend on the same rows of the same ticks (times in us).
#[derive(Debug, Clone)]
pub struct BackendResult {
    /// The backend.
    pub solver: QpSolver,
    /// `qp::solve` as the controller calls it.
    pub solve: Summary,
    /// The relaxed QP alone.
    pub relaxed: Summary,
    /// Outcomes of `solve`: solved, recovered, infeasible, timeout, numerical error.
    pub outcomes: [usize; 5],
    /// Ticks whose outcome differs from clarabel's.
    pub outcome_diffs: usize,
    /// Largest max_i |u_i - u_i(clarabel)| over the ticks where both are usable (m/s).
    pub max_du: f64,
    /// Outcomes of the relaxed QP alone.
    pub relaxed_outcomes: [usize; 5],
    /// Ticks whose relaxed outcome differs from clarabel's.
    pub relaxed_outcome_diffs: usize,
    /// As `max_du`, for the relaxed QP alone.
    pub max_du_relaxed: f64,
    /// As `max_du`, with the task's nominal controls on the held ticks (where the controller
    /// zeroes them, so both backends' u is 0 there): the rows of the tick against the
    /// goal-seeking u_ref, which presses on the speed bound.
    pub max_du_task: f64,
    /// Ticks where both this backend and clarabel gave usable controls with the task's
    /// u_ref (the ticks `max_du_task` is taken over).
    pub task_compared: usize,
    /// Outcomes of `solve` with the task's u_ref on the held ticks.
    pub task_outcomes: [usize; 5],
    /// Time of `solve` with the task's u_ref on the held ticks.
    pub task: Summary,
}

/// One team size (times in us).
#[derive(Debug, Clone)]
pub struct QpResult {
    /// Team size.
    pub n: usize,
    /// Variables (2 N).
    pub vars: usize,
    /// Mean rows: collision, obstacle, connectivity.
    pub rows: [f64; 3],
    /// `qp::solve` as the controller calls it (hard QP; relaxed after a certified
    /// infeasibility).
    pub solve: Summary,
    /// The relaxed QP alone (what recovery costs).
    pub relaxed: Summary,
    /// The hard QP alone, on the ticks where it was feasible.
    pub hard_feasible: Summary,
    /// Outcomes of `solve`: solved, recovered, infeasible, timeout, numerical error.
    pub outcomes: [usize; 5],
    /// Ticks whose rebuilt rows disagree with the step (row counts, outcome or controls,
    /// ticks where one of the two solves hit the time limit excepted; expected 0).
    pub row_mismatches: usize,
    /// Ticks where a row cannot hold under the speed bound, so `solve` went straight to the
    /// relaxed QP (the pre-check).
    pub prechecked: usize,
    /// Ticks whose task was held (u_ref zeroed by the step).
    pub held: usize,
    /// Largest |u_ref_i| of the task's nominal controls (before the hold zeroes them; m/s).
    pub max_u_task: f64,
    /// Every backend of [`BACKENDS`] on the same rows (clarabel's `solve` and `outcomes` are
    /// the fields above).
    pub backends: Vec<BackendResult>,
}

/// One backend's answers on one tick: the outcome and controls of `solve`, of the relaxed QP
/// alone and of `solve` with the task's u_ref (on a tick that was not held: `solve`'s).
struct Answers {
    solve: QpOutcome,
    relaxed: QpOutcome,
    task: QpOutcome,
    u_solve: Vec<Vec2>,
    u_relaxed: Vec<Vec2>,
    u_task: Vec<Vec2>,
}

impl Answers {
    fn new(n: usize) -> Self {
        Self {
            solve: QpOutcome::Solved,
            relaxed: QpOutcome::Solved,
            task: QpOutcome::Solved,
            u_solve: vec![Vec2::zeros(); n],
            u_relaxed: vec![Vec2::zeros(); n],
            u_task: vec![Vec2::zeros(); n],
        }
    }
}

/// One backend's tallies over a team size's ticks (times in us), [`BackendResult`] to be.
#[derive(Default)]
struct Tally {
    solve: Vec<f64>,
    relaxed: Vec<f64>,
    task: Vec<f64>,
    outcomes: [usize; 5],
    relaxed_outcomes: [usize; 5],
    task_outcomes: [usize; 5],
    outcome_diffs: usize,
    relaxed_outcome_diffs: usize,
    max_du: f64,
    max_du_relaxed: f64,
    max_du_task: f64,
    task_compared: usize,
}

/// The time of `f` in microseconds, with its result.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64() * 1e6)
}

impl Tally {
    /// Solves one tick's rows with `p` (the relaxed QP too, and the task's u_ref when the
    /// tick was `held`) into `a`, timing and counting each.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        p: &QpParams,
        u_ref: &[Vec2],
        u_task: &[Vec2],
        held: bool,
        rows: &[CbfRow],
        alpha: f64,
        a: &mut Answers,
    ) {
        let ((so, _), us) = timed(|| solve(u_ref, rows, alpha, p, &mut a.u_solve));
        self.solve.push(us);
        self.outcomes[outcome_index(so)] += 1;
        let ((ro, _), us) = timed(|| solve_relaxed(u_ref, rows, alpha, p, &mut a.u_relaxed));
        self.relaxed.push(us);
        self.relaxed_outcomes[outcome_index(ro)] += 1;
        a.task = if held {
            let ((to, _), us) = timed(|| solve(u_task, rows, alpha, p, &mut a.u_task));
            self.task.push(us);
            self.task_outcomes[outcome_index(to)] += 1;
            to
        } else {
            a.u_task.copy_from_slice(&a.u_solve);
            so
        };
        (a.solve, a.relaxed) = (so, ro);
    }

    /// Counts where this tick's answers `a` differ from the reference's `r`.
    fn compare(&mut self, a: &Answers, r: &Answers) {
        self.outcome_diffs += usize::from(a.solve != r.solve);
        if a.solve.is_usable() && r.solve.is_usable() {
            self.max_du = self.max_du.max(max_diff(&r.u_solve, &a.u_solve));
        }
        self.relaxed_outcome_diffs += usize::from(a.relaxed != r.relaxed);
        if a.relaxed.is_usable() && r.relaxed.is_usable() {
            self.max_du_relaxed = self
                .max_du_relaxed
                .max(max_diff(&r.u_relaxed, &a.u_relaxed));
        }
        if a.task.is_usable() && r.task.is_usable() {
            self.max_du_task = self.max_du_task.max(max_diff(&r.u_task, &a.u_task));
            self.task_compared += 1;
        }
    }

    fn finish(&self, solver: QpSolver) -> BackendResult {
        BackendResult {
            solver,
            solve: Summary::of(&self.solve),
            relaxed: Summary::of(&self.relaxed),
            outcomes: self.outcomes,
            outcome_diffs: self.outcome_diffs,
            max_du: self.max_du,
            relaxed_outcomes: self.relaxed_outcomes,
            relaxed_outcome_diffs: self.relaxed_outcome_diffs,
            max_du_relaxed: self.max_du_relaxed,
            max_du_task: self.max_du_task,
            task_compared: self.task_compared,
            task_outcomes: self.task_outcomes,
            task: Summary::of(&self.task),
        }
    }
}

fn max_diff(a: &[Vec2], b: &[Vec2]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0f64, f64::max)
}

fn outcome_index(o: QpOutcome) -> usize {
    match o {
        QpOutcome::Solved => 0,
        QpOutcome::Recovered => 1,
        QpOutcome::Infeasible => 2,
        QpOutcome::Timeout => 3,
        QpOutcome::NumericalError => 4,
    }
}

/// Runs `ticks` ticks per team size.
pub fn run(
    env: &Env,
    sizes: &[usize],
    q: usize,
    ticks: usize,
    mut on_n: impl FnMut(&QpResult),
) -> Result<Vec<QpResult>> {
    let params = QpParams::default();
    let mut results = vec![];
    for &n in sizes {
        let team = scene::team(env, n, 1000 * n as u64 + 7);
        let (mut gp, _) = scene::filled_gp(env, &team, q, 17 + q as u64)?;
        let packed = packed_of(&mut gp);
        drop(gp);
        let setup = ctrl::setup(env, &team, packed.x.len().max(1));
        let mut model = ctrl::link_model(&setup, &packed);
        let mut planner = StepPlanner::new(n);
        let mut report = StepReport::default();
        // The bench rebuilds each step's QP from its rows and its nominal u_ref (zero when
        // held); the certified trail's walk-back solves another nominal with the safety rows
        // only, so the trail is off here (the QP's cost is the same kind of problem).
        let mut control = setup.spec.control;
        control.retrace = false;
        let s = &env.scenario;
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let mut x = team.x.clone();
        let mut u = vec![Vec2::zeros(); n];
        let mut u_ref = vec![Vec2::zeros(); n];
        let mut measured = vec![false; n * n];
        let mut reads = vec![];
        let mut r: Vec<CbfRow> = vec![];
        let mut t_hard = vec![];
        let mut rows = [0.0f64; 3];
        let mut row_mismatches = 0usize;
        let mut prechecked = 0usize;
        // Clarabel (the reference, `BACKENDS[0]`) first, then the others on the same rows.
        let backend_params: Vec<QpParams> = BACKENDS
            .iter()
            .map(|&solver| QpParams { solver, ..params })
            .collect();
        let mut tallies: Vec<Tally> = BACKENDS.iter().map(|_| Tally::default()).collect();
        let (mut reference, mut other) = (Answers::new(n), Answers::new(n));
        let mut u_task = vec![Vec2::zeros(); n];
        let mut held = 0usize;
        let mut max_u_task = 0.0f64;
        for _ in 0..ticks {
            scene::readings(env, &x, &mut rng, &mut reads);
            for i in 0..n {
                for j in 0..n {
                    measured[i * n + j] =
                        i != j && reads[i * n + j] >= s.data.eps && reads[j * n + i] >= s.data.eps;
                }
                u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, control.alpha);
            }
            planner.step(
                &mut model,
                &x,
                &u_ref,
                &measured,
                &setup.obstacles,
                &control,
                &mut u,
                &mut report,
            );
            r.clear();
            r.extend_from_slice(planner.rows());
            u_task.copy_from_slice(&u_ref);
            max_u_task = u_task.iter().map(|v| v.norm()).fold(max_u_task, f64::max);
            if report.task_held {
                u_ref.fill(Vec2::zeros());
                held += 1;
            }
            let mut counts = [0usize; 3];
            for row in &r {
                counts[match row.kind {
                    RowKind::Collision => 0,
                    RowKind::Obstacle => 1,
                    RowKind::Connectivity => 2,
                }] += 1;
            }
            for (a, c) in rows.iter_mut().zip(counts) {
                *a += c as f64;
            }
            let alpha = control.alpha;
            let held_tick = report.task_held;
            tallies[0].run(
                &backend_params[0],
                &u_ref,
                &u_task,
                held_tick,
                &r,
                alpha,
                &mut reference,
            );
            for (tally, op) in tallies[1..].iter_mut().zip(&backend_params[1..]) {
                tally.run(op, &u_ref, &u_task, held_tick, &r, alpha, &mut other);
                tally.compare(&other, &reference);
            }
            let (so, u2) = (reference.solve, &reference.u_solve);
            // Solved again, the step's rows give the step's outcome and controls.
            let du = u
                .iter()
                .zip(u2)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0f64, f64::max);
            // Clarabel's time limit is wall clock: a tick where either solve timed out may
            // differ without the rows differing.
            let timed_out = so == QpOutcome::Timeout || report.outcome == Some(QpOutcome::Timeout);
            let differs = if Some(so) == report.outcome {
                du > 1e-6
            } else {
                !timed_out
            };
            row_mismatches += usize::from(counts != report.rows || differs);
            prechecked += usize::from(r.iter().any(|row| cannot_hold(row, control.alpha)));
            if so == QpOutcome::Solved {
                t_hard.push(*tallies[0].solve.last().unwrap_or(&0.0));
            }
            if report.outcome.is_some_and(QpOutcome::is_usable) {
                for (xi, ui) in x.iter_mut().zip(&u) {
                    *xi += ui * 0.05;
                }
            }
        }
        let m = ticks.max(1) as f64;
        let backends: Vec<BackendResult> = tallies
            .iter()
            .zip(BACKENDS)
            .map(|(t, &solver)| t.finish(solver))
            .collect();
        let res = QpResult {
            n,
            vars: 2 * n,
            rows: rows.map(|r| r / m),
            solve: backends[0].solve,
            relaxed: backends[0].relaxed,
            hard_feasible: Summary::of(&t_hard),
            outcomes: backends[0].outcomes,
            row_mismatches,
            prechecked,
            held,
            max_u_task,
            backends,
        };
        on_n(&res);
        results.push(res);
    }
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rebuilt_rows_are_the_steps_rows() {
        let env = Env::load().unwrap();
        let r = run(&env, &[6], 100, 5, |_| {}).unwrap();
        assert_eq!(r[0].outcomes.iter().sum::<usize>(), 5);
        assert_eq!(r[0].row_mismatches, 0);
        assert_eq!(r[0].backends.len(), BACKENDS.len());
        for b in &r[0].backends {
            assert_eq!(b.outcomes.iter().sum::<usize>(), 5, "{:?}", b.solver);
            assert_eq!(b.solve.n, 5);
            // The polygon gives up at most alpha (1 - cos(pi / 16)) of speed; the rows can
            // move the optimum further, but not past the speed disc's diameter.
            assert!(b.max_du <= 0.4 + 1e-9, "{:?}: {}", b.solver, b.max_du);
        }
        assert_eq!(r[0].backends[0].outcomes, r[0].outcomes);
    }
}
