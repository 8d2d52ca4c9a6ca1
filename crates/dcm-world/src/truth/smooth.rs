//! A continuous ground truth: Gaussian-kernel (Nadaraya–Watson) smoothing of the dataset in
//! both arguments, with the receiver dimension precomputed on a raster.

use dcm_core::Vec2;
use serde::Deserialize;

use super::RssiField;
use super::lookup::with_samples;
use crate::candidates::CandidateGrid;
use crate::dataset::{RssiDataset, Transmitter};
use crate::error::WorldError;
use crate::map::{Bounds, OccupancyMap};

/// Largest raster size (nodes x transmitters); the step is coarsened to stay below it.
const MAX_RASTER_VALUES: usize = 1 << 23;
/// Cell side of the transmitter candidate lists (m).
const TX_CELL: f64 = 0.1;
/// Margin around the raster covered by the transmitter candidate lists (m).
const TX_MARGIN: f64 = 1.0;

/// Parameters of [`SmoothTruth`].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmoothConfig {
    /// Kernel bandwidth over transmitter positions (m).
    pub bw_tx: f64,
    /// Kernel bandwidth over receiver positions (m).
    pub bw_rx: f64,
    /// Raster spacing of the precomputed receiver averages (m).
    pub raster_step: f64,
    /// Kernel support in bandwidths beyond the nearest point.
    pub cutoff: f64,
}

impl Default for SmoothConfig {
    fn default() -> Self {
        SmoothConfig {
            bw_tx: 0.2,
            bw_rx: 0.1,
            raster_step: 0.05,
            cutoff: 3.0,
        }
    }
}

impl SmoothConfig {
    fn validate(&self) -> Result<(), WorldError> {
        let checks = [
            ("bw_tx", self.bw_tx),
            ("bw_rx", self.bw_rx),
            ("raster_step", self.raster_step),
            ("cutoff", self.cutoff),
        ];
        for (field, v) in checks {
            if !(v.is_finite() && v > 0.0) {
                return Err(WorldError::InvalidConfig {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// The truncated Gaussian kernel used in both dimensions.
///
/// With `d2` the squared distance to a point and `dmin2` the squared distance to the nearest
/// point, the weight is `max(0, exp(-(d2 - dmin2) / (2 bw^2)) - exp(-cutoff^2 / 2))`. Dividing
/// every weight by the same `exp(-dmin2 / (2 bw^2))` leaves a Nadaraya–Watson average
/// unchanged, so near the data this is the ordinary Gaussian kernel cut at `cutoff`
/// bandwidths; far from the data it degrades smoothly to the nearest point instead of
/// underflowing. The subtracted constant makes the weight reach 0 continuously at the cut, and
/// the nearest point always weighs `1 - exp(-cutoff^2 / 2) > 0`, so the average is a continuous
/// function of the query position.
#[derive(Debug, Clone, Copy)]
struct Kernel {
    inv_two_bw2: f64,
    floor: f64,
    /// Support beyond the nearest point: `cutoff * bw`.
    reach: f64,
}

impl Kernel {
    fn new(bw: f64, cutoff: f64) -> Kernel {
        Kernel {
            inv_two_bw2: 1.0 / (2.0 * bw * bw),
            floor: (-0.5 * cutoff * cutoff).exp(),
            reach: cutoff * bw,
        }
    }

    /// Candidate lists of `points` for this kernel over `region`.
    fn grid(&self, points: &[Vec2], region: Bounds, cell: f64) -> CandidateGrid {
        CandidateGrid::new(points, region, cell, 1, self.reach)
    }

    /// Calls `f(index, weight)` for every point of `grid` with positive weight at `q`.
    fn for_weights(&self, grid: &CandidateGrid, q: Vec2, mut f: impl FnMut(usize, f64)) {
        grid.kernel(q, |i, excess2| {
            let w = (-excess2 * self.inv_two_bw2).exp() - self.floor;
            if w > 0.0 {
                f(i, w);
            }
        });
    }
}

/// A continuous ground-truth field.
///
/// R(tx, rx) = Σ_t w_t(tx) m_t(rx) / Σ_t w_t(tx): a Gaussian-kernel average (bandwidth
/// `bw_tx`, default 0.2 m: grid points are 0.48 m apart, so a point half-way between two is their even blend while each grid point keeps its own near field) over the transmitter grid points near `tx` of `m_t(rx)`, transmitter
/// t's own Gaussian-kernel average of its receiver samples around `rx` (bandwidth `bw_rx`,
/// default 0.1 m, about half the mean spacing of a file's receiver samples). Both kernels are cut at `cutoff` (default 3) bandwidths beyond the nearest
/// point, continuously (see the kernel notes in the source); far from every transmitter the
/// field tends to the nearest transmitter's, as in [`super::NearestTruth`].
///
/// For speed `m_t` is evaluated once per transmitter on a raster (spacing `raster_step`,
/// default 0.05 m) covering the map and all receiver samples, and interpolated bilinearly,
/// which keeps R continuous in `rx`; `rx` outside the raster is clamped to its edge. The
/// transmitters in reach of `tx` come from candidate lists precomputed on a 0.1 m grid, so a
/// call is one short list scan plus one bilinear lookup and one `exp` per transmitter in reach
/// (about a dozen on the shipped grid): roughly 0.2 us. NaN if an argument is not finite.
#[derive(Debug, Clone)]
pub struct SmoothTruth {
    config: SmoothConfig,
    tx_kernel: Kernel,
    tx_grid: CandidateGrid,
    raster: Raster,
}

/// Node values `values[(iy * nx + ix) * ntx + t]` of every transmitter's receiver average,
/// stored as `f32` (about 1e-5 dB of rounding) to halve the memory traffic of a call.
#[derive(Clone)]
struct Raster {
    min: Vec2,
    step: f64,
    nx: usize,
    ny: usize,
    ntx: usize,
    values: Vec<f32>,
}

impl SmoothTruth {
    /// Builds the field from the transmitters of `dataset` that have samples; the raster
    /// covers `map`'s bounds and every receiver sample.
    pub fn new(
        dataset: &RssiDataset,
        map: &OccupancyMap,
        config: SmoothConfig,
    ) -> Result<SmoothTruth, WorldError> {
        config.validate()?;
        let transmitters = with_samples(dataset)?;
        let mut bounds = map.bounds();
        for t in &transmitters {
            for s in &t.samples {
                bounds = bounds.union(&Bounds {
                    min: s.pos,
                    max: s.pos,
                });
            }
        }
        let raster = Raster::build(&transmitters, bounds, &config);
        let tx_kernel = Kernel::new(config.bw_tx, config.cutoff);
        let positions: Vec<Vec2> = transmitters.iter().map(|t| t.pos).collect();
        let margin = Vec2::repeat(TX_MARGIN);
        let region = Bounds {
            min: bounds.min - margin,
            max: bounds.max + margin,
        };
        Ok(SmoothTruth {
            config,
            tx_grid: tx_kernel.grid(&positions, region, TX_CELL),
            tx_kernel,
            raster,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &SmoothConfig {
        &self.config
    }

    /// The raster spacing actually used (coarser than requested only if the raster would
    /// otherwise exceed 2^23 values).
    pub fn raster_step(&self) -> f64 {
        self.raster.step
    }

    /// World box covered by the raster (receiver positions are clamped into it).
    pub fn raster_bounds(&self) -> Bounds {
        let r = &self.raster;
        let span = Vec2::new((r.nx - 1) as f64, (r.ny - 1) as f64) * r.step;
        Bounds {
            min: r.min,
            max: r.min + span,
        }
    }
}

impl RssiField for SmoothTruth {
    fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
        if !(rx.x.is_finite() && rx.y.is_finite()) {
            return f64::NAN;
        }
        let corner = self.raster.corner(rx);
        let (mut num, mut den) = (0.0, 0.0);
        self.tx_kernel.for_weights(&self.tx_grid, tx, |t, w| {
            num += w * self.raster.interpolate(&corner, t);
            den += w;
        });
        if den > 0.0 { num / den } else { f64::NAN }
    }
}

impl std::fmt::Debug for Raster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Raster")
            .field("min", &self.min)
            .field("step", &self.step)
            .field("nodes", &(self.nx, self.ny))
            .field("transmitters", &self.ntx)
            .finish_non_exhaustive()
    }
}

/// Bilinear interpolation stencil: first value offset of the lower-left node, the row stride,
/// and the fractional position.
struct Corner {
    base: usize,
    row: usize,
    fx: f64,
    fy: f64,
}

impl Raster {
    fn build(transmitters: &[Transmitter], bounds: Bounds, config: &SmoothConfig) -> Raster {
        let ntx = transmitters.len();
        let span = bounds.max - bounds.min;
        let mut step = config.raster_step;
        let nodes = |step: f64| {
            let n = |len: f64| ((len / step).ceil().min(1e7) as usize + 1).max(2);
            (n(span.x), n(span.y))
        };
        let (mut nx, mut ny) = nodes(step);
        while nx.saturating_mul(ny).saturating_mul(ntx) > MAX_RASTER_VALUES {
            step *= 1.25;
            (nx, ny) = nodes(step);
        }
        let kernel = Kernel::new(config.bw_rx, config.cutoff);
        let region = Bounds {
            min: bounds.min - Vec2::repeat(step),
            max: bounds.max + Vec2::repeat(2.0 * step),
        };
        let columns = per_transmitter(ntx, |t| {
            let samples = &transmitters[t].samples;
            let positions: Vec<Vec2> = samples.iter().map(|s| s.pos).collect();
            let index = &kernel.grid(&positions, region, 2.0 * step);
            let mut col = Vec::with_capacity(nx * ny);
            for iy in 0..ny {
                for ix in 0..nx {
                    let q = Vec2::new(
                        bounds.min.x + ix as f64 * step,
                        bounds.min.y + iy as f64 * step,
                    );
                    let (mut num, mut den) = (0.0, 0.0);
                    kernel.for_weights(index, q, |i, w| {
                        num += w * samples[i].rssi;
                        den += w;
                    });
                    col.push(if den > 0.0 {
                        (num / den) as f32
                    } else {
                        f32::NAN
                    });
                }
            }
            col
        });
        let mut values = vec![0.0f32; nx * ny * ntx];
        for (t, col) in columns.iter().enumerate() {
            for (node, v) in col.iter().enumerate() {
                values[node * ntx + t] = *v;
            }
        }
        Raster {
            min: bounds.min,
            step,
            nx,
            ny,
            ntx,
            values,
        }
    }

    fn corner(&self, rx: Vec2) -> Corner {
        let (ux, uy) = (
            (rx.x - self.min.x) / self.step,
            (rx.y - self.min.y) / self.step,
        );
        let clamp = |v: f64, n: usize| {
            let v = v.clamp(0.0, (n - 1) as f64);
            let i = (v.floor() as usize).min(n - 2);
            (i, v - i as f64)
        };
        let (ix, fx) = clamp(ux, self.nx);
        let (iy, fy) = clamp(uy, self.ny);
        Corner {
            base: (iy * self.nx + ix) * self.ntx,
            row: self.nx * self.ntx,
            fx,
            fy,
        }
    }

    fn interpolate(&self, c: &Corner, t: usize) -> f64 {
        let v = |off: usize| {
            self.values
                .get(c.base + off + t)
                .map_or(f64::NAN, |&v| f64::from(v))
        };
        let (v00, v10) = (v(0), v(self.ntx));
        let (v01, v11) = (v(c.row), v(c.row + self.ntx));
        let bottom = v00 + (v10 - v00) * c.fx;
        let top = v01 + (v11 - v01) * c.fx;
        bottom + (top - bottom) * c.fy
    }
}

/// Runs `f(t)` for every transmitter, spread over the available cores.
fn per_transmitter(ntx: usize, f: impl Fn(usize) -> Vec<f32> + Sync) -> Vec<Vec<f32>> {
    let threads = std::thread::available_parallelism()
        .map_or(1, usize::from)
        .clamp(1, 16)
        .min(ntx.max(1));
    let mut out: Vec<Vec<f32>> = vec![Vec::new(); ntx];
    let chunk = ntx.div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        for (c, slots) in out.chunks_mut(chunk).enumerate() {
            let f = &f;
            scope.spawn(move || {
                for (j, slot) in slots.iter_mut().enumerate() {
                    *slot = f(c * chunk + j);
                }
            });
        }
    });
    out
}
