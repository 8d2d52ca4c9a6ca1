//! Logging off the hard loop. The loop never formats or writes a log line: it `try_send`s a
//! fixed-size [`LogEvent`] into a bounded channel (preallocated; a full channel drops the
//! event and counts it), and a logging thread turns events into `tracing` lines on stderr.
//! Per-tick lines are `debug`, the per-second summary `info`, state changes `warn`.

use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use dcm_core::qp::QpOutcome;
use dcm_msgs::{CommandMode, MsgError, StepOutcome};

use crate::error::ControllerError;
use crate::model::ModelReject;
use crate::tasks::TaskReject;
use crate::tick::{StopReason, TickCounters};

/// Events queued between the loop and the logging thread.
pub const LOG_CHANNEL_CAPACITY: usize = 256;

/// One tick, for the debug log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickLine {
    /// Tick number.
    pub tick: u64,
    /// Mode sent.
    pub mode: CommandMode,
    /// QP outcome, if the step ran.
    pub qp: Option<QpOutcome>,
    /// Model points.
    pub gp_size: usize,
    /// Tree edges.
    pub tree_edges: usize,
    /// Rows: collision, obstacle, connectivity.
    pub rows: [usize; 3],
    /// Recovery slack.
    pub slack: f64,
    /// IPC poll (us).
    pub poll_us: u32,
    /// Link evaluation (us).
    pub links_us: u32,
    /// Weights and tree (us).
    pub tree_us: u32,
    /// Rows and QP (us).
    pub qp_us: u32,
    /// Publishing (us).
    pub publish_us: u32,
    /// The whole tick (us).
    pub total_us: u32,
}

/// The per-second summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Seconds covered.
    pub elapsed_s: f64,
    /// Ticks in that time.
    pub ticks: u64,
    /// Core counters (totals since start).
    pub counters: TickCounters,
    /// Skipped ticks since start.
    pub overruns: u64,
    /// Model points, seq and age.
    pub gp_size: usize,
    /// Model seq (0: none).
    pub model_seq: u64,
    /// Model age (ms).
    pub model_age_ms: u32,
    /// Snapshots accepted / rejected since start.
    pub models: (u64, u64),
    /// Task-place messages rejected since start.
    pub tasks_rejected: u64,
    /// Readings stored / rejected since start.
    pub readings: (u64, u64),
    /// IPC errors since start.
    pub ipc_errors: u64,
    /// Log events dropped since start.
    pub log_dropped: u64,
    /// Robots alive / team size.
    pub robots: (usize, usize),
    /// Tick time median and max over the last second (us).
    pub tick_us: (u32, u32),
    /// Mode of the last tick.
    pub mode: CommandMode,
    /// Why the last tick stopped, if it did.
    pub stop: Option<StopReason>,
}

/// What the loop reports.
#[derive(Debug, Clone)]
pub enum LogEvent {
    /// Startup line, the setup description (formatted before the loop starts).
    Started(String),
    /// One tick (debug).
    Tick(TickLine),
    /// Once per second.
    Summary(Summary),
    /// A new snapshot is in use.
    ModelAccepted {
        /// Its seq.
        seq: u64,
        /// Its points.
        q: usize,
    },
    /// A snapshot was rejected; the previous one stays.
    ModelRejected {
        /// Its seq.
        seq: u64,
        /// Why.
        reason: ModelReject,
    },
    /// New task places are in use.
    TasksAccepted {
        /// The message's seq.
        seq: u64,
    },
    /// A team robot became absent (silent or unusable after being seen: a static obstacle at
    /// its last pose, out of the tree, the others go on) or came back.
    RobotAbsent {
        /// Tick number.
        tick: u64,
        /// Its id.
        id: u16,
        /// True: absent from now on; false: back in the team.
        absent: bool,
    },
    /// Task places were rejected.
    TasksRejected {
        /// The message's seq.
        seq: u64,
        /// Why.
        reason: TaskReject,
    },
    /// The team was stopped (logged on the change, not every tick).
    Stopped {
        /// Tick number.
        tick: u64,
        /// Why.
        reason: StopReason,
        /// The outcome reported.
        outcome: StepOutcome,
    },
    /// After the warm-up, the step holds the task: a tree link is not certified (h < 0), so
    /// the team only restores it. Logged when the hold starts (info: holds of a few ticks
    /// are the method at work) and once more, as a warning, when it has lasted
    /// [`crate::daemon::HELD_WARN_S`].
    TaskHeld {
        /// Tick number.
        tick: u64,
        /// The weakest tree link `[transmitter, receiver]` (robot ids) and its h (dB).
        weakest: Option<([u16; 2], f64)>,
        /// Ticks held so far (0: the hold starts).
        held_ticks: u64,
    },
    /// Every tree link is certified again; the task runs.
    TaskReleased {
        /// Tick number.
        tick: u64,
        /// Ticks the task was held.
        held_ticks: u64,
    },
    /// Commands flow (again).
    Resumed {
        /// Tick number.
        tick: u64,
    },
    /// Ticks were skipped.
    Overrun {
        /// Tick number.
        tick: u64,
        /// Skipped.
        missed: u64,
    },
    /// An iceoryx2 operation failed (rate-limited by the loop).
    Ipc {
        /// What was being done.
        what: &'static str,
        /// The error.
        error: MsgError,
        /// Errors of this kind so far.
        count: u64,
    },
    /// A SIGHUP reload was applied.
    Reloaded {
        /// New task gain.
        gain: f64,
    },
    /// A SIGHUP reload was refused by the loop.
    ReloadRejected {
        /// Why.
        reason: &'static str,
    },
    /// The loop is stopping the team for shutdown.
    ShuttingDown {
        /// Tick number.
        tick: u64,
    },
}

/// The loop's end of the channel.
#[derive(Debug)]
pub struct LogSender {
    tx: Option<SyncSender<LogEvent>>,
    dropped: u64,
}

impl LogSender {
    /// A sender that discards everything (tests, benchmarks).
    pub fn disabled() -> Self {
        Self {
            tx: None,
            dropped: 0,
        }
    }

    /// True when connected to a logging thread.
    pub fn enabled(&self) -> bool {
        self.tx.is_some()
    }

    /// Queues `e` without blocking; a full or closed channel drops it (counted).
    pub fn send(&mut self, e: LogEvent) {
        if let Some(tx) = &self.tx {
            match tx.try_send(e) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.dropped += 1;
                }
            }
        }
    }

    /// Events dropped since start.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// Starts the logging thread; it ends when the sender is dropped.
pub fn spawn_logger() -> Result<(LogSender, JoinHandle<()>), ControllerError> {
    let (tx, rx) = sync_channel(LOG_CHANNEL_CAPACITY);
    let handle = std::thread::Builder::new()
        .name("dcm-log".into())
        .spawn(move || drain(rx))
        .map_err(|source| ControllerError::Thread {
            name: "dcm-log",
            source,
        })?;
    Ok((
        LogSender {
            tx: Some(tx),
            dropped: 0,
        },
        handle,
    ))
}

fn drain(rx: Receiver<LogEvent>) {
    while let Ok(e) = rx.recv() {
        write(&e);
    }
}

fn mode_name(m: CommandMode) -> &'static str {
    match m {
        CommandMode::Normal => "normal",
        CommandMode::FallbackStop => "fallback_stop",
        CommandMode::ShutdownStop => "shutdown_stop",
    }
}

fn us(s: f64) -> u32 {
    (s * 1e6).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

impl TickLine {
    /// Stage times of the step in us from seconds (links, tree, qp).
    pub fn stage_us(times: &dcm_core::step::StageTimes) -> (u32, u32, u32) {
        (us(times.links), us(times.tree), us(times.qp))
    }
}

/// Writes one event as a log line (on the logging thread).
pub fn write(e: &LogEvent) {
    match e {
        LogEvent::Started(s) => tracing::info!("controller running: {s}"),
        LogEvent::Tick(t) => tracing::debug!(
            "tick {} {} qp {} | gp {} tree {} rows {}/{}/{} slack {:.3} | poll {} links {} tree {} qp {} publish {} total {} us",
            t.tick,
            mode_name(t.mode),
            t.qp.map_or("-", QpOutcome::name),
            t.gp_size,
            t.tree_edges,
            t.rows[0],
            t.rows[1],
            t.rows[2],
            t.slack,
            t.poll_us,
            t.links_us,
            t.tree_us,
            t.qp_us,
            t.publish_us,
            t.total_us,
        ),
        LogEvent::Summary(s) => {
            let c = &s.counters;
            let rate = if s.elapsed_s > 0.0 {
                s.ticks as f64 / s.elapsed_s
            } else {
                0.0
            };
            tracing::info!(
                "{rate:.1} Hz | mode {}{} | deadline misses {} overruns {} | qp failures {} (infeasible {}, timeout {}, numerical {}) recoveries {} | task held {} ticks | stale-state stops {} | gp {} points seq {} age {} ms (snapshots ok {} rejected {}) | robots alive {}/{} | tick p50 {} us max {} us | readings {} rejected {} | ipc errors {} log dropped {}",
                mode_name(s.mode),
                s.stop.map(|r| format!(" ({r})")).unwrap_or_default(),
                c.deadline_misses,
                s.overruns,
                c.qp_failures,
                c.qp_infeasible,
                c.qp_timeout,
                c.qp_numerical_error,
                c.recoveries,
                c.task_held,
                c.stale_states,
                s.gp_size,
                s.model_seq,
                s.model_age_ms,
                s.models.0,
                s.models.1,
                s.robots.0,
                s.robots.1,
                s.tick_us.0,
                s.tick_us.1,
                s.readings.0,
                s.readings.1,
                s.ipc_errors,
                s.log_dropped,
            );
        }
        LogEvent::ModelAccepted { seq, q } => {
            tracing::info!("model snapshot seq {seq} accepted: {q} points")
        }
        LogEvent::ModelRejected { seq, reason } => tracing::warn!(
            "model snapshot seq {seq} rejected ({reason}); keeping the last good model"
        ),
        LogEvent::TasksAccepted { seq } => tracing::info!("task places seq {seq} in use"),
        LogEvent::RobotAbsent { tick, id, absent } => {
            if *absent {
                tracing::warn!(
                    "tick {tick}: robot {id} is silent: a static obstacle at its last pose, out of the tree; the others go on"
                )
            } else {
                tracing::info!("tick {tick}: robot {id} reports again and rejoins the team")
            }
        }
        LogEvent::TasksRejected { seq, reason } => {
            tracing::warn!("task places seq {seq} rejected: {reason}")
        }
        LogEvent::Stopped {
            tick,
            reason,
            outcome,
        } => tracing::warn!("tick {tick}: stopping the team ({reason}; outcome {outcome:?})"),
        LogEvent::Resumed { tick } => tracing::info!("tick {tick}: sending commands (mode normal)"),
        LogEvent::TaskHeld {
            tick,
            weakest,
            held_ticks,
        } => {
            let link = match weakest {
                Some(([a, b], h)) => {
                    format!("tree link {a} -> {b} is not certified (h = {h:.2} dB)")
                }
                None => "a tree link is not certified".to_string(),
            };
            if *held_ticks == 0 {
                tracing::info!("tick {tick}: task held: {link}; the team restores it");
            } else {
                tracing::warn!(
                    "tick {tick}: task held for {held_ticks} ticks: {link}; a team that stays \
                     held started in links too weak to certify (see deploy/systemd/README.md)"
                );
            }
        }
        LogEvent::TaskReleased { tick, held_ticks } => tracing::info!(
            "tick {tick}: every tree link certified; task resumed after {held_ticks} held tick(s)"
        ),
        LogEvent::Overrun { tick, missed } => {
            tracing::warn!("tick {tick} overran its period: {missed} tick(s) skipped")
        }
        LogEvent::Ipc { what, error, count } => {
            tracing::error!("{what} failed ({count} so far): {error}")
        }
        LogEvent::Reloaded { gain } => tracing::info!("reload applied: task.gain {gain}"),
        LogEvent::ReloadRejected { reason } => tracing::warn!("reload refused: {reason}"),
        LogEvent::ShuttingDown { tick } => {
            tracing::info!("tick {tick}: shutdown requested, stopping the team")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_channel_drops_and_counts_instead_of_blocking() {
        let (tx, rx) = sync_channel(1);
        let mut log = LogSender {
            tx: Some(tx),
            dropped: 0,
        };
        for tick in 0..3 {
            log.send(LogEvent::Resumed { tick });
        }
        assert_eq!(log.dropped(), 2);
        assert!(matches!(rx.try_recv(), Ok(LogEvent::Resumed { tick: 0 })));
        drop(rx);
        log.send(LogEvent::Resumed { tick: 9 });
        assert_eq!(log.dropped(), 3);
        let mut off = LogSender::disabled();
        off.send(LogEvent::Resumed { tick: 0 });
        assert!(!off.enabled());
        assert_eq!(off.dropped(), 0);
        // Every event formats without panicking (no subscriber: the macros are no-ops, but
        // the match arms and Display impls run).
        write(&LogEvent::Stopped {
            tick: 1,
            reason: StopReason::Deadline { elapsed_us: 5 },
            outcome: StepOutcome::FallbackStop,
        });
        write(&LogEvent::TaskHeld {
            tick: 2,
            weakest: Some(([3, 4], -1.5)),
            held_ticks: 0,
        });
        write(&LogEvent::TaskHeld {
            tick: 2,
            weakest: None,
            held_ticks: 200,
        });
        write(&LogEvent::TaskReleased {
            tick: 3,
            held_ticks: 1,
        });
    }
}
