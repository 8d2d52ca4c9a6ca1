//! Generation of a whole world folder, in memory first (so it can be compared byte for
//! byte), then written.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use dcm_core::Vec2;
use dcm_world::dataset::{ROUTER_INFO, ROUTER_INFO_HEADER, router_file_name};
use dcm_world::{CellState, GridPoint, RssiDataset, RxSample, Transmitter};
use serde::Deserialize;

use crate::error::GenError;
use crate::field::{Field, Waves};
use crate::format::{dataset_pixel, g6, g6_value, short, short_value};
use crate::layout::{LayoutFile, v2};
use crate::radio::{Obstacles, Radio, TxRadio};
use crate::raster::{IMAGE, Raster, YAML};
use crate::rng::{STREAM_SHADOW, Stream};
use crate::survey;

/// Name of the copy of the layout inside a generated folder.
pub const LAYOUT_FILE: &str = "layout.toml";
/// Name of the provenance file (generator and seed) inside a generated folder.
pub const PROVENANCE_FILE: &str = "worldgen.toml";

/// Why a grid point has no data file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoFile {
    /// In or too close to an obstacle.
    Obstacle,
    /// Listed in the layout's `transmitters.missing`.
    Listed,
    /// Lost at random (`transmitters.dropout`).
    Dropout,
}

/// Counts that describe a generated world.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Rows of `router_info.csv`.
    pub grid_points: usize,
    /// Data files written.
    pub files: usize,
    /// Grid points without a file, by reason (obstacle, listed, dropout).
    pub no_file: [usize; 3],
    /// Samples over all files.
    pub samples: usize,
    /// Map size in pixels.
    pub pixels: (usize, usize),
    /// Metres per pixel.
    pub resolution: f64,
    /// Map origin.
    pub origin: Vec2,
    /// Fraction of free map cells.
    pub free_fraction: f64,
}

/// A generated world, before it is written.
#[derive(Debug, Clone)]
pub struct Generated {
    /// File name -> contents, for every file of the folder.
    pub files: BTreeMap<String, Vec<u8>>,
    /// The dataset exactly as `RssiDataset::load` will read it back.
    pub dataset: RssiDataset,
    /// The map.
    pub raster: Raster,
    /// Counts.
    pub summary: Summary,
}

/// The provenance file of a generated folder.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Always `dcm-worldgen`.
    pub generator: String,
    /// The layout file (always [`LAYOUT_FILE`]).
    pub layout: String,
    /// The seed.
    pub seed: u64,
}

impl Provenance {
    /// Reads `dir/worldgen.toml`.
    pub fn load(dir: &Path) -> Result<Provenance, GenError> {
        let path = dir.join(PROVENANCE_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| GenError::io(&path, e))?;
        toml::from_str(&text).map_err(|source| GenError::Toml {
            file: path,
            source: Box::new(source),
        })
    }
}

struct Entry {
    point: GridPoint,
    no_file: Option<NoFile>,
}

/// The obstacles of a layout as the radio model sees them.
pub fn obstacles(layout: &LayoutFile) -> Obstacles {
    let l = &layout.layout;
    let walls = l
        .walls
        .iter()
        .flat_map(|w| {
            w.points
                .windows(2)
                .map(move |s| (v2(s[0]), v2(s[1]), w.attenuation_db))
        })
        .collect();
    let boxes = l
        .boxes
        .iter()
        .map(|b| (v2(b.min), v2(b.max), b.attenuation_db))
        .collect();
    Obstacles {
        walls,
        boxes,
        occupied_db: l.map.occupied_attenuation_db,
    }
}

/// The grid points of a layout in `router_info.csv` order, with the reason a point has no
/// file. Points in unknown cells or off the map are left out entirely.
fn grid(layout: &LayoutFile, raster: &Raster, seed: u64) -> Result<Vec<Entry>, GenError> {
    let l = &layout.layout;
    let t = &l.transmitters;
    let mut raw: Vec<(u32, u32, Vec2)> = Vec::new();
    if let Some(g) = &t.grid {
        let count = |lo: f64, hi: f64| ((hi - lo) / g.spacing + 1e-9).floor() as u32 + 1;
        let cols = count(g.min[0], g.max[0]);
        let rows = count(g.min[1], g.max[1]);
        let top = g.min[1] + f64::from(rows - 1) * g.spacing;
        // File names are `router_{Col}{Row}` without a separator: with more than 10 columns
        // and more than 10 rows, Col labels start at 10 (two digits each) to stay unique.
        let base = if cols > 10 && rows > 10 { 10 } else { 0 };
        for c in 0..cols {
            for r in (0..rows).rev() {
                let x = g.min[0] + f64::from(c) * g.spacing;
                let y = top - f64::from(r) * g.spacing;
                raw.push((base + c, r, Vec2::new(x, y)));
            }
        }
    } else {
        for (i, p) in t.points.iter().enumerate() {
            raw.push(((i % 10) as u32, (i / 10) as u32, v2(*p)));
        }
    }
    let map = &raster.map;
    let (origin, res, height) = (map.meta().origin, map.resolution(), map.height());
    let mut out = Vec::new();
    let mut names: HashMap<String, (u32, u32)> = HashMap::new();
    for (col, row, pos) in raw {
        let pos = Vec2::new(short_value(pos.x), short_value(pos.y));
        match map.state_at(pos) {
            None | Some(CellState::Unknown) => continue,
            Some(_) => {}
        }
        let name = router_file_name(col, row);
        if let Some(first) = names.insert(name.clone(), (col, row)) {
            return Err(GenError::Layout {
                field: "transmitters".into(),
                reason: format!(
                    "grid points {first:?} and {:?} share the file name {name} (at most 90 \
                     columns)",
                    (col, row)
                ),
            });
        }
        let index = out.len();
        let mut rng = Stream::transmitter(seed, index, 3);
        let dropped = rng.uniform() < t.dropout;
        let no_file = if t.missing.contains(&[col, row]) {
            Some(NoFile::Listed)
        } else if !survey::admissible(map, pos, t.clearance) {
            Some(NoFile::Obstacle)
        } else if dropped {
            Some(NoFile::Dropout)
        } else {
            None
        };
        let (px, py) = dataset_pixel(pos, origin, res, height);
        out.push(Entry {
            point: GridPoint {
                col,
                row,
                pixel: Vec2::new(px as f64, py as f64),
                pos,
            },
            no_file,
        });
    }
    Ok(out)
}

/// Generates the world of `layout` with `seed`. Deterministic: the same layout text and seed
/// give the same bytes.
pub fn generate(layout: &LayoutFile, seed: u64) -> Result<Generated, GenError> {
    let l = &layout.layout;
    let params = l.radio;
    let raster = Raster::build(layout)?;
    let map = &raster.map;
    let obstacles = obstacles(layout);
    let entries = grid(layout, &raster, seed)?;
    if entries.is_empty() {
        return Err(GenError::Empty(
            "no transmitter grid point lies on the map's known cells".into(),
        ));
    }
    let bounds = map.bounds();
    let shadow = Field::new(
        bounds.min,
        bounds.max,
        params.field_step,
        params.shadow_corr,
        &mut Stream::new(seed, STREAM_SHADOW),
    );
    let radio = Radio {
        params,
        obstacles: &obstacles,
        map,
        shadow,
    };
    let lanes = survey::lanes(&l.survey);
    let (origin, res, height) = (map.meta().origin, map.resolution(), map.height());

    let mut files = BTreeMap::new();
    let mut transmitters = Vec::new();
    let mut missing = Vec::new();
    let mut no_file = [0usize; 3];
    for (index, e) in entries.iter().enumerate() {
        let gp = e.point;
        if let Some(reason) = e.no_file {
            missing.push((gp.col, gp.row));
            no_file[reason as usize] += 1;
            continue;
        }
        let tx = TxRadio::draw(&params, &mut Stream::transmitter(seed, index, 4));
        let rx = survey::drive(
            &lanes,
            &l.survey,
            map,
            gp.pos,
            &mut Stream::transmitter(seed, index, 0),
        );
        let multipath = Waves::new(
            params.multipath_waves,
            params.multipath_corr,
            &mut Stream::transmitter(seed, index, 1),
        );
        let mut noise = Stream::transmitter(seed, index, 2);
        let mut text = String::with_capacity(rx.len() * 34);
        let mut samples = Vec::with_capacity(rx.len());
        for p in rx {
            let z = noise.normal();
            let Some(rssi) = radio.reading(radio.mean(gp.pos, p, &tx, &multipath), z) else {
                continue;
            };
            let (xs, ys) = (g6(p.x), g6(p.y));
            let q = Vec2::new(g6_value(p.x), g6_value(p.y));
            let (px, py) = dataset_pixel(q, origin, res, height);
            text.push_str(&format!("{xs}\t{ys}\t{px}\t{py}\t{rssi:.1}\n"));
            samples.push(RxSample { pos: q, rssi });
        }
        files.insert(router_file_name(gp.col, gp.row), text.into_bytes());
        transmitters.push(Transmitter {
            col: gp.col,
            row: gp.row,
            pos: gp.pos,
            samples,
        });
    }
    let samples: usize = transmitters.iter().map(|t| t.samples.len()).sum();
    if samples == 0 {
        return Err(GenError::Empty(
            "no sample: check that the survey lanes cross free space".into(),
        ));
    }

    let mut info = ROUTER_INFO_HEADER.join(",");
    info.push('\n');
    for e in &entries {
        let gp = e.point;
        info.push_str(&format!(
            "{},{},{},{},{},{}\n",
            gp.col,
            gp.row,
            gp.pixel.x,
            gp.pixel.y,
            short(gp.pos.x),
            short(gp.pos.y)
        ));
    }
    files.insert(ROUTER_INFO.into(), info.into_bytes());
    files.insert(IMAGE.into(), raster.pgm_bytes());
    files.insert(YAML.into(), raster.yaml_text().into_bytes());
    files.insert(LAYOUT_FILE.into(), layout.text.clone().into_bytes());
    files.insert(
        PROVENANCE_FILE.into(),
        format!(
            "# Written by dcm-worldgen: this folder is `dcm-worldgen gen --layout layout.toml \
             --seed {seed}` (docs/WORLDS.md).\ngenerator = \"dcm-worldgen\"\nlayout = \
             \"{LAYOUT_FILE}\"\nseed = {seed}\n"
        )
        .into_bytes(),
    );
    let summary = Summary {
        grid_points: entries.len(),
        files: transmitters.len(),
        no_file,
        samples,
        pixels: (map.width(), map.height()),
        resolution: res,
        origin,
        free_fraction: raster.free_fraction(),
    };
    files.insert(
        "README.md".into(),
        readme(layout, seed, &summary).into_bytes(),
    );
    files.insert("LICENSE".into(), LICENSE.as_bytes().to_vec());
    let dataset = RssiDataset {
        dir: PathBuf::from(format!("<generated {}>", l.name)),
        grid: entries.iter().map(|e| e.point).collect(),
        transmitters,
        missing,
    };
    Ok(Generated {
        files,
        dataset,
        raster,
        summary,
    })
}

const LICENSE: &str = "Synthetic data: generated by dcm-worldgen (part of the dcm project) from \
the layout in layout.toml; it contains no measured data. The radio model's defaults were \
calibrated on the DCM-RSSI dataset (MIT, github.com/wenhaol/DCM-RSSI, see data/dcm-rssi/LICENSE), \
but no value of that dataset is copied here.

These files are released under the MIT licence, like the dcm project:

Permission is hereby granted, free of charge, to any person obtaining a copy
of this software and associated documentation files (the \"Software\"), to deal
in the Software without restriction, including without limitation the rights
to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
copies of the Software, and to permit persons to whom the Software is
furnished to do so, subject to the following conditions:

The above copyright notice and this permission notice shall be included in all
copies or substantial portions of the Software.

THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
SOFTWARE.
";

fn readme(layout: &LayoutFile, seed: u64, s: &Summary) -> String {
    let l = &layout.layout;
    let name = &l.name;
    let (w, h) = s.pixels;
    let size = (w as f64 * s.resolution, h as f64 * s.resolution);
    let spacing = match &l.transmitters.grid {
        Some(g) => format!("spacing {} m", short(g.spacing)),
        None => "explicit positions".to_string(),
    };
    let description = if l.description.trim().is_empty() {
        String::new()
    } else {
        format!("{}\n\n", l.description.trim())
    };
    format!(
        "# {name}: a synthetic world in the DCM-RSSI format (generated, not measured)

{description}**Synthetic.** Every RSSI value in this folder was computed by `dcm-worldgen` from the
site layout in `layout.toml` and a radio model whose defaults were calibrated on the real
DCM-RSSI survey (`data/dcm-rssi`); nothing here was measured. Use it to exercise the stack
on other geometries, not as evidence of how a real radio behaves at this site.

## How it was generated

```sh
cargo run --release -p dcm-worldgen -- gen --layout data/{name}/layout.toml --seed {seed} --out data/{name}
```

The same layout and seed give byte-identical files (`worldgen.toml` records the seed; the
crate's tests regenerate this folder and compare). The radio model, the calibration and how to
model another site are described in `docs/WORLDS.md`.

## Files (the format of `data/dcm-rssi`, read by `dcm_world::World::load`)

- `router_info.csv`: {grid} transmitter grid points, {spacing}; Row 0 is the top row, as in
  DCM-RSSI. {files} have a data file; without one: {obst} in or next to an obstacle,
  {listed} listed as missing in the layout, {drop} lost at random.
- `router_{{Col}}{{Row}}.txt`: {samples} samples in all, one survey run per transmitter along
  the lanes of `layout.toml`; tab-separated `x y x_map y_map rssi`, RSSI in whole dB.
- `Vis_map.pgm` / `Vis_map.yaml`: occupancy grid in the ROS map_server format, {w} x {h}
  pixels ({sx} m x {sy} m), {res} m per pixel, origin ({ox}, {oy}); 254 = free, 0 = occupied,
  205 = unknown; {free:.0}% of the cells are free.
- `layout.toml`: the layout this folder was generated from; `worldgen.toml`: the seed;
  `LICENSE`: MIT, synthetic data.
",
        grid = s.grid_points,
        files = s.files,
        obst = s.no_file[0],
        listed = s.no_file[1],
        drop = s.no_file[2],
        samples = s.samples,
        sx = short(size.0),
        sy = short(size.1),
        res = short(s.resolution),
        ox = short(s.origin.x),
        oy = short(s.origin.y),
        free = 100.0 * s.free_fraction,
    )
}

/// Writes a generated world into `dir` (created if needed).
///
/// A folder that exists, is not empty and has no `worldgen.toml` is refused unless `force`
/// (so a real survey is never overwritten by accident). Stale `router_*.txt` files of an
/// earlier generation are removed.
pub fn write(generated: &Generated, dir: &Path, force: bool) -> Result<(), GenError> {
    if dir.exists() {
        let entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| GenError::io(dir, e))?
            .map(|e| e.map(|e| e.path()).map_err(|e| GenError::io(dir, e)))
            .collect::<Result<_, _>>()?;
        let ours = dir.join(PROVENANCE_FILE).is_file();
        if !entries.is_empty() && !ours && !force {
            return Err(GenError::OutDir {
                dir: dir.to_path_buf(),
                reason: format!(
                    "not empty and not a dcm-worldgen folder (no {PROVENANCE_FILE}); pass \
                     --force to write into it"
                ),
            });
        }
        for path in entries {
            let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
                continue;
            };
            let stale = name.starts_with("router_")
                && name.ends_with(".txt")
                && !generated.files.contains_key(name);
            if stale {
                std::fs::remove_file(&path).map_err(|e| GenError::io(&path, e))?;
            }
        }
    } else {
        std::fs::create_dir_all(dir).map_err(|e| GenError::io(dir, e))?;
    }
    for (name, bytes) in &generated.files {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| GenError::io(&path, e))?;
    }
    Ok(())
}

/// Differences between a generated world and a folder on disk: names of files that differ,
/// are missing on disk, or exist on disk without being generated and would change what
/// loads (`router_*.txt`, `*.yaml`, `*.pgm`).
pub fn diff(generated: &Generated, dir: &Path) -> Result<Vec<String>, GenError> {
    let mut out = Vec::new();
    for (name, bytes) in &generated.files {
        let path = dir.join(name);
        match std::fs::read(&path) {
            Ok(disk) if disk == *bytes => {}
            Ok(_) => out.push(format!("{name}: differs")),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                out.push(format!("{name}: missing on disk"));
            }
            Err(e) => return Err(GenError::io(&path, e)),
        }
    }
    for entry in std::fs::read_dir(dir).map_err(|e| GenError::io(dir, e))? {
        let entry = entry.map_err(|e| GenError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().to_string();
        let loads = (name.starts_with("router_") && name.ends_with(".txt"))
            || name.ends_with(".yaml")
            || name.ends_with(".yml")
            || name.ends_with(".pgm");
        if loads && !generated.files.contains_key(&name) {
            out.push(format!("{name}: on disk only"));
        }
    }
    Ok(out)
}
