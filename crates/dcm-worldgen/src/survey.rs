//! The survey robot's path: lanes, and one drive over them per transmitter.
//!
//! As in the shipped survey, each transmitter's file is one run of the robot over the whole
//! site along back-and-forth lanes (about 0.12 m between samples), starting at a different
//! lane each time and wandering slowly off the lane line; samples that fall in or next to an
//! obstacle, or too close to the transmitter (the robot cannot drive over it), are not
//! taken, and a few are lost at random.

use dcm_core::Vec2;
use dcm_world::OccupancyMap;

use crate::layout::{Axis, SurveySpec, v2};
use crate::rng::Stream;

/// Correlation length (m) of the robot's sideways wander.
const WANDER_CORR: f64 = 1.0;
/// Relative spread of the distance between consecutive samples.
const STEP_SPREAD: f64 = 0.2;

/// The lanes of a survey in driving order: each a polyline of at least two points.
pub fn lanes(spec: &SurveySpec) -> Vec<Vec<Vec2>> {
    let mut out = Vec::new();
    for m in &spec.lawnmower {
        let (lo, hi) = (v2(m.min), v2(m.max));
        let (across_lo, across_hi) = match m.axis {
            Axis::X => (lo.y, hi.y),
            Axis::Y => (lo.x, hi.x),
        };
        let count = ((across_hi - across_lo) / m.spacing + 1e-9).floor() as usize + 1;
        for j in 0..count {
            let c = across_lo + j as f64 * m.spacing;
            let (a, b) = match m.axis {
                Axis::X => (Vec2::new(lo.x, c), Vec2::new(hi.x, c)),
                Axis::Y => (Vec2::new(c, lo.y), Vec2::new(c, hi.y)),
            };
            out.push(if j % 2 == 0 { vec![a, b] } else { vec![b, a] });
        }
    }
    for l in &spec.lane {
        out.push(l.points.iter().map(|&p| v2(p)).collect());
    }
    out
}

/// Whether a receiver position is admissible: a free cell at least `clearance` from every
/// occupied cell centre.
pub fn admissible(map: &OccupancyMap, p: Vec2, clearance: f64) -> bool {
    map.is_free(p) && map.clearance(p) >= clearance
}

/// One run over `lanes` (from a random lane, in a random sense) for the transmitter at `tx`:
/// the receiver positions.
pub fn drive(
    lanes: &[Vec<Vec2>],
    spec: &SurveySpec,
    map: &OccupancyMap,
    tx: Vec2,
    rng: &mut Stream,
) -> Vec<Vec2> {
    let n = lanes.len();
    let start = rng.below(n);
    let reverse = rng.uniform() < 0.5;
    let mut order: Vec<usize> = (start..n).chain(0..start).collect();
    if reverse {
        order.reverse();
    }
    let phi = (-spec.step / WANDER_CORR).exp();
    let innovation = (1.0 - phi * phi).sqrt();
    let mut wander = spec.wobble * rng.normal();
    let mut out = Vec::new();
    for &i in &order {
        let Some(lane) = lanes.get(i) else { continue };
        let mut pts: Vec<Vec2> = lane.clone();
        if reverse {
            pts.reverse();
        }
        for seg in pts.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let len = (b - a).norm();
            if len <= 0.0 {
                continue;
            }
            let dir = (b - a) / len;
            let normal = Vec2::new(-dir.y, dir.x);
            let mut s = spec.step * rng.uniform();
            while s < len {
                let p = a + dir * s + normal * wander;
                let keep = rng.uniform() >= spec.sample_dropout;
                let clear_of_tx = (p - tx).norm() >= spec.tx_keepout;
                if keep && clear_of_tx && admissible(map, p, spec.clearance) {
                    out.push(p);
                }
                wander = phi * wander + innovation * spec.wobble * rng.normal();
                s += spec.step * (1.0 + STEP_SPREAD * (rng.uniform() - 0.5));
            }
        }
    }
    out
}
