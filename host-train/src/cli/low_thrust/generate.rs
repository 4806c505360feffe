//! `traj low-thrust generate`: costate guesses for one Earth->Mars rendezvous from a model of
//! the low-thrust family (sampled holding what the request fixes,
//! [`crate::low_thrust::model`]), each solved from its first column with the same solver and
//! checks as `traj low-thrust solve`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use traj_core::ephemeris::Body;
use traj_core::family::Family;
use traj_core::lowthrust::guess;
use traj_core::lowthrust::{Node, Solution, sample};
use traj_core::lowthrust::{Objective, Problem, Shooting, SolveOptions};
use traj_core::nn::Ncsnv2;
use traj_core::time::CalendarDate;
use traj_core::weights::{Header, WeightsView, Window};
use traj_export::flat::AlignedBytes;

use super::{CliError, Report, SpacecraftArgs};
use crate::figures::low_thrust::{TransferLabels, transfer};
use crate::low_thrust::benchmark;
use crate::low_thrust::model::{self, GuessSampler};

/// Which sampler draws a model's guesses.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SamplerArg {
    /// The few-step path (`traj_core::lowthrust::guess::FEW_STEP`): Heun with churn at the
    /// nominal noise level, the request's entries held with guidance.
    #[default]
    FewStep,
    /// Annealed Langevin over the model's whole schedule, with guidance.
    Langevin,
}

/// How `traj low-thrust generate` and `benchmark` sample a model's guesses.
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct SamplerArgs {
    /// The sampler.
    #[arg(long, value_enum, default_value_t = SamplerArg::FewStep)]
    pub sampler: SamplerArg,
    /// Few-step only: noise levels of the path (1 to 1000; default that of
    /// `traj_core::lowthrust::guess::FEW_STEP`).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Few-step only: the churn above the split level (>= 0).
    #[arg(long)]
    pub churn: Option<f64>,
    /// Few-step only: the reconstruction-guidance weight (>= 0; 0 holds the request's entries
    /// by replacement alone).
    #[arg(long)]
    pub guidance: Option<f32>,
}

impl SamplerArgs {
    /// The sampler these name, or a usage error for values out of range or given to the
    /// Langevin sampler.
    pub fn resolve(&self) -> Result<GuessSampler, CliError> {
        match self.sampler {
            SamplerArg::Langevin => {
                if self.steps.is_some() || self.churn.is_some() || self.guidance.is_some() {
                    return Err(CliError::Usage(
                        "--steps, --churn and --guidance are few-step options; the Langevin sampler uses the model's schedule"
                            .into(),
                    ));
                }
                Ok(GuessSampler::Langevin)
            }
            SamplerArg::FewStep => {
                let (mut settings, mut guidance) = (guess::FEW_STEP, guess::FEW_STEP_GUIDANCE);
                if let Some(n) = self.steps {
                    if !(1..=1000).contains(&n) {
                        return Err(CliError::Usage(format!("--steps {n}: 1 to 1000")));
                    }
                    settings.steps = n;
                }
                if let Some(c) = self.churn {
                    if !(c.is_finite() && c >= 0.0) {
                        return Err(CliError::Usage(format!("--churn {c}: a number >= 0")));
                    }
                    settings.high.churn = c;
                }
                if let Some(w) = self.guidance {
                    if !(w.is_finite() && w >= 0.0) {
                        return Err(CliError::Usage(format!("--guidance {w}: a number >= 0")));
                    }
                    guidance = w;
                }
                Ok(GuessSampler::FewStep { settings, guidance })
            }
        }
    }

    /// The sampler's name in JSON.
    pub fn name(&self) -> &'static str {
        match self.sampler {
            SamplerArg::FewStep => "few-step",
            SamplerArg::Langevin => "langevin",
        }
    }
}

/// Arguments of `traj low-thrust generate`.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
The model is a weight file of the low-thrust family (the shipped one by default; yours from
`traj train` on the images of `traj low-thrust dataset`, then `traj export`). Each guess is
an image of the transfer (time, state, costates at the model's nodes) sampled with the time
row, the departure state and the arrival position and velocity held (--sampler: few-step by
default, or annealed Langevin). With --refine its first column's costates, normalised with
lambda0, start the solver's continuation from eps 0.1 down to 1e-5; a guess that does not
converge is a result, not an error. A request outside the model's training window (its weight
file records it) is refused unless --allow-extrapolation is given.

Files in --out: guesses.npy (float32 [count, 16, nodes], the scaled guess images),
starts.csv (each guess's decision vector), and with --refine refined.csv (the best converged
transfer, 400 nodes) and generate.png (its path and throttle); summary.json (the printed
JSON).")]
pub struct Args {
    /// The model (a flat weight file of the low-thrust family; default: the shipped one).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Departure date (YYYY-MM-DD).
    #[arg(long)]
    pub depart: String,
    /// Time of flight, days (> 0, at most the model's time scale).
    #[arg(long)]
    pub tof_days: f64,
    /// Guesses to draw.
    #[arg(long, default_value_t = 8)]
    pub count: u32,
    /// Seed of the sampler's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Solve the minimum-fuel problem from each guess.
    #[arg(long)]
    pub refine: bool,
    /// Accept a request outside the model's training window.
    #[arg(long)]
    pub allow_extrapolation: bool,
    /// How the guesses are sampled.
    #[command(flatten)]
    pub sampler: SamplerArgs,
    /// The spacecraft (the dataset's by default).
    #[command(flatten)]
    pub craft: SpacecraftArgs,
    /// Output folder (nothing is written without it).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A weight file of the low-thrust family, read and checked.
pub struct LoadedModel {
    bytes: AlignedBytes,
    /// The file, as given.
    pub file: String,
    /// Its header.
    pub header: Header,
}

impl LoadedModel {
    /// The model's network (borrowing the file's bytes) and its header.
    pub fn network(&self) -> Result<(Ncsnv2<'_>, Header), CliError> {
        let view = WeightsView::from_bytes(self.bytes.as_slice()).map_err(|source| CliError::Weights {
            file: self.file.clone(),
            source,
        })?;
        let net = Ncsnv2::new(&view).map_err(|e| CliError::Network {
            what: "the model's network",
            source: e.into(),
        })?;
        Ok((net, self.header))
    }
}

/// Reads `path` (by default the shipped low-thrust model's built-in f32 copy) and checks that
/// it is a weight file of the low-thrust family.
pub fn load_model(path: Option<&Path>) -> Result<LoadedModel, CliError> {
    let (bytes, file) = crate::cli::read_weights(
        path,
        (
            traj_models::low_thrust::f32_bytes(),
            traj_models::low_thrust::F32_REPO_PATH,
        ),
    )?;
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|source| CliError::Weights {
        file: file.clone(),
        source,
    })?;
    let header = *view.header();
    header
        .family
        .expect(Family::LowThrust)
        .map_err(|source| CliError::Family {
            file: file.clone(),
            source,
        })?;
    Ok(LoadedModel { bytes, file, header })
}

/// The window as the refusal names it: dates and days.
fn describe_window(w: &Window) -> String {
    let date = |mjd: f64| match CalendarDate::from_mjd2000(mjd) {
        Ok(d) => format!("{:04}-{:02}-{:02}", d.year, d.month, d.day),
        Err(_) => format!("MJD2000 {mjd}"),
    };
    format!(
        "departures {} to {}, times of flight {} to {} d",
        date(w.depart_first_mjd2000),
        date(w.depart_last_mjd2000),
        w.tof_min_s / DAY_S,
        w.tof_max_s / DAY_S
    )
}

const DAY_S: f64 = 86_400.0;

/// Runs `traj low-thrust generate`.
pub fn run(a: &Args) -> Result<Report, CliError> {
    if !(1..=1000).contains(&a.count) {
        return Err(CliError::Usage("--count: 1 to 1000".into()));
    }
    let depart = CalendarDate::parse(&a.depart)
        .map(|d| d.to_mjd2000())
        .map_err(|e| CliError::Usage(format!("--depart: {e}")))?;
    for (key, v) in [
        ("tof-days", a.tof_days),
        ("m0-kg", a.craft.m0_kg),
        ("thrust-n", a.craft.thrust_n),
        ("isp-s", a.craft.isp_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(CliError::Usage(format!("--{key}: must be a positive number, not {v}")));
        }
    }
    let sampler = a.sampler.resolve()?;
    let loaded = load_model(a.weights.as_deref())?;
    let h = loaded.header;
    let file = loaded.file.clone();
    let tof_s = a.tof_days * DAY_S;
    if tof_s > h.scaling.t_max_s {
        return Err(CliError::Usage(format!(
            "--tof-days {}: longer than the model's time scale, {} d",
            a.tof_days,
            h.scaling.t_max_s / DAY_S
        )));
    }
    if let Some(w) = h.window
        && !w.contains(depart, tof_s)
        && !a.allow_extrapolation
    {
        return Err(CliError::Usage(format!(
            "{} + {} d is outside the model's window ({}); --allow-extrapolation to try anyway",
            a.depart,
            a.tof_days,
            describe_window(&w)
        )));
    }
    let problem = Problem::between_bodies(Body::Earth, Body::Mars, depart, tof_s, a.craft.craft(), Objective::Fuel)
        .map_err(|e| CliError::Usage(format!("the request: {e}")))?;
    let shooting = Shooting::new(&problem, SolveOptions::default().tol)
        .map_err(|e| CliError::Usage(format!("the request: {e}")))?;
    let (net, _) = loaded.network()?;
    let started = Instant::now();
    let drawn = model::draw(&net, &h, sampler, &shooting, a.count as usize, a.seed)
        .map_err(|e| CliError::Usage(format!("{file}: {e}")))?;
    let per_guess_sample_s = drawn.sample_s / f64::from(a.count);
    let mut guesses = Vec::new();
    let mut best: Option<Solution> = None;
    let mut converged = 0u32;
    for start in &drawn.starts {
        let mut entry = json!({"sample_s": per_guess_sample_s});
        match start {
            Ok(x8) => {
                entry["start"] = json!(x8.to_vec());
                if a.refine {
                    let o = benchmark::solve_warm(&problem, &[*x8]);
                    if let Some(s) = o.best {
                        converged += 1;
                        if best.is_none_or(|b| s.m_final_kg > b.m_final_kg) {
                            best = Some(s);
                        }
                    }
                    entry["converged"] = json!(o.converged > 0);
                    entry["m_final_kg"] = json!(o.best_kg);
                    entry["iterations"] = json!(o.iterations);
                    entry["propagations"] = json!(o.propagations);
                    entry["solve_s"] = json!(o.wall_s);
                }
            }
            Err(e) => {
                entry["reason"] = json!(e.to_string());
                if a.refine {
                    entry["converged"] = json!(false);
                }
            }
        }
        guesses.push(entry);
        crate::interrupt::check()?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut json = json!({
        "request": {"depart": a.depart, "depart_mjd2000": depart, "tof_days": a.tof_days,
                    "r0_m": problem.r0_m, "v0_m_s": problem.v0_m_s, "rf_m": problem.rf_m, "vf_m_s": problem.vf_m_s,
                    "m0_kg": a.craft.m0_kg, "thrust_n": a.craft.thrust_n, "isp_s": a.craft.isp_s},
        "weights": file,
        "window": h.window.map(|w| crate::dataset::window_json(&w)),
        "inside_window": h.window.map(|w| w.contains(depart, tof_s)),
        "sampler": a.sampler.name(),
        "guesses": guesses,
        "evaluations": drawn.evaluations,
        "sample_s": drawn.sample_s,
        "wall_s": wall_s,
    });
    if a.refine {
        json["best_m_final_kg"] = json!(best.map(|b| b.m_final_kg));
        json["converged_fraction"] = json!(f64::from(converged) / f64::from(a.count));
    }
    if let Some(out) = &a.out {
        write_outputs(
            out,
            a,
            depart,
            &shooting,
            &net,
            &drawn.images,
            &drawn.starts,
            best.as_ref(),
            &mut json,
        )?;
    }
    let solved = if a.refine {
        format!(
            ": {converged} converged, best final mass {}",
            best.map_or("none".to_string(), |b| format!("{:.4} kg", b.m_final_kg))
        )
    } else {
        String::new()
    };
    let text = format!(
        "{} guesses for {} + {} d{solved}, {} network evaluations, {:.2} s",
        a.count, a.depart, a.tof_days, drawn.evaluations, wall_s
    );
    Ok(Report { json, text })
}

/// Writes the guesses, the starts, the best refined transfer and its figure, and the summary
/// into `out`, together (`atomic::Group`), and records their paths in `json`.
#[allow(clippy::too_many_arguments)] // the outputs of one run, each a distinct file
fn write_outputs(
    out: &Path,
    a: &Args,
    depart_mjd2000: f64,
    shooting: &Shooting,
    net: &Ncsnv2<'_>,
    images: &[f32],
    starts: &[Result<[f64; 8], traj_core::lowthrust::guess::GuessError>],
    best: Option<&Solution>,
    json: &mut serde_json::Value,
) -> Result<(), CliError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CliError::Io { path, source }
    };
    let group = crate::atomic::Group::begin();
    std::fs::create_dir_all(out).map_err(io(out))?;
    let npy = out.join("guesses.npy");
    crate::npy::write_f32(&npy, &[a.count as usize, net.rows(), net.nodes()], images).map_err(|source| {
        CliError::Npy {
            path: npy.clone(),
            source,
        }
    })?;
    let mut csv = String::from("guess,lambda_rx,lambda_ry,lambda_rz,lambda_vx,lambda_vy,lambda_vz,lambda_m,lambda0\n");
    for (k, s) in starts.iter().enumerate() {
        csv.push_str(&k.to_string());
        match s {
            Ok(x) => x.iter().for_each(|v| csv.push_str(&format!(",{v}"))),
            Err(_) => csv.push_str(&",".repeat(8)),
        }
        csv.push('\n');
    }
    let starts_path = out.join("starts.csv");
    crate::atomic::write_atomic(&starts_path, csv.as_bytes()).map_err(io(&starts_path))?;
    let mut files = json!({"guesses_npy": npy, "starts_csv": starts_path});
    if let Some(b) = best {
        let mut nodes = vec![Node::default(); super::solve::NODES];
        sample(shooting, &b.x, b.eps, &mut nodes).map_err(|source| CliError::LowThrust {
            what: "sampling the refined transfer",
            source,
        })?;
        let csv_path = out.join("refined.csv");
        crate::atomic::write_atomic(&csv_path, super::solve::csv(&nodes).as_bytes()).map_err(io(&csv_path))?;
        let png = out.join("generate.png");
        let title = format!(
            "{} + {} d: final mass {:.3} kg, {} thrust arcs",
            a.depart, a.tof_days, b.m_final_kg, b.thrust_arcs
        );
        transfer(
            &png,
            &nodes,
            &TransferLabels {
                title: &title,
                bodies: Some((Body::Earth, Body::Mars, depart_mjd2000)),
            },
        )?;
        files["refined_csv"] = json!(csv_path);
        files["figure"] = json!(png);
    }
    let summary = out.join("summary.json");
    files["summary_json"] = json!(summary);
    json["files"] = files;
    super::write_json(&summary, json)?;
    group.commit().map_err(io(out))?;
    Ok(())
}
