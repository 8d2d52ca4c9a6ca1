//! The dcm robot client: runs on each Khepera IV (or in simulation), receives Command packets
//! from the base station over UDP, drives the motors, stops them by itself when commands stop
//! arriving, and reports odometry and per-peer RSSI.
//!
//! * [`RobotBackend`]: the motor/sensor interface; [`SimBackend`] (unicycle kinematics) and,
//!   with feature `libkhepera`, `KheperaBackend`.
//! * [`CommandWatchdog`]: pure timeout logic with an injected clock.
//! * [`RobotNode`]: the protocol logic (decode, checks, watchdog, telemetry) without sockets.
//! * [`run`]: the UDP loop around a node, used by the `dcm-robot` binary and the tests.

#![warn(missing_docs)]

mod backend;
pub mod iw;
#[cfg(feature = "libkhepera")]
mod khepera;
mod node;
mod odometry;
mod runner;
mod saturate;
mod sim;
mod watchdog;

pub use backend::{BackendError, Odometry, RobotBackend, SharedBackend};
#[cfg(feature = "libkhepera")]
pub use khepera::KheperaBackend;
pub use node::{ECHO_HISTORY, NodeConfig, NodeStats, RobotNode};
pub use odometry::EncoderOdometry;
pub use runner::{RunConfig, RunError, run, run_node};
pub use saturate::saturate;
pub use sim::{Pose, RssiSource, SimBackend, SimConfig};
pub use watchdog::{CommandWatchdog, WatchdogAction};

/// The robot this client drives: its constants (axle, speed unit, encoder resolution, default
/// wheel-speed limit) are [`KheperaIv`]'s.
pub use dcm_robot_model::{KheperaIv, RobotModel};
