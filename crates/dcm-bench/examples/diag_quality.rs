//! The production planner's trees (local-GP ranking) against the exact-ranking planner's for
//! one (N, Q):
//! `cargo run --release -p dcm-bench --example diag_quality -- <n> <q> <ticks> [scenario.toml]`
use dcm_bench::ctrl;
use dcm_bench::scene::{self, Env};
fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a.get(1).and_then(|v| v.parse().ok()).unwrap_or(20);
    let q: usize = a.get(2).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let ticks: usize = a.get(3).and_then(|v| v.parse().ok()).unwrap_or(20);
    let env = match a.get(4) {
        Some(p) => Env::load_from(&dcm_world::default_world_dir(), std::path::Path::new(p))?,
        None => Env::load()?,
    };
    let team = scene::team(&env, n, 1000 * n as u64 + 7);
    let (mut gp, _) = scene::filled_gp(&env, &team, q, 17 + q as u64)?;
    let packed = ctrl::packed_of(&mut gp);
    println!(
        "{:?}",
        ctrl::quality(&env, &team, &packed, ticks, 5 + n as u64)
    );
    Ok(())
}
