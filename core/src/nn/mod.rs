//! Neural-network inference without an allocator: the kernels of NCSNv2 and its forward pass.
//!
//! Every tensor is one sample (batch 1) in CHW layout: channel-major, then rows, then
//! columns, as a plain `&[f32]` of `c * h * w` values described by a [`Shape`]. All
//! arithmetic is f32. Weights are any [`Weight`] element type (f32, or IEEE binary16
//! [`half::f16`] widened to f32 as it is used), so one flat weights file can carry either.
//!
//! - `kernels` (internal): convolutions (3 x 3 with dilation, 1 x 1), 2 x 2 mean pooling, 5 x 5 max
//!   pooling, bilinear upsampling with aligned corners, ELU and InstanceNorm++, each on
//!   caller-supplied buffers, with the fused forms the network uses.
//! - [`ncsnv2`]: the NCSNv2 score network (ermongroup/ncsnv2) built from those kernels,
//!   reading its tensors once from a [`WeightsView`](crate::weights::WeightsView) and running
//!   in a caller-supplied scratch buffer of exactly [`Ncsnv2::scratch_len`] f32 values.
//! - `host_simd` (feature `host-simd`, host builds only): the convolution kernel and the
//!   padded copy in front of it (ELU, InstanceNorm++) compiled for AVX2 and picked at run
//!   time, bit-identical to the portable code.
//! - `batch` (feature `host-simd`): the same network on 16 samples per pass, every value a
//!   vector across the batch, Winograd's F(4, 3) for the 3 x 3 convolutions; equal to the
//!   single-sample path to rounding, not bit for bit.
//! - The forward pass is written once, over the engine trait of `engine.rs`, which both the
//!   single-sample and the batched kernels implement.
//!
//! Nothing here allocates or panics: every public function checks its buffer lengths and
//! shapes first and returns an [`NnError`]. The only `unsafe` is behind `host-simd`: the two
//! calls of AVX2 code of the single-sample path and the batched kernels' calls of their
//! AVX-512 and AVX2 builds (each after the run-time check that makes it sound), and the
//! batched max pool's AVX loads and stores (of 16 values it owns). The firmware's build has
//! none.

#[cfg(feature = "host-simd")]
#[doc(hidden)]
pub mod batch;
mod engine;
#[cfg(feature = "host-simd")]
#[doc(hidden)]
pub mod host_simd;
pub(crate) mod kernels;
pub mod ncsnv2;
mod resolved;

pub use ncsnv2::Ncsnv2;

/// The shape of one sample's tensor in CHW layout: `c` channels of `h` rows of `w` columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Shape {
    /// Channels.
    pub c: usize,
    /// Rows (height).
    pub h: usize,
    /// Columns (width).
    pub w: usize,
}

impl Shape {
    /// `c` channels of `h x w`.
    pub const fn new(c: usize, h: usize, w: usize) -> Self {
        Shape { c, h, w }
    }

    /// The number of values, `c * h * w`, or `None` when it overflows `usize`.
    pub const fn checked_len(&self) -> Option<usize> {
        match self.c.checked_mul(self.h) {
            Some(ch) => ch.checked_mul(self.w),
            None => None,
        }
    }

    /// Whether any dimension is zero.
    pub const fn is_empty(&self) -> bool {
        self.c == 0 || self.h == 0 || self.w == 0
    }

    /// The number of values if the shape is non-empty and its size fits `usize`, else
    /// [`NnError::BadShape`] naming `what`.
    pub(crate) fn valid_len(&self, what: &'static str) -> Result<usize, NnError> {
        match self.checked_len() {
            Some(n) if !self.is_empty() => Ok(n),
            _ => Err(NnError::BadShape { what }),
        }
    }
}

/// Why a kernel or the network could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum NnError {
    /// A buffer does not hold the number of values its shape needs.
    Length {
        /// Which buffer.
        what: &'static str,
        /// The values it must hold.
        expected: usize,
        /// The values it holds.
        got: usize,
    },
    /// The scratch buffer is shorter than the operation needs.
    ScratchTooSmall {
        /// The f32 values needed.
        needed: usize,
        /// The f32 values supplied.
        got: usize,
    },
    /// A shape or parameter is unusable: a zero dimension, a size that overflows, an odd size
    /// where pooling halves it, or a dilation of zero.
    BadShape {
        /// Which argument.
        what: &'static str,
    },
    /// A tensor the network needs is not in the weights file.
    MissingTensor {
        /// The tensor's name (PyTorch `state_dict` naming).
        name: &'static str,
    },
    /// A tensor of the weights file has another shape than the header's `ngf` implies.
    TensorShape {
        /// The tensor's name.
        name: &'static str,
    },
    /// The header describes a network this code cannot run: `ngf < 2` (InstanceNorm++ then
    /// divides by zero across channels), an odd or zero node count, or sizes that overflow.
    UnsupportedNetwork {
        /// Filters of the first layer.
        ngf: usize,
        /// Nodes (image columns).
        nodes: usize,
    },
    /// `sigma` is zero, negative, NaN or infinite.
    BadSigma,
}

impl core::fmt::Display for NnError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NnError::Length { what, expected, got } => {
                write!(f, "nn: {what} holds {got} values, expected {expected}")
            }
            NnError::ScratchTooSmall { needed, got } => {
                write!(f, "nn: scratch holds {got} f32 values, needs {needed}")
            }
            NnError::BadShape { what } => write!(f, "nn: unusable shape or parameter: {what}"),
            NnError::MissingTensor { name } => write!(f, "nn: weights lack tensor {name}"),
            NnError::TensorShape { name } => {
                write!(f, "nn: tensor {name} has the wrong shape for the header's ngf")
            }
            NnError::UnsupportedNetwork { ngf, nodes } => write!(
                f,
                "nn: cannot run NCSNv2 with ngf {ngf} and {nodes} nodes (need ngf >= 2, even nodes)"
            ),
            NnError::BadSigma => f.write_str("nn: sigma must be positive and finite"),
        }
    }
}

impl core::error::Error for NnError {}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for half::f16 {}
}

/// A weight element type: f32, or IEEE binary16 ([`half::f16`]) widened exactly to f32 when
/// used. Sealed: the kernels are written for these two.
pub trait Weight: Copy + sealed::Sealed {
    /// The value as f32 (exact for both types).
    fn widen(self) -> f32;
}

impl Weight for f32 {
    #[inline(always)]
    fn widen(self) -> f32 {
        self
    }
}

impl Weight for half::f16 {
    #[inline(always)]
    fn widen(self) -> f32 {
        f16_bits_to_f32(self.to_bits())
    }
}

/// The exact f32 value of IEEE binary16 `bits`.
///
/// On 32-bit Arm (the firmware's scalar core) a normal half, the common case, takes a
/// branch to its own few instructions; every other class, and every value on other targets,
/// goes through [`f16_bits_to_f32_branch_free`]. Both give the same bits.
#[inline(always)]
pub(crate) fn f16_bits_to_f32(bits: u16) -> f32 {
    if cfg!(target_arch = "arm")
        && let Some(v) = f16_normal_bits_to_f32(bits)
    {
        return v;
    }
    f16_bits_to_f32_branch_free(bits)
}

/// The f32 value of binary16 `bits` if it is a normal number (exponent field 1 to 30):
/// exponent and mantissa moved into f32 position and rebiased by `127 - 15 = 112`.
#[inline(always)]
fn f16_normal_bits_to_f32(bits: u16) -> Option<f32> {
    // Sign-extended, so that shifted left by 13 the sign lands in bit 31 (bits 28 to 30,
    // copies of it, are cleared before the rebias is added to the exponent field).
    let h = bits as i16 as i32 as u32;
    let e = (h >> 10) & 0x1f;
    (e.wrapping_sub(1) < 30).then(|| f32::from_bits(((h << 13) & 0x8fff_ffff) + (112 << 23)))
}

/// The exact f32 value of IEEE binary16 `bits`, without branches (so loops of it vectorise;
/// `half`'s portable conversion branches on the exponent class).
///
/// Normal halves move their exponent and mantissa into f32 position and rebias by
/// `127 - 15 = 112`; subnormal ones (exponent 0) are `mantissa * 2^-24`, an exact integer
/// conversion and scaling (no f32 subnormals are involved, so flush-to-zero modes cannot
/// change it); infinities and NaNs keep their mantissa under an all-ones exponent, NaNs made
/// quiet. The sign is OR-ed back last. Checked against `half` for all 65,536 values.
#[inline(always)]
fn f16_bits_to_f32_branch_free(bits: u16) -> f32 {
    let h = u32::from(bits);
    let sign = (h & 0x8000) << 16;
    let em = h & 0x7fff;
    let normal = f32::from_bits((em << 13) + (112 << 23));
    let subnormal = em as f32 * f32::from_bits(0x3380_0000); // 2^-24
    // A NaN comes out quiet (bit 22 set), as from IEEE conversion and `half`.
    let quiet = u32::from(em > 0x7c00) << 22;
    let special = f32::from_bits((em << 13) | 0x7f80_0000 | quiet);
    let magnitude = if em < 0x0400 {
        subnormal
    } else if em < 0x7c00 {
        normal
    } else {
        special
    };
    f32::from_bits(magnitude.to_bits() | sign)
}

/// A vector of per-channel parameters (a bias, InstanceNorm++'s alpha, gamma, beta) in either
/// weight type, read one value at a time: these loops run once per channel, not per pixel,
/// so the dtype dispatch inside [`Params::at`] costs nothing measurable and lets a file mix
/// dtypes between tensors.
pub(crate) trait Params: Copy {
    /// The number of values.
    fn count(&self) -> usize;
    /// Value `i` widened to f32; `i < count()` (checked by the callers' length validation).
    fn at(&self, i: usize) -> f32;
}

impl<T: Weight> Params for &[T] {
    fn count(&self) -> usize {
        self.len()
    }
    #[inline]
    fn at(&self, i: usize) -> f32 {
        self[i].widen()
    }
}

impl Params for crate::weights::TensorData<'_> {
    fn count(&self) -> usize {
        match self {
            crate::weights::TensorData::F32(d) => d.len(),
            crate::weights::TensorData::F16(d) => d.len(),
        }
    }
    #[inline]
    fn at(&self, i: usize) -> f32 {
        match self {
            crate::weights::TensorData::F32(d) => d[i],
            crate::weights::TensorData::F16(d) => d[i].to_f32(),
        }
    }
}

/// `Ok(())` if `buf` holds exactly `expected` values, else [`NnError::Length`].
pub(crate) fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), NnError> {
    if got == expected {
        Ok(())
    } else {
        Err(NnError::Length { what, expected, got })
    }
}

/// `Ok(())` if the scratch holds at least `needed` values.
pub(crate) fn check_scratch(got: usize, needed: usize) -> Result<(), NnError> {
    if got >= needed {
        Ok(())
    } else {
        Err(NnError::ScratchTooSmall { needed, got })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every one of the 65,536 binary16 values widens to what `half` says (NaNs bit for bit),
    /// by the branch-free form and, where it applies, by the normal-number path of Arm.
    #[test]
    fn f16_widening_is_exact_for_every_value() {
        let mut normal = 0;
        for bits in 0..=u16::MAX {
            let want = half::f16::from_bits(bits).to_f32();
            let got = f16_bits_to_f32(bits);
            assert_eq!(got.to_bits(), want.to_bits(), "bits {bits:#06x}");
            let got = f16_bits_to_f32_branch_free(bits);
            assert_eq!(got.to_bits(), want.to_bits(), "branch-free, bits {bits:#06x}");
            if let Some(got) = f16_normal_bits_to_f32(bits) {
                assert_eq!(got.to_bits(), want.to_bits(), "normal path, bits {bits:#06x}");
                normal += 1;
            }
        }
        // 30 exponents x 1,024 mantissas x 2 signs.
        assert_eq!(normal, 30 * 1024 * 2);
    }
}
