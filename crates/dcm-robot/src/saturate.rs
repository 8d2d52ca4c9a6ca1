//! Wheel-speed limiting that keeps the direction of motion.

/// Limits `(left, right)` to `|speed| <= max` by scaling both wheels by the same factor, so the
/// ratio (hence the path curvature) is kept. `max <= 0` gives `(0, 0)`. Integer arithmetic,
/// rounding toward zero; the faster wheel lands exactly on `±max`.
pub fn saturate(left: i16, right: i16, max: i16) -> (i16, i16) {
    if max <= 0 {
        return (0, 0);
    }
    let (l, r, m) = (i32::from(left), i32::from(right), i32::from(max));
    let peak = l.abs().max(r.abs());
    if peak <= m {
        return (left, right);
    }
    // |x * m / peak| <= m <= i16::MAX, so the conversions cannot fail.
    let scale = |x: i32| i16::try_from(x * m / peak).unwrap_or(0);
    (scale(l), scale(r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn examples() {
        assert_eq!(saturate(100, -50, 200), (100, -50));
        assert_eq!(saturate(400, 200, 200), (200, 100));
        assert_eq!(saturate(i16::MIN, 0, 100), (-100, 0));
        assert_eq!(saturate(i16::MIN, i16::MAX, i16::MAX), (-32767, 32766));
        assert_eq!(saturate(5, 5, 0), (0, 0));
        assert_eq!(saturate(5, 5, -3), (0, 0));
    }

    proptest! {
        #[test]
        fn limit_and_direction_are_kept(l in any::<i16>(), r in any::<i16>(), max in 1i16..=i16::MAX) {
            let (a, b) = saturate(l, r, max);
            prop_assert!(a.unsigned_abs() <= max.unsigned_abs());
            prop_assert!(b.unsigned_abs() <= max.unsigned_abs());
            prop_assert!(a.signum() == l.signum() || a == 0);
            prop_assert!(b.signum() == r.signum() || b == 0);
            let peak = i32::from(l).abs().max(i32::from(r).abs());
            if peak <= i32::from(max) {
                prop_assert_eq!((a, b), (l, r));
            } else {
                prop_assert_eq!(i32::from(a).abs().max(i32::from(b).abs()), i32::from(max));
                // Ratio kept to within integer rounding: a/l ~ b/r.
                let (fl, fr) = (f64::from(l), f64::from(r));
                let k = f64::from(max) / f64::from(peak);
                prop_assert!((f64::from(a) - fl * k).abs() < 1.0);
                prop_assert!((f64::from(b) - fr * k).abs() < 1.0);
            }
        }
    }
}
