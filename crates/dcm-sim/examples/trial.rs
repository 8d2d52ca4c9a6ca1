//! Re-runs one sweep trial (team size, trial index) with DCM and prints the steps around the
//! first loss of the true graph: which tree links are below eps in the truth and their h.
use dcm_world::scenario::{Scenario, random_team};
use rand::SeedableRng;
fn main() -> anyhow::Result<()> {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let (n, t) = (a[0], a[1]);
    let w = dcm_world::World::load(&dcm_world::default_world_dir())?;
    let env = dcm_sim::run::build_env(&w)?;
    let mut s = Scenario::load(std::path::Path::new("config/paper-5.toml"))?;
    let seed = 1000 * n as u64 + t as u64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    s.robots = random_team(
        n,
        &env.map,
        &env.smooth,
        s.data.eps,
        s.control.r_s,
        s.obstacle_radius() + 0.02,
        &mut rng,
    )
    .unwrap();
    s.seed = seed;
    let r = dcm_sim::run::run(&env, &s, dcm_sim::run::Method::Dcm)?;
    let first = r.records.iter().position(|x| x.lambda2_smooth <= 0.0);
    println!("first loss {first:?}");
    let outcomes: std::collections::BTreeMap<String, usize> =
        r.records.iter().fold(Default::default(), |mut m, x| {
            *m.entry(x.report.outcome.map_or("none", |o| o.name()).to_string())
                .or_default() += 1;
            m
        });
    println!("outcomes {outcomes:?}");
    if let Some(f) = first {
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
