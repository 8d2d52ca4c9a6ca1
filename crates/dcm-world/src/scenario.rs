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
    /// Checks the parameters ([`Scenario::validate_params`]), and the starts and task places
    /// against the map ([`ScenarioExt::validate_map`]) and the truth (the starts must be
    /// strongly connected). The errors name the scenario by its `name` and the offending key.
    fn validate(&self, map: &OccupancyMap, truth: &dyn RssiField) -> Result<(), ScenarioError>;

    /// The parameter checks and the map checks, for a site without an RSSI dataset (a real
    /// lab: there is no truth to check connectivity against): every start inside the map, in
    /// free space with clearance R_obs + spacing, every task place in free space.
    fn validate_map(&self, map: &OccupancyMap) -> Result<(), ScenarioError>;
}

/// An out-of-range value of `s`, named by the scenario's `name`.
fn invalid(s: &Scenario, key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    FileError::invalid(&s.name, key, reason)
}

impl ScenarioExt for Scenario {
    fn validate(&self, map: &OccupancyMap, truth: &dyn RssiField) -> Result<(), ScenarioError> {
        self.validate_map(map)?;
        if !strongly_connected(&self.starts(), truth, self.data.eps) {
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

    fn validate_map(&self, map: &OccupancyMap) -> Result<(), ScenarioError> {
        self.validate_params()?;
        if !dcm_core::qp::solver_available(self.control.qp.solver) {
            return Err(invalid(
                self,
                "control.qp.solver",
                format!(
                    "this build has no {:?} backend (quadprog is GPL-2.0 and optional: build with `--features dcm-core/qp-quadprog`)",
                    self.control.qp.solver.name()
                ),
            ));
        }
        let need = self.obstacle_radius();
        let b = map.bounds();
        for (i, (s, g)) in self.starts().iter().zip(&self.goals()).enumerate() {
            for (what, p) in [("start", s), ("goal", g)] {
                if !b.contains(*p) || map.state_at(*p).is_none() {
                    return Err(invalid(
                        self,
                        format!("robots[{i}].{what}"),
                        format!(
                            "({:.2}, {:.2}) is outside the map [{:.2}, {:.2}] x [{:.2}, {:.2}]",
                            p.x, p.y, b.min.x, b.max.x, b.min.y, b.max.y
                        ),
                    ));
                }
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
        }
        Ok(())
    }
}

/// What [`check_world_dir`] could check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorldCheck {
    /// Parameters, map and the strong connectivity of the starts under the scenario's truth.
    Full,
    /// Parameters and map only: the folder has no RSSI dataset (a real lab).
    MapOnly,
}

/// The one world check of a site's scenario: loads the map of `dir` (a folder without one is
/// an error under the key `world`), and, when the folder also holds an RSSI dataset
/// (`router_info.csv`), the scenario's ground truth, then runs [`ScenarioExt::validate`]
/// (or [`ScenarioExt::validate_map`] without a dataset). Every daemon that reads a site
/// calls this at start and on `--check-config` (through `dcm_config::Site::validate_world`).
pub fn check_world_dir(s: &Scenario, dir: &std::path::Path) -> Result<WorldCheck, ScenarioError> {
    let world_err = |e: crate::WorldError| {
        FileError::invalid(dir.display().to_string(), "world", e.to_string())
    };
    let map = OccupancyMap::load_dir(dir).map_err(world_err)?;
    if !dir.join("router_info.csv").is_file() {
        s.validate_map(&map)?;
        return Ok(WorldCheck::MapOnly);
    }
    // The parameters first: a bad scenario is reported without building a truth.
    s.validate_map(&map)?;
    let dataset = crate::RssiDataset::load(dir).map_err(world_err)?;
    let truth = crate::build_truth(s.truth, &dataset, &map).map_err(world_err)?;
    s.validate(&map, truth.as_ref())?;
    Ok(WorldCheck::Full)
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
