//! `dcm-monitor --site config/site.toml`: records the stack's services to one MCAP file per
//! run and serves them live to the Foxglove app (see the crate docs and the README, "Recordings,
//! live view and replay").

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use dcm_config::Site;
use dcm_daemon::Lifecycle;
use dcm_monitor::MonitorOptions;

#[derive(Parser)]
#[command(
    name = "dcm-monitor",
    about = "Record the dcm stack to MCAP and serve it live to Foxglove"
)]
struct Args {
    /// Site file.
    #[arg(long, default_value = "config/site.toml")]
    site: PathBuf,
    /// The recording's first file (default: the site's `monitor.mcap`, or
    /// `<state_dir>/monitor/run.mcap`).
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Write no recording.
    #[arg(long)]
    no_mcap: bool,
    /// The live view's address (default: the site's `monitor.ws_listen`, 127.0.0.1:8765).
    #[arg(long)]
    ws_listen: Option<SocketAddr>,
    /// Serve no live view.
    #[arg(long)]
    no_live: bool,
    /// MCAP chunk compression: none, zstd, lz4 (default: the site's `monitor.compression`).
    #[arg(long)]
    compression: Option<dcm_record::Compression>,
    /// Take the stack through Zenoh from a `dcm-gateway serve` at these endpoints (e.g.
    /// `tcp/10.0.0.2:7447`) instead of its iceoryx2 services: for another host.
    #[arg(long)]
    zenoh: Vec<String>,
    /// The stack's `ipc_prefix` on the gateway's host (with --zenoh; default: the site's).
    #[arg(long)]
    prefix: Option<String>,
    /// Check the site file and exit.
    #[arg(long)]
    check_config: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-monitor", || real_main(&args))
}

fn real_main(args: &Args) -> Result<()> {
    let site = Site::load(&args.site).context("loading the site")?;
    let mut opts = MonitorOptions::of(&site);
    if let Some(p) = &args.mcap {
        opts.mcap = Some(p.clone());
    }
    if args.no_mcap {
        opts.mcap = None;
    }
    if let Some(a) = args.ws_listen {
        opts.live = Some(a);
    }
    if args.no_live {
        opts.live = None;
    }
    if let Some(c) = args.compression {
        opts.compression = c;
    }
    if args.check_config {
        println!(
            "{}: ok: site {:?}, {} robots, ipc prefix {:?}, recording {}, live view {}",
            args.site.display(),
            site.config.name,
            site.config.robots.len(),
            site.config.ipc_prefix,
            opts.mcap
                .as_ref()
                .map_or_else(|| "off".into(), |p| p.display().to_string()),
            opts.live
                .map_or_else(|| "off".into(), |a| format!("ws://{a}")),
        );
        return Ok(());
    }
    let signals = dcm_daemon::Signals::install().context("installing signal handlers")?;
    let prefix = args.prefix.as_deref().unwrap_or(&site.config.ipc_prefix);
    let mut source: Box<dyn dcm_monitor::Source> = if args.zenoh.is_empty() {
        Box::new(dcm_monitor::IpcSource::new(prefix)?)
    } else {
        Box::new(dcm_monitor::ZenohSource::new(&args.zenoh, prefix)?)
    };
    let c = dcm_monitor::run(&site, &opts, source.as_mut(), signals.shutdown_flag())?;
    tracing::info!("done: {c:?}");
    Ok(())
}
