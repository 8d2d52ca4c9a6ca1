//! Throughput of the exact posterior: the controller's evaluation layout
//! (`dcm_core::gp_dense::DenseGp::exact`, blocked faer solves) against the packed view
//! (`gp_view`), for a few (N, Q, m = queries per call; the controller verifies 2 (N - 1)
//! tree links at a time). `cargo run --release -p dcm-bench --example diag_exact`
use dcm_bench::{ctrl, scene};
use dcm_core::gp::{GpInput, Posterior};
use dcm_core::gp_dense::DenseGp;
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    dcm_bench::machine::pin_to_cpu(1);
    let env = scene::Env::load()?;
    for (n, q, m) in [
        (20usize, 1000usize, 4usize),
        (20, 1000, 20),
        (20, 1000, 40),
        (100, 2000, 100),
        (100, 2000, 198),
    ] {
        let team = scene::team(&env, n, 1000 * n as u64 + 7);
        let (mut gp, _) = scene::filled_gp(&env, &team, q, 17)?;
        let packed = ctrl::packed_of(&mut gp);
        let mut d = DenseGp::new(q, m);
        d.load(&packed.view())?;
        let qs: Vec<GpInput> = (0..m)
            .map(|k| {
                let i = k % n;
                let j = (k * 7 + 1) % n;
                let j = if j == i { (j + 1) % n } else { j };
                [team.x[i].x, team.x[i].y, team.x[j].x, team.x[j].y]
            })
            .collect();
        let mut out = vec![Posterior::default(); m];
        let mut best = f64::INFINITY;
        let mut cpu = f64::INFINITY;
        for _ in 0..20 {
            let c0 = dcm_bench::machine::thread_cpu_s();
            let t = Instant::now();
            d.exact(&qs, &mut out);
            best = best.min(t.elapsed().as_secs_f64());
            cpu = cpu.min(dcm_bench::machine::thread_cpu_s() - c0);
        }
        // Same through the packed view.
        let view = packed.view();
        let mut scratch = vec![0.0; view.scratch_len(64)];
        let mut out2 = vec![Posterior::default(); m];
        let mut best2 = f64::INFINITY;
        for _ in 0..5 {
            let t = Instant::now();
            for (qc, oc) in qs.chunks(64).zip(out2.chunks_mut(64)) {
                view.posterior_batch(qc, &mut scratch, oc);
            }
            best2 = best2.min(t.elapsed().as_secs_f64());
        }
        let flops = ctrl::exact_flops(q) * m as f64;
        println!(
            "n={n} q={q} m={m}: dense {:.3} ms (cpu {:.3}) {:.1} GFLOP/s | packed {:.3} ms {:.1} GFLOP/s",
            best * 1e3,
            cpu * 1e3,
            flops / best / 1e9,
            best2 * 1e3,
            flops / best2 / 1e9
        );
    }
    Ok(())
}
