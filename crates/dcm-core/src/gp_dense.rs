//! The controller's evaluation layout of a published GP snapshot, and the link model built on
//! it.
//!
//! A snapshot ([`PackedGp`]: inputs X, alpha = K^{-1} y, L packed row-major) is copied once
//! into [`DenseGp`] (O(Q^2), when a new snapshot arrives): U = L^T column-major, so the
//! triangular solves of the posterior (eq. h_sigma) and of its gradient (eq. gp_derivate)
//! run as faer's blocked Level-3 solves over all queries of a batch at once; the labels
//! y = L L^T alpha and the per-point noise diag(L L^T) - sigma_f^2 are recovered for the local
//! approximation; the inputs are indexed by a k-d tree over R^4 whose nodes keep bounding
//! boxes, so the search prunes subtrees by R^4 distance and by the transmitter radius.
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

use crate::gp::{GpInput, Posterior, dist2};
use crate::gp_view::PackedGp;
use crate::kmath;
use crate::link::{BarrierForm, LinkEval, LinkModel, LinkQuery, barrier_eval, link_input};
use crate::prior::PriorMean;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, Par};

pub use dcm_params::{LocalParams, MAX_LOCAL};

/// Cut-off of [`DenseGp::mean_lower_bound`]: points with |x_i - x*|^2 / (2 l^2) above it are left
/// out (their kernel is below sigma_f^2 e^-25 = 1.4e-11 sigma_f^2) and bounded instead.
pub const MEAN_CUTOFF: f64 = 25.0;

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

/// The next [`DenseGp::generation`] (process-wide, from 1).
static NEXT_GENERATION: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// A snapshot unpacked for blocked evaluation (see the module docs). All buffers are
/// allocated by [`DenseGp::new`]; `load`, `exact` and `local` do not allocate.
#[derive(Clone)]
pub struct DenseGp {
    x: Vec<GpInput>,
    /// The inputs by coordinate (`xt[d][i] = x[i][d]`): contiguous lanes for the mean.
    xt: [Vec<f64>; 4],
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
    /// k-d tree over R^4 (see [`KdNode`]): point indices in tree order, their inputs in the
    /// same order (contiguous leaf scans), and the nodes (root first).
    kd_idx: Vec<u32>,
    kd_x: Vec<GpInput>,
    kd_nodes: Vec<KdNode>,
    generation: u64,
}

impl DenseGp {
    /// Buffers for up to `max_points` points and `max_batch` exact queries per blocked solve.
    pub fn new(max_points: usize, max_batch: usize) -> Self {
        let b = max_batch.max(1);
        Self {
            x: Vec::with_capacity(max_points),
            xt: std::array::from_fn(|_| Vec::with_capacity(max_points)),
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
            kd_idx: Vec::with_capacity(max_points),
            kd_x: Vec::with_capacity(max_points),
            kd_nodes: Vec::with_capacity(kd_node_capacity(max_points)),
            generation: 0,
        }
    }

    /// Most points a snapshot may hold.
    pub fn capacity(&self) -> usize {
        self.u.nrows()
    }

    /// The identity of the last successful [`DenseGp::load`]: a number no other load in
    /// this process has had (0 before the first), so a cached result keyed by it cannot be
    /// taken for another snapshot's, even one loaded into another `DenseGp`.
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
        self.generation = NEXT_GENERATION.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.sf2 = gp.sigma_f * gp.sigma_f;
        self.inv_l2 = 1.0 / (gp.length * gp.length);
        self.x.clear();
        self.x.extend_from_slice(gp.x);
        for (d, col) in self.xt.iter_mut().enumerate() {
            col.clear();
            col.extend(gp.x.iter().map(|p| p[d]));
        }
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
        self.build_tree();
        Ok(())
    }

    /// Builds the k-d tree: median splits on the widest axis of each node's bounding box,
    /// leaves of at most [`KD_LEAF`] points. No allocation (capacities set in `new`).
    fn build_tree(&mut self) {
        let q = self.q;
        self.kd_idx.clear();
        self.kd_idx.extend(0..q as u32);
        self.kd_nodes.clear();
        if q > 0 {
            self.build_node(0, q);
        }
        self.kd_x.clear();
        for &i in &self.kd_idx {
            self.kd_x.push(self.x[i as usize]);
        }
    }

    /// Appends the node over `kd_idx[start..end]` (and its subtree); returns its index.
    fn build_node(&mut self, start: usize, end: usize) -> u32 {
        let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
        for &i in &self.kd_idx[start..end] {
            let p = &self.x[i as usize];
            for d in 0..4 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let id = self.kd_nodes.len();
        debug_assert!(id < self.kd_nodes.capacity());
        self.kd_nodes.push(KdNode {
            lo,
            hi,
            start: start as u32,
            end: end as u32,
            left: LEAF_NODE,
            right: LEAF_NODE,
        });
        if end - start > KD_LEAF {
            let mut dim = 0;
            for d in 1..4 {
                if hi[d] - lo[d] > hi[dim] - lo[dim] {
                    dim = d;
                }
            }
            let mid = start + (end - start) / 2;
            let x = &self.x;
            self.kd_idx[start..end].select_nth_unstable_by(mid - start, |a, b| {
                x[*a as usize][dim].total_cmp(&x[*b as usize][dim])
            });
            let left = self.build_node(start, mid);
            let right = self.build_node(mid, end);
            self.kd_nodes[id].left = left;
            self.kd_nodes[id].right = right;
        }
        id as u32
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
        self.nearest_within(xs, m, radius, f64::INFINITY, out)
    }

    /// [`DenseGp::nearest`], the same points in the same order, with the search pruned from
    /// the start by `hint`: indices of points (at least `m` of them, e.g. the answer for a
    /// query a step ago) whose m-th smallest distance to `xs` bounds the m-th nearest
    /// distance from above, so no subtree farther than that is entered. Without `m` hints
    /// (or one outside the transmitter radius) it is the plain search.
    pub fn nearest_hinted(
        &self,
        xs: &GpInput,
        m: usize,
        radius: f64,
        hint: &[u32],
        out: &mut [usize; MAX_LOCAL],
    ) -> usize {
        let m = m.min(MAX_LOCAL);
        let r2 = radius * radius;
        let mut cap = f64::INFINITY;
        if m > 0 && hint.len() == m && hint.iter().all(|&i| (i as usize) < self.q) {
            // The hints are m points: the largest of their distances bounds d_m.
            let mut worst: f64 = 0.0;
            for &i in hint {
                worst = worst.max(search_dist2(&self.x[i as usize], xs, r2));
            }
            // With slack: a subtree's bound (`box_dist2`, summed in another order) may round
            // a few ulps above the distance of a point inside it, and a point at exactly
            // that distance must still be found. Any cap above d_m gives the same answer.
            cap = worst * (1.0 + 1e-9) + f64::MIN_POSITIVE;
        }
        self.nearest_within(xs, m, radius, cap, out)
    }

    fn nearest_within(
        &self,
        xs: &GpInput,
        m: usize,
        radius: f64,
        cap: f64,
        out: &mut [usize; MAX_LOCAL],
    ) -> usize {
        let m = m.min(MAX_LOCAL);
        if m == 0 || self.q == 0 {
            return 0;
        }
        let mut k = Knn {
            best: [(f64::INFINITY, 0); MAX_LOCAL],
            len: 0,
            m,
            r2: radius * radius,
            cap,
        };
        if self.kd_nodes[0].tx_bound(xs) <= k.r2 {
            self.search(0, xs, &mut k);
        }
        let (best, len) = (k.best, k.len);
        for (o, b) in out.iter_mut().zip(&best[..len]) {
            *o = self.kd_idx[b.1 as usize] as usize;
        }
        len
    }

    /// Depth-first k-d tree search below `node` (whose bounds the caller checked): the nearer
    /// child first, subtrees pruned by their R^4 distance bound and their transmitter bound.
    fn search(&self, node: usize, xs: &GpInput, k: &mut Knn) {
        let n = &self.kd_nodes[node];
        if n.left == LEAF_NODE {
            let (s, e) = (n.start as usize, n.end as usize);
            let mut worst = k.worst();
            for (off, xi) in self.kd_x[s..e].iter().enumerate() {
                let d = search_dist2(xi, xs, k.r2);
                if d < worst {
                    k.insert(d, (s + off) as u32);
                    worst = k.worst();
                }
            }
            return;
        }
        let (l, r) = (n.left as usize, n.right as usize);
        let (nl, nr) = (&self.kd_nodes[l], &self.kd_nodes[r]);
        let (bl, br) = (nl.bound(xs), nr.bound(xs));
        let (first, second, b2) = if bl <= br { (l, r, br) } else { (r, l, bl) };
        let bf = bl.min(br);
        if bf < k.worst() && self.kd_nodes[first].tx_bound(xs) <= k.r2 {
            self.search(first, xs, k);
        }
        if b2 < k.worst() && self.kd_nodes[second].tx_bound(xs) <= k.r2 {
            self.search(second, xs, k);
        }
    }

    /// Posterior of the GP on the points `idx` only (at most [`MAX_LOCAL`]), each with its own
    /// noise: the exact GP of that subset. Its variance is never below [`DenseGp::exact`]'s.
    pub fn local(&self, xs: &GpInput, idx: &[usize]) -> Posterior {
        self.local_with(xs, idx, self.sf2, self.inv_l2)
    }

    /// [`DenseGp::local`] under another squared-exponential kernel (signal variance `sf2`,
    /// `inv_l2` = 1 / l^2) on the same points, labels and noise: the fine-structure
    /// component of [`LocalParams::rough_sigma`] uses its variance and gradient.
    pub fn local_with(&self, xs: &GpInput, idx: &[usize], sf2: f64, inv_l2: f64) -> Posterior {
        #[cfg(target_arch = "x86_64")]
        if kmath::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked at run time just above).
            return unsafe { self.local_avx2::<true>(xs, idx, sf2, inv_l2) };
        }
        self.local_impl::<true>(xs, idx, sf2, inv_l2)
    }

    /// [`DenseGp::local`], bit for bit, reusing `f` when it holds the factor of these
    /// ordered points on this snapshot for link `key`, else building it there first.
    pub fn local_reusing(
        &self,
        xs: &GpInput,
        idx: &[usize],
        key: u32,
        f: &mut LocalFactor,
    ) -> Posterior {
        let idx = &idx[..idx.len().min(MAX_LOCAL)];
        if idx.is_empty() {
            return self.local(xs, idx);
        }
        #[cfg(target_arch = "x86_64")]
        if kmath::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked at run time just above).
            return unsafe { self.local_reusing_avx2(xs, idx, key, f) };
        }
        self.local_reusing_impl(xs, idx, key, f)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn local_reusing_avx2(
        &self,
        xs: &GpInput,
        idx: &[usize],
        key: u32,
        f: &mut LocalFactor,
    ) -> Posterior {
        self.local_reusing_impl(xs, idx, key, f)
    }

    /// The same operations in the same order as [`DenseGp::local_impl`] with `MEAN`, split
    /// into the factor (built only when `f` does not hold it) and the query's part.
    #[inline(always)]
    fn local_reusing_impl(
        &self,
        xs: &GpInput,
        idx: &[usize],
        key: u32,
        f: &mut LocalFactor,
    ) -> Posterior {
        let (sf2, inv_l2) = (self.sf2, self.inv_l2);
        let m = idx.len();
        if !f.holds(key, self.generation, idx) {
            self.build_local_factor(idx, key, f);
        }
        const S: usize = MAX_LOCAL;
        let mut e = [0.0f64; S];
        for (ec, &i) in e.iter_mut().zip(idx) {
            *ec = -0.5 * dist2(&self.x[i], xs) * inv_l2;
        }
        kmath::exp_in_place(&mut e[..m]);
        let mut k = [0.0f64; S];
        for c in 0..m {
            k[c] = sf2 * e[c];
        }
        // Forward solve L v = k (column-oriented).
        let mut v = k;
        for t in 0..m {
            let o = packed_col(t, m);
            let d = f.l[o];
            let col = &f.l[o + 1..o + m - t];
            v[t] /= d;
            let vt = v[t];
            for (vr, l) in v[t + 1..m].iter_mut().zip(col) {
                *vr -= l * vt;
            }
        }
        let ss: f64 = v[..m].iter().map(|x| x * x).sum();
        // Backward solve L^T beta = v.
        let mut beta = v;
        for r in (0..m).rev() {
            let o = packed_col(r, m);
            let col = &f.l[o + 1..o + m - r];
            let mut sb = beta[r];
            for (l, bt) in col.iter().zip(&beta[r + 1..m]) {
                sb -= l * bt;
            }
            beta[r] = sb / f.l[o];
        }
        let mut p = Posterior {
            var: (sf2 - ss).max(0.0),
            ..Posterior::default()
        };
        for (r, &i) in idx.iter().enumerate() {
            let xr = &self.x[i];
            let wv = -2.0 * beta[r] * k[r] * inv_l2;
            let wm = k[r] * f.w[r] * inv_l2;
            p.mean += k[r] * f.w[r];
            for d in 0..4 {
                p.dmean[d] += wm * (xr[d] - xs[d]);
                p.dvar[d] += wv * (xr[d] - xs[d]);
            }
        }
        p
    }

    /// Builds `f` for these ordered points: K_SS + diag(noise), its Cholesky factor and
    /// K_SS^{-1} y, by [`DenseGp::local_impl`]'s operations.
    #[inline(always)]
    fn build_local_factor(&self, idx: &[usize], key: u32, f: &mut LocalFactor) {
        let (sf2, inv_l2) = (self.sf2, self.inv_l2);
        let m = idx.len();
        const S: usize = MAX_LOCAL;
        let mut e = [0.0f64; S * (S - 1) / 2];
        let mut t = 0;
        for c in 0..m {
            for r in c + 1..m {
                e[t] = -0.5 * dist2(&self.x[idx[r]], &self.x[idx[c]]) * inv_l2;
                t += 1;
            }
        }
        kmath::exp_in_place(&mut e[..t]);
        let a = &mut f.l;
        let mut t = 0;
        for c in 0..m {
            let o = packed_col(c, m);
            a[o] = sf2 + self.noise[idx[c]];
            for r in c + 1..m {
                a[o + r - c] = sf2 * e[t];
                t += 1;
            }
        }
        // Right-looking Cholesky in place (column axpys).
        for j in 0..m {
            let oj = packed_col(j, m);
            let d = a[oj].max(1e-12).sqrt();
            a[oj] = d;
            for v in &mut a[oj + 1..oj + m - j] {
                *v /= d;
            }
            for c in j + 1..m {
                let oc = packed_col(c, m);
                let (head, tail) = a.split_at_mut(oc);
                let colj = &head[oj + c - j..oj + m - j];
                let l = colj[0];
                for (x, y) in tail[..m - c].iter_mut().zip(colj) {
                    *x -= l * y;
                }
            }
        }
        // w = K_SS^{-1} y: forward, then backward.
        let w = &mut f.w;
        for (wc, &i) in w.iter_mut().zip(idx) {
            *wc = self.y[i];
        }
        for t in 0..m {
            let o = packed_col(t, m);
            let d = a[o];
            let col = &a[o + 1..o + m - t];
            w[t] /= d;
            let wt = w[t];
            for (wr, l) in w[t + 1..m].iter_mut().zip(col) {
                *wr -= l * wt;
            }
        }
        for r in (0..m).rev() {
            let o = packed_col(r, m);
            let col = &a[o + 1..o + m - r];
            let mut sw = w[r];
            for (l, wt) in col.iter().zip(&w[r + 1..m]) {
                sw -= l * wt;
            }
            w[r] = sw / a[o];
        }
        for (d, &i) in f.idx.iter_mut().zip(idx) {
            *d = i as u32;
        }
        f.m = m as u8;
        f.key = key;
        f.generation = self.generation;
    }

    /// [`DenseGp::local_with`]'s variance and its gradient only (mean and dmean left 0).
    fn local_var(&self, xs: &GpInput, idx: &[usize]) -> Posterior {
        let (sf2, inv_l2) = (self.sf2, self.inv_l2);
        #[cfg(target_arch = "x86_64")]
        if kmath::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked at run time just above).
            return unsafe { self.local_avx2::<false>(xs, idx, sf2, inv_l2) };
        }
        self.local_impl::<false>(xs, idx, sf2, inv_l2)
    }

    /// [`DenseGp::local_impl`] compiled for AVX2 (the same operations in the same order, so
    /// the same numbers: no contraction into FMA, no reassociation).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn local_avx2<const MEAN: bool>(
        &self,
        xs: &GpInput,
        idx: &[usize],
        sf2: f64,
        inv_l2: f64,
    ) -> Posterior {
        self.local_impl::<MEAN>(xs, idx, sf2, inv_l2)
    }

    /// The local GP (see [`DenseGp::local_with`]); without `MEAN` the labels' solves and the
    /// mean are skipped.
    #[inline(always)]
    fn local_impl<const MEAN: bool>(
        &self,
        xs: &GpInput,
        idx: &[usize],
        sf2: f64,
        inv_l2: f64,
    ) -> Posterior {
        let m = idx.len().min(MAX_LOCAL);
        if m == 0 {
            return Posterior {
                var: sf2,
                ..Posterior::default()
            };
        }
        const S: usize = MAX_LOCAL;
        // The subset's inputs, K_SS (lower triangle, column-major: a[c * S + r], r >= c),
        // k(S, x*) and the labels.
        let mut pts = [[0.0f64; 4]; S];
        for (p, &i) in pts.iter_mut().zip(&idx[..m]) {
            *p = self.x[i];
        }
        // Every kernel's exponent first (K_SS's strict lower triangle packed by columns, then
        // k(S, x*)), then one vectorised pass of exp over them.
        let mut e = [0.0f64; S * (S - 1) / 2 + S];
        let mut t = 0;
        for c in 0..m {
            for r in c + 1..m {
                e[t] = -0.5 * dist2(&pts[r], &pts[c]) * inv_l2;
                t += 1;
            }
        }
        let nk = t;
        for p in &pts[..m] {
            e[t] = -0.5 * dist2(p, xs) * inv_l2;
            t += 1;
        }
        kmath::exp_in_place(&mut e[..t]);
        let mut a = [0.0f64; S * S];
        let mut k = [0.0f64; S];
        let mut w = [0.0f64; S];
        let mut t = 0;
        for c in 0..m {
            k[c] = sf2 * e[nk + c];
            if MEAN {
                w[c] = self.y[idx[c]];
            }
            a[c * S + c] = sf2 + self.noise[idx[c]];
            for r in c + 1..m {
                a[c * S + r] = sf2 * e[t];
                t += 1;
            }
        }
        // Right-looking Cholesky in place (column axpys, contiguous and independent).
        for j in 0..m {
            let d = a[j * S + j].max(1e-12).sqrt();
            a[j * S + j] = d;
            for v in &mut a[j * S + j + 1..j * S + m] {
                *v /= d;
            }
            let (head, tail) = a.split_at_mut((j + 1) * S);
            let colj = &head[j * S..j * S + m];
            for c in j + 1..m {
                let l = colj[c];
                let colc = &mut tail[(c - j - 1) * S + c..(c - j - 1) * S + m];
                for (x, y) in colc.iter_mut().zip(&colj[c..m]) {
                    *x -= l * y;
                }
            }
        }
        // Forward solves L z = y and L v = k together (column-oriented).
        let mut v = k;
        for t in 0..m {
            let d = a[t * S + t];
            let col = &a[t * S + t + 1..t * S + m];
            v[t] /= d;
            let vt = v[t];
            if MEAN {
                w[t] /= d;
                let wt = w[t];
                for ((wr, vr), l) in w[t + 1..m].iter_mut().zip(&mut v[t + 1..m]).zip(col) {
                    *wr -= l * wt;
                    *vr -= l * vt;
                }
            } else {
                for (vr, l) in v[t + 1..m].iter_mut().zip(col) {
                    *vr -= l * vt;
                }
            }
        }
        let ss: f64 = v[..m].iter().map(|x| x * x).sum();
        // Backward solves L^T w = z (w = K_SS^{-1} y) and L^T beta = v (beta = K_SS^{-1} k).
        let mut beta = v;
        for r in (0..m).rev() {
            let col = &a[r * S + r + 1..r * S + m];
            if MEAN {
                let (mut sw, mut sb) = (w[r], beta[r]);
                for ((l, wt), bt) in col.iter().zip(&w[r + 1..m]).zip(&beta[r + 1..m]) {
                    sw -= l * wt;
                    sb -= l * bt;
                }
                w[r] = sw / a[r * S + r];
                beta[r] = sb / a[r * S + r];
            } else {
                let mut sb = beta[r];
                for (l, bt) in col.iter().zip(&beta[r + 1..m]) {
                    sb -= l * bt;
                }
                beta[r] = sb / a[r * S + r];
            }
        }
        let mut p = Posterior {
            var: (sf2 - ss).max(0.0),
            ..Posterior::default()
        };
        for r in 0..m {
            let xr = &pts[r];
            let wv = -2.0 * beta[r] * k[r] * inv_l2;
            if MEAN {
                let wm = k[r] * w[r] * inv_l2;
                p.mean += k[r] * w[r];
                for d in 0..4 {
                    p.dmean[d] += wm * (xr[d] - xs[d]);
                    p.dvar[d] += wv * (xr[d] - xs[d]);
                }
            } else {
                for d in 0..4 {
                    p.dvar[d] += wv * (xr[d] - xs[d]);
                }
            }
        }
        p
    }

    /// The posterior mean over the whole active set and its gradient (eq. h_mu, gp_derivate),
    /// mu = k(X, x*)^T alpha, O(Q), no solve, as a lower bound: the terms of points farther
    /// than the kernel's cut-off (k <= sigma_f^2 e^-MEAN_CUTOFF) are not summed and their
    /// largest possible sum, sigma_f^2 e^-MEAN_CUTOFF sum |alpha_i|, is subtracted, so
    /// the result is at most the exact mean and at most that much below it (3.5e-10
    /// sum |alpha_i| at sigma_f = 5 dB). Summed in four interleaved lanes (SIMD), with
    /// [`kmath::exp`].
    pub fn mean_lower_bound(&self, xs: &GpInput) -> (f64, [f64; 4]) {
        #[cfg(target_arch = "x86_64")]
        if kmath::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked at run time just above).
            return unsafe { self.mean_avx2(xs) };
        }
        self.mean_impl(xs)
    }

    /// [`DenseGp::mean_impl`] compiled for AVX2 (the same numbers).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn mean_avx2(&self, xs: &GpInput) -> (f64, [f64; 4]) {
        self.mean_impl(xs)
    }

    #[inline(always)]
    fn mean_impl(&self, xs: &GpInput) -> (f64, [f64; 4]) {
        // Blocks of B points: the exponents, one vectorised pass of exp, then the sums in
        // L interleaved lanes.
        const L: usize = 4;
        const B: usize = 128;
        let q = self.q;
        let cut = 2.0 * MEAN_CUTOFF / self.inv_l2;
        let (sf2, inv_l2) = (self.sf2, self.inv_l2);
        let mut mean = [0.0f64; L];
        let mut tail = [0.0f64; L];
        let mut dm = [[0.0f64; L]; 4];
        let mut d2 = [0.0f64; B];
        let mut e = [0.0f64; B];
        let mut dx = [[0.0f64; B]; 4];
        let mut al = [0.0f64; B];
        for s in (0..q).step_by(B) {
            let n = B.min(q - s);
            // A block's tail is padded with zero-weight points outside the cut.
            let padded = n.div_ceil(L) * L;
            for (dd, col) in dx.iter_mut().enumerate() {
                for (o, v) in col[..n].iter_mut().zip(&self.xt[dd][s..s + n]) {
                    *o = v - xs[dd];
                }
                col[n..padded].fill(0.0);
            }
            al[..n].copy_from_slice(&self.alpha[s..s + n]);
            al[n..padded].fill(0.0);
            for i in 0..n {
                d2[i] = dx[0][i] * dx[0][i]
                    + dx[1][i] * dx[1][i]
                    + dx[2][i] * dx[2][i]
                    + dx[3][i] * dx[3][i];
                e[i] = -0.5 * d2[i] * inv_l2;
            }
            d2[n..padded].fill(f64::INFINITY);
            kmath::exp_in_place(&mut e[..padded]);
            for c in (0..padded).step_by(L) {
                for l in 0..L {
                    let i = c + l;
                    let inside = d2[i] <= cut;
                    let a = al[i];
                    let ka = if inside { a * sf2 * e[i] } else { 0.0 };
                    tail[l] += if inside { 0.0 } else { a.abs() };
                    mean[l] += ka;
                    let w = ka * inv_l2;
                    for dd in 0..4 {
                        dm[dd][l] += w * dx[dd][i];
                    }
                }
            }
        }
        let sum = |v: [f64; L]| (v[0] + v[1]) + (v[2] + v[3]);
        let dmean = [sum(dm[0]), sum(dm[1]), sum(dm[2]), sum(dm[3])];
        (sum(mean) - sum(tail) * sf2 * (-MEAN_CUTOFF).exp(), dmean)
    }

    /// A conservative posterior for the QP's connectivity rows: the mean over the whole
    /// active set ([`DenseGp::mean_lower_bound`], O(Q), never above the exact mean) with the
    /// variance of the exact GP on the subset `idx` ([`DenseGp::local`], O(m^3)). Conditioning on a subset of the observations
    /// never lowers the posterior variance, so `var >= ` the exact variance for any subset,
    /// and every barrier that decreases in the variance (both [`BarrierForm`]s) computed from
    /// it is a lower bound of the exact barrier: h_bound <= h. The gradient is the bound's own
    /// (its subset held fixed), so the rows are the CBF conditions of the barrier h_bound,
    /// whose safe set lies inside the exact one.
    pub fn bound(&self, xs: &GpInput, idx: &[usize]) -> Posterior {
        let mut p = self.local_var(xs, idx);
        (p.mean, p.dmean) = self.mean_lower_bound(xs);
        p
    }

    /// The labels y recovered from the snapshot (tests).
    pub fn labels(&self) -> &[f64] {
        &self.y[..self.q]
    }

    /// Each point's noise variance recovered from the snapshot (dB^2): the factor's
    /// diagonal of K + S minus sigma_f^2 (diagnostics).
    pub fn noise(&self) -> &[f64] {
        &self.noise[..self.q]
    }
}

fn col_mut(m: &mut Mat<f64>, j: usize) -> &mut [f64] {
    m.col_as_slice_mut(j)
}

fn col_ref(m: &Mat<f64>, j: usize) -> &[f64] {
    m.col_as_slice(j)
}

/// Most points of a k-d tree leaf.
const KD_LEAF: usize = 16;

/// `KdNode::left` of a leaf.
const LEAF_NODE: u32 = u32::MAX;

/// Nodes of a tree over `q` points: inner nodes split more than [`KD_LEAF`] points into
/// halves, so every leaf holds at least `KD_LEAF / 2` points (or is the root).
fn kd_node_capacity(q: usize) -> usize {
    2 * (q / (KD_LEAF / 2) + 1)
}

/// One k-d tree node: the bounding box of its points `kd_idx[start..end]`, and its children
/// (`LEAF_NODE` for a leaf).
#[derive(Debug, Clone, Copy)]
struct KdNode {
    lo: [f64; 4],
    hi: [f64; 4],
    start: u32,
    end: u32,
    left: u32,
    right: u32,
}

impl KdNode {
    /// Squared R^4 distance from `x` to the box (a lower bound over its points).
    #[inline]
    fn bound(&self, x: &GpInput) -> f64 {
        box_dist2(&self.lo, &self.hi, x)
    }

    /// Squared distance from the query's transmitter to the box's transmitter projection.
    #[inline]
    fn tx_bound(&self, x: &GpInput) -> f64 {
        box_dist2(&self.lo[..2], &self.hi[..2], &x[..2])
    }
}

/// The search's squared R^4 distance from `xs` to `xi`, branch-free; a point whose
/// transmitter lies outside the radius (squared: `r2`) counts as infinitely far. The hinted
/// search bounds with the same function, so its bounds round as the leaves' distances do.
#[inline(always)]
fn search_dist2(xi: &GpInput, xs: &GpInput, r2: f64) -> f64 {
    let (d0, d1) = (xi[0] - xs[0], xi[1] - xs[1]);
    let (d2, d3) = (xi[2] - xs[2], xi[3] - xs[3]);
    let tx = d0 * d0 + d1 * d1;
    let d = tx + (d2 * d2 + d3 * d3);
    if tx > r2 { f64::INFINITY } else { d }
}

/// Squared distance from `x` to the box [lo, hi] (per axis, 0 inside).
#[inline]
fn box_dist2(lo: &[f64], hi: &[f64], x: &[f64]) -> f64 {
    let mut s = 0.0;
    for ((l, h), v) in lo.iter().zip(hi).zip(x) {
        let e = (l - v).max(0.0) + (v - h).max(0.0);
        s += e * e;
    }
    s
}

/// The running `m` best of a nearest-neighbour search, sorted by squared distance (tree
/// positions).
struct Knn {
    best: [(f64, u32); MAX_LOCAL],
    len: usize,
    m: usize,
    r2: f64,
    /// Nothing at or beyond this distance can be among the m nearest (a hint's bound; inf:
    /// none).
    cap: f64,
}

impl Knn {
    #[inline]
    fn worst(&self) -> f64 {
        if self.len < self.m {
            self.cap
        } else {
            self.best[self.m - 1].0
        }
    }

    /// Inserts a point closer than [`Knn::worst`].
    #[inline]
    fn insert(&mut self, d: f64, i: u32) {
        let mut k = if self.len < self.m {
            self.len += 1;
            self.len - 1
        } else {
            self.m - 1
        };
        while k > 0 && self.best[k - 1].0 > d {
            self.best[k] = self.best[k - 1];
            k -= 1;
        }
        self.best[k] = (d, i);
    }
}

/// Entries of a packed lower factor of a local GP ([`LocalFactor`]).
const PACKED_LOCAL: usize = MAX_LOCAL * (MAX_LOCAL + 1) / 2;

/// The part of a local GP ([`DenseGp::local`]) that depends only on its ordered point set:
/// the Cholesky factor of `K_SS + diag(noise)` (packed by columns) and `K_SS^{-1} y`. A
/// link ranked again on the same points of the same snapshot (its search returned the same
/// points in the same order, which the hinted searches make common: a link moves ~1 cm
/// between ticks) reuses them and pays only for `k(S, x*)` and two triangular solves
/// instead of m(m-1)/2 more kernel values and an O(m^3) factorisation.
#[derive(Clone)]
pub struct LocalFactor {
    /// The link key it was built for (`u32::MAX`: none).
    key: u32,
    /// [`DenseGp::generation`] of the snapshot it was built on.
    generation: u64,
    /// Its points, in order.
    idx: [u32; MAX_LOCAL],
    m: u8,
    /// Lower factor, column c's rows c..m at `packed_col(c, m)`.
    l: [f64; PACKED_LOCAL],
    /// K_SS^{-1} y.
    w: [f64; MAX_LOCAL],
}

impl Default for LocalFactor {
    fn default() -> Self {
        Self {
            key: u32::MAX,
            generation: 0,
            idx: [0; MAX_LOCAL],
            m: 0,
            l: [0.0; PACKED_LOCAL],
            w: [0.0; MAX_LOCAL],
        }
    }
}

impl LocalFactor {
    /// True when it holds the factor of these ordered points on this snapshot for this key.
    fn holds(&self, key: u32, generation: u64, idx: &[usize]) -> bool {
        self.key == key
            && self.generation == generation
            && usize::from(self.m) == idx.len()
            && self.idx.iter().zip(idx).all(|(&a, &b)| a as usize == b)
    }
}

/// Offset of column `c` (rows c..m) in a packed lower factor of order m.
#[inline(always)]
fn packed_col(c: usize, m: usize) -> usize {
    c * m - c * c.saturating_sub(1) / 2
}

/// [`LocalFactor`]s by link key (slot = key mod slots; each entry keeps its key). Only for
/// teams of at most [`FactorCache::MAX_SLOTS`] links: a larger team ranks each link again
/// only every tens of ticks (128 of its thousands per tick), when its points have mostly
/// changed, and the slots would outgrow the caches (measured at N = 100: no gain).
#[derive(Clone, Default)]
struct FactorCache {
    slots: Vec<LocalFactor>,
}

impl FactorCache {
    /// At most this many links (4.6 kB each): every link of a team of up to 64 robots.
    const MAX_SLOTS: usize = 4096;

    fn new(links: usize) -> Self {
        let n = if links <= Self::MAX_SLOTS { links } else { 0 };
        Self {
            slots: vec![LocalFactor::default(); n],
        }
    }

    fn slot(&mut self, key: u32) -> Option<&mut LocalFactor> {
        let n = self.slots.len();
        if n == 0 {
            return None;
        }
        self.slots.get_mut(key as usize % n)
    }
}

/// DCM's link model in the controller: rows from the conservative bound [`DenseGp::bound`]
/// (or from [`DenseGp::exact`] when `local.row_points == 0`), edge ranking from
/// [`DenseGp::local`].
#[derive(Clone)]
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
    /// Per link key ([`LinkQuery::link`]): the ranking's last nearest points, which bound
    /// the next search of the same link ([`DenseGp::nearest_hinted`]; the answer is the
    /// same with any hint, only the search is shorter).
    rank_hints: HintTable,
    /// The same for the rows' searches.
    row_hints: HintTable,
    /// The ranking's local factors by link key (reused while a link's points stay the same).
    rank_factors: FactorCache,
}

/// The last nearest points of each link key (allocated by
/// [`DenseGpLinkModel::with_links`]).
#[derive(Clone, Default)]
struct HintTable {
    idx: Vec<[u32; MAX_LOCAL]>,
    len: Vec<u8>,
}

impl HintTable {
    fn new(links: usize) -> Self {
        Self {
            idx: vec![[0; MAX_LOCAL]; links],
            len: vec![0; links],
        }
    }

    /// The hint of `link` (empty: none).
    fn get(&self, link: u32) -> &[u32] {
        let k = link as usize;
        match (self.idx.get(k), self.len.get(k)) {
            (Some(h), Some(&l)) => &h[..l as usize],
            _ => &[],
        }
    }

    /// Keeps `found` as the hint of `link` (nothing for a link without a slot).
    fn set(&mut self, link: u32, found: &[usize]) {
        let k = link as usize;
        if let (Some(h), Some(l)) = (self.idx.get_mut(k), self.len.get_mut(k)) {
            for (d, &s) in h.iter_mut().zip(found) {
                *d = u32::try_from(s).unwrap_or(u32::MAX);
            }
            *l = found.len().min(MAX_LOCAL) as u8;
        }
    }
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
            rank_hints: HintTable::default(),
            row_hints: HintTable::default(),
            rank_factors: FactorCache::default(),
        }
    }

    /// Keeps each search's answer for the next query of the same link key, for keys below
    /// `links` (`n * n` for a team of n; allocates here, nothing after).
    pub fn with_links(mut self, links: usize) -> Self {
        self.rank_hints = HintTable::new(links);
        self.row_hints = HintTable::new(links);
        self.rank_factors = FactorCache::new(links);
        self
    }

    /// Uses a prior mean (with the eps it is relative to); it must be the one the ingest
    /// process subtracted from the labels.
    pub fn with_prior(mut self, prior: PriorMean, eps: f64) -> Self {
        self.prior = (prior, eps);
        self
    }

    /// Uses these local approximations (ranking and rows).
    pub fn with_evaluation(mut self, local: LocalParams) -> Self {
        self.local = local;
        self
    }

    /// The exact posterior's barrier for every query, in blocked batches.
    fn eval_exact(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let cap = self.post.len();
        for (qc, oc) in queries.chunks(cap).zip(out.chunks_mut(cap)) {
            self.inputs.clear();
            self.inputs
                .extend(qc.iter().map(|q| link_input(q.tx, q.rx)));
            let post = &mut self.post[..qc.len()];
            self.gp.exact(&self.inputs, post);
            for (((o, p), q), xs) in oc.iter_mut().zip(post.iter_mut()).zip(qc).zip(&self.inputs) {
                add_fine_structure(&self.gp, &self.local, xs, p);
                *o = barrier_eval(&self.form, &self.prior, q, p);
            }
        }
    }
}

/// Adds the fine structure's local posterior variance ([`LocalParams::rough_sigma`]) and its
/// gradient to `p` (nothing when it is off).
pub fn add_fine_structure(gp: &DenseGp, local: &LocalParams, xs: &GpInput, p: &mut Posterior) {
    if local.rough_sigma <= 0.0 {
        return;
    }
    let mut idx = [0usize; MAX_LOCAL];
    let len = gp.nearest(xs, local.rough_points, f64::INFINITY, &mut idx);
    let sr2 = local.rough_sigma * local.rough_sigma;
    let inv_lr2 = 1.0 / (local.rough_length * local.rough_length);
    let r = gp.local_with(xs, &idx[..len], sr2, inv_lr2);
    p.var += r.var;
    for d in 0..4 {
        p.dvar[d] += r.dvar[d];
    }
}

impl LinkModel for DenseGpLinkModel {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        if self.local.row_points > 0 {
            let mut idx = [0usize; MAX_LOCAL];
            for (q, o) in queries.iter().zip(out.iter_mut()) {
                let xs = link_input(q.tx, q.rx);
                let len = self.gp.nearest_hinted(
                    &xs,
                    self.local.row_points,
                    f64::INFINITY,
                    self.row_hints.get(q.link),
                    &mut idx,
                );
                self.row_hints.set(q.link, &idx[..len]);
                let mut p = self.gp.bound(&xs, &idx[..len]);
                add_fine_structure(&self.gp, &self.local, &xs, &mut p);
                *o = barrier_eval(&self.form, &self.prior, q, &p);
            }
            return;
        }
        self.eval_exact(queries, out);
    }

    fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        if self.local.ranking_points == 0 {
            // The exact posterior over the whole active set (O(Q^2) per link).
            self.eval_exact(queries, out);
            return;
        }
        let mut idx = [0usize; MAX_LOCAL];
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let xs = link_input(q.tx, q.rx);
            let len = self.gp.nearest_hinted(
                &xs,
                self.local.ranking_points,
                self.local.ranking_radius,
                self.rank_hints.get(q.link),
                &mut idx,
            );
            self.rank_hints.set(q.link, &idx[..len]);
            let mut p = match self.rank_factors.slot(q.link) {
                Some(f) => self.gp.local_reusing(&xs, &idx[..len], q.link, f),
                None => self.gp.local(&xs, &idx[..len]),
            };
            add_fine_structure(&self.gp, &self.local, &xs, &mut p);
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
    use crate::link::form_barrier;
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
        let mut d = DenseGp::new(cap, batch);
        load_into(&mut d, gp);
        d
    }

    /// Loads `gp`'s snapshot into `d` (as the controller does with a new one).
    fn load_into(d: &mut DenseGp, gp: &OnlineGp) {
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
        d.load(&view).unwrap();
    }

    // The straightforward evaluations as they were before the vectorised ones (libm exp,
    // one sum in point order): the oracle of the optimised code.
    #[allow(clippy::needless_range_loop)]
    fn ref_local_with(
        g: &DenseGp,
        xs: &GpInput,
        idx: &[usize],
        sf2: f64,
        inv_l2: f64,
    ) -> Posterior {
        let kern = |a: &GpInput, b: &GpInput| sf2 * (-0.5 * dist2(a, b) * inv_l2).exp();
        let m = idx.len().min(MAX_LOCAL);
        if m == 0 {
            return Posterior {
                var: sf2,
                ..Posterior::default()
            };
        }
        const S: usize = MAX_LOCAL;
        // The subset's inputs, K_SS (lower triangle, column-major: a[c * S + r], r >= c),
        // k(S, x*) and the labels.
        let mut pts = [[0.0f64; 4]; S];
        for (p, &i) in pts.iter_mut().zip(&idx[..m]) {
            *p = g.x[i];
        }
        let mut a = [0.0f64; S * S];
        let mut k = [0.0f64; S];
        let mut w = [0.0f64; S];
        for c in 0..m {
            k[c] = kern(&pts[c], xs);
            w[c] = g.y[idx[c]];
            a[c * S + c] = sf2 + g.noise[idx[c]];
            for r in c + 1..m {
                a[c * S + r] = kern(&pts[r], &pts[c]);
            }
        }
        // Right-looking Cholesky in place (column axpys, contiguous and independent).
        for j in 0..m {
            let d = a[j * S + j].max(1e-12).sqrt();
            a[j * S + j] = d;
            for v in &mut a[j * S + j + 1..j * S + m] {
                *v /= d;
            }
            let (head, tail) = a.split_at_mut((j + 1) * S);
            let colj = &head[j * S..j * S + m];
            for c in j + 1..m {
                let l = colj[c];
                let colc = &mut tail[(c - j - 1) * S + c..(c - j - 1) * S + m];
                for (x, y) in colc.iter_mut().zip(&colj[c..m]) {
                    *x -= l * y;
                }
            }
        }
        // Forward solves L z = y and L v = k together (column-oriented).
        let mut v = k;
        for t in 0..m {
            let d = a[t * S + t];
            w[t] /= d;
            v[t] /= d;
            let (wt, vt) = (w[t], v[t]);
            let col = &a[t * S + t + 1..t * S + m];
            for ((wr, vr), l) in w[t + 1..m].iter_mut().zip(&mut v[t + 1..m]).zip(col) {
                *wr -= l * wt;
                *vr -= l * vt;
            }
        }
        let ss: f64 = v[..m].iter().map(|x| x * x).sum();
        // Backward solves L^T w = z (w = K_SS^{-1} y) and L^T beta = v (beta = K_SS^{-1} k).
        let mut beta = v;
        for r in (0..m).rev() {
            let col = &a[r * S + r + 1..r * S + m];
            let (mut sw, mut sb) = (w[r], beta[r]);
            for ((l, wt), bt) in col.iter().zip(&w[r + 1..m]).zip(&beta[r + 1..m]) {
                sw -= l * wt;
                sb -= l * bt;
            }
            w[r] = sw / a[r * S + r];
            beta[r] = sb / a[r * S + r];
        }
        let mut p = Posterior {
            var: (sf2 - ss).max(0.0),
            ..Posterior::default()
        };
        for r in 0..m {
            let xr = &pts[r];
            let wm = k[r] * w[r] * inv_l2;
            let wv = -2.0 * beta[r] * k[r] * inv_l2;
            p.mean += k[r] * w[r];
            for d in 0..4 {
                p.dmean[d] += wm * (xr[d] - xs[d]);
                p.dvar[d] += wv * (xr[d] - xs[d]);
            }
        }
        p
    }

    fn ref_mean_lower_bound(g: &DenseGp, xs: &GpInput) -> (f64, [f64; 4]) {
        let mut mean = 0.0;
        let mut tail = 0.0;
        let mut dmean = [0.0; 4];
        let cut = 2.0 * MEAN_CUTOFF / g.inv_l2;
        for (xi, a) in g.x[..g.q].iter().zip(&g.alpha[..g.q]) {
            let d2 = dist2(xi, xs);
            if d2 > cut {
                tail += a.abs();
                continue;
            }
            let ka = a * g.sf2 * (-0.5 * d2 * g.inv_l2).exp();
            mean += ka;
            let w = ka * g.inv_l2;
            for d in 0..4 {
                dmean[d] += w * (xi[d] - xs[d]);
            }
        }
        (mean - tail * g.sf2 * (-MEAN_CUTOFF).exp(), dmean)
    }

    /// The rows' bound and the ranking from the straightforward evaluations.
    struct Reference(DenseGpLinkModel);

    impl LinkModel for Reference {
        fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
            let m = &self.0;
            let mut idx = [0usize; MAX_LOCAL];
            for (q, o) in queries.iter().zip(out.iter_mut()) {
                let xs = link_input(q.tx, q.rx);
                let len =
                    m.gp.nearest(&xs, m.local.row_points, f64::INFINITY, &mut idx);
                let mut p = ref_local_with(&m.gp, &xs, &idx[..len], m.gp.sf2, m.gp.inv_l2);
                (p.mean, p.dmean) = ref_mean_lower_bound(&m.gp, &xs);
                *o = barrier_eval(&m.form, &m.prior, q, &p);
            }
        }

        fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
            let m = &self.0;
            let mut idx = [0usize; MAX_LOCAL];
            for (q, o) in queries.iter().zip(out.iter_mut()) {
                let xs = link_input(q.tx, q.rx);
                let len = m.gp.nearest(
                    &xs,
                    m.local.ranking_points,
                    m.local.ranking_radius,
                    &mut idx,
                );
                let p = ref_local_with(&m.gp, &xs, &idx[..len], m.gp.sf2, m.gp.inv_l2);
                *o = barrier_eval(&m.form, &m.prior, q, &p);
            }
        }

        fn ranking_is_exact(&self) -> bool {
            false
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn the_vectorised_evaluations_equal_the_straightforward_ones() {
        // Random GPs (several sizes, not multiples of the SIMD blocks), random queries, every
        // subset size: the local GP (mean, variance, gradients), its variance-only form and the
        // O(Q) mean equal the straightforward code to rounding.
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut idx = [0usize; MAX_LOCAL];
        for (seed, q) in [(1u64, 1usize), (2, 7), (3, 130), (4, 257), (5, 600)] {
            let gp = filled(seed, q + q / 3, q);
            let dense = dense_of(&gp, q, 8);
            for t in 0..100 {
                let xs = if t % 5 == 0 {
                    gp.inputs()[t % gp.len()]
                } else {
                    random_input(&mut rng)
                };
                let m = 1 + t % MAX_LOCAL;
                let len = dense.nearest(&xs, m, f64::INFINITY, &mut idx);
                let (sf2, il2) = if t % 3 == 0 {
                    (4.0, 1.0 / 0.07f64.powi(2))
                } else {
                    (dense.sf2, dense.inv_l2)
                };
                let a = dense.local_with(&xs, &idx[..len], sf2, il2);
                let b = ref_local_with(&dense, &xs, &idx[..len], sf2, il2);
                assert!(close(a.mean, b.mean, 1e-12), "{} vs {}", a.mean, b.mean);
                assert!(close(a.var, b.var, 1e-12), "{} vs {}", a.var, b.var);
                for d in 0..4 {
                    assert!(close(a.dmean[d], b.dmean[d], 1e-12));
                    assert!(close(a.dvar[d], b.dvar[d], 1e-12));
                }
                let v = dense.local_var(&xs, &idx[..len]);
                let full = dense.local(&xs, &idx[..len]);
                assert_eq!((v.var, v.dvar), (full.var, full.dvar));
                let (ma, da) = dense.mean_lower_bound(&xs);
                let (mb, db) = ref_mean_lower_bound(&dense, &xs);
                let scale: f64 =
                    dense.alpha[..dense.q].iter().map(|a| a.abs()).sum::<f64>() * dense.sf2;
                assert!((ma - mb).abs() <= 1e-13 * (1.0 + scale), "{ma} vs {mb}");
                for d in 0..4 {
                    assert!((da[d] - db[d]).abs() <= 1e-13 * (1.0 + scale * dense.inv_l2 * 4.0));
                }
            }
        }
    }

    #[test]
    fn the_planner_chooses_the_same_trees_and_rows_as_with_the_straightforward_model() {
        // The deployed planner over moving random teams, with the optimised model and with
        // the straightforward one: the same trees (edges), the same rows to rounding, the same
        // controls.
        use crate::step::{ControlParams, StepPlanner, StepReport, goal_seeking};
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let form = BarrierForm::Lcb {
            beta: 2.0,
            margin: 0.5,
        };
        let (mut tree_edges, mut conn_rows) = (0, 0);
        for trial in 0..4 {
            // Labels 6 dB higher than `filled`'s: some links are certified, some not.
            let mut gp = OnlineGp::new(
                GpParams {
                    budget: 400,
                    ..GpParams::default()
                },
                8,
            )
            .unwrap();
            for _ in 0..500 {
                let x = random_input(&mut rng);
                gp.add(x, 6.0 + x[0] - x[3] + rng.random_range(-1.0..1.0))
                    .unwrap();
            }
            let n = 6 + 2 * trial as usize;
            let mut fast = DenseGpLinkModel::new(form, 400, 8).with_evaluation(LocalParams {
                ranking_points: 32,
                ranking_radius: 10.0,
                ..LocalParams::default()
            });
            fast.gp = dense_of(&gp, 400, 8);
            let mut slow = Reference(fast.clone());
            let mut x: Vec<crate::Vec2> = (0..n)
                .map(|_| crate::Vec2::new(rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)))
                .collect();
            let goals: Vec<crate::Vec2> = (0..n)
                .map(|_| crate::Vec2::new(rng.random_range(-1.0..3.0), rng.random_range(-1.0..3.0)))
                .collect();
            // Half the pairs measured (candidates whatever their class).
            let measured: Vec<bool> = (0..n * n).map(|k| k % 2 == 0).collect();
            let mut p = ControlParams {
                candidate_range: f64::INFINITY,
                ranking_budget: 8,
                ..ControlParams::default()
            };
            p.qp.time_limit = 10.0;
            let (mut a, mut b) = (StepPlanner::new(n), StepPlanner::new(n));
            let (mut ua, mut ub) = (vec![crate::Vec2::zeros(); n], vec![crate::Vec2::zeros(); n]);
            let (mut ra, mut rb) = (StepReport::default(), StepReport::default());
            for _ in 0..25 {
                let u_ref: Vec<crate::Vec2> = x
                    .iter()
                    .zip(&goals)
                    .map(|(xi, g)| goal_seeking(*xi, *g, 1.0, p.alpha))
                    .collect();
                a.step(&mut fast, &x, &u_ref, &measured, &[], &p, &mut ua, &mut ra);
                b.step(&mut slow, &x, &u_ref, &measured, &[], &p, &mut ub, &mut rb);
                tree_edges += ra.tree.len();
                conn_rows += a
                    .rows()
                    .iter()
                    .filter(|r| r.kind == crate::cbf::RowKind::Connectivity)
                    .count();
                assert_eq!(ra.tree.len(), rb.tree.len());
                for (ea, eb) in ra.tree.iter().zip(&rb.tree) {
                    assert_eq!((ea.a, ea.b), (eb.a, eb.b));
                    assert!(close(ea.w, eb.w, 1e-9));
                }
                assert_eq!(a.rows().len(), b.rows().len());
                for (r, s) in a.rows().iter().zip(b.rows()) {
                    assert_eq!((r.kind, r.i, r.j), (s.kind, s.i, s.j));
                    assert!(close(r.rhs, s.rhs, 1e-10));
                    assert!((r.a_i - s.a_i).norm() < 1e-10 && (r.a_j - s.a_j).norm() < 1e-10);
                }
                for (u, v) in ua.iter().zip(&ub) {
                    assert!((u - v).norm() < 1e-6);
                }
                for (xi, ui) in x.iter_mut().zip(&ua) {
                    *xi += 0.05 * ui;
                }
            }
        }
        // The comparison is not vacuous: trees were chosen and their rows built.
        assert!(
            tree_edges > 100 && conn_rows > 100,
            "{tree_edges} {conn_rows}"
        );
    }

    #[test]
    fn the_fine_structure_variance_has_its_closed_form_and_its_gradient() {
        let local = LocalParams {
            rough_sigma: 2.0,
            rough_length: 0.07,
            ..LocalParams::default()
        };
        let sr2 = 4.0;
        // One observation at x0 with noise s2: at x0 the fine component's posterior variance
        // is sr2 s2 / (sr2 + s2); far from it (50 length scales), its prior sr2.
        let mut one = OnlineGp::new(GpParams::default(), 8).unwrap();
        let x0 = [0.5, 0.5, 1.0, 1.0];
        one.add(x0, 1.0).unwrap();
        let s2 = one.params().noise_var;
        let dense = dense_of(&one, 8, 4);
        let mut at = Posterior::default();
        add_fine_structure(&dense, &local, &x0, &mut at);
        assert!((at.var - sr2 * s2 / (sr2 + s2)).abs() < 1e-9, "{}", at.var);
        let mut far = Posterior::default();
        add_fine_structure(&dense, &local, &[4.0, 0.5, 1.0, 1.0], &mut far);
        assert!((far.var - sr2).abs() < 1e-9, "{}", far.var);
        // Off: nothing added.
        let mut off = Posterior::default();
        add_fine_structure(&dense, &LocalParams::default(), &x0, &mut off);
        assert_eq!(off, Posterior::default());
        // The gradient of the added variance equals central finite differences, near many
        // points (the nearest 16 of 200).
        let gp = filled(5, 200, 200);
        let dense = dense_of(&gp, 200, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let xs = random_input(&mut rng);
            let mut p = Posterior::default();
            add_fine_structure(&dense, &local, &xs, &mut p);
            assert!(p.var > 0.0 && p.var <= sr2 + 1e-12);
            for d in 0..4 {
                let h = 1e-6;
                let (mut a, mut b) = (xs, xs);
                a[d] += h;
                b[d] -= h;
                let (mut pa, mut pb) = (Posterior::default(), Posterior::default());
                add_fine_structure(&dense, &local, &a, &mut pa);
                add_fine_structure(&dense, &local, &b, &mut pb);
                let fd = (pa.var - pb.var) / (2.0 * h);
                // The nearest set may change between a and b; skip those (rare) cases.
                if (fd - p.dvar[d]).abs() > 1e-4 * (1.0 + fd.abs()) {
                    let mut idx = [0usize; MAX_LOCAL];
                    let mut ia = [0usize; MAX_LOCAL];
                    let na = dense.nearest(&a, 16, f64::INFINITY, &mut ia);
                    let nb = dense.nearest(&b, 16, f64::INFINITY, &mut idx);
                    let mut sa = ia[..na].to_vec();
                    let mut sb = idx[..nb].to_vec();
                    sa.sort_unstable();
                    sb.sort_unstable();
                    assert_ne!(sa, sb, "dvar {} vs fd {fd}", p.dvar[d]);
                }
            }
        }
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
    fn the_rows_bound_never_exceeds_the_exact_barrier() {
        // Oracle: the exact posterior of the online GP (a separate implementation). The bound
        // never raises its mean and never lowers its variance, over random queries and random subsets
        // of every size, so h_bound <= h under both barrier forms.
        let gp = filled(11, 400, 300);
        let dense = dense_of(&gp, 300, 8);
        let mut oracle = gp.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut idx = [0usize; MAX_LOCAL];
        let forms = [
            BarrierForm::Paper,
            BarrierForm::Lcb {
                beta: 2.0,
                margin: 1.0,
            },
        ];
        for t in 0..200 {
            let xs = random_input(&mut rng);
            let p = oracle.posterior(&xs);
            let m = 1 + t % MAX_LOCAL;
            let len = if t % 2 == 0 {
                dense.nearest(&xs, m, f64::INFINITY, &mut idx)
            } else {
                for v in idx.iter_mut().take(m) {
                    *v = rng.random_range(0..gp.len());
                }
                m
            };
            let b = dense.bound(&xs, &idx[..len]);
            // The mean is a lower bound, tight to the cut-off's 1e-9 sum |alpha|.
            assert!(b.mean <= p.mean + 1e-9, "{} above {}", b.mean, p.mean);
            assert!(p.mean - b.mean < 1e-6, "{} vs {}", b.mean, p.mean);
            for d in 0..4 {
                assert!((b.dmean[d] - p.dmean[d]).abs() < 1e-8);
            }
            assert!(b.var >= p.var - 1e-9, "{} < {}", b.var, p.var);
            for f in &forms {
                assert!(form_barrier(f, &b).0 <= form_barrier(f, &p).0 + 1e-9);
            }
        }
        // No subset: the prior variance.
        let xs = random_input(&mut rng);
        assert_eq!(dense.bound(&xs, &[]).var, gp.params().sigma_f.powi(2));
    }

    #[test]
    fn the_rows_bound_gradient_equals_finite_differences() {
        // The bound with its subset held fixed is a smooth function of the query; its gradient
        // (exact mean's, subset variance's) must match central differences.
        let gp = filled(12, 250, 250);
        let dense = dense_of(&gp, 250, 8);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut idx = [0usize; MAX_LOCAL];
        for _ in 0..20 {
            let xs = random_input(&mut rng);
            let len = dense.nearest(&xs, MAX_LOCAL, f64::INFINITY, &mut idx);
            let b = dense.bound(&xs, &idx[..len]);
            let h = 1e-5;
            for d in 0..4 {
                let (mut a, mut c) = (xs, xs);
                a[d] += h;
                c[d] -= h;
                let (pa, pc) = (dense.bound(&a, &idx[..len]), dense.bound(&c, &idx[..len]));
                let fd_mean = (pa.mean - pc.mean) / (2.0 * h);
                let fd_var = (pa.var - pc.var) / (2.0 * h);
                assert!((fd_mean - b.dmean[d]).abs() < 1e-5 * (1.0 + fd_mean.abs()));
                assert!((fd_var - b.dvar[d]).abs() < 1e-5 * (1.0 + fd_var.abs()));
            }
        }
    }

    #[test]
    fn the_link_model_rows_are_the_bound_and_exact_when_asked() {
        let gp = filled(13, 300, 200);
        let form = BarrierForm::Lcb {
            beta: 2.0,
            margin: 1.0,
        };
        let mut model = DenseGpLinkModel::new(form, 200, 8);
        model.gp = dense_of(&gp, 200, 8);
        let mut oracle = crate::link::GpLinkModel::new(gp.clone(), form, 64);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let qs: Vec<LinkQuery> = (0..40)
            .map(|_| {
                let x = random_input(&mut rng);
                LinkQuery::at(crate::Vec2::new(x[0], x[1]), crate::Vec2::new(x[2], x[3]))
            })
            .collect();
        let mut exact = vec![LinkEval::default(); qs.len()];
        oracle.eval(&qs, &mut exact);
        let mut bound = exact.clone();
        model.eval(&qs, &mut bound);
        let mut gap = 0.0f64;
        for (b, e) in bound.iter().zip(&exact) {
            assert!(b.h <= e.h + 1e-9, "bound {} above exact {}", b.h, e.h);
            gap = gap.max(e.h - b.h);
        }
        // The bound is not vacuous: some subset leaves out information.
        assert!(gap > 0.0);
        model.local.row_points = 0;
        model.eval(&qs, &mut bound);
        for (b, e) in bound.iter().zip(&exact) {
            assert!((b.h - e.h).abs() < 1e-8);
            assert!((b.grad_tx - e.grad_tx).norm() < 1e-8 && (b.grad_rx - e.grad_rx).norm() < 1e-8);
        }
    }

    /// Reusing a local factor gives the fresh local GP's numbers bit for bit: for random
    /// ordered sets of every size, queries near and far, the same set queried again (the
    /// factor reused), a reordered set, another key in the same slot and a new snapshot
    /// (each rebuilds); and the factor is reused exactly when it should be.
    #[test]
    fn a_reused_local_factor_gives_the_fresh_local_gp_bit_for_bit() {
        let gp = filled(11, 300, 300);
        let mut dense = dense_of(&gp, 300, 8);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut f = LocalFactor::default();
        let same = |a: &Posterior, b: &Posterior| {
            a.mean.to_bits() == b.mean.to_bits()
                && a.var.to_bits() == b.var.to_bits()
                && (0..4).all(|d| {
                    a.dmean[d].to_bits() == b.dmean[d].to_bits()
                        && a.dvar[d].to_bits() == b.dvar[d].to_bits()
                })
        };
        for round in 0..200 {
            let xs = random_input(&mut rng);
            let m = 1 + round % MAX_LOCAL;
            let mut idx = [0usize; MAX_LOCAL];
            let len = dense.nearest(&xs, m, f64::INFINITY, &mut idx);
            let set = &idx[..len];
            let key = (round % 7) as u32;
            let fresh = dense.local(&xs, set);
            let built = f.holds(key, dense.generation(), set);
            let got = dense.local_reusing(&xs, set, key, &mut f);
            assert!(
                same(&fresh, &got),
                "round {round} (m {len}, reused {built})"
            );
            assert!(f.holds(key, dense.generation(), set));
            // The same points for a query 1 cm away: the factor is reused.
            let near = [xs[0] + 0.01, xs[1], xs[2] - 0.005, xs[3]];
            let got = dense.local_reusing(&near, set, key, &mut f);
            assert!(same(&dense.local(&near, set), &got), "round {round} reused");
            // Reordered: rebuilt, and still the fresh numbers of that order.
            if len > 1 {
                let mut rev = set.to_vec();
                rev.reverse();
                assert!(!f.holds(key, dense.generation(), &rev));
                let got = dense.local_reusing(&near, &rev, key, &mut f);
                assert!(
                    same(&dense.local(&near, &rev), &got),
                    "round {round} reordered"
                );
            }
            // Another key: rebuilt.
            assert!(!f.holds(key + 1, dense.generation(), &idx[..len]));
            if round % 50 == 49 {
                // A new snapshot loaded into the same model (its generation moves on): the
                // factor of the same ordered points is rebuilt, not reused.
                let _ = dense.local_reusing(&xs, set, key, &mut f);
                load_into(&mut dense, &filled(12 + round as u64, 300, 300));
                assert!(!f.holds(key, dense.generation(), set));
                let got = dense.local_reusing(&xs, set, key, &mut f);
                assert!(
                    same(&dense.local(&xs, set), &got),
                    "round {round} new snapshot"
                );
            }
        }
        // An empty factor matches no key of a loaded snapshot.
        assert!(dense.generation() > 0);
        assert!(!LocalFactor::default().holds(0, dense.generation(), &[]));
    }

    #[test]
    fn packed_columns_follow_each_other() {
        for m in 1..=MAX_LOCAL {
            for c in 0..m {
                assert_eq!(packed_col(c, m) + (m - c), packed_col(c + 1, m));
            }
            assert_eq!(packed_col(m, m), m * (m + 1) / 2);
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

    /// A snapshot of the inputs `x` with an identity factor (only the index is used).
    fn index_of(x: &[GpInput]) -> DenseGp {
        let q = x.len();
        let mut chol = vec![0.0; q * (q + 1) / 2];
        for i in 0..q {
            chol[i * (i + 1) / 2 + i] = 1.0;
        }
        let alpha = vec![0.0; q];
        let view = PackedGp {
            x,
            alpha: &alpha,
            chol: &chol,
            sigma_f: 0.5,
            length: 1.0,
        };
        let mut d = DenseGp::new(q + 3, 4);
        d.load(&view).unwrap();
        d
    }

    #[test]
    fn kd_tree_holds_every_point_once_and_nearest_matches_brute_force_with_ties() {
        // Small sets (root leaf, one split), inputs on a coarse lattice with duplicates (many
        // equal distances), every m, several radii.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for q in [1usize, 5, 9, 17, 120, 400] {
            let x: Vec<GpInput> = (0..q)
                .map(|_| {
                    let mut p = [0.0; 4];
                    for v in &mut p {
                        *v = f64::from(rng.random_range(0..5u8)) * 0.5;
                    }
                    p
                })
                .collect();
            let dense = index_of(&x);
            let mut seen = vec![0u8; q];
            for &i in &dense.kd_idx {
                seen[i as usize] += 1;
            }
            assert!(seen.iter().all(|&c| c == 1));
            for n in &dense.kd_nodes {
                for k in n.start as usize..n.end as usize {
                    assert_eq!(n.bound(&dense.kd_x[k]), 0.0);
                    assert_eq!(dense.kd_x[k], x[dense.kd_idx[k] as usize]);
                }
            }
            assert!(dense.kd_nodes.len() <= kd_node_capacity(q));
            let mut idx = [0usize; MAX_LOCAL];
            for t in 0..60 {
                // Every third query sits on a data point.
                let xs = if t % 3 == 0 {
                    x[t % q]
                } else {
                    random_input(&mut rng)
                };
                let m = 1 + t % MAX_LOCAL;
                let radius = [0.1, 0.5, 1.0, 3.0][t % 4];
                let len = dense.nearest(&xs, m, radius, &mut idx);
                let mut brute: Vec<f64> = x
                    .iter()
                    .filter(|p| (p[0] - xs[0]).powi(2) + (p[1] - xs[1]).powi(2) <= radius * radius)
                    .map(|p| dist2(p, &xs))
                    .collect();
                brute.sort_by(f64::total_cmp);
                brute.truncate(m);
                assert_eq!(len, brute.len(), "q {q} t {t}");
                let mut uniq = idx[..len].to_vec();
                uniq.sort_unstable();
                uniq.dedup();
                assert_eq!(uniq.len(), len);
                for (k, b) in brute.iter().enumerate() {
                    assert!(
                        (dist2(&x[idx[k]], &xs) - b).abs() < 1e-12,
                        "q {q} t {t} k {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_hinted_search_returns_the_plain_searchs_points_in_its_order() {
        // Random and lattice inputs (many ties), hints from a query 1-3 cm away (the
        // controller's case), from a far query, random indices, out-of-range indices and
        // too few: every answer equals the plain search's, index for index.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for lattice in [false, true] {
            let q = 400;
            let x: Vec<GpInput> = (0..q)
                .map(|_| {
                    let mut p = random_input(&mut rng);
                    if lattice {
                        for v in &mut p {
                            *v = (*v * 4.0).round() * 0.25;
                        }
                    }
                    p
                })
                .collect();
            let dense = index_of(&x);
            let (mut plain, mut hinted, mut near) = (
                [0usize; MAX_LOCAL],
                [0usize; MAX_LOCAL],
                [0usize; MAX_LOCAL],
            );
            let mut tighter = 0;
            for t in 0..300 {
                let xs = if t % 5 == 0 {
                    x[t % q]
                } else {
                    random_input(&mut rng)
                };
                let m = 1 + t % MAX_LOCAL;
                let radius = [0.3, 1.0, f64::INFINITY][t % 3];
                let len = dense.nearest(&xs, m, radius, &mut plain);
                let step = rng.random_range(0.01..0.03);
                let mut back = xs;
                for v in &mut back {
                    *v += rng.random_range(-step..step);
                }
                let hints: Vec<Vec<u32>> = vec![
                    {
                        let l = dense.nearest(&back, m, radius, &mut near);
                        near[..l].iter().map(|&i| i as u32).collect()
                    },
                    {
                        let far = random_input(&mut rng);
                        let l = dense.nearest(&far, m, f64::INFINITY, &mut near);
                        near[..l].iter().map(|&i| i as u32).collect()
                    },
                    (0..m).map(|_| rng.random_range(0..q as u32)).collect(),
                    (0..m)
                        .map(|k| if k == 0 { q as u32 + 5 } else { 0 })
                        .collect(),
                    (0..m.saturating_sub(1)).map(|k| k as u32).collect(),
                    plain[..len].iter().map(|&i| i as u32).collect(),
                ];
                for (h, hint) in hints.iter().enumerate() {
                    let l = dense.nearest_hinted(&xs, m, radius, hint, &mut hinted);
                    assert_eq!(
                        hinted[..l],
                        plain[..len],
                        "lattice {lattice} t {t} hint {h}"
                    );
                }
                tighter += usize::from(hints[0].len() == m);
            }
            assert!(
                tighter > 100,
                "the nearby hints were used in {tighter} cases"
            );
        }
    }

    #[test]
    fn a_hint_equal_to_the_answer_survives_a_bound_that_rounds_above_it() {
        // A leaf of 16 copies of p (its box is the point) and one of far points; a query
        // for which the box's bound (summed axis by axis) rounds above the point's distance
        // (summed in pairs). The answer itself as the hint must still find p.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut found = 0;
        for _ in 0..20_000 {
            let p = random_input(&mut rng);
            let mut xs = p;
            for v in &mut xs {
                *v += rng.random_range(-0.5..0.5);
            }
            let d = {
                let e: Vec<f64> = (0..4).map(|k| p[k] - xs[k]).collect();
                (e[0] * e[0] + e[1] * e[1]) + (e[2] * e[2] + e[3] * e[3])
            };
            if box_dist2(&p, &p, &xs) < d.next_up() {
                continue;
            }
            found += 1;
            let mut x = vec![p; 16];
            x.extend((0..16).map(|k| [9.0 + k as f64, 9.0, 9.0, 9.0]));
            let dense = index_of(&x);
            let (mut plain, mut hinted) = ([0usize; MAX_LOCAL], [0usize; MAX_LOCAL]);
            for m in [1, 4, 16] {
                let len = dense.nearest(&xs, m, f64::INFINITY, &mut plain);
                assert!(plain[..len].iter().all(|&i| i < 16));
                let hint: Vec<u32> = plain[..len].iter().map(|&i| i as u32).collect();
                let l = dense.nearest_hinted(&xs, m, f64::INFINITY, &hint, &mut hinted);
                assert_eq!(hinted[..l], plain[..len], "m {m}");
            }
            if found == 20 {
                break;
            }
        }
        assert!(found > 0, "no rounding case found");
    }

    #[test]
    fn the_link_model_answers_the_same_with_and_without_hints_along_a_walk() {
        // The planner's case: a team walks (<= 1 cm per step per robot) and every pair's
        // configuration becomes a data point; the queries are the walk's configurations
        // (data points themselves) and the next ones. Hinted and cold models give the same
        // evaluations bit for bit.
        let n = 4;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut x: Vec<crate::Vec2> = (0..n)
            .map(|_| crate::Vec2::new(rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)))
            .collect();
        let mut gp = OnlineGp::new(
            GpParams {
                budget: 600,
                ..GpParams::default()
            },
            n * n,
        )
        .unwrap();
        let mut walk = vec![];
        for _ in 0..60 {
            for p in &mut x {
                *p +=
                    crate::Vec2::new(rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01));
            }
            for i in 0..n {
                for j in 0..n {
                    if i != j {
                        let xs = link_input(x[i], x[j]);
                        gp.add(xs, xs[0] - xs[3] + rng.random_range(-1.0..1.0))
                            .unwrap();
                    }
                }
            }
            walk.push(x.clone());
        }
        let form = BarrierForm::Lcb {
            beta: 2.0,
            margin: 0.5,
        };
        let local = LocalParams {
            ranking_points: 32,
            row_points: 16,
            ..LocalParams::default()
        };
        let mut cold = DenseGpLinkModel::new(form, 700, 8).with_evaluation(local);
        cold.gp = dense_of(&gp, 700, 8);
        let mut hinted = cold.clone().with_links(n * n);
        let (mut a, mut b) = (vec![], vec![]);
        let mut compared = 0;
        for conf in walk.iter().chain(walk.iter().rev()) {
            let mut qs = vec![];
            for i in 0..n {
                for j in 0..n {
                    if i != j {
                        qs.push(LinkQuery::of_link(conf[i], conf[j], i, j, n));
                        let d = crate::Vec2::new(0.004, -0.003);
                        qs.push(LinkQuery::of_link(conf[i] + d, conf[j] - d, i, j, n));
                    }
                }
            }
            for rank in [true, false] {
                a.clear();
                a.resize(qs.len(), LinkEval::default());
                b.clone_from(&a);
                if rank {
                    cold.eval_ranking(&qs, &mut a);
                    hinted.eval_ranking(&qs, &mut b);
                } else {
                    cold.eval(&qs, &mut a);
                    hinted.eval(&qs, &mut b);
                }
                assert_eq!(a, b, "rank {rank}");
                compared += qs.len();
            }
        }
        assert_eq!(compared, 2 * 120 * 2 * n * (n - 1));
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
