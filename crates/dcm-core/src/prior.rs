//! The GP's prior mean. The paper's GP has a zero prior mean on the label R - eps, so far
//! from data h -> -sigma_f^2 and every unexplored pair of positions is "not connected": a
//! team can only enter a new area as fast as data certify it. A log-distance path-loss mean
//! R_pl(d) = A - 10 n log10(max(d, d_min)), fitted once on a site's survey data, gives the GP
//! the physics everyone knows (signal falls with distance) and leaves it to learn the
//! residual: y = R - eps - (R_pl(d) - eps). With `None` the model is the paper's.

pub use dcm_params::PriorMean;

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
    use crate::Vec2;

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
