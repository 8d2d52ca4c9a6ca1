//! `dcm-stack run`: the README's main command. Starts `dcm-monitor` (the recording `run.mcap`
//! and the live view), `dcm-ingest`, `dcm-controller`, `dcm-bridge` and `dcm-fleet` as
//! separate processes (binaries next to this one), runs the
//! site's scenario on the simulated fleet over the real dataset, prints progress once a second,
//! and at the end (or on Ctrl-C) stops everything with SIGTERM in a safe order (controller
//! first, so the bridge stops the robots; then bridge, ingest, fleet, monitor), then writes
//! `summary.md`, the fleet's ground-truth `truth.csv` and plots into the output folder.

mod report;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use dcm_config::Site;
use dcm_daemon::process::{self, Proc, STOP_ORDER};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "dcm-stack",
    about = "Run the whole dcm stack on the simulated fleet"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start the five processes, run, stop, report.
    Run {
        /// Site file.
        #[arg(long, default_value = "config/site.toml")]
        site: PathBuf,
        /// Run time (s); 0 runs until Ctrl-C.
        #[arg(long, default_value_t = 40.0)]
        duration_s: f64,
        /// Output folder.
        #[arg(long, default_value = "results/stack")]
        out: PathBuf,
        /// Keep ingest's learned samples from earlier runs (default: start from no data).
        #[arg(long)]
        keep_state: bool,
        /// Simulated packet loss probability (each direction).
        #[arg(long, default_value_t = 0.0)]
        loss: f64,
        /// Simulated one-way delay (ms).
        #[arg(long, default_value_t = 0)]
        delay_ms: u64,
        /// Do not start `dcm-monitor` (no recording): at 100 robots the recorder needs about
        /// half a core, which the fleet simulator needs on a 2-core machine.
        #[arg(long)]
        no_record: bool,
        /// Which interpolation of the world's survey the simulated robots read (`dcm-fleet
        /// --truth`): `smooth` (the default: the smooth field plus the survey's residual
        /// noise) or `nearest` (the value of the nearest survey sample, noiseless). The
        /// report judges the run by both.
        #[arg(long, default_value = "smooth", value_parser = ["smooth", "nearest"])]
        truth: String,
    },
    /// Change the task places of a running controller (publishes `TaskPlaces` on the site's
    /// iceoryx2 prefix). The controller applies them all-or-nothing: one finite place per robot.
    SetTasks {
        /// Site file (for the IPC prefix and the team size).
        #[arg(long, default_value = "config/site.toml")]
        site: PathBuf,
        /// The places, `x,y` per robot in id order, separated by `;` (e.g. "-3.9,3.9;-3.0,3.95;...").
        #[arg(long)]
        goals: String,
    },
}

/// How long `set-tasks` waits for another writer of the task places to finish.
const SET_TASKS_WAIT: Duration = Duration::from_secs(3);
/// The retry behind [`SET_TASKS_WAIT`]: 60 attempts 50 ms apart.
const SET_TASKS_RETRY: dcm_msgs::ports::Retry = dcm_msgs::ports::Retry {
    attempts: 60,
    delay: Duration::from_millis(50),
};

fn set_tasks(site: &Path, goals: &str) -> Result<()> {
    use dcm_msgs::ports::DcmNode;
    use dcm_msgs::types::{Message, TaskPlaces};
    let s = Site::load(site).with_context(|| format!("site {}", site.display()))?;
    let mut places = vec![];
    for (k, g) in goals
        .split(';')
        .filter(|g| !g.trim().is_empty())
        .enumerate()
    {
        let v: Vec<f64> = g
            .split(',')
            .map(|c| c.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("place {k}: `{g}` is not `x,y`"))?;
        if v.len() != 2 || !v.iter().all(|c| c.is_finite()) {
            bail!("place {k}: `{g}` is not two finite numbers `x,y`");
        }
        places.push([v[0], v[1]]);
    }
    if places.len() != s.config.robots.len() {
        bail!(
            "{} places given, the site has {} robots",
            places.len(),
            s.config.robots.len()
        );
    }
    let prefix = &s.config.ipc_prefix;
    // The task places service is single-writer: while another set-tasks is still up (each stays
    // half a second), wait for it up to SET_TASKS_WAIT, then give up naming it.
    let node = DcmNode::new("dcm-set-tasks", prefix)?.with_retry(SET_TASKS_RETRY);
    let mut out = node.outbox::<TaskPlaces>().map_err(|e| match e {
        e @ dcm_msgs::MsgError::WriterTaken { .. } => anyhow::anyhow!(
            "another process is publishing task places on prefix {prefix:?} (another set-tasks?), \
             still after {} s: {e}",
            SET_TASKS_WAIT.as_secs_f64()
        ),
        e => anyhow::Error::new(e).context(format!("opening the task places of prefix {prefix:?}")),
    })?;
    out.publish_in_place(|m: &mut TaskPlaces| {
        m.clear();
        for p in &places {
            m.push(*p)?;
        }
        m.validate()
    })?;
    // Stay up briefly so the controller's next ticks pick the sample up (history 1).
    for _ in 0..25 {
        out.update_connections()?;
        std::thread::sleep(Duration::from_millis(20));
    }
    println!(
        "published {} task places on prefix `{}`",
        places.len(),
        prefix
    );
    Ok(())
}

/// The folder of this launcher, where the daemons' binaries are built too.
fn bin_dir() -> Result<PathBuf> {
    process::exe_dir().context("locating dcm-stack")
}

/// The daemons this launcher starts.
const PROCESSES: [&str; 5] = [
    "dcm-monitor",
    "dcm-ingest",
    "dcm-controller",
    "dcm-bridge",
    "dcm-fleet",
];

/// Builds the five binaries with the profile this launcher was built with (a no-op when they
/// are up to date), so `cargo run -p dcm-stack -- run` is the only command a user needs.
fn build_siblings() -> Result<()> {
    let dir = bin_dir()?;
    let release = dir.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.arg("build");
    if release {
        cmd.arg("--release");
    }
    for p in PROCESSES {
        cmd.args(["-p", p]);
    }
    let st = cmd
        .status()
        .context("running cargo build for the daemons")?;
    if !st.success() {
        bail!("building the daemons failed ({st})");
    }
    Ok(())
}

fn spawn(name: &'static str, args: &[String], logs: &Path) -> Result<Proc> {
    Ok(process::spawn(&bin_dir()?, name, args, logs)?)
}

fn main() -> Result<()> {
    let (site, duration_s, out, keep_state, loss, delay_ms, no_record, truth) =
        match Cli::parse().cmd {
            Cmd::Run {
                site,
                duration_s,
                out,
                keep_state,
                loss,
                delay_ms,
                no_record,
                truth,
            } => (
                site, duration_s, out, keep_state, loss, delay_ms, no_record, truth,
            ),
            Cmd::SetTasks { site, goals } => return set_tasks(&site, &goals),
        };
    let s = Site::load(&site).with_context(|| format!("site {}", site.display()))?;
    if PROCESSES
        .iter()
        .any(|p| bin_dir().map(|d| !d.join(p).exists()).unwrap_or(true))
        || std::env::var_os("CARGO").is_some()
    {
        build_siblings()?;
    }
    let site_abs = std::fs::canonicalize(&site)?;
    std::fs::create_dir_all(&out)?;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs)?;
    let fleet_dir = out.join("fleet");
    if !keep_state && s.config.state_dir.exists() {
        std::fs::remove_dir_all(&s.config.state_dir)
            .with_context(|| format!("clearing {}", s.config.state_dir.display()))?;
    }
    // Protocol v2: a key for every robot of the simulated fleet (kept if already there), in
    // the site's key folder (default <state_dir>/keys), mode 0600; bridge and fleet load them.
    let key_dir = dcm_keys::site_key_dir(&s);
    let ids: Vec<u16> = s.config.robots.iter().map(|r| r.id).collect();
    let fresh = dcm_keys::provision(&key_dir, &ids, false)
        .with_context(|| format!("generating the fleet's keys in {}", key_dir.display()))?;
    if !fresh.is_empty() {
        println!(
            "dcm-stack: generated {} robot key(s) in {}",
            fresh.len(),
            key_dir.display()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop))?;

    let site_arg = vec!["--site".to_string(), site_abs.display().to_string()];
    let first = s.config.robots.first().context("no robots")?;
    let mut fleet_args = vec![
        "--base".into(),
        s.config.bridge.listen.to_string(),
        "--scenario".into(),
        s.config.scenario.display().to_string(),
        "--world".into(),
        s.config.world.display().to_string(),
        "--bind-ip".into(),
        first.addr.ip().to_string(),
        "--base-port".into(),
        first.addr.port().to_string(),
        "--record".into(),
        fleet_dir.display().to_string(),
        "--timeout-ms".into(),
        "250".into(),
        "--key-dir".into(),
        key_dir.display().to_string(),
        "--truth".into(),
        truth,
    ];
    if loss > 0.0 {
        fleet_args.extend(["--loss".into(), loss.to_string()]);
    }
    if delay_ms > 0 {
        fleet_args.extend(["--delay-ms".into(), delay_ms.to_string()]);
    }
    println!(
        "dcm-stack: site {} ({} robots), output {}",
        s.config.name,
        s.config.robots.len(),
        out.display()
    );
    // The simulated link's delay (each way) and its losses make commands act later than the
    // site's `controller.command_latency_ms` says: the controller's safety rows account for
    // the delay and, with losses, two more periods on an old command (two losses in a row;
    // a longer burst is bounded only by the commands' validity).
    let mut controller_args = site_arg.clone();
    if delay_ms > 0 || loss > 0.0 {
        let period_ms = (1000.0 / s.config.controller.rate_hz).ceil() as u64;
        let lossy = if loss > 0.0 { 2 * period_ms } else { 0 };
        let latency = s.config.controller.command_latency_ms + delay_ms + lossy;
        controller_args.extend(["--command-latency-ms".into(), latency.to_string()]);
        println!("dcm-stack: the controller accounts for {latency} ms of command latency");
    }
    // The monitor first, so its recording starts before the first message; it only
    // subscribes (docs/ARCHITECTURE.md).
    let mcap = out.join("run.mcap");
    let mut monitor_args = site_arg.clone();
    monitor_args.extend(["--mcap".into(), mcap.display().to_string()]);
    let mut procs = Vec::with_capacity(5);
    if !no_record {
        procs.push(spawn("dcm-monitor", &monitor_args, &logs)?);
    }
    procs.push(spawn("dcm-ingest", &site_arg, &logs)?);
    procs.push(spawn("dcm-controller", &controller_args, &logs)?);
    procs.push(spawn("dcm-bridge", &site_arg, &logs)?);
    procs.push(spawn("dcm-fleet", &fleet_args, &logs)?);
    let goals = s.scenario.goals();
    let t0 = Instant::now();
    let mut failed = None;
    while !stop.load(Ordering::Relaxed)
        && (duration_s <= 0.0 || t0.elapsed().as_secs_f64() < duration_s)
    {
        std::thread::sleep(Duration::from_secs(1));
        for p in procs.iter_mut() {
            if let Ok(Some(st)) = p.child.try_wait() {
                failed = Some(format!(
                    "{} exited early with {st}; see {}/{}.log",
                    p.name,
                    logs.display(),
                    p.name
                ));
            }
        }
        if failed.is_some() {
            break;
        }
        if let Some(line) = report::progress_line(&fleet_dir.join("truth.csv"), &goals) {
            println!("[{:5.1}s] {line}", t0.elapsed().as_secs_f64());
        }
    }
    // Safe order: the controller first (the bridge then stops every robot), then the bridge
    // (it sends Stop to every robot on SIGTERM), ingest, and the fleet last.
    let mut codes = vec![];
    for name in STOP_ORDER {
        if let Some(p) = procs.iter_mut().find(|p| p.name == name) {
            if name == "dcm-bridge" {
                std::thread::sleep(Duration::from_millis(400));
            }
            match p.terminate(Duration::from_secs(10)) {
                Ok(c) => codes.push((name, c)),
                Err(e) => {
                    codes.push((name, -1));
                    eprintln!("{e:#}");
                }
            }
        }
    }
    for (n, c) in &codes {
        println!("{n} exited with {c}");
    }
    let summary = report::write(&fleet_dir.join("truth.csv"), &s, &out)?;
    println!("{summary}");
    if !no_record && let Ok(md) = std::fs::metadata(&mcap) {
        println!(
            "recording: {} ({:.1} MB; open it in the Foxglove app with the layout \
             config/foxglove-layout.json)",
            mcap.display(),
            md.len() as f64 / 1e6
        );
    }
    println!("wrote {}", out.display());
    if let Some(f) = failed {
        bail!(f);
    }
    if codes.iter().any(|(_, c)| *c != 0) {
        bail!("a process did not exit cleanly");
    }
    Ok(())
}
