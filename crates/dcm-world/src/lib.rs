//! The world of the DCM simulation: the DCM-RSSI dataset format (real point-to-point WiFi RSSI
//! measurements), the ROS occupancy map of the arena, and ground-truth RSSI fields built from
//! them.
//!
//! All positions are [`dcm_core::Vec2`] in metres, in the frame of the dataset files.

#![warn(missing_docs)]

mod candidates;
pub mod dataset;
pub mod error;
mod fields;
pub mod map;
pub mod map_yaml;
pub mod pgm;
pub mod scenario;
mod spatial;
pub mod truth;

use std::path::{Path, PathBuf};

pub use dataset::{GridPoint, RssiDataset, RxSample, Transmitter};
pub use error::WorldError;
pub use map::{Bounds, Cell, CellState, OccupancyMap};
pub use map_yaml::MapMeta;
pub use pgm::Pgm;
pub use truth::{
    DEFAULT_READING_K, NearestLookup, NearestTruth, ReadingModel, RssiField, SmoothConfig,
    SmoothTruth, TruthKind, build_truth, build_truth_with,
};

/// A dataset and the occupancy map of its arena, loaded from one folder.
#[derive(Debug, Clone)]
pub struct World {
    /// The RSSI measurements.
    pub dataset: RssiDataset,
    /// The occupancy grid (the single `*.yaml` of the folder).
    pub map: OccupancyMap,
}

impl World {
    /// Loads `dir`: `router_info.csv`, the `router_*.txt` files and the single `*.yaml` map.
    pub fn load(dir: &Path) -> Result<World, WorldError> {
        Ok(World {
            dataset: RssiDataset::load(dir)?,
            map: OccupancyMap::load_dir(dir)?,
        })
    }

    /// Builds a ground-truth field of this world (smooth with default parameters).
    pub fn truth(&self, kind: TruthKind) -> Result<Box<dyn RssiField>, WorldError> {
        build_truth(kind, &self.dataset, &self.map)
    }
}

/// The dataset folder shipped with the project (`data/dcm-rssi`).
pub fn default_world_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/dcm-rssi"))
}
