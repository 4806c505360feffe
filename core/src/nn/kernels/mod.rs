//! The kernels of NCSNv2, on caller-supplied CHW buffers of one sample.
//!
//! - [`conv`]: 3 x 3 convolution with dilation and "same" zero padding, 1 x 1 convolution,
//!   each with or without bias; fused forms that add into the output or mean-pool it.
//! - [`pad`]: the horizontally zero-padded row layout the convolutions read, written by
//!   [`pad::pad_map`] with an element-wise map (ELU, InstanceNorm++ then ELU, `2x - 1`) fused in.
//! - [`pool`]: 2 x 2 mean pooling and 5 x 5 max pooling (stride 1, padding 2 as -inf).
//! - [`upsample`]: bilinear resizing with `align_corners = true`.
//! - [`elu`](mod@elu): ELU with alpha 1.
//! - [`norm`]: InstanceNorm++, as per-channel affine coefficients.
//!
//! Shapes are checked at entry (a few comparisons per call, never per element); an unusable
//! shape or a buffer of the wrong length returns an [`NnError`](super::NnError).
//!
//! Internal to the crate: the network ([`super::Ncsnv2`]) is the public way in. The plain
//! (unfused) kernels are kept as the references the fused forms are tested against, so
//! outside the tests some of them are unused.
#![cfg_attr(not(test), allow(dead_code, unused_imports))]

pub mod conv;
pub mod elu;
pub mod norm;
pub mod pad;
pub mod pool;
pub mod upsample;

pub use conv::Taps;
pub use elu::{elu, elu_in_place};
pub use norm::instance_norm_plus;
pub use pool::{max_pool5x5, mean_pool2x2};

/// `a * b + c`, rounded once (`FUSED`, for code compiled with an FMA instruction: the
/// batched host kernels) or twice (the bit-exact path: every target computes the same
/// bits).
#[inline(always)]
pub(crate) fn mul_add<const FUSED: bool>(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(feature = "host-simd")]
    if FUSED {
        return a.mul_add(b, c);
    }
    a * b + c
}

/// How a kernel stores its result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Store {
    /// `out = result`.
    Write,
    /// `out += result` (a residual or multi-scale sum, without a temporary).
    Add,
}

impl Store {
    /// Stores `v` into `dst` by this mode.
    #[inline(always)]
    pub(crate) fn put(self, dst: &mut f32, v: f32) {
        match self {
            Store::Write => *dst = v,
            Store::Add => *dst += v,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    /// A tiny deterministic generator for test data (Knuth's MMIX LCG), uniform in [-1, 1).
    pub(crate) struct Lcg(pub u64);

    impl Lcg {
        pub(crate) fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }
}
