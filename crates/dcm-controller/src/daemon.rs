//! The thin IPC loop around the [`Tick`] core. Per tick, never blocking:
//! 1. poll: newest states; new model snapshots (checked once each, last good kept); up to
//!    [`MAX_RSSI_BATCHES_PER_TICK`] RSSI batches into the reading table; new task places;
//!    a pending SIGHUP reload;
//! 2. the core ([`Tick::run`]);
//! 3. publish the commands (Normal or FallbackStop) and the status;
//! 4. record the tick time; hand a debug line (and once per second a summary) to the logger.
//!
//! [`Controller::run_lifecycle`] repeats this on the [`Pacer`]'s absolute schedule until the
//! daemon's [`Lifecycle`] asks for shutdown; [`Controller::shutdown`] then publishes
//! `ShutdownStop` a few times.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use dcm_daemon::{Every, Lifecycle, SdNotify};
use dcm_msgs::ports::IpcSample;
use dcm_msgs::{CommandMode, Message, ModelSnapshot, MsgError, StepOutcome, monotonic_ns};

use crate::error::ControllerError;
use crate::hold::{HoldChange, HoldTracker};
use crate::ipc::{NODE_NAME, Ports};
use crate::logger::{LogEvent, LogSender, Summary, TickLine};
use crate::model::{ModelSlot, Offer};
use crate::pacer::Pacer;
use crate::publish::{fill_commands, fill_status, fill_stop};
use crate::readings::ReadingTable;
use crate::reload::Reload;
use crate::setup::{ControllerSetup, Timing};
use crate::stats::TickRing;
use crate::tasks::Goals;
use crate::tick::{StopReason, Tick, TickInput, TickOutput};

/// Most RSSI batches taken per tick (the queue holds 32; the bridge sends a few per tick).
pub const MAX_RSSI_BATCHES_PER_TICK: usize = 8;

/// Most model samples looked at per tick (the queue holds one, plus the history).
pub const MODEL_RECEIVES_PER_TICK: usize = 2;

/// How often the shutdown stop is published.
pub const SHUTDOWN_REPEATS: usize = 3;

/// Pause between the shutdown stops.
pub const SHUTDOWN_GAP: Duration = Duration::from_millis(20);

/// A task hold (an uncertified tree link) lasting this long (s) is logged as a warning.
pub const HELD_WARN_S: f64 = 10.0;

/// Times of the last tick's stages (us).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopTimes {
    /// IPC poll.
    pub poll_us: u32,
    /// The core.
    pub core_us: u32,
    /// Publishing.
    pub publish_us: u32,
    /// Everything up to the published commands.
    pub total_us: u32,
    /// Copying a new model snapshot into the evaluation layout after publishing (0 when
    /// none arrived).
    pub prepare_us: u32,
}

fn us_between(a: Instant, b: Instant) -> u32 {
    u32::try_from(b.saturating_duration_since(a).as_micros()).unwrap_or(u32::MAX)
}

/// The controller daemon: ports, core and bookkeeping.
pub struct Controller {
    tick: Tick,
    out: TickOutput,
    readings: ReadingTable,
    // Declared before `ports`: the kept sample is returned before the subscriber goes away.
    models: ModelSlot<IpcSample<ModelSnapshot>>,
    goals: Goals,
    timing: Timing,
    ring: TickRing,
    summary_every: Every,
    last_summary: Instant,
    ticks_at_summary: u64,
    times: LoopTimes,
    log: LogSender,
    reload: Option<Receiver<Reload>>,
    ipc_errors: u64,
    tasks_rejected: u64,
    /// The team robots absent at the last tick (`TickOutput::absent`).
    last_absent: u128,
    overruns: u64,
    last_stop: Option<&'static str>,
    /// Task holds for the log ([`HELD_WARN_S`]).
    holds: HoldTracker,
    ports: Ports,
}

impl Controller {
    /// Opens the ports of the stack `prefix` and allocates everything for `setup`'s team.
    pub fn new(
        setup: &ControllerSetup,
        prefix: &str,
        log: LogSender,
        reload: Option<Receiver<Reload>>,
    ) -> Result<Self, ControllerError> {
        let ports = Ports::open(NODE_NAME, prefix)?;
        let rate = 1.0 / setup.timing.period_s();
        let mut log = log;
        log.send(LogEvent::Started(setup.describe()));
        Ok(Self {
            tick: Tick::new(setup),
            out: TickOutput::new(&setup.ids),
            readings: ReadingTable::new(&setup.ids),
            models: ModelSlot::new(setup.spec.eps, setup.spec.max_gp_points),
            goals: Goals::new(&setup.goals),
            timing: setup.timing,
            ring: TickRing::for_rate(rate),
            summary_every: Every::new(Duration::from_secs(1)),
            last_summary: Instant::now(),
            ticks_at_summary: 0,
            times: LoopTimes::default(),
            log,
            reload,
            ipc_errors: 0,
            tasks_rejected: 0,
            last_absent: 0,
            overruns: 0,
            last_stop: Some("start"),
            holds: HoldTracker::new(
                (HELD_WARN_S * 1e9 / setup.timing.period_ns.max(1) as f64) as u64,
            ),
            ports,
        })
    }

    /// The core (counters, report).
    pub fn tick_core(&self) -> &Tick {
        &self.tick
    }

    /// The last tick's output.
    pub fn output(&self) -> &TickOutput {
        &self.out
    }

    /// The last tick's stage times.
    pub fn times(&self) -> LoopTimes {
        self.times
    }

    /// The current task places.
    pub fn goals(&self) -> &Goals {
        &self.goals
    }

    /// The kept model snapshot's seq, if any.
    pub fn model_seq(&self) -> Option<u64> {
        self.models.current().map(|m| m.header.seq)
    }

    /// IPC errors since start.
    pub fn ipc_errors(&self) -> u64 {
        self.ipc_errors
    }

    /// Ticks skipped since start.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    fn ipc_error(&mut self, what: &'static str, error: MsgError) {
        self.ipc_errors += 1;
        // The first error and then every power of two: a broken port does not flood the log.
        if self.ipc_errors.is_power_of_two() {
            self.log.send(LogEvent::Ipc {
                what,
                error,
                count: self.ipc_errors,
            });
        }
    }

    /// Step 1: takes whatever arrived, without blocking.
    fn poll(&mut self, now: u64) {
        if let Err(e) = self.ports.states.poll() {
            self.ipc_error("poll robot states", e);
        }
        for _ in 0..MODEL_RECEIVES_PER_TICK {
            match self.ports.model.receive() {
                Ok(Some(sample)) => match self.models.offer(sample) {
                    Offer::Accepted { seq, q } => self.log.send(LogEvent::ModelAccepted { seq, q }),
                    Offer::Rejected { seq, reason } => {
                        self.log.send(LogEvent::ModelRejected { seq, reason })
                    }
                    Offer::Unchanged => {}
                },
                Ok(None) => break,
                Err(e) => {
                    self.ipc_error("receive model snapshot", e);
                    break;
                }
            }
        }
        let fut = self.timing.reading_future_ns;
        let readings = &mut self.readings;
        let (seq, count) = (&mut self.out.rssi_seq, &mut self.out.rssi_batches);
        if let Err(e) = self.ports.rssi.drain(MAX_RSSI_BATCHES_PER_TICK, |batch| {
            // Every drained batch counts, valid or not: the recorder sees the same ones.
            *seq = batch.header.seq;
            *count += 1;
            if let Ok(samples) = batch.as_slice() {
                readings.ingest(samples, now, fut);
            }
        }) {
            self.ipc_error("drain RSSI", e);
        }
        match self.ports.tasks.poll() {
            Ok(true) => {
                if let Some(t) = self.ports.tasks.get() {
                    let seq = t.header().seq;
                    match self.goals.apply_message(t) {
                        Ok(()) => self.log.send(LogEvent::TasksAccepted { seq }),
                        Err(reason) => {
                            self.tasks_rejected += 1;
                            self.log.send(LogEvent::TasksRejected { seq, reason });
                        }
                    }
                }
            }
            Ok(false) => {}
            Err(e) => self.ipc_error("poll task places", e),
        }
        if let Some(rx) = &self.reload {
            while let Ok(r) = rx.try_recv() {
                // All or nothing: the gain is checked before the goals are replaced.
                let applied = r.gain.is_finite()
                    && r.gain > 0.0
                    && self.goals.apply(r.goals()).is_ok()
                    && self.tick.set_gain(r.gain);
                if applied {
                    self.log.send(LogEvent::Reloaded { gain: r.gain });
                } else {
                    self.log.send(LogEvent::ReloadRejected {
                        reason: "invalid task places or task.gain",
                    });
                }
            }
        }
    }

    /// One whole tick (poll, core, publish, bookkeeping) at the current time.
    pub fn tick_once(&mut self) -> &TickOutput {
        let started = Instant::now();
        let now = monotonic_ns();
        self.poll(now);
        let polled = Instant::now();
        {
            let input = TickInput {
                now_ns: now,
                started,
                states: self.ports.states.get().and_then(|s| s.as_slice().ok()),
                model: self.models.view(),
                readings: &self.readings,
                goals: self.goals.as_slice(),
            };
            self.tick.run(&input, &mut self.out);
            self.out.states_seq = self.ports.states.get().map_or(0, |s| s.header().seq);
        }
        let computed = Instant::now();
        self.publish();
        let published = Instant::now();
        self.times = LoopTimes {
            poll_us: us_between(started, polled),
            core_us: us_between(polled, computed),
            publish_us: us_between(computed, published),
            total_us: us_between(started, published),
            prepare_us: 0,
        };
        self.ring.push(self.times.total_us);
        self.report();
        // A new snapshot is copied into the evaluation layout now, after the commands left.
        let t = Instant::now();
        if self.tick.prepare(self.models.view()) {
            self.times.prepare_us = us_between(t, Instant::now());
        }
        &self.out
    }

    /// Step 3: commands and status.
    fn publish(&mut self) {
        let validity = self.timing.command_validity_ms;
        let out = &self.out;
        if let Err(e) = self
            .ports
            .commands
            .publish_in_place(|m| fill_commands(m, out, validity))
        {
            self.ipc_error("publish wheel commands", e);
        }
        let counters = *self.tick.counters();
        let outcome = self.out.outcome;
        let out = &self.out;
        if let Err(e) = self
            .ports
            .status
            .publish_in_place(|m| fill_status(m, &counters, out, outcome))
        {
            self.ipc_error("publish status", e);
        }
    }

    /// Step 4: log events (queued, formatted on the logging thread).
    fn report(&mut self) {
        let tick = self.tick.counters().ticks;
        let stop = self.out.stop.map(|r| r.name());
        if stop != self.last_stop {
            match self.out.stop {
                Some(reason) => self.log.send(LogEvent::Stopped {
                    tick,
                    reason,
                    outcome: self.out.outcome,
                }),
                None => self.log.send(LogEvent::Resumed { tick }),
            }
            self.last_stop = stop;
        }
        if self.out.absent != self.last_absent && self.out.stop.is_none() {
            let flipped = self.out.absent ^ self.last_absent;
            for (k, &id) in self.tick.ids().iter().enumerate().take(u128::BITS as usize) {
                if flipped & (1 << k) != 0 {
                    self.log.send(LogEvent::RobotAbsent {
                        tick,
                        id,
                        absent: self.out.absent & (1 << k) != 0,
                    });
                }
            }
            self.last_absent = self.out.absent;
        }
        let held = self.out.task_held && !self.out.warming_up;
        let weakest = self.out.weakest_link;
        match self.holds.update(tick, held, self.out.stop.is_some()) {
            Some(HoldChange::Held(held_ticks)) => self.log.send(LogEvent::TaskHeld {
                tick,
                weakest,
                held_ticks,
            }),
            Some(HoldChange::Ended(held_ticks)) => {
                self.log.send(LogEvent::TaskReleased { tick, held_ticks })
            }
            None => {}
        }
        if self.log.enabled() && tracing::enabled!(tracing::Level::DEBUG) {
            let (links_us, tree_us, qp_us) = TickLine::stage_us(&self.out.times);
            self.log.send(LogEvent::Tick(TickLine {
                tick,
                mode: self.out.mode,
                qp: self.out.qp,
                gp_size: self.out.gp_size,
                tree_edges: self.out.tree.len(),
                rows: self.out.rows,
                slack: self.out.slack,
                poll_us: self.times.poll_us,
                links_us,
                tree_us,
                qp_us,
                publish_us: self.times.publish_us,
                total_us: self.times.total_us,
            }));
        }
        if self.summary_every.due() {
            let now = Instant::now();
            let tick_us = self.ring.p50_max().unwrap_or((0, 0));
            self.ring.clear();
            let summary = Summary {
                elapsed_s: now
                    .saturating_duration_since(self.last_summary)
                    .as_secs_f64(),
                ticks: tick - self.ticks_at_summary,
                counters: *self.tick.counters(),
                overruns: self.overruns,
                gp_size: self.out.gp_size,
                model_seq: self.out.model_seq,
                model_age_ms: self.out.model_age_ms,
                models: (self.models.accepted(), self.models.rejected()),
                tasks_rejected: self.tasks_rejected,
                readings: (self.readings.accepted(), self.readings.rejected()),
                ipc_errors: self.ipc_errors,
                log_dropped: self.log.dropped(),
                robots: (self.out.robots_alive, self.tick.ids().len()),
                tick_us,
                mode: self.out.mode,
                stop: self.out.stop,
            };
            self.log.send(LogEvent::Summary(summary));
            self.last_summary = now;
            self.ticks_at_summary = tick;
        }
    }

    /// Runs ticks on the fixed schedule until `life` asks for shutdown (a signal wakes the
    /// sleep). Calls [`Lifecycle::watchdog`] after every tick (with systemd, a datagram only
    /// when one is due).
    pub fn run_lifecycle(&mut self, life: &mut dyn Lifecycle) {
        let shutdown = Arc::clone(life.shutdown_flag());
        self.run_until(&shutdown, &mut || life.watchdog());
    }

    /// [`Controller::run_lifecycle`] with a bare shutdown flag and notify socket (tests,
    /// embedding).
    pub fn run(&mut self, shutdown: &AtomicBool, sd: &mut SdNotify) {
        self.run_until(shutdown, &mut || sd.watchdog());
    }

    fn run_until(&mut self, shutdown: &AtomicBool, watchdog: &mut dyn FnMut()) {
        let mut pacer = Pacer::new(self.timing.period_ns, monotonic_ns());
        while !shutdown.load(Ordering::Relaxed) {
            self.tick_once();
            watchdog();
            let missed = pacer.advance(monotonic_ns());
            if missed > 0 {
                self.overruns += missed;
                self.log.send(LogEvent::Overrun {
                    tick: self.tick.counters().ticks,
                    missed,
                });
            }
            if !pacer.sleep(shutdown) {
                break;
            }
        }
    }

    /// Publishes `ShutdownStop` to every robot `repeats` times, [`SHUTDOWN_GAP`] apart, with
    /// a status saying so. Blocking (the loop is over).
    pub fn shutdown(&mut self, repeats: usize) {
        self.log.send(LogEvent::ShuttingDown {
            tick: self.tick.counters().ticks,
        });
        self.out
            .set_stop(StepOutcome::Shutdown, StopReason::Shutdown);
        let validity = self.timing.command_validity_ms;
        for k in 0..repeats {
            let ids = self.tick.ids();
            if let Err(e) = self
                .ports
                .commands
                .publish_in_place(|m| fill_stop(m, ids, CommandMode::ShutdownStop, validity))
            {
                self.ipc_error("publish shutdown stop", e);
            }
            let counters = *self.tick.counters();
            let out = &self.out;
            if let Err(e) = self
                .ports
                .status
                .publish_in_place(|m| fill_status(m, &counters, out, StepOutcome::Shutdown))
            {
                self.ipc_error("publish status", e);
            }
            if k + 1 < repeats {
                std::thread::sleep(SHUTDOWN_GAP);
            }
        }
    }
}
