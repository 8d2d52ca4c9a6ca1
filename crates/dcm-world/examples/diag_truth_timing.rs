//! Times the ground-truth fields on the shipped dataset:
//! `cargo run --release -p dcm-world --example diag_truth_timing`.

use std::hint::black_box;
use std::time::Instant;

use dcm_core::Vec2;
use dcm_world::{
    DEFAULT_READING_K, NearestTruth, ReadingModel, RssiField, SmoothConfig, SmoothTruth, World,
    default_world_dir,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CALLS: usize = 2_000_000;

fn per_call(name: &str, pairs: &[(Vec2, Vec2)], mut f: impl FnMut(Vec2, Vec2) -> f64) {
    let start = Instant::now();
    let mut sum = 0.0;
    for &(tx, rx) in pairs {
        sum += f(black_box(tx), black_box(rx));
    }
    let ns = start.elapsed().as_secs_f64() * 1e9 / pairs.len() as f64;
    println!(
        "  {name}: {ns:.0} ns per call (checksum {:.1})",
        black_box(sum)
    );
}

fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

struct Fields {
    smooth: SmoothTruth,
    nearest: NearestTruth,
    model: ReadingModel,
    world: World,
}

fn bench_all(f: &Fields, pairs: &[(Vec2, Vec2)], rng: &mut ChaCha8Rng) {
    per_call("SmoothTruth::rssi", pairs, |tx, rx| f.smooth.rssi(tx, rx));
    per_call("NearestTruth::rssi", pairs, |tx, rx| f.nearest.rssi(tx, rx));
    per_call("ReadingModel::reading", pairs, |tx, rx| {
        f.model.reading(tx, rx, rng)
    });
    per_call("OccupancyMap::clearance", pairs, |tx, _| {
        f.world.map.clearance(tx)
    });
}

fn main() -> Result<(), dcm_world::WorldError> {
    let t0 = Instant::now();
    let world = World::load(&default_world_dir())?;
    println!("World::load: {:.1} ms", ms(t0));
    let t0 = Instant::now();
    let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
    println!("SmoothTruth::new: {:.1} ms", ms(t0));
    let t0 = Instant::now();
    let nearest = NearestTruth::new(&world.dataset)?;
    println!("NearestTruth::new: {:.1} ms", ms(t0));
    let t0 = Instant::now();
    let model = ReadingModel::new(&world.dataset, smooth.clone(), DEFAULT_READING_K)?;
    println!("ReadingModel::new: {:.1} ms", ms(t0));
    let fields = Fields {
        smooth,
        nearest,
        model,
        world,
    };

    let b = fields.world.map.bounds();
    let point = |rng: &mut ChaCha8Rng| {
        Vec2::new(
            rng.random_range(b.min.x..b.max.x),
            rng.random_range(b.min.y..b.max.y),
        )
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pairs: Vec<(Vec2, Vec2)> = (0..CALLS)
        .map(|_| (point(&mut rng), point(&mut rng)))
        .collect();
    println!("independent uniformly random (tx, rx) pairs (cache-cold worst case):");
    bench_all(&fields, &pairs, &mut rng);

    // 10 robots on a slow random walk (5 mm per step), every ordered pair at each step: the
    // access pattern of a simulation.
    let mut robots: Vec<Vec2> = (0..10).map(|_| point(&mut rng)).collect();
    let mut walk = Vec::with_capacity(CALLS);
    while walk.len() < CALLS {
        for r in robots.iter_mut() {
            let step = Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            *r = (*r + step * 5e-3).sup(&b.min).inf(&b.max);
        }
        for (i, &a) in robots.iter().enumerate() {
            for (j, &c) in robots.iter().enumerate() {
                if i != j {
                    walk.push((a, c));
                }
            }
        }
    }
    println!("10 robots on a random walk, all ordered pairs per step:");
    bench_all(&fields, &walk, &mut rng);
    Ok(())
}
