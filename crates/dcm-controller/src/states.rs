//! Robot poses for one tick: every robot of the team must be present, ALIVE, not flagged
//! STALE, finite and younger than `max_state_age_ms`; otherwise the tick stops the team.
//!
//! The method's robot position x_i is the **control point** p = axle + d (cos th, sin th) of
//! the single-integrator-to-unicycle mapping (`Pose::control_point`), which is also where
//! ingest places the GP inputs.
//!
//! The `ENABLED` flag is not consulted: the team is fixed at start-up (changing it needs a
//! restart), and a robot that stops reporting is caught by ALIVE and the age check.

use dcm_core::unicycle::Pose;
use dcm_msgs::{RobotState, robot_flags};

/// Why the states of a tick cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateFault {
    /// No `RobotStates` message has arrived yet.
    NoStates,
    /// The robot is not in the newest message.
    Missing {
        /// Robot id.
        id: u16,
    },
    /// The robot is not flagged ALIVE.
    NotAlive {
        /// Robot id.
        id: u16,
    },
    /// The bridge flagged the pose STALE.
    FlaggedStale {
        /// Robot id.
        id: u16,
    },
    /// The pose is older than `max_state_age_ms`.
    TooOld {
        /// Robot id.
        id: u16,
        /// Its age (ms, saturated).
        age_ms: u64,
    },
    /// A pose coordinate is not finite.
    NonFinite {
        /// Robot id.
        id: u16,
    },
}

impl StateFault {
    /// A short stable name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            StateFault::NoStates => "no_states",
            StateFault::Missing { .. } => "missing",
            StateFault::NotAlive { .. } => "not_alive",
            StateFault::FlaggedStale { .. } => "flagged_stale",
            StateFault::TooOld { .. } => "too_old",
            StateFault::NonFinite { .. } => "non_finite",
        }
    }
}

impl core::fmt::Display for StateFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StateFault::NoStates => write!(f, "no robot states received yet"),
            StateFault::Missing { id } => write!(f, "robot {id} missing from the states"),
            StateFault::NotAlive { id } => write!(f, "robot {id} not alive"),
            StateFault::FlaggedStale { id } => write!(f, "robot {id} flagged stale"),
            StateFault::TooOld { id, age_ms } => write!(f, "robot {id} pose is {age_ms} ms old"),
            StateFault::NonFinite { id } => write!(f, "robot {id} pose is not finite"),
        }
    }
}

/// The state of robot `id` in `states` (first match).
fn find(states: &[RobotState], id: u16) -> Option<&RobotState> {
    states.iter().find(|r| r.id == id)
}

/// Robot `id`'s usable state in `states`: its stamp and pose, its age at `now_ns` (a stamp
/// from the future has age 0) and its Telemetry sequence number
/// ([`RobotState::telemetry_seq`]), or why it cannot be used.
fn usable(
    states: &[RobotState],
    id: u16,
    now_ns: u64,
    max_age_ns: u64,
) -> Result<(u64, Pose, u64, Option<u32>), StateFault> {
    let r = find(states, id).ok_or(StateFault::Missing { id })?;
    if !r.has(robot_flags::ALIVE) {
        return Err(StateFault::NotAlive { id });
    }
    if r.has(robot_flags::STALE) {
        return Err(StateFault::FlaggedStale { id });
    }
    let age = dcm_msgs::age_ns(r.stamp_ns, now_ns);
    if age > max_age_ns {
        return Err(StateFault::TooOld {
            id,
            age_ms: age / 1_000_000,
        });
    }
    if !(r.x.is_finite() && r.y.is_finite() && r.theta.is_finite()) {
        return Err(StateFault::NonFinite { id });
    }
    let pose = Pose {
        pos: dcm_core::Vec2::new(r.x, r.y),
        theta: r.theta,
    };
    Ok((r.stamp_ns, pose, age, r.telemetry_seq()))
}

/// Writes the axle pose of every team robot (`ids` order) to `poses` and returns the age
/// (ns) of the oldest one, or reports the first robot whose state cannot be used. `now_ns`
/// and the stamps are `CLOCK_MONOTONIC`; a stamp from the future has age 0.
pub fn gather(
    ids: &[u16],
    states: Option<&[RobotState]>,
    now_ns: u64,
    max_age_ns: u64,
    poses: &mut [Pose],
) -> Result<u64, StateFault> {
    let states = states.ok_or(StateFault::NoStates)?;
    let mut oldest = 0;
    for (&id, pose) in ids.iter().zip(poses.iter_mut()) {
        let (_, p, age, _) = usable(states, id, now_ns, max_age_ns)?;
        *pose = p;
        oldest = oldest.max(age);
    }
    Ok(oldest)
}

/// The last usable state of a robot: its stamp (ns) and pose.
pub type LastSeen = Option<(u64, Pose)>;

/// [`gather`] with graceful degradation: a robot whose state cannot be used now but that was
/// seen before is *absent* (`active[i] = false`): its pose is its last one and `age_ns[i]`
/// how long ago that was. Updates `last` with every usable state. `seqs[i]` is the Telemetry
/// sequence number of robot i's state used now ([`RobotState::telemetry_seq`]), `None` for an
/// absent robot (its last pose is not a state of this tick) or a state without one; the
/// controller echoes it in the robot's command. Returns the age of the
/// oldest active robot's pose. Fails (the team stops) when there is no message at all, when
/// a robot that was never seen is unusable, or when fewer than two robots (of a team of two
/// or more) are left.
#[allow(clippy::too_many_arguments)]
pub fn gather_team(
    ids: &[u16],
    states: Option<&[RobotState]>,
    now_ns: u64,
    max_age_ns: u64,
    last: &mut [LastSeen],
    poses: &mut [Pose],
    active: &mut [bool],
    age_ns: &mut [u64],
    seqs: &mut [Option<u32>],
) -> Result<u64, StateFault> {
    let states = states.ok_or(StateFault::NoStates)?;
    let mut oldest = 0;
    let mut first_fault = None;
    let mut present = 0;
    for (k, &id) in ids.iter().enumerate() {
        let seq = seqs.get_mut(k);
        match usable(states, id, now_ns, max_age_ns) {
            Ok((stamp, pose, age, tel_seq)) => {
                if let Some(s) = seq {
                    *s = tel_seq;
                }
                poses[k] = pose;
                active[k] = true;
                age_ns[k] = age;
                oldest = oldest.max(age);
                present += 1;
                last[k] = Some((stamp, pose));
            }
            Err(fault) => match last[k] {
                Some((stamp, p)) => {
                    if let Some(s) = seq {
                        *s = None;
                    }
                    poses[k] = p;
                    active[k] = false;
                    age_ns[k] = dcm_msgs::age_ns(stamp, now_ns);
                    first_fault.get_or_insert(fault);
                }
                None => return Err(fault),
            },
        }
    }
    if ids.len() >= 2 && present < 2 {
        return Err(first_fault.unwrap_or(StateFault::NoStates));
    }
    Ok(oldest)
}

/// How many team robots are flagged ALIVE in `states`.
pub fn count_alive(ids: &[u16], states: Option<&[RobotState]>) -> usize {
    let Some(states) = states else {
        return 0;
    };
    ids.iter()
        .filter(|&&id| find(states, id).is_some_and(|r| r.has(robot_flags::ALIVE)))
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(id: u16, stamp_ns: u64) -> RobotState {
        RobotState {
            id,
            flags: robot_flags::ALIVE | robot_flags::ENABLED,
            telemetry_seq: 0,
            x: f64::from(id),
            y: 2.0,
            theta: 0.5,
            v: 0.0,
            w: 0.0,
            stamp_ns,
        }
    }

    #[test]
    fn every_rule_stops_and_fresh_states_pass() {
        let ids = [0u16, 1, 2];
        let now = 10_000_000_000;
        let age = 200_000_000;
        let mut poses = [Pose::default(); 3];
        // In any order, fresh: ok.
        let ok = [state(2, now), state(0, now - age), state(1, now + 5)];
        assert_eq!(gather(&ids, Some(&ok), now, age, &mut poses), Ok(age));
        assert_eq!(poses[2].pos, dcm_core::Vec2::new(2.0, 2.0));
        assert_eq!(poses[0].theta, 0.5);
        assert_eq!(count_alive(&ids, Some(&ok)), 3);

        assert_eq!(
            gather(&ids, None, now, age, &mut poses),
            Err(StateFault::NoStates)
        );
        let missing = [state(0, now), state(2, now)];
        assert_eq!(
            gather(&ids, Some(&missing), now, age, &mut poses),
            Err(StateFault::Missing { id: 1 })
        );
        let mut dead = ok;
        dead[1].flags = robot_flags::ENABLED;
        assert_eq!(
            gather(&ids, Some(&dead), now, age, &mut poses),
            Err(StateFault::NotAlive { id: 0 })
        );
        assert_eq!(count_alive(&ids, Some(&dead)), 2);
        let mut flagged = ok;
        flagged[0].flags |= robot_flags::STALE;
        assert_eq!(
            gather(&ids, Some(&flagged), now, age, &mut poses),
            Err(StateFault::FlaggedStale { id: 2 })
        );
        let mut old = ok;
        old[1].stamp_ns = now - age - 1_000_000;
        assert_eq!(
            gather(&ids, Some(&old), now, age, &mut poses),
            Err(StateFault::TooOld { id: 0, age_ms: 201 })
        );
        let mut nan = ok;
        nan[2].theta = f64::NAN;
        assert_eq!(
            gather(&ids, Some(&nan), now, age, &mut poses),
            Err(StateFault::NonFinite { id: 1 })
        );
    }
}
