//! ELU with alpha 1: `x` for `x > 0`, else `exp(x) - 1`.
//!
//! The negative branch is a branch-free `expm1` (below), not `libm::expm1f`: the libm call
//! is scalar and branchy, and with about 100,000 ELUs per NCSNv2 forward it took 30 % of the
//! time; this one vectorises with the loop around it. Accuracy: checked against `exp_m1` in
//! f64 for every one of the 1,106,771,969 f32 values in [-31, 0], the largest error is
//! 0.90 ulp (libm's `expm1f`: 0.77 ulp; PyTorch's vectorised CPU ELU uses Sleef's
//! `expm1f_u10`, 1.0 ulp). The unit test repeats the check on a stride of that range.
//!
//! Like PyTorch, a NaN input stays NaN and the branch is `x <= 0 ? expm1(x) : x`.

use super::mul_add;

/// log2(e).
const LOG2E: f32 = core::f32::consts::LOG2_E;
/// ln 2 split for Cody-Waite reduction: `LN2_HI` has 9 trailing zero bits, so `k * LN2_HI`
/// is exact for the |k| <= 44 used here (fdlibm's `expf` constants).
const LN2_HI: f32 = f32::from_bits(0x3f31_7200);
/// ln 2 - `LN2_HI`.
const LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
/// 1.5 * 2^23: adding then subtracting it rounds an f32 of magnitude below 2^22 to the
/// nearest integer (ties to even) in IEEE arithmetic.
const ROUND: f32 = 12_582_912.0;

/// `exp(x) - 1` for `x <= 0` (and NaN), without branches; any input gives some value
/// (positive ones that of 0) and never overflows.
///
/// `x = k ln2 + r` with `k = round(x / ln2)`, `|r| <= ln2 / 2`; `expm1(r)` from its Taylor
/// series to degree 7 (the remainder is below 1.4e-8 relative there, under half an ulp);
/// then `expm1(x) = 2^k expm1(r) + (2^k - 1)`, where `2^k - 1` is exact, so near zero
/// (`k = 0`) the result is `expm1(r)` itself with full relative accuracy. Inputs below -30
/// are clamped (`exp(-30) < ulp(1) / 2`, so the result is -1 either way) to keep `2^k`
/// normal.
#[inline(always)]
fn expm1_nonpositive(x: f32) -> f32 {
    // Clamped to [-30, 0] (the positive side is computed, then discarded, by `elu`); a NaN
    // fails both comparisons and passes through.
    expm1_clamped(x.clamp(-30.0, 0.0))
}

/// [`expm1_nonpositive`] of `xc` in [-30, 0] (or NaN), clamped by the caller.
#[inline(always)]
fn expm1_clamped(xc: f32) -> f32 {
    expm1_clamped_with::<false>(xc)
}

/// [`expm1_clamped`], its multiply-adds fused when `FUSED` (then not bit-exact, and only
/// fast where the FMA instruction is enabled).
#[inline(always)]
fn expm1_clamped_with<const FUSED: bool>(xc: f32) -> f32 {
    // t holds k in its low mantissa bits (its ulp is 1): kf = k as a float, and the bits
    // give 2^k with integer operations only (a float-to-int `as` cast would not vectorise:
    // its saturation is scalar code).
    let t = mul_add::<FUSED>(xc, LOG2E, ROUND);
    let kf = t - ROUND;
    let r = (xc - kf * LN2_HI) - kf * LN2_LO;
    let q = mul_add::<FUSED>(r, 1.0 / 5040.0, 1.0 / 720.0);
    let q = mul_add::<FUSED>(r, q, 1.0 / 120.0);
    let q = mul_add::<FUSED>(r, q, 1.0 / 24.0);
    let q = mul_add::<FUSED>(r, q, 1.0 / 6.0);
    let q = mul_add::<FUSED>(r, q, 1.0 / 2.0);
    let p = mul_add::<FUSED>(r * r, q, r);
    // k in [-44, 0]: the biased exponent k + 127 in [83, 127]. (For a NaN input the bits are
    // arbitrary, but p is NaN and so is the result.)
    let biased = t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127);
    let two_k = f32::from_bits(biased << 23);
    mul_add::<FUSED>(two_k, p, two_k - 1.0)
}

/// ELU with both sides computed and selected, the exponential's multiply-adds fused when
/// `FUSED` (for the batched host engine; `false` is [`elu`] off 32-bit Arm).
#[inline(always)]
#[cfg_attr(not(feature = "host-simd"), allow(dead_code))]
pub(crate) fn elu_with<const FUSED: bool>(x: f32) -> f32 {
    let e = expm1_clamped_with::<FUSED>(x.clamp(-30.0, 0.0));
    if x > 0.0 { x } else { e }
}

/// ELU of one value: with a branch on 32-bit Arm (a scalar core pays for what it computes,
/// so the positive half skips the exponential), both sides computed and selected elsewhere
/// (so that loops vectorise); the same result.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if cfg!(target_arch = "arm") {
        elu_branching(x)
    } else {
        elu_select(x)
    }
}

/// ELU with both sides computed, then selected: no branch, so loops over slices vectorise.
#[inline(always)]
fn elu_select(x: f32) -> f32 {
    let e = expm1_nonpositive(x);
    if x > 0.0 { x } else { e }
}

/// ELU with a branch: a scalar core pays for what it computes, so the positive half of the
/// inputs skips the exponential. On that branch `x <= 0` or NaN, so the clamp is only its
/// lower bound (a NaN fails the comparison and passes through, as through `clamp`).
#[inline(always)]
fn elu_branching(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        expm1_clamped(if x < -30.0 { -30.0 } else { x })
    }
}

/// ELU of every value of `x`, in place.
pub fn elu_in_place(x: &mut [f32]) {
    for v in x {
        *v = elu(*v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two forms of ELU give the same bits (a stride through all f32 values, NaNs
    /// and infinities included).
    #[test]
    fn branching_and_select_forms_agree() {
        for bits in (0..=u32::MAX).step_by(4099) {
            let x = f32::from_bits(bits);
            assert_eq!(elu_branching(x).to_bits(), elu_select(x).to_bits(), "{x:e}");
        }
    }
    use proptest::prelude::*;

    /// The error of `got` against `want` in units of the last place of `want` rounded to f32.
    fn ulps(got: f32, want: f64) -> f64 {
        let w = (want as f32).abs();
        let ulp = (f32::from_bits(w.to_bits() + 1) - w) as f64;
        (got as f64 - want).abs() / ulp
    }

    #[test]
    fn elu_by_hand() {
        assert_eq!(elu(2.5), 2.5);
        assert_eq!(elu(0.0), 0.0);
        assert!((elu(-1.0) - (-0.632_120_56)).abs() < 1e-7);
        assert_eq!(elu(-100.0), -1.0);
        // Near zero expm1 keeps full relative accuracy: -1e-8 maps to itself.
        assert_eq!(elu(-1e-8), -1e-8);
        assert!(elu(f32::NAN).is_nan());
        assert_eq!(elu(f32::NEG_INFINITY), -1.0);
        assert_eq!(elu(f32::INFINITY), f32::INFINITY);
        let mut v = [1.0, -1.0, 0.5];
        elu_in_place(&mut v);
        assert_eq!(v, [1.0, elu(-1.0), 0.5]);
    }

    /// Every 61st f32 in [-31, 0] (18 million values, all exponents): within 0.9 ulp of
    /// `exp_m1` in f64 (the exhaustive sweep of the module docs found 0.899 at worst).
    #[test]
    fn expm1_is_within_an_ulp_on_a_dense_sweep() {
        let (mut bits, end) = ((-0.0f32).to_bits(), (-31.0f32).to_bits());
        let mut worst = 0.0f64;
        while bits <= end {
            let x = f32::from_bits(bits);
            worst = worst.max(ulps(elu(x), (x as f64).exp_m1()));
            bits += 61;
        }
        assert!(worst <= 0.9, "worst {worst} ulp");
        assert!(worst > 0.3, "the sweep reached the hard cases ({worst})");
    }

    proptest! {
        #[test]
        fn elu_matches_f64_reference(x in -40.0f32..0.0) {
            prop_assert!(ulps(elu(x), (x as f64).exp_m1()) <= 0.9);
        }

        #[test]
        fn elu_is_identity_on_positives(x in 1e-30f32..1e30) {
            prop_assert_eq!(elu(x), x);
        }
    }
}
