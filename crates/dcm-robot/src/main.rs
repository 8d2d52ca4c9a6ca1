//! `dcm-robot`: the robot client. Receives Commands from the base station over UDP, drives the
//! motors (simulated or libkhepera), stops them when commands stop, reports Telemetry.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use dcm_robot::{RobotBackend, RobotNode, RunConfig, SimBackend, SimConfig, iw::PeerMap, run_node};
use dcm_wire::LinkKey;
use tracing_subscriber::EnvFilter;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// Simulated unicycle (no hardware).
    Sim,
    /// Khepera IV through libkhepera (needs the `libkhepera` feature).
    Khepera,
}

/// Robot client of the dcm base station (wire protocol: docs/PROTOCOL.md).
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// This robot's id (0..=65534).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=0xFFFE))]
    id: u16,
    /// Base station address; Telemetry and Heartbeats go there, and only its IP is listened to.
    #[arg(long)]
    base: SocketAddr,
    /// Local address to receive Commands on.
    #[arg(long, default_value = "0.0.0.0:47801")]
    bind: SocketAddr,
    /// Motor backend.
    #[arg(long, value_enum, default_value_t = Backend::Sim)]
    backend: Backend,
    /// Stop the motors when no valid Command arrived for this long (ms).
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    timeout_ms: u64,
    /// Telemetry rate (Hz).
    #[arg(long, default_value_t = 20.0)]
    telemetry_hz: f64,
    /// Heartbeat rate (Hz).
    #[arg(long, default_value_t = 5.0)]
    heartbeat_hz: f64,
    /// Longest loop wait (ms); the watchdog is checked at least this often.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1000))]
    loop_ms: u64,
    /// Wheel-speed limit in Khepera units (0.6781 mm/s; 1475 ~ 1 m/s).
    #[arg(long, default_value_t = dcm_robot::KheperaIv::MAX_WHEEL_UNITS, value_parser = clap::value_parser!(i16).range(0..))]
    max_wheel: i16,
    /// WiFi interface for RSSI (khepera backend).
    #[arg(long, default_value = "wlan0")]
    iface: String,
    /// Peer MAC to robot id, `aa:bb:cc:dd:ee:ff=3` (repeatable; khepera backend).
    #[arg(long = "peer")]
    peers: Vec<String>,
    /// How often to run `iw ... station dump` (ms; khepera backend).
    #[arg(long, default_value_t = 200)]
    rssi_refresh_ms: u64,
    /// This robot's link key (protocol v2): one line of 64 hex digits, mode 0600, owned by the
    /// running user (`dcm-keys generate`).
    #[arg(
        long,
        required_unless_present = "insecure",
        conflicts_with = "insecure"
    )]
    key_file: Option<PathBuf>,
    /// Where the session (boot) counter is kept; default: the key file with the extension
    /// `.session` (`robot.key` -> `robot.session`).
    #[arg(long, requires = "key_file")]
    session_file: Option<PathBuf>,
    /// Speak the unauthenticated protocol v1: anyone on the network can drive the robot.
    /// Only for a lab bench.
    #[arg(long)]
    insecure: bool,
}

/// The node's link: the key and this run's session, or None for `--insecure`.
fn link(args: &Args) -> Result<Option<(LinkKey, u32)>> {
    let Some(key_file) = &args.key_file else {
        tracing::warn!("--insecure: protocol v1, no authentication; anyone can drive this robot");
        return Ok(None);
    };
    let key = dcm_keys::load_key(key_file)
        .with_context(|| format!("loading the link key {}", key_file.display()))?;
    let session_file = args
        .session_file
        .clone()
        .unwrap_or_else(|| key_file.with_extension("session"));
    let session = dcm_keys::next_session(&session_file)
        .with_context(|| format!("session counter {}", session_file.display()))?;
    Ok(Some((key, session)))
}

fn period(hz: f64, what: &str) -> Result<Duration> {
    if !(hz.is_finite() && hz > 0.0 && hz <= 1000.0) {
        bail!("{what} must be in (0, 1000] Hz, got {hz}");
    }
    Ok(Duration::from_secs_f64(1.0 / hz))
}

/// A start sequence number that differs between runs (PROTOCOL.md section 4).
fn initial_seq() -> u32 {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    // Fold the 128-bit count and the pid; quality does not matter, only run-to-run change.
    (nanos as u32) ^ ((nanos >> 32) as u32) ^ std::process::id().rotate_left(16)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();

    let mut cfg = RunConfig::new(args.id, args.base);
    cfg.node.timeout = Duration::from_millis(args.timeout_ms);
    cfg.node.telemetry_period = period(args.telemetry_hz, "--telemetry-hz")?;
    cfg.node.heartbeat_period = period(args.heartbeat_hz, "--heartbeat-hz")?;
    cfg.node.max_wheel = args.max_wheel;
    cfg.node.initial_seq = initial_seq();
    cfg.loop_period = Duration::from_millis(args.loop_ms);

    let mut peers = PeerMap::new();
    for entry in &args.peers {
        peers.insert_entry(entry)?;
    }

    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&shutdown))
            .with_context(|| format!("cannot install handler for signal {sig}"))?;
    }

    let link = link(&args)?;
    let socket =
        UdpSocket::bind(args.bind).with_context(|| format!("cannot bind {}", args.bind))?;
    tracing::info!(
        id = args.id,
        bind = %socket.local_addr().unwrap_or(args.bind),
        base = %args.base,
        backend = ?args.backend,
        timeout_ms = args.timeout_ms,
        protocol = if link.is_some() { 2 } else { 1 },
        session = link.as_ref().map(|l| l.1),
        "dcm-robot starting"
    );

    match args.backend {
        Backend::Sim => {
            let sim = SimBackend::new(SimConfig {
                max_wheel: args.max_wheel,
                ..SimConfig::default()
            });
            serve(&cfg, &socket, sim, link, &shutdown)
        }
        Backend::Khepera => khepera(&cfg, &socket, &args, peers, link, &shutdown),
    }
}

fn serve<B: RobotBackend>(
    cfg: &RunConfig,
    socket: &UdpSocket,
    backend: B,
    link: Option<(LinkKey, u32)>,
    shutdown: &AtomicBool,
) -> Result<()> {
    let node = match link {
        Some((key, session)) => RobotNode::authenticated(cfg.node, backend, key, session),
        None => RobotNode::new(cfg.node, backend),
    };
    let (_backend, stats) = run_node(cfg, socket, node, shutdown)?;
    tracing::info!(
        accepted = stats.rx.accepted,
        rejected = stats.rx.rejected(),
        watchdog_stops = stats.watchdog_stops,
        echoes = stats.echoes_matched,
        echoes_unmatched = stats.echoes_unmatched,
        state_age_mean_us = stats.state_age_mean_us().unwrap_or(0),
        state_age_max_us = stats.state_age_max_us,
        "motors stopped, exiting"
    );
    Ok(())
}

#[cfg(feature = "libkhepera")]
fn khepera(
    cfg: &RunConfig,
    socket: &UdpSocket,
    args: &Args,
    peers: PeerMap,
    link: Option<(LinkKey, u32)>,
    shutdown: &AtomicBool,
) -> Result<()> {
    let backend = dcm_robot::KheperaBackend::open(
        &args.iface,
        peers,
        Duration::from_millis(args.rssi_refresh_ms),
    )?;
    serve(cfg, socket, backend, link, shutdown)
}

#[cfg(not(feature = "libkhepera"))]
fn khepera(
    _: &RunConfig,
    _: &UdpSocket,
    args: &Args,
    _: PeerMap,
    _: Option<(LinkKey, u32)>,
    _: &AtomicBool,
) -> Result<()> {
    let _ = (&args.iface, args.rssi_refresh_ms);
    bail!("this dcm-robot was built without the `libkhepera` feature; use --backend sim")
}
