//! Ingest's plausibility gates (defence in depth behind the bridge's, same rules:
//! [`dcm_config::PoseGate`], [`dcm_config::PlausibilityConfig`]):
//! - every pose entry of `RobotStates` passes the [`PoseGate`] (finite, on the map, not from
//!   the future or too old, no jump beyond the Khepera IV's top speed) before it enters the
//!   pose history;
//! - every RSSI reading passes the RSSI range and stamp gates before it is paired;
//! - every paired sample, and every record replayed from the log at start, passes the
//!   [`RecordGate`] (RSSI range, both positions on the map) before it reaches the sample log
//!   or the GP.
//!
//! Every drop is counted per robot and reason ([`GateCounts`]) and never learned or logged.

use dcm_config::{GateCounts, Implausible, PlausibilityConfig, PoseGate};
use dcm_msgs::RssiSample;
use dcm_robot_model::{KheperaIv, RobotModel};
use dcm_world::OccupancyMap;

use crate::samplelog::LogRecord;

/// The Khepera IV's top speed (m/s): its robot client's wheel-speed limit.
pub fn top_speed_m_s() -> f64 {
    KheperaIv.max_wheel_speed_m_s()
}

/// `[x_min, y_min, x_max, y_max]` of a map.
pub fn map_bounds(map: &OccupancyMap) -> [f64; 4] {
    let b = map.bounds();
    [b.min.x, b.min.y, b.max.x, b.max.y]
}

/// The checks of one sample record (live or replayed): RSSI range and both control points
/// on the map (widened by `jump_slack_m` plus the control-point projection). Pure.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordGate {
    cfg: PlausibilityConfig,
    bounds: Option<[f64; 4]>,
}

impl RecordGate {
    /// A gate with `cfg`'s RSSI range and, when known, the map bounds; `projection` (m) is
    /// how far the control point lies ahead of the axle.
    pub fn new(cfg: &PlausibilityConfig, map: Option<[f64; 4]>, projection: f64) -> Self {
        let s = cfg.jump_slack_m + projection.abs();
        Self {
            cfg: cfg.clone(),
            bounds: map.map(|b| [b[0] - s, b[1] - s, b[2] + s, b[3] + s]),
        }
    }

    /// Judges a record.
    pub fn check(&self, rec: &LogRecord) -> Result<(), Implausible> {
        self.cfg.check_rssi(rec.rssi())?;
        for p in [rec.tx_pos, rec.rx_pos] {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(Implausible::NonFinite);
            }
            if let Some(b) = self.bounds
                && !(p[0] >= b[0] && p[1] >= b[1] && p[0] <= b[2] && p[1] <= b[3])
            {
                return Err(Implausible::OffMap);
            }
        }
        Ok(())
    }
}

/// The live gates of the ingest loop: poses and readings before pairing.
#[derive(Debug, Clone)]
pub struct LiveGate {
    poses: PoseGate,
    cfg: PlausibilityConfig,
    readings: GateCounts,
}

impl LiveGate {
    /// Gates for robots `0..n` on a map with `bounds` (axle positions).
    pub fn new(cfg: &PlausibilityConfig, n: usize, bounds: Option<[f64; 4]>) -> Self {
        Self {
            poses: PoseGate::new(cfg, n, top_speed_m_s(), bounds),
            cfg: cfg.clone(),
            readings: GateCounts::default(),
        }
    }

    /// Judges robot `id`'s axle pose; a pose with stamp 0 ("no pose yet" in `RobotStates`)
    /// is passed through to the history's own handling.
    pub fn pose(
        &mut self,
        id: u16,
        stamp_ns: u64,
        x: f64,
        y: f64,
        now_ns: u64,
    ) -> Result<(), Implausible> {
        if stamp_ns == 0 {
            return Ok(());
        }
        self.poses.check(id, stamp_ns, x, y, now_ns)
    }

    /// Judges a reading (counted under its receiver, the robot that reported it).
    pub fn reading(&mut self, s: &RssiSample, now_ns: u64) -> Result<(), Implausible> {
        self.cfg.judge_reading(
            &mut self.readings,
            s.rx,
            f64::from(s.rssi_db),
            s.stamp_ns,
            now_ns,
        )
    }

    /// Poses dropped.
    pub fn pose_counts(&self) -> &GateCounts {
        self.poses.counts()
    }

    /// Readings dropped.
    pub fn reading_counts(&self) -> &GateCounts {
        &self.readings
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(rssi: f32, x: f64) -> LogRecord {
        LogRecord {
            stamp_ns: 1,
            tx: 0,
            rx: 1,
            rssi_db: rssi,
            tx_pos: [x, 0.0],
            rx_pos: [-2.0, 1.0],
        }
    }

    #[test]
    fn record_gate_drops_forged_rssi_and_off_map_positions() {
        let g = RecordGate::new(
            &PlausibilityConfig::default(),
            Some([-5.0, -1.25, -0.3, 4.65]),
            0.05,
        );
        assert_eq!(g.check(&rec(-40.0, -2.0)), Ok(()));
        assert_eq!(g.check(&rec(3276.7, -2.0)), Err(Implausible::RssiRange));
        assert_eq!(g.check(&rec(-40.0, 7.0)), Err(Implausible::OffMap));
        assert_eq!(g.check(&rec(-40.0, f64::NAN)), Err(Implausible::NonFinite));
    }

    #[test]
    fn live_gate_counts_readings_under_the_receiver() {
        let mut g = LiveGate::new(&PlausibilityConfig::default(), 3, None);
        let now = 10_000_000_000;
        let s = |rssi: f32, stamp_ns: u64| RssiSample {
            tx: 0,
            rx: 2,
            rssi_db: rssi,
            stamp_ns,
        };
        assert_eq!(g.reading(&s(-50.0, now), now), Ok(()));
        assert_eq!(g.reading(&s(3276.7, now), now), Err(Implausible::RssiRange));
        assert_eq!(
            g.reading(&s(-50.0, now + 1_000_000_000), now),
            Err(Implausible::Future)
        );
        assert_eq!(g.reading(&s(-50.0, 1), now), Err(Implausible::TooOld));
        assert_eq!(g.reading_counts().get(2, Implausible::RssiRange), 1);
        assert_eq!(g.reading_counts().total(), 3);
        assert_eq!(g.pose(1, 0, 0.0, 0.0, now), Ok(()));
    }
}
