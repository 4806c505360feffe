//! `traj generate`: guesses for a chosen departure date and time of flight, by inpainting
//! with traj-core's sampler (the firmware's code), checked against the requested boundary
//! conditions and optionally refined into converged transfers.

use std::path::PathBuf;

use serde_json::{Value, json};
use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::corrector::{Boundary, Settings};
use traj_core::edm::EdmSettings;
use traj_core::langevin::SamplerSettings;
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;

use super::{CliError, Report};
use crate::generate::{self, GuessCheck, Request, Target, ends_name};
use crate::refine::{Refined, refine_all};
use crate::sample::core_engine::{CoreSampler, Kernels};
use crate::stats::Summary;
use crate::{atomic, npy};

/// Which ends the sampler holds besides the time row.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndsArg {
    /// Neither end: only the time of flight (the time row); the departure is the model's
    /// (the misses are then measured against the requested date all the same).
    Neither,
    /// Earth at departure only; the model chooses where the transfer arrives.
    Departure,
    /// Earth at departure and Mars at arrival.
    Both,
}

/// The sampler's schedule.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScheduleArg {
    /// The weights' own schedule: the paper's annealed Langevin over every level (T = 5).
    Paper,
    /// The Langevin onboard schedule (`SamplerSettings::onboard`): every 10th level, T = 1,
    /// eps scaled by the work removed; with guidance, two evaluations per step (73).
    Onboard,
    /// The few-step sampler from the polar-interpolation guess of the requested ends
    /// (`traj_core::edm::EdmSettings::FROM_GUESS`): 20 Euler steps from sigma 0.3, the ends
    /// held by the end shift, 20 evaluations. Needs both ends held.
    FewStep,
}

/// How the sampler holds the known end positions.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum HoldArg {
    /// Move the whole denoised path so that its ends land on the planets
    /// (`traj_core::conditioning::EndShift`): no extra evaluations. The few-step sampler only.
    Shift,
    /// Replace the known entries alone, with reconstruction guidance if --guidance is above 0.
    Replace,
}

/// Arguments of `traj generate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Departure date, YYYY-MM-DD (00:00 TDB), 1800-2050.
    #[arg(long)]
    pub depart: String,
    /// Time of flight, days (the shipped model knows 120-270).
    #[arg(long)]
    pub tof_days: f64,
    /// Number of guesses.
    #[arg(long, default_value_t = 8)]
    pub count: usize,
    /// Flat weight file (`traj export --format flat`) [default: the shipped model's f32
    /// weights, models/ncsnv2-ngf8-n64/ncsnv2-ngf8-n64-f32.trajw].
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Ends held fixed while sampling.
    #[arg(long, value_enum, default_value_t = EndsArg::Both)]
    pub ends: EndsArg,
    /// Sampler schedule [default: few-step with --ends both, paper otherwise].
    #[arg(long, value_enum)]
    pub schedule: Option<ScheduleArg>,
    /// How the known end positions are held [default: shift for few-step, replace for the
    /// Langevin schedules, which cannot shift].
    #[arg(long, value_enum)]
    pub hold: Option<HoldArg>,
    /// Visit every K-th noise level with --steps-per-level steps each, eps scaled by the work
    /// removed (overrides --schedule).
    #[arg(long)]
    pub levels_every: Option<u32>,
    /// Langevin steps per level with --levels-every (default 1).
    #[arg(long, requires = "levels_every")]
    pub steps_per_level: Option<u32>,
    /// Reconstruction-guidance weight: 0 is replacement alone (which ignores the known
    /// positions with the Langevin schedules); the default is 32 for Langevin, 0 for few-step
    /// (whose end shift holds the ends). Above 0, one more evaluation per evaluation.
    #[arg(long)]
    pub guidance: Option<f32>,
    /// Seed of the noise (guess j uses stream j).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Refine every guess with the corrector (Earth at departure, Mars at arrival, the
    /// requested time of flight) and check the result against Lambert.
    #[arg(long)]
    pub refine: bool,
    /// Output folder (guesses.npy, generate.json, generate.png, refined.npy);
    /// default runs/generate/<date>-<tof>d.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run the network one guess at a time on the exact kernels, the firmware's code bit for
    /// bit (default: 16 guesses per network call on the batched kernels, several times
    /// faster, equal to rounding).
    #[arg(long)]
    pub exact: bool,
    /// Skip the figure.
    #[arg(long)]
    pub no_plot: bool,
}

fn sampler_settings(args: &Args, chosen: ScheduleArg, view: &WeightsView<'_>) -> Result<SamplerSettings, CliError> {
    let schedule = view.header().schedule;
    Ok(match (args.levels_every, chosen) {
        (Some(0), _) => return Err(CliError::Usage("--levels-every must be at least 1".into())),
        (Some(_), _) if args.steps_per_level == Some(0) => {
            return Err(CliError::Usage("--steps-per-level must be at least 1".into()));
        }
        (Some(k), _) => SamplerSettings::subsampled(&schedule, k, args.steps_per_level.unwrap_or(1)),
        (None, ScheduleArg::Paper) => SamplerSettings::from_schedule(&schedule),
        (None, ScheduleArg::Onboard | ScheduleArg::FewStep) => SamplerSettings::onboard(&schedule),
    })
}

/// The `--hold` value's name in the JSON report and the figure, from whether the request
/// shifts its ends.
fn hold_name(shift: bool) -> &'static str {
    if shift { "shift" } else { "replace" }
}

/// What `traj generate` will do, resolved from its arguments and the weights: the request
/// (its condition, sampler, guidance and hold), the requested ends' Lambert arc and the
/// evaluations per guess.
struct Plan {
    target: Target,
    request: Request,
    evaluations: u64,
}

/// Checks the arguments that need no weights (the date, the time of flight, the count, the
/// output folder, the threads); returns the date and the thread count.
fn check_args(args: &Args) -> Result<(CalendarDate, usize), CliError> {
    let date =
        CalendarDate::parse(&args.depart).map_err(|e| CliError::Usage(format!("--depart {:?}: {e}", args.depart)))?;
    let tof_days = args.tof_days;
    if !(tof_days.is_finite() && tof_days > 0.0) {
        return Err(CliError::Usage(format!("--tof-days must be positive, got {tof_days}")));
    }
    if args.count == 0 {
        return Err(CliError::Usage("--count must be at least 1".into()));
    }
    super::check_out_folder(&args.out.clone().unwrap_or_else(|| default_out(&args.depart, tof_days)))?;
    let threads = match args.threads {
        Some(0) => return Err(CliError::Usage("--threads must be at least 1".into())),
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    Ok((date, threads))
}

/// The sampler and the request for `args` with the weights `view`: the defaults (few-step
/// with the end shift when both ends are held, else the paper's Langevin with guidance), and
/// the combinations that are refused.
fn plan(args: &Args, date: CalendarDate, threads: usize, view: &WeightsView<'_>) -> Result<Plan, CliError> {
    let tof_days = args.tof_days;
    let h = *view.header();
    let tof_s = tof_days * DAY_S;
    if tof_s > h.scaling.t_max_s {
        return Err(CliError::Usage(format!(
            "--tof-days {tof_days}: beyond the model's time scale ({:.1} days), which its time row cannot represent",
            h.scaling.t_max_s / DAY_S
        )));
    }
    let depart_mjd2000 = date.to_mjd2000();
    let ends = match args.ends {
        EndsArg::Neither => Ends::Neither,
        EndsArg::Departure => Ends::Departure,
        EndsArg::Both => Ends::Both,
    };
    let target = Target::of(depart_mjd2000, tof_s).map_err(|e| CliError::Usage(format!("--depart/--tof-days: {e}")))?;
    let chosen = args
        .schedule
        .unwrap_or(if ends == Ends::Both && args.levels_every.is_none() {
            ScheduleArg::FewStep
        } else {
            ScheduleArg::Paper
        });
    let settings = sampler_settings(args, chosen, view)?;
    let few_step = chosen == ScheduleArg::FewStep && args.levels_every.is_none();
    if few_step && ends != Ends::Both {
        return Err(CliError::Usage(
            "--schedule few-step starts from the polar guess of both ends: use --ends both, or --schedule paper or onboard"
                .into(),
        ));
    }
    let hold = args
        .hold
        .unwrap_or(if few_step { HoldArg::Shift } else { HoldArg::Replace });
    if hold == HoldArg::Shift && !few_step {
        return Err(CliError::Usage(
            "--hold shift is for the few-step sampler (--schedule few-step): the Langevin schedules hold the ends with --hold replace and guidance".into(),
        ));
    }
    let guidance = args.guidance.unwrap_or(if few_step {
        0.0
    } else {
        traj_core::langevin::Known::DEFAULT_GUIDANCE
    });
    if !(guidance.is_finite() && guidance >= 0.0) {
        return Err(CliError::Usage(format!(
            "--guidance must be finite and at least 0, got {guidance}"
        )));
    }
    let kernels = if args.exact { Kernels::Exact } else { Kernels::Batched };
    let (sampler, start) = if few_step {
        (CoreSampler::Edm(EdmSettings::FROM_GUESS), crate::generate::Start::Polar)
    } else {
        (CoreSampler::Langevin(settings), crate::generate::Start::Noise)
    };
    let request = Request {
        condition: Condition {
            depart_mjd2000,
            tof_s,
            ends,
        },
        count: args.count,
        seed: args.seed,
        sampler,
        start,
        guidance,
        shift: hold == HoldArg::Shift,
        threads,
        kernels,
    };
    let evaluations = match sampler {
        CoreSampler::Edm(e) => e.inpainted_evaluations(guidance),
        _ => settings.inpainted_evaluations(h.schedule.levels, guidance),
    };
    Ok(Plan {
        target,
        request,
        evaluations,
    })
}

/// The report's `sampler` object.
fn sampler_json(plan: &Plan) -> Value {
    let r = &plan.request;
    let (hold, guidance, evaluations) = (hold_name(r.shift), r.guidance, plan.evaluations);
    match r.sampler {
        CoreSampler::Langevin(settings) => {
            json!({ "kind": "langevin", "level_every": settings.level_every, "steps_per_level": settings.steps_per_level,
                    "eps": settings.eps, "denoise": settings.denoise, "hold": hold, "guidance": guidance, "evaluations": evaluations })
        }
        _ => {
            json!({ "kind": "few-step", "start": "polar", "steps": EdmSettings::FROM_GUESS.steps, "sigma_max": EdmSettings::FROM_GUESS.sigma_max,
                     "hold": hold, "guidance": guidance, "evaluations": evaluations })
        }
    }
}

/// Runs `traj generate`; progress on stderr.
pub fn run(args: &Args) -> Result<Report, CliError> {
    let (date, threads) = check_args(args)?;
    let tof_days = args.tof_days;
    let (bytes, weights) = super::read_weights(
        args.weights.as_deref(),
        (traj_models::f32_bytes(), traj_models::F32_REPO_PATH),
    )?;
    let weights = PathBuf::from(weights);
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|source| CliError::Weights {
        file: weights.display().to_string(),
        source,
    })?;
    view.header()
        .family
        .expect(traj_core::family::Family::BallisticPlanar)
        .map_err(|e| CliError::Family {
            file: weights.display().to_string(),
            source: e,
        })?;
    let plan = plan(args, date, threads, &view)?;
    let Plan {
        target,
        request,
        evaluations,
    } = plan;
    let Condition {
        depart_mjd2000,
        tof_s,
        ends,
    } = request.condition;
    let (guidance, n) = (request.guidance, view.header().nodes as usize);
    eprintln!(
        "generating {} guesses for {} + {tof_days} d ({} ends held, transfer angle {:.1} deg) from {}: {evaluations} evaluations each, {threads} threads",
        args.count,
        args.depart,
        ends_name(ends),
        target.angle_deg,
        weights.display()
    );
    let every = (args.count / 10).max(1);
    let progress = |done: usize, count: usize, seconds: f64| {
        if done.is_multiple_of(every) || done == count {
            eprintln!("  {done}/{count} guesses, {seconds:.1} s");
        }
    };
    let drawn =
        generate::generate(&view, &request, &progress).map_err(|source| CliError::Generate { guess: None, source })?;
    let per = 5 * n;
    let checks: Vec<GuessCheck> = drawn
        .trajectories
        .chunks_exact(per)
        .enumerate()
        .map(|(j, g)| {
            generate::check(g, n, &target, tof_s).map_err(|source| CliError::Generate { guess: Some(j), source })
        })
        .collect::<Result<_, _>>()?;

    let out = args.out.clone().unwrap_or_else(|| default_out(&args.depart, tof_days));
    crate::interrupt::check()?;
    let group = atomic::Group::begin();
    std::fs::create_dir_all(&out).map_err(|source| CliError::Io {
        path: out.clone(),
        source,
    })?;
    let guesses_path = out.join("guesses.npy");
    npy::write_f64(&guesses_path, &[args.count, 5, n], &drawn.trajectories).map_err(|source| CliError::Npy {
        path: guesses_path.clone(),
        source,
    })?;

    let mut refined_data = None;
    let mut refined: Vec<Refined> = Vec::new();
    if args.refine {
        let mut data = drawn.trajectories.clone();
        let boundary = Boundary::Ephemeris { depart_mjd2000, tof_s };
        refined = refine_all(&mut data, n, boundary, &Settings::default(), threads, &|_, _| {})?;
        let path = out.join("refined.npy");
        npy::write_f64(&path, &[args.count, 5, n], &data).map_err(|source| CliError::Npy {
            path: path.clone(),
            source,
        })?;
        refined_data = Some((data, path));
    }

    let figure = if args.no_plot {
        None
    } else {
        let path = out.join("generate.png");
        let best = refined.iter().position(|r| r.converged);
        let highlight = refined_data
            .as_ref()
            .zip(best)
            .map(|((d, _), j)| &d[j * per..(j + 1) * per]);
        let model = weights
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let method = format!(
            "{} ends held ({}), w {guidance}, {evaluations} evaluations",
            ends_name(ends),
            hold_name(request.shift)
        );
        let labels = crate::figures::transfers::GuessLabels {
            model: &model,
            method: &method,
            depart: &args.depart,
            tof_days,
        };
        crate::figures::transfers::guesses(&path, &drawn.trajectories, highlight, n, &target, &labels)?;
        Some(path)
    };

    let summary = GuessSummary::of(&checks, &refined);
    // C3 and v-infinity of each converged refined transfer, against the ephemeris planets.
    let excess: Vec<Option<traj_core::metrics::ExcessSpeeds>> = refined
        .iter()
        .enumerate()
        .map(|(j, r)| {
            let (data, _) = refined_data.as_ref()?;
            r.converged.then_some(())?;
            let t = &data[j * per..(j + 1) * per];
            let v = |k: usize| traj_core::state::Vec2::new(t[3 * n + k], t[4 * n + k]);
            traj_core::metrics::excess_speeds(v(0), v(n - 1), depart_mjd2000, tof_s).ok()
        })
        .collect();
    let per_guess: Vec<Value> = checks
        .iter()
        .enumerate()
        .map(|(j, c)| {
            let mut v = json!(c);
            if let Some(r) = refined.get(j) {
                v["refined"] = json!({ "converged": r.converged, "iterations": r.iterations, "drn": r.drn,
                                       "lambert_dv_scaled": r.lambert_dv_scaled, "error": r.error });
                if let Some(Some(e)) = excess.get(j) {
                    v["refined"]["c3_km2_s2"] = json!(e.c3_km2_s2);
                    v["refined"]["v_inf_depart_km_s"] = json!(e.v_inf_depart_km_s);
                    v["refined"]["v_inf_arrive_km_s"] = json!(e.v_inf_arrive_km_s);
                }
            }
            v
        })
        .collect();
    // The transfer the figure highlights: the first converged one.
    let first_excess = excess.iter().flatten().next().copied();
    let json_path = out.join("generate.json");
    let report = json!({
        "depart": args.depart, "depart_mjd2000": depart_mjd2000, "tof_days": tof_days, "ends": ends_name(ends),
        "transfer_angle_deg": target.angle_deg, "count": args.count, "nodes": n, "weights": weights,
        "seed": args.seed, "sampler": sampler_json(&plan),
        "seconds": drawn.seconds, "threads": threads, "kernels": kernels_name(drawn.kernels), "isa": drawn.kernels.isa_name(), "summary": summary.to_json(),
        "guesses": guesses_path, "refined": refined_data.as_ref().map(|(_, p)| p), "figure": figure,
        "generate_json": json_path, "per_guess": per_guess,
        "refined_excess": excess.iter().map(|e| e.map(|e| json!({
            "c3_km2_s2": e.c3_km2_s2, "v_inf_depart_km_s": e.v_inf_depart_km_s, "v_inf_arrive_km_s": e.v_inf_arrive_km_s,
        }))).collect::<Vec<_>>(),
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

    let mut text = format!(
        "{} guesses for {} + {tof_days} d ({} ends held, {evaluations} evaluations each, {:.1} s)\n",
        args.count,
        args.depart,
        ends_name(ends),
        drawn.seconds
    );
    let f = |k: &str| summary.mean(k);
    text += &format!(
        "mean DRN {:.3e}, Earth miss {:.0} km, Mars miss {:.3e} km, dv vs the requested Lambert arc {:.3e} / {:.3e} (scaled)\n",
        f("drn"),
        f("earth_miss_km"),
        f("mars_miss_km"),
        f("target_dv1_scaled"),
        f("target_dv2_scaled")
    );
    if let Some(r) = &summary.refined {
        text += &format!(
            "refined: {}/{} converged, {:.2} iterations on average, {} on the Lambert arc (dv <= 1e-6)\n",
            r.converged, args.count, r.iterations_mean, r.on_lambert
        );
    }
    if let Some(e) = first_excess {
        text += &format!(
            "first converged transfer: C3 {:.3} km^2/s^2, v-infinity {:.3} km/s at departure, {:.3} km/s at arrival\n",
            e.c3_km2_s2, e.v_inf_depart_km_s, e.v_inf_arrive_km_s
        );
    }
    text += &format!("wrote {}, {}", guesses_path.display(), json_path.display());
    if let Some((_, p)) = &refined_data {
        text += &format!(", {}", p.display());
    }
    if let Some(p) = &figure {
        text += &format!(", {}", p.display());
    }
    let mut summary_json = report;
    if let Some(o) = summary_json.as_object_mut() {
        o.remove("per_guess");
    }
    Ok(Report {
        json: summary_json,
        text,
    })
}

fn default_out(depart: &str, tof_days: f64) -> PathBuf {
    PathBuf::from("runs/generate").join(format!("{depart}-{tof_days}d"))
}

/// The checks of every guess summarised: mean, spread and extremes of each, and the
/// refinement's totals when the guesses were refined.
struct GuessSummary {
    /// (check name, its summary), in the JSON's order.
    checks: Vec<(&'static str, Summary)>,
    refined: Option<RefinedTotals>,
}

/// How the refinements of the guesses ended.
struct RefinedTotals {
    converged: usize,
    guesses: usize,
    /// Mean Newton iterations of the converged ones (NaN when none converged).
    iterations_mean: f64,
    iterations_max: Option<f64>,
    /// Converged ones within 1e-6 (scaled) of the Lambert arc's velocities.
    on_lambert: usize,
}

/// A check's name in the JSON and how to read it from a [`GuessCheck`].
type CheckField = (&'static str, fn(&GuessCheck) -> f64);

/// The checks summarised, in the JSON's order.
const CHECK_FIELDS: [CheckField; 8] = [
    ("earth_miss_km", |c| c.earth_miss_km),
    ("mars_miss_km", |c| c.mars_miss_km),
    ("tof_error_s", |c| c.tof_error_s),
    ("drn", |c| c.drn),
    ("dv1_scaled", |c| c.dv1_scaled),
    ("dv2_scaled", |c| c.dv2_scaled),
    ("target_dv1_scaled", |c| c.target_dv1_scaled),
    ("target_dv2_scaled", |c| c.target_dv2_scaled),
];

impl GuessSummary {
    fn of(checks: &[GuessCheck], refined: &[Refined]) -> GuessSummary {
        let checks = CHECK_FIELDS
            .iter()
            .map(|&(name, f)| (name, Summary::of(&checks.iter().map(f).collect::<Vec<f64>>())))
            .collect();
        let refined = (!refined.is_empty()).then(|| {
            let conv: Vec<&Refined> = refined.iter().filter(|r| r.converged).collect();
            let iters: Vec<f64> = conv.iter().map(|r| f64::from(r.iterations)).collect();
            RefinedTotals {
                converged: conv.len(),
                guesses: refined.len(),
                iterations_mean: Summary::of(&iters).mean,
                iterations_max: iters
                    .iter()
                    .copied()
                    .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v)))),
                on_lambert: conv
                    .iter()
                    .filter(|r| r.lambert_dv_scaled.is_some_and(|d| d <= 1e-6))
                    .count(),
            }
        });
        GuessSummary { checks, refined }
    }

    /// The mean of the check `name` (NaN if there is no such check).
    fn mean(&self, name: &str) -> f64 {
        self.checks
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(f64::NAN, |(_, s)| s.mean)
    }

    fn to_json(&self) -> Value {
        let mut out: serde_json::Map<String, Value> = self
            .checks
            .iter()
            .map(|(name, s)| {
                (
                    (*name).to_owned(),
                    json!({ "mean": s.mean, "std": s.std, "min": s.min, "max": s.max }),
                )
            })
            .collect();
        if let Some(r) = &self.refined {
            out.insert(
                "refined".into(),
                json!({
                    "converged": r.converged, "converged_fraction": r.converged as f64 / r.guesses as f64,
                    "iterations_mean": r.iterations_mean, "iterations_max": r.iterations_max,
                    "lambert_agree_1e-6": r.on_lambert,
                }),
            );
        }
        Value::Object(out)
    }
}

/// The JSON name of the network code that ran.
pub(crate) fn kernels_name(k: Kernels) -> &'static str {
    match k {
        Kernels::Batched => "batched",
        Kernels::Exact => "exact",
    }
}
