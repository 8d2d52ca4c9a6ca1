//! Ground-truth metrics of one instant: spacing, clearance and algebraic connectivity of the
//! TRUE strong-connectivity graph under both truths.

use dcm_core::Vec2;
use dcm_core::graph::algebraic_connectivity;
use dcm_world::RssiField;
use dcm_world::scenario::strong_adjacency;

/// The metric columns of one `truth.csv` row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthMetrics {
    /// Smallest distance between two control points (m; infinite with fewer than 2 robots).
    pub min_distance: f64,
    /// Smallest distance from a control point to an occupied cell centre (m).
    pub min_clearance: f64,
    /// lambda_2 of the graph with edge i~j iff R(i->j) >= eps and R(j->i) >= eps, smooth truth.
    pub lambda2_smooth: f64,
    /// The same under the nearest truth.
    pub lambda2_nearest: f64,
}

/// Computes the metrics at `points`; `adj` is scratch space.
pub fn truth_metrics(
    points: &[Vec2],
    smooth: &dyn RssiField,
    nearest: &dyn RssiField,
    clearance: &dyn Fn(Vec2) -> f64,
    eps: f64,
    adj: &mut Vec<bool>,
) -> TruthMetrics {
    let n = points.len();
    let mut min_distance = f64::INFINITY;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            min_distance = min_distance.min((a - b).norm());
        }
    }
    let min_clearance = points
        .iter()
        .map(|&p| clearance(p))
        .fold(f64::INFINITY, f64::min);
    strong_adjacency(points, smooth, eps, adj);
    let lambda2_smooth = algebraic_connectivity(n, adj);
    strong_adjacency(points, nearest, eps, adj);
    let lambda2_nearest = algebraic_connectivity(n, adj);
    TruthMetrics {
        min_distance,
        min_clearance,
        lambda2_smooth,
        lambda2_nearest,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// R = -10 * distance (dB): symmetric, so an edge exists iff distance <= -eps / 10.
    struct Distance;
    impl RssiField for Distance {
        fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
            -10.0 * (tx - rx).norm()
        }
    }

    /// Only links from lower to higher x are strong: no edge is strong both ways.
    struct OneWay;
    impl RssiField for OneWay {
        fn rssi(&self, tx: Vec2, rx: Vec2) -> f64 {
            if tx.x < rx.x { 0.0 } else { -100.0 }
        }
    }

    #[test]
    fn path_graph_and_one_way_links() {
        // Four robots 1 m apart on a line, eps = -15 dB: a path P4, lambda_2 = 2 - 2 cos(pi/4).
        let pts: Vec<Vec2> = (0..4).map(|i| Vec2::new(f64::from(i), 0.0)).collect();
        let mut adj = vec![];
        let m = truth_metrics(
            &pts,
            &Distance,
            &OneWay,
            &|p: Vec2| p.y + 3.0 + p.x,
            -15.0,
            &mut adj,
        );
        assert!((m.min_distance - 1.0).abs() < 1e-12);
        assert!((m.min_clearance - 3.0).abs() < 1e-12);
        let want = 2.0 - 2.0 * (std::f64::consts::PI / 4.0).cos();
        assert!(
            (m.lambda2_smooth - want).abs() < 1e-9,
            "{}",
            m.lambda2_smooth
        );
        assert_eq!(m.lambda2_nearest, 0.0);
        // Everyone within 3 m: complete graph K4, lambda_2 = 4.
        let m = truth_metrics(&pts, &Distance, &Distance, &|_| 1.0, -35.0, &mut adj);
        assert!((m.lambda2_smooth - 4.0).abs() < 1e-9);
    }

    #[test]
    fn single_robot() {
        let mut adj = vec![];
        let m = truth_metrics(
            &[Vec2::new(0.0, 0.0)],
            &Distance,
            &Distance,
            &|_| 2.0,
            -25.0,
            &mut adj,
        );
        assert_eq!(m.min_distance, f64::INFINITY);
        assert_eq!(
            (m.min_clearance, m.lambda2_smooth, m.lambda2_nearest),
            (2.0, 0.0, 0.0)
        );
    }
}
