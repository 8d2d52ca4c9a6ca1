//! How far can a strong link move before a field loses it? At the start of the sweep's teams
//! (team size, trials...), every pair's weaker direction margin m0 = min(R_ij, R_ji) - eps is
//! taken under each field (the smooth truth and the nearest-survey-sample field), then one end
//! is moved by d in 16 directions and the share of moves that take the pair below eps is
//! printed per margin band and distance. Env: as `dcm_sim::diag` (`DCM_NEAREST` picks the
//! starts from the nearest field).
use dcm_core::Vec2;
use dcm_world::RssiField;

const DISTS: [f64; 4] = [0.01, 0.02, 0.05, 0.1];
const BANDS: [f64; 5] = [0.0, 1.0, 3.0, 6.0, 10.0];

fn margin(f: &dyn RssiField, a: Vec2, b: Vec2, eps: f64) -> f64 {
    (f.rssi(a, b) - eps).min(f.rssi(b, a) - eps)
}

fn main() -> anyhow::Result<()> {
    let a = dcm_sim::diag::numeric_args();
    let n = a[0];
    let env = dcm_sim::diag::env_from_vars()?;
    let fields: [(&str, &dyn RssiField); 2] = [("smooth", &env.smooth), ("nearest", &env.nearest)];
    // [field][band][dist] = (moves, lost)
    let mut tab = [[[(0usize, 0usize); DISTS.len()]; BANDS.len() - 1]; 2];
    // [field][dist]: the drops m0 - m1 of every move.
    let mut drops: [[Vec<f64>; DISTS.len()]; 2] = Default::default();
    for &t in &a[1..] {
        let s = dcm_sim::diag::scenario_from_vars()?;
        let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
        let eps = s.data.eps;
        let x = s.starts();
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                for (fi, (_, f)) in fields.iter().enumerate() {
                    let m0 = margin(*f, x[i], x[j], eps);
                    let Some(b) = BANDS.windows(2).position(|w| m0 >= w[0] && m0 < w[1]) else {
                        continue;
                    };
                    for (di, d) in DISTS.iter().enumerate() {
                        for k in 0..16 {
                            let th = k as f64 * std::f64::consts::TAU / 16.0;
                            let p = x[i] + Vec2::new(th.cos(), th.sin()) * *d;
                            let c = &mut tab[fi][b][di];
                            c.0 += 1;
                            let m1 = margin(*f, p, x[j], eps);
                            c.1 += (m1 < 0.0) as usize;
                            drops[fi][di].push(m0 - m1);
                        }
                    }
                }
            }
        }
    }
    for (fi, (name, _)) in fields.iter().enumerate() {
        println!("{name} field: share of one-end moves that lose a pair, by start margin");
        for b in 0..BANDS.len() - 1 {
            print!("  margin [{:>4.1}, {:>4.1}) dB:", BANDS[b], BANDS[b + 1]);
            for (di, d) in DISTS.iter().enumerate() {
                let (m, l) = tab[fi][b][di];
                if m > 0 {
                    print!(
                        "  {:>3.0} cm {:>5.1} % of {:>5}",
                        d * 100.0,
                        100.0 * l as f64 / m as f64,
                        m
                    );
                }
            }
            println!();
        }
        print!("  drop m0 - m1, median / 99th percentile / max (dB):");
        for (di, d) in DISTS.iter().enumerate() {
            let v = &mut drops[fi][di];
            v.sort_by(f64::total_cmp);
            if let (Some(&mx), false) = (v.last(), v.is_empty()) {
                let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
                print!(
                    "  {:>3.0} cm {:.2} / {:.2} / {:.2}",
                    d * 100.0,
                    q(0.5),
                    q(0.99),
                    mx
                );
            }
        }
        println!();
    }
    Ok(())
}
