//! Pairing: each RSSI reading R_ij gets the transmitter's and the receiver's positions at the
//! reading's stamp, the GP input X = (x_i, x_j) of Sec. III-B.
//!
//! Rules, per robot (both must succeed; the transmitter is checked first):
//! - the stamp lies between two history entries at most `max_gap_ns` apart: the pose is
//!   interpolated ([`crate::history::interpolate`]) and its control point is the position;
//! - the stamp is older than the oldest entry, or the bracketing entries are more than
//!   `max_gap_ns` apart: dropped ([`DropReason::TooOld`], [`DropReason::GapTooLarge`]);
//! - the stamp is newer than the newest entry (or the robot has no pose yet): the reading
//!   waits in a bounded pending queue until a newer pose arrives. Once `max_gap_ns` has passed
//!   since the stamp, the newest pose is used if it is at most `max_gap_ns` older than the
//!   stamp ([`PairKind::HeldNewest`]), else the reading is dropped ([`DropReason::Stale`],
//!   [`DropReason::NoPose`]).
//!
//! Nothing is lost silently: every offered reading ends up paired, dropped with a reason, or
//! pending, and [`PairingCounts`] adds up (see [`PairingCounts::accounted`]).
//!
//! The module is pure: time is an argument, nothing blocks, no I/O.

use std::collections::VecDeque;

use dcm_core::Vec2;
use dcm_msgs::RssiSample;

use crate::history::{Bracket, PoseHistory, PushOutcome, StampedPose, interpolate};

/// Default bound of the pending queue: ~0.4 s of 20 robots' readings at 50 Hz.
pub const DEFAULT_PENDING_CAPACITY: usize = 8192;

/// Settings of the pairing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairingConfig {
    /// Largest gap between the bracketing poses, and longest hold (ns).
    pub max_gap_ns: u64,
    /// Most readings waiting for a newer pose.
    pub pending_capacity: usize,
    /// Projection distance d of the control point ahead of the axle (m).
    pub projection: f64,
}

/// Why a reading was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// `tx` or `rx` is not a robot of the site.
    UnknownRobot,
    /// `tx == rx`.
    SameRobot,
    /// Older than the oldest pose in the history.
    TooOld,
    /// The poses around the stamp are more than `max_gap_ns` apart.
    GapTooLarge,
    /// Held until the timeout; the newest pose was more than `max_gap_ns` older.
    Stale,
    /// Held until the timeout; the robot never had a pose.
    NoPose,
    /// Stamped more than `max_gap_ns` in the future (bad data).
    FutureStamp,
    /// The pending queue was full.
    PendingFull,
}

impl DropReason {
    /// Every reason, in counter order.
    pub const ALL: [DropReason; 8] = [
        DropReason::UnknownRobot,
        DropReason::SameRobot,
        DropReason::TooOld,
        DropReason::GapTooLarge,
        DropReason::Stale,
        DropReason::NoPose,
        DropReason::FutureStamp,
        DropReason::PendingFull,
    ];

    /// Index into [`PairingCounts::dropped`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Short name for logs.
    pub fn name(self) -> &'static str {
        match self {
            DropReason::UnknownRobot => "unknown_robot",
            DropReason::SameRobot => "same_robot",
            DropReason::TooOld => "too_old",
            DropReason::GapTooLarge => "gap",
            DropReason::Stale => "stale",
            DropReason::NoPose => "no_pose",
            DropReason::FutureStamp => "future",
            DropReason::PendingFull => "pending_full",
        }
    }
}

/// How a reading was paired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairKind {
    /// At once, from the history.
    Immediate,
    /// After waiting for a newer pose.
    AfterHold,
    /// At the hold timeout, with the newest pose of at least one robot.
    HeldNewest,
}

/// A reading with the positions (control points) of its transmitter and receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedSample {
    /// The reading as received.
    pub sample: RssiSample,
    /// Transmitter's control point x_i (m).
    pub tx_pos: Vec2,
    /// Receiver's control point x_j (m).
    pub rx_pos: Vec2,
    /// How it was paired.
    pub kind: PairKind,
}

/// What happened to the readings and poses so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PairingCounts {
    /// Readings offered.
    pub offered: u64,
    /// Paired at once.
    pub immediate: u64,
    /// Put in the pending queue.
    pub held: u64,
    /// Paired from the queue after a newer pose arrived.
    pub paired_late: u64,
    /// Paired from the queue at the timeout with the newest pose.
    pub paired_hold: u64,
    /// Dropped, by [`DropReason::index`].
    pub dropped: [u64; 8],
    /// Poses stored.
    pub poses_added: u64,
    /// Poses ignored: same stamp as the newest.
    pub poses_duplicate: u64,
    /// Poses ignored: older than the newest.
    pub poses_out_of_order: u64,
    /// Poses ignored: non-finite or zero stamp.
    pub poses_invalid: u64,
    /// Poses ignored: id not a robot of the site.
    pub poses_unknown_robot: u64,
}

impl PairingCounts {
    /// Readings paired in any way.
    pub fn paired(&self) -> u64 {
        self.immediate + self.paired_late + self.paired_hold
    }

    /// Readings dropped for any reason.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.iter().sum()
    }

    /// Dropped for `reason`.
    pub fn dropped_for(&self, reason: DropReason) -> u64 {
        self.dropped[reason.index()]
    }

    /// Paired + dropped + `pending`: equals `offered` (nothing is lost silently).
    pub fn accounted(&self, pending: usize) -> u64 {
        self.paired() + self.dropped_total() + pending as u64
    }
}

/// Where one robot was at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Locate {
    /// At this control point; `true` when the newest pose was used at the timeout.
    At(Vec2, bool),
    /// Not known yet: wait for a newer pose.
    Wait,
    /// Never known.
    Drop(DropReason),
}

/// Both robots of a reading.
enum Pair {
    Both(Vec2, Vec2, bool),
    Wait,
    Drop(DropReason),
}

/// The pose histories of all robots and the pending queue. All memory is allocated by
/// [`Pairer::new`] (the output vector is the caller's).
#[derive(Debug, Clone)]
pub struct Pairer {
    cfg: PairingConfig,
    histories: Vec<PoseHistory>,
    pending: VecDeque<RssiSample>,
    counts: PairingCounts,
}

impl Pairer {
    /// Histories of `history_capacity` poses for robots `0..n_robots`.
    pub fn new(cfg: PairingConfig, n_robots: usize, history_capacity: usize) -> Self {
        Self {
            cfg,
            histories: (0..n_robots)
                .map(|_| PoseHistory::new(history_capacity))
                .collect(),
            pending: VecDeque::with_capacity(cfg.pending_capacity),
            counts: PairingCounts::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PairingConfig {
        &self.cfg
    }

    /// The counters.
    pub fn counts(&self) -> &PairingCounts {
        &self.counts
    }

    /// Readings waiting for a newer pose.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// The history of robot `id`.
    pub fn history(&self, id: u16) -> Option<&PoseHistory> {
        self.histories.get(usize::from(id))
    }

    /// Stores a pose of robot `id` (axle pose, as published).
    pub fn push_pose(&mut self, id: u16, pose: StampedPose) -> Option<PushOutcome> {
        let Some(h) = self.histories.get_mut(usize::from(id)) else {
            self.counts.poses_unknown_robot += 1;
            return None;
        };
        let outcome = h.push(pose);
        match outcome {
            PushOutcome::Added => self.counts.poses_added += 1,
            PushOutcome::Duplicate => self.counts.poses_duplicate += 1,
            PushOutcome::OutOfOrder => self.counts.poses_out_of_order += 1,
            PushOutcome::Invalid => self.counts.poses_invalid += 1,
        }
        Some(outcome)
    }

    /// Offers one reading at time `now_ns`: paired into `out` at once, held, or dropped.
    pub fn offer(&mut self, s: RssiSample, now_ns: u64, out: &mut Vec<PairedSample>) {
        self.counts.offered += 1;
        let n = self.histories.len();
        if usize::from(s.tx) >= n || usize::from(s.rx) >= n {
            self.drop_one(DropReason::UnknownRobot);
            return;
        }
        if s.tx == s.rx {
            self.drop_one(DropReason::SameRobot);
            return;
        }
        if s.stamp_ns > now_ns.saturating_add(self.cfg.max_gap_ns) {
            self.drop_one(DropReason::FutureStamp);
            return;
        }
        let expired = self.expired(&s, now_ns);
        match locate_pair(&self.histories, &self.cfg, &s, expired) {
            Pair::Both(tx_pos, rx_pos, held_newest) => {
                // Only an expired (late-arriving) reading can use the newest pose here.
                let kind = if held_newest {
                    self.counts.paired_hold += 1;
                    PairKind::HeldNewest
                } else {
                    self.counts.immediate += 1;
                    PairKind::Immediate
                };
                out.push(PairedSample {
                    sample: s,
                    tx_pos,
                    rx_pos,
                    kind,
                });
            }
            Pair::Drop(r) => self.drop_one(r),
            Pair::Wait => {
                if self.pending.len() >= self.cfg.pending_capacity {
                    self.drop_one(DropReason::PendingFull);
                } else {
                    self.pending.push_back(s);
                    self.counts.held += 1;
                }
            }
        }
    }

    /// Resolves held readings at time `now_ns` (call after new poses arrived, and once per
    /// loop so that timeouts fire). Paired readings are appended to `out` in queue order.
    pub fn poll(&mut self, now_ns: u64, out: &mut Vec<PairedSample>) {
        let Self {
            cfg,
            histories,
            pending,
            counts,
        } = self;
        pending.retain(|s| {
            let expired = now_ns.saturating_sub(s.stamp_ns) > cfg.max_gap_ns;
            match locate_pair(histories, cfg, s, expired) {
                Pair::Both(tx_pos, rx_pos, held_newest) => {
                    let kind = if held_newest {
                        counts.paired_hold += 1;
                        PairKind::HeldNewest
                    } else {
                        counts.paired_late += 1;
                        PairKind::AfterHold
                    };
                    out.push(PairedSample {
                        sample: *s,
                        tx_pos,
                        rx_pos,
                        kind,
                    });
                    false
                }
                Pair::Drop(r) => {
                    counts.dropped[r.index()] += 1;
                    false
                }
                Pair::Wait => true,
            }
        });
    }

    fn expired(&self, s: &RssiSample, now_ns: u64) -> bool {
        now_ns.saturating_sub(s.stamp_ns) > self.cfg.max_gap_ns
    }

    fn drop_one(&mut self, r: DropReason) {
        self.counts.dropped[r.index()] += 1;
    }
}

/// Locates both robots of `s` (ids already checked). After the timeout (`expired`), a robot
/// whose history ends before the stamp uses its newest pose if it is recent enough.
fn locate_pair(hs: &[PoseHistory], cfg: &PairingConfig, s: &RssiSample, expired: bool) -> Pair {
    let (Some(htx), Some(hrx)) = (hs.get(usize::from(s.tx)), hs.get(usize::from(s.rx))) else {
        return Pair::Drop(DropReason::UnknownRobot);
    };
    let tx = locate(htx, cfg, s.stamp_ns, expired);
    let rx = locate(hrx, cfg, s.stamp_ns, expired);
    match (tx, rx) {
        (Locate::Drop(r), _) | (_, Locate::Drop(r)) => Pair::Drop(r),
        (Locate::At(a, ha), Locate::At(b, hb)) => Pair::Both(a, b, ha || hb),
        _ => Pair::Wait,
    }
}

fn locate(h: &PoseHistory, cfg: &PairingConfig, t: u64, expired: bool) -> Locate {
    match h.bracket(t) {
        Bracket::Empty if expired => Locate::Drop(DropReason::NoPose),
        Bracket::Empty => Locate::Wait,
        Bracket::Before(_) => Locate::Drop(DropReason::TooOld),
        Bracket::Between(a, b) => {
            if b.stamp_ns - a.stamp_ns > cfg.max_gap_ns {
                Locate::Drop(DropReason::GapTooLarge)
            } else {
                Locate::At(interpolate(&a, &b, t).control_point(cfg.projection), false)
            }
        }
        Bracket::After(newest) if expired => {
            if t - newest.stamp_ns <= cfg.max_gap_ns {
                Locate::At(newest.pose.control_point(cfg.projection), true)
            } else {
                Locate::Drop(DropReason::Stale)
            }
        }
        Bracket::After(_) => Locate::Wait,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const D: f64 = 0.05;

    fn cfg() -> PairingConfig {
        PairingConfig {
            max_gap_ns: 100 * MS,
            pending_capacity: 4,
            projection: D,
        }
    }

    fn sample(tx: u16, rx: u16, stamp_ns: u64) -> RssiSample {
        RssiSample {
            tx,
            rx,
            rssi_db: -20.0,
            stamp_ns,
        }
    }

    fn close(a: Vec2, x: f64, y: f64) {
        assert!(
            (a.x - x).abs() < 1e-12 && (a.y - y).abs() < 1e-12,
            "({}, {}) vs ({x}, {y})",
            a.x,
            a.y
        );
    }

    /// Robot 0 drives along +x at 1 m/s from x = 0 at t = 1 s, heading 0; robot 1 sits at
    /// (0, 2) facing +y. Poses every 20 ms up to `until` ms.
    fn pairer_with_poses(until_ms: u64) -> Pairer {
        let mut p = Pairer::new(cfg(), 3, 64);
        for k in 0..=until_ms / 20 {
            let t = 1_000 * MS + k * 20 * MS;
            let x = (k * 20) as f64 / 1000.0;
            p.push_pose(0, StampedPose::new(t, x, 0.0, 0.0));
            p.push_pose(
                1,
                StampedPose::new(t, 0.0, 2.0, std::f64::consts::FRAC_PI_2),
            );
        }
        p
    }

    #[test]
    fn interpolates_the_control_points_by_hand() {
        let mut p = pairer_with_poses(200);
        let mut out = vec![];
        // t = 1.030 s: robot 0 axle at x = 0.030 (between 0.020 and 0.040), control point
        // 0.05 ahead along +x: (0.080, 0). Robot 1: (0, 2) + 0.05 (0, 1) = (0, 2.05).
        p.offer(sample(0, 1, 1_030 * MS), 2_000 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].kind, PairKind::Immediate);
        close(out[0].tx_pos, 0.080, 0.0);
        close(out[0].rx_pos, 0.0, 2.05);
        // Reverse direction, exactly on a pose stamp.
        p.offer(sample(1, 0, 1_100 * MS), 2_000 * MS, &mut out);
        close(out[1].tx_pos, 0.0, 2.05);
        close(out[1].rx_pos, 0.150, 0.0);
    }

    #[test]
    fn heading_is_interpolated_on_the_circle() {
        let mut p = Pairer::new(cfg(), 2, 8);
        let d = 170f64.to_radians();
        p.push_pose(0, StampedPose::new(1_000 * MS, 0.0, 0.0, d));
        p.push_pose(0, StampedPose::new(1_020 * MS, 0.0, 0.0, -d));
        p.push_pose(1, StampedPose::new(1_000 * MS, 1.0, 1.0, 0.0));
        p.push_pose(1, StampedPose::new(1_020 * MS, 1.0, 1.0, 0.0));
        let mut out = vec![];
        p.offer(sample(0, 1, 1_010 * MS), 1_050 * MS, &mut out);
        // Heading pi half way: control point (-0.05, 0); the naive average 0 would give +0.05.
        close(out[0].tx_pos, -D, 0.0);
        close(out[0].rx_pos, 1.0 + D, 1.0);
    }

    #[test]
    fn holds_until_a_newer_pose_then_pairs() {
        let mut p = pairer_with_poses(100); // newest at 1.100 s
        let mut out = vec![];
        p.offer(sample(0, 1, 1_110 * MS), 1_115 * MS, &mut out);
        assert!(out.is_empty());
        assert_eq!(p.pending_len(), 1);
        assert_eq!(p.counts().held, 1);
        // Still no newer pose, not expired.
        p.poll(1_150 * MS, &mut out);
        assert!(out.is_empty());
        // Newer poses at 1.120 s: robot 0 at x = 0.120.
        p.push_pose(0, StampedPose::new(1_120 * MS, 0.120, 0.0, 0.0));
        p.poll(1_160 * MS, &mut out);
        assert!(out.is_empty(), "robot 1 has no newer pose yet");
        p.push_pose(
            1,
            StampedPose::new(1_120 * MS, 0.0, 2.0, std::f64::consts::FRAC_PI_2),
        );
        p.poll(1_170 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].kind, PairKind::AfterHold);
        close(out[0].tx_pos, 0.110 + D, 0.0);
        assert_eq!(p.pending_len(), 0);
        assert_eq!(p.counts().paired_late, 1);
    }

    #[test]
    fn hold_timeout_uses_the_newest_pose_within_the_gap_else_drops() {
        let mut p = pairer_with_poses(100); // newest at 1.100 s, x = 0.100
        let mut out = vec![];
        p.offer(sample(0, 1, 1_150 * MS), 1_160 * MS, &mut out);
        p.offer(sample(0, 1, 1_250 * MS), 1_260 * MS, &mut out);
        assert_eq!(p.pending_len(), 2);
        // 1.251 s: the first (stamp 1.150) expired; newest pose 50 ms older: used.
        p.poll(1_251 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].kind, PairKind::HeldNewest);
        close(out[0].tx_pos, 0.100 + D, 0.0);
        // 1.351 s: the second expired; newest pose 150 ms older: dropped as stale.
        p.poll(1_351 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(p.counts().dropped_for(DropReason::Stale), 1);
        assert_eq!(p.pending_len(), 0);
    }

    #[test]
    fn drops_too_old_and_too_large_gaps() {
        let mut p = Pairer::new(cfg(), 2, 8);
        for id in 0..2 {
            p.push_pose(id, StampedPose::new(1_000 * MS, 0.0, 0.0, 0.0));
            p.push_pose(id, StampedPose::new(1_050 * MS, 0.0, 0.0, 0.0));
            // 150 ms gap.
            p.push_pose(id, StampedPose::new(1_200 * MS, 0.0, 0.0, 0.0));
        }
        let mut out = vec![];
        p.offer(sample(0, 1, 999 * MS), 1_300 * MS, &mut out);
        p.offer(sample(0, 1, 1_100 * MS), 1_300 * MS, &mut out);
        p.offer(sample(0, 1, 1_020 * MS), 1_300 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(p.counts().dropped_for(DropReason::TooOld), 1);
        assert_eq!(p.counts().dropped_for(DropReason::GapTooLarge), 1);
    }

    #[test]
    fn bad_ids_future_stamps_unknown_robots_and_a_full_queue_are_counted() {
        let mut p = pairer_with_poses(100);
        let mut out = vec![];
        let now = 1_105 * MS;
        p.offer(sample(0, 9, 1_050 * MS), now, &mut out);
        p.offer(sample(1, 1, 1_050 * MS), now, &mut out);
        p.offer(sample(0, 1, now + 101 * MS), now, &mut out);
        // Robot 2 never had a pose: held, then dropped at the timeout.
        p.offer(sample(2, 0, 1_050 * MS), now, &mut out);
        // Queue of 4: three more fit, the fifth is refused.
        for _ in 0..4 {
            p.offer(sample(0, 1, 1_104 * MS), now, &mut out);
        }
        assert_eq!(p.pending_len(), 4);
        p.poll(1_250 * MS, &mut out);
        let c = *p.counts();
        assert_eq!(c.dropped_for(DropReason::UnknownRobot), 1);
        assert_eq!(c.dropped_for(DropReason::SameRobot), 1);
        assert_eq!(c.dropped_for(DropReason::FutureStamp), 1);
        assert_eq!(c.dropped_for(DropReason::NoPose), 1);
        assert_eq!(c.dropped_for(DropReason::PendingFull), 1);
        assert_eq!(c.paired_hold, 3);
        assert_eq!(c.accounted(p.pending_len()), c.offered);
        assert_eq!(p.push_pose(7, StampedPose::new(1, 0.0, 0.0, 0.0)), None);
        assert_eq!(p.counts().poses_unknown_robot, 1);
    }

    #[test]
    fn a_late_reading_already_past_its_timeout_is_resolved_at_once() {
        let mut p = pairer_with_poses(100);
        let mut out = vec![];
        // Stamp 1.120 s (after the newest pose), arriving at 1.300 s: no waiting.
        p.offer(sample(0, 1, 1_120 * MS), 1_300 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].kind, PairKind::HeldNewest);
        assert_eq!(p.pending_len(), 0);
    }

    proptest::proptest! {
        /// Whatever arrives, every reading is accounted for and positions are finite.
        #[test]
        fn nothing_is_lost(
            poses in proptest::collection::vec((0u16..4, 1u64..2_000, -5.0f64..5.0), 0..60),
            readings in proptest::collection::vec((0u16..5, 0u16..5, 0u64..2_500), 0..80),
            polls in proptest::collection::vec(0u64..3_000, 0..10),
        ) {
            let mut p = Pairer::new(cfg(), 4, 16);
            let mut out = vec![];
            let mut poses = poses;
            poses.sort_by_key(|x| x.1);
            for (id, t, x) in poses {
                p.push_pose(id, StampedPose::new(t * MS, x, -x, x));
            }
            for (tx, rx, t) in readings {
                p.offer(sample(tx, rx, t * MS), 1_000 * MS, &mut out);
            }
            for t in polls {
                p.poll(t * MS, &mut out);
            }
            p.poll(u64::MAX, &mut out);
            let c = *p.counts();
            proptest::prop_assert_eq!(p.pending_len(), 0);
            proptest::prop_assert_eq!(c.accounted(p.pending_len()), c.offered);
            proptest::prop_assert_eq!(out.len() as u64, c.paired());
            for o in &out {
                proptest::prop_assert!(o.tx_pos.x.is_finite() && o.rx_pos.y.is_finite());
            }
        }
    }
}
