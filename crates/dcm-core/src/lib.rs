//! The DCM method (Yang et al., "Integrating Online Learning and Connectivity Maintenance for
//! Communication-Aware Multi-Robot Coordination", IROS 2024) as a pure library: no threads, no
//! I/O. Equation names in the docs are the paper's LaTeX labels.
//!
//! - [`gp`]: the online GP over R^4 with a bounded active set and incremental Cholesky (faer);
//! - [`gp_view`]: a published, packed snapshot (validation, in-place posterior);
//! - [`gp_dense`]: the controller's layout of a snapshot: blocked exact posterior, local GPs;
//! - [`kmath`]: a vectorisable exp and the AVX2 dispatch of the link evaluations;
//! - [`link`]: the barrier h_ij of one directed link, for DCM (GP) and MCCST (disc);
//! - [`prior`]: the GP's prior mean (zero as in the paper, or a fitted path-loss law);
//! - [`data`]: the data rule (R >= psi, label R - eps);
//! - [`fit`]: hyperparameters by maximum marginal likelihood on survey data;
//! - [`cbf`]: collision, obstacle and connectivity rows;
//! - [`graph`]: minimum spanning tree and algebraic connectivity;
//! - [`qp`]: the per-step QP with clarabel and its recovery mode;
//! - [`step`]: the planner of one control step (weights, tree, rows, QP);
//! - [`policy`]: the method's whole step (warm-up, task, candidate rule, link model,
//!   planner), shared by the controller and the simulator;
//! - [`trail`]: the team's certified trail, walked back when the tree loses its certificate;
//! - [`unicycle`]: single integrator -> Khepera IV wheel speeds.

#![warn(missing_docs)]

pub mod cbf;
mod chol_update;
pub mod cut_backup;
pub mod data;
pub mod fit;
pub mod gp;
pub mod gp_dense;
pub mod gp_view;
pub mod graph;
pub mod kmath;
pub mod link;
pub mod local_hold;
pub mod noise;
pub mod policy;
pub mod prior;
pub mod qp;
pub mod step;
pub mod trail;
pub mod unicycle;

pub use dcm_params::Vec2;
