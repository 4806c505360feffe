//! `--sigmas auto`: noise levels and the Langevin step size from the data, by Song and Ermon
//! (2020, "Improved techniques for training score-based generative models"):
//!
//! - Technique 1: sigma_1 = the largest pairwise Euclidean distance between training images
//!   ([`max_pairwise_distance`]: exact, all pairs, tch matmuls in chunks, the winning pair
//!   recomputed in f64).
//! - Technique 2: the ratio gamma = sigma_{i-1} / sigma_i solves
//!   `Phi(sqrt(2D)(gamma - 1) + 3 gamma) - Phi(sqrt(2D)(gamma - 1) - 3 gamma) = 0.5`
//!   for D dimensions ([`ratio_for_dims`]), and L = 1 + ceil(ln(sigma_1 / sigma_L) / ln gamma)
//!   (sigma_L = 0.01).
//! - Technique 4: eps makes the variance ratio after T Langevin steps at one level,
//!   `s_T^2 / sigma_i^2 = (1 - a)^(2T) (gamma^2 - 2 / (2 - a)) + 2 / (2 - a)` with
//!   `a = eps / sigma_L^2` (the paper's equation with its fraction simplified), as close to 1
//!   as it gets; it has no root for these gammas, so the minimiser is found by bisection on
//!   the sign of its derivative ([`langevin_eps`]).
//!
//! The paper's CIFAR-10 numbers (D = 3072, sigma_1 = 50, L = 232, T = 5, eps = 6.2e-6) are
//! checked in the tests: eps exactly, L to within the few per cent by which the authors'
//! published L exceeds the formula's (they also list 500 for CelebA 64, where it gives 478).

use tch::{Kind, Tensor};

use crate::schedule::NoiseSchedule;

/// The complementary error function, |relative error| < 1.2e-7 (Numerical Recipes' erfc
/// Chebyshev fit, W. H. Press et al., 2nd ed., section 6.2).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The standard normal CDF.
pub fn phi(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Technique 2's coverage `Phi(sqrt(2D)(g - 1) + 3g) - Phi(sqrt(2D)(g - 1) - 3g)`.
pub fn coverage(gamma: f64, dims: f64) -> f64 {
    let c = (2.0 * dims).sqrt() * (gamma - 1.0);
    phi(c + 3.0 * gamma) - phi(c - 3.0 * gamma)
}

/// The ratio gamma > 1 with coverage 0.5 in `dims` dimensions, by bisection (coverage falls
/// with gamma there).
pub fn ratio_for_dims(dims: f64) -> f64 {
    let (mut lo, mut hi) = (1.0, 2.0);
    while coverage(hi, dims) > 0.5 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if coverage(mid, dims) > 0.5 { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// Number of levels from `sigma_max` down to `sigma_min` at ratio at most `gamma`.
pub fn levels_for(sigma_max: f64, sigma_min: f64, gamma: f64) -> usize {
    1 + ((sigma_max / sigma_min).ln() / gamma.ln()).ceil() as usize
}

/// Technique 4's variance ratio for step size `eps`, `steps` (T) Langevin steps, level ratio
/// `gamma` and smallest level `sigma_min`.
pub fn variance_ratio(eps: f64, steps: usize, gamma: f64, sigma_min: f64) -> f64 {
    let a = eps / (sigma_min * sigma_min);
    let c = 2.0 / (2.0 - a);
    (1.0 - a).powi(2 * steps as i32) * (gamma * gamma - c) + c
}

/// The eps that brings [`variance_ratio`] closest to 1: its root if it has one, else its
/// minimiser; both by bisection in `a = eps / sigma_min^2` over (0, 1).
pub fn langevin_eps(steps: usize, gamma: f64, sigma_min: f64) -> f64 {
    let s2 = sigma_min * sigma_min;
    let f = |a: f64| variance_ratio(a * s2, steps, gamma, sigma_min) - 1.0;
    let (mut lo, mut hi) = (1e-12, 1.0 - 1e-12);
    // A root exists where f changes sign on a grid: bisect it.
    let grid: Vec<f64> = (1..1000).map(|i| i as f64 / 1000.0).collect();
    if let Some(w) = grid.windows(2).find(|w| f(w[0]) > 0.0 && f(w[1]) <= 0.0) {
        let (mut l, mut h) = (w[0], w[1]);
        for _ in 0..200 {
            let m = 0.5 * (l + h);
            if f(m) > 0.0 { l = m } else { h = m }
        }
        return 0.5 * (l + h) * s2;
    }
    // Otherwise bisect the derivative's sign (f is unimodal on (0, 1)).
    let df = |a: f64| {
        let h = 1e-7 * a.max(1e-6);
        f(a + h) - f(a - h)
    };
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if df(m) < 0.0 { lo = m } else { hi = m }
    }
    0.5 * (lo + hi) * s2
}

/// The largest Euclidean distance between rows of `x` ([N, D], any device), all pairs:
/// squared distances `|a|^2 + |b|^2 - 2 a.b` in f32 by chunks of rows, then the winning pair
/// recomputed in f64. Returns (distance, i, j).
pub fn max_pairwise_distance(x: &Tensor) -> (f64, usize, usize) {
    tch::no_grad(|| {
        let x = x.to_kind(Kind::Float);
        let n = x.size()[0];
        let norms = (&x * &x).sum_dim_intlist([1i64].as_slice(), false, Kind::Float);
        let chunk = 1024;
        let (mut best, mut bi, mut bj) = (f64::NEG_INFINITY, 0i64, 0i64);
        let mut start = 0;
        while start < n {
            let len = chunk.min(n - start);
            let a = x.narrow(0, start, len);
            let d2 = norms.narrow(0, start, len).unsqueeze(1) + norms.unsqueeze(0) - a.matmul(&x.tr()) * 2.0;
            let flat = d2.flatten(0, 1);
            let idx = flat.argmax(None, false).int64_value(&[]);
            let v = flat.double_value(&[idx]);
            if v > best {
                best = v;
                bi = start + idx / n;
                bj = idx % n;
            }
            start += len;
        }
        let d = (x.get(bi).to_kind(Kind::Double) - x.get(bj).to_kind(Kind::Double))
            .norm()
            .double_value(&[]);
        (d, bi as usize, bj as usize)
    })
}

/// What `--sigmas auto` found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoSchedule {
    /// The levels (sigma_max from technique 1, L from technique 2).
    pub schedule: NoiseSchedule,
    /// Technique 2's ratio.
    pub gamma: f64,
    /// Technique 4's Langevin eps.
    pub eps: f64,
    /// The variance ratio at that eps.
    pub variance_ratio: f64,
    /// The farthest pair (indices into the rows given).
    pub pair: (usize, usize),
}

/// Techniques 1, 2 and 4 for images `x` ([N, ...]: flattened to D per row), smallest level
/// `sigma_min` and `steps` Langevin steps per level.
pub fn auto_schedule(x: &Tensor, sigma_min: f64, steps: usize) -> AutoSchedule {
    let n = x.size()[0];
    let flat = x.reshape([n, -1]);
    let dims = flat.size()[1] as f64;
    let (sigma_max, i, j) = max_pairwise_distance(&flat);
    let gamma = ratio_for_dims(dims);
    let levels = levels_for(sigma_max, sigma_min, gamma).max(2);
    let schedule = NoiseSchedule {
        sigma_max,
        sigma_min,
        levels,
    };
    let actual = schedule.ratio();
    let eps = langevin_eps(steps, actual, sigma_min);
    AutoSchedule {
        schedule,
        gamma,
        eps,
        variance_ratio: variance_ratio(eps, steps, actual, sigma_min),
        pair: (i, j),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn phi_known_values() {
        assert!((phi(0.0) - 0.5).abs() < 1e-7);
        assert!((phi(1.0) - 0.841_344_746).abs() < 1e-7);
        assert!((phi(-1.959_963_985) - 0.025).abs() < 1e-8);
        assert!((phi(3.0) - 0.998_650_102).abs() < 1e-7);
    }

    #[test]
    fn cifar10_levels_and_eps() {
        // D = 3072: gamma ~ 1.0397 (coverage 0.5); the authors used L = 232 for sigma_1 = 50.
        let g = ratio_for_dims(3072.0);
        assert!((coverage(g, 3072.0) - 0.5).abs() < 1e-9);
        assert!((g - 1.0397).abs() < 1e-3, "{g}");
        let l = levels_for(50.0, 0.01, g);
        assert!((l as f64 / 232.0 - 1.0).abs() < 0.06, "{l}");
        // Technique 4 with the authors' L = 232: eps = 6.2e-6 for T = 5.
        let s = NoiseSchedule {
            sigma_max: 50.0,
            sigma_min: 0.01,
            levels: 232,
        };
        let eps = langevin_eps(5, s.ratio(), 0.01);
        assert!((eps / 6.2e-6 - 1.0).abs() < 0.03, "{eps}");
        // CelebA 64 x 64 (D = 12288, sigma_1 = 90): the authors' L = 500.
        let l = levels_for(90.0, 0.01, ratio_for_dims(12288.0));
        assert!((l as f64 / 500.0 - 1.0).abs() < 0.06, "{l}");
    }

    #[test]
    fn max_pairwise_distance_is_exact_on_a_small_set() {
        let _rng = crate::torch_rng_lock();
        let x = Tensor::randn([300, 7], (Kind::Float, Device::Cpu));
        let (d, i, j) = max_pairwise_distance(&x);
        let mut best = 0.0f64;
        let xs: Vec<Vec<f32>> = (0..300).map(|r| Vec::<f32>::try_from(x.get(r)).unwrap()).collect();
        for a in 0..300 {
            for b in 0..300 {
                let s: f64 = xs[a]
                    .iter()
                    .zip(&xs[b])
                    .map(|(p, q)| (f64::from(*p) - f64::from(*q)).powi(2))
                    .sum();
                best = best.max(s.sqrt());
            }
        }
        assert!((d - best).abs() < 1e-5, "{d} vs {best}");
        assert_ne!(i, j);
    }
}
