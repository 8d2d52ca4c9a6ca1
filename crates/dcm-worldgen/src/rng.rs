//! Deterministic random streams: one ChaCha8 generator per purpose, all derived from the
//! world's seed, so that changing how many numbers one part draws never shifts another part.
//!
//! Only `rand_core`'s raw `next_u64` is used (the ChaCha8 stream is fixed by the algorithm);
//! uniforms and normals are derived here, so the output does not depend on the version of
//! `rand`'s distribution code.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// The stream of the symmetric shadowing field.
pub const STREAM_SHADOW: u64 = 1;
/// First stream of the per-transmitter draws (`STREAM_TX + 8 * grid_index + k`).
pub const STREAM_TX: u64 = 1 << 20;

/// A random stream.
pub struct Stream {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Stream {
    /// The stream `stream` of `seed`.
    pub fn new(seed: u64, stream: u64) -> Stream {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Stream { rng, spare: None }
    }

    /// The per-transmitter stream `k` (0..8) of grid point `index`: 0 the survey path, 1 the
    /// multipath field, 2 the reading noise, 3 the dropout draw, 4 the offset and pattern.
    pub fn transmitter(seed: u64, index: usize, k: u64) -> Stream {
        Stream::new(seed, STREAM_TX + 8 * index as u64 + (k & 7))
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box-Muller, both outputs used).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// Uniform integer in `0..n` (`n > 0`; 0 if `n == 0`).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((self.uniform() * n as f64) as usize).min(n - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = {
            let mut s = Stream::new(7, 3);
            (0..5).map(|_| s.uniform()).collect()
        };
        let b: Vec<f64> = {
            let mut s = Stream::new(7, 3);
            (0..5).map(|_| s.uniform()).collect()
        };
        let c: Vec<f64> = {
            let mut s = Stream::new(7, 4);
            (0..5).map(|_| s.uniform()).collect()
        };
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|u| (0.0..1.0).contains(u)));
    }

    #[test]
    fn normals_have_unit_variance() {
        let mut s = Stream::new(1, 1);
        let n = 20_000;
        let z: Vec<f64> = (0..n).map(|_| s.normal()).collect();
        let mean = z.iter().sum::<f64>() / n as f64;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
