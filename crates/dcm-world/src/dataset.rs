//! The DCM-RSSI dataset format: `router_info.csv` plus one `router_{Col}{Row}.txt` per
//! transmitter grid point (see `data/dcm-rssi/README.md`).
//!
//! Nothing about the shipped site (9 x 11 grid, coordinates) is hard-coded: any folder in this
//! format loads.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use dcm_core::Vec2;

use crate::error::WorldError;
use crate::fields::{FieldAt, parse_f64, parse_u32};

/// Name of the grid description file inside a dataset folder.
pub const ROUTER_INFO: &str = "router_info.csv";

/// The exact header of `router_info.csv`.
pub const ROUTER_INFO_HEADER: [&str; 6] = [
    "Col",
    "Row",
    "X_Coordinate_MAP",
    "Y_Coordinate_MAP",
    "Original_X_Value",
    "Original_Y_Value",
];

/// Column names of a `router_{Col}{Row}.txt` row.
const RX_FIELDS: [&str; 5] = ["x", "y", "x_map", "y_map", "rssi"];

/// One RSSI measurement: where the receiver was and what it measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxSample {
    /// Receiver position (m, world frame).
    pub pos: Vec2,
    /// Received signal strength (dB; closer to 0 is stronger).
    pub rssi: f64,
}

/// A row of `router_info.csv`: a transmitter grid point, whether or not it has a data file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPoint {
    /// Grid column (`Col`).
    pub col: u32,
    /// Grid row (`Row`).
    pub row: u32,
    /// Map pixel as listed (`X_Coordinate_MAP`, `Y_Coordinate_MAP`): x = image column,
    /// y = image row counted from the top.
    pub pixel: Vec2,
    /// Metric position (`Original_X_Value`, `Original_Y_Value`).
    pub pos: Vec2,
}

/// A transmitter grid point that has a data file, with its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Transmitter {
    /// Grid column.
    pub col: u32,
    /// Grid row.
    pub row: u32,
    /// Transmitter position (m).
    pub pos: Vec2,
    /// Receiver samples in file order (empty if the file is empty).
    pub samples: Vec<RxSample>,
}

/// A loaded dataset folder.
#[derive(Debug, Clone, PartialEq)]
pub struct RssiDataset {
    /// The folder it was loaded from.
    pub dir: PathBuf,
    /// Every row of `router_info.csv`, in file order.
    pub grid: Vec<GridPoint>,
    /// Grid points that have a data file, in `router_info.csv` order.
    pub transmitters: Vec<Transmitter>,
    /// (Col, Row) of grid points without a data file, in `router_info.csv` order.
    pub missing: Vec<(u32, u32)>,
}

/// The data file name of grid point (`col`, `row`): `router_{col}{row}.txt`.
pub fn router_file_name(col: u32, row: u32) -> String {
    format!("router_{col}{row}.txt")
}

impl RssiDataset {
    /// Loads a dataset folder.
    ///
    /// Rules:
    /// - `router_info.csv` is required, with the exact header [`ROUTER_INFO_HEADER`], six
    ///   comma-separated fields per row, no duplicate (Col, Row), and at least one row.
    /// - For each row, `router_{Col}{Row}.txt` is read if it exists. An absent file is
    ///   accepted and reported in [`RssiDataset::missing`]. An empty file is accepted as a
    ///   transmitter with zero samples (it was measured, nothing was received); truth fields
    ///   ignore such transmitters.
    /// - Data rows have exactly five whitespace-separated (normally tab-separated) fields
    ///   `x y x_map y_map rssi`, all finite numbers; blank lines are skipped.
    /// - Two grid points that produce the same file name, or a `router_*.txt` file in the
    ///   folder that no grid point names, are errors (the info file and the data disagree).
    /// - At least one sample in total is required.
    pub fn load(dir: &Path) -> Result<RssiDataset, WorldError> {
        let info_path = dir.join(ROUTER_INFO);
        let info_text = read_text(&info_path)?;
        let grid = parse_router_info(&info_path, &info_text)?;
        if grid.is_empty() {
            return Err(WorldError::EmptyDataset {
                dir: info_path,
                reason: "no transmitter rows".into(),
            });
        }
        let names = file_names(dir, &grid)?;
        check_no_orphans(dir, &names)?;

        let mut transmitters = Vec::new();
        let mut missing = Vec::new();
        for gp in &grid {
            let path = dir.join(router_file_name(gp.col, gp.row));
            match std::fs::read_to_string(&path) {
                Ok(text) => transmitters.push(Transmitter {
                    col: gp.col,
                    row: gp.row,
                    pos: gp.pos,
                    samples: parse_router_file(&path, &text)?,
                }),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    missing.push((gp.col, gp.row));
                }
                Err(e) => return Err(WorldError::io(&path, e)),
            }
        }
        let dataset = RssiDataset {
            dir: dir.to_path_buf(),
            grid,
            transmitters,
            missing,
        };
        if dataset.sample_count() == 0 {
            return Err(WorldError::EmptyDataset {
                dir: dir.to_path_buf(),
                reason: "no transmitter file holds any sample".into(),
            });
        }
        Ok(dataset)
    }

    /// Total number of samples over all transmitters.
    pub fn sample_count(&self) -> usize {
        self.transmitters.iter().map(|t| t.samples.len()).sum()
    }

    /// Transmitters with at least one sample.
    pub fn transmitters_with_samples(&self) -> impl Iterator<Item = &Transmitter> + '_ {
        self.transmitters.iter().filter(|t| !t.samples.is_empty())
    }

    /// The transmitter at grid point (`col`, `row`), if it has a file.
    pub fn transmitter(&self, col: u32, row: u32) -> Option<&Transmitter> {
        self.transmitters
            .iter()
            .find(|t| t.col == col && t.row == row)
    }

    /// Every measurement as `(tx_pos, rx_pos, rssi)`.
    pub fn pairs(&self) -> impl Iterator<Item = (Vec2, Vec2, f64)> + '_ {
        self.transmitters
            .iter()
            .flat_map(|t| t.samples.iter().map(move |s| (t.pos, s.pos, s.rssi)))
    }
}

fn read_text(path: &Path) -> Result<String, WorldError> {
    std::fs::read_to_string(path).map_err(|e| WorldError::io(path, e))
}

/// Parses `router_info.csv` (header + rows).
fn parse_router_info(file: &Path, text: &str) -> Result<Vec<GridPoint>, WorldError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, l)| l).unwrap_or("");
    let found: Vec<&str> = header.split(',').map(str::trim).collect();
    if found != ROUTER_INFO_HEADER {
        return Err(WorldError::Header {
            file: file.to_path_buf(),
            expected: ROUTER_INFO_HEADER.join(","),
            found: header.trim().to_string(),
        });
    }
    let mut grid = Vec::new();
    let mut seen: HashMap<(u32, u32), usize> = HashMap::new();
    for (idx, raw) in lines {
        let line = idx + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = raw.split(',').collect();
        if cols.len() != ROUTER_INFO_HEADER.len() {
            return Err(WorldError::ColumnCount {
                file: file.to_path_buf(),
                line,
                expected: ROUTER_INFO_HEADER.len(),
                found: cols.len(),
            });
        }
        let at = |i: usize| FieldAt {
            file,
            line,
            field: ROUTER_INFO_HEADER[i],
        };
        let col = parse_u32(at(0), cols[0])?;
        let row = parse_u32(at(1), cols[1])?;
        let px = parse_f64(at(2), cols[2])?;
        let py = parse_f64(at(3), cols[3])?;
        let x = parse_f64(at(4), cols[4])?;
        let y = parse_f64(at(5), cols[5])?;
        if let Some(&first_line) = seen.get(&(col, row)) {
            return Err(WorldError::DuplicateRow {
                file: file.to_path_buf(),
                line,
                first_line,
                col,
                row,
            });
        }
        seen.insert((col, row), line);
        grid.push(GridPoint {
            col,
            row,
            pixel: Vec2::new(px, py),
            pos: Vec2::new(x, y),
        });
    }
    Ok(grid)
}

/// Maps every expected file name to its grid point, rejecting ambiguous names.
fn file_names(dir: &Path, grid: &[GridPoint]) -> Result<HashMap<String, (u32, u32)>, WorldError> {
    let mut names = HashMap::new();
    for gp in grid {
        let name = router_file_name(gp.col, gp.row);
        if let Some(&first) = names.get(&name) {
            return Err(WorldError::AmbiguousName {
                file: dir.join(&name),
                first,
                second: (gp.col, gp.row),
            });
        }
        names.insert(name, (gp.col, gp.row));
    }
    Ok(names)
}

/// Rejects `router_*.txt` files that no grid point names.
fn check_no_orphans(dir: &Path, names: &HashMap<String, (u32, u32)>) -> Result<(), WorldError> {
    let entries = std::fs::read_dir(dir).map_err(|e| WorldError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| WorldError::io(dir, e))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if name.starts_with("router_") && name.ends_with(".txt") && !names.contains_key(name) {
            return Err(WorldError::UnmatchedFile { file: entry.path() });
        }
    }
    Ok(())
}

/// Parses one `router_{Col}{Row}.txt`.
fn parse_router_file(file: &Path, text: &str) -> Result<Vec<RxSample>, WorldError> {
    let mut samples = Vec::new();
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        let cols: Vec<&str> = raw.split_whitespace().collect();
        if cols.is_empty() {
            continue;
        }
        if cols.len() != RX_FIELDS.len() {
            return Err(WorldError::ColumnCount {
                file: file.to_path_buf(),
                line,
                expected: RX_FIELDS.len(),
                found: cols.len(),
            });
        }
        let mut v = [0.0; 5];
        for (i, (slot, text)) in v.iter_mut().zip(&cols).enumerate() {
            let at = FieldAt {
                file,
                line,
                field: RX_FIELDS[i],
            };
            *slot = parse_f64(at, text)?;
        }
        samples.push(RxSample {
            pos: Vec2::new(v[0], v[1]),
            rssi: v[4],
        });
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_follow_col_then_row() {
        assert_eq!(router_file_name(4, 5), "router_45.txt");
        assert_eq!(router_file_name(1, 10), "router_110.txt");
    }

    #[test]
    fn router_rows_parse() {
        let text = "-0.75\t4.22\t84\t9\t-38.0\n\n-0.86 4.21 82 9 -36\n";
        let s = parse_router_file(Path::new("r.txt"), text).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].pos, Vec2::new(-0.86, 4.21));
        assert_eq!(s[1].rssi, -36.0);
    }

    #[test]
    fn info_header_must_match() {
        let e = parse_router_info(Path::new("i.csv"), "Col,Row,X\n").unwrap_err();
        assert!(matches!(e, WorldError::Header { .. }), "{e}");
    }
}
