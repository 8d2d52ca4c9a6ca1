//! How conservative the rows' bound is: h_exact - h_bound (dB, >= 0) over the directed links
//! of pairs closer than 1.5 m, for subsets of 8, 16 and 32 points, and the time per link:
//! `cargo run --release -p dcm-bench --example diag_bound_gap -- <n> <q>`
use std::time::Instant;

use dcm_bench::ctrl;
use dcm_bench::scene::{self, Env};
use dcm_core::link::{LinkEval, LinkModel, LinkQuery};

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a.get(1).and_then(|v| v.parse().ok()).unwrap_or(20);
    let q: usize = a.get(2).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let env = Env::load()?;
    let team = scene::team(&env, n, 1000 * n as u64 + 7);
    let (mut gp, _) = scene::filled_gp(&env, &team, q, 17 + q as u64)?;
    let packed = ctrl::packed_of(&mut gp);
    let setup = ctrl::setup(&env, &team, q);
    let mut model = ctrl::link_model(&setup, &packed);
    let mut qs = vec![];
    for (i, j) in scene::near_pairs(&team.x, 1.5) {
        qs.push(LinkQuery::at(team.x[i], team.x[j]));
        qs.push(LinkQuery::at(team.x[j], team.x[i]));
    }
    let mut exact = vec![LinkEval::default(); qs.len()];
    model.local.row_points = 0;
    let t = Instant::now();
    model.eval(&qs, &mut exact);
    let te = t.elapsed().as_secs_f64() * 1e6 / qs.len() as f64;
    println!("n {n} q {q}: {} links, exact {te:.1} us/link", qs.len());
    for m in [8, 16, 32] {
        model.local.row_points = m;
        let mut b = vec![LinkEval::default(); qs.len()];
        let t = Instant::now();
        model.eval(&qs, &mut b);
        let tb = t.elapsed().as_secs_f64() * 1e6 / qs.len() as f64;
        let mut gap: Vec<f64> = exact.iter().zip(&b).map(|(e, b)| e.h - b.h).collect();
        let neg = gap.iter().filter(|g| **g < -1e-9).count();
        let mut near: Vec<f64> = exact
            .iter()
            .zip(&b)
            .filter(|(e, _)| e.h.abs() < 5.0)
            .map(|(e, b)| e.h - b.h)
            .collect();
        let flips = exact
            .iter()
            .zip(&b)
            .filter(|(e, b)| e.h >= 0.0 && b.h < 0.0)
            .count();
        let (p50, p90, mx) = (pct(&mut gap, 0.5), pct(&mut gap, 0.9), pct(&mut gap, 1.0));
        let nn = near.len();
        let (n50, nmx) = if nn > 0 {
            (pct(&mut near, 0.5), pct(&mut near, 1.0))
        } else {
            (0.0, 0.0)
        };
        println!(
            "  m {m:2}: {tb:.1} us/link, gap p50 {p50:.3} p90 {p90:.3} max {mx:.3} dB, |h|<5: {nn} links p50 {n50:.3} max {nmx:.3}, certified->not {flips}, negative {neg}"
        );
    }
    Ok(())
}
