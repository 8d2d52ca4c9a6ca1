//! Column kernels of the GP's fused eviction ([`crate::gp::OnlineGp`]): removing a point from
//! the Cholesky factor `L` of `K + diag(noise)` is a rank-one update of the trailing block,
//! `L33' L33'^T = L33 L33^T + w w^T` with `w` the removed point's column below it, and
//! appending the new point needs the forward substitution `L' v = k(X, x)` with the updated
//! factor. Done one after the other, the trailing block is read and written by the update and
//! read again by the substitution; here each column is updated and used for the substitution
//! while it is in cache, so the block crosses the memory hierarchy once instead of twice
//! (the block is ~4 MB at Q = 1000, larger than L2: the eviction is memory-bound).
//!
//! The update's arithmetic is faer's `rank_r_update_clobber` for one column (faer 0.24,
//! `llt::update`): the same pivot expressions and, on CPUs with FMA, the same fused
//! multiply-adds per element, so `L'` is bit for bit what faer computes; the substitution is
//! the column-oriented (axpy) form.

/// The scalar part of one column of the rank-one update (faer's names): `w_i <- w_i + p l_i`,
/// then `l_i <- beta w_i + gamma l_i` for the rows below the diagonal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Pivot {
    /// `-w_j / d`.
    pub p: f64,
    /// `alpha w_j / d'`.
    pub beta: f64,
    /// `d' / d`.
    pub gamma: f64,
}

/// Updates the diagonal entry `d` of one column with the update vector's entry `wj` and the
/// running weight `alpha` (starts at 1 for `L L^T + w w^T`); `None` when the new pivot is not
/// positive (the matrix lost positive definiteness numerically).
#[inline]
pub(crate) fn pivot(d: &mut f64, wj: f64, alpha: &mut f64) -> Option<Pivot> {
    let alpha_p = *alpha * wj;
    let new_d = *d * *d + alpha_p * wj;
    if new_d <= 0.0 || new_d.is_nan() {
        return None;
    }
    let new_d = new_d.sqrt();
    let d_inv = 1.0 / *d;
    let new_d_inv = 1.0 / new_d;
    let piv = Pivot {
        p: -(wj * d_inv),
        beta: alpha_p * new_d_inv,
        gamma: new_d * d_inv,
    };
    *alpha -= piv.beta * piv.beta;
    *d = new_d;
    Some(piv)
}

/// `v_i <- v_i - l_i vj` (the substitution's step for one column of `L`).
pub(crate) fn sub_scaled(l: &[f64], vj: f64, v: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        return unsafe { sub_scaled_fma(l, vj, v) };
    }
    sub_scaled_body::<false>(l, vj, v)
}

/// One column of the update fused with the substitution: for every row below the diagonal,
/// `w_i <- w_i + p l_i`, `l_i <- beta w_i + gamma l_i`, then `v_i <- v_i - l_i vj` with the
/// updated `l_i`. `l`, `w` and `v` have the same length.
pub(crate) fn update_and_sub(l: &mut [f64], w: &mut [f64], v: &mut [f64], piv: Pivot, vj: f64) {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        return unsafe { update_and_sub_fma(l, w, v, piv, vj) };
    }
    update_and_sub_body::<false>(l, w, v, piv, vj)
}

/// `a b + c`, fused (one rounding) when `FMA`.
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

#[inline(always)]
fn sub_scaled_body<const FMA: bool>(l: &[f64], vj: f64, v: &mut [f64]) {
    for (vi, &li) in v.iter_mut().zip(l) {
        *vi = madd::<FMA>(-li, vj, *vi);
    }
}

#[inline(always)]
fn update_and_sub_body<const FMA: bool>(
    l: &mut [f64],
    w: &mut [f64],
    v: &mut [f64],
    piv: Pivot,
    vj: f64,
) {
    for ((li, wi), vi) in l.iter_mut().zip(w.iter_mut()).zip(v.iter_mut()) {
        let wn = madd::<FMA>(piv.p, *li, *wi);
        let ln = madd::<FMA>(piv.beta, wn, *li * piv.gamma);
        *wi = wn;
        *li = ln;
        *vi = madd::<FMA>(-ln, vj, *vi);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sub_scaled_fma(l: &[f64], vj: f64, v: &mut [f64]) {
    sub_scaled_body::<true>(l, vj, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn update_and_sub_fma(l: &mut [f64], w: &mut [f64], v: &mut [f64], piv: Pivot, vj: f64) {
    update_and_sub_body::<true>(l, w, v, piv, vj)
}

/// True when the AVX2 + FMA code paths may run (detected once; false off x86-64).
#[inline]
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;
    use faer::linalg::cholesky::llt::update::rank_r_update_clobber;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random lower Cholesky factor with a positive diagonal (of some SPD matrix).
    fn random_factor(n: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
        Mat::from_fn(n, n, |i, j| match i.cmp(&j) {
            std::cmp::Ordering::Less => 0.0,
            std::cmp::Ordering::Equal => rng.random_range(0.5..2.0),
            std::cmp::Ordering::Greater => rng.random_range(-0.5..0.5),
        })
    }

    /// The kernels' update is faer's rank-one update (bit for bit on FMA CPUs, to rounding
    /// otherwise), and their fused substitution solves with the updated factor: checked
    /// against faer's update followed by a dense forward substitution.
    #[test]
    fn fused_update_is_faers_update_and_the_substitution_solves_with_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for n in [1usize, 2, 3, 7, 16, 33, 100] {
            let l0 = random_factor(n, &mut rng);
            let w0: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f64> = (0..n).map(|_| rng.random_range(-3.0..3.0)).collect();
            // faer's update.
            let mut lf = l0.clone();
            let mut wf = Mat::from_fn(n, 1, |i, _| w0[i]);
            let mut a = [1.0];
            rank_r_update_clobber(
                lf.as_mut(),
                wf.as_mut(),
                faer::ColMut::from_slice_mut(&mut a).as_diagonal_mut(),
            )
            .unwrap();
            // The kernels, column by column.
            let mut lk = l0.clone();
            let mut w = w0.clone();
            let mut v = b.clone();
            let mut alpha = 1.0;
            for j in 0..n {
                let col = &mut lk.col_as_slice_mut(j)[j..];
                let (d, below) = col.split_first_mut().unwrap();
                let piv = pivot(d, w[j], &mut alpha).unwrap();
                let vj = v[j] / *d;
                v[j] = vj;
                update_and_sub(below, &mut w[j + 1..], &mut v[j + 1..], piv, vj);
            }
            for j in 0..n {
                for i in j..n {
                    let (x, y) = (lk[(i, j)], lf[(i, j)]);
                    if has_fma() {
                        assert_eq!(x.to_bits(), y.to_bits(), "n {n} L[{i},{j}] {x} vs {y}");
                    } else {
                        assert!((x - y).abs() <= 1e-12 * (1.0 + y.abs()));
                    }
                }
            }
            // The substitution: L' v = b by rows (the dot-product form), independently.
            let mut u = vec![0.0; n];
            for i in 0..n {
                let s: f64 = (0..i).map(|j| lf[(i, j)] * u[j]).sum();
                u[i] = (b[i] - s) / lf[(i, i)];
            }
            for i in 0..n {
                assert!(
                    (v[i] - u[i]).abs() <= 1e-9 * (1.0 + u[i].abs()),
                    "n {n} v[{i}] {} vs {}",
                    v[i],
                    u[i]
                );
            }
            // And L' L'^T = L L^T + w w^T.
            for i in 0..n {
                for j in 0..=i {
                    let lhs: f64 = (0..=j).map(|c| lf[(i, c)] * lf[(j, c)]).sum();
                    let rhs: f64 =
                        (0..=j).map(|c| l0[(i, c)] * l0[(j, c)]).sum::<f64>() + w0[i] * w0[j];
                    assert!((lhs - rhs).abs() <= 1e-10 * (1.0 + rhs.abs()));
                }
            }
        }
    }

    #[test]
    fn sub_scaled_subtracts_the_scaled_column() {
        let l = [1.0, -2.0, 0.5];
        let mut v = [10.0, 10.0, 10.0];
        sub_scaled(&l, 2.0, &mut v);
        assert_eq!(v, [8.0, 14.0, 9.0]);
    }

    #[test]
    fn a_pivot_that_is_not_positive_is_refused() {
        // L L^T + alpha w w^T with alpha = -1 and |w| > d: the downdate is not SPD.
        let (mut d, mut alpha) = (1.0, -1.0);
        assert!(pivot(&mut d, 2.0, &mut alpha).is_none());
        let (mut d, mut alpha) = (1.0, 1.0);
        assert!(pivot(&mut d, f64::NAN, &mut alpha).is_none());
    }
}
