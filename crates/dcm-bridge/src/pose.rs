//! Where the robots' poses come from: the [`PoseSource`] trait and its telemetry implementation.
//!
//! In the simulated lab (`dcm-fleet`) the Telemetry pose is the robot's true axle pose in the
//! world frame, so [`TelemetryPose`] simply takes it. On real Khepera IVs the Telemetry pose is
//! odometry in each robot's own start frame and drifts; a lab then uses motion capture
//! (OptiTrack NatNet, Vicon, VRPN). A motion-capture source implements the same trait: it
//! reads its own stream in [`PoseSource::poll`] (called once per bridge loop iteration, must not
//! block) and ignores [`PoseSource::update`] (or uses it only for diagnostics), and its
//! [`PoseSource::pose`] returns the mocap pose with the mocap frame's receive time. Velocities
//! are taken from the robots' wheel speeds either way.

use std::collections::BTreeMap;

use dcm_wire::Telemetry;

/// A robot's pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// x of the axle centre (m).
    pub x: f64,
    /// y of the axle centre (m).
    pub y: f64,
    /// Heading (rad, counter-clockwise from +x).
    pub theta: f64,
    /// When the pose was measured (`CLOCK_MONOTONIC` ns on the base station).
    pub stamp_ns: u64,
    /// Header sequence number of the robot's Telemetry this pose was taken from; `None` for
    /// a pose from another source (motion capture). Published as
    /// `RobotState::telemetry_seq`, echoed back to the robot in its Commands.
    pub telemetry_seq: Option<u32>,
}

/// A source of robot poses for the bridge's `RobotStates`.
pub trait PoseSource {
    /// A robot's accepted Telemetry with header sequence number `seq`, received at
    /// `rx_time_ns` (`CLOCK_MONOTONIC` ns).
    fn update(&mut self, robot: u16, telemetry: &Telemetry, seq: u32, rx_time_ns: u64);

    /// The newest pose of `robot`, if there is one.
    fn pose(&self, robot: u16) -> Option<Pose>;

    /// Called once per loop iteration before the states are published: a source with its own
    /// input (motion capture) reads it here, without blocking. The default does nothing.
    fn poll(&mut self, _now_ns: u64) {}
}

/// Poses from the robots' own Telemetry (x, y, theta), stamped with the bridge's receive time.
#[derive(Debug, Clone, Default)]
pub struct TelemetryPose {
    poses: BTreeMap<u16, Pose>,
}

impl TelemetryPose {
    /// No poses yet.
    pub fn new() -> Self {
        Self::default()
    }
}

impl PoseSource for TelemetryPose {
    fn update(&mut self, robot: u16, telemetry: &Telemetry, seq: u32, rx_time_ns: u64) {
        let pose = Pose {
            x: f64::from(telemetry.x_m),
            y: f64::from(telemetry.y_m),
            theta: f64::from(telemetry.theta_rad),
            stamp_ns: rx_time_ns,
            telemetry_seq: Some(seq),
        };
        // dcm-wire rejects non-finite floats; keep the check so a future decoder change can
        // never put NaN into the controller's input.
        if pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite() {
            self.poses.insert(robot, pose);
        }
    }

    fn pose(&self, robot: u16) -> Option<Pose> {
        self.poses.get(&robot).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn telemetry_pose_takes_xy_theta_and_rx_time() {
        let mut p = TelemetryPose::new();
        assert_eq!(p.pose(3), None);
        let t = Telemetry {
            x_m: 1.5,
            y_m: -0.25,
            theta_rad: 0.5,
            ..Telemetry::default()
        };
        p.update(3, &t, 7, 42);
        assert_eq!(
            p.pose(3),
            Some(Pose {
                x: 1.5,
                y: -0.25,
                theta: 0.5,
                stamp_ns: 42,
                telemetry_seq: Some(7),
            })
        );
        assert_eq!(p.pose(2), None);
        // A newer report replaces it; non-finite values are ignored.
        let bad = Telemetry {
            x_m: f32::NAN,
            ..t.clone()
        };
        p.update(3, &bad, 8, 50);
        assert_eq!(
            p.pose(3).map(|q| (q.stamp_ns, q.telemetry_seq)),
            Some((42, Some(7)))
        );
        p.update(3, &t, 9, 60);
        assert_eq!(
            p.pose(3).map(|q| (q.stamp_ns, q.telemetry_seq)),
            Some((60, Some(9)))
        );
    }
}
