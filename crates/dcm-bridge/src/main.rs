//! `dcm-bridge`: robots' UDP <-> iceoryx2 shared memory. See the library documentation.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use dcm_bridge::{Bridge, BridgeSettings, DaemonLifecycle};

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
    let mut settings = BridgeSettings::load(&args.site)
        .with_context(|| format!("loading the site file {}", args.site.display()))?;
    settings.insecure = args.insecure;
    if args.check_config {
        println!("dcm-bridge: config OK: {}", settings.summary());
        return Ok(());
    }
    // Signals first: a SIGTERM during start-up still ends in Stops to every robot.
    let mut life = DaemonLifecycle::install().context("installing signal handlers")?;
    let mut bridge = Bridge::start(settings).context("starting the bridge")?;
    bridge.run(&mut life).context("running the bridge")?;
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-bridge", || run(&args))
}
