//! Link models: the barrier function h_ij(x_i, x_j) of one directed link i -> j (robot i
//! transmits, robot j receives) and its gradient, for DCM (the GP of Sec. III-B) and for the
//! MCCST baseline (a disc of radius R_c). Both sit behind [`LinkModel`] so one flag switches.

use crate::Vec2;
use crate::gp::{GpInput, OnlineGp, Posterior};
use crate::prior::PriorMean;

pub use dcm_params::BarrierForm;

/// h of one directed link and its gradient split into the transmitter's and the receiver's
/// 2-vectors (eq. gp_derivate: X = (x_i, x_j)).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkEval {
    /// h_ij; h >= 0 means "j hears i strongly" (eq. H_conn_per).
    pub h: f64,
    /// dh/dx_i (transmitter).
    pub grad_tx: Vec2,
    /// dh/dx_j (receiver).
    pub grad_rx: Vec2,
    /// The model's predicted label mean R_ij - eps (dB) behind `h` (0 for models without
    /// one: the disc, the oracle).
    pub mean: f64,
}

/// One directed link query: transmitter and receiver positions, and which link of the team
/// it is (a model may keep per-link state to speed up the next query of the same link; the
/// answer never depends on it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkQuery {
    /// Transmitter position x_i.
    pub tx: Vec2,
    /// Receiver position x_j.
    pub rx: Vec2,
    /// The link's key, `i * n + j` for the team's robots i -> j ([`LinkQuery::NO_LINK`]:
    /// none, e.g. a map's grid point).
    pub link: u32,
}

impl LinkQuery {
    /// No link key.
    pub const NO_LINK: u32 = u32::MAX;

    /// A query at `tx`, `rx` with no link key.
    pub fn at(tx: Vec2, rx: Vec2) -> Self {
        Self {
            tx,
            rx,
            link: Self::NO_LINK,
        }
    }

    /// The query of robot `i`'s transmission to robot `j` of a team of `n`.
    pub fn of_link(tx: Vec2, rx: Vec2, i: usize, j: usize, n: usize) -> Self {
        Self {
            tx,
            rx,
            link: u32::try_from(i * n + j).unwrap_or(Self::NO_LINK),
        }
    }
}

/// A model of the connectivity barrier h_ij.
pub trait LinkModel {
    /// Evaluates h and its gradient for every query (`out.len() == queries.len()`). This is
    /// the model's exact h: every connectivity row of the QP is built from it.
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]);

    /// h and its gradient used only to rank candidate edges (their weights, eq.
    /// weight_gaussian, and certified class) before the tree is chosen; the planner
    /// re-evaluates the chosen tree with [`LinkModel::eval`]. Defaults to the exact `eval`.
    fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        self.eval(queries, out);
    }

    /// True when [`LinkModel::eval_ranking`] equals [`LinkModel::eval`] (the planner then
    /// skips the re-evaluation).
    fn ranking_is_exact(&self) -> bool {
        true
    }
}

/// DCM's link model: the online GP of `gp.rs` with a barrier form.
pub struct GpLinkModel {
    /// The GP (labels are R - eps in dB).
    pub gp: OnlineGp,
    /// How h is formed from the posterior.
    pub form: BarrierForm,
    /// Prior mean of the label (added to the GP's residual mean) and eps.
    pub prior: (PriorMean, f64),
    inputs: Vec<GpInput>,
    post: Vec<Posterior>,
}

impl GpLinkModel {
    /// Wraps a GP; `max_queries` bounds one `eval` call (scratch is allocated here).
    pub fn new(gp: OnlineGp, form: BarrierForm, max_queries: usize) -> Self {
        Self {
            gp,
            form,
            prior: (PriorMean::None, 0.0),
            inputs: Vec::with_capacity(max_queries),
            post: vec![Posterior::default(); max_queries],
        }
    }

    /// Uses a prior mean (with the eps it is relative to).
    pub fn with_prior(mut self, prior: PriorMean, eps: f64) -> Self {
        self.prior = (prior, eps);
        self
    }
}

/// h and dh/dX of a posterior under a barrier form: the paper's h = mu - sigma^2, or the
/// lower confidence bound h = mu - beta sigma - margin (sigma floored at 1e-6 dB).
pub fn form_barrier(form: &BarrierForm, p: &Posterior) -> (f64, [f64; 4]) {
    match *form {
        BarrierForm::Paper => {
            let mut g = [0.0; 4];
            for (d, gd) in g.iter_mut().enumerate() {
                *gd = p.dmean[d] - p.dvar[d];
            }
            (p.mean - p.var, g)
        }
        BarrierForm::Lcb { beta, margin } => {
            let sigma = p.var.max(1e-12).sqrt();
            let mut g = [0.0; 4];
            for (d, gd) in g.iter_mut().enumerate() {
                *gd = p.dmean[d] - beta * p.dvar[d] / (2.0 * sigma);
            }
            (p.mean - beta * sigma - margin, g)
        }
    }
}

/// h and its gradients from a residual posterior and the prior mean of the link.
pub fn barrier_eval(
    form: &BarrierForm,
    prior: &(PriorMean, f64),
    q: &LinkQuery,
    p: &Posterior,
) -> LinkEval {
    let (h, g) = form_barrier(form, p);
    let (m, gt, gr) = prior.0.label_mean(q.tx, q.rx, prior.1);
    LinkEval {
        h: h + m,
        mean: p.mean + m,
        grad_tx: Vec2::new(g[0], g[1]) + gt,
        grad_rx: Vec2::new(g[2], g[3]) + gr,
    }
}

/// The GP input of a directed link.
pub fn link_input(tx: Vec2, rx: Vec2) -> GpInput {
    [tx.x, tx.y, rx.x, rx.y]
}

impl LinkModel for GpLinkModel {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        let cap = self.post.len().max(1);
        for (qc, oc) in queries.chunks(cap).zip(out.chunks_mut(cap)) {
            self.inputs.clear();
            self.inputs
                .extend(qc.iter().map(|q| link_input(q.tx, q.rx)));
            let post = &mut self.post[..qc.len()];
            self.gp.posterior_batch(&self.inputs, post);
            for ((o, p), q) in oc.iter_mut().zip(post.iter()).zip(qc) {
                *o = barrier_eval(&self.form, &self.prior, q, p);
            }
        }
    }
}

/// MCCST's disc model (Luo, Yi, Sycara, ICRA 2020): h_ij = R_c^2 - ||x_i - x_j||^2,
/// symmetric in i and j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscLinkModel {
    /// Communication range R_c (m).
    pub range: f64,
}

impl LinkModel for DiscLinkModel {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let d = q.tx - q.rx;
            *o = LinkEval {
                h: self.range * self.range - d.norm_squared(),
                grad_tx: -2.0 * d,
                grad_rx: 2.0 * d,
                mean: 0.0,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::GpParams;

    fn fd_check(model: &mut dyn LinkModel, tx: Vec2, rx: Vec2) {
        let mut o = [LinkEval::default()];
        model.eval(&[LinkQuery::at(tx, rx)], &mut o);
        let e = 1e-6;
        for d in 0..4 {
            let mut a = [tx, rx];
            let mut b = [tx, rx];
            a[d / 2][d % 2] += e;
            b[d / 2][d % 2] -= e;
            let mut oa = [LinkEval::default()];
            let mut ob = [LinkEval::default()];
            model.eval(&[LinkQuery::at(a[0], a[1])], &mut oa);
            model.eval(&[LinkQuery::at(b[0], b[1])], &mut ob);
            let fd = (oa[0].h - ob[0].h) / (2.0 * e);
            let an = if d < 2 {
                o[0].grad_tx[d]
            } else {
                o[0].grad_rx[d - 2]
            };
            assert!(
                (fd - an).abs() < 1e-5 * (1.0 + fd.abs()),
                "d{d}: fd {fd} an {an}"
            );
        }
    }

    #[test]
    fn barrier_gradients_equal_finite_differences() {
        for form in [
            BarrierForm::Paper,
            BarrierForm::Lcb {
                beta: 2.0,
                margin: 1.0,
            },
        ] {
            let mut gp = OnlineGp::new(GpParams::default(), 8).unwrap();
            for i in 0..40 {
                let t = f64::from(i) * 0.1;
                gp.add([t.sin(), t.cos(), 0.5 * t, 1.0 - 0.2 * t], 3.0 - t)
                    .unwrap();
            }
            let mut m = GpLinkModel::new(gp, form, 8);
            fd_check(&mut m, Vec2::new(0.3, 0.7), Vec2::new(1.1, 0.4));
            fd_check(&mut m, Vec2::new(-0.2, 0.1), Vec2::new(0.9, 0.9));
        }
        fd_check(
            &mut DiscLinkModel { range: 1.2 },
            Vec2::new(0.3, 0.7),
            Vec2::new(1.1, 0.4),
        );
    }

    #[test]
    fn far_from_data_h_is_negative() {
        let gp = OnlineGp::new(GpParams::default(), 1).unwrap();
        let mut m = GpLinkModel::new(gp, BarrierForm::Paper, 1);
        let mut o = [LinkEval::default()];
        m.eval(&[LinkQuery::at(Vec2::zeros(), Vec2::new(1.0, 0.0))], &mut o);
        assert!((o[0].h + 25.0).abs() < 1e-12);
    }
}
