//! Draws a team of N robots for a world and prints its `[[robots]]` tables (used once to make
//! `config/scale-50.toml`'s team). The starts come from the sweep's `random_team` (free with
//! the team's obstacle clearance, more than `r_s + 0.05` m apart, each within 1 m of an earlier
//! one with a strong link both ways: the team is strongly connected under the smooth truth);
//! each task place is the start moved by the shift (dx, dy) (the formation, which is connected,
//! moves as a whole), or by the longest free fraction of it (3/4, 1/2, 1/4, else none). The drawn scenario is
//! checked with the daemons' own world check before it is printed.
//!
//! `cargo run --release -p dcm-bench --example make_scenario -- <world dir> <base scenario> <n> <seed> <dx> <dy>`
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use dcm_core::Vec2;
use dcm_world::scenario::{RobotSpec, Scenario, check_world_dir, random_team};
use dcm_world::{SmoothConfig, SmoothTruth, World};
use rand::SeedableRng;

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 6 {
        bail!("usage: make_scenario <world dir> <base scenario> <n> <seed> <dx> <dy>");
    }
    let dir = PathBuf::from(&a[0]);
    let mut s = Scenario::load(&PathBuf::from(&a[1])).context("base scenario")?;
    let n: usize = a[2].parse()?;
    let seed: u64 = a[3].parse()?;
    let shift = Vec2::new(a[4].parse()?, a[5].parse()?);
    let world = World::load(&dir)?;
    let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
    let clearance = s.obstacle_radius() + 0.02;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let specs = random_team(
        n,
        &world.map,
        &smooth,
        s.data.eps,
        s.control.r_s,
        clearance,
        &mut rng,
    )
    .context("random_team found no team")?;
    let free = |p: Vec2| world.map.is_free(p) && world.map.clearance(p) >= clearance;
    s.robots = specs
        .iter()
        .map(|r| {
            let st = Vec2::new(r.start[0], r.start[1]);
            // The longest free fraction of the shift (1, 3/4, 1/2, 1/4), else the start.
            let g = [1.0, 0.75, 0.5, 0.25]
                .iter()
                .map(|f| st + *f * shift)
                .find(|g| free(*g))
                .unwrap_or(st);
            // Rounded as printed, so the check below is of the printed scenario.
            let round = |v: f64| (v * 100.0).round() / 100.0;
            RobotSpec {
                start: [round(r.start[0]), round(r.start[1])],
                goal: [round(g.x), round(g.y)],
            }
        })
        .collect();
    check_world_dir(&s, &dir).context("the drawn team fails the world check")?;
    let x = s.starts();
    let mut dmin = f64::INFINITY;
    for i in 0..x.len() {
        for j in 0..i {
            dmin = dmin.min((x[i] - x[j]).norm());
        }
    }
    println!(
        "# {n} robots, seed {seed}, shift ({}, {}); min start distance {dmin:.3} m",
        shift.x, shift.y
    );
    for r in &s.robots {
        println!(
            "\n[[robots]]\nstart = [{:.2}, {:.2}]\ngoal = [{:.2}, {:.2}]",
            r.start[0], r.start[1], r.goal[0], r.goal[1]
        );
    }
    Ok(())
}
