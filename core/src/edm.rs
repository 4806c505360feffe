//! Few-step sampling along a chosen noise path (after Karras et al. 2022, "Elucidating the
//! design space of diffusion-based generative models", Algorithm 2), on the same [`Score`] as
//! the Langevin sampler, with the step measured on each image's own noise.
//!
//! ## Why the noise is measured
//!
//! NCSNv2 has no noise-level input: its output is `e(x) = sigma s(x, sigma)`, the same for
//! every sigma, the network's estimate of minus the unit noise in `x`. Only the sampler's step
//! uses sigma: the denoiser is `D(x) = x + sigma e(x)`. Stepping with the schedule's nominal
//! sigma (the probability-flow ODE) lets about half of the chains fall behind: their actual
//! noise stays far above the nominal sigma, the steps remove too little, and they end as
//! noise (`docs/sampling.md`, "Why the ODE fails"). Row 5 of every image is padding, 0 in the
//! data, so in a noisy image it holds noise alone: its root mean square measures the image's
//! actual noise level ([`padding_noise`]), and [`NoiseLevel::Measured`] steps from it.
//!
//! ## The sampler
//!
//! For one scaled image `x` (`[6, n]`), with `g(x)` the step's noise level (the nominal
//! `sigma_i`, or measured), the path `sigma_0 > ... > sigma_{N-1} > sigma_N = 0`:
//!
//! ```text
//! x = 0.5 + sigma_0 z                                     z ~ N(0, 1) from the sample's stream
//! for i in 0..N:
//!     phase = high if sigma_i >= split, else low          (its update and churn)
//!     if churn > 0:  x = x + g(x) sqrt((1 + churn)^2 - 1) z
//!     h = g(x) - sigma_{i+1};  e = e(x)
//!     Euler:  x = x + h e
//!     Heun (not on the step to 0):  x' = x + h e;  x = x + h (e + e(x')) / 2
//! x = clamp(x, 0, 1)
//! ```
//!
//! With the nominal level and no churn this is the probability-flow ODE; with the nominal level
//! and churn, Karras's stochastic sampler (the churn raises the level to `sigma_i (1 + churn)`).
//! The last step, to 0, is the Langevin sampler's denoising step (`x + sigma^2 s`).
//! The path is Karras's `sigma_i = (sigma_max^(1/rho) + i / (N - 1) (sigma_min^(1/rho) -
//! sigma_max^(1/rho)))^rho`. Coefficients are computed in f64 and rounded to f32.

use crate::langevin::{Known, NetScore, SampleError, SampleStats, Score, clamp_and_hold};
use crate::nn::Ncsnv2;
use crate::nn::ncsnv2::ROWS;
use crate::rng::NoiseStream;

/// The padding row, 0 in every data image.
const PADDING_ROW: usize = 5;

/// The update between two noise levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Step {
    /// Euler: one evaluation per step.
    Euler,
    /// Heun (second order): two evaluations per step, one on the step to sigma = 0.
    Heun,
}

/// Where a step's noise level comes from (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum NoiseLevel {
    /// The path's sigma_i (times `1 + churn` after churn).
    Nominal,
    /// Each image's own, measured on its padding row ([`padding_noise`]).
    Measured,
}

/// The update and churn of one part of the path.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Phase {
    /// The update.
    pub step: Step,
    /// The noise added back before each step, as a fraction gamma of the level (>= 0).
    pub churn: f64,
}

/// A path and its updates (module docs): levels `sigma_i >= split` take `high`, the others
/// `low`.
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
    /// Where the step's noise level comes from.
    pub level: NoiseLevel,
    /// The updates at `sigma_i >= split`.
    pub high: Phase,
    /// The updates at `sigma_i < split`.
    pub low: Phase,
    /// The level between the phases, scaled units (0: `high` everywhere).
    pub split: f64,
}

impl EdmSettings {
    /// The few-step default for unconditioned samples, onboard and on the host: Heun along 20
    /// levels from sigma 5 to 3e-4 (rho 5), churn 0.6 down to sigma 0.002, the level measured:
    /// 39 evaluations. On the shipped model it beats the paper's bar and the full 1,736-evaluation
    /// Langevin schedule's DRN (`docs/sampling.md`, "Few-step sampling"). For images scaled to
    /// [0, 1] (the dataset's scaling).
    pub const FEW_STEP: EdmSettings = EdmSettings {
        steps: 20,
        sigma_max: 5.0,
        sigma_min: 3e-4,
        rho: 5.0,
        level: NoiseLevel::Measured,
        high: Phase {
            step: Step::Heun,
            churn: 0.6,
        },
        low: Phase {
            step: Step::Heun,
            churn: 0.0,
        },
        split: 0.002,
    };

    /// The few-step path for conditioned guesses started from a cheap guess (the polar
    /// interpolation of the requested ends, [`sample_batch`]'s `start`): Euler along 20 levels
    /// from sigma 0.3 to 3e-4 (rho 5), churn 0.6 down to sigma 0.002, the level measured. Hold
    /// the known entries with [`Known::shifted`] (the end shift, no guidance): 20 evaluations
    /// (`docs/conditioning.md`, "Few-step guesses").
    pub const FROM_GUESS: EdmSettings = EdmSettings {
        steps: 20,
        sigma_max: 0.3,
        sigma_min: 3e-4,
        rho: 5.0,
        level: NoiseLevel::Measured,
        high: Phase {
            step: Step::Euler,
            churn: 0.6,
        },
        low: Phase {
            step: Step::Euler,
            churn: 0.0,
        },
        split: 0.002,
    };

    /// The phase of step `i` (from `sigma_i`).
    fn phase(&self, i: u32) -> Phase {
        if self.sigma(i) >= self.split {
            self.high
        } else {
            self.low
        }
    }

    /// Score evaluations per sample: one per step, and one more for each Heun step that does
    /// not end at sigma = 0.
    pub fn evaluations(&self) -> u64 {
        (0..self.steps)
            .map(|i| 1 + u64::from(self.phase(i).step == Step::Heun && i + 1 < self.steps))
            .sum()
    }

    /// Score evaluations per sample of [`sample_batch`] holding known entries with guidance
    /// weight `guidance`: twice [`EdmSettings::evaluations`] when `guidance > 0`.
    pub fn inpainted_evaluations(&self, guidance: f32) -> u64 {
        self.evaluations() * if guidance > 0.0 { 2 } else { 1 }
    }

    /// sigma_i of the path for `i` in `0..=steps` (`steps` and beyond give 0), scaled units.
    pub fn sigma(&self, i: u32) -> f64 {
        if i >= self.steps {
            return 0.0;
        }
        if self.steps == 1 {
            return self.sigma_max;
        }
        // x^p as exp(p ln x): the exp and log the schedule already links, not another pow.
        let power = |x: f64, p: f64| libm::exp(p * libm::log(x));
        let inv = 1.0 / self.rho;
        let (a, b) = (power(self.sigma_max, inv), power(self.sigma_min, inv));
        power(a + f64::from(i) / f64::from(self.steps - 1) * (b - a), self.rho)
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
        if [self.high.churn, self.low.churn]
            .iter()
            .any(|c| !(*c >= 0.0 && c.is_finite()))
        {
            return Err(SampleError::Settings("churn must be finite and at least 0"));
        }
        if self.split.is_nan() {
            return Err(SampleError::Settings("split must be a number"));
        }
        Ok(())
    }
}

/// The padding row of an image of `rows` rows: row 5 of the ballistic family's six-row
/// images, none in other families' (whose rows all carry data).
pub const fn padding_row(rows: usize) -> Option<usize> {
    if rows == ROWS { Some(PADDING_ROW) } else { None }
}

/// The noise level of one image `[6, n]` measured on its padding row: `sqrt(mean(x_5k^2))`,
/// scaled units. The row is 0 in the data, so this is the realised noise of its n values
/// (relative spread about `1 / sqrt(2 n)` around the level: 9 % for 64 nodes).
pub fn padding_noise(image: &[f32]) -> f64 {
    let n = image.len() / ROWS;
    let row = &image[PADDING_ROW * n..(PADDING_ROW + 1) * n];
    let sum: f64 = row.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
    libm::sqrt(sum / n.max(1) as f64)
}

/// The f32 values [`sample_batch`] needs besides the images for `count` six-row images of
/// `nodes` columns: the network output, the churn's noise (which also holds the Heun trial
/// state), the trial's output, and with guidance (`guided`) the shifted input and its
/// output. `usize::MAX` on overflow.
pub const fn buffers_len(nodes: usize, count: usize, guided: bool) -> usize {
    buffers_len_rows(ROWS, nodes, count, guided)
}

/// [`buffers_len`] for images of `rows` rows (the model's family's).
pub const fn buffers_len_rows(rows: usize, nodes: usize, count: usize, guided: bool) -> usize {
    let per: usize = if guided { 5 } else { 3 };
    let Some(per_row) = per.checked_mul(rows) else {
        return usize::MAX;
    };
    match per_row.checked_mul(nodes) {
        Some(v) => match v.checked_mul(count) {
            Some(t) => t,
            None => usize::MAX,
        },
        None => usize::MAX,
    }
}

/// The f32 scratch of [`sample`]: the network's and [`buffers_len`] for one six-row image.
pub const fn scratch_len(ngf: usize, nodes: usize, guided: bool) -> usize {
    scratch_len_rows(ngf, ROWS, nodes, guided)
}

/// [`scratch_len`] for a network of `rows` rows (the model's family's).
pub const fn scratch_len_rows(ngf: usize, rows: usize, nodes: usize, guided: bool) -> usize {
    Ncsnv2::scratch_len_rows(ngf, rows, nodes).saturating_add(buffers_len_rows(rows, nodes, 1, guided))
}

/// One sample along the path of `settings` (module docs) on the single-sample network, in
/// caller memory: [`sample_batch`] with one image of the network's rows. `known` holds
/// entries as [`sample_batch`] does; `scratch` holds at least [`scratch_len_rows`] values.
///
/// Errors: as [`sample_batch`].
pub fn sample(
    net: &Ncsnv2<'_>,
    settings: &EdmSettings,
    start: Option<&[f32]>,
    known: Option<Known<'_>>,
    stream: &mut NoiseStream,
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<SampleStats, SampleError> {
    let guided = known.is_some_and(|k| k.guidance > 0.0);
    let needed = scratch_len_rows(net.ngf(), net.rows(), net.nodes(), guided);
    let (mut score, buffers) = NetScore::split(net, scratch, needed)?;
    sample_batch(
        &mut score,
        settings,
        start,
        known,
        core::slice::from_mut(stream),
        buffers,
        image,
    )
}

/// Draws `streams.len()` samples together (sample `b` from `streams[b]`) along the path of
/// `settings` (module docs), from noise (`x = 0.5 + sigma_0 z`) or, with `start` (a scaled
/// image `[rows, n]`, e.g. a cheap guess), from `x = start + sigma_0 z` (SDEdit, Meng et al.
/// 2022). Images have the score's rows (`Score::rows`); [`NoiseLevel::Measured`] needs the
/// ballistic family's padding row ([`padding_row`]), [`NoiseLevel::Nominal`] works for any.
///
/// With `known`, the known entries `m` are held at `y` as the Langevin sampler holds them
/// (`langevin` module docs), except the padding row, which measures the level and is set to
/// its value only at the end: before every evaluation `x[m] = y[m] + g z[m]` with fresh noise
/// at the image's level `g`, only `x[!m]` is updated, and after the clamp `x[m] = y[m]`.
/// Reconstruction guidance `w > 0` adds, on the network's sigma-free output,
/// `e += w (r / g + (e(x + d r) - e(x)) / d)` with `r = m (y - (x + g e))` and
/// `d = 0.1 g / max|r|`: the Langevin sampler's guided score times g, one more evaluation per
/// evaluation.
///
/// - `buffers`: at least [`buffers_len_rows`]`(rows, nodes, count, guided)` values;
///   overwritten.
/// - `images`: `count * rows * n` values, receives the clamped images `[count, rows, n]`.
///
/// Errors: [`SampleError::Settings`], [`SampleError::Length`] for buffers or known entries of
/// the wrong size, [`SampleError::NonFinite`] when a value is NaN or infinite after a step
/// (`level` is the step's index), and the network's errors.
pub fn sample_batch<S: Score>(
    score: &mut S,
    settings: &EdmSettings,
    start: Option<&[f32]>,
    known: Option<Known<'_>>,
    streams: &mut [NoiseStream],
    buffers: &mut [f32],
    images: &mut [f32],
) -> Result<SampleStats, SampleError> {
    settings.check()?;
    let rows = score.rows();
    let padding = padding_row(rows);
    if settings.level == NoiseLevel::Measured && padding.is_none() {
        return Err(SampleError::Settings(
            "the measured noise level needs a padding row (six-row images); use the nominal level",
        ));
    }
    let len = rows * score.nodes();
    let count = streams.len();
    let total = len * count;
    if count == 0 || images.len() != total {
        return Err(SampleError::Length {
            what: "image",
            expected: total.max(len),
            got: images.len(),
        });
    }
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
    }
    let guided = known.filter(|k| k.guidance > 0.0);
    let needed = buffers_len_rows(rows, score.nodes(), count, guided.is_some());
    if buffers.len() < needed {
        return Err(SampleError::Length {
            what: "sampler scratch",
            expected: needed,
            got: buffers.len(),
        });
    }
    let (e1, rest) = buffers.split_at_mut(total);
    // The churn's noise and the Heun trial state are never needed at once.
    let (trial, rest) = rest.split_at_mut(total);
    let (e2, rest) = rest.split_at_mut(total);
    let (shifted, rest) = rest.split_at_mut(if guided.is_some() { total } else { 0 });
    let shifted_e = &mut rest[..shifted.len()];
    let x = images;
    // The padding row is the gauge of the measured level: it is never held while sampling.
    let gauge = padding.map_or(len..len, |row| row * score.nodes()..(row + 1) * score.nodes());
    let is_known = |i: usize| known.is_some_and(|k| k.known[i]) && !gauge.contains(&i);
    let finite = |v: &[f32], i: u32| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(SampleError::NonFinite { level: i, step: None })
        }
    };
    let mut stats = SampleStats {
        evaluations: 0,
        levels: 0,
    };

    if let Some(st) = start
        && st.len() != len
    {
        return Err(SampleError::Length {
            what: "start image",
            expected: len,
            got: st.len(),
        });
    }
    fill_noise(streams, x, len);
    let s0 = settings.sigma(0) as f32;
    for xb in x.chunks_mut(len) {
        for (i, xi) in xb.iter_mut().enumerate() {
            *xi = start.map_or(0.5, |st| st[i]) + s0 * *xi;
        }
    }
    for i in 0..settings.steps {
        let (sc, sn) = (settings.sigma(i), settings.sigma(i + 1));
        let phase = settings.phase(i);
        let churn = phase.churn;
        let nominal = sc * (1.0 + churn);
        let level = |xb: &[f32], nominal: f64| match settings.level {
            NoiseLevel::Nominal => nominal,
            NoiseLevel::Measured => padding_noise(xb),
        };
        if churn > 0.0 {
            let z = &mut *trial;
            fill_noise(streams, z, len);
            let grow = libm::sqrt((1.0 + churn) * (1.0 + churn) - 1.0);
            for (xb, zb) in x.chunks_mut(len).zip(z.chunks(len)) {
                let a = (grow * level(xb, sc)) as f32;
                for (xi, &zi) in xb.iter_mut().zip(zb) {
                    *xi += a * zi;
                }
            }
        }
        // The (guided) output; on the known entries, the output that makes the denoised
        // image hold their values: e[m] = (y[m] - x[m]) / g, so that their noise shrinks with
        // the level, as the rest of the image's does.
        let mut output =
            |xs: &mut [f32], nominal: f64, out: &mut [f32], stats: &mut SampleStats| -> Result<(), SampleError> {
                // The network's sigma-free output e = sigma s(x, sigma), evaluated at sigma = 1.
                score.score(xs, 1.0, out)?;
                stats.evaluations += 1;
                if let Some(k) = guided {
                    guide(score, k, is_known, xs, |xb| level(xb, nominal), out, shifted, shifted_e)?;
                    stats.evaluations += 1;
                }
                if let Some(k) = known {
                    for (xb, eb) in xs.chunks(len).zip(out.chunks_mut(len)) {
                        let g = level(xb, nominal) as f32;
                        // The end shift moves the whole path first; the known entries are then
                        // set exactly.
                        if let Some(shift) = k.shift {
                            shift.apply(k.values, k.known, xb, g, eb);
                        }
                        for (i, ((ei, &xi), &yi)) in eb.iter_mut().zip(xb).zip(k.values).enumerate() {
                            if is_known(i) {
                                *ei = (yi - xi) / g;
                            }
                        }
                    }
                }
                Ok(())
            };
        output(x, nominal, e1, &mut stats)?;
        if phase.step == Step::Heun && sn > 0.0 {
            for ((tb, xb), eb) in trial.chunks_mut(len).zip(x.chunks(len)).zip(e1.chunks(len)) {
                let h = (level(xb, nominal) - sn) as f32;
                for ((t, &xi), &ei) in tb.iter_mut().zip(xb).zip(eb) {
                    *t = xi + h * ei;
                }
            }
            finite(trial, i)?;
            output(trial, sn, e2, &mut stats)?;
            for ((xb, ab), bb) in x.chunks_mut(len).zip(e1.chunks(len)).zip(e2.chunks(len)) {
                let h = (0.5 * (level(xb, nominal) - sn)) as f32;
                for ((xi, &a), &b) in xb.iter_mut().zip(ab).zip(bb) {
                    *xi += h * (a + b);
                }
            }
        } else {
            for (xb, eb) in x.chunks_mut(len).zip(e1.chunks(len)) {
                let h = (level(xb, nominal) - sn) as f32;
                for (xi, &ei) in xb.iter_mut().zip(eb) {
                    *xi += h * ei;
                }
            }
        }
        finite(x, i)?;
        stats.levels += 1;
    }
    clamp_and_hold(x, len, known);
    Ok(stats)
}

fn fill_noise(streams: &mut [NoiseStream], z: &mut [f32], len: usize) {
    for (stream, zb) in streams.iter_mut().zip(z.chunks_mut(len)) {
        stream.fill_gaussian(zb);
    }
}

/// Reconstruction guidance on the sigma-free output `e` of every image of `x` at its level
/// `level(x_b)` ([`sample_batch`]): one more evaluation at `x + d r` into `shifted_e`.
#[allow(clippy::too_many_arguments)] // the sampler's buffers, each a distinct role
fn guide<S: Score>(
    net: &mut S,
    known: Known<'_>,
    held: impl Fn(usize) -> bool,
    x: &[f32],
    level: impl Fn(&[f32]) -> f64,
    e: &mut [f32],
    shifted: &mut [f32],
    shifted_e: &mut [f32],
) -> Result<(), SampleError> {
    let len = known.values.len();
    // r = m (y - x0) of one image into `r`, and the step d: `None` when there is nothing to
    // pull towards (or a non-finite state, which the caller reports).
    let residual = |xb: &[f32], eb: &[f32], g: f32, r: &mut [f32]| -> Option<f32> {
        let mut r_max = 0f32;
        for i in 0..len {
            let ri = if held(i) {
                known.values[i] - (xb[i] + g * eb[i])
            } else {
                0.0
            };
            r[i] = ri;
            r_max = r_max.max(libm::fabsf(ri));
        }
        (r_max > 0.0 && r_max.is_finite()).then(|| 0.1 * g / r_max)
    };
    for ((xb, eb), shb) in x.chunks(len).zip(e.chunks(len)).zip(shifted.chunks_mut(len)) {
        match residual(xb, eb, level(xb) as f32, shb) {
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
    net.score(shifted, 1.0, shifted_e)?;
    let w = known.guidance;
    for ((xb, eb), (shb, seb)) in x
        .chunks(len)
        .zip(e.chunks_mut(len))
        .zip(shifted.chunks_mut(len).zip(shifted_e.chunks(len)))
    {
        let g = level(xb) as f32;
        // r again (into `shifted`, no longer needed), from the same x and e.
        let Some(d) = residual(xb, eb, g, shb) else { continue };
        for i in 0..len {
            eb[i] += w * (shb[i] / g + (seb[i] - eb[i]) / d);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
