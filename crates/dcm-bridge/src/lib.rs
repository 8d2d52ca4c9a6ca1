//! `dcm-bridge`: the base-station process that talks to the robots.
//!
//! One UDP socket (`bridge.listen`) carries the dcm wire protocol (`docs/PROTOCOL.md`) to and
//! from every robot; iceoryx2 shared memory carries the results to the controller and ingest.
//!
//! * Robots -> IPC: every datagram is checked ([`RobotTable`]: source address and robot id must
//!   match the site, decode, kind, sequence), counted, passed through the plausibility gate
//!   ([`gate::TelemetryGate`]: implausible poses and RSSI readings are dropped and counted per
//!   robot and reason), and turned into `RobotStates` ([`convert::fill_states`], poses from a
//!   [`PoseSource`]) and `RssiBatch` messages ([`convert::rssi_samples`], [`RssiBatcher`]).
//! * IPC -> robots: the newest `WheelCommands` goes through the [`CommandGate`]; fresh Normal
//!   commands become Command packets, anything else (none yet, older than
//!   `bridge.command_timeout_ms`, FallbackStop / ShutdownStop, invalid) becomes a Stop to every
//!   robot. This is what stops the robots within the timeout (plus one loop period) when the
//!   controller dies or stalls.
//! * Heartbeats at 5 Hz, a summary line per second, SIGHUP reloads of the run-time-safe
//!   settings, Stops on shutdown ([`Bridge`]).
//!
//! The decision logic is pure and tested without sockets; [`Bridge`] is the thin loop.

#![warn(missing_docs)]

pub mod batch;
pub mod bridge;
pub mod convert;
pub mod counters;
pub mod error;
pub mod gate;
pub mod ipc;
pub mod net;
pub mod outbound;
pub mod pose;
pub mod robots;
pub mod settings;

pub use batch::{BatchStats, RssiBatcher};
pub use bridge::Bridge;
pub use counters::BridgeCounters;
/// The shutdown/reload lifecycle shared by the dcm daemons (from `dcm-daemon`).
pub use dcm_daemon::{DaemonLifecycle, FlagLifecycle, Lifecycle};
pub use error::BridgeError;
pub use gate::{CommandGate, GateDecision, RobotAction, StopCause};
pub use pose::{Pose, PoseSource, TelemetryPose};
pub use robots::{DropReason, Ingress, RobotSlot, RobotTable};
pub use settings::{BridgeSettings, ReloadPlan, SettingsError};
