//! The suites as the `dcm-bench` binary and `cargo bench` run them: each measures, prints one
//! line per result and writes its CSV table into the results folder.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;

use crate::ctrl::{self, CellBudget};
use crate::e2e;
use crate::ingest::{self, IngestBudget};
use crate::ipc;
use crate::machine::{self, MachineInfo};
use crate::qpbench;
use crate::scene::{self, Env};
use crate::stats::Summary;
use crate::table::{Table, summary_cols, summary_vals};

/// Where and how much.
#[derive(Debug, Clone)]
pub struct Opts {
    /// Results folder.
    pub out: PathBuf,
    /// The quick suite (`cargo bench`): fewer cells and samples.
    pub quick: bool,
}

impl Opts {
    /// `<out>/<name>`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }
}

fn cols(base: &[&str], summaries: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = base.iter().map(|s| (*s).to_string()).collect();
    for s in summaries {
        v.extend(summary_cols(s));
    }
    v
}

fn ms_vals(s: &Summary) -> Vec<String> {
    summary_vals(&s.scaled(1e-3), 3)
}

/// Writes `machine.txt` (CPU, cores, load now).
pub fn write_machine(opts: &Opts) -> Result<MachineInfo> {
    let m = MachineInfo::read();
    std::fs::create_dir_all(&opts.out)?;
    machine::pin_to_cpu(1);
    let stalls = machine::Stalls::probe(if opts.quick { 2.0 } else { 10.0 });
    println!("{}", stalls.line());
    std::fs::write(
        opts.path("machine.txt"),
        format!(
            "{}\nload average at start: {:.2}\n{}\n",
            m.line(),
            machine::loadavg(),
            stalls.line()
        ),
    )?;
    Ok(m)
}

fn base_row(r: &ctrl::CellResult) -> Vec<String> {
    let mut row = vec![
        r.n.to_string(),
        r.q.to_string(),
        r.placement.replace(' ', "_"),
        r.queries.to_string(),
        format!("{:.2}", r.others),
        r.outcomes[0].to_string(),
        r.outcomes[1].to_string(),
        r.outcomes[2].to_string(),
        format!("{:.1}", r.rows[0]),
        format!("{:.1}", r.rows[1]),
        format!("{:.1}", r.rows[2]),
        format!("{:.1}", r.candidates),
        format!("{:.1}", r.exact_links),
        format!("{:.2}", r.rounds),
        format!("{:.1}", r.exact_timed_links),
        format!("{:.2}", r.exact_gflops),
        format!("{:.1}", r.ranked_links),
        format!("{:.1}", r.tick_ranked_links),
    ];
    for s in [
        &r.total,
        &r.total_cpu,
        &r.own,
        &r.links,
        &r.tree,
        &r.qp,
        &r.other,
        &r.exact,
        &r.prepare,
        &r.ranking,
    ] {
        row.extend(ms_vals(s));
    }
    row
}

fn print_cell(tag: &str, r: &ctrl::CellResult) {
    println!(
        "{tag} N={:3} Q={:4}: total p50 {:8.3} p99 {:8.3} max {:8.3} ms (cpu p99 {:8.3}; own p50 {:.3} p99 {:.3} max {:.3}) | links {:8.3} tree {:6.3} qp {:7.3} other {:6.3} ms p50 | ranking {:7.3} ms p50 ({:.0} links; {:.0} per tick) rows {:7.3} ms p50 ({:.0} links, {:.1} GFLOP/s) | {:.0} candidates, {:.1} exact links, {:.2} rounds | prepare p50 {:.3} max {:.3} ms | {} ticks, others {:.2} CPUs",
        r.n,
        r.q,
        r.total.p50 * 1e-3,
        r.total.p99 * 1e-3,
        r.total.max * 1e-3,
        r.total_cpu.p99 * 1e-3,
        r.own.p50 * 1e-3,
        r.own.p99 * 1e-3,
        r.own.max * 1e-3,
        r.links.p50 * 1e-3,
        r.tree.p50 * 1e-3,
        r.qp.p50 * 1e-3,
        r.other.p50 * 1e-3,
        r.ranking.p50 * 1e-3,
        r.ranked_links,
        r.tick_ranked_links,
        r.exact.p50 * 1e-3,
        r.exact_timed_links,
        r.exact_gflops,
        r.candidates,
        r.exact_links,
        r.rounds,
        r.prepare.p50 * 1e-3,
        r.prepare.max * 1e-3,
        r.total.n,
        r.others
    );
}

/// Benchmark 1: the production controller step (`Tick::run`) and, with `compare`, the same
/// `StepPlanner` with every candidate edge evaluated exactly, on the same teams and GPs.
/// Before each cell waits up to `quiet` for the other CPUs to calm down (none with the quick
/// suite). Writes `step.csv` and `exact_ranking.csv`.
pub fn step(
    env: &Env,
    opts: &Opts,
    sizes: &[usize],
    gp_sizes: &[usize],
    compare: bool,
    quiet: std::time::Duration,
) -> Result<(Table, Table)> {
    let budget = if opts.quick {
        CellBudget::QUICK
    } else {
        CellBudget::FULL
    };
    machine::pin_to_cpu(1);
    let header = cols(
        &[
            "n",
            "q",
            "placement",
            "queries",
            "others_cpus",
            "solved",
            "recovered",
            "stopped",
            "rows_collision",
            "rows_obstacle",
            "rows_connectivity",
            "candidates",
            "exact_links",
            "rounds",
            "exact_timed_links",
            "exact_gflops",
            "ranked_links",
            "tick_ranked_links",
        ],
        &[
            "total_ms",
            "cpu_ms",
            "own_ms",
            "links_ms",
            "tree_ms",
            "qp_ms",
            "other_ms",
            "exact_ms",
            "prepare_ms",
            "ranking_ms",
        ],
    );
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut base = Table::new(&hdr);
    let mut exact = Table::new(&hdr);
    for &n in sizes {
        let team = scene::team(env, n, 1000 * n as u64 + 7);
        for &q in gp_sizes {
            let (mut gp, _) = scene::filled_gp(env, &team, q, 17 + q as u64)?;
            let packed = ctrl::packed_of(&mut gp);
            drop(gp);
            let quiet = if opts.quick {
                std::time::Duration::ZERO
            } else {
                quiet
            };
            machine::wait_for_quiet(0.3, quiet);
            let r = ctrl::run_cell(env, &team, &packed, budget, 5 + n as u64);
            print_cell("step ", &r);
            base.push(base_row(&r));
            if compare {
                machine::wait_for_quiet(0.3, quiet);
                let r = ctrl::run_cell_exact_ranking(env, &team, &packed, budget, 5 + n as u64);
                print_cell("exact", &r);
                exact.push(base_row(&r));
            }
            // Partial results survive an interrupted run.
            base.write_csv(&opts.path("step.csv"))?;
            if compare {
                exact.write_csv(&opts.path("exact_ranking.csv"))?;
            }
        }
    }
    Ok((base, exact))
}

/// How the production planner's trees and controls compare with the exact-ranking planner's
/// (not a timing). Writes `quality.csv`.
pub fn quality(env: &Env, opts: &Opts) -> Result<Table> {
    let cells: &[(usize, usize, usize)] = if opts.quick {
        &[(20, 250, 10)]
    } else {
        &[
            (10, 1000, 60),
            (20, 1000, 60),
            (50, 1000, 30),
            (100, 2000, 20),
        ]
    };
    let mut t = Table::new(&[
        "n",
        "q",
        "ticks",
        "same_tree",
        "edge_overlap",
        "uncertified_exact",
        "uncertified_production",
        "du_max",
        "du_p50",
        "exact_links",
        "rounds",
    ]);
    for &(n, q, ticks) in cells {
        let team = scene::team(env, n, 1000 * n as u64 + 7);
        let (mut gp, _) = scene::filled_gp(env, &team, q, 17 + q as u64)?;
        let packed = ctrl::packed_of(&mut gp);
        drop(gp);
        let r = ctrl::quality(env, &team, &packed, ticks, 5 + n as u64);
        println!(
            "tree  N={n:3} Q={q:4}: same tree {}/{} ticks, edge overlap {:.1}%, uncertified tree links per tick: exact ranking {:.2}, production {:.2}, |du| median {:.4} max {:.4} m/s, production {:.1} exact links, {:.2} rounds",
            r.same_tree,
            r.ticks,
            100.0 * r.edge_overlap,
            r.uncertified.0,
            r.uncertified.1,
            r.du.1,
            r.du.0,
            r.exact_links,
            r.rounds
        );
        t.push(vec![
            n.to_string(),
            q.to_string(),
            r.ticks.to_string(),
            r.same_tree.to_string(),
            format!("{:.3}", r.edge_overlap),
            format!("{:.2}", r.uncertified.0),
            format!("{:.2}", r.uncertified.1),
            format!("{:.4}", r.du.0),
            format!("{:.4}", r.du.1),
            format!("{:.1}", r.exact_links),
            format!("{:.2}", r.rounds),
        ]);
        t.write_csv(&opts.path("quality.csv"))?;
    }
    Ok(t)
}

/// Benchmark 2: GP ingest and snapshot publishing. Writes `ingest.csv`.
pub fn ingest(env: &Env, opts: &Opts, gp_sizes: &[usize]) -> Result<Table> {
    let budget = if opts.quick {
        IngestBudget::QUICK
    } else {
        IngestBudget::FULL
    };
    machine::pin_to_cpu(1);
    let header = cols(
        &["q", "speedup"],
        &[
            "append_evict_ms",
            "append_evict_own_ms",
            "merge_ms",
            "refresh_ms",
            "refactor_ms",
            "publish_ms",
            "check_ms",
            "unpack_ms",
        ],
    );
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t = Table::new(&hdr);
    let none = Summary {
        p50: f64::NAN,
        p99: f64::NAN,
        p999: f64::NAN,
        max: f64::NAN,
        mean: f64::NAN,
        n: 0,
    };
    ingest::run(env, gp_sizes, budget, |r| {
        let speedup = r.refactor.p50 / r.append_evict.p50;
        println!(
            "ingest Q={:4}: append+evict p50 {:.3} p99 {:.3} ms (own p99 {:.3}) | merge p50 {:.3} ms | refresh p50 {:.3} ms | refactorise p50 {:.1} ms ({:.0}x) | publish p50 {:.3} p99 {:.3} ms | check {:.3} unpack {:.3} ms",
            r.q,
            r.append_evict.p50 * 1e-3,
            r.append_evict.p99 * 1e-3,
            r.append_evict_own.map_or(f64::NAN, |s| s.p99 * 1e-3),
            r.merge.p50 * 1e-3,
            r.refresh.p50 * 1e-3,
            r.refactor.p50 * 1e-3,
            speedup,
            r.publish.map_or(f64::NAN, |s| s.p50 * 1e-3),
            r.publish.map_or(f64::NAN, |s| s.p99 * 1e-3),
            r.check.map_or(f64::NAN, |s| s.p50 * 1e-3),
            r.unpack.map_or(f64::NAN, |s| s.p50 * 1e-3),
        );
        let mut row = vec![r.q.to_string(), format!("{speedup:.1}")];
        for s in [
            &r.append_evict,
            r.append_evict_own.as_ref().unwrap_or(&none),
            &r.merge,
            &r.refresh,
            &r.refactor,
            r.publish.as_ref().unwrap_or(&none),
            r.check.as_ref().unwrap_or(&none),
            r.unpack.as_ref().unwrap_or(&none),
        ] {
            row.extend(ms_vals(s));
        }
        t.push(row);
    })?;
    t.write_csv(&opts.path("ingest.csv"))?;
    ingest_throughput(env, opts)?;
    Ok(t)
}

/// Team sizes of the ingest throughput benchmark.
pub const THROUGHPUT_SIZES: [usize; 4] = [5, 20, 50, 100];

/// Ingest throughput against team size (readings/s through pairing, the data rule and the
/// merger; GP samples/s). Writes `ingest_throughput.csv`.
pub fn ingest_throughput(env: &Env, opts: &Opts) -> Result<Table> {
    let seconds = if opts.quick { 1 } else { 3 };
    let mut t = Table::new(&[
        "n",
        "demand_per_s",
        "path_per_s",
        "headroom",
        "gp_samples_per_s",
        "dropped_share",
    ]);
    for r in ingest::throughput(env, &THROUGHPUT_SIZES, seconds)? {
        println!(
            "ingest N={:3}: {:8.0} readings/s produced; pairing + data rule + merge {:9.0} readings/s ({:.1}x); GP {:6.0} samples/s; dropped by pairing {:.3} %",
            r.n,
            r.demand,
            r.path_per_s,
            r.path_per_s / r.demand,
            r.gp_per_s,
            100.0 * r.dropped_share
        );
        t.push(vec![
            r.n.to_string(),
            format!("{:.0}", r.demand),
            format!("{:.0}", r.path_per_s),
            format!("{:.2}", r.path_per_s / r.demand),
            format!("{:.0}", r.gp_per_s),
            format!("{:.5}", r.dropped_share),
        ]);
    }
    t.write_csv(&opts.path("ingest_throughput.csv"))?;
    Ok(t)
}

/// Benchmark 3: the QP alone. Writes `qp.csv` (clarabel, milliseconds) and
/// `qp_backends.csv` (every backend on the same rows, microseconds).
pub fn qp(env: &Env, opts: &Opts, sizes: &[usize]) -> Result<Table> {
    let ticks = if opts.quick { 40 } else { 300 };
    machine::pin_to_cpu(1);
    let header = cols(
        &[
            "n",
            "vars",
            "rows_collision",
            "rows_obstacle",
            "rows_connectivity",
            "solved",
            "recovered",
            "infeasible",
            "timeout",
            "numerical",
            "prechecked",
            "row_mismatches",
        ],
        &["solve_ms", "relaxed_ms", "hard_ms"],
    );
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t = Table::new(&hdr);
    // The backend comparison (microseconds): every backend on the same rows.
    let header_b = cols(
        &[
            "n",
            "solver",
            "solved",
            "recovered",
            "infeasible",
            "timeout",
            "numerical",
            "outcome_diffs",
            "max_du",
            "relaxed_solved",
            "relaxed_recovered",
            "relaxed_infeasible",
            "relaxed_timeout",
            "relaxed_numerical",
            "relaxed_outcome_diffs",
            "max_du_relaxed",
            "max_du_task",
            "task_compared",
            "held_ticks",
            "max_u_task",
            "task_solved",
            "task_recovered",
            "task_infeasible",
            "task_timeout",
            "task_numerical",
        ],
        &["solve_us", "relaxed_us", "task_us"],
    );
    let hdr_b: Vec<&str> = header_b.iter().map(String::as_str).collect();
    let mut tb = Table::new(&hdr_b);
    qpbench::run(env, sizes, 1000, ticks, |r| {
        println!(
            "qp    N={:3}: solve p50 {:.3} p99 {:.3} max {:.3} ms | relaxed p50 {:.3} p99 {:.3} ms | hard (feasible) p50 {:.3} ms | rows {:.0}/{:.0}/{:.0} | outcomes {:?}, {} prechecked, {} row mismatches",
            r.n,
            r.solve.p50 * 1e-3,
            r.solve.p99 * 1e-3,
            r.solve.max * 1e-3,
            r.relaxed.p50 * 1e-3,
            r.relaxed.p99 * 1e-3,
            r.hard_feasible.p50 * 1e-3,
            r.rows[0],
            r.rows[1],
            r.rows[2],
            r.outcomes,
            r.prechecked,
            r.row_mismatches
        );
        let mut row = vec![
            r.n.to_string(),
            r.vars.to_string(),
            format!("{:.1}", r.rows[0]),
            format!("{:.1}", r.rows[1]),
            format!("{:.1}", r.rows[2]),
        ];
        row.extend(r.outcomes.iter().map(|v| v.to_string()));
        row.push(r.prechecked.to_string());
        row.push(r.row_mismatches.to_string());
        for s in [&r.solve, &r.relaxed, &r.hard_feasible] {
            row.extend(ms_vals(s));
        }
        t.push(row);
        for b in &r.backends {
            println!(
                "qp    N={:3} {:>9}: solve p50 {:9.1} p99 {:9.1} max {:9.1} us | relaxed p50 {:9.1} p99 {:9.1} max {:9.1} us | outcomes {:?} ({} differ from clarabel), relaxed {:?} ({} differ) | max |du| {:.2e} (relaxed {:.2e}, task u_ref {:.2e} over {} ticks) m/s | {} held ticks, task |u_ref| <= {:.3} m/s, task outcomes {:?}, task solve p50 {:.1} p99 {:.1} max {:.1} us",
                r.n,
                b.solver.name(),
                b.solve.p50,
                b.solve.p99,
                b.solve.max,
                b.relaxed.p50,
                b.relaxed.p99,
                b.relaxed.max,
                b.outcomes,
                b.outcome_diffs,
                b.relaxed_outcomes,
                b.relaxed_outcome_diffs,
                b.max_du,
                b.max_du_relaxed,
                b.max_du_task,
                b.task_compared,
                r.held,
                r.max_u_task,
                b.task_outcomes,
                b.task.p50,
                b.task.p99,
                b.task.max
            );
            let mut row = vec![r.n.to_string(), b.solver.name().to_string()];
            row.extend(b.outcomes.iter().map(|v| v.to_string()));
            row.push(b.outcome_diffs.to_string());
            row.push(format!("{:.3e}", b.max_du));
            row.extend(b.relaxed_outcomes.iter().map(|v| v.to_string()));
            row.push(b.relaxed_outcome_diffs.to_string());
            row.push(format!("{:.3e}", b.max_du_relaxed));
            row.push(format!("{:.3e}", b.max_du_task));
            row.push(b.task_compared.to_string());
            row.push(r.held.to_string());
            row.push(format!("{:.4}", r.max_u_task));
            row.extend(b.task_outcomes.iter().map(|v| v.to_string()));
            for s in [&b.solve, &b.relaxed, &b.task] {
                row.extend(summary_vals(s, 1));
            }
            tb.push(row);
        }
    })?;
    t.write_csv(&opts.path("qp.csv"))?;
    tb.write_csv(&opts.path("qp_backends.csv"))?;
    Ok(t)
}

/// Benchmark 4: IPC. Writes `ipc.csv` (microseconds), or `ipc-rt.csv` with `realtime`
/// (both processes under SCHED_FIFO).
pub fn ipc(opts: &Opts, realtime: bool) -> Result<Table> {
    let (samples, rounds) = if opts.quick { (2000, 2) } else { (20_000, 4) };
    if realtime && !machine::set_realtime(10) {
        anyhow::bail!("SCHED_FIFO refused (needs CAP_SYS_NICE)");
    }
    let header = cols(
        &["mode", "lost", "others_cpus"],
        &["hop_us", "hop_back_us", "rtt_us"],
    );
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t = Table::new(&hdr);
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let a = machine::CpuSnapshot::now();
    let results = ipc::run(samples, rounds, |_| {})?;
    // Both processes spin in two of the modes: "others" here is what the rest of the machine
    // did meanwhile (the peer counts as other).
    let others = a.others_since(&machine::CpuSnapshot::now(), cores);
    for r in &results {
        println!(
            "ipc   {:24}: hop p50 {:7.1} p99 {:7.1} p99.9 {:7.1} max {:8.1} us | round trip p50 {:7.1} p99 {:7.1} p99.9 {:7.1} max {:8.1} us | lost {}",
            r.mode.name(),
            r.hop.p50,
            r.hop.p99,
            r.hop.p999,
            r.hop.max,
            r.round_trip.p50,
            r.round_trip.p99,
            r.round_trip.p999,
            r.round_trip.max,
            r.lost
        );
        let mut row = vec![
            r.mode.name().replace(',', ";"),
            r.lost.to_string(),
            format!("{others:.2}"),
        ];
        for s in [&r.hop, &r.hop_back, &r.round_trip] {
            row.extend(summary_vals(s, 1));
        }
        t.push(row);
    }
    t.write_csv(&opts.path(if realtime { "ipc-rt.csv" } else { "ipc.csv" }))?;
    Ok(t)
}

/// The team sizes of the end-to-end benchmark.
pub const E2E_SIZES: [usize; 4] = [5, 20, 50, 100];

/// Teams of more than this many robots run on the generated corridor world (10 m x 8 m, as
/// `config/site-100.toml`): the shipped arena holds no strongly connected random team of 100.
const E2E_SHIPPED_WORLD_MAX: usize = 20;

/// Benchmark 5: end to end ([`E2E_SIZES`] by default): N = 5 the shipped scenario, other N
/// a random team with far task places (the sweep's `random_team`) on the shipped world, or on
/// the corridor world above [`E2E_SHIPPED_WORLD_MAX`] robots; the shipped method parameters
/// (the heading-flip probe of sessions 13-15 needed the task hold and the walk back off on the
/// corridor; the state echo does not). Writes `e2e.csv` (milliseconds).
pub fn e2e(env: &Env, opts: &Opts, sizes: &[usize]) -> Result<Table> {
    let measure = Duration::from_secs(if opts.quick { 4 } else { 15 });
    let header = cols(
        &[
            "n",
            "robots_sampled",
            "unmatched",
            "ambiguous",
            "no_echo",
            "repeats",
            "stops",
            "step_p50_ms",
            "step_max_ms",
        ],
        &["total_ms", "bridge_in_ms", "controller_ms", "bridge_out_ms"],
    );
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t = Table::new(&hdr);
    // Loaded once, for every size that needs it.
    let large = if sizes.iter().any(|&n| n > E2E_SHIPPED_WORLD_MAX) {
        Some(Env::load_from(
            &scene::workspace_dir().join("data/gen-corridor"),
            &scene::config_dir().join("paper-5.toml"),
        )?)
    } else {
        None
    };
    for &n in sizes {
        let env = match &large {
            Some(e) if n > E2E_SHIPPED_WORLD_MAX => e,
            _ => env,
        };
        let robots = if n == 5 {
            env.scenario.robots.clone()
        } else {
            scene::team(env, n, 1000 * n as u64 + 7).specs()
        };
        let dir = opts.path(&format!("e2e-run-{n}"));
        let r = e2e::run_team(env, &robots, measure, &dir)?;
        println!(
            "e2e   N={:3}: telemetry in -> command out p50 {:.1} p99 {:.1} max {:.1} ms ({} samples, {}/{} robots) | bridge in {:.1}, controller {:.1}, bridge out {:.1} ms p50 | unmatched {}, ambiguous {}, no echo {}, repeats {}, stops {} | step p50 {:.2} max {:.2} ms",
            n,
            r.total.p50,
            r.total.p99,
            r.total.max,
            r.total.n,
            r.robots_sampled,
            n,
            r.bridge_in.p50,
            r.controller.p50,
            r.bridge_out.p50,
            r.unmatched,
            r.ambiguous,
            r.no_echo,
            r.repeats,
            r.stops,
            r.step_ms.0,
            r.step_ms.1
        );
        let mut row = vec![
            n.to_string(),
            r.robots_sampled.to_string(),
            r.unmatched.to_string(),
            r.ambiguous.to_string(),
            r.no_echo.to_string(),
            r.repeats.to_string(),
            r.stops.to_string(),
            format!("{:.3}", r.step_ms.0),
            format!("{:.3}", r.step_ms.1),
        ];
        for s in [&r.total, &r.bridge_in, &r.controller, &r.bridge_out] {
            row.extend(summary_vals(s, 3));
        }
        t.push(row);
        t.write_csv(&opts.path("e2e.csv"))?;
    }
    Ok(t)
}

/// Benchmark 6: the soak; writes `soak.csv` as it goes.
pub fn soak(env: &Env, out: &Path, minutes: usize, retask_s: f64) -> Result<()> {
    let p = crate::soak::SoakParams {
        minutes,
        retask_s,
        out: out.to_path_buf(),
    };
    crate::soak::run(env, &p, |m| {
        println!(
            "soak  min {:3}: {:5} ticks, step p50 {:6.2} p99 {:6.2} max {:6.2} ms, {} stopped, {} deadline misses, GP {:4} points, RSS MB ingest {:.1} controller {:.1} bridge {:.1} fleet {:.1}",
            m.minute,
            m.ticks,
            m.step.p50 * 1e-3,
            m.step.p99 * 1e-3,
            m.step.max * 1e-3,
            m.stopped,
            m.deadline_misses,
            m.gp_size,
            m.rss_kb[0] as f64 / 1024.0,
            m.rss_kb[1] as f64 / 1024.0,
            m.rss_kb[2] as f64 / 1024.0,
            m.rss_kb[3] as f64 / 1024.0,
        );
    })?;
    Ok(())
}
