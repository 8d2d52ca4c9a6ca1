//! Profiling target for GP append + evict at a full active set:
//! `cargo run --release -p dcm-bench --example diag_evict -- <q> <adds>`
use dcm_bench::scene::{self, Env};
use dcm_bench::stats::Summary;
use dcm_core::gp::Admission;
use rand::{Rng, SeedableRng};
fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let q: usize = a.get(1).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let adds: usize = a.get(2).and_then(|v| v.parse().ok()).unwrap_or(500);
    dcm_bench::machine::pin_to_cpu(0);
    let env = Env::load()?;
    let team = scene::team(&env, 20, 20_007);
    let (mut gp, _) = scene::filled_gp(&env, &team, q, 91 + q as u64)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut t = vec![];
    let mut idx = vec![];
    while t.len() < adds {
        let x = [
            rng.random_range(-5.0..0.0),
            rng.random_range(-1.0..4.5),
            rng.random_range(-5.0..0.0),
            rng.random_range(-1.0..4.5),
        ];
        // The victim: least recently updated. With DCM_CLONE set, the GP is copied before
        // each add (as `dcm-bench ingest` does for its own-time repeats).
        let copy = std::env::var_os("DCM_CLONE").map(|_| gp.clone());
        let t0 = std::time::Instant::now();
        let adm = gp.add(x, rng.random_range(-5.0..5.0))?;
        let el = t0.elapsed().as_secs_f64() * 1e6;
        drop(copy);
        if adm == Admission::AppendedWithEviction {
            t.push(el);
            idx.push(0);
        }
    }
    let s = Summary::of(&t);
    println!(
        "Q={q}: append+evict p50 {:.0} us p99 {:.0} us max {:.0} us ({} samples)",
        s.p50, s.p99, s.max, s.n
    );
    Ok(())
}
