//! Stride-1 2-D convolution with "same" zero padding: 3 x 3 with dilation `d` (padding `d`)
//! and 1 x 1, with or without bias, PyTorch weight layout `[c_out, c_in, k, k]`.
//!
//! ```text
//!   out[o][y][x] = bias[o] + sum_{i, ky, kx} w[o][i][ky][kx] * in[i][y + (ky - k/2) d][x + (kx - k/2) d]
//! ```
//!
//! with out-of-image inputs zero; the sum runs over `i`, then `ky`, then `kx`.
//!
//! A convolution runs in blocks of [`OC_BLOCK`] output channels. Each block's weights are
//! widened to f32 once into a small scratch area (laid out `[c_in][k][k][OC_BLOCK]` so a tap's
//! weights are adjacent), so f16 weights cost the same as f32 in the inner loop. A
//! micro-kernel then computes the block one tile of one output row at a time, accumulating
//! over input channels and taps from the padded input (see [`pad`](super::pad)): fixed trip
//! counts, no border tests. There are two micro-kernels, for two kinds of machine:
//!
//! - `vector`: a tile of `vector::COLS` columns per output channel, the column loop
//!   innermost so that it vectorises (SSE2, AVX2, AVX-512, NEON): the host's.
//! - `scalar`: 4 output channels x 4 columns held in 16 registers, one multiply-accumulate
//!   instruction per term: for single-issue cores without f32 vectors and with 32 f32
//!   registers, the Cortex-M4F's FPv4-SP. The firmware's.
//!
//! Both add every output's terms in the definition's order and multiply and add separately
//! (the M4F's `VMLA.F32` rounds the product before the add; no fused multiply-add), so they
//! give the same bits on every target, and the firmware's numbers equal the host's.
//!
//! The crate's `conv_padded` also fuses what follows a convolution in NCSNv2: adding into the output
//! (residual and multi-scale sums) and the 2 x 2 mean pool of `ConvMeanPool`.

mod scalar;
mod vector;

use super::super::{NnError, Params, Shape, Weight, check_len, check_scratch};
use super::Store;
use super::pad::{Map, PadLayout, pad_map};

/// A micro-kernel (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Micro {
    /// Column vectors: the host's.
    Vector,
    /// Register-blocked scalar: the Cortex-M4F's.
    Scalar,
}

/// This build's micro-kernel: [`Micro::Scalar`] on 32-bit Arm (the M-profile cores the
/// firmware targets have no f32 vectors), [`Micro::Vector`] elsewhere.
const MICRO: Micro = if cfg!(target_arch = "arm") {
    Micro::Scalar
} else {
    Micro::Vector
};

/// Output channels per micro-kernel block.
pub const OC_BLOCK: usize = 4;

/// The kernel size and dilation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Taps {
    /// 1 x 1 (no padding).
    One,
    /// 3 x 3 with this dilation (1, 2, 4 in NCSNv2; any positive value works) and as much
    /// zero padding.
    Three {
        /// Spacing of the taps, >= 1.
        dilation: usize,
    },
}

impl Taps {
    /// Taps per side: 1 or 3.
    pub const fn k(self) -> usize {
        match self {
            Taps::One => 1,
            Taps::Three { .. } => 3,
        }
    }

    /// How far the outer taps reach from the centre (the padding needed): 0 or `dilation`.
    pub const fn reach(self) -> usize {
        match self {
            Taps::One => 0,
            Taps::Three { dilation } => dilation,
        }
    }

    /// Weights per (output, input) channel pair: 1 or 9.
    pub const fn per_pair(self) -> usize {
        self.k() * self.k()
    }

    fn check(self) -> Result<(), NnError> {
        match self {
            Taps::Three { dilation: 0 } => Err(NnError::BadShape { what: "dilation 0" }),
            _ => Ok(()),
        }
    }
}

/// The f32 values of weight scratch that [`conv_padded`] needs for `c_in` input channels:
/// `OC_BLOCK * c_in * k * k`.
pub(crate) const fn weight_scratch_len(c_in: usize, taps: Taps) -> usize {
    OC_BLOCK * c_in * taps.per_pair()
}

/// The scratch length [`conv2d`] needs for an input of `shape`: the padded copy plus the
/// widened weights, or `None` if the shape is empty or the size overflows.
pub const fn conv2d_scratch_len(shape: Shape, taps: Taps) -> Option<usize> {
    let Some(layout) = PadLayout::new(shape, taps.reach()) else {
        return None;
    };
    let Some(wl) = OC_BLOCK.checked_mul(shape.c) else {
        return None;
    };
    let Some(wl) = wl.checked_mul(taps.per_pair()) else {
        return None;
    };
    layout.len().checked_add(wl)
}

/// Convolves `x` (`shape`, CHW) into `out` (`[c_out, h, w]`), overwriting it.
///
/// - `weight`: `[c_out, shape.c, k, k]`; `bias`: `[c_out]` or `None`.
/// - `scratch`: at least [`conv2d_scratch_len`] values (its contents are overwritten).
///
/// Errors: an empty shape, dilation 0, or a buffer of the wrong length.
pub fn conv2d<T: Weight>(
    x: &[f32],
    shape: Shape,
    taps: Taps,
    weight: &[T],
    bias: Option<&[T]>,
    scratch: &mut [f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    taps.check()?;
    let len = shape.valid_len("conv2d input")?;
    check_len("conv2d input", x.len(), len)?;
    let layout = PadLayout::new(shape, taps.reach()).ok_or(NnError::BadShape { what: "conv2d input" })?;
    let needed = conv2d_scratch_len(shape, taps).ok_or(NnError::BadShape { what: "conv2d input" })?;
    check_scratch(scratch.len(), needed)?;
    let (padded, wbuf) = scratch.split_at_mut(layout.len());
    pad_map(x, layout, padded, Map::Identity)?;
    let c_out = out.len() / (shape.h * shape.w);
    conv_padded(
        padded,
        layout,
        taps,
        weight,
        bias,
        c_out,
        Pool::None,
        Store::Write,
        wbuf,
        out,
    )
}

/// Whether [`conv_padded`] pools its result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Pool {
    /// The convolution's output as it is.
    None,
    /// The mean of each 2 x 2 block (h and w even): `ConvMeanPool`.
    Mean2x2,
}

/// Convolves the padded input `p` (written by [`pad_map`] with `layout`) into `out`, adding
/// the bias, optionally mean-pooling 2 x 2, stored by `store`.
///
/// - `layout.halo()` must be at least `taps.reach()`.
/// - `weight`: `[c_out, c_in, k, k]`, `bias`: `[c_out]`.
/// - `wbuf`: at least [`weight_scratch_len`]`(c_in, taps)` values.
/// - `out`: `[c_out, h, w]`, or `[c_out, h/2, w/2]` when pooling (h, w even).
///
/// The pooled value is `(((a + b) + c) + d) / 4` over the biased convolution outputs in the
/// order (row 0, col 0), (0, 1), (1, 0), (1, 1), as PyTorch's `avg_pool2d`.
#[allow(clippy::too_many_arguments)] // one convolution's full description; grouping adds noise
pub(crate) fn conv_padded<T: Weight, V: Params>(
    p: &[f32],
    layout: PadLayout,
    taps: Taps,
    weight: &[T],
    bias: Option<V>,
    c_out: usize,
    pool: Pool,
    store: Store,
    wbuf: &mut [f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    conv_padded_with(MICRO, p, layout, taps, weight, bias, c_out, pool, store, wbuf, out)
}

/// [`conv_padded`] with the micro-kernel `micro` (the tests run both on every target).
#[allow(clippy::too_many_arguments)] // as conv_padded, plus the kernel
fn conv_padded_with<T: Weight, V: Params>(
    micro: Micro,
    p: &[f32],
    layout: PadLayout,
    taps: Taps,
    weight: &[T],
    bias: Option<V>,
    c_out: usize,
    pool: Pool,
    store: Store,
    wbuf: &mut [f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    taps.check()?;
    let Shape { c: c_in, h, w } = layout.shape();
    if layout.halo() < taps.reach() {
        return Err(NnError::BadShape {
            what: "padding narrower than the dilation",
        });
    }
    check_scratch(p.len(), layout.len())?;
    let kk = taps.per_pair();
    let overflow = NnError::BadShape {
        what: "conv size overflows",
    };
    let n_weights = c_out
        .checked_mul(c_in)
        .and_then(|v| v.checked_mul(kk))
        .ok_or(overflow)?;
    check_len("conv weight", weight.len(), n_weights)?;
    if let Some(b) = bias {
        check_len("conv bias", b.count(), c_out)?;
    }
    check_scratch(wbuf.len(), weight_scratch_len(c_in, taps))?;
    let out_plane = match pool {
        Pool::None => h * w,
        Pool::Mean2x2 => {
            if h % 2 != 0 || w % 2 != 0 {
                return Err(NnError::BadShape {
                    what: "mean pool of an odd size",
                });
            }
            (h / 2) * (w / 2)
        }
    };
    if c_out == 0 {
        return Err(NnError::BadShape {
            what: "conv with no output channels",
        });
    }
    check_len("conv output", out.len(), c_out.checked_mul(out_plane).ok_or(overflow)?)?;

    let geo = Geometry {
        stride: layout.row_stride(),
        plane: h * layout.row_stride(),
        c_in,
        h,
        w,
        d: taps.reach(),
        // Padded column that tap kx = 0 of output column 0 reads.
        col0: layout.halo() - taps.reach(),
    };
    let mut oc0 = 0;
    while oc0 < c_out {
        let a = BlockArgs {
            p,
            geo,
            oc0,
            pool,
            store,
        };
        if c_out - oc0 >= OC_BLOCK {
            let b = block_bias::<V, OC_BLOCK>(bias, oc0);
            match taps {
                Taps::One => run_block::<T, OC_BLOCK, 1>(micro, a, weight, b, wbuf, out),
                Taps::Three { .. } => run_block::<T, OC_BLOCK, 3>(micro, a, weight, b, wbuf, out),
            }
            oc0 += OC_BLOCK;
        } else {
            let b = block_bias::<V, 1>(bias, oc0);
            match taps {
                Taps::One => run_block::<T, 1, 1>(micro, a, weight, b, wbuf, out),
                Taps::Three { .. } => run_block::<T, 1, 3>(micro, a, weight, b, wbuf, out),
            }
            oc0 += 1;
        }
    }
    Ok(())
}

/// The validated sizes of one convolution.
#[derive(Clone, Copy)]
struct Geometry {
    stride: usize,
    plane: usize,
    c_in: usize,
    h: usize,
    w: usize,
    d: usize,
    col0: usize,
}

/// The bias of output channels `oc0 .. oc0 + B` (zeros without one).
fn block_bias<V: Params, const B: usize>(bias: Option<V>, oc0: usize) -> [f32; B] {
    let mut out = [0.0f32; B];
    if let Some(b) = bias {
        for (o, dst) in out.iter_mut().enumerate() {
            *dst = b.at(oc0 + o);
        }
    }
    out
}

/// What a micro-kernel needs besides the weights and the output.
#[derive(Clone, Copy)]
struct BlockArgs<'a> {
    /// The padded input.
    p: &'a [f32],
    geo: Geometry,
    /// The block's first output channel.
    oc0: usize,
    pool: Pool,
    store: Store,
}

/// Output channels `oc0 .. oc0 + B` (lengths validated by the caller): widens their weights
/// once into `wbuf`, then runs this build's micro-kernel.
#[inline(always)]
fn run_block<T: Weight, const B: usize, const K: usize>(
    micro: Micro,
    a: BlockArgs<'_>,
    weight: &[T],
    bias: [f32; B],
    wbuf: &mut [f32],
    out: &mut [f32],
) {
    let wb = widen::<T, B, K>(weight, a.oc0, a.geo.c_in, wbuf);
    match micro {
        Micro::Vector => vector::block::<B, K>(a, bias, wb, out),
        Micro::Scalar => scalar::block::<B, K>(a, bias, wb, out),
    }
}

/// Widens the weights of output channels `oc0 .. oc0 + B` into `wbuf`, laid out
/// `wb[(i * k * k + tap) * B + o] = w[oc0 + o][i][tap]` so that one tap's `B` weights are
/// adjacent, and returns the `B * c_in * k * k` values written.
fn widen<'w, T: Weight, const B: usize, const K: usize>(
    weight: &[T],
    oc0: usize,
    c_in: usize,
    wbuf: &'w mut [f32],
) -> &'w [f32] {
    let per_out = c_in * K * K;
    let wb = &mut wbuf[..B * per_out];
    let (taps, _) = wb.as_chunks_mut::<B>();
    for (o, src) in weight[oc0 * per_out..].chunks_exact(per_out).take(B).enumerate() {
        for (dst, &v) in taps.iter_mut().zip(src) {
            dst[o] = v.widen();
        }
    }
    wb
}

/// The taps `ky_lo .. ky_hi` whose input row `y + (ky - k/2) d` is in the image for output
/// row `y` (rows off it are the zero padding, which the kernels skip): the same for every
/// input channel and column.
#[inline(always)]
fn rows_in_image<const K: usize>(y: usize, d: usize, h: usize) -> (usize, usize) {
    let reach = (K / 2) * d;
    let lo = (0..K).find(|&ky| y + ky * d >= reach).unwrap_or(K);
    let hi = (0..K).rev().find(|&ky| y + ky * d < h + reach).map_or(0, |k| k + 1);
    (lo, hi)
}

/// A micro-kernel's tile: the convolution sums (without bias) of the block's output channels
/// `0..B` at row `y`, columns `x0 .. x0 + C`.
trait Tile<const B: usize, const C: usize> {
    /// The sums of the tile at (`y`, `x0`).
    fn at(&self, y: usize, x0: usize) -> [[f32; C]; B];
}

/// Writes (or adds, or mean-pools then writes or adds) the bias plus the tiles of `tile`
/// into output channels `oc0 .. oc0 + B` of `out`: the part of a block both micro-kernels
/// share. (A trait rather than a closure so that `#[inline(always)]` on its method keeps the
/// accumulators in registers up to the stores.)
///
/// `UNROLL`: store whole tiles with loops of constant bounds, so that they unroll and the
/// tile never goes through memory (what the scalar kernel wants); otherwise one slice loop
/// per output channel, which the vector kernel needs (unrolled, its stores stopped
/// vectorising).
#[inline(always)]
fn store_tiles<const B: usize, const C: usize, const UNROLL: bool>(
    a: BlockArgs<'_>,
    bias: [f32; B],
    out: &mut [f32],
    tile: impl Tile<B, C>,
) {
    let g = a.geo;
    match a.pool {
        Pool::None if !UNROLL => {
            let plane = g.h * g.w;
            for y in 0..g.h {
                for x0 in (0..g.w).step_by(C) {
                    let acc = tile.at(y, x0);
                    let n = C.min(g.w - x0);
                    // One loop per output channel, a whole tile through a fixed-size view.
                    #[allow(clippy::needless_range_loop)]
                    for o in 0..B {
                        let dst = &mut out[(a.oc0 + o) * plane + y * g.w + x0..][..n];
                        let b = bias[o];
                        if let Some(dst) = dst.first_chunk_mut::<C>() {
                            // A whole tile.
                            for c in 0..C {
                                a.store.put(&mut dst[c], acc[o][c] + b);
                            }
                        } else {
                            // The last tile of a row, narrower.
                            for c in 0..C {
                                if let Some(d) = dst.get_mut(c) {
                                    a.store.put(d, acc[o][c] + b);
                                }
                            }
                        }
                    }
                }
            }
        }
        Pool::None => {
            let plane = g.h * g.w;
            for y in 0..g.h {
                for x0 in (0..g.w).step_by(C) {
                    let acc = tile.at(y, x0);
                    let n = C.min(g.w - x0);
                    // Index loops over the tile with constant bounds (no iterators over it),
                    // a whole tile apart from the narrower last one of a row, so that the
                    // loops unroll and the accumulators stay in registers up to the stores.
                    let at = |o: usize| (a.oc0 + o) * plane + y * g.w + x0;
                    if x0 + C <= g.w {
                        #[allow(clippy::needless_range_loop)]
                        for o in 0..B {
                            if let Some(dst) = out.get_mut(at(o)..).and_then(<[f32]>::first_chunk_mut::<C>) {
                                for c in 0..C {
                                    a.store.put(&mut dst[c], acc[o][c] + bias[o]);
                                }
                            }
                        }
                    } else {
                        #[allow(clippy::needless_range_loop)]
                        for o in 0..B {
                            let dst = &mut out[at(o)..][..n];
                            for c in 0..C {
                                if let Some(d) = dst.get_mut(c) {
                                    a.store.put(d, acc[o][c] + bias[o]);
                                }
                            }
                        }
                    }
                }
            }
        }
        Pool::Mean2x2 => {
            let (ho, wo) = (g.h / 2, g.w / 2);
            for yo in 0..ho {
                for x0 in (0..g.w).step_by(C) {
                    // The top row's pair sums first, so that only one tile of
                    // accumulators is live at a time.
                    let top = tile.at(2 * yo, x0);
                    let mut pairs = [[0.0f32; C]; B];
                    #[allow(clippy::needless_range_loop)]
                    for o in 0..B {
                        for j in 0..C / 2 {
                            pairs[o][j] = (top[o][2 * j] + bias[o]) + (top[o][2 * j + 1] + bias[o]);
                        }
                    }
                    let bottom = tile.at(2 * yo + 1, x0);
                    let n = C.min(g.w - x0) / 2;
                    for o in 0..B {
                        let dst = &mut out[((a.oc0 + o) * ho + yo) * wo + x0 / 2..][..n];
                        let (bt, b) = (&bottom[o], bias[o]);
                        // j runs over the whole tile (constant indices into it, as above).
                        for j in 0..C / 2 {
                            if let Some(d) = dst.get_mut(j) {
                                let s = (pairs[o][j] + (bt[2 * j] + b)) + (bt[2 * j + 1] + b);
                                a.store.put(d, s / 4.0);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    /// The definition, term by term in the same order, with explicit bounds tests.
    pub(crate) fn naive(
        x: &[f32],
        s: Shape,
        taps: Taps,
        weight: &[f32],
        bias: Option<&[f32]>,
        c_out: usize,
    ) -> Vec<f32> {
        let (k, d) = (taps.k() as isize, taps.reach() as isize);
        let mut out = vec![0.0f32; c_out * s.h * s.w];
        for o in 0..c_out {
            for y in 0..s.h as isize {
                for xx in 0..s.w as isize {
                    let mut acc = 0.0f32;
                    for i in 0..s.c {
                        for ky in 0..k {
                            for kx in 0..k {
                                let (yy, xi) = (y + (ky - k / 2) * d, xx + (kx - k / 2) * d);
                                if yy < 0 || yy >= s.h as isize || xi < 0 || xi >= s.w as isize {
                                    continue;
                                }
                                let wv = weight[((o * s.c + i) * k as usize + ky as usize) * k as usize + kx as usize];
                                acc += wv * x[(i * s.h + yy as usize) * s.w + xi as usize];
                            }
                        }
                    }
                    out[(o * s.h + y as usize) * s.w + xx as usize] = acc + bias.map_or(0.0, |b| b[o]);
                }
            }
        }
        out
    }

    fn run(x: &[f32], s: Shape, taps: Taps, w: &[f32], b: Option<&[f32]>, c_out: usize) -> Vec<f32> {
        let mut scratch = vec![0.0; conv2d_scratch_len(s, taps).unwrap()];
        let mut out = vec![f32::NAN; c_out * s.h * s.w];
        conv2d(x, s, taps, w, b, &mut scratch, &mut out).unwrap();
        out
    }

    /// The convolution by micro-kernel `micro` (pad, then `conv_padded_with`), pooled and
    /// stored as asked, into a copy of `base`.
    #[allow(clippy::too_many_arguments)]
    fn run_with(
        micro: Micro,
        x: &[f32],
        s: Shape,
        taps: Taps,
        w: &[f32],
        b: Option<&[f32]>,
        c_out: usize,
        pool: Pool,
        store: Store,
        base: &[f32],
    ) -> Vec<f32> {
        let layout = PadLayout::new(s, taps.reach()).unwrap();
        let mut p = vec![0.0; layout.len()];
        pad_map(x, layout, &mut p, Map::Identity).unwrap();
        let mut wbuf = vec![0.0; weight_scratch_len(s.c, taps)];
        let mut out = base.to_vec();
        conv_padded_with(micro, &p, layout, taps, w, b, c_out, pool, store, &mut wbuf, &mut out).unwrap();
        out
    }

    const MICROS: [Micro; 2] = [Micro::Vector, Micro::Scalar];

    #[test]
    fn three_by_three_by_hand() {
        // One 3 x 3 channel 1..9, the kernel picks the centre plus twice the right neighbour.
        let x: Vec<f32> = (1..=9).map(|v| v as f32).collect();
        let mut w = [0.0f32; 9];
        w[4] = 1.0;
        w[5] = 2.0;
        let out = run(
            &x,
            Shape::new(1, 3, 3),
            Taps::Three { dilation: 1 },
            &w,
            Some(&[0.5]),
            1,
        );
        // Row 0: 1 + 2*2, 2 + 2*3, 3 + 0 (right neighbour is padding); plus 0.5.
        assert_eq!(out, [5.5, 8.5, 3.5, 14.5, 17.5, 6.5, 23.5, 26.5, 9.5]);
        // All-ones kernel without bias: each output is the sum of its 3 x 3 neighbourhood.
        let out = run(&x, Shape::new(1, 3, 3), Taps::Three { dilation: 1 }, &[1.0; 9], None, 1);
        assert_eq!(out, [12.0, 21.0, 16.0, 27.0, 45.0, 33.0, 24.0, 39.0, 28.0]);
    }

    #[test]
    fn dilation_two_reaches_two_columns_and_rows() {
        // 5 x 5 ramp; only the corner taps (ky, kx in {0, 2}) are 1.
        let x: Vec<f32> = (0..25).map(|v| v as f32).collect();
        let mut w = [0.0f32; 9];
        for t in [0, 2, 6, 8] {
            w[t] = 1.0;
        }
        let out = run(&x, Shape::new(1, 5, 5), Taps::Three { dilation: 2 }, &w, None, 1);
        // Centre (2, 2): (0,0) + (0,4) + (4,0) + (4,4) = 0 + 4 + 20 + 24.
        assert_eq!(out[12], 48.0);
        // (0, 0): only (2, 2) is inside.
        assert_eq!(out[0], 12.0);
        // (1, 1): (3, 3) only.
        assert_eq!(out[6], 18.0);
    }

    #[test]
    fn one_by_one_mixes_channels() {
        // Two channels of 2 x 2; out0 = 2 a - b + 1, out1 = b.
        let x = [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0, 40.0];
        let out = run(
            &x,
            Shape::new(2, 2, 2),
            Taps::One,
            &[2.0, -1.0, 0.0, 1.0],
            Some(&[1.0, 0.0]),
            2,
        );
        assert_eq!(out, [-7.0, -15.0, -23.0, -31.0, 10.0, 20.0, 30.0, 40.0]);
    }

    #[test]
    fn f16_weights_equal_their_f32_widening() {
        let s = Shape::new(3, 6, 20);
        let x: Vec<f32> = (0..s.c * s.h * s.w)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) / 7.0)
            .collect();
        let w16: Vec<half::f16> = (0..5 * 3 * 9)
            .map(|i| half::f16::from_f32(((i * 13 % 17) as f32 - 8.0) / 9.0))
            .collect();
        let b16: Vec<half::f16> = (0..5).map(|i| half::f16::from_f32(i as f32 * 0.1)).collect();
        let w32: Vec<f32> = w16.iter().map(|v| v.to_f32()).collect();
        let b32: Vec<f32> = b16.iter().map(|v| v.to_f32()).collect();
        let taps = Taps::Three { dilation: 2 };
        let mut scratch = vec![0.0; conv2d_scratch_len(s, taps).unwrap()];
        let mut out = vec![0.0; 5 * s.h * s.w];
        conv2d(&x, s, taps, &w16, Some(&b16), &mut scratch, &mut out).unwrap();
        assert_eq!(out, run(&x, s, taps, &w32, Some(&b32), 5));
    }

    #[test]
    fn bad_arguments_are_errors() {
        let s = Shape::new(2, 3, 4);
        let taps = Taps::Three { dilation: 1 };
        let x = [0.0; 24];
        let w = [0.0; 2 * 2 * 9];
        let mut scratch = vec![0.0; conv2d_scratch_len(s, taps).unwrap()];
        let mut out = [0.0; 24];
        assert!(matches!(
            conv2d(&x[..23], s, taps, &w, None, &mut scratch, &mut out),
            Err(NnError::Length { .. })
        ));
        assert!(matches!(
            conv2d(&x, s, taps, &w[..17], None, &mut scratch, &mut out),
            Err(NnError::Length {
                what: "conv weight",
                ..
            })
        ));
        assert!(matches!(
            conv2d(&x, s, taps, &w, Some(&[0.0]), &mut scratch, &mut out),
            Err(NnError::Length { what: "conv bias", .. })
        ));
        let short = scratch.len() - 1;
        assert!(matches!(
            conv2d(&x, s, taps, &w, None, &mut scratch[..short], &mut out),
            Err(NnError::ScratchTooSmall { .. })
        ));
        assert!(matches!(
            conv2d(&x, s, Taps::Three { dilation: 0 }, &w, None, &mut scratch, &mut out),
            Err(NnError::BadShape { .. })
        ));
        assert!(matches!(
            conv2d(&[], Shape::new(0, 3, 4), taps, &w, None, &mut scratch, &mut out),
            Err(NnError::BadShape { .. })
        ));
        assert!(matches!(
            conv2d(&x, s, taps, &w, None, &mut scratch, &mut out[..0]),
            Err(NnError::BadShape { .. }) | Err(NnError::Length { .. })
        ));
    }

    #[test]
    fn absurd_channel_counts_are_errors_not_overflows() {
        let layout = PadLayout::new(Shape::new(2, 2, 2), 1).unwrap();
        let p = vec![0.0; layout.len()];
        let mut wbuf = vec![0.0; weight_scratch_len(2, Taps::Three { dilation: 1 })];
        let mut out = [0.0; 8];
        let r = conv_padded(
            &p,
            layout,
            Taps::Three { dilation: 1 },
            &[0.0f32; 36],
            None::<&[f32]>,
            usize::MAX / 4,
            Pool::None,
            Store::Write,
            &mut wbuf,
            &mut out,
        );
        assert_eq!(
            r,
            Err(NnError::BadShape {
                what: "conv size overflows"
            })
        );
    }

    /// 2 x 2 mean of a CHW tensor in PyTorch's order.
    fn pool_ref(x: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for ch in 0..c {
            for i in 0..h / 2 {
                for j in 0..w / 2 {
                    let at = |y: usize, xx: usize| x[(ch * h + y) * w + xx];
                    let s = at(2 * i, 2 * j) + at(2 * i, 2 * j + 1);
                    out.push(((s + at(2 * i + 1, 2 * j)) + at(2 * i + 1, 2 * j + 1)) / 4.0);
                }
            }
        }
        out
    }

    fn taps_strategy() -> impl Strategy<Value = Taps> {
        prop_oneof![
            Just(Taps::One),
            Just(Taps::Three { dilation: 1 }),
            Just(Taps::Three { dilation: 2 }),
            Just(Taps::Three { dilation: 4 }),
            (3usize..6).prop_map(|dilation| Taps::Three { dilation }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Any shape, dilation, channel counts (blocks of 4 and the remainder), bias or not:
        /// identical to the naive sum (same order of additions, so bit for bit), by this
        /// build's kernel and by each micro-kernel (the scalar one is the firmware's).
        #[test]
        fn conv2d_matches_the_naive_sum(
            c_in in 1usize..6, c_out in 1usize..10, h in 1usize..8, w in 1usize..40,
            taps in taps_strategy(), with_bias in any::<bool>(), seed in any::<u64>(),
        ) {
            let s = Shape::new(c_in, h, w);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..s.c * h * w).map(|_| r.next()).collect();
            let wt: Vec<f32> = (0..c_out * c_in * taps.per_pair()).map(|_| r.next()).collect();
            let b: Vec<f32> = (0..c_out).map(|_| r.next()).collect();
            let bias = with_bias.then_some(b.as_slice());
            let want = naive(&x, s, taps, &wt, bias, c_out);
            prop_assert_eq!(&run(&x, s, taps, &wt, bias, c_out), &want);
            let base = vec![f32::NAN; want.len()];
            for micro in MICROS {
                let got = run_with(micro, &x, s, taps, &wt, bias, c_out, Pool::None, Store::Write, &base);
                prop_assert_eq!(&got, &want, "{:?}", micro);
            }
        }

        /// The fused pool and add equal the separate operations.
        #[test]
        fn fused_mean_pool_and_add_match_separate_steps(
            c_in in 1usize..5, c_out in 1usize..9, h2 in 1usize..4, w2 in 1usize..20,
            taps in taps_strategy(), seed in any::<u64>(),
        ) {
            let s = Shape::new(c_in, 2 * h2, 2 * w2);
            let mut r = crate::nn::kernels::tests::Lcg(seed);
            let x: Vec<f32> = (0..s.c * s.h * s.w).map(|_| r.next()).collect();
            let wt: Vec<f32> = (0..c_out * c_in * taps.per_pair()).map(|_| r.next()).collect();
            let b: Vec<f32> = (0..c_out).map(|_| r.next()).collect();
            let base: Vec<f32> = (0..c_out * h2 * w2).map(|_| r.next()).collect();

            let pooled = pool_ref(&naive(&x, s, taps, &wt, Some(&b), c_out), c_out, s.h, s.w);
            let want: Vec<f32> = base.iter().zip(&pooled).map(|(a, p)| a + p).collect();
            for micro in MICROS {
                let got = run_with(micro, &x, s, taps, &wt, Some(&b), c_out, Pool::Mean2x2, Store::Add, &base);
                prop_assert_eq!(&got, &want, "{:?}", micro);
            }
            // Adding without pooling, too.
            let full = naive(&x, s, taps, &wt, Some(&b), c_out);
            let base2: Vec<f32> = (0..full.len()).map(|_| r.next()).collect();
            let want2: Vec<f32> = base2.iter().zip(&full).map(|(a, v)| a + v).collect();
            for micro in MICROS {
                let got = run_with(micro, &x, s, taps, &wt, Some(&b), c_out, Pool::None, Store::Add, &base2);
                prop_assert_eq!(&got, &want2, "{:?}", micro);
            }
        }
    }
}
