//! Ground-truth fields: the paper's nearest projection, the smooth field and noisy readings.

mod common;

use std::path::PathBuf;

use common::{smooth, world};
use dcm_core::Vec2;
use dcm_world::{
    GridPoint, MapMeta, NearestTruth, OccupancyMap, Pgm, ReadingModel, RssiDataset, RssiField,
    RxSample, SmoothConfig, SmoothTruth, Transmitter, TruthKind, WorldError, build_truth,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_point(rng: &mut impl Rng) -> Vec2 {
    let b = world().map.bounds();
    Vec2::new(
        rng.random_range(b.min.x..b.max.x),
        rng.random_range(b.min.y..b.max.y),
    )
}

/// Largest change of `field` over 1 mm moves of either argument at many random points.
fn max_jump_1mm(field: &dyn RssiField) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for _ in 0..20_000 {
        let (tx, rx) = (random_point(&mut rng), random_point(&mut rng));
        let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let d = Vec2::new(angle.cos(), angle.sin()) * 1e-3;
        let r = field.rssi(tx, rx);
        worst = worst
            .max((field.rssi(tx + d, rx) - r).abs())
            .max((field.rssi(tx, rx + d) - r).abs());
    }
    worst
}

#[test]
fn smooth_truth_is_continuous() {
    let worst = max_jump_1mm(smooth());
    println!("smooth: largest change over 1 mm = {worst:.4} dB");
    assert!(worst < 0.5, "{worst}");
}

#[test]
fn nearest_truth_jumps_somewhere() {
    let nearest = NearestTruth::new(&world().dataset).unwrap();
    let worst = max_jump_1mm(&nearest);
    println!("nearest: largest change over 1 mm = {worst:.2} dB");
    assert!(worst > 3.0, "{worst}");
}

#[test]
fn nearest_truth_matches_brute_force() {
    let ds = &world().dataset;
    let nearest = NearestTruth::new(ds).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..500 {
        let (tx, rx) = (random_point(&mut rng), random_point(&mut rng));
        let t = ds
            .transmitters_with_samples()
            .min_by(|a, b| (a.pos - tx).norm().total_cmp(&(b.pos - tx).norm()))
            .unwrap();
        let s = t
            .samples
            .iter()
            .min_by(|a, b| (a.pos - rx).norm().total_cmp(&(b.pos - rx).norm()))
            .unwrap();
        assert_eq!(nearest.rssi(tx, rx), s.rssi);
    }
    // At a recorded pair the truth is the recorded value (unless a duplicate position).
    let t = &ds.transmitters[10];
    let s = t.samples[17];
    assert_eq!(nearest.rssi(t.pos, s.pos), s.rssi);
}

#[test]
fn smooth_truth_near_local_sample_mean_at_dense_points() {
    // At a transmitter grid point and a receiver position with many nearby samples in that
    // transmitter's file, the smooth value should lie within the local scatter of the data.
    let ds = &world().dataset;
    let field = smooth();
    let radius = 0.15;
    let (mut errors, mut spreads) = (Vec::new(), Vec::new());
    for t in ds.transmitters_with_samples() {
        for s in t.samples.iter().step_by(5) {
            let local: Vec<f64> = t
                .samples
                .iter()
                .filter(|o| (o.pos - s.pos).norm() <= radius)
                .map(|o| o.rssi)
                .collect();
            if local.len() < 6 {
                continue;
            }
            let mean = local.iter().sum::<f64>() / local.len() as f64;
            let var = local.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / local.len() as f64;
            errors.push((field.rssi(t.pos, s.pos) - mean).abs());
            spreads.push(var.sqrt());
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let n = errors.len();
    let (e, sd) = (median(&mut errors), median(&mut spreads));
    println!(
        "{n} dense points: median |smooth - local mean| = {e:.2} dB, median local sd = {sd:.2} dB"
    );
    assert!(n > 500);
    assert!(e < sd, "{e} vs {sd}");
    assert!(e < 2.5, "{e}");
}

#[test]
fn smooth_and_nearest_reject_non_finite_input_without_panic() {
    let nearest = NearestTruth::new(&world().dataset).unwrap();
    let nan = Vec2::new(f64::NAN, 0.0);
    let p = Vec2::new(-2.0, 2.0);
    for f in [smooth() as &dyn RssiField, &nearest] {
        assert!(f.rssi(nan, p).is_nan() && f.rssi(p, nan).is_nan());
        assert!(f.rssi(p, p).is_finite());
        // Far outside the arena the fields are still defined.
        assert!(
            f.rssi(Vec2::new(1e6, -1e6), Vec2::new(-1e5, 3.0))
                .is_finite()
        );
    }
}

// ----- synthetic datasets with analytic answers -----

/// A 3 x 3 transmitter grid (spacing 0.48 m from (0.52, 0.52)) over a 2 m x 2 m free map;
/// each transmitter has samples on the 0.05 m lattice with `rssi(tx index, rx)`.
fn synthetic(rssi: impl Fn(usize, Vec2) -> f64) -> (RssiDataset, OccupancyMap) {
    let mut transmitters = Vec::new();
    let mut grid = Vec::new();
    for col in 0..3u32 {
        for row in 0..3u32 {
            let pos = Vec2::new(0.52 + 0.48 * col as f64, 0.52 + 0.48 * row as f64);
            let i = transmitters.len();
            let samples = (0..=40)
                .flat_map(|a| (0..=40).map(move |b| Vec2::new(a as f64 * 0.05, b as f64 * 0.05)))
                .map(|p| RxSample {
                    pos: p,
                    rssi: rssi(i, p),
                })
                .collect();
            grid.push(GridPoint {
                col,
                row,
                pixel: Vec2::zeros(),
                pos,
            });
            transmitters.push(Transmitter {
                col,
                row,
                pos,
                samples,
            });
        }
    }
    let dataset = RssiDataset {
        dir: PathBuf::from("synthetic"),
        grid,
        transmitters,
        missing: vec![],
    };
    let meta = MapMeta {
        image: PathBuf::new(),
        resolution: 0.05,
        origin: Vec2::zeros(),
        negate: false,
        occupied_thresh: 0.65,
        free_thresh: 0.196,
    };
    let pgm = Pgm {
        width: 40,
        height: 40,
        maxval: 255,
        pixels: vec![254; 1600],
    };
    (dataset, OccupancyMap::from_pgm(meta, &pgm))
}

#[test]
fn smooth_reproduces_a_linear_field() {
    let linear = |p: Vec2| -40.0 + 5.0 * p.x - 3.0 * p.y;
    let (ds, map) = synthetic(|_, p| linear(p));
    let field = SmoothTruth::new(&ds, &map, SmoothConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..500 {
        let tx = Vec2::new(rng.random_range(-1.0..3.0), rng.random_range(-1.0..3.0));
        let rx = Vec2::new(rng.random_range(0.5..1.5), rng.random_range(0.5..1.5));
        // The raster stores f32: |value| ~ 40 dB rounds at ~4e-6 dB.
        assert!((field.rssi(tx, rx) - linear(rx)).abs() < 1e-4);
    }
}

#[test]
fn smooth_tx_kernel_weights_transmitters() {
    let level = |i: usize| -30.0 - 2.0 * i as f64;
    let (ds, map) = synthetic(|i, _| level(i));
    let narrow = SmoothConfig {
        bw_tx: 0.05,
        ..SmoothConfig::default()
    };
    let field = SmoothTruth::new(&ds, &map, narrow).unwrap();
    let rx = Vec2::new(1.0, 1.0);
    for (i, t) in ds.transmitters.iter().enumerate() {
        // Neighbours (0.48 m away) are beyond 3 bandwidths: only t itself counts.
        assert!((field.rssi(t.pos, rx) - level(i)).abs() < 1e-9);
    }
    // Halfway between transmitters 0 and 1 both weigh the same.
    let mid = (ds.transmitters[0].pos + ds.transmitters[1].pos) / 2.0;
    assert!((field.rssi(mid, rx) - (level(0) + level(1)) / 2.0).abs() < 1e-9);
    // Far away the nearest transmitter (index 8, the upper-right one) dominates.
    let wide = SmoothTruth::new(&ds, &map, SmoothConfig::default()).unwrap();
    assert!((wide.rssi(Vec2::new(40.0, 40.0), rx) - level(8)).abs() < 1e-9);
    // With a bandwidth of 0.3 m the corner grid point mixes in its (weaker) neighbours
    // 1, 3 and 4 (0.48 and 0.68 m away), with weight decreasing with distance.
    let mixing = SmoothTruth::new(
        &ds,
        &map,
        SmoothConfig {
            bw_tx: 0.3,
            ..SmoothConfig::default()
        },
    )
    .unwrap();
    let v = mixing.rssi(ds.transmitters[0].pos, rx);
    assert!(v < level(0) - 0.5 && v > (level(1) + level(3)) / 2.0, "{v}");
}

#[test]
fn invalid_smooth_config_rejected() {
    let w = world();
    for cfg in [
        SmoothConfig {
            bw_tx: 0.0,
            ..SmoothConfig::default()
        },
        SmoothConfig {
            bw_rx: f64::NAN,
            ..SmoothConfig::default()
        },
        SmoothConfig {
            raster_step: -1.0,
            ..SmoothConfig::default()
        },
    ] {
        let e = SmoothTruth::new(&w.dataset, &w.map, cfg)
            .map(|_| ())
            .unwrap_err();
        assert!(matches!(e, WorldError::InvalidConfig { .. }), "{e}");
    }
    let e = ReadingModel::new(&w.dataset, smooth().clone(), 0)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(e, WorldError::InvalidConfig { field: "k", .. }));
}

#[test]
fn truth_kind_and_config_deserialize() {
    #[derive(serde::Deserialize)]
    struct Cfg {
        truth: TruthKind,
        smooth: SmoothConfig,
    }
    let cfg: Cfg = toml::from_str("truth = \"nearest\"\n[smooth]\nbw_tx = 0.5\n").unwrap();
    assert_eq!(cfg.truth, TruthKind::Nearest);
    assert_eq!(
        cfg.smooth,
        SmoothConfig {
            bw_tx: 0.5,
            ..SmoothConfig::default()
        }
    );
    assert!(toml::from_str::<Cfg>("truth = \"Smooth\"\n[smooth]\n").is_err());
    assert!(toml::from_str::<Cfg>("truth = \"smooth\"\n[smooth]\nbw = 1\n").is_err());
}

#[test]
fn build_truth_gives_the_chosen_field() {
    let w = world();
    let nearest = build_truth(TruthKind::Nearest, &w.dataset, &w.map).unwrap();
    let t = &w.dataset.transmitters[3];
    assert_eq!(nearest.rssi(t.pos, t.samples[0].pos), t.samples[0].rssi);
    let smooth_box = w.truth(TruthKind::Smooth).unwrap();
    let (p, q) = (Vec2::new(-3.0, 1.0), Vec2::new(-1.5, 3.0));
    assert!((smooth_box.rssi(p, q) - smooth().rssi(p, q)).abs() < 1e-12);
}

// ----- readings -----

#[test]
fn readings_carry_the_local_residuals() {
    let ds = &world().dataset;
    let field = smooth();
    let model = ReadingModel::new(ds, field.clone(), 8).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 4000;
    for _ in 0..20 {
        let (tx, rx) = (random_point(&mut rng), random_point(&mut rng));
        // Oracle: brute-force nearest transmitter and its 8 nearest samples.
        let t = ds
            .transmitters_with_samples()
            .min_by(|a, b| (a.pos - tx).norm().total_cmp(&(b.pos - tx).norm()))
            .unwrap();
        let mut near: Vec<&RxSample> = t.samples.iter().collect();
        near.sort_by(|a, b| (a.pos - rx).norm().total_cmp(&(b.pos - rx).norm()));
        let residuals: Vec<f64> = near[..8]
            .iter()
            .map(|s| s.rssi - field.rssi(t.pos, s.pos))
            .collect();
        let res_mean = residuals.iter().sum::<f64>() / 8.0;
        let res_sd = (residuals
            .iter()
            .map(|r| (r - res_mean).powi(2))
            .sum::<f64>()
            / 8.0)
            .sqrt();
        let base = field.rssi(tx, rx);
        let pool = model.residual_pool(tx, rx);
        assert_eq!(pool.len(), 8);
        for (a, b) in pool.iter().zip(&residuals) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }

        let readings: Vec<f64> = (0..n).map(|_| model.reading(tx, rx, &mut rng)).collect();
        // Every reading is the smooth value plus one centred residual of the pool.
        for r in &readings {
            assert!(
                residuals
                    .iter()
                    .any(|e| (base + e - res_mean - r).abs() < 1e-9),
                "{r}"
            );
        }
        // Their mean is the smooth truth; their spread is the pool's.
        let mean = readings.iter().sum::<f64>() / n as f64;
        let sd = (readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(
            (mean - base).abs() < 4.0 * res_sd / (n as f64).sqrt() + 1e-9,
            "{mean} vs {base}"
        );
        assert!(res_sd > 0.1, "{res_sd}");
        assert!((sd - res_sd).abs() < 0.1 * res_sd, "{sd} vs {res_sd}");
    }
    let nan = Vec2::new(f64::NAN, 1.0);
    assert!(model.reading(nan, nan, &mut rng).is_nan());
}

#[test]
fn residuals_over_the_dataset_are_centred() {
    // The smooth field is a local average of the data, so its residuals average near zero
    // (an independent check that it tracks the data rather than some offset).
    let ds = &world().dataset;
    let field = smooth();
    let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
    for (tx, rx, r) in ds.pairs() {
        let e = r - field.rssi(tx, rx);
        sum += e;
        sq += e * e;
        n += 1.0;
    }
    let (mean, rms) = (sum / n, (sq / n).sqrt());
    println!("residuals: mean {mean:.3} dB, rms {rms:.3} dB");
    assert!(mean.abs() < 0.5 && rms < 6.0 && rms > 0.5);
}
