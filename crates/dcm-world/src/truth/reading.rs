//! Noisy RSSI readings that carry the real data's residual noise.

use dcm_core::Vec2;
use rand::Rng;

use super::RssiField;
use super::lookup::NearestLookup;
use super::smooth::SmoothTruth;
use crate::dataset::RssiDataset;
use crate::error::WorldError;

/// Default number of nearby samples whose residuals are resampled.
pub const DEFAULT_READING_K: usize = 8;

/// What a simulated robot measures: `SmoothTruth(tx, rx) + e - mean(pool)`, where `e` is drawn
/// uniformly from the pool of residuals `rssi_j - SmoothTruth(t, rx_j)` of the `k` samples j
/// nearest to `rx` in the file of the transmitter t nearest to `tx`. Residuals are
/// precomputed for every sample; centring the pool makes the readings scatter around the
/// smooth truth with the real data's local spread.
#[derive(Clone)]
pub struct ReadingModel {
    smooth: SmoothTruth,
    lookup: NearestLookup,
    /// `residuals[t][j]` for transmitter t (lookup order) and sample j (file order).
    residuals: Vec<Vec<f64>>,
    k: usize,
}

impl ReadingModel {
    /// Precomputes the residuals of every sample of `dataset` against `smooth`.
    pub fn new(
        dataset: &RssiDataset,
        smooth: SmoothTruth,
        k: usize,
    ) -> Result<ReadingModel, WorldError> {
        if k == 0 {
            return Err(WorldError::InvalidConfig {
                field: "k",
                reason: "must be at least 1".into(),
            });
        }
        let lookup = NearestLookup::with_k(dataset, k)?;
        let residuals = lookup
            .transmitters()
            .iter()
            .map(|t| {
                t.samples
                    .iter()
                    .map(|s| s.rssi - smooth.rssi(t.pos, s.pos))
                    .collect()
            })
            .collect();
        Ok(ReadingModel {
            smooth,
            lookup,
            residuals,
            k,
        })
    }

    /// The noiseless field the readings scatter around.
    pub fn smooth(&self) -> &SmoothTruth {
        &self.smooth
    }

    /// Number of nearby samples whose residuals are resampled.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The residuals a reading at (`tx`, `rx`) draws from (nearest sample first; empty if an
    /// argument is not finite).
    pub fn residual_pool(&self, tx: Vec2, rx: Vec2) -> Vec<f64> {
        let Some(t) = self.lookup.nearest_transmitter(tx) else {
            return Vec::new();
        };
        let mut idx = Vec::with_capacity(self.k);
        self.lookup.k_nearest_samples(t, rx, self.k, &mut idx);
        let res = self.residuals.get(t);
        idx.iter()
            .filter_map(|&j| res.and_then(|r| r.get(j)).copied())
            .collect()
    }

    /// One noisy reading (NaN if an argument is not finite): the smooth value plus one
    /// residual of the pool, centred on the pool's mean, so that the readings' local mean is
    /// the smooth truth (E[reading] = SmoothTruth(tx, rx)) while their scatter is the real
    /// data's. Without the centring, the readings' mean is the mean of the `k` nearest raw
    /// samples, which differs from the smooth field by up to several dB: a learner would then
    /// be scored against a truth its data never showed.
    pub fn reading<R: Rng + ?Sized>(&self, tx: Vec2, rx: Vec2, rng: &mut R) -> f64 {
        let Some(t) = self.lookup.nearest_transmitter(tx) else {
            return f64::NAN;
        };
        let Some(res) = self.residuals.get(t) else {
            return f64::NAN;
        };
        let mut idx = Vec::with_capacity(self.k);
        self.lookup.k_nearest_samples(t, rx, self.k, &mut idx);
        if idx.is_empty() {
            return f64::NAN;
        }
        let mut sum = 0.0;
        for &j in &idx {
            sum += res.get(j).copied().unwrap_or(f64::NAN);
        }
        let mean = sum / idx.len() as f64;
        let pick = idx[rng.random_range(0..idx.len())];
        let e = res.get(pick).copied().unwrap_or(f64::NAN);
        self.smooth.rssi(tx, rx) + e - mean
    }
}

impl std::fmt::Debug for ReadingModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReadingModel")
            .field("smooth", &self.smooth)
            .field("lookup", &self.lookup)
            .field("k", &self.k)
            .finish_non_exhaustive()
    }
}
