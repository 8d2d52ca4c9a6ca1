//! Task places: [`TaskPlaces`] (run-time change of each robot's goal).

use iceoryx2::prelude::*;

use super::{Header, MAX_ROBOTS, bounded, bounded_mut, push_bounded, zeroable_message};
use crate::MsgError;

/// The task place of every robot (2080 bytes): entry `k` is the goal of the `k`-th robot of the
/// run's robot list. Service [`crate::services::TASKS`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dcm::v1::TaskPlaces")]
pub struct TaskPlaces {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Number of valid entries at the start of `goals`.
    pub count: u32,
    /// Padding, always zero.
    pub _reserved: u32,
    /// Goals `[x, y]` in the world frame (m); only the first `count` are valid.
    pub goals: [[f64; 2]; MAX_ROBOTS],
}

zeroable_message!(TaskPlaces, "TaskPlaces");

impl TaskPlaces {
    /// The valid goals, or [`MsgError::CountOverflow`] if `count` exceeds [`MAX_ROBOTS`].
    pub fn as_slice(&self) -> Result<&[[f64; 2]], MsgError> {
        bounded("TaskPlaces.count", self.count, &self.goals)
    }

    /// The valid goals, mutable.
    pub fn as_mut_slice(&mut self) -> Result<&mut [[f64; 2]], MsgError> {
        bounded_mut("TaskPlaces.count", self.count, &mut self.goals)
    }

    /// Appends a goal; [`MsgError::Full`] when [`MAX_ROBOTS`] are present.
    pub fn push(&mut self, goal: [f64; 2]) -> Result<(), MsgError> {
        push_bounded("TaskPlaces.goals", &mut self.count, &mut self.goals, goal)
    }

    /// Removes all goals.
    pub fn clear(&mut self) {
        self.count = 0;
    }

    fn check_counts(&self) -> Result<(), MsgError> {
        self.as_slice().map(|_| ())
    }
}
