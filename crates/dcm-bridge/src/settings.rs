//! The bridge's view of the site file: what it needs from `dcm_config::Site`, the checks only
//! the bridge cares about (each error names its key), and what a SIGHUP reload may change.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dcm_config::{ConfigError, PlausibilityConfig, RobotEntry, Site};

/// Highest loop rate accepted (Hz).
pub const MAX_RATE_HZ: f64 = 1000.0;

/// Errors of loading or checking the bridge settings.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// The site file itself failed to load or validate (the message names file and key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A bridge setting is out of range.
    #[error("{file}: `{key}`: {reason}")]
    Invalid {
        /// The site file.
        file: String,
        /// The offending key.
        key: &'static str,
        /// Why.
        reason: String,
    },
}

/// Everything the bridge takes from the site file.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeSettings {
    /// Site name (logs).
    pub site_name: String,
    /// The site file these settings came from (for SIGHUP reloads), if any.
    pub site_path: Option<PathBuf>,
    /// `bridge.listen`: the one UDP socket.
    pub listen: SocketAddr,
    /// `robots`: id and address of each robot, in id order.
    pub robots: Vec<RobotEntry>,
    /// `ipc_prefix`: prefix of every iceoryx2 service name.
    pub ipc_prefix: String,
    /// `bridge.command_timeout_ms`: commands older than this stop the robots.
    pub command_timeout_ms: u64,
    /// `bridge.command_validity_ms`: most validity written into a Command packet.
    pub command_validity_ms: u16,
    /// `bridge.stale_after_ms`: telemetry older than this marks a robot STALE.
    pub stale_after_ms: u64,
    /// `bridge.rate_hz`: loop rate (commands re-sent, states published).
    pub rate_hz: f64,
    /// `key_dir` (default `<state_dir>/keys`): the robots' link keys, `robot-<id>.key`, loaded
    /// at start (protocol v2). `None` only in settings built by hand.
    pub key_dir: Option<PathBuf>,
    /// Speak the unauthenticated protocol v1 (`dcm-bridge --insecure`, a bench only); the keys
    /// are not loaded.
    pub insecure: bool,
    /// `[plausibility]`: the gates every pose and RSSI reading passes before it is published
    /// ([`crate::gate::TelemetryGate`]).
    pub plausibility: PlausibilityConfig,
}

impl BridgeSettings {
    /// Loads the site file and checks the bridge settings.
    pub fn load(path: &Path) -> Result<BridgeSettings, SettingsError> {
        let site = Site::load(path)?;
        BridgeSettings::from_site(&site)
    }

    /// Takes the bridge settings from a loaded site and checks them.
    pub fn from_site(site: &Site) -> Result<BridgeSettings, SettingsError> {
        let c = &site.config;
        let b = &c.bridge;
        let s = BridgeSettings {
            site_name: c.name.clone(),
            site_path: Some(site.path.clone()),
            listen: b.listen,
            robots: c.robots.clone(),
            ipc_prefix: c.ipc_prefix.clone(),
            command_timeout_ms: b.command_timeout_ms,
            command_validity_ms: b.command_validity_ms,
            stale_after_ms: b.stale_after_ms,
            rate_hz: b.rate_hz,
            key_dir: Some(dcm_keys::site_key_dir(site)),
            insecure: false,
            plausibility: c.plausibility.clone(),
        };
        s.check().map_err(|(key, reason)| SettingsError::Invalid {
            file: site.path.display().to_string(),
            key,
            reason,
        })?;
        Ok(s)
    }

    /// Range checks the site loader does not make. Returns the offending key and why.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= MAX_RATE_HZ) {
            return Err(("bridge.rate_hz", format!("must be in (0, {MAX_RATE_HZ}]")));
        }
        let period_ms = 1000.0 / self.rate_hz;
        // The protocol asks for more than one command per robot watchdog timeout; two loop
        // periods per command timeout is the least that lets a fresh command be re-sent at all.
        if (self.command_timeout_ms as f64) < 2.0 * period_ms {
            return Err((
                "bridge.rate_hz",
                format!(
                    "one period ({period_ms:.1} ms) must be at most half of \
                     bridge.command_timeout_ms ({} ms)",
                    self.command_timeout_ms
                ),
            ));
        }
        if self.command_validity_ms != 0 && f64::from(self.command_validity_ms) <= period_ms {
            return Err((
                "bridge.command_validity_ms",
                format!(
                    "must be 0 (robot watchdog only) or longer than one period ({period_ms:.1} ms), \
                     or the robots stop between commands"
                ),
            ));
        }
        if self.stale_after_ms == 0 {
            return Err(("bridge.stale_after_ms", "must be > 0".into()));
        }
        for (i, r) in self.robots.iter().enumerate() {
            let earlier = self.robots.get(..i).unwrap_or(&[]);
            if earlier.iter().any(|o| o.id == r.id) {
                return Err(("robots", format!("robots[{i}]: duplicate id {}", r.id)));
            }
            if earlier
                .iter()
                .any(|o| crate::robots::canonical(o.addr) == crate::robots::canonical(r.addr))
            {
                return Err((
                    "robots",
                    format!("robots[{i}]: duplicate address {}", r.addr),
                ));
            }
        }
        if self.robots.len() > dcm_msgs::MAX_ROBOTS {
            return Err((
                "robots",
                format!("at most {} robots per stack", dcm_msgs::MAX_ROBOTS),
            ));
        }
        Ok(())
    }

    /// One loop period.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }

    /// One loop period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        u64::try_from(self.period().as_nanos()).unwrap_or(u64::MAX)
    }

    /// The protocol the link speaks, for logs: `v2 (keys in <dir>)` or `v1 INSECURE`.
    pub fn link_text(&self) -> String {
        match (&self.key_dir, self.insecure) {
            (_, true) => "v1 INSECURE (no authentication)".into(),
            (Some(d), false) => format!("v2 (keys in {})", d.display()),
            (None, false) => "v2 (no key folder configured)".into(),
        }
    }

    /// The one-line summary `--check-config` prints.
    pub fn summary(&self) -> String {
        format!(
            "site {:?}: {} robots, listen {}, ipc prefix {:?}, rate {} Hz, command timeout {} ms, \
             command validity {} ms, stale after {} ms, protocol {}, gates: rssi [{}, {}] dBm, \
             readings at most {} ms old",
            self.site_name,
            self.robots.len(),
            self.listen,
            self.ipc_prefix,
            self.rate_hz,
            self.command_timeout_ms,
            self.command_validity_ms,
            self.stale_after_ms,
            self.link_text(),
            self.plausibility.rssi_min_dbm,
            self.plausibility.rssi_max_dbm,
            self.plausibility.max_reading_age_ms,
        )
    }

    /// What a reload from `self` to `new` changes. Timeouts and the rate apply at once; the
    /// socket address, the robots and the IPC prefix need a restart and are kept.
    pub fn reload_plan(&self, new: &BridgeSettings) -> ReloadPlan {
        let mut plan = ReloadPlan::default();
        let mut applied = |key: &str, old: String, new: String| {
            if old != new {
                plan.applied.push(format!("{key}: {old} -> {new}"));
            }
        };
        applied(
            "bridge.command_timeout_ms",
            self.command_timeout_ms.to_string(),
            new.command_timeout_ms.to_string(),
        );
        applied(
            "bridge.command_validity_ms",
            self.command_validity_ms.to_string(),
            new.command_validity_ms.to_string(),
        );
        applied(
            "bridge.stale_after_ms",
            self.stale_after_ms.to_string(),
            new.stale_after_ms.to_string(),
        );
        applied(
            "bridge.rate_hz",
            self.rate_hz.to_string(),
            new.rate_hz.to_string(),
        );
        applied("name", self.site_name.clone(), new.site_name.clone());
        if self.listen != new.listen {
            plan.needs_restart
                .push(format!("bridge.listen: {} -> {}", self.listen, new.listen));
        }
        if self.robots != new.robots {
            plan.needs_restart.push(format!(
                "robots: {} -> {}",
                robots_text(&self.robots),
                robots_text(&new.robots)
            ));
        }
        if self.key_dir != new.key_dir {
            plan.needs_restart
                .push(format!("key_dir: {:?} -> {:?}", self.key_dir, new.key_dir));
        }
        if self.ipc_prefix != new.ipc_prefix {
            plan.needs_restart.push(format!(
                "ipc_prefix: {:?} -> {:?}",
                self.ipc_prefix, new.ipc_prefix
            ));
        }
        if self.plausibility != new.plausibility {
            // The gate keeps each robot's last accepted pose: it is built once, at start.
            plan.needs_restart.push(format!(
                "plausibility: {:?} -> {:?}",
                self.plausibility, new.plausibility
            ));
        }
        plan
    }

    /// `self` with the run-time-safe settings of `new` (see [`BridgeSettings::reload_plan`]).
    pub fn with_runtime_settings_of(&self, new: &BridgeSettings) -> BridgeSettings {
        BridgeSettings {
            site_name: new.site_name.clone(),
            command_timeout_ms: new.command_timeout_ms,
            command_validity_ms: new.command_validity_ms,
            stale_after_ms: new.stale_after_ms,
            rate_hz: new.rate_hz,
            ..self.clone()
        }
    }
}

fn robots_text(robots: &[RobotEntry]) -> String {
    let items: Vec<String> = robots
        .iter()
        .map(|r| format!("{}@{}", r.id, r.addr))
        .collect();
    format!("[{}]", items.join(", "))
}

/// The outcome of comparing the running settings with a re-read site file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReloadPlan {
    /// Changes applied at once (`key: old -> new`).
    pub applied: Vec<String>,
    /// Changes ignored until a restart (`key: old -> new`).
    pub needs_restart: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> BridgeSettings {
        BridgeSettings {
            site_name: "t".into(),
            site_path: None,
            listen: "127.0.0.1:47800".parse().unwrap(),
            robots: vec![
                RobotEntry {
                    id: 0,
                    addr: "127.0.0.1:47801".parse().unwrap(),
                },
                RobotEntry {
                    id: 1,
                    addr: "127.0.0.1:47802".parse().unwrap(),
                },
            ],
            ipc_prefix: "dcm".into(),
            command_timeout_ms: 250,
            command_validity_ms: 250,
            stale_after_ms: 300,
            rate_hz: 50.0,
            key_dir: None,
            insecure: false,
            plausibility: PlausibilityConfig::default(),
        }
    }

    #[test]
    fn defaults_pass_and_bad_values_name_the_key() {
        assert_eq!(settings().check(), Ok(()));
        let bad = |f: fn(&mut BridgeSettings)| {
            let mut s = settings();
            f(&mut s);
            s.check().unwrap_err().0
        };
        assert_eq!(bad(|s| s.rate_hz = 0.0), "bridge.rate_hz");
        assert_eq!(bad(|s| s.rate_hz = f64::NAN), "bridge.rate_hz");
        assert_eq!(bad(|s| s.rate_hz = 5000.0), "bridge.rate_hz");
        // 5 Hz = 200 ms period > 250 / 2.
        assert_eq!(bad(|s| s.rate_hz = 5.0), "bridge.rate_hz");
        assert_eq!(
            bad(|s| s.command_validity_ms = 20),
            "bridge.command_validity_ms"
        );
        assert_eq!(bad(|s| s.stale_after_ms = 0), "bridge.stale_after_ms");
        assert_eq!(bad(|s| s.robots[1].id = 0), "robots");
        assert_eq!(bad(|s| s.robots[1].addr = s.robots[0].addr), "robots");
        let mut s = settings();
        s.command_validity_ms = 0;
        assert_eq!(s.check(), Ok(()));
        assert_eq!(s.period_ns(), 20_000_000);
    }

    #[test]
    fn reload_applies_timeouts_and_defers_addresses() {
        let old = settings();
        let mut new = settings();
        new.command_timeout_ms = 200;
        new.rate_hz = 40.0;
        new.listen = "127.0.0.1:1".parse().unwrap();
        new.robots[1].addr = "127.0.0.1:9".parse().unwrap();
        new.ipc_prefix = "other".into();
        new.plausibility.rssi_max_dbm = -10.0;
        let plan = old.reload_plan(&new);
        assert_eq!(
            plan.applied,
            vec![
                "bridge.command_timeout_ms: 250 -> 200".to_string(),
                "bridge.rate_hz: 50 -> 40".to_string()
            ]
        );
        assert_eq!(plan.needs_restart.len(), 4, "{plan:?}");
        assert!(plan.needs_restart[3].starts_with("plausibility"));
        assert!(plan.needs_restart[0].starts_with("bridge.listen"));
        assert!(plan.needs_restart[1].contains("1@127.0.0.1:9"));
        let merged = old.with_runtime_settings_of(&new);
        assert_eq!(merged.command_timeout_ms, 200);
        assert_eq!(merged.rate_hz, 40.0);
        assert_eq!(merged.listen, old.listen);
        assert_eq!(merged.robots, old.robots);
        assert_eq!(merged.ipc_prefix, old.ipc_prefix);
        assert_eq!(merged.plausibility, old.plausibility);
        assert_eq!(old.reload_plan(&old), ReloadPlan::default());
    }
}
