//! The merge radius against the noise floor (README, "What we changed", 15).
//!
//! A sample within `merge_radius` of an active point is merged into that point and keeps the
//! point's inputs, so a pair that creeps forward is judged at a configuration up to r from the
//! data it is measuring. The GP's variance there is at most the one-point posterior of that
//! point (conditioning on more data never raises a variance):
//!   sigma^2(r) <= sigma_f^2 - k(r)^2 / (sigma_f^2 + n_p),  k(r) = sigma_f^2 exp(-r^2 / 2 l^2),
//! with n_p = noise_var / min(count, count_cap). Its interpolation part
//! sigma_f^2 (1 - exp(-r^2 / l^2)) ~ sigma_f^2 r^2 / l^2 must stay below the merged point's
//! noise floor noise_var / count_cap, or a pair standing still a centimetre off its merged
//! point can never certify a link its own readings show to be true.

use dcm_core::gp::{GpInput, OnlineGp};
use dcm_params::{GpParams, Scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn one_point_bound(p: &GpParams, r: f64, count: u32) -> f64 {
    let sf2 = p.sigma_f * p.sigma_f;
    let k = sf2 * (-0.5 * r * r / (p.length * p.length)).exp();
    let n_p = p.noise_var / f64::from(count.clamp(1, p.count_cap.max(1)));
    sf2 - k * k / (sf2 + n_p)
}

fn dist(a: &GpInput, b: &GpInput) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The shipped scenarios' GP: its interpolation variance at the merge radius is below the
/// merged point's noise floor.
#[test]
fn shipped_merge_radius_is_below_the_noise_floor() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    for name in ["paper-5.toml", "team-hold-5.toml"] {
        let s = Scenario::load(&root.join(name)).unwrap();
        let p = s.gp;
        let sf2 = p.sigma_f * p.sigma_f;
        let interp =
            sf2 * (1.0 - (-(p.merge_radius * p.merge_radius) / (p.length * p.length)).exp());
        let floor = p.noise_var / f64::from(p.count_cap);
        assert!(
            interp <= floor,
            "{name}: interpolation variance {interp:.3} dB^2 at r = {} m above the floor {floor:.3}",
            p.merge_radius
        );
    }
}

/// A pair creeping through R^4 (random headings, 0-3 mm per reading, noisy readings of a
/// smooth field): at every step the GP's variance at the current configuration is at most
/// the one-point bound of the nearest active point, and the points stay at least the merge
/// radius apart (a merged sample never moves a point or creates a near duplicate).
#[test]
fn creeping_pair_variance_is_bounded_by_its_nearest_point() {
    for &merge_radius in &[0.01, 0.05] {
        let p = GpParams {
            sigma_f: 5.0,
            length: 0.25,
            noise_var: 6.0,
            budget: 200,
            merge_radius,
            count_cap: 64,
            ..Default::default()
        };
        let mut gp = OnlineGp::new(p, 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut x: GpInput = [0.0, 0.0, 1.0, 0.0];
        let mut worst_interp: f64 = 0.0;
        for step in 0..3000 {
            let mut d = [0.0; 4];
            for v in &mut d {
                *v = rng.random_range(-1.0..1.0);
            }
            let n = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
            let s = rng.random_range(0.0..0.003);
            for (xi, di) in x.iter_mut().zip(d) {
                *xi += s * di / n;
            }
            let field = 3.0 * (x[0] * 2.0).sin() - 2.0 * x[2];
            let y = field + rng.random_range(-2.0..2.0);
            gp.add(x, y).unwrap();
            let (near, r) = gp
                .inputs()
                .iter()
                .enumerate()
                .map(|(i, xi)| (i, dist(xi, &x)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(r <= merge_radius + 1e-12 || gp.inputs().len() == p.budget);
            let var = gp.posterior(&x).var;
            let bound = one_point_bound(&p, r, gp.counts()[near]);
            assert!(
                var <= bound + 1e-9,
                "step {step}: var {var} above the one-point bound {bound} (r = {r})"
            );
            let sf2 = p.sigma_f * p.sigma_f;
            worst_interp = worst_interp.max(sf2 * (1.0 - (-(r * r) / (p.length * p.length)).exp()));
            if step % 97 == 0 {
                let xs = gp.inputs();
                for i in 0..xs.len() {
                    for j in i + 1..xs.len() {
                        assert!(dist(&xs[i], &xs[j]) > merge_radius);
                    }
                }
            }
        }
        // The 5 cm radius lets the current configuration sit where the interpolation term
        // alone is several times the floor; the 1 cm one keeps it below.
        let floor = p.noise_var / 64.0;
        if merge_radius < 0.015 {
            assert!(worst_interp < 2.0 * floor, "{worst_interp} vs {floor}");
        } else {
            assert!(worst_interp > 4.0 * floor, "{worst_interp} vs {floor}");
        }
    }
}
