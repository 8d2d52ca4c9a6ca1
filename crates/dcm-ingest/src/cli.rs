//! The command line of the `dcm-ingest` binary.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// The dcm learner: pairs RSSI readings with robot poses, learns the GP connectivity model,
/// keeps every accepted sample in `<state_dir>/samples.log` and publishes the model.
#[derive(Debug, Clone, PartialEq, Eq, Parser)]
#[command(name = "dcm-ingest", version)]
pub struct Args {
    /// The site file (robots, scenario, state directory, ingest settings, IPC prefix).
    #[arg(long, default_value = "config/site.toml")]
    pub site: PathBuf,
    /// Load and validate the site, scenario and GP parameters, print a summary, exit.
    #[arg(long)]
    pub check_config: bool,
    /// Move a sample log of another format or data rule (eps, psi) aside instead of refusing
    /// to start.
    #[arg(long)]
    pub discard_state: bool,
    /// A maintenance command instead of running the daemon.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Maintenance commands (run with the daemon stopped: it holds the log open).
#[derive(Debug, Clone, PartialEq, Eq, Subcommand)]
pub enum Command {
    /// Removes samples from `<state_dir>/samples.log`: those a robot sent or received, and/or
    /// those stamped in [from_ns, to_ns). Rewrites the log atomically (temp file + rename)
    /// and prints how many records were removed.
    Prune {
        /// Remove the samples robot ROBOT transmitted or received.
        #[arg(long)]
        robot: Option<u16>,
        /// Remove samples stamped at or after this (reading stamp, ns); with --robot: both.
        #[arg(long)]
        from_ns: Option<u64>,
        /// Remove samples stamped before this (reading stamp, ns).
        #[arg(long)]
        to_ns: Option<u64>,
    },
}

impl Command {
    /// For `prune`: true when a record with these fields is to be removed. `None` when no
    /// filter was given (prune refuses to remove everything by accident).
    pub fn prune_filter(&self) -> Option<impl Fn(u16, u16, u64) -> bool + use<>> {
        let Command::Prune {
            robot,
            from_ns,
            to_ns,
        } = *self;
        if robot.is_none() && from_ns.is_none() && to_ns.is_none() {
            return None;
        }
        Some(move |tx: u16, rx: u16, stamp: u64| {
            robot.is_none_or(|r| tx == r || rx == r)
                && from_ns.is_none_or(|f| stamp >= f)
                && to_ns.is_none_or(|t| stamp < t)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_flags() {
        let a = Args::try_parse_from(["dcm-ingest"]).unwrap();
        assert_eq!(a.site, PathBuf::from("config/site.toml"));
        assert!(!a.check_config && !a.discard_state);
        let a = Args::try_parse_from([
            "dcm-ingest",
            "--site",
            "/x/s.toml",
            "--check-config",
            "--discard-state",
        ])
        .unwrap();
        assert_eq!(a.site, PathBuf::from("/x/s.toml"));
        assert!(a.check_config && a.discard_state);
        assert!(Args::try_parse_from(["dcm-ingest", "--bogus"]).is_err());
    }

    #[test]
    fn prune_filters() {
        let a = Args::try_parse_from(["dcm-ingest", "prune", "--robot", "3"]).unwrap();
        let f = a.command.unwrap().prune_filter().unwrap();
        assert!(f(3, 0, 5) && f(1, 3, 5) && !f(1, 2, 5));
        let a = Args::try_parse_from([
            "dcm-ingest",
            "prune",
            "--robot",
            "3",
            "--from-ns",
            "10",
            "--to-ns",
            "20",
        ])
        .unwrap();
        let f = a.command.unwrap().prune_filter().unwrap();
        assert!(f(3, 0, 10) && f(3, 0, 19) && !f(3, 0, 20) && !f(3, 0, 9) && !f(0, 1, 15));
        let a = Args::try_parse_from(["dcm-ingest", "prune"]).unwrap();
        assert!(a.command.unwrap().prune_filter().is_none());
    }
}
