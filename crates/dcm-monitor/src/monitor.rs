//! The monitor's state and loop.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use dcm_config::Site;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{
    CommandMode, ControllerStatus, Message, ModelSnapshot, RobotStates, RssiBatch, StepOutcome,
    TaskPlaces, WheelCommands, monotonic_ns, robot_flags, status_flags,
};
use dcm_record::foxglove::messages::log::Level;
use dcm_record::scene::{self, RobotPose};
use dcm_record::topics::{
    self, Command, Commands, Reading, Readings, Setup, States, Status, Tasks, Tree, TreeEdge,
    finite,
};
use dcm_record::{RecordOptions, Recorder, snapshot};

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
    outcome: Option<u32>,
    held: bool,
    buf: Vec<u8>,
    counters: Counters,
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
            outcome: None,
            held: false,
            buf: vec![],
            counters: Counters::default(),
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
        self.counters.states += 1;
        let t = self.now();
        let mut poses = Vec::with_capacity(robots.len());
        for r in robots {
            let p = RobotPose {
                id: r.id,
                x: r.x,
                y: r.y,
                theta: r.theta,
            };
            let alive = r.has(robot_flags::ALIVE);
            if let Some(k) = self.index(r.id) {
                self.poses[k] = alive.then_some(p);
            }
            // A robot not heard from has no pose to show (the bridge publishes zeros).
            if alive {
                poses.push(p);
            }
        }
        let msg = States::from_robots(m.header().stamp_ns, m.header().seq, robots);
        let r = self.rec.json(topics::STATES, t, &msg);
        self.wrote(r);
        let r = self.rec.tf(t, &scene::frame_transforms(t, &poses));
        self.wrote(r);
        let r = self.rec.robots(t, &scene::poses(t, &poses));
        self.wrote(r);
    }

    /// An RSSI batch: `/dcm/readings`.
    pub fn on_rssi(&mut self, m: &RssiBatch) {
        let Ok(samples) = m.as_slice() else {
            self.counters.invalid += 1;
            return;
        };
        self.counters.rssi += 1;
        let n = self.ids.len();
        for s in samples {
            if let (Some(tx), Some(rx)) = (self.index(s.tx), self.index(s.rx)) {
                let slot = &mut self.readings[tx * n + rx];
                if s.stamp_ns >= slot.1 {
                    *slot = (f64::from(s.rssi_db), s.stamp_ns);
                }
            }
        }
        let t = self.now();
        let msg = Readings {
            t_ns: m.header().stamp_ns,
            samples: samples
                .iter()
                .map(|s| Reading {
                    tx: s.tx,
                    rx: s.rx,
                    rssi_db: f64::from(s.rssi_db),
                    stamp_ns: s.stamp_ns,
                })
                .collect(),
        };
        let r = self.rec.json(topics::READINGS, t, &msg);
        self.wrote(r);
    }

    /// Wheel commands: `/dcm/commands`.
    pub fn on_commands(&mut self, m: &WheelCommands) {
        let Ok(cmds) = m.as_slice() else {
            self.counters.invalid += 1;
            return;
        };
        self.counters.commands += 1;
        let t = self.now();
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
        let r = self.rec.json(topics::COMMANDS, t, &msg);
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
        let Ok(tree) = s.tree() else {
            self.counters.invalid += 1;
            return;
        };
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
        let h = |v: f32| finite(f64::from(v));
        let edges: Vec<TreeEdge> = tree
            .iter()
            .zip(&s.tree_h)
            .map(|(e, hh)| TreeEdge {
                a: e[0],
                b: e[1],
                h_ab: h(hh[0]),
                h_ba: h(hh[1]),
            })
            .collect();
        let outcome = outcome_name(s.outcome());
        let held = s.flags & status_flags::TASK_HELD != 0;
        let status = Status {
            t_ns: s.now_ns,
            tick: s.tick,
            outcome: outcome.into(),
            lambda2: Some(lambda2),
            d_min: finite(d_min),
            perturbation: finite(s.perturbation),
            tick_us: f64::from(s.last_step_us),
            slack: finite(s.slack),
            min_tree_h: finite(s.min_tree_h),
            gp_size: u64::from(s.gp_size),
            model_seq: s.model_seq,
            warming_up: s.flags & status_flags::WARMING_UP != 0,
            task_held: held,
            states_seq: s.states_seq,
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
            let level = match s.outcome() {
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
                    s.tick, s.min_tree_h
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
        self.counters.tasks += 1;
        if places.len() == self.goals.len() {
            self.goals.copy_from_slice(places);
        }
        let t = self.now();
        let r = self.rec.json(
            topics::TASKS,
            t,
            &Tasks {
                t_ns: m.header().stamp_ns,
                places: places.to_vec(),
            },
        );
        self.wrote(r);
        self.log(Level::Info, &format!("task places {seq} received"));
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
                "stopping: {} states, {} RSSI batches, {} commands, {} status ({} ticks missed), {} models, {} task places, {} invalid, {} write errors",
                c.states, c.rssi, c.commands, c.status, c.status_gaps, c.models, c.tasks, c.invalid, c.write_errors
            ),
        );
        Ok(self.rec.close()?)
    }
}

/// Runs the monitor of `site` until `stop` is set: subscribes, records, serves; returns what
/// it saw.
pub fn run(site: &Site, opts: &MonitorOptions, stop: &Arc<AtomicBool>) -> Result<Counters> {
    let rec = Recorder::new(opts.mcap.as_ref().map(|p| RecordOptions {
        path: p.clone(),
        max_bytes: opts.max_bytes,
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
    let node = DcmNode::new("dcm-monitor", &site.config.ipc_prefix)?;
    let mut states = node.inbox::<RobotStates>()?;
    let mut rssi = node.inbox::<RssiBatch>()?;
    let mut commands = node.inbox::<WheelCommands>()?;
    let mut status = node.inbox::<ControllerStatus>()?;
    let mut model = node.latest::<ModelSnapshot>()?;
    let mut tasks = node.latest::<TaskPlaces>()?;
    let mut summary = dcm_daemon::Every::new(Duration::from_secs(10));
    while !stop.load(Ordering::Relaxed) {
        let mut got = 0;
        let mut bad = 0;
        // Order within one pass: states first, so a status's scene shows the newest poses.
        for d in [
            states.drain(64, |m| mon.on_states(m))?,
            rssi.drain(64, |m| mon.on_rssi(m))?,
            commands.drain(64, |m| mon.on_commands(m))?,
            status.drain(64, |m| mon.on_status(m))?,
        ] {
            got += d.accepted + d.rejected;
            bad += d.rejected;
        }
        mon.counters.invalid += bad;
        if model.poll()?
            && let Some(m) = model.get()
        {
            mon.on_model(m);
        }
        if tasks.poll()?
            && let Some(t) = tasks.get()
        {
            mon.on_tasks(t);
        }
        if summary.due() {
            let c = mon.counters();
            tracing::info!(
                "{} states, {} RSSI batches, {} commands, {} status ({} ticks missed), {} models",
                c.states,
                c.rssi,
                c.commands,
                c.status,
                c.status_gaps,
                c.models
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
