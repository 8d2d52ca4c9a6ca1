//! A static uniform-grid index over 2-D points: exact nearest, k-nearest and radius queries.

use dcm_core::Vec2;

/// Largest number of buckets along one axis.
const MAX_BUCKETS_PER_AXIS: usize = 512;
/// Target average number of points per bucket.
const POINTS_PER_BUCKET: f64 = 2.0;
/// Bucket coordinates are clamped to this range before integer conversion.
const BUCKET_CLAMP: f64 = 1.0e9;

/// A point as plain coordinates (hot loops avoid the generic vector code, which matters in
/// unoptimised builds).
pub(crate) type P = [f64; 2];

/// Plain coordinates of `v`.
#[inline]
pub(crate) fn pt(v: Vec2) -> P {
    [v.x, v.y]
}

/// Squared distance.
#[inline]
pub(crate) fn dist2(a: P, b: P) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    dx * dx + dy * dy
}

/// Points bucketed on a uniform grid (compressed-row layout). Queries are exact; ties are
/// broken by the smaller point index, so results are deterministic.
#[derive(Clone)]
pub(crate) struct GridIndex {
    min: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[b]..starts[b + 1]` are the entries of bucket `b` in `items`.
    starts: Vec<u32>,
    /// Points with their input index, grouped by bucket.
    items: Vec<(P, u32)>,
}

impl GridIndex {
    /// Indexes `points` (all coordinates must be finite; non-finite points are skipped).
    pub(crate) fn new(points: &[Vec2]) -> GridIndex {
        let finite: Vec<usize> = (0..points.len())
            .filter(|&i| points[i].x.is_finite() && points[i].y.is_finite())
            .collect();
        let (mut min, mut max) = (Vec2::repeat(0.0), Vec2::repeat(0.0));
        if let Some(&first) = finite.first() {
            min = points[first];
            max = points[first];
            for &i in &finite {
                min = min.inf(&points[i]);
                max = max.sup(&points[i]);
            }
        }
        let span = max - min;
        let extent = span.x.max(span.y).max(1e-9);
        let area = (span.x.max(extent * 1e-3)) * (span.y.max(extent * 1e-3));
        let n = finite.len().max(1) as f64;
        let mut cell = (area * POINTS_PER_BUCKET / n).sqrt();
        // At most MAX_BUCKETS_PER_AXIS - 1 cell widths fit in the span, so no point is ever
        // clamped into a bucket that does not contain it (the ring bound relies on this).
        cell = cell.max(extent / (MAX_BUCKETS_PER_AXIS - 1) as f64);
        let nx = ((span.x / cell).floor() as usize + 1).min(MAX_BUCKETS_PER_AXIS);
        let ny = ((span.y / cell).floor() as usize + 1).min(MAX_BUCKETS_PER_AXIS);
        let mut index = GridIndex {
            min,
            cell,
            nx,
            ny,
            starts: vec![0; nx * ny + 1],
            items: Vec::with_capacity(finite.len()),
        };
        let buckets: Vec<usize> = finite
            .iter()
            .map(|&i| {
                let (bx, by) = index.bucket_of(points[i]);
                index.clamp_x(bx) + index.nx * index.clamp_y(by)
            })
            .collect();
        for &b in &buckets {
            index.starts[b + 1] += 1;
        }
        for b in 0..nx * ny {
            index.starts[b + 1] += index.starts[b];
        }
        let mut fill: Vec<u32> = index.starts.clone();
        index.items = vec![([0.0; 2], 0); finite.len()];
        for (&i, &b) in finite.iter().zip(&buckets) {
            index.items[fill[b] as usize] = (pt(points[i]), i as u32);
            fill[b] += 1;
        }
        index
    }

    fn bucket_of(&self, p: Vec2) -> (i64, i64) {
        let f = |v: f64| (v / self.cell).floor().clamp(-BUCKET_CLAMP, BUCKET_CLAMP) as i64;
        (f(p.x - self.min.x), f(p.y - self.min.y))
    }

    fn clamp_x(&self, b: i64) -> usize {
        b.clamp(0, self.nx as i64 - 1) as usize
    }

    fn clamp_y(&self, b: i64) -> usize {
        b.clamp(0, self.ny as i64 - 1) as usize
    }

    fn bucket(&self, bx: usize, by: usize) -> &[(P, u32)] {
        let b = bx + self.nx * by;
        &self.items[self.starts[b] as usize..self.starts[b + 1] as usize]
    }

    /// Calls `f` for every bucket at Chebyshev bucket distance exactly `r` from `(cx, cy)`.
    fn for_ring(&self, cx: i64, cy: i64, r: i64, mut f: impl FnMut(&[(P, u32)])) {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let (y0, y1) = ((cy - r).max(0), (cy + r).min(ny - 1));
        for by in y0..=y1 {
            if by == cy - r || by == cy + r {
                let (x0, x1) = ((cx - r).max(0), (cx + r).min(nx - 1));
                for bx in x0..=x1 {
                    f(self.bucket(bx as usize, by as usize));
                }
            } else {
                for bx in [cx - r, cx + r] {
                    if (0..nx).contains(&bx) {
                        f(self.bucket(bx as usize, by as usize));
                    }
                }
            }
        }
    }

    /// Ring range `(first, last)` that can intersect the grid from bucket `(cx, cy)`.
    fn ring_range(&self, cx: i64, cy: i64) -> (i64, i64) {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let gap = |c: i64, n: i64| {
            if c < 0 {
                -c
            } else if c >= n {
                c - n + 1
            } else {
                0
            }
        };
        let first = gap(cx, nx).max(gap(cy, ny));
        let last = cx
            .abs()
            .max((cx - nx + 1).abs())
            .max(cy.abs())
            .max((cy - ny + 1).abs());
        (first, last)
    }

    /// Nearest point to `q` as `(index, squared distance)`; `None` if empty or `q` not finite.
    pub(crate) fn nearest(&self, q: Vec2) -> Option<(usize, f64)> {
        if self.items.is_empty() || !(q.x.is_finite() && q.y.is_finite()) {
            return None;
        }
        let (cx, cy) = self.bucket_of(q);
        let (first, last) = self.ring_range(cx, cy);
        let qa = pt(q);
        let mut best: Option<(f64, u32)> = None;
        for r in first..=last {
            if let Some((d2, _)) = best {
                let bound = (r - 1) as f64 * self.cell;
                if bound > 0.0 && d2 <= bound * bound {
                    break;
                }
            }
            self.for_ring(cx, cy, r, |items| {
                for &(p, i) in items {
                    let d2 = dist2(p, qa);
                    if best.is_none_or(|(bd, bi)| d2 < bd || (d2 == bd && i < bi)) {
                        best = Some((d2, i));
                    }
                }
            });
        }
        best.map(|(d2, i)| (i as usize, d2))
    }

    /// The `k` nearest points to `q`, written to `out` as `(squared distance, index)` sorted
    /// by distance then index (fewer if the index holds fewer points).
    pub(crate) fn k_nearest(&self, q: Vec2, k: usize, out: &mut Vec<(f64, usize)>) {
        out.clear();
        if k == 0 || self.items.is_empty() || !(q.x.is_finite() && q.y.is_finite()) {
            return;
        }
        let (cx, cy) = self.bucket_of(q);
        let (first, last) = self.ring_range(cx, cy);
        let qa = pt(q);
        for r in first..=last {
            if out.len() == k {
                let bound = (r - 1) as f64 * self.cell;
                if bound > 0.0 && out[k - 1].0 <= bound * bound {
                    break;
                }
            }
            self.for_ring(cx, cy, r, |items| {
                for &(p, i) in items {
                    let cand = (dist2(p, qa), i as usize);
                    if out.len() == k && !less(cand, out[k - 1]) {
                        continue;
                    }
                    let pos = out.partition_point(|&e| less(e, cand));
                    out.insert(pos, cand);
                    out.truncate(k);
                }
            });
        }
    }

    /// Calls `f(index, squared distance)` for every point within distance `radius` of `q`.
    pub(crate) fn within(&self, q: Vec2, radius: f64, mut f: impl FnMut(usize, f64)) {
        if self.items.is_empty() || !(q.x.is_finite() && q.y.is_finite() && radius >= 0.0) {
            return;
        }
        let r2 = radius * radius;
        let qa = pt(q);
        let (x0, y0) = self.bucket_of(q - Vec2::repeat(radius));
        let (x1, y1) = self.bucket_of(q + Vec2::repeat(radius));
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        if x1 < 0 || y1 < 0 || x0 >= nx || y0 >= ny {
            return;
        }
        for by in self.clamp_y(y0)..=self.clamp_y(y1) {
            for bx in self.clamp_x(x0)..=self.clamp_x(x1) {
                for &(p, i) in self.bucket(bx, by) {
                    let d2 = dist2(p, qa);
                    if d2 <= r2 {
                        f(i as usize, d2);
                    }
                }
            }
        }
    }
}

impl std::fmt::Debug for GridIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GridIndex")
            .field("points", &self.items.len())
            .field("buckets", &(self.nx, self.ny))
            .field("cell", &self.cell)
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

    fn brute_sorted(points: &[Vec2], q: Vec2) -> Vec<(f64, usize)> {
        let mut v: Vec<(f64, usize)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| ((p - q).norm_squared(), i))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        v
    }

    fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec2> {
        (0..n)
            .map(|_| Vec2::new(rng.random_range(-3.0..2.0), rng.random_range(0.0..0.5)))
            .collect()
    }

    #[test]
    fn queries_match_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in [1, 2, 5, 60, 700] {
            let pts = random_points(&mut rng, n);
            let index = GridIndex::new(&pts);
            for _ in 0..300 {
                // Queries inside and far outside the point cloud.
                let q = Vec2::new(rng.random_range(-9.0..8.0), rng.random_range(-6.0..6.0));
                let truth = brute_sorted(&pts, q);
                let (i, d2) = index.nearest(q).unwrap();
                assert_eq!((d2, i), truth[0]);
                let mut knn = Vec::new();
                index.k_nearest(q, 7, &mut knn);
                assert_eq!(knn, truth[..7.min(n)].to_vec());
                let radius = rng.random_range(0.0..1.5);
                let mut found = Vec::new();
                index.within(q, radius, |i, _| found.push(i));
                found.sort_unstable();
                let mut expected: Vec<usize> = truth
                    .iter()
                    .filter(|e| e.0 <= radius * radius)
                    .map(|e| e.1)
                    .collect();
                expected.sort_unstable();
                assert_eq!(found, expected);
            }
        }
    }

    #[test]
    fn degenerate_inputs() {
        let empty = GridIndex::new(&[]);
        assert!(empty.nearest(Vec2::zeros()).is_none());
        let same = GridIndex::new(&[Vec2::new(1.0, 1.0); 4]);
        assert_eq!(same.nearest(Vec2::new(5.0, -3.0)).map(|e| e.0), Some(0));
        let line: Vec<Vec2> = (0..50).map(|i| Vec2::new(i as f64, 2.0)).collect();
        let idx = GridIndex::new(&line);
        assert_eq!(idx.nearest(Vec2::new(20.4, 100.0)).map(|e| e.0), Some(20));
        assert!(idx.nearest(Vec2::new(f64::NAN, 0.0)).is_none());
        assert!(idx.nearest(Vec2::new(1e300, -1e300)).is_some());
    }
}
