//! A stationary Gaussian random field on a regular grid, sampled bilinearly.
//!
//! The field has zero mean, unit variance at the nodes and the Gaussian correlation
//! `exp(-d^2 / (2 corr^2))` (smooth and isotropic). It is built exactly on the grid: white
//! noise on a padded grid is convolved with a Gaussian kernel of standard deviation
//! `corr / sqrt(2)`, separably (rows, then columns), and scaled to unit variance.

use dcm_core::Vec2;

use crate::rng::Stream;

/// A sampled random field.
#[derive(Debug, Clone)]
pub struct Field {
    min: Vec2,
    step: f64,
    nx: usize,
    ny: usize,
    values: Vec<f64>,
}

/// `out += a * x` over equal-length slices.
fn axpy(out: &mut [f64], a: f64, x: &[f64]) {
    for (o, v) in out.iter_mut().zip(x) {
        *o += a * v;
    }
}

impl Field {
    /// A field covering the box `[min, max]` with node spacing `step` and correlation length
    /// `corr` (both in metres, > 0), drawn from `rng` (row by row from the lower left of the
    /// padded grid).
    pub fn new(min: Vec2, max: Vec2, step: f64, corr: f64, rng: &mut Stream) -> Field {
        let span = max - min;
        let count = |len: f64| ((len.max(0.0) / step).ceil() as usize + 1).max(2);
        let (nx, ny) = (count(span.x), count(span.y));
        // Kernel standard deviation in nodes; 3 of them on each side.
        let s = corr / std::f64::consts::SQRT_2 / step;
        let reach = (3.0 * s).ceil().max(0.0) as usize;
        let mut taps: Vec<f64> = (0..=2 * reach)
            .map(|i| {
                let u = i as f64 - reach as f64;
                if s > 0.0 {
                    (-0.5 * u * u / (s * s)).exp()
                } else {
                    f64::from(u8::from(i == reach))
                }
            })
            .collect();
        let norm = taps.iter().map(|t| t * t).sum::<f64>().sqrt();
        taps.iter_mut().for_each(|t| *t /= norm);
        let (px, py) = (nx + 2 * reach, ny + 2 * reach);
        let noise: Vec<f64> = (0..px * py).map(|_| rng.normal()).collect();
        // Rows: tmp[y][x] = sum_t taps[t] noise[y][x + t], for every padded row y; then
        // columns: values[y][x] = sum_t taps[t] tmp[y + t][x]. Written as plain slice loops
        // (axpy over whole rows), which stay fast in unoptimised test builds.
        let mut tmp = vec![0.0; py * nx];
        for y in 0..py {
            let row_out = &mut tmp[y * nx..(y + 1) * nx];
            for (t, &tap) in taps.iter().enumerate() {
                let row_in = &noise[y * px + t..y * px + t + nx];
                axpy(row_out, tap, row_in);
            }
        }
        let mut values = vec![0.0; nx * ny];
        for y in 0..ny {
            let row_out = &mut values[y * nx..(y + 1) * nx];
            for (t, &tap) in taps.iter().enumerate() {
                axpy(row_out, tap, &tmp[(y + t) * nx..(y + t + 1) * nx]);
            }
        }
        Field {
            min,
            step,
            nx,
            ny,
            values,
        }
    }

    /// The field at `p`, bilinear between nodes; `p` outside the grid is clamped to its edge.
    pub fn at(&self, p: Vec2) -> f64 {
        let fx = ((p.x - self.min.x) / self.step).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((p.y - self.min.y) / self.step).clamp(0.0, (self.ny - 1) as f64);
        if !(fx.is_finite() && fy.is_finite()) {
            return 0.0;
        }
        let ix = (fx.floor() as usize).min(self.nx - 2);
        let iy = (fy.floor() as usize).min(self.ny - 2);
        let (tx, ty) = (fx - ix as f64, fy - iy as f64);
        let v = |x: usize, y: usize| self.values.get(y * self.nx + x).copied().unwrap_or(0.0);
        let bottom = v(ix, iy) + (v(ix + 1, iy) - v(ix, iy)) * tx;
        let top = v(ix, iy + 1) + (v(ix + 1, iy + 1) - v(ix, iy + 1)) * tx;
        bottom + (top - bottom) * ty
    }
}

/// A stationary Gaussian-correlated random field drawn as a sum of random plane waves
/// (random Fourier features): `sqrt(2 / M) sum_m cos(w_m . p + b_m)` with `w_m ~ N(0, I /
/// corr^2)` and `b_m` uniform, whose covariance is `exp(-d^2 / (2 corr^2))`, the same as
/// [`Field`]'s. It is evaluated at any point without a grid: cheap when a field is needed at
/// a few hundred points only (one per transmitter).
#[derive(Debug, Clone)]
pub struct Waves {
    waves: Vec<(f64, f64, f64)>,
    scale: f64,
}

impl Waves {
    /// `count` waves with correlation length `corr` (m, > 0), drawn from `rng`.
    pub fn new(count: usize, corr: f64, rng: &mut Stream) -> Waves {
        let waves = (0..count)
            .map(|_| {
                let wx = rng.normal() / corr;
                let wy = rng.normal() / corr;
                let phase = std::f64::consts::TAU * rng.uniform();
                (wx, wy, phase)
            })
            .collect();
        Waves {
            waves,
            scale: (2.0 / count.max(1) as f64).sqrt(),
        }
    }

    /// The field at `p`.
    pub fn at(&self, p: Vec2) -> f64 {
        let mut sum = 0.0;
        for &(wx, wy, b) in &self.waves {
            sum += (wx * p.x + wy * p.y + b).cos();
        }
        self.scale * sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lag_corr(f: &Field, lag: usize, var: f64) -> f64 {
        let mut c = 0.0;
        let mut n = 0.0;
        for iy in 0..f.ny {
            for ix in 0..f.nx - lag {
                c += f.values[iy * f.nx + ix] * f.values[iy * f.nx + ix + lag];
                n += 1.0;
            }
        }
        c / n / var
    }

    #[test]
    fn unit_variance_and_gaussian_correlation() {
        let mut rng = Stream::new(5, 9);
        let corr = 0.3;
        let f = Field::new(Vec2::zeros(), Vec2::new(25.0, 25.0), 0.05, corr, &mut rng);
        let var = f.values.iter().map(|v| v * v).sum::<f64>() / f.values.len() as f64;
        assert!((var - 1.0).abs() < 0.1, "variance {var}");
        // Lags 0.15 m and 0.3 m: exp(-1/8) = 0.88 and exp(-1/2) = 0.61.
        let rho = lag_corr(&f, 3, var);
        assert!((rho - (-0.125f64).exp()).abs() < 0.05, "rho(0.15) {rho}");
        let rho = lag_corr(&f, 6, var);
        assert!((rho - (-0.5f64).exp()).abs() < 0.08, "rho(0.3) {rho}");
        let rho = lag_corr(&f, 30, var);
        assert!(rho.abs() < 0.08, "rho(1.5) {rho}");
        // Interpolation returns node values at nodes and clamps outside.
        assert!((f.at(Vec2::new(0.05, 0.0)) - f.values[1]).abs() < 1e-12);
        assert_eq!(f.at(Vec2::new(-5.0, -5.0)), f.values[0]);
    }

    #[test]
    fn waves_have_unit_variance_and_gaussian_correlation() {
        // Averaged over many independent draws at two points 0.15 m apart (corr 0.15 m):
        // variance 1, correlation exp(-1/2).
        let (p, q) = (Vec2::new(1.0, 2.0), Vec2::new(1.15, 2.0));
        let (mut vv, mut cc) = (0.0, 0.0);
        let n = 4000;
        for k in 0..n {
            let w = Waves::new(64, 0.15, &mut Stream::new(k, 1));
            let (a, b) = (w.at(p), w.at(q));
            vv += 0.5 * (a * a + b * b);
            cc += a * b;
        }
        let (var, rho) = (vv / n as f64, cc / vv);
        assert!((var - 1.0).abs() < 0.06, "variance {var}");
        assert!((rho - (-0.5f64).exp()).abs() < 0.05, "rho {rho}");
    }
}
