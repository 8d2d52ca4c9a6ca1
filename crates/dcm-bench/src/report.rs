//! The report: runs the suites, then renders `report.md` (tables, the targets and how far
//! each is met) and the PNG plots from the CSV tables in the results folder.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::ctrl;
use crate::plot::{self, Panel, Series};
use crate::scene::Env;
use crate::soak::{self, SoakMinute};
use crate::suite::{self, Opts};
use crate::table::Table;

/// Runs every suite except the soak, skipping `skip` (names: step, ingest, qp, ipc, e2e).
pub fn run_all(o: &Opts, skip: &[String]) -> Result<()> {
    let on = |s: &str| !skip.iter().any(|k| k == s);
    suite::write_machine(o)?;
    let env = Env::load()?;
    let (sizes, gp_sizes): (Vec<usize>, Vec<usize>) = if o.quick {
        (vec![5, 20], vec![250, 1000])
    } else {
        (ctrl::SIZES.to_vec(), ctrl::GP_SIZES.to_vec())
    };
    if on("ipc") {
        suite::ipc(o, false)?;
    }
    if on("ingest") {
        suite::ingest(&env, o, &gp_sizes)?;
    }
    if on("qp") {
        suite::qp(&env, o, &sizes)?;
    }
    if on("e2e") {
        suite::e2e(&env, o, &suite::E2E_SIZES)?;
    }
    if on("step") {
        suite::step(
            &env,
            o,
            &sizes,
            &gp_sizes,
            true,
            std::time::Duration::from_secs(10),
        )?;
        suite::quality(&env, o)?;
    }
    Ok(())
}

fn load(dir: &Path, name: &str) -> Option<Table> {
    Table::read_csv(&dir.join(name))
        .ok()
        .filter(|t| !t.rows.is_empty())
}

fn find(t: &Table, n: usize, q: usize) -> Option<usize> {
    (0..t.rows.len()).find(|&r| t.num(r, "n") == n as f64 && t.num(r, "q") == q as f64)
}

fn f(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "-".into()
    }
}

/// The step targets: (N, Q, p99 limit in ms) of the production step.
pub const TARGETS: [(usize, usize, f64); 2] = [(20, 1000, 5.0), (100, 2000, 50.0)];

fn verdict(ok: bool) -> &'static str {
    if ok { "**met**" } else { "**missed**" }
}

/// Renders `report.md` and the plots from the tables in `dir`; returns the Markdown.
pub fn render(dir: &Path) -> Result<String> {
    let mut md = String::new();
    let machine = std::fs::read_to_string(dir.join("machine.txt")).unwrap_or_default();
    let step = load(dir, "step.csv");
    let exact = load(dir, "exact_ranking.csv");
    let ing = load(dir, "ingest.csv");
    let qp = load(dir, "qp.csv");
    let qp_backends = load(dir, "qp_backends.csv");
    let ipc = load(dir, "ipc.csv");
    let ipc_rt = load(dir, "ipc-rt.csv");
    let e2e = load(dir, "e2e.csv");
    let quality = load(dir, "quality.csv");
    let soak = soak::read_csv(&dir.join("soak.csv")).unwrap_or_default();

    writeln!(md, "# dcm latency benchmarks\n")?;
    let mut lines = machine.lines();
    writeln!(
        md,
        "Machine: {}; {}; {}.\n",
        lines.next().unwrap_or("unknown"),
        lines.next().unwrap_or(""),
        lines.next().unwrap_or("machine stalls not probed")
    )?;
    writeln!(
        md,
        "Commands: `cargo run --release -p dcm-bench -- report --out {}` (every suite but the soak, \
         then this file and the plots); `cargo run --release -p dcm-bench -- soak --minutes 30 --out {}` \
         (the soak, rendered by the next `report`, or `report --reuse`); `cargo bench` runs the quick suite.\n",
        dir.display(),
        dir.display()
    )?;
    writeln!(
        md,
        "Times are wall clock on one pinned core unless marked CPU (the thread's CPU time: \
         what the work costs without preemption by the guest's scheduler). The machine is \
         shared: the column *others* is how many CPUs other processes kept busy while a cell \
         ran (0..2). The machine also stalls by itself (the probe above: a busy loop on an \
         idle core sees the host take the vCPU away, unaccounted as steal time, CPU time \
         included), and every tick that overlaps such a stall carries it: a tick of a few \
         milliseconds overlaps a > 1 ms stall in a few per cent of ticks, which sets the \
         measured p99. So the controller step also reports *own time*: each tick is run \
         again twice from a copy of the state it started from (same inputs, same work) and \
         the minimum of the three is kept — the tick's own cost without the machine's stalls.\n"
    )?;

    // Targets.
    writeln!(md, "## Targets\n")?;
    writeln!(md, "| target | measured | verdict |\n|---|---|---|")?;
    for (n, q, lim) in TARGETS {
        for (name, t, production) in [
            ("production step, `Tick::run`", &step, true),
            ("reference, not the target: exact ranking", &exact, false),
        ] {
            if let Some(t) = t
                && let Some(r) = find(t, n, q)
            {
                let p99 = t.num(r, "total_ms_p99");
                let cpu = t.num(r, "cpu_ms_p99");
                // Own time is measured for the production step only.
                let own = if production {
                    t.num(r, "own_ms_p99")
                } else {
                    f64::NAN
                };
                let judge = |v: f64| {
                    if v <= lim {
                        format!("{}x margin", f(lim / v, 1))
                    } else {
                        format!("{}x over, by {} ms", f(v / lim, 2), f(v - lim, 2))
                    }
                };
                let own_text = if own.is_finite() {
                    format!(
                        "; own time (min of 3 runs per tick) p99 {} ms, max {} ms: {} ({})",
                        f(own, 2),
                        f(t.num(r, "own_ms_max"), 2),
                        verdict(own <= lim),
                        judge(own)
                    )
                } else {
                    String::new()
                };
                writeln!(
                    md,
                    "| step N = {n}, Q = {q}: p99 <= {lim} ms ({name}) | p99 {} ms (CPU p99 {} ms), median {} ms, max {} ms; others {} CPUs | as measured: {} ({}){own_text} |",
                    f(p99, 2),
                    f(cpu, 2),
                    f(t.num(r, "total_ms_p50"), 2),
                    f(t.num(r, "total_ms_max"), 2),
                    t.text(r, "others_cpus"),
                    verdict(p99 <= lim),
                    judge(p99),
                )?;
            }
        }
    }
    if let Some(t) = &ing
        && let Some(r) = (0..t.rows.len()).find(|&r| t.num(r, "q") == 1000.0)
    {
        let p99 = t.num(r, "append_evict_ms_p99");
        let own = t.num(r, "append_evict_own_ms_p99");
        let sp = t.num(r, "speedup");
        writeln!(
            md,
            "| GP append + evict at Q = 1000: p99 <= 1 ms, >= 10x faster than refactorising | p99 {} ms, median {} ms; own time (min of 3 runs of the same add) p99 {} ms, max {} ms; refactorising {} ms: {}x | as measured: {}; own time: {} |",
            f(p99, 3),
            f(t.num(r, "append_evict_ms_p50"), 3),
            f(own, 3),
            f(t.num(r, "append_evict_own_ms_max"), 3),
            f(t.num(r, "refactor_ms_p50"), 1),
            f(sp, 0),
            verdict(p99 <= 1.0 && sp >= 10.0),
            verdict(own <= 1.0 && sp >= 10.0)
        )?;
    }
    for (label, tab) in [("", &ipc), (", SCHED_FIFO", &ipc_rt)] {
        let Some(t) = tab else { continue };
        let get = |mode: &str, col: &str| {
            (0..t.rows.len())
                .find(|&r| t.text(r, "mode") == mode)
                .map_or(f64::NAN, |r| t.num(r, col))
        };
        for (iox, udp) in [
            ("iceoryx2; spin", "UDP loopback; spin"),
            ("iceoryx2; block (event)", "UDP loopback; block"),
        ] {
            let (a, b) = (get(iox, "hop_us_p99"), get(udp, "hop_us_p99"));
            writeln!(
                md,
                "| iceoryx2 hop p99 <= 50 us and below UDP ({}{label}) | p99 {} us (median {}), UDP {} us (median {}) | {} |",
                iox.replace(';', ","),
                f(a, 1),
                f(get(iox, "hop_us_p50"), 1),
                f(b, 1),
                f(get(udp, "hop_us_p50"), 1),
                verdict(a <= 50.0 && a < b)
            )?;
        }
    }
    if soak.len() >= 3 {
        let first = &soak[1];
        let last = &soak[soak.len() - 1];
        let ratio = last.step.p99 / first.step.p99;
        let p99s: Vec<f64> = soak[1..].iter().map(|m| m.step.p99 * 1e-3).collect();
        let (lo, hi) = p99s
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
        writeln!(
            md,
            "| soak: p99 step in the last minute within 1.2x of minute 1 | minute 1: {} ms, minute {}: {} ms ({}x); median {} -> {} ms ({}x); per-minute p99 ranges {}-{} ms over the run | {} |",
            f(first.step.p99 * 1e-3, 2),
            last.minute,
            f(last.step.p99 * 1e-3, 2),
            f(ratio, 2),
            f(first.step.p50 * 1e-3, 2),
            f(last.step.p50 * 1e-3, 2),
            f(last.step.p50 / first.step.p50, 2),
            f(lo, 1),
            f(hi, 1),
            verdict(ratio <= 1.2)
        )?;
        let full = soak
            .iter()
            .position(|m| m.gp_size >= soak.iter().map(|m| m.gp_size).max().unwrap_or(0))
            .unwrap_or(1)
            .max(1);
        let growth: Vec<String> = soak::PROCS
            .iter()
            .enumerate()
            .map(|(k, p)| {
                format!(
                    "{} {:+.1}",
                    p.trim_start_matches("dcm-"),
                    (last.anon_kb[k] as f64 - soak[full].anon_kb[k] as f64) / 1024.0
                )
            })
            .collect();
        let max_growth = soak::PROCS
            .iter()
            .enumerate()
            .map(|(k, _)| (last.anon_kb[k] as f64 - soak[full].anon_kb[k] as f64) / 1024.0)
            .fold(f64::NEG_INFINITY, f64::max);
        writeln!(
            md,
            "| soak: RSS flat once the GP is at its budget (minute {full} on) | private (RssAnon) growth MB: {} | {} |",
            growth.join(", "),
            verdict(max_growth <= 1.0)
        )?;
    }
    writeln!(md)?;

    if let Some(t) = &step {
        for (n, q, lim) in TARGETS {
            if let Some(r) = find(t, n, q) {
                writeln!(md, "{}", bound_text(t, r, n, q, lim))?;
            }
        }
    }

    // 1. Step.
    writeln!(md, "## 1. Controller step\n")?;
    if let Some(t) = &step {
        writeln!(
            md,
            "`dcm_controller::Tick::run`, the hard loop's whole per-tick core: states, control \
             points, measured graph, u_ref, then `dcm_core::step::StepPlanner::step`:\n\n\
             - **candidates**: the measured pairs, the previous tree's edges, and the pairs \
             closer than `candidate_range` (1.5 m) that the ranking certifies;\n\
             - **ranking** (weight of eq. weight_gaussian and certified class) by a local GP per \
             directed link: the exact GP of the 8 active points nearest to the link in R^4 among \
             those whose transmitter lies within 1 m of the link's transmitter \
             (`DenseGpLinkModel::eval_ranking`, O(8^3) per link, independent of Q), \
             **amortized**: new candidates at once, the others round-robin, at most \
             `ranking_budget` = 128 directed links per tick, carried to the current positions \
             to first order in between (*ranked per tick*);\n\
             - **MST**, then the **rows' evaluation of the tree links only** (`eval`): a \
             conservative bound of the exact barrier, h_bound <= h (`DenseGp::bound`: the exact \
             posterior mean over the whole active set, O(Q), with the variance of the exact GP on \
             the 32 active points nearest in R^4, which is never below the exact variance);\n\
             - when a row's class (certified or not) disagrees with the ranked one, the edges \
             evaluated so far take their row weights and the **tree is chosen again** (at most \
             `tree_rounds` = 4 rounds; *rounds*, *exact links* = directed links evaluated for \
             rows per tick);\n\
             - CBF rows (every connectivity row uses the bound's h and gradient) and the clarabel \
             QP, whose **pre-check** sends a tick with a row that cannot hold under the speed \
             bound straight to the relaxed QP (one solve instead of two); wheel mapping.\n\n\
             The snapshot is **copied into the evaluation layout once per new snapshot, after \
             the commands are published** (`Tick::prepare`; the tick that first uses it finds \
             the copy done): every tick here sees one snapshot identity, and *prepare* is the \
             copy timed {} times per cell with a fresh identity (the first into fresh pages). \
             The team is spread over the arena as in the sweep and moves by its own controls \
             between ticks; GP: Q readings of nearby pairs (each end within 0.5 m of where the \
             robot is now). *links* = ranking + rows (all rounds). The tick does not \
             report that split, so both parts are timed again after each tick on a second copy \
             of the snapshot: *ranking every candidate* = `eval_ranking` of all the pairs the \
             tick could rank (both directions; the cost without the budget), *rows* = `eval` of \
             the final tree's directed links. GFLOP/s applies to exact rows only. \
             Milliseconds.\n",
            ctrl::PREPARES
        )?;
        step_table(&mut md, t)?;
        writeln!(md)?;
        prepare_table(&mut md, t)?;
    } else {
        writeln!(md, "(not run: `dcm-bench step`)\n")?;
    }
    if let (Some(t), Some(e)) = (&step, &exact) {
        writeln!(
            md,
            "### 1a. What the approximations buy: everything exact\n\n\
             The same `StepPlanner` on the same snapshot layout, teams, GPs and state \
             sequences, with every candidate edge evaluated exactly (`ctrl::ExactRanking` over \
             exact rows, `evaluation.row_points = 0`: `eval_ranking` = the exact `eval`, \
             `ranking_is_exact() = true`; one round, no separate verification, no budget); the \
             pre- and post-processing of `Tick::run` replicated. *exact links* = directed links \
             evaluated exactly per tick. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | Q | production p50 | p99 | exact ranking p50 | p99 | max | links p50 | exact links / tick | GFLOP/s | production speed-up p50 / p99 | exact-ranking others |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..e.rows.len() {
            let (n, q) = (e.num(r, "n") as usize, e.num(r, "q") as usize);
            let (pp50, pp99) = find(t, n, q).map_or((f64::NAN, f64::NAN), |k| {
                (t.num(k, "total_ms_p50"), t.num(k, "total_ms_p99"))
            });
            writeln!(
                md,
                "| {n} | {q} | {} | {} | {} | {} | {} | {} | {} | {} | {}x / {}x | {} |",
                f(pp50, 2),
                f(pp99, 2),
                f(e.num(r, "total_ms_p50"), 2),
                f(e.num(r, "total_ms_p99"), 2),
                f(e.num(r, "total_ms_max"), 2),
                f(e.num(r, "links_ms_p50"), 2),
                e.text(r, "exact_links"),
                e.text(r, "exact_gflops"),
                f(e.num(r, "total_ms_p50") / pp50, 1),
                f(e.num(r, "total_ms_p99") / pp99, 1),
                e.text(r, "others_cpus"),
            )?;
        }
        writeln!(md)?;
    }
    if let Some(t) = &quality {
        writeln!(
            md,
            "### 1b. Decisions: production against exact ranking\n\n\
             Both planners on the same states (driven by the exact-ranking planner), each with \
             its own previous tree: ticks whose trees have the same edges, the share of the \
             exact-ranking tree's edges the production tree also has, directed tree links with \
             exact h < 0 per tick (each planner's own tree; both evaluate their tree exactly), \
             the largest difference of the controls, and the production planner's exact links \
             and rounds per tick.\n"
        )?;
        writeln!(
            md,
            "| N | Q | ticks | same tree | edge overlap | uncertified tree links / tick (exact ranking / production) | max abs(du) (median over ticks) m/s | production exact links / rounds |\n|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {}% | {} / {} | {} ({}) | {} / {} |",
                t.text(r, "n"),
                t.text(r, "q"),
                t.text(r, "ticks"),
                t.text(r, "same_tree"),
                f(100.0 * t.num(r, "edge_overlap"), 1),
                t.text(r, "uncertified_exact"),
                t.text(r, "uncertified_production"),
                t.text(r, "du_max"),
                t.text(r, "du_p50"),
                t.text(r, "exact_links"),
                t.text(r, "rounds"),
            )?;
        }
        writeln!(md)?;
    }
    if step.is_some() {
        plot_step(dir, step.as_ref(), exact.as_ref())?;
        writeln!(
            md,
            "![step vs N](step_vs_n.png)\n\n![step vs Q](step_vs_q.png)\n\n![per stage](step_stages.png)\n"
        )?;
    }

    // 2. Ingest.
    writeln!(md, "## 2. GP ingest and snapshot publishing\n")?;
    if let Some(t) = &ing {
        writeln!(
            md,
            "`OnlineGp::add` on a full active set (budget Q): the least recently updated point is \
             evicted (rank-one update of the trailing block, rows shifted) and the sample appended \
             (one triangular solve) — versus building K + diag(noise) and `Mat::llt` from scratch \
             (+ alpha). *refresh*: alpha = K^-1 y after an add. *publish*: `Outbox::publish_in_place` \
             of the `ModelSnapshot` filled by ingest's `SnapshotWriter` (Q <= 2000, the snapshot's \
             capacity). *check*: the controller's `check_snapshot` of a new snapshot (O(Q^2) scan); \
             *copy*: the controller's copy of a new snapshot into its evaluation layout \
             (`DenseGp::load`, what `Tick::prepare` runs after publishing; section 1 times \
             `Tick::prepare` itself per cell). Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| Q | append+evict p50 | p99 | max | own p99 | merge p50 | refresh p50 | refactorise p50 | p99 | speed-up | publish p50 | p99 | max | check p50 | copy p50 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {}x | {} | {} | {} | {} | {} |",
                t.text(r, "q"),
                f(t.num(r, "append_evict_ms_p50"), 3),
                f(t.num(r, "append_evict_ms_p99"), 3),
                f(t.num(r, "append_evict_ms_max"), 3),
                f(t.num(r, "append_evict_own_ms_p99"), 3),
                f(t.num(r, "merge_ms_p50"), 3),
                f(t.num(r, "refresh_ms_p50"), 3),
                f(t.num(r, "refactor_ms_p50"), 1),
                f(t.num(r, "refactor_ms_p99"), 1),
                f(t.num(r, "speedup"), 0),
                f(t.num(r, "publish_ms_p50"), 3),
                f(t.num(r, "publish_ms_p99"), 3),
                f(t.num(r, "publish_ms_max"), 3),
                f(t.num(r, "check_ms_p50"), 3),
                f(t.num(r, "unpack_ms_p50"), 3),
            )?;
        }
        writeln!(md, "\n![ingest](ingest.png)\n")?;
        plot_ingest(dir, t)?;
    } else {
        writeln!(md, "(not run: `dcm-bench ingest`)\n")?;
    }
    if let Some(t) = load(dir, "ingest_throughput.csv") {
        writeln!(
            md,
            "### Ingest throughput against team size\n\nA team of N stationary robots reporting every \
             directed link at 20 Hz (readings from the arena's reading model) through ingest's \
             per-reading path on one core: pairing with the pose histories, the data rule, the \
             per-link merger (`dcm_ingest::merge`); then the GP learning the merged samples one by \
             one (at the GP size the team's data reach: Q = budget from ~25 robots on). The loop learns for at most `ingest.learn_budget_ms` per \
             iteration; readings that arrive faster are merged per link, not dropped.\n"
        )?;
        writeln!(
            md,
            "| N | readings/s produced | pairing + rule + merge (readings/s) | headroom | GP samples/s | dropped by pairing |\n|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {}x | {} | {} % |",
                t.text(r, "n"),
                f(t.num(r, "demand_per_s"), 0),
                f(t.num(r, "path_per_s"), 0),
                f(t.num(r, "headroom"), 1),
                f(t.num(r, "gp_samples_per_s"), 0),
                f(100.0 * t.num(r, "dropped_share"), 3),
            )?;
        }
        writeln!(md)?;
    }

    // 3. QP.
    writeln!(md, "## 3. QP alone\n")?;
    if let Some(t) = &qp {
        writeln!(
            md,
            "`dcm_core::qp::solve` at `QpParams::default()` (the shipped scenario's settings: \
             tolerance 1e-7, 50 iterations, 20 ms) on the rows of realistic ticks of the \
             production planner (Q = 1000; rows rebuilt from its tree, checked against the step: \
             *mismatches* counts ticks whose row counts, outcome or controls differ, ticks where one \
             of the two solves hit clarabel's wall-clock time limit excepted): *solve* is \
             what the controller calls (pre-check: a row that cannot hold under the speed bound \
             sends it straight to the relaxed QP, *prechecked* ticks; otherwise the hard QP, then \
             the relaxed one after a certified infeasibility); *relaxed* is the recovery QP \
             alone; *hard* is `solve` on the ticks where the hard QP was feasible. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | variables | rows (coll. / obst. / conn.) | solve p50 | p99 | max | relaxed p50 | p99 | hard p50 | p99 | outcomes (solved / recovered / infeasible / timeout / numerical) | prechecked | mismatches |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} / {} / {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} / {} / {} | {} | {} |",
                t.text(r, "n"),
                t.text(r, "vars"),
                t.text(r, "rows_collision"),
                t.text(r, "rows_obstacle"),
                t.text(r, "rows_connectivity"),
                f(t.num(r, "solve_ms_p50"), 3),
                f(t.num(r, "solve_ms_p99"), 3),
                f(t.num(r, "solve_ms_max"), 3),
                f(t.num(r, "relaxed_ms_p50"), 3),
                f(t.num(r, "relaxed_ms_p99"), 3),
                f(t.num(r, "hard_ms_p50"), 3),
                f(t.num(r, "hard_ms_p99"), 3),
                t.text(r, "solved"),
                t.text(r, "recovered"),
                t.text(r, "infeasible"),
                t.text(r, "timeout"),
                t.text(r, "numerical"),
                t.text(r, "prechecked"),
                t.text(r, "row_mismatches"),
            )?;
        }
        writeln!(md)?;
    } else {
        writeln!(md, "(not run: `dcm-bench qp`)\n")?;
    }
    if let Some(t) = &qp_backends {
        writeln!(
            md,
            "Backends (`control.qp.solver`) on the same rows of the same ticks, microseconds: \
             *solve* as above, *relaxed* the recovery QP alone; outcomes solved / recovered / \
             infeasible / timeout / numerical, *differ* the ticks whose outcome is not \
             clarabel's; *max du* the largest max_i |u_i - u_i(clarabel)| (m/s) of `solve`, of \
             the relaxed QP and with the task's u_ref on the held ticks.\n"
        )?;
        writeln!(
            md,
            "| N | backend | solve p50 | p99 | max | relaxed p50 | p99 | outcomes | differ | relaxed outcomes | differ | max du | relaxed | task u_ref |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            let outs = |pre: &str| {
                ["solved", "recovered", "infeasible", "timeout", "numerical"]
                    .map(|k| t.text(r, &format!("{pre}{k}")))
                    .join(" / ")
            };
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                t.text(r, "n"),
                t.text(r, "solver"),
                f(t.num(r, "solve_us_p50"), 1),
                f(t.num(r, "solve_us_p99"), 1),
                f(t.num(r, "solve_us_max"), 1),
                f(t.num(r, "relaxed_us_p50"), 1),
                f(t.num(r, "relaxed_us_p99"), 1),
                outs(""),
                t.text(r, "outcome_diffs"),
                outs("relaxed_"),
                t.text(r, "relaxed_outcome_diffs"),
                t.text(r, "max_du"),
                t.text(r, "max_du_relaxed"),
                t.text(r, "max_du_task"),
            )?;
        }
        writeln!(md)?;
    }

    // 4. IPC.
    writeln!(md, "## 4. IPC between two processes\n")?;
    if ipc.is_none() && ipc_rt.is_none() {
        writeln!(md, "(not run: `dcm-bench ipc`)\n")?;
    } else {
        writeln!(
            md,
            "A `RobotStates` message ({} bytes) to a second process (this binary started as a \
             peer), a `WheelCommands` ({} bytes) back, through the dcm-msgs ports (`Outbox` / \
             `Latest`, the stack's QoS); the same sizes over UDP loopback in the same run, phases \
             alternating. Sender sleeps 1 ms between round trips; sender pinned to CPU 0, peer to \
             CPU 1. *spin*: receivers busy-poll; *block*: receivers sleep (iceoryx2: event \
             listener woken by `notify()` after `send()`; UDP: blocking `recv`). One-way hops from \
             CLOCK_MONOTONIC stamps. Microseconds.\n",
            crate::ipc::STATE_BYTES,
            crate::ipc::COMMAND_BYTES
        )?;
    }
    for (title, tab) in [
        ("default scheduling", &ipc),
        ("both processes SCHED_FIFO (`dcm-bench ipc --rt`)", &ipc_rt),
    ] {
        let Some(t) = tab else { continue };
        writeln!(md, "{title}:\n")?;
        writeln!(
            md,
            "| mode | hop p50 | p99 | p99.9 | max | back p50 | round trip p50 | p99 | p99.9 | max | samples | lost |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                t.text(r, "mode").replace(';', ","),
                f(t.num(r, "hop_us_p50"), 1),
                f(t.num(r, "hop_us_p99"), 1),
                f(t.num(r, "hop_us_p999"), 1),
                f(t.num(r, "hop_us_max"), 1),
                f(t.num(r, "hop_back_us_p50"), 1),
                f(t.num(r, "rtt_us_p50"), 1),
                f(t.num(r, "rtt_us_p99"), 1),
                f(t.num(r, "rtt_us_p999"), 1),
                f(t.num(r, "rtt_us_max"), 1),
                t.text(r, "rtt_us_n"),
                t.text(r, "lost"),
            )?;
        }
        writeln!(
            md,
            "\nCPUs busy outside the sender during the run (the peer, which spins in two modes, included): {}.\n",
            t.text(0, "others_cpus")
        )?;
    }

    // 5. End to end.
    writeln!(md, "## 5. End to end: telemetry in -> command out\n")?;
    if let Some(t) = &e2e {
        writeln!(
            md,
            "The three daemons (shipped site timing: bridge 50 Hz, controller 20 Hz, deadline \
             40 ms) on a private site; this process plays the robots on their UDP sockets \
             (protocol v2, the site's keys), each reporting at 20 Hz with its control point \
             standing still. Teams: N = 5 the shipped scenario, other N a random team with far \
             task places on the shipped world (N <= 20) or on the corridor world (N = 50, 100: \
             the shipped arena holds no connected random team of 100); the shipped method \
             parameters. Every Command echoes the low 8 bits of the sequence number of the \
             Telemetry its state came from (PROTOCOL.md 2.3); latency = receive time of the \
             first Command with a given echo - send time of that Telemetry (two loopback hops \
             included), so every robot is sampled at every N. Dropped and counted: echoes that \
             match none of the robot's last 32 Telemetry packets (unmatched), Commands without \
             an echo, re-sends of an echo already sampled; Stops received. Breakdown from the \
             same run's IPC stamps: *bridge in* until the bridge published the state with that \
             sequence number, *controller* until the controller published the command computed \
             from it (waiting for its next tick + the step), *bridge out* until the packet \
             arrived. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | samples | robots sampled | p50 | p99 | max | bridge in p50 | controller p50 | bridge out p50 | unmatched | no echo | stops | controller step p50 / max |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} |",
                t.text(r, "n"),
                t.text(r, "total_ms_n"),
                t.text(r, "robots_sampled"),
                f(t.num(r, "total_ms_p50"), 1),
                f(t.num(r, "total_ms_p99"), 1),
                f(t.num(r, "total_ms_max"), 1),
                f(t.num(r, "bridge_in_ms_p50"), 1),
                f(t.num(r, "controller_ms_p50"), 1),
                f(t.num(r, "bridge_out_ms_p50"), 1),
                t.text(r, "unmatched"),
                t.text(r, "no_echo"),
                t.text(r, "stops"),
                f(t.num(r, "step_p50_ms"), 2),
                f(t.num(r, "step_max_ms"), 2),
            )?;
        }
        writeln!(md)?;
    } else {
        writeln!(md, "(not run: `dcm-bench e2e`)\n")?;
    }

    // 6. Soak.
    writeln!(md, "## 6. Soak\n")?;
    if soak.is_empty() {
        writeln!(md, "(not run: `dcm-bench soak --minutes 30`)\n")?;
    } else {
        writeln!(
            md,
            "The full stack (ingest, controller, bridge, simulated fleet of 5) on a private copy \
             of the shipped site, new random task places every minute so the team keeps moving and \
             the GP keeps learning (budget {} points, LRU eviction once full). Step = \
             `ControllerStatus.last_step_us` of every tick (poll incl. the check of a new snapshot, \
             and `Tick::run`). RSS in MB (VmRSS; private = RssAnon; shared = RssShmem, the \
             snapshot pages the process has touched).\n",
            soak.iter().map(|m| m.gp_size).max().unwrap_or(0)
        )?;
        writeln!(
            md,
            "| minute | ticks | step p50 | p99 | max (ms) | stopped | deadline misses | GP | ingest RSS (private) | controller RSS (private) | bridge RSS | fleet RSS | stack CPUs | others CPUs | controller preemptions |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for m in &soak {
            let mb = |v: u64| f(v as f64 / 1024.0, 1);
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {} | {} | {} | {} |",
                m.minute,
                m.ticks,
                f(m.step.p50 * 1e-3, 2),
                f(m.step.p99 * 1e-3, 2),
                f(m.step.max * 1e-3, 2),
                m.stopped,
                m.deadline_misses,
                m.gp_size,
                mb(m.rss_kb[0]),
                mb(m.anon_kb[0]),
                mb(m.rss_kb[1]),
                mb(m.anon_kb[1]),
                mb(m.rss_kb[2]),
                mb(m.rss_kb[3]),
                f(m.stack_cpus, 2),
                f(m.others_cpus, 2),
                m.controller_preemptions,
            )?;
        }
        plot_soak(dir, &soak)?;
        writeln!(md, "\n![soak](soak.png)\n")?;
    }
    std::fs::write(dir.join("report.md"), &md)?;
    Ok(md)
}

fn step_table(md: &mut String, t: &Table) -> Result<()> {
    writeln!(
        md,
        "| N | Q | ticks | p50 | p99 | max | CPU p99 | own p50 / p99 / max | links p50 | tree p50 | QP p50 | other p50 | candidates | exact links | rounds | ranked per tick | ranking every candidate p50 (links) | rows p50 (links) | GFLOP/s | solved / recovered / stopped | others |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in 0..t.rows.len() {
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} | {} | {} | {} | {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {} / {} / {} | {} |",
            t.text(r, "n"),
            t.text(r, "q"),
            t.text(r, "total_ms_n"),
            f(t.num(r, "total_ms_p50"), 2),
            f(t.num(r, "total_ms_p99"), 2),
            f(t.num(r, "total_ms_max"), 2),
            f(t.num(r, "cpu_ms_p99"), 2),
            f(t.num(r, "own_ms_p50"), 2),
            f(t.num(r, "own_ms_p99"), 2),
            f(t.num(r, "own_ms_max"), 2),
            f(t.num(r, "links_ms_p50"), 2),
            f(t.num(r, "tree_ms_p50"), 3),
            f(t.num(r, "qp_ms_p50"), 2),
            f(t.num(r, "other_ms_p50"), 3),
            t.text(r, "candidates"),
            t.text(r, "exact_links"),
            t.text(r, "rounds"),
            t.text(r, "tick_ranked_links"),
            f(t.num(r, "ranking_ms_p50"), 2),
            t.text(r, "ranked_links"),
            f(t.num(r, "exact_ms_p50"), 2),
            t.text(r, "exact_timed_links"),
            t.text(r, "exact_gflops"),
            t.text(r, "solved"),
            t.text(r, "recovered"),
            t.text(r, "stopped"),
            t.text(r, "others_cpus"),
        )?;
    }
    Ok(())
}

/// The snapshot copy (`Tick::prepare`) per Q: median and max over the cells of that Q.
fn prepare_table(md: &mut String, t: &Table) -> Result<()> {
    let mut qs: Vec<f64> = (0..t.rows.len()).map(|r| t.num(r, "q")).collect();
    qs.sort_by(f64::total_cmp);
    qs.dedup();
    if qs.is_empty() {
        return Ok(());
    }
    writeln!(
        md,
        "Snapshot copy into the evaluation layout (`Tick::prepare` with a new identity, once per \
         snapshot, after publishing; {} copies per cell, all cells of a Q pooled: median of the \
         cells' medians, largest max). Milliseconds.\n",
        ctrl::PREPARES
    )?;
    writeln!(md, "| Q | prepare p50 | max |\n|---|---|---|")?;
    for q in qs {
        let rows: Vec<usize> = (0..t.rows.len()).filter(|&r| t.num(r, "q") == q).collect();
        let mut p50: Vec<f64> = rows.iter().map(|&r| t.num(r, "prepare_ms_p50")).collect();
        p50.sort_by(f64::total_cmp);
        let max = rows
            .iter()
            .map(|&r| t.num(r, "prepare_ms_max"))
            .fold(f64::NAN, f64::max);
        writeln!(
            md,
            "| {q} | {} | {} |",
            f(p50.get(p50.len() / 2).copied().unwrap_or(f64::NAN), 3),
            f(max, 3)
        )?;
    }
    writeln!(md)?;
    Ok(())
}

/// What bounds the production step at a target cell: the stage split, the amortized
/// ranking and the rows' evaluation of the tree.
fn bound_text(t: &Table, r: usize, n: usize, q: usize, lim: f64) -> String {
    let p99 = t.num(r, "total_ms_p99");
    let links = t.num(r, "exact_timed_links");
    let stages = [
        ("links", t.num(r, "links_ms_p50"), t.num(r, "links_ms_p99")),
        ("tree", t.num(r, "tree_ms_p50"), t.num(r, "tree_ms_p99")),
        ("QP", t.num(r, "qp_ms_p50"), t.num(r, "qp_ms_p99")),
        ("other", t.num(r, "other_ms_p50"), t.num(r, "other_ms_p99")),
    ];
    let top = stages
        .iter()
        .max_by(|a, b| a.2.total_cmp(&b.2))
        .map_or("-", |s| s.0);
    let split: Vec<String> = stages
        .iter()
        .map(|(k, a, b)| format!("{k} {} / {}", f(*a, 2), f(*b, 2)))
        .collect();
    let head = if p99 <= lim {
        format!(
            "**N = {n}, Q = {q}**: met, p99 {} ms <= {lim} ms ({}x margin).",
            f(p99, 2),
            f(lim / p99, 1)
        )
    } else {
        format!(
            "**N = {n}, Q = {q}**: missed, p99 {} ms > {lim} ms: {}x, {} ms over.",
            f(p99, 2),
            f(p99 / lim, 2),
            f(p99 - lim, 2)
        )
    };
    let ranked = t.num(r, "ranked_links");
    let per_link = t.num(r, "ranking_ms_p50") / ranked.max(1.0);
    format!(
        "{head} Stages p50 / p99 (ms): {}; the largest tail is *{top}*. The tick ranked {} \
         directed links afresh on average (of {} candidates' links; ranking them all takes {} ms \
         p50, re-timed, {} us per link); the rows' bound of the final tree, {} directed links, \
         takes {} ms p50 ({} us per link: the exact mean is O(Q), the subset variance \
         O(m^3)); {} directed links per tick were evaluated for rows ({} rounds).\n",
        split.join(", "),
        t.text(r, "tick_ranked_links"),
        t.text(r, "ranked_links"),
        f(t.num(r, "ranking_ms_p50"), 2),
        f(per_link * 1e3, 1),
        f(links, 0),
        f(t.num(r, "exact_ms_p50"), 2),
        f(t.num(r, "exact_ms_p50") / links.max(1.0) * 1e3, 1),
        t.text(r, "exact_links"),
        t.text(r, "rounds"),
    )
}

fn plot_step(dir: &Path, step: Option<&Table>, exact: Option<&Table>) -> Result<()> {
    let tables: Vec<(&str, &Table, bool)> = [
        ("production (Tick::run)", step, true),
        ("exact ranking (reference)", exact, false),
    ]
    .into_iter()
    .filter_map(|(name, t, prod)| t.map(|t| (name, t, prod)))
    .collect();
    let values = |t: &Table, key: &str| -> Vec<f64> {
        let mut v: Vec<f64> = (0..t.rows.len()).map(|r| t.num(r, key)).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let targets = || {
        TARGETS
            .iter()
            .map(|&(n, q, lim)| (lim, format!("{lim} ms (N={n}, Q={q})")))
            .collect::<Vec<_>>()
    };
    // Step vs N, one line per Q; and vs Q, one line per N.
    for (file, x_key, line_key, x_desc, line_name) in [
        ("step_vs_n.png", "n", "q", "team size N", "Q"),
        ("step_vs_q.png", "q", "n", "GP size Q", "N"),
    ] {
        let mut panels = vec![];
        for (name, t, _) in &tables {
            let mut series = vec![];
            for (k, lv) in values(t, line_key).iter().enumerate() {
                let rows: Vec<usize> = (0..t.rows.len())
                    .filter(|&r| t.num(r, line_key) == *lv)
                    .collect();
                for (stat, w) in [("total_ms_p50", 2u32), ("total_ms_p99", 1)] {
                    series.push(Series {
                        label: if w == 2 {
                            format!("{line_name} = {lv} (p50; p99 thin)")
                        } else {
                            String::new()
                        },
                        color: dcm_plot::color(k),
                        width: w,
                        points: rows
                            .iter()
                            .map(|&r| (t.num(r, x_key), t.num(r, stat)))
                            .collect(),
                    });
                }
            }
            panels.push(Panel {
                title: format!("step time, {name}"),
                x_desc: x_desc.into(),
                y_desc: "ms".into(),
                x_log: true,
                y_log: true,
                series,
                hlines: targets(),
            });
        }
        plot::figure(&dir.join(file), &panels, 2, (620, 460))?;
    }
    // Per stage vs N at Q = 1000 and 2000.
    let mut panels = vec![];
    for q in [1000.0, 2000.0] {
        for (name, t, prod) in &tables {
            let mut stages: Vec<(&str, &str)> = vec![
                ("links_ms_p50", "links (ranking + exact)"),
                ("tree_ms_p50", "weights + tree"),
                ("qp_ms_p50", "rows + QP"),
                ("other_ms_p50", "other"),
                ("total_ms_p50", "total"),
            ];
            if *prod {
                stages.push(("ranking_ms_p50", "ranking (re-timed)"));
                stages.push(("exact_ms_p50", "exact tree links (re-timed)"));
            }
            let rows: Vec<usize> = (0..t.rows.len()).filter(|&r| t.num(r, "q") == q).collect();
            if rows.is_empty() {
                continue;
            }
            let series = stages
                .iter()
                .enumerate()
                .map(|(k, (col, label))| Series {
                    label: (*label).to_string(),
                    color: dcm_plot::color(k),
                    width: 2,
                    points: rows
                        .iter()
                        .map(|&r| (t.num(r, "n"), t.num(r, col)))
                        .collect(),
                })
                .collect();
            panels.push(Panel {
                title: format!("median per stage, Q = {q}, {name}"),
                x_desc: "team size N".into(),
                y_desc: "ms".into(),
                x_log: true,
                y_log: true,
                series,
                hlines: vec![],
            });
        }
    }
    if !panels.is_empty() {
        plot::figure(&dir.join("step_stages.png"), &panels, 2, (620, 460))?;
    }
    Ok(())
}

fn plot_ingest(dir: &Path, t: &Table) -> Result<()> {
    let col = |c: &str| -> Vec<(f64, f64)> {
        (0..t.rows.len())
            .map(|r| (t.num(r, "q"), t.num(r, c)))
            .collect()
    };
    let panel = Panel {
        title: "GP ingest".into(),
        x_desc: "GP size Q".into(),
        y_desc: "ms".into(),
        x_log: true,
        y_log: true,
        series: vec![
            Series {
                label: "append + evict p50 (p99 thin)".into(),
                color: dcm_plot::color(0),
                width: 2,
                points: col("append_evict_ms_p50"),
            },
            Series {
                label: String::new(),
                color: dcm_plot::color(0),
                width: 1,
                points: col("append_evict_ms_p99"),
            },
            Series {
                label: "refactorise (faer llt) p50".into(),
                color: dcm_plot::color(1),
                width: 2,
                points: col("refactor_ms_p50"),
            },
            Series {
                label: "snapshot publish p50 (p99 thin)".into(),
                color: dcm_plot::color(2),
                width: 2,
                points: col("publish_ms_p50"),
            },
            Series {
                label: String::new(),
                color: dcm_plot::color(2),
                width: 1,
                points: col("publish_ms_p99"),
            },
            Series {
                label: "alpha refresh p50".into(),
                color: dcm_plot::color(3),
                width: 2,
                points: col("refresh_ms_p50"),
            },
        ],
        hlines: vec![(1.0, "1 ms".into())],
    };
    plot::figure(&dir.join("ingest.png"), &[panel], 1, (760, 480))
}

fn plot_soak(dir: &Path, soak: &[SoakMinute]) -> Result<()> {
    let x = |m: &SoakMinute| m.minute as f64;
    let step = Panel {
        title: "controller step per minute".into(),
        x_desc: "minute".into(),
        y_desc: "ms".into(),
        x_log: false,
        y_log: true,
        series: vec![
            Series {
                label: "p50".into(),
                color: dcm_plot::color(0),
                width: 2,
                points: soak.iter().map(|m| (x(m), m.step.p50 * 1e-3)).collect(),
            },
            Series {
                label: "p99".into(),
                color: dcm_plot::color(1),
                width: 2,
                points: soak.iter().map(|m| (x(m), m.step.p99 * 1e-3)).collect(),
            },
            Series {
                label: "max".into(),
                color: dcm_plot::color(2),
                width: 2,
                points: soak.iter().map(|m| (x(m), m.step.max * 1e-3)).collect(),
            },
        ],
        hlines: vec![(40.0, "deadline 40 ms".into())],
    };
    let gp = Panel {
        title: "GP size".into(),
        x_desc: "minute".into(),
        y_desc: "active points".into(),
        x_log: false,
        y_log: false,
        series: vec![Series {
            label: "Q".into(),
            color: dcm_plot::color(0),
            width: 2,
            points: soak.iter().map(|m| (x(m), m.gp_size as f64)).collect(),
        }],
        hlines: vec![],
    };
    let mut mem = vec![];
    for (k, p) in soak::PROCS.iter().enumerate() {
        mem.push(Series {
            label: format!("{} VmRSS (private thin)", p.trim_start_matches("dcm-")),
            color: dcm_plot::color(k),
            width: 2,
            points: soak
                .iter()
                .map(|m| (x(m), m.rss_kb[k] as f64 / 1024.0))
                .collect(),
        });
        mem.push(Series {
            label: String::new(),
            color: dcm_plot::color(k),
            width: 1,
            points: soak
                .iter()
                .map(|m| (x(m), m.anon_kb[k] as f64 / 1024.0))
                .collect(),
        });
    }
    let rss = Panel {
        title: "memory per process".into(),
        x_desc: "minute".into(),
        y_desc: "MB".into(),
        x_log: false,
        y_log: false,
        series: mem,
        hlines: vec![],
    };
    plot::figure(&dir.join("soak.png"), &[step, gp, rss], 3, (560, 420))
}
