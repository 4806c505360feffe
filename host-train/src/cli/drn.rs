//! `traj drn`: the paper's metrics, and endpoint misses, for trajectories in a .npy file.

use std::path::PathBuf;

use clap::ValueEnum;
use serde_json::{Value, json};
use traj_core::metrics::{DATASET_DEPARTURE_WINDOW_MJD2000, Propagator};
use traj_core::rk::Method;
use traj_core::time::CalendarDate;

use super::{CliError, Report};
use crate::evaluate::metrics::{FIELDS, MetricOptions, all_metrics};
use crate::stats::Summary;

/// How half segments are propagated.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PropagatorArg {
    /// Exact Kepler (universal variables): the reference.
    Kepler,
    /// Fixed-step RK8 (the onboard propagator).
    Rk8,
    /// Fixed-step RK4.
    Rk4,
}

impl PropagatorArg {
    /// The propagator, with `rk_steps` steps per half segment for the RK methods.
    pub(super) fn to_propagator(self, rk_steps: u32) -> Propagator {
        match self {
            PropagatorArg::Kepler => Propagator::Kepler,
            PropagatorArg::Rk8 => Propagator::Rk {
                method: Method::Rk8,
                steps: rk_steps,
            },
            PropagatorArg::Rk4 => Propagator::Rk {
                method: Method::Rk4,
                steps: rk_steps,
            },
        }
    }
}

/// Arguments of `traj drn`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Trajectories, float64 or float32 [B, 5, n]: t (s), x, y (km), vx, vy (km/s).
    #[arg(long)]
    pub input: PathBuf,
    /// Propagator for the DRN's half segments.
    #[arg(long, value_enum, default_value_t = PropagatorArg::Kepler)]
    pub propagator: PropagatorArg,
    /// RK steps per half segment (with --propagator rk8 or rk4; 2 is traj-core's onboard
    /// default, within 1.6e-13 of Kepler on exact arcs).
    #[arg(long, default_value_t = 2)]
    pub rk_steps: u32,
    /// First departure date searched for the Earth miss (YYYY-MM-DD).
    #[arg(long, default_value = "2005-01-01")]
    pub window_start: String,
    /// Last departure date searched for the Earth miss (YYYY-MM-DD).
    #[arg(long, default_value = "2006-01-01")]
    pub window_end: String,
    /// Also print every trajectory's metrics in the text report.
    #[arg(long)]
    pub verbose: bool,
    /// Count trajectories that hold NaN or infinite values as failures instead of refusing the
    /// file (for samples from other samplers: traj's own never write such values).
    #[arg(long)]
    pub allow_nonfinite: bool,
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let (data, b, n) = super::read_trajectories(&args.input, "--input", args.allow_nonfinite)?;
    let propagator = args.propagator.to_propagator(args.rk_steps);
    if args.rk_steps == 0 {
        return Err(CliError::Usage("--rk-steps must be at least 1".into()));
    }
    let date = |s: &str, flag: &str| {
        CalendarDate::parse(s)
            .map(|d| d.to_mjd2000())
            .map_err(|e| CliError::Usage(format!("{flag} {s:?}: {e}")))
    };
    let window = if args.window_start == "2005-01-01" && args.window_end == "2006-01-01" {
        DATASET_DEPARTURE_WINDOW_MJD2000
    } else {
        (
            date(&args.window_start, "--window-start")?,
            date(&args.window_end, "--window-end")?,
        )
    };
    if window.1 < window.0 {
        return Err(CliError::Usage("--window-end is before --window-start".into()));
    }

    let opts = MetricOptions {
        propagator,
        window_mjd2000: window,
        defects: false,
    };
    let metrics = all_metrics(&data[..b * 5 * n], n, &opts);
    let failures = metrics.iter().filter(|m| m.first_error().is_some()).count();
    let per: Vec<Value> = metrics.iter().map(|m| m.drn_json()).collect();
    let mut summary = serde_json::Map::new();
    let mut text = format!(
        "{b} trajectories of {n} nodes from {} ({failures} could not be evaluated)\n",
        args.input.display()
    );
    text += &format!(
        "  {:14} {:>12} {:>12} {:>12} {:>12}\n",
        "metric", "mean", "std", "min", "max"
    );
    for field in FIELDS {
        let values: Vec<f64> = per
            .iter()
            .filter_map(|v| v.get(field).and_then(Value::as_f64))
            .collect();
        let s = Summary::of(&values);
        text += &format!(
            "  {field:14} {:12.4e} {:12.4e} {:12.4e} {:12.4e}\n",
            s.mean, s.std, s.min, s.max
        );
        summary.insert(field.to_string(), json!(s));
    }
    if args.verbose {
        for (i, v) in per.iter().enumerate() {
            text += &format!("  [{i}] {v}\n");
        }
    }
    Ok(Report {
        json: json!({
            "input": args.input, "count": b, "nodes": n, "failures": failures,
            "propagator": format!("{propagator:?}"),
            "summary": summary, "per_trajectory": per,
        }),
        text: text.trim_end().to_string(),
    })
}
