//! The 3 x 3 convolutions with dilation 1 by Winograd's minimal filtering along the rows,
//! F(m, 3) (Lavin and Gray 2016, "Fast algorithms for convolutional neural networks", in one
//! dimension): `m` outputs of a 3-tap row filter from `m + 2` inputs with `m + 2`
//! multiplications instead of `3 m`,
//!
//! ```text
//!   y = A^T [ (G g) . (B^T d) ]        d: m + 2 inputs, g: 3 taps, y: m outputs
//! ```
//!
//! The products are summed over input channels and the three kernel rows before `A^T` is
//! applied, so each of the `m + 2` components is one accumulation of the shape of a
//! convolution with a 3 x 1 kernel on the transformed input `U = B^T d` (row tiles of `m`
//! columns), and `A^T` runs once per output tile:
//!
//! 1. `U[j][ic][y][tile] = sum_i BT[j][i] p[ic][y][m tile + i]` from the padded input;
//! 2. per output row and component `j`: `M_j[oc][tile] = sum_{ic, ky} G_j[oc][ic][ky]
//!    U[j][ic][y + ky - 1][tile]`, in register tiles of 4 channels x 4 tiles;
//! 3. `out[oc][y][m tile + k] (+)= bias + sum_j AT[k][j] M_j[oc][tile]`.
//!
//! F(4, 3) takes 6 multiply-adds per input channel and kernel row for 4 outputs where the
//! direct convolution takes 12. The transforms use the points 0, 1, -1, 2, -2 and infinity;
//! their constants (1/4, 1/6, 1/12, 1/24, powers of 2 up to 8) cost accuracy, measured by
//! the tests against the exact path and an f64 evaluation.

use super::super::Shape;
use super::super::kernels::{Store, mul_add};
use super::layout::{LaneLayout, OB};
use super::{LANES, Lanes};

/// Outputs per row tile.
pub(crate) const M: usize = 4;
/// Components (inputs per tile): `M + 2`.
pub(crate) const T: usize = M + 2;
/// Row tiles per register tile.
const PT: usize = 4;

/// `B^T`: inputs of a tile to components (what [`transform_row`] computes).
#[cfg(test)]
const BT: [[f32; T]; T] = [
    [4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
    [0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
    [0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
    [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
    [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
    [0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
];

/// `G`: taps to components.
const G: [[f64; 3]; T] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// `A^T`: components to outputs.
const AT: [[f32; T]; M] = [
    [1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
    [0.0, 1.0, -1.0, 2.0, -2.0, 0.0],
    [0.0, 1.0, 1.0, 4.0, 4.0, 0.0],
    [0.0, 1.0, -1.0, 8.0, -8.0, 1.0],
];

/// Whether a 3 x 3 convolution with dilation 1 on rows of `w` columns to `c_out` channels
/// runs here: whole tiles, whole channel blocks.
pub(crate) const fn applies(w: usize, c_out: usize) -> bool {
    w.is_multiple_of(M) && c_out.is_multiple_of(OB) && c_out > 0
}

/// The transformed-input lanes for an input of `shape`: `T c h (w / M)`.
pub(crate) const fn input_len(shape: Shape) -> usize {
    T * shape.c * shape.h * (shape.w / M)
}

/// The component lanes for one output row: `T c_out (w / M)`.
pub(crate) const fn row_len(c_out: usize, w: usize) -> usize {
    T * c_out * (w / M)
}

/// The transformed weights' f32 values: `T c_out c_in 3`.
pub(crate) const fn weights_len(c_out: usize, c_in: usize) -> usize {
    T * c_out * c_in * 3
}

/// Writes `G g` of PyTorch-layout weights `[c_out, c_in, 3, 3]` (`weight(i)` is element
/// `i`) as `[c_out / OB][T][c_in][3 (ky)][OB]` into `dst`, in f64 then rounded once.
pub(crate) fn pack_weights(weight: impl Fn(usize) -> f32, c_out: usize, c_in: usize, dst: &mut [f32]) {
    for oc in 0..c_out {
        let (b, o) = (oc / OB, oc % OB);
        for ic in 0..c_in {
            for ky in 0..3 {
                let g = |kx: usize| f64::from(weight(((oc * c_in + ic) * 3 + ky) * 3 + kx));
                for (j, gj) in G.iter().enumerate() {
                    let v = gj[0] * g(0) + gj[1] * g(1) + gj[2] * g(2);
                    dst[((((b * T + j) * c_in + ic) * 3 + ky) * OB) + o] = v as f32;
                }
            }
        }
    }
}

/// Step 1: `u = B^T d` for every tile of the padded input `p` (`layout`, halo 1), laid out
/// `[T][c][h][w / M]`. `B^T d` with its common terms shared (12 operations instead of 20):
///
/// ```text
///   u0 = 4 d0 - 5 d2 + d4          u3 = (d4 - d2) + 2 (d3 - d1)
///   u1 = (d3 + d4) - 4 (d1 + d2)   u4 = (d4 - d2) - 2 (d3 - d1)
///   u2 = (d4 - d3) + 4 (d1 - d2)   u5 = 4 d1 - 5 d3 + d5
/// ```
#[inline(always)]
pub(crate) fn transform_input<const FUSED: bool>(p: &[Lanes], layout: LaneLayout, u: &mut [Lanes]) {
    let Shape { c, h, w } = layout.shape;
    let stride = layout.stride();
    for r in 0..c * h {
        transform_row::<FUSED>(&p[r * stride..][..w + 2], r, c * h, u);
    }
}

/// Step 1 for one padded row `row` (`w + 2` values, halo 1) of index `r` among `rows`.
#[inline(always)]
pub(crate) fn transform_row<const FUSED: bool>(row: &[Lanes], r: usize, rows: usize, u: &mut [Lanes]) {
    let tiles = (row.len() - 2) / M;
    let plane = rows * tiles;
    for t in 0..tiles {
        let d = &row[t * M..][..T];
        let mut out = [Lanes::ZERO; T];
        for l in 0..LANES {
            let [d0, d1, d2, d3, d4, d5] = [d[0].0[l], d[1].0[l], d[2].0[l], d[3].0[l], d[4].0[l], d[5].0[l]];
            let (s12, s34, m12, m43, m42, m31) = (d1 + d2, d3 + d4, d1 - d2, d4 - d3, d4 - d2, d3 - d1);
            out[0].0[l] = mul_add::<FUSED>(d2, -5.0, mul_add::<FUSED>(d0, 4.0, d4));
            out[1].0[l] = mul_add::<FUSED>(s12, -4.0, s34);
            out[2].0[l] = mul_add::<FUSED>(m12, 4.0, m43);
            out[3].0[l] = mul_add::<FUSED>(m31, 2.0, m42);
            out[4].0[l] = mul_add::<FUSED>(m31, -2.0, m42);
            out[5].0[l] = mul_add::<FUSED>(d3, -5.0, mul_add::<FUSED>(d1, 4.0, d5));
        }
        for (j, o) in out.iter().enumerate() {
            u[j * plane + r * tiles + t] = *o;
        }
    }
}

/// Steps 2 and 3 for every output row: `out (+)= A^T M + bias`, `m` a row buffer of
/// [`row_len`] lanes.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn convolve<const FUSED: bool>(
    u: &[Lanes],
    shape: Shape,
    wt: &[f32],
    bias: &[f32],
    c_out: usize,
    store: Store,
    m: &mut [Lanes],
    out: &mut [Lanes],
) {
    let Shape { c: c_in, h, w } = shape;
    let tiles = w / M;
    let plane = c_in * h * tiles;
    let per_block = T * c_in * 3 * OB;
    for y in 0..h {
        // Output-channel blocks innermost: the input rows of a component's tiles (for 16
        // channels, 12 KB) are read from L1 by every block.
        for j in 0..T {
            let uj = &u[j * plane..][..plane];
            let mut t0 = 0;
            while t0 < tiles {
                let wide = t0 + PT <= tiles;
                for b in 0..c_out / OB {
                    let wj = &wt[b * per_block + j * c_in * 3 * OB..][..c_in * 3 * OB];
                    if wide {
                        let acc = component_tile::<FUSED, PT>(uj, wj, c_in, h, tiles, y, t0);
                        store_component(&acc, m, j, b, c_out, tiles, t0);
                    } else {
                        let acc = component_tile::<FUSED, 1>(uj, wj, c_in, h, tiles, y, t0);
                        store_component(&acc, m, j, b, c_out, tiles, t0);
                    }
                }
                t0 += if wide { PT } else { 1 };
            }
        }
        // Step 3 for row y.
        for oc in 0..c_out {
            let bo = bias.get(oc).copied().unwrap_or(0.0);
            let dst = &mut out[(oc * h + y) * w..][..w];
            for t in 0..tiles {
                let mut comp = [Lanes::ZERO; T];
                for (j, cj) in comp.iter_mut().enumerate() {
                    *cj = m[(j * c_out + oc) * tiles + t];
                }
                for (k, ak) in AT.iter().enumerate() {
                    let mut v = Lanes([bo; LANES]);
                    for (j, &a) in ak.iter().enumerate() {
                        if a != 0.0 {
                            for l in 0..LANES {
                                v.0[l] = mul_add::<FUSED>(comp[j].0[l], a, v.0[l]);
                            }
                        }
                    }
                    let d = &mut dst[t * M + k];
                    match store {
                        Store::Write => *d = v,
                        Store::Add => {
                            for l in 0..LANES {
                                d.0[l] += v.0[l];
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `M_j` of output channels `OB` x tiles `t0 .. t0 + P` at row `y`: the 3 x 1 accumulation
/// over input channels and kernel rows.
#[inline(always)]
fn component_tile<const FUSED: bool, const P: usize>(
    uj: &[Lanes],
    wj: &[f32],
    c_in: usize,
    h: usize,
    tiles: usize,
    y: usize,
    t0: usize,
) -> [[Lanes; P]; OB] {
    let mut acc = [[Lanes::ZERO; P]; OB];
    // Kernel rows inside the image (the rows above and below are zeros).
    let (ky0, ky1) = (usize::from(y == 0), if y + 1 == h { 2 } else { 3 });
    for (ic, w_ic) in wj.chunks_exact(3 * OB).enumerate().take(c_in) {
        for ky in ky0..ky1 {
            let iy = y + ky - 1;
            let mut v = [Lanes::ZERO; P];
            v.copy_from_slice(&uj[(ic * h + iy) * tiles + t0..][..P]);
            let w_tap = &w_ic[ky * OB..][..OB];
            for (a, &wv) in acc.iter_mut().zip(w_tap) {
                for (ac, vc) in a.iter_mut().zip(&v) {
                    super::madd::<FUSED>(ac, vc, wv);
                }
            }
        }
    }
    acc
}

/// Stores a component tile into the row buffer `[T][c_out][tiles]`.
#[inline(always)]
fn store_component<const P: usize>(
    acc: &[[Lanes; P]; OB],
    m: &mut [Lanes],
    j: usize,
    b: usize,
    c_out: usize,
    tiles: usize,
    t0: usize,
) {
    for (o, a) in acc.iter().enumerate() {
        let oc = b * OB + o;
        m[(j * c_out + oc) * tiles + t0..][..P].copy_from_slice(a);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::kernels::tests::Lcg;

    /// `A^T [(G g) . (B^T d)]` is the 3-tap correlation of `d` with `g` (in f64, so only the
    /// matrices are tested), and the shared-term input transform is `B^T d`.
    #[test]
    fn the_transforms_compute_the_row_filter() {
        let mut r = Lcg(3);
        for _ in 0..100 {
            let d: [f64; T] = core::array::from_fn(|_| f64::from(r.next()));
            let g: [f64; 3] = core::array::from_fn(|_| f64::from(r.next()));
            let u: [f64; T] = core::array::from_fn(|j| (0..T).map(|i| f64::from(BT[j][i]) * d[i]).sum());
            let gg: [f64; T] = core::array::from_fn(|j| (0..3).map(|k| G[j][k] * g[k]).sum());
            for (k, ak) in AT.iter().enumerate() {
                let y: f64 = (0..T).map(|j| f64::from(ak[j]) * u[j] * gg[j]).sum();
                let want = g[0] * d[k] + g[1] * d[k + 1] + g[2] * d[k + 2];
                assert!((y - want).abs() < 1e-12, "output {k}: {y} vs {want}");
            }
            // The lane transform of one tile against the matrix.
            let row: [Lanes; T + 2] = core::array::from_fn(|i| Lanes([if i < T { d[i] as f32 } else { 0.0 }; LANES]));
            let mut out = [Lanes::ZERO; T];
            transform_row::<false>(&row[..M + 2], 0, 1, &mut out);
            for j in 0..T {
                let want: f32 = (0..T).map(|i| BT[j][i] * d[i] as f32).sum();
                assert!((out[j].0[0] - want).abs() <= 1e-5 * (1.0 + want.abs()), "component {j}");
            }
        }
    }
}
