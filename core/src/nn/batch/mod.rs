//! The batched host engine (feature `host-simd`): NCSNv2 on up to [`LANES`] samples per
//! forward pass, each tensor value a [`Lanes`] of one value per sample, so every kernel is a
//! vector operation across the batch and the convolution keeps 4 output channels x 4
//! columns of 16-sample accumulators in registers with fused multiply-adds.
//!
//! The network's structure is the single-sample engine's (both run
//! `Ncsnv2::run` over their own [`Engine`](super::engine)); the kernels
//! (`kernels`) compute the same sums, but with fused multiply-adds and in another order,
//! so results agree with [`Ncsnv2::forward`] to rounding, not bit for bit (the host tests
//! bound the difference). The firmware never builds this module; bit-exact comparisons with
//! it use [`Ncsnv2::forward`].
//!
//! Memory is the caller's: [`BatchScratch`] holds [`lanes_len`] lanes (3 F + a padded input
//! + one pre-pool output, as for one sample but 16 values wide: 1.3 MB for ngf 8 and 64
//! nodes) and [`weights_len`] f32 values for one convolution's widened weights.

mod kernels;

pub use kernels::Isa;

use super::engine::{Engine, Pre};
use super::kernels::Store;
use super::kernels::conv::{Pool, Taps};
use super::ncsnv2::{Conv, ROWS};
use super::{NnError, Ncsnv2, Params, Shape, check_len, check_scratch};
use crate::weights::TensorData;
use kernels::{ConvGeometry, LaneLayout, LaneMap};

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
    t + pad_len(ngf, nodes) + 2 * ngf * ROWS * nodes + nodes + 4 + 4 * ngf + 2 * ROWS * nodes
}

/// The f32 values [`BatchScratch::weights`] needs: the largest convolution's weights and
/// bias (`2f x 2f x 3 x 3 + 2f`).
pub const fn weights_len(ngf: usize) -> usize {
    let f2 = ngf.saturating_mul(2);
    f2.saturating_mul(f2).saturating_mul(9).saturating_add(f2)
}

/// The caller's memory for [`Ncsnv2::forward_batch`].
#[derive(Debug)]
pub struct BatchScratch<'s> {
    /// At least [`lanes_len`] values; overwritten.
    pub lanes: &'s mut [Lanes],
    /// At least [`weights_len`] values; overwritten.
    pub weights: &'s mut [f32],
}

/// The batched engine's buffers and instruction set.
struct LaneKit<'s> {
    isa: Isa,
    p: &'s mut [Lanes],
    pooled: &'s mut [Lanes],
    row: &'s mut [Lanes],
    norm: &'s mut [Lanes],
    w: &'s mut [f32],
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
    fn layout_for(conv: &Conv<'_>, shape: Shape) -> Result<LaneLayout, NnError> {
        if shape.c != conv.c_in || shape.is_empty() {
            return Err(NnError::BadShape { what: "convolution input channels" });
        }
        let halo = conv.taps.reach();
        if halo > kernels::MAX_HALO {
            return Err(NnError::BadShape { what: "dilation above 8" });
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
                if c > kernels::MAX_NORM_CHANNELS || c < 2 {
                    return Err(NnError::BadShape { what: "instance norm channels" });
                }
                check_scratch(self.norm.len(), 2 * c)?;
                check_scratch(self.w.len(), 3 * c)?;
                let (alpha, rest) = self.w.split_at_mut(c);
                let (gamma, rest) = rest.split_at_mut(c);
                let alpha = widen_into(nm.alpha, alpha)?;
                let gamma = widen_into(nm.gamma, gamma)?;
                let beta = widen_into(nm.beta, rest)?;
                if alpha.len() != c || gamma.len() != c || beta.len() != c {
                    return Err(NnError::BadShape { what: "instance norm parameters" });
                }
                kernels::norm_coefficients(self.isa, x, shape, alpha, gamma, beta, self.norm);
                LaneMap::NormElu { coeffs: self.norm }
            }
        };
        kernels::pad_map(self.isa, x, layout, self.p, map);
        Ok(layout)
    }

    fn max_pool_for(&mut self, conv: &Conv<'_>, x: &[Lanes], shape: Shape) -> Result<LaneLayout, NnError> {
        let layout = Self::layout_for(conv, shape)?;
        check_len("max pool input", x.len(), shape.valid_len("max pool input")?)?;
        check_scratch(self.p.len(), layout.len())?;
        check_scratch(self.row.len(), shape.w + 4)?;
        kernels::max_pool5x5_padded(self.isa, x, layout, self.row, self.p);
        Ok(layout)
    }

    fn conv(&mut self, conv: &Conv<'_>, layout: LaneLayout, pool: Pool, store: Store, out: &mut [Lanes]) -> Result<(), NnError> {
        let Shape { c: c_in, h, w } = layout.shape;
        let k = conv.taps.k();
        let n_weights = conv.c_out * c_in * k * k;
        check_len("conv weight", conv.weight.count(), n_weights)?;
        check_scratch(self.w.len(), n_weights)?;
        let (wbuf, bbuf) = self.w.split_at_mut(n_weights);
        let src = conv.weight;
        kernels::pack_weights(|i| src.at(i), conv.c_out, c_in * k * k, wbuf);
        let weight = &*wbuf;
        let bias = match conv.bias {
            Some(b) => {
                check_len("conv bias", b.count(), conv.c_out)?;
                widen_into(b, bbuf)?
            }
            None => &[],
        };
        let g = ConvGeometry { layout, taps: conv.taps, c_out: conv.c_out };
        if let Taps::Three { dilation: 0 } = conv.taps {
            return Err(NnError::BadShape { what: "dilation 0" });
        }
        let full = conv.c_out * h * w;
        match pool {
            Pool::None => {
                check_len("conv output", out.len(), full)?;
                kernels::conv(self.isa, self.p, g, weight, bias, store, out);
            }
            Pool::Mean2x2 => {
                if h % 2 != 0 || w % 2 != 0 {
                    return Err(NnError::BadShape { what: "mean pool of an odd size" });
                }
                check_len("conv output", out.len(), full / 4)?;
                check_scratch(self.pooled.len(), full)?;
                let t = &mut self.pooled[..full];
                kernels::conv(self.isa, self.p, g, weight, bias, Store::Write, t);
                kernels::mean_pool2x2(self.isa, t, Shape::new(conv.c_out, h, w), store, out);
            }
        }
        Ok(())
    }

    fn elu_in_place(&mut self, x: &mut [Lanes]) {
        kernels::elu_in_place(self.isa, x);
    }

    fn add_assign(&mut self, x: &mut [Lanes], t: &[Lanes]) {
        kernels::add_scaled(self.isa, x, t, 1.0);
    }

    fn upsample_add(&mut self, src: &[Lanes], shape: Shape, h_out: usize, w_out: usize, dst: &mut [Lanes]) -> Result<(), NnError> {
        check_len("upsample input", src.len(), shape.valid_len("upsample input")?)?;
        check_len("upsample output", dst.len(), Shape::new(shape.c, h_out, w_out).valid_len("upsample output")?)?;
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
    /// [`NnError::UnsupportedNetwork`] for ngf above 64.
    pub fn forward_batch(&self, isa: Isa, xs: &[f32], sigma: f32, scratch: &mut BatchScratch<'_>, out: &mut [f32]) -> Result<(), NnError> {
        let (f, n) = (self.ngf(), self.nodes());
        let image = ROWS * n;
        let count = xs.len() / image;
        if count == 0 || count > LANES || xs.len() % image != 0 {
            return Err(NnError::Length { what: "batch of network inputs", expected: LANES * image, got: xs.len() });
        }
        check_len("batch of network outputs", out.len(), xs.len())?;
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(NnError::BadSigma);
        }
        if 2 * f > kernels::MAX_NORM_CHANNELS {
            return Err(NnError::UnsupportedNetwork { ngf: f, nodes: n });
        }
        let need = lanes_len(f, n);
        check_scratch(scratch.lanes.len(), need)?;
        check_scratch(scratch.weights.len(), weights_len(f))?;
        let t_len = tensors_len(f, n).ok_or(NnError::UnsupportedNetwork { ngf: f, nodes: n })?;
        let (tensors, rest) = scratch.lanes.split_at_mut(t_len);
        let (p, rest) = rest.split_at_mut(pad_len(f, n));
        let (pooled, rest) = rest.split_at_mut(2 * f * ROWS * n);
        let (row, rest) = rest.split_at_mut(n + 4);
        let (norm, rest) = rest.split_at_mut(4 * f);
        let (x_in, rest) = rest.split_at_mut(image);
        let y_out = &mut rest[..image];
        // Unused lanes hold a mid-range image, so that they stay finite.
        for (i, v) in x_in.iter_mut().enumerate() {
            for (b, l) in v.0.iter_mut().enumerate() {
                *l = if b < count { xs[b * image + i] } else { 0.5 };
            }
        }
        let mut k = LaneKit { isa, p, pooled, row, norm, w: &mut *scratch.weights };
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
            self.net.forward_batch(self.isa, x, sigma, &mut self.scratch, o)?;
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
        got.iter().zip(want).fold(0f64, |m, (a, b)| m.max(f64::from((a - b).abs()))) / scale
    }

    /// Every instruction set this CPU has, and a count of images that leaves lanes unused.
    fn isas() -> Vec<Isa> {
        let mut v = vec![Isa::Portable];
        for isa in [Isa::Avx2, Isa::Avx512] {
            if Isa::detect() == isa || (isa == Isa::Avx2 && Isa::detect() == Isa::Avx512) {
                v.push(isa);
            }
        }
        v
    }

    #[test]
    fn batch_forward_agrees_with_the_single_sample_forward() {
        let (ngf, nodes) = (8usize, 64usize);
        let w32 = random_weights(ngf as u32, 0xba7c);
        let w16: HashMap<String, (Vec<u32>, Vec<half::f16>)> =
            w32.iter().map(|(k, (d, v))| (k.clone(), (d.clone(), v.iter().map(|&x| half::f16::from_f32(x)).collect()))).collect();
        let net32 = net(ngf, nodes, &w32);
        let net16 = Ncsnv2::from_tensors(ngf, nodes, |name| {
            let (d, v) = w16.get(name)?;
            Some(Tensor { shape: WShape::new(d)?, data: TensorData::F16(v) })
        })
        .expect("f16 network");
        let image = 6 * nodes;
        let mut rng = Lcg(11);
        let xs: Vec<f32> = (0..LANES * image).map(|_| 0.5 + 0.5 * rng.next()).collect();
        let mut lanes = vec![Lanes::ZERO; lanes_len(ngf, nodes)];
        let mut weights = vec![0f32; weights_len(ngf)];
        let mut single = vec![0f32; Ncsnv2::scratch_len(ngf, nodes)];
        for net in [&net32, &net16] {
            for sigma in [10.0f32, 0.3, 0.001] {
                let mut want = vec![0f32; xs.len()];
                for (x, o) in xs.chunks(image).zip(want.chunks_mut(image)) {
                    net.forward(x, sigma, &mut single, o).unwrap();
                }
                for isa in isas() {
                    for count in [LANES, 5, 1] {
                        let mut got = vec![0f32; count * image];
                        let mut s = BatchScratch { lanes: &mut lanes, weights: &mut weights };
                        net.forward_batch(isa, &xs[..count * image], sigma, &mut s, &mut got).unwrap();
                        let err = relative_error(&got, &want[..count * image]);
                        assert!(err < 1e-6, "{isa:?}, {count} images, sigma {sigma}: relative error {err:e}");
                    }
                }
            }
        }
    }
}
