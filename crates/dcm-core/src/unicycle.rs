//! Single integrator -> unicycle -> Khepera IV wheel speeds.
//!
//! The method controls the point p = (x + d cos th, y + d sin th) a projection distance d
//! ahead of the axle as a single integrator (Robotarium's `create_si_to_uni_mapping`):
//! v = cos th u_x + sin th u_y, w = (-sin th u_x + cos th u_y) / d. Wheel speeds are
//! v_R = v + w L/2, v_L = v - w L/2, in the robot's wheel-speed units, and are saturated by
//! scaling both wheels together so the direction of motion is kept. The robot's constants
//! (L, the unit, d, the speed limit) come from its [`RobotModel`] ([`KheperaIv`] by default).

use crate::Vec2;
use dcm_robot_model::{KheperaIv, RobotModel};
use serde::Deserialize;

/// The robot's drive constants and the mapping's settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveParams {
    /// Projection distance d (m), [`RobotModel::projection_m`].
    pub projection: f64,
    /// Wheel distance L (m), [`RobotModel::axle_m`].
    pub axle: f64,
    /// Wheel speed of one wheel-speed unit (m/s), [`RobotModel::wheel_unit_m_s`].
    pub unit_speed: f64,
    /// Largest wheel speed commanded (m/s), [`RobotModel::command_wheel_speed_m_s`].
    pub max_wheel_speed: f64,
}

impl DriveParams {
    /// The constants of robot type `model`.
    pub fn for_model(model: &dyn RobotModel) -> Self {
        Self {
            projection: model.projection_m(),
            axle: model.axle_m(),
            unit_speed: model.wheel_unit_m_s(),
            max_wheel_speed: model.command_wheel_speed_m_s(),
        }
    }
}

impl Default for DriveParams {
    /// The Khepera IV's ([`KheperaIv`]).
    fn default() -> Self {
        Self::for_model(&KheperaIv)
    }
}

/// A planar pose (x, y, heading).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose {
    /// Axle centre (m).
    pub pos: Vec2,
    /// Heading (rad).
    pub theta: f64,
}

impl Pose {
    /// The controlled point p ahead of the axle.
    pub fn control_point(&self, d: f64) -> Vec2 {
        self.pos + d * Vec2::new(self.theta.cos(), self.theta.sin())
    }
}

/// Wheel speeds in the robot's wheel-speed units (Khepera IV: `kh4_set_speed(left, right)`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WheelCommand {
    /// Left wheel.
    pub left: i16,
    /// Right wheel.
    pub right: i16,
}

/// (v, w) from the single-integrator velocity u of the control point.
pub fn si_to_unicycle(u: Vec2, theta: f64, d: f64) -> (f64, f64) {
    let (s, c) = theta.sin_cos();
    (c * u.x + s * u.y, (-s * u.x + c * u.y) / d)
}

/// The control point's velocity from (v, w) (the mapping's inverse).
pub fn unicycle_to_si(v: f64, w: f64, theta: f64, d: f64) -> Vec2 {
    let (s, c) = theta.sin_cos();
    Vec2::new(v * c - d * w * s, v * s + d * w * c)
}

/// Wheel speeds (m/s) for (v, w), scaled together so neither exceeds the limit.
pub fn wheel_speeds(v: f64, w: f64, p: &DriveParams) -> (f64, f64) {
    let (l, r) = (v - 0.5 * w * p.axle, v + 0.5 * w * p.axle);
    let m = l.abs().max(r.abs());
    if m > p.max_wheel_speed && m > 0.0 {
        let k = p.max_wheel_speed / m;
        (l * k, r * k)
    } else {
        (l, r)
    }
}

/// (v, w) from wheel speeds (m/s).
pub fn unicycle_from_wheels(left: f64, right: f64, axle: f64) -> (f64, f64) {
    (0.5 * (left + right), (right - left) / axle)
}

/// The Khepera command for control-point velocity u at heading theta. Non-finite input
/// gives a stop.
pub fn wheel_command(u: Vec2, theta: f64, p: &DriveParams) -> WheelCommand {
    if !(u.x.is_finite() && u.y.is_finite() && theta.is_finite()) {
        return WheelCommand::default();
    }
    let (v, w) = si_to_unicycle(u, theta, p.projection);
    let (l, r) = wheel_speeds(v, w, p);
    let to_units = |s: f64| (s / p.unit_speed).round().clamp(-32767.0, 32767.0) as i16;
    WheelCommand {
        left: to_units(l),
        right: to_units(r),
    }
}

/// Integrates unicycle kinematics exactly over dt for constant wheel speeds (m/s).
pub fn integrate(pose: Pose, left: f64, right: f64, axle: f64, dt: f64) -> Pose {
    let (v, w) = unicycle_from_wheels(left, right, axle);
    let th = pose.theta;
    let (pos, theta) = if w.abs() < 1e-9 {
        (pose.pos + v * dt * Vec2::new(th.cos(), th.sin()), th)
    } else {
        let th2 = th + w * dt;
        let r = v / w;
        (
            pose.pos + r * Vec2::new(th2.sin() - th.sin(), th.cos() - th2.cos()),
            th2,
        )
    };
    Pose {
        pos,
        theta: wrap_angle(theta),
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn mapping_round_trips(ux in -0.3f64..0.3, uy in -0.3f64..0.3, th in -3.1f64..3.1) {
            let u = Vec2::new(ux, uy);
            let (v, w) = si_to_unicycle(u, th, 0.05);
            prop_assert!((unicycle_to_si(v, w, th, 0.05) - u).norm() < 1e-12);
        }

        #[test]
        fn saturation_keeps_direction(v in -2.0f64..2.0, w in -20.0f64..20.0) {
            let p = DriveParams::default();
            let (l, r) = wheel_speeds(v, w, &p);
            prop_assert!(l.abs() <= p.max_wheel_speed + 1e-12 && r.abs() <= p.max_wheel_speed + 1e-12);
            let (l0, r0) = (v - 0.5 * w * p.axle, v + 0.5 * w * p.axle);
            // Same ratio: l * r0 == r * l0.
            prop_assert!((l * r0 - r * l0).abs() < 1e-9);
        }

        #[test]
        fn control_point_moves_with_u(ux in -0.15f64..0.15, uy in -0.15f64..0.15, th in -3.1f64..3.1) {
            // Unsaturated: over a short dt the control point moves by u dt (first order).
            let p = DriveParams { max_wheel_speed: 10.0, ..DriveParams::default() };
            let u = Vec2::new(ux, uy);
            let (v, w) = si_to_unicycle(u, th, p.projection);
            let (l, r) = wheel_speeds(v, w, &p);
            let pose = Pose { pos: Vec2::new(0.3, -0.2), theta: th };
            let dt = 1e-4;
            let next = integrate(pose, l, r, p.axle, dt);
            let moved = (next.control_point(p.projection) - pose.control_point(p.projection)) / dt;
            prop_assert!((moved - u).norm() < 1e-3, "{moved:?} vs {u:?}");
        }
    }

    #[test]
    fn defaults_are_the_khepera_model() {
        let (p, k) = (DriveParams::default(), KheperaIv);
        assert_eq!(p.projection, 0.05);
        assert_eq!(p.axle, 0.1054);
        assert_eq!(p.max_wheel_speed, 0.25);
        assert_eq!(p.unit_speed, k.wheel_unit_m_s());
        // Straight ahead at the speed of u units: both wheels get exactly u units, the units
        // the robot model (and so the messages and the wire) read back as that speed.
        let p = DriveParams {
            max_wheel_speed: k.max_wheel_speed_m_s(),
            ..p
        };
        for u in -k.max_wheel_units()..=k.max_wheel_units() {
            let c = wheel_command(Vec2::new(k.m_s_from_units(u), 0.0), 0.0, &p);
            assert_eq!(c, WheelCommand { left: u, right: u }, "{u}");
        }
    }

    #[test]
    fn khepera_units() {
        let p = DriveParams::default();
        // Straight ahead at 0.1 m/s: both wheels 100 / 0.6781 = 147 units.
        let c = wheel_command(Vec2::new(0.1, 0.0), 0.0, &p);
        assert_eq!(
            c,
            WheelCommand {
                left: 147,
                right: 147
            }
        );
        assert_eq!(
            wheel_command(Vec2::new(f64::NAN, 0.0), 0.0, &p),
            WheelCommand::default()
        );
    }
}
