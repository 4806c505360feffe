//! InstanceNorm++ (`InstanceNorm2dPlus` of ermongroup/ncsnv2, `bias=True`), with the variance
//! floor of traj-core's architecture ([`traj_core::arch::NORM_EPS`]).
//!
//! The tests evaluate the formula again in plain f64 loops and by hand: an independent
//! oracle, not a second definition.

use tch::{Kind, Tensor, nn};
// The variance floor of both variances, defined with the architecture (an f64, as libtorch's
// `instance_norm` takes it).
use traj_core::arch::NORM_EPS;

/// InstanceNorm++ over `C` channels.
///
/// For one sample with channel maps `x_c` (spatial mean `mu_c`, biased spatial variance
/// `s_c^2`):
///
/// ```text
/// h_c   = (x_c - mu_c) / sqrt(s_c^2 + 1e-5)
/// m_c   = (mu_c - mean_c(mu)) / sqrt(var_c(mu) + 1e-5)      (var over channels, unbiased)
/// out_c = gamma_c * (h_c + alpha_c * m_c) + beta_c
/// ```
///
/// Variables (under the block's path): `alpha`, `gamma` ~ N(1, 0.02) and `beta` = 0, each
/// of shape `[C]`.
#[derive(Debug)]
pub struct InstanceNorm2dPlus {
    /// `[C]`, the weight of the standardised channel means.
    pub alpha: Tensor,
    /// `[C]`, the scale.
    pub gamma: Tensor,
    /// `[C]`, the shift.
    pub beta: Tensor,
    channels: i64,
}

impl InstanceNorm2dPlus {
    /// Creates the variables `alpha`, `gamma` and `beta` under `p`.
    pub fn new(p: &nn::Path, channels: i64) -> Self {
        let scale_init = nn::Init::Randn { mean: 1.0, stdev: 0.02 };
        InstanceNorm2dPlus {
            alpha: p.var("alpha", &[channels], scale_init),
            gamma: p.var("gamma", &[channels], scale_init),
            beta: p.var("beta", &[channels], nn::Init::Const(0.0)),
            channels,
        }
    }

    /// `x`: `[B, C, H, W]` -> `[B, C, H, W]`.
    ///
    /// Computed as `instance_norm(x; gamma, beta) + (gamma * alpha) * m`, which is the
    /// reference's `gamma * (h + alpha * m) + beta` regrouped: two full-size elementwise passes
    /// fewer.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let (b, c) = (x.size()[0], self.channels);
        debug_assert_eq!(x.size()[1], c, "InstanceNorm2dPlus: channel count");
        let means = x.mean_dim([2i64, 3].as_slice(), false, None::<Kind>); // [B, C]
        let m = means.mean_dim([-1i64].as_slice(), true, None::<Kind>); // [B, 1]
        let v = means.var_dim([-1i64].as_slice(), true, true); // [B, 1], unbiased
        let standardised = (means - m) / (v + NORM_EPS).sqrt(); // [B, C]
        let h = x.instance_norm(
            Some(&self.gamma),
            Some(&self.beta),
            None::<&Tensor>,
            None::<&Tensor>,
            true,
            0.1,
            NORM_EPS,
            true,
        );
        let shift = (standardised * (&self.gamma * &self.alpha)).view([b, c, 1, 1]);
        h + shift
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The reference formula in plain loops, `x` as `[b][c][hw]`.
    fn by_hand(x: &[Vec<Vec<f64>>], alpha: &[f64], gamma: &[f64], beta: &[f64]) -> Vec<f64> {
        let mut out = Vec::new();
        for sample in x {
            let c = sample.len();
            let mu: Vec<f64> = sample
                .iter()
                .map(|ch| ch.iter().sum::<f64>() / ch.len() as f64)
                .collect();
            let mu_mean = mu.iter().sum::<f64>() / c as f64;
            let mu_var = mu.iter().map(|m| (m - mu_mean).powi(2)).sum::<f64>() / (c as f64 - 1.0);
            for (k, ch) in sample.iter().enumerate() {
                let var = ch.iter().map(|v| (v - mu[k]).powi(2)).sum::<f64>() / ch.len() as f64;
                let m = (mu[k] - mu_mean) / (mu_var + NORM_EPS).sqrt();
                for v in ch {
                    let h = (v - mu[k]) / (var + NORM_EPS).sqrt();
                    out.push(gamma[k] * (h + alpha[k] * m) + beta[k]);
                }
            }
        }
        out
    }

    #[test]
    fn instance_norm_plus_matches_the_formula_by_hand() {
        let _rng = crate::torch_rng_lock();
        // B = 2, C = 3, H = 2, W = 2.
        let x: Vec<Vec<Vec<f64>>> = vec![
            vec![
                vec![1.0, 2.0, 3.0, 4.0],
                vec![-1.0, 0.5, 0.0, 2.5],
                vec![10.0, 10.0, 11.0, 9.0],
            ],
            vec![
                vec![0.0, 0.0, 0.0, 1.0],
                vec![3.0, -3.0, 1.0, -1.0],
                vec![0.25, 0.5, 0.75, 1.0],
            ],
        ];
        let alpha = [0.9, 1.1, 1.0];
        let gamma = [1.2, 0.8, 1.05];
        let beta = [0.1, -0.2, 0.3];

        let vs = nn::VarStore::new(Device::Cpu);
        let mut norm = InstanceNorm2dPlus::new(&(vs.root() / "n"), 3);
        tch::no_grad(|| {
            norm.alpha
                .f_copy_(&Tensor::from_slice(&alpha).to_kind(Kind::Float))
                .unwrap();
            norm.gamma
                .f_copy_(&Tensor::from_slice(&gamma).to_kind(Kind::Float))
                .unwrap();
            norm.beta
                .f_copy_(&Tensor::from_slice(&beta).to_kind(Kind::Float))
                .unwrap();
        });
        let flat: Vec<f32> = x.iter().flatten().flatten().map(|&v| v as f32).collect();
        let xt = Tensor::from_slice(&flat).view([2, 3, 2, 2]);
        let got: Vec<f32> = Vec::<f32>::try_from(norm.forward(&xt).flatten(0, -1)).unwrap();
        let want = by_hand(&x, &alpha, &gamma, &beta);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((*g as f64 - w).abs() < 1e-5, "got {g}, want {w}");
        }
        // One value worked through on paper: sample 0, channel 0 = [1, 2, 3, 4]: mu 2.5, var
        // 1.25, h(1) = -1.5 / sqrt(1.25001); channel means [2.5, 0.5, 10] have mean 13/3 and
        // unbiased variance (121 + 529 + 1156) / 36 / 2 = 301/12, so
        // m_0 = (2.5 - 13/3) / sqrt(301/12 + 1e-5);
        // out = 1.2 (h + 0.9 m_0) + 0.1.
        let h = -1.5 / (1.25f64 + 1e-5).sqrt();
        let m0 = (2.5 - 13.0 / 3.0) / (301.0f64 / 12.0 + 1e-5).sqrt();
        let out = 1.2 * (h + 0.9 * m0) + 0.1;
        assert!((got[0] as f64 - out).abs() < 1e-5, "got {}, want {out}", got[0]);
    }

    #[test]
    fn init_is_n1_002_for_scales_and_zero_for_beta() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let norm = InstanceNorm2dPlus::new(&vs.root(), 4096);
        for t in [&norm.alpha, &norm.gamma] {
            let mean = t.mean(Kind::Double).double_value(&[]);
            let std = t.std(true).double_value(&[]);
            assert!((mean - 1.0).abs() < 0.002, "mean {mean}");
            assert!((std - 0.02).abs() < 0.002, "std {std}");
        }
        assert_eq!(norm.beta.abs().sum(Kind::Double).double_value(&[]), 0.0);
        let names: Vec<String> = {
            let mut n: Vec<String> = vs.variables().into_keys().collect();
            n.sort();
            n
        };
        assert_eq!(names, ["alpha", "beta", "gamma"]);
    }
}
