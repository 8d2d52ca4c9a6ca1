//! Prints the smooth-truth RSSI matrix of the points given as x,y pairs on the command line.
use dcm_world::{RssiField, World};
fn main() -> anyhow::Result<()> {
    let w = World::load(&dcm_world::default_world_dir())?;
    let env = dcm_sim::run::build_env(&w)?;
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap_or(0.0))
        .collect();
    let p: Vec<dcm_core::Vec2> = a
        .chunks(2)
        .map(|c| dcm_core::Vec2::new(c[0], c[1]))
        .collect();
    for (i, pi) in p.iter().enumerate() {
        print!(
            "{i} ({:.2},{:.2}) clr {:.2}:",
            pi.x,
            pi.y,
            env.map.clearance(*pi)
        );
        for pj in &p {
            print!(
                " {:6.1}/{:6.1}",
                env.smooth.rssi(*pi, *pj),
                env.nearest.rssi(*pi, *pj)
            );
        }
        println!();
    }
    Ok(())
}
