//! Lagged products of a block of samples, Σ_i a(i)·b(i − τ) for τ = 0 … L−1: the kernel of the
//! Gram route ([`crate::gram`]) and of the residual tests ([`crate::validate::ResidualSums`]).
//!
//! The block's samples of b are preceded by the H ≥ L − 1 samples before them (zeros at the
//! start of an experiment), so that a block needs nothing else and blocks can go to different
//! threads. Four lags per sweep over the block (a is loaded once for four products) with eight
//! partial sums each, so that the loop vectorizes; it is compiled for AVX2 + FMA as well and
//! chosen at run time when the CPU has them (as in [`crate::qrupdate`]). The fused multiply–add
//! gives the same result on both paths.

/// out[τ] += Σ_{i < n} a[i]·b[h + i − τ] for τ = 0 … out.len() − 1, with n = a.len(),
/// b.len() ≥ h + n and out.len() ≤ h + 1.
pub(crate) fn add_lagged(a: &[f64], b: &[f64], h: usize, out: &mut [f64]) {
    assert!(
        out.len() <= h + 1 && b.len() >= h + a.len(),
        "lagged products out of range"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { add_lagged_avx2(a, b, h, out) };
            return;
        }
    }
    add_lagged_impl(a, b, h, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn add_lagged_avx2(a: &[f64], b: &[f64], h: usize, out: &mut [f64]) {
    let lags = out.len();
    let mut tau = 0;
    while tau < lags {
        let k = (lags - tau).min(4);
        // SAFETY: AVX2 + FMA are available (checked by the caller); the slices are in range
        // (asserted by `add_lagged`: at − j ≥ 0 and at − j + n ≤ b.len()).
        let s = unsafe { lags4_avx2(a, b, h - tau, k) };
        for (o, v) in out[tau..tau + k].iter_mut().zip(s) {
            *o += v;
        }
        tau += k;
    }
}

/// [`lags4`] with explicit 4-wide vectors: the same partial sums (lane i of the eight holds
/// the terms i mod 8), the same fused multiply–adds, the same final additions.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lags4_avx2(a: &[f64], b: &[f64], at: usize, k: usize) -> [f64; 4] {
    use std::arch::x86_64::*;
    let n = a.len();
    let off = |j: usize| if j < k { at - j } else { at };
    let (o0, o1, o2, o3) = (off(0), off(1), off(2), off(3));
    debug_assert!(at + n <= b.len());
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    let mut acc = [_mm256_setzero_pd(); 8];
    let mut i = 0;
    // SAFETY: i + 8 ≤ n, and every b index o_j + i + 7 < at + n ≤ b.len().
    unsafe {
        while i + 8 <= n {
            let (x0, x1) = (_mm256_loadu_pd(pa.add(i)), _mm256_loadu_pd(pa.add(i + 4)));
            for (j, o) in [o0, o1, o2, o3].into_iter().enumerate() {
                let y0 = _mm256_loadu_pd(pb.add(o + i));
                let y1 = _mm256_loadu_pd(pb.add(o + i + 4));
                acc[2 * j] = _mm256_fmadd_pd(x0, y0, acc[2 * j]);
                acc[2 * j + 1] = _mm256_fmadd_pd(x1, y1, acc[2 * j + 1]);
            }
            i += 8;
        }
    }
    let mut out = [0.0f64; 4];
    for (j, o) in out.iter_mut().enumerate() {
        let mut v = [0.0f64; 8];
        // SAFETY: v holds eight doubles.
        unsafe {
            _mm256_storeu_pd(v.as_mut_ptr(), acc[2 * j]);
            _mm256_storeu_pd(v.as_mut_ptr().add(4), acc[2 * j + 1]);
        }
        *o = ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
    }
    let bs = [&b[o0..o0 + n], &b[o1..o1 + n], &b[o2..o2 + n], &b[o3..o3 + n]];
    for i in n / 8 * 8..n {
        for (o, bj) in out.iter_mut().zip(&bs) {
            *o = a[i].mul_add(bj[i], *o);
        }
    }
    out
}

#[inline(always)]
fn add_lagged_impl(a: &[f64], b: &[f64], h: usize, out: &mut [f64]) {
    let lags = out.len();
    let mut tau = 0;
    while tau < lags {
        let k = (lags - tau).min(4);
        let s = lags4(a, b, h - tau, k);
        for (o, v) in out[tau..tau + k].iter_mut().zip(s) {
            *o += v;
        }
        tau += k;
    }
}

/// Σ_i a[i]·b[at − j + i] for j = 0 … k−1 (k ≤ 4; the other lanes repeat j = 0).
#[inline(always)]
fn lags4(a: &[f64], b: &[f64], at: usize, k: usize) -> [f64; 4] {
    let n = a.len();
    let lane = |j: usize| if j < k { &b[at - j..at - j + n] } else { &b[at..at + n] };
    let (b0, b1, b2, b3) = (lane(0), lane(1), lane(2), lane(3));
    let mut acc = [[0.0f64; 8]; 4];
    for ((((x, y0), y1), y2), y3) in a
        .chunks_exact(8)
        .zip(b0.chunks_exact(8))
        .zip(b1.chunks_exact(8))
        .zip(b2.chunks_exact(8))
        .zip(b3.chunks_exact(8))
    {
        for i in 0..8 {
            acc[0][i] = x[i].mul_add(y0[i], acc[0][i]);
            acc[1][i] = x[i].mul_add(y1[i], acc[1][i]);
            acc[2][i] = x[i].mul_add(y2[i], acc[2][i]);
            acc[3][i] = x[i].mul_add(y3[i], acc[3][i]);
        }
    }
    let mut out = [0.0f64; 4];
    for (o, v) in out.iter_mut().zip(&acc) {
        *o = ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
    }
    for i in n / 8 * 8..n {
        out[0] = a[i].mul_add(b0[i], out[0]);
        out[1] = a[i].mul_add(b1[i], out[1]);
        out[2] = a[i].mul_add(b2[i], out[2]);
        out[3] = a[i].mul_add(b3[i], out[3]);
    }
    out
}

#[cfg(test)]
mod tests {
    /// Against the plain double loop, for block lengths around the unrolling and all lag counts;
    /// the vector path gives exactly the portable one.
    #[test]
    fn equals_the_plain_sums() {
        let h = 9;
        for n in [0usize, 1, 7, 8, 9, 31, 100] {
            let b: Vec<f64> = (0..h + n).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.25).collect();
            let a: Vec<f64> = (0..n).map(|i| ((i * 13 % 7) as f64 - 3.0) * 0.5).collect();
            for lags in 0..=h + 1 {
                let mut out = vec![1.0; lags];
                super::add_lagged(&a, &b, h, &mut out);
                let mut portable = vec![1.0; lags];
                super::add_lagged_impl(&a, &b, h, &mut portable);
                assert_eq!(out, portable, "n {n}, lags {lags}");
                for (tau, o) in out.iter().enumerate() {
                    let want: f64 = 1.0 + (0..n).map(|i| a[i] * b[h + i - tau]).sum::<f64>();
                    assert!((o - want).abs() < 1e-12, "n {n}, lag {tau}: {o} vs {want}");
                }
            }
        }
    }
}
