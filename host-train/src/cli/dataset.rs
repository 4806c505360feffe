//! `traj dataset`: generate the paper's dataset and write it to a folder.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use traj_core::constants::{AU_EPHEMERIS_M, MU_SUN_KM3_S2};
use traj_core::metrics::{self, Propagator, TrajectoryView};

use super::{CheckError, CliError, Report};
use crate::dataset::{self, Dataset, DatasetConfig, GENERATOR_VERSION, ROW_NAMES, T_MAX_S};
use crate::{atomic, npy};

/// The largest DRN the generated dataset may show (its arcs are exact, so this bounds rounding).
const MAX_DRN: f64 = 1e-12;

/// Arguments of `traj dataset`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Nodes per transfer (the paper: 16, 64, 256, 1024).
    #[arg(long, default_value_t = 64)]
    pub nodes: usize,
    /// Output folder (created if missing): trajectories.npy, scaled.npy, meta.json, dataset.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the check that every transfer's DRN is at most 1e-12.
    #[arg(long)]
    pub no_verify: bool,
    /// Skip the figure.
    #[arg(long)]
    pub no_plot: bool,
}

/// Largest DRN (exact Kepler) over the dataset; the dataset's arcs are exact, so this
/// measures rounding only.
pub fn max_drn(ds: &Dataset) -> Result<f64, CliError> {
    let mut worst = 0.0_f64;
    for i in 0..ds.count() {
        crate::interrupt::check()?;
        let view = TrajectoryView::new(ds.trajectory(i), ds.nodes)
            .map_err(|source| CliError::Metric { transfer: None, source })?;
        let d = metrics::drn(&view, &Propagator::Kepler).map_err(|source| CliError::Metric {
            transfer: Some(i),
            source,
        })?;
        worst = worst.max(d);
    }
    Ok(worst)
}

/// The dataset-wide range of each row, `{row name: [min, max]}`.
fn ranges_json(ds: &Dataset) -> serde_json::Value {
    ROW_NAMES
        .iter()
        .zip(ds.ranges.iter())
        .map(|(name, r)| ((*name).to_string(), json!([r.min, r.max])))
        .collect()
}

fn meta_json(ds: &Dataset, cfg: &DatasetConfig) -> serde_json::Value {
    let ranges = ranges_json(ds);
    json!({
        "generator": "traj dataset",
        "generator_version": GENERATOR_VERSION,
        "traj_version": env!("CARGO_PKG_VERSION"),
        "count": ds.count(),
        "nodes": ds.nodes,
        "excluded": ds.excluded,
        "layout": {
            "trajectories.npy": "float64 [count, 5, nodes]: t (s), x, y (km), vx, vy (km/s)",
            "scaled.npy": "float32 [count, 1, 6, nodes]: t / t_max, (row - min) / (max - min) for x, y, vx, vy, zeros",
        },
        "t_max_s": T_MAX_S,
        "ranges": ranges,
        "constants": {
            "mu_sun_km3_s2": MU_SUN_KM3_S2,
            "au_ephemeris_m": AU_EPHEMERIS_M,
            "ephemeris": "JPL approximate Keplerian elements, 1800-2050 table (pykep jpl_lp convention)",
            "lambert": "planar Izzo, zero revolutions, prograde (orbit normal +z)",
        },
        "grid": {
            "first_departure_mjd2000": cfg.first_departure_mjd2000,
            "departures": cfg.departures,
            "tof_days": cfg.tof_days,
            "excluded_angle_deg": [cfg.excluded_angle_deg.0, cfg.excluded_angle_deg.1],
        },
        "split": {
            "seed": cfg.split_seed,
            "method": "Fisher-Yates shuffle driven by SplitMix64, Lemire bounded draws; last round(count * test_fraction) are test",
            "test_fraction": cfg.test_fraction,
            "train": ds.train,
            "test": ds.test,
        },
        "rows": {
            "departure_mjd2000": ds.problems.iter().map(|p| p.departure_mjd2000).collect::<Vec<_>>(),
            "tof_days": ds.problems.iter().map(|p| p.tof_days).collect::<Vec<_>>(),
            "angle_deg": ds.problems.iter().map(|p| p.angle_deg).collect::<Vec<_>>(),
        },
    })
}

/// Writes the dataset's files into `out` (atomically, file by file).
pub fn write(ds: &Dataset, cfg: &DatasetConfig, out: &Path) -> Result<(), CliError> {
    let io = |path: &Path, source| CliError::Io {
        path: path.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let n = ds.nodes;
    let traj_path = out.join("trajectories.npy");
    npy::write_f64(&traj_path, &[ds.count(), 5, n], &ds.trajectories).map_err(|source| CliError::Npy {
        path: traj_path.clone(),
        source,
    })?;
    let scaled_path = out.join("scaled.npy");
    npy::write_f32(&scaled_path, &[ds.count(), 1, 6, n], &ds.scaled()).map_err(|source| CliError::Npy {
        path: scaled_path.clone(),
        source,
    })?;
    let meta_path = out.join("meta.json");
    let meta = serde_json::to_vec_pretty(&meta_json(ds, cfg)).map_err(CliError::Json)?;
    atomic::write_atomic(&meta_path, &meta).map_err(|e| io(&meta_path, e))?;
    Ok(())
}

pub fn run(args: &Args, quiet: bool) -> Result<Report, CliError> {
    let cfg = DatasetConfig::paper(args.nodes);
    super::check_out_folder(&args.out)?;
    if !quiet {
        eprintln!(
            "dataset: the paper's grid at {} nodes -> {}",
            args.nodes,
            args.out.display()
        );
    }
    let started = Instant::now();
    let ds = dataset::generate(&cfg).map_err(CliError::Dataset)?;
    let generate_s = started.elapsed().as_secs_f64();
    if !quiet {
        eprintln!(
            "generated {} transfers at {} nodes in {generate_s:.2} s",
            ds.count(),
            ds.nodes
        );
    }
    let (max_drn, verify_s) = if args.no_verify {
        (None, 0.0)
    } else {
        let t = Instant::now();
        let d = max_drn(&ds)?;
        if d > MAX_DRN {
            return Err(CliError::Check(CheckError::DatasetDrn {
                max_drn: d,
                limit: MAX_DRN,
            }));
        }
        (Some(d), t.elapsed().as_secs_f64())
    };
    let t = Instant::now();
    crate::interrupt::check()?;
    // The arrays, metadata and figure are renamed into place together, at the end.
    let group = atomic::Group::begin();
    write(&ds, &cfg, &args.out)?;
    let figure = if args.no_plot {
        None
    } else {
        let path = args.out.join("dataset.png");
        crate::figures::dataset_figure(&ds, &path, 5000, cfg.split_seed)?;
        Some(path)
    };
    group.commit().map_err(|source| CliError::Io {
        path: args.out.clone(),
        source,
    })?;
    let write_s = t.elapsed().as_secs_f64();
    let ranges = ranges_json(&ds);
    let json = json!({
        "count": ds.count(),
        "nodes": ds.nodes,
        "excluded": ds.excluded,
        "ranges": ranges,
        "out": args.out,
        "figure": figure,
        "max_drn": max_drn,
        "seconds": { "generate": generate_s, "verify": verify_s, "write": write_s },
    });
    let mut text = format!(
        "{} transfers at {} nodes ({} grid points dropped for 175-185 deg) -> {}\n",
        ds.count(),
        ds.nodes,
        ds.excluded,
        args.out.display()
    );
    for (name, r) in ROW_NAMES.iter().zip(ds.ranges.iter()) {
        text += &format!("  {name:8} [{:.6e}, {:.6e}]\n", r.min, r.max);
    }
    if let Some(d) = max_drn {
        text += &format!("  max DRN (Kepler) {d:.3e}\n");
    }
    text += &format!("  generate {generate_s:.2} s, verify {verify_s:.2} s, write {write_s:.2} s");
    Ok(Report { json, text })
}
