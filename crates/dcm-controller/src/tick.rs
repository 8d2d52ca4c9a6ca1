//! The pure per-tick core: inputs (states, model view, readings, goals, time) in; wheel
//! commands, the outcome and the tree out. No IPC, no clock reads except the deadline check,
//! no allocation (all buffers are sized for the team at construction) except inside the QP
//! solver (see the crate docs).
//!
//! One tick is Algorithm 1 of the paper after its data update:
//! 1. every robot's state must be usable ([`crate::states`]), else **stop**;
//! 2. x_i = control points; the candidate graph G: DCM — both directions measured >= eps now
//!    ([`crate::readings`]); MCCST — ||x_i - x_j|| <= R_c + tolerance;
//! 3. u_ref_i = goal_seeking(x_i, goal_i) (the biased-rendezvous task; zero during warm-up);
//! 4. `StepPlanner::step`: links h_ij (DCM: the GP snapshot in place, eq. gaussian /
//!    gp_derivate; MCCST: the disc), weights (eq. weight_gaussian), MST (eq. graph_optimal),
//!    CBF rows and the QP (eq. obj_final) with its recovery mode;
//! 5. a usable outcome within the deadline becomes Khepera wheel commands through the
//!    single-integrator-to-unicycle map; anything else is a **stop**.

use std::time::Instant;

use dcm_core::Vec2;
use dcm_core::gp_dense::DenseGpLinkModel;
use dcm_core::gp_view::PackedGp;
use dcm_core::link::DiscLinkModel;
use dcm_core::qp::QpOutcome;
use dcm_core::step::{ControlParams, StageTimes, StepPlanner, StepReport, goal_seeking};
use dcm_core::unicycle::{DriveParams, Pose, si_to_unicycle, wheel_command};
use dcm_msgs::{CommandMode, RobotState, StepOutcome, WheelCommand, command_flags};

use crate::model::ModelRef;
use crate::readings::ReadingTable;
use crate::setup::{ControllerSetup, GpPrior, Method, Timing};
use crate::states::{StateFault, count_alive, gather};

/// What one tick reads.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// `CLOCK_MONOTONIC` ns at the start of the tick (staleness of states and readings).
    pub now_ns: u64,
    /// When the tick started (the deadline is measured from here).
    pub started: Instant,
    /// The newest robot states, if any arrived.
    pub states: Option<&'a [RobotState]>,
    /// The last good model snapshot, if any (DCM; ignored by MCCST).
    pub model: Option<ModelRef<'a>>,
    /// The newest readings.
    pub readings: &'a ReadingTable,
    /// Task places, team order.
    pub goals: &'a [Vec2],
}

/// Why a tick told the team to stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// The robot states cannot be used.
    States(StateFault),
    /// The QP gave no usable solution.
    Qp(QpOutcome),
    /// The tick's work took longer than `deadline_ms`.
    Deadline {
        /// How long it took (us).
        elapsed_us: u64,
    },
    /// The goals do not match the team (an internal error).
    BadGoals,
    /// The controller is shutting down.
    Shutdown,
}

impl StopReason {
    /// A short stable name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::States(f) => f.name(),
            StopReason::Qp(o) => o.name(),
            StopReason::Deadline { .. } => "deadline",
            StopReason::BadGoals => "bad_goals",
            StopReason::Shutdown => "shutdown",
        }
    }
}

impl core::fmt::Display for StopReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StopReason::States(s) => write!(f, "{s}"),
            StopReason::Qp(o) => write!(f, "QP {}", o.name()),
            StopReason::Deadline { elapsed_us } => {
                write!(f, "tick took {elapsed_us} us, past its deadline")
            }
            StopReason::BadGoals => write!(f, "goals do not match the team"),
            StopReason::Shutdown => write!(f, "shutting down"),
        }
    }
}

/// Counters of the core since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickCounters {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that sent commands (mode Normal).
    pub normal: u64,
    /// Ticks stopped because a state was missing, not alive, stale or too old.
    pub stale_states: u64,
    /// Ticks stopped because the work overran `deadline_ms`.
    pub deadline_misses: u64,
    /// Ticks whose QP gave no usable solution (sum of the three below).
    pub qp_failures: u64,
    /// ... of them `infeasible`.
    pub qp_infeasible: u64,
    /// ... of them `timeout`.
    pub qp_timeout: u64,
    /// ... of them `numerical_error`.
    pub qp_numerical_error: u64,
    /// Ticks whose hard QP was infeasible and the relaxed one gave the command.
    pub recoveries: u64,
    /// DCM ticks run on the empty prior model (no snapshot yet).
    pub prior_only: u64,
    /// Commands clipped to the wheel-speed limit.
    pub saturated: u64,
    /// Snapshots the evaluation layout could not take (the last good one stayed).
    pub model_load_errors: u64,
    /// Ticks after the warm-up whose step held the task for an uncertified tree link.
    pub task_held: u64,
}

/// What one tick produced. Every vector has one entry per robot (team order) and is reused.
#[derive(Debug, Clone)]
pub struct TickOutput {
    /// Normal or FallbackStop.
    pub mode: CommandMode,
    /// The outcome for the status message.
    pub outcome: StepOutcome,
    /// Why the tick stopped the team (None when it sent commands).
    pub stop: Option<StopReason>,
    /// Wheel commands (zero with the STOP flag when stopping).
    pub commands: Vec<WheelCommand>,
    /// Applied control-point velocities (zero when stopping).
    pub u: Vec<Vec2>,
    /// Nominal velocities.
    pub u_ref: Vec<Vec2>,
    /// Control points used.
    pub x: Vec<Vec2>,
    /// Tree edges as robot ids.
    pub tree: Vec<[u16; 2]>,
    /// The QP outcome (None when the step did not run).
    pub qp: Option<QpOutcome>,
    /// Recovery slack.
    pub slack: f64,
    /// Rows: collision, obstacle, connectivity.
    pub rows: [usize; 3],
    /// Stage times of the step (s).
    pub times: StageTimes,
    /// From `started` to the end of the step (us, saturated).
    pub work_us: u32,
    /// `seq` of the model used (0: none).
    pub model_seq: u64,
    /// Its age (ms, saturated).
    pub model_age_ms: u32,
    /// Its number of points.
    pub gp_size: usize,
    /// Team robots flagged ALIVE.
    pub robots_alive: usize,
    /// True while the warm-up holds u_ref at zero.
    pub warming_up: bool,
    /// True when the step held the task because a tree link is not certified
    /// (`control.hold_task_while_uncertified`): the team only restores that link.
    pub task_held: bool,
    /// The tree link with the smallest barrier value over both directions, as robot ids
    /// `[transmitter, receiver]` of that direction, and the value (dB; h < 0: not certified).
    pub weakest_link: Option<([u16; 2], f64)>,
}

impl TickOutput {
    /// An output for the team `ids`, initially a stop.
    pub fn new(ids: &[u16]) -> Self {
        let n = ids.len();
        let mut out = Self {
            mode: CommandMode::FallbackStop,
            outcome: StepOutcome::NoInput,
            stop: None,
            commands: ids.iter().map(|&id| stop_command(id)).collect(),
            u: vec![Vec2::zeros(); n],
            u_ref: vec![Vec2::zeros(); n],
            x: vec![Vec2::zeros(); n],
            tree: Vec::with_capacity(n),
            qp: None,
            slack: 0.0,
            rows: [0; 3],
            times: StageTimes::default(),
            work_us: 0,
            model_seq: 0,
            model_age_ms: 0,
            gp_size: 0,
            robots_alive: 0,
            warming_up: false,
            task_held: false,
            weakest_link: None,
        };
        out.set_stop(
            StepOutcome::NoInput,
            StopReason::States(StateFault::NoStates),
        );
        out
    }

    /// Turns the output into a stop of every robot.
    pub fn set_stop(&mut self, outcome: StepOutcome, reason: StopReason) {
        self.mode = match reason {
            StopReason::Shutdown => CommandMode::ShutdownStop,
            _ => CommandMode::FallbackStop,
        };
        self.outcome = outcome;
        self.stop = Some(reason);
        for c in &mut self.commands {
            *c = stop_command(c.id);
        }
        for u in &mut self.u {
            *u = Vec2::zeros();
        }
    }
}

/// A stop command for robot `id`.
pub fn stop_command(id: u16) -> WheelCommand {
    WheelCommand {
        id,
        left: 0,
        right: 0,
        flags: command_flags::STOP,
    }
}

/// True when `wheel_command(u, theta, p)` clips the wheels to `p.max_wheel_speed`.
pub fn saturates(u: Vec2, theta: f64, p: &DriveParams) -> bool {
    let (v, w) = si_to_unicycle(u, theta, p.projection);
    let m = (v - 0.5 * w * p.axle)
        .abs()
        .max((v + 0.5 * w * p.axle).abs());
    m > p.max_wheel_speed
}

/// The per-tick core; owns every buffer of the step. `Clone` copies the whole state (the
/// benchmarks re-run a tick from the state it started from).
#[derive(Clone)]
pub struct Tick {
    ids: Vec<u16>,
    method: Method,
    control: ControlParams,
    gain: f64,
    warmup_ns: u64,
    warmup_still: bool,
    warmup_start: Option<u64>,
    eps: f64,
    prior: GpPrior,
    drive: DriveParams,
    timing: Timing,
    obstacles: Vec<Vec2>,
    planner: StepPlanner,
    gp: DenseGpLinkModel,
    /// Identity (seq, stamp) of the snapshot in `gp`; `None`: the prior-only model.
    loaded: Option<Option<(u64, u64)>>,
    disc: DiscLinkModel,
    poses: Vec<Pose>,
    measured: Vec<bool>,
    report: StepReport,
    counters: TickCounters,
}

impl Tick {
    /// Allocates every buffer for the team of `setup`.
    pub fn new(setup: &ControllerSetup) -> Self {
        let n = setup.n();
        let range = match setup.method {
            Method::Mccst { range, .. } => range,
            Method::Dcm => 0.0,
        };
        Self {
            ids: setup.ids.clone(),
            method: setup.method,
            control: setup.control,
            gain: setup.gain,
            warmup_ns: setup.warmup_ns,
            warmup_still: setup.warmup_still,
            warmup_start: None,
            eps: setup.eps,
            prior: setup.prior,
            drive: setup.drive,
            timing: setup.timing,
            obstacles: setup.obstacles.clone(),
            planner: StepPlanner::new(n),
            gp: DenseGpLinkModel::new(setup.prior.form, setup.max_gp_points, setup.link_chunk())
                .with_prior(setup.prior.mean, setup.eps)
                .with_evaluation(setup.evaluation),
            loaded: None,
            disc: DiscLinkModel { range },
            poses: vec![Pose::default(); n],
            measured: vec![false; n * n],
            report: StepReport {
                tree: Vec::with_capacity(n),
                tree_h: Vec::with_capacity(n),
                ..StepReport::default()
            },
            counters: TickCounters::default(),
        }
    }

    /// Team ids.
    pub fn ids(&self) -> &[u16] {
        &self.ids
    }

    /// Counters since start.
    pub fn counters(&self) -> &TickCounters {
        &self.counters
    }

    /// The CBF rows of the last step that ran (tests, diagnostics).
    pub fn planner_rows(&self) -> &[dcm_core::cbf::CbfRow] {
        self.planner.rows()
    }

    /// The planner's report of the last step that ran.
    pub fn report(&self) -> &StepReport {
        &self.report
    }

    /// Brings the evaluation layout up to date with `model` (a new snapshot: an O(Q^2) copy,
    /// see [`dcm_core::gp_dense`]; the same one: nothing). The daemon calls it after the
    /// commands are published, in the slack of the period, so a new snapshot does not
    /// lengthen the tick that first uses it; [`Tick::run`] calls it too and then finds the
    /// copy done. No snapshot yet: the prior-only model (mu = 0, sigma^2 = sigma_f^2).
    /// Returns true when it copied.
    pub fn prepare(&mut self, model: Option<ModelRef<'_>>) -> bool {
        if !matches!(self.method, Method::Dcm) {
            return false;
        }
        let id = model.map(|m| (m.seq, m.stamp_ns));
        if self.loaded == Some(id) {
            return false;
        }
        let (gp, form) = match model {
            Some(m) => (m.gp, m.form),
            None => (
                PackedGp {
                    x: &[],
                    alpha: &[],
                    chol: &[],
                    sigma_f: self.prior.sigma_f,
                    length: self.prior.length,
                },
                self.prior.form,
            ),
        };
        match self.gp.gp.load(&gp) {
            Ok(()) => {
                // From no snapshot (the prior) to a learned one, or back: the carried
                // rankings belong to another model; rank every candidate afresh once.
                let had_model = matches!(self.loaded, Some(Some(_)));
                if had_model != id.is_some() {
                    self.planner.invalidate_ranking();
                }
                self.gp.form = form;
                self.loaded = Some(id);
                true
            }
            Err(_) => {
                // The slot checked the snapshot against the same capacity; keep the last
                // layout and count it.
                self.counters.model_load_errors += 1;
                self.loaded = Some(id);
                false
            }
        }
    }

    /// The measured graph of the last tick that got past the state check.
    pub fn measured(&self) -> &[bool] {
        &self.measured
    }

    /// The task gain k.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Changes the task gain k (safe at run time: it only shapes u_ref). Refuses a value that
    /// is not finite and > 0.
    pub fn set_gain(&mut self, gain: f64) -> bool {
        if gain.is_finite() && gain > 0.0 {
            self.gain = gain;
            true
        } else {
            false
        }
    }

    /// Runs one tick (see the module docs) and writes `out`.
    pub fn run(&mut self, input: &TickInput<'_>, out: &mut TickOutput) {
        let n = self.ids.len();
        let now = input.now_ns;
        self.counters.ticks += 1;
        out.tree.clear();
        out.qp = None;
        out.slack = 0.0;
        out.rows = [0; 3];
        out.times = StageTimes::default();
        out.warming_up = false;
        out.task_held = false;
        out.weakest_link = None;
        out.robots_alive = count_alive(&self.ids, input.states);
        match (self.method, input.model) {
            (Method::Dcm, Some(m)) => {
                out.model_seq = m.seq;
                out.model_age_ms = u32::try_from(dcm_msgs::age_ns(m.stamp_ns, now) / 1_000_000)
                    .unwrap_or(u32::MAX);
                out.gp_size = m.q();
            }
            _ => {
                out.model_seq = 0;
                out.model_age_ms = 0;
                out.gp_size = 0;
            }
        }
        if input.goals.len() != n || out.commands.len() != n {
            out.set_stop(StepOutcome::FallbackStop, StopReason::BadGoals);
            return self.finish(input, out);
        }

        // 1. States.
        if let Err(fault) = gather(
            &self.ids,
            input.states,
            now,
            self.timing.max_state_age_ns,
            &mut self.poses,
        ) {
            self.counters.stale_states += 1;
            out.set_stop(StepOutcome::NoInput, StopReason::States(fault));
            return self.finish(input, out);
        }

        // 2. Control points and the candidate graph.
        let d = self.drive.projection;
        for (x, p) in out.x.iter_mut().zip(&self.poses) {
            *x = p.control_point(d);
        }
        match self.method {
            Method::Dcm => input.readings.measured(
                now,
                self.timing.reading_max_age_ns,
                self.eps,
                &mut self.measured,
            ),
            Method::Mccst { range, tolerance } => {
                for i in 0..n {
                    for j in 0..n {
                        self.measured[i * n + j] =
                            i != j && (out.x[i] - out.x[j]).norm() <= range + tolerance;
                    }
                }
            }
        }

        // 3. Nominal controls (zero during the warm-up).
        let start = *self.warmup_start.get_or_insert(now);
        out.warming_up = now.saturating_sub(start) < self.warmup_ns;
        for i in 0..n {
            out.u_ref[i] = if out.warming_up {
                Vec2::zeros()
            } else {
                goal_seeking(out.x[i], input.goals[i], self.gain, self.control.alpha)
            };
        }

        // 4. The step.
        match self.method {
            Method::Dcm => {
                if input.model.is_none() {
                    self.counters.prior_only += 1;
                }
                self.prepare(input.model);
                self.planner.step(
                    &mut self.gp,
                    &out.x,
                    &out.u_ref,
                    &self.measured,
                    &self.obstacles,
                    &self.control,
                    &mut out.u,
                    &mut self.report,
                );
            }
            Method::Mccst { .. } => self.planner.step(
                &mut self.disc,
                &out.x,
                &out.u_ref,
                &self.measured,
                &self.obstacles,
                &self.control,
                &mut out.u,
                &mut self.report,
            ),
        }
        if out.warming_up && self.warmup_still {
            // Measure before moving: the start is the configuration the operator knows.
            out.u.fill(Vec2::zeros());
        }
        out.qp = self.report.outcome;
        out.slack = self.report.slack;
        out.rows = self.report.rows;
        out.times = self.report.times;
        out.task_held = self.report.task_held;
        if out.task_held && !out.warming_up {
            self.counters.task_held += 1;
        }
        for (e, &(hab, hba)) in self.report.tree.iter().zip(&self.report.tree_h) {
            if let (Some(&a), Some(&b)) = (self.ids.get(e.a), self.ids.get(e.b)) {
                out.tree.push([a, b]);
                let (link, h) = if hab <= hba {
                    ([a, b], hab)
                } else {
                    ([b, a], hba)
                };
                if out.weakest_link.is_none_or(|(_, w)| h < w) {
                    out.weakest_link = Some((link, h));
                }
            }
        }

        // 5. Commands or a stop.
        let elapsed_ns = u64::try_from(input.started.elapsed().as_nanos()).unwrap_or(u64::MAX);
        match self.report.outcome {
            Some(o) if o.is_usable() => {
                if elapsed_ns > self.timing.deadline_ns {
                    self.counters.deadline_misses += 1;
                    out.set_stop(
                        StepOutcome::FallbackStop,
                        StopReason::Deadline {
                            elapsed_us: elapsed_ns / 1000,
                        },
                    );
                } else {
                    self.send(o, out);
                }
            }
            other => {
                let o = other.unwrap_or(QpOutcome::NumericalError);
                self.counters.qp_failures += 1;
                match o {
                    QpOutcome::Infeasible => self.counters.qp_infeasible += 1,
                    QpOutcome::Timeout => self.counters.qp_timeout += 1,
                    _ => self.counters.qp_numerical_error += 1,
                }
                out.set_stop(StepOutcome::FallbackStop, StopReason::Qp(o));
            }
        }
        self.finish(input, out);
    }

    /// Turns the solution in `out.u` into wheel commands.
    fn send(&mut self, o: QpOutcome, out: &mut TickOutput) {
        self.counters.normal += 1;
        if o == QpOutcome::Recovered {
            self.counters.recoveries += 1;
            out.outcome = StepOutcome::Recovered;
        } else {
            out.outcome = StepOutcome::Solved;
        }
        out.mode = CommandMode::Normal;
        out.stop = None;
        for ((c, (&id, p)), u) in out
            .commands
            .iter_mut()
            .zip(self.ids.iter().zip(&self.poses))
            .zip(&out.u)
        {
            let w = wheel_command(*u, p.theta, &self.drive);
            let sat = saturates(*u, p.theta, &self.drive);
            if sat {
                self.counters.saturated += 1;
            }
            *c = WheelCommand {
                id,
                left: w.left,
                right: w.right,
                flags: if sat { command_flags::SATURATED } else { 0 },
            };
        }
    }

    fn finish(&self, input: &TickInput<'_>, out: &mut TickOutput) {
        out.work_us = u32::try_from(input.started.elapsed().as_micros()).unwrap_or(u32::MAX);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_flag_matches_the_mapping() {
        let p = DriveParams::default();
        assert!(!saturates(Vec2::new(0.1, 0.0), 0.0, &p));
        // Sideways at 0.2 m/s with d = 0.05: w = 4 rad/s, wheels +-0.21 m/s: not clipped.
        assert!(!saturates(Vec2::new(0.0, 0.2), 0.0, &p));
        assert!(saturates(Vec2::new(0.0, 0.3), 0.0, &p));
        assert!(saturates(Vec2::new(0.3, 0.0), 0.0, &p));
    }

    #[test]
    fn new_output_is_a_stop_of_every_robot() {
        let out = TickOutput::new(&[3, 4]);
        assert_eq!(out.mode, CommandMode::FallbackStop);
        assert_eq!(out.commands.len(), 2);
        assert!(
            out.commands
                .iter()
                .all(|c| c.flags == command_flags::STOP && c.left == 0 && c.right == 0)
        );
        assert_eq!(out.commands[1].id, 4);
    }
}
