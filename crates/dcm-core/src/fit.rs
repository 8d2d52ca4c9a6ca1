//! Learning the GP hyperparameters (sigma_f, l, noise variance) of Sec. III-B by maximising
//! the log marginal likelihood on a site's survey data (an offline calibration step; it
//! allocates and is never called from the hard loop):
//!
//! log p(y | X) = -1/2 y^T (K + s_n^2 I)^{-1} y - sum_i log L_ii - n/2 log(2 pi).

use crate::gp::GpInput;
use faer::{Mat, Side};

/// One candidate's score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitScore {
    /// sigma_f (dB).
    pub sigma_f: f64,
    /// Length scale (m).
    pub length: f64,
    /// Noise variance (dB^2).
    pub noise_var: f64,
    /// Log marginal likelihood (nats), or -inf when K was not positive definite.
    pub log_ml: f64,
}

/// Log marginal likelihood of the zero-mean SE-kernel GP on (x, y).
pub fn log_marginal_likelihood(
    x: &[GpInput],
    y: &[f64],
    sigma_f: f64,
    length: f64,
    noise_var: f64,
) -> f64 {
    let n = x.len();
    let sf2 = sigma_f * sigma_f;
    let inv_l2 = 1.0 / (length * length);
    let k = Mat::<f64>::from_fn(n, n, |i, j| {
        let d2: f64 = (0..4).map(|d| (x[i][d] - x[j][d]).powi(2)).sum();
        sf2 * (-0.5 * d2 * inv_l2).exp() + if i == j { noise_var } else { 0.0 }
    });
    let Ok(llt) = k.llt(Side::Lower) else {
        return f64::NEG_INFINITY;
    };
    let l = llt.L();
    let mut logdet_half = 0.0;
    for i in 0..n {
        logdet_half += l[(i, i)].ln();
    }
    let ym = Mat::<f64>::from_fn(n, 1, |i, _| y[i]);
    let alpha = faer::linalg::solvers::Solve::solve(&llt, &ym);
    let mut quad = 0.0;
    for i in 0..n {
        quad += y[i] * alpha[(i, 0)];
    }
    -0.5 * quad - logdet_half - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
}

/// Scores every combination of the candidate values; best first.
pub fn grid_search(
    x: &[GpInput],
    y: &[f64],
    sigma_f: &[f64],
    length: &[f64],
    noise_var: &[f64],
) -> Vec<FitScore> {
    let mut out = vec![];
    for &sf in sigma_f {
        for &l in length {
            for &nv in noise_var {
                out.push(FitScore {
                    sigma_f: sf,
                    length: l,
                    noise_var: nv,
                    log_ml: log_marginal_likelihood(x, y, sf, l, nv),
                });
            }
        }
    }
    out.sort_by(|a, b| b.log_ml.total_cmp(&a.log_ml));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn matches_the_closed_form_for_one_point_and_recovers_the_generating_noise() {
        // One point: y ~ N(0, sf^2 + sn^2).
        let v: f64 = 4.0 + 1.0;
        let want = -0.5 * 9.0 / v - 0.5 * v.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let got = log_marginal_likelihood(&[[0.0; 4]], &[3.0], 2.0, 0.5, 1.0);
        assert!((got - want).abs() < 1e-12);
        // Pure noise data (no spatial structure): the best fit has noise ~ the true variance.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x: Vec<GpInput> = (0..150)
            .map(|_| {
                [
                    rng.random_range(0.0..5.0),
                    rng.random_range(0.0..5.0),
                    rng.random_range(0.0..5.0),
                    rng.random_range(0.0..5.0),
                ]
            })
            .collect();
        let y: Vec<f64> = (0..150)
            .map(|_| 2.0 * (rng.random::<f64>() - 0.5) * 3.0f64.sqrt() * 2.0)
            .collect();
        // Uniform on [-2 sqrt3, 2 sqrt3] has variance 4.
        let best = grid_search(&x, &y, &[0.1], &[0.3], &[1.0, 4.0, 16.0]);
        assert_eq!(best[0].noise_var, 4.0);
    }
}
