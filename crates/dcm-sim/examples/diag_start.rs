//! Re-runs sweep trials (team size, trial indices...) with DCM and prints, every 40 steps,
//! the tree's weakest directed link: its h and its smooth-truth margin R - eps, and the
//! weakest true margin of the start's best spanning tree (the maximin tree under the truth).
//! Env: DCM_WORLD (a world folder), DCM_SCEN, DCM_TRUTH_BW, DCM_NEAREST, DCM_EVERY, DCM_FROM, DCM_TO.
fn main() -> anyhow::Result<()> {
    let a = dcm_sim::diag::numeric_args();
    let n = a[0];
    let every: usize = std::env::var("DCM_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let from: usize = std::env::var("DCM_FROM")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let to: usize = std::env::var("DCM_TO")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100000);
    let env = dcm_sim::diag::env_from_vars()?;
    for &t in &a[1..] {
        let s = dcm_sim::diag::scenario_from_vars()?;
        let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
        let truth = dcm_sim::run::truth_of(&env, &s);
        let eps = s.data.eps;
        let x0: Vec<dcm_core::Vec2> = s
            .robots
            .iter()
            .map(|r| dcm_core::Vec2::new(r.start[0], r.start[1]))
            .collect();
        // Maximin spanning tree margin (bottleneck) of the start under the truth: Kruskal on -margin.
        let mut e = vec![];
        for i in 0..n {
            for j in i + 1..n {
                let m = (truth.rssi(x0[i], x0[j]) - eps).min(truth.rssi(x0[j], x0[i]) - eps);
                e.push((m, i, j));
            }
        }
        e.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
        let mut comp: Vec<usize> = (0..n).collect();
        let mut bottleneck = f64::INFINITY;
        for (m, i, j) in e {
            let (ci, cj) = (comp[i], comp[j]);
            if ci != cj {
                bottleneck = bottleneck.min(m);
                for c in comp.iter_mut() {
                    if *c == cj {
                        *c = ci;
                    }
                }
            }
        }
        let r = dcm_sim::run::run(&env, &s, dcm_sim::run::RunMethod::DCM)?;
        let prog = r.summary().progress();
        println!(
            "trial {t}: start maximin tree true margin {bottleneck:.2} dB, progress {prog:.2}"
        );
        for rec in r
            .records
            .iter()
            .skip(from)
            .take(to.saturating_sub(from))
            .step_by(every)
        {
            let mut worst = (f64::INFINITY, 0.0, 0, 0);
            for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                let tab = truth.rssi(rec.x[e.a], rec.x[e.b]) - eps;
                let tba = truth.rssi(rec.x[e.b], rec.x[e.a]) - eps;
                let (h, tr) = if hab < hba { (*hab, tab) } else { (*hba, tba) };
                if h < worst.0 {
                    worst = (h, tr, e.a, e.b);
                }
            }
            let mut weak = String::new();
            for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                let tab = truth.rssi(rec.x[e.a], rec.x[e.b]) - eps;
                let tba = truth.rssi(rec.x[e.b], rec.x[e.a]) - eps;
                if hab.min(*hba) < 0.0 || tab.min(tba) < 0.3 {
                    weak.push_str(&format!(
                        " [{}-{} h {:.2} t {:.2} u {:.3} {:.3} d {:.3}]",
                        e.a,
                        e.b,
                        hab.min(*hba),
                        tab.min(tba),
                        rec.u[e.a].norm(),
                        rec.u[e.b].norm(),
                        (rec.x[e.a] - rec.x[e.b]).norm()
                    ));
                }
            }
            if let Some(k) = std::env::var("DCM_ROBOT")
                .ok()
                .and_then(|v| v.parse::<usize>().ok())
            {
                // Every tree edge at robot k, with both directions' h and truth.
                for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                    if e.a == k || e.b == k {
                        let tab = truth.rssi(rec.x[e.a], rec.x[e.b]) - eps;
                        let tba = truth.rssi(rec.x[e.b], rec.x[e.a]) - eps;
                        weak.push_str(&format!(
                            " <{}-{} h {:.2}/{:.2} t {:.2}/{:.2}>",
                            e.a, e.b, hab, hba, tab, tba
                        ));
                    }
                }
            }
            if std::env::var("DCM_WEAK").is_ok() {
                println!(
                    "  step {:3} l2 {:.2}{weak}",
                    rec.step,
                    if std::env::var("DCM_NEAREST").is_ok() {
                        rec.lambda2_nearest
                    } else {
                        rec.lambda2_smooth
                    }
                );
                continue;
            }
            println!(
                "  step {:3} held {} retr {} min h {:6.2} (truth {:5.2}) on {}-{} gp {} l2 {:.2} tree margin {:.2} |u| {:.3} false-cert {}",
                rec.step,
                rec.report.task_held as u8,
                rec.report.retracing as u8,
                worst.0,
                worst.1,
                worst.2,
                worst.3,
                rec.gp_size,
                rec.lambda2_smooth,
                rec.tree_truth_margin,
                rec.u.iter().map(|u| u.norm()).fold(0.0, f64::max),
                rec.false_certified
            );
        }
    }
    Ok(())
}
