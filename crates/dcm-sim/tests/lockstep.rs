//! Lockstep: the controller's tick and the simulator's step run the same policy. The same
//! scenario (the shipped site and paper-5), the same readings and the same model snapshots
//! (the ingest's `SnapshotWriter` into a shared-memory message for the tick, the
//! simulator's `PackedGpBuf` for its step, both from one learner) give bit-identical wheel
//! commands and trees for hundreds of steps.
//!
//! The tick is built by `ControllerSetup::from_site` (the daemon's path), the simulator's
//! policy by `dcm_sim::run::sim_policy` (the simulator's path). Two settings are aligned on
//! purpose, each a wall-clock guard that must not decide the outcome of a test: the tick's
//! QP time limit is the simulator's (1 s, lockstep), and its deadline is off.

use std::path::PathBuf;
use std::time::Instant;

use dcm_config::Site;
use dcm_controller::model::ModelSlot;
use dcm_controller::readings::ReadingTable;
use dcm_controller::{ControllerSetup, Tick, TickInput, TickOutput};
use dcm_core::Vec2;
use dcm_core::data::{DataRuleExt, IngestCounts};
use dcm_core::gp::OnlineGp;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::policy::{ModelInput, PolicyInput, Snapshot};
use dcm_core::unicycle::{Pose, wheel_command};
use dcm_ingest::snapshot::{SnapshotMeta, SnapshotWriter};
use dcm_msgs::{CommandMode, Header, ModelSnapshot, RobotState, RssiSample, robot_flags};
use dcm_sim::run::{RunMethod, build_env, sim_policy};
use dcm_world::World;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const STEPS: usize = 300;
/// Ingest's default publish rate, 2 Hz, at the controller's 20 Hz: every 10th step.
const PUBLISH_EVERY: usize = 10;

fn site() -> Site {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/site.toml"
    ));
    Site::load(&p).expect("the shipped site loads")
}

#[test]
fn tick_and_simulator_step_give_identical_commands() {
    let site = site();
    let world = World::load(&site.config.world).expect("the shipped world loads");
    let env = build_env(&world).expect("truths build");
    let scenario = site.scenario.clone();
    let n = scenario.robots.len();

    let mut setup = ControllerSetup::from_site(&site, &env.map).expect("setup");
    setup.spec.control.qp.time_limit = 1.0;
    setup.timing.deadline_ns = u64::MAX / 4;
    // The simulator's commands act at once on exact positions (its states are stamped now):
    // the controller's latency margin is then 0 as well.
    setup.timing.command_latency_ns = 0;
    let mut tick = Tick::new(&setup);
    let mut out = TickOutput::new(&setup.ids);
    let mut table = ReadingTable::new(&setup.ids);
    let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(setup.spec.eps, setup.spec.max_gp_points);
    let mut writer = SnapshotWriter::new(
        SnapshotMeta {
            sigma_f: scenario.gp.sigma_f,
            length: scenario.gp.length,
            eps: scenario.data.eps,
            barrier: scenario.barrier,
        },
        scenario.gp.budget,
    );

    let mut policy = sim_policy(&env, &scenario, RunMethod::of(&scenario));
    assert_eq!(policy.spec(), &{
        let mut s = setup.spec.clone();
        s.control.qp.time_limit = 1.0;
        s
    });
    let mut buf = PackedGpBuf::default();
    let mut sim_snapshot: Option<(u64, u64)> = None;

    let mut gp = OnlineGp::new(scenario.gp, n * (n - 1)).expect("gp");
    let mut counts = IngestCounts::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let d = setup.drive.projection;
    let headings: [f64; 5] = [0.3, 2.0, -1.2, 0.9, -2.6];
    let mut poses: Vec<Pose> = scenario
        .starts()
        .iter()
        .zip(headings)
        .map(|(x, theta)| Pose {
            pos: x - d * Vec2::new(theta.cos(), theta.sin()),
            theta,
        })
        .collect();
    let goals = scenario.goals();
    let mut readings = vec![f64::NAN; n * n];
    let mut x = vec![Vec2::zeros(); n];
    let (mut u_ref, mut u) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
    let (mut moving, mut held, mut loads) = (0, 0, 0);
    let t0 = 5_000_000_000u64;

    for step in 0..STEPS {
        let now = t0 + step as u64 * 50_000_000;
        for (xi, p) in x.iter_mut().zip(&poses) {
            *xi = p.control_point(d);
        }
        // Readings: the truth's noisy readings, as the f32 the wire carries.
        let mut samples = vec![];
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let r = env.reading.reading(x[i], x[j], &mut rng) as f32;
                readings[i * n + j] = f64::from(r);
                samples.push(RssiSample {
                    tx: i as u16,
                    rx: j as u16,
                    rssi_db: r,
                    stamp_ns: now,
                });
                scenario
                    .data
                    .offer(&mut gp, x[i], x[j], f64::from(r), &mut counts)
                    .expect("offer");
            }
        }
        table.ingest(&samples, now, setup.timing.reading_future_ns);
        // The learner publishes: to the tick through the ingest's writer and the slot, to
        // the simulator's step through its buffer.
        if step % PUBLISH_EVERY == 0 {
            gp.refresh();
            let mut m = ModelSnapshot::boxed();
            writer.fill(&mut gp, counts.appended, &mut m).expect("fill");
            let seq = (step / PUBLISH_EVERY + 1) as u64;
            m.header = Header::new(seq, now);
            slot.offer(m);
            buf.fill(&mut gp);
            sim_snapshot = Some((seq, now));
        }
        let states: Vec<RobotState> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| RobotState {
                id: i as u16,
                flags: robot_flags::ALIVE | robot_flags::ENABLED,
                telemetry_seq: 0,
                x: p.pos.x,
                y: p.pos.y,
                theta: p.theta,
                v: 0.0,
                w: 0.0,
                stamp_ns: now,
            })
            .collect();
        tick.run(
            &TickInput {
                now_ns: now,
                started: Instant::now(),
                states: Some(&states),
                model: slot.view(),
                readings: &table,
                goals: &goals,
            },
            &mut out,
        );
        let model: ModelInput<'_> = match sim_snapshot {
            Some(id) => ModelInput::Snapshot(Snapshot {
                gp: buf.view(),
                form: scenario.barrier,
                id,
            }),
            None => ModelInput::None,
        };
        let status = policy.step(
            &PolicyInput {
                now_ns: now,
                x: &x,
                readings: &readings,
                goals: &goals,
            },
            model,
            &mut u_ref,
            &mut u,
        );
        loads += usize::from(status.loaded);

        assert_eq!(out.mode, CommandMode::Normal, "step {step}: {:?}", out.stop);
        assert_eq!(out.x, x, "step {step}: control points");
        assert_eq!(
            tick.measured(),
            policy.measured(),
            "step {step}: candidates"
        );
        assert_eq!(out.u, u, "step {step}: controls");
        for (i, c) in out.commands.iter().enumerate() {
            let w = wheel_command(u[i], poses[i].theta, &setup.drive);
            assert_eq!(
                (c.left, c.right),
                (w.left, w.right),
                "step {step} robot {i}"
            );
        }
        let tree: Vec<[u16; 2]> = policy
            .report()
            .tree
            .iter()
            .map(|e| [e.a as u16, e.b as u16])
            .collect();
        assert_eq!(out.tree, tree, "step {step}: tree");
        assert_eq!(out.task_held, policy.report().task_held);
        moving += usize::from(u.iter().any(|v| v.norm() > 1e-3));
        held += usize::from(out.task_held && !out.warming_up);

        // Move: the axle follows the control point's velocity, the heading turns towards it.
        for (p, v) in poses.iter_mut().zip(&u) {
            p.pos += v * 0.05;
            if v.norm() > 1e-6 {
                p.theta += 0.2 * (v.y.atan2(v.x) - p.theta).sin();
            }
        }
    }
    // The run exercised what it compares: the team moved, snapshots were taken in, and the
    // task was held at times (the uncertified-tree path).
    assert!(moving > STEPS / 2, "moving in {moving} steps");
    assert!(
        loads >= STEPS / PUBLISH_EVERY - 1,
        "{loads} snapshots loaded"
    );
    println!("moving {moving}, held {held}, loads {loads} of {STEPS} steps");
}
