//! Profiling target: one (N, Q) cell of the controller-step benchmark, the production step
//! (`Tick::run`) or the exact-ranking comparison, for `perf record` /
//! `valgrind --tool=callgrind`.
//! `cargo run --release -p dcm-bench --example diag_profile -- <n> <q> <production|exact> [ticks]`
use dcm_bench::ctrl::{self, CellBudget};
use dcm_bench::scene::{self, Env};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a.get(1).and_then(|v| v.parse().ok()).unwrap_or(20);
    let q: usize = a.get(2).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let which = a.get(3).cloned().unwrap_or_else(|| "production".into());
    let ticks: usize = a.get(4).and_then(|v| v.parse().ok()).unwrap_or(50);
    dcm_bench::machine::pin_to_cpu(1);
    let env = Env::load()?;
    let team = scene::team(&env, n, 1000 * n as u64 + 7);
    let (mut gp, _) = scene::filled_gp(&env, &team, q, 17 + q as u64)?;
    let packed = ctrl::packed_of(&mut gp);
    let budget = CellBudget {
        max_ticks: ticks,
        min_ticks: ticks,
        time_s: 1e9,
        warmup: 1,
    };
    let r = if which == "exact" {
        ctrl::run_cell_exact_ranking(&env, &team, &packed, budget, 5 + n as u64)
    } else {
        ctrl::run_cell(&env, &team, &packed, budget, 5 + n as u64)
    };
    println!(
        "{which} N={n} Q={q}: p50 {:.3} ms p99 {:.3} ms cpu p50 {:.3} ms, links {:.3} ms, exact {:.3} ms ({:.0} links, {:.1} GFLOP/s), {:.1} exact links, {:.2} rounds",
        r.total.p50 * 1e-3,
        r.total.p99 * 1e-3,
        r.total_cpu.p50 * 1e-3,
        r.links.p50 * 1e-3,
        r.exact.p50 * 1e-3,
        r.exact_timed_links,
        r.exact_gflops,
        r.exact_links,
        r.rounds
    );
    Ok(())
}
