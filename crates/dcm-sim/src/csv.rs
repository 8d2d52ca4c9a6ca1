//! The per-step CSV of an experiment: time; every robot's position, u_ref and u; D_min;
//! lambda_2 of the true graph under each truth; the average control perturbation; the dataset
//! size; the QP outcome; per-stage timings.

use crate::run::RunResult;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Writes `run` as CSV to `path`.
pub fn write(run: &RunResult, dt: f64, path: &Path) -> anyhow::Result<()> {
    let n = run.final_x.len();
    let mut s = String::from("step,t");
    for i in 0..n {
        let _ = write!(s, ",x{i},y{i},uref_x{i},uref_y{i},u_x{i},u_y{i}");
    }
    s.push_str(",d_min_robots,d_min_obstacles,lambda2_smooth,lambda2_nearest,perturbation,gp_size,samples_total,qp_outcome,recovery_slack,spanning,tree,min_tree_h,rows_collision,rows_obstacle,rows_connectivity,t_gp_ms,t_links_ms,t_tree_ms,t_qp_ms,goal_dist,tree_truth_margin,false_certified,task_held,uncertified_tree_links\n");
    for r in &run.records {
        let _ = write!(s, "{},{:.3}", r.step, r.step as f64 * dt);
        for i in 0..n {
            let _ = write!(
                s,
                ",{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
                r.x[i].x, r.x[i].y, r.u_ref[i].x, r.u_ref[i].y, r.u[i].x, r.u[i].y
            );
        }
        let tree: Vec<String> = r
            .report
            .tree
            .iter()
            .map(|e| format!("{}-{}", e.a, e.b))
            .collect();
        let t = &r.report.times;
        let _ = writeln!(
            s,
            ",{:.5},{:.5},{:.5},{:.5},{:.6},{},{},{},{:.5},{},{},{:.4},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{},{},{}",
            r.d_min_robots,
            r.d_min_obstacles,
            r.lambda2_smooth,
            r.lambda2_nearest,
            r.perturbation,
            r.gp_size,
            r.samples_total,
            r.report.outcome.map_or("none", |o| o.name()),
            r.report.slack,
            r.report.spanning,
            tree.join(";"),
            r.report.min_tree_h,
            r.report.rows[0],
            r.report.rows[1],
            r.report.rows[2],
            r.t_gp * 1e3,
            t.links * 1e3,
            t.tree * 1e3,
            t.qp * 1e3,
            r.goal_dist,
            r.tree_truth_margin,
            r.false_certified,
            u8::from(r.report.task_held),
            r.report
                .tree_h
                .iter()
                .filter(|(a, b)| *a < 0.0 || *b < 0.0)
                .count()
        );
    }
    let mut f = std::fs::File::create(path)?;
    f.write_all(s.as_bytes())?;
    Ok(())
}
