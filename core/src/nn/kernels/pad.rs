//! The padded row layout that the convolutions read.
//!
//! A convolution's input is first copied into this layout: each row of `w` values gets
//! `halo` zeros on the left and, on the right, zeros up to a multiple of [`TILE`] columns
//! plus another `halo`:
//!
//! ```text
//!   | halo zeros | w values | zeros to round_up(w, TILE) | halo zeros |   (row_stride values)
//! ```
//!
//! so that every [`TILE`]-wide column tile of every tap reads in bounds with no per-element
//! border test. Rows above and below the image are not stored: the convolution skips taps on
//! them (they would multiply zeros). Copying costs one pass over the input, small beside the
//! `9 c_out` multiply-adds per input value, and lets the element-wise operation in front of
//! each convolution (ELU, InstanceNorm++ then ELU, `2x - 1`) run during the copy, leaving the
//! unnormalised input intact for the residual connection.

use super::super::{NnError, Shape, check_len};

/// Column tile of the convolution micro-kernel (f32 lanes kept in registers). Padded rows are
/// rounded up to a multiple of it.
pub const TILE: usize = 16;

/// The geometry of a padded copy of a CHW tensor: its [`Shape`] and the zero `halo` on each
/// side of each row (the convolution's reach, `dilation` for 3 x 3, 0 for 1 x 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PadLayout {
    shape: Shape,
    halo: usize,
    stride: usize,
    len: usize,
}

impl PadLayout {
    /// The layout for `shape` with `halo` zero columns each side, or `None` when the shape is
    /// empty or the sizes overflow `usize`.
    pub const fn new(shape: Shape, halo: usize) -> Option<Self> {
        if shape.is_empty() {
            return None;
        }
        let Some(stride) = row_stride(shape.w, halo) else {
            return None;
        };
        let Some(rows) = shape.c.checked_mul(shape.h) else {
            return None;
        };
        let Some(len) = rows.checked_mul(stride) else {
            return None;
        };
        Some(PadLayout {
            shape,
            halo,
            stride,
            len,
        })
    }

    /// The logical shape (without padding).
    pub const fn shape(&self) -> Shape {
        self.shape
    }

    /// Zero columns on each side.
    pub const fn halo(&self) -> usize {
        self.halo
    }

    /// Values per padded row: `round_up(w, TILE) + 2 halo`.
    pub const fn row_stride(&self) -> usize {
        self.stride
    }

    /// Values of the whole padded tensor: `c * h * row_stride`.
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Always false: a layout has at least one row of at least [`TILE`] values.
    #[allow(dead_code)] // the pair of `len`, for clippy's len_without_is_empty
    pub const fn is_empty(&self) -> bool {
        false
    }
}

/// `round_up(w, TILE) + 2 halo`, or `None` on overflow.
pub(crate) const fn row_stride(w: usize, halo: usize) -> Option<usize> {
    let Some(wt) = w.checked_next_multiple_of(TILE) else {
        return None;
    };
    let Some(h2) = halo.checked_mul(2) else {
        return None;
    };
    wt.checked_add(h2)
}

/// The element-wise map applied while padding: what sits between two layers of NCSNv2 in
/// front of a convolution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Map<'c> {
    /// `v` (a plain copy).
    Identity,
    /// `elu(v)`.
    Elu,
    /// `v * a + b` with the same `a`, `b` for every channel (`2x - 1`: `a = 2`, `b = -1`).
    Affine {
        /// Scale.
        a: f32,
        /// Shift.
        b: f32,
    },
    /// `elu(v * coeffs[c] + coeffs[C + c])` for channel `c`: InstanceNorm++ (coefficients from
    /// [`instance_norm_plus_coefficients`](super::norm::instance_norm_plus_coefficients))
    /// then ELU. `coeffs` holds at least `2 C` values.
    NormElu {
        /// `[a_0 .. a_{C-1}, b_0 .. b_{C-1}]`.
        coeffs: &'c [f32],
    },
}

/// Writes `map(x)` into the interior of `dst` laid out by `layout` and zeros in every
/// padding column, so `dst` needs no clearing beforehand.
///
/// `x` must hold `layout.shape()` values and `dst` at least `layout.len()`.
///
/// With the `host-simd` feature on an x86-64 CPU that has AVX2 (checked at run time) the
/// same code runs compiled for AVX2 (8 lanes instead of SSE2's 4: the ELU is a large part of
/// a host forward pass). Element-wise, multiplies and adds separate: the same bits.
pub fn pad_map(x: &[f32], layout: PadLayout, dst: &mut [f32], map: Map<'_>) -> Result<(), NnError> {
    #[cfg(all(feature = "host-simd", target_arch = "x86_64", not(target_feature = "avx2")))]
    #[allow(unsafe_code)] // host builds with `host-simd` only, as the convolution's fast path
    if crate::nn::host_simd::avx2_enabled() {
        // SAFETY: `pad_map_avx2` is `pad_map_lanes` compiled with
        // `#[target_feature(enable = "avx2")]`, sound to call exactly when the CPU supports
        // AVX2, which `avx2_enabled` has just checked at run time.
        return unsafe { pad_map_avx2(x, layout, dst, map) };
    }
    pad_map_lanes(x, layout, dst, map)
}

/// [`pad_map_lanes`] for AVX2 (inlined here, so compiled with the feature).
#[cfg(all(feature = "host-simd", target_arch = "x86_64", not(target_feature = "avx2")))]
#[target_feature(enable = "avx2")]
fn pad_map_avx2(x: &[f32], layout: PadLayout, dst: &mut [f32], map: Map<'_>) -> Result<(), NnError> {
    pad_map_lanes(x, layout, dst, map)
}

/// [`pad_map`]'s body, for whatever vector width the build or the caller's target feature
/// gives.
#[cfg_attr(feature = "host-simd", inline(always))]
fn pad_map_lanes(x: &[f32], layout: PadLayout, dst: &mut [f32], map: Map<'_>) -> Result<(), NnError> {
    let Shape { c, h, w } = layout.shape;
    check_len("padded input", x.len(), c * h * w)?;
    let got = dst.len();
    let dst = dst.get_mut(..layout.len).ok_or(NnError::ScratchTooSmall {
        needed: layout.len,
        got,
    })?;
    let coeffs = match map {
        Map::NormElu { coeffs } => {
            let got = coeffs.len();
            coeffs
                .get(..2 * c)
                .ok_or(NnError::ScratchTooSmall { needed: 2 * c, got })?
        }
        _ => &[],
    };
    let (halo, stride) = (layout.halo, layout.stride);
    for (ch, (src_plane, dst_plane)) in x.chunks_exact(h * w).zip(dst.chunks_exact_mut(h * stride)).enumerate() {
        // One match per channel, then a tight loop per row.
        let (a, b, elu) = match map {
            Map::Identity => (1.0, 0.0, false),
            Map::Elu => (1.0, 0.0, true),
            Map::Affine { a, b } => (a, b, false),
            Map::NormElu { .. } => (coeffs[ch], coeffs[c + ch], true),
        };
        for (src_row, dst_row) in src_plane.chunks_exact(w).zip(dst_plane.chunks_exact_mut(stride)) {
            // stride = round_up(w) + 2 halo >= halo + w: the splits are in bounds.
            let (left, rest) = dst_row.split_at_mut(halo);
            let (mid, right) = rest.split_at_mut(w);
            zero_halo(left);
            zero_halo(right);
            match (map, elu) {
                (Map::Identity, _) => mid.copy_from_slice(src_row),
                (Map::Elu, _) => {
                    for (d, &v) in mid.iter_mut().zip(src_row) {
                        *d = super::elu::elu(v);
                    }
                }
                (_, false) => {
                    for (d, &v) in mid.iter_mut().zip(src_row) {
                        *d = v * a + b;
                    }
                }
                (_, true) => {
                    for (d, &v) in mid.iter_mut().zip(src_row) {
                        *d = super::elu::elu(v * a + b);
                    }
                }
            }
        }
    }
    Ok(())
}

/// Zeroes a row's padding: a few values (the halo, up to the tile rounding), too few for a
/// call to `memset` to pay for itself on a small core. The zero passes through `black_box`
/// so that the compiler keeps this a plain loop instead of turning it back into that call.
#[inline(always)]
pub(crate) fn zero_halo(dst: &mut [f32]) {
    let zero = core::hint::black_box(0.0f32);
    for v in dst {
        *v = zero;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_rounds_rows_up_to_the_tile_plus_halo() {
        let l = PadLayout::new(Shape::new(2, 3, 5), 2).unwrap();
        assert_eq!(l.row_stride(), TILE + 4);
        assert_eq!(l.len(), 2 * 3 * (TILE + 4));
        let l = PadLayout::new(Shape::new(1, 1, TILE + 1), 0).unwrap();
        assert_eq!(l.row_stride(), 2 * TILE);
        assert!(PadLayout::new(Shape::new(0, 3, 5), 1).is_none());
        assert!(PadLayout::new(Shape::new(1, 1, usize::MAX), 1).is_none());
        assert!(PadLayout::new(Shape::new(usize::MAX, 2, 2), 1).is_none());
    }

    #[test]
    fn pad_map_writes_the_map_inside_and_zeros_around() {
        let shape = Shape::new(2, 2, 3);
        let x: [f32; 12] = core::array::from_fn(|i| i as f32 + 1.0);
        let layout = PadLayout::new(shape, 1).unwrap();
        let mut dst = [f32::NAN; 2 * 2 * (TILE + 2) + 3];
        pad_map(
            &x,
            layout,
            &mut dst,
            Map::NormElu {
                coeffs: &[10.0, 10.0, 0.5, 1.5],
            },
        )
        .unwrap();
        let s = layout.row_stride();
        for c in 0..2 {
            for y in 0..2 {
                let row = &dst[(c * 2 + y) * s..][..s];
                assert_eq!(row[0], 0.0);
                for j in 0..3 {
                    assert_eq!(
                        row[1 + j],
                        super::super::elu::elu(x[(c * 2 + y) * 3 + j] * 10.0 + [0.5, 1.5][c])
                    );
                }
                assert!(row[4..].iter().all(|&v| v == 0.0));
            }
        }
        // Beyond the layout nothing is touched.
        assert!(dst[layout.len()..].iter().all(|v| v.is_nan()));
    }

    #[test]
    fn pad_map_rejects_wrong_lengths() {
        let layout = PadLayout::new(Shape::new(1, 2, 2), 1).unwrap();
        let mut dst = [0.0; 64];
        assert_eq!(
            pad_map(&[0.0; 3], layout, &mut dst, Map::Identity),
            Err(NnError::Length {
                what: "padded input",
                expected: 4,
                got: 3
            })
        );
        assert_eq!(
            pad_map(&[0.0; 4], layout, &mut dst[..10], Map::Identity),
            Err(NnError::ScratchTooSmall {
                needed: layout.len(),
                got: 10
            })
        );
        assert_eq!(
            pad_map(&[0.0; 4], layout, &mut dst, Map::NormElu { coeffs: &[1.0] }),
            Err(NnError::ScratchTooSmall { needed: 2, got: 1 })
        );
    }

    #[test]
    fn pad_map_maps() {
        let layout = PadLayout::new(Shape::new(1, 1, 3), 0).unwrap();
        let mut dst = [9.0; TILE];
        pad_map(&[1.0, -1.0, 0.5], layout, &mut dst, Map::Affine { a: 2.0, b: -1.0 }).unwrap();
        assert_eq!(dst[..4], [1.0, -3.0, 0.0, 0.0]);
        pad_map(&[1.0, -1.0, 0.5], layout, &mut dst, Map::Elu).unwrap();
        assert_eq!(dst[..3], [1.0, super::super::elu::elu(-1.0), 0.5]);
    }
}
