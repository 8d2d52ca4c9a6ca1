//! The per-step QP (eq. obj_final) with clarabel:
//!
//! min_u sum_i ||u_i - u_ref_i||^2  s.t. every CBF row (a nonnegative cone) and
//! ||u_i|| <= alpha (one second-order cone per robot).
//!
//! In clarabel's form `min 1/2 z'Pz + q'z, Az + s = b, s in K`: P = 2I, q = -2 u_ref, a row
//! `a.u >= c` becomes `-a.u + s = -c`, and ||u_i|| <= alpha is the 3-row block
//! `[0; -I2] u_i + s = [alpha; 0; 0]`.
//!
//! **Recovery**: when the connectivity rows cannot all hold (an edge already has h < 0 and
//! the speed bound cannot restore it in one step, or rows conflict), [`solve_relaxed`] gives
//! every connectivity row k its own slack t_k >= 0 (`a.u + t_k >= c`) and minimises
//! `sum ||u_i - u_ref_i||^2 + rho sum (t_k^2 + t_k)`, keeping collision and obstacle rows
//! hard. A link that can still hold keeps t_k = 0; a link that cannot is restored as fast as
//! the bound allows; the team moves instead of freezing (stopping leaves the state, the data
//! and the infeasible QP unchanged). The reported slack is max_k t_k.

use crate::Vec2;
use crate::cbf::{CbfRow, RowKind};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

pub use dcm_params::QpParams;

/// The named outcome of one QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpOutcome {
    /// Solved with every row hard.
    Solved,
    /// The hard QP was infeasible; the relaxed QP moved the team back toward its links.
    Recovered,
    /// The solver certified infeasibility even with relaxed links (a safety row cannot hold).
    Infeasible,
    /// Iteration or time limit reached.
    Timeout,
    /// Numerical trouble or a solution that violates a row.
    NumericalError,
}

impl QpOutcome {
    /// True when the controls may be sent (otherwise the safe fallback u = 0 is used).
    pub fn is_usable(self) -> bool {
        matches!(self, QpOutcome::Solved | QpOutcome::Recovered)
    }

    /// A short stable name for logs and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            QpOutcome::Solved => "solved",
            QpOutcome::Recovered => "recovered",
            QpOutcome::Infeasible => "infeasible",
            QpOutcome::Timeout => "timeout",
            QpOutcome::NumericalError => "numerical_error",
        }
    }
}

/// Solves the hard QP; on certified infeasibility solves the relaxed QP. Writes the
/// controls to `u` (set to zero unless the outcome is usable). Returns the outcome and the
/// recovery slack (0 unless recovered).
pub fn solve(
    u_ref: &[Vec2],
    rows: &[CbfRow],
    alpha: f64,
    p: &QpParams,
    u: &mut [Vec2],
) -> (QpOutcome, f64) {
    if rows.iter().any(|r| cannot_hold(r, alpha)) {
        // The hard QP is certainly infeasible: one solve instead of two.
        return solve_relaxed(u_ref, rows, alpha, p, u);
    }
    let (out, _) = solve_once(u_ref, rows, alpha, p, false, u);
    match out {
        QpOutcome::Infeasible => solve_relaxed(u_ref, rows, alpha, p, u),
        o => (o, 0.0),
    }
}

/// True when `a_i.u_i + a_j.u_j >= rhs` has no solution with ||u_i||, ||u_j|| <= alpha: the
/// largest left-hand side under the speed bound is alpha (|a_i| + |a_j|).
pub fn cannot_hold(r: &CbfRow, alpha: f64) -> bool {
    let reach = alpha * (r.a_i.norm() + if r.j.is_some() { r.a_j.norm() } else { 0.0 });
    reach < r.rhs - 1e-9 * (1.0 + r.rhs.abs())
}

/// The relaxed QP of the module docs.
pub fn solve_relaxed(
    u_ref: &[Vec2],
    rows: &[CbfRow],
    alpha: f64,
    p: &QpParams,
    u: &mut [Vec2],
) -> (QpOutcome, f64) {
    match solve_once(u_ref, rows, alpha, p, true, u) {
        (QpOutcome::Solved, t) => (QpOutcome::Recovered, t),
        (o, _) => (o, 0.0),
    }
}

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

fn solve_once(
    u_ref: &[Vec2],
    rows: &[CbfRow],
    alpha: f64,
    p: &QpParams,
    relaxed: bool,
    u: &mut [Vec2],
) -> (QpOutcome, f64) {
    let n = u_ref.len();
    for v in u.iter_mut() {
        *v = Vec2::zeros();
    }
    if n == 0 {
        return (QpOutcome::Solved, 0.0);
    }
    let nu = 2 * n;
    let n_slack = if relaxed {
        rows.iter()
            .filter(|r| r.kind == RowKind::Connectivity)
            .count()
    } else {
        0
    };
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
        out = accept(&solver.solution, rows, alpha, p, relaxed, nu, nz, u);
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

/// The outcome of one clarabel solution, with our own check of every row and of the speed
/// bound (tiny speed overshoots are clipped). Writes u (zero unless solved).
#[allow(clippy::too_many_arguments)]
fn accept(
    sol: &clarabel::solver::DefaultSolution<f64>,
    rows: &[CbfRow],
    alpha: f64,
    p: &QpParams,
    relaxed: bool,
    nu: usize,
    nz: usize,
    u: &mut [Vec2],
) -> (QpOutcome, f64) {
    for v in u.iter_mut() {
        *v = Vec2::zeros();
    }
    let outcome = match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => QpOutcome::Solved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpOutcome::Infeasible
        }
        SolverStatus::MaxIterations | SolverStatus::MaxTime => QpOutcome::Timeout,
        _ => QpOutcome::NumericalError,
    };
    if outcome != QpOutcome::Solved || sol.x.iter().any(|v| !v.is_finite()) {
        return (outcome, 0.0);
    }
    for (i, ui) in u.iter_mut().enumerate() {
        *ui = Vec2::new(sol.x[2 * i], sol.x[2 * i + 1]);
    }
    let slacks: &[f64] = &sol.x[nu..nz];
    let t = slacks.iter().fold(0.0f64, |a, v| a.max(*v));
    // Check every row and the speed bound ourselves; clip tiny speed overshoots.
    let too_fast = |ui: &Vec2| ui.norm() > alpha * (1.0 + 1e-4) + p.accept_violation;
    if u.iter().any(too_fast) {
        u.fill(Vec2::zeros());
        return (QpOutcome::NumericalError, 0.0);
    }
    for ui in u.iter_mut() {
        let s = ui.norm();
        if s > alpha {
            *ui *= alpha / s;
        }
    }
    let mut k = 0;
    for r in rows {
        let allow = if relaxed && r.kind == RowKind::Connectivity {
            k += 1;
            slacks[k - 1].max(0.0)
        } else {
            0.0
        };
        let scale = 1.0 + r.a_i.norm() + r.a_j.norm() + r.rhs.abs();
        if r.slack(u) + allow < -p.accept_violation * scale {
            u.fill(Vec2::zeros());
            return (QpOutcome::NumericalError, 0.0);
        }
    }
    (QpOutcome::Solved, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cbf::{collision_row, obstacle_row};
    use proptest::prelude::*;

    #[test]
    fn equals_u_ref_when_nothing_binds() {
        let u_ref = [Vec2::new(0.1, 0.0), Vec2::new(-0.05, 0.1)];
        let rows = [collision_row(
            0,
            1,
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            0.28,
            1.0,
        )];
        let mut u = [Vec2::zeros(); 2];
        let (o, _) = solve(&u_ref, &rows, 0.2, &QpParams::default(), &mut u);
        assert_eq!(o, QpOutcome::Solved);
        for (a, b) in u.iter().zip(&u_ref) {
            assert!((a - b).norm() < 1e-5);
        }
    }

    #[test]
    fn speed_bound_projects_u_ref() {
        let u_ref = [Vec2::new(3.0, 4.0)];
        let mut u = [Vec2::zeros()];
        let (o, _) = solve(&u_ref, &[], 0.2, &QpParams::default(), &mut u);
        assert_eq!(o, QpOutcome::Solved);
        assert!((u[0] - Vec2::new(0.12, 0.16)).norm() < 1e-5);
    }

    #[test]
    fn cannot_hold_agrees_with_brute_force_over_the_speed_bound() {
        // The best controls for a row are u_i = alpha a_i/|a_i|, u_j = alpha a_j/|a_j|;
        // brute force over a grid of the two discs' boundaries.
        let alpha = 0.2;
        let mut seen = [0usize; 2];
        for k in 0..400 {
            let t = f64::from(k);
            let row = CbfRow {
                kind: RowKind::Connectivity,
                i: 0,
                a_i: Vec2::new((0.37 * t).sin(), (0.11 * t).cos()) * (1.0 + (t * 0.05).sin()),
                j: Some(1),
                a_j: Vec2::new((0.23 * t).cos(), (0.71 * t).sin()),
                rhs: 0.6 * (0.013 * t).sin() - 0.1,
            };
            let mut best = f64::NEG_INFINITY;
            for a in 0..90 {
                for b in 0..90 {
                    let ua = f64::from(a) * std::f64::consts::TAU / 90.0;
                    let ub = f64::from(b) * std::f64::consts::TAU / 90.0;
                    let u = [
                        alpha * Vec2::new(ua.cos(), ua.sin()),
                        alpha * Vec2::new(ub.cos(), ub.sin()),
                    ];
                    best = best.max(row.slack(&u));
                }
            }
            let reach = alpha * (row.a_i.norm() + row.a_j.norm());
            if (reach - row.rhs).abs() < 1e-2 {
                continue; // the grid cannot resolve the boundary
            }
            seen[usize::from(cannot_hold(&row, alpha))] += 1;
            assert_eq!(cannot_hold(&row, alpha), best < 0.0, "row {k}: best {best}");
        }
        assert!(seen[0] > 20 && seen[1] > 20, "{seen:?}");
    }

    #[test]
    fn infeasible_links_recover_and_safety_stays_hard() {
        // One link row demanding more than the speed bound allows: hard QP infeasible.
        let link = CbfRow {
            kind: RowKind::Connectivity,
            i: 0,
            a_i: Vec2::new(1.0, 0.0),
            j: None,
            a_j: Vec2::zeros(),
            rhs: 1.0,
        };
        let mut u = [Vec2::zeros()];
        let (o, t) = solve(&[Vec2::zeros()], &[link], 0.2, &QpParams::default(), &mut u);
        assert_eq!(o, QpOutcome::Recovered);
        assert!((u[0] - Vec2::new(0.2, 0.0)).norm() < 1e-4, "{:?}", u[0]);
        assert!((t - 0.8).abs() < 1e-3);
        // An obstacle row that cannot hold is never relaxed.
        let obs = obstacle_row(0, Vec2::zeros(), Vec2::new(0.1, 0.0), 0.5, 10.0);
        let (o, _) = solve(&[Vec2::zeros()], &[obs], 0.01, &QpParams::default(), &mut u);
        assert_eq!(o, QpOutcome::Infeasible);
        assert_eq!(u[0], Vec2::zeros());
    }

    proptest! {
        #[test]
        fn solutions_satisfy_every_row(pts in proptest::collection::vec((-2.0f64..2.0, -2.0f64..2.0, -0.3f64..0.3, -0.3f64..0.3), 2..7)) {
            let x: Vec<Vec2> = pts.iter().map(|p| Vec2::new(p.0, p.1)).collect();
            let u_ref: Vec<Vec2> = pts.iter().map(|p| Vec2::new(p.2, p.3)).collect();
            let mut rows = vec![];
            for i in 0..x.len() {
                for j in 0..i {
                    if (x[i] - x[j]).norm() > 0.3 {
                        rows.push(collision_row(i, j, x[i], x[j], 0.28, 1.0));
                    }
                }
            }
            let mut u = vec![Vec2::zeros(); x.len()];
            let (o, _) = solve(&u_ref, &rows, 0.2, &QpParams::default(), &mut u);
            prop_assert!(o.is_usable(), "{:?}", o);
            for r in &rows {
                prop_assert!(r.slack(&u) >= -1e-4, "row violated by {}", r.slack(&u));
            }
            for ui in &u {
                prop_assert!(ui.norm() <= 0.2 + 1e-9);
            }
        }
    }
}
