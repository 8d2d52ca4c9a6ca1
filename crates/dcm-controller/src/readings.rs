//! The newest RSSI reading of every directed link, and the measured strong-connectivity graph
//! of Sec. III-C: the pair (i, j) is an edge of G when both directions are strong now,
//! R_ij >= eps and R_ji >= eps (the same rule as the offline run, `dcm-sim`).
//!
//! The table is n x n, preallocated; a reading older than `reading_max_age` no longer counts
//! as measured.

use dcm_msgs::RssiSample;

/// Marks an id that is not in the team.
const NOT_IN_TEAM: usize = usize::MAX;

/// The newest reading of each directed link `tx -> rx` (the value `rx` measured from `tx`).
#[derive(Debug, Clone)]
pub struct ReadingTable {
    n: usize,
    /// `index[id]`: team index of robot `id`, or [`NOT_IN_TEAM`].
    index: Vec<usize>,
    /// `rssi[tx * n + rx]` (dB).
    rssi: Vec<f32>,
    /// Measurement time of `rssi` (`CLOCK_MONOTONIC` ns); 0 = never measured.
    stamp: Vec<u64>,
    accepted: u64,
    rejected: u64,
}

impl ReadingTable {
    /// An empty table for the team `ids` (team order).
    pub fn new(ids: &[u16]) -> Self {
        let n = ids.len();
        let top = ids.iter().copied().max().map_or(0, usize::from);
        let mut index = vec![NOT_IN_TEAM; top + 1];
        for (i, &id) in ids.iter().enumerate() {
            index[usize::from(id)] = i;
        }
        Self {
            n,
            index,
            rssi: vec![0.0; n * n],
            stamp: vec![0; n * n],
            accepted: 0,
            rejected: 0,
        }
    }

    /// Team size.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an empty team.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    fn team_index(&self, id: u16) -> Option<usize> {
        self.index
            .get(usize::from(id))
            .copied()
            .filter(|&i| i != NOT_IN_TEAM)
    }

    /// Stores one sample if it is valid and at least as new as the stored one. Rejected (and
    /// counted): ids outside the team, `tx == rx`, non-finite RSSI, stamp 0, a stamp more
    /// than `future_ns` after `now_ns`. An older sample than the stored one is ignored
    /// (neither accepted nor rejected). Returns true when stored.
    pub fn insert(&mut self, s: &RssiSample, now_ns: u64, future_ns: u64) -> bool {
        let (Some(tx), Some(rx)) = (self.team_index(s.tx), self.team_index(s.rx)) else {
            self.rejected += 1;
            return false;
        };
        if tx == rx
            || !s.rssi_db.is_finite()
            || s.stamp_ns == 0
            || s.stamp_ns > now_ns.saturating_add(future_ns)
        {
            self.rejected += 1;
            return false;
        }
        let k = tx * self.n + rx;
        if s.stamp_ns < self.stamp[k] {
            return false;
        }
        self.rssi[k] = s.rssi_db;
        self.stamp[k] = s.stamp_ns;
        self.accepted += 1;
        true
    }

    /// [`ReadingTable::insert`] for every sample of a batch.
    pub fn ingest(&mut self, samples: &[RssiSample], now_ns: u64, future_ns: u64) {
        for s in samples {
            self.insert(s, now_ns, future_ns);
        }
    }

    /// The stored reading of `tx -> rx` (team indices) and its stamp.
    pub fn reading(&self, tx: usize, rx: usize) -> Option<(f32, u64)> {
        let k = tx.checked_mul(self.n)?.checked_add(rx)?;
        if tx >= self.n || rx >= self.n || self.stamp[k] == 0 {
            return None;
        }
        Some((self.rssi[k], self.stamp[k]))
    }

    /// Writes the current readings: `out[tx * n + rx]` is the stored reading (dB) when it is
    /// at most `max_age_ns` old, NaN otherwise (none, or too old). The candidate rule on
    /// them is the policy's ([`dcm_core::policy::measured_graph`]).
    pub fn current(&self, now_ns: u64, max_age_ns: u64, out: &mut [f64]) {
        for (k, o) in out.iter_mut().enumerate().take(self.n * self.n) {
            *o = if self.stamp[k] != 0 && dcm_msgs::age_ns(self.stamp[k], now_ns) <= max_age_ns {
                f64::from(self.rssi[k])
            } else {
                f64::NAN
            };
        }
    }

    /// Samples stored since start.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Samples rejected since start.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(tx: u16, rx: u16, rssi_db: f32, stamp_ns: u64) -> RssiSample {
        RssiSample {
            tx,
            rx,
            rssi_db,
            stamp_ns,
        }
    }

    #[test]
    fn measured_needs_both_directions_fresh_and_strong() {
        let mut t = ReadingTable::new(&[0, 1, 2]);
        let now = 5_000_000_000;
        let age = 1_000_000_000;
        let fut = 100_000_000;
        t.ingest(
            &[
                sample(0, 1, -20.0, now),
                sample(1, 0, -24.9, now),
                // 0 <-> 2: one direction weak.
                sample(0, 2, -10.0, now),
                sample(2, 0, -25.1, now),
                // 1 <-> 2: strong but one direction too old.
                sample(1, 2, -10.0, now),
                sample(2, 1, -10.0, now - age - 1),
            ],
            now,
            fut,
        );
        let mut m = [true; 9];
        measured(&t, now, age, &mut m);
        // Oracle: the pairs written out by hand.
        let expect = [
            false, true, false, //
            true, false, false, //
            false, false, false,
        ];
        assert_eq!(m, expect);
        // Exactly eps counts as strong.
        t.insert(&sample(2, 0, -25.0, now), now, fut);
        measured(&t, now, age, &mut m);
        assert!(m[2] && m[6]);
        // Later, everything has aged out.
        measured(&t, now + 2 * age, age, &mut m);
        assert_eq!(m, [false; 9]);
    }

    /// The candidate rule of the policy on the table's current readings.
    fn measured(t: &ReadingTable, now: u64, age: u64, m: &mut [bool]) {
        let mut cur = vec![0.0; t.len() * t.len()];
        t.current(now, age, &mut cur);
        dcm_core::policy::measured_graph(t.len(), &cur, -25.0, m);
    }

    #[test]
    fn bad_samples_are_rejected_and_older_ones_ignored() {
        let mut t = ReadingTable::new(&[0, 1]);
        let now = 1_000_000_000;
        let fut = 100_000_000;
        assert!(!t.insert(&sample(0, 7, -20.0, now), now, fut)); // not in the team
        assert!(!t.insert(&sample(1, 1, -20.0, now), now, fut)); // self link
        assert!(!t.insert(&sample(0, 1, f32::NAN, now), now, fut));
        assert!(!t.insert(&sample(0, 1, -20.0, 0), now, fut));
        assert!(!t.insert(&sample(0, 1, -20.0, now + 2 * fut), now, fut));
        assert_eq!(t.rejected(), 5);
        assert!(t.insert(&sample(0, 1, -20.0, now), now, fut));
        assert!(!t.insert(&sample(0, 1, -40.0, now - 1), now, fut));
        assert_eq!(t.reading(0, 1), Some((-20.0, now)));
        assert_eq!(t.reading(1, 0), None);
        assert_eq!(t.reading(5, 0), None);
        assert_eq!((t.accepted(), t.rejected()), (1, 5));
    }
}
