//! Start-up: everything the hard loop needs, derived once from the site file and the map
//! (team, method, control parameters, task places, obstacle spheres, timing). Nothing here
//! runs per tick.

use dcm_config::Site;
use dcm_core::Vec2;
use dcm_core::gp_dense::LocalParams;
use dcm_core::link::BarrierForm;
use dcm_core::prior::PriorMean;
use dcm_core::step::ControlParams;
use dcm_core::unicycle::DriveParams;
use dcm_msgs::MAX_GP_POINTS;
use dcm_world::OccupancyMap;
use dcm_world::scenario::MethodKind;

use crate::error::ControllerError;

/// A reading older than this does not count as "measured now" (ms). The paper's graph G uses
/// the readings of the current step; the bridge publishes them at its own rate, so a reading
/// is current for this long. Not a site key yet (dcm-config has no field for it).
pub const READING_MAX_AGE_MS: u64 = 1000;

/// Readings stamped further than this in the future (ms) are rejected: stamps come from the
/// same `CLOCK_MONOTONIC`, so only bad data is that far ahead.
pub const READING_FUTURE_TOLERANCE_MS: u64 = 100;

/// Largest number of link queries evaluated in one batch on the GP snapshot; the scratch is
/// `MAX_GP_POINTS * chunk` values (1 MB at the cap).
pub const MAX_LINK_CHUNK: usize = 64;

/// The connectivity method, with what it needs at run time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// DCM: the learned GP barrier, read from the published snapshot.
    Dcm,
    /// MCCST (Luo, Yi, Sycara, ICRA 2020): the disc model h = R_c^2 - ||x_i - x_j||^2; the
    /// candidate graph is "distance <= range + tolerance".
    Mccst {
        /// R_c (m).
        range: f64,
        /// Tolerance of the candidate test (m).
        tolerance: f64,
    },
}

impl Method {
    /// A short name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Dcm => "dcm",
            Method::Mccst { .. } => "mccst",
        }
    }
}

/// The loop's clocks, all in nanoseconds of `CLOCK_MONOTONIC` unless named otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Tick period.
    pub period_ns: u64,
    /// A tick whose work (poll + step) takes longer publishes the stop fallback.
    pub deadline_ns: u64,
    /// Robot states older than this stop the team.
    pub max_state_age_ns: u64,
    /// `valid_for_ms` of the published commands.
    pub command_validity_ms: u32,
    /// Readings older than this are not "measured".
    pub reading_max_age_ns: u64,
    /// Readings stamped further ahead than this are rejected.
    pub reading_future_ns: u64,
}

impl Timing {
    /// The period in seconds.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }
}

/// The GP's fixed parts that the snapshot does not carry, and what the controller uses
/// before the first snapshot arrives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpPrior {
    /// sigma_f of the empty model (h is then the prior: -sigma_f^2 for the paper's form).
    pub sigma_f: f64,
    /// Length scale of the empty model.
    pub length: f64,
    /// Barrier form of the empty model (a snapshot brings its own).
    pub form: BarrierForm,
    /// The prior mean the GP learns the residual of; ingest subtracts the same one.
    pub mean: PriorMean,
}

/// Everything the hard loop needs, built once.
#[derive(Debug, Clone)]
pub struct ControllerSetup {
    /// Robot ids in team order (index i of every per-robot array).
    pub ids: Vec<u16>,
    /// DCM or MCCST.
    pub method: Method,
    /// CBF gain, speed bound, safety distances, QP settings; `r_obs` is already
    /// `scenario.obstacle_radius()` (R_obs + sphere spacing).
    pub control: ControlParams,
    /// Gain k of the task controller u_ref = k (goal - x) (changeable by SIGHUP).
    pub gain: f64,
    /// The team holds still (u_ref = 0) for this long after the first tick with usable
    /// states, so the model can certify the starting links first (ns).
    pub warmup_ns: u64,
    /// During the warm-up the commands are zero (no restoration either; scenario
    /// `task.warmup_still`).
    pub warmup_still: bool,
    /// Task places at start.
    pub goals: Vec<Vec2>,
    /// Obstacle sphere centres (from the map, computed once).
    pub obstacles: Vec<Vec2>,
    /// Strong-link threshold eps (dB); snapshots must carry the same.
    pub eps: f64,
    /// GP settings the snapshot does not carry.
    pub prior: GpPrior,
    /// How the snapshot is evaluated: ranking local GPs and the rows' bound (scenario
    /// `[evaluation]`).
    pub evaluation: LocalParams,
    /// Khepera IV drive constants (`DriveParams::default()`).
    pub drive: DriveParams,
    /// Clocks.
    pub timing: Timing,
    /// Largest GP the evaluation layout is sized for: the scenario's GP budget (at most the
    /// snapshot's capacity). Larger snapshots are rejected.
    pub max_gp_points: usize,
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6).round().max(0.0) as u64
}

impl ControllerSetup {
    /// Team size n.
    pub fn n(&self) -> usize {
        self.ids.len()
    }

    /// Builds and checks the setup of `site` on `map`. Errors name the key.
    pub fn from_site(site: &Site, map: &OccupancyMap) -> Result<Self, ControllerError> {
        let s = &site.scenario;
        let c = &site.config.controller;
        let mut control = s.control;
        for (key, v) in [
            ("scenario control.gamma", control.gamma),
            ("scenario control.alpha", control.alpha),
            ("scenario control.r_s", control.r_s),
            ("scenario control.r_obs", control.r_obs),
            ("scenario task.gain", s.task.gain),
            ("scenario obstacles.spacing", s.obstacles.spacing),
            ("scenario gp.sigma_f", s.gp.sigma_f),
            ("scenario gp.length", s.gp.length),
            ("scenario control.qp.time_limit", control.qp.time_limit),
            ("scenario control.qp.tol", control.qp.tol),
        ] {
            if !positive(v) {
                return Err(ControllerError::invalid(key, "must be a finite number > 0"));
            }
        }
        if control.qp.max_iter == 0 {
            return Err(ControllerError::invalid(
                "scenario control.qp.max_iter",
                "must be >= 1",
            ));
        }
        if !(s.task.warmup_s.is_finite() && s.task.warmup_s >= 0.0) {
            return Err(ControllerError::invalid(
                "scenario task.warmup_s",
                "must be finite and >= 0",
            ));
        }
        if !s.data.eps.is_finite() {
            return Err(ControllerError::invalid(
                "scenario data.eps",
                "must be finite",
            ));
        }
        if let BarrierForm::Lcb { beta, margin } = s.barrier
            && !(beta.is_finite() && beta >= 0.0 && margin.is_finite())
        {
            return Err(ControllerError::invalid(
                "scenario barrier",
                "beta must be finite and >= 0, margin finite",
            ));
        }
        s.data
            .prior
            .validate()
            .map_err(|r| ControllerError::invalid("scenario data.prior", r))?;
        let method = match s.method {
            MethodKind::Dcm => Method::Dcm,
            MethodKind::Mccst => {
                if !positive(s.mccst.range) {
                    return Err(ControllerError::invalid(
                        "scenario mccst.range",
                        "must be a finite number > 0",
                    ));
                }
                if !(s.mccst.tolerance.is_finite() && s.mccst.tolerance >= 0.0) {
                    return Err(ControllerError::invalid(
                        "scenario mccst.tolerance",
                        "must be finite and >= 0",
                    ));
                }
                Method::Mccst {
                    range: s.mccst.range,
                    tolerance: s.mccst.tolerance,
                }
            }
        };
        control.r_obs = s.obstacle_radius();

        let period_ns = (1e9 / c.rate_hz).round() as u64;
        let deadline_ns = ms_to_ns(c.deadline_ms);
        if period_ns == 0 || deadline_ns == 0 || deadline_ns > period_ns {
            return Err(ControllerError::invalid(
                "controller.deadline_ms",
                "must be > 0 and at most one period",
            ));
        }
        if control.qp.time_limit * 1e9 > deadline_ns as f64 {
            return Err(ControllerError::invalid(
                "scenario control.qp.time_limit",
                format!(
                    "{} s is longer than the tick deadline {} ms",
                    control.qp.time_limit, c.deadline_ms
                ),
            ));
        }
        if u64::from(c.command_validity_ms) * 1_000_000 < period_ns {
            return Err(ControllerError::invalid(
                "controller.command_validity_ms",
                "must be at least one period, or the robots stop between ticks",
            ));
        }
        if c.max_state_age_ms == 0 {
            return Err(ControllerError::invalid(
                "controller.max_state_age_ms",
                "must be > 0",
            ));
        }

        let goals = s.goals();
        for (i, g) in goals.iter().enumerate() {
            if !(g.x.is_finite() && g.y.is_finite() && map.is_free(*g)) {
                return Err(ControllerError::invalid(
                    format!("scenario robots[{i}].goal"),
                    format!("({:.2}, {:.2}) is not in the map's free space", g.x, g.y),
                ));
            }
        }
        let ids: Vec<u16> = site.config.robots.iter().map(|r| r.id).collect();
        if ids.is_empty() || ids.len() > dcm_msgs::MAX_ROBOTS || ids.len() != goals.len() {
            return Err(ControllerError::invalid(
                "robots",
                format!(
                    "{} robots with {} task places (need 1..={} and one place each)",
                    ids.len(),
                    goals.len(),
                    dcm_msgs::MAX_ROBOTS
                ),
            ));
        }
        Ok(ControllerSetup {
            ids,
            method,
            control,
            gain: s.task.gain,
            warmup_ns: (s.task.warmup_s * 1e9).round() as u64,
            warmup_still: s.task.warmup_still,
            goals,
            obstacles: map.obstacle_spheres(s.obstacles.spacing),
            eps: s.data.eps,
            prior: GpPrior {
                sigma_f: s.gp.sigma_f,
                length: s.gp.length,
                form: s.barrier,
                mean: s.data.prior,
            },
            evaluation: s.evaluation,
            drive: DriveParams::default(),
            timing: Timing {
                period_ns,
                deadline_ns,
                max_state_age_ns: c.max_state_age_ms.saturating_mul(1_000_000),
                command_validity_ms: c.command_validity_ms,
                reading_max_age_ns: READING_MAX_AGE_MS * 1_000_000,
                reading_future_ns: READING_FUTURE_TOLERANCE_MS * 1_000_000,
            },
            // The ingest process holds at most `budget` points (same scenario).
            max_gp_points: s.gp.budget.clamp(1, MAX_GP_POINTS),
        })
    }

    /// Link queries of one step, n (n - 1), and the batch size used on the snapshot.
    pub fn link_chunk(&self) -> usize {
        let n = self.n();
        (n * n.saturating_sub(1)).clamp(1, MAX_LINK_CHUNK)
    }

    /// One line describing the setup (for `--check-config` and the start-up log).
    pub fn describe(&self) -> String {
        format!(
            "{} robots, method {}, {:.1} Hz (deadline {:.1} ms), {} obstacle spheres (radius {:.2} m), \
             gamma {}, alpha {} m/s, R_s {} m, gain {}, warm-up {:.1} s, eps {} dB, \
             max state age {} ms, command validity {} ms",
            self.n(),
            self.method.name(),
            1.0 / self.timing.period_s(),
            self.timing.deadline_ns as f64 * 1e-6,
            self.obstacles.len(),
            self.control.r_obs,
            self.control.gamma,
            self.control.alpha,
            self.control.r_s,
            self.gain,
            self.warmup_ns as f64 * 1e-9,
            self.eps,
            self.timing.max_state_age_ns / 1_000_000,
            self.timing.command_validity_ms,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn config_dir() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"))
    }

    fn shipped() -> (Site, OccupancyMap) {
        let site = Site::load(&config_dir().join("site.toml")).unwrap();
        let map = OccupancyMap::load_dir(&site.config.world).unwrap();
        (site, map)
    }

    #[test]
    fn shipped_site_builds_a_setup() {
        let (site, map) = shipped();
        let s = ControllerSetup::from_site(&site, &map).unwrap();
        assert_eq!(s.n(), site.config.robots.len());
        assert_eq!(s.timing.period_ns, 50_000_000);
        assert_eq!(s.timing.deadline_ns, 40_000_000);
        // The obstacle rows use R_obs + spacing.
        assert!((s.control.r_obs - site.scenario.obstacle_radius()).abs() < 1e-15);
        assert!(!s.obstacles.is_empty());
        assert_eq!(s.link_chunk(), 20);
        assert!(s.describe().contains("5 robots"));
    }

    #[test]
    fn bad_values_name_their_key() {
        let (mut site, map) = shipped();
        site.scenario.task.gain = f64::NAN;
        let e = ControllerSetup::from_site(&site, &map).unwrap_err();
        assert!(e.to_string().contains("task.gain"), "{e}");

        let (mut site, map) = shipped();
        site.scenario.robots[2].goal = [1.0e6, 0.0];
        let e = ControllerSetup::from_site(&site, &map).unwrap_err();
        assert!(e.to_string().contains("robots[2].goal"), "{e}");

        let (mut site, map) = shipped();
        site.config.controller.command_validity_ms = 10;
        let e = ControllerSetup::from_site(&site, &map).unwrap_err();
        assert!(e.to_string().contains("command_validity_ms"), "{e}");

        let (mut site, map) = shipped();
        site.scenario.control.qp.time_limit = 1.0;
        let e = ControllerSetup::from_site(&site, &map).unwrap_err();
        assert!(e.to_string().contains("qp.time_limit"), "{e}");
    }
}
