//! Robot poses: [`RobotStates`] (published by the bridge from the pose source).

use iceoryx2::prelude::*;

use super::{Header, MAX_ROBOTS, bounded, bounded_mut, push_bounded, zeroable_message};
use crate::MsgError;

/// Bits of [`RobotState::flags`].
pub mod robot_flags {
    /// The robot has been heard from (telemetry or pose) within its timeout.
    pub const ALIVE: u16 = 1 << 0;
    /// The pose is older than the staleness limit; do not control on it.
    pub const STALE: u16 = 1 << 1;
    /// The robot takes part in the run (robots can be enabled and disabled at run time).
    pub const ENABLED: u16 = 1 << 2;
    /// [`super::RobotState::telemetry_seq`] is valid: the pose came from that Telemetry packet.
    pub const TELEMETRY_SEQ: u16 = 1 << 3;
}

/// The pose and velocity of one robot (56 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("dcm::v1::RobotState")]
pub struct RobotState {
    /// Robot id.
    pub id: u16,
    /// [`robot_flags`] bits.
    pub flags: u16,
    /// Header sequence number of the robot's Telemetry packet the pose came from, valid when
    /// [`robot_flags::TELEMETRY_SEQ`] is set (zero otherwise, e.g. no pose yet or a pose from
    /// another source). The controller echoes it in [`crate::WheelCommand::state_seq`].
    pub telemetry_seq: u32,
    /// x of the axle centre in the world frame (m).
    pub x: f64,
    /// y of the axle centre in the world frame (m).
    pub y: f64,
    /// Heading (rad, counter-clockwise from +x).
    pub theta: f64,
    /// Forward speed (m/s).
    pub v: f64,
    /// Turn rate (rad/s, counter-clockwise positive).
    pub w: f64,
    /// When the pose was measured (`CLOCK_MONOTONIC` ns).
    pub stamp_ns: u64,
}

impl RobotState {
    /// True when every bit of `flag` is set.
    pub fn has(&self, flag: u16) -> bool {
        self.flags & flag == flag
    }

    /// [`RobotState::telemetry_seq`] if [`robot_flags::TELEMETRY_SEQ`] is set.
    pub fn telemetry_seq(&self) -> Option<u32> {
        self.has(robot_flags::TELEMETRY_SEQ)
            .then_some(self.telemetry_seq)
    }
}

/// Poses of all robots at one instant (7200 bytes). Service [`crate::services::STATES`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dcm::v1::RobotStates")]
pub struct RobotStates {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Number of valid entries at the start of `robots`.
    pub count: u32,
    /// Padding, always zero.
    pub _reserved: u32,
    /// The robots; only the first `count` are valid.
    pub robots: [RobotState; MAX_ROBOTS],
}

zeroable_message!(RobotStates, "RobotStates");

impl RobotStates {
    /// The valid robots, or [`MsgError::CountOverflow`] if `count` exceeds [`MAX_ROBOTS`].
    pub fn as_slice(&self) -> Result<&[RobotState], MsgError> {
        bounded("RobotStates.count", self.count, &self.robots)
    }

    /// The valid robots, mutable.
    pub fn as_mut_slice(&mut self) -> Result<&mut [RobotState], MsgError> {
        bounded_mut("RobotStates.count", self.count, &mut self.robots)
    }

    /// Appends a robot; [`MsgError::Full`] when [`MAX_ROBOTS`] are present.
    pub fn push(&mut self, state: RobotState) -> Result<(), MsgError> {
        push_bounded(
            "RobotStates.robots",
            &mut self.count,
            &mut self.robots,
            state,
        )
    }

    /// Removes all robots (the array is left as it is).
    pub fn clear(&mut self) {
        self.count = 0;
    }

    /// The valid robot with this id, if any.
    pub fn find(&self, id: u16) -> Result<Option<&RobotState>, MsgError> {
        Ok(self.as_slice()?.iter().find(|r| r.id == id))
    }

    fn check_counts(&self) -> Result<(), MsgError> {
        self.as_slice().map(|_| ())
    }
}
