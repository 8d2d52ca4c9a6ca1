//! Prints a map of how strong links of a given length are around each free point.
use dcm_core::Vec2;
use dcm_world::{RssiField, World};
fn main() -> anyhow::Result<()> {
    let w = World::load(&dcm_world::default_world_dir())?;
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let d = a.first().copied().unwrap_or(0.45);
    let cfg = dcm_world::SmoothConfig {
        bw_tx: a.get(1).copied().unwrap_or(0.3),
        bw_rx: a.get(2).copied().unwrap_or(0.15),
        ..Default::default()
    };
    let mut env = dcm_sim::run::build_env(&w)?;
    env.smooth = dcm_world::SmoothTruth::new(&w.dataset, &w.map, cfg)?;
    let b = env.map.bounds();
    let mut y = b.max.y - 0.1;
    while y > b.min.y {
        let mut x = b.min.x + 0.1;
        let mut line = format!("{y:5.2} ");
        while x < b.max.x {
            let p = Vec2::new(x, y);
            if !env.map.is_free(p) || env.map.clearance(p) < 0.38 {
                line.push_str("  #");
            } else {
                let mut best = -99.0f64;
                for k in 0..8 {
                    let th = k as f64 * std::f64::consts::TAU / 8.0;
                    let q = p + d * Vec2::new(th.cos(), th.sin());
                    let v = env.smooth.rssi(p, q).min(env.smooth.rssi(q, p));
                    best = best.max(v);
                }
                line.push_str(&format!("{:3.0}", best));
            }
            x += 0.2;
        }
        println!("{line}");
        y -= 0.2;
    }
    Ok(())
}
