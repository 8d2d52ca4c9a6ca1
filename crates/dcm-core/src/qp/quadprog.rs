//! The quadprog backend: quadprog's dense Goldfarb-Idnani dual active set method (pure
//! Rust; `quadprog::solve_qp`, minimise 1/2 z'Qz + c'z subject to A z <= b).
//!
//! It takes linear rows only, so the speed bound ||u_i|| <= alpha becomes the K facets of
//! the regular polygon inscribed in the disc ([`polygon`], K = [`QpParams::polygon_sides`]):
//! n.u_i <= alpha cos(pi / K). Every solution satisfies the disc bound; a speed up to
//! alpha (1 - cos(pi / K)) is given up in the worst direction. The rows and the objective
//! are those of [`Problem`]: a row `a.u (+ t_k) >= rhs` becomes `-a.u (- t_k) <= -rhs`, a
//! slack t_k >= 0 becomes `-t_k <= 0`.
//!
//! Q = diag(2, ..., 2 rho, ...) is diagonal, so its inverse Cholesky factor is passed
//! directly (`factorized = true`; no factorisation in the solve). The method ends either
//! with the exact optimum of the active set (no tolerance: constraints are satisfied to
//! rounding) or with a certificate of infeasibility (a violated row that no step can
//! reduce), which maps to [`QpOutcome::Infeasible`] as clarabel's `PrimalInfeasible` does.
//!
//! Limits: quadprog has no iteration or time limit and cannot be interrupted. `max_iter`
//! and `tol` are clarabel's settings and unused here; a solve that took longer than
//! `time_limit` is reported as [`QpOutcome::Timeout`] (u = 0) after the fact, so the
//! deadline's fallback is the same as clarabel's, but the time spent is not bounded by it.
//! The dense matrices cost O((rows + K n) 2n) memory and time per active-set change.

use super::{Problem, QpOutcome, QpParams, accept, polygon};
use crate::Vec2;
use crate::cbf::RowKind;

/// One solve of `prob` (hard or relaxed) with quadprog, checked by [`accept`]. Writes u
/// (zero unless solved).
pub fn solve_once(prob: &Problem<'_>, p: &QpParams, u: &mut [Vec2]) -> (QpOutcome, f64) {
    for v in u.iter_mut() {
        *v = Vec2::zeros();
    }
    let n = prob.n();
    if n == 0 {
        return (QpOutcome::Solved, 0.0);
    }
    let (nu, nz) = (prob.nu(), prob.nz());
    let k = p.polygon_sides.max(3);
    let m = prob.rows.len() + prob.n_slack() + k * n;

    // L^-1 with L L' = Q = diag(2, ..., 2 rho, ...), row-major.
    let mut linv = vec![0.0; nz * nz];
    for c in 0..nz {
        let q = if c < nu { 2.0 } else { 2.0 * p.slack_penalty };
        linv[c * nz + c] = 1.0 / q.sqrt();
    }
    let mut c = vec![p.slack_penalty; nz];
    for (i, r) in prob.u_ref.iter().enumerate() {
        c[2 * i] = -2.0 * r.x;
        c[2 * i + 1] = -2.0 * r.y;
    }

    // A z <= b, row-major: the CBF rows, the slacks' signs, the polygons.
    let mut a = vec![0.0; m * nz];
    let mut b = Vec::with_capacity(m);
    let mut next_slack = nu;
    for (row, r) in a.chunks_exact_mut(nz).zip(prob.rows) {
        row[2 * r.i] -= r.a_i.x;
        row[2 * r.i + 1] -= r.a_i.y;
        if let Some(j) = r.j {
            row[2 * j] -= r.a_j.x;
            row[2 * j + 1] -= r.a_j.y;
        }
        if prob.relaxed && r.kind == RowKind::Connectivity {
            row[next_slack] = -1.0;
            next_slack += 1;
        }
        b.push(-r.rhs);
    }
    let mut at = prob.rows.len();
    for s in nu..nz {
        a[at * nz + s] = -1.0;
        b.push(0.0);
        at += 1;
    }
    for i in 0..n {
        for (nrm, off) in polygon(prob.alpha, k) {
            a[at * nz + 2 * i] = nrm.x;
            a[at * nz + 2 * i + 1] = nrm.y;
            b.push(off);
            at += 1;
        }
    }

    let start = std::time::Instant::now();
    // A panic inside the solver (an index out of range on a degenerate active set, say)
    // must not take the controller down: it is a numerical error like any other.
    let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        ::quadprog::solve_qp(&mut linv, &c, &a, &b, 0, true)
    }));
    if start.elapsed().as_secs_f64() > p.time_limit {
        return (QpOutcome::Timeout, 0.0);
    }
    match res {
        Ok(Ok(sol)) if sol.sol.iter().all(|v| v.is_finite()) => {
            accept(QpOutcome::Solved, &sol.sol, prob, p, u)
        }
        Ok(Err(::quadprog::Error::Infeasible)) => (QpOutcome::Infeasible, 0.0),
        _ => (QpOutcome::NumericalError, 0.0),
    }
}
