//! [`Fleet`]: the team of simulated robots on real UDP sockets, paced to the wall clock.
//!
//! One thread runs everything. Each physics tick it sleeps until the tick's wall time (sending
//! delayed datagrams when they fall due), integrates the robots ([`Team::begin_tick`]), takes
//! every waiting datagram from every socket through the inbound fault link and hands the due
//! ones to the robots, runs the robots' periodic work, passes what they send through the
//! outbound fault link to the base, and records a `truth.csv` row.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use dcm_world::scenario::ScenarioExt;
use dcm_world::{RssiField, TruthKind};

use crate::config::FleetConfig;
use crate::error::FleetError;
use crate::faults::{Faults, Link};
use crate::metrics::truth_metrics;
use crate::net::{bind_robots, drain, write_ports_file};
use crate::record::TruthWriter;
use crate::rssi::RssiModel;
use crate::seed::{Stream, rng_for};
use crate::start::start_poses;
use crate::summary::{FleetSummary, RobotSummary};
use crate::team::{RobotStatus, Team, TeamParams};
use crate::world::FleetWorld;

/// The fleet's state after the newest tick, for observers in the same process.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetStatus {
    /// Simulated time of the newest tick.
    pub time: Duration,
    /// Ticks run.
    pub ticks: u64,
    /// Every robot's state.
    pub robots: Vec<RobotStatus>,
    /// `true` once [`Fleet::run`] has stopped the robots and returned.
    pub finished: bool,
}

/// A shared view of [`FleetStatus`], updated every tick while the fleet runs.
#[derive(Debug, Clone, Default)]
pub struct StatusHandle {
    inner: Arc<Mutex<FleetStatus>>,
}

impl StatusHandle {
    /// A copy of the newest status.
    pub fn snapshot(&self) -> FleetStatus {
        self.inner
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn update(&self, f: impl FnOnce(&mut FleetStatus)) {
        f(&mut self.inner.lock().unwrap_or_else(PoisonError::into_inner));
    }
}

/// N simulated Khepera IV robots, each a real [`dcm_robot::RobotNode`] on its own socket.
#[derive(Debug)]
pub struct Fleet {
    cfg: FleetConfig,
    world: Arc<FleetWorld>,
    team: Team,
    sockets: Vec<UdpSocket>,
    addrs: Vec<SocketAddr>,
    inbound: Vec<Link>,
    outbound: Vec<Link>,
    send_errors: Vec<u64>,
    recv_errors: Vec<u64>,
    status: StatusHandle,
}

/// A start sequence number that differs between runs (PROTOCOL.md section 4).
fn clock_seq() -> u32 {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    (nanos as u32) ^ ((nanos >> 32) as u32) ^ std::process::id().rotate_left(16)
}

impl Fleet {
    /// Loads the world of `cfg.world_dir`, binds the sockets, writes the ports file.
    pub fn new(cfg: FleetConfig) -> Result<Fleet, FleetError> {
        cfg.validate()?;
        let world = Arc::new(FleetWorld::load(&cfg.world_dir)?);
        Fleet::with_world(cfg, world)
    }

    /// Like [`Fleet::new`] with an already built world (`cfg.world_dir` is ignored).
    pub fn with_world(cfg: FleetConfig, world: Arc<FleetWorld>) -> Result<Fleet, FleetError> {
        cfg.validate()?;
        let n = cfg.robot_count();
        let truth: &dyn RssiField = match cfg.truth {
            TruthKind::Smooth => &world.smooth,
            TruthKind::Nearest => &world.nearest,
        };
        if let Err(e) = cfg.scenario.validate(&world.map, truth) {
            tracing::warn!(error = %e, "the scenario does not validate against the world; running it anyway");
        }
        tracing::info!(truth = ?cfg.truth, "the robots read this field of the world's survey");
        let params = TeamParams {
            period: cfg.physics_period(),
            timeout: cfg.timeout,
            max_wheel: cfg.max_wheel,
            telemetry_period: Duration::from_secs_f64(1.0 / cfg.telemetry_hz),
            heartbeat_period: Duration::from_secs_f64(1.0 / cfg.heartbeat_hz),
            projection_m: cfg.projection_m,
            initial_seq: cfg.initial_seq.unwrap_or_else(clock_seq),
        };
        let starts = start_poses(&cfg.scenario, cfg.heading, cfg.projection_m);
        let model = RssiModel {
            world: Arc::clone(&world),
            kind: cfg.truth,
        };
        let mut team = Team::new(&starts, params, Some((model, cfg.seed)));
        if let Some(dir) = &cfg.key_dir {
            let key_err = |e: dcm_keys::KeyError| FleetError::config("key-dir", e.to_string());
            let ids: Vec<u16> = (0..n)
                .map(|i| u16::try_from(i).unwrap_or(u16::MAX - 1))
                .collect();
            let keys = dcm_keys::load_dir(dir, &ids).map_err(key_err)?;
            let session = dcm_keys::next_session(&dir.join("fleet.session")).map_err(key_err)?;
            team.authenticate(keys, session);
            tracing::info!(robots = n, session, dir = %dir.display(), "protocol v2: authenticated frames");
        } else {
            tracing::warn!("protocol v1 (insecure): the robots take unauthenticated commands");
        }
        let sockets = bind_robots(cfg.bind_ip, cfg.base_port, n)?;
        let addrs = sockets
            .iter()
            .map(|s| {
                s.local_addr().map_err(|source| FleetError::Socket {
                    addr: cfg.bind_ip.to_string(),
                    source,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(path) = cfg.ports_path() {
            write_ports_file(&path, &addrs)?;
        }
        let faults = Faults {
            loss: cfg.loss,
            delay: cfg.delay,
        };
        let links = |stream| {
            (0..n)
                .map(|i| Link::new(faults, rng_for(cfg.seed, i, stream)))
                .collect::<Vec<_>>()
        };
        let status = StatusHandle::default();
        let mut robots = vec![];
        team.statuses(&mut robots);
        status.update(|s| s.robots = robots);
        Ok(Fleet {
            inbound: links(Stream::Inbound),
            outbound: links(Stream::Outbound),
            send_errors: vec![0; n],
            recv_errors: vec![0; n],
            cfg,
            world,
            team,
            sockets,
            addrs,
            status,
        })
    }

    /// Robot i's socket address, by id.
    pub fn robot_addrs(&self) -> &[SocketAddr] {
        &self.addrs
    }

    /// The configuration.
    pub fn config(&self) -> &FleetConfig {
        &self.cfg
    }

    /// A handle on the state published every tick (take it before [`Fleet::run`]).
    pub fn status(&self) -> StatusHandle {
        self.status.clone()
    }

    /// Runs until `stop` becomes true or `cfg.duration` of simulated time has passed; then
    /// stops every robot (each sends its Heartbeat ShuttingDown), flushes `truth.csv`, writes
    /// `summary.txt` and returns the counters.
    pub fn run(mut self, stop: &AtomicBool) -> Result<FleetSummary, FleetError> {
        let mut recorder = match &self.cfg.record {
            Some(dir) => Some(TruthWriter::create(dir, self.team.len())?),
            None => None,
        };
        let start = Instant::now();
        let period = self.team.params().period;
        let record_every = u64::from(self.cfg.record_every);
        let eps = self.cfg.eps_db();
        let mut adj = Vec::new();
        let mut statuses = Vec::new();
        let mut sent = Vec::new();
        let mut late_ticks = 0u64;
        let mut result = Ok(());
        while !stop.load(Ordering::Relaxed) {
            let target = self.team.next_tick_time();
            if self.cfg.duration.is_some_and(|d| target > d) {
                break;
            }
            self.wait_until(start, target);
            let wall = start.elapsed();
            if wall > target.saturating_add(period) {
                late_ticks += 1;
                if late_ticks.is_power_of_two() {
                    tracing::warn!(late_ticks, behind = ?wall.saturating_sub(target), "physics is behind the wall clock");
                }
            }
            let tick = self.team.ticks();
            self.team.begin_tick();
            self.receive(wall);
            self.team
                .end_tick(&mut |i, bytes| sent.push((i, bytes.to_vec())));
            let now = self.team.now();
            for (i, bytes) in sent.drain(..) {
                if self.cfg.silence.iter().any(|s| s.covers(i, now)) {
                    // Fault injection: this robot's uplink is down.
                    continue;
                }
                if let Some(link) = self.outbound.get_mut(i) {
                    link.offer(wall, &bytes);
                }
            }
            self.send_due(wall);
            self.team.statuses(&mut statuses);
            if let Some(w) = recorder.as_mut()
                && tick.is_multiple_of(record_every)
            {
                let world = &self.world;
                let m = truth_metrics(
                    self.team.control_points(),
                    &world.smooth,
                    &world.nearest,
                    &|p| world.map.clearance(p),
                    eps,
                    &mut adj,
                );
                if let Err(e) = w.write_row(self.team.now(), &m, &statuses) {
                    result = Err(e);
                    break;
                }
            }
            let (now, ticks) = (self.team.now(), self.team.ticks());
            self.status.update(|s| {
                s.time = now;
                s.ticks = ticks;
                s.robots.clone_from(&statuses);
            });
        }
        self.finish(start, &mut sent);
        if let Some(w) = recorder {
            let flushed = w.finish();
            if result.is_ok() {
                result = flushed;
            }
        }
        let summary = self.summary(late_ticks);
        if let Some(dir) = &self.cfg.record {
            let written = summary.write_to(dir);
            if result.is_ok() {
                result = written;
            }
        }
        self.team.statuses(&mut statuses);
        self.status.update(|s| {
            s.robots.clone_from(&statuses);
            s.finished = true;
        });
        result.map(|()| summary)
    }

    /// Sleeps until wall time `target` (since `start`), sending delayed datagrams on time.
    fn wait_until(&mut self, start: Instant, target: Duration) {
        loop {
            let now = start.elapsed();
            self.send_due(now);
            if now >= target {
                return;
            }
            let wake = self
                .outbound
                .iter()
                .filter_map(Link::next_due)
                .fold(target, Duration::min);
            std::thread::sleep(wake.saturating_sub(now).max(Duration::from_micros(50)));
        }
    }

    /// Takes every waiting datagram into the inbound links and delivers the due ones.
    fn receive(&mut self, wall: Duration) {
        let base_ip = self.cfg.base.ip();
        let check_source = !base_ip.is_unspecified();
        for (i, socket) in self.sockets.iter().enumerate() {
            let (team, inbound) = (&mut self.team, &mut self.inbound);
            let stats = drain(socket, &mut |bytes, src| {
                if check_source && src.ip() != base_ip {
                    team.count_foreign_source(i);
                } else if let Some(link) = inbound.get_mut(i) {
                    link.offer(wall, bytes);
                }
            });
            if let Some(e) = self.recv_errors.get_mut(i) {
                *e = e.saturating_add(stats.errors);
            }
            if let Some(link) = self.inbound.get_mut(i) {
                while let Some(d) = link.pop_due(wall) {
                    self.team.deliver(i, &d);
                }
            }
        }
    }

    /// Sends every outbound datagram due at `now`.
    fn send_due(&mut self, now: Duration) {
        let base = self.cfg.base;
        for (i, (link, socket)) in self.outbound.iter_mut().zip(&self.sockets).enumerate() {
            while let Some(d) = link.pop_due(now) {
                if let Err(e) = socket.send_to(&d, base) {
                    tracing::debug!(robot = i, error = %e, "send failed");
                    if let Some(c) = self.send_errors.get_mut(i) {
                        *c = c.saturating_add(1);
                    }
                }
            }
        }
    }

    /// Stops the robots and sends everything still queued (the delay is not waited for).
    fn finish(&mut self, start: Instant, sent: &mut Vec<(usize, Vec<u8>)>) {
        self.team
            .shutdown(&mut |i, bytes| sent.push((i, bytes.to_vec())));
        let wall = start.elapsed();
        for (i, bytes) in sent.drain(..) {
            if let Some(link) = self.outbound.get_mut(i) {
                link.offer(wall, &bytes);
            }
        }
        let base = self.cfg.base;
        for (i, (link, socket)) in self.outbound.iter_mut().zip(&self.sockets).enumerate() {
            for d in link.drain_all() {
                if socket.send_to(&d, base).is_err()
                    && let Some(c) = self.send_errors.get_mut(i)
                {
                    *c = c.saturating_add(1);
                }
            }
        }
    }

    fn summary(&self, late_ticks: u64) -> FleetSummary {
        let robots = (0..self.team.len())
            .filter_map(|i| {
                let s = self.team.status(i)?;
                Some(RobotSummary {
                    id: s.id,
                    addr: *self.addrs.get(i)?,
                    stats: s.stats,
                    inbound: self.inbound.get(i)?.stats(),
                    outbound: self.outbound.get(i)?.stats(),
                    send_errors: self.send_errors.get(i).copied().unwrap_or(0),
                    recv_errors: self.recv_errors.get(i).copied().unwrap_or(0),
                })
            })
            .collect();
        FleetSummary {
            sim_time: self.team.now(),
            ticks: self.team.ticks(),
            late_ticks,
            robots,
        }
    }
}
