//! The tick core against an independent computation: the same step done directly with
//! dcm-core's `StepPlanner` whose exact link evaluation (every connectivity row) comes from
//! the *online* GP (`GpLinkModel`, not the snapshot layout the controller evaluates), control
//! points and wheel commands computed by hand. Only the ranking of candidate edges (an
//! approximation by design, see dcm_core::gp_dense) is the controller's own. With the
//! default conservative rows, every tree link's h is at most the oracle's exact h.

mod common;

use std::time::Instant;

use common::*;
use dcm_controller::model::{ModelSlot, Offer};
use dcm_controller::readings::ReadingTable;
use dcm_controller::states::StateFault;
use dcm_controller::tasks::{Goals, TaskReject};
use dcm_controller::{ControllerSetup, Method, StopReason, Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::gp::OnlineGp;
use dcm_core::gp_dense::DenseGpLinkModel;
use dcm_core::link::{DiscLinkModel, GpLinkModel, LinkEval, LinkModel, LinkQuery};
use dcm_core::prior::PriorMean;
use dcm_core::qp::QpOutcome;
use dcm_core::step::{StepPlanner, StepReport, goal_seeking};
use dcm_core::unicycle::{DriveParams, wheel_command};
use dcm_msgs::{
    CommandMode, Header, MAX_GP_POINTS, ModelSnapshot, RobotState, StepOutcome, TaskPlaces,
    command_flags,
};

const NOW: u64 = 50_000_000_000;

/// Exact rows from the online GP, ranking from the controller's layout of the snapshot.
struct OracleModel {
    exact: GpLinkModel,
    ranking: DenseGpLinkModel,
}

impl OracleModel {
    fn new(gp: &OnlineGp, slot: &ModelSlot<Box<ModelSnapshot>>) -> Self {
        let view = slot.view().expect("a snapshot was accepted");
        let mut ranking = DenseGpLinkModel::new(FORM, MAX_GP_POINTS, 8);
        ranking.gp.load(&view.gp).expect("fits");
        Self {
            exact: GpLinkModel::new(gp.clone(), FORM, 6).with_prior(PriorMean::None, EPS),
            ranking,
        }
    }
}

impl LinkModel for OracleModel {
    fn eval(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
        self.exact.eval(q, out);
    }
    fn eval_ranking(&mut self, q: &[LinkQuery], out: &mut [LinkEval]) {
        self.ranking.eval_ranking(q, out);
    }
    fn ranking_is_exact(&self) -> bool {
        false
    }
}

/// The oracle: one `StepPlanner` step per call, with its own planner state.
struct Oracle {
    planner: StepPlanner,
    report: StepReport,
    u: Vec<Vec2>,
    /// The age of the states plus the command latency (s), as the tick accounts for it.
    latency: f64,
}

impl Oracle {
    fn new() -> Self {
        Self {
            planner: StepPlanner::new(3),
            report: StepReport::default(),
            u: vec![Vec2::zeros(); 3],
            latency: 0.0,
        }
    }

    /// Control points by hand: axle + d (cos th, sin th).
    fn points(states: &[RobotState]) -> (Vec<Vec2>, Vec<f64>) {
        let d = DriveParams::default().projection;
        let mut x = vec![Vec2::zeros(); 3];
        let mut th = vec![0.0; 3];
        for r in states {
            let i = usize::from(r.id);
            x[i] = Vec2::new(r.x + d * r.theta.cos(), r.y + d * r.theta.sin());
            th[i] = r.theta;
        }
        (x, th)
    }

    fn step(
        &mut self,
        model: &mut dyn LinkModel,
        states: &[RobotState],
        goals: &[Vec2],
        measured: &[bool],
        method: Method,
    ) -> Vec<(i16, i16)> {
        let s = setup(method);
        self.planner.set_latency(self.latency);
        let (x, th) = Self::points(states);
        let u_ref: Vec<Vec2> = (0..3)
            .map(|i| goal_seeking(x[i], goals[i], s.spec.task.gain, s.spec.control.alpha))
            .collect();
        self.planner.step(
            model,
            &x,
            &u_ref,
            measured,
            &s.obstacles,
            &s.spec.control,
            &mut self.u,
            &mut self.report,
        );
        assert!(
            self.report.outcome.is_some_and(QpOutcome::is_usable),
            "{:?} tree_h {:?} rows {:?}",
            self.report.outcome,
            self.report.tree_h,
            self.report.rows
        );
        (0..3)
            .map(|i| {
                let c = wheel_command(self.u[i], th[i], &DriveParams::default());
                (c.left, c.right)
            })
            .collect()
    }
}

fn assert_commands_match(out: &TickOutput, oracle: &[(i16, i16)]) {
    assert_eq!(out.mode, CommandMode::Normal, "{:?}", out.stop);
    for (c, (l, r)) in out.commands.iter().zip(oracle) {
        // The packed view and the online GP agree to ~1e-12; allow one unit of rounding.
        assert!(
            (i32::from(c.left) - i32::from(*l)).abs() <= 1
                && (i32::from(c.right) - i32::from(*r)).abs() <= 1,
            "robot {}: tick ({}, {}) oracle ({l}, {r})",
            c.id,
            c.left,
            c.right
        );
    }
}

/// One tick at `NOW` on these states, without a model.
fn run_without_model(
    tick: &mut Tick,
    out: &mut TickOutput,
    states: &[RobotState],
    readings: &ReadingTable,
    goals: &[Vec2],
) {
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(states),
        model: None,
        readings,
        goals,
    };
    tick.run(&input, out);
}

fn table() -> ReadingTable {
    let mut t = ReadingTable::new(&[0, 1, 2]);
    t.ingest(&readings(NOW - 1_000_000), NOW, 100_000_000);
    t
}

#[test]
fn dcm_commands_equal_the_planner_on_the_online_gp() {
    // Rows from the exact posterior (evaluation.row_points = 0), so the oracle's exact online
    // GP must give the same commands; the default bound is checked below.
    let mut s = setup(Method::Dcm);
    s.spec.evaluation.row_points = 0;
    let mut gp = trained_gp();
    let snap = snapshot_of(&mut gp, 1, NOW - 30_000_000);
    let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(EPS, MAX_GP_POINTS);
    assert_eq!(
        slot.offer(snap),
        Offer::Accepted {
            seq: 1,
            q: gp.len()
        }
    );
    let readings = table();
    let states = states(NOW - 10_000_000);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let mut oracle = Oracle::new();
    let mut online = OracleModel::new(&gp, &slot);
    // Several ticks: the planners' tree hysteresis must evolve identically.
    for k in 0..4u64 {
        let now = NOW + k * 50_000_000;
        let input = TickInput {
            now_ns: now,
            started: Instant::now(),
            states: Some(&states),
            model: slot.view(),
            readings: &readings,
            goals: &s.goals,
        };
        tick.run(&input, &mut out);
        assert_eq!(tick.measured(), measured_by_hand().as_slice());
        // The states are 10 ms old at NOW; the setup's command latency is 0.
        oracle.latency = (now - (NOW - 10_000_000)) as f64 * 1e-9;
        let want = oracle.step(
            &mut online,
            &states,
            &s.goals,
            &measured_by_hand(),
            Method::Dcm,
        );
        assert_commands_match(&out, &want);
        assert_eq!(out.qp, oracle.report.outcome);
        let tree: Vec<[u16; 2]> = oracle
            .report
            .tree
            .iter()
            .map(|e| [e.a as u16, e.b as u16])
            .collect();
        assert_eq!(out.tree, tree);
        for (a, b) in out.u.iter().zip(&oracle.u) {
            assert!((a - b).norm() < 1e-6, "{a:?} vs {b:?}");
        }
        assert_eq!(out.model_seq, 1);
        assert_eq!(
            out.model_age_ms as u64,
            (now - (NOW - 30_000_000)) / 1_000_000
        );
        assert_eq!(out.gp_size, gp.len());
        assert_eq!(out.robots_alive, 3);
    }
    // The test is not vacuous: the GP certifies the measured links, their rows are in the
    // QP, and the obstacle near robot 1 gives a row too.
    assert_eq!(out.tree.len(), 2);
    assert!(
        tick.report().min_tree_h > 0.0,
        "{}",
        tick.report().min_tree_h
    );
    assert_eq!(out.rows[2], 4);
    assert!(out.rows[1] >= 1);
    assert_eq!(out.outcome, StepOutcome::Solved);
    assert!(
        out.commands
            .iter()
            .all(|c| c.flags & command_flags::STOP == 0)
    );
    assert_eq!(tick.counters().normal, 4);

    // Without a snapshot the model is the prior: every link uncertified (h < 0), so the hard
    // QP is infeasible and the planner's recovery mode moves the team.
    let mut tick = Tick::new(&s);
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(&states),
        model: None,
        readings: &readings,
        goals: &s.goals,
    };
    tick.run(&input, &mut out);
    assert_eq!(out.qp, Some(QpOutcome::Recovered));
    assert_eq!(out.outcome, StepOutcome::Recovered);
    assert_eq!(out.mode, CommandMode::Normal);
    assert!(tick.report().min_tree_h < 0.0);
    assert_eq!(
        (tick.counters().recoveries, tick.counters().prior_only),
        (1, 1)
    );
}

#[test]
fn malformed_snapshots_are_rejected_and_the_last_good_one_is_used() {
    // Exact rows, so the commands can be compared with the exact oracle.
    let mut s = setup(Method::Dcm);
    s.spec.evaluation.row_points = 0;
    let mut gp = trained_gp();
    let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(EPS, MAX_GP_POINTS);
    assert!(matches!(
        slot.offer(snapshot_of(&mut gp, 1, NOW - 1)),
        Offer::Accepted { seq: 1, .. }
    ));

    // NaN in alpha.
    let mut nan = snapshot_of(&mut gp, 2, NOW);
    nan.alpha[3] = f64::NAN;
    assert!(matches!(slot.offer(nan), Offer::Rejected { seq: 2, .. }));
    // NaN deep in the Cholesky factor.
    let mut nan_l = snapshot_of(&mut gp, 3, NOW);
    let q = nan_l.q().unwrap();
    nan_l.chol_row_mut(q - 1).unwrap()[1] = f64::NAN;
    assert!(matches!(slot.offer(nan_l), Offer::Rejected { seq: 3, .. }));
    // A wrong q, as another process could write it: larger than the arrays.
    let mut bad_q = snapshot_of(&mut gp, 4, NOW);
    // SAFETY: `q` is the u32 at byte offset 24 (pinned by dcm-msgs' layout tests); writing
    // any u32 there leaves a valid ModelSnapshot (the accessors check q).
    unsafe {
        let p = (&mut *bad_q as *mut ModelSnapshot).cast::<u8>();
        p.add(24).cast::<u32>().write(MAX_GP_POINTS as u32 + 1);
    }
    assert!(bad_q.q().is_err(), "the write hit q");
    assert!(matches!(slot.offer(bad_q), Offer::Rejected { seq: 4, .. }));
    // A wrong q the other way: one more point claimed than was written (its row is zero, so
    // the factor's diagonal is 0).
    let mut short = snapshot_of(&mut gp, 5, NOW);
    let q = short.q().unwrap();
    short.set_cholesky_row(q, &vec![0.0; q + 1]).unwrap();
    assert!(matches!(slot.offer(short), Offer::Rejected { seq: 5, .. }));
    assert_eq!((slot.accepted(), slot.rejected()), (1, 4));

    // The tick runs on snapshot 1, and its commands equal the oracle on that GP.
    let readings = table();
    let states = states(NOW - 10_000_000);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(&states),
        model: slot.view(),
        readings: &readings,
        goals: &s.goals,
    };
    tick.run(&input, &mut out);
    assert_eq!(out.model_seq, 1);
    let mut online = OracleModel::new(&gp, &slot);
    let mut oracle = Oracle::new();
    oracle.latency = 0.010;
    let want = oracle.step(
        &mut online,
        &states,
        &s.goals,
        &measured_by_hand(),
        Method::Dcm,
    );
    assert_commands_match(&out, &want);
}

#[test]
fn unusable_states_stop_the_team() {
    let s = setup(Method::Dcm);
    let readings = table();
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let max_age = s.timing.max_state_age_ns;
    let mut cases: Vec<(Option<Vec<RobotState>>, StateFault)> = vec![];
    cases.push((None, StateFault::NoStates));
    cases.push((
        Some(states(NOW - max_age - 1_000_000)),
        StateFault::TooOld { id: 0, age_ms: 201 },
    ));
    let mut missing = states(NOW);
    missing.retain(|r| r.id != 1);
    cases.push((Some(missing), StateFault::Missing { id: 1 }));
    let mut dead = states(NOW);
    dead[2].flags = 0; // robot 0 (states are in reverse id order)
    cases.push((Some(dead), StateFault::NotAlive { id: 0 }));
    for (k, (st, fault)) in cases.iter().enumerate() {
        // Robots never seen before: an unusable state stops the team (a robot seen before
        // is absent instead, see the next test). A fresh tick per case.
        tick = Tick::new(&s);
        let input = TickInput {
            now_ns: NOW,
            started: Instant::now(),
            states: st.as_deref(),
            model: None,
            readings: &readings,
            goals: &s.goals,
        };
        tick.run(&input, &mut out);
        assert_eq!(out.mode, CommandMode::FallbackStop);
        assert_eq!(out.outcome, StepOutcome::NoInput);
        assert_eq!(out.stop, Some(StopReason::States(*fault)));
        assert_eq!(out.qp, None, "the step does not run");
        assert!(
            out.commands
                .iter()
                .all(|c| c.left == 0 && c.right == 0 && c.flags == command_flags::STOP)
        );
        assert_eq!(tick.counters().stale_states, 1, "case {k}");
    }
    // Exactly max_state_age old is still usable.
    let fresh = states(NOW - max_age);
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(&fresh),
        model: None,
        readings: &readings,
        goals: &s.goals,
    };
    tick.run(&input, &mut out);
    assert_eq!(out.mode, CommandMode::Normal);
}

/// Graceful degradation: a robot seen before whose state becomes unusable is absent — the
/// others keep Normal commands, its own command is zero, `absent` names it — and when only
/// one robot is left the team stops. It rejoins when its state is usable again.
#[test]
fn a_robot_seen_before_then_silent_is_absent_and_the_others_go_on() {
    let s = setup(Method::Dcm);
    let readings = table();
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let run = |tick: &mut Tick, out: &mut TickOutput, st: &[RobotState]| {
        run_without_model(tick, out, st, &readings, &s.goals)
    };
    run(&mut tick, &mut out, &states(NOW));
    assert_eq!(out.mode, CommandMode::Normal);
    assert_eq!(out.absent, 0);
    let k0 = s.ids.iter().position(|&id| id == 0).unwrap();
    let mut dead = states(NOW);
    for r in dead.iter_mut().filter(|r| r.id == 0) {
        r.flags = 0;
    }
    run(&mut tick, &mut out, &dead);
    assert_eq!(out.mode, CommandMode::Normal, "{:?}", out.stop);
    assert_eq!(out.absent, 1 << k0);
    assert_eq!(out.u[k0], Vec2::zeros());
    let c0 = out.commands.iter().find(|c| c.id == 0).unwrap();
    assert_eq!((c0.left, c0.right), (0, 0));
    assert!(
        out.tree.iter().all(|e| e[0] != 0 && e[1] != 0),
        "{:?}",
        out.tree
    );
    assert!(tick.counters().absent_ticks >= 1);
    // Two of three unusable: the team stops.
    let mut two = dead.clone();
    two.retain(|r| r.id != 1);
    run(&mut tick, &mut out, &two);
    assert_eq!(out.mode, CommandMode::FallbackStop);
    // Back: every robot usable again.
    run(&mut tick, &mut out, &states(NOW));
    assert_eq!(out.mode, CommandMode::Normal);
    assert_eq!(out.absent, 0);
}

/// Each command echoes the Telemetry sequence number of the state it was computed from
/// (robot by robot, whatever the order of the states); a state without one, an absent robot
/// and a stopped team echo nothing.
#[test]
fn commands_echo_the_state_they_were_computed_from() {
    use dcm_msgs::robot_flags;
    let s = setup(Method::Dcm);
    let readings = table();
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let run = |tick: &mut Tick, out: &mut TickOutput, st: &[RobotState]| {
        run_without_model(tick, out, st, &readings, &s.goals)
    };
    let seq_of = |id: u16| 0xABCD_0000_u32 + 0x101 * u32::from(id);
    let mut st = states(NOW);
    for r in &mut st {
        r.flags |= robot_flags::TELEMETRY_SEQ;
        r.telemetry_seq = seq_of(r.id);
    }
    // Robot 2's state has no sequence number (another pose source): no echo for it.
    for r in st.iter_mut().filter(|r| r.id == 2) {
        r.flags &= !robot_flags::TELEMETRY_SEQ;
        r.telemetry_seq = 77;
    }
    run(&mut tick, &mut out, &st);
    assert_eq!(out.mode, CommandMode::Normal, "{:?}", out.stop);
    let echo = |out: &TickOutput, id: u16| {
        out.commands
            .iter()
            .find(|c| c.id == id)
            .map(|c| c.state_seq())
    };
    assert_eq!(echo(&out, 0), Some(Some(seq_of(0))));
    assert_eq!(echo(&out, 1), Some(Some(seq_of(1))));
    assert_eq!(echo(&out, 2), Some(None));
    let c2 = out.commands.iter().find(|c| c.id == 2).unwrap();
    assert_eq!((c2.flags & command_flags::STATE_ECHO, c2.state_seq), (0, 0));
    // Robot 0 falls silent: absent, commanded to stand, no echo; the others still echo.
    let mut dead = st.clone();
    for r in dead.iter_mut().filter(|r| r.id == 0) {
        r.flags &= !robot_flags::ALIVE;
    }
    run(&mut tick, &mut out, &dead);
    assert_eq!(out.mode, CommandMode::Normal, "{:?}", out.stop);
    assert_ne!(out.absent, 0);
    assert_eq!(echo(&out, 0), Some(None));
    assert_eq!(echo(&out, 1), Some(Some(seq_of(1))));
    // A stop of the team: no command echoes anything.
    let mut two = dead.clone();
    two.retain(|r| r.id != 1);
    run(&mut tick, &mut out, &two);
    assert_eq!(out.mode, CommandMode::FallbackStop);
    assert!(out.commands.iter().all(|c| c.state_seq().is_none()));
}

#[test]
fn a_missed_deadline_stops_the_team() {
    let mut s = setup(Method::Dcm);
    s.timing.deadline_ns = 1;
    let readings = table();
    let states = states(NOW);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(&states),
        model: None,
        readings: &readings,
        goals: &s.goals,
    };
    tick.run(&input, &mut out);
    assert_eq!(out.mode, CommandMode::FallbackStop);
    assert_eq!(out.outcome, StepOutcome::FallbackStop);
    assert!(matches!(out.stop, Some(StopReason::Deadline { .. })));
    assert!(out.qp.is_some_and(QpOutcome::is_usable));
    assert_eq!(tick.counters().deadline_misses, 1);
}

#[test]
fn task_places_with_a_wrong_count_are_rejected_and_the_old_goals_kept() {
    let s = setup(Method::Dcm);
    let mut goals = Goals::new(&s.goals);
    let mut msg = TaskPlaces {
        header: Header::new(3, NOW),
        count: 0,
        _reserved: 0,
        goals: [[0.0; 2]; dcm_msgs::MAX_ROBOTS],
    };
    for g in [[1.0, 1.0], [2.0, 2.0]] {
        msg.push(g).unwrap();
    }
    assert_eq!(
        goals.apply_message(&msg),
        Err(TaskReject::Count { got: 2, want: 3 })
    );
    msg.push([f64::INFINITY, 0.0]).unwrap();
    assert_eq!(
        goals.apply_message(&msg),
        Err(TaskReject::NonFinite { index: 2 })
    );
    assert_eq!(goals.as_slice(), s.goals.as_slice());

    // The tick heads for the old goals: u_ref is goal_seeking toward them.
    let readings = table();
    let states = states(NOW);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let run = |tick: &mut Tick, out: &mut TickOutput, goals: &Goals| {
        let input = TickInput {
            now_ns: NOW,
            started: Instant::now(),
            states: Some(&states),
            model: None,
            readings: &readings,
            goals: goals.as_slice(),
        };
        tick.run(&input, out);
    };
    run(&mut tick, &mut out, &goals);
    for i in 0..3 {
        let want = goal_seeking(out.x[i], s.goals[i], s.spec.task.gain, s.spec.control.alpha);
        assert!((out.u_ref[i] - want).norm() < 1e-15);
    }
    // A valid change is taken.
    msg.goals[2] = [0.0, 0.0];
    goals.apply_message(&msg).unwrap();
    run(&mut tick, &mut out, &goals);
    let want = goal_seeking(
        out.x[2],
        Vec2::zeros(),
        s.spec.task.gain,
        s.spec.control.alpha,
    );
    assert!((out.u_ref[2] - want).norm() < 1e-15);
}

#[test]
fn mccst_uses_the_disc_model_and_distance_candidates() {
    let (range, tolerance) = (0.75, 1e-3);
    let s = setup_mccst(range, tolerance);
    let mut gp = trained_gp();
    let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(EPS, MAX_GP_POINTS);
    slot.offer(snapshot_of(&mut gp, 1, NOW));
    // Readings that would give a different graph under DCM: none at all.
    let readings = ReadingTable::new(&[0, 1, 2]);
    let states = states(NOW);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let mut oracle = Oracle::new();
    let (x, _) = Oracle::points(&states);
    // Candidates by hand from the distances: |x0 - x1| = 0.7, |x1 - x2| ~ 0.69, |x0 - x2| ~ 0.69
    // (all within 0.75), computed rather than trusted.
    let mut cand = vec![false; 9];
    for i in 0..3 {
        for j in 0..3 {
            cand[i * 3 + j] = i != j && (x[i] - x[j]).norm() <= range + tolerance;
        }
    }
    assert_eq!(cand.iter().filter(|&&c| c).count(), 6);
    for k in 0..3u64 {
        let input = TickInput {
            now_ns: NOW + k,
            started: Instant::now(),
            // The snapshot is there but MCCST must not use it.
            states: Some(&states),
            model: slot.view(),
            readings: &readings,
            goals: &s.goals,
        };
        tick.run(&input, &mut out);
        assert_eq!(tick.measured(), cand.as_slice());
        oracle.latency = k as f64 * 1e-9;
        let want = oracle.step(
            &mut DiscLinkModel { range },
            &states,
            &s.goals,
            &cand,
            s.spec.method,
        );
        assert_commands_match(&out, &want);
        let tree: Vec<[u16; 2]> = oracle
            .report
            .tree
            .iter()
            .map(|e| [e.a as u16, e.b as u16])
            .collect();
        assert_eq!(out.tree, tree);
        // The disc's h: R_c^2 - d^2 of every tree edge.
        for (e, (hab, hba)) in tick.report().tree.iter().zip(&tick.report().tree_h) {
            let h = range * range - (x[e.a] - x[e.b]).norm_squared();
            assert!((hab - h).abs() < 1e-12 && (hba - h).abs() < 1e-12);
        }
    }
    assert_eq!(out.model_seq, 0, "MCCST reports no model");
    assert_eq!(tick.counters().prior_only, 0);
}

/// Ticks at 0, 0.999 s and 1 s of a 1 s warm-up without a snapshot; `check(warming, out)`
/// after each.
fn warm_up_ticks(s: &mut ControllerSetup, mut check: impl FnMut(bool, &TickOutput)) {
    s.spec.task.warmup_s = 1.0;
    let readings = table();
    let mut tick = Tick::new(s);
    let mut out = TickOutput::new(&s.ids);
    for (dt, warming) in [(0, true), (999_000_000, true), (1_000_000_000, false)] {
        let now = NOW + dt;
        let states = states(now);
        let input = TickInput {
            now_ns: now,
            started: Instant::now(),
            states: Some(&states),
            model: None,
            readings: &readings,
            goals: &s.goals,
        };
        tick.run(&input, &mut out);
        assert_eq!(out.warming_up, warming);
        check(warming, &out);
    }
}

#[test]
fn warm_up_holds_u_ref_at_zero_then_releases_it() {
    warm_up_ticks(&mut setup(Method::Dcm), |warming, out| {
        assert_eq!(out.u_ref.iter().all(|u| u.norm() == 0.0), warming);
    });
}

#[test]
fn warm_up_still_zeroes_every_command_including_restoration() {
    // Without a snapshot every link is uncertified, so the recovery QP would move the team;
    // with `warmup_still` the controls are zero until the warm-up ends, then it moves.
    let mut s = setup(Method::Dcm);
    s.spec.task.warmup_still = true;
    warm_up_ticks(&mut s, |warming, out| {
        assert_eq!(out.qp, Some(QpOutcome::Recovered));
        let still = out.u.iter().all(|u| u.norm() == 0.0);
        assert_eq!(still, warming, "{:?}", out.u);
        let wheels_still = out.commands.iter().all(|c| c.left == 0 && c.right == 0);
        assert_eq!(wheels_still, warming);
    });
}

#[test]
fn gain_changes_only_to_valid_values() {
    let s = setup(Method::Dcm);
    let mut tick = Tick::new(&s);
    assert!(tick.set_gain(0.5));
    assert!(!tick.set_gain(f64::NAN));
    assert!(!tick.set_gain(0.0));
    assert_eq!(tick.gain(), 0.5);
}

#[test]
fn bound_rows_are_below_the_exact_barrier_and_the_commands_satisfy_them() {
    let s = setup(Method::Dcm);
    assert!(
        s.spec.evaluation.row_points > 0,
        "the default rows are the bound"
    );
    let mut gp = trained_gp();
    let snap = snapshot_of(&mut gp, 1, NOW - 30_000_000);
    let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(EPS, MAX_GP_POINTS);
    assert!(matches!(slot.offer(snap), Offer::Accepted { .. }));
    let readings = table();
    let states = states(NOW - 10_000_000);
    let mut tick = Tick::new(&s);
    let mut out = TickOutput::new(&s.ids);
    let mut exact = GpLinkModel::new(gp.clone(), FORM, 6).with_prior(PriorMean::None, EPS);
    let input = TickInput {
        now_ns: NOW,
        started: Instant::now(),
        states: Some(&states),
        model: slot.view(),
        readings: &readings,
        goals: &s.goals,
    };
    tick.run(&input, &mut out);
    let (x, _) = Oracle::points(&states);
    let r = tick.report();
    assert_eq!(r.tree.len(), 2);
    let mut gap = 0.0f64;
    for (e, &(hab, hba)) in r.tree.iter().zip(&r.tree_h) {
        let q = [LinkQuery::at(x[e.a], x[e.b]), LinkQuery::at(x[e.b], x[e.a])];
        let mut ev = [LinkEval::default(); 2];
        exact.eval(&q, &mut ev);
        assert!(
            hab <= ev[0].h + 1e-9 && hba <= ev[1].h + 1e-9,
            "{hab} {hba} vs {ev:?}"
        );
        gap = gap.max(ev[0].h - hab).max(ev[1].h - hba);
    }
    assert!(
        gap < 2.0,
        "the bound is far below the exact barrier: {gap} dB"
    );
    // The controls satisfy every row the planner built (from the bound) to the QP tolerance.
    for row in tick.planner_rows() {
        assert!(row.slack(&out.u) >= -1e-6, "{row:?}");
    }
}

/// The operator's view of the hold: with the disc model, h = R_c^2 - d^2 on every tree
/// link (both directions), so the weakest link and whether the task is held follow from
/// the positions alone. The pairs are 0.60-0.71 m apart: R_c = 0.75 m certifies them all;
/// R_c = 0.58 m with a 15 cm edge tolerance keeps them as edges, none certified (h < 0).
#[test]
fn the_tick_reports_the_hold_and_the_weakest_tree_link() {
    let pts = [
        Vec2::new(0.0, 0.0),
        Vec2::new(0.6, 0.0),
        Vec2::new(0.25, 0.62),
    ];
    let mut states = states(NOW);
    for st in &mut states {
        let i = usize::from(st.id);
        let pose = axle_for(pts[i], HEADINGS[i]);
        (st.x, st.y) = (pose.pos.x, pose.pos.y);
    }
    let (x, _) = Oracle::points(&states);
    for (range, held) in [(0.75, false), (0.58, true)] {
        let mut s = setup_mccst(range, 0.15);
        s.spec.control.hold_task_while_uncertified = true;
        let readings = ReadingTable::new(&[0, 1, 2]);
        let mut tick = Tick::new(&s);
        let mut out = TickOutput::new(&s.ids);
        for k in 1..=3u64 {
            let input = TickInput {
                now_ns: NOW + k,
                started: Instant::now(),
                states: Some(&states),
                model: None,
                readings: &readings,
                goals: &s.goals,
            };
            tick.run(&input, &mut out);
            assert_eq!(out.task_held, held, "R_c {range}");
            let ((link, h), tree) = (out.weakest_link.expect("a tree"), &out.tree);
            let hs: Vec<f64> = tree
                .iter()
                .map(|&[a, b]| range * range - (x[a as usize] - x[b as usize]).norm_squared())
                .collect();
            let want = hs.iter().copied().fold(f64::INFINITY, f64::min);
            let most = hs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(most - want > 1e-4, "tree links of distinct h: {hs:?}");
            assert!((h - want).abs() < 1e-9, "weakest h {h} vs {want}");
            assert!(tree.iter().any(|&[a, b]| [a, b] == link || [b, a] == link));
            assert_eq!(h < 0.0, held);
            assert_eq!(tick.counters().task_held, if held { k } else { 0 });
        }
    }
}
