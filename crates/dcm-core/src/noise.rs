//! The reading noise of each directed link, estimated online from the readings themselves.
//!
//! The GP's fixed `noise_var` is one number for the whole site, but the real data's scatter
//! is far from uniform: the variance of the 8 survey samples nearest a point is below
//! 1.7 dB^2 at a quarter of the shipped survey's points and above 8.2 dB^2 at another quarter
//! (median 3.9). A fixed value is therefore too cautious where the link is quiet (its sigma,
//! and so the barrier's width beta sigma, is too large) and overconfident where it is noisy.
//!
//! Each link's noise is estimated from lagged differences of its own readings: for readings
//! r_t of one link, E[(r_t - r_{t-L})^2] / 2 = var(noise) + (f(x_t) - f(x_{t-L}))^2 / 2, so
//! the mean of the halved squared differences estimates the noise variance, biased upward
//! (cautious) by the field's change over L readings. The lag L > 1 skips the correlation of
//! consecutive readings (fast fading is correlated over a few readings; a positive
//! correlation would bias a lag-one estimate low). The mean runs over the last `window`
//! differences (an exponential average once `window` are in), so the estimate follows the
//! link as it moves.
//!
//! The estimate is then raised to an upper confidence bound: with `df` effective degrees of
//! freedom, `v_hat df / chi2_{q}(df)` where q is the lower tail of `confidence` standard
//! deviations (Wilson-Hilferty's approximation of the chi-square quantile), and clamped to
//! `[min_var, max_var]`. Until a link has `min_diffs` differences the configured `noise_var`
//! stands. Pure and allocation-free after construction.

pub use dcm_params::NoiseEstimate;

/// Largest lag kept by [`LinkNoise`].
pub const MAX_LAG: usize = 8;

/// The noise estimate of one directed link (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkNoise {
    /// The last `lag` readings, `ring[(head + k) % lag]` oldest first.
    ring: [f64; MAX_LAG],
    /// Readings held in `ring` (<= lag).
    held: usize,
    /// Index of the oldest held reading.
    head: usize,
    /// Running mean of (r_t - r_{t-L})^2 / 2.
    mean: f64,
    /// Differences seen.
    diffs: u64,
}

impl LinkNoise {
    /// Adds one reading of the link (non-finite readings are ignored).
    pub fn push(&mut self, rssi: f64, p: &NoiseEstimate) {
        let NoiseEstimate::PerLink { lag, window, .. } = *p else {
            return;
        };
        if !rssi.is_finite() {
            return;
        }
        let lag = lag.clamp(1, MAX_LAG);
        if self.held == lag {
            let d = rssi - self.ring[self.head];
            self.diffs += 1;
            let w = 1.0 / (self.diffs.min(window.max(1) as u64)) as f64;
            self.mean += w * (0.5 * d * d - self.mean);
            self.ring[self.head] = rssi;
            self.head = (self.head + 1) % lag;
        } else {
            self.ring[(self.head + self.held) % lag] = rssi;
            self.held += 1;
        }
    }

    /// The link's per-reading noise variance (dB^2): the upper confidence bound of the
    /// module docs, or `fallback` (the configured `noise_var`) while the link has too few
    /// differences or the estimate is off.
    pub fn variance(&self, p: &NoiseEstimate, fallback: f64) -> f64 {
        let NoiseEstimate::PerLink {
            window,
            min_diffs,
            confidence,
            min_var,
            max_var,
            ..
        } = *p
        else {
            return fallback;
        };
        if self.diffs < min_diffs.max(2) as u64 || !self.mean.is_finite() {
            return fallback;
        }
        // Overlapping lagged differences of iid readings carry about two thirds of the
        // information of as many independent squared deviations (the mean square successive
        // difference's efficiency); an exponential average over `window` weighs about
        // `window` of them.
        let df = (2.0 / 3.0) * self.diffs.min(window.max(1) as u64) as f64;
        let v = self.mean * df / chi2_lower_quantile(df, confidence);
        v.clamp(min_var, max_var.max(min_var))
    }

    /// Differences seen so far.
    pub fn diffs(&self) -> u64 {
        self.diffs
    }
}

/// One [`LinkNoise`] per directed link of a team (`tx * n + rx`), with the estimate they
/// follow: what the ingest's merger keeps from the live readings and the learner from a
/// replayed log. With [`NoiseEstimate::Fixed`] it holds nothing and answers the fallback.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkNoiseTable {
    n: usize,
    links: Vec<LinkNoise>,
    estimate: NoiseEstimate,
}

impl LinkNoiseTable {
    /// The links of a team of `n_robots` (allocates `n_robots^2` estimates unless `estimate`
    /// is fixed; call at start-up).
    pub fn new(n_robots: usize, estimate: NoiseEstimate) -> Self {
        let links = match estimate {
            NoiseEstimate::Fixed => Vec::new(),
            NoiseEstimate::PerLink { .. } => vec![LinkNoise::default(); n_robots * n_robots],
        };
        Self {
            n: n_robots,
            links,
            estimate,
        }
    }

    fn slot(&self, tx: usize, rx: usize) -> Option<usize> {
        (tx < self.n && rx < self.n).then_some(tx * self.n + rx)
    }

    /// Adds one reading of link `tx -> rx` (ignored outside the team or when fixed).
    pub fn push(&mut self, tx: usize, rx: usize, rssi: f64) {
        if let Some(l) = self.slot(tx, rx).and_then(|k| self.links.get_mut(k)) {
            l.push(rssi, &self.estimate);
        }
    }

    /// Link `tx -> rx`'s per-reading noise variance ([`LinkNoise::variance`]), or `fallback`
    /// outside the team or when fixed.
    pub fn variance(&self, tx: usize, rx: usize, fallback: f64) -> f64 {
        self.slot(tx, rx)
            .and_then(|k| self.links.get(k))
            .map_or(fallback, |l| l.variance(&self.estimate, fallback))
    }
}

/// The chi-square quantile with `df` degrees of freedom `z` standard deviations below its
/// median (Wilson-Hilferty: chi2 ~ df (1 - 2/(9 df) - z sqrt(2/(9 df)))^3), floored at a
/// small positive value.
pub fn chi2_lower_quantile(df: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * df.max(1e-9));
    let c = 1.0 - a - z * a.sqrt();
    (df * c.max(0.0).powi(3)).max(1e-3 * df.max(1e-9))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A standard normal draw (Box-Muller).
    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn per_link(lag: usize, window: usize, confidence: f64) -> NoiseEstimate {
        NoiseEstimate::PerLink {
            lag,
            window,
            min_diffs: 8,
            confidence,
            min_var: 1e-6,
            max_var: 1e6,
        }
    }

    #[test]
    fn wilson_hilferty_matches_tabulated_chi_square_quantiles() {
        // chi2_{0.10}(20) = 12.443, chi2_{0.10}(100) = 82.358, chi2_{0.05}(40) = 26.509.
        for (df, z, want) in [
            (20.0, 1.2816, 12.443),
            (100.0, 1.2816, 82.358),
            (40.0, 1.6449, 26.509),
        ] {
            let got = chi2_lower_quantile(df, z);
            assert!(
                (got - want).abs() < 0.01 * want,
                "{df} {z}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn the_estimate_finds_the_variance_of_iid_readings_on_a_drifting_field() {
        // Readings = a slowly drifting field + N(0, s^2): with no confidence raise the
        // estimate is within 10 % of s^2 after a long window, for several lags.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (s2, lag) in [(0.5, 1), (4.0, 2), (12.0, 4)] {
            let p = per_link(lag, 4000, 0.0);
            let mut n = LinkNoise::default();
            for t in 0..4000 {
                let field = -20.0 + 0.001 * t as f64;
                n.push(field + f64::sqrt(s2) * normal(&mut rng), &p);
            }
            let df = (2.0 / 3.0) * 4000.0;
            let v = n.variance(&p, 99.0) * chi2_lower_quantile(df, 0.0) / df;
            assert!((v - s2).abs() < 0.1 * s2, "s2 {s2} lag {lag}: {v}");
        }
    }

    #[test]
    fn the_upper_bound_covers_the_variance_in_most_windows() {
        // At confidence 1.28 (a 10 % lower quantile) the bound from 60 readings falls below
        // the true variance in about 10 % of independent links, not in most.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let p = per_link(2, 60, 1.2816);
        let mut below = 0;
        let links = 2000;
        for _ in 0..links {
            let mut n = LinkNoise::default();
            for _ in 0..62 {
                n.push(-20.0 + 2.0 * normal(&mut rng), &p);
            }
            if n.variance(&p, 99.0) < 4.0 {
                below += 1;
            }
        }
        let frac = below as f64 / links as f64;
        assert!(frac > 0.02 && frac < 0.2, "{frac}");
    }

    #[test]
    fn too_few_readings_or_fixed_give_the_fallback_and_nan_is_ignored() {
        let p = per_link(2, 60, 1.0);
        let mut n = LinkNoise::default();
        for k in 0..9 {
            n.push(-20.0 - k as f64 * 0.1, &p);
        }
        assert_eq!(n.diffs(), 7);
        assert_eq!(n.variance(&p, 6.0), 6.0);
        n.push(f64::NAN, &p);
        assert_eq!(n.diffs(), 7);
        n.push(-21.0, &p);
        assert!(n.variance(&p, 6.0) < 1.0);
        let mut f = LinkNoise::default();
        for k in 0..100 {
            f.push(k as f64, &NoiseEstimate::Fixed);
        }
        assert_eq!(f.variance(&NoiseEstimate::Fixed, 6.0), 6.0);
    }

    #[test]
    fn the_bound_is_clamped() {
        let p = NoiseEstimate::PerLink {
            lag: 1,
            window: 50,
            min_diffs: 4,
            confidence: 0.0,
            min_var: 0.5,
            max_var: 20.0,
        };
        let mut n = LinkNoise::default();
        for _ in 0..50 {
            n.push(-20.0, &p);
        }
        assert_eq!(n.variance(&p, 6.0), 0.5);
        let mut m = LinkNoise::default();
        for k in 0..50 {
            m.push(if k % 2 == 0 { -10.0 } else { -30.0 }, &p);
        }
        assert_eq!(m.variance(&p, 6.0), 20.0);
    }
}
