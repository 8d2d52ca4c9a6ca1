//! RSSI batching: samples collected during one loop iteration are published as [`RssiBatch`]
//! messages of at most [`MAX_LINKS`] samples each; a full batch is sent and another started,
//! so no entry is lost silently. Pure: the publishing is a callback.

use dcm_msgs::{MAX_LINKS, MsgError, RssiBatch, RssiSample};

/// Most samples waiting between two publishes (16 full batches). Beyond it samples are
/// dropped and counted; with one publish per loop iteration it is never reached in practice.
pub const MAX_PENDING: usize = 16 * MAX_LINKS;

/// What one [`RssiBatcher::publish`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchStats {
    /// Batches sent.
    pub batches: u64,
    /// Samples in the sent batches.
    pub samples: u64,
    /// Samples of batches whose publish failed (lost, counted).
    pub lost: u64,
    /// Failed publishes.
    pub failures: u64,
}

/// Collects RSSI samples and hands them out in batches.
#[derive(Debug, Clone)]
pub struct RssiBatcher {
    pending: Vec<RssiSample>,
    capacity: usize,
    max_pending: usize,
    overflow: u64,
}

impl Default for RssiBatcher {
    fn default() -> Self {
        Self::new()
    }
}

impl RssiBatcher {
    /// Batches of [`MAX_LINKS`] (the capacity of an [`RssiBatch`]).
    pub fn new() -> Self {
        Self::with_capacity(MAX_LINKS, MAX_PENDING)
    }

    /// Batches of `capacity` samples (at least 1, at most [`MAX_LINKS`]), at most `max_pending`
    /// samples waiting.
    pub fn with_capacity(capacity: usize, max_pending: usize) -> Self {
        let capacity = capacity.clamp(1, MAX_LINKS);
        Self {
            pending: Vec::with_capacity(capacity),
            capacity,
            max_pending,
            overflow: 0,
        }
    }

    /// Samples per batch.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Samples waiting.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Samples dropped because too many were waiting.
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// Adds a sample; false (and counted in [`RssiBatcher::overflow`]) when too many are
    /// waiting.
    pub fn push(&mut self, sample: RssiSample) -> bool {
        if self.pending.len() >= self.max_pending {
            self.overflow = self.overflow.saturating_add(1);
            return false;
        }
        self.pending.push(sample);
        true
    }

    /// Hands every waiting sample to `send`, in arrival order, in chunks of at most
    /// [`RssiBatcher::capacity`], then forgets them. A failed chunk is counted as lost.
    pub fn publish<E>(
        &mut self,
        mut send: impl FnMut(&[RssiSample]) -> Result<(), E>,
    ) -> BatchStats {
        let mut stats = BatchStats::default();
        for chunk in self.pending.chunks(self.capacity) {
            let n = chunk.len() as u64;
            match send(chunk) {
                Ok(()) => {
                    stats.batches += 1;
                    stats.samples += n;
                }
                Err(_) => {
                    stats.failures += 1;
                    stats.lost += n;
                }
            }
        }
        self.pending.clear();
        stats
    }
}

/// Writes `samples` into a freshly initialised batch (`fill` of an in-place publish).
pub fn fill_batch(batch: &mut RssiBatch, samples: &[RssiSample]) -> Result<(), MsgError> {
    batch.clear();
    for s in samples {
        batch.push(*s)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_msgs::Message;

    fn sample(k: u64) -> RssiSample {
        RssiSample {
            tx: (k % 7) as u16,
            rx: (k % 5) as u16,
            rssi_db: -(k as f32),
            stamp_ns: k,
        }
    }

    #[test]
    fn splits_into_full_batches_in_order() {
        let mut b = RssiBatcher::with_capacity(4, 100);
        for k in 0..10 {
            assert!(b.push(sample(k)));
        }
        let mut seen: Vec<Vec<u64>> = Vec::new();
        let stats = b.publish(|chunk| {
            seen.push(chunk.iter().map(|s| s.stamp_ns).collect());
            Ok::<(), ()>(())
        });
        // Oracle: 10 = 4 + 4 + 2, order kept.
        assert_eq!(seen, vec![vec![0, 1, 2, 3], vec![4, 5, 6, 7], vec![8, 9]]);
        assert_eq!(
            stats,
            BatchStats {
                batches: 3,
                samples: 10,
                lost: 0,
                failures: 0
            }
        );
        assert_eq!(b.pending(), 0);
        // Nothing waiting: nothing sent.
        assert_eq!(b.publish(|_| Err::<(), ()>(())), BatchStats::default());
    }

    #[test]
    fn real_batches_split_at_max_links() {
        let mut b = RssiBatcher::new();
        let total = 2 * MAX_LINKS + 1;
        for k in 0..total as u64 {
            b.push(sample(k));
        }
        let mut msg = Box::<RssiBatch>::new_uninit();
        let msg = RssiBatch::init_in_place(&mut msg);
        let mut counts = Vec::new();
        let mut next = 0u64;
        let stats = b.publish(|chunk| {
            fill_batch(msg, chunk)?;
            msg.validate()?;
            let s = msg.as_slice()?;
            counts.push(s.len());
            for x in s {
                assert_eq!(x.stamp_ns, next);
                next += 1;
            }
            Ok::<(), MsgError>(())
        });
        assert_eq!(counts, vec![MAX_LINKS, MAX_LINKS, 1]);
        assert_eq!(stats.samples, total as u64);
        // A chunk larger than the batch is refused by fill_batch, not truncated.
        let too_many = vec![sample(0); MAX_LINKS + 1];
        assert!(matches!(
            fill_batch(msg, &too_many),
            Err(MsgError::Full { .. })
        ));
    }

    #[test]
    fn failures_and_overflow_are_counted() {
        let mut b = RssiBatcher::with_capacity(2, 5);
        for k in 0..7 {
            b.push(sample(k));
        }
        assert_eq!(b.overflow(), 2);
        let mut calls = 0;
        let stats = b.publish(|_| {
            calls += 1;
            if calls == 2 { Err(()) } else { Ok(()) }
        });
        assert_eq!(
            stats,
            BatchStats {
                batches: 2,
                samples: 3,
                lost: 2,
                failures: 1
            }
        );
    }
}
