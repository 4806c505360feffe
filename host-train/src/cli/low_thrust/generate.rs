//! `traj low-thrust generate`: costate guesses for one Earth->Mars rendezvous from a model of
//! the low-thrust family (annealed Langevin holding what the request fixes,
//! [`traj_core::lowthrust::guess`]), each solved from its first column with the same solver
//! and checks as `traj low-thrust solve`.

use std::path::PathBuf;
use std::time::Instant;

use serde_json::json;
use traj_core::ephemeris::Body;
use traj_core::family::Family;
use traj_core::langevin::{self, Known, SamplerSettings};
use traj_core::lowthrust::guess;
use traj_core::lowthrust::{Objective, Problem, Shooting, SolveOptions};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;

use super::{CliError, Report, SpacecraftArgs};
use crate::low_thrust::benchmark;

/// Arguments of `traj low-thrust generate`.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
The model is a weight file of the low-thrust family (`traj train` on the images of `traj
low-thrust dataset`, then `traj export`). Each guess is an image of the transfer (time,
state, costates at the model's nodes) sampled by annealed Langevin with the time row, the
departure state and the arrival position and velocity held; its first column's costates,
normalised with lambda0, start the solver directly at eps 1e-5 (else from eps 1e-2). A guess
that does not converge is a result, not an error.

Files in --out: images.npy (float32 [count, 16, nodes], the scaled guesses) and summary.json
(the printed JSON).")]
pub struct Args {
    /// The model (a flat weight file of the low-thrust family).
    #[arg(long)]
    pub weights: PathBuf,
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
    /// The spacecraft (the dataset's by default).
    #[command(flatten)]
    pub craft: SpacecraftArgs,
    /// Output folder (nothing is written without it).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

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
    let raw = std::fs::read(&a.weights).map_err(|source| CliError::Io {
        path: a.weights.clone(),
        source,
    })?;
    let bytes = AlignedBytes::copy_from(&raw);
    let file = a.weights.display().to_string();
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|source| CliError::Weights {
        file: file.clone(),
        source,
    })?;
    let h = *view.header();
    h.family.expect(Family::LowThrust).map_err(|source| CliError::Family {
        file: file.clone(),
        source,
    })?;
    let tof_s = a.tof_days * 86_400.0;
    if tof_s > h.scaling.t_max_s {
        return Err(CliError::Usage(format!(
            "--tof-days {}: longer than the model's time scale, {} d",
            a.tof_days,
            h.scaling.t_max_s / 86_400.0
        )));
    }
    let problem = Problem::between_bodies(Body::Earth, Body::Mars, depart, tof_s, a.craft.craft(), Objective::Fuel)
        .map_err(|e| CliError::Usage(format!("the request: {e}")))?;
    let shooting = Shooting::new(&problem, SolveOptions::default().tol)
        .map_err(|e| CliError::Usage(format!("the request: {e}")))?;
    let net = Ncsnv2::new(&view).map_err(|e| CliError::Network {
        what: "the model's network",
        source: e.into(),
    })?;
    let len = net.image_len();
    let (mut values, mut known) = (vec![0.0f32; len], vec![false; len]);
    guess::known_entries(&shooting, &h.scaling, &mut values, &mut known)
        .map_err(|e| CliError::Usage(format!("{file}: {e}")))?;
    let settings = SamplerSettings::from_schedule(&h.schedule);
    let hold = Known::guided(&values, &known);
    let mut scratch = vec![0.0f32; langevin::guided_scratch_len_rows(net.ngf(), net.rows(), net.nodes())];
    let mut images = vec![0.0f32; a.count as usize * len];
    let mut guesses = Vec::new();
    let mut evaluations = 0u64;
    let mut best: Option<f64> = None;
    let mut converged = 0u32;
    let started = Instant::now();
    for (k, image) in images.chunks_exact_mut(len).enumerate() {
        let t = Instant::now();
        let mut stream = NoiseStream::new(a.seed, k as u64);
        let stats = langevin::sample_inpainted(&net, &h.schedule, &settings, hold, &mut stream, &mut scratch, image)
            .map_err(CliError::Langevin)?;
        evaluations += stats.evaluations;
        let sample_s = t.elapsed().as_secs_f64();
        let x = guess::start_from_image(&shooting, &h.scaling, image);
        let entry = match x {
            Ok(x) => {
                let mut x8 = [0.0; 8];
                x8.copy_from_slice(&x[..8]);
                let o = benchmark::solve_warm(&problem, &[x8]);
                if o.converged > 0 {
                    converged += 1;
                    if let Some(m) = o.best_kg
                        && best.is_none_or(|b| m > b)
                    {
                        best = Some(m);
                    }
                }
                json!({"converged": o.converged > 0, "m_final_kg": o.best_kg, "propagations": o.propagations,
                       "sample_s": sample_s, "solve_s": o.wall_s, "start": x8.to_vec()})
            }
            Err(e) => json!({"converged": false, "reason": e.to_string(), "sample_s": sample_s}),
        };
        guesses.push(entry);
    }
    let json = json!({
        "request": {"depart": a.depart, "depart_mjd2000": depart, "tof_days": a.tof_days,
                    "r0_m": problem.r0_m, "v0_m_s": problem.v0_m_s, "rf_m": problem.rf_m, "vf_m_s": problem.vf_m_s,
                    "m0_kg": a.craft.m0_kg, "thrust_n": a.craft.thrust_n, "isp_s": a.craft.isp_s},
        "weights": file,
        "guesses": guesses,
        "best_m_final_kg": best,
        "converged_fraction": f64::from(converged) / f64::from(a.count),
        "evaluations": evaluations,
        "wall_s": started.elapsed().as_secs_f64(),
    });
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).map_err(|source| CliError::Io {
            path: out.clone(),
            source,
        })?;
        let npy = out.join("images.npy");
        crate::npy::write_f32(&npy, &[a.count as usize, net.rows(), net.nodes()], &images).map_err(|source| {
            CliError::Npy {
                path: npy.clone(),
                source,
            }
        })?;
        super::write_json(&out.join("summary.json"), &json)?;
    }
    let text = format!(
        "{} guesses for {} + {} d: {} converged, best final mass {}, {} network evaluations, {:.2} s",
        a.count,
        a.depart,
        a.tof_days,
        converged,
        best.map_or("none".to_string(), |m| format!("{m:.4} kg")),
        evaluations,
        started.elapsed().as_secs_f64()
    );
    Ok(Report { json, text })
}
