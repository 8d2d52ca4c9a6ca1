//! Controller health: [`ControllerStatus`] (published by the controller every tick).

use iceoryx2::prelude::*;

use super::{Header, MAX_ROBOTS, bounded, push_bounded, zeroable_message};
use crate::MsgError;

/// How the controller's last step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StepOutcome {
    /// The QP was solved and its command sent.
    Solved = 0,
    /// The QP failed but a recovery (e.g. relaxed re-solve) produced a command.
    Recovered = 1,
    /// No safe command: all robots were told to stop.
    FallbackStop = 2,
    /// Inputs missing or stale (no states or no model yet): all robots were told to stop.
    NoInput = 3,
    /// The controller is shutting down.
    Shutdown = 4,
}

impl TryFrom<u32> for StepOutcome {
    type Error = MsgError;

    fn try_from(value: u32) -> Result<Self, MsgError> {
        match value {
            0 => Ok(Self::Solved),
            1 => Ok(Self::Recovered),
            2 => Ok(Self::FallbackStop),
            3 => Ok(Self::NoInput),
            4 => Ok(Self::Shutdown),
            _ => Err(MsgError::UnknownValue {
                field: "ControllerStatus.outcome",
                value,
            }),
        }
    }
}

/// Controller counters, its current spanning tree with h per link, and what the tick used
/// (896 bytes).
/// Service [`crate::services::STATUS`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dcm::v1::ControllerStatus")]
pub struct ControllerStatus {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Control ticks since start.
    pub tick: u64,
    /// Ticks whose step overran its deadline.
    pub deadline_misses: u64,
    /// QP solves that failed.
    pub qp_failures: u64,
    /// Failed solves that a recovery turned into a command.
    pub recoveries: u64,
    /// `header.seq` of the model snapshot used in the last step (0: none yet).
    pub model_seq: u64,
    /// Age of that model at the last step (ms, saturated).
    pub model_age_ms: u32,
    /// Number of valid edges at the start of `tree`.
    pub tree_count: u32,
    /// Edges `[i, j]` (robot ids) of the spanning tree used in the last step.
    pub tree: [[u16; 2]; MAX_ROBOTS],
    /// Duration of the last step (us, saturated).
    pub last_step_us: u32,
    /// A [`StepOutcome`] as `u32`; read it with [`ControllerStatus::outcome`].
    pub outcome: u32,
    /// The tick's clock (`CLOCK_MONOTONIC` ns): the time the step ran at.
    pub now_ns: u64,
    /// `header.seq` of the robot states the tick used (0: none).
    pub states_seq: u64,
    /// (1/N) sum ||u_i - u_ref_i||^2 of the commands sent (NaN: the team was stopped).
    pub perturbation: f64,
    /// Smallest h over both directions of the tree's links (dB; NaN: no tree).
    pub min_tree_h: f64,
    /// The recovery slack of the QP (0 when the hard QP was solved).
    pub slack: f64,
    /// `[h(i -> j), h(j -> i)]` of each edge of `tree` (dB), same order.
    pub tree_h: [[f32; 2]; MAX_ROBOTS],
    /// [`status_flags`] bits.
    pub flags: u32,
    /// Points of the model used.
    pub gp_size: u32,
    /// `header.seq` of the newest RSSI batch the controller had drained when the tick ran
    /// (0: none yet). With [`ControllerStatus::rssi_batches`] it pins the readings input of
    /// the tick, so a replay feeds exactly the batches the tick had read.
    pub rssi_seq: u64,
    /// RSSI batches drained since start, up to and including this tick's poll.
    pub rssi_batches: u64,
}

/// Bits of [`ControllerStatus::flags`].
pub mod status_flags {
    /// The warm-up holds the task.
    pub const WARMING_UP: u32 = 1 << 0;
    /// The task is held for a tree link that is not certified.
    pub const TASK_HELD: u32 = 1 << 1;
    /// The tick's work overran its deadline: the team was stopped.
    pub const DEADLINE_OVERRUN: u32 = 1 << 2;
    /// The tick's QP stopped at its time limit (or iteration cap): the team was stopped.
    pub const QP_TIME_LIMIT: u32 = 1 << 3;
}

zeroable_message!(ControllerStatus, "ControllerStatus");

impl ControllerStatus {
    /// The valid tree edges, or [`MsgError::CountOverflow`] if `tree_count` exceeds
    /// [`MAX_ROBOTS`].
    pub fn tree(&self) -> Result<&[[u16; 2]], MsgError> {
        bounded("ControllerStatus.tree_count", self.tree_count, &self.tree)
    }

    /// Appends a tree edge; [`MsgError::Full`] when [`MAX_ROBOTS`] are present.
    pub fn push_edge(&mut self, edge: [u16; 2]) -> Result<(), MsgError> {
        push_bounded(
            "ControllerStatus.tree",
            &mut self.tree_count,
            &mut self.tree,
            edge,
        )
    }

    /// The decoded outcome, or [`MsgError::UnknownValue`].
    pub fn outcome(&self) -> Result<StepOutcome, MsgError> {
        StepOutcome::try_from(self.outcome)
    }

    /// Sets the outcome.
    pub fn set_outcome(&mut self, outcome: StepOutcome) {
        self.outcome = outcome as u32;
    }

    fn check_counts(&self) -> Result<(), MsgError> {
        self.outcome()?;
        self.tree().map(|_| ())
    }
}
