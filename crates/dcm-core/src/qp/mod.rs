//! The per-step QP (eq. obj_final):
//!
//! min_u sum_i ||u_i - u_ref_i||^2  s.t. every CBF row `a_i.u_i + a_j.u_j >= rhs` and the
//! speed bound ||u_i|| <= alpha,
//!
//! behind one interface with interchangeable backends, chosen by [`QpParams::solver`]
//! (config key `control.qp.solver`):
//!
//! - [`QpSolver::Clarabel`] (the default, [`clarabel`]): clarabel's interior
//!   point method; the speed bound is exact (one second-order cone per robot).
//! - [`QpSolver::Quadprog`] ([`quadprog`]): quadprog's dense
//!   Goldfarb-Idnani dual active set method. It takes linear rows only, so the disc becomes
//!   the regular K-gon inscribed in it ([`QpParams::polygon_sides`], [`polygon`]): every
//!   solution satisfies the disc bound (safety first), at the price of a speed up to
//!   alpha (1 - cos(pi / K)) in the worst direction (the polygon's inradius is
//!   alpha cos(pi / K)). A row that the disc can hold but the polygon cannot (within that
//!   margin of [`cannot_hold`]) makes the hard QP infeasible for this backend only.
//!
//! **Recovery** (both backends): when the connectivity rows cannot all hold (an edge already
//! has h < 0 and the speed bound cannot restore it in one step, or rows conflict),
//! [`solve_relaxed`] gives every connectivity row k its own slack t_k >= 0 (`a.u + t_k >= c`)
//! and minimises `sum ||u_i - u_ref_i||^2 + rho sum (t_k^2 + t_k)`, keeping collision and
//! obstacle rows hard. A link that can still hold keeps t_k = 0; a link that cannot is
//! restored as fast as the bound allows; the team moves instead of freezing (stopping leaves
//! the state, the data and the infeasible QP unchanged). The reported slack is max_k t_k.
//!
//! Every backend's answer goes through the same check ([`accept`]): finite, within the
//! speed disc (tiny overshoots clipped), every row satisfied up to
//! [`QpParams::accept_violation`] (plus its slack when relaxed); otherwise the outcome is
//! [`QpOutcome::NumericalError`] and u = 0.

pub mod clarabel;
#[cfg(feature = "qp-quadprog")]
pub mod quadprog;
#[cfg(test)]
mod tests;

use crate::Vec2;
use crate::cbf::{CbfRow, RowKind};

pub use dcm_params::{QpParams, QpSolver};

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
/// recovery slack (0 unless recovered). The backend is `p.solver`.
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
    let (out, _) = solve_once(&Problem::new(u_ref, rows, alpha, false), p, u);
    match out {
        QpOutcome::Infeasible => solve_relaxed(u_ref, rows, alpha, p, u),
        o => (o, 0.0),
    }
}

/// True when `a_i.u_i + a_j.u_j >= rhs` has no solution with ||u_i||, ||u_j|| <= alpha: the
/// largest left-hand side under the speed bound is alpha (|a_i| + |a_j|). (Under the
/// inscribed polygon the reach is smaller, at least alpha cos(pi / K) (|a_i| + |a_j|); the
/// polygon backend finds the rows in between infeasible itself.)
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
    match solve_once(&Problem::new(u_ref, rows, alpha, true), p, u) {
        (QpOutcome::Solved, t) => (QpOutcome::Recovered, t),
        (o, _) => (o, 0.0),
    }
}

/// One QP as every backend sees it: the variables are z = [u_0.x, u_0.y, ..., u_{n-1}.y,
/// t_0, ..., t_{m-1}] with one slack t_k per connectivity row when `relaxed` (in row
/// order), none otherwise; the objective is sum ||u_i - u_ref_i||^2 + rho sum (t_k^2 + t_k),
/// i.e. 1/2 z'Pz + q'z with P = diag(2, ..., 2, 2 rho, ...), q = [-2 u_ref, rho, ...].
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Nominal controls, one per robot.
    pub u_ref: &'a [Vec2],
    /// The CBF rows (`a_i.u_i + a_j.u_j >= rhs`).
    pub rows: &'a [CbfRow],
    /// Speed bound of every robot.
    pub alpha: f64,
    /// With one slack per connectivity row (the relaxed QP).
    pub relaxed: bool,
}

impl<'a> Problem<'a> {
    /// The problem over these rows.
    pub fn new(u_ref: &'a [Vec2], rows: &'a [CbfRow], alpha: f64, relaxed: bool) -> Self {
        Self {
            u_ref,
            rows,
            alpha,
            relaxed,
        }
    }

    /// Robots.
    pub fn n(&self) -> usize {
        self.u_ref.len()
    }

    /// Control variables (2 n).
    pub fn nu(&self) -> usize {
        2 * self.n()
    }

    /// Slack variables (connectivity rows when relaxed, else 0).
    pub fn n_slack(&self) -> usize {
        if self.relaxed {
            self.rows
                .iter()
                .filter(|r| r.kind == RowKind::Connectivity)
                .count()
        } else {
            0
        }
    }

    /// All variables.
    pub fn nz(&self) -> usize {
        self.nu() + self.n_slack()
    }
}

/// The facets of the regular `k`-gon inscribed in the disc of radius `alpha` (vertices at
/// angles 2 pi m / k, so the axis directions are vertices when 4 divides k): `k` pairs
/// (n, c) with unit normal n and offset c = alpha cos(pi / k); the polygon is
/// {u : n.u <= c for every facet}. Every point of it satisfies ||u|| <= alpha, and it holds
/// the disc of radius alpha cos(pi / k).
pub fn polygon(alpha: f64, k: usize) -> impl Iterator<Item = (Vec2, f64)> {
    let k = k.max(3);
    let half = std::f64::consts::PI / k as f64;
    let c = alpha * half.cos();
    (0..k).map(move |m| {
        let th = (2 * m + 1) as f64 * half;
        (Vec2::new(th.cos(), th.sin()), c)
    })
}

/// True when this build has the backend `s`: quadprog only with the `qp-quadprog` feature
/// (GPL-2.0, off by default). Scenario validation rejects a backend this build lacks.
pub const fn solver_available(s: QpSolver) -> bool {
    match s {
        QpSolver::Clarabel => true,
        QpSolver::Quadprog => cfg!(feature = "qp-quadprog"),
    }
}

/// Runs one solve of `prob` with the backend `p.solver` (a backend this build lacks gives
/// [`QpOutcome::NumericalError`] and u = 0; validation keeps it out of a running stack).
fn solve_once(prob: &Problem<'_>, p: &QpParams, u: &mut [Vec2]) -> (QpOutcome, f64) {
    match p.solver {
        QpSolver::Clarabel => clarabel::solve_once(prob, p, u),
        #[cfg(feature = "qp-quadprog")]
        QpSolver::Quadprog => quadprog::solve_once(prob, p, u),
        #[cfg(not(feature = "qp-quadprog"))]
        QpSolver::Quadprog => {
            u.fill(Vec2::zeros());
            (QpOutcome::NumericalError, 0.0)
        }
    }
}

/// The outcome of one backend's answer, with our own check of every row and of the speed
/// bound (tiny speed overshoots are clipped): `status` is the backend's verdict mapped to
/// a [`QpOutcome`] and `x` its primal solution (z of [`Problem`]). Writes u (zero unless
/// solved); returns the largest slack with the outcome.
pub fn accept(
    status: QpOutcome,
    x: &[f64],
    prob: &Problem<'_>,
    p: &QpParams,
    u: &mut [Vec2],
) -> (QpOutcome, f64) {
    let (rows, alpha, relaxed) = (prob.rows, prob.alpha, prob.relaxed);
    let (nu, nz) = (prob.nu(), prob.nz());
    for v in u.iter_mut() {
        *v = Vec2::zeros();
    }
    // (A backend that reports Solved with a non-finite x gets (Solved, u = 0) here, as before
    // the backends were split; the quadprog backend reports that case as a numerical error
    // itself.)
    if status != QpOutcome::Solved || x.iter().any(|v| !v.is_finite()) {
        return (status, 0.0);
    }
    if x.len() < nz {
        return (QpOutcome::NumericalError, 0.0);
    }
    for (i, ui) in u.iter_mut().enumerate() {
        *ui = Vec2::new(x[2 * i], x[2 * i + 1]);
    }
    let slacks: &[f64] = &x[nu..nz];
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
