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
        suite::e2e(&env, o, &[5, 20])?;
    }
    if on("step") {
        suite::step(&env, o, &sizes, &gp_sizes, true)?;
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

fn verdict(ok: bool) -> &'static str {
    if ok { "**met**" } else { "**missed**" }
}

/// Renders `report.md` and the plots from the tables in `dir`; returns the Markdown.
pub fn render(dir: &Path) -> Result<String> {
    let mut md = String::new();
    let machine = std::fs::read_to_string(dir.join("machine.txt")).unwrap_or_default();
    let step = load(dir, "step.csv");
    let prop = load(dir, "proposal.csv");
    let dense = load(dir, "dense.csv");
    let ing = load(dir, "ingest.csv");
    let qp = load(dir, "qp.csv");
    let ipc = load(dir, "ipc.csv");
    let ipc_rt = load(dir, "ipc-rt.csv");
    let e2e = load(dir, "e2e.csv");
    let quality = load(dir, "quality.csv");
    let soak = soak::read_csv(&dir.join("soak.csv")).unwrap_or_default();

    writeln!(md, "# dcm latency benchmarks\n")?;
    let mut lines = machine.lines();
    writeln!(
        md,
        "Machine: {}; {}.\n",
        lines.next().unwrap_or("unknown"),
        lines.next().unwrap_or("")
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
         what the work costs without preemption). The machine is shared: the column \
         *others* is how many CPUs other processes kept busy while a cell ran (0..2).\n"
    )?;

    // Targets.
    writeln!(md, "## Targets\n")?;
    writeln!(md, "| target | measured | verdict |\n|---|---|---|")?;
    for (n, q, lim) in [(20usize, 1000usize, 5.0f64), (100, 2000, 50.0)] {
        for (name, t) in [
            ("current `StepPlanner`", &step),
            (
                "change 1 alone: Level-3 exact evaluation, same planner",
                &dense,
            ),
            ("changes 1 + 2: exact only for the tree (prototype)", &prop),
        ] {
            if let Some(t) = t
                && let Some(r) = find(t, n, q)
            {
                let p99 = t.num(r, "total_ms_p99");
                let cpu = t.num(r, "cpu_ms_p99");
                writeln!(
                    md,
                    "| step N = {n}, Q = {q}: p99 <= {lim} ms ({name}) | p99 {} ms (CPU p99 {} ms), median {} ms | {} ({}) |",
                    f(p99, 2),
                    f(cpu, 2),
                    f(t.num(r, "total_ms_p50"), 2),
                    verdict(p99 <= lim),
                    if p99 <= lim {
                        format!("{}x margin", f(lim / p99, 1))
                    } else {
                        format!("{}x over", f(p99 / lim, 1))
                    }
                )?;
            }
        }
    }
    if let Some(t) = &ing
        && let Some(r) = (0..t.rows.len()).find(|&r| t.num(r, "q") == 1000.0)
    {
        let p99 = t.num(r, "append_evict_ms_p99");
        let sp = t.num(r, "speedup");
        writeln!(
            md,
            "| GP append + evict at Q = 1000: p99 <= 1 ms, >= 10x faster than refactorising | p99 {} ms, median {} ms; refactorising {} ms: {}x | {} |",
            f(p99, 3),
            f(t.num(r, "append_evict_ms_p50"), 3),
            f(t.num(r, "refactor_ms_p50"), 1),
            f(sp, 0),
            verdict(p99 <= 1.0 && sp >= 10.0)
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
        writeln!(
            md,
            "| soak: p99 step in the last minute within 1.2x of minute 1 | minute 1: {} ms, minute {}: {} ms ({}x) | {} |",
            f(first.step.p99 * 1e-3, 2),
            last.minute,
            f(last.step.p99 * 1e-3, 2),
            f(ratio, 2),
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

    // 1. Step.
    writeln!(md, "## 1. Controller step\n")?;
    if let Some(t) = &step {
        writeln!(
            md,
            "`dcm_controller::Tick::run` — the hard loop's whole per-tick core (states, measured graph, \
             u_ref, link evaluation of h and its gradient in place on the packed snapshot for **all** \
             N (N - 1) directed pairs, weights, MST, rows, clarabel QP, wheel mapping) — on a team \
             spread over the arena as in the sweep, moving by its own controls between ticks. GP: Q \
             readings of nearby pairs (each end within 0.5 m of where the robot is now, most samples \
             close to it). Milliseconds.\n"
        )?;
        step_table(&mut md, t)?;
        writeln!(md)?;
    } else {
        writeln!(md, "(not run: `dcm-bench step`)\n")?;
    }
    if let Some(t) = &dense {
        writeln!(
            md,
            "### 1a. Change 1 alone: the same `StepPlanner`, exact evaluation with Level-3 solves\n\n\
             Every pair still evaluated exactly (identical decisions), through faer's blocked \
             triangular solves on a column-major copy of the snapshot (`dcm_bench::proposal::DenseLinkModel`) \
             instead of `gp_view`'s packed loops. Milliseconds.\n"
        )?;
        step_table(&mut md, t)?;
        writeln!(md)?;
    }
    if let Some(t) = &prop {
        writeln!(
            md,
            "### 1b. Prototype of the recommended dcm-core change (`dcm_bench::proposal`)\n\n\
             Same teams, GPs and state sequences. Exact posterior (whole active set) only for the \
             2 (N - 1) directed tree links, batched through faer's blocked triangular solves on a \
             column-major copy of L (made once per snapshot: *load*); weights of the other \
             candidates (measured, previous tree, closer than 1.2 m) from a 16-point local GP; the \
             MST is recomputed while an exact class disagrees (*rounds*); a connectivity row that \
             cannot hold under the speed bound sends the QP straight to recovery (*prechecked*). \
             Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | Q | ticks | p50 | p99 | max | CPU p99 | weights p50 | exact p50 | tree p50 | QP p50 | candidates | exact links | rounds | corrected | prechecked | solved / recovered / stopped | load | others |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} | {} |",
                t.text(r, "n"),
                t.text(r, "q"),
                t.text(r, "total_ms_n"),
                f(t.num(r, "total_ms_p50"), 2),
                f(t.num(r, "total_ms_p99"), 2),
                f(t.num(r, "total_ms_max"), 2),
                f(t.num(r, "cpu_ms_p99"), 2),
                f(t.num(r, "weights_ms_p50"), 2),
                f(t.num(r, "exact_ms_p50"), 2),
                f(t.num(r, "tree_ms_p50"), 3),
                f(t.num(r, "qp_ms_p50"), 2),
                t.text(r, "candidates"),
                t.text(r, "exact_links"),
                t.text(r, "rounds"),
                t.text(r, "corrected"),
                t.text(r, "prechecked"),
                t.text(r, "solved"),
                t.text(r, "recovered"),
                t.text(r, "stopped"),
                f(t.num(r, "load_ms"), 1),
                t.text(r, "others_cpus"),
            )?;
        }
        writeln!(md)?;
    }
    if let Some(t) = &quality {
        writeln!(
            md,
            "How close the prototype's decisions are to the exact planner's (`StepPlanner` with \
             the exact h of every pair) on the same states (driven by the exact planner): trees \
             with the same edges, the share of the exact tree's edges the prototype also keeps, \
             directed tree links with exact h < 0 (each planner's own tree, both evaluated \
             exactly), and the largest difference of the controls.\n"
        )?;
        writeln!(
            md,
            "| N | Q | ticks | same tree | edge overlap | uncertified tree links / tick (exact / prototype) | max abs(du) (median over ticks) m/s |\n|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {}% | {} / {} | {} ({}) |",
                t.text(r, "n"),
                t.text(r, "q"),
                t.text(r, "ticks"),
                t.text(r, "same_tree"),
                f(100.0 * t.num(r, "edge_overlap"), 1),
                t.text(r, "uncertified_exact"),
                t.text(r, "uncertified_proposal"),
                t.text(r, "du_max"),
                t.text(r, "du_p50"),
            )?;
        }
        writeln!(md)?;
    }
    if step.is_some() {
        plot_step(dir, step.as_ref(), dense.as_ref(), prop.as_ref())?;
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
             *unpack*: the column-major copy the recommended change needs. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| Q | append+evict p50 | p99 | max | merge p50 | refresh p50 | refactorise p50 | p99 | speed-up | publish p50 | p99 | max | check p50 | unpack p50 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {}x | {} | {} | {} | {} | {} |",
                t.text(r, "q"),
                f(t.num(r, "append_evict_ms_p50"), 3),
                f(t.num(r, "append_evict_ms_p99"), 3),
                f(t.num(r, "append_evict_ms_max"), 3),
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

    // 3. QP.
    writeln!(md, "## 3. QP alone\n")?;
    if let Some(t) = &qp {
        writeln!(
            md,
            "`dcm_core::qp::solve` at `QpParams::default()` (the shipped scenario's settings: \
             tolerance 1e-7, 50 iterations, 20 ms) on the rows of realistic ticks (Q = 1000): *solve* \
             is what the controller calls (hard QP, then the relaxed one after a certified \
             infeasibility); *relaxed* is the recovery QP alone; *hard* is `solve` on the ticks \
             where the hard QP was feasible. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | variables | rows (coll. / obst. / conn.) | solve p50 | p99 | max | relaxed p50 | p99 | hard p50 | p99 | outcomes (solved / recovered / infeasible / timeout / numerical) |\n|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} / {} / {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} / {} / {} |",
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
            )?;
        }
        writeln!(md)?;
    } else {
        writeln!(md, "(not run: `dcm-bench qp`)\n")?;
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
             40 ms) on a private site; this process plays the robots on their UDP sockets. The \
             robots' control points stand still (so the model holds one point per directed link, \
             Q = N (N - 1)); one robot at a time turns its reported heading to +-0.7 rad about the \
             velocity the controller commands it, which flips the sign of its commanded turn; \
             latency = first Command packet with the new sign - the Telemetry that carried the new \
             heading (two loopback hops included). Breakdown from the same run's IPC stamps: \
             *bridge in* until the bridge published the state, *controller* until the controller \
             published the answer (waiting for its next tick + the step), *bridge out* until the \
             packet arrived. Milliseconds.\n"
        )?;
        writeln!(
            md,
            "| N | samples | p50 | p99 | max | bridge in p50 | controller p50 | bridge out p50 | usable robots | missed | controller step p50 / max |\n|---|---|---|---|---|---|---|---|---|---|---|"
        )?;
        for r in 0..t.rows.len() {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} |",
                t.text(r, "n"),
                t.text(r, "total_ms_n"),
                f(t.num(r, "total_ms_p50"), 1),
                f(t.num(r, "total_ms_p99"), 1),
                f(t.num(r, "total_ms_max"), 1),
                f(t.num(r, "bridge_in_ms_p50"), 1),
                f(t.num(r, "controller_ms_p50"), 1),
                f(t.num(r, "bridge_out_ms_p50"), 1),
                t.text(r, "usable"),
                t.text(r, "missed"),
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
        "| N | Q | placement | ticks | p50 | p99 | max | CPU p99 | links p50 | tree p50 | QP p50 | other p50 | solved / recovered / stopped | others |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for r in 0..t.rows.len() {
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} |",
            t.text(r, "n"),
            t.text(r, "q"),
            t.text(r, "placement").replace('_', " "),
            t.text(r, "total_ms_n"),
            f(t.num(r, "total_ms_p50"), 2),
            f(t.num(r, "total_ms_p99"), 2),
            f(t.num(r, "total_ms_max"), 2),
            f(t.num(r, "cpu_ms_p99"), 2),
            f(t.num(r, "links_ms_p50"), 2),
            f(t.num(r, "tree_ms_p50"), 3),
            f(t.num(r, "qp_ms_p50"), 2),
            f(t.num(r, "other_ms_p50"), 3),
            t.text(r, "solved"),
            t.text(r, "recovered"),
            t.text(r, "stopped"),
            t.text(r, "others_cpus"),
        )?;
    }
    Ok(())
}

fn plot_step(
    dir: &Path,
    step: Option<&Table>,
    dense: Option<&Table>,
    prop: Option<&Table>,
) -> Result<()> {
    let tables: Vec<(&str, &Table, &str)> = [
        ("current StepPlanner", step, "links_ms_p50"),
        (
            "change 1: Level-3 exact, same planner",
            dense,
            "links_ms_p50",
        ),
        ("changes 1+2: exact only for the tree", prop, "exact_ms_p50"),
    ]
    .into_iter()
    .filter_map(|(name, t, c)| t.map(|t| (name, t, c)))
    .collect();
    let values = |t: &Table, key: &str| -> Vec<f64> {
        let mut v: Vec<f64> = (0..t.rows.len()).map(|r| t.num(r, key)).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let targets = || {
        vec![
            (5.0, "5 ms (N=20, Q=1000)".to_string()),
            (50.0, "50 ms (N=100, Q=2000)".to_string()),
        ]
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
                        color: plot::color(k),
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
        plot::figure(&dir.join(file), &panels, 3, (620, 460))?;
    }
    // Per stage vs N at Q = 1000 and 2000.
    let mut panels = vec![];
    for q in [1000.0, 2000.0] {
        for (name, t, _) in &tables {
            let stages: &[(&str, &str)] = if !name.starts_with("changes 1+2") {
                &[
                    ("links_ms_p50", "links"),
                    ("tree_ms_p50", "weights + tree"),
                    ("qp_ms_p50", "rows + QP"),
                    ("other_ms_p50", "other"),
                    ("total_ms_p50", "total"),
                ]
            } else {
                &[
                    ("weights_ms_p50", "local-GP weights"),
                    ("exact_ms_p50", "exact tree links"),
                    ("tree_ms_p50", "MST rounds"),
                    ("qp_ms_p50", "rows + QP"),
                    ("total_ms_p50", "total"),
                ]
            };
            let rows: Vec<usize> = (0..t.rows.len()).filter(|&r| t.num(r, "q") == q).collect();
            if rows.is_empty() {
                continue;
            }
            let series = stages
                .iter()
                .enumerate()
                .map(|(k, (col, label))| Series {
                    label: (*label).to_string(),
                    color: plot::color(k),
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
        plot::figure(&dir.join("step_stages.png"), &panels, 3, (620, 460))?;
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
                color: plot::color(0),
                width: 2,
                points: col("append_evict_ms_p50"),
            },
            Series {
                label: String::new(),
                color: plot::color(0),
                width: 1,
                points: col("append_evict_ms_p99"),
            },
            Series {
                label: "refactorise (faer llt) p50".into(),
                color: plot::color(1),
                width: 2,
                points: col("refactor_ms_p50"),
            },
            Series {
                label: "snapshot publish p50 (p99 thin)".into(),
                color: plot::color(2),
                width: 2,
                points: col("publish_ms_p50"),
            },
            Series {
                label: String::new(),
                color: plot::color(2),
                width: 1,
                points: col("publish_ms_p99"),
            },
            Series {
                label: "alpha refresh p50".into(),
                color: plot::color(3),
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
                color: plot::color(0),
                width: 2,
                points: soak.iter().map(|m| (x(m), m.step.p50 * 1e-3)).collect(),
            },
            Series {
                label: "p99".into(),
                color: plot::color(1),
                width: 2,
                points: soak.iter().map(|m| (x(m), m.step.p99 * 1e-3)).collect(),
            },
            Series {
                label: "max".into(),
                color: plot::color(2),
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
            color: plot::color(0),
            width: 2,
            points: soak.iter().map(|m| (x(m), m.gp_size as f64)).collect(),
        }],
        hlines: vec![],
    };
    let mut mem = vec![];
    for (k, p) in soak::PROCS.iter().enumerate() {
        mem.push(Series {
            label: format!("{} VmRSS (private thin)", p.trim_start_matches("dcm-")),
            color: plot::color(k),
            width: 2,
            points: soak
                .iter()
                .map(|m| (x(m), m.rss_kb[k] as f64 / 1024.0))
                .collect(),
        });
        mem.push(Series {
            label: String::new(),
            color: plot::color(k),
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
