//! Planar pose and dead reckoning from wheel travel (exact arc integration).

use std::f64::consts::PI;

use dcm_robot_model::{KheperaIv, RobotModel};

/// A planar pose: position in metres, heading in radians in (-pi, pi].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians, counter-clockwise from +x, in (-pi, pi].
    pub theta: f64,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let t = a.rem_euclid(2.0 * PI);
    if t > PI { t - 2.0 * PI } else { t }
}

impl Pose {
    /// Moves along a circular arc of length `ds` (metres, forward positive) while turning by
    /// `dtheta` (radians): the exact motion of a unicycle with constant v and w.
    pub fn integrate(&mut self, ds: f64, dtheta: f64) {
        if dtheta.abs() < 1e-9 {
            let mid = self.theta + dtheta / 2.0;
            self.x += ds * mid.cos();
            self.y += ds * mid.sin();
        } else {
            let r = ds / dtheta;
            let th1 = self.theta + dtheta;
            self.x += r * (th1.sin() - self.theta.sin());
            self.y -= r * (th1.cos() - self.theta.cos());
        }
        self.theta = wrap_angle(self.theta + dtheta);
    }

    /// Advances by differential-drive wheel travel `left_m`, `right_m` with axle length `axle_m`.
    pub fn integrate_wheels(&mut self, left_m: f64, right_m: f64, axle_m: f64) {
        self.integrate((left_m + right_m) / 2.0, (right_m - left_m) / axle_m);
    }
}

/// Dead reckoning from absolute encoder counts (libkhepera `kh4_get_position`, pulses of
/// [`KheperaIv::PULSE_MM`] mm). Counter wrap-around is handled with wrapping differences.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EncoderOdometry {
    axle_m: f64,
    last: Option<(i32, i32)>,
    pose: Pose,
}

impl EncoderOdometry {
    /// Starts at the origin; the first update only records the counts.
    pub fn new(axle_m: f64) -> Self {
        Self {
            axle_m,
            last: None,
            pose: Pose::default(),
        }
    }

    /// Feeds the current encoder counts and returns the updated pose.
    pub fn update(&mut self, left: i32, right: i32) -> Pose {
        if let Some((l0, r0)) = self.last {
            let to_m = |d: i32| f64::from(d) * KheperaIv.pulse_mm() / 1000.0;
            let dl = to_m(left.wrapping_sub(l0));
            let dr = to_m(right.wrapping_sub(r0));
            self.pose.integrate_wheels(dl, dr, self.axle_m);
        }
        self.last = Some((left, right));
        self.pose
    }

    /// The current pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.1 + 4.0 * PI) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn encoder_straight_and_wrapping_counts() {
        let mut o = EncoderOdometry::new(KheperaIv::AXLE_M);
        o.update(i32::MAX - 10, i32::MAX - 10);
        // 1000 pulses on each wheel across the i32 wrap = 6.781 mm straight ahead.
        let p = o.update(
            (i32::MAX - 10).wrapping_add(1000),
            (i32::MAX - 10).wrapping_add(1000),
        );
        assert!((p.x - 0.006781).abs() < 1e-12, "{p:?}");
        assert!(p.y.abs() < 1e-12 && p.theta.abs() < 1e-12);
    }

    #[test]
    fn encoder_spin_in_place() {
        let mut o = EncoderOdometry::new(KheperaIv::AXLE_M);
        o.update(0, 0);
        // Quarter turn on the spot: each wheel travels an arc of (pi/2) * (axle / 2).
        let arc_m = (PI / 2.0) * KheperaIv::AXLE_M / 2.0;
        let pulses = (arc_m * 1000.0 / KheperaIv::PULSE_MM).round() as i32;
        let p = o.update(-pulses, pulses);
        assert!((p.theta - PI / 2.0).abs() < 1e-3, "{p:?}");
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
    }
}
