//! The ingest process: start-up (replay the log, open the ports, publish, `READY=1`), the loop
//! (poses -> pairing -> data rule -> log + GP -> snapshot) and shutdown (flush + fsync).
//!
//! One loop iteration, bounded in work:
//! 1. drain every waiting `RobotStates` message into the pose histories;
//! 2. take RSSI batches (each one whole) until [`RunOptions::max_samples_per_loop`] samples or
//!    [`RunOptions::max_loop_work`] is reached; the rest stays in the Inbox for the next loop;
//! 3. pair them, resolve held readings, apply the data rule to each reading; the accepted
//!    ones go into per-link slots ([`crate::merge`]); learn (persist, GP update) the ready
//!    slots for at most `ingest.learn_budget_ms`, merging the readings of a link that arrive
//!    while its sample waits (a 50-robot team reports ~49,000 readings/s, far more than the
//!    GP's ~1,000-3,000 updates/s at Q = 1000); take the poses again; one `refresh()` of
//!    alpha per loop;
//! 4. flush the log every [`RunOptions::flush_every`], publish the model at
//!    `ingest.publish_hz`, `update_connections()` so a late or restarted controller gets the
//!    history sample, `WATCHDOG=1`, a summary line every second;
//! 5. wait on the RSSI event (or [`RunOptions::idle_wait`]) when there is nothing left to do.

use std::time::{Duration, Instant};

use dcm_config::Site;
use dcm_core::unicycle::DriveParams;
use dcm_daemon::{Every, Lifecycle};
use dcm_msgs::ports::{DcmNode, Inbox, Outbox};
use dcm_msgs::{MAX_LINKS, ModelSnapshot, RobotStates, RssiBatch, monotonic_ns};
use tracing::{debug, info, warn};

use crate::error::IngestError;
use crate::gate::{LiveGate, RecordGate, map_bounds};
use crate::history::StampedPose;
use crate::learner::{Learner, Verdict};
use crate::merge::LinkMerger;
use crate::pairing::{DEFAULT_PENDING_CAPACITY, PairedSample, Pairer, PairingConfig};
use crate::samplelog::{LoadReport, SampleLog};
use crate::snapshot::{SnapshotMeta, SnapshotWriter};
use crate::stats::{IngestStats, LoopCounters};

/// Settings of the loop that are not in the site file.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Move an incompatible sample log aside instead of refusing to start.
    pub discard_state: bool,
    /// iceoryx2 node name.
    pub node_name: String,
    /// Stop taking RSSI batches in one loop after this many samples.
    pub max_samples_per_loop: usize,
    /// Stop taking RSSI batches in one loop after this much time.
    pub max_loop_work: Duration,
    /// Longest wait for RSSI data when idle (poses are polled at least this often).
    pub idle_wait: Duration,
    /// Log flush period.
    pub flush_every: Duration,
    /// Bound of the pairing's pending queue.
    pub pending_capacity: usize,
    /// Summary line period.
    pub summary_every: Duration,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            discard_state: false,
            node_name: "dcm-ingest".into(),
            max_samples_per_loop: 4096,
            max_loop_work: Duration::from_millis(50),
            idle_wait: Duration::from_millis(2),
            // One write(2) per loop that accepted samples: a kill -9 loses nothing that
            // reached the GP.
            flush_every: Duration::ZERO,
            pending_capacity: DEFAULT_PENDING_CAPACITY,
            summary_every: Duration::from_secs(1),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// What opening the log found.
    pub load: LoadReport,
    /// The counters at exit.
    pub stats: IngestStats,
    /// Active GP points at exit.
    pub gp_len: usize,
}

/// The ingest process's state (its ports are not `Send`: build it on the thread that runs it).
pub struct Ingest {
    gate: LiveGate,
    pairer: Pairer,
    learner: Learner,
    log: SampleLog,
    writer: SnapshotWriter,
    load: LoadReport,
    opts: RunOptions,
    publish_every: Duration,
    paired: Vec<PairedSample>,
    /// Accepted readings waiting for the learner, per link.
    merger: LinkMerger,
    /// Most learning time per loop.
    learn_budget: Duration,
    counters: LoopCounters,
    /// Sequence number of the last RSSI batch (gaps: batches overwritten in the queue).
    last_rssi_seq: Option<u64>,
    /// At most one warning per second per kind (the counters have the totals).
    gp_warn: Throttle,
    log_warn: Throttle,
    // Ports last: dropped after everything else, the node after its ports.
    states: Inbox<RobotStates>,
    rssi: Inbox<RssiBatch>,
    model: Outbox<ModelSnapshot>,
    _node: DcmNode,
}

impl Ingest {
    /// Opens and replays the log, then opens the ports. Nothing is published yet.
    pub fn start(site: &Site, opts: &RunOptions) -> Result<Ingest, IngestError> {
        let sc = &site.scenario;
        let cfg = &site.config;
        // The gates need the map's bounds (the world folder was checked by the site).
        let bounds = map_bounds(&dcm_world::OccupancyMap::load_dir(&cfg.world)?);
        let projection = DriveParams::default().projection;
        let mut learner = Learner::new(sc.data, sc.gp)?
            .with_gate(RecordGate::new(&cfg.plausibility, Some(bounds), projection))
            .with_replay_noise(cfg.robots.len());
        let gate = LiveGate::new(&cfg.plausibility, cfg.robots.len(), Some(bounds));
        let t0 = Instant::now();
        let (log, load) = SampleLog::open(&cfg.state_dir, &sc.data, opts.discard_state, |r| {
            learner.replay(r);
        })?;
        learner.refresh();
        let mut log = log;
        log.set_max_bytes(Some(cfg.ingest.max_log_mb.saturating_mul(1 << 20)));
        report_load(&load, &learner, t0.elapsed());
        let dropped = learner.gated_replay();
        if dropped.total() > 0 {
            warn!(
                "{}: {} logged record(s) failed the plausibility gates on replay and were not learned ({})",
                load.path.display(),
                dropped.total(),
                dropped.describe()
            );
        }
        let pairing = PairingConfig {
            max_gap_ns: cfg.ingest.max_pairing_gap_ms.saturating_mul(1_000_000),
            pending_capacity: opts.pending_capacity,
            projection: DriveParams::default().projection,
        };
        let pairer = Pairer::new(pairing, cfg.robots.len(), cfg.ingest.pose_history);
        let writer = SnapshotWriter::new(
            SnapshotMeta {
                sigma_f: sc.gp.sigma_f,
                length: sc.gp.length,
                eps: sc.data.eps,
                barrier: sc.barrier,
            },
            sc.gp.budget,
        );
        let ipc = |what: &'static str| move |source| IngestError::Ipc { what, source };
        let node =
            DcmNode::new(&opts.node_name, &cfg.ipc_prefix).map_err(ipc("create iceoryx2 node"))?;
        let states = node
            .inbox::<RobotStates>()
            .map_err(ipc("subscribe to robot states"))?;
        let rssi = node
            .waitable_inbox::<RssiBatch>()
            .map_err(ipc("subscribe to RSSI batches"))?;
        let model = node
            .outbox::<ModelSnapshot>()
            .map_err(ipc("open the model publisher"))?;
        info!(
            site = %cfg.name,
            prefix = %cfg.ipc_prefix,
            robots = cfg.robots.len(),
            "ports open"
        );
        let paired_cap = opts.max_samples_per_loop + MAX_LINKS + opts.pending_capacity;
        Ok(Ingest {
            gate,
            pairer,
            learner,
            log,
            writer,
            load,
            opts: opts.clone(),
            // publish_hz > 0 is validated by the site; absurdly low rates become hourly.
            publish_every: Duration::try_from_secs_f64(1.0 / cfg.ingest.publish_hz)
                .unwrap_or(Duration::from_secs(3600)),
            paired: Vec::with_capacity(paired_cap),
            merger: LinkMerger::new(cfg.robots.len(), sc.gp.merge_radius)
                .with_noise_estimate(sc.gp.noise_estimate),
            learn_budget: Duration::from_millis(cfg.ingest.learn_budget_ms),
            counters: LoopCounters::default(),
            last_rssi_seq: None,
            gp_warn: Throttle::new(Duration::from_secs(1)),
            log_warn: Throttle::new(Duration::from_secs(1)),
            states,
            rssi,
            model,
            _node: node,
        })
    }

    /// What opening the log found.
    pub fn load_report(&self) -> &LoadReport {
        &self.load
    }

    /// The learner (GP and counts).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// All counters now.
    pub fn stats(&self) -> IngestStats {
        let c = self.learner.counts();
        IngestStats {
            loop_: self.counters,
            pairing: *self.pairer.counts(),
            learn: *c,
            replayed: self.learner.replayed(),
            accepted: self
                .learner
                .samples_total()
                .saturating_sub(self.learner.replayed()),
            readings_accepted: self.learner.admitted(),
            merge: *self.merger.counts(),
            merge_pending: self.merger.pending_readings(),
            merge_ready: self.merger.ready_links(),
            deferred: self.learner.deferred(),
            gp_errors: self.learner.gp_errors(),
            gp_len: self.learner.gp().len(),
            pending: self.pairer.pending_len(),
            log: *self.log.counters(),
            gated_poses: *self.gate.pose_counts(),
            gated_readings: *self.gate.reading_counts(),
            gated_samples: *self.learner.gated_live(),
            gated_replay: *self.learner.gated_replay(),
        }
    }

    /// One loop iteration without waiting; returns true when it stopped taking RSSI batches
    /// at the per-loop cap (more may be waiting in the Inbox: do not sleep).
    pub fn step(&mut self) -> bool {
        self.counters.loops += 1;
        self.take_states();
        let capped = self.take_rssi();
        self.pairer.poll(monotonic_ns(), &mut self.paired);
        self.admit_paired();
        self.learn_ready();
        // The poses published while this loop learned (the service keeps only the newest two).
        self.take_states();
        if let Err(e) = self.model.update_connections() {
            self.counters.ipc_errors += 1;
            debug!("update_connections: {e}");
        }
        capped
    }

    fn take_states(&mut self) {
        let Self {
            states,
            pairer,
            counters,
            gate,
            ..
        } = self;
        let now = monotonic_ns();
        let r = states.drain(64, |msg| {
            counters.state_msgs += 1;
            if let Ok(robots) = msg.as_slice() {
                for r in robots {
                    counters.state_entries += 1;
                    // Implausible poses are counted by the gate and never enter the history.
                    if gate.pose(r.id, r.stamp_ns, r.x, r.y, now).is_ok() {
                        pairer.push_pose(r.id, StampedPose::new(r.stamp_ns, r.x, r.y, r.theta));
                    }
                }
            }
        });
        match r {
            Ok(st) => counters.msgs_rejected += st.rejected,
            Err(e) => {
                counters.ipc_errors += 1;
                debug!("receive robot states: {e}");
            }
        }
    }

    /// Takes whole batches up to the per-loop cap; true when it stopped at the cap.
    fn take_rssi(&mut self) -> bool {
        let Self {
            rssi,
            pairer,
            counters,
            paired,
            opts,
            last_rssi_seq,
            gate,
            ..
        } = self;
        let t0 = Instant::now();
        let mut taken = 0usize;
        loop {
            if taken >= opts.max_samples_per_loop || t0.elapsed() >= opts.max_loop_work {
                counters.capped_loops += 1;
                return true;
            }
            let now = monotonic_ns();
            let r = rssi.drain(1, |batch| {
                counters.batches += 1;
                let seq = batch.header.seq;
                // A gap: safe overflow overwrote batches we did not take in time (a restarted
                // bridge starts again at 1, which is no gap).
                if let Some(last) = *last_rssi_seq
                    && seq > last.saturating_add(1)
                {
                    counters.batches_lost += seq - last - 1;
                }
                *last_rssi_seq = Some(seq);
                if let Ok(samples) = batch.as_slice() {
                    counters.samples_received += samples.len() as u64;
                    taken += samples.len();
                    for s in samples {
                        // Implausible readings are counted by the gate, never paired.
                        if gate.reading(s, now).is_ok() {
                            pairer.offer(*s, now, paired);
                        }
                    }
                }
            });
            match r {
                Ok(st) if st.accepted + st.rejected == 0 => return false,
                Ok(st) => counters.msgs_rejected += st.rejected,
                Err(e) => {
                    counters.ipc_errors += 1;
                    debug!("receive RSSI: {e}");
                    return false;
                }
            }
        }
    }

    /// The data rule on every paired reading; the accepted ones go to the merger.
    fn admit_paired(&mut self) {
        let Self {
            paired,
            learner,
            merger,
            ..
        } = self;
        for p in paired.drain(..) {
            // Rejected, implausible and below-psi readings are counted by the learner.
            if let Ok(rec) = learner.admit(&p) {
                merger.offer(&rec);
            }
        }
    }

    /// Learns ready samples, oldest first, for at most the learning budget (at least one).
    fn learn_ready(&mut self) {
        if self.merger.ready_links() == 0 {
            return;
        }
        let t0 = Instant::now();
        let mut learned = 0u64;
        let errors_before = self.learner.gp_errors();
        let fallback = self.learner.gp().params().noise_var;
        while let Some((rec, weight)) = self.merger.pop_weighted() {
            let read_var = self.merger.reading_noise(rec.tx, rec.rx, fallback);
            match self
                .learner
                .learn_with_noise(&rec, weight, read_var, &mut self.log)
            {
                Verdict::Learned | Verdict::GpFailed => learned += 1,
                Verdict::BelowPsi | Verdict::Rejected | Verdict::Implausible(_) => {}
            }
            if t0.elapsed() >= self.learn_budget {
                break;
            }
        }
        if self.learner.gp_errors() > errors_before
            && self.gp_warn.allow()
            && let Some(e) = self.learner.last_gp_error()
        {
            warn!(
                errors = self.learner.gp_errors() - errors_before,
                "GP update failed (sample kept in the log): {e}"
            );
        }
        if learned > 0 {
            self.learner.refresh();
            debug!(learned, q = self.learner.gp().len(), "learned");
        }
    }

    /// Publishes the model now.
    pub fn publish(&mut self) {
        // Every sample a published model holds is in the log first (in the kernel's page
        // cache, which survives a kill -9 of this process): a restart never publishes less.
        if let Err(e) = self.log.flush() {
            self.counters.log_errors += 1;
            warn!("flushing the sample log before publishing failed: {e}");
        }
        let t0 = Instant::now();
        let total = self.learner.samples_total();
        let Self {
            model,
            writer,
            learner,
            ..
        } = self;
        let r = model.publish_in_place(|m| writer.fill(learner.gp_mut(), total, m));
        let ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let c = &mut self.counters;
        match r {
            Ok(receivers) => {
                c.published += 1;
                c.publish_last_ns = ns;
                c.publish_max_ns = c.publish_max_ns.max(ns);
                c.publish_sum_ns = c.publish_sum_ns.saturating_add(ns);
                debug!(
                    q = self.learner.gp().len(),
                    receivers,
                    us = ns / 1000,
                    "model published"
                );
            }
            Err(e) => {
                c.publish_errors += 1;
                warn!("publishing the model failed: {e}");
            }
        }
    }

    /// Flushes the log if due; errors are counted and reported.
    pub fn flush_log_if_due(&mut self) {
        let before = *self.log.counters();
        let r = self.log.flush_if_due(self.opts.flush_every);
        let after = *self.log.counters();
        if after.compactions > before.compactions {
            info!(
                removed = after.compacted - before.compacted,
                removed_total = after.compacted,
                bytes = self.log.good_len(),
                "sample log reached ingest.max_log_mb: compacted, oldest records removed"
            );
        }
        if let Err(e) = r {
            self.counters.log_errors += 1;
            if self.log_warn.allow() {
                warn!(
                    buffered = self.log.buffered(),
                    "{e} (records kept in memory, retried)"
                );
            }
        }
    }

    /// Waits for RSSI data for at most `timeout`.
    pub fn wait(&self, timeout: Duration) {
        match self.rssi.wait(timeout) {
            Ok(_) => {}
            Err(e) => {
                debug!("waiting for RSSI: {e}");
                std::thread::sleep(timeout);
            }
        }
    }

    /// Resolves held readings by the timeout rule, learns them, flushes and fsyncs the log.
    pub fn finish(mut self) -> Result<RunReport, IngestError> {
        self.take_states();
        self.pairer.poll(u64::MAX, &mut self.paired);
        self.admit_paired();
        self.learn_ready();
        // What the GP had no time for goes to the log only: a restart replays it.
        let Self {
            merger,
            learner,
            log,
            ..
        } = &mut self;
        merger.drain_all(|rec| learner.persist_only(rec, log));
        if self.learner.deferred() > 0 {
            info!(
                records = self.learner.deferred(),
                "waiting samples written to the log without a GP update (a restart learns them)"
            );
        }
        self.log.sync()?;
        Ok(RunReport {
            load: self.load.clone(),
            stats: self.stats(),
            gp_len: self.learner.gp().len(),
        })
    }
}

/// Lets one event through per period.
#[derive(Debug)]
struct Throttle {
    every: Duration,
    last: Option<Instant>,
}

impl Throttle {
    fn new(every: Duration) -> Self {
        Self { every, last: None }
    }

    fn allow(&mut self) -> bool {
        let now = Instant::now();
        match self.last {
            Some(t) if now.duration_since(t) < self.every => false,
            _ => {
                self.last = Some(now);
                true
            }
        }
    }
}

fn report_load(load: &LoadReport, learner: &Learner, took: Duration) {
    let path = load.path.display();
    if let Some(aside) = &load.discarded_to {
        warn!(
            "{path}: incompatible log moved to {} (--discard-state)",
            aside.display()
        );
    }
    if load.partial_header_bytes > 0 {
        warn!(
            "{path}: incomplete header ({} bytes, crash while creating it): started a new log",
            load.partial_header_bytes
        );
    }
    if load.scan.corrupt_spans > 0 {
        warn!(
            "{path}: skipped {} damaged record(s) in {} stretch(es), {} bytes",
            load.scan.corrupt_records, load.scan.corrupt_spans, load.scan.corrupt_bytes
        );
    }
    if load.truncated_record() {
        warn!(
            "{path}: last record truncated ({} of {} bytes, crash mid-write): ignored, file cut to the last good record",
            load.scan.tail_bytes,
            crate::samplelog::RECORD_LEN
        );
    } else if load.scan.corrupt_tail_records() > 0 {
        warn!(
            "{path}: damaged end ({} bytes, ~{} record(s)): ignored, file cut to the last good record",
            load.scan.tail_bytes,
            load.scan.corrupt_tail_records()
        );
    }
    info!(
        records = load.records(),
        q = learner.gp().len(),
        gp_errors = learner.gp_errors(),
        ms = took.as_millis() as u64,
        "{path}: {}",
        if load.created {
            "new sample log"
        } else {
            "sample log replayed"
        }
    );
}

/// Runs ingest until `life` asks to stop: start-up, `READY=1`, the loop, `STOPPING=1`,
/// flush + fsync. A reload request (SIGHUP) logs the totals: nothing is reloadable at run
/// time.
pub fn run(
    site: &Site,
    opts: &RunOptions,
    life: &mut dyn Lifecycle,
) -> Result<RunReport, IngestError> {
    life.status("replaying the sample log");
    let mut ingest = Ingest::start(site, opts)?;
    ingest.publish();
    life.ready();
    life.status("running");
    info!(
        q = ingest.learner().gp().len(),
        "ready: model published, learning"
    );
    let mut next_publish = Instant::now() + ingest.publish_every;
    let mut summary = Every::new(opts.summary_every);
    let mut prev = ingest.stats();
    while !life.shutdown_requested() {
        if life.take_reload() {
            info!(
                "SIGHUP: nothing is reloadable at run time (site, scenario and log level are read at start; restart to change them); totals since start: {}",
                ingest.stats().summary_since(&IngestStats::default())
            );
            if let Err(e) = ingest.log.flush() {
                warn!("{e}");
            }
        }
        let capped = ingest.step();
        ingest.flush_log_if_due();
        let now = Instant::now();
        if now >= next_publish {
            ingest.publish();
            next_publish += ingest.publish_every;
            if next_publish <= now {
                next_publish = now + ingest.publish_every;
            }
        }
        life.watchdog();
        if summary.due() {
            let cur = ingest.stats();
            info!("{}", cur.summary_since(&prev));
            prev = cur;
        }
        if !capped {
            let until_publish = next_publish.saturating_duration_since(Instant::now());
            ingest.wait(opts.idle_wait.min(until_publish));
        }
    }
    life.stopping();
    info!("shutting down: flushing and syncing the sample log");
    let report = ingest.finish()?;
    info!(
        "stopped; totals: {}",
        report.stats.summary_since(&IngestStats::default())
    );
    let st = &report.stats;
    let gated = [
        ("poses", &st.gated_poses),
        ("readings", &st.gated_readings),
        ("samples", &st.gated_samples),
        ("replayed records", &st.gated_replay),
    ];
    for (what, counts) in gated {
        if counts.total() > 0 {
            info!(
                "implausible {what} by robot since start: {}",
                counts.describe_robots()
            );
        }
    }
    Ok(report)
}
