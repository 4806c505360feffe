//! ELU with alpha 1: `x` for `x > 0`, else `exp(x) - 1` (through `libm::expm1f`, accurate
//! near zero where `exp(x) - 1` would cancel).
//!
//! Like PyTorch, a NaN input stays NaN and the branch is `x <= 0 ? expm1(x) : x`.

/// ELU of one value.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 { x } else { libm::expm1f(x) }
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
    use proptest::prelude::*;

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
        let mut v = [1.0, -1.0, 0.5];
        elu_in_place(&mut v);
        assert_eq!(v, [1.0, elu(-1.0), 0.5]);
    }

    proptest! {
        /// Against exp(x) - 1 in f64, rounded: within 2 ulp of f32 on [-20, 0].
        #[test]
        fn elu_matches_f64_reference(x in -20.0f32..0.0) {
            let want = ((x as f64).exp_m1()) as f32;
            let got = elu(x);
            prop_assert!((got - want).abs() <= 2.0 * f32::EPSILON * want.abs().max(f32::MIN_POSITIVE));
        }

        #[test]
        fn elu_is_identity_on_positives(x in 1e-30f32..1e30) {
            prop_assert_eq!(elu(x), x);
        }
    }
}
