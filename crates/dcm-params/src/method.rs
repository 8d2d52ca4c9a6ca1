//! What the policy runs (`dcm_core::policy`): the method, how DCM evaluates its links,
//! MCCST's disc, the task controller, and the [`MethodSpec`] derived from a scenario.

use crate::control::ControlParams;
use crate::model::{BarrierForm, LocalParams, PriorMean};
use serde::Deserialize;

/// The connectivity method: the one method enum of the project (the scenario's `method`
/// key, the controller's setup and the simulator's `--methods`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// DCM (the paper): the learned GP barrier h_ij (eq. gaussian, or the lower confidence
    /// bound of README "What we changed").
    Dcm,
    /// MCCST (Luo, Yi, Sycara, ICRA 2020): the disc h_ij = R_c^2 - ||x_i - x_j||^2 with
    /// `mccst.range`.
    Mccst,
    /// A diagnostic, not deployable: the barrier is a model the caller supplies
    /// (`dcm_core::policy::ModelInput::Truth`, the simulator's smooth truth). The controller refuses it.
    Oracle,
}

impl Method {
    /// A short stable name (`dcm`, `mccst`, `oracle`).
    pub fn name(&self) -> &'static str {
        match self {
            Method::Dcm => "dcm",
            Method::Mccst => "mccst",
            Method::Oracle => "oracle",
        }
    }
}

/// How DCM evaluates its links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Planner {
    /// What the controller runs: the published snapshot in the evaluation layout, the
    /// amortized local-GP ranking and the rows' conservative bound (`dcm_core::gp_dense::DenseGpLinkModel`).
    #[default]
    Deployed,
    /// The exact online GP everywhere (`dcm_core::link::GpLinkModel`; for comparison in the simulator).
    Exact,
}

/// MCCST's settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MccstParams {
    /// Communication range R_c (m).
    pub range: f64,
    /// An edge exists when the distance is at most `range + tolerance`: a literal
    /// `d <= R_c` test drops every tree edge once integration overshoots R_c by 1e-6 m.
    pub tolerance: f64,
}

impl Default for MccstParams {
    fn default() -> Self {
        Self {
            range: 1.2,
            tolerance: 1e-3,
        }
    }
}

/// The nominal task controller.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskParams {
    /// Gain k of u_ref = k (goal - x), saturated at alpha.
    pub gain: f64,
    /// The robots hold still (u_ref = 0) for this long at the start while they measure, so
    /// the model can certify the starting links before anyone moves (s).
    pub warmup_s: f64,
    /// During the warm-up the robots stand still (u = 0): no task and no restoration either.
    /// The operator's start is the one configuration known to be connected; moving to
    /// restore links before the model has data moves on guesses.
    pub warmup_still: bool,
}

impl Default for TaskParams {
    fn default() -> Self {
        Self {
            gain: 1.0,
            warmup_s: 0.0,
            warmup_still: false,
        }
    }
}

/// Everything the policy needs, derived once from a scenario
/// ([`Scenario::method_spec`](crate::Scenario::method_spec)) and checked there.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodSpec {
    /// DCM, MCCST or the oracle.
    pub method: Method,
    /// How DCM evaluates its links.
    pub planner: Planner,
    /// CBF gain, speed bound, safety distances, QP settings; `r_obs` already includes the
    /// obstacle spheres' spacing.
    pub control: ControlParams,
    /// The task controller and the warm-up.
    pub task: TaskParams,
    /// MCCST's disc.
    pub mccst: MccstParams,
    /// Strong-link threshold eps (dB): the candidate rule, and what the GP's labels are
    /// relative to.
    pub eps: f64,
    /// Barrier form of the model before the first snapshot (a snapshot brings its own).
    pub barrier: BarrierForm,
    /// The GP's prior mean (the learner subtracts the same one).
    pub prior: PriorMean,
    /// Kernel sigma_f and length scale of the empty model (before the first snapshot).
    pub kernel: (f64, f64),
    /// The controller's evaluation layout: ranking local GPs and the rows' bound.
    pub evaluation: LocalParams,
    /// Largest snapshot the evaluation layout is sized for (the GP budget).
    pub max_gp_points: usize,
}
