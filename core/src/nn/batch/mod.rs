//! The batched host engine (feature `host-simd`): NCSNv2 on up to [`LANES`] samples per
//! forward pass, each tensor value a [`Lanes`] of one value per sample, so every kernel is a
//! vector operation across the batch and the convolutions keep 16 accumulators of 16
//! samples each in registers, with fused multiply-adds.
//!
//! The network's structure is the single-sample engine's (both run
//! `Ncsnv2::run` over their own `Engine` (module `engine`)); the kernels
//! (`kernels`) compute the same sums, but with fused multiply-adds and in another order,
//! so results agree with [`Ncsnv2::forward`] to rounding, not bit for bit (the host tests
//! bound the difference). The firmware never builds this module; bit-exact comparisons with
//! it use [`Ncsnv2::forward`].
//!
//! Memory is the caller's: [`BatchScratch`] holds [`lanes_len`] lanes per thread (the
//! single-sample plan's tensors, a padded input, a pre-pool output and Winograd's
//! transformed input, each value 16 samples wide: 1.6 MB for ngf 8 and 64 nodes), and one
//! [`PackedWeights`] ([`Ncsnv2::batch_weights_len`] f32 values, built once by
//! [`Ncsnv2::pack_batch_weights`]) serves every thread.
//!
//! The 3 x 3 convolutions with dilation 1 run by Winograd's F(4, 3) along the rows
//! (`winograd`): half the multiply-adds of the direct form. The rest (the dilated ones of
//! res3 and res4, the 1 x 1 shortcut, the end convolution's single output channel) run the
//! direct kernel: 4 output channels x 4 columns of 16-sample accumulators.

mod kernels;
mod layout;
mod winograd;

pub use kernels::Isa;

use super::engine::{Engine, Pre};
use super::kernels::conv::{Pool, Taps};
use super::kernels::{Store, mul_add};
use super::resolved::Conv;
use super::{Ncsnv2, NnError, Params, Shape, check_len, check_scratch};
use crate::arch::ROWS;
use crate::weights::TensorData;
use kernels::{ConvGeometry, LaneMap};
use layout::LaneLayout;

/// Samples per batched forward pass: one AVX-512 register of f32.
pub const LANES: usize = 16;

/// One tensor value of [`LANES`] samples (sample `b` in lane `b`), aligned to a cache line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes(pub [f32; LANES]);

impl Lanes {
    /// All lanes 0.
    pub const ZERO: Lanes = Lanes([0.0; LANES]);

    #[inline(always)]
    pub(crate) fn zip(&self, o: &Lanes, f: impl Fn(f32, f32) -> f32) -> Lanes {
        let mut r = Lanes::ZERO;
        for ((r, &a), &b) in r.0.iter_mut().zip(&self.0).zip(&o.0) {
            *r = f(a, b);
        }
        r
    }

    #[inline(always)]
    pub(crate) fn map(self, f: impl Fn(f32) -> f32) -> Lanes {
        // A plain loop, not `array::map`: that one is not inlined into the kernels compiled
        // for AVX-512, and its multiply-adds become library calls.
        let mut r = self;
        for v in r.0.iter_mut() {
            *v = f(*v);
        }
        r
    }

    #[inline(always)]
    fn add(&self, o: &Lanes) -> Lanes {
        self.zip(o, |a, b| a + b)
    }
}

/// `acc + a * b` lane by lane, fused or not: the multiply-add of both convolution paths.
#[inline(always)]
pub(crate) fn madd<const FUSED: bool>(acc: &mut Lanes, a: &Lanes, b: f32) {
    for (s, &x) in acc.0.iter_mut().zip(&a.0) {
        *s = mul_add::<FUSED>(x, b, *s);
    }
}

/// `F + 4 (F / 2)` (R1 to R5 of the single-sample plan), `F = 6 f n`; `None` on overflow.
const fn tensors_len(ngf: usize, nodes: usize) -> Option<usize> {
    let Some(full) = ngf.checked_mul(ROWS * nodes) else {
        return None;
    };
    full.checked_mul(3)
}

/// The largest padded input: `f` channels of `6 x (n + 2)` (3 x 3 at full resolution) or
/// `2f` of `3 x (n/2 + 8)` (dilation 4 at half resolution).
const fn pad_len(ngf: usize, nodes: usize) -> usize {
    let full = ngf * ROWS * (nodes + 2);
    let half = 2 * ngf * (ROWS / 2) * (nodes / 2 + 8);
    if full > half { full } else { half }
}

/// The lanes [`BatchScratch::lanes`] needs for `ngf` filters and `nodes` columns: the
/// tensors, the padded input, the full-resolution output of res2.0's pooled convolutions
/// (`2f x 6 x n`), a padded row (`n + 4`), the norm coefficients (`4f`) and the packed input and output
/// (`6 n` each). `usize::MAX` when the size overflows.
pub const fn lanes_len(ngf: usize, nodes: usize) -> usize {
    let Some(t) = tensors_len(ngf, nodes) else {
        return usize::MAX;
    };
    if ngf > usize::MAX / 64 || nodes > usize::MAX / 64 {
        return usize::MAX;
    }
    t + pad_len(ngf, nodes)
        + 2 * ngf * ROWS * nodes
        + nodes
        + 4
        + 4 * ngf
        + 2 * ROWS * nodes
        + wino_input_len(ngf, nodes)
        + wino_row_len(ngf, nodes)
}

/// The largest Winograd-transformed input: `T / M` times the largest convolution input
/// (`f x 6 x n`).
const fn wino_input_len(ngf: usize, nodes: usize) -> usize {
    winograd::T * ngf * ROWS * nodes.div_ceil(winograd::M)
}

/// The largest Winograd row buffer: `T c_out (w / M)` for `2f` channels of `n` columns.
const fn wino_row_len(ngf: usize, nodes: usize) -> usize {
    winograd::T * 2 * ngf * nodes.div_ceil(winograd::M)
}

/// The most convolutions a network may have for [`PackedWeights`] (NCSNv2 has 75).
const MAX_CONVS: usize = 96;

/// Where one convolution's packed weights lie in [`PackedWeights`].
#[derive(Clone, Copy, Debug, Default)]
struct Entry {
    /// Address and length of the convolution's weight tensor: its identity.
    key: (usize, usize),
    /// Offset and length of the packed weights.
    weights: (usize, usize),
    /// Offset of the widened bias (`c_out` values), if the convolution has one.
    bias: Option<usize>,
    /// Whether the packing is Winograd's (`winograd::pack_weights`).
    winograd: bool,
}

/// Every convolution's weights widened to f32 and packed once for the batched kernels
/// (blocks of 4 output channels; Winograd's transformed taps where it applies), in the
/// caller's buffer. Build with [`Ncsnv2::pack_batch_weights`]; read-only afterwards, so one
/// value serves every thread.
#[derive(Debug)]
pub struct PackedWeights<'p> {
    data: &'p [f32],
    entries: [Entry; MAX_CONVS],
    count: usize,
}

/// The identity of a convolution's weight tensor.
fn key_of(conv: &Conv<'_>) -> (usize, usize) {
    match conv.weight {
        TensorData::F32(w) => (w.as_ptr() as usize, w.len()),
        TensorData::F16(w) => (w.as_ptr() as usize, w.len()),
    }
}

/// Whether `conv` runs by Winograd in a network of `nodes` columns: 3 x 3 with dilation 1,
/// whole blocks of output channels, and whole row tiles at both widths (`n`, `n / 2`).
fn winograd_for(conv: &Conv<'_>, nodes: usize) -> bool {
    conv.taps == (Taps::Three { dilation: 1 })
        && winograd::applies(nodes / 2, conv.c_out)
        && winograd::applies(nodes, conv.c_out)
}

/// f32 values of `conv`'s packed weights (without the bias).
fn packed_weights_len(conv: &Conv<'_>, nodes: usize) -> usize {
    if winograd_for(conv, nodes) {
        winograd::weights_len(conv.c_out, conv.c_in)
    } else {
        conv.c_out * conv.c_in * conv.taps.k() * conv.taps.k()
    }
}

impl PackedWeights<'_> {
    /// The packed weights and bias of `conv`, and whether they are Winograd's.
    fn get(&self, conv: &Conv<'_>) -> Result<(&[f32], &[f32], bool), NnError> {
        let key = key_of(conv);
        let e = self.entries[..self.count]
            .iter()
            .find(|e| e.key == key)
            .ok_or(NnError::BadShape {
                what: "a convolution outside the packed weights",
            })?;
        let weights = self
            .data
            .get(e.weights.0..e.weights.0 + e.weights.1)
            .ok_or(NnError::BadShape { what: "packed weights" })?;
        let bias = match e.bias {
            Some(b) => self
                .data
                .get(b..b + conv.c_out)
                .ok_or(NnError::BadShape { what: "packed bias" })?,
            None => &[],
        };
        Ok((weights, bias, e.winograd))
    }
}

impl<'a> Ncsnv2<'a> {
    /// The f32 values [`Ncsnv2::pack_batch_weights`] needs for this network (about twice its
    /// parameter count: Winograd's packing has 6 values per kernel row of 3).
    pub fn batch_weights_len(&self) -> usize {
        let mut total = 0;
        self.for_each_conv(|c| {
            total += packed_weights_len(c, self.nodes()) + if c.bias.is_some() { c.c_out } else { 0 }
        });
        total
    }

    /// Packs every convolution's weights into `buf` (at least
    /// [`batch_weights_len`](Ncsnv2::batch_weights_len) values) for
    /// [`Ncsnv2::forward_batch`].
    ///
    /// Errors: [`NnError::ScratchTooSmall`] for a short `buf`.
    pub fn pack_batch_weights<'p>(&self, buf: &'p mut [f32]) -> Result<PackedWeights<'p>, NnError> {
        let need = self.batch_weights_len();
        check_scratch(buf.len(), need)?;
        let mut entries = [Entry::default(); MAX_CONVS];
        let (mut count, mut at, mut failed) = (0usize, 0usize, false);
        let nodes = self.nodes();
        self.for_each_conv(|conv| {
            if count == MAX_CONVS {
                failed = true;
                return;
            }
            let winograd = winograd_for(conv, nodes);
            let n = packed_weights_len(conv, nodes);
            let src = conv.weight;
            let dst = &mut buf[at..at + n];
            if winograd {
                winograd::pack_weights(|i| src.at(i), conv.c_out, conv.c_in, dst);
            } else {
                kernels::pack_weights(
                    |i| src.at(i),
                    conv.c_out,
                    conv.c_in * conv.taps.k() * conv.taps.k(),
                    dst,
                );
            }
            let mut e = Entry {
                key: key_of(conv),
                weights: (at, n),
                bias: None,
                winograd,
            };
            at += n;
            if let Some(b) = conv.bias {
                for (i, v) in buf[at..at + conv.c_out].iter_mut().enumerate() {
                    *v = b.at(i);
                }
                e.bias = Some(at);
                at += conv.c_out;
            }
            entries[count] = e;
            count += 1;
        });
        if failed {
            return Err(NnError::UnsupportedNetwork { ngf: self.ngf(), nodes });
        }
        Ok(PackedWeights {
            data: &buf[..need],
            entries,
            count,
        })
    }
}

/// The caller's memory for [`Ncsnv2::forward_batch`].
#[derive(Debug)]
pub struct BatchScratch<'s> {
    /// At least [`lanes_len`] values; overwritten.
    pub lanes: &'s mut [Lanes],
}

/// The batched engine's buffers and instruction set.
struct LaneKit<'s> {
    isa: Isa,
    p: &'s mut [Lanes],
    wino_input: &'s mut [Lanes],
    wino_row: &'s mut [Lanes],
    pooled: &'s mut [Lanes],
    row: &'s mut [Lanes],
    norm: &'s mut [Lanes],
    packed: &'s PackedWeights<'s>,
    /// Whether `wino_input` holds the transformed input of the convolution about to run
    /// (written by `pad_for` for a convolution by Winograd), rather than `p` its padded one.
    u_ready: bool,
}

/// `params` widened into the front of `dst`; returns that part.
fn widen_into<'d>(params: TensorData<'_>, dst: &'d mut [f32]) -> Result<&'d [f32], NnError> {
    let n = params.count();
    check_scratch(dst.len(), n)?;
    let out = &mut dst[..n];
    for (i, v) in out.iter_mut().enumerate() {
        *v = params.at(i);
    }
    Ok(out)
}

impl LaneKit<'_> {
    /// `conv` of the padded input into `out` (its full-resolution output), stored by
    /// `store`: by Winograd F(4, 3) where it was packed so, else directly.
    fn conv_into(
        &mut self,
        conv: &Conv<'_>,
        layout: LaneLayout,
        store: Store,
        out: &mut [Lanes],
    ) -> Result<(), NnError> {
        let (weights, bias, wino) = self.packed.get(conv)?;
        let w = layout.shape.w;
        if wino {
            if !winograd::applies(w, conv.c_out) {
                return Err(NnError::BadShape {
                    what: "Winograd tiles on this width",
                });
            }
            let u_len = winograd::input_len(layout.shape);
            check_scratch(self.wino_input.len(), u_len)?;
            check_scratch(self.wino_row.len(), winograd::row_len(conv.c_out, w))?;
            let u = &mut self.wino_input[..u_len];
            if !self.u_ready {
                kernels::winograd_input(self.isa, self.p, layout, u);
            }
            self.u_ready = false;
            kernels::winograd_conv(
                self.isa,
                u,
                layout.shape,
                weights,
                bias,
                conv.c_out,
                store,
                self.wino_row,
                out,
            );
        } else {
            let g = ConvGeometry {
                layout,
                taps: conv.taps,
                c_out: conv.c_out,
            };
            kernels::conv(self.isa, self.p, g, weights, bias, store, out);
        }
        Ok(())
    }

    fn layout_for(conv: &Conv<'_>, shape: Shape) -> Result<LaneLayout, NnError> {
        if shape.c != conv.c_in || shape.is_empty() {
            return Err(NnError::BadShape {
                what: "convolution input channels",
            });
        }
        let halo = conv.taps.reach();
        if halo > kernels::MAX_HALO {
            return Err(NnError::BadShape {
                what: "dilation above 8",
            });
        }
        let layout = LaneLayout { shape, halo };
        Ok(layout)
    }
}

impl Engine for LaneKit<'_> {
    type E = Lanes;
    type Layout = LaneLayout;

    fn pad_for(&mut self, conv: &Conv<'_>, x: &[Lanes], shape: Shape, pre: Pre<'_, '_>) -> Result<LaneLayout, NnError> {
        let layout = Self::layout_for(conv, shape)?;
        check_len("convolution input", x.len(), shape.valid_len("convolution input")?)?;
        check_scratch(self.p.len(), layout.len())?;
        let map = match pre {
            Pre::Identity => LaneMap::Identity,
            Pre::Elu => LaneMap::Elu,
            Pre::Affine { a, b } => LaneMap::Affine { a, b },
            Pre::NormElu(nm) => {
                let c = shape.c;
                if !(2..=kernels::MAX_NORM_CHANNELS).contains(&c) {
                    return Err(NnError::BadShape {
                        what: "instance norm channels",
                    });
                }
                check_scratch(self.norm.len(), 2 * c)?;
                let mut params = [0f32; 3 * kernels::MAX_NORM_CHANNELS];
                let (alpha, rest) = params.split_at_mut(c);
                let (gamma, rest) = rest.split_at_mut(c);
                let alpha = widen_into(nm.alpha, alpha)?;
                let gamma = widen_into(nm.gamma, gamma)?;
                let beta = widen_into(nm.beta, &mut rest[..c])?;
                if alpha.len() != c || gamma.len() != c || beta.len() != c {
                    return Err(NnError::BadShape {
                        what: "instance norm parameters",
                    });
                }
                kernels::norm_coefficients(self.isa, x, shape, alpha, gamma, beta, self.norm);
                LaneMap::NormElu { coeffs: self.norm }
            }
        };
        let (_, _, wino) = self.packed.get(conv)?;
        self.u_ready = wino && winograd::applies(shape.w, conv.c_out);
        if self.u_ready {
            let u_len = winograd::input_len(shape);
            check_scratch(self.wino_input.len(), u_len)?;
            kernels::pad_map_winograd(self.isa, x, layout, &mut self.wino_input[..u_len], map);
        } else {
            kernels::pad_map(self.isa, x, layout, self.p, map);
        }
        Ok(layout)
    }

    fn max_pool_for(&mut self, conv: &Conv<'_>, x: &[Lanes], shape: Shape) -> Result<LaneLayout, NnError> {
        let layout = Self::layout_for(conv, shape)?;
        check_len("max pool input", x.len(), shape.valid_len("max pool input")?)?;
        check_scratch(self.p.len(), layout.len())?;
        check_scratch(self.row.len(), shape.w + 4)?;
        kernels::max_pool5x5_padded(self.isa, x, layout, self.row, self.p);
        self.u_ready = false;
        Ok(layout)
    }

    fn conv(
        &mut self,
        conv: &Conv<'_>,
        layout: LaneLayout,
        pool: Pool,
        store: Store,
        out: &mut [Lanes],
    ) -> Result<(), NnError> {
        let Shape { c: c_in, h, w } = layout.shape;
        let k = conv.taps.k();
        check_len("conv weight", conv.weight.count(), conv.c_out * c_in * k * k)?;
        if let Taps::Three { dilation: 0 } = conv.taps {
            return Err(NnError::BadShape { what: "dilation 0" });
        }
        let full = conv.c_out * h * w;
        match pool {
            Pool::None => {
                check_len("conv output", out.len(), full)?;
                self.conv_into(conv, layout, store, out)
            }
            Pool::Mean2x2 => {
                if h % 2 != 0 || w % 2 != 0 {
                    return Err(NnError::BadShape {
                        what: "mean pool of an odd size",
                    });
                }
                check_len("conv output", out.len(), full / 4)?;
                check_scratch(self.pooled.len(), full)?;
                let t = core::mem::take(&mut self.pooled);
                let r = self.conv_into(conv, layout, Store::Write, &mut t[..full]);
                kernels::mean_pool2x2(self.isa, &t[..full], Shape::new(conv.c_out, h, w), store, out);
                self.pooled = t;
                r
            }
        }
    }

    fn elu_in_place(&mut self, x: &mut [Lanes]) {
        kernels::elu_in_place(self.isa, x);
    }

    fn add_assign(&mut self, x: &mut [Lanes], t: &[Lanes]) {
        kernels::add(self.isa, x, t);
    }

    fn upsample_add(
        &mut self,
        src: &[Lanes],
        shape: Shape,
        h_out: usize,
        w_out: usize,
        dst: &mut [Lanes],
    ) -> Result<(), NnError> {
        check_len("upsample input", src.len(), shape.valid_len("upsample input")?)?;
        check_len(
            "upsample output",
            dst.len(),
            Shape::new(shape.c, h_out, w_out).valid_len("upsample output")?,
        )?;
        kernels::upsample_add(self.isa, src, shape, h_out, w_out, dst);
        Ok(())
    }

    fn divide(&mut self, out: &mut [Lanes], sigma: f32) {
        kernels::divide(self.isa, out, sigma);
    }
}

impl Ncsnv2<'_> {
    /// The score `s(x_b, sigma)` of `xs.len() / (6 n)` images at once (1 to [`LANES`]), on
    /// the batched engine with the instruction set `isa` (usually [`Isa::detect`]).
    ///
    /// - `xs`: the scaled images `[count, 6, n]`, row-major, as [`Ncsnv2::forward`]'s `x`.
    /// - `sigma`: the noise level (> 0, finite), the same for every image.
    /// - `out`: `[count, 6, n]`, the scores.
    ///
    /// Agrees with [`Ncsnv2::forward`] to rounding (module docs). Errors: as
    /// [`Ncsnv2::forward`], [`NnError::Length`] when `xs` is not 1 to 16 images, and
    /// [`NnError::UnsupportedNetwork`] for ngf above 64, more than 256 nodes, or a family
    /// whose images do not have the ballistic family's six rows.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_batch(
        &self,
        isa: Isa,
        packed: &PackedWeights<'_>,
        xs: &[f32],
        sigma: f32,
        scratch: &mut BatchScratch<'_>,
        out: &mut [f32],
    ) -> Result<(), NnError> {
        let (f, n) = (self.ngf(), self.nodes());
        // The lane layout is planned for the ballistic family's six rows; other families run
        // on the single-image path.
        if self.rows() != ROWS {
            return Err(NnError::UnsupportedNetwork { ngf: f, nodes: n });
        }
        let image = ROWS * n;
        let count = xs.len() / image;
        if count == 0 || count > LANES || !xs.len().is_multiple_of(image) {
            return Err(NnError::Length {
                what: "batch of network inputs",
                expected: LANES * image,
                got: xs.len(),
            });
        }
        check_len("batch of network outputs", out.len(), xs.len())?;
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(NnError::BadSigma);
        }
        if 2 * f > kernels::MAX_NORM_CHANNELS || n > kernels::MAX_NODES {
            return Err(NnError::UnsupportedNetwork { ngf: f, nodes: n });
        }
        let need = lanes_len(f, n);
        check_scratch(scratch.lanes.len(), need)?;
        let t_len = tensors_len(f, n).ok_or(NnError::UnsupportedNetwork { ngf: f, nodes: n })?;
        let (tensors, rest) = scratch.lanes.split_at_mut(t_len);
        let (p, rest) = rest.split_at_mut(pad_len(f, n));
        let (pooled, rest) = rest.split_at_mut(2 * f * ROWS * n);
        let (row, rest) = rest.split_at_mut(n + 4);
        let (norm, rest) = rest.split_at_mut(4 * f);
        let (x_in, rest) = rest.split_at_mut(image);
        let (y_out, rest) = rest.split_at_mut(image);
        let (wino_input, rest) = rest.split_at_mut(wino_input_len(f, n));
        let wino_row = &mut rest[..wino_row_len(f, n)];
        // Unused lanes hold a mid-range image, so that they stay finite.
        for (i, v) in x_in.iter_mut().enumerate() {
            for (b, l) in v.0.iter_mut().enumerate() {
                *l = if b < count { xs[b * image + i] } else { 0.5 };
            }
        }
        let mut k = LaneKit {
            isa,
            p,
            wino_input,
            wino_row,
            pooled,
            row,
            norm,
            packed,
            u_ready: false,
        };
        self.run(&mut k, x_in, sigma, tensors, y_out)?;
        for (i, v) in y_out.iter().enumerate() {
            for b in 0..count {
                out[b * image + i] = v.0[b];
            }
        }
        Ok(())
    }
}

/// The batched engine as the samplers' network call ([`crate::langevin::Score`]): any
/// number of images, [`LANES`] per forward pass.
#[derive(Debug)]
pub struct BatchScore<'n, 'a, 's> {
    /// The network.
    pub net: &'n Ncsnv2<'a>,
    /// The kernels' instruction set ([`Isa::detect`]).
    pub isa: Isa,
    /// The network's packed weights ([`Ncsnv2::pack_batch_weights`]).
    pub packed: &'n PackedWeights<'n>,
    /// The engine's memory.
    pub scratch: BatchScratch<'s>,
}

impl crate::langevin::Score for BatchScore<'_, '_, '_> {
    fn nodes(&self) -> usize {
        self.net.nodes()
    }

    fn score(&mut self, xs: &[f32], sigma: f32, out: &mut [f32]) -> Result<(), NnError> {
        let chunk = LANES * ROWS * self.net.nodes();
        check_len("batch of network outputs", out.len(), xs.len())?;
        for (x, o) in xs.chunks(chunk).zip(out.chunks_mut(chunk)) {
            self.net
                .forward_batch(self.isa, self.packed, x, sigma, &mut self.scratch, o)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::kernels::tests::Lcg;
    use crate::nn::ncsnv2::tests::{net, random_weights};
    use crate::weights::{Shape as WShape, Tensor};
    use std::collections::HashMap;
    use std::string::String;
    use std::vec;
    use std::vec::Vec;

    /// The largest difference of `got` from `want`, relative to the largest `|want|`.
    fn relative_error(got: &[f32], want: &[f32]) -> f64 {
        let scale = want.iter().fold(0f64, |m, v| m.max(f64::from(v.abs())));
        got.iter()
            .zip(want)
            .fold(0f64, |m, (a, b)| m.max(f64::from((a - b).abs())))
            / scale
    }

    /// Every instruction set this CPU has, and a count of images that leaves lanes unused.
    fn isas() -> Vec<Isa> {
        let mut v = vec![Isa::PORTABLE];
        v.extend(Isa::avx2());
        if !v.contains(&Isa::detect()) {
            v.push(Isa::detect());
        }
        v
    }

    #[test]
    fn batch_forward_agrees_with_the_single_sample_forward() {
        let (ngf, nodes) = (8usize, 64usize);
        let w32 = random_weights(ngf as u32, 0xba7c);
        let w16: HashMap<String, (Vec<u32>, Vec<half::f16>)> = w32
            .iter()
            .map(|(k, (d, v))| {
                (
                    k.clone(),
                    (d.clone(), v.iter().map(|&x| half::f16::from_f32(x)).collect()),
                )
            })
            .collect();
        let net32 = net(ngf, nodes, &w32);
        let net16 = Ncsnv2::from_tensors(ngf, nodes, |name| {
            let (d, v) = w16.get(name)?;
            Some(Tensor {
                shape: WShape::new(d)?,
                data: TensorData::F16(v),
            })
        })
        .expect("f16 network");
        let image = 6 * nodes;
        let mut rng = Lcg(11);
        let xs: Vec<f32> = (0..LANES * image).map(|_| 0.5 + 0.5 * rng.next()).collect();
        let mut lanes = vec![Lanes::ZERO; lanes_len(ngf, nodes)];
        let mut buf32 = vec![0f32; net32.batch_weights_len()];
        let packed32 = net32.pack_batch_weights(&mut buf32).unwrap();
        let mut buf16 = vec![0f32; net16.batch_weights_len()];
        let packed16 = net16.pack_batch_weights(&mut buf16).unwrap();
        assert_eq!(packed32.count, 75, "every convolution of NCSNv2 packed");
        // Weights packed for another network are refused, not misused.
        let mut lanes0 = vec![Lanes::ZERO; lanes_len(ngf, nodes)];
        let mut out0 = vec![0f32; 6 * nodes];
        let wrong = net32.forward_batch(
            Isa::PORTABLE,
            &packed16,
            &vec![0.5; 6 * nodes],
            1.0,
            &mut BatchScratch { lanes: &mut lanes0 },
            &mut out0,
        );
        assert!(matches!(wrong, Err(NnError::BadShape { .. })), "{wrong:?}");
        let mut tiny = vec![0f32; 10];
        assert!(matches!(
            net32.pack_batch_weights(&mut tiny),
            Err(NnError::ScratchTooSmall { .. })
        ));
        let mut single = vec![0f32; Ncsnv2::scratch_len(ngf, nodes)];
        for (net, packed) in [(&net32, &packed32), (&net16, &packed16)] {
            for sigma in [10.0f32, 0.3, 0.001] {
                let mut want = vec![0f32; xs.len()];
                for (x, o) in xs.chunks(image).zip(want.chunks_mut(image)) {
                    net.forward(x, sigma, &mut single, o).unwrap();
                }
                for isa in isas() {
                    for count in [LANES, 5, 1] {
                        let mut got = vec![0f32; count * image];
                        let mut s = BatchScratch { lanes: &mut lanes };
                        net.forward_batch(isa, packed, &xs[..count * image], sigma, &mut s, &mut got)
                            .unwrap();
                        let err = relative_error(&got, &want[..count * image]);
                        assert!(
                            err < 1e-6,
                            "{isa:?}, {count} images, sigma {sigma}: relative error {err:e}"
                        );
                    }
                }
            }
        }
    }
}
