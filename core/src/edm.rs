//! Few-step sampling along a chosen noise path (Karras et al. 2022, "Elucidating the design
//! space of diffusion-based generative models", Algorithm 2), on the same [`Score`] as the
//! Langevin sampler.
//!
//! With the denoiser `D(x; sigma) = x + sigma^2 s(x, sigma)` (Tweedie) and the path
//! `sigma_0 > sigma_1 > ... > sigma_{N-1} > sigma_N = 0`, for one scaled image `x` (`[6, n]`):
//!
//! ```text
//! x = 0.5 + sigma_0 z                                     z ~ N(0, 1) from the sample's stream
//! for i in 0..N:
//!     gamma = churn / N (at most sqrt 2 - 1) if churn_min <= sigma_i <= churn_max, else 0
//!     s_hat = sigma_i (1 + gamma);  x = x + sqrt(s_hat^2 - sigma_i^2) z      (only if gamma > 0)
//!     d = -s_hat s(x, s_hat)                              = (x - D(x; s_hat)) / s_hat
//!     x' = x + (sigma_{i+1} - s_hat) d                    Euler
//!     Heun, sigma_{i+1} > 0:  d' = -sigma_{i+1} s(x', sigma_{i+1});  x' = x + (sigma_{i+1} - s_hat) (d + d') / 2
//!     Ancestral (instead): x' = x + s_hat (s_hat - s_down) s(x, s_hat) + s_up z,
//!         s_up^2 = sigma_{i+1}^2 (s_hat^2 - sigma_{i+1}^2) / s_hat^2,  s_down^2 = sigma_{i+1}^2 - s_up^2
//! x = clamp(x, 0, 1)
//! ```
//!
//! The path is Karras's `sigma_i = (sigma_max^(1/rho) + i / (N - 1) (sigma_min^(1/rho) -
//! sigma_max^(1/rho)))^rho`. The last step, from `sigma_min` to 0, is the Langevin sampler's
//! denoising step. NCSNv2 divides its output by sigma and has no other noise-level input, so
//! any sigma in the trained range can be asked for, not only the schedule's levels.
//!
//! Coefficients are computed in f64 and rounded to f32; the images are f32.

use crate::langevin::{SampleError, SampleStats, Score};
use crate::rng::NoiseStream;

/// The update between two noise levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Step {
    /// Euler on the probability-flow ODE: one evaluation per step.
    Euler,
    /// Heun (second order): two evaluations per step, one on the step to sigma = 0.
    Heun,
    /// The reverse-diffusion (ancestral) step of the variance-exploding SDE: one evaluation
    /// and fresh noise per step.
    Ancestral,
}

/// A path and an update rule (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EdmSettings {
    /// Noise levels N before sigma = 0 (>= 1).
    pub steps: u32,
    /// sigma_0, scaled units (> sigma_min).
    pub sigma_max: f64,
    /// sigma_{N-1}, scaled units (> 0).
    pub sigma_min: f64,
    /// The path's exponent rho (> 0; 7 in Karras et al.).
    pub rho: f64,
    /// The update.
    pub step: Step,
    /// S_churn (>= 0): the noise added back per step is `churn / N` of sigma.
    pub churn: f64,
    /// Churn only where `churn_min <= sigma_i <= churn_max` (scaled units).
    pub churn_min: f64,
    /// See `churn_min`.
    pub churn_max: f64,
}

impl EdmSettings {
    /// Score evaluations per sample.
    pub const fn evaluations(&self) -> u64 {
        let n = self.steps as u64;
        match self.step {
            Step::Euler | Step::Ancestral => n,
            Step::Heun => 2 * n - if n > 0 { 1 } else { 0 },
        }
    }

    /// sigma_i of the path for `i` in `0..=steps` (`steps` gives 0).
    pub fn sigma(&self, i: u32) -> f64 {
        if i >= self.steps {
            return 0.0;
        }
        if self.steps == 1 {
            return self.sigma_max;
        }
        let inv = 1.0 / self.rho;
        let (a, b) = (libm::pow(self.sigma_max, inv), libm::pow(self.sigma_min, inv));
        libm::pow(a + f64::from(i) / f64::from(self.steps - 1) * (b - a), self.rho)
    }

    fn check(&self) -> Result<(), SampleError> {
        if self.steps == 0 {
            return Err(SampleError::Settings("steps must be at least 1"));
        }
        if !(self.sigma_min > 0.0 && self.sigma_max > self.sigma_min && self.sigma_max.is_finite()) {
            return Err(SampleError::Settings("need 0 < sigma_min < sigma_max"));
        }
        if !(self.rho > 0.0 && self.rho.is_finite()) {
            return Err(SampleError::Settings("rho must be finite and positive"));
        }
        if !(self.churn >= 0.0 && self.churn.is_finite()) {
            return Err(SampleError::Settings("churn must be finite and at least 0"));
        }
        Ok(())
    }
}

/// The f32 values [`sample_batch`] needs besides the images: the score, the noise and the
/// Heun trial state and score of each of `count` images of `nodes` columns.
pub const fn buffers_len(nodes: usize, count: usize) -> usize {
    24 * nodes * count
}

/// Draws `streams.len()` samples together (sample `b` from `streams[b]`) along the path of
/// `settings` (module docs); `images` receives the clamped images `[count, 6, n]`.
///
/// Errors: [`SampleError::Settings`], [`SampleError::Length`] for buffers of the wrong size,
/// [`SampleError::NonFinite`] when a value is NaN or infinite after a step (`level` is the
/// step index), and the network's errors.
pub fn sample_batch<S: Score>(
    score: &mut S,
    settings: &EdmSettings,
    streams: &mut [NoiseStream],
    buffers: &mut [f32],
    images: &mut [f32],
) -> Result<SampleStats, SampleError> {
    settings.check()?;
    let len = 6 * score.nodes();
    let count = streams.len();
    let total = len * count;
    if count == 0 || images.len() != total {
        return Err(SampleError::Length { what: "image", expected: total.max(len), got: images.len() });
    }
    let needed = buffers_len(score.nodes(), count);
    if buffers.len() < needed {
        return Err(SampleError::Length { what: "sampler scratch", expected: needed, got: buffers.len() });
    }
    let (s1, rest) = buffers.split_at_mut(total);
    let (z, rest) = rest.split_at_mut(total);
    let (trial, rest) = rest.split_at_mut(total);
    let s2 = &mut rest[..total];
    let x = images;
    let fill_noise = |streams: &mut [NoiseStream], z: &mut [f32]| {
        for (stream, zb) in streams.iter_mut().zip(z.chunks_mut(len)) {
            stream.fill_gaussian(zb);
        }
    };
    let finite = |v: &[f32], i: u32| if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(SampleError::NonFinite { level: i, step: None }) };

    fill_noise(streams, x);
    let s0 = settings.sigma(0) as f32;
    for xi in x.iter_mut() {
        *xi = 0.5 + s0 * *xi;
    }
    let mut stats = SampleStats { evaluations: 0, levels: 0 };
    let n = settings.steps;
    let gamma_max = core::f64::consts::SQRT_2 - 1.0;
    for i in 0..n {
        let (sc, sn) = (settings.sigma(i), settings.sigma(i + 1));
        let gamma = if settings.churn > 0.0 && settings.churn_min <= sc && sc <= settings.churn_max {
            (settings.churn / f64::from(n)).min(gamma_max)
        } else {
            0.0
        };
        let s_hat = sc * (1.0 + gamma);
        if gamma > 0.0 {
            fill_noise(streams, z);
            let a = libm::sqrt(s_hat * s_hat - sc * sc) as f32;
            for (xi, &zi) in x.iter_mut().zip(z.iter()) {
                *xi += a * zi;
            }
        }
        score.score(x, s_hat as f32, s1)?;
        stats.evaluations += 1;
        match settings.step {
            Step::Ancestral => {
                // To sigma_down by Euler, then fresh noise sigma_up, with sigma_down^2 +
                // sigma_up^2 = sigma_{i+1}^2 and sigma_up^2 the DDPM posterior's variance
                // sigma_{i+1}^2 (s_hat^2 - sigma_{i+1}^2) / s_hat^2.
                let up = libm::sqrt(sn * sn * (s_hat * s_hat - sn * sn) / (s_hat * s_hat)).min(sn);
                let down = libm::sqrt(sn * sn - up * up);
                let (a, b) = ((s_hat * (s_hat - down)) as f32, up as f32);
                if up > 0.0 {
                    fill_noise(streams, z);
                } else {
                    z.fill(0.0);
                }
                for ((xi, &si), &zi) in x.iter_mut().zip(s1.iter()).zip(z.iter()) {
                    *xi = (*xi + a * si) + b * zi;
                }
            }
            Step::Euler | Step::Heun => {
                // x + (sn - s_hat) (-s_hat s) = x + s_hat (s_hat - sn) s
                let ca = (s_hat * (s_hat - sn)) as f32;
                if settings.step == Step::Heun && sn > 0.0 {
                    for ((t, &xi), &si) in trial.iter_mut().zip(x.iter()).zip(s1.iter()) {
                        *t = xi + ca * si;
                    }
                    finite(trial, i)?;
                    score.score(trial, sn as f32, s2)?;
                    stats.evaluations += 1;
                    let (ha, hb) = ((0.5 * s_hat * (s_hat - sn)) as f32, (0.5 * sn * (s_hat - sn)) as f32);
                    for ((xi, &a), &b) in x.iter_mut().zip(s1.iter()).zip(s2.iter()) {
                        *xi = (*xi + ha * a) + hb * b;
                    }
                } else {
                    for (xi, &si) in x.iter_mut().zip(s1.iter()) {
                        *xi += ca * si;
                    }
                }
            }
        }
        finite(x, i)?;
        stats.levels += 1;
    }
    for xi in x.iter_mut() {
        *xi = xi.clamp(0.0, 1.0);
    }
    Ok(stats)
}
