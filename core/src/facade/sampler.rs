//! Guesses from the model, unconditioned or for a departure date and time of flight, in the
//! caller's scratch.

use crate::conditioning::{self, Condition};
use crate::edm::{self, EdmSettings};
use crate::family::Family;
use crate::langevin::{self, Known, SampleStats, SamplerSettings};
use crate::rng::NoiseStream;

use super::{Error, Model, Trajectory};

/// Which sampler a [`Sampler`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Method {
    /// The few-step sampler ([`crate::edm`]), the firmware's default: unconditioned
    /// [`EdmSettings::FEW_STEP`] (39 evaluations), for a condition [`EdmSettings::FROM_GUESS`]
    /// from the polar-interpolation guess of its ends, the ends held by the end shift
    /// ([`Known::shifted`], 20 evaluations).
    FewStep,
    /// Annealed Langevin over every level of the weights' own schedule (the paper's sampler:
    /// 1,736 evaluations for the shipped model; twice that for a condition, with guidance
    /// [`Known::DEFAULT_GUIDANCE`]).
    Full,
}

/// The model's sampler for trajectories of `N` nodes, holding its scratch (at least
/// [`Sampler::scratch_len`] f32 values) for its lifetime: the network's activations, the
/// sampler's images, the known entries and the start image of a conditioned guess. The mask
/// of the known entries (`6 N` bools) lives in the value itself.
///
/// Guess `index` under `seed` draws its noise from `NoiseStream::new(seed, index)`, the
/// firmware's and `traj sample --noise portable`'s convention: the same seed, index and
/// weights give the same bits on every target.
#[derive(Debug)]
pub struct Sampler<'m, 'w, 's, const N: usize> {
    model: &'m Model<'w>,
    method: Method,
    scratch: &'s mut [f32],
    known: [[bool; N]; 6],
}

/// Scaled-image values of `N` nodes, `[6, N]`.
const fn image_len(nodes: usize) -> usize {
    6 * nodes
}

impl<'m, 'w, 's, const N: usize> Sampler<'m, 'w, 's, N> {
    /// f32 values of scratch that `method` needs for a model of `ngf` filters and `N` nodes,
    /// conditioned or not: the sampler's own scratch, then three `[6, N]` images (the sample,
    /// the known values, the start). 16,128 values (64,512 bytes) for the shipped model
    /// (ngf 8, 64 nodes) with either method. `usize::MAX` on overflow.
    pub const fn scratch_len(method: Method, ngf: usize) -> usize {
        Self::sampler_len(method, ngf).saturating_add(3 * image_len(N))
    }

    /// The sampler's own part of the scratch: the larger of the unconditioned and the
    /// conditioned need (the few-step sampler's end shift needs no guidance buffers).
    const fn sampler_len(method: Method, ngf: usize) -> usize {
        match method {
            Method::FewStep => edm::scratch_len(ngf, N, false),
            Method::Full => langevin::guided_scratch_len(ngf, N),
        }
    }

    /// A sampler of `model` with `method`, working in `scratch`.
    ///
    /// Errors: [`Error::Family`] for a model that is not of the ballistic planar family (the
    /// facade's trajectories are ballistic), [`Error::Nodes`] when the model's node count is not
    /// `N`, [`Error::BufferTooSmall`] for a scratch shorter than [`Sampler::scratch_len`].
    pub fn new(model: &'m Model<'w>, method: Method, scratch: &'s mut [f32]) -> Result<Self, Error> {
        model.family().expect(Family::BallisticPlanar)?;
        if model.nodes() != N {
            return Err(Error::Nodes {
                model: model.nodes(),
                buffers: N,
            });
        }
        let needed = Self::scratch_len(method, model.ngf());
        let got = scratch.len();
        let scratch = scratch.get_mut(..needed).ok_or(Error::BufferTooSmall {
            what: "sampler scratch",
            needed,
            got,
        })?;
        Ok(Sampler {
            model,
            method,
            scratch,
            known: [[false; N]; 6],
        })
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Network evaluations per guess, unconditioned or conditioned.
    pub fn evaluations(&self, conditioned: bool) -> u64 {
        let schedule = &self.model.header().schedule;
        match (self.method, conditioned) {
            (Method::FewStep, false) => EdmSettings::FEW_STEP.evaluations(),
            (Method::FewStep, true) => EdmSettings::FROM_GUESS.evaluations(),
            (Method::Full, false) => SamplerSettings::from_schedule(schedule).evaluations(schedule.levels),
            (Method::Full, true) => {
                SamplerSettings::from_schedule(schedule).inpainted_evaluations(schedule.levels, Known::DEFAULT_GUIDANCE)
            }
        }
    }

    /// Guess `index` of `seed` with nothing held: a trajectory the model finds likely,
    /// anywhere in its training window, written to `out` in the dataset's units.
    ///
    /// Errors: [`Error::Sample`] (a value became NaN or infinite), [`Error::Network`].
    pub fn guess(&mut self, seed: u64, index: u64, out: &mut Trajectory<N>) -> Result<SampleStats, Error> {
        self.run(None, seed, index, out)
    }

    /// Guess `index` of `seed` for `condition`: the time row, Earth at departure and (with
    /// [`crate::conditioning::Ends::Both`]) Mars at arrival are held
    /// ([`crate::conditioning::known_entries`]); [`Method::FewStep`] starts from their polar
    /// guess ([`crate::conditioning::polar_guess`]). Refine the result with
    /// [`crate::corrector::Boundary::Ephemeris`] of the same condition.
    ///
    /// Errors: [`Error::Condition`] (time of flight not positive, date outside the
    /// ephemeris), and those of [`Sampler::guess`].
    pub fn guess_for(
        &mut self,
        condition: &Condition,
        seed: u64,
        index: u64,
        out: &mut Trajectory<N>,
    ) -> Result<SampleStats, Error> {
        self.run(Some(condition), seed, index, out)
    }

    fn run(
        &mut self,
        condition: Option<&Condition>,
        seed: u64,
        index: u64,
        out: &mut Trajectory<N>,
    ) -> Result<SampleStats, Error> {
        let header = *self.model.header();
        let net = self.model.network();
        let len = image_len(N);
        let (scratch, images) = self.scratch.split_at_mut(Self::sampler_len(self.method, net.ngf()));
        let (image, rest) = images.split_at_mut(len);
        let (values, start) = rest.split_at_mut(len);
        let mask = self.known.as_flattened_mut();
        let mut stream = NoiseStream::new(seed, index);
        if let Some(c) = condition {
            conditioning::known_entries(&header.scaling, c, values, mask)?;
        }
        let stats = match self.method {
            Method::FewStep => {
                let settings = if condition.is_some() {
                    EdmSettings::FROM_GUESS
                } else {
                    EdmSettings::FEW_STEP
                };
                let start = match condition {
                    Some(c) => {
                        conditioning::polar_guess(&header.scaling, c, start)?;
                        Some(&*start)
                    }
                    None => None,
                };
                let scratch = &mut scratch[..edm::scratch_len(net.ngf(), N, false)];
                edm::sample(
                    net,
                    &settings,
                    start,
                    condition.map(|_| Known::shifted(&*values, &*mask, &header.scaling)),
                    &mut stream,
                    scratch,
                    image,
                )?
            }
            Method::Full => {
                let settings = SamplerSettings::from_schedule(&header.schedule);
                match condition.map(|_| Known::guided(&*values, &*mask)) {
                    Some(known) => langevin::sample_inpainted(
                        net,
                        &header.schedule,
                        &settings,
                        known,
                        &mut stream,
                        scratch,
                        image,
                    )?,
                    None => {
                        let scratch = &mut scratch[..langevin::scratch_len(net.ngf(), N)];
                        langevin::sample(net, &header.schedule, &settings, &mut stream, scratch, image)?
                    }
                }
            }
        };
        langevin::unscale(&header.scaling, image, out.as_mut_slice())?;
        Ok(stats)
    }
}
