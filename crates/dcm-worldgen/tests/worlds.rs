//! The generator against the shipped data: determinism, the folders in `data/gen-*`, and the
//! calibration tolerances stated in `docs/WORLDS.md`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use dcm_world::RssiDataset;
use dcm_worldgen::calibrate::{WallFit, wall_fit};
use dcm_worldgen::generate::{LAYOUT_FILE, diff, write};
use dcm_worldgen::{Generated, LayoutFile, Provenance, Stats, check_world, generate, stats};

/// The shipped generated worlds.
const WORLDS: [&str; 3] = ["gen-corridor", "gen-warehouse", "gen-office"];

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn replica() -> LayoutFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("layouts/dcm-rssi-replica.toml");
    LayoutFile::load(&path).unwrap()
}

/// The shipped survey, its statistics and its multi-wall fit with the replica's obstacles.
fn shipped() -> &'static (RssiDataset, Stats, WallFit) {
    static SHIPPED: OnceLock<(RssiDataset, Stats, WallFit)> = OnceLock::new();
    SHIPPED.get_or_init(|| {
        let ds = RssiDataset::load(&data_dir().join("dcm-rssi")).unwrap();
        let s = stats(&ds).unwrap();
        let w = wall_fit(&replica(), &ds).unwrap();
        (ds, s, w)
    })
}

/// A small site: a 4 m x 3 m room with one wall and one box.
const SMALL: &str = r#"
name = "small"
[map]
size = [4.0, 3.0]
border = 0.1
[[wall]]
points = [[2.0, 0.1], [2.0, 1.8]]
attenuation_db = 4.0
[[box]]
min = [0.5, 2.2]
max = [1.2, 2.6]
attenuation_db = 6.0
[transmitters]
grid = { min = [0.5, 0.5], max = [3.5, 2.5], spacing = 0.5 }
missing = [[0, 0]]
[survey]
[[survey.lawnmower]]
min = [0.2, 0.25]
max = [3.8, 2.75]
spacing = 0.25
"#;

fn small() -> LayoutFile {
    LayoutFile::parse(SMALL, Path::new(".")).unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dcm-worldgen-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn router_files(g: &Generated) -> Vec<(&String, &Vec<u8>)> {
    g.files
        .iter()
        .filter(|(n, _)| n.starts_with("router_"))
        .collect()
}

#[test]
fn generation_is_deterministic_and_depends_on_the_seed() {
    let lf = small();
    let a = generate(&lf, 5).unwrap();
    let b = generate(&lf, 5).unwrap();
    assert_eq!(a.files, b.files, "same seed, different bytes");
    let c = generate(&lf, 6).unwrap();
    assert_eq!(
        a.files.keys().collect::<Vec<_>>(),
        c.files.keys().collect::<Vec<_>>()
    );
    let differing = router_files(&a)
        .iter()
        .zip(router_files(&c))
        .filter(|((_, x), (_, y))| x != y)
        .count();
    // Every data file changes with the seed (router_info.csv may not: the grid is fixed).
    assert_eq!(differing, router_files(&a).len() - 1, "{differing}");
    // The map does not depend on the seed.
    assert_eq!(a.files["Vis_map.pgm"], c.files["Vis_map.pgm"]);
}

#[test]
fn written_folder_loads_back_as_generated() {
    let lf = small();
    let g = generate(&lf, 9).unwrap();
    let dir = temp_dir("roundtrip");
    write(&g, &dir, false).unwrap();
    let loaded = RssiDataset::load(&dir).unwrap();
    assert_eq!(loaded.grid, g.dataset.grid);
    assert_eq!(loaded.transmitters, g.dataset.transmitters);
    assert_eq!(loaded.missing, g.dataset.missing);
    assert!(loaded.missing.contains(&(0, 0)));
    assert!(check_world(&dir).is_ok());
    // Rewriting with fewer files removes the stale ones (a rewrite is allowed: worldgen.toml).
    let mut fewer = g.clone();
    let dropped = router_files(&g)[0].0.clone();
    fewer.files.remove(&dropped);
    write(&fewer, &dir, false).unwrap();
    assert!(!dir.join(&dropped).exists());
    assert!(diff(&fewer, &dir).unwrap().is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn refuses_to_write_into_a_folder_it_did_not_write() {
    let g = generate(&small(), 1).unwrap();
    let dir = temp_dir("foreign");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("notes.txt"), "a real survey").unwrap();
    let e = write(&g, &dir, false).unwrap_err().to_string();
    assert!(e.contains("--force"), "{e}");
    write(&g, &dir, true).unwrap();
    assert!(dir.join("notes.txt").exists() && dir.join("router_info.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn links_are_asymmetric_only_through_the_directional_terms() {
    // With offsets, patterns and multipath off, R(a->b) and R(b->a) differ by noise only.
    let mut lf = small();
    let r = &mut lf.layout.radio;
    r.tx_offset_sigma = 0.0;
    r.pattern_sigma = 0.0;
    r.multipath_sigma = 0.0;
    let symmetric = stats(&generate(&lf, 3).unwrap().dataset).unwrap();
    let asymmetric = stats(&generate(&small(), 3).unwrap().dataset).unwrap();
    assert!(symmetric.asym_pairs > 50 && asymmetric.asym_pairs > 50);
    assert!(symmetric.asym_std < 2.0, "{symmetric:?}");
    assert!(
        asymmetric.asym_std > symmetric.asym_std + 2.0,
        "{} vs {}",
        asymmetric.asym_std,
        symmetric.asym_std
    );
}

#[test]
fn occupied_cells_attenuate_when_asked() {
    // The same room with the map's occupied cells costing 5 dB per run crossed: the fitted
    // losses of the (drawn) wall and box grow by about 5 dB.
    let text = SMALL.replace(
        "border = 0.1",
        "border = 0.1\noccupied_attenuation_db = 5.0",
    );
    let with = LayoutFile::parse(&text, Path::new(".")).unwrap();
    let fit = |lf: &LayoutFile| wall_fit(&small(), &generate(lf, 4).unwrap().dataset).unwrap();
    let (plain, occupied) = (fit(&small()), fit(&with));
    for (a, b) in plain.obstacles.iter().zip(&occupied.obstacles) {
        let gain = b.fitted - a.fitted;
        assert!((gain - 5.0).abs() < 1.5, "{}: {a:?} -> {b:?}", a.name);
    }
}

/// The replica of the shipped arena generated with the default parameters and seed 1.
fn replica_seed1() -> &'static Generated {
    static REPLICA: OnceLock<Generated> = OnceLock::new();
    REPLICA.get_or_init(|| generate(&replica(), 1).unwrap())
}

#[test]
fn replica_grid_file_matches_the_shipped_one() {
    // Same grid, same map: every row the replica lists is the shipped row, byte for byte and
    // in the same order (the replica leaves out the 5 points inside the obstacles, whose
    // cells are unknown in the shipped map).
    let shipped = std::fs::read_to_string(data_dir().join("dcm-rssi/router_info.csv")).unwrap();
    let generated = String::from_utf8(replica_seed1().files["router_info.csv"].clone()).unwrap();
    let mut rows = shipped.lines();
    let mut matched = 0;
    for line in generated.lines() {
        assert!(
            rows.any(|r| r == line),
            "not in the shipped file, in order: {line}"
        );
        matched += 1;
    }
    assert_eq!(matched, 1 + 94);
}

/// Tolerances of the calibration on the replica of the shipped arena (defaults, seed 1).
#[test]
fn default_parameters_reproduce_the_shipped_statistics() {
    let (_, real, real_walls) = shipped();
    let lf = replica();
    let g = replica_seed1();
    let s = stats(&g.dataset).unwrap();
    let w = wall_fit(&lf, &g.dataset).unwrap();
    let close = |what: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol,
            "{what}: generated {got:.3}, shipped {want:.3}, tolerance {tol}"
        );
    };
    close("A", s.a_db, real.a_db, 0.8);
    close("n", s.n, real.n, 0.1);
    close("residual std", s.resid_std, real.resid_std, 0.4);
    close("asymmetry std", s.asym_std, real.asym_std, 0.5);
    close(
        "transmitter offset std",
        s.tx_offset_std,
        real.tx_offset_std,
        0.4,
    );
    close("local noise", s.local_noise, real.local_noise, 0.2);
    close("corr 0.2 m", s.corr_02, real.corr_02, 0.08);
    close("corr 0.5 m", s.corr_05, real.corr_05, 0.08);
    for k in 0..s.p_strong.len() {
        close(
            &format!("P(R >= -25) band {k}"),
            s.p_strong[k],
            real.p_strong[k],
            0.06,
        );
    }
    close("multi-wall n", w.n, real_walls.n, 0.15);
    close(
        "multi-wall residual",
        w.resid_std,
        real_walls.resid_std,
        0.4,
    );
    close(
        "transmitters",
        s.transmitters as f64,
        real.transmitters as f64,
        3.0,
    );
    close(
        "samples",
        s.samples as f64,
        real.samples as f64,
        0.1 * real.samples as f64,
    );
}

/// The shipped generated worlds, regenerated once from their own layout and seed.
fn regenerated() -> &'static Vec<(String, Generated)> {
    static REGEN: OnceLock<Vec<(String, Generated)>> = OnceLock::new();
    REGEN.get_or_init(|| {
        WORLDS
            .iter()
            .map(|w| {
                let dir = data_dir().join(w);
                let seed = Provenance::load(&dir).unwrap().seed;
                let lf = LayoutFile::load(&dir.join(LAYOUT_FILE)).unwrap();
                (w.to_string(), generate(&lf, seed).unwrap())
            })
            .collect()
    })
}

#[test]
fn shipped_worlds_regenerate_byte_for_byte() {
    for (name, g) in regenerated() {
        let d = diff(g, &data_dir().join(name)).unwrap();
        assert!(d.is_empty(), "{name}: {d:?}");
        // Small enough to ship (the real survey is 1.4 MB).
        let bytes: usize = g.files.values().map(Vec::len).sum();
        assert!(bytes < 3_000_000, "{name}: {bytes} bytes");
        let readme = String::from_utf8_lossy(&g.files["README.md"]).to_string();
        assert!(readme.contains("**Synthetic.**") && readme.contains("--seed"));
        assert!(g.files.contains_key("LICENSE"));
    }
}

#[test]
fn shipped_worlds_load_and_their_truths_build() {
    for name in WORLDS {
        let check = check_world(&data_dir().join(name)).unwrap();
        assert!(check.transmitters >= 40, "{name}: {check:?}");
        assert!(check.samples >= 30_000, "{name}: {check:?}");
        // Room for a team: the scenarios keep robots 0.28 m from obstacles.
        assert!(check.navigable_area >= 15.0, "{name}: {check:?}");
    }
}

/// Tolerances of the shipped generated worlds against the shipped survey. Their walls make
/// the plain log-distance fit steeper (that is geometry, not the radio model), so n and the
/// residual spread are compared on the multi-wall fit, which knows each world's walls.
#[test]
fn shipped_worlds_statistics_are_within_tolerance_of_the_survey() {
    let (_, real, real_walls) = shipped();
    for name in WORLDS {
        let dir = data_dir().join(name);
        let ds = RssiDataset::load(&dir).unwrap();
        let lf = LayoutFile::load(&dir.join(LAYOUT_FILE)).unwrap();
        let s = stats(&ds).unwrap();
        let w = wall_fit(&lf, &ds).unwrap();
        let close = |what: &str, got: f64, want: f64, tol: f64| {
            assert!(
                (got - want).abs() <= tol,
                "{name}: {what}: generated {got:.3}, shipped {want:.3}, tolerance {tol}"
            );
        };
        close("multi-wall n", w.n, real_walls.n, 0.3);
        close(
            "multi-wall residual std",
            w.resid_std,
            real_walls.resid_std,
            1.0,
        );
        close("asymmetry std", s.asym_std, real.asym_std, 1.5);
        assert!(s.asym_std > 3.0 && s.asym_pairs > 500, "{name}: {s:?}");
        close(
            "P(R >= -25) at 0-0.5 m",
            s.p_strong[0],
            real.p_strong[0],
            0.1,
        );
        close(
            "P(R >= -25) at 0.5-1 m",
            s.p_strong[1],
            real.p_strong[1],
            0.1,
        );
        close(
            "P(R >= -25) at 1-1.5 m",
            s.p_strong[2],
            real.p_strong[2],
            0.1,
        );
        // The fit recovers every well-sampled obstacle's configured loss.
        let err = w.max_loss_error(1000);
        assert!(err <= 2.0, "{name}: obstacle loss error {err:.2} dB: {w:?}");
        assert!(s.rssi_range.0 <= -10.0 && s.rssi_range.1 >= -90.0);
    }
}
