//! Per-robot pose history: a preallocated ring buffer of stamped axle poses, searched by time.
//!
//! The GP input of a reading R_ij is the pair (x_i, x_j) of the robots' positions *when the
//! reading was taken* (Sec. III-B, dataset D; Algorithm 1 line alg:collected_Data). Readings
//! and poses arrive on different services at different rates, so ingest keeps the recent
//! poses of every robot and looks the positions up by the reading's stamp.
//!
//! Poses are stored as the bridge publishes them (axle centre and heading); the method's
//! position is the control point ahead of the axle, computed after interpolation by
//! [`interpolate`] and [`dcm_core::unicycle::Pose::control_point`].

use std::f64::consts::{PI, TAU};

use dcm_core::Vec2;
use dcm_core::unicycle::Pose;

/// An axle pose with the time it was measured (`CLOCK_MONOTONIC` ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// When the pose was measured.
    pub stamp_ns: u64,
    /// Axle centre and heading.
    pub pose: Pose,
}

impl StampedPose {
    /// A stamped pose from axle coordinates.
    pub fn new(stamp_ns: u64, x: f64, y: f64, theta: f64) -> Self {
        Self {
            stamp_ns,
            pose: Pose {
                pos: Vec2::new(x, y),
                theta,
            },
        }
    }

    /// True when every coordinate is finite and the stamp is set (0 means "never measured").
    pub fn is_valid(&self) -> bool {
        self.stamp_ns > 0
            && self.pose.pos.x.is_finite()
            && self.pose.pos.y.is_finite()
            && self.pose.theta.is_finite()
    }
}

/// What [`PoseHistory::push`] did with a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Stored as the newest entry (the oldest is overwritten when the buffer is full).
    Added,
    /// Same stamp as the newest entry (a re-published pose): ignored.
    Duplicate,
    /// Older than the newest entry: ignored (the history stays sorted).
    OutOfOrder,
    /// Non-finite coordinate or zero stamp: ignored.
    Invalid,
}

/// Where a time falls in a history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bracket {
    /// No pose yet.
    Empty,
    /// Before the oldest entry.
    Before(StampedPose),
    /// Between two consecutive entries (`a.stamp_ns <= t <= b.stamp_ns`); `a == b` on an
    /// exact match.
    Between(StampedPose, StampedPose),
    /// After the newest entry.
    After(StampedPose),
}

/// A ring buffer of the last `capacity` poses of one robot, sorted by stamp. All memory is
/// allocated by [`PoseHistory::new`].
#[derive(Debug, Clone)]
pub struct PoseHistory {
    buf: Vec<StampedPose>,
    capacity: usize,
    /// Physical index of the oldest entry once the buffer is full (0 before).
    head: usize,
}

impl PoseHistory {
    /// An empty history of `capacity` entries (at least 2).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self {
            buf: Vec::with_capacity(capacity),
            capacity,
            head: 0,
        }
    }

    /// Most entries kept.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Entries held.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// True when no pose was stored yet.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Entry `i` counted from the oldest (0) to the newest (`len() - 1`).
    pub fn get(&self, i: usize) -> Option<&StampedPose> {
        if i >= self.buf.len() {
            return None;
        }
        self.buf.get((self.head + i) % self.buf.len())
    }

    /// The oldest entry.
    pub fn oldest(&self) -> Option<&StampedPose> {
        self.get(0)
    }

    /// The newest entry.
    pub fn newest(&self) -> Option<&StampedPose> {
        self.len().checked_sub(1).and_then(|i| self.get(i))
    }

    /// Stores a pose if it is valid and newer than the newest entry.
    pub fn push(&mut self, p: StampedPose) -> PushOutcome {
        if !p.is_valid() {
            return PushOutcome::Invalid;
        }
        if let Some(newest) = self.newest() {
            if p.stamp_ns == newest.stamp_ns {
                return PushOutcome::Duplicate;
            }
            if p.stamp_ns < newest.stamp_ns {
                return PushOutcome::OutOfOrder;
            }
        }
        if self.buf.len() < self.capacity {
            // Within the preallocated capacity: never reallocates.
            self.buf.push(p);
        } else if let Some(slot) = self.buf.get_mut(self.head) {
            *slot = p;
            self.head = (self.head + 1) % self.capacity;
        }
        PushOutcome::Added
    }

    /// Where `t` falls (binary search, O(log capacity)).
    pub fn bracket(&self, t: u64) -> Bracket {
        let n = self.len();
        let (Some(&oldest), Some(&newest)) = (self.oldest(), self.newest()) else {
            return Bracket::Empty;
        };
        if t < oldest.stamp_ns {
            return Bracket::Before(oldest);
        }
        if t > newest.stamp_ns {
            return Bracket::After(newest);
        }
        // First logical index with stamp >= t; exists because t <= newest.
        let (mut lo, mut hi) = (0usize, n - 1);
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            match self.get(mid) {
                Some(e) if e.stamp_ns < t => lo = mid + 1,
                _ => hi = mid,
            }
        }
        let Some(&b) = self.get(lo) else {
            return Bracket::After(newest);
        };
        if b.stamp_ns == t || lo == 0 {
            return Bracket::Between(b, b);
        }
        match self.get(lo - 1) {
            Some(&a) => Bracket::Between(a, b),
            None => Bracket::Between(b, b),
        }
    }
}

/// `x` wrapped to (-pi, pi].
pub fn wrap_angle(x: f64) -> f64 {
    let r = x.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// The pose at `t` between `a` and `b`: the axle position linearly interpolated, the heading
/// interpolated along the shorter arc of the circle. `t` is clamped to `[a, b]`.
pub fn interpolate(a: &StampedPose, b: &StampedPose, t: u64) -> Pose {
    if b.stamp_ns <= a.stamp_ns {
        return a.pose;
    }
    let span = (b.stamp_ns - a.stamp_ns) as f64;
    let s = (t.saturating_sub(a.stamp_ns) as f64 / span).clamp(0.0, 1.0);
    let pos = a.pose.pos + (b.pose.pos - a.pose.pos) * s;
    let dtheta = wrap_angle(b.pose.theta - a.pose.theta);
    Pose {
        pos,
        theta: wrap_angle(a.pose.theta + s * dtheta),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(t: u64, x: f64) -> StampedPose {
        StampedPose::new(t, x, 0.0, 0.0)
    }

    #[test]
    fn ring_keeps_the_newest_capacity_entries_in_order() {
        let mut h = PoseHistory::new(4);
        assert_eq!(h.bracket(5), Bracket::Empty);
        for t in 1..=10u64 {
            assert_eq!(h.push(p(t * 10, t as f64)), PushOutcome::Added);
        }
        assert_eq!(h.len(), 4);
        let stamps: Vec<u64> = (0..4).map(|i| h.get(i).unwrap().stamp_ns).collect();
        assert_eq!(stamps, vec![70, 80, 90, 100]);
        assert_eq!(h.get(4), None);
        assert_eq!(h.push(p(100, 0.0)), PushOutcome::Duplicate);
        assert_eq!(h.push(p(95, 0.0)), PushOutcome::OutOfOrder);
        assert_eq!(
            h.push(StampedPose::new(200, f64::NAN, 0.0, 0.0)),
            PushOutcome::Invalid
        );
        assert_eq!(h.push(p(0, 0.0)), PushOutcome::Invalid);
        assert_eq!(h.len(), 4);
    }

    #[test]
    fn bracket_finds_the_neighbours() {
        let mut h = PoseHistory::new(8);
        for t in [10u64, 20, 30, 40, 50, 60, 70, 80, 90, 100] {
            h.push(p(t, t as f64));
        }
        // Oldest is now 30.
        assert_eq!(h.bracket(29), Bracket::Before(p(30, 30.0)));
        assert_eq!(h.bracket(30), Bracket::Between(p(30, 30.0), p(30, 30.0)));
        assert_eq!(h.bracket(31), Bracket::Between(p(30, 30.0), p(40, 40.0)));
        assert_eq!(h.bracket(75), Bracket::Between(p(70, 70.0), p(80, 80.0)));
        assert_eq!(h.bracket(80), Bracket::Between(p(80, 80.0), p(80, 80.0)));
        assert_eq!(
            h.bracket(100),
            Bracket::Between(p(100, 100.0), p(100, 100.0))
        );
        assert_eq!(h.bracket(101), Bracket::After(p(100, 100.0)));
        // Exhaustive against a linear scan.
        for t in 0..120u64 {
            let entries: Vec<StampedPose> = (0..h.len()).map(|i| *h.get(i).unwrap()).collect();
            let expect = if t < entries[0].stamp_ns {
                Bracket::Before(entries[0])
            } else if t > entries[entries.len() - 1].stamp_ns {
                Bracket::After(entries[entries.len() - 1])
            } else if let Some(e) = entries.iter().find(|e| e.stamp_ns == t) {
                Bracket::Between(*e, *e)
            } else {
                let k = entries.iter().position(|e| e.stamp_ns > t).unwrap();
                Bracket::Between(entries[k - 1], entries[k])
            };
            assert_eq!(h.bracket(t), expect, "t = {t}");
        }
    }

    #[test]
    fn interpolation_by_hand() {
        let a = StampedPose::new(1_000, 1.0, 2.0, 0.0);
        let b = StampedPose::new(2_000, 3.0, -2.0, 1.0);
        // A quarter of the way: (1.5, 1.0), heading 0.25.
        let q = interpolate(&a, &b, 1_250);
        assert!((q.pos.x - 1.5).abs() < 1e-12 && (q.pos.y - 1.0).abs() < 1e-12);
        assert!((q.theta - 0.25).abs() < 1e-12);
        assert_eq!(interpolate(&a, &b, 500), a.pose);
        assert_eq!(interpolate(&a, &b, 9_000).pos, b.pose.pos);
        assert_eq!(interpolate(&a, &a, 1_000), a.pose);
    }

    #[test]
    fn heading_takes_the_short_way_across_pi() {
        let d = 170f64.to_radians();
        let a = StampedPose::new(1, 0.0, 0.0, d);
        let b = StampedPose::new(101, 1.0, 0.0, -d);
        // Half way: pi (not 0, which the naive average gives).
        let m = interpolate(&a, &b, 51);
        assert!((wrap_angle(m.theta) - PI).abs() < 1e-12, "{}", m.theta);
        // A quarter: 175 deg.
        let q = interpolate(&a, &b, 26);
        assert!((q.theta - 175f64.to_radians()).abs() < 1e-12, "{}", q.theta);
        // Three quarters: -175 deg.
        let q = interpolate(&a, &b, 76);
        assert!((q.theta + 175f64.to_radians()).abs() < 1e-12, "{}", q.theta);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(TAU + 0.25) - 0.25).abs() < 1e-12);
    }
}
