//! `dcm-ingest`: the learner daemon of the dcm base station (see the library docs).
//!
//! SIGTERM / SIGINT: flush and fsync the sample log, exit 0. SIGHUP: nothing is reloadable at
//! run time; the totals are logged. Under systemd (Type=notify): READY=1 after the log replay
//! and the ports, WATCHDOG=1 from the loop, STOPPING=1 at shutdown.

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use dcm_config::Site;
use dcm_daemon::DaemonLifecycle;
use dcm_ingest::cli::{Args, Command};
use dcm_ingest::learner::Learner;
use dcm_ingest::samplelog::{LOG_FILE, rewrite};
use dcm_ingest::{RunOptions, run};

fn main() -> ExitCode {
    let args = Args::parse();
    dcm_daemon::main("dcm-ingest", || real_main(&args))
}

fn real_main(args: &Args) -> Result<()> {
    let site = Site::load(&args.site).with_context(|| "loading the site".to_string())?;
    if let Some(cmd) = &args.command {
        return prune(&site, cmd);
    }
    // The world half of the one validator (the same as dcm-controller's and dcm-fleet's).
    site.validate_world(dcm_world::scenario::check_world_dir)
        .with_context(|| "checking the site against its world".to_string())?;
    let sc = &site.scenario;
    // Validates the GP parameters the same way the run does.
    Learner::new(sc.data, sc.gp).context("scenario GP parameters")?;
    if args.check_config {
        println!(
            "{}: ok: site {:?}, {} robots, scenario {:?}, eps {} dB, psi {} dB, GP budget {}, state {}, ipc prefix {:?}, publish {} Hz",
            args.site.display(),
            site.config.name,
            site.config.robots.len(),
            sc.name,
            sc.data.eps,
            sc.data.psi,
            sc.gp.budget,
            site.config.state_dir.display(),
            site.config.ipc_prefix,
            site.config.ingest.publish_hz,
        );
        return Ok(());
    }
    let mut life = DaemonLifecycle::install().context("installing signal handlers")?;
    let opts = RunOptions {
        discard_state: args.discard_state,
        ..RunOptions::default()
    };
    run(&site, &opts, &mut life)?;
    Ok(())
}

/// `dcm-ingest prune`: removes the matching records from the sample log (atomically).
fn prune(site: &Site, cmd: &Command) -> Result<()> {
    let Some(matches) = cmd.prune_filter() else {
        anyhow::bail!(
            "prune: give --robot, --from-ns and/or --to-ns (refusing to remove every sample)"
        );
    };
    let path = site.config.state_dir.join(LOG_FILE);
    let rep = rewrite(&path, |_, r| !matches(r.tx, r.rx, r.stamp_ns), &[])
        .with_context(|| format!("pruning {}", path.display()))?;
    println!(
        "{}: removed {} of {} records, kept {}{}",
        path.display(),
        rep.removed,
        rep.read,
        rep.kept,
        if rep.corrupt > 0 {
            format!(" ({} damaged records were not copied)", rep.corrupt)
        } else {
            String::new()
        }
    );
    Ok(())
}
