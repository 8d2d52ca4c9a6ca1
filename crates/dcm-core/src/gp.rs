//! The online Gaussian process over R^4 (transmitter position, receiver position) of
//! Sec. III-B: zero prior mean, squared-exponential kernel, posterior mean `mu` (eq. h_mu) and
//! variance `sigma^2` (eq. h_sigma), and their gradients (eq. gp_derivate).
//!
//! Data arrive continuously, so the GP keeps a **bounded active set** of at most `budget`
//! points, with the lower Cholesky factor `L` of `K + diag(noise)` updated incrementally with
//! faer:
//! - **merge**: a sample closer than `merge_radius` (in R^4) to an active point updates that
//!   point's label to the running mean of its samples; its noise variance shrinks to
//!   `noise_var / min(count, count_cap)` by a rank-one downdate of the trailing block (O(Q^2));
//! - **append**: otherwise the point is added as a new row of `L` with one triangular solve
//!   (O(Q^2));
//! - **evict**: when the budget is full, the least recently updated point is removed: the
//!   trailing block gets a rank-one update with the removed column (O(Q^2)), and the rows and
//!   columns on the shorter side of it move by one. `L` is stored at an offset in a buffer
//!   with `budget / 4` spare rows and columns, so removing a point in the first half moves
//!   the leading block one place down and right and advances the offset: evicting the oldest
//!   point (usually the first) moves no data at all. When an append finds no spare row, the
//!   factor is moved back to the buffer's origin (one O(Q^2) copy per `budget / 4` evictions).
//!   An append that evicts does the update and its own forward substitution in one pass over
//!   the trailing block (`OnlineGp::replace`, `chol_update`): the block is read and
//!   written once, not updated and then read again.
//!
//! `L` is never refactorised from scratch per sample. All storage is allocated at construction:
//! after start-up no operation allocates.

use faer::linalg::cholesky::llt::update::rank_r_update_clobber;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, MatMut, Par};

use crate::chol_update;

pub use dcm_params::GpParams;

/// A point of the GP's input space: (x_tx, y_tx, x_rx, y_rx) in metres.
pub type GpInput = [f64; 4];

/// Errors of the GP.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpError {
    /// A hyperparameter is out of range.
    #[error("invalid GP parameter `{key}`: {reason}")]
    InvalidParam {
        /// The parameter's config key.
        key: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A sample had a non-finite coordinate or label.
    #[error("sample has a non-finite value")]
    NonFinite,
    /// The Cholesky update lost positive definiteness (numerically).
    #[error("Cholesky update failed: the kernel matrix is not numerically positive definite")]
    NotPositiveDefinite,
}

/// What happened to one offered sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Merged into the active point with this index.
    Merged(usize),
    /// Appended as a new active point.
    Appended,
    /// Appended after evicting the least recently updated point.
    AppendedWithEviction,
}

/// Posterior mean and variance at one query and their gradients with respect to the query.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Posterior {
    /// Posterior mean mu (eq. h_mu).
    pub mean: f64,
    /// Posterior variance sigma^2 (eq. h_sigma), clamped at >= 0.
    pub var: f64,
    /// d mu / dX.
    pub dmean: [f64; 4],
    /// d sigma^2 / dX.
    pub dvar: [f64; 4],
}

/// The online GP with a bounded active set (see the module docs).
#[derive(Clone)]
pub struct OnlineGp {
    params: GpParams,
    /// Active inputs, `len() == q`.
    x: Vec<GpInput>,
    /// Active labels (mean of the merged samples).
    y: Vec<f64>,
    /// Number of samples merged into each active point.
    count: Vec<u32>,
    /// Noise variance of one reading at each active point (dB^2): the mean of its merged
    /// samples' per-reading noise ([`OnlineGp::add_with_noise`]; `noise_var` by default).
    read_var: Vec<f64>,
    /// Logical time of the last update of each point (for LRU eviction).
    touched: Vec<u64>,
    clock: u64,
    /// Lower Cholesky factor of K + diag(noise), stored at `off`: logical entry (i, j) is
    /// `l[(off + i, off + j)]`, `cap x cap` with `cap = budget + budget / 4`. Entries above
    /// the diagonal are never written (they stay zero).
    l: Mat<f64>,
    /// Offset of the logical factor in `l`; `off + q <= cap`.
    off: usize,
    /// K^{-1} y, valid when `!alpha_dirty`.
    alpha: Vec<f64>,
    alpha_dirty: bool,
    /// Scratch column of length `budget`.
    col: Mat<f64>,
    /// Scratch for the fused eviction's substitution, length `budget`.
    sol: Vec<f64>,
    /// Scratch for batched queries, `budget x batch`.
    batch: Mat<f64>,
    inv_l2: f64,
    sf2: f64,
}

impl OnlineGp {
    /// A GP with no data; `max_batch` is the largest number of queries of one
    /// [`OnlineGp::posterior_batch`] call.
    pub fn new(params: GpParams, max_batch: usize) -> Result<Self, GpError> {
        validate(&params)?;
        let q = params.budget;
        Ok(Self {
            params,
            x: Vec::with_capacity(q),
            y: Vec::with_capacity(q),
            count: Vec::with_capacity(q),
            read_var: Vec::with_capacity(q),
            touched: Vec::with_capacity(q),
            clock: 0,
            l: Mat::zeros(q + q / 4 + 1, q + q / 4 + 1),
            off: 0,
            alpha: vec![0.0; q],
            alpha_dirty: false,
            col: Mat::zeros(q, 1),
            sol: vec![0.0; q],
            batch: Mat::zeros(q, max_batch.max(1)),
            inv_l2: 1.0 / (params.length * params.length),
            sf2: params.sigma_f * params.sigma_f,
        })
    }

    /// Makes `self` a copy of `other` (the same model: inputs, labels, counts, noise, the
    /// factor), reusing `self`'s storage when both have the same budget and batch size
    /// (otherwise as `clone`). Of the factor only the active lower triangle is copied: the
    /// rest of the buffer is never read, and its strict upper triangle is zero in both. For
    /// repeating one operation from the same state (the ingest benchmark's own time) without
    /// moving the whole buffer and scratch through the caches before it.
    pub fn copy_from(&mut self, other: &OnlineGp) {
        if self.l.nrows() != other.l.nrows() || self.batch.ncols() != other.batch.ncols() {
            *self = other.clone();
            return;
        }
        self.params = other.params;
        self.x.clone_from(&other.x);
        self.y.clone_from(&other.y);
        self.count.clone_from(&other.count);
        self.read_var.clone_from(&other.read_var);
        self.touched.clone_from(&other.touched);
        self.clock = other.clock;
        self.alpha.clone_from(&other.alpha);
        self.alpha_dirty = other.alpha_dirty;
        self.inv_l2 = other.inv_l2;
        self.sf2 = other.sf2;
        let (o, q) = (other.off, other.len());
        for j in o..o + q {
            self.l.col_as_slice_mut(j)[j..o + q]
                .copy_from_slice(&other.l.col_as_slice(j)[j..o + q]);
        }
        self.off = o;
    }

    /// The hyperparameters.
    pub fn params(&self) -> &GpParams {
        &self.params
    }

    /// Number of active points Q.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when there is no data.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The active inputs.
    pub fn inputs(&self) -> &[GpInput] {
        &self.x
    }

    /// The active labels.
    pub fn labels(&self) -> &[f64] {
        &self.y
    }

    /// The number of samples merged into each active point.
    pub fn counts(&self) -> &[u32] {
        &self.count
    }

    /// Noise variance of active point `i` (dB^2): its per-reading noise over
    /// `min(count, count_cap)`.
    pub fn point_noise(&self, i: usize) -> f64 {
        self.noise_for(self.read_var[i], self.count[i])
    }

    /// The per-reading noise variance of each active point (dB^2).
    pub fn reading_noise(&self) -> &[f64] {
        &self.read_var
    }

    fn noise_for(&self, read_var: f64, count: u32) -> f64 {
        read_var / f64::from(count.clamp(1, self.params.count_cap.max(1)))
    }

    /// The squared-exponential kernel k(a, b) = sigma_f^2 exp(-||a - b||^2 / (2 l^2)).
    pub fn kernel(&self, a: &GpInput, b: &GpInput) -> f64 {
        self.sf2 * (-0.5 * dist2(a, b) * self.inv_l2).exp()
    }

    /// The valid `q x q` lower Cholesky factor (for tests and snapshots).
    pub fn cholesky(&self) -> faer::MatRef<'_, f64> {
        let q = self.len();
        self.l.as_ref().submatrix(self.off, self.off, q, q)
    }

    /// Appends the valid lower Cholesky factor packed row-major (row i: L[i][0..=i]) to
    /// `out` after clearing it: the layout of the published model snapshot.
    pub fn export_packed(&self, out: &mut Vec<f64>) {
        out.clear();
        let l = self.cholesky();
        for i in 0..self.len() {
            for j in 0..=i {
                out.push(l[(i, j)]);
            }
        }
    }

    /// Writes row `i` of L (its first i + 1 entries) into `row`.
    pub fn cholesky_row(&self, i: usize, row: &mut [f64]) {
        let l = self.cholesky();
        for (j, r) in row.iter_mut().enumerate().take(i + 1) {
            *r = l[(i, j)];
        }
    }

    /// Offers one sample (X, y). Non-finite values are rejected.
    pub fn add(&mut self, x: GpInput, y: f64) -> Result<Admission, GpError> {
        self.add_weighted(x, y, 1)
    }

    /// Offers the mean `y` of `weight` readings taken at X (one reading when `weight` is 1,
    /// as [`OnlineGp::add`]): the same as offering them one by one where they all merge into
    /// one point, whose label is their running mean and whose noise variance is
    /// `noise_var / min(count, count_cap)`. A weight of 0 counts as 1.
    pub fn add_weighted(&mut self, x: GpInput, y: f64, weight: u32) -> Result<Admission, GpError> {
        self.add_with_noise(x, y, weight, self.params.noise_var)
    }

    /// [`OnlineGp::add_weighted`] with the noise variance of one of its readings (dB^2)
    /// instead of `noise_var` (heteroscedastic noise, e.g. estimated per link from the
    /// readings themselves, `dcm_core::noise`). A merged point's per-reading noise is the
    /// weighted mean of its samples'; non-finite or non-positive noise is rejected.
    pub fn add_with_noise(
        &mut self,
        x: GpInput,
        y: f64,
        weight: u32,
        read_var: f64,
    ) -> Result<Admission, GpError> {
        let noise_ok = read_var.is_finite() && read_var > 0.0;
        if !y.is_finite() || x.iter().any(|v| !v.is_finite()) || !noise_ok {
            return Err(GpError::NonFinite);
        }
        let weight = weight.max(1);
        self.clock += 1;
        let r2 = self.params.merge_radius * self.params.merge_radius;
        let mut best = None;
        let mut best_d2 = r2;
        for (i, xi) in self.x.iter().enumerate() {
            let d2 = dist2(xi, &x);
            if d2 <= best_d2 {
                best_d2 = d2;
                best = Some(i);
            }
        }
        if let Some(i) = best {
            self.merge(i, y, weight, read_var)?;
            return Ok(Admission::Merged(i));
        }
        if self.len() == self.params.budget {
            let oldest = self
                .touched
                .iter()
                .enumerate()
                .min_by_key(|(_, t)| **t)
                .map(|(i, _)| i)
                .unwrap_or(0);
            self.replace(oldest, x, y, weight, read_var)?;
            return Ok(Admission::AppendedWithEviction);
        }
        self.append(x, y, weight, read_var)?;
        Ok(Admission::Appended)
    }

    fn merge(&mut self, i: usize, y: f64, weight: u32, read_var: f64) -> Result<(), GpError> {
        let c = self.count[i];
        let old_noise = self.noise_for(self.read_var[i], c);
        self.count[i] = c.saturating_add(weight);
        let n = f64::from(self.count[i]);
        // The same expression as the label's running mean (kept bit for bit).
        self.y[i] += (y - self.y[i]) * f64::from(weight) / n;
        // Equal noise adds exactly 0: the fixed noise stays bit for bit.
        self.read_var[i] += (read_var - self.read_var[i]) * f64::from(weight) / n;
        let new_noise = self.noise_for(self.read_var[i], self.count[i]);
        self.touched[i] = self.clock;
        self.alpha_dirty = true;
        let delta = old_noise - new_noise;
        if delta != 0.0 {
            // K' = K - delta e_i e_i^T: a rank-one downdate (delta > 0) or update (delta < 0,
            // noisier readings) of the trailing block from row i.
            let q = self.len();
            let m = q - i;
            let mut w = self.col.as_mut().submatrix_mut(0, 0, m, 1);
            w.fill(0.0);
            w[(0, 0)] = delta.abs().sqrt();
            let mut a = [-delta.signum()];
            let o = self.off;
            let lt = self.l.as_mut().submatrix_mut(o + i, o + i, m, m);
            rank_r_update_clobber(
                lt,
                w,
                faer::ColMut::from_slice_mut(&mut a).as_diagonal_mut(),
            )
            .map_err(|_| GpError::NotPositiveDefinite)?;
        }
        Ok(())
    }

    fn append(&mut self, x: GpInput, y: f64, weight: u32, read_var: f64) -> Result<(), GpError> {
        let q = self.len();
        if self.off + q >= self.l.nrows() {
            self.move_to_origin();
        }
        for (i, xi) in self.x.iter().enumerate() {
            self.col[(i, 0)] = self.sf2 * (-0.5 * dist2(xi, &x) * self.inv_l2).exp();
        }
        {
            let lq = self.l.as_ref().submatrix(self.off, self.off, q, q);
            let v = self.col.as_mut().submatrix_mut(0, 0, q, 1);
            solve_lower_triangular_in_place(lq, v, Par::Seq);
        }
        let mut ss = 0.0;
        for i in 0..q {
            ss += self.col[(i, 0)] * self.col[(i, 0)];
        }
        let d = self.sf2 + self.noise_for(read_var, weight) - ss;
        if d <= 1e-12 * self.sf2 || !d.is_finite() {
            return Err(GpError::NotPositiveDefinite);
        }
        let o = self.off;
        for i in 0..q {
            self.l[(o + q, o + i)] = self.col[(i, 0)];
        }
        self.l[(o + q, o + q)] = d.sqrt();
        self.push_point(x, y, weight, read_var);
        Ok(())
    }

    /// The bookkeeping of a point whose row has just been written at the end of the factor.
    fn push_point(&mut self, x: GpInput, y: f64, weight: u32, read_var: f64) {
        self.x.push(x);
        self.y.push(y);
        self.count.push(weight);
        self.read_var.push(read_var);
        self.touched.push(self.clock);
        self.alpha_dirty = true;
    }

    /// Removes active point `k`: the trailing block gets the rank-one update
    /// `L33 L33^T + l32 l32^T`, then the shorter side moves by one (see the module docs).
    pub fn remove(&mut self, k: usize) -> Result<(), GpError> {
        let q = self.len();
        if k >= q {
            return Ok(());
        }
        let o = self.off;
        let m = q - k - 1;
        if m > 0 {
            for r in 0..m {
                self.col[(r, 0)] = self.l[(o + k + 1 + r, o + k)];
            }
            let w = self.col.as_mut().submatrix_mut(0, 0, m, 1);
            let mut a = [1.0];
            let lt = self.l.as_mut().submatrix_mut(o + k + 1, o + k + 1, m, m);
            rank_r_update_clobber(
                lt,
                w,
                faer::ColMut::from_slice_mut(&mut a).as_diagonal_mut(),
            )
            .map_err(|_| GpError::NotPositiveDefinite)?;
        }
        self.close_gap(k);
        Ok(())
    }

    /// Evicts active point `k` and appends `x` (as [`OnlineGp::remove`] then an append, the
    /// same factor up to rounding) in one pass over the trailing block: each of its columns
    /// gets the rank-one update and is used at once for the forward substitution of the new
    /// point's kernel column (`crate::chol_update`), so the block is read and written once
    /// instead of being updated and then read again (the eviction is memory-bound).
    fn replace(
        &mut self,
        k: usize,
        x: GpInput,
        y: f64,
        weight: u32,
        read_var: f64,
    ) -> Result<(), GpError> {
        let q = self.len();
        if k >= q {
            return self.append(x, y, weight, read_var);
        }
        let noise = self.noise_for(read_var, weight);
        let (o, sf2, inv_l2) = (self.off, self.sf2, self.inv_l2);
        let Self {
            l, col, sol, x: xs, ..
        } = self;
        let v = &mut sol[..q];
        // The new point's kernel column against every active point (old logical order;
        // entry k is the evicted point's and is never used).
        for (vi, xi) in v.iter_mut().zip(xs.iter()) {
            *vi = sf2 * (-0.5 * dist2(xi, &x) * inv_l2).exp();
        }
        // Leading columns (j < k) are not changed by the removal: plain substitution. Each
        // column's step runs over every row below it, row k included (its entry is unused).
        for j in 0..k {
            let c = &l.col_as_slice(o + j)[o + j..o + q];
            let vj = v[j] / c[0];
            v[j] = vj;
            chol_update::sub_scaled(&c[1..], vj, &mut v[j + 1..]);
        }
        // Trailing columns: L33' L33'^T = L33 L33^T + w w^T with w the removed column below
        // row k (faer's rank-one update, column by column), each column then used for the
        // substitution.
        let m = q - k - 1;
        let w = &mut col.col_as_slice_mut(0)[..m];
        w.copy_from_slice(&l.col_as_slice(o + k)[o + k + 1..o + q]);
        let mut alpha = 1.0;
        for j in 0..m {
            let t = k + 1 + j;
            let c = &mut l.col_as_slice_mut(o + t)[o + t..o + q];
            let Some((d, below)) = c.split_first_mut() else {
                return Err(GpError::NotPositiveDefinite);
            };
            let piv =
                chol_update::pivot(d, w[j], &mut alpha).ok_or(GpError::NotPositiveDefinite)?;
            let vt = v[t] / *d;
            v[t] = vt;
            chol_update::update_and_sub(below, &mut w[j + 1..], &mut v[t + 1..], piv, vt);
        }
        let mut ss = 0.0;
        for (i, vi) in v.iter().enumerate() {
            if i != k {
                ss += vi * vi;
            }
        }
        let d = self.sf2 + noise - ss;
        if d <= 1e-12 * self.sf2 || !d.is_finite() {
            return Err(GpError::NotPositiveDefinite);
        }
        // The new row, without the evicted point's entry, is kept in `sol` while the factor
        // closes the gap (which uses `col` as its scratch).
        self.sol.copy_within(k + 1..q, k);
        self.close_gap(k);
        let q = q - 1;
        if self.off + q >= self.l.nrows() {
            self.move_to_origin();
        }
        let o = self.off;
        for i in 0..q {
            self.l[(o + q, o + i)] = self.sol[i];
        }
        self.l[(o + q, o + q)] = d.sqrt();
        self.push_point(x, y, weight, read_var);
        Ok(())
    }

    /// Closes the gap of active point `k` whose trailing block has been updated: moves the
    /// shorter side of the factor by one and drops the point's bookkeeping.
    fn close_gap(&mut self, k: usize) {
        let q = self.len();
        let o = self.off;
        let m = q - k - 1;
        // Entries (i, j), i >= j, i != k, j != k: in physical indices p = o + i, those with
        // i, j < k form the leading block, i > k > j the off-diagonal block, i, j > k the
        // trailing block (just updated). Either the trailing block moves up-left by one and the
        // off-diagonal block up one row (k(q-k-1) + (q-k-1)^2/2 moves), or the leading block
        // moves down-right by one, the off-diagonal block right one column and the offset
        // advances (k(q-k-1) + k^2/2 moves). Entries are only ever written on or below the
        // physical diagonal, so the strict upper triangle stays zero.
        if k < m {
            // Columns from the last leading one down: physical column o + j -> o + j + 1,
            // its rows o + j .. o + k (leading) one lower, rows o + k + 1 .. (off-diagonal)
            // in place. Decreasing j never overwrites an entry still to be read (column o + k
            // is the removed point's, already used).
            for j in (0..k).rev() {
                let (src, dst) = (o + j, o + j + 1);
                let tail = &mut self.col.col_as_slice_mut(0)[..q - j];
                tail.copy_from_slice(&self.l.col_as_slice(src)[src..o + q]);
                let d = self.l.col_as_slice_mut(dst);
                // Leading rows o + j .. o + k - 1 -> o + j + 1 .. o + k.
                d[dst..=o + k].copy_from_slice(&tail[..k - j]);
                // Off-diagonal rows o + k + 1 .. o + q - 1 stay where they are.
                d[o + k + 1..o + q].copy_from_slice(&tail[k + 1 - j..q - j]);
            }
            self.off += 1;
        } else {
            // Left of k, rows k+1.. move up one row in place; from k on, column j+1's rows
            // j+1.. become column j's rows j.. (through the scratch column). Increasing order
            // never overwrites an entry that is still to be read.
            for j in 0..q - 1 {
                let pj = o + j;
                if j < k {
                    self.l.col_as_slice_mut(pj)[..o + q].copy_within(o + k + 1..o + q, o + k);
                } else {
                    let len = q - 1 - j;
                    let tmp = &mut self.col.col_as_slice_mut(0)[..len];
                    tmp.copy_from_slice(&self.l.col_as_slice(pj + 1)[pj + 1..o + q]);
                    self.l.col_as_slice_mut(pj)[pj..o + q - 1].copy_from_slice(tmp);
                }
            }
        }
        self.x.remove(k);
        self.y.remove(k);
        self.count.remove(k);
        self.read_var.remove(k);
        self.touched.remove(k);
        self.alpha_dirty = true;
    }

    /// Moves the logical factor to the buffer's origin (offset 0) so that appends find a
    /// spare row: column by column in increasing order (the destination column j lies left of
    /// its source o + j, and a source column is read before it is written).
    fn move_to_origin(&mut self) {
        let (o, q) = (self.off, self.len());
        if o == 0 {
            return;
        }
        for j in 0..q {
            let tmp = &mut self.col.col_as_slice_mut(0)[..q - j];
            tmp.copy_from_slice(&self.l.col_as_slice(o + j)[o + j..o + q]);
            self.l.col_as_slice_mut(j)[j..q].copy_from_slice(tmp);
        }
        self.off = 0;
    }

    /// Recomputes alpha = K^{-1} y (two triangular solves, O(Q^2)); call once after a batch
    /// of [`OnlineGp::add`] calls. Queries call it too when needed.
    pub fn refresh(&mut self) {
        if !self.alpha_dirty {
            return;
        }
        let q = self.len();
        self.alpha[..q].copy_from_slice(&self.y);
        let lq = self.l.as_ref().submatrix(self.off, self.off, q, q);
        let mut a = MatMut::from_column_major_slice_mut(&mut self.alpha[..q], q, 1);
        solve_lower_triangular_in_place(lq, a.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(lq.transpose(), a, Par::Seq);
        self.alpha_dirty = false;
    }

    /// K^{-1} y for the active set.
    pub fn alpha(&mut self) -> &[f64] {
        self.refresh();
        &self.alpha[..self.len()]
    }

    /// Posterior mean, variance and gradients for up to `max_batch` queries at once: one
    /// blocked triangular solve `L V = K(X, X*)` for all of them.
    pub fn posterior_batch(&mut self, queries: &[GpInput], out: &mut [Posterior]) {
        self.refresh();
        let q = self.len();
        let cap = self.batch.ncols();
        let mut done = 0;
        while done < queries.len() {
            let m = (queries.len() - done).min(cap);
            self.posterior_chunk(&queries[done..done + m], &mut out[done..done + m], q);
            done += m;
        }
    }

    fn posterior_chunk(&mut self, queries: &[GpInput], out: &mut [Posterior], q: usize) {
        let m = queries.len();
        if q == 0 {
            for o in out.iter_mut() {
                *o = Posterior {
                    var: self.sf2,
                    ..Posterior::default()
                };
            }
            return;
        }
        for (c, xs) in queries.iter().enumerate() {
            for (i, xi) in self.x.iter().enumerate() {
                self.batch[(i, c)] = self.sf2 * (-0.5 * dist2(xi, xs) * self.inv_l2).exp();
            }
        }
        // Mean and its gradient use k* directly: dk_i/dX* = k_i (X_i - X*) / l^2.
        for (c, xs) in queries.iter().enumerate() {
            let mut mean = 0.0;
            let mut dmean = [0.0; 4];
            for (i, xi) in self.x.iter().enumerate() {
                let ki = self.batch[(i, c)];
                let w = ki * self.alpha[i];
                mean += w;
                for d in 0..4 {
                    dmean[d] += w * (xi[d] - xs[d]) * self.inv_l2;
                }
            }
            out[c].mean = mean;
            out[c].dmean = dmean;
        }
        // v = L^{-1} k*, var = sf^2 - v.v, beta = L^{-T} v = K^{-1} k*.
        let lq = self.l.as_ref().submatrix(self.off, self.off, q, q);
        let mut v = self.batch.as_mut().submatrix_mut(0, 0, q, m);
        solve_lower_triangular_in_place(lq, v.as_mut(), Par::Seq);
        for c in 0..m {
            let mut ss = 0.0;
            for i in 0..q {
                ss += v[(i, c)] * v[(i, c)];
            }
            out[c].var = (self.sf2 - ss).max(0.0);
        }
        solve_upper_triangular_in_place(lq.transpose(), v.as_mut(), Par::Seq);
        // d var / dX* = -2 beta^T dk*/dX*; k* recomputed (cheap) since V was overwritten.
        for (c, xs) in queries.iter().enumerate() {
            let mut dvar = [0.0; 4];
            for (i, xi) in self.x.iter().enumerate() {
                let ki = self.sf2 * (-0.5 * dist2(xi, xs) * self.inv_l2).exp();
                let w = -2.0 * v[(i, c)] * ki * self.inv_l2;
                for d in 0..4 {
                    dvar[d] += w * (xi[d] - xs[d]);
                }
            }
            out[c].dvar = dvar;
        }
    }

    /// Posterior at one query (a batch of one).
    pub fn posterior(&mut self, x: &GpInput) -> Posterior {
        let mut out = [Posterior::default()];
        self.posterior_batch(std::slice::from_ref(x), &mut out);
        out[0]
    }
}

fn validate(p: &GpParams) -> Result<(), GpError> {
    let pos = |v: f64| v.is_finite() && v > 0.0;
    if !pos(p.sigma_f) {
        return Err(GpError::InvalidParam {
            key: "gp.sigma_f",
            reason: "must be a finite number > 0",
        });
    }
    if !pos(p.length) {
        return Err(GpError::InvalidParam {
            key: "gp.length",
            reason: "must be a finite number > 0",
        });
    }
    if !pos(p.noise_var) {
        return Err(GpError::InvalidParam {
            key: "gp.noise_var",
            reason: "must be a finite number > 0 (an exact GP on near-duplicate samples is singular)",
        });
    }
    if p.budget == 0 || p.budget > 20_000 {
        return Err(GpError::InvalidParam {
            key: "gp.budget",
            reason: "must be in 1..=20000",
        });
    }
    if !(p.merge_radius.is_finite() && p.merge_radius >= 0.0) {
        return Err(GpError::InvalidParam {
            key: "gp.merge_radius",
            reason: "must be a finite number >= 0",
        });
    }
    if p.count_cap == 0 {
        return Err(GpError::InvalidParam {
            key: "gp.count_cap",
            reason: "must be >= 1",
        });
    }
    Ok(())
}

/// The squared Euclidean distance of two GP inputs in R^4 (m^2): the kernel's argument.
#[inline]
pub fn dist2(a: &GpInput, b: &GpInput) -> f64 {
    let d0 = a[0] - b[0];
    let d1 = a[1] - b[1];
    let d2 = a[2] - b[2];
    let d3 = a[3] - b[3];
    d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Exact GP by a fresh dense factorisation (nalgebra) on the same active set.
    fn exact(gp: &OnlineGp, xs: &GpInput) -> (f64, f64) {
        let q = gp.len();
        let mut k = nalgebra::DMatrix::<f64>::zeros(q, q);
        for i in 0..q {
            for j in 0..q {
                k[(i, j)] = gp.kernel(&gp.inputs()[i], &gp.inputs()[j]);
            }
            k[(i, i)] += gp.point_noise(i);
        }
        let chol = nalgebra::Cholesky::new(k).expect("spd");
        let y = nalgebra::DVector::from_column_slice(gp.labels());
        let ks =
            nalgebra::DVector::from_iterator(q, gp.inputs().iter().map(|xi| gp.kernel(xi, xs)));
        let alpha = chol.solve(&y);
        let beta = chol.solve(&ks);
        (ks.dot(&alpha), gp.params().sigma_f.powi(2) - ks.dot(&beta))
    }

    fn rand_input(rng: &mut ChaCha8Rng) -> GpInput {
        [
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
        ]
    }

    /// A weighted sample is the readings it stands for offered one by one at its input
    /// (brute force), and its factor is K + diag(noise) built afresh (a fresh
    /// factorisation), over random weights, appends, merges and evictions.
    #[test]
    fn a_weighted_sample_equals_its_readings_offered_one_by_one() {
        let params = GpParams {
            budget: 30,
            merge_radius: 0.05,
            count_cap: 16,
            ..GpParams::default()
        };
        let mut weighted = OnlineGp::new(params, 8).unwrap();
        let mut single = OnlineGp::new(params, 8).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut seen: Vec<GpInput> = vec![];
        for _ in 0..200 {
            let x = if !seen.is_empty() && rng.random_bool(0.4) {
                let b = seen[seen.len() - 1 - rng.random_range(0..seen.len().min(8))];
                [b[0] + 0.01, b[1], b[2] - 0.01, b[3]]
            } else {
                rand_input(&mut rng)
            };
            seen.push(x);
            let w = rng.random_range(1..=6u32);
            let ys: Vec<f64> = (0..w).map(|_| rng.random_range(-8.0..8.0)).collect();
            let mean = ys.iter().sum::<f64>() / f64::from(w);
            let a = weighted.add_weighted(x, mean, w).unwrap();
            let b: Vec<Admission> = ys.iter().map(|&y| single.add(x, y).unwrap()).collect();
            // The first reading decides append or merge; the rest merge into its point.
            assert_eq!(std::mem::discriminant(&a), std::mem::discriminant(&b[0]));
            assert!(b[1..].iter().all(|v| matches!(v, Admission::Merged(_))));
        }
        assert_eq!(weighted.len(), single.len());
        assert_eq!(weighted.counts(), single.counts());
        for (a, b) in weighted.labels().iter().zip(single.labels()) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        let q = weighted.len();
        let l = weighted.cholesky();
        for i in 0..q {
            for j in 0..=i {
                let s: f64 = (0..q).map(|t| l[(i, t)] * l[(j, t)]).sum();
                let mut k = weighted.kernel(&weighted.inputs()[i], &weighted.inputs()[j]);
                if i == j {
                    k += weighted.point_noise(i);
                }
                assert!((s - k).abs() < 1e-9, "({i},{j}) {s} vs {k}");
            }
        }
        for _ in 0..10 {
            let xs = rand_input(&mut rng);
            let (pa, pb) = (weighted.posterior(&xs), single.posterior(&xs));
            assert!((pa.mean - pb.mean).abs() < 1e-8 && (pa.var - pb.var).abs() < 1e-8);
        }
    }

    /// Asserts L L^T = K + diag(noise) of `gp`'s active points, built afresh, and a zero upper
    /// triangle (`what` names the case in a failure).
    fn assert_fresh_factor(gp: &OnlineGp, what: &str) {
        let q = gp.len();
        let l = gp.cholesky();
        for i in 0..q {
            for j in 0..q {
                let mut s = 0.0;
                for t in 0..q {
                    s += l[(i, t)] * l[(j, t)];
                }
                let mut kij = gp.kernel(&gp.inputs()[i], &gp.inputs()[j]);
                if i == j {
                    kij += gp.point_noise(i);
                }
                assert!((s - kij).abs() < 1e-9, "{what} ({i},{j}) {s} vs {kij}");
                if j > i {
                    assert_eq!(l[(i, j)], 0.0);
                }
            }
        }
    }

    /// Heteroscedastic noise (`add_with_noise`): a point's noise is the weighted mean of its
    /// samples' per-reading noise over min(count, cap), kept by the test's own bookkeeping;
    /// after random appends and merges whose noise goes down and up (rank-one downdates and
    /// updates), L L^T is K + diag(that noise) built afresh and the posterior mean and
    /// variance equal a dense solve with it.
    #[test]
    fn per_reading_noise_merges_down_and_up_and_matches_a_fresh_factorisation() {
        let params = GpParams {
            budget: 64,
            merge_radius: 0.05,
            count_cap: 16,
            ..GpParams::default()
        };
        let mut gp = OnlineGp::new(params, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let sites: Vec<GpInput> = (0..12).map(|_| rand_input(&mut rng)).collect();
        // Per site: total weight, weighted sum of per-reading noise, weighted sum of labels.
        let mut book = vec![(0u32, 0.0f64, 0.0f64); sites.len()];
        let (mut ups, mut downs) = (0, 0);
        for _ in 0..400 {
            let s = rng.random_range(0..sites.len());
            let w = rng.random_range(1..4u32);
            let v = rng.random_range(0.5..20.0);
            let y = rng.random_range(-5.0..5.0);
            let before = gp
                .inputs()
                .iter()
                .position(|x| *x == sites[s])
                .map(|i| gp.point_noise(i));
            gp.add_with_noise(sites[s], y, w, v).unwrap();
            let b = &mut book[s];
            b.0 += w;
            b.1 += f64::from(w) * v;
            b.2 += f64::from(w) * y;
            let i = gp.inputs().iter().position(|x| *x == sites[s]).unwrap();
            if let Some(old) = before {
                if gp.point_noise(i) > old {
                    ups += 1;
                } else {
                    downs += 1;
                }
            }
        }
        assert!(ups > 20 && downs > 20, "{ups} {downs}");
        let q = gp.len();
        assert_eq!(q, sites.len());
        let noise: Vec<f64> = gp
            .inputs()
            .iter()
            .map(|x| {
                let s = sites.iter().position(|z| z == x).unwrap();
                let (c, sv, _) = book[s];
                (sv / f64::from(c)) / f64::from(c.min(16))
            })
            .collect();
        for (i, x) in gp.inputs().iter().enumerate() {
            let s = sites.iter().position(|z| z == x).unwrap();
            let (c, _, sy) = book[s];
            assert!((gp.labels()[i] - sy / f64::from(c)).abs() < 1e-9);
            assert!((gp.point_noise(i) - noise[i]).abs() < 1e-9 * noise[i]);
        }
        // point_noise equals the bookkeeping's noise (above), so this is L L^T against it.
        assert_fresh_factor(&gp, "after 400 heteroscedastic offers");
        let mut k = nalgebra::DMatrix::<f64>::zeros(q, q);
        for i in 0..q {
            for j in 0..q {
                k[(i, j)] = gp.kernel(&gp.inputs()[i], &gp.inputs()[j]);
            }
            k[(i, i)] += noise[i];
        }
        let chol = nalgebra::Cholesky::new(k).expect("spd");
        let yv = nalgebra::DVector::from_column_slice(gp.labels());
        for _ in 0..10 {
            let xs = rand_input(&mut rng);
            let ks = nalgebra::DVector::from_iterator(
                q,
                gp.inputs().iter().map(|xi| gp.kernel(xi, &xs)),
            );
            let mean = ks.dot(&chol.solve(&yv));
            let var = 25.0 - ks.dot(&chol.solve(&ks));
            let p = gp.posterior(&xs);
            assert!((p.mean - mean).abs() < 1e-8 && (p.var - var).abs() < 1e-8);
        }
        // Non-positive or non-finite noise is refused and changes nothing.
        assert_eq!(
            gp.add_with_noise(sites[0], 1.0, 1, 0.0),
            Err(GpError::NonFinite)
        );
        assert_eq!(
            gp.add_with_noise(sites[0], 1.0, 1, f64::NAN),
            Err(GpError::NonFinite)
        );
        assert_eq!(gp.len(), q);
    }

    /// The fused eviction (`replace`) at every position of the active set, through offset
    /// advances and compactions: after each one the factor is a fresh factorisation of the
    /// remaining points plus the new one, and equals (to rounding) the factor of a twin GP
    /// that removes the same point and then appends (the separate update and solve).
    #[test]
    fn a_fused_eviction_anywhere_equals_removing_then_appending_and_a_fresh_factor() {
        let params = GpParams {
            budget: 24,
            merge_radius: 0.0,
            ..GpParams::default()
        };
        let mut gp = OnlineGp::new(params, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for _ in 0..params.budget {
            let x = rand_input(&mut rng);
            gp.add(x, rng.random_range(-3.0..3.0)).unwrap();
        }
        let mut positions = std::collections::BTreeSet::new();
        for round in 0..300 {
            // Touch random points (merges of the same input) so the least recently updated
            // point, the one evicted, lies anywhere.
            for _ in 0..rng.random_range(0..6) {
                let i = rng.random_range(0..gp.len());
                let x = gp.inputs()[i];
                assert_eq!(gp.add(x, 1.0).unwrap(), Admission::Merged(i));
            }
            let k = (0..gp.len()).min_by_key(|&i| gp.touched[i]).unwrap();
            positions.insert(k);
            let mut twin = gp.clone();
            let (x, y) = (rand_input(&mut rng), rng.random_range(-3.0..3.0));
            assert_eq!(gp.add(x, y).unwrap(), Admission::AppendedWithEviction);
            twin.clock += 1;
            twin.remove(k).unwrap();
            twin.append(x, y, 1, params.noise_var).unwrap();
            assert_eq!(gp.inputs(), twin.inputs());
            assert_eq!(gp.labels(), twin.labels());
            let (a, b) = (gp.cholesky(), twin.cholesky());
            for i in 0..gp.len() {
                for j in 0..=i {
                    let (u, v) = (a[(i, j)], b[(i, j)]);
                    assert!(
                        (u - v).abs() <= 1e-10 * (1.0 + v.abs()),
                        "round {round} k {k} ({i},{j}) {u} vs {v}"
                    );
                }
            }
            if round % 25 == 0 {
                assert_fresh_factor(&gp, "after a fused eviction");
            }
        }
        assert_fresh_factor(&gp, "after 300 fused evictions");
        assert!(
            positions.len() > params.budget / 2,
            "evicted at {positions:?}"
        );
        assert!(positions.contains(&0) && positions.iter().any(|&k| k > params.budget / 2));
    }

    /// A copy made into another GP's storage (another history, another offset) behaves as
    /// the original: the same factor, and the same admissions, factor and posterior after
    /// the same offers.
    #[test]
    fn a_copy_into_used_storage_behaves_as_the_original() {
        let params = GpParams {
            budget: 30,
            merge_radius: 0.05,
            ..GpParams::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let mut a = OnlineGp::new(params, 4).unwrap();
        let mut b = OnlineGp::new(params, 4).unwrap();
        for _ in 0..80 {
            a.add(rand_input(&mut rng), rng.random_range(-3.0..3.0))
                .unwrap();
        }
        for _ in 0..57 {
            b.add(rand_input(&mut rng), rng.random_range(-3.0..3.0))
                .unwrap();
        }
        b.copy_from(&a);
        assert_fresh_factor(&b, "after the copy");
        for _ in 0..60 {
            let x = rand_input(&mut rng);
            let y = rng.random_range(-3.0..3.0);
            assert_eq!(a.add(x, y).unwrap(), b.add(x, y).unwrap());
            let (la, lb) = (a.cholesky(), b.cholesky());
            for i in 0..a.len() {
                for j in 0..a.len() {
                    assert_eq!(la[(i, j)].to_bits(), lb[(i, j)].to_bits());
                }
            }
        }
        let xs = rand_input(&mut rng);
        assert_eq!(a.posterior(&xs), b.posterior(&xs));
    }

    #[test]
    fn incremental_equals_fresh_factorisation_after_appends_merges_evictions() {
        let params = GpParams {
            budget: 40,
            merge_radius: 0.15,
            ..GpParams::default()
        };
        let mut gp = OnlineGp::new(params, 8).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut evictions = 0;
        let mut merges = 0;
        let mut seen: Vec<GpInput> = vec![];
        for _ in 0..600 {
            // Half the samples repeat a recent spot with a small jitter (merges).
            let x = if !seen.is_empty() && rng.random_bool(0.5) {
                let b = seen[seen.len() - 1 - rng.random_range(0..seen.len().min(10))];
                [b[0] + 0.02, b[1] - 0.01, b[2], b[3] + 0.03]
            } else {
                rand_input(&mut rng)
            };
            seen.push(x);
            let y = (x[0] - x[2]).sin() * 3.0 + rng.random_range(-1.0..1.0);
            match gp.add(x, y).unwrap() {
                Admission::AppendedWithEviction => evictions += 1,
                Admission::Merged(_) => merges += 1,
                Admission::Appended => {}
            }
        }
        assert!(evictions > 50 && merges > 20, "{evictions} {merges}");
        assert_eq!(gp.len(), 40);
        // L L^T equals K + diag(noise) built afresh.
        assert_fresh_factor(&gp, "after 600 offers");
        for _ in 0..20 {
            let xs = rand_input(&mut rng);
            let p = gp.posterior(&xs);
            let (m, v) = exact(&gp, &xs);
            assert!((p.mean - m).abs() < 1e-8, "{} {}", p.mean, m);
            assert!((p.var - v).abs() < 1e-8, "{} {}", p.var, v);
        }
    }

    #[test]
    fn removing_any_point_leaves_the_factor_of_the_others() {
        // Oracle: L L^T = K + diag(noise) of the remaining points, built afresh, and the
        // upper triangle zero; first, middle and last positions.
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        for k in [0usize, 1, 7, 13, 18, 19] {
            let params = GpParams {
                budget: 30,
                merge_radius: 0.0,
                ..GpParams::default()
            };
            let mut gp = OnlineGp::new(params, 8).unwrap();
            for _ in 0..20 {
                let x = rand_input(&mut rng);
                gp.add(x, x[1] - x[3] + rng.random_range(-1.0..1.0))
                    .unwrap();
            }
            let before: Vec<GpInput> = gp.inputs().to_vec();
            gp.remove(k).unwrap();
            let q = gp.len();
            assert_eq!(q, 19);
            let mut left = before.clone();
            left.remove(k);
            assert_eq!(gp.inputs(), &left[..]);
            assert_fresh_factor(&gp, &format!("removed {k}"));
        }
    }

    #[test]
    fn random_removals_and_appends_through_offsets_and_compactions_keep_the_factor() {
        // Oracle: after every operation L L^T = K + diag(noise) of the active points, built
        // afresh, with a zero upper triangle. Removals at random positions take both move
        // directions (leading block with an offset advance, trailing block in place), and
        // appends at a full buffer move the factor back to the origin.
        let params = GpParams {
            budget: 24,
            merge_radius: 0.0,
            ..GpParams::default()
        };
        let mut gp = OnlineGp::new(params, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let (mut removed_front, mut removed_back, mut moved) = (0, 0, 0);
        for step in 0..400 {
            let q = gp.len();
            if q > 3 && rng.random_bool(0.45) {
                let k = rng.random_range(0..q);
                if k < q - k - 1 {
                    removed_front += 1;
                } else {
                    removed_back += 1;
                }
                gp.remove(k).unwrap();
            } else if q < 24 {
                if gp.off + q >= gp.l.nrows() {
                    moved += 1;
                }
                let x = rand_input(&mut rng);
                gp.add(x, x[0] * x[3] + rng.random_range(-1.0..1.0))
                    .unwrap();
            }
            assert_fresh_factor(&gp, &format!("step {step}"));
        }
        assert!(
            removed_front > 30 && removed_back > 30 && moved > 5,
            "{removed_front} {removed_back} {moved}"
        );
    }

    #[test]
    fn gradients_equal_finite_differences() {
        let mut gp = OnlineGp::new(GpParams::default(), 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..80 {
            let x = rand_input(&mut rng);
            gp.add(x, x[1] * 2.0 - x[3]).unwrap();
        }
        for _ in 0..20 {
            let xs = rand_input(&mut rng);
            let p = gp.posterior(&xs);
            for d in 0..4 {
                let h = 1e-6;
                let mut a = xs;
                let mut b = xs;
                a[d] += h;
                b[d] -= h;
                let (pa, pb) = (gp.posterior(&a), gp.posterior(&b));
                let fm = (pa.mean - pb.mean) / (2.0 * h);
                let fv = (pa.var - pb.var) / (2.0 * h);
                assert!(
                    (fm - p.dmean[d]).abs() < 1e-5 * (1.0 + fm.abs()),
                    "{fm} {}",
                    p.dmean[d]
                );
                assert!(
                    (fv - p.dvar[d]).abs() < 1e-5 * (1.0 + fv.abs()),
                    "{fv} {}",
                    p.dvar[d]
                );
            }
        }
    }

    #[test]
    fn batch_equals_single_queries_and_empty_gp_is_prior() {
        let mut gp = OnlineGp::new(GpParams::default(), 3).unwrap();
        let p0 = gp.posterior(&[0.0; 4]);
        assert_eq!(p0.mean, 0.0);
        assert!((p0.var - 25.0).abs() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..30 {
            let x = rand_input(&mut rng);
            gp.add(x, 1.0).unwrap();
        }
        let qs: Vec<GpInput> = (0..7).map(|_| rand_input(&mut rng)).collect();
        let mut out = vec![Posterior::default(); 7];
        gp.posterior_batch(&qs, &mut out);
        for (q, o) in qs.iter().zip(&out) {
            let s = gp.posterior(q);
            assert!((s.mean - o.mean).abs() < 1e-12 && (s.var - o.var).abs() < 1e-12);
        }
    }

    #[test]
    fn rejects_non_finite_and_bad_params() {
        let mut gp = OnlineGp::new(GpParams::default(), 1).unwrap();
        assert_eq!(
            gp.add([f64::NAN, 0.0, 0.0, 0.0], 1.0),
            Err(GpError::NonFinite)
        );
        assert_eq!(gp.add([0.0; 4], f64::INFINITY), Err(GpError::NonFinite));
        assert!(gp.is_empty());
        let bad = GpParams {
            noise_var: 0.0,
            ..GpParams::default()
        };
        assert!(matches!(
            OnlineGp::new(bad, 1),
            Err(GpError::InvalidParam {
                key: "gp.noise_var",
                ..
            })
        ));
    }

    #[test]
    fn variance_never_increases_with_data() {
        let mut gp = OnlineGp::new(
            GpParams {
                budget: 500,
                ..GpParams::default()
            },
            1,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let probe = [1.0, 1.0, 1.0, 1.0];
        let mut last = gp.posterior(&probe).var;
        for _ in 0..100 {
            let x = rand_input(&mut rng);
            if let Admission::Appended = gp.add(x, 0.0).unwrap() {
                let v = gp.posterior(&probe).var;
                assert!(v <= last + 1e-10);
                last = v;
            }
        }
    }
}
