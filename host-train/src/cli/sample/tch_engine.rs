//! `traj sample --engine tch`: the libtorch sampler on a training run's EMA weights.

use std::io::Write;
use std::path::Path;

use serde_json::{Value, json};

use super::{Args, NoiseArg, snapshot_labels_path};
use crate::cli::{CliError, Report};
use crate::npy;
use crate::sample::{self, GenerateOptions, Generated, Levels, NoiseKind, SampleError, SamplerConfig, SnapshotConfig};
use crate::train::{self, LoadedRun};

fn sample_error(e: SampleError) -> CliError {
    match e {
        SampleError::Config(m) => CliError::Usage(m),
        other => CliError::TchSampling(other),
    }
}

/// The run's Langevin settings with the arguments' changes.
fn sampler_config(args: &Args, run: &LoadedRun) -> SamplerConfig {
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
    cfg
}

/// Writes the samples and, with `--snapshots`, the snapshots and their labels, all renamed
/// into place together (`atomic::Group`).
fn write_outputs(args: &Args, generated: &Generated, cfg: &SamplerConfig) -> Result<(), CliError> {
    let n = generated.nodes;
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
        let text = serde_json::to_vec_pretty(&json!({ "labels": labels })).map_err(CliError::Json)?;
        crate::atomic::write_atomic(&sidecar, &text).map_err(|source| CliError::Io {
            path: sidecar.clone(),
            source,
        })?;
    }
    group.commit().map_err(|source| CliError::Io {
        path: args.out.clone(),
        source,
    })
}

/// What one tch sampling run did, for its report.
struct TchSummary<'a> {
    run_dir: &'a Path,
    step: u64,
    noise: NoiseArg,
    cfg: &'a SamplerConfig,
    levels: usize,
    evaluations: usize,
    device: tch::Device,
}

impl TchSummary<'_> {
    fn json(&self, args: &Args, generated: &Generated) -> Value {
        let langevin = self.cfg.langevin;
        json!({
            "out": args.out.display().to_string(),
            "snapshots": args.snapshots.as_ref().map(|p| p.display().to_string()),
            "snapshot_count": generated.snapshot_count,
            "count": args.count,
            "nodes": generated.nodes,
            "run": self.run_dir.display().to_string(),
            "checkpoint_step": self.step,
            "seed": args.seed,
            "noise": format!("{:?}", self.noise).to_lowercase(),
            "engine": "tch",
            "batch": args.batch,
            "levels": self.levels,
            "steps_per_level": langevin.steps_per_level,
            "eps": langevin.eps,
            "denoise": langevin.denoise,
            "evaluations_per_sample": self.evaluations,
            "seconds": generated.seconds,
            "seconds_per_trajectory": generated.seconds / args.count as f64,
            "device": format!("{:?}", self.device),
            "threads": tch::get_num_threads(),
        })
    }

    fn text(&self, args: &Args, generated: &Generated) -> String {
        format!(
            "wrote {} samples [{}, 5, {}] to {}{}\n{} evaluations per sample, {:.1} s ({:.3} s per trajectory) on {:?}",
            args.count,
            args.count,
            generated.nodes,
            args.out.display(),
            args.snapshots.as_ref().map_or(String::new(), |p| format!(
                ", {} snapshots to {}",
                generated.snapshot_count,
                p.display()
            )),
            self.evaluations,
            generated.seconds,
            generated.seconds / args.count as f64,
            self.device
        )
    }
}

/// `--engine tch`: the tch sampler on a training run.
pub(super) fn run(args: &Args) -> Result<Report, CliError> {
    let Some(run_dir) = &args.run else {
        return Err(CliError::Usage(
            "--engine tch needs --run (a flat file is read by --engine batch or core)".into(),
        ));
    };
    let noise = args.noise.unwrap_or(NoiseArg::Tch);
    let device = train::config::parse_device(&args.device).map_err(|e| CliError::Usage(e.to_string()))?;
    if let Some(t) = args.threads {
        if t == 0 {
            return Err(CliError::Usage("--threads must be at least 1".into()));
        }
        tch::set_num_threads(t as i32);
    }
    let run = train::load_run(run_dir, device).map_err(|source| CliError::Train {
        run: Some(run_dir.to_path_buf()),
        source,
    })?;
    let cfg = sampler_config(args, &run);
    let evaluations = cfg.evaluations().map_err(sample_error)?;
    let levels = cfg.visited_levels().map_err(sample_error)?.len();
    let nodes = run.config.model.nodes;
    let opts = GenerateOptions {
        count: args.count,
        batch: args.batch,
        seed: args.seed,
        noise: match noise {
            NoiseArg::Tch => NoiseKind::Tch,
            NoiseArg::Portable => NoiseKind::Portable,
        },
        device,
    };
    eprintln!(
        "sampling {} x {nodes} nodes from {} (step {}) on {device:?}: {levels} levels, {evaluations} evaluations per sample, batch {}",
        args.count,
        run_dir.display(),
        run.step,
        args.batch
    );
    let model = &run.model;
    let generated = sample::generate(
        &mut |x, s| model.forward(x, s),
        nodes,
        &cfg,
        &run.scaling,
        &opts,
        &mut |p| {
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
        },
    )
    .map_err(sample_error)?;
    crate::interrupt::check()?;
    write_outputs(args, &generated, &cfg)?;
    let summary = TchSummary {
        run_dir,
        step: run.step,
        noise,
        cfg: &cfg,
        levels,
        evaluations,
        device,
    };
    Ok(Report {
        json: summary.json(args, &generated),
        text: summary.text(args, &generated),
    })
}
