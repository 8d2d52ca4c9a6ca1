//! Loading the shipped dataset and rejecting malformed folders.

mod common;

use common::{TempDir, world};
use dcm_core::Vec2;
use dcm_world::{RssiDataset, WorldError, default_world_dir};

#[test]
fn shipped_dataset_loads_with_gaps() {
    let ds = &world().dataset;
    let dir = default_world_dir();
    let files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with("router_") && n.ends_with(".txt"))
        .collect();
    assert_eq!(files.len(), 92);
    assert_eq!(ds.transmitters.len(), files.len());
    let info = std::fs::read_to_string(dir.join("router_info.csv")).unwrap();
    let rows = info
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .count();
    assert_eq!(ds.grid.len(), rows);
    assert_eq!(ds.missing.len(), rows - files.len());
    assert!(ds.missing.contains(&(1, 0)));
    assert!(ds.transmitter(1, 0).is_none());
    assert!(ds.transmitter(1, 10).is_some());
}

#[test]
fn sample_count_and_values_match_raw_text() {
    let ds = &world().dataset;
    let dir = default_world_dir();
    let (mut lines, mut rssi_sum) = (0usize, 0.0f64);
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.starts_with("router_") && name.ends_with(".txt") {
            let text = std::fs::read_to_string(dir.join(&name)).unwrap();
            for l in text.lines() {
                lines += 1;
                rssi_sum += l.rsplit('\t').next().unwrap().parse::<f64>().unwrap();
            }
        }
    }
    assert_eq!(ds.sample_count(), lines);
    assert_eq!(ds.pairs().count(), lines);
    let sum: f64 = ds.pairs().map(|(_, _, r)| r).sum();
    assert!(
        (sum - rssi_sum).abs() < 1e-6 * rssi_sum.abs(),
        "{sum} vs {rssi_sum}"
    );
}

#[test]
fn transmitter_positions_follow_the_documented_grid() {
    // README: grid spacing 0.48 m, x from -4.5 (Col 0), y from 4.2 (Row 0) downwards.
    let ds = &world().dataset;
    for t in &ds.transmitters {
        let expected = Vec2::new(-4.5 + 0.48 * t.col as f64, 4.2 - 0.48 * t.row as f64);
        assert!((t.pos - expected).norm() < 1e-9, "{} {}", t.col, t.row);
        assert!(!t.samples.is_empty());
    }
    for (tx, _, _) in ds.pairs().take(5) {
        assert_eq!(tx, ds.transmitters[0].pos);
    }
}

const HEADER: &str =
    "Col,Row,X_Coordinate_MAP,Y_Coordinate_MAP,Original_X_Value,Original_Y_Value\n";
const GOOD_ROWS: &str = "-1.0\t2.0\t80\t40\t-40.0\n-1.1\t2.1\t78\t38\t-41.5\n";

/// A two-transmitter folder: (4,5) with `router_45` text, (0,0) with two good rows.
fn folder(router_45: &str) -> TempDir {
    let d = TempDir::new("ds");
    d.write(
        "router_info.csv",
        format!("{HEADER}4,5,48,58,-2.58,1.8\n0,0,10,9,-4.5,4.2\n"),
    );
    d.write("router_45.txt", router_45);
    d.write("router_00.txt", GOOD_ROWS);
    d
}

fn load_err(d: &TempDir) -> WorldError {
    match RssiDataset::load(d.path()) {
        Ok(_) => panic!("loaded a malformed dataset"),
        Err(e) => e,
    }
}

#[test]
fn small_folder_loads() {
    let d = folder(GOOD_ROWS);
    let ds = RssiDataset::load(d.path()).unwrap();
    assert_eq!(ds.transmitters.len(), 2);
    assert_eq!(ds.transmitters[0].samples[1].rssi, -41.5);
    assert_eq!(ds.transmitters[1].pos, Vec2::new(-4.5, 4.2));
    assert_eq!(ds.grid[0].pixel, Vec2::new(48.0, 58.0));
    assert!(ds.missing.is_empty());
}

#[test]
fn non_number_rssi_names_file_line_and_field() {
    let d = folder("-1.0\t2.0\t80\t40\t-40.0\n-1.0\t2.0\t80\t40\tabc\n");
    let e = load_err(&d);
    let expected = format!(
        "{}:2: field `rssi`: not a number: \"abc\"",
        d.path().join("router_45.txt").display()
    );
    assert_eq!(e.to_string(), expected);
    assert!(matches!(
        e,
        WorldError::Parse {
            line: 2,
            field: "rssi",
            ..
        }
    ));
}

#[test]
fn four_columns_rejected() {
    let d = folder("-1.0\t2.0\t80\t40\t-40.0\n\n-1.0\t2.0\t80\t-40.0\n");
    let e = load_err(&d);
    assert!(
        e.to_string()
            .ends_with("router_45.txt:3: expected 5 columns, found 4"),
        "{e}"
    );
}

#[test]
fn nan_and_infinity_rejected_naming_field() {
    let d = folder("-1.0\t2.0\t80\t40\tNaN\n");
    let e = load_err(&d);
    assert!(
        matches!(
            e,
            WorldError::NonFinite {
                line: 1,
                field: "rssi",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("router_45.txt:1: field `rssi`: value is not finite")
    );
    let d = folder("-1.0\tinf\t80\t40\t-40\n");
    let e = load_err(&d);
    assert!(matches!(e, WorldError::NonFinite { field: "y", .. }), "{e}");
}

#[test]
fn missing_router_info_rejected() {
    let d = TempDir::new("noinfo");
    d.write("router_00.txt", GOOD_ROWS);
    let e = load_err(&d);
    assert!(matches!(e, WorldError::Missing { .. }), "{e}");
    assert!(
        e.to_string()
            .ends_with("router_info.csv: required file not found"),
        "{e}"
    );
}

#[test]
fn router_info_problems_rejected() {
    let d = folder(GOOD_ROWS);
    d.write(
        "router_info.csv",
        format!("{HEADER}4,5,48,58,-2.58,1.8\n4,x,1,1,0,0\n"),
    );
    let e = load_err(&d);
    assert!(
        e.to_string()
            .ends_with("router_info.csv:3: field `Row`: not a non-negative integer: \"x\""),
        "{e}"
    );

    d.write(
        "router_info.csv",
        format!("{HEADER}4,5,48,58,-2.58,1.8\n0,0,10,9,-4.5,4.2\n4,5,1,1,0,0\n"),
    );
    let e = load_err(&d);
    assert!(
        matches!(
            e,
            WorldError::DuplicateRow {
                line: 4,
                first_line: 2,
                col: 4,
                row: 5,
                ..
            }
        ),
        "{e}"
    );

    d.write("router_info.csv", format!("{HEADER}4,5,48,58,-2.58\n"));
    assert!(matches!(
        load_err(&d),
        WorldError::ColumnCount {
            line: 2,
            expected: 6,
            found: 5,
            ..
        }
    ));

    d.write("router_info.csv", "Col,Row,X,Y\n4,5,48,58,-2.58,1.8\n");
    assert!(matches!(load_err(&d), WorldError::Header { .. }));

    d.write(
        "router_info.csv",
        format!("{HEADER}4,5,48,58,-2.58,NaN\n0,0,10,9,-4.5,4.2\n"),
    );
    assert!(matches!(
        load_err(&d),
        WorldError::NonFinite {
            field: "Original_Y_Value",
            ..
        }
    ));

    d.write("router_info.csv", HEADER);
    assert!(matches!(load_err(&d), WorldError::EmptyDataset { .. }));
}

#[test]
fn file_names_disagreeing_with_router_info_rejected() {
    // A data file no grid point names.
    let d = folder(GOOD_ROWS);
    d.write("router_77.txt", GOOD_ROWS);
    let e = load_err(&d);
    assert!(matches!(e, WorldError::UnmatchedFile { .. }), "{e}");
    assert!(e.to_string().contains("router_77.txt"));
    // Two grid points sharing one file name.
    let d = TempDir::new("ambiguous");
    d.write(
        "router_info.csv",
        format!("{HEADER}1,10,0,0,0,0\n11,0,0,0,1,1\n"),
    );
    d.write("router_110.txt", GOOD_ROWS);
    let e = load_err(&d);
    assert!(
        matches!(
            e,
            WorldError::AmbiguousName {
                first: (1, 10),
                second: (11, 0),
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn gaps_and_empty_files_accepted_but_not_an_empty_dataset() {
    let d = folder("");
    std::fs::remove_file(d.path().join("router_00.txt")).unwrap();
    // (4,5) empty, (0,0) missing: nothing to use.
    assert!(matches!(load_err(&d), WorldError::EmptyDataset { .. }));
    d.write("router_00.txt", GOOD_ROWS);
    let ds = RssiDataset::load(d.path()).unwrap();
    assert_eq!(ds.transmitters.len(), 2);
    assert_eq!(ds.transmitter(4, 5).map(|t| t.samples.len()), Some(0));
    assert_eq!(ds.transmitters_with_samples().count(), 1);
    std::fs::remove_file(d.path().join("router_45.txt")).unwrap();
    let ds = RssiDataset::load(d.path()).unwrap();
    assert_eq!(ds.missing, vec![(4, 5)]);
    assert_eq!(ds.sample_count(), 2);
}
