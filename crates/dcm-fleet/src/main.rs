//! `dcm-fleet`: a simulated Khepera IV team on loopback UDP, speaking the dcm wire protocol to
//! the base station. Runs until SIGINT/SIGTERM or `--duration-s`, then prints a summary line.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use dcm_fleet::{Fleet, FleetConfig, HeadingMode};
use dcm_world::TruthKind;
use dcm_world::scenario::Scenario;
use tracing_subscriber::EnvFilter;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Truth {
    /// Smooth field plus the real data's residual noise.
    Smooth,
    /// The paper's nearest-sample truth (noiseless).
    Nearest,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Heading {
    /// Face the task place.
    Goal,
    /// Face +x.
    Zero,
}

/// Simulated Khepera IV fleet for the dcm base station (wire protocol: docs/PROTOCOL.md).
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Scenario TOML: robots[i].start is robot i's start control point.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/paper-5.toml"))]
    scenario: PathBuf,
    /// World folder (dataset and map); default: the shipped data/dcm-rssi.
    #[arg(long)]
    world: Option<PathBuf>,
    /// The base station's bridge socket.
    #[arg(long, default_value = "127.0.0.1:47800")]
    base: SocketAddr,
    /// IP the robot sockets bind to.
    #[arg(long, default_value = "127.0.0.1")]
    bind_ip: IpAddr,
    /// Robot i binds base-port + i; 0 = ephemeral ports.
    #[arg(long, default_value_t = 47801)]
    base_port: u16,
    /// Write "<id> <addr>" per robot here (default <record>/ports.txt when recording).
    #[arg(long)]
    ports_file: Option<PathBuf>,
    /// Physics rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    physics_hz: f64,
    /// Telemetry rate per robot (Hz).
    #[arg(long, default_value_t = 20.0)]
    telemetry_hz: f64,
    /// Heartbeat rate per robot (Hz).
    #[arg(long, default_value_t = 5.0)]
    heartbeat_hz: f64,
    /// Command watchdog timeout (ms).
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    timeout_ms: u64,
    /// Wheel-speed limit, Khepera units (0.6781 mm/s; 1475 ~ 1 m/s).
    #[arg(long, default_value_t = dcm_robot::KheperaIv::MAX_WHEEL_UNITS, value_parser = clap::value_parser!(i16).range(0..))]
    max_wheel: i16,
    /// Where the robots' RSSI readings come from.
    #[arg(long, value_enum, default_value_t = Truth::Smooth)]
    truth: Truth,
    /// Strong-link threshold for the recorded lambda_2 (dB); default: the scenario's data.eps.
    #[arg(long, allow_negative_numbers = true)]
    eps: Option<f64>,
    /// Start heading.
    #[arg(long, value_enum, default_value_t = Heading::Goal)]
    heading: Heading,
    /// Packet loss probability, each direction.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Added latency, each direction (ms).
    #[arg(long, default_value_t = 0)]
    delay_ms: u64,
    /// Fault injection: robot INDEX sends nothing between FROM and TO seconds of simulated
    /// time (`INDEX@FROM-TO`, repeatable), e.g. `--silence 2@8-16`.
    #[arg(long, value_parser = dcm_fleet::config::Silence::parse)]
    silence: Vec<dcm_fleet::config::Silence>,
    /// Seed of the RSSI noise and the fault injection.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Record truth.csv, summary.txt and ports.txt in this folder.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write a truth.csv row every N physics ticks.
    #[arg(long, default_value_t = 1)]
    record_every: u32,
    /// Stop after this many simulated seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// The robots' link keys (protocol v2): `robot-<i>.key` for every robot, mode 0600
    /// (`dcm-keys generate`).
    #[arg(
        long,
        required_unless_present_any = ["insecure", "check_config"],
        conflicts_with = "insecure"
    )]
    key_dir: Option<PathBuf>,
    /// Speak the unauthenticated protocol v1 (a bench only): anyone can drive the robots.
    #[arg(long)]
    insecure: bool,
    /// Validate the scenario against the world (the daemons' one validator), print a summary,
    /// exit.
    #[arg(long)]
    check_config: bool,
}

fn config(args: Args) -> Result<FleetConfig> {
    let scenario = Scenario::load(&args.scenario)?;
    let path = args.scenario.display().to_string();
    let mut cfg = FleetConfig::new(scenario, args.base);
    if let Some(w) = args.world {
        cfg.world_dir = w;
    }
    cfg.bind_ip = args.bind_ip;
    cfg.base_port = args.base_port;
    cfg.ports_file = args.ports_file;
    cfg.physics_hz = args.physics_hz;
    cfg.telemetry_hz = args.telemetry_hz;
    cfg.heartbeat_hz = args.heartbeat_hz;
    cfg.timeout = Duration::from_millis(args.timeout_ms);
    cfg.max_wheel = args.max_wheel;
    cfg.truth = match args.truth {
        Truth::Smooth => TruthKind::Smooth,
        Truth::Nearest => TruthKind::Nearest,
    };
    cfg.eps = args.eps;
    cfg.heading = match args.heading {
        Heading::Goal => HeadingMode::Goal,
        Heading::Zero => HeadingMode::Zero,
    };
    cfg.loss = args.loss;
    cfg.delay = Duration::from_millis(args.delay_ms);
    cfg.seed = args.seed;
    if let Some(s) = args
        .silence
        .iter()
        .find(|s| s.index >= cfg.scenario.robots.len())
    {
        bail!(
            "--silence: robot index {} is not in the team of {}",
            s.index,
            cfg.scenario.robots.len()
        );
    }
    cfg.silence = args.silence;
    cfg.record = args.record;
    cfg.record_every = args.record_every;
    cfg.key_dir = args.key_dir;
    cfg.duration = match args.duration_s {
        None => None,
        Some(s) if (0.0..1e9).contains(&s) => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--duration-s must be a number of seconds >= 0, got {s}"),
    };
    // The one validator of the daemons (dcm_world::scenario::check_world_dir), under the truth
    // the fleet simulates: an invalid scenario is refused, not run.
    let mut checked = cfg.scenario.clone();
    checked.truth = cfg.truth;
    let what = dcm_world::scenario::check_world_dir(&checked, &cfg.world_dir)
        .map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
    tracing::debug!(?what, "scenario validated");
    Ok(cfg)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let check_only = args.check_config;
    let cfg = config(args)?;
    if check_only {
        println!(
            "dcm-fleet: ok: scenario {:?}, {} robots, world {}, truth {:?}",
            cfg.scenario.name,
            cfg.robot_count(),
            cfg.world_dir.display(),
            cfg.truth
        );
        return Ok(());
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("installing signal handler")?;
    }
    let fleet = Fleet::new(cfg).context("starting the fleet")?;
    for (i, a) in fleet.robot_addrs().iter().enumerate() {
        println!("robot {i} {a}");
    }
    tracing::info!(robots = fleet.robot_addrs().len(), base = %fleet.config().base, "fleet running");
    let summary = fleet.run(&stop).context("running the fleet")?;
    println!("{summary}");
    Ok(())
}
