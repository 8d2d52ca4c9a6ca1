//! Tick-time statistics over the last second, from a preallocated ring buffer (no allocation
//! per tick or per summary).

/// The most recent tick times (us), up to a fixed capacity.
#[derive(Debug, Clone)]
pub struct TickRing {
    buf: Vec<u32>,
    head: usize,
    len: usize,
    scratch: Vec<u32>,
}

impl TickRing {
    /// A ring holding the last `capacity` (>= 1) values.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            buf: vec![0; capacity],
            head: 0,
            len: 0,
            scratch: vec![0; capacity],
        }
    }

    /// A ring for one second of ticks at `rate_hz`, with some room.
    pub fn for_rate(rate_hz: f64) -> Self {
        let per_second = if rate_hz.is_finite() && rate_hz > 0.0 {
            rate_hz.ceil() as usize
        } else {
            1
        };
        Self::new(per_second + per_second / 2 + 4)
    }

    /// Records one value (the oldest is overwritten when full).
    pub fn push(&mut self, v: u32) {
        let cap = self.buf.len();
        self.buf[self.head] = v;
        self.head = (self.head + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    /// Values held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The median (the upper one for an even count) and the maximum of the held values.
    pub fn p50_max(&mut self) -> Option<(u32, u32)> {
        if self.len == 0 {
            return None;
        }
        let cap = self.buf.len();
        let start = (self.head + cap - self.len) % cap;
        for k in 0..self.len {
            self.scratch[k] = self.buf[(start + k) % cap];
        }
        let s = &mut self.scratch[..self.len];
        let max = s.iter().copied().max().unwrap_or(0);
        let mid = s.len() / 2;
        let (_, p50, _) = s.select_nth_unstable(mid);
        Some((*p50, max))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn median_and_max_equal_sorting_the_last_values(
            values in proptest::collection::vec(0u32..100_000, 1..80),
            cap in 1usize..40,
        ) {
            let mut r = TickRing::new(cap);
            for &v in &values {
                r.push(v);
            }
            // Oracle: sort the last `cap` values.
            let mut last: Vec<u32> = values.iter().rev().take(cap).copied().collect();
            last.sort_unstable();
            let (p50, max) = r.p50_max().unwrap();
            prop_assert_eq!(r.len(), last.len());
            prop_assert_eq!(max, *last.last().unwrap());
            prop_assert_eq!(p50, last[last.len() / 2]);
        }
    }

    #[test]
    fn empty_and_cleared() {
        let mut r = TickRing::for_rate(20.0);
        assert_eq!(r.p50_max(), None);
        r.push(5);
        assert_eq!(r.p50_max(), Some((5, 5)));
        r.clear();
        assert!(r.is_empty());
        assert_eq!(r.p50_max(), None);
    }
}
