//! The clarabel backend (the default): the interior point method of clarabel with the exact
//! speed bound.
//!
//! In clarabel's form `min 1/2 z'Pz + q'z, Az + s = b, s in K`: P = 2I (2 rho on the
//! slacks), q = -2 u_ref (rho on the slacks), a row `a.u >= c` becomes `-a.u + s = -c` (a
//! nonnegative cone), and ||u_i|| <= alpha is the 3-row block `[0; -I2] u_i + s = [alpha; 0;
//! 0]` (one second-order cone per robot).

use super::{Problem, QpOutcome, QpParams, accept};
use crate::Vec2;
use crate::cbf::RowKind;
use ::clarabel::algebra::CscMatrix;
use ::clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Solver settings. `fast` skips iterative refinement of the KKT solves (the dominant cost of
/// an iteration at these sizes); the result is checked like any other, and a solve that does
/// not end Solved / infeasible / out of time is repeated with refinement (see [`solve_once`]).
fn settings(p: &QpParams, time_limit: f64, fast: bool) -> DefaultSettings<f64> {
    let mut s = DefaultSettingsBuilder::default()
        .max_iter(p.max_iter)
        .time_limit(time_limit)
        .verbose(false)
        .tol_gap_abs(p.tol)
        .tol_gap_rel(p.tol)
        .tol_feas(p.tol)
        .build()
        .unwrap_or_default();
    s.presolve_enable = false;
    s.iterative_refinement_enable = !fast;
    s
}

/// One solve of `prob` (hard or relaxed) with clarabel, limited by `p.max_iter` and
/// `p.time_limit`, checked by [`accept`]. Writes u (zero unless solved).
pub fn solve_once(prob: &Problem<'_>, p: &QpParams, u: &mut [Vec2]) -> (QpOutcome, f64) {
    let (u_ref, rows, alpha, relaxed) = (prob.u_ref, prob.rows, prob.alpha, prob.relaxed);
    let n = u_ref.len();
    for v in u.iter_mut() {
        *v = Vec2::zeros();
    }
    if n == 0 {
        return (QpOutcome::Solved, 0.0);
    }
    let nu = 2 * n;
    let n_slack = prob.n_slack();
    let nz = nu + n_slack;

    // P (upper triangular): 2 on the u diagonal, 2 rho on the slack.
    let mut pi = Vec::with_capacity(nz);
    let mut pv = Vec::with_capacity(nz);
    for c in 0..nu {
        pi.push(c);
        pv.push(2.0);
    }
    for c in nu..nz {
        pi.push(c);
        pv.push(2.0 * p.slack_penalty);
    }
    let pmat = CscMatrix::new_from_triplets(nz, nz, pi.clone(), pi, pv);
    let mut q: Vec<f64> = u_ref
        .iter()
        .flat_map(|r| [-2.0 * r.x, -2.0 * r.y])
        .collect();
    q.resize(nz, p.slack_penalty);

    let (mut ai, mut aj, mut av, mut b) = (vec![], vec![], vec![], vec![]);
    let mut m = 0;
    let mut next_slack = nu;
    for r in rows {
        let mut put = |col: usize, v: f64| {
            if v != 0.0 {
                ai.push(m);
                aj.push(col);
                av.push(v);
            }
        };
        put(2 * r.i, -r.a_i.x);
        put(2 * r.i + 1, -r.a_i.y);
        if let Some(j) = r.j {
            put(2 * j, -r.a_j.x);
            put(2 * j + 1, -r.a_j.y);
        }
        if relaxed && r.kind == RowKind::Connectivity {
            put(next_slack, -1.0);
            next_slack += 1;
        }
        b.push(-r.rhs);
        m += 1;
    }
    for c in nu..nz {
        ai.push(m);
        aj.push(c);
        av.push(-1.0);
        b.push(0.0);
        m += 1;
    }
    let n_lin = m;
    for i in 0..n {
        b.push(alpha);
        ai.push(m + 1);
        aj.push(2 * i);
        av.push(-1.0);
        b.push(0.0);
        ai.push(m + 2);
        aj.push(2 * i + 1);
        av.push(-1.0);
        b.push(0.0);
        m += 3;
    }
    let amat = CscMatrix::new_from_triplets(m, nz, ai, aj, av);
    let mut cones = Vec::with_capacity(n + 1);
    if n_lin > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_lin));
    }
    for _ in 0..n {
        cones.push(SupportedConeT::SecondOrderConeT(3));
    }
    let start = std::time::Instant::now();
    let mut out = (QpOutcome::NumericalError, 0.0);
    for fast in [true, false] {
        let left = p.time_limit - start.elapsed().as_secs_f64();
        if !fast && left <= 0.0 {
            return (QpOutcome::Timeout, 0.0);
        }
        let Ok(mut solver) =
            DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings(p, left, fast))
        else {
            return (QpOutcome::NumericalError, 0.0);
        };
        solver.solve();
        let status = solver.solution.status;
        out = accept(outcome_of(status), &solver.solution.x, prob, p, u);
        let settled = matches!(
            status,
            SolverStatus::PrimalInfeasible
                | SolverStatus::AlmostPrimalInfeasible
                | SolverStatus::MaxTime
        );
        if out.0 == QpOutcome::Solved || settled {
            break;
        }
    }
    out
}

/// Clarabel's status as a [`QpOutcome`] (before [`accept`]'s own check).
fn outcome_of(status: SolverStatus) -> QpOutcome {
    match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => QpOutcome::Solved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpOutcome::Infeasible
        }
        SolverStatus::MaxIterations | SolverStatus::MaxTime => QpOutcome::Timeout,
        _ => QpOutcome::NumericalError,
    }
}
