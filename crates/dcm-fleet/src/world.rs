//! The fields the fleet simulates with, built once from a world folder.

use std::path::Path;

use dcm_world::{
    DEFAULT_READING_K, NearestTruth, OccupancyMap, ReadingModel, SmoothConfig, SmoothTruth, World,
};

use crate::error::FleetError;

/// The occupancy map, both ground-truth fields and the noisy reading model of one world.
/// Building it takes about a second (release); share it between fleets with an `Arc`.
#[derive(Debug, Clone)]
pub struct FleetWorld {
    /// The arena (for the clearance column of `truth.csv`).
    pub map: OccupancyMap,
    /// The smooth ground truth (noiseless).
    pub smooth: SmoothTruth,
    /// The paper's nearest-sample ground truth.
    pub nearest: NearestTruth,
    /// Smooth truth plus the real data's residual noise: what `--truth smooth` robots read.
    pub reading: ReadingModel,
}

impl FleetWorld {
    /// Loads `dir` (dataset and map) and builds the fields with default parameters.
    pub fn load(dir: &Path) -> Result<FleetWorld, FleetError> {
        let world = World::load(dir)?;
        let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
        let nearest = NearestTruth::new(&world.dataset)?;
        let reading = ReadingModel::new(&world.dataset, smooth.clone(), DEFAULT_READING_K)?;
        Ok(FleetWorld {
            map: world.map,
            smooth,
            nearest,
            reading,
        })
    }
}
