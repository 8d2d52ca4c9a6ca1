//! Start poses: the scenario's positions are control points; the axle is placed behind them.
//!
//! The DCM controller steers the point `p = axle + d (cos th, sin th)` (projection distance d,
//! 0.05 m) as a single integrator, and the scenario files (and `dcm-sim`) give those points.
//! So robot i's axle starts at `robots[i].start - d (cos th0, sin th0)`, and its control point
//! is exactly `robots[i].start` at t = 0.

use std::f64::consts::PI;

use dcm_core::Vec2;
use dcm_robot::Pose;
use dcm_world::scenario::Scenario;

use crate::config::HeadingMode;

/// The control point of a robot whose axle centre is at `pose`, with projection distance `d`.
pub fn control_point(pose: &Pose, d: f64) -> Vec2 {
    Vec2::new(pose.x + d * pose.theta.cos(), pose.y + d * pose.theta.sin())
}

/// The start heading of a robot going from `start` to `goal`, in (-pi, pi].
pub fn start_heading(start: Vec2, goal: Vec2, mode: HeadingMode) -> f64 {
    let to_goal = goal - start;
    match mode {
        HeadingMode::Goal if to_goal.norm() > 1e-9 => {
            let th = to_goal.y.atan2(to_goal.x);
            // atan2 may return -pi; the protocol's headings are in (-pi, pi].
            if th <= -PI { th + 2.0 * PI } else { th }
        }
        HeadingMode::Goal | HeadingMode::Zero => 0.0,
    }
}

/// Axle pose that puts the control point (projection `d`) at `point` with heading `theta`.
pub fn axle_pose_for(point: Vec2, theta: f64, d: f64) -> Pose {
    Pose {
        x: point.x - d * theta.cos(),
        y: point.y - d * theta.sin(),
        theta,
    }
}

/// Every robot's start axle pose, in scenario order.
pub fn start_poses(scenario: &Scenario, mode: HeadingMode, d: f64) -> Vec<Pose> {
    scenario
        .starts()
        .into_iter()
        .zip(scenario.goals())
        .map(|(s, g)| axle_pose_for(s, start_heading(s, g, mode), d))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn control_point_starts_at_the_scenario_start() {
        let s = Scenario::parse(
            "t.toml",
            "name = \"t\"\n[[robots]]\nstart = [1.0, 2.0]\ngoal = [1.0, 5.0]\n\
             [[robots]]\nstart = [-1.0, 0.0]\ngoal = [-1.0, 0.0]\n",
        )
        .unwrap();
        let poses = start_poses(&s, HeadingMode::Goal, 0.05);
        // Robot 0 faces +y (goal straight above): axle 5 cm below the start.
        assert!((poses[0].theta - FRAC_PI_2).abs() < 1e-12);
        assert!((poses[0].x - 1.0).abs() < 1e-12 && (poses[0].y - 1.95).abs() < 1e-12);
        // Robot 1's goal is its start: heading 0, axle 5 cm behind along -x.
        assert_eq!(poses[1].theta, 0.0);
        assert!((poses[1].x + 1.05).abs() < 1e-12 && poses[1].y.abs() < 1e-12);
        for (p, start) in poses.iter().zip(s.starts()) {
            assert!((control_point(p, 0.05) - start).norm() < 1e-12);
        }
        // Straight to -x (atan2 = -pi for y = -0.0) is reported as +pi.
        let back = start_heading(
            Vec2::new(0.0, 0.0),
            Vec2::new(-1.0, -0.0),
            HeadingMode::Goal,
        );
        assert_eq!(back, PI);
        let zero = start_poses(&s, HeadingMode::Zero, 0.05);
        assert_eq!(zero[0].theta, 0.0);
        assert!((zero[0].x - 0.95).abs() < 1e-12 && (zero[0].y - 2.0).abs() < 1e-12);
    }
}
