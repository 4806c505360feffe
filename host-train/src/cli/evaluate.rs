//! `traj evaluate`: judge generated transfers against two-body dynamics and the dataset.

use std::path::{Path, PathBuf};

use serde_json::json;

use super::drn::PropagatorArg;
use super::{CliError, Report};
use crate::atomic;
use crate::evaluate::{self, Reference, reference};
use crate::figures::evaluation::{self as figures, FigureOptions};

/// Arguments of `traj evaluate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Generated transfers, float64 or float32 [B, 5, n] in the dataset's units: t (s),
    /// x, y (km), vx, vy (km/s).
    #[arg(long)]
    pub samples: PathBuf,
    /// The dataset folder (`traj dataset --out DIR`) of the same node count: the held-out
    /// split, ranges and grid. Default: runs/dataset-<n>.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Output folder for evaluation.json and the figures (created if missing).
    /// Default: `<samples stem>-eval` beside the samples file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Denoising snapshots of one sample, [S, 5, n] in the same units, drawn as small
    /// multiples (snapshots.png).
    #[arg(long)]
    pub snapshots: Option<PathBuf>,
    /// Propagator for the DRN's half segments (Kepler is the reference).
    #[arg(long, value_enum, default_value_t = PropagatorArg::Kepler)]
    pub propagator: PropagatorArg,
    /// RK steps per half segment (with --propagator rk8 or rk4; 2 is traj-core's onboard
    /// default, within 1.6e-13 of Kepler on exact arcs).
    #[arg(long, default_value_t = 2)]
    pub rk_steps: u32,
    /// Transfers per panel of dataset_vs_generated.png.
    #[arg(long, default_value_t = 1000)]
    pub figure_transfers: usize,
    /// Seed of the choice of transfers drawn and of the baseline's training transfers.
    #[arg(long, default_value_t = 2019)]
    pub seed: u64,
    /// Skip the figures.
    #[arg(long)]
    pub no_plot: bool,
    /// Count trajectories that hold NaN or infinite values as failures instead of refusing the
    /// file (for samples from other samplers: traj's own never write such values).
    #[arg(long)]
    pub allow_nonfinite: bool,
    /// The model and sampler the samples came from, for the figure titles (e.g.
    /// "ncsnv2-ngf8-n64, Langevin 1,736 evaluations").
    #[arg(long)]
    pub model: Option<String>,
}

/// The labels `traj sample` writes beside its snapshots (`snapshots.labels.json`); none when
/// that file is absent (snapshots from elsewhere).
fn read_snapshot_labels(path: &Path) -> Result<Vec<String>, CliError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(CliError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let v: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| CliError::Usage(format!("{}: not JSON: {e}", path.display())))?;
    Ok(v["labels"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|l| l.as_str().map(str::to_owned))
        .collect())
}

/// `<dir>/<stem>-<suffix>` for `<dir>/<stem>.npy`: the default output folder of a command
/// that reads a samples file (`-eval` for `traj evaluate`, `-refine` for `traj refine`).
pub(super) fn folder_beside(samples: &Path, suffix: &str) -> PathBuf {
    let stem = samples
        .file_stem()
        .map_or_else(|| "samples".into(), |s| s.to_string_lossy().into_owned());
    samples.with_file_name(format!("{stem}-{suffix}"))
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    if args.rk_steps == 0 {
        return Err(CliError::Usage("--rk-steps must be at least 1".into()));
    }
    let (samples, _count, n) = super::read_trajectories(&args.samples, "--samples", args.allow_nonfinite)?;
    super::check_out_folder(&args.out.clone().unwrap_or_else(|| folder_beside(&args.samples, "eval")))?;
    let dataset = args
        .dataset
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/dataset-{n}")));
    if !dataset.is_dir() {
        return Err(CliError::Usage(format!(
            "--dataset {}: no such folder (make one with `traj dataset --nodes {n} --out {}`)",
            dataset.display(),
            dataset.display()
        )));
    }
    let ds_nodes = reference::folder_nodes(&dataset)?;
    if ds_nodes != n {
        return Err(CliError::Usage(format!(
            "the samples have {n} nodes but the dataset {} has {ds_nodes}; pass --dataset of a {n}-node dataset",
            dataset.display()
        )));
    }
    let snapshots = match &args.snapshots {
        None => None,
        Some(p) => {
            let (data, _, sn) = super::read_trajectories(p, "--snapshots", args.allow_nonfinite)?;
            if sn != n {
                return Err(CliError::Usage(format!(
                    "--snapshots {}: {sn} nodes, the samples have {n}",
                    p.display()
                )));
            }
            Some(data)
        }
    };
    let reference = Reference::load(&dataset)?;
    let out = args.out.clone().unwrap_or_else(|| folder_beside(&args.samples, "eval"));

    let options = evaluate::EvalOptions {
        propagator: args.propagator.to_propagator(args.rk_steps),
        seed: args.seed,
    };
    let eval = evaluate::evaluate(&samples, &reference, &options);

    crate::interrupt::check()?;
    let group = atomic::Group::begin();
    std::fs::create_dir_all(&out).map_err(|source| CliError::Io {
        path: out.clone(),
        source,
    })?;
    let figures = if args.no_plot {
        Default::default()
    } else {
        let snapshot_labels = match &args.snapshots {
            Some(p) => read_snapshot_labels(&super::sample::snapshot_labels_path(p))?,
            None => Vec::new(),
        };
        let opts = FigureOptions {
            transfers: args.figure_transfers.max(1),
            seed: args.seed,
            model: args.model.clone(),
            snapshot_labels,
        };
        figures::draw_all(&out, &samples, &reference, &eval, snapshots.as_deref(), &opts)?
    };
    let json_path = out.join("evaluation.json");
    let mut extra = serde_json::Map::new();
    extra.insert("samples".into(), json!(args.samples));
    extra.insert("dataset".into(), json!(dataset));
    extra.insert("snapshots".into(), json!(args.snapshots));
    extra.insert("out".into(), json!(out));
    extra.insert("evaluation_json".into(), json!(json_path));
    extra.insert("figures".into(), json!(figures));
    extra.insert("traj_version".into(), json!(env!("CARGO_PKG_VERSION")));
    let report = eval.to_json(extra);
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

    let mut text = format!(
        "{} against {} ({} held-out transfers)\n",
        args.samples.display(),
        dataset.display(),
        reference.test.len()
    );
    text += &eval.text();
    text += &format!("wrote {}", json_path.display());
    for p in figures.values() {
        text += &format!("\n      {}", p.display());
    }
    Ok(Report { json: report, text })
}
