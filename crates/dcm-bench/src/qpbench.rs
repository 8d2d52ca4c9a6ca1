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
        let mut u2 = vec![Vec2::zeros(); n];
        let mut u_ref = vec![Vec2::zeros(); n];
        let mut measured = vec![false; n * n];
        let mut reads = vec![];
        let mut r: Vec<CbfRow> = vec![];
        let (mut t_solve, mut t_relaxed, mut t_hard) = (vec![], vec![], vec![]);
        let mut outcomes = [0usize; 5];
        let mut rows = [0.0f64; 3];
        let mut row_mismatches = 0usize;
        let mut prechecked = 0usize;
        let others: Vec<QpParams> = BACKENDS[1..]
            .iter()
            .map(|&solver| QpParams { solver, ..params })
            .collect();
        let mut u3 = vec![Vec2::zeros(); n];
        let mut u_rc = vec![Vec2::zeros(); n];
        let mut u_tc = vec![Vec2::zeros(); n];
        let mut u_task = vec![Vec2::zeros(); n];
        let mut held = 0usize;
        let mut rel_outcomes = [0usize; 5];
        let mut o_solve = vec![vec![]; others.len()];
        let mut o_relaxed = vec![vec![]; others.len()];
        let mut o_outcomes = vec![[0usize; 5]; others.len()];
        let mut o_diffs = vec![0usize; others.len()];
        let mut o_du = vec![0.0f64; others.len()];
        let mut o_rel_outcomes = vec![[0usize; 5]; others.len()];
        let mut o_rel_diffs = vec![0usize; others.len()];
        let mut o_du_rel = vec![0.0f64; others.len()];
        let mut o_du_task = vec![0.0f64; others.len()];
        let mut o_task_compared = vec![0usize; others.len()];
        let mut o_task_outcomes = vec![[0usize; 5]; others.len()];
        let mut task_outcomes = [0usize; 5];
        let mut t_task = vec![];
        let mut o_task = vec![vec![]; others.len()];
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
            let t = Instant::now();
            let (so, _) = solve(&u_ref, &r, control.alpha, &params, &mut u2);
            t_solve.push(t.elapsed().as_secs_f64() * 1e6);
            outcomes[outcome_index(so)] += 1;
            let t = Instant::now();
            let (ro, _) = solve_relaxed(&u_ref, &r, control.alpha, &params, &mut u_rc);
            t_relaxed.push(t.elapsed().as_secs_f64() * 1e6);
            rel_outcomes[outcome_index(ro)] += 1;
            // The task's nominal on a held tick (the rows against the goal-seeking u_ref).
            let to = if report.task_held {
                let t = Instant::now();
                let to = solve(&u_task, &r, control.alpha, &params, &mut u_tc).0;
                t_task.push(t.elapsed().as_secs_f64() * 1e6);
                task_outcomes[outcome_index(to)] += 1;
                to
            } else {
                u_tc.copy_from_slice(&u2);
                so
            };
            // The other backends on the same rows.
            for (b, op) in others.iter().enumerate() {
                let t = Instant::now();
                let (oo, _) = solve(&u_ref, &r, control.alpha, op, &mut u3);
                o_solve[b].push(t.elapsed().as_secs_f64() * 1e6);
                o_outcomes[b][outcome_index(oo)] += 1;
                o_diffs[b] += usize::from(oo != so);
                if oo.is_usable() && so.is_usable() {
                    o_du[b] = o_du[b].max(max_diff(&u2, &u3));
                }
                if !report.task_held && oo.is_usable() && so.is_usable() {
                    o_du_task[b] = o_du_task[b].max(max_diff(&u2, &u3));
                    o_task_compared[b] += 1;
                }
                let t = Instant::now();
                let (oro, _) = solve_relaxed(&u_ref, &r, control.alpha, op, &mut u3);
                o_relaxed[b].push(t.elapsed().as_secs_f64() * 1e6);
                o_rel_outcomes[b][outcome_index(oro)] += 1;
                o_rel_diffs[b] += usize::from(oro != ro);
                if oro.is_usable() && ro.is_usable() {
                    o_du_rel[b] = o_du_rel[b].max(max_diff(&u_rc, &u3));
                }
                if report.task_held {
                    let t = Instant::now();
                    let (oto, _) = solve(&u_task, &r, control.alpha, op, &mut u3);
                    o_task[b].push(t.elapsed().as_secs_f64() * 1e6);
                    o_task_outcomes[b][outcome_index(oto)] += 1;
                    if oto.is_usable() && to.is_usable() {
                        o_du_task[b] = o_du_task[b].max(max_diff(&u_tc, &u3));
                        o_task_compared[b] += 1;
                    }
                }
            }
            // Solved again, the step's rows give the step's outcome and controls.
            let du = u
                .iter()
                .zip(&u2)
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
                t_hard.push(*t_solve.last().unwrap_or(&0.0));
            }
            if report.outcome.is_some_and(QpOutcome::is_usable) {
                for (xi, ui) in x.iter_mut().zip(&u) {
                    *xi += ui * 0.05;
                }
            }
        }
        let m = ticks.max(1) as f64;
        let mut backends = vec![BackendResult {
            solver: BACKENDS[0],
            solve: Summary::of(&t_solve),
            relaxed: Summary::of(&t_relaxed),
            outcomes,
            outcome_diffs: 0,
            max_du: 0.0,
            relaxed_outcomes: rel_outcomes,
            relaxed_outcome_diffs: 0,
            max_du_relaxed: 0.0,
            max_du_task: 0.0,
            task_compared: 0,
            task_outcomes,
            task: Summary::of(&t_task),
        }];
        for (b, op) in others.iter().enumerate() {
            backends.push(BackendResult {
                solver: op.solver,
                solve: Summary::of(&o_solve[b]),
                relaxed: Summary::of(&o_relaxed[b]),
                outcomes: o_outcomes[b],
                outcome_diffs: o_diffs[b],
                max_du: o_du[b],
                relaxed_outcomes: o_rel_outcomes[b],
                relaxed_outcome_diffs: o_rel_diffs[b],
                max_du_relaxed: o_du_rel[b],
                max_du_task: o_du_task[b],
                task_compared: o_task_compared[b],
                task_outcomes: o_task_outcomes[b],
                task: Summary::of(&o_task[b]),
            });
        }
        let res = QpResult {
            n,
            vars: 2 * n,
            rows: rows.map(|r| r / m),
            solve: Summary::of(&t_solve),
            relaxed: Summary::of(&t_relaxed),
            hard_feasible: Summary::of(&t_hard),
            outcomes,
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
