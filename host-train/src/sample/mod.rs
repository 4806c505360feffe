//! Annealed Langevin sampling (Song and Ermon 2020, algorithm 1, with the paper's schedule),
//! batched in tch.
//!
//! For a batch `x` of shape `[B, 1, 6, n]`:
//!
//! 1. `x0 ~ U[0, 1)` (one [`NoiseSource::uniform`] draw of the whole shape);
//! 2. for each chosen level `i` (largest sigma first), `alpha_i = eps sigma_i^2 / sigma_L^2`
//!    with `sigma_L` the smallest level of the *full* schedule, then `T` steps of
//!    `z ~ N(0, 1)` (one [`NoiseSource::gaussian`] draw of the whole shape, made before the
//!    score is evaluated, as in the authors' code) and
//!    `x = (x + s(x, sigma_i) * alpha_i) + z * sqrt(2 alpha_i)`;
//! 3. if denoising, `x = x + s(x, sigma_L) * sigma_L^2`;
//! 4. `x = clamp(x, 0, 1)`.
//!
//! Tensors are f32; `alpha_i`, `sqrt(2 alpha_i)` and `sigma_L^2` are computed in f64 and
//! rounded to f32 by libtorch when they multiply. Everything runs under `tch::no_grad`.
//! After every update the batch is checked for NaN or infinity; the first one stops the run
//! with [`SampleError::NonFinite`] naming the level and step.
//!
//! With [`SamplerConfig::known`] the sampler inpaints: the known entries `m` are replaced
//! before each score evaluation by `y + z sigma_i` (the step's own `z`), left out of the
//! updates, and set to `y` after the clamp; with guidance weight `w > 0` the score is
//! `s + w (r / sigma^2 + (s(x + d r) - s) / d)`, `r = m (y - x - sigma^2 s)`,
//! `d = 0.1 sigma / max|r|` per sample (reconstruction guidance, one more evaluation per
//! Langevin step; the denoising step stays unguided), exactly
//! as `traj_core::langevin::sample_inpainted` does (the two agree to the network's rounding;
//! `tests/core_sampler.rs`).
//!
//! The score function is a parameter ([`annealed_langevin`]: any `FnMut(x, sigma[B]) ->
//! score`), so tests can use an analytic score; [`sample_ncsnv2`] wraps the network, and
//! [`generate`] runs many batches and unscales them to the dataset's physical units.

pub mod core_engine;
#[cfg(feature = "torch")]
pub mod noise;
#[cfg(feature = "torch")]
mod tch_langevin;

#[cfg(feature = "torch")]
pub use tch_langevin::*;
