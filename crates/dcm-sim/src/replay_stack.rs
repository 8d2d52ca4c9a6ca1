//! Replay of a daemon run recorded by `dcm-monitor`: the controller's own tick
//! ([`dcm_controller::Tick`], built by the daemon's [`ControllerSetup::from_site`]) runs again
//! on each recorded tick's inputs — the robot states it used (`states_seq` of its status),
//! the model snapshot it used (`model_seq`, from the recording's exact snapshot records), the
//! readings, the task places, at the tick's own clock (`now_ns`) — and its wheel commands
//! and tree are compared with the recorded ones.
//!
//! Where timing enters: the controller reads the RSSI batches that arrived before its poll;
//! the recording gives each batch's publish stamp, and the replay feeds every batch published
//! at or before the tick's `now_ns`. A batch published between the tick's clock read and its
//! poll (tens of microseconds) was read by the controller but is not fed here: such ticks are
//! counted as racing ([`StackReplayReport::racing`]). The deadline is not checked (a replay
//! is not real time).

use std::collections::HashMap;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dcm_config::Site;
use dcm_controller::model::ModelRef;
use dcm_controller::readings::ReadingTable;
use dcm_controller::{ControllerSetup, Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp_view::{PackedGp, PackedGpBuf};
use dcm_core::link::BarrierForm;
use dcm_msgs::{CommandMode, RobotState, RssiSample};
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
    /// clock (the controller may have read it; the replay does not).
    pub racing: usize,
    /// The first differing tick.
    pub first_difference: Option<u64>,
    /// Largest difference of a wheel value (speed units).
    pub max_wheel_diff: i32,
    /// Ticks whose states or snapshot are not in the recording (fed as absent).
    pub missing_inputs: usize,
    /// Snapshots in the recording.
    pub snapshots: usize,
    /// Ticks whose recorded commands could not be paired (none after the tick).
    pub unpaired: usize,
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
    let mut batches: Vec<(u64, Vec<RssiSample>)> = vec![];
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
                batches.push((r.t_ns, samples(&r)));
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
    let mut report = StackReplayReport {
        first_tick: status[0].tick,
        snapshots: models.len(),
        ..StackReplayReport::default()
    };
    let (mut next_batch, mut next_cmd, mut next_task) = (0, 0, 0);
    let fut = setup.timing.reading_future_ns;
    for (s, tree) in status.iter().zip(&trees) {
        if s.outcome == "shutdown" {
            continue;
        }
        let now = s.t_ns;
        while let Some((t, b)) = batches.get(next_batch).filter(|(t, _)| *t <= now) {
            let _ = t;
            table.ingest(b, now, fut);
            next_batch += 1;
        }
        let racing = batches
            .get(next_batch)
            .is_some_and(|(t, _)| *t <= now + RACE_WINDOW_NS);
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
            same &= a.id == b.id && d == 0 && a.flags == b.flags;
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
            report.first_difference.get_or_insert(s.tick);
            if racing {
                report.racing += 1;
            }
        }
    }
    Ok(report)
}
