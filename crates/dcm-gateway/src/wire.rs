//! The gateway's key expressions (`dcm/<ipc_prefix>/<leaf>`) and their JSON messages
//! (`docs/PROTOCOL.md`, "Zenoh gateway").
//!
//! | leaf | direction | message |
//! |---|---|---|
//! | [`STATUS`] | gateway -> remote | [`RemoteStatus`], every controller tick |
//! | [`TELEMETRY`] | gateway -> remote | [`dcm_record::topics::States`], at `--telemetry-hz` |
//! | [`READINGS`] | gateway -> remote | [`dcm_record::topics::Readings`], every RSSI batch |
//! | [`TASK_PLACES`] | gateway -> remote | [`dcm_record::topics::Tasks`], once per new places |
//! | [`TASKS_SET`] | remote -> gateway | [`crate::operator::SignedRequest`] of a [`TaskRequest`] |
//! | [`TASKS_ACK`] | gateway -> remote | [`TaskAck`] |
//!
//! The wheel commands are never on Zenoh: the robots' command path stays on the base station.

use dcm_msgs::{ControllerStatus, Message};
use serde::{Deserialize, Serialize};

/// The controller's status, every tick.
pub const STATUS: &str = "status";
/// The robots' states, at the gateway's telemetry rate.
pub const TELEMETRY: &str = "telemetry";
/// The RSSI batches.
pub const READINGS: &str = "readings";
/// The task places in use (a new message per new places).
pub const TASK_PLACES: &str = "tasks/places";
/// Task requests (signed).
pub const TASKS_SET: &str = "tasks/set";
/// Answers to task requests.
pub const TASKS_ACK: &str = "tasks/ack";

/// A finite value, or `None` (JSON has no NaN or infinity).
fn fin(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The controller's status as published on Zenoh: everything the monitor's topics need.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemoteStatus {
    /// The controller's publish stamp (`CLOCK_MONOTONIC` ns of the base station).
    pub stamp_ns: u64,
    /// The tick.
    pub tick: u64,
    /// `StepOutcome` as its number.
    pub outcome: u32,
    /// The snapshot in use.
    pub model_seq: u64,
    /// The tick's duration (us).
    pub last_step_us: u32,
    /// The task's perturbation.
    pub perturbation: Option<f64>,
    /// The tree's smallest h (dB).
    pub min_tree_h: Option<f64>,
    /// The tree's edges (robot ids).
    pub tree: Vec<[u16; 2]>,
    /// The tick's time (ns, the controller's clock; the status's `now_ns`).
    #[serde(default)]
    pub now_ns: u64,
    /// h of each tree edge, both directions (dB).
    #[serde(default)]
    pub tree_h: Vec<[Option<f64>; 2]>,
    /// The QP's slack.
    #[serde(default)]
    pub slack: Option<f64>,
    /// The GP's active points.
    #[serde(default)]
    pub gp_size: u32,
    /// `status_flags`.
    #[serde(default)]
    pub flags: u32,
    /// The robot states message the tick used.
    #[serde(default)]
    pub states_seq: u64,
    /// The newest RSSI batch the tick had drained (`ControllerStatus::rssi_seq`).
    #[serde(default)]
    pub rssi_seq: u64,
    /// RSSI batches drained since start (`ControllerStatus::rssi_batches`).
    #[serde(default)]
    pub rssi_batches: u64,
}

impl RemoteStatus {
    /// The status of a controller status message; `None` if its tree is malformed.
    pub fn of(s: &ControllerStatus) -> Option<Self> {
        let tree = s.tree().ok()?.to_vec();
        let tree_h = s
            .tree_h
            .iter()
            .take(tree.len())
            .map(|h| [fin(f64::from(h[0])), fin(f64::from(h[1]))])
            .collect();
        Some(Self {
            stamp_ns: s.header().stamp_ns,
            tick: s.tick,
            outcome: s.outcome,
            model_seq: s.model_seq,
            last_step_us: s.last_step_us,
            perturbation: fin(s.perturbation),
            min_tree_h: fin(s.min_tree_h),
            tree,
            now_ns: s.now_ns,
            tree_h,
            slack: fin(s.slack),
            gp_size: s.gp_size,
            flags: s.flags,
            states_seq: s.states_seq,
            rssi_seq: s.rssi_seq,
            rssi_batches: s.rssi_batches,
        })
    }
}

/// A task request: one place per robot, in the team's order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRequest {
    /// The requester's id for the answer.
    pub id: u64,
    /// Places (m).
    pub places: Vec<[f64; 2]>,
}

/// The answer to a task request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskAck {
    /// The request's id (0 when it could not be read).
    pub id: u64,
    /// The places were published on the stack's task service.
    pub accepted: bool,
    /// Why not (empty when accepted).
    pub reason: String,
}
