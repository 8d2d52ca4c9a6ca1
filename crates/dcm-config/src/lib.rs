//! The site configuration shared by the three daemons (`dcm-controller`, `dcm-ingest`,
//! `dcm-bridge`). One TOML file describes the site: the robots and their addresses, the
//! scenario (task places and every method parameter, see `dcm_params::scenario`), the world
//! folder (map and, in simulation, the RSSI ground truth), rates, timeouts and the state
//! directory. Every process loads and validates the same file at start (`--check-config`
//! does only that); errors name the key.
//!
//! The parameters come from `dcm-params` alone, so a daemon that only reads this file (the
//! bridge) links none of the method's numerics.

#![warn(missing_docs)]

use dcm_params::{FileError, MAX_ROBOTS, Scenario, parse_toml, read_file};
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// One robot of the site.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// Robot id (the wire protocol's robot id; also its index in the scenario).
    pub id: u16,
    /// The robot client's UDP address.
    pub addr: SocketAddr,
}

/// `[bridge]`: the process that talks to the robots.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// UDP address the bridge listens on for telemetry.
    pub listen: SocketAddr,
    /// Robots are stopped when the newest command is older than this (ms).
    pub command_timeout_ms: u64,
    /// Validity written into each command packet (ms); the robot's own watchdog.
    pub command_validity_ms: u16,
    /// A robot whose telemetry is older than this is published as stale (ms).
    pub stale_after_ms: u64,
    /// Rate of re-sending commands and publishing states (Hz).
    pub rate_hz: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 47800)),
            command_timeout_ms: 250,
            command_validity_ms: 250,
            stale_after_ms: 300,
            rate_hz: 50.0,
        }
    }
}

/// `[controller]`: the hard loop.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// Deadline of one tick (ms); a tick that overruns publishes the stop fallback.
    pub deadline_ms: f64,
    /// States older than this are not used (ms); the robots are stopped instead.
    pub max_state_age_ms: u64,
    /// Validity of the published commands (ms).
    pub command_validity_ms: u32,
    /// SCHED_FIFO priority of the loop thread (1..=99; 0: a normal thread). Needs
    /// CAP_SYS_NICE or an RLIMIT_RTPRIO this high; refused, the loop runs normally and says so.
    pub realtime_priority: u8,
    /// Lock the controller's memory (mlockall, current and future pages) so a tick never
    /// waits on a page fault. Done only as root or with an unlimited RLIMIT_MEMLOCK (the
    /// systemd unit sets it), since a finite limit could make a later allocation fail;
    /// otherwise it says so and runs unlocked.
    pub lock_memory: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            deadline_ms: 40.0,
            max_state_age_ms: 200,
            command_validity_ms: 250,
            realtime_priority: 0,
            lock_memory: false,
        }
    }
}

/// `[ingest]`: the learner.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// Model snapshots per second.
    pub publish_hz: f64,
    /// A sample is paired with the robots' poses at its timestamp; poses further than this
    /// from it are not used (ms) and the sample is dropped and counted.
    pub max_pairing_gap_ms: u64,
    /// Length of the pose history per robot (entries).
    pub pose_history: usize,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            publish_hz: 2.0,
            max_pairing_gap_ms: 100,
            pose_history: 256,
        }
    }
}

/// The whole site file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    /// Site name (logs).
    pub name: String,
    /// Scenario file (robots' starts and task places, method parameters), relative to the
    /// site file.
    pub scenario: PathBuf,
    /// World folder in the DCM-RSSI format (map; in simulation also the truth), relative to
    /// the site file.
    pub world: PathBuf,
    /// Where ingest keeps its append-only sample log.
    pub state_dir: PathBuf,
    /// The robots' link keys (`robot-<id>.key`, mode 0600; see `dcm-keys`), relative to the
    /// site file; default `<state_dir>/keys`.
    #[serde(default)]
    pub key_dir: Option<PathBuf>,
    /// Prefix of every iceoryx2 service name (two stacks on one host need different ones).
    #[serde(default = "default_prefix")]
    pub ipc_prefix: String,
    /// The robots.
    pub robots: Vec<RobotEntry>,
    /// Bridge settings.
    #[serde(default)]
    pub bridge: BridgeConfig,
    /// Controller settings.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// Ingest settings.
    #[serde(default)]
    pub ingest: IngestConfig,
}

fn default_prefix() -> String {
    "dcm".into()
}

/// Errors of the site configuration: the parameter files' one error type (a scenario that
/// does not load is [`FileError::Referenced`] under the key `scenario`).
pub type ConfigError = FileError;

/// A loaded site: the file's contents with paths resolved, and the scenario.
#[derive(Debug, Clone)]
pub struct Site {
    /// The site file as written, with `scenario`, `world` and `state_dir` made absolute.
    pub config: SiteConfig,
    /// The scenario it names.
    pub scenario: Scenario,
    /// The site file.
    pub path: PathBuf,
}

impl Site {
    /// Loads and validates a site file (paths are relative to the file's folder).
    pub fn load(path: &Path) -> Result<Site, ConfigError> {
        Site::parse(path, &read_file(path)?)
    }

    /// Parses and validates site text as if read from `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Site, ConfigError> {
        let file = path.display().to_string();
        let mut config: SiteConfig = parse_toml(&file, text)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [
            &mut config.scenario,
            &mut config.world,
            &mut config.state_dir,
        ] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        if let Some(p) = config.key_dir.as_mut().filter(|p| p.is_relative()) {
            *p = base.join(&*p);
        }
        let scenario =
            Scenario::load(&config.scenario).map_err(|source| FileError::Referenced {
                file: file.clone(),
                key: "scenario".into(),
                source: Box::new(source),
            })?;
        let site = Site {
            config,
            scenario,
            path: path.to_path_buf(),
        };
        site.validate()?;
        Ok(site)
    }

    fn invalid(&self, key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
        FileError::invalid(self.path.display().to_string(), key, reason)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        let n = c.robots.len();
        if n == 0 || n > MAX_ROBOTS.min(64) {
            return Err(self.invalid("robots", "need 1..=64 robots"));
        }
        if n != self.scenario.robots.len() {
            return Err(self.invalid(
                "robots",
                format!(
                    "{n} robots, but the scenario has {}",
                    self.scenario.robots.len()
                ),
            ));
        }
        for (i, r) in c.robots.iter().enumerate() {
            if usize::from(r.id) != i {
                return Err(self.invalid(
                    format!("robots[{i}].id"),
                    "ids must be 0, 1, 2, ... in order (the scenario's indices)",
                ));
            }
            if c.robots[..i].iter().any(|o| o.addr == r.addr) {
                return Err(self.invalid(format!("robots[{i}].addr"), "duplicate address"));
            }
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(c.controller.rate_hz) || c.controller.rate_hz > 1000.0 {
            return Err(self.invalid("controller.rate_hz", "must be in (0, 1000]"));
        }
        if c.controller.realtime_priority > 99 {
            return Err(self.invalid(
                "controller.realtime_priority",
                "must be in 0..=99 (0: a normal thread)",
            ));
        }
        if !pos(c.controller.deadline_ms)
            || c.controller.deadline_ms > 1000.0 / c.controller.rate_hz
        {
            return Err(self.invalid(
                "controller.deadline_ms",
                "must be > 0 and at most one period",
            ));
        }
        if !pos(c.bridge.rate_hz) {
            return Err(self.invalid("bridge.rate_hz", "must be > 0"));
        }
        if c.bridge.command_timeout_ms == 0 || c.bridge.command_timeout_ms > 5000 {
            return Err(self.invalid("bridge.command_timeout_ms", "must be in 1..=5000"));
        }
        if !pos(c.ingest.publish_hz) {
            return Err(self.invalid("ingest.publish_hz", "must be > 0"));
        }
        if c.ingest.pose_history < 2 {
            return Err(self.invalid("ingest.pose_history", "must be >= 2"));
        }
        if self.scenario.gp.budget > 2000 {
            return Err(self.invalid(
                "scenario gp.budget",
                "the model snapshot holds at most 2000 points",
            ));
        }
        if c.ipc_prefix.is_empty()
            || !c
                .ipc_prefix
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
        {
            return Err(self.invalid(
                "ipc_prefix",
                "must be non-empty ASCII letters, digits, '-' or '_'",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn site_text(extra: &str) -> String {
        format!(
            r#"
name = "t"
scenario = "paper-5.toml"
world = "../data/dcm-rssi"
state_dir = "/tmp/dcm-test-state"
{extra}
[[robots]]
id = 0
addr = "127.0.0.1:47801"
[[robots]]
id = 1
addr = "127.0.0.1:47802"
[[robots]]
id = 2
addr = "127.0.0.1:47803"
[[robots]]
id = 3
addr = "127.0.0.1:47804"
[[robots]]
id = 4
addr = "127.0.0.1:47805"
"#
        )
    }

    fn cfg_path() -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/site.toml"
        ))
    }

    #[test]
    fn shipped_site_loads() {
        let s = Site::load(&cfg_path()).unwrap();
        assert_eq!(s.config.robots.len(), s.scenario.robots.len());
        assert!(s.config.world.is_absolute());
    }

    #[test]
    fn errors_name_the_key() {
        let e = Site::parse(&cfg_path(), &site_text("colour = 1"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour"), "{e}");
        let e = Site::parse(&cfg_path(), &site_text("[controller]\nrate_hz = -1.0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("controller.rate_hz"), "{e}");
        let e = Site::parse(&cfg_path(), &site_text("[bridge]\ncommand_timeout_ms = 0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bridge.command_timeout_ms"), "{e}");
        let t = site_text("").replace(
            "id = 4\naddr = \"127.0.0.1:47805\"",
            "id = 4\naddr = \"127.0.0.1:47801\"",
        );
        let e = Site::parse(&cfg_path(), &t).unwrap_err().to_string();
        assert!(e.contains("robots[4].addr"), "{e}");
        assert!(Site::parse(&cfg_path(), &site_text("")).is_ok());
    }

    #[test]
    fn a_scenario_that_does_not_load_is_named_under_its_key() {
        let t = site_text("").replace("paper-5.toml", "no-such-scenario.toml");
        let e = Site::parse(&cfg_path(), &t).unwrap_err();
        assert!(matches!(e, ConfigError::Referenced { .. }));
        let e = e.to_string();
        assert!(
            e.contains("site.toml: `scenario`: ") && e.contains("no-such-scenario.toml"),
            "{e}"
        );
    }
}
