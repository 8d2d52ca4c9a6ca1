//! Synthetic worlds in the DCM-RSSI format.
//!
//! A lab that wants to run the DCM stack on its own site before surveying it writes a short
//! layout ([`layout::Layout`], TOML): the map size (or an existing ROS map), walls with their
//! attenuation, shelves and cabinets, the transmitter grid and the survey lanes. [`generate`]
//! turns it, with a seed, into a folder that [`dcm_world::World::load`] reads exactly like
//! the shipped survey `data/dcm-rssi`: `router_info.csv`, one `router_{Col}{Row}.txt` per
//! transmitter along the survey lanes, `Vis_map.pgm` / `Vis_map.yaml`, a README and a
//! LICENSE note, plus the layout and the seed so that the folder regenerates byte for byte.
//!
//! The RSSI values come from [`radio`]: log-distance path loss, wall and box losses by
//! intersection, reciprocal shadowing and non-reciprocal multipath as Gaussian random fields
//! ([`field`]), per-transmitter offsets and antenna patterns (so R(a->b) != R(b->a)), reading
//! noise, saturation and 1 dB quantisation, missing grid points and lost samples. Its default
//! parameters were calibrated ([`calibrate`]) so that the statistics of [`stats`] (path-loss
//! fit, residual spread, asymmetry, P(R >= -25 dB) by distance) match the shipped survey's.
//!
//! Everything is deterministic: the random streams are ChaCha8 streams of the seed
//! ([`rng`]), one per purpose.

#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::expect_used))]

pub mod calibrate;
pub mod error;
pub mod field;
pub mod format;
pub mod generate;
pub mod geometry;
pub mod layout;
pub mod radio;
pub mod raster;
pub mod rng;
pub mod stats;
pub mod survey;

use std::path::Path;

use dcm_world::{DEFAULT_READING_K, NearestTruth, ReadingModel, SmoothConfig, SmoothTruth, World};

pub use error::GenError;
pub use generate::{Generated, Provenance, generate};
pub use layout::{Layout, LayoutFile};
pub use radio::RadioParams;
pub use stats::{Stats, stats};

/// What [`check_world`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldCheck {
    /// Transmitters with samples.
    pub transmitters: usize,
    /// Samples.
    pub samples: usize,
    /// Free area of the map (m^2).
    pub free_area: f64,
    /// Area (m^2) of the largest connected region where a robot's centre can be, at least
    /// [`ROBOT_CLEARANCE`] from every occupied cell.
    pub navigable_area: f64,
}

/// Clearance of a robot's centre used for [`WorldCheck::navigable_area`]: the scenarios'
/// obstacle distance R_obs = 0.28 m plus a margin (m).
pub const ROBOT_CLEARANCE: f64 = 0.3;

/// Area (m^2) of the largest 4-connected set of free cells whose centres are at least
/// `clearance` from every occupied cell.
pub fn navigable_area(map: &dcm_world::OccupancyMap, clearance: f64) -> f64 {
    let (w, h) = (map.width(), map.height());
    let ok: Vec<bool> = (0..h)
        .flat_map(|row| (0..w).map(move |col| dcm_world::Cell { col, row }))
        .map(|c| {
            let p = map.cell_center(c);
            map.cell_state(c) == Some(dcm_world::CellState::Free) && map.clearance(p) >= clearance
        })
        .collect();
    let mut seen = vec![false; w * h];
    let mut best = 0usize;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !ok[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut size = 0;
        while let Some(i) = stack.pop() {
            size += 1;
            let (col, row) = (i % w, i / w);
            let mut visit = |j: usize| {
                if ok[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if col > 0 {
                visit(i - 1);
            }
            if col + 1 < w {
                visit(i + 1);
            }
            if row > 0 {
                visit(i - w);
            }
            if row + 1 < h {
                visit(i + w);
            }
        }
        best = best.max(size);
    }
    best as f64 * map.resolution() * map.resolution()
}

/// Loads `dir` with [`World::load`] and builds every ground truth on it ([`SmoothTruth`],
/// [`NearestTruth`], [`ReadingModel`]), as the simulator does; fails if any of them fails or
/// if the map has less than 1 m^2 of free space.
pub fn check_world(dir: &Path) -> Result<WorldCheck, GenError> {
    let world = World::load(dir)?;
    let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
    NearestTruth::new(&world.dataset)?;
    ReadingModel::new(&world.dataset, smooth, DEFAULT_READING_K)?;
    let map = &world.map;
    let free = (0..map.height())
        .flat_map(|row| (0..map.width()).map(move |col| dcm_world::Cell { col, row }))
        .filter(|&c| map.cell_state(c) == Some(dcm_world::CellState::Free))
        .count();
    let free_area = free as f64 * map.resolution() * map.resolution();
    if free_area < 1.0 {
        return Err(GenError::Empty(format!(
            "{}: only {free_area:.2} m^2 of free space",
            dir.display()
        )));
    }
    Ok(WorldCheck {
        transmitters: world.dataset.transmitters_with_samples().count(),
        samples: world.dataset.sample_count(),
        free_area,
        navigable_area: navigable_area(map, ROBOT_CLEARANCE),
    })
}
