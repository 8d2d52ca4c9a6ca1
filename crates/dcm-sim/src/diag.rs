//! What the diagnostic examples (`examples/diag_*.rs`) share: their numeric arguments, and
//! the world, truth and scenario that environment variables name:
//! - `DCM_WORLD`: a world folder in the DCM-RSSI format (default: the shipped dataset);
//! - `DCM_TRUTH_BW`: `BW_TX,BW_RX` (m), another interpolation of the same data as the smooth
//!   truth (readings, starts, oracle and judge, as `dcm-sim --truth-bw`);
//! - `DCM_SCEN`: the scenario file (default `config/paper-5.toml`);
//! - `DCM_NEAREST`: when set, the scenario's truth is the nearest-point field.

use anyhow::{Context, Result, bail};
use dcm_world::scenario::Scenario;

use crate::run::{Env, build_env_with};

/// The program's arguments that are numbers (a team size, trial indices...), in order.
pub fn numeric_args() -> Vec<usize> {
    std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect()
}

/// The environment of the world `DCM_WORLD` with the truth of `DCM_TRUTH_BW`.
pub fn env_from_vars() -> Result<Env> {
    let dir = std::env::var("DCM_WORLD")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| dcm_world::default_world_dir());
    let world = dcm_world::World::load(&dir)?;
    let mut truth = dcm_world::SmoothConfig::default();
    if let Ok(v) = std::env::var("DCM_TRUTH_BW") {
        let b: Vec<f64> = v
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("DCM_TRUTH_BW={v:?}: expected BW_TX,BW_RX in metres"))?;
        let [tx, rx] = b[..] else {
            bail!("DCM_TRUTH_BW={v:?}: expected two bandwidths, BW_TX,BW_RX");
        };
        (truth.bw_tx, truth.bw_rx) = (tx, rx);
    }
    build_env_with(&world, truth)
}

/// The scenario `DCM_SCEN`, with the nearest-point truth when `DCM_NEAREST` is set.
pub fn scenario_from_vars() -> Result<Scenario> {
    let path = std::env::var("DCM_SCEN").unwrap_or_else(|_| "config/paper-5.toml".into());
    let mut s = Scenario::load(std::path::Path::new(&path))?;
    if std::env::var_os("DCM_NEAREST").is_some() {
        s.truth = dcm_world::TruthKind::Nearest;
    }
    Ok(s)
}

/// Runs `scenario` with DCM's deployed planner and the simulated ingest's default rates,
/// showing every snapshot and step to `sink` (what the diagnostic examples re-run).
pub fn run_dcm(
    env: &Env,
    scenario: &Scenario,
    sink: &mut dyn crate::run::StepSink,
) -> Result<crate::run::RunResult> {
    crate::run::run_recorded(
        env,
        scenario,
        crate::run::RunMethod::DCM,
        crate::run::SimIngest::default(),
        sink,
    )
}
