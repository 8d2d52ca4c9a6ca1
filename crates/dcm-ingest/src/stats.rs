//! Counters of the whole process, gathered from the parts once per summary, and the
//! once-per-second summary line.

use std::fmt::Write as _;

use dcm_config::GateCounts;
use dcm_core::data::IngestCounts;

use crate::merge::MergeCounts;
use crate::pairing::{DropReason, PairingCounts};
use crate::samplelog::LogCounters;

/// Counters of the loop itself (IPC and publishing).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopCounters {
    /// Loop iterations.
    pub loops: u64,
    /// RobotStates messages taken.
    pub state_msgs: u64,
    /// Robot entries in them.
    pub state_entries: u64,
    /// RSSI batches taken.
    pub batches: u64,
    /// RSSI samples in them.
    pub samples_received: u64,
    /// RSSI batches missing from the publisher's sequence: overwritten in the queue before
    /// ingest took them (their readings were never seen), or rejected by the checks.
    pub batches_lost: u64,
    /// Messages rejected by the header/count checks (both services).
    pub msgs_rejected: u64,
    /// Failed receives (iceoryx2 errors).
    pub ipc_errors: u64,
    /// Snapshots published.
    pub published: u64,
    /// Failed publishes.
    pub publish_errors: u64,
    /// Time of the last publish (ns).
    pub publish_last_ns: u64,
    /// Longest publish (ns).
    pub publish_max_ns: u64,
    /// Sum of publish times (ns).
    pub publish_sum_ns: u64,
    /// Loops that stopped taking batches at the per-loop cap.
    pub capped_loops: u64,
    /// Failed log writes reported by the loop.
    pub log_errors: u64,
}

/// Everything, at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IngestStats {
    /// Loop and IPC.
    pub loop_: LoopCounters,
    /// Pairing.
    pub pairing: PairingCounts,
    /// Data rule and GP.
    pub learn: IngestCounts,
    /// Samples replayed at start.
    pub replayed: u64,
    /// Records persisted since start (each a reading R >= psi, or the mean of several of one
    /// link, [`crate::merge`]).
    pub accepted: u64,
    /// Readings accepted by the data rule and the gates since start (finite, plausible,
    /// R >= psi): `merge.emitted_readings + merge_pending`.
    pub readings_accepted: u64,
    /// The per-link merging of accepted readings.
    pub merge: MergeCounts,
    /// Accepted readings waiting in the merger now.
    pub merge_pending: u64,
    /// Links with a sample ready for the learner now.
    pub merge_ready: usize,
    /// Records written to the log at shutdown without a GP update.
    pub deferred: u64,
    /// GP update failures.
    pub gp_errors: u64,
    /// GP size now.
    pub gp_len: usize,
    /// Readings waiting for a newer pose now.
    pub pending: usize,
    /// Log writer.
    pub log: LogCounters,
    /// Poses dropped by the plausibility gate, per robot and reason.
    pub gated_poses: GateCounts,
    /// RSSI readings dropped by the plausibility gate before pairing (per receiver, reason).
    pub gated_readings: GateCounts,
    /// Paired samples dropped by the record gate before the log and the GP.
    pub gated_samples: GateCounts,
    /// Logged records dropped by the record gate on replay.
    pub gated_replay: GateCounts,
}

fn delta(a: u64, b: u64) -> u64 {
    a.saturating_sub(b)
}

impl IngestStats {
    /// The summary line for the interval since `prev` (rates) with current sizes.
    pub fn summary_since(&self, prev: &IngestStats) -> String {
        let (c, p) = (self, prev);
        let mut s = String::with_capacity(256);
        let published = delta(c.loop_.published, p.loop_.published);
        let pub_avg_us = delta(c.loop_.publish_sum_ns, p.loop_.publish_sum_ns)
            .checked_div(published)
            .unwrap_or(0)
            / 1000;
        let _ = write!(
            s,
            "rx {} paired {} (held {}) accepted {} below_psi {} rejected {} dropped {}",
            delta(c.loop_.samples_received, p.loop_.samples_received),
            delta(c.pairing.paired(), p.pairing.paired()),
            delta(c.pairing.held, p.pairing.held),
            delta(c.readings_accepted, p.readings_accepted),
            delta(c.learn.below_psi, p.learn.below_psi),
            delta(c.learn.rejected, p.learn.rejected),
            delta(c.pairing.dropped_total(), p.pairing.dropped_total()),
        );
        let mut first = true;
        for r in DropReason::ALL {
            let d = delta(c.pairing.dropped[r.index()], p.pairing.dropped[r.index()]);
            if d > 0 {
                let _ = write!(s, "{}{}={d}", if first { " [" } else { " " }, r.name());
                first = false;
            }
        }
        if !first {
            s.push(']');
        }
        let _ = write!(
            s,
            " | learned {} samples (link merge: merged {} coarsened {}; waiting {} readings, {} links)",
            delta(c.accepted, p.accepted),
            delta(c.merge.merged, p.merge.merged),
            delta(c.merge.coarsened, p.merge.coarsened),
            c.merge_pending,
            c.merge_ready,
        );
        let _ = write!(
            s,
            " | gp q {} merged {} appended {} evicted {} errors {} | pending {} | log {} | pub {} avg {} us max {} us",
            c.gp_len,
            delta(c.learn.merged, p.learn.merged),
            delta(c.learn.appended, p.learn.appended),
            delta(c.learn.evicted, p.learn.evicted),
            delta(c.gp_errors, p.gp_errors),
            c.pending,
            delta(c.log.written, p.log.written),
            published,
            pub_avg_us,
            c.loop_.publish_max_ns / 1000,
        );
        let _ = write!(
            s,
            " | loops {} states {}",
            delta(c.loop_.loops, p.loop_.loops),
            delta(c.loop_.state_msgs, p.loop_.state_msgs),
        );
        let gated = [
            ("poses", &c.gated_poses, &p.gated_poses),
            ("readings", &c.gated_readings, &p.gated_readings),
            ("samples", &c.gated_samples, &p.gated_samples),
        ];
        for (what, cur, prev) in gated {
            let d = cur.total().saturating_sub(prev.total());
            if d > 0 {
                let _ = write!(
                    s,
                    " | implausible {what} {d} (since start: {})",
                    cur.describe()
                );
            }
        }
        let problems = delta(c.loop_.msgs_rejected, p.loop_.msgs_rejected)
            + delta(c.loop_.batches_lost, p.loop_.batches_lost)
            + delta(c.loop_.ipc_errors, p.loop_.ipc_errors)
            + delta(c.loop_.publish_errors, p.loop_.publish_errors)
            + delta(c.log.write_errors, p.log.write_errors)
            + delta(c.log.dropped, p.log.dropped);
        if problems > 0 {
            let _ = write!(
                s,
                " | batches_lost {} msgs_rejected {} ipc_errors {} publish_errors {} log_write_errors {} log_dropped {}",
                delta(c.loop_.batches_lost, p.loop_.batches_lost),
                delta(c.loop_.msgs_rejected, p.loop_.msgs_rejected),
                delta(c.loop_.ipc_errors, p.loop_.ipc_errors),
                delta(c.loop_.publish_errors, p.loop_.publish_errors),
                delta(c.log.write_errors, p.log.write_errors),
                delta(c.log.dropped, p.log.dropped),
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_shows_deltas_and_nonzero_drop_reasons() {
        let prev = IngestStats::default();
        let mut cur = IngestStats::default();
        cur.loop_.samples_received = 10;
        cur.pairing.immediate = 7;
        cur.pairing.dropped[DropReason::TooOld.index()] = 3;
        cur.readings_accepted = 5;
        cur.accepted = 4;
        cur.merge.merged = 1;
        cur.learn.below_psi = 2;
        cur.gp_len = 4;
        cur.loop_.published = 2;
        cur.loop_.publish_sum_ns = 4_000;
        let s = cur.summary_since(&prev);
        assert!(
            s.starts_with("rx 10 paired 7 (held 0) accepted 5 below_psi 2"),
            "{s}"
        );
        assert!(s.contains("dropped 3 [too_old=3]"), "{s}");
        assert!(s.contains("gp q 4"), "{s}");
        assert!(s.contains("learned 4 samples (link merge: merged 1"), "{s}");
        assert!(s.contains("pub 2 avg 2 us"), "{s}");
        assert!(!s.contains("ipc_errors"), "{s}");
        assert!(cur.summary_since(&cur).starts_with("rx 0 paired 0"));
    }
}
