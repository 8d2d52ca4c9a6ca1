//! Running the daemons for the end-to-end and soak benchmarks: a private site (own service
//! prefix, own UDP ports, own state folder) so that the run cannot collide with another stack
//! on the machine, the processes (started and stopped with [`dcm_daemon::process`]), their
//! memory.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use dcm_core::link::BarrierForm;
use dcm_core::prior::PriorMean;
use dcm_daemon::process::{self, ProcessError, STOP_ORDER};
use dcm_msgs::services;
use dcm_world::scenario::{RobotSpec, Scenario};
use rand::Rng;

pub use dcm_daemon::process::Proc;

/// Where the daemons' binaries are: next to this executable (`target/release`), or one level
/// up when this is a `cargo bench` harness in `target/release/deps`.
pub fn bin_dir() -> Result<PathBuf> {
    Ok(process::bin_dir("dcm-controller")?)
}

/// The scenario file text of `s` with the robots `robots` (every key written explicitly).
pub fn scenario_toml(s: &Scenario, name: &str, robots: &[RobotSpec]) -> String {
    let mut t = String::new();
    let c = &s.control;
    t.push_str(&format!(
        "name = {name:?}\nmethod = \"dcm\"\nsteps = {}\ndt = {:?}\nseed = {}\ntruth = \"smooth\"\n\n",
        s.steps, s.dt, s.seed
    ));
    for r in robots {
        t.push_str(&format!(
            "[[robots]]\nstart = [{:?}, {:?}]\ngoal = [{:?}, {:?}]\n\n",
            r.start[0], r.start[1], r.goal[0], r.goal[1]
        ));
    }
    t.push_str(&format!(
        "[task]\ngain = {:?}\nwarmup_s = {:?}\nwarmup_still = {}\n\n",
        s.task.gain, s.task.warmup_s, s.task.warmup_still
    ));
    t.push_str(&format!(
        "[control]\ngamma = {:?}\nalpha = {:?}\nr_s = {:?}\nr_obs = {:?}\nfallback_range = {:?}\n\
         candidate_range = {:?}\ntree_rounds = {}\nrestore_gamma = {:?}\n\
         hold_task_while_uncertified = {}\nhold_band = {:?}\nhold_local = {}\ncommit_tree = {}\ncut_backup = {}\n\
         ranking_budget = {}\nretrace = {}\nstart_contract_gain = {:?}\n\
         retrace_hold_start = {}\nretrace_spacing = {:?}\nretrace_capacity = {}\n\
         retrace_gain = {:?}\nresidual_window = {:?}\n\n",
        c.gamma,
        c.alpha,
        c.r_s,
        c.r_obs,
        c.fallback_range,
        c.candidate_range,
        c.tree_rounds,
        c.restore_gamma,
        c.hold_task_while_uncertified,
        c.hold_band,
        c.hold_local,
        c.commit_tree,
        c.cut_backup,
        c.ranking_budget,
        c.retrace,
        c.start_contract_gain,
        c.retrace_hold_start,
        c.retrace_spacing,
        c.retrace_capacity,
        c.retrace_gain,
        c.residual_window
    ));
    t.push_str(&format!(
        "[control.qp]\nsolver = \"{}\"\npolygon_sides = {}\nmax_iter = {}\ntime_limit = {:?}\ntol = {:?}\nslack_penalty = {:?}\naccept_violation = {:?}\n\n",
        c.qp.solver.name(),
        c.qp.polygon_sides,
        c.qp.max_iter,
        c.qp.time_limit,
        c.qp.tol,
        c.qp.slack_penalty,
        c.qp.accept_violation
    ));
    t.push_str(&format!(
        "[data]\neps = {:?}\npsi = {:?}\n",
        s.data.eps, s.data.psi
    ));
    if let PriorMean::PathLoss { a_db, n, d_min } = s.data.prior {
        t.push_str(&format!(
            "prior = {{ kind = \"path_loss\", a_db = {a_db:?}, n = {n:?}, d_min = {d_min:?} }}\n"
        ));
    }
    let g = &s.gp;
    t.push_str(&format!(
        "\n[gp]\nsigma_f = {:?}\nlength = {:?}\nnoise_var = {:?}\nbudget = {}\nmerge_radius = {:?}\ncount_cap = {}\n\n",
        g.sigma_f, g.length, g.noise_var, g.budget, g.merge_radius, g.count_cap
    ));
    match s.barrier {
        BarrierForm::Paper => t.push_str("[barrier]\nkind = \"paper\"\n\n"),
        BarrierForm::Lcb { beta, margin } => t.push_str(&format!(
            "[barrier]\nkind = \"lcb\"\nbeta = {beta:?}\nmargin = {margin:?}\n\n"
        )),
    }
    t.push_str(&format!(
        "[mccst]\nrange = {:?}\ntolerance = {:?}\n\n[obstacles]\nspacing = {:?}\n\n",
        s.mccst.range, s.mccst.tolerance, s.obstacles.spacing
    ));
    let e = &s.evaluation;
    t.push_str(&format!(
        "[evaluation]\nranking_points = {}\nranking_radius = {:?}\nrow_points = {}\nexact_ranking_links = {}\n",
        e.ranking_points, e.ranking_radius, e.row_points, e.exact_ranking_links
    ));
    t
}

/// `n + 1` consecutive free UDP ports on 127.0.0.1 (bridge, then robots 0..n).
pub fn free_ports(n: usize) -> Result<u16> {
    let mut rng = rand::rng();
    'try_base: for _ in 0..200 {
        let base: u16 = rng.random_range(20_000..60_000);
        let mut held = vec![];
        for k in 0..=n as u16 {
            match UdpSocket::bind(("127.0.0.1", base + k)) {
                Ok(s) => held.push(s),
                Err(_) => continue 'try_base,
            }
        }
        return Ok(base);
    }
    bail!("no {} consecutive free UDP ports found", n + 1)
}

/// A private site for one run.
#[derive(Debug, Clone)]
pub struct PrivateSite {
    /// The run folder (site, scenario, state, logs).
    pub dir: PathBuf,
    /// The site file.
    pub site: PathBuf,
    /// The scenario file.
    pub scenario: PathBuf,
    /// The service prefix.
    pub prefix: String,
    /// The bridge's address.
    pub bridge: SocketAddr,
    /// Robot i's address.
    pub robots: Vec<SocketAddr>,
}

impl PrivateSite {
    /// Writes `dir/site.toml` (on the world folder `world`) and `dir/scenario.toml` for
    /// `robots` with the method parameters of `scenario`; clears `dir/state`.
    pub fn write(
        dir: &Path,
        tag: &str,
        world: &Path,
        scenario: &Scenario,
        robots: &[RobotSpec],
    ) -> Result<PrivateSite> {
        std::fs::create_dir_all(dir.join("logs"))?;
        let dir = std::fs::canonicalize(dir)?;
        let state = dir.join("state");
        if state.exists() {
            std::fs::remove_dir_all(&state)?;
        }
        let scen = dir.join("scenario.toml");
        std::fs::write(&scen, scenario_toml(scenario, tag, robots))?;
        let base = free_ports(robots.len())?;
        let prefix = services::unique_prefix(tag);
        let bridge: SocketAddr = format!("127.0.0.1:{base}").parse()?;
        let addrs: Vec<SocketAddr> = (0..robots.len())
            .map(|i| format!("127.0.0.1:{}", base + 1 + i as u16).parse())
            .collect::<Result<_, _>>()?;
        let world = std::fs::canonicalize(world)
            .with_context(|| format!("the world folder {}", world.display()))?;
        let mut t = format!(
            "name = {tag:?}\nscenario = {:?}\nworld = {:?}\nstate_dir = {:?}\nipc_prefix = {prefix:?}\n\n",
            scen.display().to_string(),
            world.display().to_string(),
            state.display().to_string()
        );
        for (i, a) in addrs.iter().enumerate() {
            t.push_str(&format!("[[robots]]\nid = {i}\naddr = \"{a}\"\n\n"));
        }
        // The shipped site's timing (config/site.toml).
        t.push_str(&format!(
            "[bridge]\nlisten = \"{bridge}\"\ncommand_timeout_ms = 250\ncommand_validity_ms = 250\nstale_after_ms = 300\nrate_hz = 50.0\n\n\
             [controller]\nrate_hz = 20.0\ndeadline_ms = 40.0\nmax_state_age_ms = 200\ncommand_validity_ms = 250\nrealtime_priority = 40\nlock_memory = true\n\n\
             [ingest]\npublish_hz = 2.0\nmax_pairing_gap_ms = 100\npose_history = 256\n"
        ));
        let site = dir.join("site.toml");
        std::fs::write(&site, t)?;
        let loaded = dcm_config::Site::load(&site)
            .with_context(|| format!("the generated site {} is invalid", site.display()))?;
        // Protocol v2 keys for the fleet, as `dcm-stack run` makes them.
        let ids: Vec<u16> = loaded.config.robots.iter().map(|r| r.id).collect();
        dcm_keys::provision(&dcm_keys::site_key_dir(&loaded), &ids, false)?;
        Ok(PrivateSite {
            dir,
            site,
            scenario: scen,
            prefix,
            bridge,
            robots: addrs,
        })
    }
}

/// Starts `name` from [`bin_dir`] with `args`; stdout and stderr go to `logs/<name>.log`.
pub fn spawn(name: &'static str, args: &[String], logs: &Path) -> Result<Proc> {
    Ok(process::spawn(&bin_dir()?, name, args, logs)?)
}

/// The three base-station daemons of `site` (ingest, controller, bridge).
pub fn spawn_base(site: &PrivateSite) -> Result<Vec<Proc>> {
    let args = vec!["--site".to_string(), site.site.display().to_string()];
    let logs = site.dir.join("logs");
    Ok(vec![
        spawn("dcm-ingest", &args, &logs)?,
        spawn("dcm-controller", &args, &logs)?,
        spawn("dcm-bridge", &args, &logs)?,
    ])
}

/// The simulated fleet for `site` (the arguments `dcm-stack run` uses).
pub fn spawn_fleet(site: &PrivateSite) -> Result<Proc> {
    let first = site.robots.first().context("no robots")?;
    let world = std::fs::canonicalize(dcm_world::default_world_dir())?;
    let args: Vec<String> = vec![
        "--base".into(),
        site.bridge.to_string(),
        "--scenario".into(),
        site.scenario.display().to_string(),
        "--world".into(),
        world.display().to_string(),
        "--bind-ip".into(),
        first.ip().to_string(),
        "--base-port".into(),
        first.port().to_string(),
        "--timeout-ms".into(),
        "250".into(),
        "--key-dir".into(),
        site.dir.join("state").join("keys").display().to_string(),
    ];
    spawn("dcm-fleet", &args, &site.dir.join("logs"))
}

/// Sends SIGTERM and waits up to `timeout`; kills after that ([`Proc::terminate`]). Returns
/// the exit code, -9 when it had to be killed, -1 when waiting failed.
pub fn terminate(p: &mut Proc, timeout: Duration) -> i32 {
    match p.terminate(timeout) {
        Ok(code) => code,
        Err(ProcessError::Killed { .. }) => -9,
        Err(_) => -1,
    }
}

/// Stops the processes in the stack's safe order ([`STOP_ORDER`]: controller, bridge, ingest,
/// fleet).
pub fn stop_all(procs: &mut [Proc]) -> Vec<(&'static str, i32)> {
    let mut codes = vec![];
    for name in STOP_ORDER {
        if let Some(p) = procs.iter_mut().find(|p| p.name == name) {
            codes.push((name, terminate(p, Duration::from_secs(10))));
        }
    }
    codes
}

/// Memory of a process from /proc/<pid>/status (kB): VmRSS, RssAnon, RssShmem.
pub fn rss_kb(pid: u32) -> Option<(u64, u64, u64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let get = |k: &str| {
        s.lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some((
        get("VmRSS:")?,
        get("RssAnon:")?,
        get("RssShmem:").unwrap_or(0),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_text_parses_back_to_the_same_parameters() {
        let path = crate::scene::config_dir().join("paper-5.toml");
        let s = Scenario::load(&path).unwrap();
        let text = scenario_toml(&s, "copy", &s.robots);
        let t = Scenario::parse("copy.toml", &text).unwrap();
        assert_eq!(t.robots, s.robots);
        assert_eq!(t.control, s.control);
        assert_eq!(t.gp, s.gp);
        assert_eq!(t.barrier, s.barrier);
        assert_eq!(t.data, s.data);
        assert_eq!(t.task, s.task);
        assert_eq!(t.mccst, s.mccst);
        assert_eq!(t.obstacles, s.obstacles);
        assert_eq!(t.evaluation, s.evaluation);
    }
}
