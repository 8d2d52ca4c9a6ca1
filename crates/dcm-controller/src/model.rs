//! The GP model snapshot published by ingest: checked **once per new snapshot** (header,
//! counts, shapes, every value finite, Cholesky diagonal > 0, barrier, eps), then evaluated in
//! place every tick without copying (eq. h_mu, h_sigma, gp_derivate via
//! [`dcm_core::gp_view::PackedGp`]).
//!
//! [`ModelSlot`] keeps the last good snapshot: a malformed one is counted and dropped, and the
//! loop keeps using the previous one — also when ingest dies (iceoryx2 keeps a borrowed
//! sample's memory mapped after its publisher is gone). The slot is generic over the owner of
//! the snapshot (an iceoryx2 sample in the daemon, a `Box` in tests).

use std::ops::Deref;

use dcm_core::gp_view::{PackedGp, ViewError};
use dcm_core::link::BarrierForm;
use dcm_msgs::{Message, ModelSnapshot, MsgError};

/// Why a snapshot was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelReject {
    /// Header, count or enumeration field invalid.
    #[error("message: {0}")]
    Message(#[from] MsgError),
    /// Shapes or values of the GP invalid.
    #[error("GP: {0}")]
    View(#[from] ViewError),
    /// More points than the controller's scratch is sized for.
    #[error("{q} points, the controller is sized for {max}")]
    TooLarge {
        /// Points in the snapshot.
        q: usize,
        /// Capacity.
        max: usize,
    },
    /// The snapshot's eps differs from the site's: its labels mean something else.
    #[error("eps {snapshot} dB differs from the site's {site} dB")]
    Eps {
        /// The snapshot's eps.
        snapshot: f64,
        /// The site's eps.
        site: f64,
    },
    /// Barrier kind or parameters invalid ([`ModelSnapshot::barrier`]).
    #[error("barrier: {0}")]
    Barrier(MsgError),
}

/// A borrowed, already checked snapshot: what one tick evaluates.
#[derive(Debug, Clone, Copy)]
pub struct ModelRef<'a> {
    /// The GP arrays, in place.
    pub gp: PackedGp<'a>,
    /// How h is formed from the posterior (from the snapshot).
    pub form: BarrierForm,
    /// The snapshot's `header.seq`.
    pub seq: u64,
    /// The snapshot's publish time.
    pub stamp_ns: u64,
}

impl<'a> ModelRef<'a> {
    /// Borrows the arrays and decodes the barrier: O(1), no value is scanned (that is
    /// [`check_snapshot`]'s job, once per snapshot).
    pub fn of(s: &'a ModelSnapshot) -> Result<Self, ModelReject> {
        Ok(ModelRef {
            gp: PackedGp {
                x: s.inputs()?,
                alpha: s.alphas()?,
                chol: s.chol_packed()?,
                sigma_f: s.sigma_f,
                length: s.length,
            },
            form: s.barrier().map_err(ModelReject::Barrier)?,
            seq: s.header.seq,
            stamp_ns: s.header.stamp_ns,
        })
    }

    /// Number of active points Q.
    pub fn q(&self) -> usize {
        self.gp.x.len()
    }
}

/// The full check of a snapshot (O(Q^2): every Cholesky entry is scanned).
pub fn check_snapshot(s: &ModelSnapshot, eps: f64, max_points: usize) -> Result<(), ModelReject> {
    s.validate()?;
    let m = ModelRef::of(s)?;
    if m.q() > max_points {
        return Err(ModelReject::TooLarge {
            q: m.q(),
            max: max_points,
        });
    }
    m.gp.validate()?;
    if !(s.eps.is_finite() && (s.eps - eps).abs() <= 1e-9) {
        return Err(ModelReject::Eps {
            snapshot: s.eps,
            site: eps,
        });
    }
    Ok(())
}

/// What [`ModelSlot::offer`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Offer {
    /// The snapshot passed the check and replaced the kept one.
    Accepted {
        /// Its sequence number.
        seq: u64,
        /// Its number of points.
        q: usize,
    },
    /// The same snapshot (sequence number and stamp) as the kept or the last rejected one:
    /// not checked again.
    Unchanged,
    /// The snapshot failed the check; the kept one stays.
    Rejected {
        /// Its sequence number.
        seq: u64,
        /// Why.
        reason: ModelReject,
    },
}

/// Keeps the last good snapshot.
#[derive(Debug)]
pub struct ModelSlot<S> {
    current: Option<S>,
    eps: f64,
    max_points: usize,
    last_rejected: Option<(u64, u64)>,
    accepted: u64,
    rejected: u64,
}

fn identity(s: &ModelSnapshot) -> (u64, u64) {
    (s.header.seq, s.header.stamp_ns)
}

impl<S: Deref<Target = ModelSnapshot>> ModelSlot<S> {
    /// An empty slot accepting snapshots with this eps and at most `max_points` points.
    pub fn new(eps: f64, max_points: usize) -> Self {
        Self {
            current: None,
            eps,
            max_points,
            last_rejected: None,
            accepted: 0,
            rejected: 0,
        }
    }

    /// Checks `s` (unless already seen) and keeps it if good; a bad one is dropped here.
    pub fn offer(&mut self, s: S) -> Offer {
        let id = identity(&s);
        if self.current.as_deref().map(identity) == Some(id) || self.last_rejected == Some(id) {
            return Offer::Unchanged;
        }
        match check_snapshot(&s, self.eps, self.max_points) {
            Ok(()) => {
                let q = s.q().unwrap_or(0);
                // The previous snapshot is released here (returned to the publisher).
                self.current = Some(s);
                self.accepted += 1;
                Offer::Accepted { seq: id.0, q }
            }
            Err(reason) => {
                self.last_rejected = Some(id);
                self.rejected += 1;
                Offer::Rejected { seq: id.0, reason }
            }
        }
    }

    /// The kept snapshot.
    pub fn current(&self) -> Option<&ModelSnapshot> {
        self.current.as_deref()
    }

    /// The kept snapshot as a [`ModelRef`] for this tick (O(1)).
    pub fn view(&self) -> Option<ModelRef<'_>> {
        self.current().and_then(|s| ModelRef::of(s).ok())
    }

    /// Snapshots accepted since start.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Snapshots rejected since start.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_msgs::Header;

    fn snapshot(seq: u64, q: usize) -> Box<ModelSnapshot> {
        let mut m = ModelSnapshot::boxed();
        m.header = Header::new(seq, 1000 + seq);
        m.sigma_f = 3.0;
        m.length = 0.4;
        m.eps = -25.0;
        m.set_barrier(BarrierForm::Lcb {
            beta: 1.0,
            margin: 2.0,
        });
        // L = diag(2): a valid factor.
        for i in 0..q {
            let mut row = vec![0.0; i + 1];
            row[i] = 2.0;
            m.push_point([i as f64, 0.0, 0.0, 0.0], 0.5, &row).unwrap();
        }
        m
    }

    #[test]
    fn good_snapshot_is_kept_and_bad_ones_do_not_replace_it() {
        let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(-25.0, 16);
        assert!(slot.view().is_none());
        assert_eq!(slot.offer(snapshot(1, 3)), Offer::Accepted { seq: 1, q: 3 });
        assert_eq!(slot.offer(snapshot(1, 3)), Offer::Unchanged);
        let v = slot.view().unwrap();
        assert_eq!((v.seq, v.q()), (1, 3));
        assert_eq!(
            v.form,
            BarrierForm::Lcb {
                beta: 1.0,
                margin: 2.0
            }
        );

        let mut nan = snapshot(2, 3);
        nan.alpha[1] = f64::NAN;
        assert!(matches!(
            slot.offer(nan),
            Offer::Rejected {
                seq: 2,
                reason: ModelReject::View(_)
            }
        ));
        let mut zero_diag = snapshot(3, 3);
        zero_diag.chol_row_mut(2).unwrap()[2] = 0.0;
        assert!(matches!(
            slot.offer(zero_diag),
            Offer::Rejected { seq: 3, .. }
        ));
        let mut eps = snapshot(4, 3);
        eps.eps = -30.0;
        assert!(matches!(
            slot.offer(eps),
            Offer::Rejected {
                reason: ModelReject::Eps { .. },
                ..
            }
        ));
        let mut beta = snapshot(5, 3);
        beta.barrier_beta = f64::INFINITY;
        assert!(matches!(
            slot.offer(beta),
            Offer::Rejected {
                reason: ModelReject::Barrier(_),
                ..
            }
        ));
        assert!(matches!(
            slot.offer(snapshot(6, 17)),
            Offer::Rejected {
                reason: ModelReject::TooLarge { q: 17, max: 16 },
                ..
            }
        ));
        let mut kind = snapshot(7, 3);
        kind.barrier_kind = 9;
        assert!(matches!(
            slot.offer(kind),
            Offer::Rejected {
                reason: ModelReject::Message(_),
                ..
            }
        ));
        assert_eq!(slot.view().unwrap().seq, 1);
        assert_eq!((slot.accepted(), slot.rejected()), (1, 6));

        // A restarted ingest starts its sequence at 1 again: a new stamp makes it new.
        let mut restarted = snapshot(1, 2);
        restarted.header.stamp_ns = 99_999;
        assert_eq!(slot.offer(restarted), Offer::Accepted { seq: 1, q: 2 });
        assert_eq!(slot.view().unwrap().q(), 2);
    }
}
