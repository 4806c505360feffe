//! Sample quality against score evaluations for the shipped model, in one run: annealed
//! Langevin on the paper's schedule and on subsampled ones (eps scaled by the work removed,
//! `SamplerSettings::subsampled`), the deterministic probability-flow ODE (Euler and Heun)
//! at several budgets, and the few-step sampler (`traj_core::edm`) at 10-39 evaluations. For each: mean DRN, the mean scaled 1-D Wasserstein distance per row to
//! the held-out 10 % (`traj evaluate`'s, from `runs/dataset-64`), mean Earth and Mars misses,
//! and the corrector's
//! convergence rate and iterations from those guesses (boundary (a), node times made uniform
//! as `traj refine` does). Writes `docs/quality-vs-evaluations.png` and
//! `runs/quality-vs-evaluations.json`, prints a markdown table.
//!
//! ```text
//! cargo run --release -p traj-host --example quality_vs_evaluations [-- --count 200]
//! cargo run --release -p traj-host --example quality_vs_evaluations -- --plot-only   # the figure from the JSON
//! ```

use std::path::{Path, PathBuf};

use serde_json::json;
use traj_core::corrector::{Boundary, Settings};
use traj_core::edm::{EdmSettings, NoiseLevel, Phase, Step};
use traj_core::langevin::{OdeMethod, SamplerSettings};
use traj_core::metrics::{self, DATASET_DEPARTURE_WINDOW_MJD2000, Propagator, TrajectoryView};
use traj_core::weights::WeightsView;
use traj_host::evaluate::PAPER_BAR;
use traj_host::plot::{self, PALETTE};
use traj_host::refine::refine_all;
use traj_host::sample::core_engine::{CoreSampler, Kernels, sample_core_with};

/// The figure's series of a few-step setting (with the nominal level it is an ODE: the ODE
/// Heun series).
fn few_step_family(e: &EdmSettings) -> &'static str {
    match (e.level, e.high.step) {
        (NoiseLevel::Nominal, _) => "ODE Heun",
        (_, Step::Heun) => "few-step Heun (measured level)",
        (_, Step::Euler) => "few-step Euler (measured level)",
    }
}

/// Draws the figure: one series per family, points in order of evaluations, and the paper's
/// bar as a horizontal line.
fn draw(root: &Path, count: u64, points: &[(String, f64, f64)]) -> Result<(), String> {
    let mut series: Vec<plot::Series<'_>> = Vec::new();
    for (family, evals, drn) in points {
        match series.iter_mut().find(|s| s.0 == family.as_str()) {
            Some(s) => s.2.push((*evals, *drn)),
            None => {
                let color = PALETTE[series.len() % PALETTE.len()];
                series.push((family.as_str(), color, vec![(*evals, *drn)]));
            }
        }
    }
    for s in &mut series {
        s.2.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, 0f64), |(a, b), p| (a.min(p.1), b.max(p.1)));
    series.push((
        "the paper's bar (mean DRN 2.83e-3, ngf 32, 1,301 evaluations)",
        plot::RGBColor(0, 0, 0),
        vec![(lo, PAPER_BAR.mean_drn), (hi, PAPER_BAR.mean_drn)],
    ));
    let png = root.join("docs/quality-vs-evaluations.png");
    let title = format!(
        "{}: mean DRN of {count} samples against score evaluations",
        traj_models::NAME
    );
    plot::draw_log_log_series(
        &png,
        &title,
        "score evaluations per sample",
        "mean DRN",
        &series,
        (1100, 750),
    )
    .map_err(|e| e.to_string())?;
    eprintln!("wrote {}", png.display());
    Ok(())
}

/// `--plot-only`: the figure from `runs/quality-vs-evaluations.json` (a run's rows), without
/// sampling again.
fn plot_only(root: &Path) -> Result<(), String> {
    let path = root.join("runs/quality-vs-evaluations.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let few: Vec<(String, EdmSettings)> = few_step();
    let points: Vec<(String, f64, f64)> = report["rows"]
        .as_array()
        .ok_or("no rows")?
        .iter()
        .map(|r| {
            let name = r["sampler"].as_str().unwrap_or("");
            let family = few.iter().find(|(n, _)| n == name).map_or_else(
                || r["family"].as_str().unwrap_or("").to_string(),
                |(_, e)| few_step_family(e).to_string(),
            );
            (
                family,
                r["evaluations"].as_f64().unwrap_or(f64::NAN),
                r["drn_mean"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect();
    draw(root, report["count"].as_u64().unwrap_or(0), &points)
}

/// The few-step sampler at 10 to 39 evaluations: the default (`EdmSettings::FEW_STEP`), Euler
/// variants with more churn, and the same path stepped with the nominal level (the ODE).
fn few_step() -> Vec<(String, EdmSettings)> {
    let d = EdmSettings::FEW_STEP;
    let euler = |steps: u32, sigma_max: f64, churn: f64| EdmSettings {
        steps,
        sigma_max,
        high: Phase {
            step: Step::Euler,
            churn,
        },
        low: Phase {
            step: Step::Euler,
            churn: 0.0,
        },
        ..d
    };
    vec![
        ("few-step default: Heun, 20 levels, churn 0.6".into(), d),
        (
            "few-step Heun, 10 levels, churn 0.6".into(),
            EdmSettings { steps: 10, ..d },
        ),
        ("few-step Euler, 39 levels, churn 1.0".into(), euler(39, 5.0, 1.0)),
        ("few-step Euler, 20 levels, churn 0.6".into(), euler(20, 5.0, 0.6)),
        (
            "few-step Euler, 10 levels from sigma 3, churn 0.7".into(),
            euler(10, 3.0, 0.7),
        ),
        (
            "same path, nominal level, no churn (ODE)".into(),
            EdmSettings {
                level: NoiseLevel::Nominal,
                high: Phase {
                    step: Step::Heun,
                    churn: 0.0,
                },
                ..d
            },
        ),
    ]
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let count = args
        .iter()
        .position(|a| a == "--count")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(200usize);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let weights = PathBuf::from(traj_models::F32_TRAJW);
    let raw = std::fs::read(&weights).map_err(|e| format!("{}: {e}", weights.display()))?;
    let bytes = traj_export::flat::AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|e| e.to_string())?;
    let schedule = view.header().schedule;
    let dataset = root.join("runs/dataset-64");
    let reference = traj_host::evaluate::Reference::load(&dataset).map_err(|e| {
        format!(
            "{}: {e} (make it with `traj dataset --nodes 64 --out runs/dataset-64`)",
            dataset.display()
        )
    })?;

    let langevin = |k: u32, t: u32| CoreSampler::Langevin(SamplerSettings::subsampled(&schedule, k, t));
    let runs: Vec<(&str, String, CoreSampler)> = [(1, 5), (4, 5), (10, 5), (26, 5), (52, 5)]
        .into_iter()
        .map(|(k, t)| ("Langevin, T = 5", format!("every {k}, T 5"), langevin(k, t)))
        .chain(
            [(10, 1), (26, 2), (26, 1)]
                .into_iter()
                .map(|(k, t)| ("Langevin, T = 1-2", format!("every {k}, T {t}"), langevin(k, t))),
        )
        .chain([1, 5, 26].into_iter().map(|k| {
            (
                "ODE Euler",
                format!("ODE Euler, every {k}"),
                CoreSampler::Ode {
                    level_every: k,
                    method: OdeMethod::Euler,
                },
            )
        }))
        .chain([2, 10, 26].into_iter().map(|k| {
            (
                "ODE Heun",
                format!("ODE Heun, every {k}"),
                CoreSampler::Ode {
                    level_every: k,
                    method: OdeMethod::Heun,
                },
            )
        }))
        .chain(
            few_step()
                .into_iter()
                .map(|(name, e)| (few_step_family(&e), name, CoreSampler::Edm(e))),
        )
        .collect();
    if args.iter().any(|a| a == "--plot-only") {
        return plot_only(&root);
    }

    let mut table = String::from(
        "| sampler | evaluations | mean DRN | scaled dv1 / dv2 | Wasserstein (scaled) | Earth / Mars miss (km) | corrector converged | iterations |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    let mut rows = Vec::new();
    let mut points: Vec<(String, f64, f64)> = Vec::new();
    for (family, name, sampler) in &runs {
        let drawn = sample_core_with(
            &view,
            sampler,
            None,
            None,
            7,
            count,
            threads,
            Kernels::Batched,
            &|_, _, _| {},
        );
        let (evals, drn, dv, wasserstein, earth, mars, conv, iters) = match drawn {
            Ok(d) => {
                let n = d.nodes;
                let ev = traj_host::evaluate::evaluate(&d.trajectories, &reference, &Default::default());
                let wasserstein = ev.wasserstein.mean_scaled.unwrap_or(f64::NAN);
                let dv = |k: &str| ev.summary.get(k).map_or(f64::NAN, |s| s.mean);
                let dv = (dv("dv1_scaled"), dv("dv2_scaled"));
                let (mut drns, mut misses) = (Vec::new(), Vec::new());
                for t in d.trajectories.chunks_exact(5 * n) {
                    let v = TrajectoryView::new(t, n).map_err(|e| format!("{e:?}"))?;
                    drns.push(metrics::drn(&v, &Propagator::Kepler).unwrap_or(f64::NAN));
                    if let Ok(m) = metrics::endpoint_miss(&v, DATASET_DEPARTURE_WINDOW_MJD2000) {
                        misses.push((m.earth_miss_km, m.mars_miss_km));
                    }
                }
                let mut guesses = d.trajectories.clone();
                for g in guesses.chunks_exact_mut(5 * n) {
                    traj_core::corrector::uniform_node_times(g, n);
                }
                let refined = refine_all(
                    &mut guesses,
                    n,
                    Boundary::KeepEndpoints,
                    &Settings::default(),
                    threads,
                    &|_, _| {},
                )
                .expect("not interrupted");
                let conv: Vec<f64> = refined
                    .iter()
                    .filter(|r| r.converged)
                    .map(|r| f64::from(r.iterations))
                    .collect();
                let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
                (
                    d.evaluations,
                    mean(&drns),
                    dv,
                    wasserstein,
                    mean(&misses.iter().map(|m| m.0).collect::<Vec<_>>()),
                    mean(&misses.iter().map(|m| m.1).collect::<Vec<_>>()),
                    conv.len() as f64 / count as f64,
                    mean(&conv),
                )
            }
            Err(e) => {
                eprintln!("{name}: {e}");
                (
                    sampler.evaluations(schedule.levels),
                    f64::NAN,
                    (f64::NAN, f64::NAN),
                    f64::NAN,
                    f64::NAN,
                    f64::NAN,
                    0.0,
                    f64::NAN,
                )
            }
        };
        let line = format!(
            "| {name} | {evals} | {drn:.2e} | {:.2e} / {:.2e} | {wasserstein:.2e} | {earth:.2e} / {mars:.2e} | {:.1} % | {iters:.2} |\n",
            dv.0,
            dv.1,
            100.0 * conv
        );
        eprint!("{line}");
        table += &line;
        rows.push(json!({ "sampler": name, "family": family, "evaluations": evals, "drn_mean": drn, "dv1_scaled_mean": dv.0, "dv2_scaled_mean": dv.1, "wasserstein_scaled_mean": wasserstein, "earth_miss_km_mean": earth,
                          "mars_miss_km_mean": mars, "converged_fraction": conv, "iterations_mean": iters }));
        points.push((family.to_string(), evals as f64, drn));
    }
    println!("{table}");
    draw(&root, count as u64, &points)?;
    let json_path = root.join("runs/quality-vs-evaluations.json");
    std::fs::create_dir_all(root.join("runs")).map_err(|e| e.to_string())?;
    let report = json!({ "count": count, "seed": 7, "threads": threads, "rows": rows, "table_md": table });
    traj_host::atomic::write_atomic(
        &json_path,
        &serde_json::to_vec_pretty(&report).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    eprintln!("wrote {}", json_path.display());
    Ok(())
}
