//! Where in the arena a disc model is conservative: for centres on a 0.5 m grid, the fraction
//! of free pairs near the centre that are below eps in either direction (smooth truth) at
//! 0.2-0.7 m apart (a 0.7 m disc's false links) and at 0.9-1.2 m apart.
use dcm_core::Vec2;
use dcm_world::World;
use dcm_world::truth::RssiField;
use rand::{Rng, SeedableRng};
fn main() -> anyhow::Result<()> {
    let w = World::load(&dcm_world::default_world_dir())?;
    let env = dcm_sim::run::build_env(&w)?;
    let b = env.map.bounds();
    let eps = -25.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    println!("bounds {b:?}");
    let mut y = b.max.y - 0.25;
    while y > b.min.y {
        let mut line = format!("{y:5.2} |");
        let mut x = b.min.x + 0.25;
        while x < b.max.x {
            let c = Vec2::new(x, y);
            let mut cell = String::from("   .    ");
            if env.map.is_free(c) {
                let mut frac = [0usize; 4];
                for _ in 0..600 {
                    let p =
                        c + Vec2::new(rng.random_range(-0.35..0.35), rng.random_range(-0.35..0.35));
                    let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    let far = rng.random_bool(0.5);
                    let d = if far {
                        rng.random_range(0.9..1.2)
                    } else {
                        rng.random_range(0.2..0.7)
                    };
                    let q = p + d * Vec2::new(th.cos(), th.sin());
                    if !env.map.is_free(p) || !env.map.is_free(q) {
                        continue;
                    }
                    let r = env.smooth.rssi(p, q).min(env.smooth.rssi(q, p));
                    let k = if far { 2 } else { 0 };
                    frac[k] += 1;
                    if r < eps {
                        frac[k + 1] += 1;
                    }
                }
                let f = |n: usize, d: usize| (100 * n).checked_div(d).unwrap_or(0);
                cell = format!("{:3}/{:3} ", f(frac[1], frac[0]), f(frac[3], frac[2]));
            }
            line.push_str(&cell);
            x += 0.5;
        }
        println!("{line}");
        y -= 0.5;
    }
    let mut xs = String::from("      ");
    let mut x = b.min.x + 0.25;
    while x < b.max.x {
        xs.push_str(&format!("{x:7.2} "));
        x += 0.5;
    }
    println!("{xs}");
    // Per distance, in the strong band of the arena (y < 0.2 m, x > -3 m): the fraction of
    // free pairs above eps, and above eps + 3 dB (what the shipped barrier needs to certify
    // a link once its variance is small: beta sigma + margin).
    for k in 4..=12 {
        let d = 0.1 * k as f64;
        let (mut tot, mut ok, mut ok3) = (0, 0, 0);
        while tot < 3000 {
            let p = Vec2::new(
                rng.random_range(-3.0..b.max.x),
                rng.random_range(b.min.y..0.2),
            );
            let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let q = p + d * Vec2::new(th.cos(), th.sin());
            if q.y > 0.2 || q.x < -3.0 || !env.map.is_free(p) || !env.map.is_free(q) {
                continue;
            }
            let r = env.smooth.rssi(p, q).min(env.smooth.rssi(q, p));
            tot += 1;
            ok += usize::from(r >= eps);
            ok3 += usize::from(r >= eps + 3.0);
        }
        println!(
            "strong band d {d:.1} m: >= eps {:3}%  >= eps+3 {:3}%",
            100 * ok / tot,
            100 * ok3 / tot
        );
    }
    // How fast the smooth truth changes over one control step (both robots move 1 cm,
    // alpha dt = 0.2 m/s x 0.05 s), over free pairs 0.3-1.0 m apart near eps (within 3 dB).
    let mut jumps = vec![];
    while jumps.len() < 20000 {
        let p = Vec2::new(
            rng.random_range(b.min.x..b.max.x),
            rng.random_range(b.min.y..b.max.y),
        );
        let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let q = p + rng.random_range(0.3..1.0) * Vec2::new(th.cos(), th.sin());
        if !env.map.is_free(p) || !env.map.is_free(q) {
            continue;
        }
        let r0 = env.smooth.rssi(p, q);
        if (r0 - eps).abs() > 3.0 {
            continue;
        }
        let mut dir = || {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            0.01 * Vec2::new(a.cos(), a.sin())
        };
        let (dp, dq) = (dir(), dir());
        jumps.push((env.smooth.rssi(p + dp, q + dq) - r0).abs());
    }
    jumps.sort_by(f64::total_cmp);
    let at = |f: f64| jumps[((jumps.len() - 1) as f64 * f) as usize];
    let over = jumps.iter().filter(|&&j| j > 0.5).count();
    println!(
        "one 1 cm step near eps: |dR| median {:.2} dB, p99 {:.2}, max {:.2}; > 0.5 dB in {:.2}% of steps",
        at(0.5),
        at(0.99),
        at(1.0),
        100.0 * over as f64 / jumps.len() as f64
    );
    Ok(())
}
