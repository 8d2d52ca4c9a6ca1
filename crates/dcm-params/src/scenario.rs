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

/// Bounds of the scenario keys that need no world (see `docs/CONFIG.md` for why each).
pub mod bounds {
    /// Longest control period `dt` (s): one step of a slower loop moves a robot at `alpha`
    /// further than the CBF rows' first-order model covers.
    pub const MAX_DT_S: f64 = 1.0;
    /// Most control steps of a simulated run (the simulator allocates per step).
    pub const MAX_STEPS: usize = 10_000_000;
    /// Largest robot speed bound `control.alpha` (m/s): the Khepera IV's motors top out at
    /// about 1 m/s (`dcm_robot_model::KheperaIv::MAX_WHEEL_UNITS`).
    pub const MAX_ALPHA_M_S: f64 = 1.0;
    /// Largest safety distance `control.r_s`, `control.r_obs` (m): more than the arena.
    pub const MAX_SAFETY_M: f64 = 5.0;
    /// Largest obstacle sphere spacing (m).
    pub const MAX_SPACING_M: f64 = 1.0;
    /// Most sides of the speed bound's inscribed polygon `control.qp.polygon_sides` (K
    /// linear rows per robot for a linear-only QP backend).
    pub const MAX_POLYGON_SIDES: usize = 1024;
    /// Longest warm-up `task.warmup_s` (s).
    pub const MAX_WARMUP_S: f64 = 3600.0;
    /// Range of `data.eps` and `data.psi` (dBm): received WiFi power lies in [-100, 0] dBm;
    /// the margin admits offsets of a calibrated receiver.
    pub const DB_RANGE: (f64, f64) = (-150.0, 50.0);
    /// Largest GP active set `gp.budget` (the online GP's own bound; the site allows less).
    pub const MAX_GP_BUDGET: usize = 20_000;
    /// Largest coordinate of a start or task place (m); the world check then places it on the
    /// map.
    pub const MAX_COORD_M: f64 = 10_000.0;
}

impl Scenario {
    /// Checks every parameter that needs no world: counts, finite and positive values, the
    /// bounds of [`bounds`], eps and psi, the GP, barrier, prior and evaluation settings,
    /// finite starts and task places, and starts at least R_s apart. The world checks (a start
    /// inside an obstacle or outside the map, a disconnected start) are
    /// `dcm_world::scenario::ScenarioExt::validate`'s, which call this first. Errors name the
    /// scenario by its `name` and the offending key.
    pub fn validate_params(&self) -> Result<(), ScenarioError> {
        use bounds::*;
        let bad = |key: &str, reason: String| Err(FileError::invalid(&self.name, key, reason));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.robots.is_empty() || self.robots.len() > MAX_ROBOTS {
            return bad("robots", format!("need 1..={MAX_ROBOTS} robots"));
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return bad("steps", format!("must be in 1..={MAX_STEPS}"));
        }
        if !pos(self.dt) || self.dt > MAX_DT_S {
            return bad(
                "dt",
                format!("must be in (0, {MAX_DT_S}] s, got {}", self.dt),
            );
        }
        let c = &self.control;
        for (key, v, max) in [
            ("control.gamma", c.gamma, f64::MAX),
            ("control.alpha", c.alpha, MAX_ALPHA_M_S),
            ("control.r_s", c.r_s, MAX_SAFETY_M),
            ("control.r_obs", c.r_obs, MAX_SAFETY_M),
            ("control.qp.time_limit", c.qp.time_limit, f64::MAX),
            ("control.qp.tol", c.qp.tol, f64::MAX),
            ("task.gain", self.task.gain, f64::MAX),
            ("mccst.range", self.mccst.range, f64::MAX),
            ("obstacles.spacing", self.obstacles.spacing, MAX_SPACING_M),
            ("gp.sigma_f", self.gp.sigma_f, f64::MAX),
            ("gp.length", self.gp.length, f64::MAX),
            ("gp.noise_var", self.gp.noise_var, f64::MAX),
        ] {
            if !pos(v) {
                return bad(key, format!("must be a finite number > 0, got {v}"));
            }
            if v > max {
                return bad(key, format!("{v} exceeds the bound {max}"));
            }
        }
        if c.qp.max_iter == 0 {
            return bad("control.qp.max_iter", "must be >= 1".into());
        }
        if let crate::model::NoiseEstimate::PerLink {
            lag,
            window,
            min_diffs,
            confidence,
            min_var,
            max_var,
        } = self.gp.noise_estimate
        {
            let key = "gp.noise_estimate";
            if !(1..=8).contains(&lag) {
                return bad(key, format!("lag must be in 1..=8 readings, got {lag}"));
            }
            if !(2..=100_000).contains(&window) || !(2..=window).contains(&min_diffs) {
                return bad(
                    key,
                    format!(
                        "need 2 <= min_diffs <= window <= 100000, got min_diffs {min_diffs}, window {window}"
                    ),
                );
            }
            if !(confidence.is_finite() && (0.0..=5.0).contains(&confidence)) {
                return bad(
                    key,
                    format!("confidence must be in [0, 5], got {confidence}"),
                );
            }
            if !(pos(min_var) && max_var.is_finite() && max_var >= min_var) {
                return bad(
                    key,
                    format!("need finite 0 < min_var <= max_var, got {min_var}, {max_var}"),
                );
            }
        }
        if !(3..=MAX_POLYGON_SIDES).contains(&c.qp.polygon_sides) {
            return bad(
                "control.qp.polygon_sides",
                format!("must be in 3..={MAX_POLYGON_SIDES}"),
            );
        }
        if !(c.residual_window.is_finite() && (0.0..=100_000.0).contains(&c.residual_window)) {
            return bad(
                "control.residual_window",
                "must be in 0..=100000 readings (0: off)".into(),
            );
        }
        let w = self.task.warmup_s;
        if !(w.is_finite() && (0.0..=MAX_WARMUP_S).contains(&w)) {
            return bad(
                "task.warmup_s",
                format!("must be in [0, {MAX_WARMUP_S}] s, got {w}"),
            );
        }
        if !(self.mccst.tolerance.is_finite() && self.mccst.tolerance >= 0.0) {
            return bad("mccst.tolerance", "must be finite and >= 0".into());
        }
        let (lo, hi) = DB_RANGE;
        for (key, v) in [("data.eps", self.data.eps), ("data.psi", self.data.psi)] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return bad(
                    key,
                    format!("must be a finite number of dB in [{lo}, {hi}], got {v}"),
                );
            }
        }
        if self.data.psi > self.data.eps {
            return bad(
                "data.psi",
                format!(
                    "psi = {} dB is above eps = {} dB (readings between them would be learned as strong links that are not)",
                    self.data.psi, self.data.eps
                ),
            );
        }
        self.data
            .prior
            .validate()
            .or_else(|r| bad("data.prior", r.into()))?;
        if self.gp.budget == 0 || self.gp.budget > MAX_GP_BUDGET {
            return bad("gp.budget", format!("must be in 1..={MAX_GP_BUDGET}"));
        }
        if !(self.gp.merge_radius.is_finite() && self.gp.merge_radius >= 0.0) {
            return bad("gp.merge_radius", "must be a finite number >= 0".into());
        }
        if self.gp.count_cap == 0 {
            return bad("gp.count_cap", "must be >= 1".into());
        }
        self.barrier
            .validate()
            .or_else(|r| bad("barrier", r.into()))?;
        self.evaluation
            .validate()
            .or_else(|r| bad("evaluation", r))?;
        let starts = self.starts();
        for (i, r) in self.robots.iter().enumerate() {
            for (what, p) in [("start", r.start), ("goal", r.goal)] {
                if !p.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORD_M) {
                    return bad(
                        &format!("robots[{i}].{what}"),
                        format!(
                            "({}, {}) is not a finite position within {MAX_COORD_M} m of the origin",
                            p[0], p[1]
                        ),
                    );
                }
            }
            for (j, t) in starts.iter().enumerate().take(i) {
                let d = (starts[i] - t).norm();
                if d < c.r_s {
                    return bad(
                        &format!("robots[{i}].start"),
                        format!(
                            "{d:.3} m from robots[{j}].start, closer than R_s = {} m (control.r_s)",
                            c.r_s
                        ),
                    );
                }
            }
        }
        Ok(())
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

    #[test]
    fn the_noise_estimate_parses_and_bad_values_name_the_key() {
        let on = |body: &str| {
            format!("{MINIMAL}\n[gp]\nnoise_estimate = {{ kind = \"per_link\", {body} }}\n")
        };
        let good = "lag = 2, window = 200, min_diffs = 10, confidence = 1.28, min_var = 2.0, max_var = 36.0";
        let s = Scenario::parse("t.toml", &on(good)).unwrap();
        assert!(s.validate_params().is_ok());
        assert!(matches!(
            s.gp.noise_estimate,
            crate::model::NoiseEstimate::PerLink {
                lag: 2,
                window: 200,
                ..
            }
        ));
        for bad in [
            good.replace("lag = 2", "lag = 0"),
            good.replace("lag = 2", "lag = 9"),
            good.replace("min_diffs = 10", "min_diffs = 300"),
            good.replace("confidence = 1.28", "confidence = nan"),
            good.replace("min_var = 2.0", "min_var = 0.0"),
            good.replace("max_var = 36.0", "max_var = 1.0"),
        ] {
            let s = Scenario::parse("t.toml", &on(&bad)).unwrap();
            let e = s.validate_params().unwrap_err().to_string();
            assert!(e.contains("gp.noise_estimate"), "{bad}: {e}");
        }
        let e = Scenario::parse("t.toml", &on("lag = 2"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("window") || e.contains("missing"), "{e}");
    }

    #[test]
    fn validate_params_names_the_key() {
        let ok = Scenario::parse("t.toml", MINIMAL).unwrap();
        assert!(ok.validate_params().is_ok());
        let two = format!("{MINIMAL}\n[[robots]]\nstart = [-2.6, 1.87]\ngoal = [-4.0, 3.0]\n");
        let e = Scenario::parse("t.toml", &two)
            .unwrap()
            .validate_params()
            .unwrap_err()
            .to_string();
        assert!(e.contains("`robots[1].start`") && e.contains("R_s"), "{e}");
        for (extra, key) in [
            ("[data]\neps = nan\n", "data.eps"),
            ("[data]\neps = -30.0\npsi = -20.0\n", "data.psi"),
            ("dt = 5.0\n", "dt"),
            ("[gp]\nbudget = 100000000000\n", "gp.budget"),
            ("[control]\nalpha = 3.0\n", "control.alpha"),
            (
                "[control.qp]\npolygon_sides = 2\n",
                "control.qp.polygon_sides",
            ),
        ] {
            let t = if extra.starts_with('[') {
                format!("{MINIMAL}\n{extra}")
            } else {
                format!("{extra}{MINIMAL}")
            };
            let e = Scenario::parse("t.toml", &t)
                .unwrap()
                .validate_params()
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`{key}`")), "{extra}: {e}");
        }
        let nan = MINIMAL.replace("start = [-2.6, 1.8]", "start = [nan, 1.8]");
        let e = Scenario::parse("t.toml", &nan)
            .unwrap()
            .validate_params()
            .unwrap_err()
            .to_string();
        assert!(e.contains("`robots[0].start`"), "{e}");
    }

    #[test]
    fn qp_solver_key_parses_and_defaults_to_clarabel() {
        use crate::QpSolver;
        let s = Scenario::parse("t.toml", MINIMAL).unwrap();
        assert_eq!(s.control.qp.solver, QpSolver::Clarabel);
        assert_eq!(s.control.qp.polygon_sides, 16);
        let q = format!("{MINIMAL}\n[control.qp]\nsolver = \"quadprog\"\npolygon_sides = 32\n");
        let s = Scenario::parse("t.toml", &q).unwrap();
        assert_eq!(s.control.qp.solver, QpSolver::Quadprog);
        assert_eq!(s.control.qp.polygon_sides, 32);
        assert!(s.validate_params().is_ok());
        assert_eq!(QpSolver::Quadprog.name(), "quadprog");
        let bad = format!("{MINIMAL}\n[control.qp]\nsolver = \"osqp\"\n");
        let e = Scenario::parse("t.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("osqp") || e.contains("solver"), "{e}");
    }
}
