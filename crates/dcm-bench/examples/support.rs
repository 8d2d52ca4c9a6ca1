//! How many active points have a non-negligible kernel value at realistic links (is k* sparse
//! enough to exploit?). `cargo run --release -p dcm-bench --example support`
use dcm_bench::scene::{self, Env};
fn main() -> anyhow::Result<()> {
    let env = Env::load()?;
    for (n, q) in [(20usize, 1000usize), (50, 2000), (100, 2000)] {
        let team = scene::team(&env, n, 1000 * n as u64 + 7);
        let (gp, _) = scene::filled_gp(&env, &team, q, 17 + q as u64)?;
        let pairs = scene::near_pairs(&team.x, 1.0);
        let l2 = gp.params().length.powi(2);
        for tau in [1e-4f64, 1e-6, 1e-8] {
            let r2 = -2.0 * l2 * tau.ln();
            let mut tot = 0usize;
            let mut mx = 0usize;
            for &(i, j) in &pairs {
                let xs = [team.x[i].x, team.x[i].y, team.x[j].x, team.x[j].y];
                let c = gp
                    .inputs()
                    .iter()
                    .filter(|p| (0..4).map(|d| (p[d] - xs[d]).powi(2)).sum::<f64>() < r2)
                    .count();
                tot += c;
                mx = mx.max(c);
            }
            println!(
                "N={n} Q={q} tau={tau:e}: support mean {:.0} ({:.0}%), max {mx}, over {} pairs within 1 m",
                tot as f64 / pairs.len() as f64,
                100.0 * tot as f64 / pairs.len() as f64 / q as f64,
                pairs.len()
            );
        }
    }
    Ok(())
}
