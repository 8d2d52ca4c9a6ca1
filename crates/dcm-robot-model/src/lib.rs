//! The robot a dcm stack drives, written down once.
//!
//! Every crate that needs a robot constant (the controller's wheel mapping in `dcm-core`, the
//! bridge's telemetry conversion, the robot client and its simulator, the wire protocol's and
//! the IPC messages' wheel-speed unit) takes it from here:
//!
//! - [`RobotModel`]: what a robot type provides — its name, axle length, the unit of its motor
//!   interface's wheel speeds, its speed limits, the control-point projection distance and the
//!   encoder resolution — plus the unit conversions derived from them;
//! - [`KheperaIv`]: K-Team's Khepera IV, the robot of the DCM paper and of this stack. Its
//!   constants are also `pub const`s ([`KheperaIv::AXLE_M`], ...) for constant contexts.
//!
//! A second robot type is a second unit struct (or a struct read from a file) implementing
//! [`RobotModel`]; the wire protocol's and the messages' wheel speeds are then in that robot's
//! units.
//!
//! Sources: libkhepera's `kb_khepera4.h` (`KH4_WHEELS_DISTANCE`, `KH4_SPEED_TO_MM_S`,
//! `KH4_PULSE_TO_MM`) and Robotarium's `create_si_to_uni_mapping` (projection distance).

#![warn(missing_docs)]

/// What a differential-drive robot type provides to the stack.
///
/// Wheel speeds cross the wire and the IPC messages as `i16` in the robot's own units
/// ([`RobotModel::wheel_unit_mm_s`]); the conversions below are the only ones the stack uses.
pub trait RobotModel {
    /// Human-readable name of the robot type, for logs and reports (e.g. `"Khepera IV"`).
    fn name(&self) -> &'static str;

    /// Distance between the two wheels, L (m).
    fn axle_m(&self) -> f64;

    /// Wheel speed of one unit of the motor interface (mm/s).
    fn wheel_unit_mm_s(&self) -> f64;

    /// Fastest wheel speed the robot client accepts by default, in wheel-speed units; faster
    /// commands are scaled down keeping their direction (the robot's own limit, not the
    /// controller's).
    fn max_wheel_units(&self) -> i16;

    /// Fastest wheel speed the controller commands (m/s): the base station's default limit,
    /// at or below the robot's own [`RobotModel::max_wheel_units`].
    fn command_wheel_speed_m_s(&self) -> f64;

    /// Distance d (m) of the controlled point ahead of the axle centre (the single-integrator
    /// to unicycle mapping's projection distance).
    fn projection_m(&self) -> f64;

    /// Wheel travel per encoder pulse (mm).
    fn pulse_mm(&self) -> f64;

    /// Wheel speed of one wheel-speed unit (m/s): [`RobotModel::wheel_unit_mm_s`] / 1000.
    fn wheel_unit_m_s(&self) -> f64 {
        self.wheel_unit_mm_s() / 1000.0
    }

    /// A wheel speed in wheel-speed units converted to m/s.
    fn m_s_from_units(&self, units: i16) -> f64 {
        f64::from(units) * self.wheel_unit_mm_s() / 1000.0
    }

    /// A wheel speed in m/s converted to wheel-speed units, not rounded (callers round and
    /// saturate as their message requires). NaN stays NaN.
    fn units_from_m_s(&self, speed_m_s: f64) -> f64 {
        speed_m_s * 1000.0 / self.wheel_unit_mm_s()
    }

    /// The robot's own wheel-speed limit [`RobotModel::max_wheel_units`] in m/s.
    fn max_wheel_speed_m_s(&self) -> f64 {
        self.m_s_from_units(self.max_wheel_units())
    }
}

/// K-Team's Khepera IV: differential drive, motor control through libkhepera's
/// `kh4_set_speed(left, right, dsPic)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct KheperaIv;

impl KheperaIv {
    /// The name reported by [`RobotModel::name`].
    pub const NAME: &'static str = "Khepera IV";

    /// Axle length (m): libkhepera `KH4_WHEELS_DISTANCE` = 105.4 mm.
    pub const AXLE_M: f64 = 0.1054;

    /// Wheel-speed unit of `kh4_set_speed` (mm/s): libkhepera `KH4_SPEED_TO_MM_S` = 0.6781,
    /// one encoder pulse per 10 ms regulation period (1 m/s is about 1475 units).
    pub const WHEEL_UNIT_MM_S: f64 = 0.6781;

    /// Wheel travel per encoder pulse (mm): libkhepera `KH4_PULSE_TO_MM` = 0.006781.
    pub const PULSE_MM: f64 = 0.006781;

    /// The robot client's default wheel-speed limit: 1475 units = 1000.2 mm/s, about the motor
    /// limit of 1 m/s (sources disagree on the top speed, so the limit is configuration:
    /// `dcm-robot --max-wheel`).
    pub const MAX_WHEEL_UNITS: i16 = 1475;

    /// The controller's wheel-speed limit (m/s): 0.25, well below the motor limit (labs drive
    /// Khepera IVs at about 0.2 m/s); `dcm_core::unicycle::DriveParams::max_wheel_speed`.
    pub const COMMAND_WHEEL_SPEED_M_S: f64 = 0.25;

    /// Control-point projection distance (m): Robotarium's default d = 0.05 m, which the DCM
    /// scenarios' start and goal points refer to.
    pub const PROJECTION_M: f64 = 0.05;
}

impl RobotModel for KheperaIv {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn axle_m(&self) -> f64 {
        Self::AXLE_M
    }

    fn wheel_unit_mm_s(&self) -> f64 {
        Self::WHEEL_UNIT_MM_S
    }

    fn max_wheel_units(&self) -> i16 {
        Self::MAX_WHEEL_UNITS
    }

    fn command_wheel_speed_m_s(&self) -> f64 {
        Self::COMMAND_WHEEL_SPEED_M_S
    }

    fn projection_m(&self) -> f64 {
        Self::PROJECTION_M
    }

    fn pulse_mm(&self) -> f64 {
        Self::PULSE_MM
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn khepera_constants_match_libkhepera() {
        let k = KheperaIv;
        assert_eq!(k.name(), "Khepera IV");
        assert_eq!(k.axle_m(), 0.1054);
        assert_eq!(k.wheel_unit_mm_s(), 0.6781);
        assert_eq!(k.pulse_mm(), 0.006781);
        assert_eq!(k.projection_m(), 0.05);
        // One speed unit is one encoder pulse per 10 ms.
        assert!((k.wheel_unit_mm_s() - k.pulse_mm() * 100.0).abs() < 1e-12);
    }

    #[test]
    fn unit_conversions_round_trip() {
        let k = KheperaIv;
        for u in -k.max_wheel_units()..=k.max_wheel_units() {
            let back = k.units_from_m_s(k.m_s_from_units(u)).round();
            assert_eq!(back as i16, u);
        }
        // Hand-computed: 1475 units = 1000.1975 mm/s; 147 units for 0.1 m/s.
        assert!((k.max_wheel_speed_m_s() - 1.0001975).abs() < 1e-12);
        assert_eq!(k.units_from_m_s(0.1).round(), 147.0);
        assert!(k.units_from_m_s(f64::NAN).is_nan());
        assert_eq!(k.wheel_unit_m_s(), k.m_s_from_units(1));
        assert!(k.command_wheel_speed_m_s() <= k.max_wheel_speed_m_s());
    }

    #[test]
    fn usable_as_a_trait_object() {
        let models: [&dyn RobotModel; 1] = [&KheperaIv];
        assert_eq!(models[0].max_wheel_units(), 1475);
    }
}
