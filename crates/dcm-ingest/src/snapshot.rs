//! Writing the [`ModelSnapshot`] the controller evaluates in place
//! ([`dcm_core::gp_view::PackedGp`]): the active inputs X, alpha = K^-1 y (eq. h_mu), the lower
//! Cholesky factor L of K + diag(noise) packed row-major (for sigma^2, eq. h_sigma), the kernel
//! parameters, eps and the barrier form h (eq. gaussian, or the lower confidence bound).
//!
//! The snapshot is written into the loaned shared memory by the caller
//! ([`dcm_msgs::ports::Outbox::publish_in_place`]); this module only fills it. Its buffers are
//! allocated once, so publishing allocates nothing.

use dcm_core::gp::OnlineGp;
use dcm_core::link::BarrierForm;
use dcm_msgs::{ModelSnapshot, MsgError};

/// The fixed part of every snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapshotMeta {
    /// Kernel sigma_f (dB).
    pub sigma_f: f64,
    /// Kernel length scale (m).
    pub length: f64,
    /// eps (dB): the GP models R - eps.
    pub eps: f64,
    /// How the controller forms h from the posterior.
    pub barrier: BarrierForm,
}

/// Fills snapshots from a GP with preallocated scratch.
#[derive(Debug, Clone)]
pub struct SnapshotWriter {
    meta: SnapshotMeta,
    alpha: Vec<f64>,
    row: Vec<f64>,
}

impl SnapshotWriter {
    /// Scratch for up to `budget` GP points.
    pub fn new(meta: SnapshotMeta, budget: usize) -> Self {
        Self {
            meta,
            alpha: Vec::with_capacity(budget),
            row: vec![0.0; budget],
        }
    }

    /// The fixed part.
    pub fn meta(&self) -> &SnapshotMeta {
        &self.meta
    }

    /// Writes `gp` into `m`, a freshly initialised snapshot (q = 0). Refreshes alpha if the
    /// GP changed since the last refresh.
    pub fn fill(
        &mut self,
        gp: &mut OnlineGp,
        samples_total: u64,
        m: &mut ModelSnapshot,
    ) -> Result<(), MsgError> {
        m.sigma_f = self.meta.sigma_f;
        m.length = self.meta.length;
        m.eps = self.meta.eps;
        m.set_barrier(self.meta.barrier);
        m.samples_total = samples_total;
        self.alpha.clear();
        self.alpha.extend_from_slice(gp.alpha());
        let q = gp.len();
        if self.row.len() < q {
            // Only when the GP is larger than announced at construction.
            self.row.resize(q, 0.0);
        }
        // Row i of L read with a stride (L is column-major); measured as fast as gathering
        // blocks of rows from contiguous columns: the copy is bound by memory bandwidth.
        for (i, (x, a)) in gp.inputs().iter().zip(&self.alpha).enumerate() {
            let row = &mut self.row[..=i];
            gp.cholesky_row(i, row);
            m.push_point(*x, *a, row)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_core::gp::GpParams;
    use dcm_core::gp_view::PackedGp;
    use dcm_msgs::BarrierKind;

    #[test]
    fn snapshot_holds_the_gp() {
        let mut gp = OnlineGp::new(GpParams::default(), 1).unwrap();
        for k in 0..30 {
            let t = f64::from(k) * 0.1;
            gp.add([t, t.sin(), 1.0 - t, 0.5], t - 1.0).unwrap();
        }
        let meta = SnapshotMeta {
            sigma_f: gp.params().sigma_f,
            length: gp.params().length,
            eps: -25.0,
            barrier: BarrierForm::Lcb {
                beta: 1.5,
                margin: 2.0,
            },
        };
        let mut w = SnapshotWriter::new(meta, gp.params().budget);
        let mut m = ModelSnapshot::boxed();
        w.fill(&mut gp, 77, &mut m).unwrap();
        assert_eq!(m.q(), Ok(30));
        assert_eq!(m.barrier_kind(), Ok(BarrierKind::Lcb));
        assert_eq!(
            (m.barrier_beta, m.barrier_margin, m.samples_total),
            (1.5, 2.0, 77)
        );
        assert_eq!(m.inputs().unwrap(), gp.inputs());
        assert_eq!(m.alphas().unwrap(), gp.alpha());
        // Oracle: the GP's own packed export.
        let mut packed = vec![];
        gp.export_packed(&mut packed);
        assert_eq!(m.chol_packed().unwrap(), &packed[..]);
        let view = PackedGp {
            x: m.inputs().unwrap(),
            alpha: m.alphas().unwrap(),
            chol: m.chol_packed().unwrap(),
            sigma_f: m.sigma_f,
            length: m.length,
        };
        assert_eq!(view.validate(), Ok(()));
    }
}
