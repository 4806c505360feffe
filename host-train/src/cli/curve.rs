//! `traj curve`: sample quality against training steps, from the checkpoints a run kept
//! (`keep_every`, `RUN_DIR/kept/step-NNNNNNN`). Every kept checkpoint draws the same
//! `--count` samples (same seed, traj-core's batched engine, the chosen sampler), which are
//! evaluated against the run's dataset; the means go to a table, `curve.json`, `curve.csv`
//! and `drn-vs-steps.png` (log-log, with the paper's bar).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use serde_json::{Value, json};

use super::sample::{SamplerArg, sampler_name};
use super::{CheckError, CliError, Report, path_arg};
use crate::evaluate::PAPER_BAR;
use crate::train::{self, checkpoint};

/// `traj curve` arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The training run folder. Its kept checkpoints (trained with `keep_every` or
    /// `--keep-every N`) are evaluated, in step order.
    #[arg(long)]
    pub run: PathBuf,
    /// Samples per kept checkpoint (the same seed for each).
    #[arg(long, default_value_t = 200)]
    pub count: usize,
    /// The sampler, on traj-core's batched engine: few-step (39 evaluations) or langevin (the
    /// run's own schedule, every level).
    #[arg(long, value_enum, default_value = "few-step")]
    pub sampler: SamplerArg,
    /// Seed of the samples.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// CPU threads of the sampler (default: its own).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder (created if missing): `step-NNNNNNN.npy` samples, their evaluations,
    /// curve.json, curve.csv, drn-vs-steps.png. Default: RUN_DIR/curve-<sampler>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip the figure.
    #[arg(long)]
    pub no_plot: bool,
}

/// One kept checkpoint's samples, evaluated.
#[derive(Clone, Debug, Serialize)]
pub struct CurvePoint {
    /// Optimiser steps of the checkpoint.
    pub step: u64,
    /// Training wall time to that checkpoint, seconds (its checkpoint.json), if recorded.
    pub wall_s: Option<f64>,
    /// Mean DRN of the samples (dimensionless).
    pub mean_drn: f64,
    /// Mean scaled Lambert dv at departure and arrival (dimensionless).
    pub dv1_scaled: f64,
    /// See `dv1_scaled`.
    pub dv2_scaled: f64,
    /// Whether the three means reach the paper's bar.
    pub meets_paper_bar: bool,
    /// Samples with at least one metric that could not be computed (left out of that mean).
    pub failures: u64,
}

/// The kept checkpoints of `run`, as (step, folder), in step order.
pub fn kept_checkpoints(run: &Path) -> Result<Vec<(u64, PathBuf)>, CliError> {
    let dir = run.join(checkpoint::KEPT);
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CliError::Usage(format!(
                "{} has no kept checkpoints ({} is missing): train with keep_every = N in the configuration or --keep-every N",
                run.display(),
                dir.display()
            )));
        }
        Err(source) => return Err(CliError::Io { path: dir, source }),
    };
    let mut kept = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| CliError::Io {
            path: dir.clone(),
            source,
        })?;
        let name = entry.file_name().to_string_lossy().into_owned();
        // Skips the temporary folders of a copy in progress (`.step-...`).
        if let Some(step) = name.strip_prefix("step-").and_then(|n| n.parse::<u64>().ok()) {
            kept.push((step, entry.path()));
        }
    }
    if kept.is_empty() {
        return Err(CliError::Usage(format!(
            "{}: no kept checkpoints (step-NNNNNNN folders)",
            dir.display()
        )));
    }
    kept.sort();
    Ok(kept)
}

fn mean_of(evaluation: &Value, field: &'static str) -> Result<f64, CliError> {
    evaluation["summary"][field]["mean"]
        .as_f64()
        .ok_or(CliError::Check(CheckError::NoMean { field }))
}

fn wall_s(kept: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(kept.join(checkpoint::SUMMARY)).ok()?;
    serde_json::from_str::<Value>(&text).ok()?["wall_s"].as_f64()
}

/// Runs `traj curve`.
pub fn run(args: &Args) -> Result<Report, CliError> {
    if args.count == 0 {
        return Err(CliError::Usage("--count must be at least 1".into()));
    }
    let sampler = sampler_name(args.sampler);
    if !matches!(args.sampler, SamplerArg::FewStep | SamplerArg::Langevin) {
        return Err(CliError::Usage("--sampler must be few-step or langevin".into()));
    }
    let config =
        train::read_run_config(&args.run).map_err(|e| CliError::Usage(format!("{}: {e}", args.run.display())))?;
    let kept = kept_checkpoints(&args.run)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run.join(format!("curve-{sampler}")));
    super::check_out_folder(&out)?;
    std::fs::create_dir_all(&out).map_err(|source| CliError::Io {
        path: out.clone(),
        source,
    })?;
    let t = Instant::now();
    let mut points = Vec::new();
    let mut evaluations_per_sample = None;
    for (i, (step, dir)) in kept.iter().enumerate() {
        crate::interrupt::check()?;
        eprintln!("[{}/{}] step {step}: {} samples", i + 1, kept.len(), args.count);
        let samples = out.join(format!("step-{step:07}.npy"));
        let mut sample_args = vec![
            "sample".to_string(),
            "--run".into(),
            path_arg(dir),
            "--engine".into(),
            "batch".into(),
            "--sampler".into(),
            sampler.clone(),
            "--count".into(),
            args.count.to_string(),
            "--seed".into(),
            args.seed.to_string(),
            "--out".into(),
            path_arg(&samples),
        ];
        if let Some(n) = args.threads {
            sample_args.extend(["--threads".into(), n.to_string()]);
        }
        let sampled = super::stage(&sample_args)?;
        evaluations_per_sample = sampled["evaluations_per_sample"].as_u64().or(evaluations_per_sample);
        let evaluation = super::stage(&[
            "evaluate".into(),
            "--samples".into(),
            path_arg(&samples),
            "--dataset".into(),
            path_arg(&config.dataset),
            "--out".into(),
            path_arg(&out.join(format!("step-{step:07}-eval"))),
            "--no-plot".into(),
        ])?;
        let (mean_drn, dv1, dv2) = (
            mean_of(&evaluation, "drn")?,
            mean_of(&evaluation, "dv1_scaled")?,
            mean_of(&evaluation, "dv2_scaled")?,
        );
        let failures = evaluation["failures"]["any"].as_u64().unwrap_or(0);
        points.push(CurvePoint {
            step: *step,
            wall_s: wall_s(dir),
            mean_drn,
            dv1_scaled: dv1,
            dv2_scaled: dv2,
            meets_paper_bar: PAPER_BAR.met_by(mean_drn, dv1, dv2),
            failures,
        });
    }

    let mut csv = String::from("step,wall_s,mean_drn,dv1_scaled,dv2_scaled,meets_paper_bar,failures\n");
    for p in &points {
        csv.push_str(&format!(
            "{},{},{:e},{:e},{:e},{},{}\n",
            p.step,
            p.wall_s.map_or(String::new(), |w| format!("{w:.1}")),
            p.mean_drn,
            p.dv1_scaled,
            p.dv2_scaled,
            p.meets_paper_bar,
            p.failures
        ));
    }
    let csv_path = out.join("curve.csv");
    crate::atomic::write_atomic(&csv_path, csv.as_bytes()).map_err(|source| CliError::Io {
        path: csv_path.clone(),
        source,
    })?;
    let figure = if args.no_plot {
        None
    } else {
        let png = out.join("drn-vs-steps.png");
        draw(&png, &args.run, &sampler, evaluations_per_sample, args.count, &points)?;
        Some(png)
    };
    let first_at_bar = points.iter().find(|p| p.meets_paper_bar).map(|p| p.step);
    let json = json!({
        "run": args.run,
        "out": out,
        "count": args.count,
        "seed": args.seed,
        "sampler": sampler,
        "evaluations_per_sample": evaluations_per_sample,
        "paper_bar": { "mean_drn": PAPER_BAR.mean_drn, "dv1_scaled": PAPER_BAR.dv1_scaled, "dv2_scaled": PAPER_BAR.dv2_scaled },
        "first_step_at_paper_bar": first_at_bar,
        "points": points,
        "csv": csv_path,
        "figure": figure,
        "seconds": t.elapsed().as_secs_f64(),
    });
    let json_path = out.join("curve.json");
    let bytes = serde_json::to_vec_pretty(&json).map_err(CliError::Json)?;
    crate::atomic::write_atomic(&json_path, &bytes).map_err(|source| CliError::Io {
        path: json_path.clone(),
        source,
    })?;

    let mut text = format!(
        "{} kept checkpoints of {}, {} samples each ({sampler}, seed {}):\n{:>8}  {:>9}  {:>10}  {:>10}  {:>10}  bar\n",
        points.len(),
        args.run.display(),
        args.count,
        args.seed,
        "step",
        "wall (s)",
        "mean DRN",
        "dv1",
        "dv2"
    );
    for p in &points {
        text.push_str(&format!(
            "{:>8}  {:>9}  {:>10.3e}  {:>10.3e}  {:>10.3e}  {}\n",
            p.step,
            p.wall_s.map_or("-".to_string(), |w| format!("{w:.0}")),
            p.mean_drn,
            p.dv1_scaled,
            p.dv2_scaled,
            if p.meets_paper_bar { "met" } else { "-" }
        ));
    }
    text.push_str(&match first_at_bar {
        Some(s) => format!("the paper's bar is first met at step {s}\n"),
        None => "the paper's bar is not met at any kept step\n".to_string(),
    });
    text.push_str(&format!("wrote {} and {}", json_path.display(), csv_path.display()));
    if let Some(f) = &figure {
        text.push_str(&format!(" and {}", f.display()));
    }
    Ok(Report { json, text })
}

fn draw(
    png: &Path,
    run: &Path,
    sampler: &str,
    evaluations: Option<u64>,
    count: usize,
    points: &[CurvePoint],
) -> Result<(), CliError> {
    let evals = evaluations.map_or(String::new(), |e| format!(", {e} evaluations"));
    let title = format!(
        "{}: mean DRN of {count} samples ({sampler}{evals}) against training steps",
        run.file_name()
            .map_or_else(|| run.display().to_string(), |n| n.to_string_lossy().into_owned())
    );
    let drn: Vec<(u64, f64)> = points.iter().map(|p| (p.step, p.mean_drn)).collect();
    Ok(crate::figures::drn_vs_steps(png, &title, &drn)?)
}
