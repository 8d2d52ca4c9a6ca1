//! The shipped occupancy map, its frame, obstacle thinning, clearance and malformed files.

mod common;

use common::{TempDir, world};
use dcm_core::Vec2;
use dcm_world::{Cell, CellState, OccupancyMap, WorldError, default_world_dir};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The raw pixel bytes of the shipped PGM (its last width * height bytes).
fn raw_pixels() -> Vec<u8> {
    let bytes = std::fs::read(default_world_dir().join("Vis_map.pgm")).unwrap();
    bytes[bytes.len() - 94 * 118..].to_vec()
}

#[test]
fn shipped_map_matches_readme_and_raw_bytes() {
    let m = &world().map;
    assert_eq!((m.width(), m.height()), (94, 118));
    assert_eq!(m.resolution(), 0.05);
    let b = m.bounds();
    assert!((b.min - Vec2::new(-5.0, -1.25)).norm() < 1e-12);
    assert!((b.max - Vec2::new(-5.0 + 4.7, -1.25 + 5.9)).norm() < 1e-9);
    // p = (255 - v) / 255 > 0.65 <=> v < 89.25; p < 0.196 <=> v > 205.02.
    let raw = raw_pixels();
    let occupied = raw.iter().filter(|&&v| v < 90).count();
    let free = raw.iter().filter(|&&v| v > 205).count();
    assert_eq!(m.occupied_centers().len(), occupied);
    let mut free_cells = 0;
    for row in 0..m.height() {
        for col in 0..m.width() {
            let c = Cell { col, row };
            let state = m.cell_state(c).unwrap();
            assert_eq!(state == CellState::Occupied, raw[row * 94 + col] < 90);
            free_cells += usize::from(state == CellState::Free);
            // The centre of a cell maps back to that cell.
            assert_eq!(m.world_to_cell(m.cell_center(c)), Some(c));
        }
    }
    assert_eq!(free_cells, free);
    assert!(m.cell_state(Cell { col: 94, row: 0 }).is_none());
}

#[test]
fn world_to_pixel_matches_router_info_within_one_pixel() {
    let w = world();
    assert_eq!(w.dataset.grid.len(), 99);
    for gp in &w.dataset.grid {
        let c = w.map.world_to_cell(gp.pos).unwrap();
        let (dc, dr) = (c.col as f64 - gp.pixel.x, c.row as f64 - gp.pixel.y);
        assert!(dc.abs() <= 1.0 && dr.abs() <= 1.0, "{gp:?} -> {c:?}");
    }
}

#[test]
fn receiver_positions_mostly_fall_in_free_cells() {
    // The map_server convention puts fewer recorded robot positions inside walls than the
    // dataset's own pixel columns (one row lower): evidence the frame is right.
    let w = world();
    let (mut ours, mut shifted, mut n) = (0usize, 0usize, 0usize);
    for (_, rx, _) in w.dataset.pairs() {
        n += 1;
        ours += usize::from(w.map.is_occupied(rx));
        if let Some(c) = w.map.world_to_cell(rx) {
            let lower = Cell {
                col: c.col,
                row: c.row + 1,
            };
            shifted += usize::from(w.map.cell_state(lower) == Some(CellState::Occupied));
        }
    }
    assert!((ours as f64) < 0.01 * n as f64, "{ours} of {n}");
    assert!(ours < shifted, "{ours} vs {shifted}");
}

#[test]
fn obstacle_spheres_cover_and_are_spread() {
    let m = &world().map;
    let all = m.occupied_centers();
    assert_eq!(m.obstacle_spheres(0.0).len(), all.len());
    let mut last = all.len();
    for spacing in [0.05, 0.1, 0.17, 0.3, 0.6] {
        let kept = m.obstacle_spheres(spacing);
        assert!(kept.len() <= last && !kept.is_empty());
        last = kept.len();
        for (i, a) in kept.iter().enumerate() {
            assert!(all.contains(a));
            for b in &kept[i + 1..] {
                assert!((a - b).norm() >= spacing, "{spacing}: {a} {b}");
            }
        }
        for p in all {
            assert!(
                kept.iter().any(|k| (k - p).norm() < spacing || k == p),
                "{spacing}: {p}"
            );
        }
    }
    assert!(m.obstacle_spheres(0.3).len() < all.len() / 10);
}

#[test]
fn clearance_matches_brute_force() {
    let m = &world().map;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..2000 {
        let p = Vec2::new(rng.random_range(-6.0..1.0), rng.random_range(-2.0..5.5));
        let brute = m
            .occupied_centers()
            .iter()
            .map(|c| (c - p).norm())
            .fold(f64::INFINITY, f64::min);
        assert!((m.clearance(p) - brute).abs() < 1e-12);
    }
    assert_eq!(m.clearance(Vec2::new(f64::NAN, 0.0)), f64::INFINITY);
}

/// A folder with the shipped YAML and the given image bytes as `Vis_map.pgm`.
fn map_folder(pgm: &[u8], yaml: Option<&str>) -> TempDir {
    let d = TempDir::new("map");
    let shipped = std::fs::read_to_string(default_world_dir().join("Vis_map.yaml")).unwrap();
    d.write("Vis_map.yaml", yaml.unwrap_or(&shipped));
    d.write("Vis_map.pgm", pgm);
    d
}

fn load_err(d: &TempDir) -> WorldError {
    match OccupancyMap::load_dir(d.path()) {
        Ok(_) => panic!("loaded a malformed map"),
        Err(e) => e,
    }
}

#[test]
fn copy_of_shipped_map_loads_from_folder() {
    let pgm = std::fs::read(default_world_dir().join("Vis_map.pgm")).unwrap();
    let d = map_folder(&pgm, None);
    let m = OccupancyMap::load_dir(d.path()).unwrap();
    assert_eq!(m.occupied_centers(), world().map.occupied_centers());
}

#[test]
fn bad_pgm_magic_rejected() {
    let d = map_folder(b"P6\n94 118\n255\n", None);
    let e = load_err(&d);
    assert!(matches!(e, WorldError::PgmHeader { .. }), "{e}");
    assert!(
        e.to_string().contains("Vis_map.pgm: PGM header: bad magic"),
        "{e}"
    );
}

#[test]
fn truncated_pgm_rejected() {
    let mut pgm = b"P5\n# comment\n94 118\n255\n".to_vec();
    pgm.extend(std::iter::repeat_n(254u8, 94 * 118 - 10));
    let d = map_folder(&pgm, None);
    let e = load_err(&d);
    assert!(
        e.to_string()
            .ends_with("Vis_map.pgm: PGM data truncated: expected 11092 pixel bytes, found 11082"),
        "{e}"
    );
}

#[test]
fn yaml_without_resolution_rejected() {
    let yaml = "image: Vis_map.pgm\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\norigin: [-5.0, -1.25, 0.0]\n";
    let d = map_folder(b"P5 1 1 255\n\xfe", Some(yaml));
    let e = load_err(&d);
    assert!(
        matches!(
            e,
            WorldError::YamlMissingKey {
                key: "resolution",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .ends_with("Vis_map.yaml: missing key `resolution`"),
        "{e}"
    );
}

#[test]
fn map_folder_problems_rejected() {
    let d = map_folder(b"P5 1 1 255\n\xfe", None);
    d.write("other.yaml", "image: x.pgm\n");
    assert!(matches!(
        load_err(&d),
        WorldError::MapFileCount { found: 2, .. }
    ));
    let empty = TempDir::new("nomap");
    assert!(matches!(
        load_err(&empty),
        WorldError::MapFileCount { found: 0, .. }
    ));
    let d = map_folder(b"", None);
    std::fs::remove_file(d.path().join("Vis_map.pgm")).unwrap();
    let e = load_err(&d);
    assert!(matches!(e, WorldError::Missing { .. }), "{e}");
}
