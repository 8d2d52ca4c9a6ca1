//! The control step's parameters: the CBF rows, the speed bound, the tree's candidate rule
//! and ranking, the hold, and the QP solver's limits (`dcm_core::step`, `dcm_core::qp`).

use serde::Deserialize;

/// Control parameters of the method (the paper leaves gamma and alpha open).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlParams {
    /// CBF class-K gain gamma (kappa(h) = gamma h).
    pub gamma: f64,
    /// Speed bound alpha (m/s) of every robot.
    pub alpha: f64,
    /// Robot-robot safety distance R_s (m).
    pub r_s: f64,
    /// Robot-obstacle safety distance R_obs (m).
    pub r_obs: f64,
    /// QP solver settings.
    pub qp: QpParams,
    /// Closing distance of the geometric fallback (m; 0 disables it): a tree link that the
    /// model does not certify (h < 0 in a direction) also gets the disc row
    /// d/dt (r^2 - ||x_i - x_j||^2) + gamma (r^2 - ||x_i - x_j||^2) >= 0, so the pair closes
    /// in to r while the model cannot vouch for it. Received signal grows as robots close in
    /// on average everywhere in the survey, while the GP's gradient in a sparsely measured
    /// region can be weak or point the wrong way.
    pub fallback_range: f64,
    /// Pairs closer than this (m) are ranked, and become candidates when the model
    /// certifies them; farther pairs are candidates only when measured or in the previous
    /// tree. Bounds the per-step work at large teams (`inf`: every pair).
    pub candidate_range: f64,
    /// Most tree / exact-verification rounds per step (see `dcm_core::step::StepPlanner::step`).
    pub tree_rounds: usize,
    /// Class-K gain of a connectivity row whose h < 0 (outside the safe set): hdot >=
    /// -restore_gamma h. A gain above `gamma` returns a link the model no longer certifies
    /// faster (any extended class-K function keeps the CBF condition; only its slope
    /// outside the safe set changes). Defaults to `gamma`'s default.
    pub restore_gamma: f64,
    /// While a tree link is not certified (h < 0 in a direction), the QP's nominal controls
    /// are zero instead of the task's: the team only restores the link (and keeps its
    /// safety rows) until the model certifies the whole tree again. The paper's guarantee
    /// (Proposition 1) starts from a certified tree; this keeps the task from pulling the
    /// team apart while there is none.
    pub hold_task_while_uncertified: bool,
    /// With the hold on, the task's controls are scaled by clamp(1 + min h / hold_band, 0, 1)
    /// (dB) instead of zeroed: a tree link just below certification slows the team, one far
    /// below stops the task. 0: zeroed as soon as a tree link is uncertified.
    pub hold_band: f64,
    /// With the hold on, hold only the robots at either end of an uncertified tree link
    /// instead of the whole team. With `commit_tree` as well (`dcm_core::local_hold`), the
    /// ends of an uncertified tree link walk back through the pair's own recorded
    /// configurations until it is certified again, or stand still where it entered the
    /// tree; their controls are fixed in the QP (no neighbour's row drags them), the held
    /// link gets no row, and the others keep their task under the rows. The team's retrace
    /// is not used then.
    pub hold_local: bool,
    /// The tree changes only through certified edges: the candidate graph is the certified
    /// edges and the previous tree's (the measured edges only while the whole team stands,
    /// `dcm_core::step::StepPlanner::set_team_still`). Every tree edge is then either
    /// certified now, or was in the tree since it last was and, with `hold_local`, its ends
    /// have stood still since.
    pub commit_tree: bool,
    /// With the local hold (`hold_local` and `commit_tree`): besides the tree, keep the CBF
    /// rows of one certified non-tree link across every cut of the tree where one exists
    /// (`dcm_core::cut_backup`), so one tree link that is false does not split the team.
    pub cut_backup: bool,
    /// Most directed links ranked per step when the ranking is an approximation
    /// (`dcm_core::link::LinkModel::ranking_is_exact` false), besides the pairs that have no ranking yet
    /// (new candidates: typically a few per step, every pair on the first step). The other
    /// candidates keep their last ranking, carried to the current positions to first order
    /// (h + grad . dx), and are refreshed round-robin, so each is at most
    /// ceil(candidate links / budget) steps old. Only the choice of the tree uses ranked
    /// values; its links are evaluated by `dcm_core::link::LinkModel::eval` every step. 0: every candidate
    /// every step.
    pub ranking_budget: usize,
    /// With the hold on, a team whose tree is not certified goes back the way it came instead
    /// of restoring the link on the model's gradient: it walks its certified trail (the joint
    /// configurations at which every tree link was certified, newest first, see
    /// `dcm_core::trail`) with only the collision and obstacle rows, until the tree is
    /// certified again; with nothing left to walk back it stands still. The truth is a
    /// function of the positions, so revisiting configurations where the true graph was
    /// connected keeps it connected, where the model's gradient is least trustworthy.
    pub retrace: bool,
    /// With `retrace`, a team whose tree has never been certified contracts toward its
    /// centroid at this gain (1/s; every distance shrinks, capped at `alpha`) with the safety
    /// rows only, until its tree is certified; 0 leaves it to `retrace_hold_start`.
    pub start_contract_gain: f64,
    /// With `retrace`, a team whose tree has never been certified (its trail holds only the
    /// start) stands still (true) or restores on the model as without `retrace` (false).
    pub retrace_hold_start: bool,
    /// Distance (m) between recorded configurations of the trail (the largest move of any
    /// robot), and how close the retrace comes to each.
    pub retrace_spacing: f64,
    /// Configurations the trail keeps (a ring; at the spacing, this many centimetres of path).
    pub retrace_capacity: usize,
    /// Largest gain (1/s) of the retrace's approach to the next configuration: 1/dt reaches
    /// it in one step.
    pub retrace_gain: f64,
    /// The live check of the model against the readings (`dcm_core::step`, "residual
    /// guard"): every tree link's reading is compared with the mean the model predicted for
    /// it at the positions it was taken (before the model learns it), and an exponential
    /// average of the over-prediction, mu - (R - eps), over this many readings is subtracted
    /// from the link's h when positive. A model whose mean lags the field where the team
    /// moves (the smooth kernel over a field with finer structure) then loses its
    /// certificate within a few readings. 0: off.
    pub residual_window: f64,
}

impl ControlParams {
    /// The class-K gain of a connectivity row with barrier value `h`.
    pub fn link_gain(&self, h: f64) -> f64 {
        if h < 0.0 {
            self.restore_gamma
        } else {
            self.gamma
        }
    }
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            gamma: 1.0,
            alpha: 0.2,
            r_s: 0.28,
            r_obs: 0.28,
            qp: QpParams::default(),
            fallback_range: 0.4,
            candidate_range: 1.5,
            tree_rounds: 4,
            restore_gamma: 1.0,
            hold_task_while_uncertified: false,
            hold_band: 0.0,
            hold_local: false,
            commit_tree: false,
            cut_backup: false,
            ranking_budget: 128,
            retrace: false,
            start_contract_gain: 0.0,
            retrace_hold_start: true,
            retrace_spacing: 0.01,
            retrace_capacity: 8192,
            retrace_gain: 20.0,
            residual_window: 0.0,
        }
    }
}

/// The backend that solves the per-step QP (`dcm_core::qp`; config key
/// `control.qp.solver`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QpSolver {
    /// Clarabel's interior point method with the exact speed bound ||u_i|| <= alpha (a
    /// second-order cone per robot). The default.
    #[default]
    Clarabel,
    /// quadprog's dense Goldfarb-Idnani dual active set method, linear rows only: the
    /// speed bound becomes the inscribed regular polygon of `polygon_sides` sides
    /// (conservative: its inradius is alpha cos(pi / K)).
    Quadprog,
}

impl QpSolver {
    /// The config name (`"clarabel"`, `"quadprog"`).
    pub fn name(self) -> &'static str {
        match self {
            QpSolver::Clarabel => "clarabel",
            QpSolver::Quadprog => "quadprog",
        }
    }
}

/// Solver settings of the per-step QP.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpParams {
    /// The backend (`"clarabel"`, the default, or `"quadprog"`).
    pub solver: QpSolver,
    /// Sides K of the polygon inscribed in the speed disc that replaces ||u_i|| <= alpha for
    /// a backend with linear rows only (quadprog; clarabel keeps the exact disc). Every
    /// solution lies inside the disc; a speed up to alpha (1 - cos(pi / K)) is given up in
    /// the worst direction (1.9 % of alpha at K = 16, the default; 0.5 % at K = 32). At least 3.
    pub polygon_sides: usize,
    /// Iteration limit of one solve.
    pub max_iter: u32,
    /// Wall-clock limit of one solve (s).
    pub time_limit: f64,
    /// Feasibility and gap tolerance.
    pub tol: f64,
    /// Penalty rho on the recovery slack.
    pub slack_penalty: f64,
    /// A solution may violate a row by at most this much (checked after each solve).
    pub accept_violation: f64,
}

impl Default for QpParams {
    fn default() -> Self {
        Self {
            solver: QpSolver::Clarabel,
            polygon_sides: 16,
            max_iter: 50,
            time_limit: 0.02,
            tol: 1e-7,
            slack_penalty: 1e4,
            accept_violation: 1e-5,
        }
    }
}
