//! The method's step, in one place: everything between "positions, readings, model, goals,
//! time" and "controls and the tree". The controller's tick ([`dcm-controller`'s `Tick`]) and
//! the offline simulator (`dcm-sim`) both call [`Policy::step`]; they differ only in where the
//! inputs come from (iceoryx2 services and robot poses there, the simulated truth and
//! integration here) and where the output goes (wheel commands, or the integrator).
//!
//! One step (Algorithm 1 of the paper after its data update):
//! 1. the warm-up: for `task.warmup_s` after the first step the task is zero (the robots
//!    measure before they move) and, with `task.warmup_still`, so are the commands;
//! 2. u_ref_i = [`goal_seeking`] (the biased-rendezvous task);
//! 3. the candidate graph G: DCM and the oracle — both directions measured >= eps now;
//!    MCCST — ||x_i - x_j|| <= R_c + tolerance ([`measured_graph`], [`disc_graph`]);
//! 4. the link model: DCM's published snapshot in the controller's evaluation layout
//!    ([`DenseGpLinkModel`]: amortized local-GP ranking and the rows' conservative bound),
//!    the exact online GP ([`GpLinkModel`], the simulator's comparison planner), MCCST's disc,
//!    or a caller's model (the simulator's truth oracle) — an enum, statically dispatched;
//! 5. [`StepPlanner::step`]: weights (eq. weight_gaussian), MST (eq. graph_optimal), CBF rows,
//!    the hold, and the QP (eq. obj_final).
//!
//! Nothing here allocates after [`Policy::new`] (the QP solver aside, see [`crate::qp`]).

use crate::Vec2;
use crate::gp_dense::DenseGpLinkModel;
use crate::gp_view::PackedGp;
use crate::link::{BarrierForm, DiscLinkModel, GpLinkModel, LinkEval, LinkModel, LinkQuery};
use crate::step::{StepPlanner, StepReport, goal_seeking};

pub use dcm_params::{MccstParams, Method, MethodSpec, Planner, TaskParams};

/// Largest number of link queries evaluated in one blocked solve of the evaluation layout;
/// its scratch is `max_gp_points * batch` values (1 MB at the snapshot's cap).
pub const MAX_LINK_CHUNK: usize = 64;

/// The batch size of the evaluation layout for a team of `n`: every directed link of one
/// step, n (n - 1), at most [`MAX_LINK_CHUNK`]. The controller and the simulator size their
/// policy with it.
pub fn link_batch(n: usize) -> usize {
    (n * n.saturating_sub(1)).clamp(1, MAX_LINK_CHUNK)
}

/// A published model snapshot, borrowed: what the ingest process writes and the policy
/// evaluates (copied once per new snapshot into the evaluation layout).
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// The GP arrays.
    pub gp: PackedGp<'a>,
    /// How h is formed from the posterior.
    pub form: BarrierForm,
    /// Identity (sequence number, publish stamp): the same identity is not copied again.
    pub id: (u64, u64),
}

/// Where this step's link model comes from.
pub enum ModelInput<'a, T = NoModel> {
    /// No snapshot yet: DCM uses the prior-only model (mu = prior, sigma^2 = sigma_f^2, so
    /// no link is certified). MCCST needs no model.
    None,
    /// The newest published snapshot (the deployed planner).
    Snapshot(Snapshot<'a>),
    /// The exact online GP (the comparison planner, [`Planner::Exact`]).
    Online(&'a mut GpLinkModel),
    /// A caller's model ([`Method::Oracle`]).
    Truth(&'a mut T),
}

/// The placeholder model type of a [`ModelInput`] without a caller's model; certifies
/// nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoModel;

impl LinkModel for NoModel {
    fn eval(&mut self, _queries: &[LinkQuery], out: &mut [LinkEval]) {
        out.fill(LinkEval {
            h: -1.0,
            ..LinkEval::default()
        });
    }
}

/// The link models of one step, statically dispatched.
enum Links<'m, T> {
    Dense(&'m mut DenseGpLinkModel),
    Online(&'m mut GpLinkModel),
    Disc(&'m mut DiscLinkModel),
    Truth(&'m mut T),
}

impl<T: LinkModel> LinkModel for Links<'_, T> {
    fn eval(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        match self {
            Links::Dense(m) => m.eval(queries, out),
            Links::Online(m) => m.eval(queries, out),
            Links::Disc(m) => m.eval(queries, out),
            Links::Truth(m) => m.eval(queries, out),
        }
    }

    fn eval_ranking(&mut self, queries: &[LinkQuery], out: &mut [LinkEval]) {
        match self {
            Links::Dense(m) => m.eval_ranking(queries, out),
            Links::Online(m) => m.eval_ranking(queries, out),
            Links::Disc(m) => m.eval_ranking(queries, out),
            Links::Truth(m) => m.eval_ranking(queries, out),
        }
    }

    fn ranking_is_exact(&self) -> bool {
        match self {
            Links::Dense(m) => m.ranking_is_exact(),
            Links::Online(m) => m.ranking_is_exact(),
            Links::Disc(m) => m.ranking_is_exact(),
            Links::Truth(m) => m.ranking_is_exact(),
        }
    }
}

/// What one step reads.
#[derive(Debug, Clone, Copy)]
pub struct PolicyInput<'a> {
    /// Time of the step (ns of any monotonic clock; the warm-up starts at the first step).
    pub now_ns: u64,
    /// Control points x_i (m), team order.
    pub x: &'a [Vec2],
    /// `readings[i * n + j]`: the current reading of i -> j (dB; NaN when there is none or
    /// it is too old).
    pub readings: &'a [f64],
    /// Task places, team order.
    pub goals: &'a [Vec2],
}

/// What one step did besides the controls.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PolicyStatus {
    /// The warm-up held the task at zero.
    pub warming_up: bool,
    /// A new snapshot was copied into the evaluation layout this step.
    pub loaded: bool,
    /// A snapshot could not be copied (the previous layout stayed; counted).
    pub load_error: bool,
}

/// The method's step with every buffer it needs (see the module docs).
#[derive(Clone)]
pub struct Policy {
    spec: MethodSpec,
    n: usize,
    gain: f64,
    obstacles: Vec<Vec2>,
    planner: StepPlanner,
    dense: DenseGpLinkModel,
    /// Identity of the snapshot in `dense`; `Some(None)`: the prior-only model.
    loaded: Option<Option<(u64, u64)>>,
    disc: DiscLinkModel,
    measured: Vec<bool>,
    report: StepReport,
    start_ns: Option<u64>,
}

impl Policy {
    /// A policy for `n` robots among the obstacle spheres `obstacles`; allocates every
    /// buffer. `batch` is the number of link queries per blocked solve of the evaluation
    /// layout.
    pub fn new(spec: MethodSpec, n: usize, obstacles: Vec<Vec2>, batch: usize) -> Self {
        let points = match (spec.method, spec.planner) {
            (Method::Dcm, Planner::Deployed) => spec.max_gp_points.max(1),
            _ => 1,
        };
        // A team small enough ranks by the exact posterior (its cost is N (N - 1) O(Q^2)
        // solves per tick; see `LocalParams::exact_ranking_links`).
        let mut evaluation = spec.evaluation;
        if n * n.saturating_sub(1) <= evaluation.exact_ranking_links {
            evaluation.ranking_points = 0;
        }
        let dense = DenseGpLinkModel::new(spec.barrier, points, batch)
            .with_prior(spec.prior, spec.eps)
            .with_evaluation(evaluation)
            .with_links(if points > 1 { n * n } else { 0 });
        let mut planner = StepPlanner::new(n);
        if spec.control.retrace || (spec.control.hold_local && spec.control.commit_tree) {
            planner.reserve_trail(spec.control.retrace_capacity);
        }
        Self {
            gain: spec.task.gain,
            disc: DiscLinkModel {
                range: spec.mccst.range,
            },
            spec,
            n,
            obstacles,
            planner,
            dense,
            loaded: None,
            measured: vec![false; n * n],
            report: StepReport {
                tree: Vec::with_capacity(n),
                tree_h: Vec::with_capacity(n),
                ..StepReport::default()
            },
            start_ns: None,
        }
    }

    /// The specification.
    pub fn spec(&self) -> &MethodSpec {
        &self.spec
    }

    /// Team size.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an empty team.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The task gain k.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Which robots take part this step and how far each absent one may have moved since it
    /// was last seen (see [`StepPlanner::set_active`]: a silent robot becomes a static
    /// obstacle and leaves the tree; the others go on).
    pub fn set_active(&mut self, active: &[bool], reach: &[f64]) {
        self.planner.set_active(active, reach);
    }

    /// The latency (s) the next steps' safety rows account for: the age of the oldest
    /// position plus the delay until the command acts (see [`StepPlanner::set_latency`]).
    /// The controller sets it every tick from the states it used; the simulator, whose
    /// commands act at once on exact positions, leaves it at 0. A value that is not finite
    /// and >= 0 is taken as 0.
    pub fn set_latency(&mut self, seconds: f64) {
        self.planner.set_latency(seconds);
    }

    /// Changes the task gain k (it only shapes u_ref). Refuses a value that is not finite
    /// and > 0.
    pub fn set_gain(&mut self, gain: f64) -> bool {
        if gain.is_finite() && gain > 0.0 {
            self.gain = gain;
            true
        } else {
            false
        }
    }

    /// The planner (its trail, the residual guard's statistics).
    pub fn planner(&self) -> &StepPlanner {
        &self.planner
    }

    /// The last step's report.
    pub fn report(&self) -> &StepReport {
        &self.report
    }

    /// The candidate graph G of the last step (`[i * n + j]`, symmetric).
    pub fn measured(&self) -> &[bool] {
        &self.measured
    }

    /// The CBF rows of the last step's QP.
    pub fn rows(&self) -> &[crate::cbf::CbfRow] {
        self.planner.rows()
    }

    /// Brings the evaluation layout up to date with `snapshot` (a new one: an O(Q^2) copy;
    /// the same one: nothing; `None`: the prior-only model). The daemon calls it in the
    /// slack of the period after publishing, so a new snapshot does not lengthen the tick
    /// that first uses it; [`Policy::step`] calls it too and then finds the copy done.
    pub fn prepare(&mut self, snapshot: Option<Snapshot<'_>>) -> PolicyStatus {
        let mut status = PolicyStatus::default();
        if !matches!(
            (self.spec.method, self.spec.planner),
            (Method::Dcm, Planner::Deployed)
        ) {
            return status;
        }
        let id = snapshot.map(|s| s.id);
        if self.loaded == Some(id) {
            return status;
        }
        let (gp, form) = match snapshot {
            Some(s) => (s.gp, s.form),
            None => (
                PackedGp {
                    x: &[],
                    alpha: &[],
                    chol: &[],
                    sigma_f: self.spec.kernel.0,
                    length: self.spec.kernel.1,
                },
                self.spec.barrier,
            ),
        };
        match self.dense.gp.load(&gp) {
            Ok(()) => {
                // From no snapshot (the prior) to a learned one, or back: the carried
                // rankings belong to another model; rank every candidate afresh once.
                let had_model = matches!(self.loaded, Some(Some(_)));
                if had_model != id.is_some() {
                    self.planner.invalidate_ranking();
                }
                self.dense.form = form;
                status.loaded = true;
            }
            Err(_) => status.load_error = true,
        }
        self.loaded = Some(id);
        status
    }

    /// One step (see the module docs): writes u_ref and u (zero unless the QP's outcome is
    /// usable; see [`Policy::report`]).
    pub fn step<T: LinkModel>(
        &mut self,
        input: &PolicyInput<'_>,
        model: ModelInput<'_, T>,
        u_ref: &mut [Vec2],
        u: &mut [Vec2],
    ) -> PolicyStatus {
        let n = self.n;
        let x = input.x;
        let method = self.spec.method;
        // 1-2. Warm-up and the task.
        let start = *self.start_ns.get_or_insert(input.now_ns);
        let warmup_ns = (self.spec.task.warmup_s * 1e9).round() as u64;
        let warming_up = input.now_ns.saturating_sub(start) < warmup_ns;
        for i in 0..n {
            u_ref[i] = if warming_up {
                Vec2::zeros()
            } else {
                goal_seeking(x[i], input.goals[i], self.gain, self.spec.control.alpha)
            };
        }
        // 3. The candidate graph.
        match method {
            Method::Dcm | Method::Oracle => {
                measured_graph(n, input.readings, self.spec.eps, &mut self.measured)
            }
            Method::Mccst => disc_graph(
                x,
                self.spec.mccst.range + self.spec.mccst.tolerance,
                &mut self.measured,
            ),
        }
        // 4. The link model.
        let mut status = PolicyStatus {
            warming_up,
            ..PolicyStatus::default()
        };
        if method == Method::Dcm {
            match &model {
                ModelInput::None => status = self.prepare(None),
                ModelInput::Snapshot(s) => status = self.prepare(Some(*s)),
                ModelInput::Online(_) | ModelInput::Truth(_) => {}
            }
            status.warming_up = warming_up;
        }
        let mut links = match (method, model) {
            (Method::Mccst, _) => Links::Disc(&mut self.disc),
            (_, ModelInput::Online(m)) => Links::Online(m),
            (_, ModelInput::Truth(m)) => Links::Truth(m),
            (_, ModelInput::None | ModelInput::Snapshot(_)) => Links::Dense(&mut self.dense),
        };
        // 5. The planner.
        if self.spec.control.residual_window > 0.0 {
            // Only the residual guard reads them.
            self.planner.set_readings(input.readings, self.spec.eps);
        }
        self.planner
            .set_team_still(warming_up && self.spec.task.warmup_still);
        self.planner.step(
            &mut links,
            x,
            u_ref,
            &self.measured,
            &self.obstacles,
            &self.spec.control,
            u,
            &mut self.report,
        );
        if warming_up && self.spec.task.warmup_still {
            // Measure before moving: the start is the configuration the operator knows.
            u.fill(Vec2::zeros());
        }
        status
    }
}

/// The measured strong-connectivity graph (the candidate rule of DCM): `out[i * n + j]`
/// (symmetric, false on the diagonal) when both readings of the pair are >= `eps` (a NaN
/// reading, none or too old, is not).
pub fn measured_graph(n: usize, readings: &[f64], eps: f64, out: &mut [bool]) {
    for i in 0..n {
        for j in 0..n {
            let strong = |k: usize| readings.get(k).is_some_and(|&r| r >= eps);
            out[i * n + j] = i != j && strong(i * n + j) && strong(j * n + i);
        }
    }
}

/// MCCST's candidate graph: `out[i * n + j]` when ||x_i - x_j|| <= `range`.
pub fn disc_graph(x: &[Vec2], range: f64, out: &mut [bool]) {
    let n = x.len();
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = i != j && (x[i] - x[j]).norm() <= range;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_graph_needs_both_directions_and_ignores_nan() {
        let n = 3;
        let mut r = vec![f64::NAN; 9];
        r[1] = -20.0; // 0 -> 1
        r[3] = -24.9; // 1 -> 0
        r[2] = -20.0; // 0 -> 2; 2 -> 0 missing
        r[5] = -25.0; // 1 -> 2
        r[7] = -25.1; // 2 -> 1: below eps
        let mut out = vec![true; 9];
        measured_graph(n, &r, -25.0, &mut out);
        let mut want = vec![false; 9];
        want[1] = true;
        want[3] = true;
        assert_eq!(out, want);
    }

    #[test]
    fn disc_graph_is_the_distance_test() {
        let x = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(3.0, 0.0),
        ];
        let mut out = vec![false; 9];
        disc_graph(&x, 1.0, &mut out);
        for i in 0..3 {
            for j in 0..3 {
                let want = i != j && (x[i] - x[j]).norm() <= 1.0;
                assert_eq!(out[i * 3 + j], want);
            }
        }
        assert!(out[1] && out[3] && !out[5]);
    }
}
