//! Task places (the biased-rendezvous goals of the nominal controller). They start as the
//! scenario's and can change at run time through [`dcm_msgs::TaskPlaces`] or a SIGHUP
//! reload. A change is applied only as a whole: the count must equal the team size and every
//! coordinate must be finite, otherwise the current goals stay.

use dcm_core::Vec2;
use dcm_msgs::{MsgError, TaskPlaces};

/// Why new task places were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskReject {
    /// Not one place per robot.
    #[error("{got} task places for {want} robots")]
    Count {
        /// Places given.
        got: usize,
        /// Team size.
        want: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("task place {index} is not finite")]
    NonFinite {
        /// Its index.
        index: usize,
    },
    /// The message's count field is invalid.
    #[error("message: {0}")]
    Message(#[from] MsgError),
}

/// The current task place of every robot (team order), preallocated.
#[derive(Debug, Clone)]
pub struct Goals {
    goals: Vec<Vec2>,
}

impl Goals {
    /// Starts with `initial`.
    pub fn new(initial: &[Vec2]) -> Self {
        Self {
            goals: initial.to_vec(),
        }
    }

    /// The goals.
    pub fn as_slice(&self) -> &[Vec2] {
        &self.goals
    }

    /// Replaces every goal by `places` (`[x, y]` each), or refuses the whole change.
    pub fn apply(&mut self, places: &[[f64; 2]]) -> Result<(), TaskReject> {
        if places.len() != self.goals.len() {
            return Err(TaskReject::Count {
                got: places.len(),
                want: self.goals.len(),
            });
        }
        if let Some(index) = places
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(TaskReject::NonFinite { index });
        }
        for (g, p) in self.goals.iter_mut().zip(places) {
            *g = Vec2::new(p[0], p[1]);
        }
        Ok(())
    }

    /// [`Goals::apply`] for a received message.
    pub fn apply_message(&mut self, t: &TaskPlaces) -> Result<(), TaskReject> {
        self.apply(t.as_slice()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_msgs::Message;

    #[test]
    fn whole_change_or_nothing() {
        let start = [Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0)];
        let mut g = Goals::new(&start);
        let mut msg = TaskPlaces {
            header: dcm_msgs::Header::new(1, 1),
            count: 0,
            _reserved: 0,
            goals: [[0.0; 2]; dcm_msgs::MAX_ROBOTS],
        };
        msg.push([5.0, 6.0]).unwrap();
        assert_eq!(msg.validate(), Ok(()));
        assert_eq!(
            g.apply_message(&msg),
            Err(TaskReject::Count { got: 1, want: 2 })
        );
        msg.push([f64::NAN, 0.0]).unwrap();
        assert_eq!(
            g.apply_message(&msg),
            Err(TaskReject::NonFinite { index: 1 })
        );
        assert_eq!(g.as_slice(), &start);
        msg.goals[1] = [7.0, 8.0];
        assert_eq!(g.apply_message(&msg), Ok(()));
        assert_eq!(g.as_slice(), &[Vec2::new(5.0, 6.0), Vec2::new(7.0, 8.0)]);
        msg.count = 1000;
        assert!(matches!(g.apply_message(&msg), Err(TaskReject::Message(_))));
    }
}
