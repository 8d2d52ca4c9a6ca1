//! The learned model's parameters: the GP's hyperparameters and active set, the data rule and
//! the prior mean, how h is formed from the posterior, and the controller's local
//! approximations of a snapshot (`dcm_core::gp`, `dcm_core::data`, `dcm_core::prior`,
//! `dcm_core::link`, `dcm_core::gp_dense`).

use crate::Vec2;
use serde::Deserialize;

/// Hyperparameters and active-set rules of the GP.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpParams {
    /// Kernel signal standard deviation sigma_f (dB). The paper uses 1.
    pub sigma_f: f64,
    /// Kernel length scale l (m). The paper uses 0.5.
    pub length: f64,
    /// Observation noise variance of one sample (dB^2). The paper gives none.
    pub noise_var: f64,
    /// Largest number of active points Q.
    pub budget: usize,
    /// Samples closer than this (Euclidean in R^4, m) to an active point are merged into it.
    pub merge_radius: f64,
    /// A merged point's noise variance is `noise_var / min(count, count_cap)`.
    pub count_cap: u32,
    /// How one reading's noise variance is known: the fixed `noise_var`, or estimated per
    /// link from its readings (`dcm_core::noise`).
    pub noise_estimate: NoiseEstimate,
}

/// How the noise variance of one reading is known (`gp.noise_estimate`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum NoiseEstimate {
    /// `gp.noise_var` for every reading.
    #[default]
    Fixed,
    /// Each directed link's own, from lagged differences of its readings, raised to an upper
    /// confidence bound and clamped (`dcm_core::noise`).
    PerLink {
        /// Lag L of the differences r_t - r_{t-L} (1..=8 readings).
        lag: usize,
        /// Differences averaged (an exponential average once this many are in).
        window: usize,
        /// Differences a link needs before its estimate replaces `gp.noise_var`.
        min_diffs: usize,
        /// Standard deviations of the chi-square lower quantile the estimate is raised by
        /// (0: the plain estimate).
        confidence: f64,
        /// Lower clamp (dB^2).
        min_var: f64,
        /// Upper clamp (dB^2).
        max_var: f64,
    },
}

impl Default for GpParams {
    fn default() -> Self {
        Self {
            sigma_f: 5.0,
            length: 0.5,
            noise_var: 9.0,
            budget: 1000,
            merge_radius: 0.05,
            count_cap: 4,
            noise_estimate: NoiseEstimate::Fixed,
        }
    }
}

/// Thresholds of the communication model (Sec. III-B).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataRule {
    /// Strong-link threshold eps (dB): the label is R - eps, so h >= 0 means R >= eps.
    pub eps: f64,
    /// Admission threshold psi (dB): weaker readings are not learned from.
    pub psi: f64,
    /// The prior mean the GP learns the residual of (see `dcm_core::prior`).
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

/// The prior mean of the RSSI field.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PriorMean {
    /// Zero mean on R - eps (the paper).
    #[default]
    None,
    /// Log-distance path loss R_pl(d) = a_db - 10 n log10(max(d, d_min)).
    PathLoss {
        /// RSSI at 1 m (dB).
        a_db: f64,
        /// Path-loss exponent.
        n: f64,
        /// Distances below this count as this (m); keeps the mean finite.
        d_min: f64,
    },
}

impl PriorMean {
    /// The prior of the label R - eps for the link tx -> rx, and its gradients with respect
    /// to tx and rx.
    pub fn label_mean(&self, tx: Vec2, rx: Vec2, eps: f64) -> (f64, Vec2, Vec2) {
        match *self {
            PriorMean::None => (0.0, Vec2::zeros(), Vec2::zeros()),
            PriorMean::PathLoss { a_db, n, d_min } => {
                let diff = tx - rx;
                let d = diff.norm();
                if d <= d_min {
                    let m = a_db - 10.0 * n * d_min.max(1e-6).log10() - eps;
                    return (m, Vec2::zeros(), Vec2::zeros());
                }
                let m = a_db - 10.0 * n * d.log10() - eps;
                // d/dtx (-10 n log10 d) = -10 n / ln 10 * diff / d^2.
                let g = -10.0 * n / std::f64::consts::LN_10 * diff / (d * d);
                (m, g, -g)
            }
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), &'static str> {
        match *self {
            PriorMean::None => Ok(()),
            PriorMean::PathLoss { a_db, n, d_min } => {
                if a_db.is_finite() && n.is_finite() && n >= 0.0 && d_min.is_finite() && d_min > 0.0
                {
                    Ok(())
                } else {
                    Err("path_loss needs finite a_db, n >= 0 and d_min > 0")
                }
            }
        }
    }
}

/// How the GP posterior becomes the barrier h.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BarrierForm {
    /// The paper's h = mu - sigma^2 (eq. gaussian).
    Paper,
    /// A lower confidence bound h = mu - beta sigma - margin (dB): the link is certified only
    /// when the signal is at least `margin` dB above eps with confidence `beta` standard
    /// deviations. `margin` covers what the GP cannot see: the difference between the
    /// smoothed field that the GP learns and what a single reading shows.
    Lcb {
        /// Confidence multiplier on sigma.
        beta: f64,
        /// Fixed margin (dB).
        margin: f64,
    },
}

impl Default for BarrierForm {
    fn default() -> Self {
        BarrierForm::Lcb {
            beta: 1.0,
            margin: 2.0,
        }
    }
}

impl BarrierForm {
    /// Checks the parameters: beta finite and >= 0, the margin finite.
    pub fn validate(&self) -> Result<(), &'static str> {
        match *self {
            BarrierForm::Paper => Ok(()),
            BarrierForm::Lcb { beta, margin } => {
                if beta.is_finite() && beta >= 0.0 && margin.is_finite() {
                    Ok(())
                } else {
                    Err("beta must be finite and >= 0, margin finite")
                }
            }
        }
    }
}

/// Largest local subset (points of one local GP of `dcm_core::gp_dense`).
pub const MAX_LOCAL: usize = 32;

/// Settings of the local approximations: the edge ranking's and the rows' bound.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalParams {
    /// Points of each ranking GP (at most [`MAX_LOCAL`]); 0 ranks by the exact posterior over
    /// the whole active set (`dcm_core::gp_dense::DenseGp::exact`, O(Q^2) per link: for small
    /// teams, or to measure what the local ranking costs).
    pub ranking_points: usize,
    /// Only points whose transmitter lies within this distance (m) of the link's
    /// transmitter are searched for the ranking.
    pub ranking_radius: f64,
    /// Points of the variance subset of the rows' conservative bound (`dcm_core::gp_dense::DenseGp::bound`:
    /// the nearest in R^4, at most [`MAX_LOCAL`]); 0 builds the rows from the exact
    /// posterior (`dcm_core::gp_dense::DenseGp::exact`, two O(Q^2) triangular solves per link).
    pub row_points: usize,
    /// A team with at most this many directed links (N (N - 1)) ranks by the exact
    /// posterior (as `ranking_points = 0`): its ranking then costs N (N - 1) O(Q^2)
    /// triangular solves per tick, measured 2.2 ms p50 / 4.4 ms p99 at N = 5, Q = 1000 on the
    /// benchmark machine, and removes the local ranking's progress gap to the exact planner
    /// (README, "The deployed planner against the exact one"). 0: never.
    pub exact_ranking_links: usize,
    /// Standard deviation (dB) of the field's fine structure, the part of the truth the
    /// smooth kernel (length `gp.length`) cannot represent: the variation between survey
    /// points that another interpolation of the same data resolves differently. Every
    /// barrier adds the posterior variance of a zero-mean component with this prior
    /// standard deviation and length scale `rough_length`, conditioned on the
    /// `rough_points` active points nearest to the link (their own noise): it is small
    /// where the team has measured many times and grows within centimetres of it, so the
    /// certificate no longer extends the smooth model's confidence over ground the team has
    /// not measured. 0: off.
    pub rough_sigma: f64,
    /// Length scale (m, in R^4) of the fine structure.
    pub rough_length: f64,
    /// Points of the fine structure's local posterior (at most [`MAX_LOCAL`]).
    pub rough_points: usize,
}

impl LocalParams {
    /// Checks the ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.ranking_points > MAX_LOCAL {
            return Err(format!("ranking_points must be in 0..={MAX_LOCAL}"));
        }
        if !(self.ranking_radius.is_finite() && self.ranking_radius > 0.0) {
            return Err("ranking_radius must be a positive number of metres".into());
        }
        if self.exact_ranking_links > 4096 {
            return Err("exact_ranking_links must be at most 4096 (a 64-robot team)".into());
        }
        if self.row_points > MAX_LOCAL {
            return Err(format!("row_points must be in 0..={MAX_LOCAL}"));
        }
        if !(self.rough_sigma.is_finite() && (0.0..=20.0).contains(&self.rough_sigma)) {
            return Err("rough_sigma must be in 0..=20 dB".into());
        }
        if !(self.rough_length.is_finite() && self.rough_length > 0.0 && self.rough_length <= 5.0) {
            return Err("rough_length must be in (0, 5] m".into());
        }
        if self.rough_points == 0 || self.rough_points > MAX_LOCAL {
            return Err(format!("rough_points must be in 1..={MAX_LOCAL}"));
        }
        Ok(())
    }
}

impl Default for LocalParams {
    fn default() -> Self {
        Self {
            ranking_points: 8,
            ranking_radius: 1.0,
            row_points: MAX_LOCAL,
            exact_ranking_links: 0,
            rough_sigma: 0.0,
            rough_length: 0.07,
            rough_points: 16,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn barrier_parameters_are_checked() {
        assert!(BarrierForm::Paper.validate().is_ok());
        assert!(BarrierForm::default().validate().is_ok());
        for (beta, margin) in [(-0.1, 1.0), (f64::NAN, 1.0), (1.0, f64::INFINITY)] {
            assert!(BarrierForm::Lcb { beta, margin }.validate().is_err());
        }
    }
}
