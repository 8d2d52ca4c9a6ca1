//! Scenarios against a world. The schema (a team's start positions and task places, the
//! method and every parameter) is `dcm_params::scenario`'s, re-exported here; this module
//! checks a scenario against the world's map and truth (a start inside an obstacle, starts
//! that collide, a start that is not strongly connected, a task place outside the free
//! space: each is a clear error naming the key), measures the true strong-connectivity graph,
//! and draws random teams for the sweep.

use crate::map::OccupancyMap;
use crate::truth::RssiField;
use dcm_core::Vec2;
use dcm_core::graph::{UnionFind, is_connected};
use dcm_params::FileError;
use rand::Rng;

pub use dcm_params::scenario::{
    MAX_ROBOTS, ObstacleParams, RobotSpec, Scenario, ScenarioError, TruthKind,
};
pub use dcm_params::{MccstParams, Method, Planner, TaskParams};

/// The checks of a [`Scenario`] that need a world (the map and a ground truth).
pub trait ScenarioExt {
    /// Checks the parameters, and the starts and task places against the map and the truth.
    /// The errors name the scenario by its `name` and the offending key.
    fn validate(&self, map: &OccupancyMap, truth: &dyn RssiField) -> Result<(), ScenarioError>;
}

/// An out-of-range value of `s`, named by the scenario's `name`.
fn invalid(s: &Scenario, key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    FileError::invalid(&s.name, key, reason)
}

impl ScenarioExt for Scenario {
    fn validate(&self, map: &OccupancyMap, truth: &dyn RssiField) -> Result<(), ScenarioError> {
        let c = &self.control;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.robots.is_empty() || self.robots.len() > MAX_ROBOTS {
            return Err(invalid(
                self,
                "robots",
                format!("need 1..={MAX_ROBOTS} robots"),
            ));
        }
        if !pos(self.dt) {
            return Err(invalid(self, "dt", "must be > 0"));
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
                return Err(invalid(self, k, "must be a finite number > 0"));
            }
        }
        if !(self.data.eps.is_finite()
            && self.data.psi.is_finite()
            && self.data.psi <= self.data.eps)
        {
            return Err(invalid(
                self,
                "data.psi",
                "eps and psi must be finite with psi <= eps",
            ));
        }
        dcm_core::gp::OnlineGp::new(self.gp, 1).map_err(|e| invalid(self, "gp", e.to_string()))?;
        self.barrier
            .validate()
            .map_err(|r| invalid(self, "barrier", r))?;
        self.evaluation
            .validate()
            .map_err(|r| invalid(self, "evaluation", r))?;
        let starts = self.starts();
        let goals = self.goals();
        let need = self.obstacle_radius();
        for (i, (s, g)) in starts.iter().zip(&goals).enumerate() {
            if !s.iter().chain(g.iter()).all(|v| v.is_finite()) {
                return Err(invalid(self, format!("robots[{i}]"), "non-finite position"));
            }
            if !map.is_free(*s) || map.clearance(*s) < need {
                return Err(invalid(
                    self,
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
                    self,
                    format!("robots[{i}].goal"),
                    format!("({:.2}, {:.2}) is not in the free space", g.x, g.y),
                ));
            }
            for (j, t) in starts.iter().enumerate().take(i) {
                if (s - t).norm() < c.r_s {
                    return Err(invalid(
                        self,
                        format!("robots[{i}].start"),
                        format!("closer than R_s = {} m to robots[{j}].start", c.r_s),
                    ));
                }
            }
        }
        if !strongly_connected(&starts, truth, self.data.eps) {
            return Err(invalid(
                self,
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
