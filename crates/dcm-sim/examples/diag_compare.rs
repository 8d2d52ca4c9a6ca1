//! Re-runs one sweep trial with DCM and the oracle side by side and prints, every DCM_EVERY
//! steps, each method's mean distance to the task places, the tree's links with their smooth
//! truth margin (and DCM's h), and how far each robot moved since the previous print.
//! Args: team size, trial. Env: DCM_WORLD, DCM_SCEN, DCM_EVERY.
use dcm_world::scenario::Scenario;
fn main() -> anyhow::Result<()> {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let (n, t) = (a[0], a[1]);
    let dir = std::env::var("DCM_WORLD")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| dcm_world::default_world_dir());
    let every: usize = std::env::var("DCM_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let w = dcm_world::World::load(&dir)?;
    let env = dcm_sim::run::build_env(&w)?;
    let s = Scenario::load(std::path::Path::new(
        &std::env::var("DCM_SCEN").unwrap_or("config/paper-5.toml".into()),
    ))?;
    let s = dcm_sim::sweep::sweep_team(&env, &s, n, t)?;
    let truth = dcm_sim::run::truth_of(&env, &s);
    let eps = s.data.eps;
    for m in [
        dcm_sim::run::RunMethod::DCM,
        dcm_sim::run::RunMethod::ORACLE,
    ] {
        let r = dcm_sim::run::run(&env, &s, m)?;
        println!("== {:?}", m.method);
        let mut prev = r.records[0].x.clone();
        for rec in r.records.iter().step_by(every) {
            let mut line = format!(
                "step {:3} goal {:.2} held {} moved",
                rec.step, rec.goal_dist, rec.report.task_held as u8
            );
            for (p, x) in prev.iter().zip(&rec.x) {
                line.push_str(&format!(" {:.2}", (x - p).norm()));
            }
            line.push_str(" |");
            for (e, (hab, hba)) in rec.report.tree.iter().zip(&rec.report.tree_h) {
                let tab = truth.rssi(rec.x[e.a], rec.x[e.b]) - eps;
                let tba = truth.rssi(rec.x[e.b], rec.x[e.a]) - eps;
                line.push_str(&format!(
                    " {}-{} t{:.1} h{:.1} d{:.2}",
                    e.a,
                    e.b,
                    tab.min(tba),
                    hab.min(*hba),
                    (rec.x[e.a] - rec.x[e.b]).norm()
                ));
            }
            println!("{line}");
            prev = rec.x.clone();
        }
    }
    Ok(())
}
