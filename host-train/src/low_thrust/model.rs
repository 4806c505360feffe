//! A low-thrust model's guesses for one request: images sampled with the entries the request
//! fixes held ([`traj_core::lowthrust::guess::known_entries`]), and the solver's starts from
//! their first columns ([`traj_core::lowthrust::guess::start_from_image`]).
//!
//! Two samplers: annealed Langevin over the model's schedule with reconstruction guidance
//! (two network evaluations per step), and the few-step path of
//! [`traj_core::lowthrust::guess::FEW_STEP`] (Karras et al.'s stochastic sampler at the
//! nominal noise level: the family's images have no padding row to measure it on).

use std::time::Instant;

use traj_core::edm::{self, EdmSettings};
use traj_core::langevin::{self, Known, NetScore, SampleError, SamplerSettings};
use traj_core::lowthrust::Shooting;
use traj_core::lowthrust::guess::{self, GuessError};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::Header;

/// How a guess image is sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GuessSampler {
    /// Annealed Langevin over the model's own schedule, with guidance.
    Langevin,
    /// The few-step path (`settings`), with the known entries held by replacement and
    /// reconstruction guidance of weight `guidance` (0: replacement only, one evaluation per
    /// step).
    FewStep {
        /// The path.
        settings: EdmSettings,
        /// Reconstruction-guidance weight (>= 0).
        guidance: f32,
    },
}

impl GuessSampler {
    /// The default few-step sampler of the low-thrust family.
    pub const FEW_STEP: GuessSampler = GuessSampler::FewStep {
        settings: guess::FEW_STEP,
        guidance: guess::FEW_STEP_GUIDANCE,
    };

    /// Network evaluations per guess with a model of `header`'s schedule.
    pub fn evaluations(&self, header: &Header) -> u64 {
        match self {
            GuessSampler::Langevin => {
                let settings = SamplerSettings::from_schedule(&header.schedule);
                settings.inpainted_evaluations(header.schedule.levels, Known::DEFAULT_GUIDANCE)
            }
            GuessSampler::FewStep { settings, guidance } => settings.inpainted_evaluations(*guidance),
        }
    }
}

/// Why guesses could not be drawn.
#[derive(Debug)]
pub enum DrawError {
    /// The request's known entries could not be built for this model (its scaling).
    Known(GuessError),
    /// The sampler failed (a value became NaN or infinite, or bad settings).
    Sample(SampleError),
}

impl std::fmt::Display for DrawError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DrawError::Known(e) => write!(f, "the request's known entries: {e}"),
            DrawError::Sample(e) => write!(f, "sampling a guess: {e}"),
        }
    }
}

impl std::error::Error for DrawError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            DrawError::Known(e) => Some(e),
            DrawError::Sample(e) => Some(e),
        }
    }
}

/// The guesses of one request.
#[derive(Clone, Debug)]
pub struct Draw {
    /// The sampled images, `[count, 16, n]` scaled.
    pub images: Vec<f32>,
    /// Each image's start (the decision vector `[lambda_r, lambda_v, lambda_m, lambda0]`,
    /// unit length), or why its first column gives none.
    pub starts: Vec<Result<[f64; 8], GuessError>>,
    /// Network evaluations over all guesses.
    pub evaluations: u64,
    /// Wall time of the sampling, s.
    pub sample_s: f64,
}

/// `count` guesses for `shooting`'s request from `net` (a model of the low-thrust family with
/// header `header`), guess `k` from the noise stream `(seed, k)`.
pub fn draw(
    net: &Ncsnv2<'_>,
    header: &Header,
    sampler: GuessSampler,
    shooting: &Shooting,
    count: usize,
    seed: u64,
) -> Result<Draw, DrawError> {
    let started = Instant::now();
    let len = net.image_len();
    let (mut values, mut known) = (vec![0.0f32; len], vec![false; len]);
    guess::known_entries(shooting, &header.scaling, &mut values, &mut known).map_err(DrawError::Known)?;
    let mut images = vec![0.0f32; count * len];
    let mut evaluations = 0;
    match sampler {
        GuessSampler::Langevin => {
            let settings = SamplerSettings::from_schedule(&header.schedule);
            let hold = Known::guided(&values, &known);
            let mut scratch = vec![0.0f32; langevin::guided_scratch_len_rows(net.ngf(), net.rows(), net.nodes())];
            for (k, image) in images.chunks_exact_mut(len).enumerate() {
                let mut stream = NoiseStream::new(seed, k as u64);
                let stats = langevin::sample_inpainted(
                    net,
                    &header.schedule,
                    &settings,
                    hold,
                    &mut stream,
                    &mut scratch,
                    image,
                )
                .map_err(DrawError::Sample)?;
                evaluations += stats.evaluations;
            }
        }
        GuessSampler::FewStep { settings, guidance } => {
            let hold = Known {
                values: &values,
                known: &known,
                guidance,
                shift: None,
            };
            let guided = guidance > 0.0;
            let mut net_scratch = vec![0.0f32; net.scratch_values()];
            let mut buffers = vec![0.0f32; edm::buffers_len_rows(net.rows(), net.nodes(), count, guided)];
            let mut streams: Vec<NoiseStream> = (0..count as u64).map(|k| NoiseStream::new(seed, k)).collect();
            let mut score = NetScore {
                net,
                scratch: &mut net_scratch,
            };
            let stats = edm::sample_batch(
                &mut score,
                &settings,
                None,
                Some(hold),
                &mut streams,
                &mut buffers,
                &mut images,
            )
            .map_err(DrawError::Sample)?;
            evaluations += stats.evaluations * count as u64;
        }
    }
    let starts = images
        .chunks_exact(len)
        .map(|image| {
            guess::start_from_image(shooting, &header.scaling, image).map(|x| {
                let mut x8 = [0.0; 8];
                x8.copy_from_slice(&x[..8]);
                x8
            })
        })
        .collect();
    Ok(Draw {
        images,
        starts,
        evaluations,
        sample_s: started.elapsed().as_secs_f64(),
    })
}
