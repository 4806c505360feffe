//! The NCSNv2 score network (ermongroup/ncsnv2 `models/ncsnv2.py`, class `NCSNv2`, the
//! branch for images other than 28 x 28) for a `1 x 6 x n` input, built from traj-core's one
//! description of the architecture ([`traj_core::arch`]).

use tch::{Tensor, nn};
use traj_core::arch::{self, BLOCKS_PER_STAGE, REFINE_STAGES, RES_STAGES};

use super::ModelConfig;
use super::layers::{Conv2d, RefineBlock, ResidualBlock, channels};
use super::norm::InstanceNorm2dPlus;

/// The height of the image: five data rows and a zero padding row (traj-core's
/// `arch::ROWS`, as tch's `i64`).
pub const ROWS: i64 = arch::ROWS as i64;
/// The number of image channels (traj-core's `arch::IMAGE_CHANNELS`).
pub const CHANNELS: i64 = arch::IMAGE_CHANNELS as i64;

/// NCSNv2 with `f = ngf` filters: `begin_conv`, `res1`..`res4`, `refine1`..`refine4`,
/// `normalizer`, `end_conv`.
///
/// Shapes for an input `[B, 1, 6, n]` (n even):
///
/// | stage | output |
/// | --- | --- |
/// | `begin_conv` (3 x 3, 1 -> f) | `[B, f, 6, n]` |
/// | `res1` (2 blocks f -> f) | `[B, f, 6, n]` |
/// | `res2` ('down' f -> 2f with ConvMeanPool, then 2f) | `[B, 2f, 3, n/2]` |
/// | `res3` ('down' then plain, dilation 2; no pooling) | `[B, 2f, 3, n/2]` |
/// | `res4` (same, dilation 4) | `[B, 2f, 3, n/2]` |
/// | `refine1([res4])` | `[B, 2f, 3, n/2]` |
/// | `refine2([res3, ref1])` | `[B, 2f, 3, n/2]` |
/// | `refine3([res2, ref2])` | `[B, f, 3, n/2]` |
/// | `refine4([res1, ref3])` (bilinear up, align corners) | `[B, f, 6, n]` |
/// | `normalizer` -> ELU -> `end_conv` (3 x 3, f -> 1) | `[B, 1, 6, n]` |
///
/// The output is then divided by each sample's sigma. The network is otherwise not
/// conditioned on the noise level.
#[derive(Debug)]
pub struct Ncsnv2 {
    cfg: ModelConfig,
    begin_conv: Conv2d,
    /// The blocks of each of [`RES_STAGES`].
    res: Vec<Vec<ResidualBlock>>,
    /// One per [`REFINE_STAGES`].
    refine: Vec<RefineBlock>,
    normalizer: InstanceNorm2dPlus,
    end_conv: Conv2d,
}

impl Ncsnv2 {
    /// Creates the variables under `vs` (usually `vs.root()`), on the VarStore's device, with
    /// the names of the PyTorch `state_dict` (`begin_conv.weight`, `res1.0.normalize1.alpha`,
    /// `refine1.adapt_convs.0.1_1_conv.weight`, ...) and the reference's initialisation
    /// (PyTorch's default for convolutions; IN++ alpha, gamma ~ N(1, 0.02), beta = 0).
    ///
    /// Panics unless `ngf >= 1` and `nodes` is even and at least 2.
    pub fn new(vs: &nn::Path, cfg: &ModelConfig) -> Self {
        assert!(cfg.ngf >= 1, "ngf must be positive, got {}", cfg.ngf);
        assert!(
            cfg.nodes >= 2 && cfg.nodes % 2 == 0,
            "nodes must be even and at least 2, got {}",
            cfg.nodes
        );
        let f = cfg.ngf;
        let ch = |d| channels(d, f);
        // The variables are created, and their initial values drawn, in this fixed order: the
        // residual stages, begin_conv, the refine blocks, normalizer, end_conv. A seed's
        // initial weights depend on it.
        let res = RES_STAGES
            .iter()
            .map(|stage| {
                (0..BLOCKS_PER_STAGE)
                    .map(|i| ResidualBlock::new(&(vs / stage.name / i), &stage.block(i), f))
                    .collect()
            })
            .collect();
        let begin_conv = Conv2d::conv3x3(&(vs / arch::BEGIN_CONV), CHANNELS, ch(arch::F1), true);
        let refine = REFINE_STAGES
            .iter()
            .map(|stage| RefineBlock::new(&(vs / stage.name), stage, f))
            .collect();
        Ncsnv2 {
            cfg: *cfg,
            begin_conv,
            res,
            refine,
            normalizer: InstanceNorm2dPlus::new(&(vs / arch::NORMALIZER), ch(arch::F1)),
            end_conv: Conv2d::conv3x3(&(vs / arch::END_CONV), ch(arch::F1), CHANNELS, true),
        }
    }

    /// The configuration the network was built with.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// The score `s(x, sigma)`.
    ///
    /// - `x`: `[B, 1, rows, nodes]`, the (noisy) scaled image, data in [0, 1]; mapped to
    ///   `2x - 1` inside (rows even: 6 for the ballistic family, 16 for low-thrust).
    /// - `sigma`: `[B]`, each sample's noise level (> 0).
    ///
    /// Returns `[B, 1, rows, nodes]`: the network output divided by `sigma`. Inputs must be on the
    /// VarStore's device and of its kind.
    pub fn forward(&self, x: &Tensor, sigma: &Tensor) -> Tensor {
        let size = x.size();
        // The network is fully convolutional: any even row count (the family's) works; the
        // ballistic family's is ROWS.
        assert!(
            size.len() == 4 && size[1] == CHANNELS && size[2] >= 2 && size[2] % 2 == 0 && size[3] == self.cfg.nodes,
            "Ncsnv2::forward: x must be [B, {CHANNELS}, rows (even, e.g. {ROWS}), {}], got {size:?}",
            self.cfg.nodes
        );
        let b = size[0];
        assert_eq!(sigma.size(), [b], "Ncsnv2::forward: sigma must be [B] = [{b}]");

        let h = x * 2.0 - 1.0;
        let mut h = self.begin_conv.forward(&h);
        // layer1 .. layer4, the skips of the refine blocks.
        let mut layers = Vec::with_capacity(self.res.len());
        for blocks in &self.res {
            h = blocks.iter().fold(h, |h, block| block.forward(&h));
            layers.push(h.shallow_clone());
        }
        let hw = |t: &Tensor| {
            let s = t.size();
            [s[2], s[3]]
        };
        let mut previous: Option<Tensor> = None;
        for (stage, block) in REFINE_STAGES.iter().zip(&self.refine) {
            let skip = &layers[stage.skip];
            let xs: Vec<Tensor> = std::iter::once(skip.shallow_clone()).chain(previous.take()).collect();
            previous = Some(block.forward(&xs, hw(skip)));
        }
        let output = previous.expect("NCSNv2 has refine blocks");

        let output = self.end_conv.forward(&self.normalizer.forward(&output).elu());
        output / sigma.view([b, 1, 1, 1])
    }
}
