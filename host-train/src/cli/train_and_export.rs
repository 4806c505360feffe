//! `traj train-and-export`: the main job. Dataset, training, sampling, evaluation, export.
//!
//! Each stage is the matching subcommand run with arguments this module builds, so the
//! stages validate, report and write exactly as they do alone. Stages whose output already
//! exists are skipped or continued: the dataset is reused when its `meta.json` has the right
//! node count, and a training folder with a checkpoint is resumed to the preset's steps.
//! The export stage writes the flat format in f16 and f32 and ONNX in f32 under `export/`,
//! each checked on reload (`traj export`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Parser, ValueEnum};
use serde_json::{json, Value};

use super::{Cli, CliError, Report};

/// A named configuration of the whole job.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// Model size 1 (ngf 8) at 64 nodes, `configs/default.toml`, 1,000 samples with the
    /// paper's sampler (1,301 evaluations each). Hours on two CPU cores.
    Default,
    /// A tiny model (ngf 4) at 16 nodes, 60 training steps, 32 samples over every 8th noise
    /// level: the whole pipeline in under a minute, for tests.
    Smoke,
}

/// What a preset fixes: the training configuration and the sampling budget.
struct PresetSpec {
    config_toml: &'static str,
    nodes: usize,
    samples: usize,
    levels_every: Option<usize>,
}

impl Preset {
    fn spec(self) -> PresetSpec {
        match self {
            Preset::Default => PresetSpec {
                config_toml: include_str!("../../../configs/default.toml"),
                nodes: 64,
                samples: 1000,
                levels_every: None,
            },
            Preset::Smoke => PresetSpec {
                config_toml: include_str!("../../../configs/smoke.toml"),
                nodes: 16,
                samples: 32,
                levels_every: Some(8),
            },
        }
    }

    fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Smoke => "smoke",
        }
    }
}

/// Arguments of `traj train-and-export`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which configuration to run.
    #[arg(long, value_enum, default_value_t = Preset::Default)]
    pub preset: Preset,
    /// Output folder: train/, samples.npy, snapshots.npy, evaluation/ (default runs/main-<preset>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Dataset folder (default runs/dataset-<nodes>; generated when missing).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Training steps (overrides the preset's configuration).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Number of samples to draw and evaluate (overrides the preset).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the sampler's noise.
    #[arg(long, default_value_t = 7)]
    pub sample_seed: u64,
}

/// Runs one subcommand from its argument list and returns its JSON report; its progress
/// still goes to stderr (the stage runs as without `--json`).
fn stage(args: &[String]) -> Result<Value, CliError> {
    let argv = std::iter::once("traj".to_string()).chain(args.iter().cloned());
    let cli = Cli::try_parse_from(argv).map_err(|e| CliError::Usage(format!("internal stage {args:?}: {e}")))?;
    super::run(&cli).map(|r| r.json)
}

fn path_arg(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn dataset_ready(dir: &Path, nodes: usize) -> bool {
    std::fs::read(dir.join("meta.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        .is_some_and(|m| m["nodes"].as_u64() == Some(nodes as u64))
        && dir.join("scaled.npy").is_file()
        && dir.join("trajectories.npy").is_file()
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let spec = args.preset.spec();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/main-{}", args.preset.name())));
    let dataset = args.dataset.clone().unwrap_or_else(|| PathBuf::from(format!("runs/dataset-{}", spec.nodes)));
    let io = |path: &Path, source| CliError::Io { path: path.to_path_buf(), source };
    std::fs::create_dir_all(&out).map_err(|e| io(&out, e))?;
    let mut stages = serde_json::Map::new();
    let mut seconds = serde_json::Map::new();
    let started = Instant::now();

    // 1. Dataset.
    let t = Instant::now();
    if dataset_ready(&dataset, spec.nodes) {
        stages.insert("dataset".into(), json!({ "reused": dataset }));
    } else {
        eprintln!("train-and-export: generating the {}-node dataset in {}", spec.nodes, dataset.display());
        let v = stage(&["dataset".into(), "--nodes".into(), spec.nodes.to_string(), "--out".into(), path_arg(&dataset)])?;
        stages.insert("dataset".into(), v);
    }
    seconds.insert("dataset".into(), json!(t.elapsed().as_secs_f64()));

    // 2. Training (resumed when a checkpoint exists).
    let t = Instant::now();
    let train_dir = out.join("train");
    let mut train_args: Vec<String>;
    if train_dir.join("checkpoint.json").is_file() {
        eprintln!("train-and-export: resuming {}", train_dir.display());
        train_args = vec!["train".into(), "--resume".into(), path_arg(&train_dir)];
    } else {
        let config_path = out.join(format!("preset-{}.toml", args.preset.name()));
        crate::atomic::write_atomic(&config_path, spec.config_toml.as_bytes()).map_err(|e| io(&config_path, e))?;
        train_args = vec![
            "train".into(), "--config".into(), path_arg(&config_path),
            "--out".into(), path_arg(&train_dir), "--dataset".into(), path_arg(&dataset),
        ];
    }
    if let Some(steps) = args.steps {
        train_args.extend(["--steps".into(), steps.to_string()]);
    }
    stages.insert("train".into(), stage(&train_args)?);
    seconds.insert("train".into(), json!(t.elapsed().as_secs_f64()));

    // 3. Sampling with the run's schedule.
    let t = Instant::now();
    let samples = out.join("samples.npy");
    let snapshots = out.join("snapshots.npy");
    let count = args.samples.unwrap_or(spec.samples);
    let mut sample_args = vec![
        "sample".into(), "--run".into(), path_arg(&train_dir), "--count".into(), count.to_string(),
        "--seed".into(), args.sample_seed.to_string(), "--out".into(), path_arg(&samples),
        "--snapshots".into(), path_arg(&snapshots), "--snapshot-every".into(), "20".into(),
    ];
    if let Some(k) = spec.levels_every {
        sample_args.extend(["--levels-every".into(), k.to_string()]);
    }
    let mut sampled = stage(&sample_args)?;
    sampled.as_object_mut().map(|o| o.remove("settings"));
    stages.insert("sample".into(), sampled);
    seconds.insert("sample".into(), json!(t.elapsed().as_secs_f64()));

    // 4. Evaluation.
    let t = Instant::now();
    let eval_dir = out.join("evaluation");
    let mut evaluation = stage(&[
        "evaluate".into(), "--samples".into(), path_arg(&samples), "--dataset".into(), path_arg(&dataset),
        "--out".into(), path_arg(&eval_dir), "--snapshots".into(), path_arg(&snapshots),
    ])?;
    // The per-sample rows stay in evaluation.json; the job's report keeps the summary.
    if let Some(o) = evaluation.as_object_mut() {
        o.remove("per_sample");
    }
    seconds.insert("evaluate".into(), json!(t.elapsed().as_secs_f64()));

    // 5. Export: flat f16 and f32 (traj-core, firmware) and ONNX f32, each checked on reload.
    let t = Instant::now();
    let export_dir = out.join("export");
    let stem = format!("ncsnv2-ngf{}-n{}", stages["train"]["model"]["ngf"].as_u64().unwrap_or(0), spec.nodes);
    let mut exports = serde_json::Map::new();
    for (format, dtype, ext) in [("flat", "f16", "trajw"), ("flat", "f32", "trajw"), ("onnx", "f32", "onnx")] {
        let file = export_dir.join(format!("{stem}-{dtype}.{ext}"));
        let v = stage(&[
            "export".into(), "--run".into(), path_arg(&train_dir), "--format".into(), format.into(),
            "--dtype".into(), dtype.into(), "--out".into(), path_arg(&file),
        ])?;
        exports.insert(format!("{format}-{dtype}"), v);
    }
    seconds.insert("export".into(), json!(t.elapsed().as_secs_f64()));
    seconds.insert("total".into(), json!(started.elapsed().as_secs_f64()));
    let export_line = exports
        .values()
        .map(|v| format!("{} ({} bytes)", v["out"].as_str().unwrap_or("?"), v["bytes"].as_u64().unwrap_or(0)))
        .collect::<Vec<_>>()
        .join(", ");
    let export = Value::Object(exports);
    let summary = &evaluation["summary"];
    let mean = |k: &str| summary[k]["mean"].as_f64().unwrap_or(f64::NAN);
    let text = format!(
        "train-and-export ({} preset) -> {}\n  trained to step {} in {:.1} s; {} samples in {:.1} s\n  mean DRN {:.3e}, EDRN {:.3e}, dv1 {:.3e}, dv2 {:.3e} (scaled)\n  evaluation: {}\n  export: {export_line}",
        args.preset.name(), out.display(),
        stages["train"]["step"].as_u64().unwrap_or(0), seconds["train"].as_f64().unwrap_or(0.0),
        count, seconds["sample"].as_f64().unwrap_or(0.0),
        mean("drn"), mean("edrn"), mean("dv1_scaled"), mean("dv2_scaled"),
        eval_dir.join("evaluation.json").display(),
    );
    Ok(Report {
        json: json!({
            "preset": args.preset.name(), "out": out, "dataset": dataset,
            "stages": stages, "evaluation": evaluation, "export": export, "seconds": seconds,
        }),
        text,
    })
}
