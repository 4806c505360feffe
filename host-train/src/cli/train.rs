//! `traj train`: train NCSNv2 from a TOML configuration with command-line overrides, or
//! resume a run. See [`crate::train`] for the run folder's files.

use std::path::PathBuf;

use serde_json::json;

use super::{CliError, Report};
use crate::train::{self, LrSchedule, ScheduleSpec, Start, TrainConfig, TrainError};

/// Arguments of `traj train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// TOML configuration (e.g. configs/default.toml); missing keys take the defaults.
    #[arg(long, conflicts_with = "resume")]
    pub config: Option<PathBuf>,
    /// Run folder to create: config.toml, run.json, scaling.json, metrics.csv, checkpoint.*.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this folder from its checkpoint (to --steps total if given).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Total optimiser steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Peak learning rate.
    #[arg(long, conflicts_with = "resume")]
    pub lr: Option<f64>,
    /// Learning-rate schedule: constant or cosine.
    #[arg(long, value_parser = parse_lr_schedule, conflicts_with = "resume")]
    pub lr_schedule: Option<LrSchedule>,
    /// Linear warm-up steps.
    #[arg(long, conflicts_with = "resume")]
    pub warmup_steps: Option<u64>,
    /// Base filters of the network (model size 1-4: 8, 16, 32, 64).
    #[arg(long, conflicts_with = "resume")]
    pub ngf: Option<i64>,
    /// Trajectory nodes (must match the dataset).
    #[arg(long, conflicts_with = "resume")]
    pub nodes: Option<i64>,
    /// Batch size.
    #[arg(long, conflicts_with = "resume")]
    pub batch: Option<usize>,
    /// Seed.
    #[arg(long, conflicts_with = "resume")]
    pub seed: Option<u64>,
    /// auto, cpu, cuda or cuda:N.
    #[arg(long)]
    pub device: Option<String>,
    /// CPU threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Dataset folder from `traj dataset`.
    #[arg(long, conflicts_with = "resume")]
    pub dataset: Option<PathBuf>,
    /// Noise levels: paper, auto (Song and Ermon's techniques 1, 2, 4) or SIGMA_MAX,SIGMA_MIN,L.
    #[arg(long, value_parser = ScheduleSpec::parse, conflicts_with = "resume")]
    pub sigmas: Option<ScheduleSpec>,
    /// EMA rate.
    #[arg(long, conflicts_with = "resume")]
    pub ema_rate: Option<f64>,
    /// Checkpoint every N steps.
    #[arg(long, conflicts_with = "resume")]
    pub checkpoint_every: Option<u64>,
    /// Keep a copy of the checkpoint every N steps in RUN_DIR/kept/step-NNNNNNN, a run folder
    /// `traj sample --run` reads (for a quality-vs-steps curve; 0: never).
    #[arg(long, conflicts_with = "resume")]
    pub keep_every: Option<u64>,
    /// Evaluate the EMA test loss every N steps (0: never).
    #[arg(long, conflicts_with = "resume")]
    pub eval_every: Option<u64>,
    /// A metrics row every N steps.
    #[arg(long, conflicts_with = "resume")]
    pub log_every: Option<u64>,
    /// Fine-tune: start from this run's EMA weights (fresh Adam and step count).
    #[arg(long, conflicts_with = "resume")]
    pub init_from: Option<PathBuf>,
    /// With --init-from: also carry that run's Adam moments and Adam step count (no
    /// fresh-optimiser transient); the step count and learning-rate schedule still start at 0.
    #[arg(long, conflicts_with = "resume", requires = "init_from")]
    pub init_adam: bool,
    /// Draw --focus-fraction of each batch's noise levels from this level on (0-based; the
    /// small sigmas are the high levels), the rest from all levels.
    #[arg(long, conflicts_with = "resume", requires = "focus_fraction")]
    pub focus_min_level: Option<usize>,
    /// The fraction of each batch in the level focus, in [0, 1].
    #[arg(long, conflicts_with = "resume", requires = "focus_min_level")]
    pub focus_fraction: Option<f64>,
    /// Stop after this step (a checkpoint is written) while the learning-rate schedule still
    /// runs to --steps: a later `--resume` continues the same schedule.
    #[arg(long)]
    pub stop_at: Option<u64>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_lr_schedule(s: &str) -> Result<LrSchedule, String> {
    match s {
        "constant" => Ok(LrSchedule::Constant),
        "cosine" => Ok(LrSchedule::Cosine),
        _ => Err(format!("expected constant or cosine, got {s:?}")),
    }
}

fn cli_error(e: TrainError) -> CliError {
    match e {
        TrainError::Io { path, source } => CliError::Io { path, source },
        TrainError::Config(_) => CliError::Usage(e.to_string()),
        source => CliError::Train { run: None, source },
    }
}

/// Applies the command-line overrides to a configuration.
fn apply(a: &Args, cfg: &mut TrainConfig, spec: &mut ScheduleSpec) {
    if let Some(v) = a.steps {
        cfg.steps = v;
    }
    if let Some(v) = a.lr {
        cfg.optimizer.lr = v;
    }
    if let Some(v) = a.lr_schedule {
        cfg.optimizer.lr_schedule = v;
    }
    if let Some(v) = a.warmup_steps {
        cfg.optimizer.warmup_steps = v;
    }
    if let Some(v) = a.ngf {
        cfg.model.ngf = v;
    }
    if let Some(v) = a.nodes {
        cfg.model.nodes = v;
    }
    if let Some(v) = a.batch {
        cfg.batch = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if let Some(v) = &a.device {
        cfg.device = v.clone();
    }
    if let Some(v) = a.threads {
        cfg.threads = v;
    }
    if let Some(v) = &a.dataset {
        cfg.dataset = v.clone();
    }
    if let Some(v) = a.sigmas {
        *spec = v;
    }
    if let Some(v) = a.ema_rate {
        cfg.ema_rate = v;
    }
    if let Some(v) = a.checkpoint_every {
        cfg.checkpoint_every = v;
    }
    if let Some(v) = a.keep_every {
        cfg.keep_every = v;
    }
    if let Some(v) = a.eval_every {
        cfg.eval_every = v;
    }
    if let Some(v) = a.log_every {
        cfg.log_every = v;
    }
    if let Some(v) = &a.init_from {
        cfg.init_from = Some(v.clone());
    }
    if a.init_adam {
        cfg.init_adam = true;
    }
    if let (Some(m), Some(f)) = (a.focus_min_level, a.focus_fraction) {
        cfg.level_focus = crate::train::config::LevelFocus {
            min_level: m,
            fraction: f,
        };
    }
}

/// The configuration of a new run: `--config` (or the defaults) with the flags applied.
pub(super) fn resolve_new(a: &Args) -> Result<(TrainConfig, ScheduleSpec), CliError> {
    let (mut cfg, mut spec) = match &a.config {
        Some(p) => train::config::read_toml(p).map_err(cli_error)?,
        None => (TrainConfig::default(), ScheduleSpec::Paper),
    };
    apply(a, &mut cfg, &mut spec);
    Ok((cfg, spec))
}

/// Runs `traj train`.
pub fn run(a: &Args, json_out: bool) -> Result<Report, CliError> {
    let (out, start) = if let Some(dir) = &a.resume {
        (
            dir.clone(),
            Start::Resume {
                steps: a.steps,
                device: a.device.clone(),
                threads: a.threads,
            },
        )
    } else {
        let out = a
            .out
            .clone()
            .ok_or_else(|| CliError::Usage("give --out RUN_DIR or --resume RUN_DIR".into()))?;
        let (cfg, spec) = resolve_new(a)?;
        (
            out,
            Start::New {
                config: Box::new(cfg),
                schedule: spec,
            },
        )
    };
    let s = train::train(&out, start, a.stop_at, a.quiet || json_out).map_err(cli_error)?;
    if s.interrupted {
        return Err(CliError::Interrupted(format!(
            "checkpoint of step {} written to {}; continue with `traj train --resume {}`",
            s.step,
            s.run_dir.display(),
            s.run_dir.display()
        )));
    }
    let c = &s.config;
    let auto = s.auto.map(|x| {
        json!({ "sigma_max": x.schedule.sigma_max, "levels": x.schedule.levels, "gamma": x.gamma, "eps": x.eps, "variance_ratio": x.variance_ratio })
    });
    let json = json!({
        "run_dir": s.run_dir,
        "start_step": s.start_step,
        "step": s.step,
        "steps": c.steps,
        "last_loss": s.last_loss,
        "last_ema_test_loss": s.last_ema_test_loss,
        "wall_s": s.wall_s,
        "seconds_per_step": s.seconds_per_step,
        "device": s.device,
        "threads": c.threads,
        "parameters": s.parameters,
        "model": { "ngf": c.model.ngf, "nodes": c.model.nodes },
        "batch": c.batch,
        "schedule": { "sigma_max": c.schedule.sigma_max, "sigma_min": c.schedule.sigma_min, "levels": c.schedule.levels },
        "langevin_eps": c.langevin.eps,
        "auto_schedule": auto,
    });
    let fmt_opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.5}"));
    let mut text = format!(
        "run {}: steps {} -> {} of {}\n  ngf {} nodes {} ({} parameters), batch {}, lr {:e}, device {}, {} threads\n  noise levels {:.4} .. {} (L = {}), Langevin eps {:.4e}\n  last loss {}, EMA test loss {}\n  {:.1} s, {:.3} s per step\n",
        s.run_dir.display(),
        s.start_step,
        s.step,
        c.steps,
        c.model.ngf,
        c.model.nodes,
        s.parameters,
        c.batch,
        c.optimizer.lr,
        s.device,
        c.threads,
        c.schedule.sigma_max,
        c.schedule.sigma_min,
        c.schedule.levels,
        c.langevin.eps,
        fmt_opt(s.last_loss),
        fmt_opt(s.last_ema_test_loss),
        s.wall_s,
        s.seconds_per_step,
    );
    if let Some(x) = s.auto {
        text.push_str(&format!(
            "  --sigmas auto: sigma_1 {:.4}, gamma {:.5}, L {}, eps {:.4e} (variance ratio {:.4})\n",
            x.schedule.sigma_max, x.gamma, x.schedule.levels, x.eps, x.variance_ratio
        ));
    }
    Ok(Report { json, text })
}
