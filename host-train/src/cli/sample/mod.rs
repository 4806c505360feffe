//! `traj sample`: samples of a score model (the shipped weights, a flat weight file or a
//! training run's EMA weights), unscaled to the dataset's units and written as float64
//! `[N, 5, n]` .npy.
//!
//! This module holds the arguments and their checks; each engine has its own module:
//! `core_engine` (traj-core's sampler, `--engine core` and `batch`) and `tch_engine`
//! (libtorch, `--engine tch`). Each reads its settings from the arguments, samples, writes its files and
//! builds its report.

mod core_engine;
#[cfg(feature = "torch")]
mod tch_engine;

use std::path::PathBuf;

use clap::ValueEnum;

use super::{CliError, Report};
use crate::sample::core_engine::Kernels;

/// The sampler of `--engine core`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SamplerArg {
    /// Annealed Langevin (Song and Ermon 2020, the paper's configuration).
    Langevin,
    /// Probability-flow ODE, Euler steps (one evaluation per visited level).
    OdeEuler,
    /// Probability-flow ODE, Heun steps (two evaluations per visited level).
    OdeHeun,
    /// The few-step sampler (`traj_core::edm::EdmSettings::FEW_STEP`): Heun with churn along
    /// 20 levels, each step from the sample's measured noise level, 39 evaluations (or
    /// `--steps N`: 2 N - 1).
    FewStep,
}

/// The sampling engine.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// libtorch (this crate's model).
    Tch,
    /// traj-core's no_std engine exactly as the firmware runs it (bit for bit) on the flat
    /// weights, portable noise, one sample per thread.
    Core,
    /// traj-core's sampler on the batched kernels: 16 samples per network call (AVX-512 or
    /// AVX2 with FMA where the CPU has them), the same noise as `core`, equal to it to
    /// rounding and several times faster. The ODE samplers run as `core`.
    Batch,
}

/// The noise generator.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseArg {
    /// libtorch's generator seeded with --seed (stream depends on libtorch, device, batch).
    Tch,
    /// The documented SplitMix64 + polar-method stream (`traj_host::sample::noise`): sample j
    /// always gets stream j, whatever the batch or engine.
    Portable,
}

/// Arguments of `traj sample`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The training run folder (config.toml, checkpoint, scaling.json). With `--engine batch`
    /// or `core` its EMA weights are converted to an in-memory f32 flat file.
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// A flat weight file (`traj export --format flat`), for `--engine batch` (the default
    /// with it) or `--engine core`. Without
    /// --run or --weights: the shipped model's f32 weights
    /// (models/ncsnv2-ngf8-n64/ncsnv2-ngf8-n64-f32.trajw).
    #[arg(long, conflicts_with = "run")]
    pub weights: Option<PathBuf>,
    /// Number of samples.
    #[arg(long)]
    pub count: usize,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file: float64 [count, 5, n], t (s), x, y (km), vx, vy (km/s).
    #[arg(long)]
    pub out: PathBuf,
    /// Samples per batch.
    #[arg(long, default_value_t = 100)]
    pub batch: usize,
    /// Visit only every K-th noise level (and always the smallest); step sizes still use the
    /// full schedule's smallest sigma.
    #[arg(long)]
    pub levels_every: Option<usize>,
    /// Langevin steps per level T (default: the run's configuration).
    #[arg(long)]
    pub steps_per_level: Option<usize>,
    /// Step size constant eps (default: the run's configuration).
    #[arg(long)]
    pub eps: Option<f64>,
    /// Skip the final denoising step.
    #[arg(long)]
    pub no_denoise: bool,
    /// Also write denoising snapshots of one sample, float64 [S, 5, n] in the same units.
    #[arg(long)]
    pub snapshots: Option<PathBuf>,
    /// The sample whose snapshots are recorded (0-based).
    #[arg(long, default_value_t = 0)]
    pub snapshot_sample: usize,
    /// Record a snapshot after every K-th visited level (plus x0, the last level, the output).
    #[arg(long, default_value_t = 1)]
    pub snapshot_every: usize,
    /// Noise generator (default: tch for `--engine tch`; `--engine core` always uses the
    /// portable stream).
    #[arg(long, value_enum)]
    pub noise: Option<NoiseArg>,
    /// Device: auto (CUDA when present), cpu, cuda or cuda:N.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// CPU threads: libtorch's (default: its choice), or `--engine core`'s sampling threads
    /// (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Sampler of `--engine core` and `batch`: the paper's annealed Langevin, the
    /// deterministic probability-flow ODE (Euler = DDIM-style, or Heun) over every
    /// `--levels-every`-th level, or the few-step sampler (39 evaluations).
    #[arg(long, value_enum, default_value_t = SamplerArg::Langevin)]
    pub sampler: SamplerArg,
    /// Sampling engine (default: tch with `--run`, else batch).
    #[arg(long, value_enum)]
    pub engine: Option<Engine>,
    /// Levels of `--sampler few-step` (default 20).
    #[arg(long)]
    pub steps: Option<u32>,
}

/// The `--sampler` name as written on the command line (`few-step`).
pub fn sampler_name(sampler: SamplerArg) -> String {
    sampler
        .to_possible_value()
        .map_or_else(|| format!("{sampler:?}"), |v| v.get_name().to_string())
}

/// Checks the arguments that do not depend on the weights and returns the engine to run.
fn check_args(args: &Args) -> Result<Engine, CliError> {
    super::check_out_file(&args.out)?;
    if let Some(path) = &args.snapshots {
        super::check_out_file(path)?;
    }
    let engine = args
        .engine
        .unwrap_or(if args.run.is_none() { Engine::Batch } else { Engine::Tch });
    if engine == Engine::Tch && args.sampler != SamplerArg::Langevin {
        return Err(CliError::Usage(
            "--sampler ode-euler/ode-heun/few-step needs --engine core or batch".into(),
        ));
    }
    if args.count == 0 || args.batch == 0 {
        return Err(CliError::Usage("--count and --batch must be at least 1".into()));
    }
    if let Some(e) = args.eps
        && !(e.is_finite() && e > 0.0)
    {
        return Err(CliError::Usage(format!("--eps must be finite and positive, got {e}")));
    }
    if args.snapshots.is_some() && args.snapshot_sample >= args.count {
        return Err(CliError::Usage(format!(
            "--snapshot-sample {} is outside the {} samples",
            args.snapshot_sample, args.count
        )));
    }
    Ok(engine)
}

/// Runs `traj sample`; progress goes to stderr (one line per batch), also with `--json`.
pub fn run(args: &Args) -> Result<Report, CliError> {
    match check_args(args)? {
        Engine::Core => core_engine::run(args, Kernels::Exact),
        Engine::Batch => core_engine::run(args, Kernels::Batched),
        #[cfg(feature = "torch")]
        Engine::Tch => tch_engine::run(args),
        #[cfg(not(feature = "torch"))]
        Engine::Tch => Err(CliError::Usage(
            "--engine tch and --run need a traj built with libtorch (the `torch` feature)".into(),
        )),
    }
}

/// The labels file beside a snapshots file: `snapshots.npy` -> `snapshots.labels.json`.
pub fn snapshot_labels_path(snapshots: &std::path::Path) -> PathBuf {
    snapshots.with_extension("labels.json")
}
