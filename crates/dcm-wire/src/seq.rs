//! Receive-side sequence tracking with RFC 1982 serial-number arithmetic on `u32`.

use std::collections::BTreeMap;

/// `true` if sequence number `a` is newer than `b` (RFC 1982, SERIAL_BITS = 32): the forward
/// distance from `b` to `a`, modulo 2^32, is in `1..2^31`. A distance of exactly 2^31 is
/// undefined in RFC 1982 and treated as *not* newer.
pub const fn seq_newer(a: u32, b: u32) -> bool {
    let d = a.wrapping_sub(b);
    d != 0 && d < (1 << 31)
}

/// Outcome of offering one sequence number to a [`SeqTracker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than everything seen so far: accept. `lost` sequence numbers were skipped since the
    /// previous accepted one (0 for the first packet or the next in order).
    Accepted {
        /// Number of skipped sequence numbers.
        lost: u32,
    },
    /// Same sequence number as the newest accepted packet: drop.
    Duplicate,
    /// Older than the newest accepted packet (reordered, replayed, or 2^31 away): drop.
    Old,
}

impl SeqVerdict {
    /// `true` for [`SeqVerdict::Accepted`].
    pub const fn is_accepted(self) -> bool {
        matches!(self, SeqVerdict::Accepted { .. })
    }
}

/// Tracks one sender's stream (one sender, one direction). Keeps only the newest accepted
/// sequence number, so a late packet is dropped as [`SeqVerdict::Old`] even if it was counted
/// as lost when the gap was first seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    newest: Option<u32>,
}

impl SeqTracker {
    /// A tracker that has seen nothing; it accepts any first sequence number.
    pub const fn new() -> Self {
        Self { newest: None }
    }

    /// Classifies `seq` and, if accepted, makes it the newest.
    pub fn check(&mut self, seq: u32) -> SeqVerdict {
        let Some(newest) = self.newest else {
            self.newest = Some(seq);
            return SeqVerdict::Accepted { lost: 0 };
        };
        if seq == newest {
            SeqVerdict::Duplicate
        } else if seq_newer(seq, newest) {
            self.newest = Some(seq);
            SeqVerdict::Accepted {
                lost: seq.wrapping_sub(newest) - 1,
            }
        } else {
            SeqVerdict::Old
        }
    }

    /// The newest accepted sequence number, if any.
    pub const fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// Forgets the stream (e.g. after the sender restarted); the next number is accepted.
    pub fn reset(&mut self) {
        self.newest = None;
    }
}

/// One [`SeqTracker`] per peer id (the base station's receive side).
#[derive(Debug, Clone, Default)]
pub struct SeqTable {
    trackers: BTreeMap<u16, SeqTracker>,
}

impl SeqTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies `seq` from `peer`; the first packet of an unseen peer is accepted.
    pub fn check(&mut self, peer: u16, seq: u32) -> SeqVerdict {
        self.trackers.entry(peer).or_default().check(seq)
    }

    /// Forgets `peer`'s stream.
    pub fn reset(&mut self, peer: u16) {
        self.trackers.remove(&peer);
    }

    /// The tracker of `peer`, if it has sent anything.
    pub fn get(&self, peer: u16) -> Option<&SeqTracker> {
        self.trackers.get(&peer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newer_at_the_half_range_boundary() {
        assert!(seq_newer(1, 0));
        assert!(seq_newer(0, u32::MAX));
        assert!(seq_newer((1 << 31) - 1, 0));
        assert!(!seq_newer(1 << 31, 0));
        assert!(!seq_newer(0, 1 << 31));
        assert!(!seq_newer(5, 5));
    }

    #[test]
    fn table_keeps_peers_apart() {
        let mut t = SeqTable::new();
        assert_eq!(t.check(1, 10), SeqVerdict::Accepted { lost: 0 });
        assert_eq!(t.check(2, 3), SeqVerdict::Accepted { lost: 0 });
        assert_eq!(t.check(1, 10), SeqVerdict::Duplicate);
        assert_eq!(t.check(2, 6), SeqVerdict::Accepted { lost: 2 });
        t.reset(1);
        assert_eq!(t.check(1, 0), SeqVerdict::Accepted { lost: 0 });
        assert_eq!(t.get(2).and_then(SeqTracker::newest), Some(6));
    }
}
