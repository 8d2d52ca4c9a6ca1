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
                queries.push(LinkQuery::at(team.x[i], team.x[j]));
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
    // The same searches hinted by the answers for the configuration 1 cm (each end) back.
    let back: Vec<Vec<u32>> = queries
        .iter()
        .map(|q| {
            let x = link_input(
                q.tx - dcm_core::Vec2::new(0.007, 0.007),
                q.rx + dcm_core::Vec2::new(0.007, -0.007),
            );
            let len = gp.nearest(&x, loc.ranking_points, loc.ranking_radius, &mut idx);
            idx[..len].iter().map(|&i| i as u32).collect::<Vec<u32>>()
        })
        .collect();
    let t_hinted = time(&mut || {
        for (x, h) in inputs.iter().zip(&back) {
            sink +=
                gp.nearest_hinted(x, loc.ranking_points, loc.ranking_radius, h, &mut idx) as f64;
        }
    });
    println!("nearest {t_near:.2} us, hinted by the answer 1 cm back {t_hinted:.2} us");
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
    // The model calls as the planner makes them (link keys), each link alternating between
    // two configurations 1 cm apart (a robot's move in a tick): with the per-link hints of
    // the last search, and without (`with_links(0)`), interleaved so both see the same
    // machine.
    let keyed = |shift: f64| -> Vec<LinkQuery> {
        let mut v = vec![];
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    let d = |k: usize| {
                        let a = k as f64 * 2.399;
                        dcm_core::Vec2::new(a.cos(), a.sin()) * shift
                    };
                    v.push(LinkQuery::of_link(
                        team.x[i] + d(i),
                        team.x[j] + d(j),
                        i,
                        j,
                        n,
                    ));
                }
            }
        }
        v
    };
    let (qa, qb) = (keyed(0.0), keyed(0.01));
    let mut hinted = model.clone().with_links(n * n);
    let mut cold = model.clone().with_links(0);
    let (mut best_h, mut best_c) = ([f64::INFINITY; 2], [f64::INFINITY; 2]);
    for r in 0..reps {
        let qs = if r % 2 == 0 { &qa } else { &qb };
        for (k, mdl) in [(0usize, &mut hinted), (1, &mut cold)] {
            let t = Instant::now();
            mdl.eval_ranking(qs, &mut out);
            let tr = t.elapsed().as_secs_f64();
            let t = Instant::now();
            mdl.eval(qs, &mut out);
            let te = t.elapsed().as_secs_f64();
            sink += out[0].h;
            let b = if k == 0 { &mut best_h } else { &mut best_c };
            if r > 0 {
                b[0] = b[0].min(tr);
                b[1] = b[1].min(te);
            }
        }
    }
    println!(
        "moving links, per directed link (us): eval_ranking {:.2} hinted / {:.2} cold, eval (rows) {:.2} hinted / {:.2} cold",
        best_h[0] / m * 1e6,
        best_c[0] / m * 1e6,
        best_h[1] / m * 1e6,
        best_c[1] / m * 1e6
    );
    println!(
        "N={n} Q={} per directed link (best of {reps}, us): nearest {t_near:.2}  local {t_local:.2}  mean_lower_bound {t_mean:.2}  nearest(rows) {t_near_rows:.2}  bound {t_bound:.2} | eval_ranking {t_rank:.2}  eval (rows' bound) {t_rows:.2}   [{}]",
        gp.len(),
        sink.is_finite()
    );
    Ok(())
}
