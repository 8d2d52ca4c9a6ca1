//! The reading-rate policy between the data rule and the GP: the learner learns at its own
//! rate, and readings that arrive faster are merged per link instead of dropped.
//!
//! A team of N robots reports N (N - 1) directed links at the telemetry rate (50 robots at
//! 20 Hz: 49,000 readings/s, about half of them >= psi), while one GP update at Q = 1000 costs
//! ~0.3-1 ms (an O(Q^2) Cholesky append + eviction, or a merge's rank-one downdate). Learning
//! every accepted reading in the loop made one loop iteration last seconds; meanwhile the
//! latest-value `RobotStates` service kept only its newest two messages, the pose histories
//! got holes and 94 % of the readings were dropped as `gap` (issue 11).
//!
//! So the accepted readings (finite, plausible, R >= psi: the data rule is applied to each
//! reading before this stage) go into per-link slots, and the loop learns ready slots within a
//! time budget ([`crate::RunOptions`], `ingest.learn_budget_ms`). Each directed link tx -> rx
//! has two slots:
//! - `ready`: one merged sample waiting for the learner (queued in arrival order, at most once
//!   per link, so the queue never holds more than N (N - 1) entries);
//! - `open`: the readings that arrived while `ready` was waiting.
//!
//! A reading of a link:
//! - with no sample waiting: becomes the ready sample at once (a learner that keeps up, as at
//!   5 robots, learns every reading unmerged, in arrival order, exactly as before);
//! - while a sample waits, with both ends within `radius` (the GP's own merge radius, in the
//!   4-D link input (x_tx, x_rx)) of the open slot's first reading: merged into the open slot
//!   ([`MergeCounts::merged`]) — the ends have not moved, so the GP would merge it into the
//!   same point anyway;
//! - while a sample waits and the ends have moved further: merged into the open slot too,
//!   counted as [`MergeCounts::coarsened`] (the learner is behind; the slot's mean positions
//!   and mean reading stand for a longer stretch of the link's path).
//!
//! When the learner takes a link's ready sample, a non-empty open slot becomes the next ready
//! sample (queued again). A merged sample is the mean of its readings' positions and RSSI, with
//! the newest stamp; it is one record of the sample log and one GP offer. Nothing is lost:
//! `accepted = emitted_readings + pending_readings()` at all times ([`MergeCounts::accounted`]),
//! and [`LinkMerger::drain_all`] hands out every waiting sample at shutdown.
//!
//! All memory is allocated by [`LinkMerger::new`]; the module is pure (no clock, no I/O).

use std::collections::VecDeque;

use crate::samplelog::LogRecord;

/// A sum of readings of one link.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Acc {
    /// Readings in it (0: empty).
    count: u32,
    /// The first reading's link input (x_tx, y_tx, x_rx, y_rx).
    anchor: [f64; 4],
    /// Sums of the readings' link inputs.
    sum_pos: [f64; 4],
    /// Sum of the readings' RSSI (dB).
    sum_rssi: f64,
    /// Newest stamp.
    stamp_ns: u64,
}

impl Acc {
    fn start(rec: &LogRecord) -> Self {
        let x = input(rec);
        Self {
            count: 1,
            anchor: x,
            sum_pos: x,
            sum_rssi: rec.rssi(),
            stamp_ns: rec.stamp_ns,
        }
    }

    fn add(&mut self, rec: &LogRecord) {
        let x = input(rec);
        for (s, v) in self.sum_pos.iter_mut().zip(x) {
            *s += v;
        }
        self.count = self.count.saturating_add(1);
        self.sum_rssi += rec.rssi();
        self.stamp_ns = self.stamp_ns.max(rec.stamp_ns);
    }

    /// Squared 4-D distance of `rec`'s link input from the anchor.
    fn d2(&self, rec: &LogRecord) -> f64 {
        let x = input(rec);
        self.anchor
            .iter()
            .zip(x)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    }

    /// The mean record (a single reading is returned exactly as it came).
    fn record(&self, tx: u16, rx: u16, single: Option<LogRecord>) -> LogRecord {
        if let Some(r) = single {
            return r;
        }
        let n = f64::from(self.count.max(1));
        let m = |i: usize| self.sum_pos[i] / n;
        LogRecord {
            stamp_ns: self.stamp_ns,
            tx,
            rx,
            rssi_db: (self.sum_rssi / n) as f32,
            tx_pos: [m(0), m(1)],
            rx_pos: [m(2), m(3)],
        }
    }
}

fn input(rec: &LogRecord) -> [f64; 4] {
    [rec.tx_pos[0], rec.tx_pos[1], rec.rx_pos[0], rec.rx_pos[1]]
}

/// One link's slots.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Link {
    /// The sample waiting for the learner (count 0: none).
    ready: Acc,
    /// The ready sample's reading when it holds exactly one (kept bit-exact).
    ready_single: Option<LogRecord>,
    /// Readings that arrived while `ready` was waiting.
    open: Acc,
    /// The open slot's reading when it holds exactly one.
    open_single: Option<LogRecord>,
}

/// What the merger did, in readings (accepted by the data rule) and merged samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MergeCounts {
    /// Accepted readings offered.
    pub offered: u64,
    /// Readings merged into a waiting slot whose first reading was within the merge radius.
    pub merged: u64,
    /// Readings merged into a waiting slot although the ends had moved further (learner
    /// behind).
    pub coarsened: u64,
    /// Readings refused: `tx` or `rx` outside the team (never happens after pairing; counted).
    pub refused: u64,
    /// Merged samples handed out (each one record and one GP offer).
    pub emitted: u64,
    /// Readings in the handed-out samples.
    pub emitted_readings: u64,
}

impl MergeCounts {
    /// `emitted_readings + refused + pending`: equals `offered`.
    pub fn accounted(&self, pending_readings: u64) -> u64 {
        self.emitted_readings + self.refused + pending_readings
    }
}

/// Per-link slots and the queue of links with a ready sample.
#[derive(Debug, Clone)]
pub struct LinkMerger {
    n: usize,
    radius2: f64,
    links: Vec<Link>,
    queue: VecDeque<u32>,
    pending_readings: u64,
    counts: MergeCounts,
}

impl LinkMerger {
    /// Slots for the directed links among `n_robots` robots; readings whose link inputs are
    /// within `radius` (m, 4-D) of an open slot's first reading merge without coarsening.
    pub fn new(n_robots: usize, radius: f64) -> Self {
        let links = n_robots * n_robots;
        let r = if radius.is_finite() {
            radius.max(0.0)
        } else {
            0.0
        };
        Self {
            n: n_robots,
            radius2: r * r,
            links: vec![Link::default(); links],
            queue: VecDeque::with_capacity(links),
            pending_readings: 0,
            counts: MergeCounts::default(),
        }
    }

    /// The counters.
    pub fn counts(&self) -> &MergeCounts {
        &self.counts
    }

    /// Readings waiting in the slots.
    pub fn pending_readings(&self) -> u64 {
        self.pending_readings
    }

    /// Links with a sample ready for the learner.
    pub fn ready_links(&self) -> usize {
        self.queue.len()
    }

    /// Takes one accepted reading.
    pub fn offer(&mut self, rec: &LogRecord) {
        self.counts.offered += 1;
        let (tx, rx) = (usize::from(rec.tx), usize::from(rec.rx));
        let k = tx * self.n + rx;
        let (true, true, Ok(k32)) = (tx < self.n, rx < self.n, u32::try_from(k)) else {
            self.counts.refused += 1;
            return;
        };
        let Some(link) = self.links.get_mut(k) else {
            self.counts.refused += 1;
            return;
        };
        self.pending_readings += 1;
        if link.ready.count == 0 {
            link.ready = Acc::start(rec);
            link.ready_single = Some(*rec);
            // At most one entry per link, and the queue has room for every link.
            self.queue.push_back(k32);
        } else if link.open.count == 0 {
            link.open = Acc::start(rec);
            link.open_single = Some(*rec);
        } else {
            if link.open.d2(rec) <= self.radius2 {
                self.counts.merged += 1;
            } else {
                self.counts.coarsened += 1;
            }
            link.open.add(rec);
            link.open_single = None;
        }
    }

    /// The oldest ready sample, if any; the link's open slot (if any) becomes ready.
    pub fn pop(&mut self) -> Option<LogRecord> {
        let k = self.queue.pop_front()?;
        let k = usize::try_from(k).ok()?;
        let n = self.n.max(1);
        let (tx, rx) = (
            u16::try_from(k / n).unwrap_or(u16::MAX),
            u16::try_from(k % n).unwrap_or(u16::MAX),
        );
        let link = self.links.get_mut(k)?;
        let out = link.ready.record(tx, rx, link.ready_single);
        let c = u64::from(link.ready.count);
        self.counts.emitted += 1;
        self.counts.emitted_readings += c;
        self.pending_readings = self.pending_readings.saturating_sub(c);
        link.ready = link.open;
        link.ready_single = link.open_single;
        link.open = Acc::default();
        link.open_single = None;
        if link.ready.count > 0
            && let Ok(k32) = u32::try_from(k)
        {
            self.queue.push_back(k32);
        }
        Some(out)
    }

    /// Hands every waiting sample to `f` (ready ones first, then the open slots behind them),
    /// leaving the merger empty: at shutdown nothing stays behind.
    pub fn drain_all(&mut self, mut f: impl FnMut(&LogRecord)) {
        while let Some(r) = self.pop() {
            f(&r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(tx: u16, rx: u16, t: u64, rssi: f32, x: f64) -> LogRecord {
        LogRecord {
            stamp_ns: t,
            tx,
            rx,
            rssi_db: rssi,
            tx_pos: [x, 0.0],
            rx_pos: [0.0, 1.0],
        }
    }

    #[test]
    fn a_learner_that_keeps_up_gets_every_reading_unmerged_in_order() {
        let mut m = LinkMerger::new(3, 0.05);
        let mut out = vec![];
        for k in 0..10u64 {
            let r = rec(
                (k % 3) as u16,
                ((k + 1) % 3) as u16,
                k,
                -20.0 - k as f32,
                0.1 * k as f64,
            );
            m.offer(&r);
            while let Some(o) = m.pop() {
                out.push(o);
            }
            assert_eq!(out.last(), Some(&r));
        }
        assert_eq!(out.len(), 10);
        let c = *m.counts();
        assert_eq!(
            (c.merged, c.coarsened, c.emitted, c.emitted_readings),
            (0, 0, 10, 10)
        );
    }

    #[test]
    fn readings_behind_a_waiting_sample_merge_into_their_mean() {
        let mut m = LinkMerger::new(2, 0.05);
        m.offer(&rec(0, 1, 1, -20.0, 0.0)); // ready
        m.offer(&rec(0, 1, 2, -22.0, 1.00)); // open
        m.offer(&rec(0, 1, 3, -24.0, 1.03)); // merged (0.03 from the anchor)
        m.offer(&rec(0, 1, 4, -26.0, 1.20)); // coarsened (0.20 from the anchor)
        m.offer(&rec(1, 0, 5, -30.0, 0.0)); // another link
        assert_eq!(m.pending_readings(), 5);
        assert_eq!(m.counts().merged, 1);
        assert_eq!(m.counts().coarsened, 1);
        assert_eq!(m.pop(), Some(rec(0, 1, 1, -20.0, 0.0)));
        assert_eq!(m.pop(), Some(rec(1, 0, 5, -30.0, 0.0)));
        // The open slot became ready behind the other link: mean of three readings.
        let r = m.pop().unwrap();
        assert_eq!((r.tx, r.rx, r.stamp_ns), (0, 1, 4));
        assert!((r.rssi() - -24.0).abs() < 1e-6);
        assert!((r.tx_pos[0] - (1.0 + 1.03 + 1.2) / 3.0).abs() < 1e-12);
        assert_eq!(r.rx_pos, [0.0, 1.0]);
        assert_eq!(m.pop(), None);
        let c = *m.counts();
        assert_eq!(c.accounted(m.pending_readings()), c.offered);
        assert_eq!(c.emitted_readings, 5);
    }

    #[test]
    fn bad_ids_are_refused_and_counted() {
        let mut m = LinkMerger::new(2, 0.05);
        m.offer(&rec(2, 0, 1, -20.0, 0.0));
        m.offer(&rec(0, 7, 1, -20.0, 0.0));
        assert_eq!(m.counts().refused, 2);
        assert_eq!(m.pop(), None);
        assert_eq!(m.counts().accounted(0), 2);
    }

    /// Hands out one sample and checks it against the brute-force record of its link's
    /// waiting readings: it is the mean of the oldest ones (ending at its stamp).
    fn pop_and_check(m: &mut LinkMerger, waiting: &mut [Vec<LogRecord>], n: usize) {
        let Some(r) = m.pop() else { return };
        let w = &mut waiting[usize::from(r.tx) * n + usize::from(r.rx)];
        // Stamps are unique and increasing: the sample ends at the reading with its stamp.
        let c = w.iter().position(|x| x.stamp_ns == r.stamp_ns).unwrap() + 1;
        let taken: Vec<LogRecord> = w.drain(..c).collect();
        let mean = taken.iter().map(LogRecord::rssi).sum::<f64>() / c as f64;
        assert!((r.rssi() - mean).abs() < 1e-4, "{} vs {mean}", r.rssi());
        let mx = taken.iter().map(|x| x.tx_pos[0]).sum::<f64>() / c as f64;
        assert!((r.tx_pos[0] - mx).abs() < 1e-9);
    }

    proptest::proptest! {
        /// Whatever the interleaving of offers and pops: every reading is handed out exactly
        /// once, per link in arrival order, as part of a sample that is the brute-force mean of
        /// its readings; the queue never holds more than one entry per link.
        #[test]
        fn nothing_is_lost_and_means_are_exact(
            ops in proptest::collection::vec((0u16..4, 0u16..4, -60i32..0, 0u8..4), 0..300),
        ) {
            let n = 4usize;
            let mut m = LinkMerger::new(n, 0.05);
            let mut waiting: Vec<Vec<LogRecord>> = vec![vec![]; n * n];
            for (t, (tx, rx, rssi, op)) in ops.into_iter().enumerate() {
                if op == 0 {
                    pop_and_check(&mut m, &mut waiting, n);
                    continue;
                }
                let r = rec(tx, rx, t as u64 + 1, rssi as f32, f64::from(rssi) * 0.01);
                m.offer(&r);
                waiting[usize::from(tx) * n + usize::from(rx)].push(r);
                proptest::prop_assert!(m.ready_links() <= n * n);
            }
            while m.ready_links() > 0 {
                pop_and_check(&mut m, &mut waiting, n);
            }
            proptest::prop_assert!(waiting.iter().all(Vec::is_empty));
            proptest::prop_assert_eq!(m.pending_readings(), 0);
            let c = *m.counts();
            proptest::prop_assert_eq!(c.accounted(0), c.offered);
        }
    }
}
