//! `traj sample --engine core` and `--engine batch`: traj-core's sampler on a flat weight
//! file (or on a run's weights, converted to an in-memory f32 flat file), portable noise, on
//! the exact or the batched kernels.

use serde_json::{Value, json};
use traj_core::langevin::{OdeMethod, SamplerSettings};
use traj_core::weights::{Dtype, WeightsView};
use traj_export::flat::AlignedBytes;

use super::{Args, NoiseArg, SamplerArg, sampler_name};
use crate::cli::generate::kernels_name;
use crate::cli::{CliError, Report};
use crate::npy;
use crate::sample::core_engine::{CoreSampler, CoreSamples, Kernels, sample_core_with};
#[cfg(feature = "torch")]
use crate::train;

/// The flat weight bytes to sample from and a label naming where they came from: `--weights`,
/// the run's EMA weights (f32), or the shipped f32 weights.
fn load_weights(args: &Args) -> Result<(AlignedBytes, String), CliError> {
    match (&args.weights, &args.run) {
        (Some(path), _) => crate::cli::read_weights(Some(path), (traj_models::f32_bytes(), traj_models::F32_REPO_PATH)),
        (None, None) => crate::cli::read_weights(None, (traj_models::f32_bytes(), traj_models::F32_REPO_PATH)),
        #[cfg(not(feature = "torch"))]
        (None, Some(_)) => Err(CliError::Usage(
            "--run needs a traj built with libtorch (the `torch` feature); give --weights FILE".into(),
        )),
        #[cfg(feature = "torch")]
        (None, Some(run_dir)) => {
            let loaded = train::load_run(run_dir, tch::Device::Cpu).map_err(|source| CliError::Train {
                run: Some(run_dir.clone()),
                source,
            })?;
            let header = crate::cli::export::header_for(&loaded)?;
            let tensors =
                crate::export::named_tensors(&loaded.vs).map_err(|source| CliError::Tch { what: None, source })?;
            let file = traj_export::flat::write(&header, &tensors, Dtype::F32).map_err(|source| CliError::Flat {
                what: "converting the run's weights",
                source,
            })?;
            Ok((
                AlignedBytes::copy_from(&file),
                format!("{} (EMA, f32)", run_dir.display()),
            ))
        }
    }
}

/// The weights' Langevin settings with the arguments' changes.
fn langevin_settings(args: &Args, schedule: &traj_core::weights::Schedule) -> Result<SamplerSettings, CliError> {
    let mut settings = SamplerSettings::from_schedule(schedule);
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
    Ok(settings)
}

/// The sampler `--sampler` names, on `settings`.
fn core_sampler(args: &Args, settings: SamplerSettings) -> Result<CoreSampler, CliError> {
    if args.steps.is_some() && args.sampler != SamplerArg::FewStep {
        return Err(CliError::Usage("--steps goes with --sampler few-step".into()));
    }
    Ok(match args.sampler {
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
    })
}

/// What one traj-core sampling run did, for its report.
struct CoreSummary<'a> {
    source: &'a str,
    train_steps: u64,
    dtype: Dtype,
    settings: SamplerSettings,
    threads: usize,
    drawn: &'a CoreSamples,
}

impl CoreSummary<'_> {
    fn per_trajectory_s(&self, args: &Args) -> f64 {
        self.drawn.seconds / args.count as f64
    }

    fn json(&self, args: &Args) -> Value {
        let (drawn, per) = (self.drawn, self.per_trajectory_s(args));
        json!({
            "out": args.out.display().to_string(),
            "count": args.count,
            "nodes": drawn.nodes,
            "weights": self.source,
            "checkpoint_step": self.train_steps,
            "dtype": if self.dtype == Dtype::F16 { "f16" } else { "f32" },
            "seed": args.seed,
            "noise": "portable",
            "engine": if drawn.kernels == Kernels::Batched { "batch" } else { "core" },
            "sampler": sampler_name(args.sampler),
            "kernels": kernels_name(drawn.kernels),
            "kernel": drawn.kernels.isa_name(),
            "threads": self.threads,
            "levels": drawn.levels,
            "steps_per_level": self.settings.steps_per_level,
            "eps": self.settings.eps,
            "denoise": self.settings.denoise,
            "evaluations_per_sample": drawn.evaluations,
            "seconds": drawn.seconds,
            "seconds_per_trajectory": per,
            "cpu_seconds_per_trajectory": per * self.threads as f64,
        })
    }

    fn text(&self, args: &Args) -> String {
        let drawn = self.drawn;
        format!(
            "wrote {} samples [{}, 5, {}] to {} (traj-core, {} kernels, {})\n{} evaluations per sample, {:.1} s ({:.3} s per trajectory on {} threads)",
            args.count,
            args.count,
            drawn.nodes,
            args.out.display(),
            kernels_name(drawn.kernels),
            drawn.kernels.isa_name(),
            drawn.evaluations,
            drawn.seconds,
            self.per_trajectory_s(args),
            self.threads
        )
    }
}

/// `--engine core` and `--engine batch` on `kernels`.
pub(super) fn run(args: &Args, kernels: Kernels) -> Result<Report, CliError> {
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
    let (bytes, source) = load_weights(args)?;
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|e| CliError::Weights {
        file: source.clone(),
        source: e,
    })?;
    view.header()
        .family
        .expect(traj_core::family::Family::BallisticPlanar)
        .map_err(|e| CliError::Family {
            file: source.clone(),
            source: e,
        })?;
    let h = *view.header();
    let settings = langevin_settings(args, &h.schedule)?;
    let threads = match args.threads {
        Some(0) => return Err(CliError::Usage("--threads must be at least 1".into())),
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let sampler = core_sampler(args, settings)?;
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
    let drawn = sample_core_with(
        &view, &sampler, None, None, args.seed, args.count, threads, kernels, &progress,
    )
    .map_err(CliError::Sampling)?;
    crate::interrupt::check()?;
    npy::write_f64(&args.out, &[args.count, 5, drawn.nodes], &drawn.trajectories).map_err(|source| CliError::Npy {
        path: args.out.clone(),
        source,
    })?;
    let summary = CoreSummary {
        source: &source,
        train_steps: h.train_steps,
        dtype: view.dtype(),
        settings,
        threads,
        drawn: &drawn,
    };
    Ok(Report {
        json: summary.json(args),
        text: summary.text(args),
    })
}
