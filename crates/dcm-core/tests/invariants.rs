//! Property test over random feasible scenarios: with the disc model as both the link model
//! and the truth (so the controller's model is exact), a team started connected and
//! collision-free never collides and never loses connectivity of the disc graph, whatever
//! the task places — the invariants of the CBF rows (eq. b_safe, data_cbc) under the
//! single-integrator dynamics, checked step by step.

use dcm_core::Vec2;
use dcm_core::graph::{UnionFind, is_connected};
use dcm_core::link::DiscLinkModel;
use dcm_core::step::{ControlParams, StepPlanner, StepReport, goal_seeking};
use proptest::prelude::*;

fn disc_adjacency(x: &[Vec2], r: f64) -> Vec<bool> {
    let n = x.len();
    let mut a = vec![false; n * n];
    for i in 0..n {
        for j in 0..n {
            a[i * n + j] = i != j && (x[i] - x[j]).norm() <= r;
        }
    }
    a
}

/// A connected, collision-free chain-like start: each robot within 0.5..0.9 m of an earlier one.
fn team(seed: &[(f64, f64, usize)]) -> Vec<Vec2> {
    let mut x: Vec<Vec2> = vec![Vec2::zeros()];
    for &(ang, r, parent) in seed {
        let p = x[parent % x.len()] + r * Vec2::new(ang.cos(), ang.sin());
        if x.iter().all(|q| (q - p).norm() >= 0.35) {
            x.push(p);
        }
    }
    x
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn no_collision_and_no_loss_of_connectivity(
        seed in proptest::collection::vec((0.0f64..std::f64::consts::TAU, 0.5f64..0.9, 0usize..8), 2..7),
        goals in proptest::collection::vec((-4.0f64..4.0, -4.0f64..4.0), 8),
    ) {
        let range = 1.0;
        let mut x = team(&seed);
        let n = x.len();
        prop_assume!(n >= 2);
        let mut uf = UnionFind::default();
        prop_assume!(is_connected(n, &disc_adjacency(&x, range), &mut uf));
        let goals: Vec<Vec2> = goals.iter().take(n).map(|g| Vec2::new(g.0, g.1)).collect();
        let p = ControlParams::default();
        let mut planner = StepPlanner::new(n);
        let mut model = DiscLinkModel { range };
        let mut u = vec![Vec2::zeros(); n];
        let mut u_ref = vec![Vec2::zeros(); n];
        let mut rep = StepReport::default();
        let dt = 0.05;
        for step in 0..300 {
            for i in 0..n {
                u_ref[i] = goal_seeking(x[i], goals[i], 1.0, p.alpha);
            }
            let measured = disc_adjacency(&x, range);
            planner.step(&mut model, &x, &u_ref, &measured, &[], &p, &mut u, &mut rep);
            // A failed solve (e.g. the time limit on a loaded machine) stops the team: u = 0.
            if !rep.outcome.is_some_and(|o| o.is_usable()) {
                prop_assert!(u.iter().all(|v| *v == Vec2::zeros()));
            }
            for i in 0..n {
                x[i] += u[i] * dt;
            }
            // Sampled data: with u held over dt, h_{k+1} >= (1 - gamma dt) h_k - dt^2 |u_i - u_j|^2,
            // so h settles no lower than -dt |u_i - u_j|^2 / gamma >= -dt (2 alpha)^2 / gamma.
            let floor = dt * (2.0 * p.alpha).powi(2) / p.gamma;
            let d_min = (p.r_s * p.r_s - floor).sqrt() - 1e-9;
            let d_max = (range * range + floor).sqrt() + 1e-9;
            for i in 0..n {
                for j in 0..i {
                    prop_assert!((x[i] - x[j]).norm() >= d_min, "step {step}: collision");
                }
            }
            prop_assert!(
                is_connected(n, &disc_adjacency(&x, d_max), &mut uf),
                "step {step}: disconnected; outcome {:?} min tree h {} spanning {} tree {:?}",
                rep.outcome, rep.min_tree_h, rep.spanning, rep.tree
            );
        }
    }
}
