//! The paper's ground truth: project both positions onto the nearest dataset points.

use dcm_core::Vec2;

use super::RssiField;
use super::lookup::NearestLookup;
use crate::dataset::RssiDataset;
use crate::error::WorldError;

/// R(tx, rx) = RSSI of the sample whose transmitter grid point is nearest to `tx` (among
/// transmitters with samples) and whose receiver position, in that transmitter's file, is
/// nearest to `rx`. A step function in both arguments; NaN if an argument is not finite.
#[derive(Debug, Clone)]
pub struct NearestTruth {
    lookup: NearestLookup,
}

impl NearestTruth {
    /// Indexes `dataset`.
    pub fn new(dataset: &RssiDataset) -> Result<NearestTruth, WorldError> {
        Ok(NearestTruth {
            lookup: NearestLookup::new(dataset)?,
        })
    }

    /// The underlying lookup.
    pub fn lookup(&self) -> &NearestLookup {
        &self.lookup
    }
}

impl RssiField for NearestTruth {
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
        let Some(t) = self.lookup.nearest_transmitter(tx) else {
            return f64::NAN;
        };
        let Some(s) = self.lookup.nearest_sample(t, rx) else {
            return f64::NAN;
        };
        self.lookup
            .transmitters()
            .get(t)
            .and_then(|t| t.samples.get(s))
            .map_or(f64::NAN, |s| s.rssi)
    }
}
