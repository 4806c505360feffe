//! `traj sample`: annealed Langevin samples from a trained run's EMA weights, unscaled to
//! the dataset's units and written as float64 `[N, 5, n]` .npy.

#[cfg(feature = "torch")]
use std::io::Write;
use std::path::PathBuf;

use serde_json::json;

use super::{CliError, Report};
use crate::npy;
use crate::sample::core_engine::Kernels;
#[cfg(feature = "torch")]
use crate::sample::{self, GenerateOptions, Levels, NoiseKind, SampleError, SamplerConfig, SnapshotConfig};
#[cfg(feature = "torch")]
use crate::train;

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

#[cfg(feature = "torch")]
fn sample_error(e: SampleError) -> CliError {
    match e {
        SampleError::Config(m) => CliError::Usage(m),
        other => CliError::Compute(other.to_string()),
    }
}

/// Runs `traj sample`; progress goes to stderr (one line per batch), also with `--json`.
pub fn run(args: &Args) -> Result<Report, CliError> {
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
    match engine {
        Engine::Core => run_core(args, Kernels::Exact),
        Engine::Batch => run_core(args, Kernels::Batched),
        #[cfg(feature = "torch")]
        Engine::Tch => run_tch(args),
        #[cfg(not(feature = "torch"))]
        Engine::Tch => Err(CliError::Usage(
            "--engine tch and --run need a traj built with libtorch (the `torch` feature)".into(),
        )),
    }
}

/// `--engine tch`: the tch sampler on a training run.
#[cfg(feature = "torch")]
fn run_tch(args: &Args) -> Result<Report, CliError> {
    let quiet = false;
    let Some(run_dir) = &args.run else {
        return Err(CliError::Usage(
            "--engine tch needs --run (a flat file is read by --engine batch or core)".into(),
        ));
    };
    let noise_arg = args.noise.unwrap_or(NoiseArg::Tch);
    let device = train::config::parse_device(&args.device).map_err(|e| CliError::Usage(e.to_string()))?;
    if let Some(t) = args.threads {
        if t == 0 {
            return Err(CliError::Usage("--threads must be at least 1".into()));
        }
        tch::set_num_threads(t as i32);
    }
    let run = train::load_run(run_dir, device).map_err(|e| CliError::Compute(format!("{}: {e}", run_dir.display())))?;
    let mut langevin = run.config.langevin;
    if let Some(t) = args.steps_per_level {
        langevin.steps_per_level = t;
    }
    if let Some(e) = args.eps {
        langevin.eps = e;
    }
    if args.no_denoise {
        langevin.denoise = false;
    }
    let mut cfg = SamplerConfig::new(&run.config.schedule, langevin);
    if let Some(k) = args.levels_every {
        cfg.levels = Levels::Every(k);
    }
    if args.snapshots.is_some() {
        cfg.snapshots = Some(SnapshotConfig {
            sample: args.snapshot_sample,
            every: args.snapshot_every,
        });
    }
    let evaluations = cfg.evaluations().map_err(sample_error)?;
    let levels = cfg.visited_levels().map_err(sample_error)?.len();
    let nodes = run.config.model.nodes;
    let opts = GenerateOptions {
        count: args.count,
        batch: args.batch,
        seed: args.seed,
        noise: match noise_arg {
            NoiseArg::Tch => NoiseKind::Tch,
            NoiseArg::Portable => NoiseKind::Portable,
        },
        device,
    };
    if !quiet {
        eprintln!(
            "sampling {} x {nodes} nodes from {} (step {}) on {device:?}: {levels} levels, {evaluations} evaluations per sample, batch {}",
            args.count,
            run_dir.display(),
            run.step,
            args.batch
        );
    }
    let model = &run.model;
    let generated = sample::generate(
        &mut |x, s| model.forward(x, s),
        nodes,
        &cfg,
        &run.scaling,
        &opts,
        &mut |p| {
            if !quiet {
                let per = p.seconds / p.done as f64;
                eprintln!(
                    "  {}/{} samples, {:.1} s, {:.3} s per sample, ETA {:.0} s",
                    p.done,
                    p.count,
                    p.seconds,
                    per,
                    per * (p.count - p.done) as f64
                );
                let _ = std::io::stderr().flush();
            }
        },
    )
    .map_err(sample_error)?;
    let n = generated.nodes;
    crate::interrupt::check()?;
    let group = crate::atomic::Group::begin();
    npy::write_f64(&args.out, &[args.count, 5, n], &generated.trajectories).map_err(|source| CliError::Npy {
        path: args.out.clone(),
        source,
    })?;
    if let (Some(path), Some(snaps)) = (&args.snapshots, &generated.snapshots) {
        npy::write_f64(path, &[generated.snapshot_count, 5, n], snaps).map_err(|source| CliError::Npy {
            path: path.clone(),
            source,
        })?;
        // Which state each snapshot is, for `traj evaluate`'s panel titles.
        let labels = cfg.snapshot_labels().map_err(sample_error)?;
        let sidecar = snapshot_labels_path(path);
        let text =
            serde_json::to_vec_pretty(&json!({ "labels": labels })).map_err(|e| CliError::Compute(e.to_string()))?;
        crate::atomic::write_atomic(&sidecar, &text).map_err(|source| CliError::Io {
            path: sidecar.clone(),
            source,
        })?;
    }
    // Every output above is renamed into place only now (`atomic::Group`).
    group.commit().map_err(|source| CliError::Io {
        path: args.out.clone(),
        source,
    })?;
    let per = generated.seconds / args.count as f64;
    let json = json!({
        "out": args.out.display().to_string(),
        "snapshots": args.snapshots.as_ref().map(|p| p.display().to_string()),
        "snapshot_count": generated.snapshot_count,
        "count": args.count,
        "nodes": n,
        "run": run_dir.display().to_string(),
        "checkpoint_step": run.step,
        "seed": args.seed,
        "noise": format!("{noise_arg:?}").to_lowercase(),
        "engine": "tch",
        "batch": args.batch,
        "levels": levels,
        "steps_per_level": langevin.steps_per_level,
        "eps": langevin.eps,
        "denoise": langevin.denoise,
        "evaluations_per_sample": evaluations,
        "seconds": generated.seconds,
        "seconds_per_trajectory": per,
        "device": format!("{device:?}"),
        "threads": tch::get_num_threads(),
    });
    let text = format!(
        "wrote {} samples [{}, 5, {n}] to {}{}\n{evaluations} evaluations per sample, {:.1} s ({:.3} s per trajectory) on {device:?}",
        args.count,
        args.count,
        args.out.display(),
        args.snapshots.as_ref().map_or(String::new(), |p| format!(
            ", {} snapshots to {}",
            generated.snapshot_count,
            p.display()
        )),
        generated.seconds,
        per
    );
    Ok(Report { json, text })
}

/// The labels file beside a snapshots file: `snapshots.npy` -> `snapshots.labels.json`.
pub fn snapshot_labels_path(snapshots: &std::path::Path) -> PathBuf {
    snapshots.with_extension("labels.json")
}

/// `--engine core` and `--engine batch`: traj-core's sampler on a flat file (or on the run's
/// weights, converted to an in-memory f32 flat file), portable noise, on `kernels`.
fn run_core(args: &Args, kernels: Kernels) -> Result<Report, CliError> {
    if args.noise == Some(NoiseArg::Tch) {
        return Err(CliError::Usage(
            "--engine core and batch draw the portable stream only (--noise portable)".into(),
        ));
    }
    if args.snapshots.is_some() {
        return Err(CliError::Usage(
            "--snapshots needs --engine tch (traj-core's sampler keeps no history)".into(),
        ));
    }
    let weights = args
        .weights
        .clone()
        .or_else(|| args.run.is_none().then(|| PathBuf::from(traj_models::F32_TRAJW)));
    let (bytes, source) = match (&weights, &args.run) {
        (Some(path), _) => {
            let raw = std::fs::read(path).map_err(|e| CliError::Io {
                path: path.clone(),
                source: e,
            })?;
            (
                traj_export::flat::AlignedBytes::copy_from(&raw),
                path.display().to_string(),
            )
        }
        #[cfg(not(feature = "torch"))]
        (None, Some(_)) => {
            return Err(CliError::Usage(
                "--run needs a traj built with libtorch (the `torch` feature); give --weights FILE".into(),
            ));
        }
        #[cfg(feature = "torch")]
        (None, Some(run_dir)) => {
            let loaded = train::load_run(run_dir, tch::Device::Cpu)
                .map_err(|e| CliError::Compute(format!("{}: {e}", run_dir.display())))?;
            let header = super::export::header_for(&loaded)?;
            let tensors = crate::export::named_tensors(&loaded.vs).map_err(|e| CliError::Compute(e.to_string()))?;
            let file = traj_export::flat::write(&header, &tensors, traj_core::weights::Dtype::F32)
                .map_err(|e| CliError::Compute(format!("converting the run's weights: {e}")))?;
            (
                traj_export::flat::AlignedBytes::copy_from(&file),
                format!("{} (EMA, f32)", run_dir.display()),
            )
        }
        (None, None) => return Err(CliError::Usage("give --weights FILE or --run DIR".into())),
    };
    let view = traj_core::weights::WeightsView::from_bytes(bytes.as_slice())
        .map_err(|e| CliError::Compute(format!("{source}: not a valid weight file: {e}")))?;
    let h = *view.header();
    let mut settings = traj_core::langevin::SamplerSettings::from_schedule(&h.schedule);
    if let Some(k) = args.levels_every {
        settings.level_every = u32::try_from(k).map_err(|_| CliError::Usage("--levels-every is too large".into()))?;
    }
    if let Some(t) = args.steps_per_level {
        settings.steps_per_level =
            u32::try_from(t).map_err(|_| CliError::Usage("--steps-per-level is too large".into()))?;
    }
    if let Some(e) = args.eps {
        settings.eps = e;
    }
    if args.no_denoise {
        settings.denoise = false;
    }
    if settings.level_every == 0 || settings.steps_per_level == 0 {
        return Err(CliError::Usage(
            "--levels-every and --steps-per-level must be at least 1".into(),
        ));
    }
    let threads = match args.threads {
        Some(0) => return Err(CliError::Usage("--threads must be at least 1".into())),
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    use crate::sample::core_engine::CoreSampler;
    use traj_core::langevin::OdeMethod;
    let sampler = match args.sampler {
        SamplerArg::Langevin => CoreSampler::Langevin(settings),
        SamplerArg::OdeEuler => CoreSampler::Ode {
            level_every: settings.level_every,
            method: OdeMethod::Euler,
        },
        SamplerArg::OdeHeun => CoreSampler::Ode {
            level_every: settings.level_every,
            method: OdeMethod::Heun,
        },
        SamplerArg::FewStep => CoreSampler::Edm(traj_core::edm::EdmSettings {
            steps: match args.steps {
                Some(0) => return Err(CliError::Usage("--steps must be at least 1".into())),
                Some(s) => s,
                None => traj_core::edm::EdmSettings::FEW_STEP.steps,
            },
            ..traj_core::edm::EdmSettings::FEW_STEP
        }),
    };
    if args.steps.is_some() && args.sampler != SamplerArg::FewStep {
        return Err(CliError::Usage("--steps goes with --sampler few-step".into()));
    }
    let evaluations = sampler.evaluations(h.schedule.levels);
    eprintln!(
        "sampling {} x {} nodes from {source} (step {}) with traj-core ({:?}) on {threads} threads: {} levels, {evaluations} evaluations per sample",
        args.count,
        h.nodes,
        h.train_steps,
        args.sampler,
        sampler.visited_levels(h.schedule.levels)
    );
    let every = (args.count / 20).max(1);
    let progress = |done: usize, count: usize, seconds: f64| {
        if done.is_multiple_of(every) || done == count {
            let per = seconds / done as f64;
            eprintln!(
                "  {done}/{count} samples, {seconds:.1} s, {per:.3} s per sample, ETA {:.0} s",
                per * (count - done) as f64
            );
        }
    };
    let drawn = crate::sample::core_engine::sample_core_with(
        &view, &sampler, None, None, args.seed, args.count, threads, kernels, &progress,
    )
    .map_err(|e| CliError::Compute(e.to_string()))?;
    let n = drawn.nodes;
    crate::interrupt::check()?;
    npy::write_f64(&args.out, &[args.count, 5, n], &drawn.trajectories).map_err(|source| CliError::Npy {
        path: args.out.clone(),
        source,
    })?;
    let per = drawn.seconds / args.count as f64;
    let json = json!({
        "out": args.out.display().to_string(),
        "count": args.count,
        "nodes": n,
        "weights": source,
        "checkpoint_step": h.train_steps,
        "dtype": if view.dtype() == traj_core::weights::Dtype::F16 { "f16" } else { "f32" },
        "seed": args.seed,
        "noise": "portable",
        "engine": if drawn.kernels == Kernels::Batched { "batch" } else { "core" },
        "sampler": match args.sampler {
            SamplerArg::Langevin => "langevin",
            SamplerArg::OdeEuler => "ode-euler",
            SamplerArg::OdeHeun => "ode-heun",
            SamplerArg::FewStep => "few-step",
        },
        "kernels": super::generate::kernels_name(drawn.kernels),
        "kernel": drawn.kernels.isa_name(),
        "threads": threads,
        "levels": drawn.levels,
        "steps_per_level": settings.steps_per_level,
        "eps": settings.eps,
        "denoise": settings.denoise,
        "evaluations_per_sample": drawn.evaluations,
        "seconds": drawn.seconds,
        "seconds_per_trajectory": per,
        "cpu_seconds_per_trajectory": per * threads as f64,
    });
    let text = format!(
        "wrote {} samples [{}, 5, {n}] to {} (traj-core, {} kernels, {})\n{} evaluations per sample, {:.1} s ({:.3} s per trajectory on {threads} threads)",
        args.count,
        args.count,
        args.out.display(),
        super::generate::kernels_name(drawn.kernels),
        drawn.kernels.isa_name(),
        drawn.evaluations,
        drawn.seconds,
        per
    );
    Ok(Report { json, text })
}
