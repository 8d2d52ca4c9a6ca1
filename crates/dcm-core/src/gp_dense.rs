//! The controller's evaluation layout of a published GP snapshot, and the link model built on
//! it.
//!
//! A snapshot ([`PackedGp`]: inputs X, alpha = K^{-1} y, L packed row-major) is copied once
//! into [`DenseGp`] (O(Q^2), when a new snapshot arrives): U = L^T column-major, so the
//! triangular solves of the posterior (eq. h_sigma) and of its gradient (eq. gp_derivate)
//! run as faer's blocked Level-3 solves over all queries of a batch at once; the labels
//! y = L L^T alpha and the per-point noise diag(L L^T) - sigma_f^2 are recovered for the local
//! approximation; the transmitter positions are indexed on a grid.
//!
//! Two evaluations:
//! - [`DenseGp::exact`]: the exact posterior over the whole active set (the same numbers as
//!   [`crate::gp::OnlineGp::posterior_batch`], checked by a test). Every connectivity row of
//!   the QP uses it.
//! - [`DenseGp::local`]: the exact GP of the `m` active points nearest to the query in R^4
//!   (a Vecchia-style local approximation, O(m^3) per query, independent of Q). Its variance is
//!   never below the full GP's (conditioning on a subset), its mean is an approximation. The
//!   planner uses it only to rank candidate edges (weights and certified class, eq.
//!   weight_gaussian); see [`crate::step`].

use crate::Vec2;
use crate::gp::{GpInput, Posterior};
use crate::gp_view::PackedGp;
use crate::link::{BarrierForm, LinkEval, LinkModel, LinkQuery, barrier_eval, link_input};
use crate::prior::PriorMean;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, Par};

/// Largest local subset.
pub const MAX_LOCAL: usize = 32;

/// Cells per axis of the transmitter grid.
const GRID: usize = 32;

/// Errors of [`DenseGp::load`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DenseError {
    /// The snapshot holds more points than the layout was sized for.
    #[error("snapshot has {q} points, the evaluation layout holds at most {cap}")]
    TooLarge {
        /// Points in the snapshot.
        q: usize,
        /// Capacity.
        cap: usize,
    },
}

/// A snapshot unpacked for blocked evaluation (see the module docs). All buffers are
/// allocated by [`DenseGp::new`]; `load`, `exact` and `local` do not allocate.
pub struct DenseGp {
    x: Vec<GpInput>,
    alpha: Vec<f64>,
    y: Vec<f64>,
    noise: Vec<f64>,
    /// U = L^T, column-major: column i holds row i of L in its first i + 1 entries.
    u: Mat<f64>,
    q: usize,
    sf2: f64,
    inv_l2: f64,
    /// Right-hand sides of one batch (Q x batch), solved in place.
    batch: Mat<f64>,
    /// k(X, x*) of one batch.
    kstar: Mat<f64>,
    tmp: Vec<f64>,
    /// Transmitter grid: point indices sorted by cell, and each cell's start in `order`.
    order: Vec<u32>,
    cell_start: Vec<u32>,
    cell_of: Vec<u32>,
    grid_min: Vec2,
    grid_cell: f64,
    generation: u64,
}

impl DenseGp {
    /// Buffers for up to `max_points` points and `max_batch` exact queries per blocked solve.
    pub fn new(max_points: usize, max_batch: usize) -> Self {
        let b = max_batch.max(1);
        Self {
            x: Vec::with_capacity(max_points),
            alpha: Vec::with_capacity(max_points),
            y: vec![0.0; max_points],
            noise: vec![0.0; max_points],
            u: Mat::zeros(max_points, max_points),
            q: 0,
            sf2: 1.0,
            inv_l2: 1.0,
            batch: Mat::zeros(max_points, b),
            kstar: Mat::zeros(max_points, b),
            tmp: vec![0.0; max_points],
            order: vec![0; max_points],
            cell_start: vec![0; GRID * GRID + 1],
            cell_of: vec![0; max_points],
            grid_min: Vec2::zeros(),
            grid_cell: 1.0,
            generation: 0,
        }
    }

    /// Most points a snapshot may hold.
    pub fn capacity(&self) -> usize {
        self.u.nrows()
    }

    /// Incremented by every successful [`DenseGp::load`].
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Number of points Q.
    pub fn len(&self) -> usize {
        self.q
    }

    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.q == 0
    }

    /// Copies a snapshot that passed [`PackedGp::validate`]: O(Q^2). On error the previous
    /// contents are kept.
    pub fn load(&mut self, gp: &PackedGp<'_>) -> Result<(), DenseError> {
        let q = gp.x.len();
        if q > self.capacity() || gp.alpha.len() != q || gp.chol.len() != q * (q + 1) / 2 {
            return Err(DenseError::TooLarge {
                q,
                cap: self.capacity(),
            });
        }
        self.q = q;
        self.generation += 1;
        self.sf2 = gp.sigma_f * gp.sigma_f;
        self.inv_l2 = 1.0 / (gp.length * gp.length);
        self.x.clear();
        self.x.extend_from_slice(gp.x);
        self.alpha.clear();
        self.alpha.extend_from_slice(gp.alpha);
        for i in 0..q {
            let row = &gp.chol[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
            let col = col_mut(&mut self.u, i);
            col[..=i].copy_from_slice(row);
            let d: f64 = row.iter().map(|v| v * v).sum();
            self.noise[i] = (d - self.sf2).max(1e-9);
        }
        // y = L (L^T alpha) = U^T (U alpha): column axpys, then column dot products.
        let t = &mut self.tmp[..q];
        t.fill(0.0);
        for i in 0..q {
            let col = col_ref(&self.u, i);
            let a = self.alpha[i];
            for (tj, uj) in t.iter_mut().zip(&col[..=i]) {
                *tj += uj * a;
            }
        }
        for i in 0..q {
            let col = col_ref(&self.u, i);
            self.y[i] = col[..=i].iter().zip(t.iter()).map(|(a, b)| a * b).sum();
        }
        self.build_grid();
        Ok(())
    }

    /// Counting sort of the points by the grid cell of their transmitter position.
    fn build_grid(&mut self) {
        let q = self.q;
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        for p in &self.x {
            lo = lo.inf(&Vec2::new(p[0], p[1]));
            hi = hi.sup(&Vec2::new(p[0], p[1]));
        }
        if q == 0 {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        self.grid_min = lo;
        self.grid_cell = ((hi - lo).max() / GRID as f64).max(1e-6);
        self.cell_start.fill(0);
        for i in 0..q {
            let c = self.cell(Vec2::new(self.x[i][0], self.x[i][1]));
            let c = c.1 * GRID + c.0;
            self.cell_of[i] = c as u32;
            self.cell_start[c + 1] += 1;
        }
        for c in 0..GRID * GRID {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        let mut next = [0u32; GRID * GRID];
        next.copy_from_slice(&self.cell_start[..GRID * GRID]);
        for i in 0..q {
            let c = self.cell_of[i] as usize;
            self.order[next[c] as usize] = i as u32;
            next[c] += 1;
        }
    }

    /// Grid cell (column, row) of a transmitter position, clamped to the grid.
    fn cell(&self, p: Vec2) -> (usize, usize) {
        let f = |v: f64, lo: f64| {
            let k = ((v - lo) / self.grid_cell).floor();
            if k.is_finite() {
                (k.max(0.0) as usize).min(GRID - 1)
            } else {
                0
            }
        };
        (f(p.x, self.grid_min.x), f(p.y, self.grid_min.y))
    }

    fn kern(&self, a: &GpInput, b: &GpInput) -> f64 {
        self.sf2 * (-0.5 * dist2(a, b) * self.inv_l2).exp()
    }

    /// The exact posterior of every query (eq. h_mu, h_sigma, gp_derivate), in blocks of the
    /// batch size given to [`DenseGp::new`].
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
                    let w = ki * self.alpha[i] * self.inv_l2;
                    mean += ki * self.alpha[i];
                    for d in 0..4 {
                        dmean[d] += w * (xi[d] - xs[d]);
                    }
                }
                oc[c].mean = mean;
                oc[c].dmean = dmean;
            }
            let uq = self.u.as_ref().submatrix(0, 0, q, q);
            let mut v = self.batch.as_mut().submatrix_mut(0, 0, q, m);
            // v = L^{-1} k*: sigma^2 = sigma_f^2 - ||v||^2.
            solve_lower_triangular_in_place(uq.transpose(), v.as_mut(), Par::Seq);
            for (c, o) in oc.iter_mut().enumerate() {
                let col = v.as_ref().col(c);
                let mut ss = 0.0;
                for i in 0..q {
                    ss += col[i] * col[i];
                }
                o.var = (self.sf2 - ss).max(0.0);
            }
            // v = L^{-T} L^{-1} k* = K^{-1} k*: d sigma^2 / dx* = -2 sum_i v_i dk_i/dx*.
            solve_upper_triangular_in_place(uq, v.as_mut(), Par::Seq);
            for (c, (xs, o)) in qc.iter().zip(oc.iter_mut()).enumerate() {
                let mut dvar = [0.0; 4];
                for i in 0..q {
                    let xi = &self.x[i];
                    let w = -2.0 * v[(i, c)] * self.kstar[(i, c)] * self.inv_l2;
                    for d in 0..4 {
                        dvar[d] += w * (xi[d] - xs[d]);
                    }
                }
                o.dvar = dvar;
            }
        }
    }

    /// The indices of the (at most `m`, at most [`MAX_LOCAL`]) points nearest to `xs` in
    /// R^4 among those whose transmitter lies within `radius` of the query's transmitter,
    /// into `out` (nearest first).
    pub fn nearest(
        &self,
        xs: &GpInput,
        m: usize,
        radius: f64,
        out: &mut [usize; MAX_LOCAL],
    ) -> usize {
        let m = m.min(MAX_LOCAL);
        if m == 0 || self.q == 0 {
            return 0;
        }
        let mut best = [(f64::INFINITY, 0usize); MAX_LOCAL];
        let mut len = 0usize;
        let p = Vec2::new(xs[0], xs[1]);
        let (c0, r0) = self.cell(p - Vec2::repeat(radius));
        let (c1, r1) = self.cell(p + Vec2::repeat(radius));
        let r2 = radius * radius;
        for row in r0..=r1 {
            for col in c0..=c1 {
                let c = row * GRID + col;
                let (s, e) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                for &i in &self.order[s..e] {
                    let i = i as usize;
                    let xi = &self.x[i];
                    let (dx, dy) = (xi[0] - xs[0], xi[1] - xs[1]);
                    if dx * dx + dy * dy > r2 {
                        continue;
                    }
                    let d = dist2(xi, xs);
                    let k = if len < m {
                        len += 1;
                        len - 1
                    } else if d < best[m - 1].0 {
                        m - 1
                    } else {
                        continue;
                    };
                    best[k] = (d, i);
                    let mut k = k;
                    while k > 0 && best[k - 1].0 > best[k].0 {
                        best.swap(k - 1, k);
                        k -= 1;
                    }
                }
            }
        }
        for (o, b) in out.iter_mut().zip(&best[..len]) {
            *o = b.1;
        }
        len
    }

    /// Posterior of the GP on the points `idx` only (at most [`MAX_LOCAL`]), each with its own
    /// noise: the exact GP of that subset. Its variance is never below [`DenseGp::exact`]'s.
    pub fn local(&self, xs: &GpInput, idx: &[usize]) -> Posterior {
        let m = idx.len().min(MAX_LOCAL);
        if m == 0 {
            return Posterior {
                var: self.sf2,
                ..Posterior::default()
            };
        }
        const S: usize = MAX_LOCAL;
        let mut a = [0.0f64; S * S];
        let mut k = [0.0f64; S];
        for r in 0..m {
            let xr = &self.x[idx[r]];
            k[r] = self.kern(xr, xs);
            for c in 0..r {
                a[r * S + c] = self.kern(xr, &self.x[idx[c]]);
            }
            a[r * S + r] = self.sf2 + self.noise[idx[r]];
        }
        // Cholesky of the lower triangle in place.
        for j in 0..m {
            let mut d = a[j * S + j];
            for t in 0..j {
                d -= a[j * S + t] * a[j * S + t];
            }
            let d = d.max(1e-12).sqrt();
            a[j * S + j] = d;
            for r in j + 1..m {
                let mut s = a[r * S + j];
                for t in 0..j {
                    s -= a[r * S + t] * a[j * S + t];
                }
                a[r * S + j] = s / d;
            }
        }
        let fwd = |b: &mut [f64; S]| {
            for r in 0..m {
                let mut s = b[r];
                for t in 0..r {
                    s -= a[r * S + t] * b[t];
                }
                b[r] = s / a[r * S + r];
            }
        };
        let bwd = |b: &mut [f64; S]| {
            for r in (0..m).rev() {
                let mut s = b[r];
                for t in r + 1..m {
                    s -= a[t * S + r] * b[t];
                }
                b[r] = s / a[r * S + r];
            }
        };
        let mut w = [0.0f64; S];
        for r in 0..m {
            w[r] = self.y[idx[r]];
        }
        fwd(&mut w);
        bwd(&mut w);
        let mut v = k;
        fwd(&mut v);
        let ss: f64 = v[..m].iter().map(|x| x * x).sum();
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

    /// The labels y recovered from the snapshot (tests).
    pub fn labels(&self) -> &[f64] {
        &self.y[..self.q]
    }
}

fn col_mut(m: &mut Mat<f64>, j: usize) -> &mut [f64] {
    m.col_as_slice_mut(j)
}

fn col_ref(m: &Mat<f64>, j: usize) -> &[f64] {
    m.col_as_slice(j)
}

#[inline]
fn dist2(a: &GpInput, b: &GpInput) -> f64 {
    let d0 = a[0] - b[0];
    let d1 = a[1] - b[1];
    let d2 = a[2] - b[2];
    let d3 = a[3] - b[3];
    d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
}

/// Settings of the local approximation used for edge ranking.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalParams {
    /// Points of each local GP (at most [`MAX_LOCAL`]).
    pub points: usize,
    /// Only points whose transmitter lies within this distance (m) of the link's
    /// transmitter are searched.
    pub radius: f64,
}

impl Default for LocalParams {
    fn default() -> Self {
        Self {
            points: 16,
            radius: 1.0,
        }
    }
}

/// DCM's link model in the controller: exact rows from [`DenseGp::exact`], edge ranking from
/// [`DenseGp::local`].
pub struct DenseGpLinkModel {
    /// The unpacked snapshot.
    pub gp: DenseGp,
    /// How h is formed.
    pub form: BarrierForm,
    /// Prior mean of the label and eps (see [`crate::prior`]).
    pub prior: (PriorMean, f64),
    /// Local approximation.
    pub local: LocalParams,
    inputs: Vec<GpInput>,
    post: Vec<Posterior>,
}

impl DenseGpLinkModel {
    /// A model for snapshots of up to `max_points` points; `batch` queries per blocked solve
    /// (scratch is allocated here).
    pub fn new(form: BarrierForm, max_points: usize, batch: usize) -> Self {
        let batch = batch.max(1);
        Self {
            gp: DenseGp::new(max_points, batch),
            form,
            prior: (PriorMean::None, 0.0),
            local: LocalParams::default(),
            inputs: Vec::with_capacity(batch),
            post: vec![Posterior::default(); batch],
        }
    }

    /// Uses a prior mean (with the eps it is relative to); it must be the one the ingest
    /// process subtracted from the labels.
    pub fn with_prior(mut self, prior: PriorMean, eps: f64) -> Self {
        self.prior = (prior, eps);
        self
    }
}

impl LinkModel for DenseGpLinkModel {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let cap = self.post.len();
        for (qc, oc) in queries.chunks(cap).zip(out.chunks_mut(cap)) {
            self.inputs.clear();
            self.inputs
                .extend(qc.iter().map(|q| link_input(q.tx, q.rx)));
            let post = &mut self.post[..qc.len()];
            self.gp.exact(&self.inputs, post);
            for ((o, p), q) in oc.iter_mut().zip(post.iter()).zip(qc) {
                *o = barrier_eval(&self.form, &self.prior, q, p);
            }
        }
    }

    fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let mut idx = [0usize; MAX_LOCAL];
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let xs = link_input(q.tx, q.rx);
            let len = self
                .gp
                .nearest(&xs, self.local.points, self.local.radius, &mut idx);
            let p = self.gp.local(&xs, &idx[..len]);
            *o = barrier_eval(&self.form, &self.prior, q, &p);
        }
    }

    fn ranking_is_exact(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::{GpParams, OnlineGp};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_input(rng: &mut ChaCha8Rng) -> GpInput {
        [
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
        ]
    }

    fn filled(seed: u64, n: usize, budget: usize) -> OnlineGp {
        let mut gp = OnlineGp::new(
            GpParams {
                budget,
                ..GpParams::default()
            },
            8,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..n {
            let x = random_input(&mut rng);
            gp.add(x, x[0] - x[3] + rng.random_range(-1.0..1.0))
                .unwrap();
        }
        gp
    }

    fn dense_of(gp: &OnlineGp, cap: usize, batch: usize) -> DenseGp {
        let mut gp = gp.clone();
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
        let mut d = DenseGp::new(cap, batch);
        d.load(&view).unwrap();
        d
    }

    #[test]
    fn exact_equals_the_online_gp_and_the_local_variance_bounds_it() {
        // The online GP went through appends and LRU evictions (150 offers, budget 100).
        let gp = filled(3, 150, 100);
        // Batch 4 < 7 queries: the blocked path runs over several chunks.
        let mut dense = dense_of(&gp, 120, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let qs: Vec<GpInput> = (0..7).map(|_| random_input(&mut rng)).collect();
        let mut got = vec![Posterior::default(); qs.len()];
        dense.exact(&qs, &mut got);
        let mut oracle = gp.clone();
        let mut idx = [0usize; MAX_LOCAL];
        for (xs, g) in qs.iter().zip(&got) {
            let p = oracle.posterior(xs);
            assert!((p.mean - g.mean).abs() < 1e-8 && (p.var - g.var).abs() < 1e-8);
            for d in 0..4 {
                assert!((p.dmean[d] - g.dmean[d]).abs() < 1e-8);
                assert!((p.dvar[d] - g.dvar[d]).abs() < 1e-8);
            }
            let len = dense.nearest(xs, 16, 10.0, &mut idx);
            assert_eq!(len, 16);
            let loc = dense.local(xs, &idx[..len]);
            assert!(loc.var >= g.var - 1e-9, "{} < {}", loc.var, g.var);
            // All points: the local GP is the exact GP.
            let all: Vec<usize> = (0..gp.len()).collect();
            let chunk = &all[..MAX_LOCAL.min(all.len())];
            assert!(dense.local(xs, chunk).var >= g.var - 1e-9);
        }
        for (yi, li) in dense.labels().iter().zip(gp.labels()) {
            assert!((yi - li).abs() < 1e-8);
        }
    }

    #[test]
    fn local_gp_of_a_small_set_is_exact() {
        // With fewer points than MAX_LOCAL, the local GP on every point is the full GP.
        let gp = filled(5, 20, 64);
        let dense = dense_of(&gp, 64, 8);
        let mut oracle = gp.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let all: Vec<usize> = (0..gp.len()).collect();
        for _ in 0..5 {
            let xs = random_input(&mut rng);
            let p = oracle.posterior(&xs);
            let l = dense.local(&xs, &all);
            assert!((p.mean - l.mean).abs() < 1e-7, "{} vs {}", p.mean, l.mean);
            assert!((p.var - l.var).abs() < 1e-7);
            for d in 0..4 {
                assert!((p.dmean[d] - l.dmean[d]).abs() < 1e-7);
                assert!((p.dvar[d] - l.dvar[d]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn nearest_equals_brute_force_within_the_radius() {
        let gp = filled(7, 300, 300);
        let dense = dense_of(&gp, 300, 8);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut idx = [0usize; MAX_LOCAL];
        for _ in 0..50 {
            let xs = random_input(&mut rng);
            let radius = rng.random_range(0.2..1.5);
            let len = dense.nearest(&xs, 12, radius, &mut idx);
            let mut brute: Vec<(f64, usize)> = gp
                .inputs()
                .iter()
                .enumerate()
                .filter(|(_, p)| (p[0] - xs[0]).powi(2) + (p[1] - xs[1]).powi(2) <= radius * radius)
                .map(|(i, p)| (dist2(p, &xs), i))
                .collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0));
            brute.truncate(12);
            assert_eq!(len, brute.len());
            for (k, b) in brute.iter().enumerate() {
                assert!((dist2(&gp.inputs()[idx[k]], &xs) - b.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn an_oversized_snapshot_is_rejected_and_the_old_one_kept() {
        let gp = filled(3, 40, 40);
        let mut dense = dense_of(&gp, 40, 4);
        let mut big = filled(4, 60, 60);
        let mut chol = vec![];
        big.export_packed(&mut chol);
        let alpha = big.alpha().to_vec();
        let view = PackedGp {
            x: big.inputs(),
            alpha: &alpha,
            chol: &chol,
            sigma_f: big.params().sigma_f,
            length: big.params().length,
        };
        let g = dense.generation();
        assert!(matches!(
            dense.load(&view),
            Err(DenseError::TooLarge { .. })
        ));
        assert_eq!((dense.len(), dense.generation()), (gp.len(), g));
    }
}
