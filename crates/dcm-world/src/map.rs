//! Occupancy grid in the ROS `map_server` format (YAML + PGM).
//!
//! Frames: image row 0 is the top of the picture (largest y). A world point `p` lies in
//! pixel column `floor((p.x - origin.x) / res)` and image row
//! `height - 1 - floor((p.y - origin.y) / res)`, as `map_server` builds its grid. (The pixel
//! columns of the DCM-RSSI files use `height - floor(..)`, one row lower; that convention puts
//! more of the recorded receiver positions inside walls, so it is not used here.)

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use dcm_core::Vec2;

use crate::candidates::CandidateGrid;
use crate::error::WorldError;
use crate::map_yaml::MapMeta;
use crate::pgm::Pgm;

/// The classification of one cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// Occupancy probability below `free_thresh`.
    Free,
    /// Occupancy probability above `occupied_thresh`.
    Occupied,
    /// In between.
    Unknown,
}

/// A pixel: `col` from the left, `row` from the top of the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Cell {
    /// Column (0 = left).
    pub col: usize,
    /// Image row (0 = top = largest y).
    pub row: usize,
}

/// An axis-aligned box in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower-left corner.
    pub min: Vec2,
    /// Upper-right corner.
    pub max: Vec2,
}

impl Bounds {
    /// Whether `p` lies in the closed box.
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// The smallest box containing both.
    pub fn union(&self, other: &Bounds) -> Bounds {
        Bounds {
            min: self.min.inf(&other.min),
            max: self.max.sup(&other.max),
        }
    }
}

/// A loaded occupancy grid.
#[derive(Clone)]
pub struct OccupancyMap {
    meta: MapMeta,
    width: usize,
    height: usize,
    cells: Vec<CellState>,
    occupied: Vec<Vec2>,
    occupied_index: CandidateGrid,
}

impl OccupancyMap {
    /// Loads the map described by a `map_server` YAML file and its PGM image.
    pub fn load(yaml_path: &Path) -> Result<OccupancyMap, WorldError> {
        let meta = MapMeta::load(yaml_path)?;
        let pgm = Pgm::load(&meta.image)?;
        Ok(OccupancyMap::from_pgm(meta, &pgm))
    }

    /// Loads the single `*.yaml` map of a folder (error unless there is exactly one).
    pub fn load_dir(dir: &Path) -> Result<OccupancyMap, WorldError> {
        OccupancyMap::load(&find_yaml(dir)?)
    }

    /// Builds a map from its description and image (`meta.image` is not read).
    ///
    /// Classification as in `map_server` trinary mode: p = (maxval - v) / maxval
    /// (p = v / maxval if `negate`), occupied if p > `occupied_thresh`, free if
    /// p < `free_thresh`, unknown otherwise.
    pub fn from_pgm(meta: MapMeta, pgm: &Pgm) -> OccupancyMap {
        let maxval = f64::from(pgm.maxval.max(1));
        let cells: Vec<CellState> = pgm
            .pixels
            .iter()
            .map(|&v| {
                let v = f64::from(v.min(pgm.maxval));
                let p = if meta.negate {
                    v / maxval
                } else {
                    (maxval - v) / maxval
                };
                if p > meta.occupied_thresh {
                    CellState::Occupied
                } else if p < meta.free_thresh {
                    CellState::Free
                } else {
                    CellState::Unknown
                }
            })
            .collect();
        let mut map = OccupancyMap {
            meta,
            width: pgm.width,
            height: pgm.height,
            cells,
            occupied: Vec::new(),
            occupied_index: CandidateGrid::new(
                &[],
                Bounds {
                    min: Vec2::zeros(),
                    max: Vec2::zeros(),
                },
                1.0,
                1,
                0.0,
            ),
        };
        map.occupied = (0..map.height)
            .flat_map(|row| (0..map.width).map(move |col| Cell { col, row }))
            .filter(|&c| map.cell_state(c) == Some(CellState::Occupied))
            .map(|c| map.cell_center(c))
            .collect();
        // Candidate lists at two cells per side; queries off the map stay exact.
        let cell = 2.0 * map.meta.resolution;
        map.occupied_index = CandidateGrid::new(&map.occupied, map.bounds(), cell, 1, 0.0);
        map
    }

    /// The YAML description.
    pub fn meta(&self) -> &MapMeta {
        &self.meta
    }

    /// Width in cells.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in cells.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Cell edge length (m).
    pub fn resolution(&self) -> f64 {
        self.meta.resolution
    }

    /// World extent of the grid.
    pub fn bounds(&self) -> Bounds {
        let res = self.meta.resolution;
        Bounds {
            min: self.meta.origin,
            max: self.meta.origin + Vec2::new(self.width as f64 * res, self.height as f64 * res),
        }
    }

    /// The cell containing `p`, or `None` outside the grid (or for non-finite `p`).
    pub fn world_to_cell(&self, p: Vec2) -> Option<Cell> {
        let rel = (p - self.meta.origin) / self.meta.resolution;
        let (cx, cy) = (rel.x.floor(), rel.y.floor());
        let inside = |v: f64, n: usize| v >= 0.0 && v < n as f64;
        if !inside(cx, self.width) || !inside(cy, self.height) {
            return None;
        }
        Some(Cell {
            col: cx as usize,
            row: self.height - 1 - cy as usize,
        })
    }

    /// World position of the centre of `cell` (computed by the same formula for cells outside
    /// the grid).
    pub fn cell_center(&self, cell: Cell) -> Vec2 {
        let res = self.meta.resolution;
        let up = self.height as f64 - 1.0 - cell.row as f64;
        self.meta.origin + Vec2::new((cell.col as f64 + 0.5) * res, (up + 0.5) * res)
    }

    /// Classification of `cell`, `None` outside the grid.
    pub fn cell_state(&self, cell: Cell) -> Option<CellState> {
        if cell.col >= self.width || cell.row >= self.height {
            return None;
        }
        self.cells.get(cell.row * self.width + cell.col).copied()
    }

    /// Classification of the cell containing `p`, `None` outside the grid.
    pub fn state_at(&self, p: Vec2) -> Option<CellState> {
        self.world_to_cell(p).and_then(|c| self.cell_state(c))
    }

    /// Whether `p` lies in an occupied cell (false outside the grid).
    pub fn is_occupied(&self, p: Vec2) -> bool {
        self.state_at(p) == Some(CellState::Occupied)
    }

    /// Whether `p` lies in a free cell (false outside the grid and in unknown cells).
    pub fn is_free(&self, p: Vec2) -> bool {
        self.state_at(p) == Some(CellState::Free)
    }

    /// Centres of all occupied cells, image row by row from the top.
    pub fn occupied_centers(&self) -> &[Vec2] {
        &self.occupied
    }

    /// Occupied cell centres thinned greedily (in [`Self::occupied_centers`] order): no two
    /// kept centres are closer than `spacing`, and every occupied centre lies closer than
    /// `spacing` to a kept one (or is kept). A `spacing` that is not positive (or NaN) keeps
    /// every centre.
    pub fn obstacle_spheres(&self, spacing: f64) -> Vec<Vec2> {
        if spacing.is_nan() || spacing <= 0.0 {
            return self.occupied.clone();
        }
        if spacing.is_infinite() {
            return self.occupied.first().copied().into_iter().collect();
        }
        let key = |p: Vec2| {
            (
                (p.x / spacing).floor() as i64,
                (p.y / spacing).floor() as i64,
            )
        };
        let mut buckets: HashMap<(i64, i64), Vec<Vec2>> = HashMap::new();
        let mut kept = Vec::new();
        for &p in &self.occupied {
            let (kx, ky) = key(p);
            let near = (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    buckets
                        .get(&(kx + dx, ky + dy))
                        .is_some_and(|b| b.iter().any(|q| (q - p).norm() < spacing))
                })
            });
            if !near {
                buckets.entry((kx, ky)).or_default().push(p);
                kept.push(p);
            }
        }
        kept
    }

    /// Distance from `p` to the nearest occupied cell centre (infinite if the map has no
    /// occupied cell or `p` is not finite).
    pub fn clearance(&self, p: Vec2) -> f64 {
        self.occupied_index
            .nearest(p)
            .map_or(f64::INFINITY, |(_, d2)| d2.sqrt())
    }
}

impl std::fmt::Debug for OccupancyMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyMap")
            .field("meta", &self.meta)
            .field("size", &(self.width, self.height))
            .field("occupied", &self.occupied.len())
            .finish_non_exhaustive()
    }
}

/// The single `*.yaml` file of `dir`.
pub fn find_yaml(dir: &Path) -> Result<PathBuf, WorldError> {
    let entries = std::fs::read_dir(dir).map_err(|e| WorldError::io(dir, e))?;
    let mut found = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| WorldError::io(dir, e))?.path();
        if path.extension().is_some_and(|e| e == "yaml" || e == "yml") && path.is_file() {
            found.push(path);
        }
    }
    match found.as_slice() {
        [one] => Ok(one.clone()),
        _ => Err(WorldError::MapFileCount {
            dir: dir.to_path_buf(),
            found: found.len(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 3 x 2 map, origin (1, 2), res 0.5. Top row: 0 254 205, bottom row: 254 0 0.
    fn tiny() -> OccupancyMap {
        let meta = MapMeta {
            image: PathBuf::new(),
            resolution: 0.5,
            origin: Vec2::new(1.0, 2.0),
            negate: false,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
        };
        let pgm = Pgm {
            width: 3,
            height: 2,
            maxval: 255,
            pixels: vec![0, 254, 205, 254, 0, 0],
        };
        OccupancyMap::from_pgm(meta, &pgm)
    }

    #[test]
    fn classification_and_frames() {
        let m = tiny();
        // Bottom-left cell spans x in [1, 1.5), y in [2, 2.5): image row 1.
        assert_eq!(
            m.world_to_cell(Vec2::new(1.1, 2.1)),
            Some(Cell { col: 0, row: 1 })
        );
        assert_eq!(
            m.world_to_cell(Vec2::new(2.49, 2.99)),
            Some(Cell { col: 2, row: 0 })
        );
        assert_eq!(m.world_to_cell(Vec2::new(0.99, 2.1)), None);
        assert_eq!(m.world_to_cell(Vec2::new(1.1, 3.0)), None);
        assert_eq!(m.world_to_cell(Vec2::new(f64::NAN, 2.1)), None);
        assert_eq!(
            m.cell_center(Cell { col: 0, row: 1 }),
            Vec2::new(1.25, 2.25)
        );
        assert!(m.is_occupied(Vec2::new(1.2, 2.7)));
        assert!(m.is_free(Vec2::new(1.2, 2.2)));
        assert_eq!(m.state_at(Vec2::new(2.2, 2.7)), Some(CellState::Unknown));
        assert!(!m.is_free(Vec2::new(2.2, 2.7)) && !m.is_occupied(Vec2::new(2.2, 2.7)));
        assert_eq!(
            m.occupied_centers(),
            &[
                Vec2::new(1.25, 2.75),
                Vec2::new(1.75, 2.25),
                Vec2::new(2.25, 2.25)
            ]
        );
        assert_eq!(
            m.bounds(),
            Bounds {
                min: Vec2::new(1.0, 2.0),
                max: Vec2::new(2.5, 3.0)
            }
        );
        assert!((m.clearance(Vec2::new(1.25, 2.25)) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn negate_inverts() {
        let mut meta = tiny().meta().clone();
        meta.negate = true;
        let pgm = Pgm {
            width: 1,
            height: 1,
            maxval: 255,
            pixels: vec![0],
        };
        let m = OccupancyMap::from_pgm(meta, &pgm);
        assert!(m.is_free(Vec2::new(1.1, 2.1)));
    }
}
