//! One control step of Algorithm 1 after the data update: link evaluation, edge weights
//! (eq. weight_gaussian), minimum spanning tree (eq. graph_optimal), CBF rows and the QP
//! (eq. obj_final). The same pipeline serves DCM and MCCST: only the [`LinkModel`] and the
//! candidate graph differ.
//!
//! All scratch is owned by [`StepPlanner`] and reused, so a step allocates only inside the QP
//! solver.

use crate::Vec2;
use crate::cbf::{CbfRow, collision_row, connectivity_row, link_margin, obstacle_row};
use crate::cut_backup::CutCover;
use crate::graph::{Edge, UnionFind, minimum_spanning_tree};
use crate::link::{LinkEval, LinkModel, LinkQuery};
use crate::local_hold::LocalHold;
use crate::qp::{QpOutcome, solve};
use crate::trail::Trail;
use std::time::Instant;

pub use dcm_params::ControlParams;

/// Added to the weight of an edge the model does not certify (h < 0 in a direction).
pub const UNCERTIFIED_PENALTY: f64 = 1e9;

/// Wall-clock time of each stage of one step (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Link model evaluation: ranking of the candidate edges and the exact evaluation of the
    /// tree's links.
    pub links: f64,
    /// Weights and the spanning tree (every round).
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
    /// Candidate edges ranked.
    pub candidates: usize,
    /// Directed links evaluated exactly (2 per verified tree edge).
    pub exact_links: usize,
    /// Directed links ranked afresh this step (the others carried their last ranking).
    pub ranked_links: usize,
    /// Tree / verification rounds (1 when the ranking is exact or was right).
    pub rounds: usize,
    /// The task was held this step (`ControlParams::hold_task_while_uncertified`).
    pub task_held: bool,
    /// The team walked back its certified trail this step (`ControlParams::retrace`).
    pub retracing: bool,
    /// Configurations on the certified trail after this step.
    pub trail_len: usize,
    /// The team contracted toward its centroid this step: its tree has never been
    /// certified (`ControlParams::start_contract_gain`).
    pub contracting: bool,
    /// Stage timings.
    pub times: StageTimes,
}

/// No candidate pair (i, j) in `pair_index`.
const NO_PAIR: usize = usize::MAX;

/// Reusable planner state for one team size.
#[derive(Clone)]
pub struct StepPlanner {
    n: usize,
    queries: Vec<LinkQuery>,
    /// Ranking evaluation of every ranked pair (2 per pair: i -> j, j -> i).
    ranked: Vec<LinkEval>,
    /// Exact evaluation where `is_exact` (same layout as `ranked`).
    exact: Vec<LinkEval>,
    is_exact: Vec<bool>,
    pairs: Vec<(usize, usize)>,
    edges: Vec<Edge>,
    uf: UnionFind,
    rows: Vec<CbfRow>,
    /// Pairs (index into `pairs`) of the tree whose exact evaluation is pending.
    pending: Vec<usize>,
    pending_q: Vec<LinkQuery>,
    pending_e: Vec<LinkEval>,
    /// Zero nominal controls (the task held while the tree is not certified).
    held: Vec<Vec2>,
    /// Tree edges of the previous step, as adjacency (kept as candidates, see `step`).
    prev_tree: Vec<bool>,
    /// `pair_index[i * n + j]`: index into `pairs` of the ranked pair (i, j), i < j, or
    /// `NO_PAIR`.
    pair_index: Vec<usize>,
    /// The last ranking of pair (i, j), i < j, at `rank_cache[i * n + j]`: (i -> j, j -> i),
    /// the positions (x_i, x_j) it was made at, and whether it is held.
    rank_cache: Vec<[LinkEval; 2]>,
    rank_pos: Vec<[Vec2; 2]>,
    rank_valid: Vec<bool>,
    /// Round-robin position (a pair key i * n + j) of the ranking refresh.
    rank_cursor: usize,
    /// Pair keys ranked this step, and their ranking.
    rank_keys: Vec<usize>,
    rank_e: Vec<LinkEval>,
    /// The certified trail (`ControlParams::retrace`).
    trail: Trail,
    /// Latency (s) of the positions and commands the rows act on ([`StepPlanner::set_latency`]).
    latency: f64,
    /// Robots in the team this step ([`StepPlanner::set_active`]); the others are static
    /// obstacles at their last position.
    active: Vec<bool>,
    /// How far (m) each absent robot may have moved since its last position.
    absent_reach: Vec<f64>,
    /// Robots in `active`.
    active_count: usize,
    /// The residual guard ([`ControlParams::residual_window`]): `resid[i * n + j]`, the
    /// exponential average of the model's over-prediction mu - (R - eps) of link i -> j
    /// (dB) over its readings while it was a tree link.
    resid: Vec<f64>,
    /// This step's readings, `readings[i * n + j]` minus eps (NaN: none), from
    /// [`StepPlanner::set_readings`].
    readings: Vec<f64>,
    /// Residual statistics of the guard: count, sum and sum of squares of mu - (R - eps)
    /// over every tree-link reading it learned.
    resid_stats: (u64, f64, f64),
    /// The tree has been certified at some step.
    certified_once: bool,
    /// The whole team stands this step ([`StepPlanner::set_team_still`]).
    team_still: bool,
    /// The local hold (`ControlParams::hold_local` with `commit_tree`).
    local: LocalHold,
    /// The rows before the local hold fixed its robots' controls (a second solve).
    rows_orig: Vec<CbfRow>,
    /// Backups across the tree's cuts (`ControlParams::cut_backup`).
    cut: CutCover,
    backups: Vec<Edge>,
}

impl StepPlanner {
    /// A planner for `n` robots.
    pub fn new(n: usize) -> Self {
        let m = n * n.saturating_sub(1) / 2;
        Self {
            n,
            queries: Vec::with_capacity(2 * m),
            ranked: Vec::with_capacity(2 * m),
            exact: Vec::with_capacity(2 * m),
            is_exact: Vec::with_capacity(m),
            pairs: Vec::with_capacity(m),
            edges: Vec::with_capacity(m),
            uf: UnionFind::default(),
            rows: Vec::with_capacity(4 * m + 64 * n),
            pending: Vec::with_capacity(n),
            pending_q: Vec::with_capacity(2 * n),
            pending_e: Vec::with_capacity(2 * n),
            held: vec![Vec2::zeros(); n],
            prev_tree: vec![false; n * n],
            pair_index: vec![NO_PAIR; n * n],
            rank_cache: vec![[LinkEval::default(); 2]; n * n],
            rank_pos: vec![[Vec2::zeros(); 2]; n * n],
            rank_valid: vec![false; n * n],
            rank_cursor: 0,
            rank_keys: Vec::with_capacity(m),
            rank_e: Vec::with_capacity(2 * m),
            trail: Trail::new(n, 1),
            certified_once: false,
            latency: 0.0,
            active: vec![true; n],
            absent_reach: vec![0.0; n],
            active_count: n,
            resid: vec![0.0; n * n],
            readings: vec![f64::NAN; n * n],
            resid_stats: (0, 0.0, 0.0),
            team_still: false,
            local: LocalHold::new(n, 1),
            rows_orig: Vec::with_capacity(4 * m + 64 * n),
            cut: CutCover::new(n),
            backups: Vec::with_capacity(n),
        }
    }

    /// Says whether the whole team stands still this step whatever the planner computes
    /// (the warm-up). With `ControlParams::commit_tree`, the measured edges are candidates
    /// of the tree only then (and on the first step): a configuration that does not change
    /// keeps every true link true, whichever tree is chosen.
    pub fn set_team_still(&mut self, still: bool) {
        self.team_still = still;
    }

    /// The local hold's state (`ControlParams::hold_local` with `commit_tree`): which robots
    /// stood still and which walked back in the last step.
    pub fn local_hold(&self) -> &LocalHold {
        &self.local
    }

    /// This step's readings (`readings[i * n + j]`: R of i -> j in dB, NaN when there is
    /// none) for the residual guard ([`ControlParams::residual_window`]); without a call a
    /// step sees none. No allocation.
    pub fn set_readings(&mut self, readings: &[f64], eps: f64) {
        for (r, &y) in self.readings.iter_mut().zip(readings) {
            *r = y - eps;
        }
    }

    /// The residual guard's statistics so far: readings, sum and sum of squares of the
    /// model's over-prediction mu - (R - eps) (dB).
    pub fn residual_stats(&self) -> (u64, f64, f64) {
        self.resid_stats
    }

    /// The residual guard's correction of link i -> j (dB, >= 0).
    fn guard(&self, i: usize, j: usize) -> f64 {
        self.resid[i * self.n + j].max(0.0)
    }

    /// Subtracts the residual guard's correction from both directions of pair (i, j).
    fn apply_guard(&self, i: usize, j: usize, e: &mut [LinkEval]) {
        e[0].h -= self.guard(i, j);
        e[1].h -= self.guard(j, i);
    }

    /// Updates the residual guard with this step's readings of the tree's links: the mean
    /// the model predicted at these positions against what was measured there.
    fn learn_residuals(&mut self, tree: &[Edge], window: f64) {
        let n = self.n;
        let a = 1.0 / window.max(1.0);
        for e in tree {
            let k = self.pair_index[e.a * n + e.b];
            if k == NO_PAIR || !self.is_exact[k] {
                continue;
            }
            for (t, (tx, rx)) in [(e.a, e.b), (e.b, e.a)].into_iter().enumerate() {
                let y = self.readings[tx * n + rx];
                if y.is_finite() {
                    let e = self.exact[2 * k + t].mean - y;
                    let r = &mut self.resid[tx * n + rx];
                    *r += a * (e - *r);
                    self.resid_stats.0 += 1;
                    self.resid_stats.1 += e;
                    self.resid_stats.2 += e * e;
                }
            }
        }
    }

    /// Accounts for latency in the safety rows: the positions are up to `seconds` old by the
    /// time the command acts, and each robot moves at most alpha in that time (the speed
    /// bound of the QP, eq. (9)), so the true distance between two robots differs from the
    /// measured one by at most 2 alpha tau, and a robot's from an obstacle by alpha tau. The
    /// collision rows keep the measured distance above R_s + 2 alpha tau and the obstacle rows
    /// above R_obs + alpha tau; then the true distances stay above R_s and R_obs. Not finite
    /// or negative: 0.
    pub fn set_latency(&mut self, seconds: f64) {
        self.latency = if seconds.is_finite() && seconds > 0.0 {
            seconds
        } else {
            0.0
        };
    }

    /// Which robots take part (graceful degradation: a robot that fell silent). An absent
    /// robot leaves the candidate graph and the tree, gets u = 0, and is a static obstacle at
    /// its last position for the others: their collision rows keep R_s + `reach[j]` from it
    /// (`reach[j]`: how far it may have moved since it was last seen). The others keep their
    /// tree among themselves (its certificate is Proposition 1's for the smaller team), their
    /// safety rows and their task. A change of the set empties the certified trail (its
    /// configurations belong to another team), so the new team starts as a never-certified
    /// one. Slices of another length are ignored; does not allocate.
    pub fn set_active(&mut self, active: &[bool], reach: &[f64]) {
        if active.len() != self.n || reach.len() != self.n {
            return;
        }
        if self.active[..] != *active {
            self.active.copy_from_slice(active);
            self.trail.clear();
            self.local.clear();
            self.certified_once = false;
            self.invalidate_ranking();
        }
        for (r, &v) in self.absent_reach.iter_mut().zip(reach) {
            *r = if v.is_finite() && v > 0.0 { v } else { 0.0 };
        }
        self.active_count = self.active.iter().filter(|&&a| a).count();
    }

    /// Sizes the certified trail to `capacity` configurations (allocates; call before the
    /// first step) and empties it.
    pub fn reserve_trail(&mut self, capacity: usize) {
        self.trail = Trail::new(self.n, capacity);
        self.local = LocalHold::new(self.n, capacity);
        self.certified_once = false;
    }

    /// The certified trail.
    pub fn trail(&self) -> &Trail {
        &self.trail
    }

    /// Forgets every carried ranking (the next step ranks every candidate): call when the
    /// link model changed wholesale (the first snapshot after none).
    pub fn invalidate_ranking(&mut self) {
        self.rank_valid.fill(false);
    }

    /// Team size.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an empty team.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The CBF rows of the last step's QP (collision, obstacle, connectivity and disc
    /// fallback rows, in that order).
    pub fn rows(&self) -> &[CbfRow] {
        &self.rows
    }

    /// The weight of eq. weight_gaussian, raised by [`UNCERTIFIED_PENALTY`] unless certified.
    /// With `ControlParams::commit_tree`, uncertified edges are ordered by their weaker h
    /// instead (-min(h_ab, h_ba) above the penalty): an uncertified edge is held, not
    /// restored, so the tree takes the ones most likely true.
    fn weight(e: &[LinkEval], i: usize, j: usize, u_ref: &[Vec2], p: &ControlParams) -> f64 {
        let gamma = p.gamma;
        let certified = e[0].h >= 0.0 && e[1].h >= 0.0;
        if p.commit_tree && !certified {
            let h = e[0].h.min(e[1].h);
            return UNCERTIFIED_PENALTY + if h.is_finite() { -h } else { 1e6 };
        }
        let w = -(link_margin(&e[0], u_ref[i], u_ref[j], gamma)
            + link_margin(&e[1], u_ref[j], u_ref[i], gamma));
        let w = if w.is_finite() {
            w
        } else {
            UNCERTIFIED_PENALTY
        };
        if certified {
            w
        } else {
            w + UNCERTIFIED_PENALTY
        }
    }

    /// Runs one step. `measured[i * n + j]` (symmetric) says whether the pair is an edge of
    /// the strong-connectivity graph as measured now (both readings >= eps). The candidate
    /// graph G of the tree is the union of
    /// - the measured edges,
    /// - the pairs closer than `p.candidate_range` that the model certifies (h >= 0 in both
    ///   directions), and
    /// - the previous step's tree edges (the maintained tree stays a candidate until a
    ///   cheaper spanning tree replaces it, so one noisy reading cannot drop a link; if its h
    ///   has become negative the QP's rows, or recovery, restore it).
    ///
    /// Certified edges come first: an uncertified edge's weight is raised by
    /// [`UNCERTIFIED_PENALTY`], so the tree uses an uncertified edge only when no spanning
    /// tree of certified edges exists (the paper's weight rule orders edges within each class;
    /// across classes it would let a large predicted hdot buy an edge whose h < 0).
    ///
    /// Edges are ranked with [`LinkModel::eval_ranking`]; the links of the chosen tree are
    /// then evaluated exactly ([`LinkModel::eval`]). When an exact class (certified or not)
    /// differs from the ranked one, the edges evaluated so far take their exact weights and
    /// the tree is chosen again, at most `p.tree_rounds` times. Every connectivity row uses
    /// the exact h and gradient.
    ///
    /// `obstacles` are sphere centres. Writes the controls to `u` (zero unless the outcome
    /// is usable).
    #[allow(clippy::too_many_arguments)]
    pub fn step<M: LinkModel + ?Sized>(
        &mut self,
        model: &mut M,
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
        let range2 = p.candidate_range * p.candidate_range;
        self.pairs.clear();
        self.queries.clear();
        for i in 0..n {
            for j in i + 1..n {
                let k = i * n + j;
                self.pair_index[k] = NO_PAIR;
                if !(self.active[i] && self.active[j]) {
                    self.rank_valid[k] = false;
                    continue;
                }
                if measured[k] || self.prev_tree[k] || (x[i] - x[j]).norm_squared() <= range2 {
                    self.pair_index[k] = self.pairs.len();
                    self.pairs.push((i, j));
                } else {
                    self.rank_valid[k] = false;
                }
            }
        }
        let m = self.pairs.len();
        self.ranked.clear();
        self.ranked.resize(2 * m, LinkEval::default());
        if model.ranking_is_exact() {
            for &(i, j) in &self.pairs {
                self.queries.push(LinkQuery::of_link(x[i], x[j], i, j, n));
                self.queries.push(LinkQuery::of_link(x[j], x[i], j, i, n));
            }
            model.eval_ranking(&self.queries, &mut self.ranked);
        } else {
            // Budget 0: no limit, every candidate is ranked afresh (carried by dx = 0).
            let budget = match p.ranking_budget {
                0 => usize::MAX,
                b => b,
            };
            self.rank_amortized(model, x, budget);
        }
        if p.residual_window > 0.0 {
            for k in 0..m {
                let (i, j) = self.pairs[k];
                let mut e = [self.ranked[2 * k], self.ranked[2 * k + 1]];
                self.apply_guard(i, j, &mut e);
                self.ranked[2 * k..2 * k + 2].copy_from_slice(&e);
            }
        }
        report.ranked_links = self.queries.len();
        self.is_exact.clear();
        self.exact.clear();
        if model.ranking_is_exact() {
            self.exact.extend_from_slice(&self.ranked);
            self.is_exact.resize(m, true);
        } else {
            self.exact.resize(2 * m, LinkEval::default());
            self.is_exact.resize(m, false);
        }
        let mut t_links = t0.elapsed().as_secs_f64();

        let ta = Instant::now();
        self.edges.clear();
        // With the committed tree, a measured edge is a candidate only while the team
        // stands (or before there is a tree): every later tree edge was certified when it
        // entered (see `ControlParams::commit_tree`).
        let use_measured = !p.commit_tree || self.team_still || !self.prev_tree.iter().any(|&t| t);
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            let e = &self.ranked[2 * k..2 * k + 2];
            let certified = e[0].h >= 0.0 && e[1].h >= 0.0;
            if !((use_measured && measured[i * n + j]) || certified || self.prev_tree[i * n + j]) {
                continue;
            }
            self.edges.push(Edge {
                a: i,
                b: j,
                w: Self::weight(e, i, j, u_ref, p),
            });
        }
        let mut t_tree = ta.elapsed().as_secs_f64();
        report.candidates = self.edges.len();
        report.exact_links = 0;
        report.rounds = 0;
        loop {
            let ta = Instant::now();
            report.spanning =
                minimum_spanning_tree(n, &mut self.edges, &mut self.uf, &mut report.tree);
            report.rounds += 1;
            t_tree += ta.elapsed().as_secs_f64();
            let tb = Instant::now();
            let changed = self.verify_tree(model, x, &report.tree, p.residual_window > 0.0);
            report.exact_links += 2 * self.pending.len();
            t_links += tb.elapsed().as_secs_f64();
            if self.active_count < n {
                // The forest spans the team when it has one edge fewer than the team's robots
                // (absent robots are isolated vertices).
                report.spanning = report.tree.len() + 1 >= self.active_count;
            }
            if !changed || report.rounds >= p.tree_rounds.max(1) {
                break;
            }
            let ta = Instant::now();
            for ed in self.edges.iter_mut() {
                let k = self.pair_index[ed.a * n + ed.b];
                if self.is_exact[k] {
                    ed.w = Self::weight(&self.exact[2 * k..2 * k + 2], ed.a, ed.b, u_ref, p);
                }
            }
            t_tree += ta.elapsed().as_secs_f64();
        }
        self.prev_tree.fill(false);
        for e in &report.tree {
            self.prev_tree[e.a * n + e.b] = true;
        }
        let freeze = p.hold_local && p.commit_tree && p.hold_task_while_uncertified;
        self.backups.clear();
        if freeze && p.cut_backup {
            // Certified non-tree candidates, best first (the tree's sorted edge list).
            let prev = &self.prev_tree;
            let cands = self
                .edges
                .iter()
                .filter(|e| e.w < 0.5 * UNCERTIFIED_PENALTY && !prev[e.a * n + e.b])
                .copied();
            let mut backups = std::mem::take(&mut self.backups);
            self.cut.cover(&report.tree, cands, &mut backups);
            let tb = Instant::now();
            self.verify_tree(model, x, &backups, p.residual_window > 0.0);
            report.exact_links += 2 * self.pending.len();
            t_links += tb.elapsed().as_secs_f64();
            self.backups = backups;
        }

        let t2 = Instant::now();
        self.rows.clear();
        let mut counts = [0usize; 3];
        let reach = 2.0 * p.alpha / p.gamma.max(1e-9);
        let r_s = p.r_s + 2.0 * p.alpha * self.latency;
        let r_obs = p.r_obs + p.alpha * self.latency;
        for i in 0..n {
            for j in 0..i {
                match (self.active[i], self.active[j]) {
                    (true, true) => {
                        if can_bind(x[i] - x[j], r_s, 2.0 * reach) {
                            self.rows
                                .push(collision_row(i, j, x[i], x[j], r_s, p.gamma));
                            counts[0] += 1;
                        }
                    }
                    // An absent robot: a static obstacle, inflated by its reach.
                    (true, false) | (false, true) => {
                        let (a, b) = if self.active[i] { (i, j) } else { (j, i) };
                        let r = r_s + self.absent_reach[b];
                        if can_bind(x[a] - x[b], r, reach) {
                            self.rows.push(obstacle_row(a, x[a], x[b], r, p.gamma));
                            counts[0] += 1;
                        }
                    }
                    (false, false) => {}
                }
            }
            if !self.active[i] {
                continue;
            }
            for o in obstacles {
                if can_bind(x[i] - o, r_obs, reach) {
                    self.rows.push(obstacle_row(i, x[i], *o, r_obs, p.gamma));
                    counts[1] += 1;
                }
            }
        }
        let mut min_h = f64::INFINITY;
        report.tree_h.clear();
        for e in &self.backups {
            // A backup keeps its certificate (h >= 0 both ways, exactly); one the exact
            // evaluation does not certify gets no row.
            let k = self.pair_index[e.a * n + e.b];
            let (eab, eba) = (&self.exact[2 * k], &self.exact[2 * k + 1]);
            if eab.h >= 0.0 && eba.h >= 0.0 {
                self.rows.push(connectivity_row(e.a, e.b, eab, p.gamma));
                self.rows.push(connectivity_row(e.b, e.a, eba, p.gamma));
                counts[2] += 2;
            }
        }
        for e in &report.tree {
            let k = self.pair_index[e.a * n + e.b];
            let (eab, eba) = (&self.exact[2 * k], &self.exact[2 * k + 1]);
            debug_assert!(self.is_exact[k], "tree links are evaluated exactly");
            if freeze && (eab.h < 0.0 || eba.h < 0.0) {
                // Held by the local hold: its ends walk back through the pair's recorded
                // configurations, or stand still (`crate::local_hold`).
                min_h = min_h.min(eab.h).min(eba.h);
                report.tree_h.push((eab.h, eba.h));
                continue;
            }
            self.rows
                .push(connectivity_row(e.a, e.b, eab, p.link_gain(eab.h)));
            self.rows
                .push(connectivity_row(e.b, e.a, eba, p.link_gain(eba.h)));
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
                        mean: 0.0,
                    };
                    self.rows.push(connectivity_row(e.a, e.b, &disc, p.gamma));
                    counts[2] += 1;
                }
            }
        }
        report.task_held = p.hold_task_while_uncertified && min_h < 0.0;
        report.retracing = false;
        let mut rows_used = self.rows.len();
        let mut walking = false;
        report.contracting = false;
        if freeze {
            self.local.plan(
                x,
                &report.tree,
                &report.tree_h,
                u_ref,
                p.retrace_spacing,
                p.retrace_spacing,
                p.alpha,
                p.retrace_gain,
                &mut self.held,
            );
            // A walk that breaks a row among fixed robots (no free control can restore it)
            // is slowed down; repeat until none does (each round halves or stops a walk).
            for _ in 0..16 {
                let mut stopped = false;
                for r in &self.rows {
                    let local = &self.local;
                    if fixed_row_value(|i| local.fixed(i), r).is_some_and(|v| v < 0.0) {
                        // Only a walk can be stopped; a row among robots standing still
                        // cannot be helped.
                        stopped |= self.local.slow_walk(r.i);
                        if let Some(j) = r.j {
                            stopped |= self.local.slow_walk(j);
                        }
                    }
                }
                if !stopped {
                    break;
                }
            }
            self.rows_orig.clear();
            self.rows_orig.extend_from_slice(&self.rows);
            self.fix_local();
            let (mut outcome, mut slack) = solve(&self.held, &self.rows, p.alpha, &p.qp, u);
            if !outcome.is_usable() && self.local.walking().iter().any(|&w| w) {
                // The walks left the others no safe control: the walkers stand instead.
                self.local.stop_walks();
                self.rows.clear();
                self.rows.extend_from_slice(&self.rows_orig);
                self.fix_local();
                (outcome, slack) = solve(&self.held, &self.rows, p.alpha, &p.qp, u);
            }
            let local = &self.local;
            report.retracing = local.walking().iter().any(|&w| w);
            report.trail_len = local.history().newest().map_or(0, |s| s as usize + 1);
            for (i, ui) in u.iter_mut().enumerate() {
                if !self.active[i] {
                    *ui = Vec2::zeros();
                } else if let Some(v) = self.local.fixed(i)
                    && outcome.is_usable()
                {
                    // The QP's value is this up to its tolerance; the walk is exact.
                    *ui = v;
                }
            }
            self.finish(
                report, outcome, slack, counts, min_h, t_links, t_tree, t2, p,
            );
            return;
        }
        if p.retrace && p.hold_task_while_uncertified {
            let certified = !report.task_held && report.spanning;
            if certified || self.trail.is_empty() {
                // A certified configuration (or the start, where the team measured before
                // it moved): the trail's newest end.
                self.trail.record(x, p.retrace_spacing);
                self.certified_once |= certified;
            }
            if report.task_held && !self.certified_once && p.start_contract_gain > 0.0 {
                // Never certified: contract toward the centroid (every distance shrinks), with
                // the safety rows only; the configurations passed go on the trail.
                contract(x, p.start_contract_gain, p.alpha, &mut self.held);
                self.trail.record(x, p.retrace_spacing);
                report.contracting = true;
                rows_used = counts[0] + counts[1];
                walking = true;
            } else if report.task_held && (self.certified_once || p.retrace_hold_start) {
                // Walk the trail back, with the safety rows only: the trail is the
                // restoration (see `crate::trail`).
                report.retracing = self.trail.retrace(
                    x,
                    p.retrace_spacing,
                    p.alpha,
                    p.retrace_gain,
                    &mut self.held,
                );
                rows_used = counts[0] + counts[1];
                walking = true;
            }
        }
        report.trail_len = self.trail.len();
        let nominal = if walking {
            &self.held[..]
        } else if report.task_held {
            // Scaled down linearly over the band below h = 0 (no band: held at once).
            let scale = if p.hold_band > 0.0 {
                (1.0 + min_h / p.hold_band).clamp(0.0, 1.0)
            } else {
                0.0
            };
            for (hd, ur) in self.held.iter_mut().zip(u_ref) {
                *hd = if p.hold_local { *ur } else { scale * ur };
            }
            if p.hold_local {
                for (e, &(hab, hba)) in report.tree.iter().zip(&report.tree_h) {
                    if hab < 0.0 || hba < 0.0 {
                        self.held[e.a] = scale * u_ref[e.a];
                        self.held[e.b] = scale * u_ref[e.b];
                    }
                }
            }
            &self.held[..]
        } else {
            u_ref
        };
        let (outcome, slack) = solve(nominal, &self.rows[..rows_used], p.alpha, &p.qp, u);
        if self.active_count < n {
            // Absent robots appear in no row: zeroing their controls changes no one else's.
            for (ui, &a) in u.iter_mut().zip(&self.active) {
                if !a {
                    *ui = Vec2::zeros();
                }
            }
        }
        self.finish(
            report, outcome, slack, counts, min_h, t_links, t_tree, t2, p,
        );
    }

    /// Fixes the local hold's robots' controls in the rows and the nominal controls.
    fn fix_local(&mut self) {
        let local = &self.local;
        fix_rows(|i| local.fixed(i), &mut self.rows);
        for (i, hd) in self.held.iter_mut().enumerate() {
            if let Some(v) = local.fixed(i) {
                *hd = v;
            }
        }
    }

    /// The end of a step: the report's outcome, counts and timings, and the residual guard.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        report: &mut StepReport,
        outcome: QpOutcome,
        slack: f64,
        counts: [usize; 3],
        min_h: f64,
        t_links: f64,
        t_tree: f64,
        t2: Instant,
        p: &ControlParams,
    ) {
        let t3 = Instant::now();
        report.outcome = Some(outcome);
        report.slack = slack;
        report.rows = counts;
        report.min_tree_h = min_h;
        if p.residual_window > 0.0 {
            self.learn_residuals(&report.tree, p.residual_window);
        }
        report.times = StageTimes {
            links: t_links,
            tree: t_tree,
            qp: (t3 - t2).as_secs_f64(),
        };
    }

    /// The amortized ranking (see [`ControlParams::ranking_budget`]): ranks the candidate
    /// pairs without a ranking and, round-robin, up to `budget` directed links of the
    /// others; fills `ranked` for every candidate from the cache, carried to `x` to first
    /// order.
    fn rank_amortized<M: LinkModel + ?Sized>(&mut self, model: &mut M, x: &[Vec2], budget: usize) {
        let n = self.n;
        self.rank_keys.clear();
        for &(i, j) in &self.pairs {
            let key = i * n + j;
            if !self.rank_valid[key] {
                self.rank_keys.push(key);
            }
        }
        let fresh = self.rank_keys.len();
        let refresh = (budget.saturating_sub(2 * fresh) / 2).min(self.pairs.len() - fresh);
        if refresh > 0 {
            // Candidates in key order from the cursor on, wrapping once.
            let start = self
                .pairs
                .partition_point(|&(i, j)| i * n + j < self.rank_cursor);
            let m = self.pairs.len();
            let mut taken = 0;
            for t in 0..m {
                let (i, j) = self.pairs[(start + t) % m];
                let key = i * n + j;
                if self.rank_valid[key] {
                    self.rank_keys.push(key);
                    taken += 1;
                    if taken == refresh {
                        self.rank_cursor = key + 1;
                        break;
                    }
                }
            }
        }
        for &key in &self.rank_keys {
            let (i, j) = (key / n, key % n);
            self.queries.push(LinkQuery::of_link(x[i], x[j], i, j, n));
            self.queries.push(LinkQuery::of_link(x[j], x[i], j, i, n));
        }
        self.rank_e.clear();
        self.rank_e.resize(self.queries.len(), LinkEval::default());
        model.eval_ranking(&self.queries, &mut self.rank_e);
        for (t, &key) in self.rank_keys.iter().enumerate() {
            let (i, j) = (key / n, key % n);
            self.rank_cache[key] = [self.rank_e[2 * t], self.rank_e[2 * t + 1]];
            self.rank_pos[key] = [x[i], x[j]];
            self.rank_valid[key] = true;
        }
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            let key = i * n + j;
            let [ab, ba] = self.rank_cache[key];
            let [pi, pj] = self.rank_pos[key];
            let (di, dj) = (x[i] - pi, x[j] - pj);
            self.ranked[2 * k] = LinkEval {
                h: ab.h + ab.grad_tx.dot(&di) + ab.grad_rx.dot(&dj),
                ..ab
            };
            self.ranked[2 * k + 1] = LinkEval {
                h: ba.h + ba.grad_tx.dot(&dj) + ba.grad_rx.dot(&di),
                ..ba
            };
        }
    }

    /// Evaluates exactly the tree links not yet evaluated (their pairs are left in
    /// `pending`); true when one's exact class differs from its ranked class.
    fn verify_tree<M: LinkModel + ?Sized>(
        &mut self,
        model: &mut M,
        x: &[Vec2],
        tree: &[Edge],
        guard: bool,
    ) -> bool {
        let n = self.n;
        self.pending.clear();
        self.pending_q.clear();
        for e in tree {
            let k = self.pair_index[e.a * n + e.b];
            if !self.is_exact[k] {
                self.pending.push(k);
                self.pending_q
                    .push(LinkQuery::of_link(x[e.a], x[e.b], e.a, e.b, n));
                self.pending_q
                    .push(LinkQuery::of_link(x[e.b], x[e.a], e.b, e.a, n));
            }
        }
        if self.pending.is_empty() {
            return false;
        }
        self.pending_e.clear();
        self.pending_e
            .resize(self.pending_q.len(), LinkEval::default());
        model.eval(&self.pending_q, &mut self.pending_e);
        let cert = |e: &[LinkEval]| e[0].h >= 0.0 && e[1].h >= 0.0;
        let mut changed = false;
        if guard {
            for (t, &k) in self.pending.iter().enumerate() {
                let (i, j) = self.pairs[k];
                let mut e = [self.pending_e[2 * t], self.pending_e[2 * t + 1]];
                self.apply_guard(i, j, &mut e);
                self.pending_e[2 * t..2 * t + 2].copy_from_slice(&e);
            }
        }
        for (t, &k) in self.pending.iter().enumerate() {
            let ex = &self.pending_e[2 * t..2 * t + 2];
            changed |= cert(ex) != cert(&self.ranked[2 * k..2 * k + 2]);
            self.exact[2 * k..2 * k + 2].copy_from_slice(ex);
            self.is_exact[k] = true;
        }
        changed
    }
}

/// False when the row of h = ||d||^2 - r^2 holds for every admissible control:
/// 2 ||d|| v_max <= gamma (||d||^2 - r^2), with `reach = 2 v_max / gamma` (v_max = alpha for
/// obstacles, 2 alpha for a pair). Dropping such rows changes nothing.
/// The start's contraction (`ControlParams::start_contract_gain`): u_i = k (c - x_i) toward
/// the team's centroid c, scaled down together so that no robot exceeds `alpha`. Scaling a
/// configuration about its centroid shrinks every pairwise distance by the same factor, so
/// every link gets shorter at once (the disc model's restoration for all links, MCCST's
/// assumption that RSSI falls with distance), the collision and obstacle rows stop it at R_s
/// and R_obs.
pub fn contract(x: &[Vec2], k: f64, alpha: f64, u: &mut [Vec2]) {
    let n = x.len().max(1) as f64;
    let c = x.iter().fold(Vec2::zeros(), |a, b| a + b) / n;
    let mut fastest = 0.0_f64;
    for (ui, xi) in u.iter_mut().zip(x) {
        *ui = (c - xi) * k;
        fastest = fastest.max(ui.norm());
    }
    if fastest > alpha {
        let s = alpha / fastest;
        u.iter_mut().for_each(|ui| *ui *= s);
    }
}

/// The value a . u - c of a row whose robots all have fixed controls (`None` when one is
/// free).
pub fn fixed_row_value(fixed: impl Fn(usize) -> Option<Vec2>, r: &CbfRow) -> Option<f64> {
    let vi = fixed(r.i)?;
    let vj = match r.j {
        Some(j) => fixed(j)?,
        None => Vec2::zeros(),
    };
    Some(r.a_i.dot(&vi) + r.a_j.dot(&vj) - r.rhs)
}

/// Substitutes the fixed controls (`fixed(i)`: `Some(v)` fixes u_i = v) into every row:
/// a_i . v moves to the right-hand side and a_i becomes zero, so a row between a fixed and
/// a free robot constrains the free one alone (a collision row then keeps the free robot
/// clear of the standing or walking one), and a row among fixed robots is a constant. A
/// constant row that holds stays as it is (0 >= c, c <= 0); one that cannot (c > 0, e.g. two
/// standing robots already inside R_s) is relaxed to 0 >= 0, because no control left in the
/// QP can change it. Does not allocate.
pub fn fix_rows(fixed: impl Fn(usize) -> Option<Vec2>, rows: &mut [CbfRow]) {
    for r in rows.iter_mut() {
        if let Some(v) = fixed(r.i) {
            r.rhs -= r.a_i.dot(&v);
            r.a_i = Vec2::zeros();
        }
        if let Some(j) = r.j
            && let Some(v) = fixed(j)
        {
            r.rhs -= r.a_j.dot(&v);
            r.a_j = Vec2::zeros();
        }
        if r.a_i == Vec2::zeros() && r.a_j == Vec2::zeros() && r.rhs > 0.0 {
            r.rhs = 0.0;
        }
    }
}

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
    use crate::cbf::RowKind;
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

    /// Exact h from one disc, ranking from a wider (optimistic) or narrower one.
    struct Skewed {
        exact: DiscLinkModel,
        ranking: DiscLinkModel,
    }

    impl LinkModel for Skewed {
        fn eval(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
            self.exact.eval(q, out);
        }
        fn eval_ranking(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
            self.ranking.eval(q, out);
        }
        fn ranking_is_exact(&self) -> bool {
            false
        }
    }

    /// h affine in the positions (so first-order carrying is exact), its ranking marked
    /// approximate; counts the ranked queries of each call per pair.
    struct Affine {
        c: f64,
        a_tx: Vec2,
        a_rx: Vec2,
        ranked: Vec<LinkQuery>,
    }

    impl Affine {
        fn h(&self, q: &LinkQuery) -> LinkEval {
            LinkEval {
                h: self.c - 2.0 * (q.tx - q.rx).norm_squared().sqrt()
                    + self.a_tx.dot(&q.tx)
                    + self.a_rx.dot(&q.rx),
                grad_tx: self.a_tx,
                grad_rx: self.a_rx,
                ..LinkEval::default()
            }
        }
    }

    impl LinkModel for Affine {
        fn eval(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
            for (q, o) in q.iter().zip(out) {
                *o = self.h(q);
            }
        }
        fn eval_ranking(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
            // The ranking: the affine part only, so ranked values differ from `eval` but
            // carry exactly to first order.
            for (q, o) in q.iter().zip(out.iter_mut()) {
                *o = LinkEval {
                    h: self.c - 1.0 + self.a_tx.dot(&q.tx) + self.a_rx.dot(&q.rx),
                    grad_tx: self.a_tx,
                    grad_rx: self.a_rx,
                    ..LinkEval::default()
                };
            }
            self.ranked.extend_from_slice(q);
        }
        fn ranking_is_exact(&self) -> bool {
            false
        }
    }

    #[test]
    fn amortized_ranking_is_bounded_and_round_robin() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let n = 12;
        let pairs = n * (n - 1) / 2;
        let budget = 20;
        let p = ControlParams {
            candidate_range: f64::INFINITY,
            ranking_budget: budget,
            ..ControlParams::default()
        };
        let x: Vec<Vec2> = (0..n)
            .map(|_| Vec2::new(rng.random_range(0.0..3.0), rng.random_range(0.0..3.0)))
            .collect();
        let u_ref = vec![Vec2::zeros(); n];
        let measured = vec![false; n * n];
        let mut model = Affine {
            c: 3.0,
            a_tx: Vec2::new(0.1, -0.2),
            a_rx: Vec2::new(0.3, 0.05),
            ranked: vec![],
        };
        let mut planner = StepPlanner::new(n);
        let (mut u, mut rep) = (vec![Vec2::zeros(); n], StepReport::default());
        // First step: every candidate pair has no ranking yet.
        planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
        assert_eq!(rep.ranked_links, 2 * pairs);
        assert_eq!(model.ranked.len(), 2 * pairs);
        // Then at most the budget per step, and every pair within ceil(2 pairs / budget)
        // steps (brute force over the recorded queries).
        let period = (2 * pairs).div_ceil(budget);
        let mut last = vec![0usize; n * n];
        for step in 1..=4 * period {
            model.ranked.clear();
            planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
            assert!(rep.ranked_links <= budget, "{}", rep.ranked_links);
            assert_eq!(model.ranked.len(), rep.ranked_links);
            for q in model.ranked.chunks(2) {
                let i = x.iter().position(|v| *v == q[0].tx).unwrap();
                let j = x.iter().position(|v| *v == q[0].rx).unwrap();
                last[i.min(j) * n + i.max(j)] = step;
            }
            if step >= period {
                for i in 0..n {
                    for j in i + 1..n {
                        assert!(step - last[i * n + j] < period, "pair ({i}, {j}) stale");
                    }
                }
            }
        }
        // A pair leaving the candidates loses its ranking; coming back, it is ranked at once.
        let p_far = ControlParams {
            candidate_range: 0.0,
            ..p
        };
        planner.step(
            &mut model,
            &x,
            &u_ref,
            &measured,
            &[],
            &p_far,
            &mut u,
            &mut rep,
        );
        model.ranked.clear();
        planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
        let tree = rep.tree.len();
        assert_eq!(
            rep.ranked_links,
            2 * (pairs - tree),
            "all but the kept tree"
        );
    }

    #[test]
    fn carried_rankings_give_the_same_steps_as_ranking_everything() {
        // The affine ranking carries exactly to first order, so a moving team must see the
        // same trees, rows and controls with a small budget as with none.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        for _ in 0..10 {
            let n = rng.random_range(4..10);
            let mut x: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)))
                .collect();
            let goals: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(-1.0..3.0), rng.random_range(-1.0..3.0)))
                .collect();
            let measured = vec![false; n * n];
            let mk = || Affine {
                c: 2.5,
                a_tx: Vec2::new(0.2, 0.1),
                a_rx: Vec2::new(-0.1, 0.25),
                ranked: vec![],
            };
            let (mut ma, mut mb) = (mk(), mk());
            let mut pa = ControlParams {
                candidate_range: f64::INFINITY,
                ranking_budget: 6,
                ..ControlParams::default()
            };
            // Unoptimised test builds next to other jobs: no QP may end on its time limit
            // in one planner and not in the other.
            pa.qp.time_limit = 10.0;
            let pb = ControlParams {
                ranking_budget: 0,
                ..pa
            };
            let (mut a, mut b) = (StepPlanner::new(n), StepPlanner::new(n));
            let (mut ua, mut ub) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
            let (mut ra, mut rb) = (StepReport::default(), StepReport::default());
            for _ in 0..40 {
                let u_ref: Vec<Vec2> = x
                    .iter()
                    .zip(&goals)
                    .map(|(xi, g)| goal_seeking(*xi, *g, 1.0, pa.alpha))
                    .collect();
                a.step(&mut ma, &x, &u_ref, &measured, &[], &pa, &mut ua, &mut ra);
                b.step(&mut mb, &x, &u_ref, &measured, &[], &pb, &mut ub, &mut rb);
                assert_eq!(ra.tree.len(), rb.tree.len());
                for (ea, eb) in ra.tree.iter().zip(&rb.tree) {
                    assert_eq!((ea.a, ea.b), (eb.a, eb.b));
                    assert!((ea.w - eb.w).abs() < 1e-9);
                }
                for (p, q) in ua.iter().zip(&ub) {
                    assert!((p - q).norm() < 1e-9);
                }
                for (xi, ui) in x.iter_mut().zip(&ua) {
                    *xi += 0.05 * ui;
                }
            }
            assert!(ma.ranked.len() < mb.ranked.len());
        }
    }

    #[test]
    fn wrong_ranking_is_corrected_and_rows_use_the_exact_model() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let p = ControlParams {
            candidate_range: f64::INFINITY,
            tree_rounds: 50,
            ..ControlParams::default()
        };
        for trial in 0..200 {
            let n = rng.random_range(3..8);
            let x: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(0.0..2.5), rng.random_range(0.0..2.5)))
                .collect();
            let u_ref: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)))
                .collect();
            let measured = vec![false; n * n];
            let exact = DiscLinkModel { range: 1.0 };
            let ranking = DiscLinkModel {
                range: rng.random_range(0.6..1.6),
            };
            let mut skewed = Skewed { exact, ranking };
            let mut planner = StepPlanner::new(n);
            let mut u = vec![Vec2::zeros(); n];
            let mut rep = StepReport::default();
            planner.step(
                &mut skewed,
                &x,
                &u_ref,
                &measured,
                &[],
                &p,
                &mut u,
                &mut rep,
            );
            // The rows carry the exact h of every tree link.
            for (e, &(hab, hba)) in rep.tree.iter().zip(&rep.tree_h) {
                let d2 = (x[e.a] - x[e.b]).norm_squared();
                assert!((hab - (1.0 - d2)).abs() < 1e-12 && (hba - (1.0 - d2)).abs() < 1e-12);
            }
            // Both directions of at least every final tree edge were evaluated exactly.
            assert!(rep.exact_links >= 2 * rep.tree.len() && rep.exact_links % 2 == 0);
            // Oracle: the exact model everywhere. Whenever it spans the team with certified
            // edges, the corrected tree is certified too (certified edges come first).
            let mut planner2 = StepPlanner::new(n);
            let mut rep2 = StepReport::default();
            let mut exact_only = exact;
            planner2.step(
                &mut exact_only,
                &x,
                &u_ref,
                &measured,
                &[],
                &p,
                &mut u,
                &mut rep2,
            );
            let certified = |r: &StepReport| r.tree_h.iter().all(|&(a, b)| a >= 0.0 && b >= 0.0);
            if rep2.spanning && certified(&rep2) && ranking.range >= exact.range {
                // An optimistic ranking sees every exactly certified edge as certified.
                assert!(rep.spanning && certified(&rep), "trial {trial}");
            }
        }
    }

    /// Every link certified: predicted mean `mean` dB above eps, h = `mean` - 2 (a flat
    /// lower bound), no gradient.
    struct Flat {
        mean: f64,
    }

    impl LinkModel for Flat {
        fn eval(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
            for o in out.iter_mut().take(q.len()) {
                *o = LinkEval {
                    h: self.mean - 2.0,
                    mean: self.mean,
                    ..LinkEval::default()
                };
            }
        }
    }

    #[test]
    fn the_residual_guard_withdraws_a_certificate_the_readings_contradict() {
        // Two robots; the model certifies the link (mean 3 dB above eps, h = 1 dB). When the
        // readings sit 3 dB below the predicted mean (at eps), the guard's average
        // over-prediction after k readings with window W is 3 (1 - (1 - 1/W)^k): it passes h =
        // 1 dB at the first k with (1 - 1/W)^k < 2/3, and from then on the task is held.
        // Readings that agree with the mean never withdraw it; the guard off never does.
        let x = [Vec2::new(0.0, 0.0), Vec2::new(0.5, 0.0)];
        let u_ref = [Vec2::new(-0.1, 0.0), Vec2::new(0.1, 0.0)];
        let eps = -25.0;
        let window = 10.0;
        let first_held = |p: &ControlParams, reading: f64| {
            let mut planner = StepPlanner::new(2);
            let mut model = Flat { mean: 3.0 };
            let mut u = [Vec2::zeros(); 2];
            let mut rep = StepReport::default();
            let readings = [f64::NAN, reading, reading, f64::NAN];
            for k in 0..100 {
                planner.set_readings(&readings, eps);
                planner.step(
                    &mut model,
                    &x,
                    &u_ref,
                    &[false, true, true, false],
                    &[],
                    p,
                    &mut u,
                    &mut rep,
                );
                if rep.task_held {
                    return Some(k);
                }
            }
            None
        };
        let p = ControlParams {
            hold_task_while_uncertified: true,
            residual_window: window,
            fallback_range: 0.0,
            ..ControlParams::default()
        };
        // The guard learns after each step, so step k sees k readings.
        let expect = (0..100)
            .find(|&k| (1.0 - 1.0 / window).powi(k) < 2.0 / 3.0)
            .map(|k| k as usize);
        assert_eq!(first_held(&p, eps), expect);
        assert_eq!(first_held(&p, eps + 3.0), None);
        assert_eq!(first_held(&p, eps + 5.0), None);
        let off = ControlParams {
            residual_window: 0.0,
            ..p
        };
        assert_eq!(first_held(&off, eps), None);
    }

    #[test]
    fn an_uncertified_link_returns_at_the_restore_gain() {
        // Two robots 1.1 m apart, disc 1.0 m: h = 1 - 1.21 < 0. With u_ref = 0 the minimal
        // control meets hdot = -restore_gamma h exactly (the row binds).
        let x = [Vec2::new(0.0, 0.0), Vec2::new(1.1, 0.0)];
        let h = 1.0 - 1.21;
        for rg in [1.0, 2.5] {
            let p = ControlParams {
                restore_gamma: rg,
                fallback_range: 0.0,
                ..ControlParams::default()
            };
            let mut planner = StepPlanner::new(2);
            let mut u = [Vec2::zeros(); 2];
            let mut rep = StepReport::default();
            let measured = [false, true, true, false];
            let mut model = DiscLinkModel { range: 1.0 };
            planner.step(
                &mut model,
                &x,
                &[Vec2::zeros(); 2],
                &measured,
                &[],
                &p,
                &mut u,
                &mut rep,
            );
            assert_eq!(rep.outcome, Some(QpOutcome::Solved));
            let d = x[0] - x[1];
            let hdot = -2.0 * d.dot(&(u[0] - u[1]));
            assert!((hdot + rg * h).abs() < 1e-5, "rg {rg}: hdot {hdot}");
        }
    }

    #[test]
    fn frozen_robots_drop_out_of_every_row_and_the_rows_keep_their_value() {
        // Property over random rows and frozen sets: for any u with the frozen robots at
        // u = 0, every transformed row has the original row's value; rows among frozen robots
        // only are constants, relaxed to 0 >= 0 when they cannot hold.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = 6;
        for _ in 0..200 {
            let frozen: Vec<bool> = (0..n).map(|_| rng.random_bool(0.4)).collect();
            let mut rows: Vec<CbfRow> = (0..20)
                .map(|_| {
                    let i = rng.random_range(0..n);
                    let j = rng.random_range(0..n);
                    let v = |r: &mut rand_chacha::ChaCha8Rng| {
                        Vec2::new(r.random_range(-1.0..1.0), r.random_range(-1.0..1.0))
                    };
                    CbfRow {
                        kind: RowKind::Connectivity,
                        i,
                        a_i: v(&mut rng),
                        j: if rng.random_bool(0.8) && j != i {
                            Some(j)
                        } else {
                            None
                        },
                        a_j: v(&mut rng),
                        rhs: rng.random_range(-1.0..1.0),
                    }
                })
                .map(|mut r| {
                    if r.j.is_none() {
                        r.a_j = Vec2::zeros();
                    }
                    r
                })
                .collect();
            let before = rows.clone();
            fix_rows(
                |i| frozen.get(i).and_then(|&f| f.then(Vec2::zeros)),
                &mut rows,
            );
            let u: Vec<Vec2> = (0..n)
                .map(|i| {
                    if frozen[i] {
                        Vec2::zeros()
                    } else {
                        Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                    }
                })
                .collect();
            for (b, a) in before.iter().zip(&rows) {
                let all_frozen = frozen[b.i] && b.j.is_none_or(|j| frozen[j]);
                if all_frozen && b.rhs > 0.0 {
                    assert_eq!(a.slack(&u), 0.0);
                } else {
                    assert!((a.slack(&u) - b.slack(&u)).abs() < 1e-12);
                }
                if frozen[b.i] {
                    assert_eq!(a.a_i, Vec2::zeros());
                }
                if let Some(j) = b.j
                    && frozen[j]
                {
                    assert_eq!(a.a_j, Vec2::zeros());
                }
            }
        }
    }

    /// Chain 0 - 1 - 2 on a disc model: 0-1 at 0.5 m, 1-2 at 0.3 m, both certified on a
    /// 1 m disc; 0-2 (0.58 m) is measured. The task pulls robot 0 and
    /// robot 1 apart (0 to the left, 1 to the right) and robot 2 along y. After 20 steps the
    /// disc shrinks to 0.55 m for the exact evaluation: 0-1 loses its certificate.
    /// Committed tree and local hold: 0-2 never enters the tree (it is only measured), the
    /// ends of 0-1 walk back or stand (never along the task), and robot 2, whose only tree
    /// link 1-2 stays certified under its rows, keeps moving.
    #[test]
    fn a_committed_tree_holds_only_the_uncertified_pair_and_takes_no_measured_edge() {
        let n = 3;
        let p = ControlParams {
            hold_task_while_uncertified: true,
            hold_local: true,
            commit_tree: true,
            fallback_range: 0.0,
            candidate_range: 0.0,
            ..ControlParams::default()
        };
        let mut planner = StepPlanner::new(n);
        planner.reserve_trail(512);
        let mut x = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.5, 0.0),
            Vec2::new(0.5, 0.3),
        ];
        let u_ref = vec![
            Vec2::new(-0.05, 0.0),
            Vec2::new(0.05, 0.0),
            Vec2::new(0.0, 0.05),
        ];
        let mut measured = vec![false; n * n];
        for (a, b) in [(0, 1), (1, 2), (0, 2)] {
            measured[a * n + b] = true;
            measured[b * n + a] = true;
        }
        let (mut u, mut rep) = (vec![Vec2::zeros(); n], StepReport::default());
        let dt = 0.05;
        let mut spread = vec![];
        let mut held = 0;
        for step in 0..80 {
            let range = if step < 20 { 1.0 } else { 0.55 };
            let mut model = DiscLinkModel { range };
            planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
            assert!(
                !rep.tree
                    .iter()
                    .any(|e| (e.a, e.b) == (0, 2) || (e.a, e.b) == (2, 0)),
                "step {step}: a measured, uncertified edge entered the committed tree"
            );
            let d01 = (x[0] - x[1]).norm();
            spread.push(d01);
            if step >= 20 && rep.task_held {
                // The held pair never follows the task apart.
                assert!(u[0].x >= -1e-9 && u[1].x <= 1e-9, "step {step}: {u:?}");
                let lh = planner.local_hold();
                assert!(lh.frozen()[0] == lh.frozen()[1]);
                assert!(!lh.frozen()[2]);
                held += 1;
            } else if step < 20 {
                assert!(!rep.task_held);
            } else {
                // Certified again: the task resumes under the link's row, which keeps the
                // pair inside the smaller disc (up to the sampled-data overshoot).
                assert!(d01 <= 0.55 + 0.01, "step {step}: {d01}");
            }
            for (xi, ui) in x.iter_mut().zip(&u) {
                *xi += dt * ui;
            }
        }
        // Robot 2 kept its task all along (it moved up at its task's speed); the pair was
        // held, then came back inside the smaller disc.
        assert!(held > 0);
        assert!(x[2].y > 0.3 + 0.9 * 80.0 * dt * 0.05, "{:?}", x[2]);
        assert!(spread[79] <= 0.56, "{}", spread[79]);
    }

    /// Triangle 0-1-2 on a 1 m disc, every pair certified: the tree takes two edges, and
    /// with `cut_backup` the third (the only non-tree edge, across both tree cuts) gets its
    /// rows too, evaluated exactly; a task that would stretch that pair beyond the disc is
    /// stopped by its row, not only the tree's.
    #[test]
    fn a_backup_link_across_the_cut_keeps_its_rows() {
        let n = 3;
        let x = [
            Vec2::new(0.0, 0.0),
            Vec2::new(0.6, 0.0),
            Vec2::new(0.3, 0.5),
        ];
        let u_ref = [Vec2::new(-0.2, 0.0), Vec2::new(0.2, 0.0), Vec2::zeros()];
        let measured = vec![false; n * n];
        let base = ControlParams {
            hold_task_while_uncertified: true,
            hold_local: true,
            commit_tree: true,
            fallback_range: 0.0,
            candidate_range: 2.0,
            ..ControlParams::default()
        };
        let rows_of = |p: &ControlParams| {
            let mut planner = StepPlanner::new(n);
            planner.reserve_trail(16);
            let (mut u, mut rep) = ([Vec2::zeros(); 3], StepReport::default());
            planner.step(
                &mut DiscLinkModel { range: 0.7 },
                &x,
                &u_ref,
                &measured,
                &[],
                p,
                &mut u,
                &mut rep,
            );
            let pairs: Vec<(usize, usize)> = planner
                .rows()
                .iter()
                .filter(|r| r.kind == RowKind::Connectivity)
                .map(|r| (r.i.min(r.j.unwrap_or(r.i)), r.i.max(r.j.unwrap_or(r.i))))
                .collect();
            (rep, pairs, u)
        };
        let (rep, pairs, u_plain) = rows_of(&base);
        assert_eq!(rep.tree.len(), 2);
        assert_eq!(pairs.len(), 4, "{pairs:?}");
        let missing = [(0, 1), (0, 2), (1, 2)]
            .into_iter()
            .find(|p| !rep.tree.iter().any(|e| (e.a, e.b) == *p))
            .unwrap_or((0, 0));
        let (_, pairs, u) = rows_of(&ControlParams {
            cut_backup: true,
            ..base
        });
        assert_eq!(pairs.len(), 6, "{pairs:?}");
        assert_eq!(pairs.iter().filter(|p| **p == missing).count(), 2);
        // The backup's row holds at the solution: its pair's disc barrier does not fall
        // faster than gamma h allows.
        let d = x[missing.0] - x[missing.1];
        let du = u[missing.0] - u[missing.1];
        let h = 0.49 - d.norm_squared();
        assert!(-2.0 * d.dot(&du) + h >= -1e-6, "{u:?}");
        // Without the backup's rows the task pulls that pair apart faster.
        let du0 = u_plain[missing.0] - u_plain[missing.1];
        assert!(-2.0 * d.dot(&du0) <= -2.0 * d.dot(&du) + 1e-9);
    }

    #[test]
    fn a_local_hold_holds_only_the_ends_of_uncertified_links() {
        // Chain 0 - 1 - 2 - 3 on a 1.0 m disc: 0-1 at 0.5 m (certified), 1-2 at 1.1 m (not),
        // 2-3 at 0.5 m, 3-4 at 0.6 m. Only the ends of 1-2 (robots 1 and 2) are held; the
        // others keep their task's nominal controls.
        let x = [
            Vec2::new(-0.5, 0.0),
            Vec2::new(0.0, 0.0),
            Vec2::new(1.1, 0.0),
            Vec2::new(1.6, 0.0),
            Vec2::new(1.6, 0.6),
        ];
        let u_ref = [Vec2::new(0.0, 0.1); 5];
        let p = ControlParams {
            hold_task_while_uncertified: true,
            hold_local: true,
            fallback_range: 0.0,
            candidate_range: 0.0,
            ..ControlParams::default()
        };
        let n = 5;
        let mut measured = vec![false; n * n];
        for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 4)] {
            measured[a * n + b] = true;
            measured[b * n + a] = true;
        }
        let mut planner = StepPlanner::new(n);
        let mut u = [Vec2::zeros(); 5];
        let mut rep = StepReport::default();
        planner.step(
            &mut DiscLinkModel { range: 1.0 },
            &x,
            &u_ref,
            &measured,
            &[],
            &p,
            &mut u,
            &mut rep,
        );
        assert!(rep.task_held);
        assert_eq!(planner.held[1], Vec2::zeros());
        assert_eq!(planner.held[2], Vec2::zeros());
        for i in [0, 3, 4] {
            assert_eq!(planner.held[i], u_ref[i], "robot {i}");
        }
        // The whole-team hold zeroes everyone.
        let p_team = ControlParams {
            hold_local: false,
            ..p
        };
        planner.step(
            &mut DiscLinkModel { range: 1.0 },
            &x,
            &u_ref,
            &measured,
            &[],
            &p_team,
            &mut u,
            &mut rep,
        );
        assert!(planner.held.iter().all(|h| *h == Vec2::zeros()));
    }

    /// Two robots with a disc link of 1 m, the task pulling robot 1 away; at step 60 the
    /// disc shrinks to 0.7 m. While the link is
    /// certified the planner follows the task and records the trail; once it is not, the
    /// planner walks the trail back (robot 1 toward where it came from, not along the disc's
    /// gradient, which here points straight at robot 0 from a position off the path) with the
    /// safety rows only, until the link is certified again. Oracle: the recorded path itself.
    #[test]
    fn an_uncertified_tree_walks_back_its_certified_trail() {
        let p = ControlParams {
            hold_task_while_uncertified: true,
            retrace: true,
            fallback_range: 0.0,
            candidate_range: 0.0,
            ..ControlParams::default()
        };
        let n = 2;
        let mut measured = vec![false; n * n];
        measured[1] = true;
        measured[2] = true;
        let mut planner = StepPlanner::new(n);
        planner.reserve_trail(256);
        let mut model = DiscLinkModel { range: 1.0 };
        let mut rep = StepReport::default();
        let mut u = [Vec2::zeros(); 2];
        let dt = 0.05;
        // The task: robot 1 moves up and right (a path not along the line to robot 0).
        let u_ref = [Vec2::zeros(), Vec2::new(0.12, 0.16)];
        let mut x = [Vec2::new(0.0, 0.0), Vec2::new(0.5, 0.0)];
        let mut path: Vec<[Vec2; 2]> = vec![];
        let mut first_uncertified = None;
        // The first walk back is checked point by point (later ones chatter at the disc's
        // edge, where the sampled-data CBF leaves h a hair below 0).
        let mut recertified = false;
        for k in 0..200 {
            if k == 60 {
                // The model learns the link is shorter than it thought: the tree loses its
                // certificate where the team stands.
                model.range = 0.7;
            }
            planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
            if !rep.task_held {
                // A certified configuration (the trail keeps a subset of these).
                path.push(x);
                recertified |= first_uncertified.is_some();
            }
            if rep.task_held {
                first_uncertified.get_or_insert(k);
                assert!(rep.retracing, "step {k}: walking back");
                // Only the collision row (none bind at this distance): no connectivity row.
                assert_eq!(rep.rows[2], 2, "the rows are built (reported) ...");
                // ... but the control is the trail's: the team stays within the trail's
                // spacing of its recorded path (both robots), going back along it.
                let next = [x[0] + u[0] * dt, x[1] + u[1] * dt];
                let gap =
                    |c: &[Vec2; 2], q: &[Vec2; 2]| (c[0] - q[0]).norm().max((c[1] - q[1]).norm());
                let nearest = |q: &[Vec2; 2]| {
                    (0..path.len())
                        .min_by(|&a, &b| gap(&path[a], q).total_cmp(&gap(&path[b], q)))
                        .unwrap_or(0)
                };
                let (from, to) = (nearest(&x), nearest(&next));
                let off = gap(&path[to], &next);
                assert!(
                    off <= p.retrace_spacing + 1e-9,
                    "step {k}: off the path by {off}"
                );
                if !recertified {
                    assert!(to <= from, "step {k}: back along the path ({from} -> {to})");
                }
            }
            for i in 0..n {
                x[i] += u[i] * dt;
            }
        }
        let k0 = first_uncertified.expect("the shorter disc is not certified");
        assert_eq!(k0, 60);
        // The team ends on its path, never farther out than the disc allows by more than
        // one step's travel.
        let d = (x[1] - x[0]).norm();
        assert!(d <= 0.7 + p.alpha * dt + 1e-9, "distance {d}");
        let on_path = path
            .iter()
            .map(|q| (q[1] - x[1]).norm().max((q[0] - x[0]).norm()))
            .fold(f64::INFINITY, f64::min);
        assert!(on_path < 0.02, "{on_path}");
        assert!(planner.trail().len() > 1);
        assert!(recertified, "the walk back restores the certificate");
    }

    proptest::proptest! {
        /// The start's contraction shrinks every pairwise distance (to first order, and by
        /// the same factor: d/dt |x_i - x_j| = -s |x_i - x_j| with one s for all pairs) and
        /// no robot exceeds alpha. Oracle: the distances after a small explicit step.
        #[test]
        fn contraction_shrinks_every_distance_by_one_factor(
            pts in proptest::collection::vec((-5.0f64..5.0, -5.0f64..5.0), 2..12),
            k in 0.05f64..3.0,
        ) {
            let x: Vec<Vec2> = pts.iter().map(|&(a, b)| Vec2::new(a, b)).collect();
            let mut u = vec![Vec2::zeros(); x.len()];
            let alpha = 0.2;
            contract(&x, k, alpha, &mut u);
            proptest::prop_assert!(u.iter().all(|v| v.norm() <= alpha + 1e-12));
            let dt = 1e-4;
            let mut rate = None;
            for i in 0..x.len() {
                for j in 0..i {
                    let d0 = (x[i] - x[j]).norm();
                    if d0 < 1e-6 {
                        continue;
                    }
                    let d1 = ((x[i] + u[i] * dt) - (x[j] + u[j] * dt)).norm();
                    let r = (d0 - d1) / (d0 * dt);
                    proptest::prop_assert!(r > 0.0, "pair {i}-{j} grows");
                    let r0 = *rate.get_or_insert(r);
                    proptest::prop_assert!((r - r0).abs() <= 1e-6 * r0.max(1.0), "{r} vs {r0}");
                }
            }
        }
    }

    /// Two robots driven at each other at full speed while the planner sees their positions
    /// `delay` steps late (the controller's state age). Without the latency the collision row
    /// stops them on stale positions and the true distance falls below R_s; with
    /// `set_latency(delay dt)` the true distance stays above R_s. Oracle: the true positions.
    #[test]
    fn latency_inflation_keeps_the_true_distance_above_r_s() {
        let p = ControlParams {
            gamma: 20.0,
            fallback_range: 0.0,
            candidate_range: 0.0,
            ..ControlParams::default()
        };
        let n = 2;
        let measured = vec![false; n * n];
        let dt = 0.05;
        let delay = 4;
        let run = |latency: f64| {
            let mut planner = StepPlanner::new(n);
            planner.set_latency(latency);
            let mut rep = StepReport::default();
            let mut u = [Vec2::zeros(); 2];
            let mut x = [Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0)];
            let mut seen = vec![x; delay + 1];
            let mut d_min = f64::INFINITY;
            for k in 0..100 {
                let stale = seen[k % (delay + 1)];
                let u_ref = [
                    goal_seeking(stale[0], Vec2::new(2.0, 0.0), 1.0, p.alpha),
                    goal_seeking(stale[1], Vec2::new(-1.0, 0.0), 1.0, p.alpha),
                ];
                let mut model = DiscLinkModel { range: 10.0 };
                planner.step(
                    &mut model,
                    &stale,
                    &u_ref,
                    &measured,
                    &[],
                    &p,
                    &mut u,
                    &mut rep,
                );
                for i in 0..n {
                    x[i] += u[i] * dt;
                }
                // Positions measured now reach the planner `delay` steps later.
                seen[k % (delay + 1)] = x;
                d_min = d_min.min((x[0] - x[1]).norm());
            }
            d_min
        };
        let tau = delay as f64 * dt;
        let without = run(0.0);
        let with = run(tau);
        assert!(without < p.r_s - 0.01, "stale positions alone: {without}");
        assert!(with >= p.r_s - 1e-6, "with the latency: {with}");
        // Not more conservative than the bound needs: within 2 alpha tau of R_s.
        assert!(with <= p.r_s + 2.0 * p.alpha * tau + 0.02, "{with}");
    }

    /// Robot 1 falls silent between robot 0 and robot 0's goal. The others (0, 2, 3) keep
    /// a tree among themselves, robot 1 gets u = 0 and is never in the tree, robot 0 keeps
    /// R_s + reach from robot 1's last position while it drives toward its goal behind it,
    /// and every link of the tree of the three stays within the disc. Oracles: the positions
    /// (a physical invariant) and the disc distances.
    #[test]
    fn an_absent_robot_is_an_obstacle_and_the_others_go_on() {
        let p = ControlParams {
            hold_task_while_uncertified: true,
            retrace: true,
            fallback_range: 0.0,
            candidate_range: 2.0,
            ..ControlParams::default()
        };
        let n = 4;
        let measured = vec![false; n * n];
        let mut x = [
            Vec2::new(0.0, 0.0),
            Vec2::new(0.6, 0.02),
            Vec2::new(-0.5, 0.3),
            Vec2::new(-0.5, -0.3),
        ];
        let goals = [
            Vec2::new(1.5, 0.0),
            Vec2::new(0.6, 2.0),
            Vec2::new(-0.2, 0.8),
            Vec2::new(-0.2, -0.8),
        ];
        let mut planner = StepPlanner::new(n);
        planner.reserve_trail(1024);
        let reach = [0.0, 0.05, 0.0, 0.0];
        planner.set_active(&[true, false, true, true], &reach);
        let mut model = DiscLinkModel { range: 1.2 };
        let mut rep = StepReport::default();
        let mut u = [Vec2::zeros(); 4];
        let dt = 0.05;
        let x1 = x[1];
        let start0 = (x[0] - goals[0]).norm();
        for k in 0..300 {
            let u_ref: Vec<Vec2> = (0..n)
                .map(|i| goal_seeking(x[i], goals[i], 1.0, p.alpha))
                .collect();
            planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
            assert_eq!(u[1], Vec2::zeros(), "step {k}");
            assert!(rep.spanning, "step {k}: the three keep a tree");
            assert_eq!(rep.tree.len(), 2, "step {k}");
            assert!(rep.tree.iter().all(|e| e.a != 1 && e.b != 1), "step {k}");
            for i in 0..n {
                x[i] += u[i] * dt;
            }
            let d01 = (x[0] - x1).norm();
            assert!(d01 >= p.r_s + reach[1] - 2e-3, "step {k}: {d01}");
            for e in &rep.tree {
                let d = (x[e.a] - x[e.b]).norm();
                assert!(
                    d <= 1.2 + 2e-3,
                    "step {k}: tree link {}-{} at {d}",
                    e.a,
                    e.b
                );
            }
        }
        assert_eq!(x[1], x1);
        assert!(
            (x[0] - goals[0]).norm() < start0 - 0.1,
            "robot 0 made progress"
        );
        // Back in the team: robot 1 is in the tree again once certified.
        planner.set_active(&[true; 4], &[0.0; 4]);
        let u_ref = [Vec2::zeros(); 4];
        planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
        assert_eq!(rep.tree.len(), 3);
    }

    #[test]
    fn holding_the_task_leaves_only_the_restoration() {
        // Two robots 1.1 m apart, disc 1.0 m (h < 0), the task pulls them apart. Held: the
        // control is the minimum-norm point of the connectivity row a.u >= c, u = c a/|a|^2
        // with a = (-2d, 2d), c = -gamma h (closed form). Not held: the task moves them.
        let x = [Vec2::new(0.0, 0.0), Vec2::new(1.1, 0.0)];
        let u_ref = [Vec2::new(-0.1, 0.05), Vec2::new(0.1, 0.0)];
        let d = x[0] - x[1];
        let h = 1.0 - d.norm_squared();
        // A band of 10 * |h| scales the task by 1 - 0.1 = 0.9: the controls stay near the
        // task's (checked against the unheld solution below).
        let mut unheld = [Vec2::zeros(); 2];
        for (hold, band) in [(true, 0.0), (false, 0.0), (true, 10.0 * h.abs())] {
            let p = ControlParams {
                hold_task_while_uncertified: hold,
                hold_band: band,
                fallback_range: 0.0,
                ..ControlParams::default()
            };
            let mut planner = StepPlanner::new(2);
            let mut u = [Vec2::zeros(); 2];
            let mut rep = StepReport::default();
            let mut model = DiscLinkModel { range: 1.0 };
            planner.step(
                &mut model,
                &x,
                &u_ref,
                &[false, true, true, false],
                &[],
                &p,
                &mut u,
                &mut rep,
            );
            assert_eq!(rep.task_held, hold);
            let c = -p.gamma * h;
            let (a0, a1) = (-2.0 * d, 2.0 * d);
            let s = c / (a0.norm_squared() + a1.norm_squared());
            let (w0, w1) = (s * a0, s * a1);
            let err = (u[0] - w0).norm() + (u[1] - w1).norm();
            if hold && band > 0.0 {
                // Scaled task 0.9 u_ref: between the held and the unheld solution, near the
                // unheld one.
                let to_unheld = (u[0] - unheld[0]).norm() + (u[1] - unheld[1]).norm();
                assert!(to_unheld < 0.2 * err, "{u:?}: {to_unheld} vs {err}");
            } else if hold {
                assert!(err < 1e-5, "{u:?} vs {w0:?} {w1:?}");
            } else {
                unheld = u;
                assert!(err > 1e-2, "the task's controls were ignored: {u:?}");
                // The row still holds.
                assert!(a0.dot(&u[0]) + a1.dot(&u[1]) >= c - 1e-6);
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
