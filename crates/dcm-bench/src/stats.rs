//! Order statistics of timing samples: median, tails and maximum.

/// Summary of one set of samples (all in the unit of the samples, usually microseconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Summary {
    /// Number of samples.
    pub n: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest sample.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
}

/// The `q`-quantile (0..=1) of sorted samples, nearest-rank definition: the smallest sample
/// with at least `q * n` samples at or below it. With fewer than 100 samples the p99 is the
/// maximum, which is what a tail means for a short run.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let n = sorted.len();
    let rank = (q * n as f64).ceil() as usize;
    sorted[rank.clamp(1, n) - 1]
}

impl Summary {
    /// Summarises `samples` (NaNs are dropped).
    pub fn of(samples: &[f64]) -> Summary {
        let mut s: Vec<f64> = samples.iter().copied().filter(|v| !v.is_nan()).collect();
        s.sort_by(f64::total_cmp);
        if s.is_empty() {
            return Summary {
                p50: f64::NAN,
                p99: f64::NAN,
                p999: f64::NAN,
                max: f64::NAN,
                mean: f64::NAN,
                n: 0,
            };
        }
        Summary {
            n: s.len(),
            p50: quantile_sorted(&s, 0.5),
            p99: quantile_sorted(&s, 0.99),
            p999: quantile_sorted(&s, 0.999),
            max: s[s.len() - 1],
            mean: s.iter().sum::<f64>() / s.len() as f64,
        }
    }

    /// Every field scaled by `k` (e.g. us -> ms).
    pub fn scaled(&self, k: f64) -> Summary {
        Summary {
            n: self.n,
            p50: self.p50 * k,
            p99: self.p99 * k,
            p999: self.p999 * k,
            max: self.max * k,
            mean: self.mean * k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=1000).map(f64::from).collect();
        let s = Summary::of(&v);
        assert_eq!(s.n, 1000);
        assert_eq!(s.p50, 500.0);
        assert_eq!(s.p99, 990.0);
        assert_eq!(s.p999, 999.0);
        assert_eq!(s.max, 1000.0);
        assert!((s.mean - 500.5).abs() < 1e-12);
        // Short runs: the tail is the maximum.
        let s = Summary::of(&[3.0, 1.0, 2.0]);
        assert_eq!((s.p50, s.p99, s.max), (2.0, 3.0, 3.0));
        assert_eq!(Summary::of(&[]).n, 0);
    }
}
