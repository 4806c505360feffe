//! The register-blocked scalar micro-kernel, for single-issue cores with 32 f32 registers and
//! no f32 vectors (the Cortex-M4F's FPv4-SP).
//!
//! A tile is `B` output channels (4, or 1 for the last channels of a layer) x [`COLS`] = 4
//! columns of one output row: 16 accumulators, which stay in registers for the whole sum over
//! input channels and taps. Each tap loads its 4 weights and its 4 inputs (once for the taps
//! of a row that share them) and issues 16 multiply-accumulates (`VMLA.F32`): at most 24
//! instructions for 16 terms, where a column vector of accumulators kept in memory needs a
//! load and a store of the accumulator for every term on such a core.
//!
//! The dilation is made a constant for the three values NCSNv2 uses (1, 2, 4), so that every
//! tap's offset is a constant and the compiler proves each inner index in bounds (and loads
//! an input shared by two taps once); other dilations run the same code with the dilation
//! as a variable. Only the rows of taps inside the image are visited (found once per tile).
//!
//! Pure Rust, no `asm!`: the crate has no `unsafe` on the firmware's path, and the compiler's
//! code for this loop nest is what `cargo xtask fw --count` measures.

use super::{BlockArgs, Geometry, Tile, rows_in_image, store_tiles};

/// Columns per tile.
pub(super) const COLS: usize = 4;

/// The block, with the dilation specialised (the `match` is resolved for each `K` at compile
/// time; the arms inline [`columns`]).
// Not inlined into `conv_padded`: one copy serves both weight types (the weights are
// already widened), which keeps the firmware's flash down.
#[inline(never)]
pub(super) fn block<const B: usize, const K: usize>(a: BlockArgs<'_>, bias: [f32; B], wb: &[f32], out: &mut [f32]) {
    // SPAN = COLS + (K - 1) D, the inputs one tap row reads (0: not a constant).
    match (K, a.geo.d) {
        (1, _) => columns::<B, K, 1, 4>(a, bias, wb, out),
        (3, 1) => columns::<B, K, 1, 6>(a, bias, wb, out),
        (3, 2) => columns::<B, K, 2, 8>(a, bias, wb, out),
        (3, 4) => columns::<B, K, 4, 12>(a, bias, wb, out),
        _ => columns::<B, K, 0, 0>(a, bias, wb, out),
    }
}

/// The block in tiles of [`COLS`] columns, with dilation `D` and `SPAN = COLS + (K - 1) D`
/// inputs per tap row, or the layer's own dilation (`a.geo.d`) for `D = 0`. (For 1 x 1 the
/// dilation is not used; a `SPAN` other than that sum, as in the arms of [`block`] that a
/// `K` never takes, is not used either.)
#[inline(always)]
fn columns<const B: usize, const K: usize, const D: usize, const SPAN: usize>(
    a: BlockArgs<'_>,
    bias: [f32; B],
    wb: &[f32],
    out: &mut [f32],
) {
    store_tiles::<B, COLS, true>(a, bias, out, Sums::<B, K, D, SPAN> { p: a.p, g: a.geo, wb });
}

/// The convolution sums (without bias) of output channels `0..B` of the block at row `y`,
/// columns `x0 .. x0 + COLS` (columns past `w` read the zero tail of the padded rows), in the
/// definition's order: input channel, then tap row, then tap column. `D`, `SPAN` as in
/// [`columns`].
#[inline(always)]
fn tile<const B: usize, const K: usize, const D: usize, const SPAN: usize>(
    p: &[f32],
    g: Geometry,
    y: usize,
    x0: usize,
    wb: &[f32],
) -> [[f32; COLS]; B] {
    let d = if D == 0 { g.d } else { D };
    let mut acc = [[0.0f32; COLS]; B];
    let span = COLS + (K - 1) * d;
    let reach = (K / 2) * d;
    let (ky_lo, ky_hi) = rows_in_image::<K>(y, d, g.h);
    // wb as one [f32; B] per (input channel, tap), [c_in][K][K], and the weights of the
    // in-image tap rows of channel i as [f32; B] triples: one check per channel.
    let (mut taps, _) = wb.as_chunks::<B>();
    let mut row0 = g.col0 + x0 + (y + ky_lo * d - reach) * g.stride;
    for _ in 0..g.c_in {
        let Some((wi, rest)) = taps.split_at_checked(K * K) else {
            break; // unreachable: wb holds c_in K K taps
        };
        taps = rest;
        let Some(wrows) = wi.get(ky_lo * K..ky_hi * K) else {
            break; // unreachable: ky_lo <= ky_hi <= K
        };
        acc = channel::<B, K, SPAN>(acc, p, row0, d * g.stride, span, d, wrows);
        row0 += g.plane;
    }
    acc
}

/// `acc` plus the terms of one input channel: tap rows `wrows` (`K` taps of `B` weights
/// each), the first one's inputs at `p[row0..]`, the next ones `row_step` further each.
#[inline(always)]
fn channel<const B: usize, const K: usize, const SPAN: usize>(
    mut acc: [[f32; COLS]; B],
    p: &[f32],
    row0: usize,
    row_step: usize,
    span: usize,
    d: usize,
    wrows: &[[f32; B]],
) -> [[f32; COLS]; B] {
    let mut start = row0;
    for w in wrows.chunks_exact(K) {
        // One check for the row's inputs; inside, every offset is a constant (for
        // constant D) into slices of constant length.
        let Some(r) = tap_row::<SPAN>(p, start, span) else {
            break; // unreachable: the caller validated the padded layout
        };
        for (kx, w) in w.iter().enumerate() {
            let Some(s) = r.get(kx * d..).and_then(<[f32]>::first_chunk::<COLS>) else {
                break; // unreachable: r holds COLS + (K - 1) d values
            };
            #[allow(clippy::needless_range_loop)] // both indices are the point here
            for o in 0..B {
                for c in 0..COLS {
                    acc[o][c] += w[o] * s[c];
                }
            }
        }
        start += row_step;
    }
    acc
}

/// The `span` inputs of `p` from `start` (a constant number where `SPAN` equals `span`, a
/// comparison the compiler resolves when the dilation is a constant).
#[inline(always)]
fn tap_row<const SPAN: usize>(p: &[f32], start: usize, span: usize) -> Option<&[f32]> {
    if SPAN != span {
        p.get(start..start.checked_add(span)?)
    } else {
        // Two comparisons, and the slice's length is a constant for what follows.
        p.get(start..)?.first_chunk::<SPAN>().map(|r| r.as_slice())
    }
}

/// [`tile`] as a [`Tile`].
struct Sums<'a, const B: usize, const K: usize, const D: usize, const SPAN: usize> {
    p: &'a [f32],
    g: Geometry,
    wb: &'a [f32],
}

impl<const B: usize, const K: usize, const D: usize, const SPAN: usize> Tile<B, COLS> for Sums<'_, B, K, D, SPAN> {
    #[inline(always)]
    fn at(&self, y: usize, x0: usize) -> [[f32; COLS]; B] {
        tile::<B, K, D, SPAN>(self.p, self.g, y, x0, self.wb)
    }
}
