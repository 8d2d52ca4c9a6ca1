//! The scenario schema: a team's start positions and task places (biased rendezvous, as in
//! the paper), the method and every parameter, read from TOML files in `config/`. Parsing
//! rejects unknown keys and wrong types; the checks against a world (a start inside an
//! obstacle, starts that collide or are not strongly connected, a task place outside the
//! free space) are `dcm_world::scenario`'s, which has the map and the truth.

use crate::Vec2;
use crate::control::ControlParams;
use crate::error::{FileError, parse_toml, read_file};
use crate::method::{MccstParams, Method, MethodSpec, Planner, TaskParams};
use crate::model::{BarrierForm, DataRule, GpParams, LocalParams};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which ground truth to simulate with (configuration names `nearest` and `smooth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TruthKind {
    /// `dcm_world::NearestTruth`, the paper's projection onto the nearest dataset points.
    Nearest,
    /// `dcm_world::SmoothTruth` with its default `SmoothConfig`.
    Smooth,
}

/// One robot of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Start position (m).
    pub start: [f64; 2],
    /// Task place (m).
    pub goal: [f64; 2],
}

/// Obstacle discretisation.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleParams {
    /// Spacing of the obstacle spheres thinned from the occupied cells (m). Every occupied
    /// cell centre lies within `spacing` of a sphere centre, so the obstacle rows use radius
    /// R_obs + spacing and the distance to every occupied cell stays >= R_obs.
    pub spacing: f64,
}

impl Default for ObstacleParams {
    fn default() -> Self {
        Self { spacing: 0.1 }
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name used in output files.
    pub name: String,
    /// The method.
    #[serde(default = "default_method")]
    pub method: Method,
    /// Number of control steps.
    #[serde(default = "default_steps")]
    pub steps: usize,
    /// Control period (s).
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Seed of the simulated readings' noise.
    #[serde(default)]
    pub seed: u64,
    /// The ground truth that the simulated robots' readings come from.
    #[serde(default = "default_truth")]
    pub truth: TruthKind,
    /// The robots.
    pub robots: Vec<RobotSpec>,
    /// Task controller.
    #[serde(default)]
    pub task: TaskParams,
    /// CBF gain, speed bound, safety distances, QP settings.
    #[serde(default)]
    pub control: ControlParams,
    /// eps and psi.
    #[serde(default)]
    pub data: DataRule,
    /// GP hyperparameters and active set.
    #[serde(default)]
    pub gp: GpParams,
    /// How h is formed from the GP posterior.
    #[serde(default)]
    pub barrier: BarrierForm,
    /// MCCST settings.
    #[serde(default)]
    pub mccst: MccstParams,
    /// How the controller evaluates the GP snapshot: the local GPs that rank candidate edges
    /// and the conservative bound that builds the connectivity rows
    /// (`dcm_core::gp_dense`).
    #[serde(default)]
    pub evaluation: LocalParams,
    /// Obstacle spheres.
    #[serde(default)]
    pub obstacles: ObstacleParams,
}

fn default_method() -> Method {
    Method::Dcm
}
fn default_steps() -> usize {
    700
}
fn default_dt() -> f64 {
    0.05
}
fn default_truth() -> TruthKind {
    TruthKind::Smooth
}

/// Largest team a scenario may hold.
pub const MAX_ROBOTS: usize = 128;

/// Errors of a scenario file: the parameter files' one error type.
pub type ScenarioError = FileError;

impl Scenario {
    /// Parses a scenario from TOML text (`file` names it in errors).
    pub fn parse(file: &str, text: &str) -> Result<Scenario, ScenarioError> {
        parse_toml(file, text)
    }

    /// Reads and parses a scenario file (not yet validated against a world).
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Scenario::parse(&path.display().to_string(), &read_file(path)?)
    }

    /// Start positions.
    pub fn starts(&self) -> Vec<Vec2> {
        self.robots
            .iter()
            .map(|r| Vec2::new(r.start[0], r.start[1]))
            .collect()
    }

    /// Task places.
    pub fn goals(&self) -> Vec<Vec2> {
        self.robots
            .iter()
            .map(|r| Vec2::new(r.goal[0], r.goal[1]))
            .collect()
    }

    /// What the policy runs (`dcm_core::policy::Policy`): the scenario's method with
    /// `planner`, the obstacle rows' radius R_obs + spacing. The controller and the
    /// simulator both build their policy from this.
    pub fn method_spec(&self, planner: Planner) -> MethodSpec {
        let mut control = self.control;
        control.r_obs = self.obstacle_radius();
        MethodSpec {
            method: self.method,
            planner,
            control,
            task: self.task,
            mccst: self.mccst,
            eps: self.data.eps,
            barrier: self.barrier,
            prior: self.data.prior,
            kernel: (self.gp.sigma_f, self.gp.length),
            evaluation: self.evaluation,
            max_gp_points: self.gp.budget.max(1),
        }
    }

    /// Radius used in the obstacle rows (see [`ObstacleParams::spacing`]).
    pub fn obstacle_radius(&self) -> f64 {
        self.control.r_obs + self.obstacles.spacing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
[[robots]]
start = [-2.6, 1.8]
goal = [-4.0, 3.8]
"#;

    #[test]
    fn parses_defaults_and_rejects_unknown_keys() {
        let s = Scenario::parse("t.toml", MINIMAL).unwrap();
        assert_eq!(s.steps, 700);
        assert_eq!(s.method, Method::Dcm);
        let bad = format!("{MINIMAL}\n[control]\ngama = 1.0\n");
        let e = Scenario::parse("t.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("gama") && e.contains("t.toml"), "{e}");
        let bad = MINIMAL.replace("name = \"t\"", "name = \"t\"\nmethod = \"magic\"");
        let e = Scenario::parse("t.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("magic") || e.contains("method"), "{e}");
    }
}
