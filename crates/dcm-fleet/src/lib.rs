//! A simulated Khepera IV fleet for the dcm base station.
//!
//! N robots, each a real robot client ([`dcm_robot::RobotNode`], the code that runs on the
//! Khepera: packet checks, sequence tracking, command watchdog, Telemetry and Heartbeats) on a
//! [`dcm_robot::SimBackend`] (unicycle kinematics, wheel limit), each on its own UDP socket,
//! speaking the wire protocol of `docs/PROTOCOL.md` to the base station's bridge.
//!
//! * **Physics.** One thread steps every robot at a fixed rate (default 100 Hz); the unicycle
//!   is integrated exactly over each tick. Datagrams that arrived since the previous tick are
//!   acted on at the tick, so a run is deterministic given which datagrams arrive at which
//!   tick ([`team`]).
//! * **Poses.** The scenario's `robots[i].start` is the *control point* (the point d = 0.05 m
//!   ahead of the axle that DCM steers). The axle starts d behind it, facing the goal (or
//!   heading 0). Telemetry reports the true *axle* pose in the world (scenario) frame: the
//!   simulator's truth stands in for odometry, i.e. odometry initialised with the true start
//!   pose rather than the protocol's "origin = pose at start".
//! * **RSSI.** Robot i (receiver) reports every peer j (transmitter) at every Telemetry:
//!   `ReadingModel::reading(tx = p_j, rx = p_i)` (smooth field plus the real data's noise) or
//!   `NearestTruth::rssi(p_j, p_i)`, where p are the *control points*, the positions the
//!   scenario, `dcm-sim` and DCM use. `truth.csv`'s distances, clearance and lambda_2 use
//!   the control points too.
//! * **Faults.** Independent loss in each direction and a fixed added delay in each direction.
//! * **Record.** `truth.csv` ([`record`]), `summary.txt`, `ports.txt`.
//!
//! Use: `Fleet::new(cfg)?`, `fleet.robot_addrs()`, `fleet.run(&stop)?`.

#![warn(missing_docs)]

pub mod config;
pub mod error;
pub mod faults;
mod fleet;
pub mod metrics;
pub mod net;
pub mod record;
pub mod rssi;
pub mod seed;
pub mod start;
pub mod summary;
pub mod team;
pub mod world;

pub use config::{DEFAULT_PROJECTION_M, FleetConfig, HeadingMode};
pub use error::FleetError;
pub use fleet::{Fleet, FleetStatus, StatusHandle};
pub use summary::{FleetSummary, RobotSummary};
pub use team::{RobotStatus, Team, TeamParams};
pub use world::FleetWorld;
