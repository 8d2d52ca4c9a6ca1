//! Realistic inputs for the benchmarks: the shipped arena and RSSI truth, teams spread over it
//! as in the sweep, and a GP filled with readings of nearby pairs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dcm_core::Vec2;
use dcm_core::data::{DataRuleExt, IngestCounts};
use dcm_core::gp::{GpParams, OnlineGp};
use dcm_world::scenario::{RobotSpec, Scenario, random_team};
use dcm_world::{OccupancyMap, ReadingModel, RssiField, SmoothConfig, SmoothTruth, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The shipped `config/` folder.
pub fn config_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"))
}

/// The workspace root.
pub fn workspace_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// The arena, its truth and reading model, and the method parameters of the shipped
/// scenario (`config/paper-5.toml`).
pub struct Env {
    /// The occupancy map.
    pub map: OccupancyMap,
    /// The smooth truth.
    pub smooth: SmoothTruth,
    /// Noisy readings around the smooth truth.
    pub reading: ReadingModel,
    /// The shipped scenario (method parameters; its robots are not used).
    pub scenario: Scenario,
    /// Obstacle sphere centres (as the controller computes them).
    pub obstacles: Vec<Vec2>,
    /// The world folder it was loaded from (a private site's `world`).
    pub world_dir: PathBuf,
}

impl Env {
    /// Loads the shipped world and scenario.
    pub fn load() -> Result<Env> {
        Env::load_from(
            &dcm_world::default_world_dir(),
            &config_dir().join("paper-5.toml"),
        )
    }

    /// Loads a world folder and a scenario file.
    pub fn load_from(world_dir: &Path, scenario: &Path) -> Result<Env> {
        let world = World::load(world_dir)
            .with_context(|| format!("loading the world {}", world_dir.display()))?;
        let smooth = SmoothTruth::new(&world.dataset, &world.map, SmoothConfig::default())?;
        let reading =
            ReadingModel::new(&world.dataset, smooth.clone(), dcm_world::DEFAULT_READING_K)?;
        let scenario = Scenario::load(scenario)
            .with_context(|| format!("loading the scenario {}", scenario.display()))?;
        let obstacles = world.map.obstacle_spheres(scenario.obstacles.spacing);
        Ok(Env {
            map: world.map,
            smooth,
            reading,
            scenario,
            obstacles,
            world_dir: world_dir.to_path_buf(),
        })
    }

    /// Clearance robots keep from obstacles in a generated team (as in the sweep).
    pub fn clearance(&self) -> f64 {
        self.scenario.obstacle_radius() + 0.02
    }
}

/// How a team was placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// `dcm_world::scenario::random_team`, as in the sweep (strongly connected starts).
    RandomTeam,
    /// A jittered grid over the free space (`random_team` found no team).
    JitteredGrid,
}

impl Placement {
    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Placement::RandomTeam => "random_team",
            Placement::JitteredGrid => "jittered grid",
        }
    }
}

/// A team: start control points and task places.
#[derive(Debug, Clone)]
pub struct Team {
    /// Start control points.
    pub x: Vec<Vec2>,
    /// Task places.
    pub goals: Vec<Vec2>,
    /// How it was placed.
    pub placement: Placement,
}

impl Team {
    /// Team size.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True for no robots.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The team as scenario robots.
    pub fn specs(&self) -> Vec<RobotSpec> {
        self.x
            .iter()
            .zip(&self.goals)
            .map(|(s, g)| RobotSpec {
                start: [s.x, s.y],
                goal: [g.x, g.y],
            })
            .collect()
    }
}

/// A team of `n` robots: the sweep's `random_team`, or a jittered grid over the free space
/// when `random_team` finds none (it places each robot within 1 m of an earlier one with a
/// strong link; at 100 robots in this 4.7 m x 5.9 m arena it gives up after its 200
/// attempts, ~0.8 s).
pub fn team(env: &Env, n: usize, seed: u64) -> Team {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = &env.scenario;
    if let Some(specs) = random_team(
        n,
        &env.map,
        &env.smooth,
        s.data.eps,
        s.control.r_s,
        env.clearance(),
        &mut rng,
    ) {
        return Team {
            x: specs
                .iter()
                .map(|r| Vec2::new(r.start[0], r.start[1]))
                .collect(),
            goals: specs
                .iter()
                .map(|r| Vec2::new(r.goal[0], r.goal[1]))
                .collect(),
            placement: Placement::RandomTeam,
        };
    }
    jittered_grid(env, n, &mut rng)
}

/// A uniformly drawn free point with the team's obstacle clearance.
pub fn free_point(env: &Env, rng: &mut impl Rng) -> Vec2 {
    let b = env.map.bounds();
    loop {
        let p = Vec2::new(
            rng.random_range(b.min.x..b.max.x),
            rng.random_range(b.min.y..b.max.y),
        );
        if env.map.is_free(p) && env.map.clearance(p) >= env.clearance() {
            return p;
        }
    }
}

/// `n` robots on a grid over the free space (spacing shrunk until `n` free nodes exist),
/// each node jittered by up to a fifth of the spacing, at least `r_s + 0.05` apart.
fn jittered_grid(env: &Env, n: usize, rng: &mut ChaCha8Rng) -> Team {
    let b = env.map.bounds();
    let r_min = env.scenario.control.r_s + 0.05;
    let mut spacing = 1.0_f64;
    let nodes = loop {
        let mut nodes = vec![];
        let mut y = b.min.y + 0.5 * spacing;
        while y < b.max.y {
            let mut x = b.min.x + 0.5 * spacing;
            while x < b.max.x {
                let p = Vec2::new(x, y);
                if env.map.is_free(p) && env.map.clearance(p) >= env.clearance() {
                    nodes.push(p);
                }
                x += spacing;
            }
            y += spacing;
        }
        if nodes.len() >= n || spacing <= r_min * 1.05 {
            break nodes;
        }
        spacing *= 0.95;
    };
    // The n nodes closest to the free space's centroid keep the team compact.
    let c = nodes.iter().fold(Vec2::zeros(), |a, p| a + p) / nodes.len().max(1) as f64;
    let mut nodes = nodes;
    nodes.sort_by(|a, b| (a - c).norm().total_cmp(&(b - c).norm()));
    nodes.truncate(n);
    let jitter = 0.2 * (spacing - r_min).max(0.0);
    let mut x: Vec<Vec2> = vec![];
    for p in nodes {
        let mut q = p;
        for _ in 0..20 {
            let cand = p + Vec2::new(
                rng.random_range(-jitter..=jitter),
                rng.random_range(-jitter..=jitter),
            );
            if env.map.is_free(cand)
                && env.map.clearance(cand) >= env.clearance()
                && x.iter().all(|o| (o - cand).norm() >= r_min)
            {
                q = cand;
                break;
            }
        }
        x.push(q);
    }
    let goals = (0..x.len()).map(|_| free_point(env, rng)).collect();
    Team {
        x,
        goals,
        placement: Placement::JitteredGrid,
    }
}

/// How far (m) a sample's positions lie from the team's current positions: the team has been
/// moving around its current configuration.
pub const HISTORY_RADIUS: f64 = 0.5;

/// Pairs whose readings are offered: robots closer than this (m). Farther pairs are almost
/// always below psi in this arena and the data rule would drop them.
pub const PAIR_RANGE: f64 = 1.5;

/// A GP with `q` active points learned from readings of nearby pairs of `team`: each sample
/// takes a random directed pair closer than [`PAIR_RANGE`], moves both ends by up to
/// [`HISTORY_RADIUS`] (within the free space), draws a noisy reading and offers it through the
/// data rule (psi). Stops when the active set holds `q` points (the budget is `q`, so nothing
/// is evicted before). Returns the GP and the offer counts.
pub fn filled_gp(env: &Env, team: &Team, q: usize, seed: u64) -> Result<(OnlineGp, IngestCounts)> {
    let params = GpParams {
        budget: q.max(1),
        ..env.scenario.gp
    };
    let mut gp = OnlineGp::new(params, 64)?;
    let mut counts = IngestCounts::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pairs = near_pairs(&team.x, PAIR_RANGE);
    anyhow::ensure!(
        !pairs.is_empty(),
        "no pair of robots closer than {PAIR_RANGE} m"
    );
    let rule = env.scenario.data;
    let mut offers = 0usize;
    while gp.len() < q {
        offers += 1;
        anyhow::ensure!(
            offers < 200 * q + 10_000,
            "the GP did not fill to {q} points"
        );
        let (i, j) = pairs[rng.random_range(0..pairs.len())];
        let (tx, rx) = if rng.random_bool(0.5) { (i, j) } else { (j, i) };
        let a = jitter_free(env, team.x[tx], &mut rng);
        let b = jitter_free(env, team.x[rx], &mut rng);
        let r = env.reading.reading(a, b, &mut rng);
        rule.offer(&mut gp, a, b, r, &mut counts)?;
    }
    gp.refresh();
    Ok((gp, counts))
}

/// Unordered pairs (i < j) closer than `range`.
pub fn near_pairs(x: &[Vec2], range: f64) -> Vec<(usize, usize)> {
    let mut v = vec![];
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            if (x[i] - x[j]).norm() < range {
                v.push((i, j));
            }
        }
    }
    v
}

fn jitter_free(env: &Env, p: Vec2, rng: &mut impl Rng) -> Vec2 {
    for _ in 0..50 {
        // Radius HISTORY_RADIUS * U^2: most samples near where the robots are now (they
        // measure all the time where they stand), fewer along where they came from.
        let u: f64 = rng.random_range(0.0..1.0);
        let r = HISTORY_RADIUS * u * u;
        let th = rng.random_range(0.0..std::f64::consts::TAU);
        let c = p + r * Vec2::new(th.cos(), th.sin());
        if env.map.is_free(c) {
            return c;
        }
    }
    p
}

/// One reading of every directed pair (tx, rx), as the bridge forwards them: `out[tx * n + rx]`.
pub fn readings(env: &Env, x: &[Vec2], rng: &mut impl Rng, out: &mut Vec<f64>) {
    let n = x.len();
    out.clear();
    out.resize(n * n, f64::NAN);
    for i in 0..n {
        for j in 0..n {
            if i != j {
                out[i * n + j] = env.reading.reading(x[i], x[j], rng);
            }
        }
    }
}

/// The smooth truth of a directed link (for checks).
pub fn truth(env: &Env, tx: Vec2, rx: Vec2) -> f64 {
    env.smooth.rssi(tx, rx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn teams_and_gps_have_the_requested_sizes() {
        let env = Env::load().unwrap();
        let r_min = env.scenario.control.r_s + 0.05;
        for n in [5, 100] {
            let t = team(&env, n, 3);
            assert_eq!(t.len(), n);
            assert_eq!(t.goals.len(), n);
            for (i, a) in t.x.iter().enumerate() {
                assert!(env.map.is_free(*a));
                for b in &t.x[..i] {
                    assert!((a - b).norm() >= r_min - 1e-9);
                }
            }
            if n == 100 {
                assert_eq!(t.placement, Placement::JitteredGrid);
            }
        }
        let t = team(&env, 5, 3);
        let (gp, counts) = filled_gp(&env, &t, 60, 1).unwrap();
        assert_eq!(gp.len(), 60);
        assert_eq!(counts.appended, 60);
        assert_eq!(counts.evicted, 0);
    }
}
