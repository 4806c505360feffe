//! Conditioned guesses over a grid of (departure date, time of flight) pairs, inside the
//! dataset's 2005 window and outside it (the 2007 and 2009 windows, where Mars stands
//! elsewhere), for several inpainting modes and samplers of the shipped model (annealed
//! Langevin, the few-step sampler from noise or from the polar guess): the endpoint misses,
//! DRN, dv against the requested Lambert arc, how often the corrector then converges to that
//! Lambert arc, in how many iterations, and the guesses' rms distance to the converged transfer. Prints a markdown table and writes
//! `runs/conditioning-grid/grid.json`.
//!
//! ```text
//! cargo run --release -p traj-host --example conditioning_grid [-- --per-pair 3 --threads 2 --modes 0,1 --years 2005 --out grid.json]
//! cargo run --release -p traj-host --example conditioning_grid -- --plot-only runs/conditioning-grid/a.json,runs/conditioning-grid/b.json
//! ```
//!
//! Dates are the 15th of each month (2005) or of every other month (2007, 2009), times of
//! flight 135, 175, 215 and 255 days (odd, so none is a dataset time of flight); pairs whose
//! prograde transfer angle lies in [175, 185] deg are skipped, as in the dataset.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::corrector::{Boundary, Settings};
use traj_core::edm::EdmSettings;
use traj_core::langevin::{Known, SamplerSettings};
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;
use traj_host::evaluate::PAPER_BAR;
use traj_host::generate::Start;
use traj_host::generate::{self, GuessCheck, Request, Target};
use traj_host::refine::refine_all;
use traj_host::sample::core_engine::CoreSampler;

struct Mode {
    name: &'static str,
    ends: Ends,
    guidance: f32,
    sampler: Sampler,
    /// Hold the ends by shifting the path (`traj_core::conditioning::EndShift`).
    shift: bool,
}

enum Sampler {
    /// Every k-th level, T steps (`SamplerSettings::subsampled`; (1, 5) is the paper's).
    Langevin(u32, u32),
    /// The few-step sampler (`traj_core::edm`) from noise or from the polar guess.
    Edm(EdmSettings, Start),
    /// No sampling: the polar-interpolation baseline of the requested ends.
    Polar,
}

impl Mode {
    fn sampler(&self, schedule: &traj_core::weights::Schedule) -> CoreSampler {
        match self.sampler {
            Sampler::Langevin(k, t) => CoreSampler::Langevin(SamplerSettings::subsampled(schedule, k, t)),
            Sampler::Edm(e, _) => CoreSampler::Edm(e),
            Sampler::Polar => unreachable!("the baseline does not sample"),
        }
    }

    fn start(&self) -> Start {
        match self.sampler {
            Sampler::Edm(_, start) => start,
            _ => Start::Noise,
        }
    }
}

const W: f32 = Known::DEFAULT_GUIDANCE;
/// The guidance weight of the guided few-step modes: the best of 0.5-32 on this sampler.
const W_FEW: f32 = 8.0;
const FROM_GUESS: Sampler = Sampler::Edm(EdmSettings::FROM_GUESS, Start::Polar);
/// `EdmSettings::FROM_GUESS`'s updates from sigma 5, from noise.
const FROM_NOISE: Sampler = Sampler::Edm(
    EdmSettings {
        sigma_max: 5.0,
        ..EdmSettings::FROM_GUESS
    },
    Start::Noise,
);
/// `EdmSettings::FROM_GUESS` with 80 levels (160 evaluations with guidance).
const FROM_GUESS_80: Sampler = Sampler::Edm(
    EdmSettings {
        steps: 80,
        ..EdmSettings::FROM_GUESS
    },
    Start::Polar,
);
/// `EdmSettings::FROM_GUESS` stepped with Heun over `steps` levels (the phases of
/// `EdmSettings::FEW_STEP`).
const fn from_guess_heun(steps: u32) -> Sampler {
    Sampler::Edm(
        EdmSettings {
            steps,
            high: EdmSettings::FEW_STEP.high,
            low: EdmSettings::FEW_STEP.low,
            ..EdmSettings::FROM_GUESS
        },
        Start::Polar,
    )
}

/// The modes, selectable by index with `--modes 0,4`.
const MODES: [Mode; 20] = [
    Mode {
        name: "both ends, guided (w 32), paper schedule",
        ends: Ends::Both,
        guidance: W,
        sampler: Sampler::Langevin(1, 5),
        shift: false,
    },
    Mode {
        name: "both ends, replacement only (w 0), paper schedule",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: Sampler::Langevin(1, 5),
        shift: false,
    },
    Mode {
        name: "departure only, guided (w 32), paper schedule",
        ends: Ends::Departure,
        guidance: W,
        sampler: Sampler::Langevin(1, 5),
        shift: false,
    },
    Mode {
        name: "both ends, guided (w 32), onboard schedule (every 10th level, T 1)",
        ends: Ends::Both,
        guidance: W,
        sampler: Sampler::Langevin(10, 1),
        shift: false,
    },
    Mode {
        name: "both ends, guided (w 32), every 26th level, T 5",
        ends: Ends::Both,
        guidance: W,
        sampler: Sampler::Langevin(26, 5),
        shift: false,
    },
    Mode {
        name: "both ends, guided (w 32), every 4th level, T 5",
        ends: Ends::Both,
        guidance: W,
        sampler: Sampler::Langevin(4, 5),
        shift: false,
    },
    Mode {
        name: "baseline: polar interpolation (no network)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: Sampler::Polar,
        shift: false,
    },
    Mode {
        name: "few-step from the polar guess, guided (w 8)",
        ends: Ends::Both,
        guidance: W_FEW,
        sampler: FROM_GUESS,
        shift: false,
    },
    Mode {
        name: "few-step from the polar guess, guided (w 4)",
        ends: Ends::Both,
        guidance: 4.0,
        sampler: FROM_GUESS,
        shift: false,
    },
    Mode {
        name: "few-step from the polar guess, guided (w 16)",
        ends: Ends::Both,
        guidance: 16.0,
        sampler: FROM_GUESS,
        shift: false,
    },
    Mode {
        name: "few-step from the polar guess, replacement only (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: FROM_GUESS,
        shift: false,
    },
    Mode {
        name: "few-step Heun (10 levels) from the polar guess, guided (w 4)",
        ends: Ends::Both,
        guidance: 4.0,
        sampler: from_guess_heun(10),
        shift: false,
    },
    Mode {
        name: "few-step from noise (sigma 5), guided (w 8)",
        ends: Ends::Both,
        guidance: W_FEW,
        sampler: FROM_NOISE,
        shift: false,
    },
    Mode {
        name: "80 levels from the polar guess, guided (w 8)",
        ends: Ends::Both,
        guidance: W_FEW,
        sampler: FROM_GUESS_80,
        shift: false,
    },
    Mode {
        name: "few-step from the polar guess, end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: FROM_GUESS,
        shift: true,
    },
    Mode {
        name: "40 levels from the polar guess, end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: Sampler::Edm(
            EdmSettings {
                steps: 40,
                ..EdmSettings::FROM_GUESS
            },
            Start::Polar,
        ),
        shift: true,
    },
    Mode {
        name: "few-step Heun (20 levels) from the polar guess, end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: from_guess_heun(20),
        shift: true,
    },
    Mode {
        name: "10 levels from the polar guess, end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: Sampler::Edm(
            EdmSettings {
                steps: 10,
                ..EdmSettings::FROM_GUESS
            },
            Start::Polar,
        ),
        shift: true,
    },
    Mode {
        name: "few-step from noise (sigma 1), end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: Sampler::Edm(
            EdmSettings {
                sigma_max: 1.0,
                ..EdmSettings::FROM_GUESS
            },
            Start::Noise,
        ),
        shift: true,
    },
    Mode {
        name: "few-step from noise (sigma 5), end shift (w 0)",
        ends: Ends::Both,
        guidance: 0.0,
        sampler: FROM_NOISE,
        shift: true,
    },
];

#[derive(Default)]
struct Tally {
    checks: Vec<GuessCheck>,
    converged: usize,
    on_lambert: usize,
    iterations: Vec<f64>,
    distance_km: Vec<f64>,
    evaluations: u64,
    seconds: f64,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n.max(1) as f64
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str, default: usize| -> usize {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    if let Some(file) = args
        .iter()
        .position(|a| a == "--plot-only")
        .and_then(|i| args.get(i + 1))
    {
        // The figure from the rows of one or more runs' JSON files (comma-separated), without
        // sampling again.
        let mut rows = Vec::new();
        for file in file.split(',') {
            let text = std::fs::read_to_string(file).map_err(|e| format!("{file}: {e}"))?;
            let report: Value = serde_json::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
            rows.extend(
                report["rows"]
                    .as_array()
                    .ok_or(format!("{file}: no rows"))?
                    .iter()
                    .cloned(),
            );
        }
        return figure(&rows);
    }
    let per_pair = flag("--per-pair", 3);
    let modes: Vec<usize> = args
        .iter()
        .position(|a| a == "--modes")
        .and_then(|i| args.get(i + 1))
        .map(|v| {
            v.split(',')
                .filter_map(|m| m.parse().ok())
                .filter(|&m| m < MODES.len())
                .collect()
        })
        .unwrap_or_else(|| (0..MODES.len()).collect());
    let out_name = args
        .iter()
        .position(|a| a == "--out")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "grid.json".into());
    let threads = flag("--threads", std::thread::available_parallelism().map_or(1, |n| n.get()));
    let weights = PathBuf::from(traj_models::F32_TRAJW);
    let raw = std::fs::read(&weights).map_err(|e| format!("{}: {e}", weights.display()))?;
    let bytes = traj_export::flat::AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|e| e.to_string())?;
    let h = *view.header();
    let n = h.nodes as usize;

    let regions: [(&str, i32, &[u8]); 3] = [
        (
            "2005 (inside the dataset window)",
            2005,
            &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
        ),
        ("2007 (outside)", 2007, &[1, 3, 5, 7, 9, 11]),
        ("2009 (outside)", 2009, &[1, 3, 5, 7, 9, 11]),
    ];
    let tofs_days = [135.0, 175.0, 215.0, 255.0];
    let mut rows = Vec::new();
    let mut table = String::from(
        "| region | mode | pairs | guesses | evaluations | Earth miss km | Mars miss km | DRN | dv1 / dv2 vs Lambert (scaled) | refined converged | on the Lambert arc | iterations | distance to the converged transfer (km, rms) |\n| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    // `--years 2005,2007` keeps those regions only (all three by default).
    let years: Option<Vec<i32>> = args
        .iter()
        .position(|a| a == "--years")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.split(',').filter_map(|y| y.parse().ok()).collect());
    for (region, year, months) in regions {
        if years.as_ref().is_some_and(|y| !y.contains(&year)) {
            continue;
        }
        let mut pairs = Vec::new();
        let mut skipped = 0;
        for &m in months {
            let depart = CalendarDate::ymd(year, m, 15)
                .map_err(|e| format!("{e:?}"))?
                .to_mjd2000();
            for tof in tofs_days {
                let target = Target::of(depart, tof * DAY_S).map_err(|e| e.to_string())?;
                if (175.0..=185.0).contains(&target.angle_deg) {
                    skipped += 1;
                } else {
                    pairs.push((depart, tof, target));
                }
            }
        }
        for mode in modes.iter().map(|&m| &MODES[m]) {
            let mut t = Tally::default();
            for (p, (depart, tof, target)) in pairs.iter().enumerate() {
                let tof_s = tof * DAY_S;
                let boundary = Boundary::Ephemeris {
                    depart_mjd2000: *depart,
                    tof_s,
                };
                let trajectories = if matches!(mode.sampler, Sampler::Polar) {
                    let ends =
                        traj_host::refine::Ends::of(&vec![0.0; 5 * n], n, boundary).map_err(|e| e.to_string())?;
                    traj_host::refine::polar(&ends)
                } else {
                    let request = Request {
                        condition: Condition {
                            depart_mjd2000: *depart,
                            tof_s,
                            ends: mode.ends,
                        },
                        count: per_pair,
                        seed: 1000 + p as u64,
                        sampler: mode.sampler(&h.schedule),
                        start: mode.start(),
                        guidance: mode.guidance,
                        shift: mode.shift,
                        threads,
                        kernels: traj_host::sample::core_engine::Kernels::Exact,
                    };
                    let drawn = generate::generate(&view, &request, &|_, _, _| {}).map_err(|e| e.to_string())?;
                    t.evaluations = drawn.evaluations;
                    t.seconds += drawn.seconds;
                    drawn.trajectories
                };
                for g in trajectories.chunks_exact(5 * n) {
                    t.checks
                        .push(generate::check(g, n, target, tof_s).map_err(|e| e.to_string())?);
                }
                let mut data = trajectories.clone();
                let refined = refine_all(&mut data, n, boundary, &Settings::default(), threads, &|_, _| {})
                    .expect("not interrupted");
                for (j, r) in refined.iter().enumerate() {
                    if r.converged {
                        let (g, c) = (
                            &trajectories[j * 5 * n..(j + 1) * 5 * n],
                            &data[j * 5 * n..(j + 1) * 5 * n],
                        );
                        let d2: f64 = (0..n)
                            .map(|k| (g[n + k] - c[n + k]).powi(2) + (g[2 * n + k] - c[2 * n + k]).powi(2))
                            .sum();
                        t.distance_km.push((d2 / n as f64).sqrt());
                        t.converged += 1;
                        t.iterations.push(f64::from(r.iterations));
                        if r.lambert_dv_scaled.is_some_and(|d| d <= 1e-6) {
                            t.on_lambert += 1;
                        }
                    }
                }
            }
            let g = t.checks.len();
            let c = &t.checks;
            let row = json!({
                "region": region, "mode": mode.name, "pairs": pairs.len(), "skipped_pairs": skipped, "guesses": g,
                "evaluations_per_guess": t.evaluations, "sampling_seconds": t.seconds,
                "earth_miss_km_mean": mean(c.iter().map(|x| x.earth_miss_km)),
                "mars_miss_km_mean": mean(c.iter().map(|x| x.mars_miss_km)),
                "drn_mean": mean(c.iter().map(|x| x.drn)),
                "target_dv1_scaled_mean": mean(c.iter().map(|x| x.target_dv1_scaled)),
                "target_dv2_scaled_mean": mean(c.iter().map(|x| x.target_dv2_scaled)),
                "converged_fraction": t.converged as f64 / g.max(1) as f64,
                "lambert_fraction": t.on_lambert as f64 / g.max(1) as f64,
                "iterations_mean": mean(t.iterations.iter().copied()),
                "distance_to_converged_km_rms": mean(t.distance_km.iter().copied()),
            });
            let f = |k: &str| row[k].as_f64().unwrap_or(f64::NAN);
            let line = format!(
                "| {region} | {} | {} | {g} | {} | {:.0} | {:.3e} | {:.2e} | {:.2e} / {:.2e} | {:.1} % | {:.1} % | {:.2} | {:.3e} |\n",
                mode.name,
                pairs.len(),
                t.evaluations,
                f("earth_miss_km_mean"),
                f("mars_miss_km_mean"),
                f("drn_mean"),
                f("target_dv1_scaled_mean"),
                f("target_dv2_scaled_mean"),
                100.0 * f("converged_fraction"),
                100.0 * f("lambert_fraction"),
                f("iterations_mean"),
                f("distance_to_converged_km_rms"),
            );
            eprint!("{line}");
            table += &line;
            rows.push(row);
        }
    }
    println!("{table}");
    figure(&rows).map_err(|e| format!("figure: {e}"))?;
    let out = Path::new("runs/conditioning-grid");
    std::fs::create_dir_all(out).map_err(|e| e.to_string())?;
    let report: Value = json!({ "weights": weights, "per_pair": per_pair, "threads": threads, "tofs_days": tofs_days, "rows": rows, "table_md": table });
    let path = out.join(out_name);
    traj_host::atomic::write_atomic(&path, &serde_json::to_vec_pretty(&report).map_err(|e| e.to_string())?)
        .map_err(|e| e.to_string())?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// `docs/conditioning-vs-evaluations.png`: mean DRN of the guesses against evaluations per
/// guess inside the 2005 window, one series per sampler family, the polar guess as the
/// no-network line (drawn across the evaluation range). Needs the polar mode in the run.
fn figure(rows: &[Value]) -> Result<(), String> {
    use traj_host::plot::{self, PALETTE};
    let inside: Vec<&Value> = rows
        .iter()
        .filter(|r| r["region"].as_str().is_some_and(|s| s.starts_with("2005")))
        .collect();
    let point = |r: &Value| {
        (
            r["evaluations_per_guess"].as_f64().unwrap_or(f64::NAN),
            r["drn_mean"].as_f64().unwrap_or(f64::NAN),
        )
    };
    let family = |name: &str| {
        if name.starts_with("baseline") {
            "polar interpolation (no network)"
        } else if name.contains("end shift") && name.contains("noise") {
            "few-step from noise, end shift"
        } else if name.contains("end shift") {
            "few-step from the polar guess, end shift"
        } else if name.contains("polar guess") || name.contains("80 levels") {
            "few-step from the polar guess, guided"
        } else if name.contains("few-step") {
            "few-step from noise, guided"
        } else {
            "guided Langevin"
        }
    };
    let mut series: Vec<plot::Series<'_>> = Vec::new();
    let (lo, hi) = inside
        .iter()
        .map(|r| point(r).0)
        .filter(|e| *e > 0.0)
        .fold((f64::INFINITY, 0f64), |(a, b), e| (a.min(e), b.max(e)));
    for r in &inside {
        let name = r["mode"].as_str().unwrap_or("");
        let f = family(name);
        let pts = if f.starts_with("polar") {
            let y = point(r).1;
            vec![(lo, y), (hi, y)]
        } else {
            vec![point(r)]
        };
        match series.iter_mut().find(|s| s.0 == f) {
            Some(s) => s.2.extend(pts),
            None => {
                let color = PALETTE[series.len() % PALETTE.len()];
                series.push((f, color, pts));
            }
        }
    }
    for s in &mut series {
        s.2.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    if series.is_empty() {
        return Ok(());
    }
    series.push((
        "the paper's bar (unconditioned)",
        plot::RGBColor(0, 0, 0),
        vec![(lo, PAPER_BAR.mean_drn), (hi, PAPER_BAR.mean_drn)],
    ));
    let png = Path::new("docs/conditioning-vs-evaluations.png");
    let title = format!(
        "{}: mean DRN of guesses for a date (2005 window, both ends held) against evaluations",
        traj_models::NAME
    );
    plot::draw_log_log_series(
        png,
        &title,
        "score evaluations per guess",
        "mean DRN",
        &series,
        (1100, 750),
    )
    .map_err(|e| e.to_string())?;
    eprintln!("wrote {}", png.display());
    Ok(())
}
