//! The column-vector micro-kernel: a tile of [`COLS`] columns of one output row for each of a
//! block's output channels, the column loop innermost so that LLVM vectorises it; each tap a
//! contiguous [`COLS`]-wide load from the padded input.

use super::super::pad::TILE;
use super::{BlockArgs, Geometry, Tile, rows_in_image, store_tiles};

/// Columns per micro-kernel tile of this build (divides [`TILE`], the padded rows'
/// rounding): 16 where 256-bit vectors exist (4 x 16 accumulators fit AVX2's 16 and
/// AVX-512's 32 registers), 8 elsewhere (SSE2's 16 registers hold 4 x 8; 4 x 16 spills and
/// measured 10-20 % slower). The host fast path ([`host_simd`](crate::nn::host_simd)) uses
/// 16 with AVX2 picked at run time. The tiling never changes a result: every output sums the
/// same terms in the same order.
#[cfg(any(target_feature = "avx2", target_feature = "avx512f"))]
pub const COLS: usize = 16;
/// Columns per micro-kernel tile (see the AVX2 variant).
#[cfg(not(any(target_feature = "avx2", target_feature = "avx512f")))]
pub const COLS: usize = 8;
const _: () = assert!(TILE.is_multiple_of(COLS) && TILE.is_multiple_of(16));

/// The block with this build's [`COLS`], or, with the `host-simd` feature on an x86-64 CPU
/// that has AVX2 (checked at run time), the same code compiled for AVX2 with 16 columns.
#[inline(always)]
pub(super) fn block<const B: usize, const K: usize>(a: BlockArgs<'_>, bias: [f32; B], wb: &[f32], out: &mut [f32]) {
    #[cfg(all(feature = "host-simd", target_arch = "x86_64", not(target_feature = "avx2")))]
    #[allow(unsafe_code)]
    // host builds with `host-simd` only (with the padded copy's), see below
    if crate::nn::host_simd::avx2_enabled() {
        // SAFETY: `block_avx2` is `columns` compiled with `#[target_feature(enable = "avx2")]`,
        // which is sound to call exactly when the CPU supports AVX2; `avx2_enabled` has just
        // checked that at run time (std's `is_x86_feature_detected!`). The `peers` benchmark
        // shows the gain (about 1.7x per forward pass on this machine's cores).
        unsafe { block_avx2::<B, K>(a, bias, wb, out) };
        return;
    }
    columns::<B, K, COLS>(a, bias, wb, out)
}

/// [`columns`] for AVX2 (16 columns, 256-bit vectors): `columns` is inlined here, so it is
/// compiled with the feature; it still multiplies and adds separately (no FMA), so every
/// result is bit-identical to the portable code's.
#[cfg(all(feature = "host-simd", target_arch = "x86_64", not(target_feature = "avx2")))]
#[target_feature(enable = "avx2")]
fn block_avx2<const B: usize, const K: usize>(a: BlockArgs<'_>, bias: [f32; B], wb: &[f32], out: &mut [f32]) {
    columns::<B, K, 16>(a, bias, wb, out)
}

/// The block in tiles of `C` columns.
// Inlined into `block_avx2` with the host fast path so that it is compiled for AVX2 there;
// without the feature the portable build is unchanged.
#[cfg_attr(feature = "host-simd", inline(always))]
fn columns<const B: usize, const K: usize, const C: usize>(
    a: BlockArgs<'_>,
    bias: [f32; B],
    wb: &[f32],
    out: &mut [f32],
) {
    store_tiles::<B, C, false>(a, bias, out, Sums::<B, K, C> { p: a.p, g: a.geo, wb });
}

/// The convolution sums (without bias) of output channels `0..B` of the block at row `y`,
/// columns `x0 .. x0 + C` (columns past `w` read the zero tail of the padded rows).
#[inline(always)]
fn tile<const B: usize, const K: usize, const C: usize>(
    p: &[f32],
    g: Geometry,
    y: usize,
    x0: usize,
    wb: &[f32],
) -> [[f32; C]; B] {
    let mut acc = [[0.0f32; C]; B];
    let span = C + (K - 1) * g.d;
    let reach = (K / 2) * g.d;
    let (ky_lo, ky_hi) = rows_in_image::<K>(y, g.d, g.h);
    let first = g.col0 + x0;
    for i in 0..g.c_in {
        // A constant trip count (skipping the off-image taps inside) keeps the loop nest
        // fully unrolled. LLVM's AVX-512 code went scalar (5x slower) with a loop over
        // ky_lo..ky_hi, and again with chunks_exact over the planes: check the `nn` bench
        // with `-C target-cpu=native` after touching this loop.
        for ky in 0..K {
            if ky < ky_lo || ky >= ky_hi {
                continue;
            }
            let start = i * g.plane + (y + ky * g.d - reach) * g.stride + first;
            let r = &p[start..start + span];
            let wk_row = &wb[(i * K + ky) * K * B..][..K * B];
            for kx in 0..K {
                // Fixed-size views: the loops below have constant trip counts, and the one
                // over columns is the innermost, so it is the one that vectorises (with
                // slices, LLVM's AVX-512 cost model preferred gathers across channels).
                let Some(seg) = r[kx * g.d..].first_chunk::<C>() else {
                    continue; // unreachable: r holds span = C + (K - 1) d values
                };
                let Some(wk) = wk_row[kx * B..].first_chunk::<B>() else {
                    continue; // unreachable: wk_row holds K * B values
                };
                #[allow(clippy::needless_range_loop)] // as in fma_row
                for o in 0..B {
                    fma_row(&mut acc[o], wk[o], seg);
                }
            }
        }
    }
    acc
}

/// [`tile`] as a [`Tile`].
struct Sums<'a, const B: usize, const K: usize, const C: usize> {
    p: &'a [f32],
    g: Geometry,
    wb: &'a [f32],
}

impl<const B: usize, const K: usize, const C: usize> Tile<B, C> for Sums<'_, B, K, C> {
    #[inline(always)]
    fn at(&self, y: usize, x0: usize) -> [[f32; C]; B] {
        tile::<B, K, C>(self.p, self.g, y, x0, self.wb)
    }
}

/// `acc += w * seg`, column by column.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops: with zip() LLVM vectorises the wrong loop
fn fma_row<const C: usize>(acc: &mut [f32; C], w: f32, seg: &[f32; C]) {
    for i in 0..C {
        acc[i] += w * seg[i];
    }
}
