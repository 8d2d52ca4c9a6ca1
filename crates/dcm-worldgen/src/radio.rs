//! The radio model.
//!
//! The RSSI (dB) received at `r` from the transmitter at grid point `t` is
//!
//! ```text
//! R(t -> r) = A + o_t + G_t(theta) - 10 n log10(sqrt(d^2 + d0^2))
//!           - sum of wall and box losses on the segment t-r
//!           + s_sh (F(t) + F(r)) / sqrt(2) + s_mp H_t(r) + s_e z
//! ```
//!
//! then capped at `max_rssi_db` (receiver saturation), rounded to `quantum_db` (the real
//! data's resolution, 1 dB) and dropped if below `min_rssi_db` (not received). Here `d` is the
//! distance (softened by `d0`: the shipped survey is flatter than the log law within about
//! half a metre), `theta` the direction of `r` seen from `t`; `o_t ~ N(0, tx_offset_sigma)` is the
//! transmitter's offset (power, mounting) and `G_t` its antenna pattern, a random sum of
//! `pattern_harmonics` harmonics of `theta` with standard deviation `pattern_sigma` over
//! directions; `F` is one field over the site (shadowing, reciprocal:
//! it is the same for `t -> r` and `r -> t`; a grid [`Field`]) and `H_t` one field per
//! transmitter (the non-reciprocal part of multipath: transmitter and survey receiver are
//! different devices, at different heights; [`Waves`]), both Gaussian random fields with
//! Gaussian correlation; `z` is white reading noise. `o_t`, `G_t` and `H_t` make links
//! asymmetric: R(a -> b) != R(b -> a).

use dcm_core::Vec2;
use dcm_world::OccupancyMap;
use serde::{Deserialize, Serialize};

use crate::error::GenError;
use crate::field::{Field, Waves};
use crate::geometry::{segment_hits_box, segments_cross};
use crate::rng::Stream;

/// Parameters of the radio model. The defaults are the output of `dcm-worldgen calibrate`
/// (12 steps, seeds 1-6) on the replica of the shipped arena
/// (`crates/dcm-worldgen/layouts/dcm-rssi-replica.toml`); see `docs/WORLDS.md`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioParams {
    /// RSSI at 1 m of the log-distance law (dB).
    pub a_db: f64,
    /// Path-loss exponent.
    pub n: f64,
    /// Near-field softening (m): the law uses `sqrt(d^2 + d0^2)` for the distance `d`.
    pub d0: f64,
    /// Standard deviation of the per-transmitter offset (dB).
    pub tx_offset_sigma: f64,
    /// Standard deviation of each transmitter's antenna pattern over directions (dB).
    pub pattern_sigma: f64,
    /// Number of harmonics of the antenna patterns.
    pub pattern_harmonics: usize,
    /// Number of plane waves of each transmitter's multipath field.
    pub multipath_waves: usize,
    /// Standard deviation of the reciprocal shadowing (dB).
    pub shadow_sigma: f64,
    /// Correlation length of the shadowing field (m).
    pub shadow_corr: f64,
    /// Standard deviation of the per-transmitter (non-reciprocal) multipath field (dB).
    pub multipath_sigma: f64,
    /// Correlation length of the multipath fields (m).
    pub multipath_corr: f64,
    /// Standard deviation of the white reading noise (dB).
    pub noise_sigma: f64,
    /// Node spacing of the shadowing field's grid (m).
    pub field_step: f64,
    /// Reading resolution (dB); 0 keeps full precision.
    pub quantum_db: f64,
    /// Readings are capped here (receiver saturation, dB).
    pub max_rssi_db: f64,
    /// Readings below this are not received (the sample is dropped, dB).
    pub min_rssi_db: f64,
}

impl Default for RadioParams {
    fn default() -> Self {
        RadioParams {
            a_db: -25.54,
            n: 1.751,
            d0: 0.464,
            tx_offset_sigma: 2.017,
            pattern_sigma: 2.238,
            pattern_harmonics: 3,
            multipath_waves: 64,
            shadow_sigma: 0.912,
            shadow_corr: 0.511,
            multipath_sigma: 2.826,
            multipath_corr: 0.156,
            noise_sigma: 0.937,
            field_step: 0.05,
            quantum_db: 1.0,
            max_rssi_db: -10.0,
            min_rssi_db: -90.0,
        }
    }
}

impl RadioParams {
    /// Checks every value.
    pub fn validate(&self) -> Result<(), GenError> {
        let bad = |field: &str, reason: String| GenError::Layout {
            field: format!("radio.{field}"),
            reason,
        };
        for (field, v) in [
            ("a_db", self.a_db),
            ("n", self.n),
            ("max_rssi_db", self.max_rssi_db),
            ("min_rssi_db", self.min_rssi_db),
        ] {
            if !v.is_finite() {
                return Err(bad(field, format!("must be finite, got {v}")));
            }
        }
        for (field, v) in [
            ("d0", self.d0),
            ("shadow_corr", self.shadow_corr),
            ("multipath_corr", self.multipath_corr),
            ("field_step", self.field_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("must be finite and > 0, got {v}")));
            }
        }
        for (field, v) in [
            ("tx_offset_sigma", self.tx_offset_sigma),
            ("pattern_sigma", self.pattern_sigma),
            ("shadow_sigma", self.shadow_sigma),
            ("multipath_sigma", self.multipath_sigma),
            ("noise_sigma", self.noise_sigma),
            ("quantum_db", self.quantum_db),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("must be finite and >= 0, got {v}")));
            }
        }
        if self.field_step < 0.01 {
            return Err(bad("field_step", "must be at least 0.01 m".into()));
        }
        if !(1..=16).contains(&self.pattern_harmonics) {
            return Err(bad(
                "pattern_harmonics",
                format!("must lie in 1..=16, got {}", self.pattern_harmonics),
            ));
        }
        if !(1..=4096).contains(&self.multipath_waves) {
            return Err(bad(
                "multipath_waves",
                format!("must lie in 1..=4096, got {}", self.multipath_waves),
            ));
        }
        if self.min_rssi_db >= self.max_rssi_db {
            return Err(bad(
                "min_rssi_db",
                format!("{} must be below max_rssi_db", self.min_rssi_db),
            ));
        }
        Ok(())
    }
}

/// What attenuates links: wall segments, boxes and (optionally) the map's occupied cells.
#[derive(Debug, Clone, Default)]
pub struct Obstacles {
    /// Wall segments `(a, b, dB per crossing)`.
    pub walls: Vec<(Vec2, Vec2, f64)>,
    /// Boxes `(min, max, dB per pass)`.
    pub boxes: Vec<(Vec2, Vec2, f64)>,
    /// Loss per run of occupied map cells crossed (0: the map is radio-neutral).
    pub occupied_db: f64,
}

impl Obstacles {
    /// Total obstacle loss (dB) of the link `p`-`q` (symmetric in `p`, `q`).
    pub fn loss(&self, p: Vec2, q: Vec2, map: &OccupancyMap) -> f64 {
        let mut loss = 0.0;
        for &(a, b, db) in &self.walls {
            if segments_cross(p, q, a, b) {
                loss += db;
            }
        }
        for &(lo, hi, db) in &self.boxes {
            if segment_hits_box(p, q, lo, hi) {
                loss += db;
            }
        }
        if self.occupied_db > 0.0 {
            loss += self.occupied_db * occupied_runs(p, q, map) as f64;
        }
        loss
    }
}

/// Runs of occupied cells met when marching from `p` to `q` in half-cell steps.
fn occupied_runs(p: Vec2, q: Vec2, map: &OccupancyMap) -> usize {
    let d = (q - p).norm();
    let steps = ((d / (0.5 * map.resolution())).ceil() as usize).max(1);
    let mut runs = 0;
    let mut inside = map.is_occupied(p);
    for i in 1..=steps {
        let now = map.is_occupied(p + (q - p) * (i as f64 / steps as f64));
        if now && !inside {
            runs += 1;
        }
        inside = now;
    }
    runs
}

/// The per-transmitter part of the model.
#[derive(Debug, Clone)]
pub struct TxRadio {
    /// Offset o_t (dB).
    pub offset: f64,
    /// Pattern coefficients (cos, sin) of harmonics 1..=K, scaled to `pattern_sigma`.
    pub pattern: Vec<(f64, f64)>,
}

impl TxRadio {
    /// Draws a transmitter's offset and pattern (always the same count of numbers).
    pub fn draw(params: &RadioParams, rng: &mut Stream) -> TxRadio {
        let offset = params.tx_offset_sigma * rng.normal();
        let mut pattern: Vec<(f64, f64)> = (1..=params.pattern_harmonics)
            .map(|k| {
                let w = 1.0 / k as f64;
                (w * rng.normal(), w * rng.normal())
            })
            .collect();
        let var: f64 = pattern.iter().map(|(a, b)| 0.5 * (a * a + b * b)).sum();
        let scale = if var > 0.0 {
            params.pattern_sigma / var.sqrt()
        } else {
            0.0
        };
        for (a, b) in &mut pattern {
            *a *= scale;
            *b *= scale;
        }
        TxRadio { offset, pattern }
    }

    /// Antenna gain (dB) towards direction `theta` (rad).
    pub fn gain(&self, theta: f64) -> f64 {
        self.pattern
            .iter()
            .enumerate()
            .map(|(k, (a, b))| {
                let (s, c) = ((k + 1) as f64 * theta).sin_cos();
                a * c + b * s
            })
            .sum()
    }
}

/// The deterministic part of one link and its random fields.
pub struct Radio<'a> {
    /// Parameters.
    pub params: RadioParams,
    /// Obstacles.
    pub obstacles: &'a Obstacles,
    /// The map (for occupied-run counting).
    pub map: &'a OccupancyMap,
    /// The shared shadowing field F.
    pub shadow: Field,
}

impl Radio<'_> {
    /// The noiseless, unquantised RSSI of `t -> r` for transmitter `tx` with multipath field
    /// `multipath` (dB).
    pub fn mean(&self, t: Vec2, r: Vec2, tx: &TxRadio, multipath: &Waves) -> f64 {
        let p = &self.params;
        let d = (r - t).norm();
        let d_eff = (d * d + p.d0 * p.d0).sqrt();
        let theta = (r.y - t.y).atan2(r.x - t.x);
        p.a_db + tx.offset + tx.gain(theta)
            - 10.0 * p.n * d_eff.log10()
            - self.obstacles.loss(t, r, self.map)
            + p.shadow_sigma
                * (self.shadow.at(t) + self.shadow.at(r))
                * std::f64::consts::FRAC_1_SQRT_2
            + p.multipath_sigma * multipath.at(r)
    }

    /// One reading from a mean value and a standard normal draw: noise, saturation,
    /// quantisation; `None` if not received.
    pub fn reading(&self, mean: f64, z: f64) -> Option<f64> {
        let p = &self.params;
        let v = (mean + p.noise_sigma * z).min(p.max_rssi_db);
        let v = if p.quantum_db > 0.0 {
            (v / p.quantum_db).round() * p.quantum_db
        } else {
            v
        };
        (v >= p.min_rssi_db).then_some(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_have_the_requested_spread() {
        let params = RadioParams::default();
        let mut rng = Stream::new(3, 3);
        let tx = TxRadio::draw(&params, &mut rng);
        let n = 3600;
        let g: Vec<f64> = (0..n)
            .map(|i| tx.gain(i as f64 / n as f64 * std::f64::consts::TAU))
            .collect();
        let mean = g.iter().sum::<f64>() / n as f64;
        let sd = (g.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(mean.abs() < 1e-9, "{mean}");
        assert!((sd - params.pattern_sigma).abs() < 1e-6, "{sd}");
    }

    #[test]
    fn defaults_are_valid_and_checked() {
        assert!(RadioParams::default().validate().is_ok());
        let bad = RadioParams {
            min_rssi_db: 0.0,
            ..RadioParams::default()
        };
        assert!(bad.validate().is_err());
        let bad = RadioParams {
            shadow_corr: 0.0,
            ..RadioParams::default()
        };
        assert!(bad.validate().is_err());
    }
}
