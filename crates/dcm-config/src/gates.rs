//! The plausibility gates of `[plausibility]`: the rules the bridge applies before it
//! publishes a pose or an RSSI reading and ingest applies again before anything is learned or
//! logged (and on the replay of the sample log). One implementation, so the two agree.

use crate::{PlausibilityConfig, bounds};

/// Why a pose or an RSSI reading failed a plausibility gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Implausible {
    /// A non-finite value.
    NonFinite,
    /// The pose moved further than the top speed allows since the robot's last accepted pose.
    Jump,
    /// The pose or a sample's position lies off the map.
    OffMap,
    /// The RSSI lies outside `[rssi_min_dbm, rssi_max_dbm]`.
    RssiRange,
    /// Stamped more than `max_future_ms` ahead of the receiver's clock.
    Future,
    /// Older than `max_reading_age_ms` when it arrived.
    TooOld,
}

impl Implausible {
    /// Every reason, in counter order.
    pub const ALL: [Implausible; 6] = [
        Implausible::NonFinite,
        Implausible::Jump,
        Implausible::OffMap,
        Implausible::RssiRange,
        Implausible::Future,
        Implausible::TooOld,
    ];
    /// Number of reasons.
    pub const COUNT: usize = Self::ALL.len();

    /// Position in [`Implausible::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Implausible::NonFinite => 0,
            Implausible::Jump => 1,
            Implausible::OffMap => 2,
            Implausible::RssiRange => 3,
            Implausible::Future => 4,
            Implausible::TooOld => 5,
        }
    }

    /// Short name for logs and counters.
    pub const fn as_str(self) -> &'static str {
        match self {
            Implausible::NonFinite => "non_finite",
            Implausible::Jump => "jump",
            Implausible::OffMap => "off_map",
            Implausible::RssiRange => "rssi_range",
            Implausible::Future => "future",
            Implausible::TooOld => "too_old",
        }
    }
}

/// Drops per robot (the first [`GateCounts::ROBOTS`] ids; others share the last row) and
/// reason. Plain data, `Copy`, so it travels in the daemons' counter snapshots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GateCounts {
    by_robot: [[u64; Implausible::COUNT]; GateCounts::ROBOTS],
}

impl Default for GateCounts {
    fn default() -> Self {
        Self {
            by_robot: [[0; Implausible::COUNT]; GateCounts::ROBOTS],
        }
    }
}

impl GateCounts {
    /// Robots counted separately (the site's most).
    pub const ROBOTS: usize = bounds::MAX_SITE_ROBOTS;

    /// Counts one drop.
    pub fn count(&mut self, robot: u16, why: Implausible) {
        let i = usize::from(robot).min(Self::ROBOTS - 1);
        if let Some(row) = self.by_robot.get_mut(i) {
            row[why.index()] = row[why.index()].saturating_add(1);
        }
    }

    /// Drops of `robot` for `why`.
    pub fn get(&self, robot: u16, why: Implausible) -> u64 {
        let i = usize::from(robot).min(Self::ROBOTS - 1);
        self.by_robot.get(i).map_or(0, |row| row[why.index()])
    }

    /// Drops for `why`, all robots.
    pub fn reason_total(&self, why: Implausible) -> u64 {
        self.by_robot.iter().map(|r| r[why.index()]).sum()
    }

    /// All drops.
    pub fn total(&self) -> u64 {
        self.by_robot.iter().flatten().sum()
    }

    /// `reason=count` for every reason with drops, e.g. `rssi_range=28 jump=1` (empty: none).
    pub fn describe(&self) -> String {
        Implausible::ALL
            .iter()
            .filter_map(|&w| {
                let n = self.reason_total(w);
                (n > 0).then(|| format!("{}={n}", w.as_str()))
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Robot by robot, `robot <id>: reason=count ...` for every robot with drops, joined by
    /// `; ` (empty: none). The last row also holds the ids beyond it.
    pub fn describe_robots(&self) -> String {
        self.by_robot
            .iter()
            .enumerate()
            .filter(|(_, row)| row.iter().any(|&n| n > 0))
            .map(|(id, row)| {
                let reasons = Implausible::ALL
                    .iter()
                    .filter_map(|&w| {
                        let n = row[w.index()];
                        (n > 0).then(|| format!("{}={n}", w.as_str()))
                    })
                    .collect::<Vec<_>>()
                    .join(" ");
                format!("robot {id}: {reasons}")
            })
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// Field-wise `self - earlier` (saturating): the drops of an interval.
    pub fn since(&self, earlier: &GateCounts) -> GateCounts {
        let mut d = *self;
        for (row, old) in d.by_robot.iter_mut().zip(earlier.by_robot.iter()) {
            for (n, o) in row.iter_mut().zip(old.iter()) {
                *n = n.saturating_sub(*o);
            }
        }
        d
    }
}

impl PlausibilityConfig {
    /// The RSSI gate.
    pub fn check_rssi(&self, rssi_dbm: f64) -> Result<(), Implausible> {
        if !rssi_dbm.is_finite() {
            Err(Implausible::NonFinite)
        } else if rssi_dbm < self.rssi_min_dbm || rssi_dbm > self.rssi_max_dbm {
            Err(Implausible::RssiRange)
        } else {
            Ok(())
        }
    }

    /// The stamp gate: `stamp_ns` against the receiver's clock `now_ns` (same clock).
    pub fn check_stamp(&self, stamp_ns: u64, now_ns: u64) -> Result<(), Implausible> {
        let ms = 1_000_000u64;
        if stamp_ns > now_ns.saturating_add(self.max_future_ms.saturating_mul(ms)) {
            Err(Implausible::Future)
        } else if now_ns.saturating_sub(stamp_ns) > self.max_reading_age_ms.saturating_mul(ms) {
            Err(Implausible::TooOld)
        } else {
            Ok(())
        }
    }

    /// The reading gate (RSSI range, then stamp); a rejected reading is counted in `counts`
    /// under `robot` (the one that reported it). The bridge and ingest both judge readings
    /// with it.
    pub fn judge_reading(
        &self,
        counts: &mut GateCounts,
        robot: u16,
        rssi_db: f64,
        stamp_ns: u64,
        now_ns: u64,
    ) -> Result<(), Implausible> {
        let r = self
            .check_rssi(rssi_db)
            .and_then(|()| self.check_stamp(stamp_ns, now_ns));
        if let Err(why) = r {
            counts.count(robot, why);
        }
        r
    }

    /// Farthest a robot with top speed `v_max_m_s` may plausibly move in `dt_ns` (m):
    /// `speed_margin * v_max * dt + jump_slack_m`.
    pub fn max_jump_m(&self, v_max_m_s: f64, dt_ns: u64) -> f64 {
        self.speed_margin * v_max_m_s * (dt_ns as f64 * 1e-9) + self.jump_slack_m
    }
}

/// The last pose judged for one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Judged {
    stamp_ns: u64,
    verdict: Result<(), Implausible>,
}

/// The pose gate of a team: finite, on the map (when the bounds are known), stamped neither in
/// the future nor too old, and no further from the robot's last accepted pose than the top
/// speed allows ([`PlausibilityConfig::max_jump_m`]). A pose with the stamp of the last one
/// judged (a republished pose) gets the same verdict and is not counted again. The first pose
/// of a robot has no reference and is only checked for the rest; after a rejected jump the
/// allowed distance grows with the time since the last accepted pose, so a robot that really
/// was moved (carried, motion capture re-initialised) is accepted again after
/// distance / (margin * v_max) seconds.
#[derive(Debug, Clone)]
pub struct PoseGate {
    cfg: PlausibilityConfig,
    v_max_m_s: f64,
    /// `[x_min, y_min, x_max, y_max]` of the map, widened by `jump_slack_m`.
    bounds: Option<[f64; 4]>,
    accepted: Vec<Option<(u64, f64, f64)>>,
    judged: Vec<Option<Judged>>,
    counts: GateCounts,
}

impl PoseGate {
    /// A gate for robots `0..n` with top speed `v_max_m_s` (m/s) and, when known, the map's
    /// `[x_min, y_min, x_max, y_max]` (m).
    pub fn new(cfg: &PlausibilityConfig, n: usize, v_max_m_s: f64, map: Option<[f64; 4]>) -> Self {
        let s = cfg.jump_slack_m;
        Self {
            cfg: cfg.clone(),
            v_max_m_s,
            bounds: map.map(|b| [b[0] - s, b[1] - s, b[2] + s, b[3] + s]),
            accepted: vec![None; n],
            judged: vec![None; n],
            counts: GateCounts::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PlausibilityConfig {
        &self.cfg
    }

    /// Drops so far, per robot and reason.
    pub fn counts(&self) -> &GateCounts {
        &self.counts
    }

    /// True when `(x, y)` lies on the map (always, when the bounds are unknown).
    pub fn on_map(&self, x: f64, y: f64) -> bool {
        self.bounds
            .is_none_or(|b| x >= b[0] && y >= b[1] && x <= b[2] && y <= b[3])
    }

    /// Judges robot `id`'s pose `(x, y)` stamped `stamp_ns` at `now_ns`; a rejected pose is
    /// counted (once) and must not be used. Ids beyond the team are left to the caller's own
    /// unknown-robot handling (accepted here).
    pub fn check(
        &mut self,
        id: u16,
        stamp_ns: u64,
        x: f64,
        y: f64,
        now_ns: u64,
    ) -> Result<(), Implausible> {
        let i = usize::from(id);
        let Some(judged) = self.judged.get(i).copied() else {
            return Ok(());
        };
        if let Some(j) = judged
            && j.stamp_ns == stamp_ns
        {
            return j.verdict;
        }
        let verdict = self.judge(i, stamp_ns, x, y, now_ns);
        if let Some(slot) = self.judged.get_mut(i) {
            *slot = Some(Judged { stamp_ns, verdict });
        }
        match verdict {
            Ok(()) => {
                if let Some(slot) = self.accepted.get_mut(i) {
                    *slot = Some((stamp_ns, x, y));
                }
            }
            Err(why) => self.counts.count(id, why),
        }
        verdict
    }

    fn judge(
        &self,
        i: usize,
        stamp_ns: u64,
        x: f64,
        y: f64,
        now_ns: u64,
    ) -> Result<(), Implausible> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(Implausible::NonFinite);
        }
        self.cfg.check_stamp(stamp_ns, now_ns)?;
        if !self.on_map(x, y) {
            return Err(Implausible::OffMap);
        }
        if let Some(Some((t, px, py))) = self.accepted.get(i).copied() {
            let dt = stamp_ns.abs_diff(t);
            let d = (x - px).hypot(y - py);
            if d > self.cfg.max_jump_m(self.v_max_m_s, dt) {
                return Err(Implausible::Jump);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn rssi_and_stamp_gates() {
        let c = PlausibilityConfig::default();
        assert_eq!(c.check_rssi(-50.0), Ok(()));
        assert_eq!(c.check_rssi(0.0), Ok(()));
        assert_eq!(c.check_rssi(-100.0), Ok(()));
        assert_eq!(c.check_rssi(3276.7), Err(Implausible::RssiRange));
        assert_eq!(c.check_rssi(-100.5), Err(Implausible::RssiRange));
        assert_eq!(c.check_rssi(f64::NAN), Err(Implausible::NonFinite));
        let now = 10_000 * MS;
        assert_eq!(c.check_stamp(now + 50 * MS, now), Ok(()));
        assert_eq!(c.check_stamp(now + 51 * MS, now), Err(Implausible::Future));
        assert_eq!(c.check_stamp(now - 2000 * MS, now), Ok(()));
        assert_eq!(
            c.check_stamp(now - 2001 * MS, now),
            Err(Implausible::TooOld)
        );
        assert_eq!(c.check_stamp(u64::MAX, now), Err(Implausible::Future));
    }

    #[test]
    fn pose_gate_bounds_jumps_by_the_top_speed() {
        let c = PlausibilityConfig::default();
        let mut g = PoseGate::new(&c, 2, 1.0, Some([-5.0, -1.25, -0.3, 4.65]));
        let t0 = 1000 * MS;
        assert_eq!(g.check(0, t0, -2.0, 1.0, t0), Ok(()));
        // 50 ms later: at most 1.5 * 1.0 * 0.05 + 0.05 = 0.125 m.
        assert_eq!(g.check(0, t0 + 50 * MS, -2.0, 1.12, t0 + 50 * MS), Ok(()));
        assert_eq!(
            g.check(0, t0 + 100 * MS, -2.0, 1.3, t0 + 100 * MS),
            Err(Implausible::Jump)
        );
        // Republished: same verdict, counted once.
        assert_eq!(
            g.check(0, t0 + 100 * MS, -2.0, 1.3, t0 + 120 * MS),
            Err(Implausible::Jump)
        );
        assert_eq!(g.counts().get(0, Implausible::Jump), 1);
        // Off the map.
        assert_eq!(g.check(1, t0, 3.0, 1.0, t0), Err(Implausible::OffMap));
        assert_eq!(
            g.check(1, t0 + MS, f64::NAN, 1.0, t0 + MS),
            Err(Implausible::NonFinite)
        );
        // A robot really moved 2 m is accepted once enough time has passed.
        let later = t0 + 50 * MS + 1400 * MS;
        assert_eq!(g.check(0, later, -2.0, 3.1, later), Ok(()));
        assert_eq!(g.counts().total(), 3);
        assert_eq!(g.counts().describe(), "non_finite=1 jump=1 off_map=1");
        assert_eq!(
            g.counts().describe_robots(),
            "robot 0: jump=1; robot 1: non_finite=1 off_map=1"
        );
        let before = *g.counts();
        assert_eq!(g.counts().since(&before).total(), 0);
        assert_eq!(
            g.check(1, t0 + 2 * MS, 9.0, 1.0, t0 + 2 * MS),
            Err(Implausible::OffMap)
        );
        let d = g.counts().since(&before);
        assert_eq!((d.total(), d.get(1, Implausible::OffMap)), (1, 1));
        assert_eq!(GateCounts::default().describe_robots(), "");
        // Unknown ids are the caller's business.
        assert_eq!(g.check(9, t0, 100.0, 100.0, t0), Ok(()));
    }
}
