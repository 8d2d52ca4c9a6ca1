//! Benchmark 3: the QP alone (clarabel, `dcm_core::qp`) at the controller's settings
//! (`QpParams::default()`: tolerance 1e-7, 50 iterations, 20 ms) versus team size, on the rows
//! of realistic ticks of a moving team driven by the production `StepPlanner` (local-GP
//! ranking, exact tree links on `DenseGpLinkModel`): the step's own rows
//! (`StepPlanner::rows`), solved again alone; counts, outcome and controls are checked
//! against the step's report.

use std::time::Instant;

use anyhow::Result;
use dcm_core::Vec2;
use dcm_core::cbf::{CbfRow, RowKind};
use dcm_core::qp::{QpOutcome, QpParams, cannot_hold, solve, solve_relaxed};
use dcm_core::step::{StepPlanner, StepReport, goal_seeking};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::ctrl::{self, packed_of};
use crate::scene::{self, Env};
use crate::stats::Summary;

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
            if report.task_held {
                u_ref.fill(Vec2::zeros());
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
            outcomes[match so {
                QpOutcome::Solved => 0,
                QpOutcome::Recovered => 1,
                QpOutcome::Infeasible => 2,
                QpOutcome::Timeout => 3,
                QpOutcome::NumericalError => 4,
            }] += 1;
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
            let t = Instant::now();
            let _ = solve_relaxed(&u_ref, &r, control.alpha, &params, &mut u2);
            t_relaxed.push(t.elapsed().as_secs_f64() * 1e6);
            if report.outcome.is_some_and(QpOutcome::is_usable) {
                for (xi, ui) in x.iter_mut().zip(&u) {
                    *xi += ui * 0.05;
                }
            }
        }
        let m = ticks.max(1) as f64;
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
    }
}
