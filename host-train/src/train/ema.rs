//! Exponential moving average of the weights (ncsnv2's `EMAHelper`): after each step
//! `shadow = (1 - rate) * param + rate * shadow`; the shadow starts as a copy of the initial
//! weights.

use tch::Tensor;

/// Shadow weights for a list of parameters (same order).
pub struct Ema {
    /// The shadow tensors (the EMA model's variables when it is built from them).
    pub shadow: Vec<Tensor>,
    /// The rate mu (0.999).
    pub rate: f64,
}

impl Ema {
    /// Shadows that start equal to `params` (copied into `shadow`, e.g. another VarStore's
    /// variables of the same shapes).
    pub fn new(shadow: Vec<Tensor>, params: &[Tensor], rate: f64) -> Ema {
        let mut e = Ema { shadow, rate };
        tch::no_grad(|| {
            for (s, p) in e.shadow.iter_mut().zip(params) {
                s.copy_(p);
            }
        });
        e
    }

    /// One update towards `params`.
    pub fn update(&mut self, params: &[Tensor]) {
        tch::no_grad(|| {
            for (s, p) in self.shadow.iter_mut().zip(params) {
                let new = p * (1.0 - self.rate) + &*s * self.rate;
                s.copy_(&new);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_is_the_ncsnv2_formula() {
        let p = Tensor::from_slice(&[1.0f64, 2.0]);
        let mut e = Ema::new(
            vec![Tensor::zeros([2], (tch::Kind::Double, tch::Device::Cpu))],
            &[p.shallow_clone()],
            0.9,
        );
        assert_eq!(e.shadow[0].double_value(&[1]), 2.0);
        let q = Tensor::from_slice(&[3.0f64, 0.0]);
        e.update(&[q]);
        assert!((e.shadow[0].double_value(&[0]) - (0.1 * 3.0 + 0.9 * 1.0)).abs() < 1e-15);
        assert!((e.shadow[0].double_value(&[1]) - 1.8).abs() < 1e-15);
    }
}
