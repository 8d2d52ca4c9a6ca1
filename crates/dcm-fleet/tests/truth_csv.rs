//! truth.csv against an independent recomputation from its own recorded poses: control
//! points, spacing, clearance, and lambda_2 of the strong-connectivity graph under both truths
//! (own adjacency loop, own Jacobi eigenvalue solver).

mod common;

use std::time::{Duration, Instant};

use common::{FakeBase, Running, TruthCsv, team5, temp_dir, world};
use dcm_core::Vec2;
use dcm_fleet::FleetConfig;
use dcm_world::RssiField;

const D: f64 = 0.05;
const EPS: f64 = -25.0;

/// All eigenvalues of a symmetric matrix by cyclic Jacobi rotations.
fn jacobi_eigenvalues(mut a: Vec<Vec<f64>>) -> Vec<f64> {
    let n = a.len();
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off < 1e-22 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p].clone(), a[q].clone());
                for k in 0..n {
                    a[p][k] = c * row_p[k] - s * row_q[k];
                    a[q][k] = s * row_p[k] + c * row_q[k];
                }
            }
        }
    }
    let mut ev: Vec<f64> = (0..n).map(|i| a[i][i]).collect();
    ev.sort_by(f64::total_cmp);
    ev
}

/// lambda_2 of the Laplacian of the graph "R(i->j) >= eps and R(j->i) >= eps".
fn lambda2(points: &[Vec2], field: &dyn RssiField) -> f64 {
    let n = points.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            if i != j
                && field.rssi(points[i], points[j]) >= EPS
                && field.rssi(points[j], points[i]) >= EPS
            {
                l[i][j] = -1.0;
                l[i][i] += 1.0;
            }
        }
    }
    jacobi_eigenvalues(l)[1]
}

#[test]
fn jacobi_oracle_on_known_graphs() {
    // Path P3: eigenvalues 0, 1, 3. Two disjoint edges: 0, 0, 2, 2.
    let ev = jacobi_eigenvalues(vec![
        vec![1.0, -1.0, 0.0],
        vec![-1.0, 2.0, -1.0],
        vec![0.0, -1.0, 1.0],
    ]);
    assert!(
        (ev[0]).abs() < 1e-12 && (ev[1] - 1.0).abs() < 1e-12 && (ev[2] - 3.0).abs() < 1e-12,
        "{ev:?}"
    );
    let ev = jacobi_eigenvalues(vec![
        vec![1.0, -1.0, 0.0, 0.0],
        vec![-1.0, 1.0, 0.0, 0.0],
        vec![0.0, 0.0, 1.0, -1.0],
        vec![0.0, 0.0, -1.0, 1.0],
    ]);
    assert!(ev[1].abs() < 1e-12 && (ev[3] - 2.0).abs() < 1e-12, "{ev:?}");
}

#[test]
fn lambda2_columns_equal_an_independent_recomputation() {
    let world = world();
    let scenario = team5();
    let n = scenario.robots.len();
    let dir = temp_dir("truth");
    let mut base = FakeBase::new();
    let mut cfg = FleetConfig::new(scenario, base.addr());
    cfg.record = Some(dir.clone());
    cfg.eps = Some(EPS);
    let fleet = Running::start(cfg);
    // Spread the team: every robot drives its own arc at up to ~0.6 m/s for 3 s.
    let wheels: [(i16, i16); 5] = [(900, 900), (700, 500), (-800, -800), (400, 900), (900, 300)];
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        for (id, &addr) in fleet.addrs.iter().enumerate() {
            let (l, r) = wheels[id % wheels.len()];
            base.command(id as u16, addr, l, r);
        }
        base.collect(Duration::from_millis(30));
    }
    base.collect(Duration::from_millis(400));
    let summary = fleet.finish();
    assert_eq!(summary.robots.len(), n);

    let csv = TruthCsv::read(&dir.join("truth.csv"));
    assert!(csv.rows.len() > 300, "{} rows", csv.rows.len());
    let (c_l2s, c_l2n) = (csv.col("lambda2_smooth"), csv.col("lambda2_nearest"));
    let (c_dist, c_clear) = (csv.col("min_dist_m"), csv.col("min_clearance_m"));
    let mut seen_s = vec![];
    let mut seen_n = vec![];
    for (k, row) in csv.rows.iter().enumerate() {
        let mut pts = vec![];
        for i in 0..n {
            let (x, y, th) = (
                row[csv.col(&format!("x{i}"))],
                row[csv.col(&format!("y{i}"))],
                row[csv.col(&format!("theta{i}"))],
            );
            let p = Vec2::new(x + D * th.cos(), y + D * th.sin());
            let (px, py) = (
                row[csv.col(&format!("px{i}"))],
                row[csv.col(&format!("py{i}"))],
            );
            assert!(
                (p.x - px).abs() < 1e-12 && (p.y - py).abs() < 1e-12,
                "row {k} robot {i}"
            );
            pts.push(p);
        }
        // Every 3rd row keeps the debug-build run short; the rows in between are alike.
        if k % 3 != 0 {
            continue;
        }
        let l2s = lambda2(&pts, &world.smooth);
        let l2n = lambda2(&pts, &world.nearest);
        assert!(
            (row[c_l2s] - l2s).abs() < 1e-8,
            "row {k}: smooth {} vs {l2s}",
            row[c_l2s]
        );
        assert!(
            (row[c_l2n] - l2n).abs() < 1e-8,
            "row {k}: nearest {} vs {l2n}",
            row[c_l2n]
        );
        let mut dmin = f64::INFINITY;
        for i in 0..n {
            for j in 0..i {
                dmin = dmin
                    .min(((pts[i].x - pts[j].x).powi(2) + (pts[i].y - pts[j].y).powi(2)).sqrt());
            }
        }
        assert!((row[c_dist] - dmin).abs() < 1e-12, "row {k}: min distance");
        let clear = pts
            .iter()
            .map(|&p| world.map.clearance(p))
            .fold(f64::INFINITY, f64::min);
        assert!((row[c_clear] - clear).abs() < 1e-12, "row {k}: clearance");
        seen_s.push(l2s);
        seen_n.push(l2n);
    }
    // The run is not trivial: the graph changes as the team spreads.
    let changes = |v: &[f64]| v.windows(2).filter(|w| (w[0] - w[1]).abs() > 1e-9).count();
    assert!(
        changes(&seen_s) + changes(&seen_n) >= 2,
        "lambda_2 never changed: {seen_s:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
