//! Vectorisable kernel arithmetic for the controller's link evaluations
//! ([`crate::gp_dense`]): a branch-free `exp` the compiler turns into SIMD code over arrays,
//! and a dispatch to AVX2 code paths when the CPU has them.
//!
//! [`exp`] is `e^x` to within 2 ulp of the C library's (checked against `f64::exp` by a
//! test over the whole range the kernels use): Cody-Waite reduction x = k ln 2 + r with
//! |r| <= ln 2 / 2 and the degree-13 Taylor polynomial of e^r (truncation below 1e-17
//! relative, evaluated by Estrin's scheme), scaled by 2^k through the exponent bits. Arguments below -708 give 0 (e^-708
//! = 3e-308; the C library gives a subnormal there), above 709 they saturate at e^709.
//! No branch, no table, no call: a loop over an array of arguments vectorises.

/// 1 / ln 2.
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that k * LN2_HI is exact for |k| < 2^11.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 * 2^52: adding it rounds to an integer held in the low mantissa bits.
const ROUND: f64 = 6_755_399_441_055_744.0;
/// Below this, the result is 0.
const MIN_ARG: f64 = -708.0;
/// Above this, the result saturates.
const MAX_ARG: f64 = 709.0;

/// e^x (see the module docs for its accuracy and range).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(MIN_ARG, MAX_ARG);
    let t = xc * LOG2E + ROUND;
    let kf = t - ROUND;
    let r = (xc - kf * LN2_HI) - kf * LN2_LO;
    // Degree-13 Taylor polynomial of e^r by Estrin's scheme (a short dependency chain).
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = 1.0 + r;
    let p23 = 0.5 + r * (1.0 / 6.0);
    let p45 = 1.0 / 24.0 + r * (1.0 / 120.0);
    let p67 = 1.0 / 720.0 + r * (1.0 / 5_040.0);
    let p89 = 1.0 / 40_320.0 + r * (1.0 / 362_880.0);
    let p1011 = 1.0 / 3_628_800.0 + r * (1.0 / 39_916_800.0);
    let p1213 = 1.0 / 479_001_600.0 + r * (1.0 / 6_227_020_800.0);
    let q0 = p01 + r2 * p23;
    let q1 = p45 + r2 * p67;
    let q2 = p89 + r2 * p1011;
    let s0 = q0 + r4 * q1;
    let s1 = q2 + r4 * p1213;
    let p = s0 + r8 * s1;
    // 2^k from the integer in t's low bits (k in -1022..=1023 after the clamp).
    let k = t.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f64::from_bits(k.wrapping_add(1023) << 52);
    let v = p * scale;
    if x < MIN_ARG { 0.0 } else { v }
}

/// Replaces every entry by its [`exp`].
#[inline(always)]
pub fn exp_in_place(v: &mut [f64]) {
    for x in v.iter_mut() {
        *x = exp(*x);
    }
}

/// [`exp_in_place`] in AVX2 code when the CPU has it (the same numbers either way).
pub fn exp_slice(v: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 (checked at run time just above).
        return unsafe { exp_in_place_avx2(v) };
    }
    exp_in_place(v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn exp_in_place_avx2(v: &mut [f64]) {
    exp_in_place(v)
}

/// True when the AVX2 code paths may run (detected once; false off x86-64).
#[inline]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn exp_is_within_two_ulp_of_the_c_library_over_the_kernels_range() {
        // Oracle: the C library's exp. Uniform over the kernels' arguments [-60, 0], over the
        // whole normal range, and on the reduction's boundaries (multiples of ln 2 / 2).
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut worst = 0;
        let mut check = |x: f64| {
            let (a, b) = (exp(x), x.exp());
            let u = ulps(a, b);
            worst = worst.max(u);
            assert!(u <= 2, "exp({x}) = {a}, libm {b} ({u} ulp)");
        };
        for _ in 0..200_000 {
            check(rng.random_range(-60.0..0.0));
            check(rng.random_range(MIN_ARG..MAX_ARG));
            check(rng.random_range(-1e-3..1e-3));
        }
        for k in -2000..2000 {
            let x = f64::from(k) * std::f64::consts::LN_2 * 0.5;
            if (MIN_ARG..=MAX_ARG).contains(&x) {
                check(x);
                check(x.next_up());
                check(x.next_down());
            }
        }
        check(0.0);
        check(-0.0);
        assert_eq!(exp(0.0), 1.0);
        assert!(worst <= 2);
        // Outside the range: 0 below, saturated above, NaN stays NaN (no panic).
        assert_eq!(exp(-709.0), 0.0);
        assert_eq!(exp(-1e300), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(1e300), exp(MAX_ARG));
        let mut v = [0.0, -1.0, -25.0];
        exp_in_place(&mut v);
        assert_eq!(v, [exp(0.0), exp(-1.0), exp(-25.0)]);
    }
}
