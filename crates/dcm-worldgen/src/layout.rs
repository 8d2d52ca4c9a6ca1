//! The layout file: a site's geometry (map size or an existing map, walls, boxes, open
//! areas), its transmitter grid and its survey lanes, plus optional radio parameters.
//!
//! Every length is in metres, in the world frame of the generated files (x right, y up).
//! Unknown keys are errors. See `docs/WORLDS.md` for a commented example.

use std::path::{Path, PathBuf};

use dcm_core::Vec2;
use serde::Deserialize;

use crate::error::GenError;
use crate::radio::RadioParams;

/// A whole layout file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    /// World name (the README's title; by convention the folder name, e.g. `gen-office`).
    pub name: String,
    /// One or two sentences on what the site is (copied into the README).
    #[serde(default)]
    pub description: String,
    /// The occupancy map.
    pub map: MapSpec,
    /// Free rectangles painted over the map background (`[[open]]`).
    #[serde(default)]
    pub open: Vec<RectSpec>,
    /// Walls (`[[wall]]`): polylines with a thickness and an attenuation per crossing.
    #[serde(default, rename = "wall")]
    pub walls: Vec<WallSpec>,
    /// Shelves, cabinets and other solid boxes (`[[box]]`), axis-aligned.
    #[serde(default, rename = "box")]
    pub boxes: Vec<BoxSpec>,
    /// Where the transmitters were placed.
    pub transmitters: TransmitterSpec,
    /// Where the survey robot drove.
    pub survey: SurveySpec,
    /// Radio model parameters (defaults: calibrated on the shipped survey).
    #[serde(default)]
    pub radio: RadioParams,
}

/// What the map background is before open areas, walls and boxes are painted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// Free space everywhere (the default).
    #[default]
    Free,
    /// Unknown (outside the building); `[[open]]` areas are painted free.
    Unknown,
}

/// The map: either a size (`size`, `resolution`, `origin`) or an existing ROS map (`file`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    /// An existing `map_server` YAML (relative to the layout file). Its image is copied;
    /// walls and boxes of the layout are painted on top.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Width and height (m) of a new map.
    #[serde(default)]
    pub size: Option<[f64; 2]>,
    /// Metres per pixel of a new map.
    #[serde(default = "default_resolution")]
    pub resolution: f64,
    /// World position of the lower-left corner of a new map.
    #[serde(default)]
    pub origin: [f64; 2],
    /// Background of a new map.
    #[serde(default)]
    pub background: Background,
    /// Thickness of an occupied frame painted along the map's edges (0: none). Radio-neutral.
    #[serde(default)]
    pub border: f64,
    /// Attenuation (dB) per run of occupied cells a link crosses in the map image (useful
    /// with `file`, whose obstacles are not listed as walls; 0: the image is radio-neutral).
    #[serde(default)]
    pub occupied_attenuation_db: f64,
}

fn default_resolution() -> f64 {
    0.05
}

/// An axis-aligned rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectSpec {
    /// Lower-left corner.
    pub min: [f64; 2],
    /// Upper-right corner.
    pub max: [f64; 2],
}

/// A wall: a polyline of at least two points.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// The polyline's vertices (a closed wall repeats its first point at the end).
    pub points: Vec<[f64; 2]>,
    /// Drawn thickness (m).
    #[serde(default = "default_thickness")]
    pub thickness: f64,
    /// Loss (dB) each time a link crosses one of the polyline's segments.
    pub attenuation_db: f64,
}

fn default_thickness() -> f64 {
    0.1
}

/// A solid axis-aligned box (shelf, cabinet, partition block).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Lower-left corner.
    pub min: [f64; 2],
    /// Upper-right corner.
    pub max: [f64; 2],
    /// Loss (dB) of a link that passes through the box.
    pub attenuation_db: f64,
    /// Whether the box is drawn occupied in the map (false: radio-only, e.g. a glass pane
    /// already in the map image).
    #[serde(default = "default_true")]
    pub draw: bool,
}

fn default_true() -> bool {
    true
}

/// A regular transmitter grid: Col 0 is the column at `min.x`, Row 0 the top row (the last
/// one at or below `max.y`), as in DCM-RSSI. With more than 10 columns and more than 10 rows
/// the Col labels start at 10, so that the file names `router_{Col}{Row}` stay unique.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Lower-left grid point.
    pub min: [f64; 2],
    /// Upper-right limit (the last column / row is the last one at or before it).
    pub max: [f64; 2],
    /// Spacing (m) in both axes.
    pub spacing: f64,
}

/// The transmitter positions: a grid, or explicit points (Col = index % 10, Row = index / 10).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransmitterSpec {
    /// A regular grid.
    #[serde(default)]
    pub grid: Option<GridSpec>,
    /// Explicit positions.
    #[serde(default)]
    pub points: Vec<[f64; 2]>,
    /// (Col, Row) of grid points listed in `router_info.csv` but without a data file.
    #[serde(default)]
    pub missing: Vec<[u32; 2]>,
    /// Grid points closer than this to an occupied cell (or not in a free cell) get no file.
    #[serde(default = "default_tx_clearance")]
    pub clearance: f64,
    /// Probability that a grid point's file is lost at random.
    #[serde(default)]
    pub dropout: f64,
}

fn default_tx_clearance() -> f64 {
    0.15
}

/// Which axis the lanes of a lawnmower pattern run along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Lanes parallel to x, stacked in y (the shipped survey).
    #[default]
    X,
    /// Lanes parallel to y, stacked in x.
    Y,
}

/// A back-and-forth pattern of straight lanes over a rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawnmowerSpec {
    /// Lower-left corner of the covered rectangle.
    pub min: [f64; 2],
    /// Upper-right corner.
    pub max: [f64; 2],
    /// Distance between lanes (m).
    pub spacing: f64,
    /// Lane direction.
    #[serde(default)]
    pub axis: Axis,
}

/// One explicit lane: a polyline driven from its first point to its last.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneSpec {
    /// The vertices.
    pub points: Vec<[f64; 2]>,
}

/// The survey: one run of the robot per transmitter over the same lanes.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveySpec {
    /// Mean distance between consecutive samples (m); the shipped survey has 0.12 m.
    #[serde(default = "default_step")]
    pub step: f64,
    /// Samples closer than this to an occupied cell (or not in a free cell) are not taken.
    #[serde(default = "default_survey_clearance")]
    pub clearance: f64,
    /// Standard deviation of the slow sideways wander of the robot off its lane (m).
    #[serde(default = "default_wobble")]
    pub wobble: f64,
    /// Probability that a sample is lost.
    #[serde(default = "default_sample_dropout")]
    pub sample_dropout: f64,
    /// The robot cannot drive over the transmitter: no sample closer than this to it (m).
    /// The shipped survey has almost none within 0.2 m.
    #[serde(default = "default_tx_keepout")]
    pub tx_keepout: f64,
    /// Lawnmower patterns (`[[survey.lawnmower]]`), driven first, in order.
    #[serde(default)]
    pub lawnmower: Vec<LawnmowerSpec>,
    /// Explicit lanes (`[[survey.lane]]`), driven after the patterns.
    #[serde(default)]
    pub lane: Vec<LaneSpec>,
}

fn default_step() -> f64 {
    0.12
}
fn default_survey_clearance() -> f64 {
    0.1
}
fn default_wobble() -> f64 {
    0.03
}
fn default_sample_dropout() -> f64 {
    0.03
}
fn default_tx_keepout() -> f64 {
    0.2
}

/// A layout with the folder it came from (relative paths resolve against it).
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutFile {
    /// The parsed layout.
    pub layout: Layout,
    /// The file's text, copied verbatim into generated folders as `layout.toml`.
    pub text: String,
    /// The folder of the layout file.
    pub dir: PathBuf,
}

impl LayoutFile {
    /// Reads, parses and validates a layout file.
    pub fn load(path: &Path) -> Result<LayoutFile, GenError> {
        let text = std::fs::read_to_string(path).map_err(|e| GenError::io(path, e))?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        LayoutFile::parse(&text, &dir).map_err(|e| match e {
            GenError::Toml { source, .. } => GenError::Toml {
                file: path.to_path_buf(),
                source,
            },
            other => other,
        })
    }

    /// Parses and validates layout text; `dir` anchors relative paths.
    pub fn parse(text: &str, dir: &Path) -> Result<LayoutFile, GenError> {
        let layout: Layout = toml::from_str(text).map_err(|source| GenError::Toml {
            file: PathBuf::from("<layout>"),
            source: Box::new(source),
        })?;
        layout.validate()?;
        Ok(LayoutFile {
            layout,
            text: text.to_string(),
            dir: dir.to_path_buf(),
        })
    }

    /// The map file, resolved against the layout's folder.
    pub fn map_file(&self) -> Option<PathBuf> {
        self.layout.map.file.as_ref().map(|f| self.dir.join(f))
    }
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> GenError {
    GenError::Layout {
        field: field.into(),
        reason: reason.into(),
    }
}

fn finite(field: &str, v: &[f64]) -> Result<(), GenError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, format!("non-finite value in {v:?}")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), GenError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and > 0, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), GenError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and >= 0, got {v}")))
    }
}

fn probability(field: &str, v: f64) -> Result<(), GenError> {
    if (0.0..1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("must lie in [0, 1), got {v}")))
    }
}

fn rect(field: &str, min: [f64; 2], max: [f64; 2]) -> Result<(), GenError> {
    finite(field, &[min[0], min[1], max[0], max[1]])?;
    if min[0] < max[0] && min[1] < max[1] {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("min {min:?} must be below max {max:?}"),
        ))
    }
}

/// Largest number of map pixels a layout may ask for (a 40 m x 40 m site at 5 cm).
const MAX_PIXELS: f64 = 800.0 * 800.0;

impl Layout {
    /// Checks every value (names the offending key).
    pub fn validate(&self) -> Result<(), GenError> {
        if self.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        let m = &self.map;
        match (&m.file, m.size) {
            (Some(_), Some(_)) => return Err(invalid("map", "give either `file` or `size`")),
            (None, None) => return Err(invalid("map", "give `size` (or an existing `file`)")),
            (None, Some(size)) => {
                positive("map.size[0]", size[0])?;
                positive("map.size[1]", size[1])?;
                positive("map.resolution", m.resolution)?;
                finite("map.origin", &m.origin)?;
                let px = (size[0] / m.resolution).round() * (size[1] / m.resolution).round();
                if !(1.0..=MAX_PIXELS).contains(&px) {
                    return Err(invalid(
                        "map.size",
                        format!("{px} pixels (at most {MAX_PIXELS})"),
                    ));
                }
            }
            (Some(_), None) => {}
        }
        non_negative("map.border", m.border)?;
        non_negative("map.occupied_attenuation_db", m.occupied_attenuation_db)?;
        for (i, r) in self.open.iter().enumerate() {
            rect(&format!("open[{i}]"), r.min, r.max)?;
        }
        for (i, w) in self.walls.iter().enumerate() {
            let f = format!("wall[{i}]");
            if w.points.len() < 2 {
                return Err(invalid(&f, "a wall needs at least two points"));
            }
            for p in &w.points {
                finite(&f, p)?;
            }
            positive(&format!("{f}.thickness"), w.thickness)?;
            non_negative(&format!("{f}.attenuation_db"), w.attenuation_db)?;
        }
        for (i, b) in self.boxes.iter().enumerate() {
            let f = format!("box[{i}]");
            rect(&f, b.min, b.max)?;
            non_negative(&format!("{f}.attenuation_db"), b.attenuation_db)?;
        }
        let t = &self.transmitters;
        match (&t.grid, t.points.is_empty()) {
            (Some(_), false) => {
                return Err(invalid("transmitters", "give either `grid` or `points`"));
            }
            (None, true) => return Err(invalid("transmitters", "give `grid` or `points`")),
            (Some(g), true) => {
                rect("transmitters.grid", g.min, g.max)?;
                positive("transmitters.grid.spacing", g.spacing)?;
                let n = ((g.max[0] - g.min[0]) / g.spacing + 1.0)
                    * ((g.max[1] - g.min[1]) / g.spacing + 1.0);
                let cols = (g.max[0] - g.min[0]) / g.spacing + 1.0;
                if n > 2000.0 || cols > 90.0 {
                    return Err(invalid(
                        "transmitters.grid",
                        format!("{n:.0} grid points, {cols:.0} columns (at most 2000, 90)"),
                    ));
                }
            }
            (None, false) => {
                for p in &t.points {
                    finite("transmitters.points", p)?;
                }
            }
        }
        non_negative("transmitters.clearance", t.clearance)?;
        probability("transmitters.dropout", t.dropout)?;
        let s = &self.survey;
        positive("survey.step", s.step)?;
        if s.step < 0.01 {
            return Err(invalid("survey.step", "must be at least 0.01 m"));
        }
        non_negative("survey.clearance", s.clearance)?;
        non_negative("survey.wobble", s.wobble)?;
        probability("survey.sample_dropout", s.sample_dropout)?;
        non_negative("survey.tx_keepout", s.tx_keepout)?;
        if s.lawnmower.is_empty() && s.lane.is_empty() {
            return Err(invalid(
                "survey",
                "give at least one [[survey.lawnmower]] or [[survey.lane]]",
            ));
        }
        for (i, l) in s.lawnmower.iter().enumerate() {
            let f = format!("survey.lawnmower[{i}]");
            rect(&f, l.min, l.max)?;
            positive(&format!("{f}.spacing"), l.spacing)?;
        }
        for (i, l) in s.lane.iter().enumerate() {
            let f = format!("survey.lane[{i}]");
            if l.points.len() < 2 {
                return Err(invalid(&f, "a lane needs at least two points"));
            }
            for p in &l.points {
                finite(&f, p)?;
            }
        }
        self.radio.validate()
    }
}

/// `[x, y]` as a vector.
pub fn v2(p: [f64; 2]) -> Vec2 {
    Vec2::new(p[0], p[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
[map]
size = [4.0, 3.0]
[transmitters]
grid = { min = [0.5, 0.5], max = [3.5, 2.5], spacing = 1.0 }
[[survey.lawnmower]]
min = [0.2, 0.2]
max = [3.8, 2.8]
spacing = 0.4
"#;

    #[test]
    fn minimal_layout_parses_with_defaults() {
        let l = LayoutFile::parse(MINIMAL, Path::new("/x")).unwrap().layout;
        assert_eq!(l.map.resolution, 0.05);
        assert_eq!(l.map.background, Background::Free);
        assert_eq!(l.survey.step, 0.12);
        assert_eq!(l.radio, RadioParams::default());
    }

    #[test]
    fn rejects_bad_layouts() {
        let unknown = format!("{MINIMAL}colour = 1\n");
        assert!(LayoutFile::parse(&unknown, Path::new("")).is_err());
        let both = MINIMAL.replace("size = [4.0, 3.0]", "size = [4.0, 3.0]\nfile = \"m.yaml\"");
        let e = LayoutFile::parse(&both, Path::new("")).unwrap_err();
        assert!(e.to_string().contains("either `file` or `size`"), "{e}");
        let bad = MINIMAL.replace("spacing = 1.0", "spacing = -1.0");
        let e = LayoutFile::parse(&bad, Path::new("")).unwrap_err();
        assert!(e.to_string().contains("transmitters.grid"), "{e}");
        let wall = format!("{MINIMAL}[[wall]]\npoints = [[0.0, 0.0]]\nattenuation_db = 3.0\n");
        let e = LayoutFile::parse(&wall, Path::new("")).unwrap_err();
        assert!(e.to_string().contains("wall[0]"), "{e}");
    }
}
