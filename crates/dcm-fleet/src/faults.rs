//! Fault injection on one direction of one robot's link: independent loss and a fixed delay.

use std::collections::VecDeque;
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Loss probability and added latency of a link direction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Probability in `[0, 1]` that a datagram is dropped.
    pub loss: f64,
    /// Time a datagram is held before it is passed on.
    pub delay: Duration,
}

/// Counters of a [`Link`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Datagrams offered.
    pub offered: u64,
    /// Datagrams dropped by the loss model.
    pub dropped: u64,
}

/// A FIFO of datagrams with their due times. A fixed delay keeps the order, so the queue is
/// sorted by due time.
#[derive(Debug)]
pub struct Link {
    faults: Faults,
    rng: ChaCha8Rng,
    queue: VecDeque<(Duration, Vec<u8>)>,
    stats: LinkStats,
}

impl Link {
    /// A link with `faults`, its loss decisions drawn from `rng`.
    pub fn new(faults: Faults, rng: ChaCha8Rng) -> Self {
        Self {
            faults,
            rng,
            queue: VecDeque::new(),
            stats: LinkStats::default(),
        }
    }

    /// Offers a datagram at time `now`: dropped with the loss probability, else queued until
    /// `now + delay`. Returns `true` if it was queued.
    pub fn offer(&mut self, now: Duration, datagram: &[u8]) -> bool {
        self.stats.offered = self.stats.offered.saturating_add(1);
        // random() is in [0, 1): loss 0 never drops, loss 1 always does.
        if self.faults.loss > 0.0 && self.rng.random::<f64>() < self.faults.loss {
            self.stats.dropped = self.stats.dropped.saturating_add(1);
            return false;
        }
        self.queue
            .push_back((now.saturating_add(self.faults.delay), datagram.to_vec()));
        true
    }

    /// The oldest queued datagram if it is due at `now`.
    pub fn pop_due(&mut self, now: Duration) -> Option<Vec<u8>> {
        if self.queue.front().is_some_and(|(due, _)| *due <= now) {
            self.queue.pop_front().map(|(_, d)| d)
        } else {
            None
        }
    }

    /// Removes every queued datagram regardless of its due time (used at exit).
    pub fn drain_all(&mut self) -> impl Iterator<Item = Vec<u8>> + '_ {
        self.queue.drain(..).map(|(_, d)| d)
    }

    /// Due time of the oldest queued datagram.
    pub fn next_due(&self) -> Option<Duration> {
        self.queue.front().map(|(due, _)| *due)
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn link(loss: f64, delay_ms: u64, seed: u64) -> Link {
        Link::new(
            Faults {
                loss,
                delay: Duration::from_millis(delay_ms),
            },
            ChaCha8Rng::seed_from_u64(seed),
        )
    }

    #[test]
    fn no_faults_pass_everything_at_once_in_order() {
        let mut l = link(0.0, 0, 1);
        for k in 0u8..10 {
            assert!(l.offer(Duration::from_millis(u64::from(k)), &[k]));
        }
        let got: Vec<u8> = std::iter::from_fn(|| l.pop_due(Duration::from_millis(9)))
            .map(|d| d[0])
            .collect();
        assert_eq!(got, (0..10).collect::<Vec<_>>());
        assert_eq!(
            l.stats(),
            LinkStats {
                offered: 10,
                dropped: 0
            }
        );
    }

    #[test]
    fn delay_holds_until_due() {
        let mut l = link(0.0, 100, 1);
        l.offer(Duration::from_millis(5), b"a");
        l.offer(Duration::from_millis(30), b"b");
        assert_eq!(l.next_due(), Some(Duration::from_millis(105)));
        assert_eq!(l.pop_due(Duration::from_millis(104)), None);
        assert_eq!(
            l.pop_due(Duration::from_millis(105)).as_deref(),
            Some(&b"a"[..])
        );
        assert_eq!(l.pop_due(Duration::from_millis(129)), None);
        assert_eq!(l.drain_all().count(), 1);
        assert_eq!(l.next_due(), None);
    }

    #[test]
    fn full_loss_drops_everything() {
        let mut l = link(1.0, 0, 7);
        for _ in 0..10_000 {
            assert!(!l.offer(Duration::ZERO, b"x"));
        }
        assert_eq!(l.pop_due(Duration::MAX), None);
        assert_eq!(l.stats().dropped, 10_000);
    }

    #[test]
    fn loss_rate_is_binomial() {
        // n = 20000, p = 0.3: sd = sqrt(n p (1 - p)) ~ 64.8; allow 5 sd.
        for seed in 0..5 {
            let mut l = link(0.3, 0, seed);
            let n = 20_000u64;
            for _ in 0..n {
                l.offer(Duration::ZERO, b"x");
            }
            let dropped = l.stats().dropped as f64;
            let (mean, sd) = (n as f64 * 0.3, (n as f64 * 0.3 * 0.7).sqrt());
            assert!((dropped - mean).abs() < 5.0 * sd, "seed {seed}: {dropped}");
        }
    }
}
