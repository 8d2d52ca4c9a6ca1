//! Replay of a daemon run recorded by `dcm-monitor`: the controller's own tick
//! ([`dcm_controller::Tick`], built by the daemon's [`ControllerSetup::from_site`]) runs again
//! on each recorded tick's inputs — the robot states it used (`states_seq` of its status),
//! the model snapshot it used (`model_seq`, from the recording's exact snapshot records), the
//! readings, the task places, at the tick's own clock (`now_ns`) — and its wheel commands
//! and tree are compared with the recorded ones.
//!
//! The readings are pinned the same way: each status names the newest RSSI batch the tick had
//! drained (`rssi_seq`) and how many it had drained since start (`rssi_batches`), and the
//! recording keeps each batch's `seq`, so the replay feeds every recorded batch up to
//! `rssi_seq` before the tick and checks the count ([`StackReplayReport::readings_unpinned`]:
//! ticks where the controller drained other batches than the recording holds, e.g. one the
//! recorder lost). The timing of a batch (a poll that ran late, a batch left for the next
//! tick by the per-tick bound) therefore does not enter.
//!
//! Older recordings (no batch `seq`, or batches of more than one publisher): the replay feeds
//! every batch published at or before the tick's `now_ns`; a batch published between the
//! tick's clock read and its poll was read by the controller but is not fed here, and such
//! ticks are counted as racing ([`StackReplayReport::racing`]). The deadline is not checked
//! (a replay is not real time).

use std::collections::HashMap;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dcm_config::Site;
use dcm_controller::model::ModelRef;
use dcm_controller::readings::ReadingTable;
use dcm_controller::{ControllerSetup, StopReason, Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp_view::{PackedGp, PackedGpBuf};
use dcm_core::link::BarrierForm;
use dcm_core::qp::QpOutcome;
use dcm_msgs::{CommandMode, RobotState, RssiSample, StepOutcome};
use dcm_record::reader::Recording;
use dcm_record::snapshot;
use dcm_record::topics::{self, Commands, Readings, States, Status, Tasks, Tree};
use dcm_world::OccupancyMap;

/// What the replay found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StackReplayReport {
    /// Ticks replayed (every recorded status but the shutdown's).
    pub ticks: usize,
    /// The first recorded tick.
    pub first_tick: u64,
    /// Ticks whose commands (mode and every wheel value and flag) and tree equal the
    /// recorded ones.
    pub identical: usize,
    /// Ticks that differ.
    pub differing: usize,
    /// ... of them with an RSSI batch published within [`RACE_WINDOW_NS`] after the tick's
    /// clock (the controller may have read it; the replay does not). Always 0 when the
    /// readings are pinned ([`StackReplayReport::readings_pinned`]).
    pub racing: usize,
    /// The readings were fed by the batches' `seq` as each status names them (not by time).
    pub readings_pinned: bool,
    /// Ticks (pinned readings) where the batches fed differ in number from those the
    /// controller drained since its previous tick.
    pub readings_unpinned: usize,
    /// The first such tick.
    pub first_unpinned: Option<u64>,
    /// Ticks the controller stopped by a clock (its deadline, its QP's time limit: the
    /// status's `clock_stop`); the replay, which does not run in real time, stops them the
    /// same way.
    pub clock_stops: usize,
    /// The first differing tick.
    pub first_difference: Option<u64>,
    /// What differs in it: the recorded outcome and mode against the replay's.
    pub first_difference_detail: Option<String>,
    /// Largest difference of a wheel value (speed units).
    pub max_wheel_diff: i32,
    /// Ticks whose states or snapshot are not in the recording (fed as absent).
    pub missing_inputs: usize,
    /// Snapshots in the recording.
    pub snapshots: usize,
    /// Ticks whose recorded commands could not be paired (none after the tick).
    pub unpaired: usize,
}

impl StackReplayReport {
    /// Every differing tick has a cause the recording names: pinned readings, no
    /// difference before the first tick whose drained batches the recording lacks (the
    /// replay's state differs from there on); readings by time, no more differing ticks than
    /// racing ones.
    pub fn explained(&self) -> bool {
        if self.readings_pinned {
            match (self.first_difference, self.first_unpinned) {
                (None, _) => true,
                (Some(d), Some(u)) => d >= u,
                (Some(_), None) => false,
            }
        } else {
            self.differing <= self.racing
        }
    }
}

/// A batch published this long after a tick's clock read may still have been read by that
/// tick's poll.
pub const RACE_WINDOW_NS: u64 = 2_000_000;

struct Model {
    gp: PackedGpBuf,
    form: BarrierForm,
    stamp_ns: u64,
}

fn samples(r: &Readings) -> Vec<RssiSample> {
    r.samples
        .iter()
        .map(|s| RssiSample {
            tx: s.tx,
            rx: s.rx,
            rssi_db: s.rssi_db as f32,
            stamp_ns: s.stamp_ns,
        })
        .collect()
}

fn states(s: &States) -> Vec<RobotState> {
    s.robots.iter().map(RobotState::from).collect()
}

fn mode_name(m: CommandMode) -> &'static str {
    match m {
        CommandMode::Normal => "normal",
        CommandMode::FallbackStop => "fallback_stop",
        CommandMode::ShutdownStop => "shutdown_stop",
    }
}

/// Replays `rec`, a `dcm-monitor` recording of a run of `site` (see the module docs).
pub fn replay_stack(rec: &Recording, site: &Site) -> Result<StackReplayReport> {
    let map = OccupancyMap::load_dir(&site.config.world)
        .with_context(|| format!("loading the map of {}", site.config.world.display()))?;
    let mut setup = ControllerSetup::from_site(site, &map)?;
    setup.timing.deadline_ns = u64::MAX;
    let mut tick = Tick::new(&setup);
    let mut out = TickOutput::new(&setup.ids);
    let mut table = ReadingTable::new(&setup.ids);
    let mut goals: Vec<Vec2> = setup.goals.clone();

    let mut by_seq: HashMap<u64, Vec<RobotState>> = HashMap::new();
    let mut models: HashMap<u64, Model> = HashMap::new();
    let mut batches: Vec<(u64, u64, Vec<RssiSample>)> = vec![];
    let mut commands: Vec<Commands> = vec![];
    let mut tasks: Vec<Tasks> = vec![];
    let mut status: Vec<Status> = vec![];
    let mut trees: Vec<Tree> = vec![];
    for m in &rec.messages {
        match m.topic.as_str() {
            topics::STATES => {
                let s: States = m.json()?;
                by_seq.insert(s.seq, states(&s));
            }
            topics::READINGS => {
                let r: Readings = m.json()?;
                batches.push((r.t_ns, r.seq, samples(&r)));
            }
            topics::MODEL => {
                let s = snapshot::decode(&m.data)?;
                let form = match s.lcb {
                    None => BarrierForm::Paper,
                    Some((beta, margin)) => BarrierForm::Lcb { beta, margin },
                };
                let gp = PackedGpBuf {
                    x: s.x,
                    alpha: s.alpha,
                    chol: s.chol,
                    sigma_f: s.sigma_f,
                    length: s.length,
                };
                models.insert(
                    s.seq,
                    Model {
                        gp,
                        form,
                        stamp_ns: s.stamp_ns,
                    },
                );
            }
            topics::COMMANDS => commands.push(m.json()?),
            topics::TASKS => tasks.push(m.json()?),
            topics::STATUS => status.push(m.json()?),
            topics::TREE => trees.push(m.json()?),
            _ => {}
        }
    }
    if status.is_empty() {
        bail!("the recording holds no controller status (is it a dcm-monitor recording?)");
    }
    if status.len() != trees.len() {
        bail!("{} statuses but {} trees", status.len(), trees.len());
    }
    // The publish order is the stamp order for one publisher.
    batches.sort_by_key(|b| b.0);
    commands.sort_by_key(|c| c.t_ns);
    // Pinned by seq when every batch has one, they increase (one publisher) and the statuses
    // name what the controller drained.
    let pinned = status.iter().any(|s| s.rssi_batches > 0)
        && batches.iter().all(|b| b.1 > 0)
        && batches.windows(2).all(|w| w[1].1 > w[0].1);
    let mut report = StackReplayReport {
        first_tick: status[0].tick,
        snapshots: models.len(),
        readings_pinned: pinned,
        ..StackReplayReport::default()
    };
    let (mut next_batch, mut next_cmd, mut next_task) = (0, 0, 0);
    // The controller's drained count before the first recorded tick is only known when the
    // recording starts at its first tick.
    let mut drained_before = (report.first_tick == 1).then_some(0);
    let fut = setup.timing.reading_future_ns;
    for (s, tree) in status.iter().zip(&trees) {
        if s.outcome == "shutdown" {
            continue;
        }
        let now = s.t_ns;
        let mut fed = 0;
        let mut racing = false;
        if pinned {
            while let Some((_, _, b)) = batches.get(next_batch).filter(|b| b.1 <= s.rssi_seq) {
                table.ingest(b, now, fut);
                next_batch += 1;
                fed += 1;
            }
            if drained_before.is_some_and(|d| s.rssi_batches.checked_sub(d) != Some(fed)) {
                report.readings_unpinned += 1;
                report.first_unpinned.get_or_insert(s.tick);
            }
            drained_before = Some(s.rssi_batches);
        } else {
            while let Some((_, _, b)) = batches.get(next_batch).filter(|b| b.0 <= now) {
                table.ingest(b, now, fut);
                next_batch += 1;
            }
            racing = batches
                .get(next_batch)
                .is_some_and(|b| b.0 <= now + RACE_WINDOW_NS);
        }
        while let Some(t) = tasks.get(next_task).filter(|t| t.t_ns <= now) {
            if t.places.len() == goals.len() && t.places.iter().flatten().all(|v| v.is_finite()) {
                goals = t.places.iter().map(|p| Vec2::new(p[0], p[1])).collect();
            }
            next_task += 1;
        }
        let st = by_seq.get(&s.states_seq);
        let model = (s.model_seq != 0)
            .then(|| models.get(&s.model_seq))
            .flatten();
        if (s.states_seq != 0 && st.is_none()) || (s.model_seq != 0 && model.is_none()) {
            report.missing_inputs += 1;
        }
        let input = TickInput {
            now_ns: now,
            started: Instant::now(),
            states: st.map(|v| v.as_slice()),
            model: model.map(|m| ModelRef {
                gp: PackedGp {
                    x: &m.gp.x,
                    alpha: &m.gp.alpha,
                    chol: &m.gp.chol,
                    sigma_f: m.gp.sigma_f,
                    length: m.gp.length,
                },
                form: m.form,
                seq: s.model_seq,
                stamp_ns: m.stamp_ns,
            }),
            readings: &table,
            goals: &goals,
        };
        tick.run(&input, &mut out);
        report.ticks += 1;
        if let Some(clock) = &s.clock_stop {
            report.clock_stops += 1;
            if out.mode == CommandMode::Normal {
                let reason = if clock == topics::CLOCK_STOP_DEADLINE {
                    StopReason::Deadline { elapsed_us: 0 }
                } else {
                    StopReason::Qp(QpOutcome::Timeout)
                };
                out.set_stop(StepOutcome::FallbackStop, reason);
            }
        }
        // The commands of this tick: the first published at or after its clock.
        while commands.get(next_cmd).is_some_and(|c| c.t_ns < now) {
            next_cmd += 1;
        }
        let Some(rec_cmd) = commands.get(next_cmd) else {
            report.unpaired += 1;
            continue;
        };
        next_cmd += 1;
        let mut same =
            rec_cmd.mode == mode_name(out.mode) && rec_cmd.commands.len() == out.commands.len();
        for (a, b) in out.commands.iter().zip(&rec_cmd.commands) {
            let d = (i32::from(a.left) - b.left)
                .abs()
                .max((i32::from(a.right) - b.right).abs());
            report.max_wheel_diff = report.max_wheel_diff.max(d);
            // The recording keeps no Telemetry sequence numbers (`topics::State`), so the
            // replayed states carry none and the commands' STATE_ECHO bit is not compared.
            let echo = dcm_msgs::command_flags::STATE_ECHO;
            same &= a.id == b.id && d == 0 && (a.flags & !echo) == (b.flags & !echo);
        }
        same &= out.tree.len() == tree.edges.len()
            && out
                .tree
                .iter()
                .zip(&tree.edges)
                .all(|(a, b)| a[0] == b.a && a[1] == b.b);
        if same {
            report.identical += 1;
        } else {
            report.differing += 1;
            if report.first_difference.is_none() {
                report.first_difference = Some(s.tick);
                report.first_difference_detail = Some(format!(
                    "recorded {} / {}, replayed {:?} / {}",
                    s.outcome,
                    rec_cmd.mode,
                    out.outcome,
                    mode_name(out.mode)
                ));
            }
            if racing {
                report.racing += 1;
            }
        }
    }
    Ok(report)
}
