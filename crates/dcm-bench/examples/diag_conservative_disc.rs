//! The largest conservative disc for MCCST on the shipped smooth truth: for distance d, the
//! worst (lowest) smooth RSSI in either direction over random free pairs at distance d.
use dcm_bench::scene::{self, Env};
use dcm_core::Vec2;
use rand::{Rng, SeedableRng};
fn main() -> anyhow::Result<()> {
    let env = Env::load()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let eps = env.scenario.data.eps;
    for k in 1..=14 {
        let d = 0.1 * k as f64;
        let (mut worst, mut below, mut tot) = (f64::INFINITY, 0, 0);
        for _ in 0..4000 {
            let a = scene::free_point(&env, &mut rng);
            let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let b = a + d * Vec2::new(th.cos(), th.sin());
            if !env.map.is_free(b) {
                continue;
            }
            let r = scene::truth(&env, a, b).min(scene::truth(&env, b, a));
            worst = worst.min(r);
            tot += 1;
            if r < eps {
                below += 1;
            }
        }
        println!("d {d:.1} m: worst {worst:.1} dB, below eps {below}/{tot}");
    }
    Ok(())
}
