//! One control step of Algorithm 1 after the data update: link evaluation, edge weights
//! (eq. weight_gaussian), minimum spanning tree (eq. graph_optimal), CBF rows and the QP
//! (eq. obj_final). The same pipeline serves DCM and MCCST: only the [`LinkModel`] and the
//! candidate graph differ.
//!
//! All scratch is owned by [`StepPlanner`] and reused, so a step allocates only inside the QP
//! solver.

use crate::Vec2;
use crate::cbf::{CbfRow, collision_row, connectivity_row, link_margin, obstacle_row};
use crate::graph::{Edge, UnionFind, minimum_spanning_tree};
use crate::link::{LinkEval, LinkModel, LinkQuery};
use crate::qp::{QpOutcome, QpParams, solve};
use serde::Deserialize;
use std::time::Instant;

/// Added to the weight of an edge the model does not certify (h < 0 in a direction).
pub const UNCERTIFIED_PENALTY: f64 = 1e9;

/// Control parameters of the method (the paper leaves gamma and alpha open).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlParams {
    /// CBF class-K gain gamma (kappa(h) = gamma h).
    pub gamma: f64,
    /// Speed bound alpha (m/s) of every robot.
    pub alpha: f64,
    /// Robot-robot safety distance R_s (m).
    pub r_s: f64,
    /// Robot-obstacle safety distance R_obs (m).
    pub r_obs: f64,
    /// QP solver settings.
    pub qp: QpParams,
    /// Closing distance of the geometric fallback (m; 0 disables it): a tree link that the
    /// model does not certify (h < 0 in a direction) also gets the disc row
    /// d/dt (r^2 - ||x_i - x_j||^2) + gamma (r^2 - ||x_i - x_j||^2) >= 0, so the pair closes
    /// in to r while the model cannot vouch for it. Received signal grows as robots close in
    /// on average everywhere in the survey, while the GP's gradient in a sparsely measured
    /// region can be weak or point the wrong way.
    pub fallback_range: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            gamma: 1.0,
            alpha: 0.2,
            r_s: 0.28,
            r_obs: 0.28,
            qp: QpParams::default(),
            fallback_range: 0.4,
        }
    }
}

/// Wall-clock time of each stage of one step (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Link model evaluation (h and gradients of every candidate edge).
    pub links: f64,
    /// Weights and the spanning tree.
    pub tree: f64,
    /// Building the rows and solving the QP.
    pub qp: f64,
}

/// What one step produced.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    /// The edges of the maintained spanning tree (or forest).
    pub tree: Vec<Edge>,
    /// True when the candidate graph was connected (the tree spans the team).
    pub spanning: bool,
    /// QP outcome; `None` before the first step.
    pub outcome: Option<QpOutcome>,
    /// Recovery slack (0 unless recovered).
    pub slack: f64,
    /// Number of rows of each kind: collision, obstacle, connectivity.
    pub rows: [usize; 3],
    /// Smallest h over the directed tree links (the model's own view of the margin).
    pub min_tree_h: f64,
    /// (h_ab, h_ba) of every tree edge, in the order of `tree`.
    pub tree_h: Vec<(f64, f64)>,
    /// Stage timings.
    pub times: StageTimes,
}

/// Reusable planner state for one team size.
pub struct StepPlanner {
    n: usize,
    queries: Vec<LinkQuery>,
    evals: Vec<LinkEval>,
    pairs: Vec<(usize, usize)>,
    edges: Vec<Edge>,
    uf: UnionFind,
    rows: Vec<CbfRow>,
    /// Tree edges of the previous step, as adjacency (kept as candidates, see `step`).
    prev_tree: Vec<bool>,
    /// `pair_index[i * n + j]`: index into `pairs` of the candidate pair (i, j), i < j.
    pair_index: Vec<usize>,
}

impl StepPlanner {
    /// A planner for `n` robots.
    pub fn new(n: usize) -> Self {
        let m = n * n.saturating_sub(1) / 2;
        Self {
            n,
            queries: Vec::with_capacity(2 * m),
            evals: Vec::with_capacity(2 * m),
            pairs: Vec::with_capacity(m),
            edges: Vec::with_capacity(m),
            uf: UnionFind::default(),
            rows: Vec::with_capacity(4 * m + 64 * n),
            prev_tree: vec![false; n * n],
            pair_index: vec![0; n * n],
        }
    }

    /// Team size.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an empty team.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Runs one step. `measured[i * n + j]` (symmetric) says whether the pair is an edge of
    /// the strong-connectivity graph as measured now (both readings >= eps). The candidate
    /// graph G of the tree is the union of
    /// - the measured edges,
    /// - the pairs the model certifies (h >= 0 in both directions), and
    /// - the previous step's tree edges (the maintained tree stays a candidate until a
    ///   cheaper spanning tree replaces it, so one noisy reading cannot drop a link; if its h
    ///   has become negative the QP's rows, or recovery, restore it).
    ///
    /// Certified edges come first: an uncertified edge's weight is raised by
    /// [`UNCERTIFIED_PENALTY`], so the tree uses an uncertified edge only when no spanning
    /// tree of certified edges exists (the paper's weight rule orders edges within each class;
    /// across classes it would let a large predicted hdot buy an edge whose h < 0).
    ///
    /// Once the tree spans the team it keeps spanning. `obstacles` are sphere centres.
    /// Writes the controls to `u` (zero unless the outcome is usable).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        model: &mut dyn LinkModel,
        x: &[Vec2],
        u_ref: &[Vec2],
        measured: &[bool],
        obstacles: &[Vec2],
        p: &ControlParams,
        u: &mut [Vec2],
        report: &mut StepReport,
    ) {
        let n = self.n;
        let t0 = Instant::now();
        self.pairs.clear();
        self.queries.clear();
        for i in 0..n {
            for j in i + 1..n {
                self.pair_index[i * n + j] = self.pairs.len();
                self.pairs.push((i, j));
                self.queries.push(LinkQuery { tx: x[i], rx: x[j] });
                self.queries.push(LinkQuery { tx: x[j], rx: x[i] });
            }
        }
        self.evals.clear();
        self.evals.resize(self.queries.len(), LinkEval::default());
        model.eval(&self.queries, &mut self.evals);
        let t1 = Instant::now();

        self.edges.clear();
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            let (eij, eji) = (&self.evals[2 * k], &self.evals[2 * k + 1]);
            let certified = eij.h >= 0.0 && eji.h >= 0.0;
            if !(measured[i * n + j] || certified || self.prev_tree[i * n + j]) {
                continue;
            }
            let w = -(link_margin(eij, u_ref[i], u_ref[j], p.gamma)
                + link_margin(eji, u_ref[j], u_ref[i], p.gamma));
            let w = if w.is_finite() {
                w
            } else {
                UNCERTIFIED_PENALTY
            };
            self.edges.push(Edge {
                a: i,
                b: j,
                w: if certified {
                    w
                } else {
                    w + UNCERTIFIED_PENALTY
                },
            });
        }
        report.spanning = minimum_spanning_tree(n, &mut self.edges, &mut self.uf, &mut report.tree);
        self.prev_tree.fill(false);
        for e in &report.tree {
            self.prev_tree[e.a * n + e.b] = true;
        }
        let t2 = Instant::now();

        self.rows.clear();
        let mut counts = [0usize; 3];
        let reach = 2.0 * p.alpha / p.gamma.max(1e-9);
        for i in 0..n {
            for j in 0..i {
                if can_bind(x[i] - x[j], p.r_s, 2.0 * reach) {
                    self.rows
                        .push(collision_row(i, j, x[i], x[j], p.r_s, p.gamma));
                    counts[0] += 1;
                }
            }
            for o in obstacles {
                if can_bind(x[i] - o, p.r_obs, reach) {
                    self.rows.push(obstacle_row(i, x[i], *o, p.r_obs, p.gamma));
                    counts[1] += 1;
                }
            }
        }
        let mut min_h = f64::INFINITY;
        report.tree_h.clear();
        for e in &report.tree {
            let k = self.pair_index[e.a * n + e.b];
            let (eab, eba) = (&self.evals[2 * k], &self.evals[2 * k + 1]);
            self.rows.push(connectivity_row(e.a, e.b, eab, p.gamma));
            self.rows.push(connectivity_row(e.b, e.a, eba, p.gamma));
            min_h = min_h.min(eab.h).min(eba.h);
            report.tree_h.push((eab.h, eba.h));
            counts[2] += 2;
            if p.fallback_range > 0.0 && (eab.h < 0.0 || eba.h < 0.0) {
                let d = x[e.a] - x[e.b];
                let hd = p.fallback_range * p.fallback_range - d.norm_squared();
                if hd < 0.0 {
                    let disc = LinkEval {
                        h: hd,
                        grad_tx: -2.0 * d,
                        grad_rx: 2.0 * d,
                    };
                    self.rows.push(connectivity_row(e.a, e.b, &disc, p.gamma));
                    counts[2] += 1;
                }
            }
        }
        let (outcome, slack) = solve(u_ref, &self.rows, p.alpha, &p.qp, u);
        let t3 = Instant::now();
        report.outcome = Some(outcome);
        report.slack = slack;
        report.rows = counts;
        report.min_tree_h = min_h;
        report.times = StageTimes {
            links: (t1 - t0).as_secs_f64(),
            tree: (t2 - t1).as_secs_f64(),
            qp: (t3 - t2).as_secs_f64(),
        };
    }
}

/// False when the row of h = ||d||^2 - r^2 holds for every admissible control:
/// 2 ||d|| v_max <= gamma (||d||^2 - r^2), with `reach = 2 v_max / gamma` (v_max = alpha for
/// obstacles, 2 alpha for a pair). Dropping such rows changes nothing.
fn can_bind(d: Vec2, r: f64, reach: f64) -> bool {
    let dn = d.norm();
    dn * dn - r * r < reach * dn
}

/// The biased-rendezvous task controller: head for the own task place with gain `k`,
/// saturated at `alpha` (the paper's nominal controller; its gains are not given).
pub fn goal_seeking(x: Vec2, goal: Vec2, k: f64, alpha: f64) -> Vec2 {
    let u = k * (goal - x);
    let s = u.norm();
    if s > alpha { u * (alpha / s) } else { u }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::DiscLinkModel;

    #[test]
    fn dropped_rows_cannot_bind() {
        // Brute force over controls on the bound: a row that can_bind rejects holds for all.
        let (alpha, gamma, r) = (0.2, 1.0, 0.28);
        for k in 0..200 {
            let dist = 0.29 + 0.01 * f64::from(k);
            let d = Vec2::new(dist, 0.0);
            if can_bind(d, r, 2.0 * alpha / gamma) {
                continue;
            }
            for a in 0..64 {
                let th = f64::from(a) * std::f64::consts::TAU / 64.0;
                let u = alpha * Vec2::new(th.cos(), th.sin());
                let row = obstacle_row(0, d, Vec2::zeros(), r, gamma);
                assert!(row.slack(&[u]) >= -1e-12);
            }
        }
    }

    #[test]
    fn mccst_chain_keeps_its_tree_rows_satisfied() {
        // Three robots in a line 1.0 m apart, R_c = 1.2: the ends pull apart.
        let x = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
        ];
        let u_ref = [Vec2::new(-0.2, 0.0), Vec2::zeros(), Vec2::new(0.2, 0.0)];
        let n = 3;
        let mut cand = vec![false; 9];
        for (i, j) in [(0, 1), (1, 2)] {
            cand[i * n + j] = true;
            cand[j * n + i] = true;
        }
        let mut planner = StepPlanner::new(3);
        let mut u = [Vec2::zeros(); 3];
        let mut rep = StepReport::default();
        let mut model = DiscLinkModel { range: 1.2 };
        planner.step(
            &mut model,
            &x,
            &u_ref,
            &cand,
            &[],
            &ControlParams::default(),
            &mut u,
            &mut rep,
        );
        assert_eq!(rep.outcome, Some(QpOutcome::Solved));
        assert!(rep.spanning);
        assert_eq!(rep.tree.len(), 2);
        assert_eq!(rep.rows[2], 4);
        // Each link: d/dt (R^2 - |d|^2) + gamma h >= 0 holds for the solution.
        for (a, b) in [(0usize, 1usize), (1, 2)] {
            let d = x[a] - x[b];
            let hdot = -2.0 * d.dot(&(u[a] - u[b]));
            assert!(hdot + (1.44 - d.norm_squared()) >= -1e-6);
        }
    }
}
