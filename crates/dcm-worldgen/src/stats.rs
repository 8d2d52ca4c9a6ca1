//! Calibration statistics of a DCM-RSSI dataset, shipped or generated.
//!
//! Every statistic is computed from the files alone (no map), the same way for every world:
//!
//! - **path-loss fit**: least squares of `R = A - 10 n log10(max(d, 0.1 m))` over all
//!   samples, `d` = transmitter-receiver distance;
//! - **residual std**: standard deviation of the fit's residuals (`N - 2` degrees of freedom);
//! - **asymmetry**: for every pair of transmitters a, b with files, `R(a->b)` is the mean of
//!   a's samples within 0.15 m of b's grid point and `R(b->a)` likewise; the statistic is the
//!   standard deviation of `R(a->b) - R(b->a)` over the ordered pairs where both exist (both
//!   orders, so its mean is 0 and it does not depend on file order: the RMS difference);
//! - **P(R >= eps)** with eps = -25 dB (the scenarios' link threshold) by distance band;
//! - **transmitter offset**: standard deviation over transmitters of the mean residual of
//!   their file; **local noise**: RMS difference of consecutive samples of a file less than
//!   0.2 m apart, divided by sqrt(2); **lag correlations**: correlation of residuals
//!   (centred per file) of sample pairs of one file 0.16-0.24 m and 0.45-0.55 m apart.

use std::collections::HashMap;
use std::fmt::Write as _;

use dcm_core::Vec2;
use dcm_world::RssiDataset;

use crate::calibrate::WallFit;
use crate::error::GenError;

/// Link threshold eps of P(R >= eps) (dB).
pub const EPS: f64 = -25.0;
/// Distances below this count as this in the fit (m).
pub const D_MIN: f64 = 0.1;
/// Radius around the other grid point of the asymmetry statistic (m).
pub const ASYM_RADIUS: f64 = 0.15;
/// Distance bands of P(R >= eps) (m).
pub const BANDS: [(f64, f64); 6] = [
    (0.0, 0.5),
    (0.5, 1.0),
    (1.0, 1.5),
    (1.5, 2.0),
    (2.0, 3.0),
    (3.0, f64::INFINITY),
];
/// Consecutive samples farther apart than this are not used for the local noise (m).
const LOCAL_GAP: f64 = 0.2;
/// The lags of the correlation statistics and their half widths (m).
const LAGS: [(f64, f64); 2] = [(0.2, 0.04), (0.5, 0.05)];

/// The statistics of one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Rows of `router_info.csv`.
    pub grid_points: usize,
    /// Transmitters with at least one sample.
    pub transmitters: usize,
    /// Samples.
    pub samples: usize,
    /// Fitted RSSI at 1 m (dB).
    pub a_db: f64,
    /// Fitted path-loss exponent.
    pub n: f64,
    /// Residual standard deviation (dB).
    pub resid_std: f64,
    /// Pairs where both directions exist.
    pub asym_pairs: usize,
    /// Mean of |R(a->b) - R(b->a)| over those pairs (dB).
    pub asym_mean_abs: f64,
    /// Standard deviation of R(a->b) - R(b->a) (dB).
    pub asym_std: f64,
    /// Standard deviation of the per-transmitter mean residual (dB).
    pub tx_offset_std: f64,
    /// Local noise (dB).
    pub local_noise: f64,
    /// Residual correlation at 0.2 m lag within a file.
    pub corr_02: f64,
    /// Residual correlation at 0.5 m lag within a file.
    pub corr_05: f64,
    /// Samples per distance band.
    pub band_samples: [usize; 6],
    /// P(R >= eps) per distance band (NaN for an empty band).
    pub p_strong: [f64; 6],
    /// Mean RSSI per distance band (dB; NaN for an empty band).
    pub band_mean: [f64; 6],
    /// Strongest and weakest reading (dB).
    pub rssi_range: (f64, f64),
}

/// Buckets of sample indices on a square grid.
struct Buckets {
    cell: f64,
    map: HashMap<(i64, i64), Vec<usize>>,
}

impl Buckets {
    fn new(points: impl Iterator<Item = Vec2>, cell: f64) -> Buckets {
        let mut map: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in points.enumerate() {
            map.entry(key(p, cell)).or_default().push(i);
        }
        Buckets { cell, map }
    }

    /// Calls `f(i)` for every point in the 3 x 3 cells around `p` (radius <= cell).
    fn around(&self, p: Vec2, mut f: impl FnMut(usize)) {
        let (kx, ky) = key(p, self.cell);
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(v) = self.map.get(&(kx + dx, ky + dy)) {
                    v.iter().for_each(|&i| f(i));
                }
            }
        }
    }
}

/// Adds, for every pair of samples of one file at one of the [`LAGS`], the product of their
/// centred residuals and their mean square to `acc`. Pairs come from a dense grid of cells
/// as wide as the largest lag, each cell against itself and its forward neighbours.
fn lag_pairs(samples: &[dcm_world::RxSample], centred: &[f64], acc: &mut [(f64, f64); 2]) {
    let reach = LAGS[1].0 + LAGS[1].1;
    let xs: Vec<(f64, f64)> = samples.iter().map(|s| (s.pos.x, s.pos.y)).collect();
    let (mut lo_x, mut lo_y) = (f64::INFINITY, f64::INFINITY);
    let (mut hi_x, mut hi_y) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for &(x, y) in &xs {
        (lo_x, lo_y, hi_x, hi_y) = (lo_x.min(x), lo_y.min(y), hi_x.max(x), hi_y.max(y));
    }
    if xs.is_empty() || !(hi_x - lo_x).is_finite() || !(hi_y - lo_y).is_finite() {
        return;
    }
    let nx = ((hi_x - lo_x) / reach) as usize + 1;
    let ny = ((hi_y - lo_y) / reach) as usize + 1;
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); nx * ny];
    for (i, &(x, y)) in xs.iter().enumerate() {
        let cx = (((x - lo_x) / reach) as usize).min(nx - 1);
        let cy = (((y - lo_y) / reach) as usize).min(ny - 1);
        cells[cy * nx + cx].push(i);
    }
    let windows: Vec<(f64, f64)> = LAGS
        .iter()
        .map(|&(lag, half)| ((lag - half).powi(2), (lag + half).powi(2)))
        .collect();
    let mut visit = |i: usize, j: usize| {
        let (dx, dy) = (xs[j].0 - xs[i].0, xs[j].1 - xs[i].1);
        let d2 = dx * dx + dy * dy;
        for (a, &(lo, hi)) in acc.iter_mut().zip(&windows) {
            if d2 > lo && d2 < hi {
                a.0 += centred[i] * centred[j];
                a.1 += 0.5 * (centred[i] * centred[i] + centred[j] * centred[j]);
            }
        }
    };
    for cy in 0..ny {
        for cx in 0..nx {
            let here = &cells[cy * nx + cx];
            for (k, &i) in here.iter().enumerate() {
                for &j in &here[k + 1..] {
                    visit(i, j);
                }
            }
            // Forward neighbours: right, and the three cells of the row above.
            let mut others = Vec::with_capacity(4);
            if cx + 1 < nx {
                others.push(cy * nx + cx + 1);
            }
            if cy + 1 < ny {
                for ox in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                    others.push((cy + 1) * nx + ox);
                }
            }
            for o in others {
                for &i in here {
                    for &j in &cells[o] {
                        visit(i, j);
                    }
                }
            }
        }
    }
}

fn key(p: Vec2, cell: f64) -> (i64, i64) {
    ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
}

fn std_dev(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

/// Least squares `y = a + b x`: `(a, b)`.
pub fn line_fit(points: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64)> {
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in points {
        n += 1.0;
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let det = n * sxx - sx * sx;
    if n < 2.0 || det.abs() < 1e-12 * n * n {
        return None;
    }
    let b = (n * sxy - sx * sy) / det;
    Some(((sy - b * sx) / n, b))
}

/// The fit's regressor of a distance.
pub fn log_distance(d: f64) -> f64 {
    d.max(D_MIN).log10()
}

/// Computes the statistics of `dataset`.
pub fn stats(dataset: &RssiDataset) -> Result<Stats, GenError> {
    let fail = |reason: &str| GenError::Stats {
        dir: dataset.dir.clone(),
        reason: reason.into(),
    };
    let txs: Vec<_> = dataset.transmitters_with_samples().collect();
    let samples = dataset.sample_count();
    let (a, b) = line_fit(
        dataset
            .pairs()
            .map(|(t, r, v)| (log_distance((r - t).norm()), v)),
    )
    .ok_or_else(|| fail("too few distinct distances for the path-loss fit"))?;
    let predict = |t: Vec2, r: Vec2| a + b * log_distance((r - t).norm());
    let mut ss = 0.0;
    let mut offsets = Vec::with_capacity(txs.len());
    let mut local = (0.0, 0usize);
    let mut corr = [(0.0, 0.0); 2];
    let mut band_samples = [0usize; 6];
    let mut band_strong = [0usize; 6];
    let mut band_sum = [0.0f64; 6];
    let mut range = (f64::NEG_INFINITY, f64::INFINITY);
    for t in &txs {
        let res: Vec<f64> = t
            .samples
            .iter()
            .map(|s| s.rssi - predict(t.pos, s.pos))
            .collect();
        ss += res.iter().map(|r| r * r).sum::<f64>();
        let mean = res.iter().sum::<f64>() / res.len() as f64;
        offsets.push(mean);
        for (w, s) in t.samples.windows(2).zip(res.windows(2)) {
            if (w[1].pos - w[0].pos).norm() < LOCAL_GAP {
                local.0 += (s[1] - s[0]).powi(2);
                local.1 += 1;
            }
        }
        let centred: Vec<f64> = res.iter().map(|r| r - mean).collect();
        lag_pairs(&t.samples, &centred, &mut corr);
        for s in &t.samples {
            let d = (s.pos - t.pos).norm();
            if let Some(k) = BANDS.iter().position(|&(lo, hi)| d >= lo && d < hi) {
                band_samples[k] += 1;
                band_strong[k] += usize::from(s.rssi >= EPS);
                band_sum[k] += s.rssi;
            }
            range = (range.0.max(s.rssi), range.1.min(s.rssi));
        }
    }
    let resid_std = (ss / (samples as f64 - 2.0).max(1.0)).sqrt();

    // Asymmetry over pairs of transmitters with files.
    let near: Vec<Buckets> = txs
        .iter()
        .map(|t| Buckets::new(t.samples.iter().map(|s| s.pos), ASYM_RADIUS))
        .collect();
    let mean_near = |k: usize, p: Vec2| -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        near[k].around(p, |j| {
            let s = &txs[k].samples[j];
            if (s.pos - p).norm() <= ASYM_RADIUS {
                sum += s.rssi;
                n += 1;
            }
        });
        (n > 0).then(|| sum / n as f64)
    };
    let mut diffs = Vec::new();
    for i in 0..txs.len() {
        for j in i + 1..txs.len() {
            if let (Some(u), Some(v)) = (mean_near(i, txs[j].pos), mean_near(j, txs[i].pos)) {
                diffs.push(u - v);
            }
        }
    }
    let (asym_std, asym_mean_abs) = if diffs.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        let n = diffs.len() as f64;
        (
            (diffs.iter().map(|d| d * d).sum::<f64>() / n).sqrt(),
            diffs.iter().map(|d| d.abs()).sum::<f64>() / n,
        )
    };
    let mut p_strong = [f64::NAN; 6];
    let mut band_mean = [f64::NAN; 6];
    for k in 0..6 {
        if band_samples[k] > 0 {
            p_strong[k] = band_strong[k] as f64 / band_samples[k] as f64;
            band_mean[k] = band_sum[k] / band_samples[k] as f64;
        }
    }
    Ok(Stats {
        grid_points: dataset.grid.len(),
        transmitters: txs.len(),
        samples,
        a_db: a,
        n: -b / 10.0,
        resid_std,
        asym_pairs: diffs.len(),
        asym_mean_abs,
        asym_std,
        tx_offset_std: std_dev(&offsets),
        local_noise: if local.1 > 0 {
            (local.0 / local.1 as f64 / 2.0).sqrt()
        } else {
            f64::NAN
        },
        corr_02: ratio(corr[0]),
        corr_05: ratio(corr[1]),
        band_samples,
        p_strong,
        band_mean,
        rssi_range: range,
    })
}

fn ratio((num, den): (f64, f64)) -> f64 {
    if den > 0.0 { num / den } else { f64::NAN }
}

fn band_name(k: usize) -> String {
    match BANDS.get(k) {
        Some(&(lo, hi)) if hi.is_finite() => format!("{lo}-{hi} m"),
        Some(&(lo, _)) => format!("> {lo} m"),
        None => String::new(),
    }
}

/// One column of [`markdown_table`].
#[derive(Debug, Clone)]
pub struct Column {
    /// The world's name.
    pub name: String,
    /// Its statistics.
    pub stats: Stats,
    /// Its multi-wall fit, when its walls are known.
    pub walls: Option<WallFit>,
}

/// Obstacles crossed by fewer samples are left out of the table's loss-error row.
pub const WALL_MIN_SAMPLES: usize = 1000;

/// The statistics of several worlds as one Markdown table (one column per world).
pub fn markdown_table(columns: &[Column]) -> String {
    fn wall<'a>(f: &'a dyn Fn(&WallFit) -> String) -> impl Fn(&Column) -> String + 'a {
        move |c: &Column| c.walls.as_ref().map_or_else(|| "-".to_string(), f)
    }
    let mut rows: Vec<(String, Vec<String>)> = vec![
        row("transmitter grid points", columns, |s| {
            s.grid_points.to_string()
        }),
        row("transmitters with samples", columns, |s| {
            s.transmitters.to_string()
        }),
        row("samples", columns, |s| s.samples.to_string()),
        row("path loss A at 1 m (dB)", columns, |s| {
            format!("{:.2}", s.a_db)
        }),
        row("path-loss exponent n", columns, |s| format!("{:.3}", s.n)),
        row("residual std (dB)", columns, |s| {
            format!("{:.2}", s.resid_std)
        }),
        col_row(
            "multi-wall fit: A (dB), n",
            columns,
            wall(&|w| format!("{:.2}, {:.3}", w.a_db, w.n)),
        ),
        col_row(
            "multi-wall fit: residual std (dB)",
            columns,
            wall(&|w| format!("{:.2}", w.resid_std)),
        ),
        col_row(
            &format!(
                "multi-wall fit: max loss error (dB, obstacles >= {WALL_MIN_SAMPLES} samples)"
            ),
            columns,
            wall(&|w| {
                let n = w
                    .obstacles
                    .iter()
                    .filter(|o| o.samples >= WALL_MIN_SAMPLES)
                    .count();
                format!(
                    "{:.2} ({n} of {})",
                    w.max_loss_error(WALL_MIN_SAMPLES),
                    w.obstacles.len()
                )
            }),
        ),
        row("asymmetry std (dB)", columns, |s| {
            format!("{:.2}", s.asym_std)
        }),
        row("asymmetry pairs", columns, |s| s.asym_pairs.to_string()),
        row("transmitter offset std (dB)", columns, |s| {
            format!("{:.2}", s.tx_offset_std)
        }),
        row("local noise (dB)", columns, |s| {
            format!("{:.2}", s.local_noise)
        }),
        row("residual corr. at 0.2 m", columns, |s| {
            format!("{:.2}", s.corr_02)
        }),
        row("residual corr. at 0.5 m", columns, |s| {
            format!("{:.2}", s.corr_05)
        }),
    ];
    for k in 0..BANDS.len() {
        rows.push(row(
            &format!("P(R >= {EPS}) at {}", band_name(k)),
            columns,
            |s| format!("{:.3} ({})", s.p_strong[k], s.band_samples[k]),
        ));
    }
    for k in 0..BANDS.len() {
        rows.push(row(
            &format!("mean RSSI at {} (dB)", band_name(k)),
            columns,
            |s| format!("{:.1}", s.band_mean[k]),
        ));
    }
    rows.push(row("RSSI range (dB)", columns, |s| {
        format!("{} .. {}", s.rssi_range.1, s.rssi_range.0)
    }));
    let mut out = String::new();
    let _ = write!(out, "| statistic |");
    for c in columns {
        let _ = write!(out, " {} |", c.name);
    }
    out.push('\n');
    out.push_str("|---|");
    for _ in columns {
        out.push_str("---|");
    }
    out.push('\n');
    for (label, cells) in rows {
        let _ = write!(out, "| {label} |");
        for c in cells {
            let _ = write!(out, " {c} |");
        }
        out.push('\n');
    }
    out
}

fn row(label: &str, columns: &[Column], f: impl Fn(&Stats) -> String) -> (String, Vec<String>) {
    (
        label.to_string(),
        columns.iter().map(|c| f(&c.stats)).collect(),
    )
}

fn col_row(
    label: &str,
    columns: &[Column],
    f: impl Fn(&Column) -> String,
) -> (String, Vec<String>) {
    (label.to_string(), columns.iter().map(f).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_world::{GridPoint, RxSample, Transmitter};
    use std::path::PathBuf;

    fn tx(col: u32, pos: Vec2, samples: Vec<(Vec2, f64)>) -> Transmitter {
        Transmitter {
            col,
            row: 0,
            pos,
            samples: samples
                .into_iter()
                .map(|(pos, rssi)| RxSample { pos, rssi })
                .collect(),
        }
    }

    #[test]
    fn recovers_an_exact_law_and_a_known_asymmetry() {
        // R = -30 - 20 log10(d) exactly, plus +3 dB on every sample of transmitter 0.
        let law = |d: f64| -30.0 - 20.0 * d.log10();
        let (p0, p1) = (Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0));
        // Samples along a ray from each transmitter, plus one at the other grid point.
        let ray = |c: Vec2, other: Vec2, off: f64| -> Vec<(Vec2, f64)> {
            let mut v: Vec<(Vec2, f64)> = (0..40)
                .map(|k| {
                    let r = 0.2 + 0.1 * k as f64;
                    (c + Vec2::new(-0.6 * r, 0.8 * r), law(r) + off)
                })
                .collect();
            v.push((other, law((other - c).norm()) + off));
            v
        };
        let (s0, s1) = (ray(p0, p1, 3.0), ray(p1, p0, 0.0));
        let ds = RssiDataset {
            dir: PathBuf::from("t"),
            grid: vec![
                GridPoint {
                    col: 0,
                    row: 0,
                    pixel: Vec2::zeros(),
                    pos: p0,
                },
                GridPoint {
                    col: 1,
                    row: 0,
                    pixel: Vec2::zeros(),
                    pos: p1,
                },
            ],
            transmitters: vec![tx(0, p0, s0), tx(1, p1, s1)],
            missing: vec![],
        };
        let s = stats(&ds).unwrap();
        assert_eq!(s.transmitters, 2);
        assert!((s.n - 2.0).abs() < 0.05, "{s:?}");
        assert!((s.resid_std - 1.5).abs() < 0.1, "{s:?}");
        assert_eq!(s.asym_pairs, 1);
        assert!((s.asym_mean_abs - 3.0).abs() < 1e-9, "{s:?}");
        assert!((s.asym_std - 3.0).abs() < 1e-9, "{s:?}");
        assert!((s.tx_offset_std - 1.5).abs() < 0.05, "{s:?}");
        let table = markdown_table(&[Column {
            name: "t".into(),
            stats: s,
            walls: None,
        }]);
        assert!(table.contains("| path-loss exponent n |"), "{table}");
    }
}
