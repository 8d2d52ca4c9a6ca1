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

mod gates;

pub use gates::{GateCounts, Implausible, PoseGate};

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
    /// Worst-case time (ms) from a command's publication until the wheels act on it (the
    /// bridge, the network and the robot's own loop). With the age of the oldest state the
    /// tick used, it is the latency the safety rows are inflated by (R_s + 2 alpha tau,
    /// R_obs + alpha tau; `dcm_core::step`), so D_min >= R_s holds on the true positions.
    pub command_latency_ms: u64,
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
            command_latency_ms: 50,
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
    /// Most disk the sample log may take (MiB). When an append would pass it, the log is
    /// compacted: the oldest records are removed (counted, logged) until it is at most half
    /// this size (see `dcm_ingest::samplelog`).
    pub max_log_mb: u64,
    /// Most time one loop iteration spends learning (GP updates, ms). Accepted readings that
    /// arrive faster than the GP learns are merged per link (`dcm_ingest::merge`), never
    /// dropped, and the loop goes back to the poses and readings within this bound.
    pub learn_budget_ms: u64,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            publish_hz: 2.0,
            max_pairing_gap_ms: 100,
            pose_history: 256,
            max_log_mb: 256,
            learn_budget_ms: 10,
        }
    }
}

/// `[monitor]`: the recorder and live view (`dcm-monitor`, a separate process that only
/// subscribes).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// The recording's first file (relative to the site file; default
    /// `<state_dir>/monitor/run.mcap`); `dcm-monitor --mcap` overrides it.
    pub mcap: Option<PathBuf>,
    /// Write the recording at all.
    pub record: bool,
    /// Bound of one recording part (MiB of messages; 0: one file). Past it the recording goes
    /// on in `<stem>.1.mcap`, `<stem>.2.mcap`, ...
    pub max_file_mb: u64,
    /// The Foxglove WebSocket server's address (the live view); port 0: any free port.
    pub ws_listen: SocketAddr,
    /// Serve the live view at all.
    pub live: bool,
    /// The robot (id) whose learned map `/dcm/map` shows: the model's mean R and barrier h
    /// of the link between a robot at each cell and this one.
    pub map_robot: u16,
    /// `/dcm/map` grids per second (0: none).
    pub map_hz: f64,
    /// Cells along the map's longer side (the grid covers the world's bounds).
    pub map_cells: u32,
    /// MCAP chunk compression: "none", "zstd" or "lz4" (`--compression`).
    pub compression: String,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            mcap: None,
            record: true,
            max_file_mb: 256,
            ws_listen: SocketAddr::from(([127, 0, 0, 1], 8765)),
            live: true,
            map_robot: 0,
            map_hz: 1.0,
            map_cells: 40,
            compression: "zstd".into(),
        }
    }
}

/// `[plausibility]`: the gates every pose and RSSI reading passes before it is published
/// (bridge) and again before it is learned or logged (ingest). A reading that fails a gate is
/// counted per robot and reason and never used.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlausibilityConfig {
    /// Weakest physical RSSI (dBm); weaker readings are dropped.
    pub rssi_min_dbm: f64,
    /// Strongest physical RSSI (dBm); stronger readings are dropped.
    pub rssi_max_dbm: f64,
    /// A pose may move at most `speed_margin` times the robot's top speed
    /// (`dcm_robot_model`'s wheel-speed limit) times the time since the robot's last accepted
    /// pose, plus `jump_slack_m`.
    pub speed_margin: f64,
    /// Position noise allowed on top of the speed bound (m): odometry or motion-capture jitter.
    pub jump_slack_m: f64,
    /// A reading or pose stamped further than this ahead of the receiver's clock is dropped
    /// (ms).
    pub max_future_ms: u64,
    /// A reading or pose older than this when it arrives is dropped (ms).
    pub max_reading_age_ms: u64,
}

impl Default for PlausibilityConfig {
    fn default() -> Self {
        Self {
            rssi_min_dbm: -100.0,
            rssi_max_dbm: 0.0,
            speed_margin: 1.5,
            jump_slack_m: 0.05,
            max_future_ms: 50,
            max_reading_age_ms: 2000,
        }
    }
}

/// Upper bounds of the site's size and time keys (`docs/CONFIG.md` gives the reason of
/// each). Every daemon refuses a site beyond one of them.
pub mod bounds {
    /// Most robots of a site (the IPC messages hold 128, a Telemetry packet 127 peers).
    pub const MAX_SITE_ROBOTS: usize = 128;
    /// Longest command timeout and command validity (ms): at the Khepera IV's ~1 m/s a robot
    /// driving blind for longer than this covers 5 m, more than the arena.
    pub const MAX_COMMAND_MS: u64 = 5000;
    /// Longest staleness and state age (ms): a 5 s old pose is up to 5 m off.
    pub const MAX_STATE_AGE_MS: u64 = 5000;
    /// Fastest loop (Hz).
    pub const MAX_RATE_HZ: f64 = 1000.0;
    /// Largest recording part (MiB).
    pub const MAX_MONITOR_FILE_MB: u64 = 1 << 20;
    /// Fastest model publishing (Hz): a snapshot copy costs ~1 ms at 2000 points.
    pub const MAX_PUBLISH_HZ: f64 = 100.0;
    /// Longest pairing gap (ms): a pose 5 s from its reading is up to 5 m off.
    pub const MAX_PAIRING_GAP_MS: u64 = 5000;
    /// Longest pose history (entries per robot; 128 robots x 16384 x 32 B = 64 MiB).
    pub const MAX_POSE_HISTORY: usize = 16_384;
    /// Largest sample log (MiB): 16 GiB, ~11 h at 20 robots before the first compaction, and
    /// a replay of a full log at start-up of a few minutes.
    pub const MAX_LOG_MB: u64 = 16_384;
    /// Longest learning time per ingest loop (ms): beyond ~40 ms (two bridge periods, the
    /// depth of the latest-value `RobotStates` service) the loop misses poses, and a pose
    /// history with holes drops readings as `gap`.
    pub const MAX_LEARN_BUDGET_MS: u64 = 40;
    /// Most GP points the model snapshot holds.
    pub const MAX_GP_POINTS: usize = 2000;
    /// Range of the RSSI gate's bounds (dBm).
    pub const RSSI_RANGE_DBM: (f64, f64) = (-150.0, 50.0);
    /// Largest speed margin of the pose gate.
    pub const MAX_SPEED_MARGIN: f64 = 10.0;
    /// Largest position slack of the pose gate (m).
    pub const MAX_JUMP_SLACK_M: f64 = 1.0;
    /// Largest future tolerance (ms).
    pub const MAX_FUTURE_MS: u64 = 1000;
    /// Oldest reading accepted at all (ms).
    pub const MAX_READING_AGE_MS: u64 = 60_000;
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
    /// Plausibility gates (bridge and ingest).
    #[serde(default)]
    pub plausibility: PlausibilityConfig,
    /// Recorder and live view.
    #[serde(default)]
    pub monitor: MonitorConfig,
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
        if let Some(p) = config.monitor.mcap.as_mut().filter(|p| p.is_relative()) {
            *p = base.join(&*p);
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
        site.scenario
            .validate_params()
            .map_err(|e| site.scenario_error(e))?;
        Ok(site)
    }

    /// The world check of the site's scenario, run by every daemon that links the world code
    /// (the controller, ingest, the simulated fleet) after [`Site::load`]: `check` is
    /// `dcm_world::scenario::check_world_dir` (the map, and with a dataset the truth). Its
    /// error is reported under the site's `scenario` key, naming the scenario file.
    pub fn validate_world<T>(
        &self,
        check: impl FnOnce(&Scenario, &Path) -> Result<T, FileError>,
    ) -> Result<T, ConfigError> {
        check(&self.scenario, &self.config.world).map_err(|e| match e {
            FileError::Invalid { key, reason, .. } if key == "world" => {
                self.invalid("world", reason)
            }
            e => self.scenario_error(e),
        })
    }

    /// A scenario error under the site's `scenario` key, the scenario named by its file.
    fn scenario_error(&self, e: FileError) -> ConfigError {
        let e = match e {
            FileError::Invalid { key, reason, .. } => FileError::Invalid {
                file: self.config.scenario.display().to_string(),
                key,
                reason,
            },
            e => e,
        };
        FileError::Referenced {
            file: self.path.display().to_string(),
            key: "scenario".into(),
            source: Box::new(e),
        }
    }

    fn invalid(&self, key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
        FileError::invalid(self.path.display().to_string(), key, reason)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        let n = c.robots.len();
        if n == 0 || n > MAX_ROBOTS.min(bounds::MAX_SITE_ROBOTS) {
            return Err(self.invalid("robots", "need 1..=128 robots"));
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
        use bounds::*;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let rate = |key: &str, v: f64, max: f64| {
            if !pos(v) {
                Err(self.invalid(key, format!("must be a finite number > 0, got {v}")))
            } else if v > max {
                Err(self.invalid(key, format!("{v} exceeds the bound {max}")))
            } else {
                Ok(())
            }
        };
        let within = |key: &str, v: u64, min: u64, max: u64| {
            if v < min {
                Err(self.invalid(key, format!("{v} is below the least value {min}")))
            } else if v > max {
                Err(self.invalid(key, format!("{v} exceeds the bound {max}")))
            } else {
                Ok(())
            }
        };
        rate("controller.rate_hz", c.controller.rate_hz, MAX_RATE_HZ)?;
        within(
            "monitor.max_file_mb",
            c.monitor.max_file_mb,
            0,
            MAX_MONITOR_FILE_MB,
        )?;
        if !(c.monitor.map_hz.is_finite() && (0.0..=10.0).contains(&c.monitor.map_hz)) {
            return Err(self.invalid("monitor.map_hz", "must be in [0, 10] (0: no map)"));
        }
        within("monitor.map_cells", u64::from(c.monitor.map_cells), 2, 200)?;
        if !c.robots.iter().any(|r| r.id == c.monitor.map_robot) {
            return Err(self.invalid("monitor.map_robot", "not a robot of the site"));
        }
        if !matches!(c.monitor.compression.as_str(), "none" | "zstd" | "lz4") {
            return Err(self.invalid(
                "monitor.compression",
                "must be \"none\", \"zstd\" or \"lz4\"",
            ));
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
        within(
            "controller.max_state_age_ms",
            c.controller.max_state_age_ms,
            1,
            MAX_STATE_AGE_MS,
        )?;
        within(
            "controller.command_latency_ms",
            c.controller.command_latency_ms,
            0,
            MAX_COMMAND_MS,
        )?;
        within(
            "controller.command_validity_ms",
            u64::from(c.controller.command_validity_ms),
            1,
            MAX_COMMAND_MS,
        )?;
        rate("bridge.rate_hz", c.bridge.rate_hz, MAX_RATE_HZ)?;
        within(
            "bridge.command_timeout_ms",
            c.bridge.command_timeout_ms,
            1,
            MAX_COMMAND_MS,
        )?;
        within(
            "bridge.command_validity_ms",
            u64::from(c.bridge.command_validity_ms),
            0,
            MAX_COMMAND_MS,
        )?;
        within(
            "bridge.stale_after_ms",
            c.bridge.stale_after_ms,
            1,
            MAX_STATE_AGE_MS,
        )?;
        rate("ingest.publish_hz", c.ingest.publish_hz, MAX_PUBLISH_HZ)?;
        within(
            "ingest.max_pairing_gap_ms",
            c.ingest.max_pairing_gap_ms,
            1,
            MAX_PAIRING_GAP_MS,
        )?;
        within(
            "ingest.pose_history",
            c.ingest.pose_history as u64,
            2,
            MAX_POSE_HISTORY as u64,
        )?;
        within("ingest.max_log_mb", c.ingest.max_log_mb, 1, MAX_LOG_MB)?;
        within(
            "ingest.learn_budget_ms",
            c.ingest.learn_budget_ms,
            1,
            MAX_LEARN_BUDGET_MS,
        )?;
        let p = &c.plausibility;
        let (lo, hi) = RSSI_RANGE_DBM;
        for (key, v) in [
            ("plausibility.rssi_min_dbm", p.rssi_min_dbm),
            ("plausibility.rssi_max_dbm", p.rssi_max_dbm),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(self.invalid(
                    key,
                    format!("must be a finite number of dBm in [{lo}, {hi}], got {v}"),
                ));
            }
        }
        if p.rssi_min_dbm >= p.rssi_max_dbm {
            return Err(self.invalid(
                "plausibility.rssi_max_dbm",
                "must be above plausibility.rssi_min_dbm",
            ));
        }
        if !(p.speed_margin.is_finite() && (1.0..=MAX_SPEED_MARGIN).contains(&p.speed_margin)) {
            return Err(self.invalid(
                "plausibility.speed_margin",
                format!("must be in [1, {MAX_SPEED_MARGIN}], got {}", p.speed_margin),
            ));
        }
        if !(p.jump_slack_m.is_finite() && (0.0..=MAX_JUMP_SLACK_M).contains(&p.jump_slack_m)) {
            return Err(self.invalid(
                "plausibility.jump_slack_m",
                format!(
                    "must be in [0, {MAX_JUMP_SLACK_M}] m, got {}",
                    p.jump_slack_m
                ),
            ));
        }
        within(
            "plausibility.max_future_ms",
            p.max_future_ms,
            0,
            MAX_FUTURE_MS,
        )?;
        within(
            "plausibility.max_reading_age_ms",
            p.max_reading_age_ms,
            1,
            MAX_READING_AGE_MS,
        )?;
        if self.scenario.gp.budget > MAX_GP_POINTS {
            return Err(self.invalid(
                "scenario gp.budget",
                format!("the model snapshot holds at most {MAX_GP_POINTS} points"),
            ));
        }
        check_state_dir(&c.state_dir).map_err(|r| self.invalid("state_dir", r))?;
        if !c.world.is_dir() {
            return Err(self.invalid("world", format!("{} is not a folder", c.world.display())));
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

/// `state_dir` must be a folder, or not exist yet under a folder ingest can create it in.
fn check_state_dir(dir: &Path) -> Result<(), String> {
    let mut p = dir;
    loop {
        match std::fs::metadata(p) {
            Ok(m) if m.is_dir() => return Ok(()),
            Ok(_) if p == dir => {
                return Err(format!("{} exists and is not a folder", dir.display()));
            }
            Ok(_) => {
                return Err(format!(
                    "{} cannot be created: {} is not a folder",
                    dir.display(),
                    p.display()
                ));
            }
            Err(_) => match p.parent() {
                Some(parent) if !parent.as_os_str().is_empty() => p = parent,
                _ => return Ok(()),
            },
        }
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

    #[test]
    fn every_size_and_time_key_has_an_upper_bound() {
        for (extra, key) in [
            (
                "[controller]\nmax_state_age_ms = 3600000",
                "controller.max_state_age_ms",
            ),
            (
                "[controller]\ncommand_validity_ms = 4000000000",
                "controller.command_validity_ms",
            ),
            ("[bridge]\nstale_after_ms = 100000", "bridge.stale_after_ms"),
            (
                "[bridge]\ncommand_validity_ms = 60000",
                "bridge.command_validity_ms",
            ),
            (
                "[ingest]\npose_history = 100000000000",
                "ingest.pose_history",
            ),
            (
                "[ingest]\nmax_pairing_gap_ms = 100000",
                "ingest.max_pairing_gap_ms",
            ),
            ("[ingest]\npublish_hz = 1e9", "ingest.publish_hz"),
            ("[ingest]\nmax_log_mb = 100000000", "ingest.max_log_mb"),
            (
                "[plausibility]\nrssi_max_dbm = 3276.7",
                "plausibility.rssi_max_dbm",
            ),
            (
                "[plausibility]\nrssi_min_dbm = nan",
                "plausibility.rssi_min_dbm",
            ),
            (
                "[plausibility]\nmax_reading_age_ms = 100000000",
                "plausibility.max_reading_age_ms",
            ),
        ] {
            let e = Site::parse(&cfg_path(), &site_text(extra))
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`{key}`")), "{extra}: {e}");
        }
        let e = Site::parse(
            &cfg_path(),
            &site_text("[controller]\nmax_state_age_ms = 3600000"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.ends_with("`controller.max_state_age_ms`: 3600000 exceeds the bound 5000"),
            "{e}"
        );
    }

    #[test]
    fn state_dir_and_world_must_be_folders() {
        let t = site_text("").replace("/tmp/dcm-test-state", "/etc/hostname");
        let e = Site::parse(&cfg_path(), &t).unwrap_err().to_string();
        assert!(
            e.contains("`state_dir`") && e.contains("not a folder"),
            "{e}"
        );
        let t = site_text("").replace("/tmp/dcm-test-state", "/etc/hostname/state");
        let e = Site::parse(&cfg_path(), &t).unwrap_err().to_string();
        assert!(e.contains("`state_dir`"), "{e}");
        let t = site_text("").replace("../data/dcm-rssi", "../data/no-such-world");
        let e = Site::parse(&cfg_path(), &t).unwrap_err().to_string();
        assert!(e.contains("`world`"), "{e}");
    }

    #[test]
    fn the_scenario_parameters_are_checked_under_the_scenario_key() {
        let s = Site::load(&cfg_path()).unwrap();
        let mut bad = s.scenario.clone();
        bad.data.eps = f64::NAN;
        let e = s
            .scenario_error(bad.validate_params().unwrap_err())
            .to_string();
        assert!(
            e.contains("site.toml: `scenario`: ") && e.contains("paper-5.toml: `data.eps`"),
            "{e}"
        );
        let e = s
            .validate_world(|_, _| -> Result<(), FileError> {
                Err(FileError::invalid("x", "world", "no map"))
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("site.toml: `world`: "), "{e}");
    }
}
