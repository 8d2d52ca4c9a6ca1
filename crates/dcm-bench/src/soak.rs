//! Benchmark 6: the soak — the full stack (`dcm-ingest`, `dcm-controller`, `dcm-bridge` and
//! the simulated fleet `dcm-fleet`, started as `dcm-stack run` starts them, on a private site)
//! for many minutes with data accumulating. To keep the team moving (and the GP learning new
//! places until its budget is full and it evicts), this process publishes new task places
//! (random free points) every `retask_s` through `dcm/tasks`, as an operator would.
//!
//! Per minute: the controller's step time (`ControllerStatus.last_step_us`: from the start of
//! the tick through the step — poll, model check, Tick::run — every tick), its p50 / p99 / max;
//! outcomes; the GP size of the newest snapshot; VmRSS / RssAnon / RssShmem of every process
//! (/proc/<pid>/status). Rows are appended to `soak.csv` as each minute ends, so an
//! interrupted soak keeps what it measured.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{ControllerStatus, ModelSnapshot, StepOutcome, TaskPlaces};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::scene::{self, Env};
use crate::stack::{self, PrivateSite};
use crate::stats::Summary;

/// The processes whose memory is recorded, in column order.
pub const PROCS: [&str; 4] = ["dcm-ingest", "dcm-controller", "dcm-bridge", "dcm-fleet"];

/// One minute of the soak.
#[derive(Debug, Clone, Default)]
pub struct SoakMinute {
    /// Minute index (0 = the first minute).
    pub minute: usize,
    /// Ticks seen.
    pub ticks: usize,
    /// Step time (us).
    pub step: Summary,
    /// Ticks that sent commands / stopped.
    pub normal: usize,
    /// Ticks that stopped the team (fallback or no input).
    pub stopped: usize,
    /// Deadline misses in this minute.
    pub deadline_misses: u64,
    /// GP points at the end of the minute.
    pub gp_size: usize,
    /// Samples ingest has seen since start.
    pub samples_total: u64,
    /// VmRSS (kB) at the end of the minute, per process of [`PROCS`].
    pub rss_kb: [u64; 4],
    /// RssAnon (kB).
    pub anon_kb: [u64; 4],
    /// RssShmem (kB).
    pub shmem_kb: [u64; 4],
    /// CPUs' worth of work of processes outside the stack and this monitor in this minute.
    pub others_cpus: f64,
    /// CPUs' worth of work of the stack's processes in this minute.
    pub stack_cpus: f64,
    /// Involuntary context switches of the controller's main thread (the loop) in this
    /// minute: how often it was preempted.
    pub controller_preemptions: u64,
}

impl SoakMinute {
    /// The CSV header.
    pub fn csv_header() -> String {
        let mut h = String::from(
            "minute,ticks,step_p50_us,step_p99_us,step_max_us,normal,stopped,deadline_misses,gp_size,samples_total",
        );
        for kind in ["rss", "anon", "shmem"] {
            for p in PROCS {
                h.push_str(&format!(",{}_{kind}_kb", p.trim_start_matches("dcm-")));
            }
        }
        h.push_str(",others_cpus,stack_cpus,controller_preemptions");
        h
    }

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        let mut r = format!(
            "{},{},{:.0},{:.0},{:.0},{},{},{},{},{}",
            self.minute,
            self.ticks,
            self.step.p50,
            self.step.p99,
            self.step.max,
            self.normal,
            self.stopped,
            self.deadline_misses,
            self.gp_size,
            self.samples_total
        );
        for v in self
            .rss_kb
            .iter()
            .chain(&self.anon_kb)
            .chain(&self.shmem_kb)
        {
            r.push_str(&format!(",{v}"));
        }
        r.push_str(&format!(
            ",{:.2},{:.2},{}",
            self.others_cpus, self.stack_cpus, self.controller_preemptions
        ));
        r
    }

    /// Parses a row written by [`SoakMinute::csv_row`].
    pub fn parse(line: &str) -> Option<SoakMinute> {
        let f: Vec<f64> = line
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()?;
        if f.len() < 22 {
            return None;
        }
        let arr = |o: usize| {
            [
                f[o] as u64,
                f[o + 1] as u64,
                f[o + 2] as u64,
                f[o + 3] as u64,
            ]
        };
        Some(SoakMinute {
            minute: f[0] as usize,
            ticks: f[1] as usize,
            step: Summary {
                n: f[1] as usize,
                p50: f[2],
                p99: f[3],
                max: f[4],
                ..Summary::default()
            },
            normal: f[5] as usize,
            stopped: f[6] as usize,
            deadline_misses: f[7] as u64,
            gp_size: f[8] as usize,
            samples_total: f[9] as u64,
            rss_kb: arr(10),
            anon_kb: arr(14),
            shmem_kb: arr(18),
            others_cpus: f.get(22).copied().unwrap_or(f64::NAN),
            stack_cpus: f.get(23).copied().unwrap_or(f64::NAN),
            controller_preemptions: f.get(24).map_or(0, |v| *v as u64),
        })
    }
}

/// Reads a `soak.csv`.
pub fn read_csv(path: &Path) -> Result<Vec<SoakMinute>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text.lines().skip(1).filter_map(SoakMinute::parse).collect())
}

/// Settings of a soak.
#[derive(Debug, Clone)]
pub struct SoakParams {
    /// Length (minutes).
    pub minutes: usize,
    /// New task places this often (s).
    pub retask_s: f64,
    /// Output folder (`soak.csv`, the run's site and logs under `run/`).
    pub out: PathBuf,
}

/// Runs the soak; calls `on_minute` after each minute.
pub fn run(
    env: &Env,
    p: &SoakParams,
    mut on_minute: impl FnMut(&SoakMinute),
) -> Result<Vec<SoakMinute>> {
    std::fs::create_dir_all(&p.out)?;
    let shipped = Env::load_from(
        &dcm_world::default_world_dir(),
        &scene::config_dir().join("paper-5.toml"),
    )?;
    let robots = shipped.scenario.robots.clone();
    let site = PrivateSite::write(
        &p.out.join("run"),
        "dcm-bench-soak",
        &shipped.world_dir,
        &env.scenario,
        &robots,
    )?;
    let mut procs = stack::spawn_base(&site)?;
    procs.push(stack::spawn_fleet(&site)?);
    let result = monitor(env, &site, &mut procs, p, &mut on_minute);
    let codes = stack::stop_all(&mut procs);
    for (name, c) in &codes {
        if *c != 0 {
            eprintln!("soak: {name} exited with {c}");
        }
    }
    result
}

fn monitor(
    env: &Env,
    site: &PrivateSite,
    procs: &mut [stack::Proc],
    p: &SoakParams,
    on_minute: &mut dyn FnMut(&SoakMinute),
) -> Result<Vec<SoakMinute>> {
    let node = DcmNode::new("dcm-bench-soak", &site.prefix)?;
    let mut status = node.inbox::<ControllerStatus>()?;
    let mut model = node.latest::<ModelSnapshot>()?;
    let mut tasks = node.outbox::<TaskPlaces>()?;
    let csv_path = p.out.join("soak.csv");
    let mut csv = std::fs::File::create(&csv_path)?;
    writeln!(csv, "{}", SoakMinute::csv_header())?;
    let n = site.robots.len();
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let pids: Vec<Option<u32>> = PROCS
        .iter()
        .map(|name| procs.iter().find(|q| q.name == *name).map(|q| q.pid()))
        .collect();
    let t0 = Instant::now();
    let mut next_retask = t0 + Duration::from_secs_f64(p.retask_s);
    let mut minute_end = t0 + Duration::from_secs(60);
    let mut cur = SoakMinute::default();
    let mut steps: Vec<f64> = vec![];
    let mut last_misses: Option<u64> = None;
    let mut out = vec![];
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let stack_jiffies = |pids: &[Option<u32>]| -> u64 {
        pids.iter()
            .flatten()
            .filter_map(|&pid| crate::machine::proc_jiffies(pid))
            .sum()
    };
    let mut cpu_mark = crate::machine::CpuSnapshot::now();
    let mut jiffies_mark = stack_jiffies(&pids);
    let preemptions = |pid: Option<u32>| -> u64 {
        pid.and_then(|p| std::fs::read_to_string(format!("/proc/{p}/task/{p}/status")).ok())
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("nonvoluntary_ctxt_switches:"))
                    .and_then(|l| l.split_whitespace().nth(1))
                    .and_then(|v| v.parse().ok())
            })
            .unwrap_or(0)
    };
    let mut preempt_mark = preemptions(pids[1]);
    while out.len() < p.minutes {
        std::thread::sleep(Duration::from_millis(10));
        for q in procs.iter_mut() {
            if let Ok(Some(st)) = q.child.try_wait() {
                bail!(
                    "{} exited early with {st} after {:.0} s (logs in {})",
                    q.name,
                    t0.elapsed().as_secs_f64(),
                    site.dir.join("logs").display()
                );
            }
        }
        status.drain(64, |s| {
            steps.push(f64::from(s.last_step_us));
            match s.outcome() {
                Ok(StepOutcome::Solved | StepOutcome::Recovered) => cur.normal += 1,
                _ => cur.stopped += 1,
            }
            if let Some(m) = last_misses {
                cur.deadline_misses += s.deadline_misses.saturating_sub(m);
            }
            last_misses = Some(s.deadline_misses);
        })?;
        if model.poll()?
            && let Some(m) = model.get()
        {
            cur.gp_size = m.q().unwrap_or(0);
            cur.samples_total = m.samples_total;
        }
        let now = Instant::now();
        if now >= next_retask {
            let goals: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    let g = scene::free_point(env, &mut rng);
                    [g.x, g.y]
                })
                .collect();
            tasks.publish_in_place(|m| {
                for g in &goals {
                    m.push(*g)?;
                }
                Ok(())
            })?;
            next_retask += Duration::from_secs_f64(p.retask_s);
        }
        if now >= minute_end {
            cur.minute = out.len();
            cur.ticks = steps.len();
            cur.step = Summary::of(&steps);
            for (k, pid) in pids.iter().enumerate() {
                if let Some((rss, anon, shm)) = pid.and_then(stack::rss_kb) {
                    cur.rss_kb[k] = rss;
                    cur.anon_kb[k] = anon;
                    cur.shmem_kb[k] = shm;
                }
            }
            let cpu_now = crate::machine::CpuSnapshot::now();
            let j = stack_jiffies(&pids);
            let dj = j.saturating_sub(jiffies_mark);
            cur.others_cpus = cpu_mark.others_excluding(&cpu_now, dj, cores);
            cur.stack_cpus = cpu_mark.others_since(&cpu_now, cores) - cur.others_cpus;
            cpu_mark = cpu_now;
            jiffies_mark = j;
            let pre = preemptions(pids[1]);
            cur.controller_preemptions = pre.saturating_sub(preempt_mark);
            preempt_mark = pre;
            writeln!(csv, "{}", cur.csv_row())?;
            csv.flush()?;
            on_minute(&cur);
            let gp = cur.gp_size;
            let samples = cur.samples_total;
            out.push(std::mem::take(&mut cur));
            cur.gp_size = gp;
            cur.samples_total = samples;
            steps.clear();
            minute_end += Duration::from_secs(60);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_row_round_trip() {
        let m = SoakMinute {
            minute: 3,
            ticks: 1200,
            step: Summary {
                n: 1200,
                p50: 5000.0,
                p99: 9000.0,
                max: 12000.0,
                ..Summary::default()
            },
            normal: 1190,
            stopped: 10,
            deadline_misses: 2,
            gp_size: 1000,
            samples_total: 99,
            rss_kb: [1, 2, 3, 4],
            anon_kb: [5, 6, 7, 8],
            shmem_kb: [9, 10, 11, 12],
            others_cpus: 0.5,
            stack_cpus: 1.25,
            controller_preemptions: 17,
        };
        assert_eq!(SoakMinute::csv_header().split(',').count(), 25);
        let p = SoakMinute::parse(&m.csv_row()).unwrap();
        assert_eq!(p.csv_row(), m.csv_row());
        assert_eq!(p.rss_kb, m.rss_kb);
        assert_eq!(p.shmem_kb, m.shmem_kb);
        assert_eq!(p.others_cpus, 0.5);
        assert_eq!(p.stack_cpus, 1.25);
        assert_eq!(p.controller_preemptions, 17);
    }
}
