//! The building blocks of NCSNv2 (ermongroup/ncsnv2 `models/layers.py`): convolutions, the
//! residual block, and RefineNet's RCU / MSF / CRP / RefineBlock.
//!
//! Every variable lives under the same path as the parameter of the PyTorch module, so that a
//! PyTorch `state_dict` and a [`tch::nn::VarStore`] share their names. The blocks are built
//! from traj-core's description of the architecture ([`traj_core::arch`]): a residual block
//! from an [`arch::ResBlock`] (its resampling, dilation and shortcut rules), a refine block
//! from an [`arch::RefineStage`] (with the RCU and CRP sizes defined there).

use tch::{Tensor, nn};
use traj_core::arch::{self, Dim};

use super::norm::InstanceNorm2dPlus;

/// A stride-1 2-D convolution with "same" zero padding (`dilation * (k / 2)`), like the
/// reference's `conv1x1`, `conv3x3` and `dilated_conv3x3`.
///
/// Variables: `weight` `[out, in, k, k]` and, when it has one, `bias` `[out]`, both drawn
/// from PyTorch's default `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` with `fan_in = in * k * k`.
#[derive(Debug)]
pub struct Conv2d {
    /// `[out, in, k, k]`.
    pub weight: Tensor,
    /// `[out]`, or `None` for a convolution without bias.
    pub bias: Option<Tensor>,
    padding: i64,
    dilation: i64,
}

impl Conv2d {
    /// A `k x k` convolution `c_in -> c_out` with the given dilation.
    pub fn new(p: &nn::Path, c_in: i64, c_out: i64, k: i64, dilation: i64, bias: bool) -> Self {
        let bound = 1.0 / ((c_in * k * k) as f64).sqrt();
        let init = nn::Init::Uniform { lo: -bound, up: bound };
        let weight = p.var("weight", &[c_out, c_in, k, k], init);
        let bias = bias.then(|| p.var("bias", &[c_out], init));
        Conv2d {
            weight,
            bias,
            padding: dilation * (k / 2),
            dilation,
        }
    }

    /// `conv3x3`: 3 x 3, padding 1.
    pub fn conv3x3(p: &nn::Path, c_in: i64, c_out: i64, bias: bool) -> Self {
        Self::new(p, c_in, c_out, 3, 1, bias)
    }

    /// `[B, in, H, W]` -> `[B, out, H, W]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        x.conv2d(
            &self.weight,
            self.bias.as_ref(),
            [1, 1],
            [self.padding, self.padding],
            [self.dilation, self.dilation],
            1,
        )
    }
}

/// A convolution, optionally followed by a 2 x 2 mean pool (`ConvMeanPool`, whose convolution
/// sits at `<path>.conv`).
#[derive(Debug)]
pub enum ConvOp {
    /// A plain convolution (variables at `<path>.weight`, `<path>.bias`).
    Plain(Conv2d),
    /// `ConvMeanPool`: the convolution (at `<path>.conv.*`) then the mean of each 2 x 2 block
    /// (`[B, C, H, W]` -> `[B, C, H/2, W/2]`; H and W even).
    MeanPool(Conv2d),
}

impl ConvOp {
    /// `ConvMeanPool(c_in, c_out, k)` with bias (the reference's `adjust_padding=False`).
    pub fn conv_mean_pool(p: &nn::Path, c_in: i64, c_out: i64, k: i64) -> Self {
        ConvOp::MeanPool(Conv2d::new(&(p / "conv"), c_in, c_out, k, 1, true))
    }

    /// Applies the operation.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            ConvOp::Plain(conv) => conv.forward(x),
            // The mean of out[::2, ::2], out[1::2, ::2], out[::2, 1::2], out[1::2, 1::2].
            ConvOp::MeanPool(conv) => conv
                .forward(x)
                .avg_pool2d([2, 2], [2, 2], [0, 0], false, true, None::<i64>),
        }
    }
}

/// `ResidualBlock`: `IN++ -> ELU -> conv1 -> IN++ -> ELU -> conv2`, plus the shortcut.
///
/// Variables: `normalize1.*`, `conv1.*`, `normalize2.*`, `conv2.*` (or `conv2.conv.*` for
/// `ConvMeanPool`) and, when the shortcut is not the identity, `shortcut.*` (or
/// `shortcut.conv.*`).
#[derive(Debug)]
pub struct ResidualBlock {
    normalize1: InstanceNorm2dPlus,
    conv1: Conv2d,
    normalize2: InstanceNorm2dPlus,
    conv2: ConvOp,
    /// `None`: identity.
    shortcut: Option<ConvOp>,
}

/// The channel count of `d` for `ngf` filters, as tch's `i64`.
pub(crate) fn channels(d: Dim, ngf: i64) -> i64 {
    usize::try_from(ngf)
        .ok()
        .and_then(|f| d.channels(f))
        .and_then(|c| i64::try_from(c).ok())
        .expect("ngf is positive and the channel count fits an i64")
}

impl ResidualBlock {
    /// The block `b` with `ngf` filters: the reference's choice of layers for its `resample`
    /// and `dilation`, as [`arch::ResBlock`]'s rules state it.
    pub fn new(p: &nn::Path, b: &arch::ResBlock, ngf: i64) -> Self {
        let (c_in, mid, c_out) = (channels(b.c_in, ngf), channels(b.mid(), ngf), channels(b.c_out, ngf));
        let d = i64::from(b.conv_dilation());
        // Created (and their initial values drawn) in this order: conv1, normalize2, conv2,
        // the shortcut, normalize1. A seed's initial weights depend on it.
        let conv1 = Conv2d::new(&(p / "conv1"), c_in, mid, 3, d, true);
        let normalize2 = InstanceNorm2dPlus::new(&(p / "normalize2"), mid);
        let conv_op = |name: &str, c: i64, k: i64| {
            if b.pooled() {
                ConvOp::conv_mean_pool(&(p / name), c, c_out, k)
            } else {
                ConvOp::Plain(Conv2d::new(&(p / name), c, c_out, k, d, true))
            }
        };
        let conv2 = conv_op("conv2", mid, 3);
        let shortcut = b.shortcut_kernel().map(|k| conv_op("shortcut", c_in, i64::from(k)));
        let normalize1 = InstanceNorm2dPlus::new(&(p / "normalize1"), c_in);
        ResidualBlock {
            normalize1,
            conv1,
            normalize2,
            conv2,
            shortcut,
        }
    }

    /// `[B, c_in, H, W]` -> `[B, c_out, H', W']` (`H' = H/2`, `W' = W/2` for an undilated
    /// 'down' block, else `H`, `W`).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.conv1.forward(&self.normalize1.forward(x).elu());
        let h = self.conv2.forward(&self.normalize2.forward(&h).elu());
        match &self.shortcut {
            Some(s) => s.forward(x) + h,
            None => x + h,
        }
    }
}

/// `RCUBlock(features, n_blocks, n_stages)`: residual conv units, each `n_stages` times
/// `ELU -> 3 x 3 conv without bias`, plus the unit's input.
///
/// Variables: `{i}_{j}_conv.weight` for block i and stage j, both 1-based.
#[derive(Debug)]
pub struct RcuBlock {
    /// `convs[i][j]`: block i + 1, stage j + 1.
    convs: Vec<Vec<Conv2d>>,
}

impl RcuBlock {
    /// `n_blocks` units of `n_stages` convolutions `features -> features`.
    pub fn new(p: &nn::Path, features: i64, n_blocks: usize, n_stages: usize) -> Self {
        let convs = (1..=n_blocks)
            .map(|i| {
                (1..=n_stages)
                    .map(|j| Conv2d::conv3x3(&(p / format!("{i}_{j}_conv")), features, features, false))
                    .collect()
            })
            .collect();
        RcuBlock { convs }
    }

    /// `[B, C, H, W]` -> `[B, C, H, W]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut x = x.shallow_clone();
        for block in &self.convs {
            let residual = x.shallow_clone();
            for conv in block {
                x = conv.forward(&x.elu());
            }
            x = &x + residual;
        }
        x
    }
}

/// `MSFBlock`: multi-resolution fusion. A 3 x 3 conv with bias per input, bilinear resize
/// (align_corners = true) to the output size, sum.
///
/// Variables: `convs.{i}.weight`, `convs.{i}.bias`.
#[derive(Debug)]
pub struct MsfBlock {
    convs: Vec<Conv2d>,
}

impl MsfBlock {
    /// One convolution `in_planes[i] -> features` per input.
    pub fn new(p: &nn::Path, in_planes: &[i64], features: i64) -> Self {
        let convs = in_planes
            .iter()
            .enumerate()
            .map(|(i, &c)| Conv2d::conv3x3(&(p / "convs" / i), c, features, true))
            .collect();
        MsfBlock { convs }
    }

    /// `xs[i]`: `[B, in_planes[i], H_i, W_i]` -> `[B, features, shape[0], shape[1]]`.
    pub fn forward(&self, xs: &[Tensor], shape: [i64; 2]) -> Tensor {
        assert_eq!(xs.len(), self.convs.len(), "MSFBlock: one input per convolution");
        let mut sum: Option<Tensor> = None;
        for (conv, x) in self.convs.iter().zip(xs) {
            let h = conv.forward(x);
            let size = h.size();
            // Resizing to the same size with align_corners is the identity: skip it.
            let h = if size[2..] == shape {
                h
            } else {
                h.upsample_bilinear2d(shape, true, None::<f64>, None::<f64>)
            };
            sum = Some(match sum {
                Some(s) => s + h,
                None => h,
            });
        }
        sum.expect("MSFBlock has at least one input")
    }
}

/// `CRPBlock(features, 2)`: chained residual pooling. ELU, then twice: 5 x 5 max pool (stride
/// 1, padding 2), 3 x 3 conv without bias, added to the running sum.
///
/// Variables: `convs.{i}.weight`.
#[derive(Debug)]
pub struct CrpBlock {
    convs: Vec<Conv2d>,
}

impl CrpBlock {
    /// `n_stages` pool-and-convolve stages `features -> features`.
    pub fn new(p: &nn::Path, features: i64, n_stages: usize) -> Self {
        let convs = (0..n_stages)
            .map(|i| Conv2d::conv3x3(&(p / "convs" / i), features, features, false))
            .collect();
        CrpBlock { convs }
    }

    /// `[B, C, H, W]` -> `[B, C, H, W]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut x = x.elu();
        let mut path = x.shallow_clone();
        for conv in &self.convs {
            path = conv.forward(&path.max_pool2d([5, 5], [1, 1], [2, 2], [1, 1], false));
            x = &path + x;
        }
        x
    }
}

/// `RefineBlock(in_planes, features, start, end)`: an RCU ([`arch::ADAPT_RCU_UNITS`] blocks x
/// [`arch::RCU_CONVS`] stages) per input, MSF when there is more than one input, CRP
/// ([`arch::CRP_STAGES`]), and an output RCU (3 blocks at the end, else 1) x
/// [`arch::RCU_CONVS`] stages. No normalisation inside.
///
/// Variables: `adapt_convs.{i}.*`, `msf.convs.{i}.*` (not for a start block), `crp.convs.*`,
/// `output_convs.*`.
#[derive(Debug)]
pub struct RefineBlock {
    adapt_convs: Vec<RcuBlock>,
    msf: Option<MsfBlock>,
    crp: CrpBlock,
    output_convs: RcuBlock,
}

impl RefineBlock {
    /// The refine block of `stage` with `ngf` filters: `start` (the first block) has no MSF
    /// (the reference also never calls it with one input); `end` (the last) has three output
    /// RCUs.
    pub fn new(p: &nn::Path, stage: &arch::RefineStage, ngf: i64) -> Self {
        let in_planes: Vec<i64> = stage.in_planes.iter().map(|&d| channels(d, ngf)).collect();
        let features = channels(stage.features, ngf);
        let (units, convs) = (usize::from(arch::ADAPT_RCU_UNITS), usize::from(arch::RCU_CONVS));
        let adapt_convs = in_planes
            .iter()
            .enumerate()
            .map(|(i, &c)| RcuBlock::new(&(p / "adapt_convs" / i), c, units, convs))
            .collect();
        let msf = (!stage.start()).then(|| MsfBlock::new(&(p / "msf"), &in_planes, features));
        let output_units = usize::from(stage.output_rcu_units);
        let output_convs = RcuBlock::new(&(p / "output_convs"), features, output_units, convs);
        let crp = CrpBlock::new(&(p / "crp"), features, usize::from(arch::CRP_STAGES));
        RefineBlock {
            adapt_convs,
            msf,
            crp,
            output_convs,
        }
    }

    /// `xs[i]`: `[B, in_planes[i], H_i, W_i]` -> `[B, features, shape[0], shape[1]]`.
    pub fn forward(&self, xs: &[Tensor], shape: [i64; 2]) -> Tensor {
        assert_eq!(xs.len(), self.adapt_convs.len(), "RefineBlock: one input per RCU");
        let hs: Vec<Tensor> = self.adapt_convs.iter().zip(xs).map(|(rcu, x)| rcu.forward(x)).collect();
        let h = if hs.len() > 1 {
            self.msf
                .as_ref()
                .expect("a RefineBlock with several inputs has an MSF")
                .forward(&hs, shape)
        } else {
            hs.into_iter().next().expect("RefineBlock has an input")
        };
        self.output_convs.forward(&self.crp.forward(&h))
    }
}
