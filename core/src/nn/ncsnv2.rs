//! The NCSNv2 score network (ermongroup/ncsnv2 `models/ncsnv2.py`, the branch for images other
//! than 28 x 28) for one `1 x 6 x n` image, from the flat weights, in a
//! caller-supplied scratch buffer.
//!
//! The same computation as the host's tch model (`host-train/src/model/ncsnv2.rs`), layer by
//! layer and in the same order of additions at every residual and multi-scale sum:
//!
//! | stage | output (f = ngf) |
//! | --- | --- |
//! | `h = 2x - 1`, `begin_conv` (3 x 3, 1 -> f) | `[f, 6, n]` |
//! | `res1` (2 blocks f -> f) = layer1 | `[f, 6, n]` |
//! | `res2` ('down' f -> 2f: conv then 2 x 2 mean pool, 1 x 1 + pool shortcut; then 2f) = layer2 | `[2f, 3, n/2]` |
//! | `res3` ('down' with dilation 2: no pooling, dilated 3 x 3 shortcut; then 2f) = layer3 | `[2f, 3, n/2]` |
//! | `res4` (the same with dilation 4) = layer4 | `[2f, 3, n/2]` |
//! | `refine1([layer4])`, `refine2([layer3, ref1])` | `[2f, 3, n/2]` |
//! | `refine3([layer2, ref2])` | `[f, 3, n/2]` |
//! | `refine4([layer1, ref3])` (bilinear up, align corners; 3 output RCUs) | `[f, 6, n]` |
//! | `normalizer` (IN++) -> ELU -> `end_conv` (3 x 3, f -> 1), then `/ sigma` | `[1, 6, n]` |
//!
//! # Scratch plan
//!
//! With `F = f * 6 * n` (one full-resolution f-channel tensor) every half-resolution 2f
//! tensor is `F / 2` and the `[f, 3, n/2]` output of refine3 is `F / 4`. The scratch is cut
//! once into fixed regions:
//!
//! ```text
//!   R1 [F] | R2 [F/2] | R3 [F/2] | R4 [F/2] | R5 [F/2] | P [pad] | W [4 * 2f * 9] | ROW [n] | NORM [4f]
//! ```
//!
//! - R1 holds layer1, R2 layer2, R3 layer3, R4 layer4: the skips live across the refine path.
//! - P is the padded input of the convolution running now (see
//!   `kernels::pad`): every convolution reads only P, so it may write over the
//!   tensor P was copied from. The element-wise op before a convolution (ELU, IN++ then ELU,
//!   `2x - 1`) runs during that copy, and the 5 x 5 max pool of CRP writes straight into P.
//! - Temporaries: a full-resolution temporary is R3 + R4 (adjacent, `F`), used only while
//!   layer3 and layer4 do not exist yet (res1, res2.0) or no longer matter (refine4); a
//!   half-resolution one is R5.
//! - W holds one output-channel block's weights widened to f32, ROW one row of column maxima
//!   of the max pool, NORM the InstanceNorm++ coefficients of the layer running now.
//!
//! | step | reads | writes | temporary |
//! | --- | --- | --- | --- |
//! | begin_conv, res1 (in place) | x, R1 | R1 | R3+R4 |
//! | res2.0 (shortcut added last, from R1 still intact) | R1 | R2 | R3+R4 |
//! | res2.1, res3.1, res4.1 (in place) | R2 / R3 / R4 | same | R5 |
//! | res3.0, res4.0 (the output region is conv1's temporary) | R2 / R3 | R3 / R4 | - |
//! | refine1 (in place), refine2 (MSF sum into R3) | R4; R3, R4 | R4; R3 | R5 |
//! | refine3 (MSF into the first F/4 of R2) | R2, R3 | R2 | R5 |
//! | refine4 (MSF sum into R1, upsample fused into the sum) | R1, R2 | R1 | R3+R4, R5 |
//! | normalizer, end_conv | R1 | `out` | - |
//!
//! In place means `x += conv2(...)` (residual blocks, RCUs) and `x += conv(maxpool(...))`
//! (CRP): the convolution adds into the tensor instead of writing a temporary. In all,
//! [`Ncsnv2::scratch_len`] is `3 F + pad + 72 f + n + 4 f` f32 values with `pad` the largest
//! padded input, `f * 6 * (round_up(n, 16) + 2)` or `2f * 3 * (round_up(n/2, 16) + 8)`: for
//! ngf 8 and 64 nodes `9216 + 3168 + 576 + 64 + 32 = 13056` values, 52,224 bytes (51 KiB).

use super::engine::{Engine, Pre};
use super::kernels::conv::{OC_BLOCK, Pool, conv_padded, weight_scratch_len};
use super::kernels::norm::coefficients;
use super::kernels::pad::{Map, PadLayout, pad_map, row_stride};
use super::kernels::pool::max_pool5x5_padded;
use super::kernels::upsample::upsample_bilinear;
use super::kernels::{Store, Taps, elu_in_place};
use super::resolved::{Conv, Norm, Rcu, Refine, ResBlock};
use super::{NnError, Shape, check_len, check_scratch};
use crate::arch::{self, Dim, REFINE_STAGES, RES_STAGES, TensorName as Name};
use crate::weights::layout;
use crate::weights::{Tensor, TensorData};

pub use crate::arch::ROWS;

/// NCSNv2 with its tensors resolved once from a weights file.
///
/// Build it with [`Ncsnv2::new`] from a weights file (or [`Ncsnv2::from_tensors`]), then call
/// [`forward`](Ncsnv2::forward) with a scratch buffer of [`scratch_len`](Ncsnv2::scratch_len)
/// values. The struct only borrows the weights (about 3 KB of slices and sizes), so it can
/// live in static memory beside a weights file in flash.
#[derive(Clone, Copy, Debug)]
pub struct Ncsnv2<'a> {
    ngf: usize,
    /// Image rows: the family's (6 for the ballistic family's [`ROWS`]).
    rows: usize,
    nodes: usize,
    begin_conv: Conv<'a>,
    /// res1.0, res1.1, res2.0, res2.1, res3.0, res3.1, res4.0, res4.1.
    res: [ResBlock<'a>; 8],
    refine: [Refine<'a>; 4],
    normalizer: Norm<'a>,
    end_conv: Conv<'a>,
}

/// The layout's spelling of `name` (`&'static`: the layout is static), for errors.
fn static_name(name: &Name) -> &'static str {
    name.as_str()
        .and_then(layout::index_of)
        .and_then(|i| layout::LAYOUT.get(i))
        .map_or("(a name NCSNv2 does not have)", |e| e.name())
}

/// Resolves `name` through `get` and checks its shape against `dims`.
fn tensor<'a>(
    get: &impl Fn(&str) -> Option<Tensor<'a>>,
    name: Name,
    dims: &[usize],
) -> Result<TensorData<'a>, NnError> {
    let t = name.as_str().and_then(get).ok_or_else(|| NnError::MissingTensor {
        name: static_name(&name),
    })?;
    let same_dims = t.shape.dims().len() == dims.len()
        && t.shape
            .dims()
            .iter()
            .zip(dims)
            .all(|(&a, &b)| usize::try_from(a).ok() == Some(b));
    let numel = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    if !same_dims || numel != Some(t.len()) {
        return Err(NnError::TensorShape {
            name: static_name(&name),
        });
    }
    Ok(t.data)
}

/// The tensors of one network, resolved through `get` for `f` filters.
struct Resolver<'g, G> {
    get: &'g G,
    f: usize,
    unsupported: NnError,
}

const TAPS3: Taps = Taps::Three { dilation: 1 };

impl<'a, G: Fn(&str) -> Option<Tensor<'a>>> Resolver<'_, G> {
    fn ch(&self, d: Dim) -> Result<usize, NnError> {
        d.channels(self.f).ok_or(self.unsupported)
    }

    /// A convolution `p.weight` `[c_out, c_in, k, k]` (+ `p.bias` `[c_out]`).
    fn conv(&self, p: Name, c_in: usize, c_out: usize, taps: Taps, bias: bool) -> Result<Conv<'a>, NnError> {
        let k = taps.k();
        Ok(Conv {
            weight: tensor(self.get, p.seg(b"weight"), &[c_out, c_in, k, k])?,
            bias: if bias {
                Some(tensor(self.get, p.seg(b"bias"), &[c_out])?)
            } else {
                None
            },
            c_in,
            c_out,
            taps,
        })
    }

    /// InstanceNorm++ `p.{alpha,gamma,beta}` over `c` channels.
    fn norm(&self, p: Name, c: usize) -> Result<Norm<'a>, NnError> {
        Ok(Norm {
            alpha: tensor(self.get, p.seg(b"alpha"), &[c])?,
            gamma: tensor(self.get, p.seg(b"gamma"), &[c])?,
            beta: tensor(self.get, p.seg(b"beta"), &[c])?,
        })
    }

    /// The residual block `p` ([`arch::ResBlock`]).
    fn res_block(&self, p: Name, b: arch::ResBlock) -> Result<ResBlock<'a>, NnError> {
        let (c_in, mid, c_out) = (self.ch(b.c_in)?, self.ch(b.mid())?, self.ch(b.c_out)?);
        let taps = Taps::Three {
            dilation: usize::from(b.conv_dilation()),
        };
        let pooled = b.pooled();
        let deeper = |n: Name| if pooled { n.seg(b"conv") } else { n };
        let shortcut = match b.shortcut_kernel() {
            None => None,
            Some(1) => Some(self.conv(deeper(p.seg(b"shortcut")), c_in, c_out, Taps::One, true)?),
            Some(_) => Some(self.conv(deeper(p.seg(b"shortcut")), c_in, c_out, taps, true)?),
        };
        Ok(ResBlock {
            norm1: self.norm(p.seg(b"normalize1"), c_in)?,
            conv1: self.conv(p.seg(b"conv1"), c_in, mid, taps, true)?,
            norm2: self.norm(p.seg(b"normalize2"), mid)?,
            conv2: self.conv(deeper(p.seg(b"conv2")), mid, c_out, taps, true)?,
            shortcut,
            pool: pooled,
        })
    }

    /// An RCU `p` of `units` units (`p.{u}_1_conv`, `p.{u}_2_conv`) over `c` channels.
    fn rcu(&self, p: Name, c: usize, units: u8) -> Result<Rcu<'a>, NnError> {
        let mut blocks = [None; 3];
        if usize::from(units) > blocks.len() {
            return Err(NnError::BadShape {
                what: "an RCU of more than 3 units",
            });
        }
        for (u, slot) in (0u8..).zip(blocks.iter_mut().take(usize::from(units))) {
            let leaf = |j: u8| [b'1' + u, b'_', b'1' + j, b'_', b'c', b'o', b'n', b'v'];
            *slot = Some([
                self.conv(p.seg(&leaf(0)), c, c, TAPS3, false)?,
                self.conv(p.seg(&leaf(1)), c, c, TAPS3, false)?,
            ]);
        }
        Ok(Rcu { blocks })
    }

    /// The refine block of `stage` ([`arch::RefineStage`]).
    fn refine(&self, stage: &arch::RefineStage) -> Result<Refine<'a>, NnError> {
        let p = Name::ROOT.seg(stage.name.as_bytes());
        let features = self.ch(stage.features)?;
        let mut adapt = [None; 2];
        let mut msf = [None; 2];
        if stage.in_planes.len() > adapt.len() {
            return Err(NnError::BadShape {
                what: "a refine block of more than 2 inputs",
            });
        }
        for (i, &planes) in stage.in_planes.iter().enumerate() {
            let c = self.ch(planes)?;
            if let Some(slot) = adapt.get_mut(i) {
                *slot = Some(self.rcu(p.seg(b"adapt_convs").idx(i), c, arch::ADAPT_RCU_UNITS)?);
            }
            if !stage.start()
                && let Some(slot) = msf.get_mut(i)
            {
                *slot = Some(self.conv(p.seg(b"msf").seg(b"convs").idx(i), c, features, TAPS3, true)?);
            }
        }
        let msf = match msf {
            [Some(a), Some(b)] => Some([a, b]),
            _ => None,
        };
        let crp = p.seg(b"crp").seg(b"convs");
        Ok(Refine {
            adapt,
            msf,
            crp: [
                self.conv(crp.idx(0), features, features, TAPS3, false)?,
                self.conv(crp.idx(1), features, features, TAPS3, false)?,
            ],
            output: self.rcu(p.seg(b"output_convs"), features, stage.output_rcu_units)?,
        })
    }

    /// Block `b` of residual stage `s`.
    fn res(&self, s: usize, b: usize) -> Result<ResBlock<'a>, NnError> {
        let stage = RES_STAGES.get(s).ok_or(self.unsupported)?;
        self.res_block(Name::ROOT.seg(stage.name.as_bytes()).idx(b), stage.block(b))
    }
}

// The forward pass's scratch plan (module docs) is written for these counts, and the
// resolved network holds exactly them.
const _: () = assert!(RES_STAGES.len() * arch::BLOCKS_PER_STAGE == 8 && REFINE_STAGES.len() == 4);
const _: () = assert!(arch::RCU_CONVS == 2 && arch::CRP_STAGES == 2);

impl<'a> Ncsnv2<'a> {
    /// Resolves every tensor of the network from a weights file, with `ngf` and the node
    /// count from its header.
    ///
    /// Errors: [`NnError::UnsupportedNetwork`] for `ngf < 2` or an odd node count,
    /// [`NnError::MissingTensor`] or [`NnError::TensorShape`] for a tensor the header's `ngf`
    /// does not match.
    pub fn new(view: &crate::weights::WeightsView<'a>) -> Result<Self, NnError> {
        let h = view.header();
        let ngf = usize::try_from(h.ngf).unwrap_or(usize::MAX);
        let rows = usize::try_from(h.rows).unwrap_or(usize::MAX);
        let nodes = usize::try_from(h.nodes).unwrap_or(usize::MAX);
        Self::from_tensors_rows(ngf, rows, nodes, |name| view.get(name))
    }

    /// Resolves every tensor through `get` (name -> tensor, PyTorch `state_dict` names such
    /// as `res1.0.conv1.weight`) for a network of `ngf` filters on `nodes` columns.
    ///
    /// Errors: [`NnError::UnsupportedNetwork`] for `ngf < 2` or an odd node count,
    /// [`NnError::MissingTensor`] or [`NnError::TensorShape`] for a tensor that `ngf` does
    /// not match.
    pub fn from_tensors(ngf: usize, nodes: usize, get: impl Fn(&str) -> Option<Tensor<'a>>) -> Result<Self, NnError> {
        Self::from_tensors_rows(ngf, ROWS, nodes, get)
    }

    /// [`from_tensors`](Ncsnv2::from_tensors) for images of `rows` rows (even, >= 2: the
    /// family's; the network is fully convolutional, so its tensors do not depend on it).
    pub fn from_tensors_rows(
        ngf: usize,
        rows: usize,
        nodes: usize,
        get: impl Fn(&str) -> Option<Tensor<'a>>,
    ) -> Result<Self, NnError> {
        let unsupported = NnError::UnsupportedNetwork { ngf, nodes };
        if ngf < 2
            || nodes < 2
            || !nodes.is_multiple_of(2)
            || rows < 2
            || !rows.is_multiple_of(2)
            || Self::scratch_len_rows(ngf, rows, nodes) == usize::MAX
        {
            return Err(unsupported);
        }
        let r = Resolver {
            get: &get,
            f: ngf,
            unsupported,
        };
        let res = [
            r.res(0, 0)?,
            r.res(0, 1)?,
            r.res(1, 0)?,
            r.res(1, 1)?,
            r.res(2, 0)?,
            r.res(2, 1)?,
            r.res(3, 0)?,
            r.res(3, 1)?,
        ];
        let refine = [
            r.refine(&REFINE_STAGES[0])?,
            r.refine(&REFINE_STAGES[1])?,
            r.refine(&REFINE_STAGES[2])?,
            r.refine(&REFINE_STAGES[3])?,
        ];
        let (image, f) = (r.ch(arch::IMAGE)?, r.ch(arch::F1)?);
        Ok(Ncsnv2 {
            ngf,
            rows,
            nodes,
            begin_conv: r.conv(Name::ROOT.seg(arch::BEGIN_CONV.as_bytes()), image, f, TAPS3, true)?,
            res,
            refine,
            normalizer: r.norm(Name::ROOT.seg(arch::NORMALIZER.as_bytes()), f)?,
            end_conv: r.conv(Name::ROOT.seg(arch::END_CONV.as_bytes()), f, image, TAPS3, true)?,
        })
    }

    /// Calls `f` on every convolution of the network, each once.
    #[cfg(feature = "host-simd")]
    pub(crate) fn for_each_conv(&self, mut f: impl FnMut(&Conv<'a>)) {
        f(&self.begin_conv);
        for b in &self.res {
            f(&b.conv1);
            f(&b.conv2);
            if let Some(sc) = &b.shortcut {
                f(sc);
            }
        }
        for rf in &self.refine {
            let rcus = rf.adapt.iter().flatten().chain(core::iter::once(&rf.output));
            for [c1, c2] in rcus.flat_map(|r| r.blocks.iter().flatten()) {
                f(c1);
                f(c2);
            }
            for c in rf.msf.iter().flatten().chain(&rf.crp) {
                f(c);
            }
        }
        f(&self.end_conv);
    }

    /// The filter count f.
    pub const fn ngf(&self) -> usize {
        self.ngf
    }

    /// The image columns n (trajectory nodes); inputs and outputs hold `rows n` values.
    pub const fn nodes(&self) -> usize {
        self.nodes
    }

    /// The image rows (the family's: 6 for the ballistic family).
    pub const fn rows(&self) -> usize {
        self.rows
    }

    /// Values of one image, `rows n`.
    pub const fn image_len(&self) -> usize {
        self.rows * self.nodes
    }

    /// The scratch [`forward`](Ncsnv2::forward) needs for this network
    /// ([`scratch_len_rows`](Ncsnv2::scratch_len_rows) of its sizes).
    pub const fn scratch_values(&self) -> usize {
        Self::scratch_len_rows(self.ngf, self.rows, self.nodes)
    }

    /// The exact number of f32 scratch values [`forward`](Ncsnv2::forward) needs for `ngf`
    /// filters and `nodes` columns (see the module's scratch plan): `3 F + pad + 76 f + n`
    /// with `F = 6 f n`. Saturates to `usize::MAX` when the size overflows (such a network is
    /// refused by [`Ncsnv2::new`]). 13,056 (52,224 bytes) for ngf 8, 64 nodes.
    pub const fn scratch_len(ngf: usize, nodes: usize) -> usize {
        Self::scratch_len_rows(ngf, ROWS, nodes)
    }

    /// [`scratch_len`](Ncsnv2::scratch_len) for images of `rows` rows.
    pub const fn scratch_len_rows(ngf: usize, rows: usize, nodes: usize) -> usize {
        match Regions::new(ngf, rows, nodes) {
            Some(r) => r.total,
            None => usize::MAX,
        }
    }

    /// Floating-point operations of one [`forward`](Ncsnv2::forward), counted densely as an
    /// engine such as onnxruntime computes them: 2 per multiply-add of every convolution tap
    /// (padding included) at the resolution it runs at (`6 x n` for begin/end, res1, res2.0
    /// and refine4 except its half-resolution input; `3 x n/2` elsewhere); norms, ELU,
    /// pooling and upsampling are not counted. 29,073,408 for ngf 8, 64 nodes.
    pub fn dense_flops(ngf: u32, nodes: u64) -> u64 {
        let (full, half) = (6 * nodes, 3 * (nodes / 2));
        crate::weights::layout::LAYOUT
            .iter()
            .filter(|e| e.name().ends_with("weight"))
            .map(|e| {
                let name = e.name();
                let numel = e.shape(ngf).and_then(|s| s.numel()).unwrap_or(0);
                let full_res = ["begin_conv", "end_conv", "res1.", "res2.0."]
                    .iter()
                    .any(|p| name.starts_with(p))
                    || (name.starts_with("refine4")
                        && !name.contains("adapt_convs.1")
                        && !name.contains("msf.convs.1"));
                2 * numel * if full_res { full } else { half }
            })
            .sum()
    }

    /// The score `s(x, sigma)`: the network's output divided by `sigma`.
    ///
    /// - `x`: `rows * nodes` values, the (noisy) scaled image `[rows, n]` row-major, data in
    ///   [0, 1] (mapped to `2x - 1` inside).
    /// - `sigma`: the noise level (> 0, finite), in the same scaled units.
    /// - `scratch`: at least [`scratch_values`](Ncsnv2::scratch_values) values; overwritten.
    /// - `out`: `rows * nodes` values, the score `[rows, n]`.
    ///
    /// Errors: [`NnError::Length`] for `x` or `out`, [`NnError::ScratchTooSmall`],
    /// [`NnError::BadSigma`].
    pub fn forward(&self, x: &[f32], sigma: f32, scratch: &mut [f32], out: &mut [f32]) -> Result<(), NnError> {
        let (f, rows, n) = (self.ngf, self.rows, self.nodes);
        let regions = Regions::new(f, rows, n).ok_or(NnError::UnsupportedNetwork { ngf: f, nodes: n })?;
        check_len("network input", x.len(), rows * n)?;
        check_len("network output", out.len(), rows * n)?;
        check_scratch(scratch.len(), regions.total)?;
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(NnError::BadSigma);
        }
        let (tensors, rest) = scratch.split_at_mut(regions.tensors);
        let (p, rest) = rest.split_at_mut(regions.pad);
        let (w, rest) = rest.split_at_mut(regions.weights);
        let (row, rest) = rest.split_at_mut(n);
        let norm = &mut rest[..regions.norm];
        let mut k = Kit { p, w, row, norm };
        self.run(&mut k, x, sigma, tensors, out)
    }

    /// The forward pass on any [`Engine`] (module docs): `x` and `out` hold `6 n` engine
    /// values, `tensors` at least `F + 4 (F / 2)` (R1 to R5 of the plan); checked here.
    pub(crate) fn run<K: Engine>(
        &self,
        k: &mut K,
        x: &[K::E],
        sigma: f32,
        tensors: &mut [K::E],
        out: &mut [K::E],
    ) -> Result<(), NnError> {
        let (f, rows, n) = (self.ngf, self.rows, self.nodes);
        let regions = Regions::new(f, rows, n).ok_or(NnError::UnsupportedNetwork { ngf: f, nodes: n })?;
        check_len("network input", x.len(), rows * n)?;
        check_len("network output", out.len(), rows * n)?;
        check_scratch(tensors.len(), regions.tensors)?;
        let full = Shape::new(f, rows, n);
        let half = Shape::new(2 * f, rows / 2, n / 2);
        let quarter = Shape::new(f, rows / 2, n / 2);
        let (q, hl) = (f * (rows / 2) * (n / 2), regions.half);

        let (r1, rest) = tensors.split_at_mut(regions.full);
        let (r2, rest) = rest.split_at_mut(hl);
        let (r34, rest) = rest.split_at_mut(2 * hl);
        let r5 = &mut rest[..hl];

        // h = 2x - 1 (tch: x * 2 - 1), begin_conv -> R1.
        let l = k.pad_for(
            &self.begin_conv,
            x,
            Shape::new(1, rows, n),
            Pre::Affine { a: 2.0, b: -1.0 },
        )?;
        k.conv(&self.begin_conv, l, Pool::None, Store::Write, r1)?;

        // res1: layer1 in R1.
        for block in &self.res[0..2] {
            k.res_plain(block, r1, full, r34)?;
        }
        // res2: layer2 in R2.
        k.res_down(&self.res[2], r1, full, r2, Some(&mut *r34))?;
        k.res_plain(&self.res[3], r2, half, r5)?;
        // res3, res4: layer3 in R3, layer4 in R4.
        let (r3, r4) = r34.split_at_mut(hl);
        k.res_down(&self.res[4], r2, half, r3, None)?;
        k.res_plain(&self.res[5], r3, half, r5)?;
        k.res_down(&self.res[6], r3, half, r4, None)?;
        k.res_plain(&self.res[7], r4, half, r5)?;

        // refine1([layer4]) in place in R4.
        let rf = &self.refine[0];
        k.rcu_opt(&rf.adapt[0], r4, half, r5)?;
        k.crp_and_output(rf, r4, half, r5)?;

        // refine2([layer3, ref1]): MSF (same size, no resize) summed into R3.
        let rf = &self.refine[1];
        k.rcu_opt(&rf.adapt[0], r3, half, r5)?;
        k.rcu_opt(&rf.adapt[1], r4, half, r5)?;
        let [m0, m1] = rf.msf.as_ref().ok_or(NnError::BadShape {
            what: "refine2 without MSF",
        })?;
        let l = k.pad_for(m0, r3, half, Pre::Identity)?;
        k.conv(m0, l, Pool::None, Store::Write, r3)?;
        let l = k.pad_for(m1, r4, half, Pre::Identity)?;
        k.conv(m1, l, Pool::None, Store::Add, r3)?;
        k.crp_and_output(rf, r3, half, r5)?;

        // refine3([layer2, ref2]) -> [f, 3, n/2] in the first F/4 of R2.
        let rf = &self.refine[2];
        k.rcu_opt(&rf.adapt[0], r2, half, r5)?;
        k.rcu_opt(&rf.adapt[1], r3, half, r5)?;
        let [m0, m1] = rf.msf.as_ref().ok_or(NnError::BadShape {
            what: "refine3 without MSF",
        })?;
        let l = k.pad_for(m0, r2, half, Pre::Identity)?;
        let ref3 = &mut r2[..q];
        k.conv(m0, l, Pool::None, Store::Write, ref3)?;
        let l = k.pad_for(m1, r3, half, Pre::Identity)?;
        k.conv(m1, l, Pool::None, Store::Add, ref3)?;
        let r5q = &mut r5[..q];
        k.crp_and_output(rf, ref3, quarter, r5q)?;

        // refine4([layer1, ref3]) -> [f, 6, n] in R1; R3 + R4 are free again (a full-size
        // temporary).
        let rf = &self.refine[3];
        k.rcu_opt(&rf.adapt[0], r1, full, r34)?;
        k.rcu_opt(&rf.adapt[1], ref3, quarter, r5q)?;
        let [m0, m1] = rf.msf.as_ref().ok_or(NnError::BadShape {
            what: "refine4 without MSF",
        })?;
        let l = k.pad_for(m1, ref3, quarter, Pre::Identity)?;
        k.conv(m1, l, Pool::None, Store::Write, ref3)?;
        let l = k.pad_for(m0, r1, full, Pre::Identity)?;
        k.conv(m0, l, Pool::None, Store::Write, r1)?;
        // tch: h0 + upsample(h1), the resize fused into the sum.
        k.upsample_add(ref3, quarter, rows, n, r1)?;
        k.crp_and_output(rf, r1, full, r34)?;

        // normalizer -> ELU -> end_conv, then / sigma.
        let l = k.pad_for(&self.end_conv, r1, full, Pre::NormElu(&self.normalizer))?;
        k.conv(&self.end_conv, l, Pool::None, Store::Write, out)?;
        k.divide(out, sigma);
        Ok(())
    }
}

/// The sizes of the scratch regions (module docs), in f32 values.
#[derive(Clone, Copy, Debug)]
struct Regions {
    /// `F = f * 6 * n`: R1, and R3 + R4 together.
    full: usize,
    /// `2f * 3 * (n/2)`: R2 .. R5 each.
    half: usize,
    /// The largest padded convolution input.
    pad: usize,
    /// One output-channel block of widened weights for the widest input (2f, 3 x 3).
    weights: usize,
    /// InstanceNorm++ coefficients for the widest layer (2f channels).
    norm: usize,
    /// R1 to R5: `full + 4 half`.
    tensors: usize,
    /// Everything: `full + 4 half + pad + weights + n + norm`.
    total: usize,
}

/// `c * h * row_stride(w, halo)`, or `None` on overflow.
const fn padded_len(c: usize, h: usize, w: usize, halo: usize) -> Option<usize> {
    let Some(stride) = row_stride(w, halo) else {
        return None;
    };
    let Some(ch) = c.checked_mul(h) else {
        return None;
    };
    ch.checked_mul(stride)
}

/// `a * b + c` for const contexts, `None` on overflow.
const fn mul_add(a: usize, b: usize, c: usize) -> Option<usize> {
    match a.checked_mul(b) {
        Some(ab) => ab.checked_add(c),
        None => None,
    }
}

impl Regions {
    const fn new(ngf: usize, rows: usize, nodes: usize) -> Option<Regions> {
        let Some(f2) = ngf.checked_mul(2) else {
            return None;
        };
        let Some(rn) = rows.checked_mul(nodes) else {
            return None;
        };
        let Some(full) = mul_add(ngf, rn, 0) else {
            return None;
        };
        let Some(half) = mul_add(f2, (rows / 2) * (nodes / 2), 0) else {
            return None;
        };
        // Full resolution, f channels, 3 x 3 dilation 1 (res1, refine4, end_conv; begin_conv's
        // one channel and the 1 x 1 shortcut are smaller), and half resolution, 2f channels,
        // dilation up to 4 (res3, res4; dilation 1, 2 and refine3's f channels are smaller).
        let Some(pad_full) = padded_len(ngf, rows, nodes, 1) else {
            return None;
        };
        let Some(pad_half) = padded_len(f2, rows / 2, nodes / 2, 4) else {
            return None;
        };
        let pad = if pad_full > pad_half { pad_full } else { pad_half };
        let weights = weight_scratch_len(f2, Taps::Three { dilation: 1 });
        let Some(_) = mul_add(OC_BLOCK * 9, f2, 0) else {
            return None;
        };
        let norm = 2 * f2;
        let Some(tensors) = mul_add(4, half, full) else {
            return None;
        };
        let t = tensors;
        let Some(t) = t.checked_add(pad) else {
            return None;
        };
        let Some(t) = t.checked_add(weights) else {
            return None;
        };
        let Some(t) = t.checked_add(nodes) else {
            return None;
        };
        let Some(total) = t.checked_add(norm) else {
            return None;
        };
        Some(Regions {
            full,
            half,
            tensors,
            pad,
            weights,
            norm,
            total,
        })
    }
}

/// The working buffers of one single-sample forward pass (the regions P, W, ROW, NORM of
/// the plan): the [`Engine`] of [`Ncsnv2::forward`], on the bit-exact kernels.
struct Kit<'s> {
    p: &'s mut [f32],
    w: &'s mut [f32],
    row: &'s mut [f32],
    norm: &'s mut [f32],
}

/// The padded layout for a convolution's input of `shape`, after checking its channels.
fn layout_for(conv: &Conv<'_>, shape: Shape) -> Result<PadLayout, NnError> {
    if shape.c != conv.c_in {
        return Err(NnError::BadShape {
            what: "convolution input channels",
        });
    }
    PadLayout::new(shape, conv.taps.reach()).ok_or(NnError::BadShape {
        what: "convolution input",
    })
}

impl Engine for Kit<'_> {
    type E = f32;
    type Layout = PadLayout;

    fn pad_for(&mut self, conv: &Conv<'_>, x: &[f32], shape: Shape, pre: Pre<'_, '_>) -> Result<PadLayout, NnError> {
        let layout = layout_for(conv, shape)?;
        let map = match pre {
            Pre::Identity => Map::Identity,
            Pre::Elu => Map::Elu,
            Pre::Affine { a, b } => Map::Affine { a, b },
            Pre::NormElu(nm) => {
                coefficients(x, shape, nm.alpha, nm.gamma, nm.beta, self.norm)?;
                Map::NormElu { coeffs: self.norm }
            }
        };
        pad_map(x, layout, self.p, map)?;
        Ok(layout)
    }

    fn max_pool_for(&mut self, conv: &Conv<'_>, x: &[f32], shape: Shape) -> Result<PadLayout, NnError> {
        let layout = layout_for(conv, shape)?;
        max_pool5x5_padded(x, layout, self.row, self.p)?;
        Ok(layout)
    }

    /// One dispatch on the weights' dtype.
    fn conv(
        &mut self,
        conv: &Conv<'_>,
        layout: PadLayout,
        pool: Pool,
        store: Store,
        out: &mut [f32],
    ) -> Result<(), NnError> {
        let (taps, bias, c_out) = (conv.taps, conv.bias, conv.c_out);
        match conv.weight {
            TensorData::F32(wt) => conv_padded(self.p, layout, taps, wt, bias, c_out, pool, store, self.w, out),
            TensorData::F16(wt) => conv_padded(self.p, layout, taps, wt, bias, c_out, pool, store, self.w, out),
        }
    }

    fn elu_in_place(&mut self, x: &mut [f32]) {
        elu_in_place(x);
    }

    fn add_assign(&mut self, x: &mut [f32], t: &[f32]) {
        for (a, &b) in x.iter_mut().zip(t.iter()) {
            *a += b;
        }
    }

    fn upsample_add(
        &mut self,
        src: &[f32],
        shape: Shape,
        h_out: usize,
        w_out: usize,
        dst: &mut [f32],
    ) -> Result<(), NnError> {
        upsample_bilinear(src, shape, h_out, w_out, Store::Add, dst)
    }

    fn divide(&mut self, out: &mut [f32], sigma: f32) {
        for v in out.iter_mut() {
            *v /= sigma;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
