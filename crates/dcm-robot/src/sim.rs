//! A simulated Khepera IV: unicycle kinematics integrated exactly from the wheel speeds.

use std::fmt;
use std::time::Duration;

use dcm_wire::PeerRssi;

use crate::backend::{BackendError, Odometry, RobotBackend};
use crate::saturate::saturate;
use dcm_robot_model::{KheperaIv, RobotModel};

pub use crate::odometry::Pose;

/// Fills per-peer RSSI for a robot at the given pose (e.g. from a ground-truth field).
pub type RssiSource = Box<dyn FnMut(&Pose, &mut Vec<PeerRssi>) + Send>;

/// Parameters of a [`SimBackend`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Distance between the wheels, metres ([`RobotModel::axle_m`]).
    pub axle_m: f64,
    /// mm/s per wheel-speed unit ([`RobotModel::wheel_unit_mm_s`]).
    pub unit_mm_s: f64,
    /// Wheel-speed limit, units; faster commands are scaled down keeping their direction.
    pub max_wheel: i16,
    /// Starting pose.
    pub initial: Pose,
}

impl SimConfig {
    /// A robot of type `model` (axle, speed unit and wheel-speed limit) starting at the origin.
    pub fn for_model(model: &dyn RobotModel) -> Self {
        Self {
            axle_m: model.axle_m(),
            unit_mm_s: model.wheel_unit_mm_s(),
            max_wheel: model.max_wheel_units(),
            initial: Pose::default(),
        }
    }
}

impl Default for SimConfig {
    /// A Khepera IV ([`KheperaIv`]) at the origin.
    fn default() -> Self {
        Self::for_model(&KheperaIv)
    }
}

/// A simulated robot. Wheels reach the commanded (limited) speed instantly; the pose is
/// integrated exactly (constant v, w over each step). Time advances only through
/// [`SimBackend::step`] or [`RobotBackend::advance`], so tests are deterministic.
pub struct SimBackend {
    cfg: SimConfig,
    pose: Pose,
    left: i16,
    right: i16,
    rssi: Option<RssiSource>,
    clock: Option<Duration>,
    elapsed: Duration,
    stop_calls: u64,
}

impl fmt::Debug for SimBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SimBackend")
            .field("cfg", &self.cfg)
            .field("pose", &self.pose)
            .field("wheels", &(self.left, self.right))
            .field("has_rssi_source", &self.rssi.is_some())
            .field("elapsed", &self.elapsed)
            .finish()
    }
}

impl SimBackend {
    /// A robot at `cfg.initial`, wheels stopped, no RSSI source.
    pub fn new(cfg: SimConfig) -> Self {
        Self {
            cfg,
            pose: cfg.initial,
            left: 0,
            right: 0,
            rssi: None,
            clock: None,
            elapsed: Duration::ZERO,
            stop_calls: 0,
        }
    }

    /// Sets the RSSI source (builder form).
    pub fn with_rssi_source(mut self, source: RssiSource) -> Self {
        self.rssi = Some(source);
        self
    }

    /// Sets or replaces the RSSI source.
    pub fn set_rssi_source(&mut self, source: RssiSource) {
        self.rssi = Some(source);
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Advances simulated time by `dt` at the current wheel speeds.
    pub fn step(&mut self, dt: Duration) {
        let secs = dt.as_secs_f64();
        let to_m_s = |u: i16| f64::from(u) * self.cfg.unit_mm_s / 1000.0;
        self.pose.integrate_wheels(
            to_m_s(self.left) * secs,
            to_m_s(self.right) * secs,
            self.cfg.axle_m,
        );
        self.elapsed = self.elapsed.saturating_add(dt);
    }

    /// The true pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Teleports the robot.
    pub fn set_pose(&mut self, pose: Pose) {
        self.pose = pose;
    }

    /// Wheel speeds in force (after the limit), units.
    pub fn wheel_speeds(&self) -> (i16, i16) {
        (self.left, self.right)
    }

    /// `true` if either wheel turns.
    pub fn is_moving(&self) -> bool {
        self.left != 0 || self.right != 0
    }

    /// Body velocity: forward speed in m/s and turn rate in rad/s.
    pub fn body_velocity(&self) -> (f64, f64) {
        let to_m_s = |u: i16| f64::from(u) * self.cfg.unit_mm_s / 1000.0;
        let (l, r) = (to_m_s(self.left), to_m_s(self.right));
        ((l + r) / 2.0, (r - l) / self.cfg.axle_m)
    }

    /// Total simulated time.
    pub fn elapsed(&self) -> Duration {
        self.elapsed
    }

    /// Number of [`RobotBackend::stop`] calls so far.
    pub fn stop_calls(&self) -> u64 {
        self.stop_calls
    }
}

impl RobotBackend for SimBackend {
    fn set_wheel_speeds(&mut self, left: i16, right: i16) -> Result<(), BackendError> {
        (self.left, self.right) = saturate(left, right, self.cfg.max_wheel);
        Ok(())
    }

    fn stop(&mut self) -> Result<(), BackendError> {
        self.left = 0;
        self.right = 0;
        self.stop_calls += 1;
        Ok(())
    }

    fn read_odometry(&mut self) -> Result<Odometry, BackendError> {
        Ok(Odometry {
            x_m: self.pose.x,
            y_m: self.pose.y,
            theta_rad: self.pose.theta,
            left_speed: self.left,
            right_speed: self.right,
        })
    }

    fn read_peer_rssi(&mut self, out: &mut Vec<PeerRssi>) -> Result<(), BackendError> {
        out.clear();
        if let Some(source) = self.rssi.as_mut() {
            source(&self.pose, out);
        }
        Ok(())
    }

    fn advance(&mut self, now: Duration) -> Result<(), BackendError> {
        if let Some(prev) = self.clock
            && now > prev
        {
            self.step(now - prev);
        }
        if self.clock.is_none_or(|prev| now > prev) {
            self.clock = Some(now);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    const UNIT: f64 = 0.6781e-3; // m/s per unit, from the Khepera IV notes
    const L: f64 = 0.1054;

    fn sim() -> SimBackend {
        SimBackend::new(SimConfig::default())
    }

    #[test]
    fn straight_line_one_metre_per_second() {
        let mut s = sim();
        s.set_wheel_speeds(1475, 1475).ok();
        s.step(Duration::from_secs(1));
        let p = s.pose();
        assert!((p.x - 1475.0 * UNIT).abs() < 1e-12, "{p:?}");
        assert!(p.y.abs() < 1e-12 && p.theta.abs() < 1e-12);
    }

    #[test]
    fn defaults_are_the_khepera_model() {
        let (c, k) = (SimConfig::default(), KheperaIv);
        assert_eq!(c, SimConfig::for_model(&k));
        assert_eq!((c.axle_m, c.unit_mm_s, c.max_wheel), (L, 0.6781, 1475));
        let mut s = sim();
        for u in [-1475i16, -300, -1, 0, 1, 147, 1475] {
            s.set_wheel_speeds(u, u).ok();
            assert_eq!(s.body_velocity(), (k.m_s_from_units(u), 0.0), "{u}");
        }
    }

    #[test]
    fn spin_in_place() {
        let mut s = sim();
        s.set_wheel_speeds(-200, 200).ok();
        let w = 2.0 * 200.0 * UNIT / L;
        let t = (PI / 2.0) / w;
        s.step(Duration::from_secs_f64(t));
        let p = s.pose();
        assert!((p.theta - PI / 2.0).abs() < 1e-6, "{p:?}");
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
    }

    #[test]
    fn full_circle_returns_and_half_circle_is_a_diameter_away() {
        let mut s = sim();
        s.set_wheel_speeds(300, 500).ok();
        let v = 400.0 * UNIT;
        let w = 200.0 * UNIT / L;
        let radius = v / w;
        let period = 2.0 * PI / w;
        for _ in 0..500 {
            s.step(Duration::from_secs_f64(period / 1000.0));
        }
        let p = s.pose();
        // Left turn (right wheel faster): centre at (0, R), half way is (0, 2R).
        assert!(
            p.x.abs() < 1e-6 && (p.y - 2.0 * radius).abs() < 1e-6,
            "{p:?}"
        );
        for _ in 0..500 {
            s.step(Duration::from_secs_f64(period / 1000.0));
        }
        let p = s.pose();
        assert!(
            p.x.abs() < 1e-6 && p.y.abs() < 1e-6 && p.theta.abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn limit_scales_both_wheels() {
        let mut s = SimBackend::new(SimConfig {
            max_wheel: 295,
            ..SimConfig::default()
        });
        s.set_wheel_speeds(590, -295).ok();
        assert_eq!(s.wheel_speeds(), (295, -147));
        s.stop().ok();
        assert_eq!(s.wheel_speeds(), (0, 0));
        assert_eq!(s.stop_calls(), 1);
    }

    #[test]
    fn advance_integrates_clock_deltas_only() {
        let mut s = sim();
        s.set_wheel_speeds(1000, 1000).ok();
        s.advance(Duration::from_millis(500)).ok(); // first call only sets the clock
        assert_eq!(s.pose().x, 0.0);
        s.advance(Duration::from_millis(600)).ok();
        s.advance(Duration::from_millis(550)).ok(); // backwards: ignored
        s.advance(Duration::from_millis(700)).ok();
        assert!((s.pose().x - 1000.0 * UNIT * 0.2).abs() < 1e-12);
        assert_eq!(s.elapsed(), Duration::from_millis(200));
    }

    #[test]
    fn rssi_source_sees_the_pose() {
        let mut s = sim().with_rssi_source(Box::new(|pose, out| {
            out.push(PeerRssi::from_dbm(9, -40.0 - pose.x as f32, 5));
        }));
        s.set_pose(Pose {
            x: 10.0,
            y: 0.0,
            theta: 0.0,
        });
        let mut out = vec![PeerRssi::default(); 3];
        s.read_peer_rssi(&mut out).ok();
        assert_eq!(
            out,
            vec![PeerRssi {
                peer_id: 9,
                rssi_ddbm: -500,
                age_ms: 5
            }]
        );
        let mut plain = sim();
        plain.read_peer_rssi(&mut out).ok();
        assert!(out.is_empty());
    }

    proptest! {
        /// Exact integration against a fine forward-Euler oracle of the unicycle ODE.
        #[test]
        fn matches_fine_euler(l in -1475i16..=1475, r in -1475i16..=1475, th0 in -3.0f64..3.0, ms in 1u64..2000) {
            let mut s = SimBackend::new(SimConfig {
                initial: Pose { x: 0.5, y: -0.5, theta: th0 },
                ..SimConfig::default()
            });
            s.set_wheel_speeds(l, r).ok();
            s.step(Duration::from_millis(ms));
            let (vl, vr) = (f64::from(l) * UNIT, f64::from(r) * UNIT);
            let (v, w) = ((vl + vr) / 2.0, (vr - vl) / L);
            let n = 20_000;
            let dt = ms as f64 / 1000.0 / n as f64;
            let (mut x, mut y, mut th) = (0.5, -0.5, th0);
            for _ in 0..n {
                x += v * th.cos() * dt;
                y += v * th.sin() * dt;
                th += w * dt;
            }
            let p = s.pose();
            prop_assert!((p.x - x).abs() < 1e-3 && (p.y - y).abs() < 1e-3, "{:?} vs {} {}", p, x, y);
            prop_assert!(crate::odometry::wrap_angle(p.theta - th).abs() < 1e-6);
        }

        /// Two steps equal one step of the summed duration (exact integration composes).
        #[test]
        fn steps_compose(l in -1475i16..=1475, r in -1475i16..=1475, a in 1u64..1000, b in 1u64..1000) {
            let mut one = sim();
            let mut two = sim();
            one.set_wheel_speeds(l, r).ok();
            two.set_wheel_speeds(l, r).ok();
            one.step(Duration::from_millis(a + b));
            two.step(Duration::from_millis(a));
            two.step(Duration::from_millis(b));
            let (p, q) = (one.pose(), two.pose());
            prop_assert!((p.x - q.x).abs() < 1e-9 && (p.y - q.y).abs() < 1e-9);
            prop_assert!(crate::odometry::wrap_angle(p.theta - q.theta).abs() < 1e-9);
        }
    }
}
