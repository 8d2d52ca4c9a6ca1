//! A published GP borrowed in place: the model snapshot that the ingest process writes to
//! shared memory (inputs X, alpha = K^{-1} y, and the lower Cholesky factor L packed
//! row-major: row i holds L[i][0..=i] at offset i (i + 1) / 2), its checks, and its
//! posterior evaluated without copying (the controller copies the snapshot into
//! [`crate::gp_dense`] for its blocked evaluation). The posterior (eq. h_mu, h_sigma) and its gradient (eq. gp_derivate)
//! are the same as [`crate::gp::OnlineGp::posterior_batch`]; the triangular solves run on
//! the packed rows (forward substitution row by row, backward substitution as row axpys), so
//! every access is contiguous.

use crate::gp::{GpInput, OnlineGp, Posterior, dist2};

/// A borrowed GP: everything needed to evaluate the posterior.
#[derive(Debug, Clone, Copy)]
pub struct PackedGp<'a> {
    /// Active inputs (Q).
    pub x: &'a [GpInput],
    /// alpha = K^{-1} y (Q).
    pub alpha: &'a [f64],
    /// L packed row-major lower-triangular (Q (Q + 1) / 2).
    pub chol: &'a [f64],
    /// Kernel sigma_f (dB).
    pub sigma_f: f64,
    /// Kernel length scale (m).
    pub length: f64,
}

/// Errors of a borrowed GP.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ViewError {
    /// Array lengths disagree with Q.
    #[error("snapshot arrays disagree: {q} inputs, {alpha} alphas, {chol} Cholesky entries")]
    Shape {
        /// Inputs.
        q: usize,
        /// alphas.
        alpha: usize,
        /// Packed entries.
        chol: usize,
    },
    /// A non-finite or non-positive value where one is required.
    #[error("snapshot has an invalid value: {0}")]
    Value(&'static str),
}

impl<'a> PackedGp<'a> {
    /// Checks shapes and values (diagonal of L positive, everything finite); call once per
    /// new snapshot.
    pub fn validate(&self) -> Result<(), ViewError> {
        let q = self.x.len();
        if self.alpha.len() != q || self.chol.len() != q * (q + 1) / 2 {
            return Err(ViewError::Shape {
                q,
                alpha: self.alpha.len(),
                chol: self.chol.len(),
            });
        }
        if !(self.sigma_f.is_finite()
            && self.sigma_f > 0.0
            && self.length.is_finite()
            && self.length > 0.0)
        {
            return Err(ViewError::Value("kernel parameters"));
        }
        if self
            .x
            .iter()
            .flatten()
            .chain(self.alpha)
            .chain(self.chol)
            .any(|v| !v.is_finite())
        {
            return Err(ViewError::Value("non-finite entry"));
        }
        for i in 0..q {
            if self.chol[i * (i + 1) / 2 + i] <= 0.0 {
                return Err(ViewError::Value("Cholesky diagonal <= 0"));
            }
        }
        Ok(())
    }

    /// Scratch length [`PackedGp::posterior_batch`] needs for `m` queries.
    pub fn scratch_len(&self, m: usize) -> usize {
        self.x.len() * m
    }

    /// Posterior for `queries` (out has the same length); `scratch` must hold at least
    /// `scratch_len(queries.len())` values. Assumes [`PackedGp::validate`] passed.
    pub fn posterior_batch(&self, queries: &[GpInput], scratch: &mut [f64], out: &mut [Posterior]) {
        let q = self.x.len();
        let m = queries.len();
        let sf2 = self.sigma_f * self.sigma_f;
        let inv_l2 = 1.0 / (self.length * self.length);
        if q == 0 || scratch.len() < q * m {
            for o in out.iter_mut() {
                *o = Posterior {
                    var: sf2,
                    ..Posterior::default()
                };
            }
            return;
        }
        let v = &mut scratch[..q * m];
        // k* (row-major q x m), mean and its gradient.
        for (c, (xs, o)) in queries.iter().zip(out.iter_mut()).enumerate() {
            let mut mean = 0.0;
            let mut dmean = [0.0; 4];
            for (i, xi) in self.x.iter().enumerate() {
                let ki = sf2 * (-0.5 * dist2(xi, xs) * inv_l2).exp();
                v[i * m + c] = ki;
                let w = ki * self.alpha[i];
                mean += w;
                for d in 0..4 {
                    dmean[d] += w * (xi[d] - xs[d]) * inv_l2;
                }
            }
            o.mean = mean;
            o.dmean = dmean;
        }
        // Forward substitution L V = K*.
        for i in 0..q {
            let row = &self.chol[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
            let (done, rest) = v.split_at_mut(i * m);
            let vi = &mut rest[..m];
            for (j, lij) in row[..i].iter().enumerate() {
                let vj = &done[j * m..j * m + m];
                for c in 0..m {
                    vi[c] -= lij * vj[c];
                }
            }
            let inv = 1.0 / row[i];
            for x in vi.iter_mut() {
                *x *= inv;
            }
        }
        for (c, o) in out.iter_mut().enumerate().take(m) {
            let mut ss = 0.0;
            for i in 0..q {
                ss += v[i * m + c] * v[i * m + c];
            }
            o.var = (sf2 - ss).max(0.0);
        }
        // Backward substitution L^T B = V, as row axpys.
        for i in (0..q).rev() {
            let row = &self.chol[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
            let (head, rest) = v.split_at_mut(i * m);
            let bi = &mut rest[..m];
            let inv = 1.0 / row[i];
            for x in bi.iter_mut() {
                *x *= inv;
            }
            for (j, lij) in row[..i].iter().enumerate() {
                let vj = &mut head[j * m..j * m + m];
                for c in 0..m {
                    vj[c] -= lij * bi[c];
                }
            }
        }
        for (c, (xs, o)) in queries.iter().zip(out.iter_mut()).enumerate() {
            let mut dvar = [0.0; 4];
            for (i, xi) in self.x.iter().enumerate() {
                let ki = sf2 * (-0.5 * dist2(xi, xs) * inv_l2).exp();
                let w = -2.0 * v[i * m + c] * ki * inv_l2;
                for d in 0..4 {
                    dvar[d] += w * (xi[d] - xs[d]);
                }
            }
            o.dvar = dvar;
        }
    }
}

/// An owned packed GP: the arrays of a published snapshot, filled from an [`OnlineGp`]
/// (what the ingest process publishes; the simulator publishes its learner's GP through
/// this at the ingest's rate, so the policy evaluates the same kind of snapshot as in the
/// controller).
#[derive(Debug, Clone, Default)]
pub struct PackedGpBuf {
    /// Active inputs.
    pub x: Vec<GpInput>,
    /// alpha = K^{-1} y.
    pub alpha: Vec<f64>,
    /// L packed row-major.
    pub chol: Vec<f64>,
    /// Kernel sigma_f (dB).
    pub sigma_f: f64,
    /// Kernel length scale (m).
    pub length: f64,
}

impl PackedGpBuf {
    /// Copies `gp` (refreshing its alpha if it changed).
    pub fn fill(&mut self, gp: &mut OnlineGp) {
        self.x.clear();
        self.x.extend_from_slice(gp.inputs());
        self.alpha.clear();
        self.alpha.extend_from_slice(gp.alpha());
        gp.export_packed(&mut self.chol);
        self.sigma_f = gp.params().sigma_f;
        self.length = gp.params().length;
    }

    /// Borrows it as a [`PackedGp`].
    pub fn view(&self) -> PackedGp<'_> {
        PackedGp {
            x: &self.x,
            alpha: &self.alpha,
            chol: &self.chol,
            sigma_f: self.sigma_f,
            length: self.length,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::{GpParams, OnlineGp};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn packed_view_equals_the_online_gp() {
        let mut gp = OnlineGp::new(GpParams::default(), 16).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..120 {
            let x = [
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
            ];
            gp.add(x, x[0] - x[3] + rng.random_range(-1.0..1.0))
                .unwrap();
        }
        let q = gp.len();
        let mut chol = vec![];
        gp.export_packed(&mut chol);
        assert_eq!(chol.len(), q * (q + 1) / 2);
        let alpha = gp.alpha().to_vec();
        let view = PackedGp {
            x: gp.inputs(),
            alpha: &alpha,
            chol: &chol,
            sigma_f: gp.params().sigma_f,
            length: gp.params().length,
        };
        view.validate().unwrap();
        let qs: Vec<GpInput> = (0..9)
            .map(|_| {
                [
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                ]
            })
            .collect();
        let mut scratch = vec![0.0; view.scratch_len(qs.len())];
        let mut out = vec![Posterior::default(); qs.len()];
        view.posterior_batch(&qs, &mut scratch, &mut out);
        let mut gp2 = gp.clone();
        for (xq, o) in qs.iter().zip(&out) {
            let p = gp2.posterior(xq);
            assert!((p.mean - o.mean).abs() < 1e-9 && (p.var - o.var).abs() < 1e-9);
            for d in 0..4 {
                assert!((p.dmean[d] - o.dmean[d]).abs() < 1e-9);
                assert!((p.dvar[d] - o.dvar[d]).abs() < 1e-9);
            }
        }
        let bad = PackedGp {
            chol: &chol[1..],
            ..view
        };
        assert!(bad.validate().is_err());
    }
}
