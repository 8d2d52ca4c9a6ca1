//! Calibration of the radio model on a real survey.
//!
//! Two steps, both on a layout that replicates the surveyed site (for the shipped data:
//! `layouts/dcm-rssi-replica.toml`, the shipped map, grid and lanes):
//!
//! 1. [`wall_fit`]: the multi-wall law `R = A - 10 n log10(d) - sum_k L_k c_k` fitted by least
//!    squares on the real samples, `c_k` = 1 if the link crosses the layout's wall or box k.
//!    It measures what each obstacle of the real site costs.
//! 2. [`calibrate`]: moment matching. The world is generated with the current parameters for
//!    a few seeds, its [`Stats`] are compared with the real data's, and each parameter is
//!    moved by the gap of the statistic it drives (A and n by the fitted A and n; the noise by
//!    the local noise; the transmitter offsets by the offset spread; the directional terms
//!    (offsets, patterns, multipath) by the asymmetry, whose variance is twice theirs; the
//!    shadowing by what is left of the residual variance; the near-field distance `d0` by the
//!    mean reading closer than 0.5 m; the correlation lengths by the
//!    lag-0.5 m correlation). A fixed number of damped steps; the result is deterministic.

use dcm_world::RssiDataset;
use nalgebra::{DMatrix, DVector};

use crate::error::GenError;
use crate::generate::generate;
use crate::geometry::{segment_hits_box, segments_cross};
use crate::layout::{LayoutFile, v2};
use crate::radio::RadioParams;
use crate::stats::{Stats, log_distance, stats};

/// The fitted loss of one obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleFit {
    /// `wall[i]` or `box[i]` (layout order).
    pub name: String,
    /// The layout's attenuation (dB per crossing).
    pub configured: f64,
    /// The fitted loss (dB per crossing; 0 if no sample crosses it).
    pub fitted: f64,
    /// Samples whose link crosses it.
    pub samples: usize,
}

/// The multi-wall fit of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct WallFit {
    /// RSSI at 1 m (dB).
    pub a_db: f64,
    /// Path-loss exponent.
    pub n: f64,
    /// Every layout wall (polyline), then every box.
    pub obstacles: Vec<ObstacleFit>,
    /// Residual standard deviation (dB).
    pub resid_std: f64,
}

impl WallFit {
    /// Largest |fitted - configured| over obstacles crossed by at least `min_samples`
    /// samples (0 if there is none).
    pub fn max_loss_error(&self, min_samples: usize) -> f64 {
        self.obstacles
            .iter()
            .filter(|o| o.samples >= min_samples)
            .map(|o| (o.fitted - o.configured).abs())
            .fold(0.0, f64::max)
    }
}

/// Fits `R = A - 10 n log10(d) - sum_k L_k c_k` on `dataset` with the walls and boxes of
/// `layout` (obstacles no link crosses are left out of the fit, with loss 0).
pub fn wall_fit(layout: &LayoutFile, dataset: &RssiDataset) -> Result<WallFit, GenError> {
    let l = &layout.layout;
    let mut names: Vec<(String, f64)> = l
        .walls
        .iter()
        .enumerate()
        .map(|(i, w)| (format!("wall[{i}]"), w.attenuation_db))
        .collect();
    names.extend(
        l.boxes
            .iter()
            .enumerate()
            .map(|(i, b)| (format!("box[{i}]"), b.attenuation_db)),
    );
    // Crossing counts of every sample, flat: row i is crossings[i * k..(i + 1) * k].
    let k = names.len();
    let mut crossings = Vec::with_capacity(dataset.sample_count() * k);
    let mut ys = Vec::with_capacity(dataset.sample_count());
    let mut logd = Vec::with_capacity(dataset.sample_count());
    for (t, r, v) in dataset.pairs() {
        for w in &l.walls {
            let c = w
                .points
                .windows(2)
                .filter(|s| segments_cross(t, r, v2(s[0]), v2(s[1])))
                .count();
            crossings.push(c as f64);
        }
        for b in &l.boxes {
            crossings.push(f64::from(u8::from(segment_hits_box(
                t,
                r,
                v2(b.min),
                v2(b.max),
            ))));
        }
        ys.push(v);
        logd.push(log_distance((r - t).norm()));
    }
    let row = |i: usize| &crossings[i * k..(i + 1) * k];
    let mut counts = vec![0usize; k];
    for i in 0..ys.len() {
        for (n, x) in counts.iter_mut().zip(row(i)) {
            *n += usize::from(*x > 0.0);
        }
    }
    let used: Vec<usize> = (0..k).filter(|&i| counts[i] > 0).collect();
    let dim = 2 + used.len();
    // Normal equations in plain arrays (nalgebra only for the small solve).
    let mut xtx = vec![0.0; dim * dim];
    let mut xty = vec![0.0; dim];
    let mut x = vec![0.0; dim];
    for (i, &y) in ys.iter().enumerate() {
        x[0] = 1.0;
        x[1] = logd[i];
        let c = row(i);
        for (slot, &j) in x[2..].iter_mut().zip(&used) {
            *slot = c[j];
        }
        for a in 0..dim {
            xty[a] += x[a] * y;
            let xa = x[a];
            for (cell, xb) in xtx[a * dim..(a + 1) * dim].iter_mut().zip(&x) {
                *cell += xa * xb;
            }
        }
    }
    let beta = DMatrix::from_row_slice(dim, dim, &xtx)
        .lu()
        .solve(&DVector::from_vec(xty))
        .ok_or_else(|| GenError::Stats {
            dir: dataset.dir.clone(),
            reason: "multi-wall fit is singular".into(),
        })?;
    let mut ss = 0.0;
    for (i, &y) in ys.iter().enumerate() {
        let c = row(i);
        let mut pred = beta[0] + beta[1] * logd[i];
        for (j, &u) in used.iter().enumerate() {
            pred += beta[2 + j] * c[u];
        }
        ss += (y - pred).powi(2);
    }
    let mut obstacles: Vec<ObstacleFit> = names
        .into_iter()
        .zip(&counts)
        .map(|((name, configured), &samples)| ObstacleFit {
            name,
            configured,
            fitted: 0.0,
            samples,
        })
        .collect();
    for (j, &i) in used.iter().enumerate() {
        obstacles[i].fitted = -beta[2 + j];
    }
    Ok(WallFit {
        a_db: beta[0],
        n: -beta[1] / 10.0,
        obstacles,
        resid_std: (ss / (ys.len() as f64 - dim as f64).max(1.0)).sqrt(),
    })
}

/// One step of the moment matching.
#[derive(Debug, Clone)]
pub struct Step {
    /// The parameters generated with.
    pub params: RadioParams,
    /// The statistics of the generated worlds, averaged over the seeds.
    pub stats: Stats,
}

/// The moment-matching result.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// The final parameters.
    pub params: RadioParams,
    /// Every step (the last one generated with the final parameters' predecessor).
    pub steps: Vec<Step>,
}

/// Averages the statistics over seeds (counts from the first seed).
fn mean_stats(all: &[Stats]) -> Option<Stats> {
    let first = all.first()?.clone();
    let n = all.len() as f64;
    let avg = |f: &dyn Fn(&Stats) -> f64| all.iter().map(f).sum::<f64>() / n;
    let mut band_mean = first.band_mean;
    let mut p_strong = first.p_strong;
    for k in 0..band_mean.len() {
        band_mean[k] = avg(&|s| s.band_mean[k]);
        p_strong[k] = avg(&|s| s.p_strong[k]);
    }
    Some(Stats {
        band_mean,
        p_strong,
        a_db: avg(&|s| s.a_db),
        n: avg(&|s| s.n),
        resid_std: avg(&|s| s.resid_std),
        asym_std: avg(&|s| s.asym_std),
        tx_offset_std: avg(&|s| s.tx_offset_std),
        local_noise: avg(&|s| s.local_noise),
        corr_02: avg(&|s| s.corr_02),
        corr_05: avg(&|s| s.corr_05),
        ..first
    })
}

/// Statistics of `layout` generated with `params` for each seed, averaged.
pub fn generated_stats(
    layout: &LayoutFile,
    params: RadioParams,
    seeds: &[u64],
) -> Result<Stats, GenError> {
    let mut lf = layout.clone();
    lf.layout.radio = params;
    let mut all = Vec::with_capacity(seeds.len());
    for &seed in seeds {
        all.push(stats(&generate(&lf, seed)?.dataset)?);
    }
    mean_stats(&all).ok_or_else(|| GenError::Empty("no seed to calibrate with".into()))
}

/// Damping of every step.
const DAMPING: f64 = 0.6;

/// Moves `params` towards the statistics `target` on `layout` in `iterations` steps.
pub fn calibrate(
    layout: &LayoutFile,
    target: &Stats,
    seeds: &[u64],
    iterations: usize,
    start: RadioParams,
) -> Result<Calibration, GenError> {
    let mut p = start;
    let mut steps = Vec::new();
    let sq = |v: f64| v * v;
    for _ in 0..iterations {
        let g = generated_stats(layout, p, seeds)?;
        let mut q = p;
        q.a_db += DAMPING * (target.a_db - g.a_db);
        q.n += DAMPING * (target.n - g.n);
        let noise2 =
            (sq(p.noise_sigma) + DAMPING * (sq(target.local_noise) - sq(g.local_noise))).max(0.01);
        let off2 = (sq(p.tx_offset_sigma)
            + DAMPING * (sq(target.tx_offset_std) - sq(g.tx_offset_std)))
        .max(0.0);
        // Directional variance: offsets + patterns + multipath.
        let dir_old = sq(p.tx_offset_sigma) + sq(p.pattern_sigma) + sq(p.multipath_sigma);
        let dir_new = (dir_old + DAMPING * 0.5 * (sq(target.asym_std) - sq(g.asym_std))).max(off2);
        let rest_old = sq(p.pattern_sigma) + sq(p.multipath_sigma);
        let scale = if rest_old > 0.0 {
            ((dir_new - off2) / rest_old).max(0.0).sqrt()
        } else {
            0.0
        };
        q.pattern_sigma = p.pattern_sigma * scale;
        q.multipath_sigma = p.multipath_sigma * scale;
        q.tx_offset_sigma = off2.sqrt();
        q.noise_sigma = noise2.sqrt();
        // Shadowing: the residual variance not explained by the other terms' changes.
        let others = (dir_new - dir_old) + (noise2 - sq(p.noise_sigma));
        let sh2 = (sq(p.shadow_sigma) + DAMPING * (sq(target.resid_std) - sq(g.resid_std))
            - others)
            .max(0.0);
        q.shadow_sigma = sh2.sqrt();
        // Correlation lengths: the short lag drives the multipath's, the long lag the
        // shadowing's.
        let factor = |t: f64, g: f64| {
            if t > 0.01 && g > 0.01 {
                (t / g).powf(DAMPING).clamp(0.5, 2.0)
            } else {
                1.0
            }
        };
        q.multipath_corr = (p.multipath_corr * factor(target.corr_02, g.corr_02)).clamp(0.05, 3.0);
        q.shadow_corr = (p.shadow_corr * factor(target.corr_05, g.corr_05)).clamp(0.1, 5.0);
        // Near field: the mean reading closer than 0.5 m.
        let near_gap = g.band_mean[0] - target.band_mean[0];
        if near_gap.is_finite() && p.n > 0.0 {
            let f = 10f64.powf(DAMPING * near_gap / (10.0 * p.n));
            q.d0 = (p.d0 * f).clamp(0.05, 0.6);
        }
        steps.push(Step {
            params: p,
            stats: g,
        });
        p = round_params(q);
    }
    Ok(Calibration { params: p, steps })
}

/// Rounds the calibrated parameters to what is worth writing down (3 decimals).
fn round_params(mut p: RadioParams) -> RadioParams {
    let r = |v: &mut f64| *v = (*v * 1000.0).round() / 1000.0;
    for v in [
        &mut p.a_db,
        &mut p.d0,
        &mut p.n,
        &mut p.tx_offset_sigma,
        &mut p.pattern_sigma,
        &mut p.shadow_sigma,
        &mut p.shadow_corr,
        &mut p.multipath_sigma,
        &mut p.multipath_corr,
        &mut p.noise_sigma,
    ] {
        r(v);
    }
    p
}
