//! A prototype of the controller-step change this benchmark recommends for dcm-core (it is
//! **not** used by the daemons; it exists to measure the expected effect of the change):
//!
//! 1. **Exact h only where safety needs it.** The connectivity rows use the exact posterior
//!    (mu, sigma^2 and both gradients over the whole active set) of the 2 (N - 1) directed
//!    links of the chosen tree — nothing else is evaluated exactly.
//! 2. **Level-3 exact evaluation.** Those links are evaluated in one batch with faer's blocked
//!    triangular solves (`solve_lower/upper_triangular_in_place`, runtime SIMD dispatch) on a
//!    column-major copy of L made once per snapshot ([`DenseGp::load`]), instead of the
//!    packed row-major loops of `gp_view` (compiled for baseline x86-64, no FMA).
//! 3. **Cheap weights for the other candidate edges.** Candidate pairs are the measured ones,
//!    the previous tree and the pairs closer than `cand_range`; their weights and certified
//!    class come from a local GP on the `m` nearest active points (in R^4) of each directed
//!    link (a Vecchia-style approximation, O(m^3) per link, independent of Q).
//! 4. **Verify the tree, not the graph.** After each MST the tree links are evaluated exactly;
//!    an edge whose exact class (certified or not) differs from its approximate class gets its
//!    exact weight and the MST is recomputed, until the tree is stable (at most
//!    `max_rounds`). Edges evaluated exactly keep their exact weights. The final tree is a
//!    minimum spanning tree of the weights known at the end of the tick.
//! 5. **QP infeasibility pre-check.** A connectivity row `a_i.u_i + a_j.u_j >= c` with
//!    `alpha (|a_i| + |a_j|) < c` cannot hold under the speed bound; then the hard QP is
//!    certainly infeasible and the relaxed QP is solved directly (one solve instead of two).
//!
//! The safety rows (collision, obstacle, and both directions of every tree edge) are those of
//! [`dcm_core::step::StepPlanner`] with the exact h and gradient.

use std::time::Instant;

use dcm_core::Vec2;
use dcm_core::cbf::{CbfRow, RowKind, collision_row, connectivity_row, link_margin, obstacle_row};
use dcm_core::gp::{GpInput, Posterior};
use dcm_core::gp_view::PackedGp;
use dcm_core::graph::{Edge, UnionFind, minimum_spanning_tree};
use dcm_core::link::{BarrierForm, LinkEval, LinkQuery, barrier_eval, link_input};
use dcm_core::prior::PriorMean;
use dcm_core::qp::{QpOutcome, solve, solve_relaxed};
use dcm_core::step::{ControlParams, UNCERTIFIED_PENALTY};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, Par};

/// Largest local subset.
pub const MAX_LOCAL: usize = 32;

/// A snapshot unpacked for Level-3 evaluation: L^T column-major (each column a contiguous copy
/// of a packed row of L), the labels y = L L^T alpha and the per-point noise
/// diag(L L^T) - sigma_f^2 (for the local GPs).
pub struct DenseGp {
    x: Vec<GpInput>,
    alpha: Vec<f64>,
    y: Vec<f64>,
    noise: Vec<f64>,
    u: Mat<f64>,
    q: usize,
    sf2: f64,
    inv_l2: f64,
    batch: Mat<f64>,
    kstar: Mat<f64>,
    generation: u64,
}

impl DenseGp {
    /// Scratch for up to `max_points` points and `max_batch` exact queries per call.
    pub fn new(max_points: usize, max_batch: usize) -> Self {
        Self {
            x: Vec::with_capacity(max_points),
            alpha: Vec::with_capacity(max_points),
            y: vec![0.0; max_points],
            noise: vec![0.0; max_points],
            u: Mat::zeros(max_points, max_points),
            q: 0,
            sf2: 1.0,
            inv_l2: 1.0,
            batch: Mat::zeros(max_points, max_batch.max(1)),
            kstar: Mat::zeros(max_points, max_batch.max(1)),
            generation: 0,
        }
    }

    /// Incremented by every [`DenseGp::load`].
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.q
    }

    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.q == 0
    }

    /// Copies a (validated) snapshot: O(Q^2), once per new snapshot.
    pub fn load(&mut self, gp: &PackedGp<'_>) {
        let q = gp.x.len();
        assert!(q <= self.u.nrows(), "snapshot larger than the scratch");
        self.q = q;
        self.generation += 1;
        self.sf2 = gp.sigma_f * gp.sigma_f;
        self.inv_l2 = 1.0 / (gp.length * gp.length);
        self.x.clear();
        self.x.extend_from_slice(gp.x);
        self.alpha.clear();
        self.alpha.extend_from_slice(gp.alpha);
        // `u` holds U = L^T column-major: column i is packed row i of L (a contiguous copy).
        for i in 0..q {
            let row = &gp.chol[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
            let col = self
                .u
                .col_mut(i)
                .try_as_col_major_mut()
                .expect("contiguous column");
            let dst = &mut col.as_slice_mut()[..=i];
            dst.copy_from_slice(row);
            self.noise[i] = (row.iter().map(|v| v * v).sum::<f64>() - self.sf2).max(1e-9);
        }
        // y = L (L^T alpha) = U^T (U alpha): column axpys, then column dot products.
        let mut t = vec![0.0; q];
        for i in 0..q {
            let col = self.u.col(i).try_as_col_major().expect("contiguous column");
            let a = self.alpha[i];
            for (tj, uj) in t.iter_mut().zip(&col.as_slice()[..=i]) {
                *tj += uj * a;
            }
        }
        for i in 0..q {
            let col = self.u.col(i).try_as_col_major().expect("contiguous column");
            self.y[i] = col.as_slice()[..=i]
                .iter()
                .zip(&t)
                .map(|(a, b)| a * b)
                .sum();
        }
    }

    fn kern(&self, a: &GpInput, b: &GpInput) -> f64 {
        self.sf2 * (-0.5 * dist2(a, b) * self.inv_l2).exp()
    }

    /// Exact posterior of `queries` (one blocked solve per `batch` columns).
    pub fn exact(&mut self, queries: &[GpInput], out: &mut [Posterior]) {
        let q = self.q;
        let cap = self.batch.ncols();
        if q == 0 {
            for o in out.iter_mut() {
                *o = Posterior {
                    var: self.sf2,
                    ..Posterior::default()
                };
            }
            return;
        }
        for (qc, oc) in queries.chunks(cap).zip(out.chunks_mut(cap)) {
            let m = qc.len();
            for (c, xs) in qc.iter().enumerate() {
                let mut mean = 0.0;
                let mut dmean = [0.0; 4];
                for i in 0..q {
                    let xi = &self.x[i];
                    let ki = self.sf2 * (-0.5 * dist2(xi, xs) * self.inv_l2).exp();
                    self.batch[(i, c)] = ki;
                    self.kstar[(i, c)] = ki;
                    let w = ki * self.alpha[i];
                    mean += w;
                    for d in 0..4 {
                        dmean[d] += w * (xi[d] - xs[d]) * self.inv_l2;
                    }
                }
                oc[c].mean = mean;
                oc[c].dmean = dmean;
            }
            let uq = self.u.as_ref().submatrix(0, 0, q, q);
            let mut v = self.batch.as_mut().submatrix_mut(0, 0, q, m);
            solve_lower_triangular_in_place(uq.transpose(), v.as_mut(), Par::Seq);
            for (c, o) in oc.iter_mut().enumerate() {
                let col = v.as_ref().col(c);
                let mut ss = 0.0;
                for i in 0..q {
                    ss += col[i] * col[i];
                }
                o.var = (self.sf2 - ss).max(0.0);
            }
            solve_upper_triangular_in_place(uq, v.as_mut(), Par::Seq);
            for (c, (xs, o)) in qc.iter().zip(oc.iter_mut()).enumerate() {
                let mut dvar = [0.0; 4];
                for i in 0..q {
                    let xi = &self.x[i];
                    let ki = self.kstar[(i, c)];
                    let w = -2.0 * v[(i, c)] * ki * self.inv_l2;
                    for d in 0..4 {
                        dvar[d] += w * (xi[d] - xs[d]);
                    }
                }
                o.dvar = dvar;
            }
        }
    }

    /// Posterior of the local GP on the points `idx` (at most [`MAX_LOCAL`]): the exact GP of
    /// that subset (its variance is never below the full GP's).
    pub fn local(&self, xs: &GpInput, idx: &[usize]) -> Posterior {
        let m = idx.len().min(MAX_LOCAL);
        if m == 0 {
            return Posterior {
                var: self.sf2,
                ..Posterior::default()
            };
        }
        let mut a = [0.0f64; MAX_LOCAL * MAX_LOCAL];
        let mut k = [0.0f64; MAX_LOCAL];
        for r in 0..m {
            let xr = &self.x[idx[r]];
            k[r] = self.kern(xr, xs);
            for c in 0..r {
                let v = self.kern(xr, &self.x[idx[c]]);
                a[r * MAX_LOCAL + c] = v;
            }
            a[r * MAX_LOCAL + r] = self.sf2 + self.noise[idx[r]];
        }
        // In-place Cholesky of the lower triangle.
        for j in 0..m {
            let mut d = a[j * MAX_LOCAL + j];
            for t in 0..j {
                d -= a[j * MAX_LOCAL + t] * a[j * MAX_LOCAL + t];
            }
            let d = d.max(1e-12).sqrt();
            a[j * MAX_LOCAL + j] = d;
            for r in j + 1..m {
                let mut s = a[r * MAX_LOCAL + j];
                for t in 0..j {
                    s -= a[r * MAX_LOCAL + t] * a[j * MAX_LOCAL + t];
                }
                a[r * MAX_LOCAL + j] = s / d;
            }
        }
        let fwd = |b: &mut [f64; MAX_LOCAL]| {
            for r in 0..m {
                let mut s = b[r];
                for t in 0..r {
                    s -= a[r * MAX_LOCAL + t] * b[t];
                }
                b[r] = s / a[r * MAX_LOCAL + r];
            }
        };
        let bwd = |b: &mut [f64; MAX_LOCAL]| {
            for r in (0..m).rev() {
                let mut s = b[r];
                for t in r + 1..m {
                    s -= a[t * MAX_LOCAL + r] * b[t];
                }
                b[r] = s / a[r * MAX_LOCAL + r];
            }
        };
        let mut w = [0.0f64; MAX_LOCAL];
        for r in 0..m {
            w[r] = self.y[idx[r]];
        }
        fwd(&mut w);
        bwd(&mut w);
        let mut v = k;
        fwd(&mut v);
        let mut ss = 0.0;
        for vr in v.iter().take(m) {
            ss += vr * vr;
        }
        let mut beta = v;
        bwd(&mut beta);
        let mut p = Posterior {
            var: (self.sf2 - ss).max(0.0),
            ..Posterior::default()
        };
        for r in 0..m {
            let xr = &self.x[idx[r]];
            let wm = k[r] * w[r] * self.inv_l2;
            let wv = -2.0 * beta[r] * k[r] * self.inv_l2;
            p.mean += k[r] * w[r];
            for d in 0..4 {
                p.dmean[d] += wm * (xr[d] - xs[d]);
                p.dvar[d] += wv * (xr[d] - xs[d]);
            }
        }
        p
    }

    /// The indices of the `m` points nearest to `xs` (R^4) among `pool`, into `out`.
    pub fn nearest(&self, xs: &GpInput, pool: &[usize], m: usize, out: &mut Vec<usize>) {
        let m = m.min(MAX_LOCAL);
        let mut best: [(f64, usize); MAX_LOCAL] = [(f64::INFINITY, 0); MAX_LOCAL];
        let mut len = 0usize;
        for &i in pool {
            let d = dist2(&self.x[i], xs);
            if len < m {
                best[len] = (d, i);
                len += 1;
                let mut k = len - 1;
                while k > 0 && best[k - 1].0 > best[k].0 {
                    best.swap(k - 1, k);
                    k -= 1;
                }
            } else if d < best[m - 1].0 {
                best[m - 1] = (d, i);
                let mut k = m - 1;
                while k > 0 && best[k - 1].0 > best[k].0 {
                    best.swap(k - 1, k);
                    k -= 1;
                }
            }
        }
        out.clear();
        out.extend(best[..len].iter().map(|b| b.1));
    }

    /// Indices of the points whose transmitter lies within `r` of `p` (into `out`).
    pub fn tx_near(&self, p: Vec2, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let r2 = r * r;
        for (i, x) in self.x.iter().enumerate() {
            let (dx, dy) = (x[0] - p.x, x[1] - p.y);
            if dx * dx + dy * dy <= r2 {
                out.push(i);
            }
        }
    }
}

#[inline]
fn dist2(a: &GpInput, b: &GpInput) -> f64 {
    let d0 = a[0] - b[0];
    let d1 = a[1] - b[1];
    let d2 = a[2] - b[2];
    let d3 = a[3] - b[3];
    d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
}

/// Settings of the prototype.
#[derive(Debug, Clone, Copy)]
pub struct ProposalParams {
    /// Pairs closer than this (m) are candidates even when not measured (MCCST's R_c).
    pub cand_range: f64,
    /// Points of each local GP.
    pub local_points: usize,
    /// Points whose transmitter is farther than this (m) from the link's transmitter are not
    /// searched for the local GP.
    pub local_radius: f64,
    /// Most MST / verification rounds per tick.
    pub max_rounds: usize,
    /// A link's local subset is searched again when its ends moved this far (m, in R^4)
    /// since the last search, or when a new snapshot arrived.
    pub refresh_dist: f64,
    /// The local GP's standard deviation is scaled by this in the approximate classes and
    /// weights (< 1: optimistic). The tree's exact verification corrects approximate
    /// "certified" classes that are wrong, but never sees an edge wrongly classed
    /// "uncertified" (the MST avoids it), so the approximation should err optimistic.
    pub optimism: f64,
}

impl Default for ProposalParams {
    fn default() -> Self {
        Self {
            cand_range: 1.2,
            local_points: 16,
            local_radius: 1.0,
            max_rounds: 4,
            refresh_dist: 0.03,
            optimism: 1.0,
        }
    }
}

/// Stage times of one prototype step (s) and counters.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProposalTimes {
    /// Candidate selection and local GPs (weights).
    pub weights: f64,
    /// Exact evaluation of tree links (all rounds).
    pub exact: f64,
    /// MSTs (all rounds).
    pub tree: f64,
    /// Rows and QP.
    pub qp: f64,
    /// Candidate pairs.
    pub candidates: usize,
    /// Directed links evaluated exactly.
    pub exact_links: usize,
    /// MST rounds.
    pub rounds: usize,
    /// Tree edges whose approximate class was wrong (corrected by the exact evaluation).
    pub corrected: usize,
    /// Ticks where the pre-check skipped the hard QP.
    pub precheck_infeasible: bool,
}

/// The local subset of one directed link, kept while the link's ends move little.
#[derive(Debug, Clone, Copy)]
struct LocalSubset {
    generation: u64,
    at: GpInput,
    idx: [usize; MAX_LOCAL],
    len: usize,
}

/// The prototype planner (see the module docs).
pub struct ProposalPlanner {
    n: usize,
    params: ProposalParams,
    pairs: Vec<(usize, usize)>,
    local_h: Vec<[LinkEval; 2]>,
    exact_h: Vec<Option<[LinkEval; 2]>>,
    edges: Vec<Edge>,
    uf: UnionFind,
    tree: Vec<Edge>,
    prev_tree: Vec<bool>,
    pair_index: Vec<usize>,
    pool: Vec<Vec<usize>>,
    pool_ready: Vec<bool>,
    subsets: Vec<Option<LocalSubset>>,
    idx: Vec<usize>,
    rows: Vec<CbfRow>,
    queries: Vec<GpInput>,
    lq: Vec<LinkQuery>,
    post: Vec<Posterior>,
    pending: Vec<usize>,
    /// The last step's rows (for the QP-alone benchmark).
    pub last_rows: Vec<CbfRow>,
}

impl ProposalPlanner {
    /// A planner for `n` robots.
    pub fn new(n: usize, params: ProposalParams) -> Self {
        Self {
            n,
            params,
            pairs: vec![],
            local_h: vec![],
            exact_h: vec![],
            edges: vec![],
            uf: UnionFind::default(),
            tree: Vec::with_capacity(n),
            prev_tree: vec![false; n * n],
            pair_index: vec![usize::MAX; n * n],
            pool: vec![vec![]; n],
            pool_ready: vec![false; n],
            subsets: vec![None; n * n],
            idx: Vec::with_capacity(MAX_LOCAL),
            rows: vec![],
            queries: vec![],
            lq: vec![],
            post: vec![],
            pending: vec![],
            last_rows: vec![],
        }
    }

    /// The tree of the last step.
    pub fn tree(&self) -> &[Edge] {
        &self.tree
    }

    fn weight(e: &[LinkEval; 2], i: usize, j: usize, u_ref: &[Vec2], gamma: f64) -> f64 {
        let certified = e[0].h >= 0.0 && e[1].h >= 0.0;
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

    /// One step; `measured` as in `StepPlanner::step`. Returns the outcome, the slack and the
    /// rows' counts; writes `u`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        gp: &mut DenseGp,
        form: &BarrierForm,
        x: &[Vec2],
        u_ref: &[Vec2],
        measured: &[bool],
        obstacles: &[Vec2],
        p: &ControlParams,
        u: &mut [Vec2],
    ) -> (QpOutcome, f64, [usize; 3], ProposalTimes) {
        let n = self.n;
        let prior = (PriorMean::None, 0.0);
        let mut times = ProposalTimes::default();
        let t0 = Instant::now();
        // Candidates and their approximate (local-GP) links.
        self.pairs.clear();
        for i in 0..n {
            for j in i + 1..n {
                self.pair_index[i * n + j] = usize::MAX;
                if measured[i * n + j]
                    || self.prev_tree[i * n + j]
                    || (x[i] - x[j]).norm() <= self.params.cand_range
                {
                    self.pair_index[i * n + j] = self.pairs.len();
                    self.pairs.push((i, j));
                }
            }
        }
        self.pool_ready.fill(false);
        self.local_h.clear();
        self.exact_h.clear();
        self.edges.clear();
        let r2 = self.params.refresh_dist * self.params.refresh_dist;
        for &(i, j) in &self.pairs {
            let mut e = [LinkEval::default(); 2];
            for (k, (a, b)) in [(i, j), (j, i)].into_iter().enumerate() {
                let q = LinkQuery { tx: x[a], rx: x[b] };
                let xs = link_input(q.tx, q.rx);
                let slot = &mut self.subsets[a * n + b];
                let fresh = slot
                    .is_some_and(|s| s.generation == gp.generation() && dist2(&s.at, &xs) <= r2);
                if !fresh {
                    if !self.pool_ready[a] {
                        gp.tx_near(x[a], self.params.local_radius, &mut self.pool[a]);
                        self.pool_ready[a] = true;
                    }
                    gp.nearest(&xs, &self.pool[a], self.params.local_points, &mut self.idx);
                    let mut idx = [0usize; MAX_LOCAL];
                    idx[..self.idx.len()].copy_from_slice(&self.idx);
                    *slot = Some(LocalSubset {
                        generation: gp.generation(),
                        at: xs,
                        idx,
                        len: self.idx.len(),
                    });
                }
                let sub = slot.expect("set above");
                let mut post = gp.local(&xs, &sub.idx[..sub.len]);
                let k2 = self.params.optimism * self.params.optimism;
                post.var *= k2;
                for d in post.dvar.iter_mut() {
                    *d *= k2;
                }
                e[k] = barrier_eval(form, &prior, &q, &post);
            }
            self.local_h.push(e);
            self.exact_h.push(None);
            self.edges.push(Edge {
                a: i,
                b: j,
                w: Self::weight(&e, i, j, u_ref, p.gamma),
            });
        }
        times.candidates = self.pairs.len();
        let t1 = Instant::now();
        times.weights = (t1 - t0).as_secs_f64();

        // MST, verify the tree exactly, repeat while an exact class disagrees.
        let mut spanning = false;
        for round in 0..self.params.max_rounds.max(1) {
            let ta = Instant::now();
            // Sorting reorders `edges`: rebuild from the current weights each round.
            spanning = minimum_spanning_tree(n, &mut self.edges, &mut self.uf, &mut self.tree);
            times.tree += ta.elapsed().as_secs_f64();
            times.rounds = round + 1;
            let tb = Instant::now();
            self.pending.clear();
            for e in &self.tree {
                let k = self.pair_index[e.a * n + e.b];
                if self.exact_h[k].is_none() {
                    self.pending.push(k);
                }
            }
            if self.pending.is_empty() {
                times.exact += tb.elapsed().as_secs_f64();
                break;
            }
            self.queries.clear();
            self.lq.clear();
            for &k in &self.pending {
                let (i, j) = self.pairs[k];
                for (a, b) in [(i, j), (j, i)] {
                    self.lq.push(LinkQuery { tx: x[a], rx: x[b] });
                    self.queries.push(link_input(x[a], x[b]));
                }
            }
            self.post.clear();
            self.post.resize(self.queries.len(), Posterior::default());
            gp.exact(&self.queries, &mut self.post);
            times.exact_links += self.queries.len();
            let mut changed = false;
            for (t, &k) in self.pending.iter().enumerate() {
                let e = [
                    barrier_eval(form, &prior, &self.lq[2 * t], &self.post[2 * t]),
                    barrier_eval(form, &prior, &self.lq[2 * t + 1], &self.post[2 * t + 1]),
                ];
                let approx = self.local_h[k];
                let cert = |v: &[LinkEval; 2]| v[0].h >= 0.0 && v[1].h >= 0.0;
                if cert(&e) != cert(&approx) {
                    changed = true;
                    times.corrected += 1;
                }
                self.exact_h[k] = Some(e);
            }
            times.exact += tb.elapsed().as_secs_f64();
            if !changed {
                break;
            }
            // Exact weights for the edges evaluated so far.
            for ed in self.edges.iter_mut() {
                let k = self.pair_index[ed.a * n + ed.b];
                if let Some(e) = &self.exact_h[k] {
                    ed.w = Self::weight(e, ed.a, ed.b, u_ref, p.gamma);
                }
            }
            if round + 1 == self.params.max_rounds.max(1) {
                // Last round: the tree stays; make sure every tree edge is exact.
                let tb = Instant::now();
                let ta = Instant::now();
                minimum_spanning_tree(n, &mut self.edges, &mut self.uf, &mut self.tree);
                times.tree += ta.elapsed().as_secs_f64();
                self.ensure_exact(gp, form, x, &mut times);
                times.exact += tb.elapsed().as_secs_f64();
            }
        }
        let _ = spanning;
        self.prev_tree.fill(false);
        for e in &self.tree {
            self.prev_tree[e.a * n + e.b] = true;
        }
        let t2 = Instant::now();

        // Rows as StepPlanner builds them, with the exact links of the tree.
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
        let mut infeasible = false;
        for e in &self.tree {
            let k = self.pair_index[e.a * n + e.b];
            let ex = self.exact_h[k].expect("tree links are evaluated exactly");
            for (r, (a, b)) in [(e.a, e.b), (e.b, e.a)].into_iter().enumerate() {
                let row = connectivity_row(a, b, &ex[r], p.gamma);
                infeasible |= p.alpha * (row.a_i.norm() + row.a_j.norm()) < row.rhs - 1e-9;
                self.rows.push(row);
                counts[2] += 1;
            }
            if p.fallback_range > 0.0 && (ex[0].h < 0.0 || ex[1].h < 0.0) {
                let d = x[e.a] - x[e.b];
                let hd = p.fallback_range * p.fallback_range - d.norm_squared();
                if hd < 0.0 {
                    let disc = LinkEval {
                        h: hd,
                        grad_tx: -2.0 * d,
                        grad_rx: 2.0 * d,
                    };
                    let row = connectivity_row(e.a, e.b, &disc, p.gamma);
                    infeasible |= p.alpha * (row.a_i.norm() + row.a_j.norm()) < row.rhs - 1e-9;
                    self.rows.push(row);
                    counts[2] += 1;
                }
            }
        }
        times.precheck_infeasible = infeasible;
        let (outcome, slack) = if infeasible {
            match solve_relaxed(u_ref, &self.rows, p.alpha, &p.qp, u) {
                (QpOutcome::Recovered, t) => (QpOutcome::Recovered, t),
                other => other,
            }
        } else {
            solve(u_ref, &self.rows, p.alpha, &p.qp, u)
        };
        times.qp = t2.elapsed().as_secs_f64();
        self.last_rows.clone_from(&self.rows);
        debug_assert!(
            self.rows
                .iter()
                .all(|r| r.kind != RowKind::Connectivity || r.j.is_some())
        );
        (outcome, slack, counts, times)
    }

    fn ensure_exact(
        &mut self,
        gp: &mut DenseGp,
        form: &BarrierForm,
        x: &[Vec2],
        times: &mut ProposalTimes,
    ) {
        let n = self.n;
        let prior = (PriorMean::None, 0.0);
        self.pending.clear();
        for e in &self.tree {
            let k = self.pair_index[e.a * n + e.b];
            if self.exact_h[k].is_none() {
                self.pending.push(k);
            }
        }
        if self.pending.is_empty() {
            return;
        }
        self.queries.clear();
        self.lq.clear();
        for &k in &self.pending {
            let (i, j) = self.pairs[k];
            for (a, b) in [(i, j), (j, i)] {
                self.lq.push(LinkQuery { tx: x[a], rx: x[b] });
                self.queries.push(link_input(x[a], x[b]));
            }
        }
        self.post.clear();
        self.post.resize(self.queries.len(), Posterior::default());
        gp.exact(&self.queries, &mut self.post);
        times.exact_links += self.queries.len();
        for (t, &k) in self.pending.iter().enumerate() {
            self.exact_h[k] = Some([
                barrier_eval(form, &prior, &self.lq[2 * t], &self.post[2 * t]),
                barrier_eval(form, &prior, &self.lq[2 * t + 1], &self.post[2 * t + 1]),
            ]);
        }
    }
}

/// StepPlanner's row filter (see `dcm_core::step`): false when the row holds for every
/// admissible control.
fn can_bind(d: Vec2, r: f64, reach: f64) -> bool {
    let dn = d.norm();
    dn * dn - r * r < reach * dn
}

/// [`dcm_core::link::LinkModel`] over a [`DenseGp`]: the exact posterior of every query
/// through the blocked solves — the lossless half of the recommended change, usable by the
/// unchanged `StepPlanner` (which evaluates every pair).
pub struct DenseLinkModel<'a> {
    /// The unpacked snapshot.
    pub gp: &'a mut DenseGp,
    /// Barrier form.
    pub form: BarrierForm,
    inputs: Vec<GpInput>,
    post: Vec<Posterior>,
}

impl<'a> DenseLinkModel<'a> {
    /// Binds `gp` with `form`.
    pub fn new(gp: &'a mut DenseGp, form: BarrierForm) -> Self {
        Self {
            gp,
            form,
            inputs: vec![],
            post: vec![],
        }
    }
}

impl dcm_core::link::LinkModel for DenseLinkModel<'_> {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let prior = (PriorMean::None, 0.0);
        self.inputs.clear();
        self.inputs
            .extend(queries.iter().map(|q| link_input(q.tx, q.rx)));
        self.post.clear();
        self.post.resize(queries.len(), Posterior::default());
        self.gp.exact(&self.inputs, &mut self.post);
        for ((o, p), q) in out.iter_mut().zip(&self.post).zip(queries) {
            *o = barrier_eval(&self.form, &prior, q, p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_core::gp::{GpParams, OnlineGp};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn dense_exact_equals_the_packed_view_and_local_variance_is_an_upper_bound() {
        let mut gp = OnlineGp::new(
            GpParams {
                budget: 200,
                ..GpParams::default()
            },
            8,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..150 {
            let x = [
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
            ];
            gp.add(x, x[0] - x[3] + rng.random_range(-1.0..1.0))
                .unwrap();
        }
        let mut chol = vec![];
        gp.export_packed(&mut chol);
        let alpha = gp.alpha().to_vec();
        let view = PackedGp {
            x: gp.inputs(),
            alpha: &alpha,
            chol: &chol,
            sigma_f: gp.params().sigma_f,
            length: gp.params().length,
        };
        let mut dense = DenseGp::new(200, 4);
        dense.load(&view);
        let qs: Vec<GpInput> = (0..7)
            .map(|_| {
                [
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                ]
            })
            .collect();
        let mut a = vec![Posterior::default(); qs.len()];
        let mut scratch = vec![0.0; view.scratch_len(qs.len())];
        view.posterior_batch(&qs, &mut scratch, &mut a);
        let mut b = vec![Posterior::default(); qs.len()];
        dense.exact(&qs, &mut b);
        let all: Vec<usize> = (0..gp.len()).collect();
        let mut idx = vec![];
        for ((pa, pb), xs) in a.iter().zip(&b).zip(&qs) {
            assert!((pa.mean - pb.mean).abs() < 1e-8 && (pa.var - pb.var).abs() < 1e-8);
            for d in 0..4 {
                assert!((pa.dmean[d] - pb.dmean[d]).abs() < 1e-8);
                assert!((pa.dvar[d] - pb.dvar[d]).abs() < 1e-8);
            }
            dense.nearest(xs, &all, 16, &mut idx);
            assert_eq!(idx.len(), 16);
            let loc = dense.local(xs, &idx);
            assert!(loc.var >= pa.var - 1e-9, "{} < {}", loc.var, pa.var);
        }
        // y was recovered from alpha.
        for (yi, li) in dense.y.iter().zip(gp.labels()) {
            assert!((yi - li).abs() < 1e-8);
        }
    }
}
