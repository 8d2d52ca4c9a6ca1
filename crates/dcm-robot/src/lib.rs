//! The dcm robot client: runs on each Khepera IV (or in simulation), receives Command packets
//! from the base station over UDP, drives the motors, stops them by itself when commands stop
//! arriving, and reports odometry and per-peer RSSI.
//!
//! * [`RobotBackend`]: the motor/sensor interface; [`SimBackend`] (unicycle kinematics) and,
//!   with feature `libkhepera`, `KheperaBackend`.
//! * [`CommandWatchdog`]: pure timeout logic with an injected clock.
//! * [`RobotNode`]: the protocol logic (decode, checks, watchdog, telemetry) without sockets.
//! * [`run`]: the UDP loop around a node, used by the `dcm-robot` binary and the tests.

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
pub use node::{NodeConfig, NodeStats, RobotNode};
pub use odometry::EncoderOdometry;
pub use runner::{RunConfig, RunError, run};
pub use saturate::saturate;
pub use sim::{Pose, RssiSource, SimBackend, SimConfig};
pub use watchdog::{CommandWatchdog, WatchdogAction};

/// Khepera IV axle length (distance between the wheels), metres (`KH4_WHEELS_DISTANCE`).
pub const KH4_AXLE_M: f64 = 0.1054;
/// Khepera IV speed unit, mm/s per unit (`KH4_SPEED_TO_MM_S`).
pub const KH4_SPEED_UNIT_MM_S: f64 = dcm_wire::SPEED_UNIT_MM_S;
/// Khepera IV encoder resolution, mm per pulse (`KH4_PULSE_TO_MM`).
pub const KH4_PULSE_TO_MM: f64 = 0.006781;
/// Wheel-speed units for about 1 m/s, the default speed limit.
pub const DEFAULT_MAX_WHEEL: i16 = 1475;
