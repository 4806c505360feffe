//! `traj refine`: generated guesses refined into converged transfers by traj-core's
//! multiple-shooting corrector, and the same boundary conditions started from baseline
//! guesses (straight line, polar interpolation, nearest dataset transfer): the table of
//! convergence rate and iterations per guess kind, the refined trajectories, and a figure.

use std::path::PathBuf;

use serde_json::{Value, json};
use traj_core::constants::DAY_S;
use traj_core::corrector::{Boundary, Settings};
use traj_core::ephemeris::Body;
use traj_core::time::CalendarDate;

use super::{CliError, Report};
use crate::evaluate::Reference;
use crate::refine::{Ends, GuessKind, Refined, nearest_dataset, polar, refine_all, straight_line};
use crate::stats::Summary;
use crate::{atomic, npy};

/// Arguments of `traj refine`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Guesses, float64 [B, 5, n] (t s, x y km, vx vy km/s), e.g. from `traj sample`.
    #[arg(long)]
    pub samples: PathBuf,
    /// Refine only the first N guesses.
    #[arg(long)]
    pub count: Option<usize>,
    /// Boundary conditions (b): depart from Earth on this date (YYYY-MM-DD) ...
    #[arg(long, requires = "tof_days")]
    pub depart: Option<String>,
    /// ... and arrive at Mars this many days later. Without --depart/--tof-days, (a): each
    /// guess keeps its own first and last positions and time of flight (node times are made
    /// uniform over it, the dataset's spacing).
    #[arg(long, requires = "depart")]
    pub tof_days: Option<f64>,
    /// Dataset folder for the nearest-transfer baseline (default runs/dataset-<n>).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Refine the generated guesses only (no baselines).
    #[arg(long)]
    pub no_baselines: bool,
    /// Output folder (refined.npy, refine.json, refine.png); default <samples>-refine.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Newton iterations at most.
    #[arg(long, default_value_t = 30)]
    pub max_iterations: u32,
    /// Converged when the DRN is at most this.
    #[arg(long, default_value_t = 1e-10)]
    pub tolerance: f64,
    /// Worker threads (one guess per task).
    #[arg(long)]
    pub threads: Option<usize>,
    /// The guess drawn in refine.png.
    #[arg(long, default_value_t = 0)]
    pub figure_sample: usize,
    /// Skip the figure.
    #[arg(long)]
    pub no_plot: bool,
    /// Count trajectories that hold NaN or infinite values as failures instead of refusing the
    /// file (for samples from other samplers: traj's own never write such values).
    #[arg(long)]
    pub allow_nonfinite: bool,
}

fn kind_summary(results: &[Refined]) -> Value {
    let converged: Vec<&Refined> = results.iter().filter(|r| r.converged).collect();
    let iters: Vec<f64> = converged.iter().map(|r| f64::from(r.iterations)).collect();
    let secs: Vec<f64> = results.iter().map(|r| r.seconds).collect();
    let dv: Vec<f64> = converged.iter().filter_map(|r| r.lambert_dv_scaled).collect();
    let it = Summary::of(&iters);
    json!({
        "guesses": results.len(),
        "converged": converged.len(),
        "converged_fraction": converged.len() as f64 / results.len().max(1) as f64,
        "iterations_mean": it.mean, "iterations_max": if iters.is_empty() { Value::Null } else { json!(it.max) },
        "seconds_per_guess_mean": Summary::of(&secs).mean,
        "lambert_dv_scaled_max": if dv.is_empty() { Value::Null } else { json!(Summary::of(&dv).max) },
        "lambert_agree_1e-6": dv.iter().filter(|&&d| d <= 1e-6).count(),
    })
}

fn per_guess(r: &Refined) -> Value {
    json!({ "converged": r.converged, "iterations": r.iterations, "initial_drn": r.initial_drn, "drn": r.drn,
            "lambert_dv_scaled": r.lambert_dv_scaled, "seconds": r.seconds, "error": r.error })
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let (data, b, n) = super::read_trajectories(&args.samples, "--samples", args.allow_nonfinite)?;
    super::check_out_folder(
        &args
            .out
            .clone()
            .unwrap_or_else(|| super::evaluate::folder_beside(&args.samples, "refine")),
    )?;
    let count = args.count.unwrap_or(b).min(b);
    if count == 0 {
        return Err(CliError::Usage("--count must be at least 1".into()));
    }
    let boundary = match (&args.depart, args.tof_days) {
        (Some(d), Some(tof)) => {
            let date = CalendarDate::parse(d).map_err(|e| CliError::Usage(format!("--depart {d:?}: {e}")))?;
            if !(tof.is_finite() && tof > 0.0) {
                return Err(CliError::Usage(format!("--tof-days must be positive, got {tof}")));
            }
            let depart_mjd2000 = date.to_mjd2000();
            for (body, mjd2000) in [(Body::Earth, depart_mjd2000), (Body::Mars, depart_mjd2000 + tof)] {
                traj_core::ephemeris::state(body, mjd2000)
                    .map_err(|e| CliError::Usage(format!("--depart/--tof-days: {e}")))?;
            }
            Boundary::Ephemeris {
                depart_mjd2000,
                tof_s: tof * DAY_S,
            }
        }
        _ => Boundary::KeepEndpoints,
    };
    let settings = Settings {
        max_iterations: args.max_iterations,
        tolerance_drn: args.tolerance,
        ..Settings::default()
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |t| t.get()));
    let per = 5 * n;
    // Node times uniform over each guess's time of flight (`uniform_node_times` says why).
    let mut uniform = data[..count * per].to_vec();
    for g in uniform.chunks_exact_mut(per) {
        traj_core::corrector::uniform_node_times(g, n);
    }
    let guesses = uniform.as_slice();

    // Baseline guesses from each guess's boundary conditions.
    let mut kinds: Vec<(GuessKind, Vec<f64>)> = vec![(GuessKind::Diffusion, guesses.to_vec())];
    let mut dataset_used = None;
    if !args.no_baselines {
        let mut ends = Vec::with_capacity(count);
        for (j, g) in guesses.chunks_exact(per).enumerate() {
            ends.push(Ends::of(g, n, boundary).map_err(|m| CliError::Usage(format!("guess {j}: {m}")))?);
        }
        kinds.push((GuessKind::StraightLine, ends.iter().flat_map(straight_line).collect()));
        kinds.push((GuessKind::Polar, ends.iter().flat_map(polar).collect()));
        let dir = args
            .dataset
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("runs/dataset-{n}")));
        if dir.is_dir() {
            let reference = Reference::load(&dir)?;
            let near: Option<Vec<f64>> = ends
                .iter()
                .map(|e| nearest_dataset(&reference, e))
                .collect::<Option<Vec<_>>>()
                .map(|v| v.concat());
            match near {
                Some(v) => {
                    kinds.push((GuessKind::NearestDataset, v));
                    dataset_used = Some(dir);
                }
                None => eprintln!(
                    "refine: {} has no {n}-node training transfers; nearest-dataset baseline skipped",
                    dir.display()
                ),
            }
        } else {
            eprintln!(
                "refine: no dataset folder {} (make one with `traj dataset --nodes {n}`); nearest-dataset baseline skipped",
                dir.display()
            );
        }
    }
    let originals: Vec<Vec<f64>> = kinds.iter().map(|(_, g)| g.clone()).collect();

    let mut table = serde_json::Map::new();
    let mut all = serde_json::Map::new();
    let mut text = format!(
        "{count} guesses of {n} nodes from {}, boundary {boundary:?}\n",
        args.samples.display()
    );
    text += "| guess | converged | iterations (mean, max) | time per guess | Lambert dv <= 1e-6 |\n| --- | ---: | ---: | ---: | ---: |\n";
    for (kind, data) in kinds.iter_mut() {
        let results = refine_all(data, n, boundary, &settings, threads, &|done, total| {
            if done % 100 == 0 || done == total {
                eprintln!("  {}: {done}/{total}", kind.name());
            }
        })?;
        let s = kind_summary(&results);
        text += &format!(
            "| {} | {}/{} ({:.1} %) | {:.2}, {} | {:.2} ms | {} |\n",
            kind.name(),
            s["converged"],
            s["guesses"],
            100.0 * s["converged_fraction"].as_f64().unwrap_or(0.0),
            s["iterations_mean"].as_f64().unwrap_or(f64::NAN),
            s["iterations_max"],
            1e3 * s["seconds_per_guess_mean"].as_f64().unwrap_or(f64::NAN),
            s["lambert_agree_1e-6"],
        );
        table.insert(kind.name().into(), s);
        all.insert(
            kind.name().into(),
            Value::Array(results.iter().map(per_guess).collect()),
        );
    }

    let out = args
        .out
        .clone()
        .unwrap_or_else(|| super::evaluate::folder_beside(&args.samples, "refine"));
    crate::interrupt::check()?;
    let group = atomic::Group::begin();
    std::fs::create_dir_all(&out).map_err(|source| CliError::Io {
        path: out.clone(),
        source,
    })?;
    let refined_path = out.join("refined.npy");
    npy::write_f64(&refined_path, &[count, 5, n], &kinds[0].1).map_err(|source| CliError::Npy {
        path: refined_path.clone(),
        source,
    })?;
    let figure = if args.no_plot {
        None
    } else {
        let j = args.figure_sample.min(count - 1);
        let path = out.join("refine.png");
        crate::figures::transfers::refined(
            &path,
            &originals[0][j * per..(j + 1) * per],
            &kinds[0].1[j * per..(j + 1) * per],
            n,
            j,
        )?;
        Some(path)
    };
    let json_path = out.join("refine.json");
    let report = json!({
        "samples": args.samples, "count": count, "nodes": n, "boundary": format!("{boundary:?}"),
        "settings": { "method": "rk8", "steps_per_half_segment": settings.steps, "max_iterations": settings.max_iterations, "tolerance_drn": settings.tolerance_drn },
        "threads": threads, "dataset": dataset_used, "table": table, "per_guess": all,
        "refined": refined_path, "figure": figure, "refine_json": json_path,
    });
    let bytes = serde_json::to_vec_pretty(&report).map_err(CliError::Json)?;
    atomic::write_atomic(&json_path, &bytes).map_err(|source| CliError::Io {
        path: json_path.clone(),
        source,
    })?;
    // Every output above is renamed into place only now (`atomic::Group`).
    group.commit().map_err(|source| CliError::Io {
        path: out.clone(),
        source,
    })?;
    text += &format!("wrote {}, {}", refined_path.display(), json_path.display());
    if let Some(f) = &figure {
        text += &format!(", {}", f.display());
    }
    // The JSON on stdout is the summary; the per-guess rows are in refine.json.
    let mut summary = report;
    if let Some(o) = summary.as_object_mut() {
        o.remove("per_guess");
    }
    Ok(Report { json: summary, text })
}
