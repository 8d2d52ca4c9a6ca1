//! Settings of a [`crate::Fleet`], with the defaults of `docs/PROTOCOL.md` section 5.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use dcm_world::TruthKind;
use dcm_world::scenario::{MAX_ROBOTS, Scenario};

use crate::error::FleetError;

/// The Robotarium / DCM projection distance d (m): the controlled point is d ahead of the axle
/// ([`dcm_robot::KheperaIv::PROJECTION_M`]).
pub const DEFAULT_PROJECTION_M: f64 = dcm_robot::KheperaIv::PROJECTION_M;

/// How each robot's start heading is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HeadingMode {
    /// Facing the robot's task place (`robots[i].goal`); heading 0 if the goal is the start.
    #[default]
    Goal,
    /// Heading 0 (facing +x) for every robot.
    Zero,
}

/// Everything a fleet needs. Build with [`FleetConfig::new`] and adjust the public fields.
#[derive(Debug, Clone)]
pub struct FleetConfig {
    /// The team: `robots[i].start` is robot i's start control point. Robot ids are the indices.
    pub scenario: Scenario,
    /// The world folder (dataset and map), default [`dcm_world::default_world_dir`].
    pub world_dir: PathBuf,
    /// The base station's bridge socket: every robot sends its Telemetry and Heartbeats there
    /// and drops datagrams from any other IP (unless this IP is unspecified).
    pub base: SocketAddr,
    /// Local IP the robot sockets bind to (default 127.0.0.1).
    pub bind_ip: IpAddr,
    /// Robot i binds port `base_port + i`; 0 = every robot takes an ephemeral port.
    pub base_port: u16,
    /// Where to write one `"<id> <addr>"` line per robot; default `<record>/ports.txt` if
    /// recording, else none.
    pub ports_file: Option<PathBuf>,
    /// Physics (and robot loop) rate, Hz (default 100).
    pub physics_hz: f64,
    /// Telemetry rate per robot, Hz (default 20).
    pub telemetry_hz: f64,
    /// Heartbeat rate per robot, Hz (default 5).
    pub heartbeat_hz: f64,
    /// Command watchdog timeout (default 250 ms).
    pub timeout: Duration,
    /// Wheel-speed limit, Khepera units (default 1475 ~ 1 m/s).
    pub max_wheel: i16,
    /// Where the RSSI readings come from: `Smooth` = the smooth field plus the real data's
    /// residual noise ([`dcm_world::ReadingModel`]), `Nearest` = [`dcm_world::NearestTruth`].
    pub truth: TruthKind,
    /// Strong-link threshold of the recorded lambda_2 (dB); `None` = the scenario's
    /// `data.eps` (default -25 dB).
    pub eps: Option<f64>,
    /// Start heading.
    pub heading: HeadingMode,
    /// Projection distance d (m) between the axle centre and the control point.
    pub projection_m: f64,
    /// Probability that a datagram is dropped, independently in each direction.
    pub loss: f64,
    /// Latency added in each direction (a datagram is held until its time).
    pub delay: Duration,
    /// Seed of the RSSI noise and of the fault injection.
    pub seed: u64,
    /// Folder for `truth.csv`, `summary.txt` (and `ports.txt`); `None` = no recording.
    pub record: Option<PathBuf>,
    /// Write a `truth.csv` row every this many physics ticks (default 1).
    pub record_every: u32,
    /// Stop after this much simulated time; `None` = until the stop flag.
    pub duration: Option<Duration>,
    /// First sequence number of every robot's packets (v1 only); `None` = derived from the wall
    /// clock and the robot id (differs between runs, PROTOCOL.md appendix A).
    pub initial_seq: Option<u32>,
    /// Protocol v2: the folder of the robots' link keys (`robot-<i>.key`, mode 0600, see
    /// `dcm-keys`); the robots' session counter is kept there too (`fleet.session`). `None` =
    /// the insecure protocol v1 (a bench; the `dcm-fleet` binary asks for `--insecure`).
    pub key_dir: Option<PathBuf>,
    /// Fault injection: robot `index` sends nothing (no telemetry, no heartbeats) while the
    /// simulated time is in `[from, to)`; it still hears the base's commands (a robot whose
    /// WiFi uplink or reporting failed).
    pub silence: Vec<Silence>,
}

/// One silenced interval of one robot (`FleetConfig::silence`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Silence {
    /// Team index of the robot.
    pub index: usize,
    /// Simulated time it falls silent.
    pub from: Duration,
    /// Simulated time it speaks again.
    pub to: Duration,
}

impl Silence {
    /// Parses `INDEX@FROM-TO` (seconds of simulated time), e.g. `2@8-16`.
    pub fn parse(s: &str) -> Result<Silence, String> {
        let bad = || format!("--silence {s:?}: expected INDEX@FROM-TO, seconds (e.g. 2@8-16)");
        let (i, span) = s.split_once('@').ok_or_else(bad)?;
        let (a, b) = span.split_once('-').ok_or_else(bad)?;
        let index = i.trim().parse::<usize>().map_err(|_| bad())?;
        let secs = |t: &str| -> Result<Duration, String> {
            let v = t.trim().parse::<f64>().map_err(|_| bad())?;
            if v.is_finite() && (0.0..1e7).contains(&v) {
                Ok(Duration::from_secs_f64(v))
            } else {
                Err(bad())
            }
        };
        let (from, to) = (secs(a)?, secs(b)?);
        if to <= from {
            return Err(format!(
                "--silence {s:?}: the end must come after the start"
            ));
        }
        Ok(Silence { index, from, to })
    }

    /// True when robot `index` is silent at simulated time `now`.
    pub fn covers(&self, index: usize, now: Duration) -> bool {
        self.index == index && self.from <= now && now < self.to
    }
}

impl FleetConfig {
    /// Defaults for `scenario`, reporting to `base`.
    pub fn new(scenario: Scenario, base: SocketAddr) -> Self {
        Self {
            scenario,
            world_dir: dcm_world::default_world_dir(),
            base,
            bind_ip: IpAddr::V4(Ipv4Addr::LOCALHOST),
            base_port: 0,
            ports_file: None,
            physics_hz: 100.0,
            telemetry_hz: 20.0,
            heartbeat_hz: 5.0,
            timeout: dcm_robot::CommandWatchdog::DEFAULT_TIMEOUT,
            max_wheel: dcm_robot::KheperaIv::MAX_WHEEL_UNITS,
            truth: TruthKind::Smooth,
            eps: None,
            heading: HeadingMode::Goal,
            projection_m: DEFAULT_PROJECTION_M,
            loss: 0.0,
            delay: Duration::ZERO,
            seed: 0,
            record: None,
            record_every: 1,
            duration: None,
            initial_seq: None,
            key_dir: None,
            silence: Vec::new(),
        }
    }

    /// Number of robots.
    pub fn robot_count(&self) -> usize {
        self.scenario.robots.len()
    }

    /// The physics period.
    pub fn physics_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.physics_hz)
    }

    /// The threshold eps in use (dB).
    pub fn eps_db(&self) -> f64 {
        self.eps.unwrap_or(self.scenario.data.eps)
    }

    /// The ports file in use, if any.
    pub fn ports_path(&self) -> Option<PathBuf> {
        self.ports_file
            .clone()
            .or_else(|| self.record.as_ref().map(|r| r.join("ports.txt")))
    }

    /// Checks every value; the first bad one is reported.
    pub fn validate(&self) -> Result<(), FleetError> {
        let n = self.robot_count();
        if n == 0 || n > MAX_ROBOTS {
            return Err(FleetError::config(
                "scenario",
                format!("need 1..={MAX_ROBOTS} robots, got {n}"),
            ));
        }
        for (i, r) in self.scenario.robots.iter().enumerate() {
            if !r.start.iter().chain(r.goal.iter()).all(|v| v.is_finite()) {
                return Err(FleetError::config(
                    "scenario",
                    format!("robots[{i}] has a non-finite position"),
                ));
            }
        }
        rate("physics-hz", self.physics_hz, 10_000.0)?;
        rate("telemetry-hz", self.telemetry_hz, 1000.0)?;
        rate("heartbeat-hz", self.heartbeat_hz, 1000.0)?;
        if self.timeout.is_zero() || self.timeout > Duration::from_secs(60) {
            return Err(FleetError::config("timeout-ms", "must be in 1..=60000 ms"));
        }
        if self.max_wheel < 0 {
            return Err(FleetError::config("max-wheel", "must be >= 0"));
        }
        if !self.eps_db().is_finite() {
            return Err(FleetError::config("eps", "must be finite"));
        }
        if !(self.projection_m.is_finite() && self.projection_m >= 0.0) {
            return Err(FleetError::config("projection", "must be finite and >= 0"));
        }
        if !(0.0..=1.0).contains(&self.loss) {
            return Err(FleetError::config(
                "loss",
                "must be a probability in [0, 1]",
            ));
        }
        if self.delay > Duration::from_secs(10) {
            return Err(FleetError::config("delay-ms", "must be at most 10000 ms"));
        }
        if self.record_every == 0 {
            return Err(FleetError::config("record-every", "must be at least 1"));
        }
        if self.base_port != 0 && usize::from(self.base_port) + n - 1 > usize::from(u16::MAX) {
            return Err(FleetError::config(
                "base-port",
                format!("base-port + {} exceeds 65535", n - 1),
            ));
        }
        Ok(())
    }
}

fn rate(field: &'static str, hz: f64, max: f64) -> Result<(), FleetError> {
    if hz.is_finite() && hz > 0.0 && hz <= max {
        Ok(())
    } else {
        Err(FleetError::config(
            field,
            format!("must be in (0, {max}] Hz, got {hz}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(n: usize) -> Scenario {
        let mut text = String::from("name = \"t\"\n");
        if n == 0 {
            text.push_str("robots = []\n");
        }
        for i in 0..n {
            text.push_str(&format!(
                "[[robots]]\nstart = [{i}.0, 0.0]\ngoal = [{i}.0, 1.0]\n"
            ));
        }
        Scenario::parse("t.toml", &text).unwrap_or_else(|e| panic!("{e}"))
    }

    fn cfg(n: usize) -> FleetConfig {
        FleetConfig::new(scenario(n), "127.0.0.1:47800".parse().unwrap())
    }

    #[test]
    fn defaults_are_valid_and_follow_the_protocol() {
        let c = cfg(3);
        c.validate().unwrap();
        assert_eq!(c.physics_period(), Duration::from_millis(10));
        assert_eq!(c.timeout, Duration::from_millis(250));
        assert_eq!(c.eps_db(), -25.0);
        assert_eq!(c.ports_path(), None);
        let rec = FleetConfig {
            record: Some("/tmp/x".into()),
            ..cfg(1)
        };
        assert_eq!(rec.ports_path(), Some(PathBuf::from("/tmp/x/ports.txt")));
    }

    #[test]
    fn bad_values_name_their_field() {
        let cases: Vec<(FleetConfig, &str)> = vec![
            (cfg(0), "scenario"),
            (
                FleetConfig {
                    loss: 1.5,
                    ..cfg(2)
                },
                "loss",
            ),
            (
                FleetConfig {
                    loss: f64::NAN,
                    ..cfg(2)
                },
                "loss",
            ),
            (
                FleetConfig {
                    physics_hz: 0.0,
                    ..cfg(2)
                },
                "physics-hz",
            ),
            (
                FleetConfig {
                    telemetry_hz: f64::INFINITY,
                    ..cfg(2)
                },
                "telemetry-hz",
            ),
            (
                FleetConfig {
                    timeout: Duration::ZERO,
                    ..cfg(2)
                },
                "timeout-ms",
            ),
            (
                FleetConfig {
                    record_every: 0,
                    ..cfg(2)
                },
                "record-every",
            ),
            (
                FleetConfig {
                    base_port: 65535,
                    ..cfg(2)
                },
                "base-port",
            ),
            (
                FleetConfig {
                    eps: Some(f64::NAN),
                    ..cfg(2)
                },
                "eps",
            ),
        ];
        for (c, field) in cases {
            match c.validate() {
                Err(FleetError::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        FleetConfig {
            base_port: 65534,
            ..cfg(2)
        }
        .validate()
        .unwrap();
    }
}
