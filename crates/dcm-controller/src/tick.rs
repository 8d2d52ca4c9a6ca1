//! The pure per-tick core: inputs (states, model view, readings, goals, time) in; wheel
//! commands, the outcome and the tree out. No IPC, no clock reads except the deadline check,
//! no allocation (all buffers are sized for the team at construction) except inside the QP
//! solver (see the crate docs).
//!
//! One tick gathers the inputs of the method's step, runs it, and maps its result to the
//! robots; the step itself is [`dcm_core::policy::Policy::step`], the same code the offline
//! simulator runs:
//! 1. every robot's state must be usable ([`crate::states`]), else **stop**;
//! 2. x_i = control points; the current readings ([`crate::readings`], NaN when none is
//!    recent enough);
//! 3. the policy's step: warm-up, task, candidate graph, the snapshot's evaluation layout,
//!    weights (eq. weight_gaussian), MST (eq. graph_optimal), CBF rows and the QP (eq.
//!    obj_final) with its recovery mode and the hold;
//! 4. a usable outcome within the deadline becomes Khepera wheel commands through the
//!    single-integrator-to-unicycle map; anything else is a **stop**.

use std::time::Instant;

use dcm_core::Vec2;
use dcm_core::policy::{Method, ModelInput, Policy, PolicyInput, Snapshot};
use dcm_core::qp::QpOutcome;
use dcm_core::step::{StageTimes, StepReport};
use dcm_core::unicycle::{DriveParams, Pose, si_to_unicycle, wheel_command};
use dcm_msgs::{CommandMode, RobotState, StepOutcome, WheelCommand, command_flags};

use crate::model::ModelRef;
use crate::readings::ReadingTable;
use crate::setup::{ControllerSetup, Timing};
use crate::states::{LastSeen, StateFault, count_alive, gather_team};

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
    /// Ticks run with at least one team robot absent (graceful degradation).
    pub absent_ticks: u64,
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
    /// The tick's clock (`TickInput::now_ns`).
    pub now_ns: u64,
    /// `[h(a -> b), h(b -> a)]` of each edge of `tree` (dB), same order.
    pub tree_h: Vec<[f64; 2]>,
    /// Smallest h over the tree (dB; NaN: no tree).
    pub min_tree_h: f64,
    /// (1/N) sum ||u_i - u_ref_i||^2 of the commands sent (NaN when stopping).
    pub perturbation: f64,
    /// `header.seq` of the robot states used (set by the daemon; 0: none).
    pub states_seq: u64,
    /// `header.seq` of the newest RSSI batch drained so far (set by the daemon; 0: none).
    pub rssi_seq: u64,
    /// RSSI batches drained since start (set by the daemon).
    pub rssi_batches: u64,
    /// Team robots (bit k: the k-th of the team) absent this tick: silent or unusable
    /// after being seen, static obstacles at their last pose, out of the tree, commanded to
    /// stand (graceful degradation; `dcm_core::step::StepPlanner::set_active`).
    pub absent: u128,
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
            now_ns: 0,
            tree_h: Vec::with_capacity(n),
            min_tree_h: f64::NAN,
            perturbation: f64::NAN,
            states_seq: 0,
            rssi_seq: 0,
            rssi_batches: 0,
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
            absent: 0,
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
        state_seq: 0,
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
    drive: DriveParams,
    timing: Timing,
    policy: Policy,
    poses: Vec<Pose>,
    /// Each robot's last usable state (graceful degradation).
    last_seen: Vec<LastSeen>,
    /// Robots usable this tick.
    active: Vec<bool>,
    /// Age (ns) of each robot's pose this tick.
    age_ns: Vec<u64>,
    /// How far (m) each absent robot may have moved since it was last seen.
    reach: Vec<f64>,
    /// The Telemetry sequence number of each robot's state used this tick (None: absent, or
    /// a state without one), echoed in its command.
    state_seq: Vec<Option<u32>>,
    /// The current readings, `[tx * n + rx]` (NaN: none recent enough).
    current: Vec<f64>,
    counters: TickCounters,
}

/// The policy's view of a checked snapshot.
fn snapshot_of(m: ModelRef<'_>) -> Snapshot<'_> {
    Snapshot {
        gp: m.gp,
        form: m.form,
        id: (m.seq, m.stamp_ns),
    }
}

impl Tick {
    /// Allocates every buffer for the team of `setup`.
    pub fn new(setup: &ControllerSetup) -> Self {
        let n = setup.n();
        Self {
            ids: setup.ids.clone(),
            drive: setup.drive,
            timing: setup.timing,
            policy: Policy::new(
                setup.spec.clone(),
                n,
                setup.obstacles.clone(),
                setup.link_chunk(),
            ),
            poses: vec![Pose::default(); n],
            last_seen: vec![None; n],
            active: vec![true; n],
            age_ns: vec![0; n],
            reach: vec![0.0; n],
            state_seq: vec![None; n],
            current: vec![f64::NAN; n * n],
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

    /// The method's step (tests, diagnostics).
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The CBF rows of the last step that ran (tests, diagnostics).
    pub fn planner_rows(&self) -> &[dcm_core::cbf::CbfRow] {
        self.policy.rows()
    }

    /// The planner's report of the last step that ran.
    pub fn report(&self) -> &StepReport {
        self.policy.report()
    }

    /// Brings the evaluation layout up to date with `model` (a new snapshot: an O(Q^2) copy,
    /// see [`dcm_core::gp_dense`]; the same one: nothing). The daemon calls it after the
    /// commands are published, in the slack of the period, so a new snapshot does not
    /// lengthen the tick that first uses it; [`Tick::run`] calls it too and then finds the
    /// copy done. No snapshot yet: the prior-only model (mu = 0, sigma^2 = sigma_f^2).
    /// Returns true when it copied.
    pub fn prepare(&mut self, model: Option<ModelRef<'_>>) -> bool {
        let status = self.policy.prepare(model.map(snapshot_of));
        if status.load_error {
            // The slot checked the snapshot against the same capacity; the last layout
            // stays.
            self.counters.model_load_errors += 1;
        }
        status.loaded
    }

    /// The measured graph of the last tick that got past the state check.
    pub fn measured(&self) -> &[bool] {
        self.policy.measured()
    }

    /// The task gain k.
    pub fn gain(&self) -> f64 {
        self.policy.gain()
    }

    /// Changes the task gain k (safe at run time: it only shapes u_ref). Refuses a value that
    /// is not finite and > 0.
    pub fn set_gain(&mut self, gain: f64) -> bool {
        self.policy.set_gain(gain)
    }

    /// Runs one tick (see the module docs) and writes `out`.
    pub fn run(&mut self, input: &TickInput<'_>, out: &mut TickOutput) {
        let n = self.ids.len();
        let now = input.now_ns;
        self.counters.ticks += 1;
        out.now_ns = now;
        out.tree.clear();
        out.tree_h.clear();
        out.min_tree_h = f64::NAN;
        out.perturbation = f64::NAN;
        out.qp = None;
        out.slack = 0.0;
        out.rows = [0; 3];
        out.times = StageTimes::default();
        out.warming_up = false;
        out.task_held = false;
        out.weakest_link = None;
        out.absent = 0;
        out.robots_alive = count_alive(&self.ids, input.states);
        let method = self.policy.spec().method;
        match (method, input.model) {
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
        let oldest_ns = match gather_team(
            &self.ids,
            input.states,
            now,
            self.timing.max_state_age_ns,
            &mut self.last_seen,
            &mut self.poses,
            &mut self.active,
            &mut self.age_ns,
            &mut self.state_seq,
        ) {
            Ok(age) => age,
            Err(fault) => {
                self.counters.stale_states += 1;
                out.set_stop(StepOutcome::NoInput, StopReason::States(fault));
                return self.finish(input, out);
            }
        };
        // The safety rows act on positions this old, through commands this late.
        self.policy
            .set_latency((oldest_ns + self.timing.command_latency_ns) as f64 * 1e-9);
        // An absent robot may have run on its last command until that command expired
        // (its own timeout), at most at the speed bound.
        let alpha = self.policy.spec().control.alpha;
        let validity_s = f64::from(self.timing.command_validity_ms) * 1e-3;
        out.absent = 0;
        for (k, ((r, &a), &age)) in self
            .reach
            .iter_mut()
            .zip(&self.active)
            .zip(&self.age_ns)
            .enumerate()
        {
            *r = if a {
                0.0
            } else {
                alpha * (age as f64 * 1e-9).min(validity_s)
            };
            if !a && k < u128::BITS as usize {
                out.absent |= 1 << k;
            }
        }
        if out.absent != 0 {
            self.counters.absent_ticks += 1;
        }
        self.policy.set_active(&self.active, &self.reach);

        // 2. Control points and the current readings.
        let d = self.drive.projection;
        for (x, p) in out.x.iter_mut().zip(&self.poses) {
            *x = p.control_point(d);
        }
        input
            .readings
            .current(now, self.timing.reading_max_age_ns, &mut self.current);

        // 3. The method's step.
        if method == Method::Dcm && input.model.is_none() {
            self.counters.prior_only += 1;
        }
        let model: ModelInput<'_> = match input.model {
            Some(m) => ModelInput::Snapshot(snapshot_of(m)),
            None => ModelInput::None,
        };
        let status = self.policy.step(
            &PolicyInput {
                now_ns: now,
                x: &out.x,
                readings: &self.current,
                goals: input.goals,
            },
            model,
            &mut out.u_ref,
            &mut out.u,
        );
        if status.load_error {
            self.counters.model_load_errors += 1;
        }
        out.warming_up = status.warming_up;
        let report = self.policy.report();
        out.qp = report.outcome;
        out.slack = report.slack;
        out.rows = report.rows;
        out.times = report.times;
        out.task_held = report.task_held;
        if out.task_held && !out.warming_up {
            self.counters.task_held += 1;
        }
        for (e, &(hab, hba)) in report.tree.iter().zip(&report.tree_h) {
            if let (Some(&a), Some(&b)) = (self.ids.get(e.a), self.ids.get(e.b)) {
                out.tree.push([a, b]);
                out.tree_h.push([hab, hba]);
                out.min_tree_h = if out.min_tree_h.is_nan() {
                    hab.min(hba)
                } else {
                    out.min_tree_h.min(hab).min(hba)
                };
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

        // 4. Commands or a stop.
        let elapsed_ns = u64::try_from(input.started.elapsed().as_nanos()).unwrap_or(u64::MAX);
        match out.qp {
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
        for (((c, (&id, p)), u), &seq) in out
            .commands
            .iter_mut()
            .zip(self.ids.iter().zip(&self.poses))
            .zip(&out.u)
            .zip(&self.state_seq)
        {
            let w = wheel_command(*u, p.theta, &self.drive);
            let sat = saturates(*u, p.theta, &self.drive);
            if sat {
                self.counters.saturated += 1;
            }
            let sat_flag = if sat { command_flags::SATURATED } else { 0 };
            // The echo names the state this command was computed from: none for an absent
            // robot (held at its last pose) or a state that carries no Telemetry sequence.
            let (echo_flag, state_seq) = match seq {
                Some(s) => (command_flags::STATE_ECHO, s),
                None => (0, 0),
            };
            *c = WheelCommand {
                id,
                left: w.left,
                right: w.right,
                flags: sat_flag | echo_flag,
                state_seq,
            };
        }
    }

    fn finish(&self, input: &TickInput<'_>, out: &mut TickOutput) {
        out.perturbation = if out.mode == CommandMode::Normal && !out.u.is_empty() {
            out.u
                .iter()
                .zip(&out.u_ref)
                .map(|(u, r)| (u - r).norm_squared())
                .sum::<f64>()
                / out.u.len() as f64
        } else {
            f64::NAN
        };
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
