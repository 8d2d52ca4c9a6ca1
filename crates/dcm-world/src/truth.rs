//! Ground-truth RSSI fields built from the dataset, and the noisy reading model.

mod lookup;
mod nearest;
mod reading;
mod smooth;

use std::sync::Arc;

use dcm_core::Vec2;

pub use dcm_params::TruthKind;
pub use lookup::NearestLookup;
pub use nearest::NearestTruth;
pub use reading::{DEFAULT_READING_K, ReadingModel};
pub use smooth::{SmoothConfig, SmoothTruth};

use crate::dataset::RssiDataset;
use crate::error::WorldError;
use crate::map::OccupancyMap;

/// A ground-truth received signal strength field. `R(tx, rx) != R(rx, tx)` in general.
pub trait RssiField: Send + Sync {
    /// RSSI (dB) received at `rx` from a transmitter at `tx`.
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64;
}

impl<T: RssiField + ?Sized> RssiField for Box<T> {
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
        (**self).rssi(tx, rx)
    }
}

impl<T: RssiField + ?Sized> RssiField for Arc<T> {
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
        (**self).rssi(tx, rx)
    }
}

impl<T: RssiField + ?Sized> RssiField for &T {
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
        (**self).rssi(tx, rx)
    }
}

/// Builds the chosen field (the smooth one with default parameters).
pub fn build_truth(
    kind: TruthKind,
    dataset: &RssiDataset,
    map: &OccupancyMap,
) -> Result<Box<dyn RssiField>, WorldError> {
    build_truth_with(kind, dataset, map, SmoothConfig::default())
}

/// Builds the chosen field; `smooth` configures [`SmoothTruth`] and is ignored otherwise.
pub fn build_truth_with(
    kind: TruthKind,
    dataset: &RssiDataset,
    map: &OccupancyMap,
    smooth: SmoothConfig,
) -> Result<Box<dyn RssiField>, WorldError> {
    Ok(match kind {
        TruthKind::Nearest => Box::new(NearestTruth::new(dataset)?),
        TruthKind::Smooth => Box::new(SmoothTruth::new(dataset, map, smooth)?),
    })
}
