//! Pooling: 2 x 2 mean pooling (stride 2) and 5 x 5 max pooling (stride 1, padding 2).
//!
//! The mean pool sums each block in PyTorch's `avg_pool2d` order (row 0 col 0, row 0 col 1,
//! row 1 col 0, row 1 col 1) and divides by 4. The max pool treats its padding as -inf, as
//! PyTorch's `max_pool2d` does, so each output is the maximum of the in-image part of its
//! window (never empty: it holds the centre); it is computed separably (the column maximum
//! over 5 rows, then the row maximum over 5 columns), which is exact because `max` is. A NaN
//! anywhere in the window gives NaN, as in PyTorch.

use super::super::{NnError, Shape, check_len, check_scratch};
use super::pad::{PadLayout, zero_halo};

/// Mean of each 2 x 2 block: `x` (`shape`, h and w even) -> `out` (`[c, h/2, w/2]`).
pub fn mean_pool2x2(x: &[f32], shape: Shape, out: &mut [f32]) -> Result<(), NnError> {
    let len = shape.valid_len("mean pool input")?;
    check_len("mean pool input", x.len(), len)?;
    let Shape { h, w, .. } = shape;
    if h % 2 != 0 || w % 2 != 0 {
        return Err(NnError::BadShape {
            what: "mean pool of an odd size",
        });
    }
    check_len("mean pool output", out.len(), len / 4)?;
    let (ho, wo) = (h / 2, w / 2);
    for (src, dst) in x.chunks_exact(2 * w).zip(out.chunks_exact_mut(wo)) {
        // One pair of input rows -> one output row (rows of different channels never pair,
        // because h is even).
        let (top, bottom) = src.split_at(w);
        for (j, d) in dst.iter_mut().enumerate() {
            let s = top[2 * j] + top[2 * j + 1];
            *d = ((s + bottom[2 * j]) + bottom[2 * j + 1]) / 4.0;
        }
    }
    debug_assert_eq!(out.len(), shape.c * ho * wo);
    Ok(())
}

/// 5 x 5 max pool, stride 1, padding 2 (as -inf): `x` (`shape`) -> `out` (same shape).
///
/// `row`: scratch of at least `shape.w` values.
pub fn max_pool5x5(x: &[f32], shape: Shape, row: &mut [f32], out: &mut [f32]) -> Result<(), NnError> {
    let len = shape.valid_len("max pool input")?;
    check_len("max pool output", out.len(), len)?;
    max_pool5x5_rows(x, shape, row, out, shape.w, 0)
}

/// [`max_pool5x5`] written into the padded layout of the convolution that follows it, with
/// the padding columns zeroed (see [`pad`](super::pad)).
///
/// `dst`: at least `layout.len()` values, `layout.shape() == shape`.
pub(crate) fn max_pool5x5_padded(
    x: &[f32],
    layout: PadLayout,
    row: &mut [f32],
    dst: &mut [f32],
) -> Result<(), NnError> {
    check_scratch(dst.len(), layout.len())?;
    max_pool5x5_rows(
        x,
        layout.shape(),
        row,
        &mut dst[..layout.len()],
        layout.row_stride(),
        layout.halo(),
    )
}

/// The max pool of each row into rows of `stride` values of `dst` starting `halo` in; the
/// rest of each destination row is zeroed. Requires `stride >= halo + w` and
/// `dst.len() == c * h * stride`.
fn max_pool5x5_rows(
    x: &[f32],
    shape: Shape,
    row: &mut [f32],
    dst: &mut [f32],
    stride: usize,
    halo: usize,
) -> Result<(), NnError> {
    let len = shape.valid_len("max pool input")?;
    check_len("max pool input", x.len(), len)?;
    check_scratch(row.len(), shape.w)?;
    let Shape { c, h, w } = shape;
    if stride < halo + w {
        return Err(NnError::BadShape {
            what: "max pool destination rows",
        });
    }
    check_len("max pool output", dst.len(), c * h * stride)?;
    let colmax = &mut row[..w];
    for (src, dst_plane) in x.chunks_exact(h * w).zip(dst.chunks_exact_mut(h * stride)) {
        for (y, dst_row) in dst_plane.chunks_exact_mut(stride).enumerate() {
            // Column maxima over the in-image rows y-2 ..= y+2.
            let (lo, hi) = (y.saturating_sub(2), (y + 2).min(h - 1));
            colmax.copy_from_slice(&src[y * w..][..w]);
            // Row y itself is already in (max_nan(m, m) is m, NaN or not).
            for r in (lo..=hi).filter(|&r| r != y) {
                for (m, &v) in colmax.iter_mut().zip(&src[r * w..][..w]) {
                    *m = max_nan(*m, v);
                }
            }
            let (left, rest) = dst_row.split_at_mut(halo);
            let (mid, right) = rest.split_at_mut(w);
            zero_halo(left);
            zero_halo(right);
            row_max5(colmax, mid);
        }
    }
    Ok(())
}

/// `dst[j] = max(src[j-2 ..= j+2])` over the in-range part of the window
/// (`dst.len() == src.len()`): the borders clipped, the interior as a fixed 5-wide window
/// over shifted slices, which vectorises.
#[inline]
fn row_max5(src: &[f32], dst: &mut [f32]) {
    let w = src.len();
    let clipped = |j: usize| {
        let (lo, hi) = (j.saturating_sub(2), (j + 2).min(w - 1));
        src[lo..=hi].iter().fold(src[j], |m, &v| max_nan(m, v))
    };
    if w < 5 {
        for (j, d) in dst.iter_mut().enumerate() {
            *d = clipped(j);
        }
        return;
    }
    for j in [0, 1, w - 2, w - 1] {
        dst[j] = clipped(j);
    }
    let inner = &mut dst[2..w - 2];
    let n = inner.len();
    let (a, b, c, d, e) = (
        &src[..n],
        &src[1..n + 1],
        &src[2..n + 2],
        &src[3..n + 3],
        &src[4..n + 4],
    );
    for (j, o) in inner.iter_mut().enumerate() {
        let m = max_nan(c[j], a[j]);
        let m = max_nan(m, b[j]);
        let m = max_nan(m, d[j]);
        *o = max_nan(m, e[j]);
    }
}

/// `max(a, b)` that propagates NaN from either side (PyTorch's `val > max || isnan(val)`).
#[inline(always)]
fn max_nan(a: f32, b: f32) -> f32 {
    if b > a || b.is_nan() { b } else { a }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::kernels::pad::{Map, pad_map};
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn mean_pool_by_hand() {
        // Two channels of 2 x 4.
        let x = [
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, -1.0, -1.0, 0.0, 0.0, -1.0, -1.0, 2.0, 4.0,
        ];
        let mut out = [0.0; 4];
        mean_pool2x2(&x, Shape::new(2, 2, 4), &mut out).unwrap();
        assert_eq!(out, [3.5, 5.5, -1.0, 1.5]);
        assert!(matches!(
            mean_pool2x2(&x[..12], Shape::new(2, 2, 3), &mut out[..3]),
            Err(NnError::BadShape { .. })
        ));
        assert!(matches!(
            mean_pool2x2(&x, Shape::new(2, 2, 4), &mut out[..3]),
            Err(NnError::Length { .. })
        ));
    }

    #[test]
    fn max_pool_by_hand() {
        // 1 x 1 x 7 ramp with a spike: each output is the max within +-2 columns.
        let x = [0.0, 1.0, 9.0, -3.0, -4.0, -5.0, -6.0];
        let mut out = [0.0; 7];
        let mut row = [0.0; 7];
        max_pool5x5(&x, Shape::new(1, 1, 7), &mut row, &mut out).unwrap();
        assert_eq!(out, [9.0, 9.0, 9.0, 9.0, 9.0, -3.0, -4.0]);
        // Negative values at the border are not lifted to 0: the padding is -inf.
        let x = [-1.0, -2.0, -3.0, -4.0];
        let mut out = [0.0; 4];
        max_pool5x5(&x, Shape::new(1, 2, 2), &mut row, &mut out).unwrap();
        assert_eq!(out, [-1.0; 4]);
        let x = [1.0, f32::NAN, 0.0];
        let mut out = [0.0; 3];
        max_pool5x5(&x, Shape::new(1, 1, 3), &mut row, &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_nan()));
        assert!(matches!(
            max_pool5x5(&x, Shape::new(1, 1, 3), &mut row[..2], &mut out),
            Err(NnError::ScratchTooSmall { .. })
        ));
    }

    /// The definition: the max over the clipped window.
    fn max_ref(x: &[f32], s: Shape) -> Vec<f32> {
        let mut out = vec![0.0; x.len()];
        for c in 0..s.c {
            for y in 0..s.h {
                for j in 0..s.w {
                    let mut m = f32::NEG_INFINITY;
                    for yy in y.saturating_sub(2)..(y + 3).min(s.h) {
                        for xx in j.saturating_sub(2)..(j + 3).min(s.w) {
                            m = m.max(x[(c * s.h + yy) * s.w + xx]);
                        }
                    }
                    out[(c * s.h + y) * s.w + j] = m;
                }
            }
        }
        out
    }

    proptest! {
        #[test]
        fn max_pool_matches_the_window_maximum(
            c in 1usize..4, h in 1usize..9, w in 1usize..40, seed in any::<u64>(), halo in 0usize..5,
        ) {
            let s = Shape::new(c, h, w);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..c * h * w).map(|_| r.next()).collect();
            let mut row = vec![0.0; w];
            let mut out = vec![0.0; x.len()];
            max_pool5x5(&x, s, &mut row, &mut out).unwrap();
            let want = max_ref(&x, s);
            prop_assert_eq!(&out, &want);
            // The padded form equals padding the plain result.
            let layout = PadLayout::new(s, halo).unwrap();
            let mut padded = vec![f32::NAN; layout.len()];
            max_pool5x5_padded(&x, layout, &mut row, &mut padded).unwrap();
            let mut expect = vec![0.0; layout.len()];
            pad_map(&want, layout, &mut expect, Map::Identity).unwrap();
            prop_assert_eq!(padded, expect);
        }

        #[test]
        fn mean_pool_matches_the_block_means(
            c in 1usize..4, h2 in 1usize..5, w2 in 1usize..20, seed in any::<u64>(),
        ) {
            let s = Shape::new(c, 2 * h2, 2 * w2);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..s.c * s.h * s.w).map(|_| r.next()).collect();
            let mut out = vec![0.0; x.len() / 4];
            mean_pool2x2(&x, s, &mut out).unwrap();
            for ch in 0..c {
                for i in 0..h2 {
                    for j in 0..w2 {
                        let at = |y: usize, xx: usize| x[(ch * s.h + y) * s.w + xx];
                        let want = (at(2 * i, 2 * j) as f64 + at(2 * i, 2 * j + 1) as f64
                            + at(2 * i + 1, 2 * j) as f64 + at(2 * i + 1, 2 * j + 1) as f64) / 4.0;
                        let got = out[(ch * h2 + i) * w2 + j] as f64;
                        prop_assert!((got - want).abs() <= 4e-7, "{} vs {}", got, want);
                    }
                }
            }
        }
    }
}
