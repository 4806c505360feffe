//! Bilinear resizing with `align_corners = true` (PyTorch's `upsample_bilinear2d`).
//!
//! Along each axis of input size `n_in` and output size `n_out`, output index `i` samples the
//! input at `s = i * (n_in - 1) / (n_out - 1)` (scale computed in f32; 0 when `n_out == 1`),
//! so the corner pixels of input and output coincide. With `i0 = floor(s)` (at most
//! `n_in - 1`), `i1 = min(i0 + 1, n_in - 1)`, `l1 = s - i0` and `l0 = 1 - l1`:
//!
//! ```text
//!   out = l0_y (l0_x in[y0][x0] + l1_x in[y0][x1]) + l1_y (l0_x in[y1][x0] + l1_x in[y1][x1])
//! ```
//!
//! in PyTorch's order of operations (its CPU kernel's `Interpolate` recursion).

use super::super::{NnError, Shape, check_len};
use super::Store;

/// Resizes `src` (`shape`) to `[shape.c, h_out, w_out]` into `dst`, stored by `store`
/// (`Store::Add` fuses the multi-scale sum of RefineNet).
pub fn upsample_bilinear(
    src: &[f32],
    shape: Shape,
    h_out: usize,
    w_out: usize,
    store: Store,
    dst: &mut [f32],
) -> Result<(), NnError> {
    let len = shape.valid_len("upsample input")?;
    check_len("upsample input", src.len(), len)?;
    let out_shape = Shape::new(shape.c, h_out, w_out);
    let out_len = out_shape.valid_len("upsample output")?;
    check_len("upsample output", dst.len(), out_len)?;
    let Shape { h, w, .. } = shape;
    let (sy, sx) = (scale(h, h_out), scale(w, w_out));
    for (plane, out_plane) in src.chunks_exact(h * w).zip(dst.chunks_exact_mut(h_out * w_out)) {
        for (oy, out_row) in out_plane.chunks_exact_mut(w_out).enumerate() {
            let (y0, y1, ly1) = source(sy, oy, h);
            let ly0 = 1.0 - ly1;
            let (r0, r1) = (&plane[y0 * w..][..w], &plane[y1 * w..][..w]);
            for (ox, d) in out_row.iter_mut().enumerate() {
                let (x0, x1, lx1) = source(sx, ox, w);
                let lx0 = 1.0 - lx1;
                let top = r0[x0] * lx0 + r0[x1] * lx1;
                let bottom = r1[x0] * lx0 + r1[x1] * lx1;
                store.put(d, top * ly0 + bottom * ly1);
            }
        }
    }
    Ok(())
}

/// `(n_in - 1) / (n_out - 1)` in f32, or 0 for a single output.
pub(crate) fn scale(n_in: usize, n_out: usize) -> f32 {
    if n_out > 1 {
        (n_in - 1) as f32 / (n_out - 1) as f32
    } else {
        0.0
    }
}

/// `(i0, i1, l1)` for output index `i` (PyTorch's `guard_index_and_lambda`).
#[inline]
pub(crate) fn source(scale: f32, i: usize, n_in: usize) -> (usize, usize, f32) {
    let s = scale * i as f32;
    // s >= 0, so truncation is floor; the cast saturates and the min keeps the index in
    // the image.
    let i0 = (s as usize).min(n_in - 1);
    let l1 = (s - i0 as f32).clamp(0.0, 1.0);
    let i1 = if i0 < n_in - 1 { i0 + 1 } else { i0 };
    (i0, i1, l1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn upsample_by_hand() {
        // 1 x 2 -> 1 x 3: the middle column is the average; corners copy.
        let mut out = [0.0; 3];
        upsample_bilinear(&[1.0, 3.0], Shape::new(1, 1, 2), 1, 3, Store::Write, &mut out).unwrap();
        assert_eq!(out, [1.0, 2.0, 3.0]);
        // 2 x 2 -> 3 x 3: the centre is the mean of the four.
        let mut out = [0.0; 9];
        upsample_bilinear(
            &[0.0, 4.0, 8.0, 12.0],
            Shape::new(1, 2, 2),
            3,
            3,
            Store::Write,
            &mut out,
        )
        .unwrap();
        assert_eq!(out, [0.0, 2.0, 4.0, 4.0, 6.0, 8.0, 8.0, 10.0, 12.0]);
        // Add mode accumulates.
        upsample_bilinear(&[0.0, 4.0, 8.0, 12.0], Shape::new(1, 2, 2), 3, 3, Store::Add, &mut out).unwrap();
        assert_eq!(out[4], 12.0);
        // Same size is the identity.
        let x = [1.5, -2.0, 7.0, 0.25, 3.0, 9.0];
        let mut out = [0.0; 6];
        upsample_bilinear(&x, Shape::new(1, 2, 3), 2, 3, Store::Write, &mut out).unwrap();
        assert_eq!(out, x);
        assert!(matches!(
            upsample_bilinear(&x, Shape::new(1, 2, 3), 4, 6, Store::Write, &mut out),
            Err(NnError::Length { .. })
        ));
        assert!(matches!(
            upsample_bilinear(&x, Shape::new(1, 2, 3), 0, 6, Store::Write, &mut out),
            Err(NnError::BadShape { .. })
        ));
    }

    /// The definition in f64 with exact rational source positions.
    fn up_ref(x: &[f32], s: Shape, ho: usize, wo: usize) -> Vec<f64> {
        let pos = |i: usize, n_in: usize, n_out: usize| -> (usize, usize, f64) {
            let p = if n_out > 1 {
                i as f64 * (n_in - 1) as f64 / (n_out - 1) as f64
            } else {
                0.0
            };
            let i0 = (p.floor() as usize).min(n_in - 1);
            (i0, (i0 + 1).min(n_in - 1), p - i0 as f64)
        };
        let mut out = vec![0.0; s.c * ho * wo];
        for c in 0..s.c {
            for oy in 0..ho {
                let (y0, y1, ly) = pos(oy, s.h, ho);
                for ox in 0..wo {
                    let (x0, x1, lx) = pos(ox, s.w, wo);
                    let at = |y: usize, xx: usize| x[(c * s.h + y) * s.w + xx] as f64;
                    out[(c * ho + oy) * wo + ox] = (1.0 - ly) * ((1.0 - lx) * at(y0, x0) + lx * at(y0, x1))
                        + ly * ((1.0 - lx) * at(y1, x0) + lx * at(y1, x1));
                }
            }
        }
        out
    }

    proptest! {
        #[test]
        fn upsample_matches_the_definition(
            c in 1usize..3, h in 1usize..6, w in 1usize..20, ho in 1usize..13, wo in 1usize..41,
            seed in any::<u64>(),
        ) {
            let s = Shape::new(c, h, w);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..c * h * w).map(|_| r.next()).collect();
            let mut out = vec![0.0; c * ho * wo];
            upsample_bilinear(&x, s, ho, wo, Store::Write, &mut out).unwrap();
            // The f32 source position `scale * i` (as PyTorch computes it) is off the exact
            // rational by up to about 2 ulp of 20 (5e-6 px); with inputs in [-1, 1] the slope
            // is at most 2 per pixel, so 1e-5 bounds the difference.
            for (g, w) in out.iter().zip(up_ref(&x, s, ho, wo)) {
                prop_assert!((*g as f64 - w).abs() <= 1e-5, "{} vs {}", g, w);
            }
        }
    }
}
