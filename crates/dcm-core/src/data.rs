//! The data rule of Algorithm 1 (line alg:collected_Data): a reading R_ij of the link i -> j
//! with R_ij >= psi becomes the sample ((x_i, x_j), R_ij - eps).

use crate::Vec2;
use crate::gp::{Admission, GpError, OnlineGp};
use crate::link::link_input;
use std::borrow::Borrow;

pub use dcm_params::DataRule;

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

/// The data rule applied to the online GP (the rule's thresholds are configuration,
/// [`DataRule`]; learning from them needs the GP, so it lives here). Implemented for
/// [`DataRule`] only.
pub trait DataRuleExt: Borrow<DataRule> {
    /// Offers one reading of link tx -> rx to the GP: a non-finite reading or position is
    /// counted as rejected, one below psi as such, otherwise the label R - eps minus the
    /// prior mean is merged or appended. Errors only when the GP's update fails numerically.
    fn offer(
        &self,
        gp: &mut OnlineGp,
        tx: Vec2,
        rx: Vec2,
        rssi: f64,
        counts: &mut IngestCounts,
    ) -> Result<(), GpError> {
        self.offer_weighted(gp, tx, rx, rssi, 1, counts)
    }

    /// The rule on the reading alone: true when `rssi` is finite and >= psi; otherwise it is
    /// counted as rejected or below psi.
    fn admits(&self, rssi: f64, counts: &mut IngestCounts) -> bool {
        let rule: &DataRule = self.borrow();
        if !rssi.is_finite() {
            counts.rejected += 1;
            false
        } else if rssi < rule.psi {
            counts.below_psi += 1;
            false
        } else {
            true
        }
    }

    /// [`DataRuleExt::offer`] of the mean `rssi` of `weight` readings taken at (tx, rx)
    /// ([`OnlineGp::add_weighted`]; counted once).
    fn offer_weighted(
        &self,
        gp: &mut OnlineGp,
        tx: Vec2,
        rx: Vec2,
        rssi: f64,
        weight: u32,
        counts: &mut IngestCounts,
    ) -> Result<(), GpError> {
        let noise = gp.params().noise_var;
        self.offer_with_noise(gp, tx, rx, rssi, weight, noise, counts)
    }

    /// [`DataRuleExt::offer_weighted`] with the noise variance of one of its readings
    /// (dB^2; [`OnlineGp::add_with_noise`], e.g. the link's own estimate,
    /// `dcm_core::noise`).
    #[allow(clippy::too_many_arguments)]
    fn offer_with_noise(
        &self,
        gp: &mut OnlineGp,
        tx: Vec2,
        rx: Vec2,
        rssi: f64,
        weight: u32,
        read_var: f64,
        counts: &mut IngestCounts,
    ) -> Result<(), GpError> {
        if !self.admits(rssi, counts) {
            return Ok(());
        }
        let rule: &DataRule = self.borrow();
        let (m, _, _) = rule.prior.label_mean(tx, rx, rule.eps);
        match gp.add_with_noise(link_input(tx, rx), rssi - rule.eps - m, weight, read_var) {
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

impl DataRuleExt for DataRule {}
