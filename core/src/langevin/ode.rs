//! Deterministic sampling along the probability-flow ODE of the variance-exploding process
//! (Euler or Heun steps over a schedule's levels): the noise-free counterpart of the annealed
//! Langevin sampler, on the same network, scratch and noise stream.

use super::{SampleError, SampleStats, SamplerSettings, scratch_len_rows};
use crate::nn::Ncsnv2;
use crate::rng::NoiseStream;
use crate::weights::Schedule;

/// Integration formula of [`sample_ode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum OdeMethod {
    /// Euler: one evaluation per step (the DDIM update for this noise parametrisation).
    Euler,
    /// Heun: Euler, then the trapezoidal correction (two evaluations per step, one on the
    /// last step, which lands on the smallest level).
    Heun,
}

/// Score evaluations of [`sample_ode`] for `levels` levels visited every `level_every`:
/// Euler one per step, Heun two per step but one on the last, plus the denoising step.
pub const fn ode_evaluations(levels: u32, level_every: u32, method: OdeMethod) -> u64 {
    let visited = SamplerSettings {
        level_every,
        steps_per_level: 1,
        eps: 1.0,
        denoise: false,
    }
    .visited_levels(levels) as u64;
    let steps = visited.saturating_sub(1);
    let stepping = match method {
        OdeMethod::Euler => steps,
        OdeMethod::Heun => (2 * steps).saturating_sub(1),
    };
    stepping + 1
}

/// Deterministic sampling along the probability-flow ODE of the variance-exploding process,
/// `dx/dsigma = -sigma s(x, sigma)`, over the levels `0, k, 2k, ...` and always `L - 1` of
/// `schedule` (`k = level_every`), then the denoising step and the clamp of [`sample`](super::sample):
///
/// ```text
/// x = 0.5 + sigma_1 z,  z ~ N(0, 1) (6 n values from the stream)    (the data, [0, 1], at sigma_1)
/// for consecutive visited levels a -> b:  d(x, s) = -s score(x, s)
///     Euler:  x = x + (sigma_b - sigma_a) d(x, sigma_a)
///     Heun:   x' = Euler step;  x = x + (sigma_b - sigma_a) (d(x, sigma_a) + d(x', sigma_b)) / 2
///             (no correction into the last level: Euler there)
/// x = x + sigma_L^2 score(x, sigma_L);  x = clamp(x, 0, 1)
/// ```
///
/// Arithmetic in f32 as [`sample`](super::sample); `scratch` as [`scratch_len`](super::scratch_len) (the noise image holds the
/// Heun trial state). The noise stream is used once, for the start.
///
/// Errors: as [`sample`](super::sample).
pub fn sample_ode(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    level_every: u32,
    method: OdeMethod,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    if level_every == 0 {
        return Err(SampleError::Settings("level_every must be at least 1"));
    }
    let levels = schedule.levels;
    let sigma_l = schedule
        .sigma(levels.wrapping_sub(1))
        .ok_or(SampleError::Settings("the schedule needs at least 2 levels"))?;
    let len = net.image_len();
    if image.len() != len {
        return Err(SampleError::Length {
            what: "image",
            expected: len,
            got: image.len(),
        });
    }
    let needed = scratch_len_rows(net.ngf(), net.rows(), net.nodes());
    if scratch.len() < needed {
        return Err(SampleError::Length {
            what: "sampler scratch",
            expected: needed,
            got: scratch.len(),
        });
    }
    let (net_scratch, rest) = scratch.split_at_mut(net.scratch_values());
    let (score, rest) = rest.split_at_mut(len);
    let (trial, rest) = rest.split_at_mut(len);
    let score2 = &mut rest[..len];
    let x = image;
    let sigma = |i: u32| {
        schedule
            .sigma(i)
            .ok_or(SampleError::Settings("level outside the schedule"))
    };
    let finite = |v: &[f32], level: u32, step: Option<u32>| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(SampleError::NonFinite { level, step })
        }
    };

    stream.fill_gaussian(x);
    let s1 = sigma(0)? as f32;
    for xi in x.iter_mut() {
        *xi = 0.5 + s1 * *xi;
    }
    let mut stats = SampleStats {
        evaluations: 0,
        levels: 1,
    };
    let mut a = 0u32;
    while a + 1 < levels {
        let b = a.saturating_add(level_every).min(levels - 1);
        let (sa, sb) = (sigma(a)?, sigma(b)?);
        net.forward(x, sa as f32, net_scratch, score)?;
        stats.evaluations += 1;
        // x + (sb - sa) * (-sa * s) = x + sa (sa - sb) s
        let ca = (sa * (sa - sb)) as f32;
        if method == OdeMethod::Heun && b + 1 < levels {
            for ((t, &xi), &si) in trial.iter_mut().zip(x.iter()).zip(score.iter()) {
                *t = xi + ca * si;
            }
            finite(trial, b, Some(0))?;
            net.forward(trial, sb as f32, net_scratch, score2)?;
            stats.evaluations += 1;
            let (ha, hb) = ((0.5 * sa * (sa - sb)) as f32, (0.5 * sb * (sa - sb)) as f32);
            for ((xi, &si), &s2) in x.iter_mut().zip(score.iter()).zip(score2.iter()) {
                *xi = (*xi + ha * si) + hb * s2;
            }
        } else {
            for (xi, &si) in x.iter_mut().zip(score.iter()) {
                *xi += ca * si;
            }
        }
        finite(x, b, Some(0))?;
        stats.levels += 1;
        a = b;
    }
    net.forward(x, sigma_l as f32, net_scratch, score)?;
    stats.evaluations += 1;
    let step32 = (sigma_l * sigma_l) as f32;
    for (xi, &si) in x.iter_mut().zip(score.iter()) {
        *xi += si * step32;
    }
    finite(x, levels - 1, None)?;
    for xi in x.iter_mut() {
        *xi = xi.clamp(0.0, 1.0);
    }
    Ok(stats)
}
