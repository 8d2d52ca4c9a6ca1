//! Precomputed per-cell candidate lists for fast exact nearest, k-nearest and kernel queries.
//!
//! A region is cut into square cells of side `h`. For each cell C with centre c, the list holds
//! every point p with `dist(p, C) <= sqrt((d_k(c) + h/sqrt(2))^2 + extra^2)`, where `d_k(c)` is
//! the distance from c to its k-th nearest point. For any query q in C, `|q - c| <= h/sqrt(2)`,
//! so (triangle inequality) the k nearest points of q, and every point within
//! `sqrt(d_1(q)^2 + extra^2)` of q, are in the list: a query scans one short list instead of
//! searching buckets. Queries outside the region fall back to the exact [`GridIndex`].

use dcm_core::Vec2;

use crate::map::Bounds;
use crate::spatial::{GridIndex, P, dist2, pt};

/// Largest number of cells; the cell side grows to respect it.
const MAX_CELLS: f64 = 262_144.0;
/// Relative slack against rounding in the inclusion test.
const SLACK: f64 = 1e-9;

/// Candidate lists over a region (see the module notes).
#[derive(Clone)]
pub(crate) struct CandidateGrid {
    min: Vec2,
    h: f64,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    /// Candidate point indices, grouped by cell (4 bytes each: lists are long in total).
    items: Vec<u32>,
    /// All points, in input order.
    points: Vec<P>,
    /// Square of the kernel reach beyond the nearest point.
    extra2: f64,
    k: usize,
    fallback: GridIndex,
}

impl CandidateGrid {
    /// Builds lists valid for `k`-nearest queries (`k >= 1`) and for kernel queries reaching
    /// `extra` beyond the nearest point, over `region` with cells of side about `h`.
    pub(crate) fn new(points: &[Vec2], region: Bounds, h: f64, k: usize, extra: f64) -> Self {
        let fallback = GridIndex::new(points);
        let k = k.max(1);
        let span = region.max - region.min;
        let finite_span =
            span.x.is_finite() && span.y.is_finite() && span.x >= 0.0 && span.y >= 0.0;
        let area = if finite_span {
            span.x.max(h) * span.y.max(h)
        } else {
            0.0
        };
        let h = if h.is_finite() && h > 0.0 {
            h.max((area / MAX_CELLS).sqrt())
        } else {
            1.0
        };
        let (nx, ny) = if finite_span {
            (
                (span.x / h).ceil().max(1.0) as usize,
                (span.y / h).ceil().max(1.0) as usize,
            )
        } else {
            (0, 0)
        };
        let half_diag = h * std::f64::consts::FRAC_1_SQRT_2;
        let mut starts = Vec::with_capacity(nx * ny + 1);
        let mut items = Vec::new();
        let mut knn = Vec::with_capacity(k);
        starts.push(0u32);
        for iy in 0..ny {
            for ix in 0..nx {
                let lo = [region.min.x + ix as f64 * h, region.min.y + iy as f64 * h];
                let hi = [lo[0] + h, lo[1] + h];
                let centre = Vec2::new(lo[0] + 0.5 * h, lo[1] + 0.5 * h);
                fallback.k_nearest(centre, k, &mut knn);
                let dk = if knn.len() < k {
                    f64::INFINITY
                } else {
                    knn.last().map_or(f64::INFINITY, |e| e.0.sqrt())
                };
                let rad2 = ((dk + half_diag).powi(2) + extra * extra) * (1.0 + SLACK) + 1e-18;
                let search = rad2.sqrt() + half_diag;
                let mut push = |i: usize, p: Vec2| {
                    let dx = (lo[0] - p.x).max(0.0).max(p.x - hi[0]);
                    let dy = (lo[1] - p.y).max(0.0).max(p.y - hi[1]);
                    if dx * dx + dy * dy <= rad2 {
                        items.push(i as u32);
                    }
                };
                if search.is_finite() {
                    fallback.within(centre, search, |i, _| push(i, points[i]));
                } else {
                    for (i, &p) in points.iter().enumerate() {
                        if p.x.is_finite() && p.y.is_finite() {
                            push(i, p);
                        }
                    }
                }
                starts.push(items.len() as u32);
            }
        }
        CandidateGrid {
            min: region.min,
            h,
            nx,
            ny,
            starts,
            items,
            extra2: extra * extra,
            k,
            fallback,
            points: points.iter().map(|&p| pt(p)).collect(),
        }
    }

    #[inline]
    fn point(&self, i: u32) -> P {
        self.points
            .get(i as usize)
            .copied()
            .unwrap_or([f64::NAN; 2])
    }

    /// The candidate list of the cell containing `q`, `None` outside the region.
    fn cell(&self, q: Vec2) -> Option<&[u32]> {
        let (ux, uy) = ((q.x - self.min.x) / self.h, (q.y - self.min.y) / self.h);
        if !(ux >= 0.0 && uy >= 0.0 && ux < self.nx as f64 && uy < self.ny as f64) {
            return None;
        }
        let c = uy as usize * self.nx + ux as usize;
        let (a, b) = (
            *self.starts.get(c)? as usize,
            *self.starts.get(c + 1)? as usize,
        );
        self.items.get(a..b)
    }

    /// Nearest point as `(index, squared distance)`; ties go to the smaller index.
    pub(crate) fn nearest(&self, q: Vec2) -> Option<(usize, f64)> {
        let Some(list) = self.cell(q) else {
            return self.fallback.nearest(q);
        };
        let qa = pt(q);
        let mut best: Option<(f64, u32)> = None;
        for &i in list {
            let d2 = dist2(self.point(i), qa);
            if best.is_none_or(|(bd, bi)| d2 < bd || (d2 == bd && i < bi)) {
                best = Some((d2, i));
            }
        }
        best.map(|(d2, i)| (i as usize, d2))
    }

    /// The `k` nearest points (`k` at most the build's k, else the exact fallback is used),
    /// as `(squared distance, index)` sorted by distance then index.
    pub(crate) fn k_nearest(&self, q: Vec2, k: usize, out: &mut Vec<(f64, usize)>) {
        let list = match self.cell(q) {
            Some(list) if k <= self.k => list,
            _ => return self.fallback.k_nearest(q, k, out),
        };
        out.clear();
        if k == 0 {
            return;
        }
        let qa = pt(q);
        for &i in list {
            let cand = (dist2(self.point(i), qa), i as usize);
            if out.len() == k && out.last().is_some_and(|&last| !less(cand, last)) {
                continue;
            }
            let pos = out.partition_point(|&e| less(e, cand));
            out.insert(pos, cand);
            out.truncate(k);
        }
    }

    /// Calls `f(index, d2 - dmin2)` for every point whose squared distance `d2` to `q` exceeds
    /// the nearest one's, `dmin2`, by at most `extra^2`.
    pub(crate) fn kernel(&self, q: Vec2, mut f: impl FnMut(usize, f64)) {
        let Some(list) = self.cell(q) else {
            let Some((_, dmin2)) = self.fallback.nearest(q) else {
                return;
            };
            let reach2 = dmin2 + self.extra2;
            let radius = reach2.sqrt() * (1.0 + SLACK);
            return self.fallback.within(q, radius, |i, d2| {
                if d2 <= reach2 {
                    f(i, d2 - dmin2);
                }
            });
        };
        let qa = pt(q);
        let mut dmin2 = f64::INFINITY;
        for &i in list {
            dmin2 = dmin2.min(dist2(self.point(i), qa));
        }
        let reach2 = dmin2 + self.extra2;
        for &i in list {
            let d2 = dist2(self.point(i), qa);
            if d2 <= reach2 {
                f(i as usize, d2 - dmin2);
            }
        }
    }
}

impl std::fmt::Debug for CandidateGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CandidateGrid")
            .field("points", &self.points.len())
            .field("cells", &(self.nx, self.ny))
            .field("cell", &self.h)
            .field("candidates", &self.items.len())
            .finish_non_exhaustive()
    }
}

fn less(a: (f64, usize), b: (f64, usize)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute(points: &[Vec2], q: Vec2) -> Vec<(f64, usize)> {
        let mut v: Vec<(f64, usize)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| ((p - q).norm_squared(), i))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        v
    }

    #[test]
    fn queries_match_brute_force_inside_and_outside_the_region() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let region = Bounds {
            min: Vec2::new(-1.0, -1.0),
            max: Vec2::new(2.0, 1.5),
        };
        for (n, k, extra) in [(1, 1, 0.0), (3, 8, 0.2), (40, 1, 0.45), (400, 8, 0.0)] {
            let pts: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(-1.5..2.5), rng.random_range(-1.0..1.5)))
                .collect();
            let grid = CandidateGrid::new(&pts, region, 0.1, k, extra);
            for _ in 0..2000 {
                let q = Vec2::new(rng.random_range(-2.0..3.0), rng.random_range(-2.0..2.0));
                let truth = brute(&pts, q);
                assert_eq!(grid.nearest(q).map(|(i, d)| (d, i)), Some(truth[0]));
                let mut knn = Vec::new();
                grid.k_nearest(q, k, &mut knn);
                assert_eq!(knn, truth[..k.min(n)].to_vec());
                let mut got = Vec::new();
                grid.kernel(q, |i, _| got.push(i));
                got.sort_unstable();
                let mut want: Vec<usize> = truth
                    .iter()
                    .filter(|e| e.0 <= truth[0].0 + extra * extra)
                    .map(|e| e.1)
                    .collect();
                want.sort_unstable();
                assert_eq!(got, want, "n {n} q {q}");
            }
        }
    }

    #[test]
    fn empty_and_degenerate() {
        let region = Bounds {
            min: Vec2::zeros(),
            max: Vec2::new(1.0, 1.0),
        };
        let empty = CandidateGrid::new(&[], region, 0.1, 1, 0.0);
        assert!(empty.nearest(Vec2::new(0.5, 0.5)).is_none());
        let bad = Bounds {
            min: Vec2::zeros(),
            max: Vec2::new(f64::NAN, 1.0),
        };
        let g = CandidateGrid::new(&[Vec2::new(0.2, 0.2)], bad, 0.0, 1, 0.0);
        assert_eq!(g.nearest(Vec2::new(0.5, 0.5)).map(|e| e.0), Some(0));
    }
}
