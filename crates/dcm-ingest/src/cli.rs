//! The command line of the `dcm-ingest` binary.

use std::path::PathBuf;

use clap::Parser;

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
}
