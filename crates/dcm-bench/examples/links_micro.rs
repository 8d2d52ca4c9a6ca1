//! Micro-benchmark of the controller's link evaluations on the step benchmark's scene (the
//! pieces of the step's "links" stage): per directed link, the k-d tree search of the ranking
//! (`nearest`, 32 points), the ranking's local GP (`local`), the rows' mean over the whole
//! active set (`mean_lower_bound`), and the two model calls (`eval_ranking`, `eval`).
//! `cargo run --release -p dcm-bench --example links_micro -- [n] [q] [reps]`
use std::time::Instant;

use dcm_bench::ctrl;
use dcm_bench::scene::{self, Env};
use dcm_core::gp_dense::MAX_LOCAL;
use dcm_core::link::{LinkEval, LinkModel, LinkQuery, link_input};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a.get(1).and_then(|v| v.parse().ok()).unwrap_or(20);
    let q: usize = a.get(2).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let reps: usize = a.get(3).and_then(|v| v.parse().ok()).unwrap_or(20);
    dcm_bench::machine::pin_to_cpu(1);
    let env = Env::load()?;
    let team = scene::team(&env, n, 1000 * n as u64 + 7);
    let (mut gp, _) = scene::filled_gp(&env, &team, q, 17 + q as u64)?;
    let packed = ctrl::packed_of(&mut gp);
    let setup = ctrl::setup(&env, &team, packed.x.len().max(1));
    let mut model = ctrl::link_model(&setup, &packed);
    let mut queries = vec![];
    for i in 0..n {
        for j in 0..n {
            if i != j {
                queries.push(LinkQuery {
                    tx: team.x[i],
                    rx: team.x[j],
                });
            }
        }
    }
    let inputs: Vec<_> = queries.iter().map(|q| link_input(q.tx, q.rx)).collect();
    let m = queries.len() as f64;
    let loc = model.local;
    let time = |f: &mut dyn FnMut()| {
        let mut best = f64::INFINITY;
        for _ in 0..reps {
            let t = Instant::now();
            f();
            best = best.min(t.elapsed().as_secs_f64());
        }
        best / m * 1e6
    };
    let mut idx = [0usize; MAX_LOCAL];
    let mut sink = 0.0;
    let gp = model.gp.clone();
    let t_near = time(&mut || {
        for x in &inputs {
            sink += gp.nearest(x, loc.ranking_points, loc.ranking_radius, &mut idx) as f64;
        }
    });
    let sets: Vec<Vec<usize>> = inputs
        .iter()
        .map(|x| {
            let len = gp.nearest(x, loc.ranking_points, loc.ranking_radius, &mut idx);
            idx[..len].to_vec()
        })
        .collect();
    let t_local = time(&mut || {
        for (x, s) in inputs.iter().zip(&sets) {
            sink += gp.local(x, s).var;
        }
    });
    let t_mean = time(&mut || {
        for x in &inputs {
            sink += gp.mean_lower_bound(x).0;
        }
    });
    let rowsets: Vec<Vec<usize>> = inputs
        .iter()
        .map(|x| {
            let len = gp.nearest(x, loc.row_points, f64::INFINITY, &mut idx);
            idx[..len].to_vec()
        })
        .collect();
    let t_near_rows = time(&mut || {
        for x in &inputs {
            sink += gp.nearest(x, loc.row_points, f64::INFINITY, &mut idx) as f64;
        }
    });
    let t_bound = time(&mut || {
        for (x, s) in inputs.iter().zip(&rowsets) {
            sink += gp.bound(x, s).var;
        }
    });
    let src: Vec<f64> = (0..1000).map(|i| -(i as f64) * 0.02).collect();
    let mut buf = src.clone();
    let t0 = Instant::now();
    for _ in 0..1000 {
        buf.copy_from_slice(&src);
        dcm_core::kmath::exp_slice(&mut buf);
        sink += buf[7];
    }
    let t_fexp = t0.elapsed().as_secs_f64() * 1e6 / 1000.0;
    let t0 = Instant::now();
    for _ in 0..1000 {
        buf.copy_from_slice(&src);
        for v in buf.iter_mut() {
            *v = v.exp();
        }
        sink += buf[7];
    }
    let t_lexp = t0.elapsed().as_secs_f64() * 1e6 / 1000.0;
    println!("1000 exps: kmath {t_fexp:.2} us, libm {t_lexp:.2} us");
    let mut out = vec![LinkEval::default(); queries.len()];
    let t_rank = time(&mut || model.eval_ranking(&queries, &mut out));
    let t_rows = time(&mut || model.eval(&queries, &mut out));
    println!(
        "N={n} Q={} per directed link (best of {reps}, us): nearest {t_near:.2}  local {t_local:.2}  mean_lower_bound {t_mean:.2}  nearest(rows) {t_near_rows:.2}  bound {t_bound:.2} | eval_ranking {t_rank:.2}  eval (rows' bound) {t_rows:.2}   [{}]",
        gp.len(),
        sink.is_finite()
    );
    Ok(())
}
