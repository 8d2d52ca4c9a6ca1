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

use dcm_core::noise::{LinkNoiseTable, NoiseEstimate};

use crate::samplelog::LogRecord;

/// A record the merger can hold: one accepted reading of a directed link, or the mean of
/// several. The ingest merges [`LogRecord`]s (the sample log's f32 RSSI); the simulator
/// merges its f64 readings through the same slots ([`SimReading`]).
pub trait MergeRecord: Copy {
    /// Transmitter and receiver ids.
    fn link(&self) -> (u16, u16);
    /// The link input (x_tx, y_tx, x_rx, y_rx).
    fn input(&self) -> [f64; 4];
    /// RSSI (dB).
    fn rssi(&self) -> f64;
    /// Stamp (ns).
    fn stamp_ns(&self) -> u64;
    /// The mean record of several readings of link `tx -> rx`.
    fn mean(tx: u16, rx: u16, stamp_ns: u64, rssi: f64, input: [f64; 4]) -> Self;
}

impl MergeRecord for LogRecord {
    fn link(&self) -> (u16, u16) {
        (self.tx, self.rx)
    }
    fn input(&self) -> [f64; 4] {
        [
            self.tx_pos[0],
            self.tx_pos[1],
            self.rx_pos[0],
            self.rx_pos[1],
        ]
    }
    fn rssi(&self) -> f64 {
        LogRecord::rssi(self)
    }
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn mean(tx: u16, rx: u16, stamp_ns: u64, rssi: f64, x: [f64; 4]) -> Self {
        LogRecord {
            stamp_ns,
            tx,
            rx,
            rssi_db: rssi as f32,
            tx_pos: [x[0], x[1]],
            rx_pos: [x[2], x[3]],
        }
    }
}

/// A simulated reading (f64 RSSI, the simulator's step as its stamp), merged by the same
/// slots as the ingest's records.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimReading {
    /// Transmitter id.
    pub tx: u16,
    /// Receiver id.
    pub rx: u16,
    /// Stamp (ns).
    pub stamp_ns: u64,
    /// RSSI (dB).
    pub rssi: f64,
    /// The link input (x_tx, y_tx, x_rx, y_rx).
    pub input: [f64; 4],
}

impl MergeRecord for SimReading {
    fn link(&self) -> (u16, u16) {
        (self.tx, self.rx)
    }
    fn input(&self) -> [f64; 4] {
        self.input
    }
    fn rssi(&self) -> f64 {
        self.rssi
    }
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn mean(tx: u16, rx: u16, stamp_ns: u64, rssi: f64, input: [f64; 4]) -> Self {
        SimReading {
            tx,
            rx,
            stamp_ns,
            rssi,
            input,
        }
    }
}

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
    /// Some reading was further than the merge radius from the first one.
    coarse: bool,
}

impl Acc {
    fn start<R: MergeRecord>(rec: &R) -> Self {
        let x = rec.input();
        Self {
            count: 1,
            anchor: x,
            sum_pos: x,
            sum_rssi: rec.rssi(),
            stamp_ns: rec.stamp_ns(),
            coarse: false,
        }
    }

    /// The weight of the sample for the GP: its readings when they all lie within the merge
    /// radius of the first one (the GP would have merged them into one point one by one),
    /// else 1 (a coarsened mean stands for a stretch of the link's path, not for repeated
    /// readings at one input).
    fn weight(&self) -> u32 {
        if self.coarse { 1 } else { self.count.max(1) }
    }

    fn add<R: MergeRecord>(&mut self, rec: &R) {
        let x = rec.input();
        for (s, v) in self.sum_pos.iter_mut().zip(x) {
            *s += v;
        }
        self.count = self.count.saturating_add(1);
        self.sum_rssi += rec.rssi();
        self.stamp_ns = self.stamp_ns.max(rec.stamp_ns());
    }

    /// Squared 4-D distance of `rec`'s link input from the anchor.
    fn d2<R: MergeRecord>(&self, rec: &R) -> f64 {
        let x = rec.input();
        self.anchor
            .iter()
            .zip(x)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    }

    /// The mean record (a single reading is returned exactly as it came).
    fn record<R: MergeRecord>(&self, tx: u16, rx: u16, single: Option<R>) -> R {
        if let Some(r) = single {
            return r;
        }
        let n = f64::from(self.count.max(1));
        let mut x = [0.0; 4];
        for (xi, s) in x.iter_mut().zip(self.sum_pos) {
            *xi = s / n;
        }
        R::mean(tx, rx, self.stamp_ns, self.sum_rssi / n, x)
    }
}

/// One link's slots.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Link<R> {
    /// The sample waiting for the learner (count 0: none).
    ready: Acc,
    /// The ready sample's reading when it holds exactly one (kept bit-exact).
    ready_single: Option<R>,
    /// Readings that arrived while `ready` was waiting.
    open: Acc,
    /// The open slot's reading when it holds exactly one.
    open_single: Option<R>,
}

impl<R> Default for Link<R> {
    fn default() -> Self {
        Self {
            ready: Acc::default(),
            ready_single: None,
            open: Acc::default(),
            open_single: None,
        }
    }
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

/// Per-link slots and the queue of links with a ready sample (of [`LogRecord`]s in the
/// ingest, of [`SimReading`]s in the simulator).
#[derive(Debug, Clone)]
pub struct LinkMerger<R: MergeRecord = LogRecord> {
    n: usize,
    radius2: f64,
    links: Vec<Link<R>>,
    queue: VecDeque<u32>,
    pending_readings: u64,
    counts: MergeCounts,
    /// Each directed link's reading-noise estimate (`dcm_core::noise`), fed by every offered
    /// reading in arrival order.
    noise: LinkNoiseTable,
}

impl<R: MergeRecord> LinkMerger<R> {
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
            noise: LinkNoiseTable::new(n_robots, NoiseEstimate::Fixed),
        }
    }

    /// Estimates each link's reading noise from its offered readings (`gp.noise_estimate`).
    pub fn with_noise_estimate(mut self, estimate: NoiseEstimate) -> Self {
        self.noise = LinkNoiseTable::new(self.n, estimate);
        self
    }

    /// The per-reading noise variance of link `tx -> rx` (dB^2) for the GP
    /// (`dcm_core::gp::OnlineGp::add_with_noise`): its estimate, or `fallback` (the
    /// configured `gp.noise_var`) when estimation is off or the link has too few readings.
    pub fn reading_noise(&self, tx: u16, rx: u16, fallback: f64) -> f64 {
        self.noise
            .variance(usize::from(tx), usize::from(rx), fallback)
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
    pub fn offer(&mut self, rec: &R) {
        self.counts.offered += 1;
        let (tx, rx) = rec.link();
        let (tx, rx) = (usize::from(tx), usize::from(rx));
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
        self.noise.push(tx, rx, rec.rssi());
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
                link.open.coarse = true;
            }
            link.open.add(rec);
            link.open_single = None;
        }
    }

    /// The oldest ready sample, if any; the link's open slot (if any) becomes ready.
    pub fn pop(&mut self) -> Option<R> {
        self.pop_weighted().map(|(r, _)| r)
    }

    /// [`LinkMerger::pop`] with the sample's weight for the GP
    /// (`dcm_core::gp::OnlineGp::add_weighted`): the number of readings it merges when they
    /// all lie within the merge radius of its first one, else 1.
    pub fn pop_weighted(&mut self) -> Option<(R, u32)> {
        let k = self.queue.pop_front()?;
        let k = usize::try_from(k).ok()?;
        let n = self.n.max(1);
        let (tx, rx) = (
            u16::try_from(k / n).unwrap_or(u16::MAX),
            u16::try_from(k % n).unwrap_or(u16::MAX),
        );
        let link = self.links.get_mut(k)?;
        let out = link.ready.record(tx, rx, link.ready_single);
        let weight = link.ready.weight();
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
        Some((out, weight))
    }

    /// Hands every waiting sample to `f` (ready ones first, then the open slots behind them),
    /// leaving the merger empty: at shutdown nothing stays behind.
    pub fn drain_all(&mut self, mut f: impl FnMut(&R)) {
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
    fn each_link_gets_its_own_noise_estimate_and_others_the_fallback() {
        let est = NoiseEstimate::PerLink {
            lag: 2,
            window: 400,
            min_diffs: 10,
            confidence: 0.0,
            min_var: 0.1,
            max_var: 100.0,
        };
        let mut m = LinkMerger::new(3, 0.05).with_noise_estimate(est);
        let mut fixed = LinkMerger::new(3, 0.05);
        // Link 0 -> 1 alternates -20 +- 1 in pairs (lag-2 differences are +-2: variance 2);
        // link 2 -> 1 is constant.
        for k in 0..402u64 {
            let r = if (k / 2) % 2 == 0 { -19.0 } else { -21.0 };
            for mm in [&mut m, &mut fixed] {
                mm.offer(&rec(0, 1, k, r, 0.0));
                mm.offer(&rec(2, 1, k, -30.0, 0.0));
            }
        }
        let v01 = m.reading_noise(0, 1, 6.0);
        let df = (2.0 / 3.0) * 400.0;
        let plain = v01 * dcm_core::noise::chi2_lower_quantile(df, 0.0) / df;
        assert!((plain - 2.0).abs() < 0.05, "{v01} {plain}");
        assert_eq!(m.reading_noise(2, 1, 6.0), 0.1);
        assert_eq!(m.reading_noise(1, 0, 6.0), 6.0);
        assert_eq!(m.reading_noise(7, 0, 6.0), 6.0);
        assert_eq!(fixed.reading_noise(0, 1, 6.0), 6.0);
        // Every reading is still accounted for.
        assert_eq!(
            m.counts().accounted(m.pending_readings()),
            m.counts().offered
        );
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

    #[test]
    fn simulated_readings_merge_in_f64_through_the_same_slots() {
        let r = |t: u64, rssi: f64, x: f64| SimReading {
            tx: 1,
            rx: 0,
            stamp_ns: t,
            rssi,
            input: [x, 0.0, 0.0, 1.0],
        };
        let mut m = LinkMerger::<SimReading>::new(2, 0.05);
        let first = r(1, -20.123_456_789_012_3, 0.0);
        m.offer(&first);
        m.offer(&r(2, -21.0, 0.5));
        m.offer(&r(3, -22.1, 0.51));
        // A single reading comes out bit-exact (no f32 on the way).
        assert_eq!(m.pop_weighted(), Some((first, 1)));
        // Two readings 1 cm apart, within the radius: the GP weighs their mean as two.
        let (s, w) = m.pop_weighted().unwrap();
        assert_eq!(w, 2);
        assert_eq!((s.tx, s.rx, s.stamp_ns), (1, 0, 3));
        assert_eq!(s.rssi, (-21.0 + -22.1) / 2.0);
        assert_eq!(s.input[0], (0.5 + 0.51) / 2.0);
        assert_eq!(m.pop(), None);
        assert_eq!((m.counts().merged, m.counts().emitted_readings), (1, 3));
        // A slot with a reading beyond the radius is a coarsened mean: weight 1.
        m.offer(&r(4, -20.0, 0.0));
        m.offer(&r(5, -21.0, 0.0));
        m.offer(&r(6, -22.0, 0.01));
        m.offer(&r(7, -23.0, 0.2));
        assert_eq!(m.pop_weighted().map(|(_, w)| w), Some(1));
        assert_eq!(m.pop_weighted().map(|(s, w)| (s.stamp_ns, w)), Some((7, 1)));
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
