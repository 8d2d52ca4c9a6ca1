//! The UDP loop around a [`RobotNode`]: receive with a timeout, tick, log a summary, and stop
//! the motors on every way out.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dcm_wire::{MAX_PACKET, RxCounters};

use crate::backend::RobotBackend;
use crate::node::{NodeConfig, NodeStats, RobotNode};

/// Settings of [`run`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunConfig {
    /// Protocol settings.
    pub node: NodeConfig,
    /// Where Telemetry and Heartbeats go. Datagrams from another IP are dropped (counted as
    /// foreign source) unless this IP is unspecified (`0.0.0.0` / `::`).
    pub base: SocketAddr,
    /// Longest wait between two ticks (default 10 ms): the watchdog is checked at least this
    /// often, and exactly at its deadline when no datagram arrives.
    pub loop_period: Duration,
    /// Interval of the `info` summary log line (default 1 s).
    pub summary_period: Duration,
}

impl RunConfig {
    /// Defaults for robot `robot_id` reporting to `base`.
    pub fn new(robot_id: u16, base: SocketAddr) -> Self {
        Self {
            node: NodeConfig::new(robot_id),
            base,
            loop_period: Duration::from_millis(10),
            summary_period: Duration::from_secs(1),
        }
    }
}

/// A fatal error of the loop (the motors have been stopped before it is returned).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The socket could not be configured.
    #[error("socket error: {0}")]
    Socket(#[from] std::io::Error),
}

/// Runs an **insecure** (protocol v1) robot client on `socket` until `shutdown` becomes true;
/// see [`run_node`]. For a bench and tests: robots run an authenticated node
/// ([`RobotNode::authenticated`]) with [`run_node`].
pub fn run<B: RobotBackend>(
    cfg: &RunConfig,
    socket: &UdpSocket,
    backend: B,
    shutdown: &AtomicBool,
) -> Result<(B, NodeStats), RunError> {
    run_node(cfg, socket, RobotNode::new(cfg.node, backend), shutdown)
}

/// Runs `node` on `socket` until `shutdown` becomes true, then stops the motors, sends a final
/// Heartbeat (ShuttingDown) and returns the backend and the counters.
pub fn run_node<B: RobotBackend>(
    cfg: &RunConfig,
    socket: &UdpSocket,
    mut node: RobotNode<B>,
    shutdown: &AtomicBool,
) -> Result<(B, NodeStats), RunError> {
    let start = Instant::now();
    let result = serve(cfg, socket, &mut node, shutdown, start);
    let base = cfg.base;
    let mut send = |bytes: &[u8]| socket.send_to(bytes, base).map(|_| ());
    if let Err(e) = node.shutdown(start.elapsed(), &mut send) {
        tracing::error!(error = %e, "could not stop the motors on exit");
    }
    let stats = *node.stats();
    tracing::info!(?stats, "robot loop finished");
    result.map(|()| (node.into_backend(), stats))
}

fn serve<B: RobotBackend>(
    cfg: &RunConfig,
    socket: &UdpSocket,
    node: &mut RobotNode<B>,
    shutdown: &AtomicBool,
    start: Instant,
) -> Result<(), RunError> {
    let base = cfg.base;
    let check_source = !base.ip().is_unspecified();
    let mut buf = [0u8; MAX_PACKET + 1];
    let mut next_tick = Duration::ZERO;
    let mut summary = Summary::new(cfg.summary_period);
    let mut send = |bytes: &[u8]| socket.send_to(bytes, base).map(|_| ());
    while !shutdown.load(Ordering::Relaxed) {
        let now = start.elapsed();
        let wake = next_tick.min(node.next_wakeup());
        let wait = wake.saturating_sub(now).max(Duration::from_micros(200));
        socket.set_read_timeout(Some(wait))?;
        match socket.recv_from(&mut buf) {
            Ok((n, src)) => {
                if check_source && src.ip() != base.ip() {
                    node.count_foreign_source();
                } else {
                    node.on_datagram(start.elapsed(), buf.get(..n).unwrap_or(&[]));
                }
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::debug!(error = %e, "recv failed");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let now = start.elapsed();
        if now >= next_tick || now >= node.next_wakeup() {
            node.on_tick(now, &mut send);
            if now >= next_tick {
                next_tick = now + cfg.loop_period;
            }
        }
        summary.maybe_log(now, node);
    }
    Ok(())
}

/// Per-interval `info` line with the change of the counters.
struct Summary {
    period: Duration,
    next: Duration,
    last: NodeStats,
}

impl Summary {
    fn new(period: Duration) -> Self {
        Self {
            period,
            next: period,
            last: NodeStats::default(),
        }
    }

    fn maybe_log<B: RobotBackend>(&mut self, now: Duration, node: &RobotNode<B>) {
        if now < self.next {
            return;
        }
        self.next = now + self.period;
        let s = *node.stats();
        let rx: RxCounters = s.rx.since(&self.last.rx);
        tracing::info!(
            state = ?node.state(),
            accepted = rx.accepted,
            rejected = rx.rejected(),
            lost = rx.lost,
            watchdog_stops = s.watchdog_stops.saturating_sub(self.last.watchdog_stops),
            commands = s.commands_applied.saturating_sub(self.last.commands_applied),
            telemetry = s.telemetry_sent.saturating_sub(self.last.telemetry_sent),
            backend_errors = s.backend_errors.saturating_sub(self.last.backend_errors),
            echoes = s.echoes_matched.saturating_sub(self.last.echoes_matched),
            state_age_last_us = s.state_age_last_us,
            state_age_max_us = s.state_age_max_us,
            "summary"
        );
        if rx.rejected() > 0 {
            tracing::info!(?rx, "rejected datagrams by reason");
        }
        self.last = s;
    }
}
