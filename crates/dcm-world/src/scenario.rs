//! Scenarios: a team's start positions and task places (biased rendezvous, as in the paper),
//! the method and every parameter, read from TOML files in `config/` and validated against the
//! world (a start inside an obstacle, starts that collide, a start that is not strongly
//! connected, a task place outside the free space, an unknown key: each is a clear error).

use crate::map::OccupancyMap;
use crate::truth::{RssiField, TruthKind};
use dcm_core::Vec2;
use dcm_core::data::DataRule;
use dcm_core::gp::GpParams;
use dcm_core::gp_dense::LocalParams;
use dcm_core::graph::{UnionFind, is_connected};
use dcm_core::link::BarrierForm;
use dcm_core::policy::MethodSpec;
pub use dcm_core::policy::{MccstParams, Method, Planner, TaskParams};
use dcm_core::step::ControlParams;
use rand::Rng;
use serde::Deserialize;
use std::path::Path;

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
    /// (`dcm_core::gp_dense`). The offline simulator evaluates its online GP exactly.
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

/// Errors of a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax, a wrong type or an unknown key (the message names it).
    #[error("{file}: {message}")]
    Toml {
        /// The file.
        file: String,
        /// toml's message, with the key and the line.
        message: String,
    },
    /// A value out of range.
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The offending key.
        key: String,
        /// Why.
        reason: String,
    },
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

impl Scenario {
    /// Parses a scenario from TOML text (`file` names it in errors).
    pub fn parse(file: &str, text: &str) -> Result<Scenario, ScenarioError> {
        toml::from_str(text).map_err(|e| ScenarioError::Toml {
            file: file.to_string(),
            message: e.to_string(),
        })
    }

    /// Reads and parses a scenario file (not yet validated against a world).
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: file.clone(),
            source,
        })?;
        Scenario::parse(&file, &text)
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

    /// What the policy runs ([`dcm_core::policy::Policy`]): the scenario's method with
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

    /// Checks the parameters, and the starts and task places against the map and the truth.
    pub fn validate(&self, map: &OccupancyMap, truth: &dyn RssiField) -> Result<(), ScenarioError> {
        let c = &self.control;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.robots.is_empty() || self.robots.len() > MAX_ROBOTS {
            return Err(invalid("robots", format!("need 1..={MAX_ROBOTS} robots")));
        }
        if !pos(self.dt) {
            return Err(invalid("dt", "must be > 0"));
        }
        for (k, v) in [
            ("control.gamma", c.gamma),
            ("control.alpha", c.alpha),
            ("control.r_s", c.r_s),
            ("control.r_obs", c.r_obs),
            ("task.gain", self.task.gain),
            ("mccst.range", self.mccst.range),
            ("obstacles.spacing", self.obstacles.spacing),
        ] {
            if !pos(v) {
                return Err(invalid(k, "must be a finite number > 0"));
            }
        }
        if !(self.data.eps.is_finite()
            && self.data.psi.is_finite()
            && self.data.psi <= self.data.eps)
        {
            return Err(invalid(
                "data.psi",
                "eps and psi must be finite with psi <= eps",
            ));
        }
        dcm_core::gp::OnlineGp::new(self.gp, 1).map_err(|e| invalid("gp", e.to_string()))?;
        if let BarrierForm::Lcb { beta, margin } = self.barrier
            && !(beta.is_finite() && beta >= 0.0 && margin.is_finite())
        {
            return Err(invalid("barrier", "beta must be >= 0 and margin finite"));
        }
        self.evaluation
            .validate()
            .map_err(|r| invalid("evaluation", r))?;
        let starts = self.starts();
        let goals = self.goals();
        let need = self.obstacle_radius();
        for (i, (s, g)) in starts.iter().zip(&goals).enumerate() {
            if !s.iter().chain(g.iter()).all(|v| v.is_finite()) {
                return Err(invalid(format!("robots[{i}]"), "non-finite position"));
            }
            if !map.is_free(*s) || map.clearance(*s) < need {
                return Err(invalid(
                    format!("robots[{i}].start"),
                    format!(
                        "({:.2}, {:.2}) is inside an obstacle or closer than R_obs + spacing = {need:.2} m to one (clearance {:.2} m)",
                        s.x,
                        s.y,
                        map.clearance(*s)
                    ),
                ));
            }
            if !map.is_free(*g) {
                return Err(invalid(
                    format!("robots[{i}].goal"),
                    format!("({:.2}, {:.2}) is not in the free space", g.x, g.y),
                ));
            }
            for (j, t) in starts.iter().enumerate().take(i) {
                if (s - t).norm() < c.r_s {
                    return Err(invalid(
                        format!("robots[{i}].start"),
                        format!("closer than R_s = {} m to robots[{j}].start", c.r_s),
                    ));
                }
            }
        }
        if !strongly_connected(&starts, truth, self.data.eps) {
            return Err(invalid(
                "robots",
                format!(
                    "the starts are not strongly connected under the {:?} truth (an edge needs R >= eps = {} dB both ways)",
                    self.truth, self.data.eps
                ),
            ));
        }
        Ok(())
    }
}

/// Adjacency of the TRUE strong-connectivity graph: i ~ j iff R(i->j) >= eps and
/// R(j->i) >= eps (the paper's metric graph).
pub fn strong_adjacency(x: &[Vec2], truth: &dyn RssiField, eps: f64, adj: &mut Vec<bool>) {
    let n = x.len();
    adj.clear();
    adj.resize(n * n, false);
    for i in 0..n {
        for j in i + 1..n {
            let e = truth.rssi(x[i], x[j]) >= eps && truth.rssi(x[j], x[i]) >= eps;
            adj[i * n + j] = e;
            adj[j * n + i] = e;
        }
    }
}

/// True when the team is strongly connected under `truth`.
pub fn strongly_connected(x: &[Vec2], truth: &dyn RssiField, eps: f64) -> bool {
    let mut adj = vec![];
    strong_adjacency(x, truth, eps, &mut adj);
    is_connected(x.len(), &adj, &mut UnionFind::default())
}

/// A random team for the sweep: `n` starts that are free (clearance >= `clearance`), at least
/// `r_s` apart and strongly connected under `truth` (every robot is placed within 1 m of an
/// earlier one with a strong link to it), and `n` task places drawn uniformly from the free
/// space. Returns `None` after too many attempts.
pub fn random_team(
    n: usize,
    map: &OccupancyMap,
    truth: &dyn RssiField,
    eps: f64,
    r_s: f64,
    clearance: f64,
    rng: &mut impl Rng,
) -> Option<Vec<RobotSpec>> {
    let b = map.bounds();
    let free = |p: Vec2| map.is_free(p) && map.clearance(p) >= clearance;
    let draw = |rng: &mut dyn rand::RngCore| {
        Vec2::new(
            rng.random_range(b.min.x..b.max.x),
            rng.random_range(b.min.y..b.max.y),
        )
    };
    'team: for _ in 0..200 {
        let mut starts: Vec<Vec2> = vec![];
        while starts.len() < n {
            let mut placed = false;
            for _ in 0..2000 {
                let p = if starts.is_empty() {
                    draw(rng)
                } else {
                    let a = starts[rng.random_range(0..starts.len())];
                    let th = rng.random_range(0.0..std::f64::consts::TAU);
                    let r = rng.random_range(r_s + 0.05..1.0);
                    a + r * Vec2::new(th.cos(), th.sin())
                };
                if !free(p) || starts.iter().any(|s| (s - p).norm() < r_s + 0.05) {
                    continue;
                }
                if !starts.is_empty()
                    && !starts
                        .iter()
                        .any(|s| truth.rssi(*s, p) >= eps + 1.0 && truth.rssi(p, *s) >= eps + 1.0)
                {
                    continue;
                }
                starts.push(p);
                placed = true;
                break;
            }
            if !placed {
                continue 'team;
            }
        }
        let mut goals = vec![];
        while goals.len() < n {
            let g = draw(rng);
            if free(g) {
                goals.push(g);
            }
        }
        return Some(
            starts
                .iter()
                .zip(&goals)
                .map(|(s, g)| RobotSpec {
                    start: [s.x, s.y],
                    goal: [g.x, g.y],
                })
                .collect(),
        );
    }
    None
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
