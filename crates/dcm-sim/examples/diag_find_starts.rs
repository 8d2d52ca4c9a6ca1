//! Searches for a compact 5-robot start cluster around a centre that is strongly connected
//! under both truths (used once to choose config/paper-5.toml's starts).
use dcm_core::Vec2;
use dcm_world::World;
use dcm_world::scenario::strongly_connected;
use rand::{Rng, SeedableRng};
fn main() -> anyhow::Result<()> {
    let w = World::load(&dcm_world::default_world_dir())?;
    let env = dcm_sim::run::build_env(&w)?;
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let c = Vec2::new(a[0], a[1]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.get(2).copied().unwrap_or(1.0) as u64);
    for _ in 0..20000 {
        let pts: Vec<Vec2> = (0..5)
            .map(|_| c + Vec2::new(rng.random_range(-0.45..0.45), rng.random_range(-0.45..0.45)))
            .collect();
        let ok_sep = (0..5).all(|i| (0..i).all(|j| (pts[i] - pts[j]).norm() > 0.35));
        let ok_free = pts
            .iter()
            .all(|p| env.map.is_free(*p) && env.map.clearance(*p) > 0.45);
        if ok_sep
            && ok_free
            && strongly_connected(&pts, &env.smooth, -24.0)
            && strongly_connected(&pts, &env.nearest, -25.0)
        {
            for p in &pts {
                println!("start = [{:.2}, {:.2}]", p.x, p.y);
            }
            return Ok(());
        }
    }
    println!("none");
    Ok(())
}
