//! Adam in Rust over tensors, so that its state can be checkpointed (tch's optimiser hides
//! it). The update is PyTorch's `torch.optim.Adam` (single-tensor path, no weight decay, no
//! amsgrad), operation for operation:
//!
//! ```text
//! m = lerp(m, g, 1 - beta1)                  # m + (1 - beta1) (g - m)
//! v = beta2 v + (1 - beta2) g^2
//! p -= lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//! ```

use tch::Tensor;

/// Adam state for a list of parameters (in a fixed order).
pub struct Adam {
    /// Parameters (shallow clones of the VarStore's variables).
    pub params: Vec<Tensor>,
    /// First moments.
    pub m: Vec<Tensor>,
    /// Second moments.
    pub v: Vec<Tensor>,
    /// Steps taken (t).
    pub t: u64,
    /// beta1.
    pub beta1: f64,
    /// beta2.
    pub beta2: f64,
    /// eps.
    pub eps: f64,
}

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: Vec<Tensor>, beta1: f64, beta2: f64, eps: f64) -> Adam {
        let m = params.iter().map(Tensor::zeros_like).collect();
        let v = params.iter().map(Tensor::zeros_like).collect();
        Adam {
            params,
            m,
            v,
            t: 0,
            beta1,
            beta2,
            eps,
        }
    }

    /// One update with gradients `grads` (same order as the parameters) and learning rate `lr`.
    pub fn step(&mut self, grads: &[Tensor], lr: f64) {
        assert_eq!(grads.len(), self.params.len(), "Adam::step: one gradient per parameter");
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        let step_size = lr / bc1;
        tch::no_grad(|| {
            for ((p, g), (m, v)) in self
                .params
                .iter_mut()
                .zip(grads)
                .zip(self.m.iter_mut().zip(self.v.iter_mut()))
            {
                let _ = m.lerp_(g, 1.0 - self.beta1);
                let _ = v.g_mul_scalar_(self.beta2);
                let _ = v.addcmul_(&(g * (1.0 - self.beta2)), g);
                let denom = (v.sqrt() / bc2_sqrt) + self.eps;
                let _ = p.g_sub_(&((&*m / &denom) * step_size));
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// Two steps on one scalar parameter p0 = 1 with gradients 0.5 and -0.2, lr 0.1,
    /// betas (0.9, 0.999), eps 1e-8, worked by hand:
    /// t = 1: m = 0.05, v = 2.5e-4; m^ = 0.5, sqrt(v^) = 0.5 -> p = 1 - 0.1 * 0.5 / (0.5 + 1e-8).
    /// t = 2: m = 0.045 - 0.02 = 0.025, v = 0.999 * 2.5e-4 + 0.001 * 0.04 = 2.8975e-4;
    /// bc1 = 0.19, bc2 = 0.001999; p -= 0.1 / 0.19 * 0.025 / (sqrt(2.8975e-4) / sqrt(0.001999) + 1e-8).
    #[test]
    fn two_steps_match_the_hand_computation() {
        let p = Tensor::from_slice(&[1.0f64]).to_kind(Kind::Double);
        let mut adam = Adam::new(vec![p.shallow_clone()], 0.9, 0.999, 1e-8);
        adam.step(&[Tensor::from_slice(&[0.5f64])], 0.1);
        let p1 = 1.0 - 0.1 * 0.5 / (0.5 + 1e-8);
        assert!((p.double_value(&[0]) - p1).abs() < 1e-15, "{}", p.double_value(&[0]));
        adam.step(&[Tensor::from_slice(&[-0.2f64])], 0.1);
        let m: f64 = 0.9 * 0.05 + 0.1 * -0.2;
        let v: f64 = 0.999 * 2.5e-4 + 0.001 * 0.04;
        let (bc1, bc2) = (1.0 - 0.81, 1.0 - 0.999f64 * 0.999);
        let p2 = p1 - 0.1 / bc1 * m / (v.sqrt() / bc2.sqrt() + 1e-8);
        assert!((adam.m[0].double_value(&[0]) - 0.025).abs() < 1e-16);
        assert!((adam.v[0].double_value(&[0]) - 2.8975e-4).abs() < 1e-18);
        assert!(
            (p.double_value(&[0]) - p2).abs() < 1e-14,
            "{} vs {p2}",
            p.double_value(&[0])
        );
        assert_eq!(adam.t, 2);
        let _ = Device::Cpu;
    }

    /// The same two steps on a float vector agree with tch's own Adam (libtorch's C++ Adam,
    /// the same algorithm) to float rounding.
    #[test]
    fn agrees_with_libtorch_adam() {
        use tch::nn::{self, OptimizerConfig};
        let vs = nn::VarStore::new(Device::Cpu);
        let w = vs.root().var_copy("w", &Tensor::from_slice(&[1.0f32, -2.0, 0.3]));
        let mut opt = nn::Adam {
            beta1: 0.9,
            beta2: 0.999,
            wd: 0.0,
            eps: 1e-8,
            amsgrad: false,
        }
        .build(&vs, 1e-2)
        .unwrap();
        let mine = Tensor::from_slice(&[1.0f32, -2.0, 0.3]);
        let mut adam = Adam::new(vec![mine.shallow_clone()], 0.9, 0.999, 1e-8);
        for k in 0..5 {
            let loss = (&w * &w * (k as f64 + 1.0)).sum(Kind::Float) + w.sin().sum(Kind::Float);
            opt.zero_grad();
            loss.backward();
            let g = w.grad().detach().copy();
            opt.step();
            adam.step(&[g], 1e-2);
        }
        let diff = (&w.detach() - &mine).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
    }
}
