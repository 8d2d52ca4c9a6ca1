//! Control barrier function rows, all linear in u (single integrator x_i' = u_i, eq. dynamics):
//! a row is `a_i . u_i + a_j . u_j >= c`, i.e. hdot + gamma h >= 0 with hdot = grad . u and
//! c = -gamma h.
//!
//! - robot-robot collision (eq. b_safe): h = ||x_i - x_j||^2 - R_s^2, for all i > j;
//! - robot-obstacle (eq. b_obs): h = ||x_i - x_o||^2 - R_obs^2 for the obstacle spheres near
//!   robot i;
//! - connectivity (eq. data_cbc): both directions of every tree edge, from a [`LinkEval`].

use crate::Vec2;
use crate::link::LinkEval;

/// What a row protects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowKind {
    /// Robot-robot collision avoidance.
    Collision,
    /// Robot-obstacle collision avoidance.
    Obstacle,
    /// Connectivity of one direction of a tree edge.
    Connectivity,
}

/// One linear CBF row: `a_i . u_i (+ a_j . u_j) >= rhs`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CbfRow {
    /// What the row protects.
    pub kind: RowKind,
    /// First robot.
    pub i: usize,
    /// Coefficients of u_i.
    pub a_i: Vec2,
    /// Second robot, if any (obstacle rows have one robot).
    pub j: Option<usize>,
    /// Coefficients of u_j.
    pub a_j: Vec2,
    /// Right-hand side: -gamma h.
    pub rhs: f64,
}

impl CbfRow {
    /// The row's value a . u - rhs (>= 0 when satisfied).
    pub fn slack(&self, u: &[Vec2]) -> f64 {
        let mut v = self.a_i.dot(&u[self.i]);
        if let Some(j) = self.j {
            v += self.a_j.dot(&u[j]);
        }
        v - self.rhs
    }
}

/// Collision row for robots i and j (eq. b_safe): d/dt ||x_i - x_j||^2 = 2 d.(u_i - u_j).
pub fn collision_row(i: usize, j: usize, xi: Vec2, xj: Vec2, r_s: f64, gamma: f64) -> CbfRow {
    let d = xi - xj;
    let h = d.norm_squared() - r_s * r_s;
    CbfRow {
        kind: RowKind::Collision,
        i,
        a_i: 2.0 * d,
        j: Some(j),
        a_j: -2.0 * d,
        rhs: -gamma * h,
    }
}

/// Obstacle row for robot i and a static sphere centre x_o (eq. b_obs).
pub fn obstacle_row(i: usize, xi: Vec2, xo: Vec2, r_obs: f64, gamma: f64) -> CbfRow {
    let d = xi - xo;
    let h = d.norm_squared() - r_obs * r_obs;
    CbfRow {
        kind: RowKind::Obstacle,
        i,
        a_i: 2.0 * d,
        j: None,
        a_j: Vec2::zeros(),
        rhs: -gamma * h,
    }
}

/// Connectivity row of the directed link tx -> rx (eq. data_cbc): grad_tx.u_tx + grad_rx.u_rx
/// + gamma h >= 0.
pub fn connectivity_row(tx: usize, rx: usize, e: &LinkEval, gamma: f64) -> CbfRow {
    CbfRow {
        kind: RowKind::Connectivity,
        i: tx,
        a_i: e.grad_tx,
        j: Some(rx),
        a_j: e.grad_rx,
        rhs: -gamma * e.h,
    }
}

/// hdot + gamma h of a directed link under controls u_tx, u_rx (the summands of eq.
/// weight_gaussian).
pub fn link_margin(e: &LinkEval, u_tx: Vec2, u_rx: Vec2, gamma: f64) -> f64 {
    e.grad_tx.dot(&u_tx) + e.grad_rx.dot(&u_rx) + gamma * e.h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collision_row_is_the_time_derivative() {
        // Finite difference of h along u over a small dt equals a . u.
        let (xi, xj) = (Vec2::new(0.1, 0.2), Vec2::new(0.5, -0.3));
        let (ui, uj) = (Vec2::new(0.05, -0.1), Vec2::new(-0.02, 0.07));
        let row = collision_row(0, 1, xi, xj, 0.28, 1.0);
        let h = |a: Vec2, b: Vec2| (a - b).norm_squared() - 0.28 * 0.28;
        let dt = 1e-7;
        let fd = (h(xi + dt * ui, xj + dt * uj) - h(xi, xj)) / dt;
        let an = row.a_i.dot(&ui) + row.a_j.dot(&uj);
        assert!((fd - an).abs() < 1e-6);
        assert!((row.rhs + h(xi, xj)).abs() < 1e-12);
    }
}
