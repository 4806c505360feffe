//! `traj sample`: annealed Langevin samples from a trained run's EMA weights, unscaled to
//! the dataset's units and written as float64 `[N, 5, n]` .npy.

use std::io::Write;
use std::path::PathBuf;

use serde_json::json;

use super::{CliError, Report};
use crate::sample::{
    self, GenerateOptions, Levels, NoiseKind, SampleError, SamplerConfig, SnapshotConfig,
};
use crate::{npy, train};

/// The sampling engine.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// libtorch (this crate's model).
    Tch,
    /// traj-core's no_std engine (not available yet).
    Core,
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
    /// The training run folder (config.toml, checkpoint, scaling.json).
    #[arg(long)]
    pub run: PathBuf,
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
    /// Noise generator.
    #[arg(long, value_enum, default_value_t = NoiseArg::Tch)]
    pub noise: NoiseArg,
    /// Device: auto (CUDA when present), cpu, cuda or cuda:N.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// CPU threads for libtorch (default: libtorch's choice).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Sampling engine.
    #[arg(long, value_enum, default_value_t = Engine::Tch)]
    pub engine: Engine,
}

fn sample_error(e: SampleError) -> CliError {
    match e {
        SampleError::Config(m) => CliError::Usage(m),
        other => CliError::Compute(other.to_string()),
    }
}

/// Runs `traj sample`; progress goes to stderr (one line per batch), also with `--json`.
pub fn run(args: &Args) -> Result<Report, CliError> {
    let quiet = false;
    if args.engine == Engine::Core {
        return Err(CliError::Usage(
            "--engine core is not available yet (traj-core's no_std sampler arrives with a later issue); use --engine tch".into(),
        ));
    }
    if args.count == 0 || args.batch == 0 {
        return Err(CliError::Usage(
            "--count and --batch must be at least 1".into(),
        ));
    }
    if let Some(e) = args.eps
        && !(e.is_finite() && e > 0.0)
    {
        return Err(CliError::Usage(format!(
            "--eps must be finite and positive, got {e}"
        )));
    }
    if args.snapshots.is_some() && args.snapshot_sample >= args.count {
        return Err(CliError::Usage(format!(
            "--snapshot-sample {} is outside the {} samples",
            args.snapshot_sample, args.count
        )));
    }
    let device =
        train::config::parse_device(&args.device).map_err(|e| CliError::Usage(e.to_string()))?;
    if let Some(t) = args.threads {
        if t == 0 {
            return Err(CliError::Usage("--threads must be at least 1".into()));
        }
        tch::set_num_threads(t as i32);
    }
    let run = train::load_run(&args.run, device)
        .map_err(|e| CliError::Compute(format!("{}: {e}", args.run.display())))?;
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
        noise: match args.noise {
            NoiseArg::Tch => NoiseKind::Tch,
            NoiseArg::Portable => NoiseKind::Portable,
        },
        device,
    };
    if !quiet {
        eprintln!(
            "sampling {} x {nodes} nodes from {} (step {}) on {device:?}: {levels} levels, {evaluations} evaluations per sample, batch {}",
            args.count,
            args.run.display(),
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
    npy::write_f64(&args.out, &[args.count, 5, n], &generated.trajectories).map_err(|source| {
        CliError::Npy {
            path: args.out.clone(),
            source,
        }
    })?;
    if let (Some(path), Some(snaps)) = (&args.snapshots, &generated.snapshots) {
        npy::write_f64(path, &[generated.snapshot_count, 5, n], snaps).map_err(|source| {
            CliError::Npy {
                path: path.clone(),
                source,
            }
        })?;
    }
    let per = generated.seconds / args.count as f64;
    let json = json!({
        "out": args.out.display().to_string(),
        "snapshots": args.snapshots.as_ref().map(|p| p.display().to_string()),
        "snapshot_count": generated.snapshot_count,
        "count": args.count,
        "nodes": n,
        "run": args.run.display().to_string(),
        "checkpoint_step": run.step,
        "seed": args.seed,
        "noise": format!("{:?}", args.noise).to_lowercase(),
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
