//! The method's configuration, on its own: every serde parameter type of DCM and MCCST and
//! the scenario schema, without the method's numerics (faer, clarabel). The daemons' site file
//! (`dcm-config`) embeds a [`Scenario`], so every daemon reads the same parameters while
//! depending only on what it uses: the bridge, which moves packets, links no solver.
//!
//! - [`control`]: the control step's parameters ([`ControlParams`], [`QpParams`], [`QpSolver`]);
//! - [`model`]: the GP, the data rule, the prior mean, the barrier form and the controller's
//!   local approximations ([`GpParams`], [`DataRule`], [`PriorMean`], [`BarrierForm`],
//!   [`LocalParams`]);
//! - [`method`]: the method and what the policy runs ([`Method`], [`Planner`],
//!   [`MccstParams`], [`TaskParams`], [`MethodSpec`]);
//! - [`scenario`]: the scenario file ([`Scenario`], [`RobotSpec`], [`TruthKind`]);
//! - [`error`]: the parameter files' one error type ([`FileError`]).
//!
//! The behaviour that needs the heavy crates stays with them: `dcm_core` applies these
//! parameters (the data rule's GP update, the barrier of a posterior), `dcm_world` checks a
//! scenario against a map and a truth. The types are re-exported from their former homes
//! (`dcm_core::step::ControlParams`, `dcm_core::policy::Method`, `dcm_world::scenario::
//! Scenario`, ...).

#![warn(missing_docs)]

pub mod control;
pub mod error;
pub mod method;
pub mod model;
pub mod scenario;

pub use control::{ControlParams, QpParams, QpSolver};
pub use error::{FileError, parse_toml, read_file};
pub use method::{MccstParams, Method, MethodSpec, Planner, TaskParams};
pub use model::{
    BarrierForm, DataRule, GpParams, LocalParams, MAX_LOCAL, NoiseEstimate, PriorMean,
};
pub use scenario::{MAX_ROBOTS, ObstacleParams, RobotSpec, Scenario, ScenarioError, TruthKind};

/// A planar position or velocity in metres (per second), world frame.
pub type Vec2 = nalgebra::Vector2<f64>;
