//! `dcm-bridge`: robots' UDP <-> iceoryx2 shared memory. See the library documentation.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use dcm_bridge::{Bridge, BridgeSettings, DaemonLifecycle};
use dcm_config::Site;

/// The dcm bridge: talks UDP to the robots, shared memory to the controller and ingest.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The site file.
    #[arg(long, default_value = "config/site.toml")]
    site: PathBuf,
    /// Load and validate the site file, print a one-line summary, exit.
    #[arg(long)]
    check_config: bool,
    /// Speak the unauthenticated protocol v1 (a bench only): anyone on the network can drive
    /// the robots. Without it the robots' keys are required (`dcm-keys generate`).
    #[arg(long)]
    insecure: bool,
}

fn run(args: &Args) -> Result<()> {
    // The one validator (dcm-config: every site key and the scenario's parameters; the bridge
    // links no world code, so the map and truth checks are the controller's and ingest's).
    let site = Site::load(&args.site)
        .with_context(|| format!("loading the site file {}", args.site.display()))?;
    let mut settings = BridgeSettings::from_site(&site)
        .with_context(|| format!("loading the site file {}", args.site.display()))?;
    settings.insecure = args.insecure;
    if args.check_config {
        println!("dcm-bridge: config OK: {}", settings.summary());
        return Ok(());
    }
    // Signals first: a SIGTERM during start-up still ends in Stops to every robot.
    let mut life = DaemonLifecycle::install().context("installing signal handlers")?;
    // Poses and RSSI readings pass the plausibility gate (`[plausibility]`) before they are
    // published.
    let mut bridge = Bridge::start(settings).context("starting the bridge")?;
    bridge.run(&mut life).context("running the bridge")?;
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-bridge", || run(&args))
}
