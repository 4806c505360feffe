//! InstanceNorm++ (`InstanceNorm2dPlus` of ermongroup/ncsnv2 with bias), for one sample.
//!
//! With channel maps `x_c` of `N = h w` values, spatial mean `mu_c` and biased spatial
//! variance `s_c^2`:
//!
//! ```text
//!   h_c   = (x_c - mu_c) / sqrt(s_c^2 + 1e-5)
//!   m_c   = (mu_c - mean_c(mu)) / sqrt(var_c(mu) + 1e-5)     (variance over channels, unbiased)
//!   out_c = gamma_c (h_c + alpha_c m_c) + beta_c
//! ```
//!
//! It is an affine map per channel, `out = x * a_c + b_c` with `a_c = gamma_c / sqrt(s_c^2 +
//! 1e-5)` and `b_c = (beta_c - mu_c a_c) + m_c (gamma_c alpha_c)` (the first bracket is how
//! PyTorch's CPU `instance_norm` applies itself; the second term is the host model's shift).
//! [`instance_norm_plus_coefficients`] computes `a` and `b` in two passes over the data for
//! the mean (a sum and its correction) and one for the variance (of the deviations, so no
//! cancellation), and the network applies them while copying into the next convolution's
//! padded input, fused with the ELU that follows.
//!
//! Sums run in f32 over 8 interleaved partial sums (vectorisable, and an error growing like
//! `N / 8` rather than `N` for a sequential sum). One channel has no unbiased variance: like
//! PyTorch, `C = 1` gives NaN.

use super::super::{NnError, Params, Shape, Weight, check_len, check_scratch};
// The variance floor of both variances (the `1e-5` above), defined with the architecture.
use crate::arch::NORM_EPS_F32;

/// Writes the per-channel affine coefficients of InstanceNorm++ of `x` (`shape`) into
/// `coeffs`: `coeffs[c] = a_c`, `coeffs[C + c] = b_c` (so at least `2 C` values).
///
/// `alpha`, `gamma`, `beta`: `[C]`.
pub fn instance_norm_plus_coefficients<T: Weight>(
    x: &[f32],
    shape: Shape,
    alpha: &[T],
    gamma: &[T],
    beta: &[T],
    coeffs: &mut [f32],
) -> Result<(), NnError> {
    coefficients(x, shape, alpha, gamma, beta, coeffs)
}

/// [`instance_norm_plus_coefficients`] for parameters of any [`Params`] type.
pub(crate) fn coefficients<V: Params>(
    x: &[f32],
    shape: Shape,
    alpha: V,
    gamma: V,
    beta: V,
    coeffs: &mut [f32],
) -> Result<(), NnError> {
    let len = shape.valid_len("instance norm input")?;
    check_len("instance norm input", x.len(), len)?;
    let c = shape.c;
    check_len("instance norm alpha", alpha.count(), c)?;
    check_len("instance norm gamma", gamma.count(), c)?;
    check_len("instance norm beta", beta.count(), c)?;
    check_scratch(coeffs.len(), 2 * c)?;
    let n = shape.h * shape.w;
    let n_f = n as f32;
    let (mean, var) = coeffs[..2 * c].split_at_mut(c);
    for ((plane, m), v) in x.chunks_exact(n).zip(mean.iter_mut()).zip(var.iter_mut()) {
        // The sum's rounding error, refined away by a second pass over the deviations (which
        // are small, so their sum is accurate): the mean comes out to about an ulp, as from
        // PyTorch's double accumulator.
        let mu0 = sum8(plane, |p| p) / n_f;
        let mu = mu0 + sum8(plane, |p| p - mu0) / n_f;
        *m = mu;
        *v = sum8(plane, |p| (p - mu) * (p - mu)) / n_f;
    }
    let mm = sum8(mean, |m| m) / c as f32;
    let vm = sum8(mean, |m| (m - mm) * (m - mm)) / (c as f32 - 1.0);
    let denom = libm::sqrtf(vm + NORM_EPS_F32);
    for (k, (m_k, v_k)) in mean.iter_mut().zip(var.iter_mut()).enumerate() {
        let mu = *m_k;
        let g = gamma.at(k);
        let a = g * (1.0 / libm::sqrtf(*v_k + NORM_EPS_F32));
        let standardised = (mu - mm) / denom;
        *m_k = a;
        *v_k = (beta.at(k) - mu * a) + standardised * (g * alpha.at(k));
    }
    Ok(())
}

/// InstanceNorm++ of `x` (`shape`) into `out` (same shape). `coeffs`: scratch of `2 C`
/// values (left holding the coefficients).
#[allow(clippy::too_many_arguments)] // the layer's three parameter vectors plus buffers
pub fn instance_norm_plus<T: Weight>(
    x: &[f32],
    shape: Shape,
    alpha: &[T],
    gamma: &[T],
    beta: &[T],
    coeffs: &mut [f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    instance_norm_plus_coefficients(x, shape, alpha, gamma, beta, coeffs)?;
    check_len("instance norm output", out.len(), x.len())?;
    let n = shape.h * shape.w;
    let (a, b) = coeffs[..2 * shape.c].split_at(shape.c);
    for (((src, dst), &a), &b) in x.chunks_exact(n).zip(out.chunks_exact_mut(n)).zip(a).zip(b) {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = v * a + b;
        }
    }
    Ok(())
}

/// Sum of `f(v)` over `values` in 8 interleaved partial sums (value `i` into sum `i % 8`),
/// combined pairwise.
#[inline]
pub(crate) fn sum8(values: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = values.chunks_exact(8);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(v);
        }
    }
    for (a, &v) in acc.iter_mut().zip(rest) {
        *a += f(v);
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    /// The reference formula in f64, `x` as `[c][hw]` (the tch model's test, same numbers).
    fn by_hand(x: &[f32], s: Shape, alpha: &[f32], gamma: &[f32], beta: &[f32]) -> Vec<f64> {
        let n = s.h * s.w;
        let planes: Vec<&[f32]> = x.chunks(n).collect();
        let mu: Vec<f64> = planes
            .iter()
            .map(|p| p.iter().map(|&v| v as f64).sum::<f64>() / n as f64)
            .collect();
        let mu_mean = mu.iter().sum::<f64>() / s.c as f64;
        let mu_var = mu.iter().map(|m| (m - mu_mean).powi(2)).sum::<f64>() / (s.c as f64 - 1.0);
        let mut out = Vec::new();
        for (k, p) in planes.iter().enumerate() {
            let var = p.iter().map(|&v| (v as f64 - mu[k]).powi(2)).sum::<f64>() / n as f64;
            let m = (mu[k] - mu_mean) / (mu_var + 1e-5).sqrt();
            for &v in p.iter() {
                let h = (v as f64 - mu[k]) / (var + 1e-5).sqrt();
                out.push(gamma[k] as f64 * (h + alpha[k] as f64 * m) + beta[k] as f64);
            }
        }
        out
    }

    #[test]
    fn instance_norm_plus_by_hand() {
        // C = 3, 2 x 2 (sample 0 of the host model's test).
        let x = [1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 0.0, 2.5, 10.0, 10.0, 11.0, 9.0];
        let alpha = [0.9, 1.1, 1.0];
        let gamma = [1.2, 0.8, 1.05];
        let beta = [0.1, -0.2, 0.3];
        let s = Shape::new(3, 2, 2);
        let mut coeffs = [0.0; 6];
        let mut out = [0.0; 12];
        instance_norm_plus(&x, s, &alpha, &gamma, &beta, &mut coeffs, &mut out).unwrap();
        // Worked on paper: channel 0 = [1, 2, 3, 4]: mu 2.5, var 1.25; channel means
        // [2.5, 0.5, 10] have mean 13/3 and unbiased variance 301/12.
        let h = -1.5 / (1.25f64 + 1e-5).sqrt();
        let m0 = (2.5 - 13.0 / 3.0) / (301.0f64 / 12.0 + 1e-5).sqrt();
        let want0 = 1.2 * (h + 0.9 * m0) + 0.1;
        assert!((out[0] as f64 - want0).abs() < 1e-6, "{} vs {want0}", out[0]);
        for (g, w) in out.iter().zip(by_hand(&x, s, &alpha, &gamma, &beta)) {
            assert!((*g as f64 - w).abs() < 1e-6, "{g} vs {w}");
        }
        // A single channel has no unbiased variance: NaN, as in PyTorch.
        let mut out1 = [0.0; 4];
        instance_norm_plus(
            &x[..4],
            Shape::new(1, 2, 2),
            &[1.0],
            &[1.0],
            &[0.0],
            &mut coeffs,
            &mut out1,
        )
        .unwrap();
        assert!(out1.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn bad_lengths_are_errors() {
        let x = [0.0; 8];
        let s = Shape::new(2, 2, 2);
        let p = [1.0f32; 2];
        let mut coeffs = [0.0; 4];
        let mut out = [0.0; 8];
        assert!(matches!(
            instance_norm_plus(&x, s, &p[..1], &p, &p, &mut coeffs, &mut out),
            Err(NnError::Length {
                what: "instance norm alpha",
                ..
            })
        ));
        assert!(matches!(
            instance_norm_plus(&x, s, &p, &p, &p, &mut coeffs[..3], &mut out),
            Err(NnError::ScratchTooSmall { needed: 4, got: 3 })
        ));
        assert!(matches!(
            instance_norm_plus(&x, s, &p, &p, &p, &mut coeffs, &mut out[..7]),
            Err(NnError::Length { .. })
        ));
    }

    proptest! {
        #[test]
        fn instance_norm_plus_matches_the_formula(
            c in 2usize..20, h in 1usize..7, w in 1usize..70, seed in any::<u64>(),
            offset in -5.0f32..5.0, spread in 0.01f32..10.0,
        ) {
            let s = Shape::new(c, h, w);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..c * h * w).map(|_| offset + spread * r.next()).collect();
            let alpha: Vec<f32> = (0..c).map(|_| 1.0 + 0.1 * r.next()).collect();
            let gamma: Vec<f32> = (0..c).map(|_| 1.0 + 0.1 * r.next()).collect();
            let beta: Vec<f32> = (0..c).map(|_| 0.1 * r.next()).collect();
            let mut coeffs = vec![0.0; 2 * c];
            let mut out = vec![0.0; x.len()];
            instance_norm_plus(&x, s, &alpha, &gamma, &beta, &mut coeffs, &mut out).unwrap();
            let want = by_hand(&x, s, &alpha, &gamma, &beta);
            // Rounding x - mu in f32 costs about an ulp of |x|, amplified by 1/std; the
            // channel means are then standardised across channels, which amplifies an ulp of
            // |mu| by 1/std(mu). The tolerance scales with both conditionings (PyTorch's float
            // result has the same sensitivity).
            let n = h * w;
            let means: Vec<f64> =
                x.chunks(n).map(|p| p.iter().map(|&v| v as f64).sum::<f64>() / n as f64).collect();
            let mm = means.iter().sum::<f64>() / c as f64;
            let sd_means =
                (means.iter().map(|m| (m - mm).powi(2)).sum::<f64>() / (c as f64 - 1.0) + 1e-5).sqrt();
            let big_mean = means.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let cross = 8.0 * f32::EPSILON as f64 * big_mean / sd_means * 1.3;
            for (k, (g, wv)) in out.chunks(n).zip(want.chunks(n)).enumerate() {
                let p = &x[k * n..][..n];
                let mu = p.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
                let sd = (p.iter().map(|&v| (v as f64 - mu).powi(2)).sum::<f64>() / n as f64 + 1e-5).sqrt();
                let big = p.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()));
                let tol = 1e-5 * (1.0 + wv.iter().fold(0.0f64, |m, v| m.max(v.abs())))
                    + 8.0 * f32::EPSILON as f64 * big / sd * 1.2
                    + cross;
                for (gv, w) in g.iter().zip(wv) {
                    prop_assert!((*gv as f64 - w).abs() <= tol, "{} vs {} (tol {})", gv, w, tol);
                }
            }
        }
    }
}
