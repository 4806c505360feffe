//! The NCSNv2 score network (ermongroup/ncsnv2 `models/ncsnv2.py`, class `NCSNv2`, the
//! branch for images other than 28 x 28) for a `1 x 6 x n` input.

use tch::{Tensor, nn};

use super::ModelConfig;
use super::layers::{Conv2d, RefineBlock, Resample, ResidualBlock};
use super::norm::InstanceNorm2dPlus;

/// The height of the image: five data rows and a zero padding row (traj-core's
/// `nn::ncsnv2::ROWS`, as tch's `i64`).
pub const ROWS: i64 = traj_core::nn::ncsnv2::ROWS as i64;
/// The number of image channels.
pub const CHANNELS: i64 = 1;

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
    res1: Vec<ResidualBlock>,
    res2: Vec<ResidualBlock>,
    res3: Vec<ResidualBlock>,
    res4: Vec<ResidualBlock>,
    refine1: RefineBlock,
    refine2: RefineBlock,
    refine3: RefineBlock,
    refine4: RefineBlock,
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
        let block = |name: &str, i: usize, c_in, c_out, resample, dilation| {
            ResidualBlock::new(&(vs / name / i), c_in, c_out, resample, dilation)
        };
        let res1 = vec![
            block("res1", 0, f, f, Resample::None, None),
            block("res1", 1, f, f, Resample::None, None),
        ];
        let res2 = vec![
            block("res2", 0, f, 2 * f, Resample::Down, None),
            block("res2", 1, 2 * f, 2 * f, Resample::None, None),
        ];
        let res3 = vec![
            block("res3", 0, 2 * f, 2 * f, Resample::Down, Some(2)),
            block("res3", 1, 2 * f, 2 * f, Resample::None, Some(2)),
        ];
        let res4 = vec![
            block("res4", 0, 2 * f, 2 * f, Resample::Down, Some(4)),
            block("res4", 1, 2 * f, 2 * f, Resample::None, Some(4)),
        ];
        Ncsnv2 {
            cfg: *cfg,
            begin_conv: Conv2d::conv3x3(&(vs / "begin_conv"), CHANNELS, f, true),
            res1,
            res2,
            res3,
            res4,
            refine1: RefineBlock::new(&(vs / "refine1"), &[2 * f], 2 * f, true, false),
            refine2: RefineBlock::new(&(vs / "refine2"), &[2 * f, 2 * f], 2 * f, false, false),
            refine3: RefineBlock::new(&(vs / "refine3"), &[2 * f, 2 * f], f, false, false),
            refine4: RefineBlock::new(&(vs / "refine4"), &[f, f], f, false, true),
            normalizer: InstanceNorm2dPlus::new(&(vs / "normalizer"), f),
            end_conv: Conv2d::conv3x3(&(vs / "end_conv"), f, CHANNELS, true),
        }
    }

    /// The configuration the network was built with.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// The score `s(x, sigma)`.
    ///
    /// - `x`: `[B, 1, 6, nodes]`, the (noisy) scaled image, data in [0, 1]; mapped to
    ///   `2x - 1` inside.
    /// - `sigma`: `[B]`, each sample's noise level (> 0).
    ///
    /// Returns `[B, 1, 6, nodes]`: the network output divided by `sigma`. Inputs must be on the
    /// VarStore's device and of its kind.
    pub fn forward(&self, x: &Tensor, sigma: &Tensor) -> Tensor {
        let size = x.size();
        assert!(
            size.len() == 4 && size[1] == CHANNELS && size[2] == ROWS && size[3] == self.cfg.nodes,
            "Ncsnv2::forward: x must be [B, {CHANNELS}, {ROWS}, {}], got {size:?}",
            self.cfg.nodes
        );
        let b = size[0];
        assert_eq!(sigma.size(), [b], "Ncsnv2::forward: sigma must be [B] = [{b}]");

        let h = x * 2.0 - 1.0;
        let output = self.begin_conv.forward(&h);
        let run =
            |blocks: &[ResidualBlock], x: &Tensor| blocks.iter().fold(x.shallow_clone(), |h, block| block.forward(&h));
        let layer1 = run(&self.res1, &output);
        let layer2 = run(&self.res2, &layer1);
        let layer3 = run(&self.res3, &layer2);
        let layer4 = run(&self.res4, &layer3);

        let hw = |t: &Tensor| {
            let s = t.size();
            [s[2], s[3]]
        };
        let ref1 = self.refine1.forward(&[layer4.shallow_clone()], hw(&layer4));
        let ref2 = self.refine2.forward(&[layer3.shallow_clone(), ref1], hw(&layer3));
        let ref3 = self.refine3.forward(&[layer2.shallow_clone(), ref2], hw(&layer2));
        let output = self.refine4.forward(&[layer1.shallow_clone(), ref3], hw(&layer1));

        let output = self.end_conv.forward(&self.normalizer.forward(&output).elu());
        output / sigma.view([b, 1, 1, 1])
    }
}
