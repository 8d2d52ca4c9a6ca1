//! The data rule of Algorithm 1 (line alg:collected_Data): a reading R_ij of the link i -> j
//! with R_ij >= psi becomes the sample ((x_i, x_j), R_ij - eps).

use crate::Vec2;
use crate::gp::{Admission, GpError, OnlineGp};
use crate::link::link_input;
use crate::prior::PriorMean;
use serde::Deserialize;

/// Thresholds of the communication model (Sec. III-B).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataRule {
    /// Strong-link threshold eps (dB): the label is R - eps, so h >= 0 means R >= eps.
    pub eps: f64,
    /// Admission threshold psi (dB): weaker readings are not learned from.
    pub psi: f64,
    /// The prior mean the GP learns the residual of (see [`crate::prior`]).
    pub prior: PriorMean,
}

impl Default for DataRule {
    fn default() -> Self {
        Self {
            eps: -25.0,
            psi: -30.0,
            prior: PriorMean::None,
        }
    }
}

/// Counts of what happened to the offered readings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IngestCounts {
    /// Below psi.
    pub below_psi: u64,
    /// Non-finite reading or position (dropped and counted).
    pub rejected: u64,
    /// Merged into an active point.
    pub merged: u64,
    /// Appended (with or without an eviction).
    pub appended: u64,
    /// Evictions.
    pub evicted: u64,
}

impl IngestCounts {
    /// Adds another count.
    pub fn add(&mut self, o: &IngestCounts) {
        self.below_psi += o.below_psi;
        self.rejected += o.rejected;
        self.merged += o.merged;
        self.appended += o.appended;
        self.evicted += o.evicted;
    }
}

impl DataRule {
    /// Offers one reading of link tx -> rx to the GP.
    pub fn offer(
        &self,
        gp: &mut OnlineGp,
        tx: Vec2,
        rx: Vec2,
        rssi: f64,
        counts: &mut IngestCounts,
    ) -> Result<(), GpError> {
        if !rssi.is_finite() {
            counts.rejected += 1;
            return Ok(());
        }
        if rssi < self.psi {
            counts.below_psi += 1;
            return Ok(());
        }
        let (m, _, _) = self.prior.label_mean(tx, rx, self.eps);
        match gp.add(link_input(tx, rx), rssi - self.eps - m) {
            Ok(Admission::Merged(_)) => counts.merged += 1,
            Ok(Admission::Appended) => counts.appended += 1,
            Ok(Admission::AppendedWithEviction) => {
                counts.appended += 1;
                counts.evicted += 1;
            }
            Err(GpError::NonFinite) => counts.rejected += 1,
            Err(e) => return Err(e),
        }
        Ok(())
    }
}
