//! The team's certified trail: the joint configurations (x_1, ..., x_N) the team passed
//! through while the model certified its whole tree, kept so that a team whose tree loses its
//! certificate can go back the way it came (`control.retrace`).
//!
//! Why this restores connectivity without trusting the model where it is wrong: the truth of
//! a link is a function of the two positions only (a static field), so a joint configuration
//! at which the true graph was connected is connected whenever the team stands in it again.
//! Every configuration on the trail was certified when it was recorded (every tree link had
//! h >= 0; the paper's Proposition 1 keeps the true graph connected there unless the model was
//! wrong), and the first one is the start, where the team measured before it moved. Walking
//! the trail backwards revisits those configurations in the reverse order, all robots
//! together (their velocities are scaled so they reach each recorded configuration at the same
//! time). The gradient-based restoration it replaces moves the team into configurations no one
//! has measured, on the model's gradient in exactly the place the model is unsure of — and
//! every loss of the true graph in the sweeps happened then.
//!
//! Capacity is fixed at construction (a ring: the oldest configurations are overwritten), so
//! recording and retracing never allocate.

use crate::Vec2;

/// A ring of joint configurations, newest last.
#[derive(Debug, Clone)]
pub struct Trail {
    n: usize,
    cap: usize,
    /// `buf[slot * n + i]`: robot i's position in the configuration stored in `slot`.
    buf: Vec<Vec2>,
    /// Slot of the oldest configuration.
    head: usize,
    /// Configurations held.
    len: usize,
}

impl Trail {
    /// A trail for `n` robots holding at most `cap` configurations (at least 1).
    pub fn new(n: usize, cap: usize) -> Self {
        let cap = cap.max(1);
        Self {
            n,
            cap,
            buf: vec![Vec2::zeros(); n * cap],
            head: 0,
            len: 0,
        }
    }

    /// Configurations held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no configuration is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every configuration.
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The newest configuration.
    pub fn last(&self) -> Option<&[Vec2]> {
        if self.len == 0 {
            return None;
        }
        let slot = (self.head + self.len - 1) % self.cap;
        Some(&self.buf[slot * self.n..(slot + 1) * self.n])
    }

    /// The largest distance any robot is from its position in `c`.
    fn gap(x: &[Vec2], c: &[Vec2]) -> f64 {
        x.iter()
            .zip(c)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max)
    }

    /// Records `x` when it is at least `spacing` (m) from the newest configuration for some
    /// robot, or when the trail is empty; overwrites the oldest when full. True when recorded.
    pub fn record(&mut self, x: &[Vec2], spacing: f64) -> bool {
        if x.len() != self.n {
            return false;
        }
        if let Some(last) = self.last()
            && Self::gap(x, last) < spacing
        {
            return false;
        }
        let slot = if self.len < self.cap {
            self.len += 1;
            (self.head + self.len - 1) % self.cap
        } else {
            let s = self.head;
            self.head = (self.head + 1) % self.cap;
            s
        };
        self.buf[slot * self.n..(slot + 1) * self.n].copy_from_slice(x);
        true
    }

    /// The retracing controls toward the trail from `x`: drops every newest configuration
    /// within `reach` (m) of `x` for every robot (it has been revisited), keeping at least the
    /// oldest one, and writes to `u` the velocities that bring every robot to its position in
    /// the newest remaining configuration at the same time, the farthest one at `speed`
    /// (m/s), none faster than `gain` times its distance (so the last approach does not
    /// overshoot). Writes zeros and returns false when the trail is empty or `x` is already
    /// within `reach` of the oldest configuration (nothing left to retrace).
    pub fn retrace(
        &mut self,
        x: &[Vec2],
        reach: f64,
        speed: f64,
        gain: f64,
        u: &mut [Vec2],
    ) -> bool {
        u.iter_mut().for_each(|v| *v = Vec2::zeros());
        if x.len() != self.n || u.len() != self.n {
            return false;
        }
        while self.len > 1 && self.last().is_some_and(|c| Self::gap(x, c) < reach) {
            self.len -= 1;
        }
        let Some(target) = self.last() else {
            return false;
        };
        let far = Self::gap(x, target);
        if far < reach || far <= 0.0 {
            return false;
        }
        // Common time to arrival: the farthest robot at `speed`, or 1/gain near the end.
        let scale = (speed / far).min(gain);
        for ((v, a), b) in u.iter_mut().zip(x).zip(target) {
            *v = (b - a) * scale;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(n: usize, t: f64) -> Vec<Vec2> {
        (0..n)
            .map(|i| Vec2::new(t * (1.0 + i as f64 * 0.5), -t * i as f64 * 0.25))
            .collect()
    }

    #[test]
    fn records_only_after_spacing_and_wraps_when_full() {
        let mut tr = Trail::new(2, 3);
        assert!(tr.record(&cfg(2, 0.0), 0.01));
        assert!(!tr.record(&cfg(2, 0.005), 0.01), "closer than the spacing");
        for k in 1..=4 {
            assert!(tr.record(&cfg(2, 0.01 * k as f64), 0.01));
        }
        assert_eq!(tr.len(), 3);
        // The newest is the last recorded; the oldest two were overwritten.
        let last = tr.last().map(|c| c.to_vec());
        assert_eq!(last, Some(cfg(2, 0.04)));
    }

    /// Walking the retrace with explicit Euler steps visits every recorded configuration in
    /// reverse order (within the reach), robots arriving together, and ends at the oldest.
    #[test]
    fn retracing_revisits_the_recorded_configurations_in_reverse() {
        let n = 3;
        let mut tr = Trail::new(n, 64);
        // A curved path: robot i moves on its own arc.
        let path: Vec<Vec<Vec2>> = (0..30)
            .map(|k| {
                let t = k as f64 * 0.02;
                (0..n)
                    .map(|i| Vec2::new(t.cos() * (1.0 + i as f64), t.sin() + 0.3 * i as f64 * t))
                    .collect()
            })
            .collect();
        for c in &path {
            tr.record(c, 0.0);
        }
        let mut x = path[path.len() - 1].clone();
        let mut u = vec![Vec2::zeros(); n];
        let (dt, reach, speed) = (0.05, 0.002, 0.2);
        // For every recorded configuration, the closest the walk came to it.
        let mut closest: Vec<f64> = path.iter().map(|c| Trail::gap(&x, c)).collect();
        let mut steps = 0;
        while tr.retrace(&x, reach, speed, 1.0 / dt, &mut u) {
            let fastest = u.iter().map(|v| v.norm()).fold(0.0, f64::max);
            assert!(fastest <= speed + 1e-12, "speed bound: {fastest}");
            for (xi, ui) in x.iter_mut().zip(&u) {
                *xi += ui * dt;
            }
            for (k, c) in path.iter().enumerate() {
                closest[k] = closest[k].min(Trail::gap(&x, c));
            }
            steps += 1;
            assert!(steps < 10_000, "the retrace terminates");
        }
        for (k, d) in closest.iter().enumerate() {
            assert!(*d < reach + 1e-9, "configuration {k} revisited within {d}");
        }
        assert!(Trail::gap(&x, &path[0]) < reach);
        assert_eq!(tr.len(), 1, "the oldest configuration is kept");
    }

    #[test]
    fn empty_trail_or_wrong_size_gives_zero_controls() {
        let mut tr = Trail::new(2, 4);
        let mut u = vec![Vec2::new(1.0, 1.0); 2];
        assert!(!tr.retrace(&cfg(2, 0.3), 0.01, 0.2, 20.0, &mut u));
        assert!(u.iter().all(|v| v.norm() == 0.0));
        assert!(!tr.record(&cfg(3, 0.0), 0.0));
    }
}
