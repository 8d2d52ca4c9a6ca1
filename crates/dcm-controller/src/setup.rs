//! Start-up: everything the hard loop needs, derived once from the site file and the map
//! (team, method, control parameters, task places, obstacle spheres, timing). Nothing here
//! runs per tick.

use dcm_config::Site;
use dcm_core::Vec2;
use dcm_core::policy::{Method, MethodSpec, Planner};
use dcm_core::unicycle::DriveParams;
use dcm_msgs::MAX_GP_POINTS;
use dcm_world::OccupancyMap;

use crate::error::ControllerError;

/// A reading older than this does not count as "measured now" (ms). The paper's graph G uses
/// the readings of the current step; the bridge publishes them at its own rate, so a reading
/// is current for this long. Not a site key yet (dcm-config has no field for it).
pub const READING_MAX_AGE_MS: u64 = 1000;

/// Readings stamped further than this in the future (ms) are rejected: stamps come from the
/// same `CLOCK_MONOTONIC`, so only bad data is that far ahead.
pub const READING_FUTURE_TOLERANCE_MS: u64 = 100;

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
    /// Worst-case delay from publication to the wheels (`controller.command_latency_ms`).
    pub command_latency_ns: u64,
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

/// Everything the hard loop needs, built once.
#[derive(Debug, Clone)]
pub struct ControllerSetup {
    /// Robot ids in team order (index i of every per-robot array).
    pub ids: Vec<u16>,
    /// The method and every parameter of its step (`Scenario::method_spec` with the
    /// deployed planner): what [`dcm_core::policy::Policy`] runs. `control.r_obs` is
    /// already R_obs + the obstacle spheres' spacing; `max_gp_points` is the scenario's GP
    /// budget (at most the snapshot's capacity; larger snapshots are rejected).
    pub spec: MethodSpec,
    /// Task places at start.
    pub goals: Vec<Vec2>,
    /// Obstacle sphere centres (from the map, computed once).
    pub obstacles: Vec<Vec2>,
    /// Khepera IV drive constants (`DriveParams::default()`).
    pub drive: DriveParams,
    /// Clocks.
    pub timing: Timing,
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
        let control = s.control;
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
        s.barrier
            .validate()
            .map_err(|r| ControllerError::invalid("scenario barrier", r))?;
        s.data
            .prior
            .validate()
            .map_err(|r| ControllerError::invalid("scenario data.prior", r))?;
        match s.method {
            Method::Dcm => {}
            Method::Oracle => {
                return Err(ControllerError::invalid(
                    "scenario method",
                    "`oracle` is the simulator's diagnostic (it needs the truth); use dcm or mccst",
                ));
            }
            Method::Mccst => {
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
            }
        }
        let mut spec = s.method_spec(Planner::Deployed);
        // The ingest process holds at most `budget` points (same scenario).
        spec.max_gp_points = s.gp.budget.clamp(1, MAX_GP_POINTS);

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
            spec,
            goals,
            obstacles: map.obstacle_spheres(s.obstacles.spacing),
            drive: DriveParams::default(),
            timing: Timing {
                period_ns,
                deadline_ns,
                max_state_age_ns: c.max_state_age_ms.saturating_mul(1_000_000),
                command_validity_ms: c.command_validity_ms,
                command_latency_ns: c.command_latency_ms.saturating_mul(1_000_000),
                reading_max_age_ns: READING_MAX_AGE_MS * 1_000_000,
                reading_future_ns: READING_FUTURE_TOLERANCE_MS * 1_000_000,
            },
        })
    }

    /// Link queries of one step, n (n - 1), and the batch size used on the snapshot.
    pub fn link_chunk(&self) -> usize {
        dcm_core::policy::link_batch(self.n())
    }

    /// One line describing the setup (for `--check-config` and the start-up log).
    pub fn describe(&self) -> String {
        format!(
            "{} robots, method {}, {:.1} Hz (deadline {:.1} ms), {} obstacle spheres (radius {:.2} m), \
             gamma {}, alpha {} m/s, R_s {} m, gain {}, warm-up {:.1} s, eps {} dB, \
             max state age {} ms, command validity {} ms",
            self.n(),
            self.spec.method.name(),
            1.0 / self.timing.period_s(),
            self.timing.deadline_ns as f64 * 1e-6,
            self.obstacles.len(),
            self.spec.control.r_obs,
            self.spec.control.gamma,
            self.spec.control.alpha,
            self.spec.control.r_s,
            self.spec.task.gain,
            self.spec.task.warmup_s,
            self.spec.eps,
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
        assert!((s.spec.control.r_obs - site.scenario.obstacle_radius()).abs() < 1e-15);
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
