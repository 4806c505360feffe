//! `traj low-thrust dataset`: minimum-fuel Earth->Mars rendezvous transfers over a grid of
//! departures and times of flight ([`crate::low_thrust::dataset`]), checkpointed and
//! resumable.

use std::io::IsTerminal;
use std::path::PathBuf;

use serde_json::json;
use traj_core::time::CalendarDate;

use super::{CliError, Report, SpacecraftArgs};
use crate::atomic;
use crate::low_thrust::dataset::{self, COLUMNS, DatasetError, GridSpec, Progress};
use crate::low_thrust::images;

/// Arguments of `traj low-thrust dataset`.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
Each cell is a minimum-fuel rendezvous from Earth to Mars (states from JPL's approximate
ephemeris, 3-D), solved to eps 1e-5 by continuation from its solved neighbours, with random
starts only where that fails, and checked (residual <= 1e-9, constant Hamiltonian, bang-bang
throttle). Cells without a solution are kept in infeasible.csv with the reason.

Files in --out: transfers.npy (float64 [N, 33], one row per converged transfer; the columns
are listed in transfers.json), transfers.json (grid, spacecraft, columns and units, counts,
time), transfers.png (final mass over departure and time of flight, infeasible cells
in grey), infeasible.csv, min_time.csv (each departure's minimum time of flight at full
thrust; shorter cells get no random starts), and the checkpoint cells.jsonl with grid.json. Run the same command
again to resume after a stop; another grid in the same folder is refused.

For training (`traj train-and-export --family low-thrust`): scaled.npy (float32
[N, 1, 16, nodes]: each transfer sampled at --nodes equal times, the rows t, x, y, z, vx, vy,
vz, m, the seven costates and lambda0, min-max scaled) and meta.json (the family, the
scaling ranges, the train / test split: every 20th transfer is in the test split, and each
image's request). Rerunning on a finished folder only rewrites the outputs.")]
pub struct Args {
    /// First departure date (YYYY-MM-DD).
    #[arg(long, default_value = "2005-01-01")]
    pub first_depart: String,
    /// Last departure date (YYYY-MM-DD), included.
    #[arg(long, default_value = "2006-12-31")]
    pub last_depart: String,
    /// Departure step, days (> 0).
    #[arg(long, default_value_t = 1.0)]
    pub depart_step_days: f64,
    /// Shortest time of flight, days.
    #[arg(long, default_value_t = 250.0)]
    pub tof_min_days: f64,
    /// Longest time of flight, days.
    #[arg(long, default_value_t = 500.0)]
    pub tof_max_days: f64,
    /// Time-of-flight step, days (> 0).
    #[arg(long, default_value_t = 2.5)]
    pub tof_step_days: f64,
    #[command(flatten)]
    pub craft: SpacecraftArgs,
    /// Random starts where no neighbour's costates lead to a solution (0..=1000).
    #[arg(long, default_value_t = 8)]
    pub restarts: u32,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (bands of departures), 1..=256.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Image columns of the training images (even, >= 4).
    #[arg(long, default_value_t = images::DEFAULT_NODES)]
    pub nodes: usize,
    /// Output folder (also the checkpoint).
    #[arg(long, default_value = "runs/low-thrust-dataset")]
    pub out: PathBuf,
}

fn date(key: &str, text: &str) -> Result<f64, CliError> {
    CalendarDate::parse(text)
        .map(|d| d.to_mjd2000())
        .map_err(|e| CliError::Usage(format!("--{key}: {e}")))
}

fn from_dataset(e: DatasetError) -> CliError {
    match e {
        DatasetError::Io { path, source } => CliError::Io { path, source },
        DatasetError::Interrupted => CliError::Interrupted(e.to_string()),
        other => CliError::Usage(other.to_string()),
    }
}

/// Runs `traj low-thrust dataset`.
pub fn run(a: &Args) -> Result<Report, CliError> {
    if a.restarts > 1000 {
        return Err(CliError::Usage("--restarts: at most 1000".into()));
    }
    if !(1..=256).contains(&a.threads) {
        return Err(CliError::Usage("--threads: 1 to 256".into()));
    }
    if a.nodes < 4 || !a.nodes.is_multiple_of(2) || a.nodes > 4096 {
        return Err(CliError::Usage("--nodes: an even number from 4 to 4096".into()));
    }
    let spec = GridSpec {
        first_depart_mjd2000: date("first-depart", &a.first_depart)?,
        last_depart_mjd2000: date("last-depart", &a.last_depart)?,
        depart_step_days: a.depart_step_days,
        tof_min_days: a.tof_min_days,
        tof_max_days: a.tof_max_days,
        tof_step_days: a.tof_step_days,
        m0_kg: a.craft.m0_kg,
        thrust_n: a.craft.thrust_n,
        isp_s: a.craft.isp_s,
        restarts: a.restarts,
        seed: a.seed,
    };
    spec.validate().map_err(from_dataset)?;
    crate::interrupt::install();
    let tty = std::io::stderr().is_terminal();
    let started = std::time::Instant::now();
    let progress = move |p: Progress| {
        let elapsed = started.elapsed().as_secs_f64();
        let eta = if p.rows_done > 0 {
            elapsed / p.rows_done as f64 * (p.rows - p.rows_done) as f64
        } else {
            f64::NAN
        };
        let line = format!(
            "low-thrust dataset: {}/{} departures, {} converged, {} infeasible, {:.0} s, about {:.0} s left",
            p.rows_done, p.rows, p.converged, p.infeasible, elapsed, eta
        );
        if tty {
            eprint!("\r{line}   ");
        } else if p.rows_done.is_multiple_of(20) || p.rows_done == p.rows {
            eprintln!("{line}");
        }
    };
    let summary =
        dataset::build(&spec, &a.out, a.threads, &progress, &crate::interrupt::requested).map_err(from_dataset)?;
    if tty {
        eprintln!();
    }
    let rows = dataset::table(&spec, &summary.cells).map_err(|e| CliError::Usage(e.to_string()))?;
    let converged = rows.len() / COLUMNS.len();
    let infeasible: Vec<_> = summary.cells.iter().filter(|c| !c.converged).collect();
    let from_restarts = summary
        .cells
        .iter()
        .filter(|c| c.source.as_deref() == Some("restart"))
        .count();
    let several_optima = summary.cells.iter().filter(|c| c.optima.len() > 1).count();
    let npy = a.out.join("transfers.npy");
    crate::npy::write_f64(&npy, &[converged, COLUMNS.len()], &rows).map_err(|source| CliError::Npy {
        path: npy.clone(),
        source,
    })?;
    let training = write_training_images(&spec, &summary.cells, a)?;
    let mut csv = String::from("depart_mjd2000,tof_days,starts,reason\n");
    for c in &infeasible {
        csv.push_str(&format!(
            "{},{},{},\"{}\"\n",
            c.depart_mjd2000,
            c.tof_days,
            c.starts,
            c.reason.as_deref().unwrap_or("")
        ));
    }
    let csv_path = a.out.join("infeasible.csv");
    atomic::write_atomic(&csv_path, csv.as_bytes()).map_err(|source| CliError::Io {
        path: csv_path.clone(),
        source,
    })?;
    let map_cells: Vec<_> = summary
        .cells
        .iter()
        .map(|c| (c.depart_mjd2000, c.tof_days, c.m_final_kg.filter(|_| c.converged)))
        .collect();
    let map_path = a.out.join("transfers.png");
    crate::figures::low_thrust::dataset_map(
        &map_path,
        &map_cells,
        (a.depart_step_days, a.tof_step_days),
        &a.first_depart,
    )?;
    let mut mt = String::from("depart_mjd2000,min_time_days\n");
    for (d, t) in &summary.min_time_days {
        mt.push_str(&format!("{d},{}\n", t.map_or(String::from("nan"), |t| t.to_string())));
    }
    let mt_path = a.out.join("min_time.csv");
    atomic::write_atomic(&mt_path, mt.as_bytes()).map_err(|source| CliError::Io {
        path: mt_path.clone(),
        source,
    })?;
    let json = json!({
        "grid": spec,
        "cells": summary.cells.len(),
        "converged": converged,
        "infeasible": infeasible.len(),
        "from_random_restarts": from_restarts,
        "cells_with_several_optima": several_optima,
        "columns": COLUMNS.to_vec(),
        "units": "SI; costates non-dimensional in the units of columns length_unit_m, time_unit_s, speed_unit_m_s and the initial mass, normalised with lambda0 to unit length",
        "wall_s": summary.wall_s,
        "resumed_departures": summary.resumed_rows,
        "threads": a.threads,
        "training_images": training,
        "files": ["transfers.npy", "transfers.json", "transfers.png", "infeasible.csv", "min_time.csv", "scaled.npy", "meta.json", "cells.jsonl", "grid.json"],
        "out": a.out,
    });
    let meta = a.out.join("transfers.json");
    atomic::write_atomic(
        &meta,
        serde_json::to_string_pretty(&json).expect("serialises").as_bytes(),
    )
    .map_err(|source| CliError::Io {
        path: meta.clone(),
        source,
    })?;
    let text = format!(
        "{} cells: {} converged ({} from random starts), {} infeasible, {:.0} s ({} departures resumed)\nwrote {}",
        summary.cells.len(),
        converged,
        from_restarts,
        infeasible.len(),
        summary.wall_s,
        summary.resumed_rows,
        a.out.display()
    );
    Ok(Report { json, text })
}

/// Writes `scaled.npy` and `meta.json` (the trainer's dataset files) for the converged cells;
/// returns what the summary says of them.
fn write_training_images(spec: &GridSpec, cells: &[dataset::Cell], a: &Args) -> Result<serde_json::Value, CliError> {
    let set = images::build(spec, cells, a.nodes).map_err(|e| CliError::Usage(format!("training images: {e}")))?;
    let t_max_s = spec.tof_max_days * 86_400.0;
    let ranges = images::ranges(&set, t_max_s);
    let scaled = images::scaled(&set, t_max_s, &ranges);
    let count = set.len();
    let npy = a.out.join("scaled.npy");
    crate::npy::write_f32(&npy, &[count, 1, images::ROWS, a.nodes], &scaled).map_err(|source| CliError::Npy {
        path: npy.clone(),
        source,
    })?;
    let (test, train): (Vec<usize>, Vec<usize>) = (0..count).partition(|i| i % 20 == 19);
    let ranges_json: serde_json::Map<String, serde_json::Value> = images::FAMILY
        .range_keys()
        .iter()
        .zip(ranges.iter())
        .map(|(key, r)| ((*key).to_string(), json!([r.min, r.max])))
        .collect();
    let meta = json!({
        "family": images::FAMILY.name(),
        "rows": images::ROWS,
        "row_names": traj_core::family::LOW_THRUST_ROWS.iter().map(|r| r.name).collect::<Vec<_>>(),
        "nodes": a.nodes,
        "count": count,
        "t_max_s": t_max_s,
        "ranges": ranges_json,
        "split": {"train": train, "test": test},
        "requests": set.requests.iter().map(|(d, t)| json!([d, t])).collect::<Vec<_>>(),
        "spacecraft": {"m0_kg": spec.m0_kg, "thrust_n": spec.thrust_n, "isp_s": spec.isp_s},
        "window": {"first_depart_mjd2000": spec.first_depart_mjd2000, "last_depart_mjd2000": spec.last_depart_mjd2000,
                   "tof_min_days": spec.tof_min_days, "tof_max_days": spec.tof_max_days},
    });
    let path = a.out.join("meta.json");
    atomic::write_atomic(&path, serde_json::to_string(&meta).expect("serialises").as_bytes()).map_err(|source| {
        CliError::Io {
            path: path.clone(),
            source,
        }
    })?;
    Ok(json!({"count": count, "nodes": a.nodes, "train": train.len(), "test": test.len()}))
}
