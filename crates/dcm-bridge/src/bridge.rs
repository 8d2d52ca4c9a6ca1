//! The bridge loop: thin glue between the UDP socket, the iceoryx2 ports and the pure parts
//! ([`RobotTable`], [`PoseSource`], [`CommandGate`], [`RssiBatcher`], [`Outbound`]).
//!
//! Each iteration (period `1 / bridge.rate_hz`):
//! 1. until the iteration's deadline, receive datagrams (each wait bounded by the deadline) and
//!    hand each to the robot table; accepted Telemetry passes the plausibility gate
//!    ([`TelemetryGate`]): a plausible pose updates the pose source, each plausible RSSI reading
//!    becomes a sample, implausible ones are counted per robot and reason and dropped;
//! 2. poll the newest `WheelCommands` (non-blocking), read the clock, ask the gate, and send
//!    each robot a Command or a Stop;
//! 3. every 200 ms, a Heartbeat to each robot;
//! 4. publish `RobotStates` and the iteration's RSSI batches;
//! 5. systemd watchdog; a summary line once per second.
//!
//! On shutdown every robot gets a Stop three times, 5 ms apart, and nothing more is published.
//! A `Bridge` dropped without [`Bridge::run`] finishing (a panic, an early return) still sends
//! the Stops.

use std::net::SocketAddr;
use std::time::Duration;

use dcm_msgs::monotonic_ns;
use dcm_wire::{Command, MAX_PACKET, NodeState};
use tracing::{debug, info, warn};

use crate::batch::{RssiBatcher, fill_batch};
use crate::convert::{fill_states, rssi_samples};
use crate::counters::{BridgeCounters, summary_line};
use crate::error::BridgeError;
use crate::gate::{CommandGate, GateDecision, RobotAction, StopCause, TelemetryGate};
use crate::ipc::IpcPorts;
use crate::net::{Recv, UdpLink};
use crate::outbound::Outbound;
use crate::pose::{PoseSource, TelemetryPose};
use crate::robots::{DropReason, Ingress, RobotTable};
use crate::settings::BridgeSettings;
use dcm_daemon::Lifecycle;

/// Heartbeats to each robot every this many ns (5 Hz).
pub const HEARTBEAT_PERIOD_NS: u64 = 200_000_000;
/// Stop packets sent to each robot at shutdown.
pub const SHUTDOWN_STOP_ROUNDS: u32 = 3;
/// Pause between the shutdown rounds.
pub const SHUTDOWN_STOP_GAP: Duration = Duration::from_millis(5);
/// Summary line (and IPC connection refresh) period.
pub const SUMMARY_PERIOD_NS: u64 = 1_000_000_000;

/// What the gate did last iteration, to log changes once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GateState {
    Forwarding,
    Stopping(StopCause),
}

/// The running bridge. Create it with [`Bridge::start`] (or [`Bridge::with_pose_source`]) on
/// the thread that runs it (iceoryx2 ports are not `Send`), then call [`Bridge::run`].
pub struct Bridge<P: PoseSource = TelemetryPose> {
    settings: BridgeSettings,
    link: UdpLink,
    ipc: IpcPorts,
    table: RobotTable,
    poses: P,
    telemetry_gate: TelemetryGate,
    gate: CommandGate,
    out: Outbound,
    rssi: RssiBatcher,
    counters: BridgeCounters,
    base_state: Vec<NodeState>,
    gate_state: Option<GateState>,
    next_heartbeat_ns: u64,
    last_summary_ns: u64,
    last_summary: BridgeCounters,
    robots_stopped: bool,
}

impl Bridge<TelemetryPose> {
    /// Binds the socket and opens the IPC ports, with poses from the robots' Telemetry.
    pub fn start(settings: BridgeSettings) -> Result<Self, BridgeError> {
        Self::with_pose_source(settings, TelemetryPose::new())
    }
}

impl<P: PoseSource> Bridge<P> {
    /// Binds the socket and opens the IPC ports, with poses from `poses`.
    pub fn with_pose_source(settings: BridgeSettings, poses: P) -> Result<Self, BridgeError> {
        settings
            .check()
            .map_err(|(key, reason)| BridgeError::Invalid { key, reason })?;
        let n = settings.robots.len();
        let (table, out) = link_for(&settings)?;
        let link = UdpLink::bind(settings.listen)?;
        let ipc = IpcPorts::open(&settings.ipc_prefix)?;
        let now = monotonic_ns();
        // Ids are 0..n in a site; a hand-built table may skip some: cover the largest.
        let ids = settings
            .robots
            .iter()
            .map(|r| usize::from(r.id) + 1)
            .max()
            .unwrap_or(0);
        Ok(Self {
            telemetry_gate: TelemetryGate::new(&settings.plausibility, ids),
            table,
            gate: CommandGate::new(settings.command_timeout_ms, settings.command_validity_ms),
            out,
            rssi: RssiBatcher::new(),
            counters: BridgeCounters::default(),
            base_state: vec![NodeState::Stopped; n],
            gate_state: None,
            next_heartbeat_ns: now,
            last_summary_ns: now,
            last_summary: BridgeCounters::default(),
            robots_stopped: false,
            settings,
            link,
            ipc,
            poses,
        })
    }

    /// The socket's bound address (useful with an ephemeral `bridge.listen` port).
    pub fn local_addr(&self) -> SocketAddr {
        self.link.local_addr()
    }

    /// The settings in force.
    pub fn settings(&self) -> &BridgeSettings {
        &self.settings
    }

    /// Counters so far.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// The robot table.
    pub fn robots(&self) -> &RobotTable {
        &self.table
    }

    /// The plausibility gate (its counters, also in [`BridgeCounters`]).
    pub fn telemetry_gate(&self) -> &TelemetryGate {
        &self.telemetry_gate
    }

    /// Runs until `life` asks for shutdown, then stops every robot and returns the counters.
    pub fn run(&mut self, life: &mut dyn Lifecycle) -> Result<BridgeCounters, BridgeError> {
        self.robots_stopped = false;
        life.ready();
        life.status("running");
        info!(
            listen = %self.local_addr(),
            robots = self.settings.robots.len(),
            prefix = %self.settings.ipc_prefix,
            rate_hz = self.settings.rate_hz,
            command_timeout_ms = self.settings.command_timeout_ms,
            "bridge running"
        );
        let mut buf = [0u8; MAX_PACKET + 1];
        let mut next_tick = monotonic_ns();
        while !life.shutdown_requested() {
            if life.take_reload() {
                self.reload();
            }
            self.receive_until(next_tick, &mut buf, life);
            if life.shutdown_requested() {
                break;
            }
            self.tick();
            life.watchdog();
            let now = monotonic_ns();
            if now.saturating_sub(self.last_summary_ns) >= SUMMARY_PERIOD_NS {
                self.summary(now, life);
            }
            let period = self.settings.period_ns();
            next_tick = next_tick.saturating_add(period);
            if next_tick <= now {
                self.counters.overruns += 1;
                debug!(late_ns = now - next_tick, "loop overrun: schedule reset");
                next_tick = now.saturating_add(period);
            }
        }
        self.shutdown(life);
        Ok(self.counters.clone())
    }

    /// Receives and handles datagrams until `deadline_ns` (or a shutdown request).
    fn receive_until(&mut self, deadline_ns: u64, buf: &mut [u8], life: &dyn Lifecycle) {
        loop {
            let now = monotonic_ns();
            if now >= deadline_ns || life.shutdown_requested() {
                return;
            }
            let wait = Duration::from_nanos(deadline_ns - now);
            match self.link.recv(buf, wait) {
                Recv::Datagram { len, src } => {
                    let rx_ns = monotonic_ns();
                    let bytes = buf.get(..len).unwrap_or(&[]);
                    self.on_datagram(bytes, src, rx_ns);
                }
                Recv::Idle => {}
                Recv::Error(e) => {
                    self.counters.recv_errors += 1;
                    debug!(error = %e, "recv failed");
                }
            }
        }
    }

    /// One datagram from `src`, received at `rx_ns`.
    fn on_datagram(&mut self, bytes: &[u8], src: SocketAddr, rx_ns: u64) {
        match self.table.on_datagram(bytes, src, rx_ns) {
            Ingress::Telemetry {
                index,
                seq,
                telemetry,
            } => {
                self.counters.telemetry += 1;
                let Some(id) = self.table.robots().get(index).map(|r| r.id) else {
                    return;
                };
                let gate = &mut self.telemetry_gate;
                // An implausible pose is counted and never replaces the last plausible one.
                if let Err(why) = gate.update_pose(&mut self.poses, id, &telemetry, seq, rx_ns) {
                    let n = gate.pose_counts().get(id, why);
                    if worth_logging(n) {
                        warn!(
                            robot = id,
                            reason = why.as_str(),
                            count = n,
                            x = telemetry.x_m,
                            y = telemetry.y_m,
                            "implausible pose dropped"
                        );
                    }
                }
                let table = &self.table;
                let rssi = &mut self.rssi;
                let mut overflow = 0u64;
                let n = rssi_samples(
                    id,
                    &telemetry,
                    rx_ns,
                    |peer| table.knows(peer),
                    |s| {
                        // Implausible readings are counted under the reporting robot and never
                        // forwarded.
                        if let Err(why) = gate.reading(&s, rx_ns) {
                            let n = gate.reading_counts().get(id, why);
                            if worth_logging(n) {
                                warn!(
                                    robot = id,
                                    peer = s.tx,
                                    reason = why.as_str(),
                                    count = n,
                                    rssi_dbm = s.rssi_db,
                                    age_ns = rx_ns.saturating_sub(s.stamp_ns),
                                    "implausible RSSI reading dropped"
                                );
                            }
                        } else if !rssi.push(s) {
                            overflow += 1;
                        }
                    },
                );
                self.counters.rssi_rejected += n.rejected;
                self.counters.rssi_lost += overflow;
            }
            Ingress::Heartbeat { index, heartbeat } => {
                self.counters.heartbeats_rx += 1;
                debug!(
                    robot = self.table.robots().get(index).map(|r| r.id),
                    state = ?heartbeat.state,
                    "heartbeat"
                );
            }
            Ingress::Dropped(reason) => match reason {
                DropReason::ForeignSource => {
                    debug!(%src, len = bytes.len(), "dropped: foreign source")
                }
                other => debug!(%src, reason = ?other, "dropped datagram"),
            },
        }
        self.counters.rx = *self.table.rx();
    }

    /// Steps 2-4 of the loop.
    fn tick(&mut self) {
        self.counters.ticks += 1;
        self.poses.poll(monotonic_ns());
        let polled = match self.ipc.commands.poll() {
            Ok(_) => true,
            Err(e) => {
                self.counters.poll_errors += 1;
                debug!(error = %e, "command poll failed: stopping this iteration");
                false
            }
        };
        self.counters.commands_received = self.ipc.commands.accepted();
        self.counters.commands_rejected = self.ipc.commands.rejected();
        self.sync_gate_counts();
        // Read the clock after polling: a message published meanwhile is not "from the future".
        let now = monotonic_ns();
        let msg = if polled {
            self.ipc.commands.get()
        } else {
            None
        };
        let decision = self.gate.decide(now, msg);
        log_gate_change(&mut self.gate_state, &decision, msg.map(|m| m.header.seq));
        if !decision.is_forward() {
            self.counters.stop_all_ticks += 1;
        }
        send_actions(
            &decision,
            now,
            &self.table,
            &self.link,
            &mut self.out,
            &mut self.counters,
            &mut self.base_state,
        );
        if now >= self.next_heartbeat_ns {
            self.send_heartbeats(now, None);
            self.next_heartbeat_ns = self.next_heartbeat_ns.saturating_add(HEARTBEAT_PERIOD_NS);
            if self.next_heartbeat_ns <= now {
                self.next_heartbeat_ns = now.saturating_add(HEARTBEAT_PERIOD_NS);
            }
        }
        self.publish(now);
    }

    /// Publishes the states and the waiting RSSI samples.
    fn publish(&mut self, now: u64) {
        let stale_ns = self.settings.stale_after_ms.saturating_mul(1_000_000);
        let table = &self.table;
        let poses: &dyn PoseSource = &self.poses;
        match self
            .ipc
            .states
            .publish_in_place(|m| fill_states(table, poses, now, stale_ns, m))
        {
            Ok(_) => self.counters.states_published += 1,
            Err(e) => {
                self.counters.publish_errors += 1;
                debug!(error = %e, "publishing RobotStates failed");
            }
        }
        self.publish_rssi();
    }

    /// Publishes the RSSI samples waiting in the batcher (every one is published or counted
    /// as lost).
    fn publish_rssi(&mut self) {
        let outbox = &mut self.ipc.rssi;
        let stats = self.rssi.publish(|chunk| {
            outbox
                .publish_in_place(|m| fill_batch(m, chunk))
                .map(|_| ())
        });
        self.counters.rssi_batches += stats.batches;
        self.counters.rssi_samples += stats.samples;
        self.counters.rssi_lost += stats.lost;
        self.counters.publish_errors += stats.failures;
        if stats.failures > 0 {
            debug!(lost = stats.lost, "publishing RssiBatch failed");
        }
    }

    /// A Heartbeat to every robot, with each robot's base state (or `state` for all).
    fn send_heartbeats(&mut self, now: u64, state: Option<NodeState>) {
        let now_us = now / 1_000;
        for (index, r) in self.table.robots().iter().enumerate() {
            let st = state
                .or_else(|| self.base_state.get(index).copied())
                .unwrap_or(NodeState::Stopped);
            match self.out.heartbeat(index, r.id, now_us, st, r.echo_us) {
                Ok(bytes) => match self.link.send_to(bytes, r.addr) {
                    Ok(()) => self.counters.heartbeats_sent += 1,
                    Err(e) => {
                        self.counters.send_errors += 1;
                        debug!(robot = r.id, error = %e, "heartbeat send failed");
                    }
                },
                Err(e) => {
                    self.counters.encode_errors += 1;
                    debug!(error = %e, "heartbeat encode failed");
                }
            }
        }
    }

    /// Sends every robot a Stop `rounds` times, [`SHUTDOWN_STOP_GAP`] apart.
    fn stop_all_robots(&mut self, rounds: u32) {
        let decision = GateDecision::StopAll(StopCause::BridgeShutdown);
        for round in 0..rounds {
            if round > 0 {
                std::thread::sleep(SHUTDOWN_STOP_GAP);
            }
            send_actions(
                &decision,
                monotonic_ns(),
                &self.table,
                &self.link,
                &mut self.out,
                &mut self.counters,
                &mut self.base_state,
            );
        }
        self.robots_stopped = true;
    }

    /// Stops the robots and says goodbye. Publishes no more states, but the readings taken
    /// since the last publish (telemetry received after the last tick) go out, so that none
    /// is lost uncounted at shutdown.
    fn shutdown(&mut self, life: &mut dyn Lifecycle) {
        life.stopping();
        life.status("stopping: robots sent Stop");
        info!("shutting down: stopping every robot");
        self.stop_all_robots(SHUTDOWN_STOP_ROUNDS);
        self.publish_rssi();
        self.send_heartbeats(monotonic_ns(), Some(NodeState::ShuttingDown));
        self.sync_gate_counts();
        let c = &self.counters;
        info!(
            telemetry = c.telemetry,
            commands_sent = c.commands_sent,
            stops_sent = c.stops_total(),
            states_published = c.states_published,
            rssi_samples = c.rssi_samples,
            rejected = c.rx.rejected(),
            implausible_poses = c.gated_poses.total(),
            implausible_readings = c.gated_readings.total(),
            "bridge stopped"
        );
        info!("totals: {}", c.totals_line());
    }

    /// Copies the gate's drop counts into the counters (once per iteration, not per packet).
    fn sync_gate_counts(&mut self) {
        self.counters.gated_poses = *self.telemetry_gate.pose_counts();
        self.counters.gated_readings = *self.telemetry_gate.reading_counts();
    }

    /// Re-reads the site file; applies the run-time-safe settings.
    fn reload(&mut self) {
        let Some(path) = self.settings.site_path.clone() else {
            warn!("reload requested, but the settings did not come from a file");
            return;
        };
        let new = match BridgeSettings::load(&path) {
            Ok(s) => s,
            Err(e) => {
                self.counters.reload_errors += 1;
                warn!(error = %e, "reload failed: keeping the running settings");
                return;
            }
        };
        let plan = self.settings.reload_plan(&new);
        for change in &plan.applied {
            info!("reload: applied {change}");
        }
        for change in &plan.needs_restart {
            warn!("reload: {change} needs a restart; keeping the running value");
        }
        if plan.applied.is_empty() && plan.needs_restart.is_empty() {
            info!("reload: no changes");
        }
        self.settings = self.settings.with_runtime_settings_of(&new);
        self.gate = CommandGate::new(
            self.settings.command_timeout_ms,
            self.settings.command_validity_ms,
        );
        self.counters.reloads += 1;
        info!("reload: {}", self.settings.summary());
    }

    /// The once-per-second summary line (and IPC connection refresh).
    fn summary(&mut self, now: u64, life: &mut dyn Lifecycle) {
        self.sync_gate_counts();
        let secs = (now.saturating_sub(self.last_summary_ns)) as f64 / 1e9;
        let delta = self.counters.since(&self.last_summary);
        let alive = self.table.alive_count(now);
        let n = self.table.robots().len();
        info!("{}", summary_line(&delta, secs, alive, n));
        for r in self.table.robots() {
            debug!(
                robot = r.id,
                alive = r.alive(now),
                telemetry = r.telemetry,
                heartbeats = r.heartbeats,
                state = ?r.robot_state,
                rtt_us = ?r.rtt_us,
                battery_mv = ?r.battery_mv,
                lost = r.rx.lost,
                rejected = r.rx.rejected(),
                "robot"
            );
        }
        life.status(&format!("robots alive {alive}/{n}"));
        if let Err(e) = self.ipc.update_connections() {
            debug!(error = %e, "updating IPC connections failed");
        }
        self.last_summary = self.counters.clone();
        self.last_summary_ns = now;
    }
}

impl<P: PoseSource> Drop for Bridge<P> {
    fn drop(&mut self) {
        if !self.robots_stopped {
            self.stop_all_robots(SHUTDOWN_STOP_ROUNDS);
        }
    }
}

impl<P: PoseSource> core::fmt::Debug for Bridge<P> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Bridge")
            .field("listen", &self.link.local_addr())
            .field("settings", &self.settings)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

/// The robot table and the packet builder for the settings' protocol: v2 under the keys in
/// `key_dir` (each robot's file must be mode 0600 and ours) in a fresh session, or, with
/// `insecure`, v1.
fn link_for(settings: &BridgeSettings) -> Result<(RobotTable, Outbound), BridgeError> {
    let n = settings.robots.len();
    if settings.insecure {
        warn!("protocol v1 (--insecure): robot packets are not authenticated");
        return Ok((RobotTable::new(&settings.robots), Outbound::new(n)));
    }
    let Some(dir) = &settings.key_dir else {
        return Err(BridgeError::Invalid {
            key: "key_dir",
            reason: "no key folder: give the site a key_dir (or run --insecure on a bench)".into(),
        });
    };
    let ids: Vec<u16> = settings.robots.iter().map(|r| r.id).collect();
    let keys = dcm_keys::load_dir(dir, &ids)?;
    let session = dcm_keys::next_session(&dir.join("bridge.session"))?;
    info!(robots = n, session, dir = %dir.display(), "protocol v2: authenticated frames");
    Ok((
        RobotTable::authenticated(&settings.robots, keys.clone()),
        Outbound::authenticated(keys, session),
    ))
}

/// Whether the `n`-th drop of a reason for a robot is logged: the first, then every 1000th
/// (all are counted).
fn worth_logging(n: u64) -> bool {
    n == 1 || n.is_multiple_of(1000)
}

/// Logs when the gate switches between forwarding and stopping (or changes its stop cause).
fn log_gate_change(last: &mut Option<GateState>, decision: &GateDecision<'_>, seq: Option<u64>) {
    let now = match decision {
        GateDecision::Forward { .. } => GateState::Forwarding,
        GateDecision::StopAll(c) => GateState::Stopping(*c),
    };
    if *last == Some(now) {
        return;
    }
    match now {
        GateState::Forwarding => info!(seq, "commands fresh: forwarding to the robots"),
        GateState::Stopping(StopCause::NoCommands) => {
            info!("no commands yet: holding every robot")
        }
        GateState::Stopping(c) => warn!(cause = c.as_str(), seq, "stopping every robot"),
    }
    *last = Some(now);
}

/// Sends each robot what `decision` says at `now`, counting every packet.
fn send_actions(
    decision: &GateDecision<'_>,
    now: u64,
    table: &RobotTable,
    link: &UdpLink,
    out: &mut Outbound,
    counters: &mut BridgeCounters,
    base_state: &mut [NodeState],
) {
    let now_us = now / 1_000;
    let stop_all = !decision.is_forward();
    for (index, r) in table.robots().iter().enumerate() {
        let action = decision.action_for(r.id, now);
        let (encoded, state) = match action {
            RobotAction::Drive {
                left,
                right,
                validity_ms,
                state_echo,
            } => (
                out.command(
                    index,
                    r.id,
                    now_us,
                    Command {
                        left,
                        right,
                        validity_ms,
                        stop: false,
                        state_echo,
                    },
                ),
                NodeState::Active,
            ),
            RobotAction::Stop(cause) => (
                out.stop(index, r.id, now_us, cause.wire_reason()),
                if stop_all {
                    NodeState::Stopped
                } else {
                    NodeState::Idle
                },
            ),
        };
        if let Some(s) = base_state.get_mut(index) {
            *s = state;
        }
        let bytes = match encoded {
            Ok(b) => b,
            Err(e) => {
                counters.encode_errors += 1;
                debug!(robot = r.id, error = %e, "encode failed");
                continue;
            }
        };
        match link.send_to(bytes, r.addr) {
            Ok(()) => match action {
                RobotAction::Drive { .. } => counters.commands_sent += 1,
                RobotAction::Stop(cause) => counters.count_stop(cause),
            },
            Err(e) => {
                counters.send_errors += 1;
                debug!(robot = r.id, error = %e, "send failed");
            }
        }
    }
}
