//! The GP's prior mean. The paper's GP has a zero prior mean on the label R - eps, so far
//! from data h -> -sigma_f^2 and every unexplored pair of positions is "not connected": a
//! team can only enter a new area as fast as data certify it. A log-distance path-loss mean
//! R_pl(d) = A - 10 n log10(max(d, d_min)), fitted once on a site's survey data, gives the GP
//! the physics everyone knows (signal falls with distance) and leaves it to learn the
//! residual: y = R - eps - (R_pl(d) - eps). With `None` the model is the paper's.

use crate::Vec2;
use serde::Deserialize;

/// The prior mean of the RSSI field.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PriorMean {
    /// Zero mean on R - eps (the paper).
    #[default]
    None,
    /// Log-distance path loss R_pl(d) = a_db - 10 n log10(max(d, d_min)).
    PathLoss {
        /// RSSI at 1 m (dB).
        a_db: f64,
        /// Path-loss exponent.
        n: f64,
        /// Distances below this count as this (m); keeps the mean finite.
        d_min: f64,
    },
}

impl PriorMean {
    /// The prior of the label R - eps for the link tx -> rx, and its gradients with respect
    /// to tx and rx.
    pub fn label_mean(&self, tx: Vec2, rx: Vec2, eps: f64) -> (f64, Vec2, Vec2) {
        match *self {
            PriorMean::None => (0.0, Vec2::zeros(), Vec2::zeros()),
            PriorMean::PathLoss { a_db, n, d_min } => {
                let diff = tx - rx;
                let d = diff.norm();
                if d <= d_min {
                    let m = a_db - 10.0 * n * d_min.max(1e-6).log10() - eps;
                    return (m, Vec2::zeros(), Vec2::zeros());
                }
                let m = a_db - 10.0 * n * d.log10() - eps;
                // d/dtx (-10 n log10 d) = -10 n / ln 10 * diff / d^2.
                let g = -10.0 * n / std::f64::consts::LN_10 * diff / (d * d);
                (m, g, -g)
            }
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), &'static str> {
        match *self {
            PriorMean::None => Ok(()),
            PriorMean::PathLoss { a_db, n, d_min } => {
                if a_db.is_finite() && n.is_finite() && n >= 0.0 && d_min.is_finite() && d_min > 0.0
                {
                    Ok(())
                } else {
                    Err("path_loss needs finite a_db, n >= 0 and d_min > 0")
                }
            }
        }
    }
}

/// Least-squares fit of R = a - 10 n log10(max(d, d_min)) to (distance, rssi) pairs.
pub fn fit_path_loss(pairs: impl Iterator<Item = (f64, f64)>, d_min: f64) -> Option<PriorMean> {
    let (mut sx, mut sy, mut sxx, mut sxy, mut k) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (d, r) in pairs {
        if !(d.is_finite() && r.is_finite()) {
            continue;
        }
        let x = 10.0 * d.max(d_min).log10();
        sx += x;
        sy += r;
        sxx += x * x;
        sxy += x * r;
        k += 1.0;
    }
    let den = k * sxx - sx * sx;
    if k < 2.0 || den.abs() < 1e-12 {
        return None;
    }
    let b = (k * sxy - sx * sy) / den;
    let a = (sy - b * sx) / k;
    Some(PriorMean::PathLoss {
        a_db: a,
        n: -b,
        d_min,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_equals_finite_differences_and_fit_recovers_parameters() {
        let p = PriorMean::PathLoss {
            a_db: -26.7,
            n: 1.65,
            d_min: 0.1,
        };
        let (tx, rx) = (Vec2::new(0.3, -0.2), Vec2::new(-0.4, 0.5));
        let (_, gt, gr) = p.label_mean(tx, rx, -25.0);
        let e = 1e-6;
        for d in 0..2 {
            let mut a = tx;
            let mut b = tx;
            a[d] += e;
            b[d] -= e;
            let fd = (p.label_mean(a, rx, -25.0).0 - p.label_mean(b, rx, -25.0).0) / (2.0 * e);
            assert!((fd - gt[d]).abs() < 1e-6);
            let mut a = rx;
            let mut b = rx;
            a[d] += e;
            b[d] -= e;
            let fd = (p.label_mean(tx, a, -25.0).0 - p.label_mean(tx, b, -25.0).0) / (2.0 * e);
            assert!((fd - gr[d]).abs() < 1e-6);
        }
        let data = (1..200).map(|k| {
            let d = 0.05 * f64::from(k);
            (d, -30.0 - 20.0 * d.max(0.1).log10())
        });
        let PriorMean::PathLoss { a_db, n, .. } = fit_path_loss(data, 0.1).unwrap() else {
            panic!()
        };
        assert!((a_db + 30.0).abs() < 1e-9 && (n - 2.0).abs() < 1e-9);
    }
}
