//! Per-peer RSSI for the simulated robots.
//!
//! Every robot's [`dcm_robot::SimBackend`] gets an [`RssiSource`] closure. The closure only sees
//! its own pose, so the team publishes every robot's control point of the current physics tick
//! on a shared [`PeerBoard`] before the robots build their Telemetry. Robot i (receiver)
//! reports, for every peer j (transmitter), `R(tx = p_j, rx = p_i)` at the control points.

use std::sync::{Arc, PoisonError, RwLock};

use dcm_core::Vec2;
use dcm_robot::{Pose, RssiSource};
use dcm_wire::PeerRssi;
use dcm_world::{RssiField, TruthKind};
use rand_chacha::ChaCha8Rng;

use crate::start::control_point;
use crate::world::FleetWorld;

/// The control points of the whole team at the current physics tick.
#[derive(Debug, Clone, Default)]
pub struct PeerBoard {
    points: Arc<RwLock<Vec<Vec2>>>,
}

impl PeerBoard {
    /// An empty board.
    pub fn new() -> Self {
        Self::default()
    }

    /// Replaces the published points.
    pub fn publish(&self, points: &[Vec2]) {
        let mut guard = self.points.write().unwrap_or_else(PoisonError::into_inner);
        guard.clear();
        guard.extend_from_slice(points);
    }

    /// Runs `f` on the published points.
    pub fn with<R>(&self, f: impl FnOnce(&[Vec2]) -> R) -> R {
        let guard = self.points.read().unwrap_or_else(PoisonError::into_inner);
        f(&guard)
    }
}

/// Where a robot's readings come from.
#[derive(Debug, Clone)]
pub struct RssiModel {
    /// The fields.
    pub world: Arc<FleetWorld>,
    /// `Smooth`: [`dcm_world::ReadingModel::reading`] (smooth field plus real residual noise);
    /// `Nearest`: [`dcm_world::NearestTruth`], noiseless.
    pub kind: TruthKind,
}

impl RssiModel {
    /// One reading received at `rx` from a transmitter at `tx` (dB; NaN outside the data).
    pub fn read(&self, tx: Vec2, rx: Vec2, rng: &mut ChaCha8Rng) -> f64 {
        match self.kind {
            TruthKind::Smooth => self.world.reading.reading(tx, rx, rng),
            TruthKind::Nearest => self.world.nearest.rssi(tx, rx),
        }
    }
}

/// The RSSI source of robot `id`: one fresh reading (age 0 ms) per peer on the board, peer id
/// = the peer's index. Non-finite readings (a position outside the data) are left out.
pub fn rssi_source(
    id: usize,
    board: PeerBoard,
    model: RssiModel,
    projection_m: f64,
    mut rng: ChaCha8Rng,
) -> RssiSource {
    Box::new(move |pose: &Pose, out: &mut Vec<PeerRssi>| {
        out.clear();
        let own = control_point(pose, projection_m);
        board.with(|points| {
            for (j, &peer) in points.iter().enumerate() {
                let Ok(peer_id) = u16::try_from(j) else {
                    break;
                };
                if j == id {
                    continue;
                }
                let dbm = model.read(peer, own, &mut rng);
                if dbm.is_finite() {
                    out.push(PeerRssi::from_dbm(peer_id, dbm as f32, 0));
                }
            }
        });
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn board_roundtrip() {
        let b = PeerBoard::new();
        assert_eq!(b.with(<[Vec2]>::len), 0);
        b.publish(&[Vec2::new(1.0, 2.0), Vec2::new(3.0, 4.0)]);
        let c = b.clone();
        assert_eq!(c.with(|p| p[1]), Vec2::new(3.0, 4.0));
        b.publish(&[Vec2::new(0.0, 0.0)]);
        assert_eq!(c.with(<[Vec2]>::len), 1);
    }
}
