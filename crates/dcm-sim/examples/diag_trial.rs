//! Re-runs one sweep trial (team size, trial index) with DCM and prints the steps around the
//! first loss of the true graph: which tree links are below eps in the truth and their h.
use dcm_world::scenario::Scenario;
fn main() -> anyhow::Result<()> {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let (n, t) = (a[0], a[1]);
    let w = dcm_world::World::load(&dcm_world::default_world_dir())?;
    let env = dcm_sim::run::build_env(&w)?;
    let s = Scenario::load(std::path::Path::new("config/paper-5.toml"))?;
    let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
    let r = dcm_sim::run::run(&env, &s, dcm_sim::run::RunMethod::DCM)?;
    let first = r.records.iter().position(|x| x.lambda2_smooth <= 0.0);
    println!("first loss {first:?}");
    let outcomes: std::collections::BTreeMap<String, usize> =
        r.records.iter().fold(Default::default(), |mut m, x| {
            *m.entry(x.report.outcome.map_or("none", |o| o.name()).to_string())
                .or_default() += 1;
            m
        });
    println!("outcomes {outcomes:?}");
    if let Some(f) = first.filter(|&f| f > 0) {
        // The true links that broke at the loss step and split the true graph.
        use dcm_world::RssiField;
        let eps = s.data.eps;
        let (a, b) = (&r.records[f - 1], &r.records[f]);
        let strong = |x: &[dcm_core::Vec2], i: usize, j: usize| {
            env.smooth.rssi(x[i], x[j]) >= eps && env.smooth.rssi(x[j], x[i]) >= eps
        };
        let n = a.x.len();
        let mut comp: Vec<usize> = (0..n).collect();
        for _ in 0..n {
            for i in 0..n {
                for j in 0..n {
                    if i != j && strong(&b.x, i, j) {
                        let m = comp[i].min(comp[j]);
                        comp[i] = m;
                        comp[j] = m;
                    }
                }
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                if comp[i] != comp[j] && strong(&a.x, i, j) {
                    let in_tree = a.report.tree.iter().any(|e| (e.a, e.b) == (i, j));
                    println!(
                        "broke {i}-{j}: d {:.2} -> {:.2} m, truth {:.2}/{:.2} -> {:.2}/{:.2} dB, \
                         in tree {in_tree}, |u_{i}| {:.3} |u_{j}| {:.3}, task held {}",
                        (a.x[i] - a.x[j]).norm(),
                        (b.x[i] - b.x[j]).norm(),
                        env.smooth.rssi(a.x[i], a.x[j]) - eps,
                        env.smooth.rssi(a.x[j], a.x[i]) - eps,
                        env.smooth.rssi(b.x[i], b.x[j]) - eps,
                        env.smooth.rssi(b.x[j], b.x[i]) - eps,
                        a.u[i].norm(),
                        a.u[j].norm(),
                        a.report.task_held
                    );
                }
            }
        }
        for rec in &r.records[f.saturating_sub(6)..(f + 3).min(r.records.len())] {
            let mut worst = vec![];
            for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                use dcm_world::RssiField;
                let tab = env.smooth.rssi(rec.x[e.a], rec.x[e.b]) - s.data.eps;
                let tba = env.smooth.rssi(rec.x[e.b], rec.x[e.a]) - s.data.eps;
                if tab.min(tba) < 0.5 {
                    worst.push(format!(
                        "{}-{} d={:.2} h=({:.2},{:.2}) truth=({:.2},{:.2}) w={:.1e}",
                        e.a,
                        e.b,
                        (rec.x[e.a] - rec.x[e.b]).norm(),
                        hab,
                        hba,
                        tab,
                        tba,
                        e.w
                    ));
                }
            }
            println!(
                "step {} l2={:.3} {:?} slack={:.2} spanning={} weak tree links: {}",
                rec.step,
                rec.lambda2_smooth,
                rec.report.outcome,
                rec.report.slack,
                rec.report.spanning,
                worst.join(" | ")
            );
        }
    }
    Ok(())
}
