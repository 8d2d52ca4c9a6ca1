//! The robot's protocol logic without sockets: checks each datagram, drives the backend, runs
//! the watchdog, and builds Telemetry and Heartbeat packets. Time is injected.
//!
//! A node built with [`RobotNode::authenticated`] speaks protocol v2: every datagram must carry
//! a valid tag under the robot's key before any of it is looked at, and the base's packets are
//! ordered by `(session, sequence)` in a [`ReplayWindow`] that only authenticated packets move
//! (no time-out resynchronisation). [`RobotNode::new`] speaks the insecure v1 (bench only).

use std::time::Duration;

use dcm_wire::{
    BROADCAST_ID, Command, Direction, Header, Heartbeat, LinkKey, MAX_PACKET, MAX_PEERS, Message,
    NodeState, Packet, PeerRssi, ReplayVerdict, ReplayWindow, RxCounters, Security, SeqTracker,
    SeqVerdict, Telemetry, TxCounter, peek_v2,
};

use dcm_robot_model::{KheperaIv, RobotModel};

use crate::backend::{BackendError, RobotBackend};
use crate::saturate::saturate;
use crate::watchdog::{CommandWatchdog, WatchdogAction};

/// Settings of a [`RobotNode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeConfig {
    /// This robot's id (`0..=0xFFFE`).
    pub robot_id: u16,
    /// Command watchdog timeout (default 250 ms).
    pub timeout: Duration,
    /// Wheel-speed limit in units; faster commands are scaled down keeping direction.
    pub max_wheel: i16,
    /// Telemetry period (default 50 ms = 20 Hz).
    pub telemetry_period: Duration,
    /// Heartbeat period (default 200 ms = 5 Hz).
    pub heartbeat_period: Duration,
    /// v1 only: forget the base's sequence stream after this long without an accepted packet
    /// (1 s). v2 has no time-out resynchronisation (a higher session resynchronises).
    pub resync_after: Duration,
    /// First sequence number this robot sends (v1; a v2 node starts every session at 0).
    pub initial_seq: u32,
}

impl NodeConfig {
    /// Defaults of PROTOCOL.md section 5 for robot `robot_id`.
    pub fn new(robot_id: u16) -> Self {
        Self {
            robot_id,
            timeout: CommandWatchdog::DEFAULT_TIMEOUT,
            max_wheel: KheperaIv.max_wheel_units(),
            telemetry_period: Duration::from_millis(50),
            heartbeat_period: Duration::from_millis(200),
            resync_after: Duration::from_secs(1),
            initial_seq: 0,
        }
    }
}

/// Counters of a [`RobotNode`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeStats {
    /// Receive counters (accepted, each reject reason, lost).
    pub rx: RxCounters,
    /// Commands that set wheel speeds.
    pub commands_applied: u64,
    /// Stop packets and brake commands acted on.
    pub stops_commanded: u64,
    /// Stops caused by the watchdog.
    pub watchdog_stops: u64,
    /// Telemetry packets handed to the sender.
    pub telemetry_sent: u64,
    /// Heartbeat packets handed to the sender.
    pub heartbeats_sent: u64,
    /// Failed backend calls.
    pub backend_errors: u64,
    /// Packets that could not be encoded (e.g. non-finite odometry).
    pub encode_errors: u64,
    /// Failed socket sends.
    pub send_errors: u64,
    /// Applied Commands whose state echo matched one of this robot's recent Telemetry packets
    /// (the last [`ECHO_HISTORY`]); each adds its state age to the sums below.
    pub echoes_matched: u64,
    /// Applied Commands with a state echo that matched none of them (too old, or not ours).
    pub echoes_unmatched: u64,
    /// Applied Commands without a state echo (an older base, or no state of this robot used).
    pub echoes_absent: u64,
    /// State age of the newest matched echo (us): receive time of the Command minus the send
    /// time of the Telemetry it echoes, on this robot's clock.
    pub state_age_last_us: u64,
    /// Sum of the matched state ages (us); the mean is this over `echoes_matched`.
    pub state_age_sum_us: u64,
    /// Largest matched state age (us).
    pub state_age_max_us: u64,
}

impl NodeStats {
    /// Mean state age of the matched echoes (us), `None` before the first.
    pub fn state_age_mean_us(&self) -> Option<u64> {
        self.state_age_sum_us.checked_div(self.echoes_matched)
    }
}

/// How many of its newest Telemetry packets (sequence number, send time) a node remembers to
/// match Commands' state echoes against (PROTOCOL.md section 2.3): 1.6 s at 20 Hz. The echo
/// is the sequence number's low 8 bits, and these packets span far fewer than 256 sequence
/// numbers (Heartbeats share the counter at a quarter of the rate), so a match is unique.
pub const ECHO_HISTORY: usize = 32;

/// The send times of a node's newest Telemetry packets, by sequence number (a fixed ring).
#[derive(Debug, Clone, Copy)]
struct TelemetryHistory {
    sent: [(u32, Duration); ECHO_HISTORY],
    len: usize,
    next: usize,
}

impl TelemetryHistory {
    const fn new() -> Self {
        Self {
            sent: [(0, Duration::ZERO); ECHO_HISTORY],
            len: 0,
            next: 0,
        }
    }

    fn record(&mut self, seq: u32, at: Duration) {
        if let Some(slot) = self.sent.get_mut(self.next) {
            *slot = (seq, at);
        }
        self.next = (self.next + 1) % ECHO_HISTORY;
        self.len = (self.len + 1).min(ECHO_HISTORY);
    }

    /// Send time of the newest remembered Telemetry whose sequence number ends in `echo`.
    fn find(&self, echo: u8) -> Option<Duration> {
        (1..=self.len)
            .filter_map(|back| {
                self.sent
                    .get((self.next + ECHO_HISTORY - back) % ECHO_HISTORY)
            })
            .find(|(seq, _)| (seq & 0xFF) as u8 == echo)
            .map(|&(_, at)| at)
    }
}

/// Sends one encoded datagram to the base station.
pub type SendFn<'a> = dyn FnMut(&[u8]) -> std::io::Result<()> + 'a;

/// The robot client's state machine.
#[derive(Debug)]
pub struct RobotNode<B> {
    cfg: NodeConfig,
    backend: B,
    watchdog: CommandWatchdog,
    security: Security,
    rx_seq: SeqTracker,
    window: ReplayWindow,
    last_accept: Option<Duration>,
    tx: TxCounter,
    state: NodeState,
    base_state: Option<NodeState>,
    echo_ts: u64,
    next_telemetry: Duration,
    next_heartbeat: Duration,
    /// A stop that failed and is retried at every tick, with the state to report once done.
    stop_pending: Option<NodeState>,
    peers: Vec<PeerRssi>,
    /// The newest Telemetry packets sent, to match the Commands' state echoes.
    history: TelemetryHistory,
    stats: NodeStats,
}

fn micros(t: Duration) -> u64 {
    u64::try_from(t.as_micros()).unwrap_or(u64::MAX)
}

fn next_slot(prev: Duration, period: Duration, now: Duration) -> Duration {
    let next = prev.saturating_add(period);
    if next <= now {
        now.saturating_add(period)
    } else {
        next
    }
}

impl<B: RobotBackend> RobotNode<B> {
    /// An **insecure** node speaking protocol v1 (no authentication: anyone on the network can
    /// drive it). For a bench and for tests; robots use [`RobotNode::authenticated`]. In state
    /// Idle; the first Telemetry and Heartbeat go out at the first tick.
    pub fn new(cfg: NodeConfig, backend: B) -> Self {
        Self::with_security(cfg, backend, Security::Insecure, 0)
    }

    /// A node speaking protocol v2 under this robot's `key`, sending in session `session` (its
    /// boot counter, higher than in every earlier run: [`dcm_wire::TxCounter`]).
    pub fn authenticated(cfg: NodeConfig, backend: B, key: LinkKey, session: u32) -> Self {
        Self::with_security(cfg, backend, Security::Authenticated(key), session)
    }

    fn with_security(cfg: NodeConfig, backend: B, security: Security, session: u32) -> Self {
        let first_seq = if security.is_authenticated() {
            0
        } else {
            cfg.initial_seq
        };
        Self {
            cfg,
            backend,
            watchdog: CommandWatchdog::new(cfg.timeout),
            security,
            rx_seq: SeqTracker::new(),
            window: ReplayWindow::new(),
            last_accept: None,
            tx: TxCounter::new(session, first_seq),
            state: NodeState::Idle,
            base_state: None,
            echo_ts: 0,
            next_telemetry: Duration::ZERO,
            next_heartbeat: Duration::ZERO,
            stop_pending: None,
            peers: Vec::with_capacity(MAX_PEERS),
            history: TelemetryHistory::new(),
            stats: NodeStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.cfg
    }

    /// `true` when the node speaks the authenticated protocol v2.
    pub fn is_authenticated(&self) -> bool {
        self.security.is_authenticated()
    }

    /// v2: the newest accepted `(session, sequence)` of the base's stream.
    pub fn replay_window(&self) -> &ReplayWindow {
        &self.window
    }

    /// Counters so far.
    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }

    /// This robot's reported state.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// State of the base station from its last Heartbeat.
    pub fn base_state(&self) -> Option<NodeState> {
        self.base_state
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, mutably.
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// Consumes the node, returning the backend.
    pub fn into_backend(self) -> B {
        self.backend
    }

    /// Counts a datagram dropped because of its source address.
    pub fn count_foreign_source(&mut self) {
        self.stats.rx.foreign_source += 1;
    }

    /// The earliest instant at which [`RobotNode::on_tick`] has work: next Telemetry, next
    /// Heartbeat, or the watchdog deadline.
    pub fn next_wakeup(&self) -> Duration {
        let mut t = self.next_telemetry.min(self.next_heartbeat);
        if let Some(d) = self.watchdog.deadline() {
            t = t.min(d);
        }
        t
    }

    /// Handles one received datagram at `now`. Returns the kind acted upon, or `None` if the
    /// datagram was dropped (and counted).
    pub fn on_datagram(&mut self, now: Duration, bytes: &[u8]) -> Option<dcm_wire::Kind> {
        // v2, PROTOCOL.md section 3 step 5: a frame for another robot id is not checked against
        // this robot's key at all.
        if self.security.is_authenticated()
            && let Ok(claimed) = peek_v2(bytes)
            && claimed.robot_id != self.cfg.robot_id
        {
            self.stats.rx.wrong_robot += 1;
            return None;
        }
        let frame = match self.security.open(bytes, Direction::ToRobot) {
            Ok(f) => f,
            Err(e) => {
                self.stats.rx.record_decode_error(&e);
                tracing::debug!(error = %e, len = bytes.len(), "dropped datagram");
                return None;
            }
        };
        let packet = frame.packet;
        let header = packet.header;
        let kind = packet.message.kind();
        let broadcast = header.robot_id == BROADCAST_ID;
        // v2 has no broadcast: every packet is for one robot, under that robot's key.
        let broadcast_ok = frame.session.is_none()
            && matches!(packet.message, Message::Stop(_) | Message::Heartbeat(_));
        if header.robot_id != self.cfg.robot_id && !(broadcast && broadcast_ok) {
            self.stats.rx.wrong_robot += 1;
            return None;
        }
        if let Message::Telemetry(_) = packet.message {
            self.stats.rx.unexpected_kind += 1;
            return None;
        }
        if let Some(session) = frame.session {
            return self.on_authenticated(now, session, &header, packet.message);
        }
        if self
            .last_accept
            .is_some_and(|t| now.saturating_sub(t) >= self.cfg.resync_after)
        {
            self.rx_seq.reset();
        }
        let verdict = if broadcast {
            SeqVerdict::Accepted { lost: 0 }
        } else {
            self.rx_seq.check(header.seq)
        };
        if let Message::Stop(_) = packet.message {
            // A Stop is honoured whatever its sequence number.
            self.stats.rx.accepted += 1;
            if let SeqVerdict::Accepted { lost } = verdict {
                self.stats.rx.lost += u64::from(lost);
                self.accepted_at(now, &header);
            }
            self.honour_stop(now);
            return Some(kind);
        }
        self.stats.rx.record_seq(verdict);
        if !verdict.is_accepted() {
            return None;
        }
        self.accepted_at(now, &header);
        self.act(now, packet.message);
        Some(kind)
    }

    /// v2, after the tag verified: the replay window, then the message. Only here does the
    /// window move.
    fn on_authenticated(
        &mut self,
        now: Duration,
        session: u32,
        header: &Header,
        message: Message,
    ) -> Option<dcm_wire::Kind> {
        let kind = message.kind();
        let verdict = self.window.classify(session, header.seq);
        if let Message::Stop(_) = message {
            // An authenticated Stop is honoured even if old; it moves the window only if newer.
            self.stats.rx.accepted += 1;
            if let ReplayVerdict::Accepted { lost, new_session } = verdict {
                self.window.accept(session, header.seq);
                self.stats.rx.lost += u64::from(lost);
                self.stats.rx.new_sessions += u64::from(new_session);
                self.accepted_at(now, header);
            }
            self.honour_stop(now);
            return Some(kind);
        }
        self.stats.rx.record_replay(verdict);
        if !verdict.is_accepted() {
            return None;
        }
        self.window.accept(session, header.seq);
        self.accepted_at(now, header);
        self.act(now, message);
        Some(kind)
    }

    fn honour_stop(&mut self, now: Duration) {
        self.stats.stops_commanded += 1;
        self.advance(now);
        self.watchdog.on_stop();
        self.stop_motors(NodeState::Stopped);
    }

    fn act(&mut self, now: Duration, message: Message) {
        match message {
            Message::Command(cmd) => self.apply_command(now, &cmd),
            Message::Heartbeat(hb) => self.base_state = Some(hb.state),
            Message::Telemetry(_) | Message::Stop(_) => {}
        }
    }

    fn accepted_at(&mut self, now: Duration, header: &Header) {
        self.last_accept = Some(now);
        self.echo_ts = header.timestamp_us;
    }

    /// Brings the backend's clock to `now` so a speed change takes effect exactly then.
    fn advance(&mut self, now: Duration) {
        if let Err(e) = self.backend.advance(now) {
            self.backend_error("advance", &e);
        }
    }

    fn apply_command(&mut self, now: Duration, cmd: &Command) {
        self.advance(now);
        if cmd.stop {
            self.stats.stops_commanded += 1;
            self.watchdog.on_stop();
            self.stop_motors(NodeState::Idle);
            return;
        }
        let (left, right) = saturate(cmd.left, cmd.right, self.cfg.max_wheel);
        match self.backend.set_wheel_speeds(left, right) {
            Ok(()) => {
                self.watchdog.on_command(now, cmd.validity_ms);
                self.stop_pending = None;
                self.state = NodeState::Active;
                self.stats.commands_applied += 1;
                self.count_echo(now, cmd.state_echo);
            }
            Err(e) => {
                self.backend_error("set_wheel_speeds", &e);
                self.watchdog.on_stop();
                self.stop_motors(NodeState::Fault);
                self.state = NodeState::Fault;
            }
        }
    }

    /// Counts a Command's state echo and the age of the state behind it (metrics only: the
    /// echo never changes what the robot does).
    fn count_echo(&mut self, now: Duration, echo: Option<u8>) {
        let Some(echo) = echo else {
            self.stats.echoes_absent += 1;
            return;
        };
        match self.history.find(echo) {
            Some(sent) => {
                let age = micros(now.saturating_sub(sent));
                let s = &mut self.stats;
                s.echoes_matched += 1;
                s.state_age_last_us = age;
                s.state_age_sum_us = s.state_age_sum_us.saturating_add(age);
                s.state_age_max_us = s.state_age_max_us.max(age);
            }
            None => self.stats.echoes_unmatched += 1,
        }
    }

    fn backend_error(&mut self, what: &str, e: &BackendError) {
        self.stats.backend_errors += 1;
        tracing::warn!(call = what, error = %e, "backend call failed");
    }

    /// Stops the motors; on failure retries at every tick and reports Fault.
    fn stop_motors(&mut self, then: NodeState) {
        match self.backend.stop() {
            Ok(()) => {
                self.stop_pending = None;
                self.state = then;
            }
            Err(e) => {
                self.backend_error("stop", &e);
                self.stop_pending = Some(then);
                self.state = NodeState::Fault;
            }
        }
    }

    /// Periodic work at `now`: advance the backend, run the watchdog, send Telemetry and
    /// Heartbeat when due. `send` delivers one datagram to the base station.
    pub fn on_tick(&mut self, now: Duration, send: &mut SendFn<'_>) {
        self.advance(now);
        if let Some(then) = self.stop_pending {
            self.stop_motors(then);
        }
        if self.watchdog.poll(now) == WatchdogAction::StopNow {
            self.stats.watchdog_stops += 1;
            tracing::info!("no valid command within the timeout: motors stopped");
            self.stop_motors(NodeState::Idle);
        }
        if now >= self.next_telemetry {
            self.send_telemetry(now, send);
            self.next_telemetry = next_slot(self.next_telemetry, self.cfg.telemetry_period, now);
        }
        if now >= self.next_heartbeat {
            self.send_heartbeat(now, send);
            self.next_heartbeat = next_slot(self.next_heartbeat, self.cfg.heartbeat_period, now);
        }
    }

    /// Stops the motors and sends a final Heartbeat ShuttingDown. Call before exiting.
    pub fn shutdown(&mut self, now: Duration, send: &mut SendFn<'_>) -> Result<(), BackendError> {
        self.watchdog.on_stop();
        let result = self.backend.stop();
        if let Err(e) = &result {
            self.backend_error("stop", e);
        }
        self.state = NodeState::ShuttingDown;
        self.send_heartbeat(now, send);
        result
    }

    fn send_telemetry(&mut self, now: Duration, send: &mut SendFn<'_>) {
        let odo = match self.backend.read_odometry() {
            Ok(o) => o,
            Err(e) => {
                self.backend_error("read_odometry", &e);
                return;
            }
        };
        let battery_mv = match self.backend.read_battery_mv() {
            Ok(b) => b.filter(|&v| v != u16::MAX),
            Err(e) => {
                self.backend_error("read_battery_mv", &e);
                None
            }
        };
        let mut peers = std::mem::take(&mut self.peers);
        if let Err(e) = self.backend.read_peer_rssi(&mut peers) {
            self.backend_error("read_peer_rssi", &e);
            peers.clear();
        }
        if peers.len() > MAX_PEERS {
            // Keep the freshest readings.
            peers.sort_by_key(|p| p.age_ms);
            peers.truncate(MAX_PEERS);
        }
        let telemetry = Telemetry {
            x_m: odo.x_m as f32,
            y_m: odo.y_m as f32,
            theta_rad: odo.theta_rad as f32,
            left_speed: odo.left_speed,
            right_speed: odo.right_speed,
            battery_mv,
            peers,
        };
        let packet = Packet::new(self.next_header(now), Message::Telemetry(telemetry));
        if self.transmit(&packet, send) {
            self.stats.telemetry_sent += 1;
            self.history.record(packet.header.seq, now);
        }
        // Keep the peer buffer for the next report (no allocation per Telemetry).
        if let Message::Telemetry(t) = packet.message {
            self.peers = t.peers;
        }
    }

    fn send_heartbeat(&mut self, now: Duration, send: &mut SendFn<'_>) {
        let heartbeat = Heartbeat {
            state: self.state,
            echo_timestamp_us: self.echo_ts,
        };
        let packet = Packet::new(self.next_header(now), Message::Heartbeat(heartbeat));
        if self.transmit(&packet, send) {
            self.stats.heartbeats_sent += 1;
        }
    }

    fn next_header(&self, now: Duration) -> Header {
        Header {
            robot_id: self.cfg.robot_id,
            flags: 0,
            seq: self.tx.peek().1,
            timestamp_us: micros(now),
        }
    }

    /// Encodes and sends; advances the sequence number once encoded. `true` if handed to the
    /// socket.
    fn transmit(&mut self, packet: &Packet, send: &mut SendFn<'_>) -> bool {
        let mut buf = [0u8; MAX_PACKET];
        let session = self.tx.peek().0;
        let n = match self
            .security
            .seal(packet, Direction::ToBase, session, &mut buf)
        {
            Ok(n) => n,
            Err(e) => {
                self.stats.encode_errors += 1;
                tracing::warn!(error = %e, "cannot encode outgoing packet");
                return false;
            }
        };
        self.tx.advance();
        match send(buf.get(..n).unwrap_or(&[])) {
            Ok(()) => true,
            Err(e) => {
                self.stats.send_errors += 1;
                tracing::debug!(error = %e, "send failed");
                false
            }
        }
    }
}
