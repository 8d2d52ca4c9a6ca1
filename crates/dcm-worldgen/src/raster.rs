//! The occupancy image of a layout (ROS `map_server` trinary values: 254 free, 0 occupied,
//! 205 unknown), painted from the layout or copied from an existing map.

use std::path::PathBuf;

use dcm_core::Vec2;
use dcm_world::{MapMeta, OccupancyMap, Pgm};

use crate::error::GenError;
use crate::geometry::point_segment_distance;
use crate::layout::{Background, LayoutFile, v2};

/// Free pixel value.
pub const FREE: u8 = 254;
/// Occupied pixel value.
pub const OCCUPIED: u8 = 0;
/// Unknown pixel value.
pub const UNKNOWN: u8 = 205;

/// The image file name inside a world folder.
pub const IMAGE: &str = "Vis_map.pgm";
/// The map description file name inside a world folder.
pub const YAML: &str = "Vis_map.yaml";

/// A painted map: its description, its image and the loaded grid.
#[derive(Debug, Clone)]
pub struct Raster {
    /// The description (`image` is [`IMAGE`], relative).
    pub meta: MapMeta,
    /// The image.
    pub pgm: Pgm,
    /// The classified grid, as `dcm-world` loads it.
    pub map: OccupancyMap,
}

impl Raster {
    /// Paints the layout's map.
    pub fn build(layout: &LayoutFile) -> Result<Raster, GenError> {
        let l = &layout.layout;
        let (mut meta, mut pgm) = match (layout.map_file(), l.map.size) {
            (Some(file), _) => {
                let meta = MapMeta::load(&file)?;
                let pgm = Pgm::load(&meta.image)?;
                (meta, pgm)
            }
            (None, Some(size)) => {
                let res = l.map.resolution;
                let width = ((size[0] / res).round() as usize).max(1);
                let height = ((size[1] / res).round() as usize).max(1);
                let fill = match l.map.background {
                    Background::Free => FREE,
                    Background::Unknown => UNKNOWN,
                };
                let meta = MapMeta {
                    image: PathBuf::from(IMAGE),
                    resolution: res,
                    origin: v2(l.map.origin),
                    negate: false,
                    occupied_thresh: 0.65,
                    free_thresh: 0.196,
                };
                let pgm = Pgm {
                    width,
                    height,
                    maxval: 255,
                    pixels: vec![fill; width * height],
                };
                (meta, pgm)
            }
            (None, None) => {
                return Err(GenError::Layout {
                    field: "map".into(),
                    reason: "give `size` or `file`".into(),
                });
            }
        };
        meta.image = PathBuf::from(IMAGE);
        let (w, h, res, origin) = (pgm.width, pgm.height, meta.resolution, meta.origin);
        let centre = |col: usize, row: usize| {
            origin + Vec2::new((col as f64 + 0.5) * res, ((h - 1 - row) as f64 + 0.5) * res)
        };
        // Painted values in the image's own scale and sense.
        let (maxval, negate) = (u32::from(pgm.maxval), meta.negate);
        let mut paint = |value: u8, inside: &dyn Fn(Vec2) -> bool| {
            let scaled = (u32::from(value) * maxval / 255) as u8;
            let value = if negate { pgm.maxval - scaled } else { scaled };
            for row in 0..h {
                for col in 0..w {
                    if inside(centre(col, row)) {
                        pgm.pixels[row * w + col] = value;
                    }
                }
            }
        };
        for r in &l.open {
            let (lo, hi) = (v2(r.min), v2(r.max));
            paint(FREE, &|p| in_rect(p, lo, hi));
        }
        for wall in &l.walls {
            let half = 0.5 * wall.thickness;
            let pts: Vec<Vec2> = wall.points.iter().map(|&p| v2(p)).collect();
            paint(OCCUPIED, &|p| {
                pts.windows(2)
                    .any(|s| point_segment_distance(p, s[0], s[1]) <= half)
            });
        }
        for b in l.boxes.iter().filter(|b| b.draw) {
            let (lo, hi) = (v2(b.min), v2(b.max));
            paint(OCCUPIED, &|p| in_rect(p, lo, hi));
        }
        if l.map.border > 0.0 {
            let (lo, hi) = (origin, origin + Vec2::new(w as f64 * res, h as f64 * res));
            let t = l.map.border;
            paint(OCCUPIED, &|p| {
                p.x < lo.x + t || p.y < lo.y + t || p.x > hi.x - t || p.y > hi.y - t
            });
        }
        let map = OccupancyMap::from_pgm(meta.clone(), &pgm);
        Ok(Raster { meta, pgm, map })
    }

    /// The image file's bytes (binary PGM, as the shipped `Vis_map.pgm`).
    pub fn pgm_bytes(&self) -> Vec<u8> {
        let p = &self.pgm;
        let mut out = format!("P5\n{} {}\n{}\n", p.width, p.height, p.maxval).into_bytes();
        out.extend_from_slice(&self.pgm.pixels);
        out
    }

    /// The description file's text (keys in the shipped file's order).
    pub fn yaml_text(&self) -> String {
        use crate::format::yaml_float;
        let m = &self.meta;
        format!(
            "free_thresh: {}\nimage: {IMAGE}\nnegate: {}\noccupied_thresh: {}\norigin:\n- {}\n- {}\n- 0.0\nresolution: {}\n",
            yaml_float(m.free_thresh),
            u8::from(m.negate),
            yaml_float(m.occupied_thresh),
            yaml_float(m.origin.x),
            yaml_float(m.origin.y),
            yaml_float(m.resolution),
        )
    }

    /// Fraction of the map's cells that are free.
    pub fn free_fraction(&self) -> f64 {
        let free = (0..self.map.height())
            .flat_map(|row| (0..self.map.width()).map(move |col| dcm_world::Cell { col, row }))
            .filter(|&c| self.map.cell_state(c) == Some(dcm_world::CellState::Free))
            .count();
        free as f64 / (self.map.width() * self.map.height()).max(1) as f64
    }
}

fn in_rect(p: Vec2, lo: Vec2, hi: Vec2) -> bool {
    p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y
}
