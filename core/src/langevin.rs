//! Annealed Langevin sampling (Song and Ermon; REFERENCE section 6) on the no_std network, in
//! caller-supplied memory, with the schedule taken from the weights header.
//!
//! For one scaled image `x` (`[6, n]`, f32):
//!
//! ```text
//! x0 ~ U[0, 1)                                    6 n uniforms from the sample's stream
//! for each visited level i (largest sigma first):
//!     alpha_i = eps * sigma_i^2 / sigma_L^2       f64, then rounded to f32
//!     T times: z ~ N(0, 1) (6 n values)
//!              x = (x + alpha_i * s(x, sigma_i)) + sqrt(2 alpha_i) * z      (f32, no FMA)
//! if denoise: x = x + sigma_L^2 * s(x, sigma_L)
//! x = clamp(x, 0, 1)
//! ```
//!
//! `sigma_L` is always the full schedule's smallest level, also when only some levels are
//! visited ([`SamplerSettings::level_every`]), exactly as the host sampler
//! (`traj sample --levels-every K`). Each operation rounds to f32 in the order written, as
//! libtorch's separate multiply and add kernels do, so the host and this sampler differ only
//! by the network's own rounding. The noise comes from a [`NoiseStream`], the same stream as
//! the host's `--noise portable`.

use crate::nn::{NnError, Ncsnv2};
use crate::rng::NoiseStream;
use crate::weights::{Scaling, Schedule};

/// Which part of the schedule a run visits.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SamplerSettings {
    /// Visit levels `0, k, 2k, ...` and always the last one `L - 1` (1 = every level, the
    /// paper).
    pub level_every: u32,
    /// Langevin steps T per visited level (>= 1).
    pub steps_per_level: u32,
    /// Step size constant eps (> 0, scaled units squared).
    pub eps: f64,
    /// Take the final denoising step.
    pub denoise: bool,
}

impl SamplerSettings {
    /// The schedule the weights were trained for: every level, the header's T, eps and
    /// denoising step (1,301 evaluations for the paper's 64-node schedule).
    pub fn from_schedule(schedule: &Schedule) -> Self {
        SamplerSettings {
            level_every: 1,
            steps_per_level: schedule.steps_per_level,
            eps: schedule.eps,
            denoise: schedule.denoise,
        }
    }

    /// The number of levels visited out of `levels`.
    pub const fn visited_levels(&self, levels: u32) -> u32 {
        if self.level_every == 0 || levels == 0 {
            return 0;
        }
        let strided = (levels - 1) / self.level_every + 1;
        // The last level is added when the stride does not land on it.
        if (levels - 1).is_multiple_of(self.level_every) { strided } else { strided + 1 }
    }

    /// Score evaluations per sample: visited levels times T, plus one for denoising.
    pub const fn evaluations(&self, levels: u32) -> u64 {
        self.visited_levels(levels) as u64 * self.steps_per_level as u64 + self.denoise as u64
    }

    fn check(&self) -> Result<(), SampleError> {
        if self.level_every == 0 {
            return Err(SampleError::Settings("level_every must be at least 1"));
        }
        if self.steps_per_level == 0 {
            return Err(SampleError::Settings("steps_per_level must be at least 1"));
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(SampleError::Settings("eps must be finite and positive"));
        }
        Ok(())
    }
}

/// Why sampling stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SampleError {
    /// The settings or the schedule are unusable (the message says which field).
    Settings(&'static str),
    /// A buffer has the wrong length.
    Length {
        /// Which buffer.
        what: &'static str,
        /// The values it must hold (at least, for scratch).
        expected: usize,
        /// The values it holds.
        got: usize,
    },
    /// The network refused to run.
    Network(NnError),
    /// A value became NaN or infinite after the given step of the given level (0-based
    /// index into the full schedule); `step` is `None` for the denoising step.
    NonFinite {
        /// The level's index in the full schedule.
        level: u32,
        /// The Langevin step within the level, or `None` for the denoising step.
        step: Option<u32>,
    },
}

impl From<NnError> for SampleError {
    fn from(e: NnError) -> Self {
        SampleError::Network(e)
    }
}

impl core::fmt::Display for SampleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SampleError::Settings(m) => write!(f, "sampler settings: {m}"),
            SampleError::Length { what, expected, got } => write!(f, "{what}: {got} values, {expected} needed"),
            SampleError::Network(e) => write!(f, "network: {e:?}"),
            SampleError::NonFinite { level, step: Some(s) } => {
                write!(f, "a value became NaN or infinite at level {level}, step {s}")
            }
            SampleError::NonFinite { level, step: None } => {
                write!(f, "a value became NaN or infinite in the denoising step (level {level})")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for SampleError {}

/// The f32 scratch values [`sample`] needs: the network's scratch plus three images (x, the
/// score, the noise) of `6 nodes` values. 14,208 (56,832 bytes) for ngf 8, 64 nodes.
pub const fn scratch_len(ngf: usize, nodes: usize) -> usize {
    let net = Ncsnv2::scratch_len(ngf, nodes);
    match (6 * 3usize).checked_mul(nodes) {
        Some(images) if net != usize::MAX => match net.checked_add(images) {
            Some(total) => total,
            None => usize::MAX,
        },
        _ => usize::MAX,
    }
}

/// What a run did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SampleStats {
    /// Score evaluations (network forward passes).
    pub evaluations: u64,
    /// Levels visited.
    pub levels: u32,
}

/// Draws one sample: annealed Langevin from `x0 ~ U[0, 1)` (module docs) with `net`, the
/// noise levels of `schedule` and the visits of `settings`, noise from `stream`.
///
/// - `scratch`: at least [`scratch_len`]`(ngf, nodes)` values; overwritten.
/// - `image`: `6 nodes` values; receives the scaled, clamped image `[6, n]` (rows t, x, y, vx,
///   vy and the padding row), ready for [`unscale`].
///
/// Errors: [`SampleError::Settings`], [`SampleError::Length`], [`SampleError::Network`], and
/// [`SampleError::NonFinite`] as soon as any value is NaN or infinite after a step.
pub fn sample(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    anneal(net, schedule, settings, Start::Uniform, stream, scratch, image)
}

/// Continues annealed Langevin from the caller's image instead of `x0 ~ U[0, 1)`: `image`
/// holds a state at noise level `first_level` (for example a dataset image plus
/// `sigma_first z`, to measure how well the model denoises from there), and the run visits
/// `first_level`, `first_level + k`, ... and always the last level, then denoises and clamps
/// as [`sample`] does. `first_level = 0` with a uniform image is [`sample`].
///
/// Errors: as [`sample`], and [`SampleError::Settings`] when `first_level` is not a level of
/// the schedule.
pub fn anneal_from(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    first_level: u32,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    anneal(net, schedule, settings, Start::Given { first_level }, stream, scratch, image)
}

/// Where a run starts.
#[derive(Clone, Copy)]
enum Start {
    /// `x0 ~ U[0, 1)` from the stream, at level 0.
    Uniform,
    /// The caller's image, at this level.
    Given { first_level: u32 },
}

fn anneal(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    start: Start,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    settings.check()?;
    let levels = schedule.levels;
    let sigma_l = schedule.sigma(levels.wrapping_sub(1)).ok_or(SampleError::Settings("the schedule needs at least 2 levels"))?;
    let len = 6 * net.nodes();
    if image.len() != len {
        return Err(SampleError::Length { what: "image", expected: len, got: image.len() });
    }
    let needed = scratch_len(net.ngf(), net.nodes());
    if scratch.len() < needed {
        return Err(SampleError::Length { what: "sampler scratch", expected: needed, got: scratch.len() });
    }
    let (net_scratch, rest) = scratch.split_at_mut(Ncsnv2::scratch_len(net.ngf(), net.nodes()));
    let (score, rest) = rest.split_at_mut(len);
    let z = &mut rest[..len];
    let x = image;

    let mut level = match start {
        Start::Uniform => {
            stream.fill_uniform(x);
            0
        }
        Start::Given { first_level } if first_level < levels => first_level,
        Start::Given { .. } => return Err(SampleError::Settings("first level outside the schedule")),
    };
    let mut stats = SampleStats { evaluations: 0, levels: 0 };
    loop {
        let sigma = schedule.sigma(level).ok_or(SampleError::Settings("level outside the schedule"))?;
        let alpha = settings.eps * sigma * sigma / (sigma_l * sigma_l);
        let (alpha32, noise32) = (alpha as f32, libm::sqrt(2.0 * alpha) as f32);
        for step in 0..settings.steps_per_level {
            stream.fill_gaussian(z);
            net.forward(x, sigma as f32, net_scratch, score)?;
            stats.evaluations += 1;
            let mut finite = true;
            for ((xi, &si), &zi) in x.iter_mut().zip(score.iter()).zip(z.iter()) {
                *xi = (*xi + si * alpha32) + zi * noise32;
                finite &= xi.is_finite();
            }
            if !finite {
                return Err(SampleError::NonFinite { level, step: Some(step) });
            }
        }
        stats.levels += 1;
        if level + 1 == levels {
            break;
        }
        // Levels 0, k, 2k, ... and always the last.
        level = level.saturating_add(settings.level_every).min(levels - 1);
    }
    if settings.denoise {
        net.forward(x, sigma_l as f32, net_scratch, score)?;
        stats.evaluations += 1;
        let step32 = (sigma_l * sigma_l) as f32;
        let mut finite = true;
        for (xi, &si) in x.iter_mut().zip(score.iter()) {
            *xi += si * step32;
            finite &= xi.is_finite();
        }
        if !finite {
            return Err(SampleError::NonFinite { level: levels - 1, step: None });
        }
    }
    for xi in x.iter_mut() {
        *xi = xi.clamp(0.0, 1.0);
    }
    Ok(stats)
}

/// Unscales an image `[6, n]` into a trajectory `[5, n]` in the dataset's units (t s, x y km,
/// vx vy km/s), in f64: row 0 times `t_max_s`, rows 1-4 `min + v (max - min)`; the padding
/// row is dropped. The host's `Scaling::unscale` does the same arithmetic.
pub fn unscale(scaling: &Scaling, image: &[f32], traj: &mut [f64]) -> Result<(), SampleError> {
    let n = image.len() / 6;
    if n == 0 || image.len() != 6 * n {
        return Err(SampleError::Length { what: "image", expected: 6 * n.max(1), got: image.len() });
    }
    if traj.len() != 5 * n {
        return Err(SampleError::Length { what: "trajectory", expected: 5 * n, got: traj.len() });
    }
    for (k, t) in traj[..n].iter_mut().enumerate() {
        *t = f64::from(image[k]) * scaling.t_max_s;
    }
    for row in 1..5 {
        let r = scaling.ranges[row];
        for k in 0..n {
            traj[row * n + k] = r.min + f64::from(image[row * n + k]) * (r.max - r.min);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(every: u32) -> SamplerSettings {
        SamplerSettings { level_every: every, steps_per_level: 5, eps: 1e-5, denoise: true }
    }

    #[test]
    fn evaluations_match_the_paper_and_the_host() {
        // 260 levels x 5 + 1 = 1,301 (REFERENCE section 6).
        assert_eq!(settings(1).evaluations(260), 1301);
        // Host `Levels::Every(8)` on 260 levels: 0, 8, ..., 256 and 259 = 34 levels.
        assert_eq!(settings(8).visited_levels(260), 34);
        // A stride that lands on the last level adds nothing: 0, 3, 6, 9 of 10.
        assert_eq!(settings(3).visited_levels(10), 4);
        assert_eq!(settings(0).visited_levels(10), 0);
        assert_eq!(settings(1000).visited_levels(260), 2);
    }

    #[test]
    fn unscale_inverts_the_scaling() {
        use crate::weights::Range;
        let scaling = Scaling {
            t_max_s: 100.0,
            ranges: [
                Range { min: 0.0, max: 100.0 },
                Range { min: -2.0, max: 2.0 },
                Range { min: -4.0, max: 4.0 },
                Range { min: 1.0, max: 3.0 },
                Range { min: 0.0, max: 1.0 },
            ],
        };
        let image = [0.5f32, 1.0, 0.25, 0.75, 0.0, 1.0, 0.5, 0.5, 0.25, 0.75, 0.0, 0.0];
        let mut traj = [0.0; 10];
        unscale(&scaling, &image, &mut traj).unwrap();
        assert_eq!(traj, [50.0, 100.0, -1.0, 1.0, -4.0, 4.0, 2.0, 2.0, 0.25, 0.75]);
        assert!(matches!(unscale(&scaling, &image[..11], &mut traj), Err(SampleError::Length { .. })));
        assert!(matches!(unscale(&scaling, &image, &mut traj[..9]), Err(SampleError::Length { .. })));
    }
}
