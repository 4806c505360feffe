//! The score network: NCSNv2 (Song and Ermon 2020, ermongroup/ncsnv2) in tch for a
//! `1 x 6 x n` trajectory image.
//!
//! Variable names mirror the PyTorch `state_dict` of the reference model (minus its `sigmas`
//! buffer: here sigma is an input), e.g. `begin_conv.weight`, `res1.0.normalize1.alpha`,
//! `res2.0.conv2.conv.weight`, `res3.0.shortcut.weight`,
//! `refine1.adapt_convs.0.1_1_conv.weight`, `refine2.msf.convs.1.bias`,
//! `refine4.crp.convs.0.weight`, `refine4.output_convs.3_2_conv.weight`,
//! `normalizer.gamma`, `end_conv.bias`. They are the export keys.

pub mod layers;
pub mod ncsnv2;
pub mod norm;

pub use ncsnv2::Ncsnv2;

use serde::{Deserialize, Serialize};
use tch::nn;

/// The shape of the network: `ngf` filters (the paper's model sizes 1-4 are 8, 16, 32, 64) for
/// a `1 x 6 x nodes` image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Base number of filters `f` (the reference's `model.ngf`).
    pub ngf: i64,
    /// Number of trajectory nodes `n`, the image width (even).
    pub nodes: i64,
}

impl ModelConfig {
    /// The number of parameters of NCSNv2 with one input channel: `1811 f^2 + 141 f + 1`.
    pub fn expected_parameter_count(&self) -> i64 {
        let f = self.ngf;
        1811 * f * f + 141 * f + 1
    }
}

/// The total number of elements of all variables in `vs`.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.variables().values().map(|t| t.numel() as i64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind, Tensor};

    fn build(ngf: i64, nodes: i64) -> (nn::VarStore, Ncsnv2) {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Ncsnv2::new(&vs.root(), &ModelConfig { ngf, nodes });
        (vs, net)
    }

    #[test]
    fn parameter_count_is_1811_f2_plus_141_f_plus_1() {
        let _rng = crate::torch_rng_lock();
        for (f, want) in [(8, 117_033), (16, 465_873), (32, 1_858_977)] {
            let (vs, _) = build(f, 64);
            assert_eq!(parameter_count(&vs), want, "ngf {f}");
            assert_eq!(ModelConfig { ngf: f, nodes: 64 }.expected_parameter_count(), want);
        }
    }

    #[test]
    fn variables_have_the_pytorch_state_dict_names() {
        let _rng = crate::torch_rng_lock();
        let (vs, _) = build(8, 64);
        let vars = vs.variables();
        let shape = |name: &str| -> Vec<i64> { vars.get(name).unwrap_or_else(|| panic!("no variable {name}")).size() };
        assert_eq!(shape("begin_conv.weight"), [8, 1, 3, 3]);
        assert_eq!(shape("begin_conv.bias"), [8]);
        assert_eq!(shape("res1.0.normalize1.alpha"), [8]);
        assert_eq!(shape("res1.1.conv2.bias"), [8]);
        assert_eq!(shape("res2.0.conv1.weight"), [8, 8, 3, 3]);
        assert_eq!(shape("res2.0.normalize2.beta"), [8]);
        assert_eq!(shape("res2.0.conv2.conv.weight"), [16, 8, 3, 3]);
        assert_eq!(shape("res2.0.shortcut.conv.weight"), [16, 8, 1, 1]);
        assert_eq!(shape("res3.0.shortcut.weight"), [16, 16, 3, 3]);
        assert_eq!(shape("res4.1.conv1.weight"), [16, 16, 3, 3]);
        assert_eq!(shape("refine1.adapt_convs.0.2_2_conv.weight"), [16, 16, 3, 3]);
        assert_eq!(shape("refine2.msf.convs.1.bias"), [16]);
        assert_eq!(shape("refine3.msf.convs.0.weight"), [8, 16, 3, 3]);
        assert_eq!(shape("refine4.output_convs.3_2_conv.weight"), [8, 8, 3, 3]);
        assert_eq!(shape("refine4.crp.convs.1.weight"), [8, 8, 3, 3]);
        assert_eq!(shape("normalizer.gamma"), [8]);
        assert_eq!(shape("end_conv.weight"), [1, 8, 3, 3]);
        assert_eq!(shape("end_conv.bias"), [1]);
        // No shortcut on same-size blocks, no MSF on refine1, no bias in RefineNet's RCU/CRP.
        for absent in [
            "res1.0.shortcut.weight",
            "res3.1.shortcut.weight",
            "refine1.msf.convs.0.weight",
            "refine1.adapt_convs.0.1_1_conv.bias",
            "refine2.crp.convs.0.bias",
        ] {
            assert!(!vars.contains_key(absent), "unexpected {absent}");
        }
        // tch renames a clash to `name__N`: there is none.
        assert!(vars.keys().all(|k| !k.contains("__")), "duplicate variable names");
        assert_eq!(vars.len(), 153);
    }

    #[test]
    fn forward_shapes_and_every_parameter_gets_a_gradient() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(1);
        for nodes in [16, 64] {
            let (vs, net) = build(4, nodes);
            let x = Tensor::rand([3, 1, 6, nodes], (Kind::Float, Device::Cpu));
            let sigma = Tensor::from_slice(&[0.1f32, 1.0, 10.0]);
            let out = net.forward(&x, &sigma);
            assert_eq!(out.size(), [3, 1, 6, nodes]);
            assert!(bool::try_from(out.isfinite().all()).unwrap());
            out.square().sum(Kind::Float).backward();
            for (name, var) in vs.variables() {
                let grad = var.grad();
                assert!(grad.defined(), "{name} has no gradient");
                let norm = grad.abs().sum(Kind::Double).double_value(&[]);
                assert!(norm > 0.0, "{name} has a zero gradient");
            }
        }
    }

    #[test]
    fn output_scales_as_one_over_sigma() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(2);
        let (_vs, net) = build(4, 16);
        let x = Tensor::rand([1, 1, 6, 16], (Kind::Float, Device::Cpu));
        let a = tch::no_grad(|| net.forward(&x, &Tensor::from_slice(&[1.0f32])));
        let b = tch::no_grad(|| net.forward(&x, &Tensor::from_slice(&[4.0f32])));
        let diff = (a / 4.0 - b).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn same_seed_same_weights() {
        let _rng = crate::torch_rng_lock();
        let weights = || {
            tch::manual_seed(7);
            let (vs, _) = build(4, 16);
            vs.variables()["refine2.msf.convs.0.weight"].copy()
        };
        assert!(weights().equal(&weights()));
    }

    /// Runs only where CUDA is available: the same weights give the same score on the GPU
    /// (loosely: cuDNN may use TF32 convolutions).
    #[test]
    fn cuda_forward_matches_cpu_when_available() {
        let _rng = crate::torch_rng_lock();
        if !tch::Cuda::is_available() {
            println!("skipped: no CUDA device");
            return;
        }
        tch::manual_seed(3);
        let (vs, net) = build(8, 64);
        let mut vs_gpu = nn::VarStore::new(Device::Cuda(0));
        let net_gpu = Ncsnv2::new(&vs_gpu.root(), net.config());
        vs_gpu.copy(&vs).unwrap();
        let x = Tensor::rand([4, 1, 6, 64], (Kind::Float, Device::Cpu));
        let sigma = Tensor::from_slice(&[0.1f32, 0.5, 1.0, 5.0]);
        let cpu = tch::no_grad(|| net.forward(&x, &sigma));
        let gpu = tch::no_grad(|| net_gpu.forward(&x.to_device(Device::Cuda(0)), &sigma.to_device(Device::Cuda(0))))
            .to_device(Device::Cpu);
        let rel = (&gpu - &cpu).abs().max().double_value(&[]) / cpu.abs().max().double_value(&[]);
        assert!(rel < 1e-2, "CUDA vs CPU relative difference {rel:e}");
    }

    #[test]
    fn config_round_trips_through_json() {
        let cfg = ModelConfig { ngf: 16, nodes: 256 };
        let text = serde_json::to_string(&cfg).unwrap();
        assert_eq!(text, r#"{"ngf":16,"nodes":256}"#);
        assert_eq!(serde_json::from_str::<ModelConfig>(&text).unwrap(), cfg);
    }
}
