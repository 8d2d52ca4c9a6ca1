//! Benchmark 3: the QP alone (clarabel, `dcm_core::qp`) at the controller's settings
//! (`QpParams::default()`: tolerance 1e-7, 50 iterations, 20 ms) versus team size, on the rows
//! of realistic ticks: collision, obstacle and connectivity rows (exact h of the tree links)
//! taken from a moving team (the rows come from the prototype planner, whose rows are those of
//! `StepPlanner`).

use std::time::Instant;

use anyhow::Result;
use dcm_core::Vec2;
use dcm_core::cbf::RowKind;
use dcm_core::qp::{QpOutcome, QpParams, solve, solve_relaxed};
use dcm_core::step::goal_seeking;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::ctrl::Packed;
use crate::proposal::{DenseGp, ProposalParams, ProposalPlanner};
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
        let packed = Packed::of(&mut gp);
        drop(gp);
        let mut dense = DenseGp::new(packed.x.len().max(1), 2 * n);
        dense.load(&packed.view());
        let mut planner = ProposalPlanner::new(n, ProposalParams::default());
        let s = &env.scenario;
        let mut control = s.control;
        control.r_obs = s.obstacle_radius();
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let mut x = team.x.clone();
        let mut u = vec![Vec2::zeros(); n];
        let mut u2 = vec![Vec2::zeros(); n];
        let mut u_ref = vec![Vec2::zeros(); n];
        let mut measured = vec![false; n * n];
        let mut reads = vec![];
        let (mut t_solve, mut t_relaxed, mut t_hard) = (vec![], vec![], vec![]);
        let mut outcomes = [0usize; 5];
        let mut rows = [0.0f64; 3];
        for _ in 0..ticks {
            scene::readings(env, &x, &mut rng, &mut reads);
            for i in 0..n {
                for j in 0..n {
                    measured[i * n + j] =
                        i != j && reads[i * n + j] >= s.data.eps && reads[j * n + i] >= s.data.eps;
                }
                u_ref[i] = goal_seeking(x[i], team.goals[i], s.task.gain, control.alpha);
            }
            let (o, _, _, _) = planner.step(
                &mut dense,
                &s.barrier,
                &x,
                &u_ref,
                &measured,
                &env.obstacles,
                &control,
                &mut u,
            );
            let r = &planner.last_rows;
            for row in r {
                rows[match row.kind {
                    RowKind::Collision => 0,
                    RowKind::Obstacle => 1,
                    RowKind::Connectivity => 2,
                }] += 1.0;
            }
            let t = Instant::now();
            let (so, _) = solve(&u_ref, r, control.alpha, &params, &mut u2);
            t_solve.push(t.elapsed().as_secs_f64() * 1e6);
            outcomes[match so {
                QpOutcome::Solved => 0,
                QpOutcome::Recovered => 1,
                QpOutcome::Infeasible => 2,
                QpOutcome::Timeout => 3,
                QpOutcome::NumericalError => 4,
            }] += 1;
            if so == QpOutcome::Solved {
                t_hard.push(*t_solve.last().unwrap_or(&0.0));
            }
            let t = Instant::now();
            let _ = solve_relaxed(&u_ref, r, control.alpha, &params, &mut u2);
            t_relaxed.push(t.elapsed().as_secs_f64() * 1e6);
            if o.is_usable() {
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
        };
        on_n(&res);
        results.push(res);
    }
    Ok(results)
}
