//! Conformance tests, written once and run for every backend (`backend_tests!`), and the
//! cross-checks of the polygon backend against clarabel.

use super::*;
use crate::cbf::{collision_row, obstacle_row};
use proptest::prelude::*;

fn params(solver: QpSolver) -> QpParams {
    QpParams {
        solver,
        ..QpParams::default()
    }
}

fn equals_u_ref_when_nothing_binds(s: QpSolver) {
    let u_ref = [Vec2::new(0.1, 0.0), Vec2::new(-0.05, 0.1)];
    let rows = [collision_row(
        0,
        1,
        Vec2::new(0.0, 0.0),
        Vec2::new(2.0, 0.0),
        0.28,
        1.0,
    )];
    let mut u = [Vec2::zeros(); 2];
    let (o, _) = solve(&u_ref, &rows, 0.2, &params(s), &mut u);
    assert_eq!(o, QpOutcome::Solved);
    for (a, b) in u.iter().zip(&u_ref) {
        assert!((a - b).norm() < 1e-5);
    }
}

fn speed_bound_projects_u_ref(s: QpSolver) {
    let u_ref = [Vec2::new(3.0, 4.0)];
    let mut u = [Vec2::zeros()];
    let p = params(s);
    let (o, _) = solve(&u_ref, &[], 0.2, &p, &mut u);
    assert_eq!(o, QpOutcome::Solved);
    let expected = match s {
        // The disc: alpha u_ref / |u_ref|.
        QpSolver::Clarabel => Vec2::new(0.12, 0.16),
        // The 16-gon's vertex at 45 degrees: (3, 4) (at 53.1 degrees) lies in its normal
        // cone (33.75 to 56.25 degrees).
        QpSolver::Quadprog => {
            assert_eq!(p.polygon_sides, 16);
            Vec2::new(0.2, 0.2) / 2f64.sqrt()
        }
    };
    assert!((u[0] - expected).norm() < 1e-5, "{:?}", u[0]);
}

fn infeasible_links_recover_and_safety_stays_hard(s: QpSolver) {
    let p = params(s);
    // One link row demanding more than the speed bound allows: hard QP infeasible.
    let link = CbfRow {
        kind: RowKind::Connectivity,
        i: 0,
        a_i: Vec2::new(1.0, 0.0),
        j: None,
        a_j: Vec2::zeros(),
        rhs: 1.0,
    };
    let mut u = [Vec2::zeros()];
    let (o, t) = solve(&[Vec2::zeros()], &[link], 0.2, &p, &mut u);
    assert_eq!(o, QpOutcome::Recovered);
    assert!((u[0] - Vec2::new(0.2, 0.0)).norm() < 1e-4, "{:?}", u[0]);
    assert!((t - 0.8).abs() < 1e-3);
    // The same link when the hard QP is tried first (a rhs the pre-check lets through, the
    // conflict with a second link found by the solver).
    let back = CbfRow {
        a_i: Vec2::new(-1.0, 0.0),
        rhs: 0.05,
        ..link
    };
    let fwd = CbfRow { rhs: 0.05, ..link };
    let (o, t) = solve(&[Vec2::zeros()], &[fwd, back], 0.2, &p, &mut u);
    assert_eq!(o, QpOutcome::Recovered);
    assert!(u[0].norm() < 1e-4, "{:?}", u[0]);
    assert!((t - 0.05).abs() < 1e-3, "{t}");
    // An obstacle row that cannot hold is never relaxed.
    let obs = obstacle_row(0, Vec2::zeros(), Vec2::new(0.1, 0.0), 0.5, 10.0);
    let (o, _) = solve(&[Vec2::zeros()], &[obs], 0.01, &p, &mut u);
    assert_eq!(o, QpOutcome::Infeasible);
    assert_eq!(u[0], Vec2::zeros());
    // Two collision rows that conflict whatever the speed bound: infeasible, u = 0.
    let c1 = CbfRow {
        kind: RowKind::Collision,
        rhs: 0.01,
        ..link
    };
    let c2 = CbfRow {
        a_i: Vec2::new(-1.0, 0.0),
        ..c1
    };
    u[0] = Vec2::new(1.0, 1.0);
    let (o, _) = solve(&[Vec2::zeros()], &[c1, c2], 0.2, &p, &mut u);
    assert_eq!(o, QpOutcome::Infeasible);
    assert_eq!(u[0], Vec2::zeros());
}

fn no_robots_is_solved(s: QpSolver) {
    let (o, t) = solve(&[], &[], 0.2, &params(s), &mut []);
    assert_eq!((o, t), (QpOutcome::Solved, 0.0));
}

fn every_row_and_the_speed_bound_hold(
    s: QpSolver,
    pts: &[(f64, f64, f64, f64)],
) -> Result<(), TestCaseError> {
    let x: Vec<Vec2> = pts.iter().map(|p| Vec2::new(p.0, p.1)).collect();
    let u_ref: Vec<Vec2> = pts.iter().map(|p| Vec2::new(p.2, p.3)).collect();
    let mut rows = vec![];
    for i in 0..x.len() {
        for j in 0..i {
            if (x[i] - x[j]).norm() > 0.3 {
                rows.push(collision_row(i, j, x[i], x[j], 0.28, 1.0));
            }
        }
    }
    let mut u = vec![Vec2::zeros(); x.len()];
    let (o, _) = solve(&u_ref, &rows, 0.2, &params(s), &mut u);
    prop_assert!(o.is_usable(), "{:?}", o);
    for r in &rows {
        prop_assert!(r.slack(&u) >= -1e-4, "row violated by {}", r.slack(&u));
    }
    for ui in &u {
        prop_assert!(ui.norm() <= 0.2 + 1e-9);
    }
    Ok(())
}

/// The conformance tests for one backend.
macro_rules! backend_tests {
    ($name:ident, $solver:expr) => {
        mod $name {
            use super::*;

            #[test]
            fn equals_u_ref_when_nothing_binds() {
                super::equals_u_ref_when_nothing_binds($solver);
            }

            #[test]
            fn speed_bound_projects_u_ref() {
                super::speed_bound_projects_u_ref($solver);
            }

            #[test]
            fn infeasible_links_recover_and_safety_stays_hard() {
                super::infeasible_links_recover_and_safety_stays_hard($solver);
            }

            #[test]
            fn no_robots_is_solved() {
                super::no_robots_is_solved($solver);
            }

            proptest! {
                #[test]
                fn solutions_satisfy_every_row(pts in proptest::collection::vec((-2.0f64..2.0, -2.0f64..2.0, -0.3f64..0.3, -0.3f64..0.3), 2..7)) {
                    super::every_row_and_the_speed_bound_hold($solver, &pts)?;
                }
            }
        }
    };
}

backend_tests!(clarabel_backend, QpSolver::Clarabel);
#[cfg(feature = "qp-quadprog")]
backend_tests!(quadprog_backend, QpSolver::Quadprog);

#[test]
fn cannot_hold_agrees_with_brute_force_over_the_speed_bound() {
    // The best controls for a row are u_i = alpha a_i/|a_i|, u_j = alpha a_j/|a_j|;
    // brute force over a grid of the two discs' boundaries.
    let alpha = 0.2;
    let mut seen = [0usize; 2];
    for k in 0..400 {
        let t = f64::from(k);
        let row = CbfRow {
            kind: RowKind::Connectivity,
            i: 0,
            a_i: Vec2::new((0.37 * t).sin(), (0.11 * t).cos()) * (1.0 + (t * 0.05).sin()),
            j: Some(1),
            a_j: Vec2::new((0.23 * t).cos(), (0.71 * t).sin()),
            rhs: 0.6 * (0.013 * t).sin() - 0.1,
        };
        let mut best = f64::NEG_INFINITY;
        for a in 0..90 {
            for b in 0..90 {
                let ua = f64::from(a) * std::f64::consts::TAU / 90.0;
                let ub = f64::from(b) * std::f64::consts::TAU / 90.0;
                let u = [
                    alpha * Vec2::new(ua.cos(), ua.sin()),
                    alpha * Vec2::new(ub.cos(), ub.sin()),
                ];
                best = best.max(row.slack(&u));
            }
        }
        let reach = alpha * (row.a_i.norm() + row.a_j.norm());
        if (reach - row.rhs).abs() < 1e-2 {
            continue; // the grid cannot resolve the boundary
        }
        seen[usize::from(cannot_hold(&row, alpha))] += 1;
        assert_eq!(cannot_hold(&row, alpha), best < 0.0, "row {k}: best {best}");
    }
    assert!(seen[0] > 20 && seen[1] > 20, "{seen:?}");
}

#[test]
fn polygon_is_inscribed() {
    for k in [3, 4, 7, 16, 64] {
        let f: Vec<(Vec2, f64)> = polygon(0.2, k).collect();
        assert_eq!(f.len(), k);
        let half = std::f64::consts::PI / k as f64;
        for m in 0..k {
            // Vertex m at angle 2 pi m / k on the circle lies on facets m - 1 and m.
            let th = 2.0 * half * m as f64;
            let v = 0.2 * Vec2::new(th.cos(), th.sin());
            for (l, (nrm, c)) in f.iter().enumerate() {
                assert!((nrm.norm() - 1.0).abs() < 1e-12);
                assert!((*c - 0.2 * half.cos()).abs() < 1e-15);
                let on = l == m || (l + 1) % k == m;
                let gap = nrm.dot(&v) - c;
                assert!(
                    if on { gap.abs() < 1e-12 } else { gap < -1e-9 },
                    "{k} {m} {l}"
                );
            }
        }
    }
}

/// The quadprog backend's cross-checks (built with the `qp-quadprog` feature).
#[cfg(feature = "qp-quadprog")]
mod polygon_cross_checks {
    use super::*;
    use ::clarabel::algebra::CscMatrix;
    use ::clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    // ---- The oracle: clarabel on the same polygonal problem (linear rows only). ----

    /// Clarabel solving `prob` with the speed bound as the polygon's facets (one nonnegative
    /// cone), assembled independently of the quadprog backend, at a tight tolerance. Returns
    /// the status and z.
    fn clarabel_polygon(prob: &Problem<'_>, k: usize) -> (SolverStatus, Vec<f64>) {
        let (nu, nz) = (prob.nu(), prob.nz());
        let pdiag: Vec<f64> = (0..nz).map(|c| if c < nu { 2.0 } else { 2.0e4 }).collect();
        let idx: Vec<usize> = (0..nz).collect();
        let pmat = CscMatrix::new_from_triplets(nz, nz, idx.clone(), idx, pdiag);
        let mut q = vec![1.0e4; nz];
        for (i, r) in prob.u_ref.iter().enumerate() {
            q[2 * i] = -2.0 * r.x;
            q[2 * i + 1] = -2.0 * r.y;
        }
        let (mut ai, mut aj, mut av, mut b) = (vec![], vec![], vec![], vec![]);
        let mut m = 0;
        let mut slack = nu;
        for r in prob.rows {
            let mut cols = vec![(2 * r.i, r.a_i.x), (2 * r.i + 1, r.a_i.y)];
            if let Some(j) = r.j {
                cols.extend([(2 * j, r.a_j.x), (2 * j + 1, r.a_j.y)]);
            }
            if prob.relaxed && r.kind == RowKind::Connectivity {
                cols.push((slack, 1.0));
                slack += 1;
            }
            for (c, v) in cols {
                ai.push(m);
                aj.push(c);
                av.push(-v);
            }
            b.push(-r.rhs);
            m += 1;
        }
        for c in nu..nz {
            ai.push(m);
            aj.push(c);
            av.push(-1.0);
            b.push(0.0);
            m += 1;
        }
        for i in 0..prob.n() {
            for (nrm, off) in polygon(prob.alpha, k) {
                ai.extend([m, m]);
                aj.extend([2 * i, 2 * i + 1]);
                av.extend([nrm.x, nrm.y]);
                b.push(off);
                m += 1;
            }
        }
        let amat = CscMatrix::new_from_triplets(m, nz, ai, aj, av);
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let settings = DefaultSettingsBuilder::default()
            .max_iter(500)
            .verbose(false)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .build()
            .unwrap();
        let mut solver = DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings).unwrap();
        solver.solve();
        (solver.solution.status, solver.solution.x.clone())
    }

    /// `solve`'s flow with the oracle in place of a backend: (outcome, u, slack).
    fn oracle_solve(
        u_ref: &[Vec2],
        rows: &[CbfRow],
        alpha: f64,
        k: usize,
    ) -> (QpOutcome, Vec<Vec2>, f64) {
        let run = |relaxed| {
            let prob = Problem::new(u_ref, rows, alpha, relaxed);
            let (st, x) = clarabel_polygon(&prob, k);
            let u: Vec<Vec2> = (0..u_ref.len())
                .map(|i| Vec2::new(x[2 * i], x[2 * i + 1]))
                .collect();
            let t = x[prob.nu()..].iter().fold(0.0f64, |a, v| a.max(*v));
            (st, u, t)
        };
        let mut hard_ok = !rows.iter().any(|r| cannot_hold(r, alpha));
        if hard_ok {
            let (st, u, _) = run(false);
            match st {
                SolverStatus::Solved => return (QpOutcome::Solved, u, 0.0),
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    hard_ok = false
                }
                s => panic!("oracle: {s:?}"),
            }
        }
        assert!(!hard_ok);
        let (st, u, t) = run(true);
        match st {
            SolverStatus::Solved => (QpOutcome::Recovered, u, t),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                (QpOutcome::Infeasible, vec![Vec2::zeros(); u_ref.len()], 0.0)
            }
            s => panic!("oracle: {s:?}"),
        }
    }

    /// A random problem: `n` robots, u_ref within 1.5 alpha, rows of every kind whose rhs is
    /// spread from slack to (with `hard_share` of them) beyond reach.
    fn random_problem(rng: &mut ChaCha8Rng, alpha: f64, tight: f64) -> (Vec<Vec2>, Vec<CbfRow>) {
        let n = rng.random_range(1..7usize);
        let u_ref: Vec<Vec2> = (0..n)
            .map(|_| {
                Vec2::new(
                    rng.random_range(-1.5..1.5) * alpha,
                    rng.random_range(-1.5..1.5) * alpha,
                )
            })
            .collect();
        let m = rng.random_range(0..(3 * n + 1));
        let mut rows = Vec::with_capacity(m);
        for _ in 0..m {
            let i = rng.random_range(0..n);
            let j = if n > 1 && rng.random_bool(0.7) {
                let j = rng.random_range(0..n - 1);
                Some(if j >= i { j + 1 } else { j })
            } else {
                None
            };
            let kind = match rng.random_range(0..3) {
                0 => RowKind::Collision,
                1 => RowKind::Obstacle,
                _ => RowKind::Connectivity,
            };
            let a_i = Vec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            let a_j = if j.is_some() {
                Vec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0))
            } else {
                Vec2::zeros()
            };
            let reach = alpha * (a_i.norm() + a_j.norm());
            // rhs in [-reach, tight reach]: tight > 1 makes some rows unreachable.
            let rhs = reach * rng.random_range(-1.0..tight);
            rows.push(CbfRow {
                kind,
                i,
                a_i,
                j,
                a_j,
                rhs,
            });
        }
        (u_ref, rows)
    }

    /// The relaxed QP's objective at controls `u`, with the smallest slacks that hold the
    /// connectivity rows there (the objective grows with every t_k >= 0, so they are optimal
    /// for that u).
    fn relaxed_objective(u_ref: &[Vec2], rows: &[CbfRow], u: &[Vec2]) -> f64 {
        let rho = QpParams::default().slack_penalty;
        let mut f: f64 = u
            .iter()
            .zip(u_ref)
            .map(|(a, b)| (a - b).norm_squared())
            .sum();
        for r in rows.iter().filter(|r| r.kind == RowKind::Connectivity) {
            let t = (-r.slack(u)).max(0.0);
            f += rho * (t * t + t);
        }
        f
    }

    fn max_du(a: &[Vec2], b: &[Vec2]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
    }

    /// The exact comparison: quadprog and clarabel on the same polygonal problem give the same
    /// outcome, the same controls and the same recovery slack, on random problems that are
    /// feasible, need recovery, or are infeasible.
    #[test]
    fn quadprog_matches_clarabel_on_the_same_polygonal_problem() {
        let p = params(QpSolver::Quadprog);
        let (alpha, k) = (0.2, p.polygon_sides);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut seen = [0usize; 5];
        let mut worst = 0.0f64;
        let mut closer = 0usize;
        for case in 0..600 {
            let tight = [0.5, 0.95, 1.3][case % 3];
            let (u_ref, rows) = random_problem(&mut rng, alpha, tight);
            let mut u = vec![Vec2::zeros(); u_ref.len()];
            let (o, t) = solve(&u_ref, &rows, alpha, &p, &mut u);
            let (oo, ou, ot) = oracle_solve(&u_ref, &rows, alpha, k);
            assert_eq!(o, oo, "case {case}: {rows:?}");
            seen[o as usize] += 1;
            let du = max_du(&u, &ou);
            worst = worst.max(du);
            if du >= 1e-5 {
                // Only in the relaxed QP, whose objective is scaled by rho = 1e4: there the
                // interior point's gap leaves u less exact than the active set's answer, which
                // must then be at least as good.
                assert_eq!(o, QpOutcome::Recovered, "case {case}: |du| {du}");
                let (fq, fo) = (
                    relaxed_objective(&u_ref, &rows, &u),
                    relaxed_objective(&u_ref, &rows, &ou),
                );
                assert!(fq <= fo + 1e-12 * (1.0 + fo), "case {case}: f {fq} vs {fo}");
                assert!(du < 1e-3, "case {case}: |du| {du}");
                closer += 1;
            }
            assert!(
                (t - ot).abs() < 1e-4 * (1.0 + ot),
                "case {case}: t {t} vs {ot}"
            );
        }
        // Every kind of outcome was exercised.
        assert!(seen[0] > 50 && seen[1] > 50 && seen[2] > 50, "{seen:?}");
        assert_eq!(seen[3] + seen[4], 0, "{seen:?}");
        eprintln!(
            "outcomes {seen:?}, max |du| {worst:.2e}, {closer} relaxed cases decided by the objective"
        );
    }

    /// The disc and the polygon: on random problems that clarabel solves with every row hard
    /// both at alpha and at the polygon's inradius alpha cos(pi / K), quadprog solves too, and
    /// its distance to clarabel's disc solution obeys the strong-convexity bound
    /// |u_P - u_D|^2 <= f(u_inner) - f(u_D) (the objective f has modulus 2; the polygon's
    /// feasible set lies between the inner disc's and the disc's).
    #[test]
    fn quadprog_is_within_the_polygon_bound_of_clarabel_on_the_disc() {
        let pq = params(QpSolver::Quadprog);
        let pc = params(QpSolver::Clarabel);
        let alpha = 0.2;
        let inner = alpha * (std::f64::consts::PI / pq.polygon_sides as f64).cos();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut compared = 0;
        let mut worst = 0.0f64;
        for case in 0..400 {
            let (u_ref, rows) = random_problem(&mut rng, alpha, 0.6);
            let n = u_ref.len();
            let f = |u: &[Vec2]| {
                u.iter()
                    .zip(&u_ref)
                    .map(|(a, b)| (a - b).norm_squared())
                    .sum::<f64>()
            };
            let (mut ud, mut ui, mut uq) = (
                vec![Vec2::zeros(); n],
                vec![Vec2::zeros(); n],
                vec![Vec2::zeros(); n],
            );
            let (od, _) = solve(&u_ref, &rows, alpha, &pc, &mut ud);
            let (oi, _) = solve(&u_ref, &rows, inner, &pc, &mut ui);
            if od != QpOutcome::Solved || oi != QpOutcome::Solved {
                continue;
            }
            let (oq, _) = solve(&u_ref, &rows, alpha, &pq, &mut uq);
            assert_eq!(oq, QpOutcome::Solved, "case {case}");
            let gap = f(&ui) - f(&ud);
            let d2 = uq
                .iter()
                .zip(&ud)
                .map(|(a, b)| (a - b).norm_squared())
                .sum::<f64>();
            assert!(d2 <= gap + 1e-6, "case {case}: |du|^2 {d2} > {gap}");
            // And quadprog's objective lies between the two discs'.
            assert!(
                f(&uq) >= f(&ud) - 1e-6 && f(&uq) <= f(&ui) + 1e-6,
                "case {case}"
            );
            worst = worst.max(max_du(&uq, &ud));
            compared += 1;
        }
        assert!(compared > 200, "{compared}");
        eprintln!("{compared} compared, max |du| {worst:.2e}");
    }

    /// Optimality against an independent oracle that uses no solver: at quadprog's solution of
    /// a hard problem, the objective's gradient makes a nonnegative inner product with every
    /// direction toward a feasible point (the variational inequality of a convex QP), over
    /// random feasible points of the polygonal problem.
    #[test]
    fn quadprog_solutions_satisfy_the_variational_inequality() {
        let p = params(QpSolver::Quadprog);
        let alpha = 0.2;
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mut checked = 0usize;
        for case in 0..300 {
            let (u_ref, rows) = random_problem(&mut rng, alpha, 0.3);
            let n = u_ref.len();
            let mut u = vec![Vec2::zeros(); n];
            if solve(&u_ref, &rows, alpha, &p, &mut u).0 != QpOutcome::Solved {
                continue;
            }
            let facets: Vec<(Vec2, f64)> = polygon(alpha, p.polygon_sides).collect();
            let in_polygon = |v: &Vec2| facets.iter().all(|(nrm, c)| nrm.dot(v) <= *c);
            for _ in 0..200 {
                // A random point of the polygons, moved part of the way toward u so that some
                // of them satisfy the rows near the solution too.
                let w = rng.random_range(0.0..1.0f64);
                let z: Vec<Vec2> = u
                    .iter()
                    .map(|ui| {
                        loop {
                            let v = Vec2::new(
                                rng.random_range(-alpha..alpha),
                                rng.random_range(-alpha..alpha),
                            );
                            if in_polygon(&v) {
                                break ui + w * (v - ui);
                            }
                        }
                    })
                    .collect();
                if !rows.iter().all(|r| r.slack(&z) >= 0.0) {
                    continue;
                }
                let vi: f64 = (0..n)
                    .map(|i| (2.0 * (u[i] - u_ref[i])).dot(&(z[i] - u[i])))
                    .sum();
                assert!(vi >= -1e-9, "case {case}: gradient . (z - u) = {vi}");
                checked += 1;
            }
        }
        assert!(checked > 5000, "{checked}");
    }

    /// On problems that are infeasible with a margin (a row out of reach by 10 % of the speed
    /// bound's reach, or two rows that contradict each other whatever the speed), the backends
    /// agree on the outcome: recovered when only links are at fault, infeasible when a safety
    /// row is.
    #[test]
    fn backends_agree_on_infeasible_problems() {
        let pq = params(QpSolver::Quadprog);
        let pc = params(QpSolver::Clarabel);
        let alpha = 0.2;
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut seen = [0usize; 5];
        for case in 0..300 {
            let (u_ref, mut rows) = random_problem(&mut rng, alpha, 0.5);
            let n = u_ref.len();
            let i = rng.random_range(0..n);
            let kind = match rng.random_range(0..3) {
                0 => RowKind::Collision,
                1 => RowKind::Obstacle,
                _ => RowKind::Connectivity,
            };
            let a = Vec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            let bad = CbfRow {
                kind,
                i,
                a_i: a,
                j: None,
                a_j: Vec2::zeros(),
                rhs: 0.0,
            };
            if case % 2 == 0 {
                // Out of reach.
                rows.push(CbfRow {
                    rhs: 1.1 * alpha * a.norm(),
                    ..bad
                });
            } else {
                // a.u >= c and -a.u >= c with c > 0.
                let c = 0.2 * alpha * a.norm();
                rows.push(CbfRow { rhs: c, ..bad });
                rows.push(CbfRow {
                    a_i: -a,
                    rhs: c,
                    ..bad
                });
            }
            let (mut uq, mut uc) = (vec![Vec2::zeros(); n], vec![Vec2::zeros(); n]);
            let (oq, tq) = solve(&u_ref, &rows, alpha, &pq, &mut uq);
            let (oc, tc) = solve(&u_ref, &rows, alpha, &pc, &mut uc);
            assert_eq!(oq, oc, "case {case}: {rows:?}");
            assert_ne!(oq, QpOutcome::Solved, "case {case}");
            if oq == QpOutcome::Recovered {
                // The slacks differ by at most what the polygon gives up.
                assert!(
                    (tq - tc).abs() < 0.1 * (1.0 + tc),
                    "case {case}: {tq} vs {tc}"
                );
            } else {
                assert!(uq.iter().chain(&uc).all(|v| *v == Vec2::zeros()));
            }
            seen[oq as usize] += 1;
        }
        assert!(seen[1] > 50 && seen[2] > 50, "{seen:?}");
    }
}
