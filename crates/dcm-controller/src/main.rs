//! `dcm-controller`: the hard loop of the dcm base station (see the library docs).
//!
//! ```text
//! dcm-controller --site config/site.toml          # run
//! dcm-controller --site config/site.toml --check-config
//! ```
//!
//! SIGTERM / SIGINT: publish `ShutdownStop` a few times and exit 0. SIGHUP: reload the task
//! places and `task.gain` from the site's scenario (other changes are logged as needing a
//! restart). systemd: `READY=1` once the ports are up and the map is loaded, `WATCHDOG=1`
//! from the loop, `STOPPING=1` at shutdown.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use dcm_config::Site;
use dcm_controller::daemon::SHUTDOWN_REPEATS;
use dcm_controller::logger::spawn_logger;
use dcm_controller::reload::spawn_reloader;
use dcm_controller::{Controller, ControllerSetup};
use dcm_daemon::{DaemonLifecycle, Lifecycle};
use dcm_world::OccupancyMap;

/// The dcm controller: fixed-rate DCM / MCCST control of a Khepera IV team over iceoryx2.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The site file.
    #[arg(long, default_value = "config/site.toml")]
    site: PathBuf,
    /// Load and check the site, the scenario and the map, print a summary and exit.
    #[arg(long)]
    check_config: bool,
    /// Overrides the site's `controller.command_latency_ms` (the worst-case delay from a
    /// command's publication to the wheels, which the safety rows account for): for a link
    /// measured slower than the site says, e.g. `dcm-stack run --delay-ms`.
    #[arg(long)]
    command_latency_ms: Option<u64>,
}

/// Loads the site and the map (only the map of the world folder is needed: a real site has
/// no RSSI dataset) and builds the setup.
fn load(path: &Path) -> Result<(Site, ControllerSetup)> {
    let site = Site::load(path).with_context(|| format!("loading site {}", path.display()))?;
    // The one validator's world half: the starts and task places on the map and, with a
    // dataset, the starts' connectivity (dcm-ingest and dcm-fleet run the same check).
    site.validate_world(dcm_world::scenario::check_world_dir)
        .with_context(|| format!("checking site {}", path.display()))?;
    let world = &site.config.world;
    let map = OccupancyMap::load_dir(world)
        .with_context(|| format!("loading the map of {}", world.display()))?;
    let setup = ControllerSetup::from_site(&site, &map)
        .with_context(|| format!("checking site {}", path.display()))?;
    Ok((site, setup))
}

fn run(args: &Args) -> Result<()> {
    let (site, mut setup) = load(&args.site)?;
    if let Some(ms) = args.command_latency_ms {
        if ms > dcm_config::bounds::MAX_COMMAND_MS {
            anyhow::bail!(
                "--command-latency-ms {ms} exceeds the bound {}",
                dcm_config::bounds::MAX_COMMAND_MS
            );
        }
        setup.timing.command_latency_ns = ms * 1_000_000;
    }
    if args.check_config {
        println!("{}: ok: {}", args.site.display(), setup.describe());
        return Ok(());
    }
    let mut life = DaemonLifecycle::install().context("installing signal handlers")?;
    let (log, log_thread) = spawn_logger()?;
    let (reload_rx, reload_thread) =
        spawn_reloader(args.site.clone(), site.clone(), life.signals().clone())?;
    let prefix = &site.config.ipc_prefix;
    let mut controller = Controller::new(&setup, prefix, log, Some(reload_rx))
        .with_context(|| format!("opening the iceoryx2 ports of stack {prefix:?}"))?;
    tracing::info!(
        "site {} ({}): ports of stack {prefix:?} are up",
        site.config.name,
        args.site.display()
    );
    // The loop runs on this thread; the logging and reload threads stay normal.
    let cc = &site.config.controller;
    let rt = dcm_controller::realtime::apply(cc.realtime_priority, cc.lock_memory);
    match rt.fifo {
        Some(Ok(p)) => tracing::info!("loop thread at SCHED_FIFO priority {p}"),
        Some(Err(e)) => tracing::warn!(
            "SCHED_FIFO priority {} refused (errno {e}: needs CAP_SYS_NICE or RLIMIT_RTPRIO); the loop runs as a normal thread",
            cc.realtime_priority
        ),
        None => {}
    }
    match rt.locked {
        Some(Ok(())) => tracing::info!("memory locked (mlockall)"),
        Some(Err(e)) => tracing::warn!(
            "memory not locked (errno {e}: needs root or an unlimited RLIMIT_MEMLOCK, e.g. the systemd unit's LimitMEMLOCK=infinity); pages may fault"
        ),
        None => {}
    }
    life.ready();
    life.status("running");
    controller.run_lifecycle(&mut life);
    life.stopping();
    controller.shutdown(SHUTDOWN_REPEATS);
    // Dropping the controller closes the log channel: the logging thread writes what is
    // queued and ends.
    drop(controller);
    if log_thread.join().is_err() {
        tracing::error!("the logging thread panicked");
    }
    life.request_shutdown();
    if reload_thread.join().is_err() {
        tracing::error!("the reload thread panicked");
    }
    tracing::info!("stopped");
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-controller", || run(&args))
}
