//! The method in one step, for a newcomer: load the shipped dataset and the paper-5
//! scenario, let the 5-robot team read every link a few times at its start, publish the
//! learned GP as the ingest process would, run one step of the policy the controller runs,
//! and print the controls and the tree.
//!
//! `cargo run --release -p dcm-core --example one_step`

use dcm_core::Vec2;
use dcm_core::data::{DataRuleExt, IngestCounts};
use dcm_core::gp::OnlineGp;
use dcm_core::gp_view::PackedGpBuf;
use dcm_core::policy::{ModelInput, Planner, Policy, PolicyInput, Snapshot};
use dcm_world::scenario::Scenario;
use dcm_world::{ReadingModel, SmoothConfig, SmoothTruth, World};
use rand::SeedableRng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let world = World::load(&dcm_world::default_world_dir())?;
    let scenario = Scenario::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/paper-5.toml"
    )))?;
    let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
    let reading = ReadingModel::new(&world.dataset, smooth, dcm_world::DEFAULT_READING_K)?;
    let x = scenario.starts();
    let n = x.len();

    // 1. Data: 40 rounds of readings of every directed link (2 s at 20 Hz), the data rule
    //    (R >= psi, label R - eps) into the online GP.
    let mut gp = OnlineGp::new(scenario.gp, n * (n - 1))?;
    let mut counts = IngestCounts::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut readings = vec![f64::NAN; n * n];
    for _ in 0..40 {
        for i in 0..n {
            for j in (0..n).filter(|&j| j != i) {
                readings[i * n + j] = reading.reading(x[i], x[j], &mut rng);
                let r = readings[i * n + j];
                scenario.data.offer(&mut gp, x[i], x[j], r, &mut counts)?;
            }
        }
    }
    // 2. The published model: what the ingest process writes to shared memory.
    let mut snapshot = PackedGpBuf::default();
    snapshot.fill(&mut gp);
    println!(
        "GP: {} points from {} samples",
        gp.len(),
        counts.merged + counts.appended
    );

    // 3. One step of the policy (warm-up off, so the task acts at once).
    let mut spec = scenario.method_spec(Planner::Deployed);
    spec.task.warmup_s = 0.0;
    let obstacles = world.map.obstacle_spheres(scenario.obstacles.spacing);
    let mut policy = Policy::new(spec, n, obstacles, 20);
    let (mut u_ref, mut u) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
    let model: ModelInput<'_> = ModelInput::Snapshot(Snapshot {
        gp: snapshot.view(),
        form: scenario.barrier,
        id: (1, 0),
    });
    let input = PolicyInput {
        now_ns: 0,
        x: &x,
        readings: &readings,
        goals: &scenario.goals(),
    };
    policy.step(&input, model, &mut u_ref, &mut u);

    let report = policy.report();
    println!("QP: {:?}, task held: {}", report.outcome, report.task_held);
    for i in 0..n {
        println!(
            "robot {i}: x = ({:.2}, {:.2})  u_ref = ({:+.3}, {:+.3})  u = ({:+.3}, {:+.3}) m/s",
            x[i].x, x[i].y, u_ref[i].x, u_ref[i].y, u[i].x, u[i].y
        );
    }
    for (e, (hab, hba)) in report.tree.iter().zip(&report.tree_h) {
        println!("tree {} - {}: h = {hab:+.2} / {hba:+.2} dB", e.a, e.b);
    }
    Ok(())
}
