//! Sampling with traj-core on the host: the flat weight file, the network of `traj_core::nn`
//! and the sampler of `traj_core::langevin`, over several threads. Sample `j` always uses
//! noise stream `j`, so the result does not depend on the thread count. Two kernels:
//!
//! - [`Kernels::Batched`] (the default): the annealed Langevin sampler on groups of 16
//!   samples, each network call one pass of the batched engine (`traj_core::nn::batch`:
//!   AVX-512 or AVX2 with FMA where the CPU has them), a group per task. It agrees with the
//!   exact path to rounding (the tests bound the difference), not bit for bit.
//! - [`Kernels::Exact`]: one sample per task on the single-sample engine, exactly the code
//!   the firmware runs (bit for bit); the probability-flow ODE always runs here.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use traj_core::edm::{self, EdmSettings};
use traj_core::langevin::{self, Known, OdeMethod, SampleError, SamplerSettings};
use traj_core::nn::batch::{self, BatchScore, BatchScratch, Isa, LANES, Lanes};
use traj_core::nn::{Ncsnv2, NnError};
use traj_core::rng::NoiseStream;
use traj_core::weights::WeightsView;

/// Which of traj-core's samplers runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CoreSampler {
    /// Annealed Langevin (`langevin::sample`), the paper's.
    Langevin(SamplerSettings),
    /// The deterministic probability-flow ODE (`langevin::sample_ode`) over every k-th level.
    Ode {
        /// Visit levels 0, k, 2k, ... and the last.
        level_every: u32,
        /// Euler or Heun.
        method: OdeMethod,
    },
    /// A few-step sampler along a chosen noise path (`traj_core::edm`).
    Edm(EdmSettings),
}

impl CoreSampler {
    /// Score evaluations per sample for a schedule of `levels` levels.
    pub fn evaluations(&self, levels: u32) -> u64 {
        match *self {
            CoreSampler::Langevin(s) => s.evaluations(levels),
            CoreSampler::Ode { level_every, method } => langevin::ode_evaluations(levels, level_every, method),
            CoreSampler::Edm(e) => e.evaluations(),
        }
    }

    /// Levels visited per sample.
    pub fn visited_levels(&self, levels: u32) -> u32 {
        match *self {
            CoreSampler::Langevin(s) => s.visited_levels(levels),
            CoreSampler::Ode { level_every, .. } => SamplerSettings {
                level_every,
                steps_per_level: 1,
                eps: 1.0,
                denoise: false,
            }
            .visited_levels(levels),
            CoreSampler::Edm(e) => e.steps,
        }
    }
}

/// Which network code runs the samples (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernels {
    /// Groups of 16 samples per network call (Langevin only; the ODE runs [`Kernels::Exact`]).
    Batched,
    /// One sample per call, the firmware's code, bit for bit.
    Exact,
}

impl Kernels {
    /// The kernels that run `sampler`: the ODE always runs exact.
    pub fn for_sampler(self, sampler: &CoreSampler) -> Kernels {
        match sampler {
            CoreSampler::Ode { .. } => Kernels::Exact,
            CoreSampler::Langevin(_) | CoreSampler::Edm(_) => self,
        }
    }

    /// The instruction set the network's kernels use: the batched engine's
    /// (`"avx512"`, `"avx2"`, `"portable"`) or the exact engine's (`"avx2"`, `"portable"`).
    pub fn isa_name(self) -> &'static str {
        match self {
            Kernels::Batched => traj_core::nn::batch::Isa::detect().name(),
            Kernels::Exact => traj_core::nn::host_simd::active(),
        }
    }
}

/// What [`sample_core`] produced.
#[derive(Debug)]
pub struct CoreSamples {
    /// `[count, 5, n]` trajectories in the dataset's units (t s, x y km, vx vy km/s).
    pub trajectories: Vec<f64>,
    /// Nodes n.
    pub nodes: usize,
    /// Score evaluations per sample.
    pub evaluations: u64,
    /// Levels visited per sample.
    pub levels: u32,
    /// Wall time, s.
    pub seconds: f64,
    /// The kernels that ran.
    pub kernels: Kernels,
}

/// Why the core engine could not draw the samples.
#[derive(Debug)]
pub enum EngineError {
    /// The sampler cannot do what was asked: a start image for a sampler other than the few-step
    /// one, or held entries for the probability-flow ODE.
    Unsupported(&'static str),
    /// The weights do not make a network, or cannot be packed for the batched kernels.
    Network {
        /// What was being done.
        what: &'static str,
        /// Why it failed.
        source: NnError,
    },
    /// A sampler refused or failed on the samples `first..end` (global indices).
    Sample {
        /// The first sample of the failed task.
        first: usize,
        /// One past its last sample.
        end: usize,
        /// Why.
        source: SampleError,
    },
    /// Ctrl-C stopped the sampling between tasks ([`crate::interrupt`]).
    Interrupted,
    /// A worker thread panicked, which leaves its output incomplete.
    Thread,
}

impl std::fmt::Display for EngineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EngineError::Unsupported(m) => write!(f, "{m}"),
            EngineError::Network { what, source } => write!(f, "{what}: {source}"),
            EngineError::Sample { first, end, source } if *end == first + 1 => write!(f, "sample {first}: {source}"),
            EngineError::Sample { first, end, source } => write!(f, "samples {first}..{end}: {source}"),
            EngineError::Interrupted => write!(f, "{}", crate::interrupt::Interrupted),
            EngineError::Thread => write!(f, "a sampling thread failed"),
        }
    }
}

impl std::error::Error for EngineError {}

/// Draws `count` samples (global indices `0..count`, noise streams of `seed`) from the flat
/// weights `view` on `threads` threads with annealed Langevin on the batched kernels;
/// `progress(done, count, seconds)` after each sample (each group of 16 on that path).
///
/// Errors: the first sampler error, with the sample's index.
pub fn sample_core(
    view: &WeightsView<'_>,
    settings: &SamplerSettings,
    seed: u64,
    count: usize,
    threads: usize,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<CoreSamples, EngineError> {
    sample_core_with(
        view,
        &CoreSampler::Langevin(*settings),
        None,
        None,
        seed,
        count,
        threads,
        Kernels::Batched,
        progress,
    )
}

/// [`sample_core`] with any of traj-core's samplers and either kernels, holding the `known`
/// entries in every sample if given (inpainting, `traj_core::langevin::sample_inpainted`;
/// Langevin only, the ODE sampler refuses them).
#[allow(clippy::too_many_arguments)]
pub fn sample_core_with(
    view: &WeightsView<'_>,
    sampler: &CoreSampler,
    known: Option<Known<'_>>,
    start: Option<&[f32]>,
    seed: u64,
    count: usize,
    threads: usize,
    kernels: Kernels,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<CoreSamples, EngineError> {
    if start.is_some() && !matches!(sampler, CoreSampler::Edm(_)) {
        return Err(EngineError::Unsupported(
            "only the few-step (EDM) sampler starts from a given image",
        ));
    }
    if known.is_some() && matches!(sampler, CoreSampler::Ode { .. }) {
        return Err(EngineError::Unsupported(
            "the probability-flow ODE sampler does not inpaint; use Langevin or EDM",
        ));
    }
    let h = view.header();
    let (ngf, nodes) = (h.ngf as usize, h.nodes as usize);
    let net = Ncsnv2::from_tensors(ngf, nodes, |name| view.get(name)).map_err(|source| EngineError::Network {
        what: "the weights do not make a network",
        source,
    })?;
    let kernels = kernels.for_sampler(sampler);
    let started = Instant::now();
    let trajectories = match (kernels, sampler) {
        (Kernels::Batched, CoreSampler::Langevin(_) | CoreSampler::Edm(_)) => {
            sample_batched(&net, view, sampler, known, start, seed, count, threads, progress)?
        }
        _ => sample_exact(&net, view, sampler, known, start, seed, count, threads, progress)?,
    };
    // Every sample visits the same levels: the counts follow from the settings.
    let levels = h.schedule.levels;
    Ok(CoreSamples {
        trajectories,
        nodes,
        evaluations: match (sampler, known) {
            (CoreSampler::Langevin(settings), Some(k)) => k.evaluations(settings, levels),
            (CoreSampler::Edm(settings), Some(k)) => settings.inpainted_evaluations(k.guidance),
            _ => sampler.evaluations(levels),
        },
        levels: sampler.visited_levels(levels),
        seconds: started.elapsed().as_secs_f64(),
        kernels,
    })
}

/// The exact path: one sample per task on the single-sample engine.
#[allow(clippy::too_many_arguments)]
fn sample_exact(
    net: &Ncsnv2<'_>,
    view: &WeightsView<'_>,
    sampler: &CoreSampler,
    known: Option<Known<'_>>,
    start: Option<&[f32]>,
    seed: u64,
    count: usize,
    threads: usize,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<Vec<f64>, EngineError> {
    let h = view.header();
    let (ngf, nodes) = (h.ngf as usize, h.nodes as usize);
    let mut trajectories = vec![0.0f64; count * 5 * nodes];
    let init = || {
        (
            vec![0f32; langevin::guided_scratch_len(ngf, nodes).max(edm::scratch_len(ngf, nodes, true))],
            vec![0f32; 6 * nodes],
        )
    };
    run_tasks(
        &mut trajectories,
        5 * nodes,
        5 * nodes,
        threads,
        init,
        progress,
        |(scratch, image), j, slot| {
            let mut stream = NoiseStream::new(seed, j as u64);
            let drawn = match (sampler, known) {
                (CoreSampler::Langevin(settings), Some(k)) => {
                    langevin::sample_inpainted(net, &h.schedule, settings, k, &mut stream, scratch, image)
                }
                (CoreSampler::Langevin(settings), None) => {
                    langevin::sample(net, &h.schedule, settings, &mut stream, scratch, image)
                }
                (CoreSampler::Ode { level_every, method }, _) => {
                    langevin::sample_ode(net, &h.schedule, *level_every, *method, &mut stream, scratch, image)
                }
                (CoreSampler::Edm(settings), known) => {
                    edm::sample(net, settings, start, known, &mut stream, scratch, image)
                }
            };
            drawn
                .and_then(|_| langevin::unscale(&h.scaling, image, slot))
                .map_err(|source| EngineError::Sample {
                    first: j,
                    end: j + 1,
                    source,
                })
        },
    )?;
    Ok(trajectories)
}

/// Runs one task per `per_task` values of `out` (a multiple of `sample_len`, the values of
/// one sample; the last task may be shorter) on up to `threads` threads, tasks handed out
/// in order. Each thread makes its own state with `init`, and `task(state, first_sample,
/// slot)` fills its slot. `progress(done, count, seconds)` after each task, in samples.
/// Stops at the first error and returns it, and between tasks on Ctrl-C
/// ([`crate::interrupt`]).
#[allow(clippy::too_many_arguments)]
fn run_tasks<S>(
    out: &mut [f64],
    sample_len: usize,
    per_task: usize,
    threads: usize,
    init: impl Fn() -> S + Sync,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
    task: impl Fn(&mut S, usize, &mut [f64]) -> Result<(), EngineError> + Sync,
) -> Result<(), EngineError> {
    let count = out.len() / sample_len.max(1);
    // Each task writes only its own slot: disjoint chunks handed out up front.
    let slots: Vec<Mutex<&mut [f64]>> = out.chunks_mut(per_task.max(1)).map(Mutex::new).collect();
    let (next, done) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let failure: Mutex<Option<EngineError>> = Mutex::new(None);
    let started = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(slots.len().max(1)) {
            scope.spawn(|| {
                let mut state = init();
                loop {
                    let t = next.fetch_add(1, Ordering::Relaxed);
                    if t >= slots.len() || failure.lock().map(|f| f.is_some()).unwrap_or(true) {
                        return;
                    }
                    if crate::interrupt::requested() {
                        if let Ok(mut f) = failure.lock() {
                            f.get_or_insert(EngineError::Interrupted);
                        }
                        return;
                    }
                    let result = match slots[t].lock() {
                        Ok(mut slot) => {
                            let samples = slot.len() / sample_len.max(1);
                            task(&mut state, t * per_task / sample_len.max(1), &mut slot).map(|()| samples)
                        }
                        // A poisoned slot: the thread that held it panicked.
                        Err(_) => Err(EngineError::Thread),
                    };
                    match result {
                        Ok(samples) => {
                            let d = done.fetch_add(samples, Ordering::Relaxed) + samples;
                            progress(d, count, started.elapsed().as_secs_f64());
                        }
                        Err(e) => {
                            if let Ok(mut f) = failure.lock() {
                                f.get_or_insert(e);
                            }
                            return;
                        }
                    }
                }
            });
        }
    });
    match failure.into_inner() {
        Ok(None) => Ok(()),
        Ok(Some(e)) => Err(e),
        Err(_) => Err(EngineError::Thread),
    }
}

/// The batched path: groups of [`LANES`] consecutive samples per task, each group one
/// `langevin::sample_batch` on the batched engine.
#[allow(clippy::too_many_arguments)]
fn sample_batched(
    net: &Ncsnv2<'_>,
    view: &WeightsView<'_>,
    sampler: &CoreSampler,
    known: Option<Known<'_>>,
    start: Option<&[f32]>,
    seed: u64,
    count: usize,
    threads: usize,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<Vec<f64>, EngineError> {
    let h = view.header();
    let (ngf, nodes) = (h.ngf as usize, h.nodes as usize);
    let (image, traj) = (6 * nodes, 5 * nodes);
    let guided = known.is_some_and(|k| k.guidance > 0.0);
    let buffers_len = langevin::batch_buffers_len(nodes, LANES, guided).max(edm::buffers_len(nodes, LANES, guided));
    let isa = Isa::detect();
    let mut packed_buf = vec![0f32; net.batch_weights_len()];
    let packed = &net
        .pack_batch_weights(&mut packed_buf)
        .map_err(|source| EngineError::Network {
            what: "packing the weights",
            source,
        })?;
    let mut trajectories = vec![0.0f64; count * traj];
    let init = || {
        let lanes = vec![Lanes::ZERO; batch::lanes_len(ngf, nodes)];
        (lanes, vec![0f32; buffers_len], vec![0f32; LANES * image])
    };
    run_tasks(
        &mut trajectories,
        traj,
        LANES * traj,
        threads,
        init,
        progress,
        |(lanes, buffers, images), first, slot| {
            let size = slot.len() / traj;
            let mut streams: Vec<NoiseStream> = (first..first + size)
                .map(|j| NoiseStream::new(seed, j as u64))
                .collect();
            let mut score = BatchScore {
                net,
                isa,
                packed,
                scratch: BatchScratch { lanes },
            };
            let images = &mut images[..size * image];
            let what = |source| EngineError::Sample {
                first,
                end: first + size,
                source,
            };
            match sampler {
                CoreSampler::Langevin(settings) => {
                    langevin::sample_batch(&mut score, &h.schedule, settings, known, &mut streams, buffers, images)
                }
                CoreSampler::Edm(settings) => {
                    edm::sample_batch(&mut score, settings, start, known, &mut streams, buffers, images)
                }
                CoreSampler::Ode { .. } => Err(langevin::SampleError::Settings(
                    "the probability-flow ODE runs on the exact kernels",
                )),
            }
            .map_err(what)?;
            for (im, tr) in images.chunks(image).zip(slot.chunks_mut(traj)) {
                langevin::unscale(&h.scaling, im, tr).map_err(what)?;
            }
            Ok(())
        },
    )?;
    Ok(trajectories)
}
