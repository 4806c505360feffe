//! Annealed Langevin sampling (Song and Ermon 2020, with the paper's schedule) on the no_std network, in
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
//!
//! ## Several samples at once
//!
//! [`sample_batch`] runs the same chain for any number of samples together, sample `b` with
//! its own stream, over a [`Score`]: every score evaluation is one call for all of them
//! (the host's batched engine evaluates 16 per network pass). Per sample the arithmetic and
//! the noise are those written above, so with the single-sample network as the score the
//! images are [`sample`]'s bit for bit; [`sample`] itself is this code with one image.
//!
//! ## Inpainting (conditioning on known entries)
//!
//! [`sample_inpainted`] holds some entries `m` at known values `y`. Replacement alone (Song
//! et al. 2021) sets, before each score evaluation at level `sigma_i` with the step's noise
//! `z` already drawn, `x[m] = y[m] + sigma_i z[m]` (f32: `y + z * sigma_i`), updates only
//! `x[!m]`, and after the clamp sets `x[m] = y[m]` exactly. The perturbation reuses the
//! step's `z` (a known entry's own Langevin update is discarded), so the noise stream is the
//! same as [`sample`]'s and an empty mask gives [`sample`]'s result bit for bit.
//!
//! With this model replacement alone ignores known positions: the rest of the transfer
//! commits to another departure before sigma is small enough for the known node to be
//! visible, and the first segment spans ~1.7 AU. [`Known::guidance`] `w > 0` adds
//! reconstruction guidance (Ho et al. 2022, "Video diffusion models"): with Tweedie's
//! estimate `x0(x) = x + sigma^2 s(x)` and the residual `r = m (y - x0(x))`,
//!
//! ```text
//! s_guided = s(x) + (w / sigma^2) J r,    J = dx0/dx = I + sigma^2 ds/dx
//! J r ~ (x0(x + d r) - x0(x)) / d,        d = 0.1 sigma / max|r|     (one more evaluation)
//! ```
//!
//! `J` is symmetric for a true score (`ds/dx` is a Hessian), so `J r` stands for the
//! gradient's `J^T r` and costs one forward pass instead of a backward pass: every step and
//! the denoising step take two evaluations. The guided score is used for `x[!m]` only.

mod ode;

pub use ode::{OdeMethod, ode_evaluations, sample_ode};

use crate::arch::ROWS;
use crate::conditioning::EndShift;
use crate::nn::{Ncsnv2, NnError};
use crate::rng::NoiseStream;
use crate::weights::{Scaling, Schedule};

/// The level stride of [`SamplerSettings::onboard`].
pub const ONBOARD_LEVEL_EVERY: u32 = 10;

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

    /// Every `level_every`-th level with `steps_per_level` steps, the header's denoising
    /// step, and eps scaled by the Langevin work removed per level,
    /// `eps' = eps_header * level_every * T_header / steps_per_level`, so the chain spends
    /// as much Langevin time (the sum of step sizes) per decade of sigma as the full
    /// schedule. Without that scaling subsampled chains stay near their start: every 10th
    /// level at the header's eps gives no transfers at all (README, "Fewer score
    /// evaluations"). `(1, T_header)` is [`SamplerSettings::from_schedule`].
    pub fn subsampled(schedule: &Schedule, level_every: u32, steps_per_level: u32) -> Self {
        let own = SamplerSettings::from_schedule(schedule);
        let work = f64::from(level_every) * f64::from(own.steps_per_level) / f64::from(steps_per_level.max(1));
        SamplerSettings {
            level_every,
            steps_per_level,
            eps: own.eps * work,
            denoise: own.denoise,
        }
    }

    /// The Langevin onboard schedule (the firmware's default before the few-step sampler,
    /// `edm::EdmSettings::FEW_STEP`): [`SamplerSettings::subsampled`] with every
    /// [`ONBOARD_LEVEL_EVERY`]-th level and one step per level, eps times `10 x T / 1` (x 50
    /// for the paper's T = 5). For L levels that is `ceil((L - 1) / 10) + 1` levels plus the
    /// denoising step ([`SamplerSettings::evaluations`]). It trades the guess's own quality
    /// for evaluations; the corrector still converges from its guesses (measured in
    /// `docs/sampling.md`, "Fewer score evaluations").
    pub fn onboard(schedule: &Schedule) -> Self {
        SamplerSettings::subsampled(schedule, ONBOARD_LEVEL_EVERY, 1)
    }

    /// The number of levels visited out of `levels`.
    pub const fn visited_levels(&self, levels: u32) -> u32 {
        if self.level_every == 0 || levels == 0 {
            return 0;
        }
        let strided = (levels - 1) / self.level_every + 1;
        // The last level is added when the stride does not land on it.
        if (levels - 1).is_multiple_of(self.level_every) {
            strided
        } else {
            strided + 1
        }
    }

    /// Score evaluations per sample of [`sample_inpainted`] with guidance weight `guidance`:
    /// [`SamplerSettings::evaluations`] plus one per Langevin step when `guidance > 0`.
    pub const fn inpainted_evaluations(&self, levels: u32, guidance: f32) -> u64 {
        let steps = self.visited_levels(levels) as u64 * self.steps_per_level as u64;
        self.evaluations(levels) + if guidance > 0.0 { steps } else { 0 }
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
#[non_exhaustive]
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
            SampleError::Network(e) => write!(f, "sampler: {e}"),
            SampleError::NonFinite { level, step: Some(s) } => {
                write!(f, "a value became NaN or infinite at level {level}, step {s}")
            }
            SampleError::NonFinite { level, step: None } => {
                write!(
                    f,
                    "a value became NaN or infinite in the denoising step (level {level})"
                )
            }
        }
    }
}

impl core::error::Error for SampleError {}

/// The f32 scratch values [`sample_inpainted`] needs with guidance: [`scratch_len`] plus two
/// more images (the shifted input and its score). 14,976 (59,904 bytes) for ngf 8, 64 nodes.
pub const fn guided_scratch_len(ngf: usize, nodes: usize) -> usize {
    guided_scratch_len_rows(ngf, ROWS, nodes)
}

/// [`guided_scratch_len`] for images of `rows` rows (the model's family's).
pub const fn guided_scratch_len_rows(ngf: usize, rows: usize, nodes: usize) -> usize {
    let base = scratch_len_rows(ngf, rows, nodes);
    let Some(per) = rows.checked_mul(2) else {
        return usize::MAX;
    };
    match per.checked_mul(nodes) {
        Some(images) if base != usize::MAX => match base.checked_add(images) {
            Some(total) => total,
            None => usize::MAX,
        },
        _ => usize::MAX,
    }
}

/// The f32 scratch values [`sample`] needs: the network's scratch plus three images (x, the
/// score, the noise) of `6 nodes` values. 14,208 (56,832 bytes) for ngf 8, 64 nodes.
pub const fn scratch_len(ngf: usize, nodes: usize) -> usize {
    scratch_len_rows(ngf, ROWS, nodes)
}

/// [`scratch_len`] for images of `rows` rows (the model's family's).
pub const fn scratch_len_rows(ngf: usize, rows: usize, nodes: usize) -> usize {
    let net = Ncsnv2::scratch_len_rows(ngf, rows, nodes);
    let Some(per) = rows.checked_mul(3) else {
        return usize::MAX;
    };
    match per.checked_mul(nodes) {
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
    anneal_one(net, schedule, settings, Start::Uniform, None, stream, scratch, image)
}

/// Known entries of the scaled image for [`sample_inpainted`]: both `6 n` long, `values[i]`
/// is used where `known[i]` (scaled units; see [`crate::conditioning::known_entries`]).
#[derive(Clone, Copy, Debug)]
pub struct Known<'a> {
    /// The known values, scaled image `[6, n]`.
    pub values: &'a [f32],
    /// Where the values are known, `[6, n]`.
    pub known: &'a [bool],
    /// Reconstruction-guidance weight `w` (module docs; 0 = replacement only, which ignores
    /// known positions with this model). [`Known::DEFAULT_GUIDANCE`] is the measured default.
    pub guidance: f32,
    /// Hold the known end positions by shifting the whole denoised path
    /// ([`crate::conditioning::EndShift`]); the few-step sampler ([`crate::edm`]) only, the
    /// Langevin samplers refuse it.
    pub shift: Option<EndShift>,
}

impl<'a> Known<'a> {
    /// The measured best guidance weight of the Langevin samplers with both ends and the time
    /// row held: below it the known positions are ignored, above it the guesses gain little
    /// (the sweep is in `docs/conditioning.md`).
    pub const DEFAULT_GUIDANCE: f32 = 32.0;

    /// The Langevin samplers' hold: `values` where `known`, reconstruction guidance
    /// [`Known::DEFAULT_GUIDANCE`], no end shift.
    pub fn guided(values: &'a [f32], known: &'a [bool]) -> Self {
        Known {
            values,
            known,
            guidance: Self::DEFAULT_GUIDANCE,
            shift: None,
        }
    }

    /// The few-step sampler's hold ([`crate::edm::EdmSettings::FROM_GUESS`]): `values` where
    /// `known`, the end positions held by [`EndShift`] for images scaled by `scaling`, no
    /// guidance (one evaluation per step).
    pub fn shifted(values: &'a [f32], known: &'a [bool], scaling: &Scaling) -> Self {
        Known {
            values,
            known,
            guidance: 0.0,
            shift: Some(EndShift::of(scaling)),
        }
    }

    /// Score evaluations per sample with these settings:
    /// [`SamplerSettings::inpainted_evaluations`] at this guidance weight.
    pub fn evaluations(&self, settings: &SamplerSettings, levels: u32) -> u64 {
        settings.inpainted_evaluations(levels, self.guidance)
    }
}

/// [`sample`] with the entries of `known` held at their values (module docs, "Inpainting"):
/// the returned `image` equals `known.values` wherever `known.known` is set.
///
/// Errors: as [`sample`], and [`SampleError::Length`] when the known buffers are not `6 n`.
pub fn sample_inpainted(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    known: Known<'_>,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    anneal_one(
        net,
        schedule,
        settings,
        Start::Uniform,
        Some(known),
        stream,
        scratch,
        image,
    )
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
    anneal_one(
        net,
        schedule,
        settings,
        Start::Given { first_level },
        None,
        stream,
        scratch,
        image,
    )
}

/// [`anneal_from`] with the entries of `known` held (module docs, "Inpainting"): for
/// example a baseline guess that already meets the boundary conditions, plus
/// `sigma_first z`, refined by the model from `first_level` on (SDEdit) while the boundary
/// conditions stay fixed.
///
/// Errors: as [`anneal_from`] and [`sample_inpainted`].
#[allow(clippy::too_many_arguments)]
pub fn anneal_from_inpainted(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    first_level: u32,
    known: Known<'_>,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    anneal_one(
        net,
        schedule,
        settings,
        Start::Given { first_level },
        Some(known),
        stream,
        scratch,
        image,
    )
}

/// Where a run starts.
#[derive(Clone, Copy)]
enum Start {
    /// `x0 ~ U[0, 1)` from the stream, at level 0.
    Uniform,
    /// The caller's image, at this level.
    Given { first_level: u32 },
}

/// A score model for a stack of images, the network call of the samplers: `s(x_b, sigma)`
/// for every image `x_b` in a buffer of `k` images `[k, 6, n]` (k = the number of samples
/// drawn together). [`Ncsnv2`] with its scratch is one, one image at a time; the host's
/// batched engine (`nn::batch`, feature `host-simd`) is another.
pub trait Score {
    /// Image columns n (trajectory nodes).
    fn nodes(&self) -> usize;

    /// Image rows (the family's; the ballistic family's six unless the model says otherwise).
    fn rows(&self) -> usize {
        ROWS
    }

    /// `out = s(xs, sigma)` image by image; `xs` and `out` hold `k * rows * n` values.
    fn score(&mut self, xs: &[f32], sigma: f32, out: &mut [f32]) -> Result<(), NnError>;
}

/// [`Ncsnv2::forward`] image by image in `scratch` ([`Ncsnv2::scratch_len`] values): the
/// single-sample network as a [`Score`].
pub struct NetScore<'n, 'a, 's> {
    /// The network.
    pub net: &'n Ncsnv2<'a>,
    /// Its memory, at least [`Ncsnv2::scratch_len`] values.
    pub scratch: &'s mut [f32],
}

impl Score for NetScore<'_, '_, '_> {
    fn nodes(&self) -> usize {
        self.net.nodes()
    }

    fn rows(&self) -> usize {
        self.net.rows()
    }

    fn score(&mut self, xs: &[f32], sigma: f32, out: &mut [f32]) -> Result<(), NnError> {
        let len = self.net.image_len();
        for (x, o) in xs.chunks(len).zip(out.chunks_mut(len)) {
            self.net.forward(x, sigma, self.scratch, o)?;
        }
        Ok(())
    }
}

/// The f32 values [`sample_batch`] needs besides the images for `count` samples of `nodes`
/// columns: the score and the noise of each image, and with guidance (`guided`) the shifted
/// input and its score. `usize::MAX` on overflow.
pub const fn batch_buffers_len(nodes: usize, count: usize, guided: bool) -> usize {
    batch_buffers_len_rows(ROWS, nodes, count, guided)
}

/// [`batch_buffers_len`] for images of `rows` rows.
pub const fn batch_buffers_len_rows(rows: usize, nodes: usize, count: usize, guided: bool) -> usize {
    let per: usize = if guided { 4 } else { 2 };
    let Some(per_rows) = per.checked_mul(rows) else {
        return usize::MAX;
    };
    match per_rows.checked_mul(nodes) {
        Some(v) => match v.checked_mul(count) {
            Some(t) => t,
            None => usize::MAX,
        },
        None => usize::MAX,
    }
}

/// Draws `streams.len()` samples together, sample `b` from `streams[b]`, each exactly as
/// [`sample`] (or [`sample_inpainted`] with `known`) draws it from the same stream, except
/// that the network calls are `score`'s: every score evaluation is one call on all images.
/// With [`Ncsnv2`]'s own forward as `score`, the images are [`sample`]'s bit for bit.
///
/// - `buffers`: at least [`batch_buffers_len`]`(nodes, count, guided)` values; overwritten.
/// - `images`: `count * 6 n` values, receives the clamped images `[count, 6, n]`.
///
/// Errors: as [`sample_inpainted`]; [`SampleError::NonFinite`] when any sample's value is
/// NaN or infinite after a step.
pub fn sample_batch<S: Score>(
    score: &mut S,
    schedule: &Schedule,
    settings: &SamplerSettings,
    known: Option<Known<'_>>,
    streams: &mut [NoiseStream],
    buffers: &mut [f32],
    images: &mut [f32],
) -> Result<SampleStats, SampleError> {
    anneal(
        score,
        schedule,
        settings,
        Start::Uniform,
        known,
        streams,
        buffers,
        images,
    )
}

/// Splits the sampler's `scratch` into the network's part and the buffers of one image, and
/// runs [`anneal`] with [`NetScore`].
#[allow(clippy::too_many_arguments)]
fn anneal_one(
    net: &Ncsnv2<'_>,
    schedule: &Schedule,
    settings: &SamplerSettings,
    start: Start,
    known: Option<Known<'_>>,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    let guided = known.is_some_and(|k| k.guidance > 0.0);
    let needed = if guided {
        guided_scratch_len_rows(net.ngf(), net.rows(), net.nodes())
    } else {
        scratch_len_rows(net.ngf(), net.rows(), net.nodes())
    };
    let (mut score, buffers) = NetScore::split(net, scratch, needed)?;
    anneal(
        &mut score,
        schedule,
        settings,
        start,
        known,
        core::slice::from_mut(stream),
        buffers,
        image,
    )
}

impl<'n, 'a, 's> NetScore<'n, 'a, 's> {
    /// Splits a single-sample sampler's `scratch` (at least `needed` values) into the
    /// network's part ([`Ncsnv2::scratch_len`]) as a score and the sampler's buffers.
    pub(crate) fn split(
        net: &'n Ncsnv2<'a>,
        scratch: &'s mut [f32],
        needed: usize,
    ) -> Result<(Self, &'s mut [f32]), SampleError> {
        if scratch.len() < needed {
            return Err(SampleError::Length {
                what: "sampler scratch",
                expected: needed,
                got: scratch.len(),
            });
        }
        let (net_scratch, buffers) = scratch.split_at_mut(net.scratch_values());
        Ok((
            NetScore {
                net,
                scratch: net_scratch,
            },
            buffers,
        ))
    }
}

/// The end of every sampler: each value clamped to [0, 1], then the `known` entries of each
/// image (`len` values) set to their values exactly.
pub(crate) fn clamp_and_hold(x: &mut [f32], len: usize, known: Option<Known<'_>>) {
    for xi in x.iter_mut() {
        *xi = xi.clamp(0.0, 1.0);
    }
    if let Some(k) = known {
        for xb in x.chunks_mut(len) {
            for ((xi, &yi), &m) in xb.iter_mut().zip(k.values).zip(k.known) {
                if m {
                    *xi = yi;
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn anneal<S: Score>(
    net: &mut S,
    schedule: &Schedule,
    settings: &SamplerSettings,
    start: Start,
    known: Option<Known<'_>>,
    streams: &mut [NoiseStream],
    buffers: &mut [f32],
    images: &mut [f32],
) -> Result<SampleStats, SampleError> {
    settings.check()?;
    let levels = schedule.levels;
    let sigma_l = schedule
        .sigma(levels.wrapping_sub(1))
        .ok_or(SampleError::Settings("the schedule needs at least 2 levels"))?;
    let len = net.rows() * net.nodes();
    let count = streams.len();
    let total = len * count;
    if count == 0 || images.len() != total {
        return Err(SampleError::Length {
            what: "image",
            expected: total.max(len),
            got: images.len(),
        });
    }
    let guided = known.filter(|k| k.guidance > 0.0);
    if let Some(k) = known {
        for (what, got) in [("known values", k.values.len()), ("known mask", k.known.len())] {
            if got != len {
                return Err(SampleError::Length {
                    what,
                    expected: len,
                    got,
                });
            }
        }
        if !k.guidance.is_finite() || k.guidance < 0.0 {
            return Err(SampleError::Settings("guidance must be finite and at least 0"));
        }
        if k.shift.is_some() {
            return Err(SampleError::Settings("the end shift is for the few-step sampler only"));
        }
    }
    let needed = batch_buffers_len_rows(net.rows(), net.nodes(), count, guided.is_some());
    if buffers.len() < needed {
        return Err(SampleError::Length {
            what: "sampler scratch",
            expected: needed,
            got: buffers.len(),
        });
    }
    let (score, rest) = buffers.split_at_mut(total);
    let (z, rest) = rest.split_at_mut(total);
    let (shifted, rest) = rest.split_at_mut(if guided.is_some() { total } else { 0 });
    let shifted_score = &mut rest[..shifted.len()];
    let x = images;
    let is_known = |i: usize| known.is_some_and(|k| k.known[i]);
    let mut score_of = |x: &[f32], sigma: f64, score: &mut [f32], stats: &mut SampleStats| -> Result<(), SampleError> {
        net.score(x, sigma as f32, score)?;
        stats.evaluations += 1;
        if let Some(k) = guided {
            guide(net, k, x, sigma, score, shifted, shifted_score)?;
            stats.evaluations += 1;
        }
        Ok(())
    };

    let mut level = match start {
        Start::Uniform => {
            for (stream, xb) in streams.iter_mut().zip(x.chunks_mut(len)) {
                stream.fill_uniform(xb);
            }
            0
        }
        Start::Given { first_level } if first_level < levels => first_level,
        Start::Given { .. } => return Err(SampleError::Settings("first level outside the schedule")),
    };
    let mut stats = SampleStats {
        evaluations: 0,
        levels: 0,
    };
    loop {
        let sigma = schedule
            .sigma(level)
            .ok_or(SampleError::Settings("level outside the schedule"))?;
        let alpha = settings.eps * sigma * sigma / (sigma_l * sigma_l);
        let (alpha32, noise32) = (alpha as f32, libm::sqrt(2.0 * alpha) as f32);
        let sigma32 = sigma as f32;
        for step in 0..settings.steps_per_level {
            for (stream, zb) in streams.iter_mut().zip(z.chunks_mut(len)) {
                stream.fill_gaussian(zb);
            }
            if let Some(k) = known {
                for (xb, zb) in x.chunks_mut(len).zip(z.chunks(len)) {
                    for (((xi, &yi), &m), &zi) in xb.iter_mut().zip(k.values).zip(k.known).zip(zb) {
                        if m {
                            *xi = yi + zi * sigma32;
                        }
                    }
                }
            }
            score_of(x, sigma, score, &mut stats)?;
            let mut finite = true;
            for ((xb, sb), zb) in x.chunks_mut(len).zip(score.chunks(len)).zip(z.chunks(len)) {
                for (i, ((xi, &si), &zi)) in xb.iter_mut().zip(sb).zip(zb).enumerate() {
                    if is_known(i) {
                        continue;
                    }
                    *xi = (*xi + si * alpha32) + zi * noise32;
                    finite &= xi.is_finite();
                }
            }
            if !finite {
                return Err(SampleError::NonFinite {
                    level,
                    step: Some(step),
                });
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
        // Unguided: the denoising step moves by sigma_L^2 s, ten times the last Langevin
        // step at the paper's eps, and the guidance term would overshoot by as much.
        net.score(x, sigma_l as f32, score)?;
        stats.evaluations += 1;
        let step32 = (sigma_l * sigma_l) as f32;
        let mut finite = true;
        for (xb, sb) in x.chunks_mut(len).zip(score.chunks(len)) {
            for (i, (xi, &si)) in xb.iter_mut().zip(sb).enumerate() {
                if is_known(i) {
                    continue;
                }
                *xi += si * step32;
                finite &= xi.is_finite();
            }
        }
        if !finite {
            return Err(SampleError::NonFinite {
                level: levels - 1,
                step: None,
            });
        }
    }
    clamp_and_hold(x, len, known);
    Ok(stats)
}

/// Adds reconstruction guidance to `score` = s(x) at `sigma` (module docs) for every image
/// of `x`: one more evaluation at `x + d r` (`d` per image) into `shifted_score`, then
/// `s += w (r / sigma^2 + (s(x + d r) - s(x)) / d)` (the second term alone off the mask,
/// where `r = 0`).
fn guide<S: Score>(
    net: &mut S,
    known: Known<'_>,
    x: &[f32],
    sigma: f64,
    score: &mut [f32],
    shifted: &mut [f32],
    shifted_score: &mut [f32],
) -> Result<(), SampleError> {
    let len = known.values.len();
    let s2 = (sigma * sigma) as f32;
    // r = m (y - x0) of one image into `r`, and the step d: `None` when there is nothing to
    // pull towards (or a non-finite state, which the caller reports).
    let residual = |xb: &[f32], sb: &[f32], r: &mut [f32]| -> Option<f32> {
        let mut r_max = 0f32;
        for i in 0..len {
            let ri = if known.known[i] {
                known.values[i] - (xb[i] + s2 * sb[i])
            } else {
                0.0
            };
            r[i] = ri;
            r_max = r_max.max(libm::fabsf(ri));
        }
        (r_max > 0.0 && r_max.is_finite()).then(|| 0.1 * sigma as f32 / r_max)
    };
    for ((xb, sb), shb) in x.chunks(len).zip(score.chunks(len)).zip(shifted.chunks_mut(len)) {
        match residual(xb, sb, shb) {
            // `shb` holds r until here.
            Some(d) => {
                for (sh, &xi) in shb.iter_mut().zip(xb) {
                    *sh = xi + d * *sh;
                }
            }
            // The evaluation is spent anyway, so that the count does not depend on the values.
            None => shb.copy_from_slice(xb),
        }
    }
    net.score(shifted, sigma as f32, shifted_score)?;
    let w = known.guidance;
    for ((xb, sb), (shb, ssb)) in x
        .chunks(len)
        .zip(score.chunks_mut(len))
        .zip(shifted.chunks_mut(len).zip(shifted_score.chunks(len)))
    {
        // r again (into `shifted`, no longer needed), from the same x and s.
        let Some(d) = residual(xb, sb, shb) else { continue };
        for i in 0..len {
            sb[i] += w * (shb[i] / s2 + (ssb[i] - sb[i]) / d);
        }
    }
    Ok(())
}

/// Unscales an image `[6, n]` into a trajectory `[5, n]` in the dataset's units (t s, x y km,
/// vx vy km/s), in f64, value by value with [`Scaling::unscale`]: row 0 times `t_max_s`, rows
/// 1-4 `min + v (max - min)`; the padding row is dropped.
pub fn unscale(scaling: &Scaling, image: &[f32], traj: &mut [f64]) -> Result<(), SampleError> {
    let n = image.len() / 6;
    if n == 0 || image.len() != 6 * n {
        return Err(SampleError::Length {
            what: "image",
            expected: 6 * n.max(1),
            got: image.len(),
        });
    }
    if traj.len() != 5 * n {
        return Err(SampleError::Length {
            what: "trajectory",
            expected: 5 * n,
            got: traj.len(),
        });
    }
    for (k, t) in traj[..n].iter_mut().enumerate() {
        *t = scaling.unscale(Scaling::T, f64::from(image[k]));
    }
    for row in 1..5 {
        for k in 0..n {
            traj[row * n + k] = scaling.unscale(row, f64::from(image[row * n + k]));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
