//! The team-size sweep (Sec. IV-B, Fig. qua): seeded random strongly connected teams with
//! random task places, every method on the same teams, summarised per team size.

use crate::run::{Env, RunMethod, SimIngest, Summary, run_method};
use anyhow::{Context, Result};
use dcm_world::scenario::{Scenario, ScenarioExt, random_team};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;
use std::time::Instant;

/// The sweep's team of `n` robots for trial `t` on `env`: `base` with random starts drawn
/// (seed 1000 n + t) and validated under the scenario's own truth, and random task places.
pub fn sweep_team(env: &Env, base: &Scenario, n: usize, t: usize) -> Result<Scenario> {
    let seed = 1000 * n as u64 + t as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let robots = random_team(
        n,
        &env.map,
        crate::run::truth_of(env, base),
        base.data.eps,
        base.control.r_s,
        base.obstacle_radius() + 0.02,
        &mut rng,
    )
    .with_context(|| format!("no strongly connected team of {n} found (seed {seed})"))?;
    let mut s = base.clone();
    s.name = format!("sweep-n{n}-t{t}");
    s.robots = robots;
    s.seed = seed;
    s.validate(&env.map, crate::run::truth_of(env, &s))
        .with_context(|| format!("generated team n={n} trial={t}"))?;
    Ok(s)
}

/// One trial's result.
#[derive(Debug, Clone)]
pub struct Trial {
    /// World (folder name).
    pub world: String,
    /// Team size.
    pub n: usize,
    /// Trial index (the seed is derived from it).
    pub trial: usize,
    /// Method label.
    pub method: String,
    /// The run's summary.
    pub summary: Summary,
}

/// Mean and standard deviation per (world, method, team size).
#[derive(Debug, Clone)]
pub struct SweepRow {
    /// World (folder name).
    pub world: String,
    /// Method label.
    pub method: String,
    /// Team size.
    pub n: usize,
    /// Number of trials.
    pub trials: usize,
    /// D_min: mean, std.
    pub d_min: (f64, f64),
    /// Minimum lambda_2 over the run (smooth truth): mean, std.
    pub lambda2: (f64, f64),
    /// Mean perturbation: mean, std.
    pub perturbation: (f64, f64),
    /// Trials that lost strong connectivity at some step (smooth truth).
    pub lost_smooth: usize,
    /// Trials that lost strong connectivity at some step (nearest truth).
    pub lost_nearest: usize,
    /// Trials with D_min < R_s.
    pub unsafe_trials: usize,
    /// Fraction of the initial distance to the task places covered: mean.
    pub progress: f64,
    /// Steps solved in recovery mode, over all trials.
    pub recovered_steps: usize,
    /// Steps where the robots were stopped (QP failure), over all trials.
    pub stopped_steps: usize,
    /// Trials whose tree was never certified ([`Summary::never_certified`]).
    pub never_certified: usize,
    /// Steps per trial whose tree had an uncertified link (the hold's steps): mean.
    pub uncertified_steps: f64,
    /// `mccst-safe`: mean of the largest safe disc radius over the trials that have one, and
    /// the number of trials that have none.
    pub safe_range: Option<(f64, usize)>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Aggregates trials into rows (sorted by world, method, size).
pub fn aggregate(trials: &[Trial], r_s: f64) -> Vec<SweepRow> {
    let mut keys: Vec<(String, String, usize)> = trials
        .iter()
        .map(|t| (t.world.clone(), t.method.clone(), t.n))
        .collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(world, method, n)| {
            let ts: Vec<&Trial> = trials
                .iter()
                .filter(|t| t.world == world && t.method == method && t.n == n)
                .collect();
            let col =
                |f: fn(&Summary) -> f64| -> Vec<f64> { ts.iter().map(|t| f(&t.summary)).collect() };
            let is_safe_disc = method == "mccst-safe";
            SweepRow {
                world,
                method,
                n,
                trials: ts.len(),
                d_min: mean_std(&col(|s| s.d_min)),
                lambda2: mean_std(&col(|s| s.min_lambda2_smooth)),
                perturbation: mean_std(&col(|s| s.mean_perturbation)),
                lost_smooth: ts
                    .iter()
                    .filter(|t| t.summary.disconnected_steps_smooth > 0)
                    .count(),
                lost_nearest: ts
                    .iter()
                    .filter(|t| t.summary.disconnected_steps_nearest > 0)
                    .count(),
                unsafe_trials: ts.iter().filter(|t| t.summary.d_min < r_s - 1e-9).count(),
                progress: mean_std(&col(Summary::progress)).0,
                recovered_steps: ts.iter().map(|t| t.summary.outcomes[1]).sum(),
                stopped_steps: ts.iter().map(|t| t.summary.outcomes[2]).sum(),
                never_certified: ts.iter().filter(|t| t.summary.never_certified).count(),
                uncertified_steps: mean_std(&col(|s| s.uncertified_steps as f64)).0,
                safe_range: is_safe_disc.then(|| {
                    let found: Vec<f64> = col(|s| s.safe_range)
                        .into_iter()
                        .filter(|r| r.is_finite())
                        .collect();
                    (mean_std(&found).0, ts.len() - found.len())
                }),
            }
        })
        .collect()
}

/// Runs the sweep on `threads` worker threads, printing one progress line per finished run;
/// `world` names the world in the trials.
#[allow(clippy::too_many_arguments)]
pub fn sweep(
    world: &str,
    env: &Env,
    base: &Scenario,
    sizes: &[usize],
    trials: usize,
    methods: &[RunMethod],
    threads: usize,
    ingest: SimIngest,
) -> Result<Vec<Trial>> {
    // Teams are drawn up front, sequentially, so the result does not depend on threads.
    let mut jobs = vec![];
    for &n in sizes {
        for t in 0..trials {
            let s = sweep_team(env, base, n, t)?;
            for m in methods {
                jobs.push((n, t, *m, s.clone()));
            }
        }
    }
    let total = jobs.len();
    let queue = Mutex::new(jobs.into_iter().rev().collect::<Vec<_>>());
    let results = Mutex::new(Vec::with_capacity(total));
    let errors = Mutex::new(Vec::new());
    let start = Instant::now();
    std::thread::scope(|sc| {
        for _ in 0..threads.max(1) {
            sc.spawn(|| {
                loop {
                    let job = match queue.lock() {
                        Ok(mut q) => q.pop(),
                        Err(_) => None,
                    };
                    let Some((n, t, m, s)) = job else { break };
                    match run_method(env, &s, m, ingest) {
                        Ok(r) => {
                            let summary = r.summary();
                            if let Ok(mut res) = results.lock() {
                                res.push(Trial {
                                    world: world.to_string(),
                                    n,
                                    trial: t,
                                    method: m.label(),
                                    summary,
                                });
                                let done = res.len();
                                let el = start.elapsed().as_secs_f64();
                                eprintln!(
                                    "[{done:>3}/{total}] n={n:<2} trial={t} {:<10} min lambda2={:.3} lost={} (certified {}) uncertified={} D_min={:.3} pert={:.4}  ({:.0}s elapsed, ~{:.0}s left)",
                                    m.label(),
                                    summary.min_lambda2_smooth,
                                    summary.disconnected_steps_smooth,
                                    summary.lost_while_certified,
                                    summary.uncertified_steps,
                                    summary.d_min,
                                    summary.mean_perturbation,
                                    el,
                                    el / done as f64 * (total - done) as f64
                                );
                            }
                        }
                        Err(e) => {
                            if let Ok(mut es) = errors.lock() {
                                es.push(format!("n={n} trial={t} {}: {e:#}", m.label()));
                            }
                        }
                    }
                }
            });
        }
    });
    let errors = errors.into_inner().unwrap_or_default();
    if let Some(e) = errors.first() {
        anyhow::bail!("{} runs failed, first: {e}", errors.len());
    }
    let mut out = results.into_inner().unwrap_or_default();
    out.sort_by(|a, b| (a.n, a.trial, &a.method).cmp(&(b.n, b.trial, &b.method)));
    Ok(out)
}

/// The sweep's Markdown table.
pub fn markdown(rows: &[SweepRow]) -> String {
    let mut s = String::from(
        "| world | method | N | trials | D_min (m) | min lambda_2 smooth | lost (smooth) | lost (nearest) | perturbation | progress | progress / oracle's | uncertified steps / trial | recovery steps | stop steps | never certified |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let method = match r.safe_range {
            Some((mean, none)) if none < r.trials => {
                format!("{} (R_c {mean:.2} m; none in {none})", r.method)
            }
            Some(_) => format!("{} (no safe disc)", r.method),
            None => r.method.clone(),
        };
        let ratio = rows
            .iter()
            .find(|o| o.world == r.world && o.n == r.n && o.method == "oracle")
            .filter(|o| o.progress > 0.0)
            .map_or("-".to_string(), |o| {
                format!("{:.2}", r.progress / o.progress)
            });
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} ± {:.3} | {:.3} ± {:.3} | {}/{} | {}/{} | {:.4} ± {:.4} | {:.0}% | {} | {:.0} | {} | {} | {}/{} |\n",
            r.world,
            method,
            r.n,
            r.trials,
            r.d_min.0,
            r.d_min.1,
            r.lambda2.0,
            r.lambda2.1,
            r.lost_smooth,
            r.trials,
            r.lost_nearest,
            r.trials,
            r.perturbation.0,
            r.perturbation.1,
            100.0 * r.progress,
            ratio,
            r.uncertified_steps,
            r.recovered_steps,
            r.stopped_steps,
            r.never_certified,
            r.trials
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(method: &str, n: usize, lost: usize, never: bool, start: f64, end: f64) -> Trial {
        Trial {
            world: "w".into(),
            n,
            trial: 0,
            method: method.into(),
            summary: Summary {
                d_min: 0.3,
                disconnected_steps_smooth: lost,
                never_certified: never,
                goal_dist_start: start,
                goal_dist_end: end,
                ..Summary::default()
            },
        }
    }

    /// Counts and means against a hand-computed table of four trials in two groups.
    #[test]
    fn aggregate_counts_losses_and_never_certified_trials_per_group() {
        let ts = [
            trial("dcm", 5, 0, true, 2.0, 1.0),
            trial("dcm", 5, 3, true, 2.0, 2.0),
            trial("dcm", 5, 0, false, 4.0, 1.0),
            trial("mccst-0.7", 5, 7, false, 2.0, 0.0),
        ];
        let rows = aggregate(&ts, 0.28);
        assert_eq!(rows.len(), 2);
        let dcm = &rows[0];
        assert_eq!((dcm.method.as_str(), dcm.trials), ("dcm", 3));
        assert_eq!((dcm.lost_smooth, dcm.never_certified), (1, 2));
        // Progress: mean of 0.5, 0.0 and 0.75.
        assert!((dcm.progress - 1.25 / 3.0).abs() < 1e-12);
        let m = &rows[1];
        assert_eq!((m.lost_smooth, m.never_certified, m.progress), (1, 0, 1.0));
        let md = markdown(&rows);
        assert!(md.contains("| 1/3 |") && md.contains("| 2/3 |"), "{md}");
    }
}
