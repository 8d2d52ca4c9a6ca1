//! The monitor's state and loop.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use dcm_config::Site;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::link::BarrierForm;
use dcm_gateway::wire::RemoteStatus;
use dcm_msgs::{
    CommandMode, ControllerStatus, Message, ModelSnapshot, RobotStates, RssiBatch, StepOutcome,
    TaskPlaces, WheelCommands, monotonic_ns, robot_flags, status_flags,
};
use dcm_record::foxglove::messages::log::Level;
use dcm_record::scene::{self, RobotPose};
use dcm_record::topics::{
    self, Command, Commands, Readings, Setup, States, Status, Tasks, Tree, TreeEdge, finite,
};
use dcm_record::{Compression, RecordOptions, Recorder, snapshot};

use crate::map::MapGrid;

use crate::source::Source;

/// Readings older than this (relative to the controller's tick) are not in the measured
/// graph (the controller's own rule, `ReadingTable::current`).
const READING_MAX_AGE_NS: u64 = 1_000_000_000;

/// What to record and serve.
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorOptions {
    /// The recording's first file (`None`: no recording).
    pub mcap: Option<PathBuf>,
    /// Bound of one part (message bytes; 0: one file).
    pub max_bytes: u64,
    /// The live view's address (`None`: no live view).
    pub live: Option<SocketAddr>,
    /// Chunk compression of the recording.
    pub compression: Compression,
}

impl MonitorOptions {
    /// The site's `[monitor]` settings.
    pub fn of(site: &Site) -> Self {
        let m = &site.config.monitor;
        Self {
            mcap: m.record.then(|| {
                m.mcap
                    .clone()
                    .unwrap_or_else(|| site.config.state_dir.join("monitor/run.mcap"))
            }),
            max_bytes: m.max_file_mb.saturating_mul(1 << 20),
            live: m.live.then_some(m.ws_listen),
            // The site checked the name.
            compression: m.compression.parse().unwrap_or_default(),
        }
    }
}

/// What the monitor saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Robot states messages.
    pub states: u64,
    /// RSSI batches.
    pub rssi: u64,
    /// Wheel commands messages.
    pub commands: u64,
    /// Controller status messages.
    pub status: u64,
    /// New model snapshots.
    pub models: u64,
    /// New task places.
    pub tasks: u64,
    /// Messages that failed their checks (counted, not recorded).
    pub invalid: u64,
    /// Recording writes that failed (counted; the first is logged).
    pub write_errors: u64,
    /// Status ticks missing between two received ones (the monitor fell behind).
    pub status_gaps: u64,
    /// States messages missing between two received ones (sequence numbers skipped: the
    /// monitor fell behind by more than its queue, `Qos::RECORDER_QUEUE`).
    pub states_gaps: u64,
    /// `/dcm/map` grids written.
    pub maps: u64,
    /// States messages repeating the sequence number just taken (a source that resent it);
    /// dropped, not recorded twice. (A status may repeat its tick: the controller's shutdown
    /// status carries the last tick's counters.)
    pub duplicates: u64,
}

/// A snapshot as the map evaluates it.
type MapModel = Arc<(PackedGpBuf, BarrierForm)>;

/// One grid to compute: at `t_ns` (the log time of the poses it uses), with `model`, for the
/// chosen robot's control point.
struct MapJob {
    t_ns: u64,
    model: MapModel,
    robot: [f64; 2],
}

/// The learned map's state: the chosen robot, the newest snapshot, and the worker thread that
/// evaluates the GP over the grid (O(cells Q^2): seconds at 2000 points), so the monitor's
/// loop keeps draining its services meanwhile. One job at a time; a slow map refreshes less
/// often than `map_hz`, it never queues.
struct MapState {
    robot: usize,
    period_ns: u64,
    next_ns: u64,
    projection: f64,
    model: Option<MapModel>,
    jobs: std::sync::mpsc::SyncSender<MapJob>,
    done: std::sync::mpsc::Receiver<foxglove::messages::Grid>,
    busy: bool,
}

/// The monitor's state between messages (see the crate docs).
pub struct Monitor {
    rec: Recorder,
    ids: Vec<u16>,
    eps: f64,
    wall0: u64,
    mono0: u64,
    poses: Vec<Option<RobotPose>>,
    /// `[tx * n + rx]`: (dB, stamp).
    readings: Vec<(f64, u64)>,
    goals: Vec<[f64; 2]>,
    model_seq: Option<u64>,
    tasks_seq: Option<u64>,
    last_tick: Option<u64>,
    last_states_seq: Option<u64>,
    outcome: Option<u32>,
    held: bool,
    buf: Vec<u8>,
    counters: Counters,
    map: Option<MapState>,
}

fn outcome_of(code: u32) -> Result<StepOutcome, dcm_msgs::MsgError> {
    StepOutcome::try_from(code)
}

fn outcome_name(o: Result<StepOutcome, dcm_msgs::MsgError>) -> &'static str {
    match o {
        Ok(StepOutcome::Solved) => "solved",
        Ok(StepOutcome::Recovered) => "recovered",
        Ok(StepOutcome::FallbackStop) => "fallback_stop",
        Ok(StepOutcome::NoInput) => "no_input",
        Ok(StepOutcome::Shutdown) => "shutdown",
        Err(_) => "unknown",
    }
}

fn mode_name(m: Result<CommandMode, dcm_msgs::MsgError>) -> &'static str {
    match m {
        Ok(CommandMode::Normal) => "normal",
        Ok(CommandMode::FallbackStop) => "fallback_stop",
        Ok(CommandMode::ShutdownStop) => "shutdown_stop",
        Err(_) => "unknown",
    }
}

/// The map of `site`'s `[monitor]` settings over its world's bounds (`None`: off, or the
/// world cannot be read or the worker not started, with a warning).
fn map_state(site: &Site, eps: f64) -> Option<MapState> {
    let m = &site.config.monitor;
    if m.map_hz <= 0.0 {
        return None;
    }
    let robot = site
        .config
        .robots
        .iter()
        .position(|r| r.id == m.map_robot)?;
    let bounds = match dcm_world::OccupancyMap::load_dir(&site.config.world) {
        Ok(w) => {
            let b = w.bounds();
            [b.min.x, b.min.y, b.max.x, b.max.y]
        }
        Err(e) => {
            tracing::warn!("no /dcm/map: the world cannot be read: {e}");
            return None;
        }
    };
    let grid = MapGrid::new(bounds, m.map_cells)?;
    let (jobs, job_rx) = std::sync::mpsc::sync_channel::<MapJob>(1);
    let (done_tx, done) = std::sync::mpsc::sync_channel(1);
    let worker = std::thread::Builder::new()
        .name("dcm-monitor-map".into())
        .spawn(move || {
            let mut scratch = vec![];
            // Ends when the monitor drops its sender.
            while let Ok(j) = job_rx.recv() {
                let (gp, form) = &*j.model;
                let vals = grid.values(&gp.view(), form, eps, j.robot, &mut scratch);
                if done_tx.send(grid.grid(j.t_ns, &vals)).is_err() {
                    break;
                }
            }
        });
    if let Err(e) = worker {
        tracing::warn!("no /dcm/map: starting its thread: {e}");
        return None;
    }
    Some(MapState {
        robot,
        period_ns: (1e9 / m.map_hz) as u64,
        next_ns: 0,
        // The controller's and the ingest's Khepera IV drive constants.
        projection: dcm_core::unicycle::DriveParams::default().projection,
        model: None,
        jobs,
        done,
        busy: false,
    })
}

impl Monitor {
    /// A monitor of `site` writing to `rec`; records the setup and a first log line.
    pub fn new(site: &Site, mut rec: Recorder) -> Result<Self> {
        let ids: Vec<u16> = site.config.robots.iter().map(|r| r.id).collect();
        let n = ids.len();
        let sc = &site.scenario;
        let method = match sc.method {
            dcm_core::policy::Method::Mccst => format!("mccst-{}", sc.mccst.range),
            dcm_core::policy::Method::Oracle => "oracle".into(),
            dcm_core::policy::Method::Dcm => "dcm".into(),
        };
        let wall0 = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        let mono0 = monotonic_ns();
        rec.json(
            topics::SETUP,
            wall0,
            &Setup {
                source: "dcm-monitor".into(),
                scenario_name: sc.name.clone(),
                scenario_toml: std::fs::read_to_string(&site.config.scenario).ok(),
                steps: None,
                truth: None,
                method,
                publish_hz: site.config.ingest.publish_hz,
                ids: ids.clone(),
                obstacles: vec![],
                site: Some(site.path.display().to_string()),
            },
        )?;
        rec.log_line(
            wall0,
            Level::Info,
            "dcm-monitor",
            &format!(
                "site {}: {} robots, prefix {:?}",
                site.config.name, n, site.config.ipc_prefix
            ),
        )?;
        Ok(Self {
            rec,
            eps: sc.data.eps,
            wall0,
            mono0,
            poses: vec![None; n],
            readings: vec![(f64::NAN, 0); n * n],
            goals: sc.goals().iter().map(|g| [g.x, g.y]).collect(),
            ids,
            model_seq: None,
            tasks_seq: None,
            last_tick: None,
            last_states_seq: None,
            outcome: None,
            held: false,
            buf: vec![],
            counters: Counters::default(),
            map: map_state(site, sc.data.eps),
        })
    }

    /// The log time of a message received now.
    fn now(&self) -> u64 {
        self.wall0 + monotonic_ns().saturating_sub(self.mono0)
    }

    fn index(&self, id: u16) -> Option<usize> {
        self.ids.iter().position(|&i| i == id)
    }

    fn wrote(&mut self, r: Result<(), dcm_record::RecordError>) {
        if let Err(e) = r {
            if self.counters.write_errors == 0 {
                tracing::warn!("recording: {e} (further write errors are only counted)");
            }
            self.counters.write_errors += 1;
        }
    }

    fn log(&mut self, level: Level, msg: &str) {
        let t = self.now();
        let r = self.rec.log_line(t, level, "dcm-monitor", msg);
        self.wrote(r);
    }

    /// Robot states: `/dcm/states` (every robot), `/tf` and `/robots` (the robots flagged
    /// ALIVE).
    pub fn on_states(&mut self, m: &RobotStates) {
        let Ok(robots) = m.as_slice() else {
            self.counters.invalid += 1;
            return;
        };
        self.states(&States::from_robots(
            m.header().stamp_ns,
            m.header().seq,
            robots,
        ));
    }

    /// Robot states (from any source): `/dcm/states` (every robot), `/tf` and `/robots` (the
    /// robots flagged ALIVE with a finite pose).
    pub fn states(&mut self, msg: &States) {
        if self.last_states_seq == Some(msg.seq) {
            self.counters.duplicates += 1;
            return;
        }
        self.counters.states += 1;
        if let Some(last) = self.last_states_seq
            && msg.seq > last + 1
        {
            self.counters.states_gaps += msg.seq - last - 1;
        }
        self.last_states_seq = Some(msg.seq);
        let t = self.now();
        let mut poses = Vec::with_capacity(msg.robots.len());
        for r in &msg.robots {
            let p = RobotPose {
                id: r.id,
                x: r.x,
                y: r.y,
                theta: r.theta,
            };
            let alive = r.flags & robot_flags::ALIVE != 0
                && [r.x, r.y, r.theta].iter().all(|v| v.is_finite());
            if let Some(k) = self.index(r.id) {
                self.poses[k] = alive.then_some(p);
            }
            // A robot not heard from has no pose to show (the bridge publishes zeros).
            if alive {
                poses.push(p);
            }
        }
        let r = self.rec.json(topics::STATES, t, msg);
        self.wrote(r);
        let r = self.rec.tf(t, &scene::frame_transforms(t, &poses));
        self.wrote(r);
        let r = self.rec.robots(t, &scene::poses(t, &poses));
        self.wrote(r);
        self.map_if_due(t);
    }

    /// `/dcm/map`: writes a grid the worker finished (logged when it arrives; its own stamp
    /// is the time of the poses it used), and hands the worker the next one at its rate, once
    /// there is a snapshot and the chosen robot's pose.
    fn map_if_due(&mut self, t: u64) {
        let Some(map) = &mut self.map else {
            return;
        };
        let finished = map.done.try_recv().ok();
        if finished.is_some() {
            map.busy = false;
        }
        let next = if map.busy || t < map.next_ns {
            None
        } else if let (Some(model), Some(p)) = (&map.model, self.poses[map.robot]) {
            Some(MapJob {
                t_ns: t,
                model: model.clone(),
                // The robot's control point: the GP's inputs are control points.
                robot: [
                    p.x + map.projection * p.theta.cos(),
                    p.y + map.projection * p.theta.sin(),
                ],
            })
        } else {
            None
        };
        if let Some(job) = next {
            map.next_ns = t + map.period_ns;
            map.busy = map.jobs.try_send(job).is_ok();
        }
        if let Some(g) = finished {
            let now = self.now();
            let r = self.rec.grid(now, &g);
            self.counters.maps += 1;
            self.wrote(r);
        }
    }

    /// An RSSI batch: `/dcm/readings`.
    pub fn on_rssi(&mut self, m: &RssiBatch) {
        let Ok(msg) = Readings::of_batch(m) else {
            self.counters.invalid += 1;
            return;
        };
        self.readings(&msg);
    }

    /// An RSSI batch (from any source): `/dcm/readings`.
    pub fn readings(&mut self, msg: &Readings) {
        self.counters.rssi += 1;
        let n = self.ids.len();
        for s in &msg.samples {
            if let (Some(tx), Some(rx)) = (self.index(s.tx), self.index(s.rx)) {
                let slot = &mut self.readings[tx * n + rx];
                if s.stamp_ns >= slot.1 {
                    *slot = (s.rssi_db, s.stamp_ns);
                }
            }
        }
        let t = self.now();
        let r = self.rec.json(topics::READINGS, t, msg);
        self.wrote(r);
    }

    /// Wheel commands: `/dcm/commands`.
    pub fn on_commands(&mut self, m: &WheelCommands) {
        let Ok(cmds) = m.as_slice() else {
            self.counters.invalid += 1;
            return;
        };
        let msg = Commands {
            t_ns: m.header().stamp_ns,
            seq: m.header().seq,
            mode: mode_name(m.mode()).into(),
            commands: cmds
                .iter()
                .map(|c| Command {
                    id: c.id,
                    left: i32::from(c.left),
                    right: i32::from(c.right),
                    flags: c.flags,
                })
                .collect(),
        };
        self.commands(&msg);
    }

    /// Wheel commands (from the stack's host only: they are never on Zenoh):
    /// `/dcm/commands`.
    pub fn commands(&mut self, msg: &Commands) {
        self.counters.commands += 1;
        let t = self.now();
        let r = self.rec.json(topics::COMMANDS, t, msg);
        self.wrote(r);
    }

    /// lambda_2 of the measured graph at `now` (both directions >= eps, fresh).
    fn measured(&self, now: u64) -> (Vec<(u16, u16)>, f64) {
        let n = self.ids.len();
        let fresh = |k: usize| {
            let (v, s) = self.readings[k];
            v >= self.eps && now.saturating_sub(s) <= READING_MAX_AGE_NS
        };
        let mut adj = vec![false; n * n];
        let mut links = vec![];
        for i in 0..n {
            for j in i + 1..n {
                if fresh(i * n + j) && fresh(j * n + i) {
                    adj[i * n + j] = true;
                    adj[j * n + i] = true;
                    links.push((self.ids[i], self.ids[j]));
                }
            }
        }
        (links, dcm_core::graph::algebraic_connectivity(n, &adj))
    }

    /// The controller's status: `/dcm/status`, `/dcm/tree`, `/scene`, log lines on changes.
    pub fn on_status(&mut self, s: &ControllerStatus) {
        match RemoteStatus::of(s) {
            Some(r) => self.status(&r),
            None => self.counters.invalid += 1,
        }
    }

    /// The controller's status (from any source): `/dcm/status`, `/dcm/tree`, `/scene`, log
    /// lines on changes.
    pub fn status(&mut self, s: &RemoteStatus) {
        if s.tree_h.len() > s.tree.len() {
            self.counters.invalid += 1;
            return;
        }
        self.counters.status += 1;
        if let Some(last) = self.last_tick
            && s.tick > last + 1
        {
            self.counters.status_gaps += s.tick - last - 1;
        }
        self.last_tick = Some(s.tick);
        let t = self.now();
        let (links, lambda2) = self.measured(s.now_ns);
        let alive: Vec<RobotPose> = self.poses.iter().flatten().copied().collect();
        let mut d_min = f64::INFINITY;
        for (k, a) in alive.iter().enumerate() {
            for b in &alive[k + 1..] {
                d_min = d_min.min((a.x - b.x).hypot(a.y - b.y));
            }
        }
        let h = |v: Option<f64>| v.and_then(finite);
        let edges: Vec<TreeEdge> = s
            .tree
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let hh = s.tree_h.get(k).copied().unwrap_or([None, None]);
                TreeEdge {
                    a: e[0],
                    b: e[1],
                    h_ab: h(hh[0]),
                    h_ba: h(hh[1]),
                }
            })
            .collect();
        let outcome = outcome_name(outcome_of(s.outcome));
        let held = s.flags & status_flags::TASK_HELD != 0;
        let status = Status {
            t_ns: s.now_ns,
            tick: s.tick,
            outcome: outcome.into(),
            lambda2: Some(lambda2),
            d_min: finite(d_min),
            perturbation: s.perturbation.and_then(finite),
            tick_us: f64::from(s.last_step_us),
            slack: s.slack.and_then(finite),
            min_tree_h: s.min_tree_h.and_then(finite),
            gp_size: u64::from(s.gp_size),
            model_seq: s.model_seq,
            warming_up: s.flags & status_flags::WARMING_UP != 0,
            task_held: held,
            states_seq: s.states_seq,
            rssi_seq: s.rssi_seq,
            rssi_batches: s.rssi_batches,
            clock_stop: Status::clock_stop_of(s.flags),
        };
        let r = self.rec.json(topics::STATUS, t, &status);
        self.wrote(r);
        let goals: Vec<(u16, [f64; 2])> = self
            .ids
            .iter()
            .copied()
            .zip(self.goals.iter().copied())
            .collect();
        let r = self
            .rec
            .scene(t, &scene::scene(t, &alive, &edges, &links, &goals));
        self.wrote(r);
        let r = self.rec.json(
            topics::TREE,
            t,
            &Tree {
                t_ns: s.now_ns,
                edges,
            },
        );
        self.wrote(r);
        if self.outcome != Some(s.outcome) {
            let level = match outcome_of(s.outcome) {
                Ok(StepOutcome::Solved | StepOutcome::Recovered) => Level::Info,
                _ => Level::Warning,
            };
            self.log(
                level,
                &format!("tick {}: controller outcome {outcome}", s.tick),
            );
            self.outcome = Some(s.outcome);
        }
        if held != self.held {
            let msg = if held {
                format!(
                    "tick {}: task held, a tree link is not certified (min h {:.2} dB)",
                    s.tick,
                    s.min_tree_h.unwrap_or(f64::NAN)
                )
            } else {
                format!("tick {}: every tree link certified, task resumed", s.tick)
            };
            self.log(Level::Info, &msg);
            self.held = held;
        }
    }

    /// A model snapshot: `/dcm/model` once per new `seq`.
    pub fn on_model(&mut self, m: &ModelSnapshot) {
        let seq = m.header().seq;
        if self.model_seq == Some(seq) {
            return;
        }
        self.model_seq = Some(seq);
        let (Ok(x), Ok(alpha), Ok(chol), Ok(form)) =
            (m.inputs(), m.alphas(), m.chol_packed(), m.barrier())
        else {
            self.counters.invalid += 1;
            return;
        };
        self.counters.models += 1;
        if let Some(map) = &mut self.map {
            let gp = PackedGpBuf {
                x: x.to_vec(),
                alpha: alpha.to_vec(),
                chol: chol.to_vec(),
                sigma_f: m.sigma_f,
                length: m.length,
            };
            // A snapshot that fails the GP's checks is not evaluated (counted as invalid).
            map.model = match gp.view().validate() {
                Ok(()) => Some(Arc::new((gp, form))),
                Err(_) => {
                    self.counters.invalid += 1;
                    None
                }
            };
        }
        let lcb = match form {
            dcm_core::link::BarrierForm::Paper => None,
            dcm_core::link::BarrierForm::Lcb { beta, margin } => Some((beta, margin)),
        };
        snapshot::encode(
            seq,
            m.header().stamp_ns,
            lcb,
            m.sigma_f,
            m.length,
            x,
            alpha,
            chol,
            &mut self.buf,
        );
        let t = self.now();
        let buf = std::mem::take(&mut self.buf);
        let r = self.rec.raw(topics::MODEL, t, &buf);
        self.buf = buf;
        self.wrote(r);
        if self.counters.models == 1 || self.counters.models.is_multiple_of(20) {
            self.log(
                Level::Info,
                &format!("model snapshot {seq}: {} points", x.len()),
            );
        }
    }

    /// Task places: `/dcm/tasks` once per new `seq`.
    pub fn on_tasks(&mut self, m: &TaskPlaces) {
        let seq = m.header().seq;
        if self.tasks_seq == Some(seq) {
            return;
        }
        self.tasks_seq = Some(seq);
        let Ok(places) = m.as_slice() else {
            self.counters.invalid += 1;
            return;
        };
        self.tasks(&Tasks {
            t_ns: m.header().stamp_ns,
            places: places.to_vec(),
        });
    }

    /// New task places (from any source): `/dcm/tasks`.
    pub fn tasks(&mut self, msg: &Tasks) {
        if !msg.places.iter().flatten().all(|v| v.is_finite()) {
            self.counters.invalid += 1;
            return;
        }
        self.counters.tasks += 1;
        if msg.places.len() == self.goals.len() {
            self.goals.copy_from_slice(&msg.places);
        }
        let t = self.now();
        let r = self.rec.json(topics::TASKS, t, msg);
        self.wrote(r);
        self.log(
            Level::Info,
            &format!("task places received (stamp {} ns)", msg.t_ns),
        );
    }

    /// Counts a message that failed its checks (a source's malformed payload).
    pub fn invalid(&mut self, what: &str, why: &str) {
        if self.counters.invalid == 0 {
            tracing::warn!("{what}: {why} (further invalid messages are only counted)");
        }
        self.counters.invalid += 1;
    }

    /// What it saw.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Finishes the recording: a last log line, the index; returns the files.
    pub fn finish(mut self) -> Result<Vec<PathBuf>> {
        let c = self.counters;
        self.log(
            Level::Info,
            &format!(
                "stopping: {} states ({} missed), {} RSSI batches, {} commands, {} status ({} ticks missed), {} models, {} task places, {} invalid, {} duplicates, {} write errors",
                c.states, c.states_gaps, c.rssi, c.commands, c.status, c.status_gaps, c.models, c.tasks, c.invalid, c.duplicates, c.write_errors
            ),
        );
        Ok(self.rec.close()?)
    }
}

/// Runs the monitor of `site` until `stop` is set: takes what `source` delivers, records,
/// serves; returns what it saw.
pub fn run(
    site: &Site,
    opts: &MonitorOptions,
    source: &mut dyn Source,
    stop: &Arc<AtomicBool>,
) -> Result<Counters> {
    let rec = Recorder::new(opts.mcap.as_ref().map(|p| RecordOptions {
        path: p.clone(),
        max_bytes: opts.max_bytes,
        compression: opts.compression,
    }))
    .context("starting the recording")?;
    let server = match opts.live {
        Some(addr) => {
            let h = foxglove::WebSocketServer::new()
                .name(format!("dcm-monitor {}", site.config.name))
                .bind(addr.ip().to_string(), addr.port())
                .context(rec.context())
                // The live view gets what the app shows; the replay inputs stay in the file.
                .channel_filter_fn(|ch| {
                    !matches!(ch.topic(), topics::MODEL | topics::SETUP | topics::STATES)
                })
                .start_blocking()
                .with_context(|| format!("starting the live view on {addr}"))?;
            tracing::info!(
                "live view: ws://{}:{} (Foxglove: open connection, Foxglove WebSocket)",
                addr.ip(),
                h.port()
            );
            println!("dcm-monitor: live view on ws://{}:{}", addr.ip(), h.port());
            Some(h)
        }
        None => None,
    };
    if let Some(p) = &opts.mcap {
        tracing::info!("recording to {}", p.display());
    }
    let mut mon = Monitor::new(site, rec)?;
    let from = source.describe();
    tracing::info!("source: {from}");
    mon.log(Level::Info, &format!("source: {from}"));
    let mut summary = dcm_daemon::Every::new(Duration::from_secs(10));
    while !stop.load(Ordering::Relaxed) {
        let got = source.pump(&mut mon)?;
        if summary.due() {
            let c = mon.counters();
            tracing::info!(
                "{} states ({} missed), {} RSSI batches, {} commands, {} status ({} ticks missed), {} models, {} invalid",
                c.states,
                c.states_gaps,
                c.rssi,
                c.commands,
                c.status,
                c.status_gaps,
                c.models,
                c.invalid
            );
        }
        if got == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let c = mon.counters();
    let files = mon.finish()?;
    for f in &files {
        tracing::info!("wrote {}", f.display());
    }
    if let Some(h) = server {
        h.stop().wait_blocking();
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resent_states_message_is_counted_once_and_not_recorded_twice() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/site.toml");
        let site = Site::load(&path).unwrap();
        let mut mon = Monitor::new(&site, Recorder::new(None).unwrap()).unwrap();
        // 1, 2, 2 (resent), 4 (3 missed), then 2 again after 4: a new message (a restarted
        // bridge counts from anew), not a duplicate.
        for seq in [1, 2, 2, 4, 2] {
            mon.states(&States {
                t_ns: seq * 10,
                seq,
                robots: vec![],
            });
        }
        let c = mon.counters();
        assert_eq!((c.states, c.duplicates, c.states_gaps), (4, 1, 1));
    }
}
