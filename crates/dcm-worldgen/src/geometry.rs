//! Planar geometry of links and obstacles.

use dcm_core::Vec2;

// Plain f64 arithmetic throughout: these run once per sample and obstacle, and stay fast in
// unoptimised test builds.

/// Whether segment `p`-`q` crosses segment `a`-`b` (touching at an end point counts once the
/// orientations differ; exactly collinear overlaps do not count).
pub fn segments_cross(p: Vec2, q: Vec2, a: Vec2, b: Vec2) -> bool {
    let (px, py, qx, qy) = (p.x, p.y, q.x, q.y);
    let (ax, ay, bx, by) = (a.x, a.y, b.x, b.y);
    let (dx, dy) = (qx - px, qy - py);
    let (ex, ey) = (bx - ax, by - ay);
    let s1 = dx * (ay - py) - dy * (ax - px);
    let s2 = dx * (by - py) - dy * (bx - px);
    let s3 = ex * (py - ay) - ey * (px - ax);
    let s4 = ex * (qy - ay) - ey * (qx - ax);
    (s1 > 0.0) != (s2 > 0.0) && (s3 > 0.0) != (s4 > 0.0) && s1 != s2 && s3 != s4
}

/// Whether segment `p`-`q` passes through the inside of the box `[min, max]` (a positive
/// length of it lies in the box).
pub fn segment_hits_box(p: Vec2, q: Vec2, min: Vec2, max: Vec2) -> bool {
    // Liang-Barsky clipping of p + t (q - p), t in [0, 1].
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (dp, lo, hi, pp) in [
        (q.x - p.x, min.x, max.x, p.x),
        (q.y - p.y, min.y, max.y, p.y),
    ] {
        if dp == 0.0 {
            if pp <= lo || pp >= hi {
                return false;
            }
            continue;
        }
        let (mut a, mut b) = ((lo - pp) / dp, (hi - pp) / dp);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        t0 = t0.max(a);
        t1 = t1.min(b);
        if t0 >= t1 {
            return false;
        }
    }
    t0 < t1
}

/// Distance from `p` to segment `a`-`b`.
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let (ex, ey) = (b.x - a.x, b.y - a.y);
    let (wx, wy) = (p.x - a.x, p.y - a.y);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        ((wx * ex + wy * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (wx - ex * t, wy - ey * t);
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    #[test]
    fn crossings() {
        assert!(segments_cross(v(0., 0.), v(2., 2.), v(0., 2.), v(2., 0.)));
        assert!(segments_cross(v(2., 2.), v(0., 0.), v(0., 2.), v(2., 0.)));
        assert!(!segments_cross(
            v(0., 0.),
            v(0.9, 0.9),
            v(0., 2.),
            v(2., 0.)
        ));
        assert!(!segments_cross(v(0., 0.), v(1., 0.), v(0., 1.), v(1., 1.)));
    }

    #[test]
    fn boxes() {
        let (lo, hi) = (v(1., 1.), v(2., 2.));
        assert!(segment_hits_box(v(0., 1.5), v(3., 1.5), lo, hi));
        assert!(segment_hits_box(v(3., 1.5), v(0., 1.5), lo, hi));
        assert!(!segment_hits_box(v(0., 0.), v(3., 0.5), lo, hi));
        assert!(segment_hits_box(v(1.5, 1.5), v(5., 5.), lo, hi));
        assert!(!segment_hits_box(v(0., 3.), v(3., 3.), lo, hi));
        assert!(segment_hits_box(v(0., 0.), v(3., 3.), lo, hi));
    }

    #[test]
    fn distances() {
        assert!((point_segment_distance(v(1., 1.), v(0., 0.), v(2., 0.)) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance(v(3., 0.), v(0., 0.), v(2., 0.)) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance(v(3., 4.), v(0., 0.), v(0., 0.)) - 5.0).abs() < 1e-12);
    }
}
