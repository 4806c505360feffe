//! `traj low-thrust benchmark`: held-out requests solved from random restarts and from the
//! nearest training transfers' costates, with the same solver and checks
//! ([`crate::low_thrust::benchmark`]).

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::json;

use super::generate::{SamplerArgs, load_model};
use super::{CliError, Report};
use crate::atomic;
use crate::low_thrust::benchmark::{self, NeighbourIndex, Outcome, Request, Summary};
use crate::low_thrust::dataset::{self, DatasetError};
use crate::low_thrust::model;

/// Arguments of `traj low-thrust benchmark`.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
Draws --requests departure dates and times of flight uniformly over the dataset's window, off
its daily / 2.5-day grid, and finds the best solution known for each with --best-of random
starts (pykep's draw, full smoothing continuation). Each feasible request (one where any search
found a solution) is then solved from --guesses guesses of each method: random restarts, and
the nearest training transfers' costates (solved with the continuation from eps 0.1),
and with --weights a model of the low-thrust family (its guesses sampled with --sampler and
solved as the neighbours' are; the sampling counts in its seconds).

Files in --out: requests.csv (per request: the best known mass, and per method the converged
guesses, the best mass and the seconds) and summary.json (per method: requests solved,
median converged fraction, best within 0.1 kg of the best known, seconds per solved request,
and the ratio to random restarts).")]
pub struct Args {
    /// The dataset folder (`traj low-thrust dataset --out DIR`).
    #[arg(long, default_value = "runs/low-thrust-dataset")]
    pub dataset: PathBuf,
    /// Requests to draw (the feasible ones are measured).
    #[arg(long, default_value_t = 480)]
    pub requests: usize,
    /// Guesses per request and method.
    #[arg(long, default_value_t = 8)]
    pub guesses: u32,
    /// Random starts of the best-known search per request.
    #[arg(long, default_value_t = 60)]
    pub best_of: u32,
    /// Seed of the requests and of the random starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (requests are shared between them), 1..=256.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Output folder.
    #[arg(long, default_value = "runs/low-thrust-benchmark")]
    pub out: PathBuf,
    /// A model of the low-thrust family to measure beside the baselines (a flat weight file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// How the model's guesses are sampled.
    #[command(flatten)]
    pub sampler: SamplerArgs,
}

/// The per-request results.
#[derive(Clone, Copy, Debug, Default)]
struct Row {
    request: Option<Request>,
    best_of_random_kg: Option<f64>,
    random: Outcome,
    neighbour: Outcome,
    model: Option<Outcome>,
}

fn summary_json(s: &Summary, baseline: &Summary) -> serde_json::Value {
    json!({
        "requests": s.requests,
        "solved": s.solved,
        "solved_fraction": s.solved as f64 / s.requests.max(1) as f64,
        "median_converged_fraction": s.median_converged_fraction,
        "within_0_1_kg": s.within_0_1_kg,
        "within_0_1_kg_fraction": s.within_0_1_kg as f64 / s.requests.max(1) as f64,
        "wall_s": s.wall_s,
        "per_solved_s": s.per_solved_s,
        "compute_ratio_to_random": s.per_solved_s / baseline.per_solved_s,
    })
}

/// Runs `traj low-thrust benchmark`.
pub fn run(a: &Args) -> Result<Report, CliError> {
    if !(1..=100_000).contains(&a.requests) {
        return Err(CliError::Usage("--requests: 1 to 100000".into()));
    }
    if !(1..=1000).contains(&a.guesses) || a.best_of > 100_000 {
        return Err(CliError::Usage(
            "--guesses: 1 to 1000; --best-of: at most 100000".into(),
        ));
    }
    if !(1..=256).contains(&a.threads) {
        return Err(CliError::Usage("--threads: 1 to 256".into()));
    }
    let (spec, cells) = dataset::load(&a.dataset).map_err(|e| match e {
        DatasetError::Io { path, source } => CliError::Io { path, source },
        other => CliError::Usage(other.to_string()),
    })?;
    let index = NeighbourIndex::new(&cells);
    if index.x.is_empty() {
        return Err(CliError::Usage(format!(
            "{}: no converged transfer",
            a.dataset.display()
        )));
    }
    let loaded = a.weights.as_deref().map(|w| load_model(Some(w))).transpose()?;
    let network = match &loaded {
        Some(m) => Some(m.network()?),
        None => None,
    };
    let sampler = a.sampler.resolve()?;
    let requests = benchmark::draw_requests(&spec, a.requests, a.seed);
    crate::interrupt::install();
    let rows = Mutex::new(vec![Row::default(); requests.len()]);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let failed: Mutex<Option<CliError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..a.threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= requests.len() || crate::interrupt::requested() {
                        break;
                    }
                    let r = requests[i];
                    let problem = match dataset::problem_for(&spec, r.depart_mjd2000, r.tof_days) {
                        Ok(p) => p,
                        Err(e) => {
                            *failed.lock().expect("not poisoned") = Some(CliError::Usage(e.to_string()));
                            break;
                        }
                    };
                    let seed = a.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i as u64;
                    let best = benchmark::best_of_random(&problem, a.best_of, seed ^ 0xB357);
                    let mut row = Row {
                        request: Some(r),
                        best_of_random_kg: best.map(|s| s.m_final_kg),
                        ..Row::default()
                    };
                    row.random = benchmark::solve_random(&problem, a.guesses, seed);
                    row.neighbour = benchmark::solve_warm(&problem, &index.nearest(&r, a.guesses as usize));
                    if let Some((net, header)) = &network {
                        let outcome = traj_core::lowthrust::Shooting::new(
                            &problem,
                            traj_core::lowthrust::SolveOptions::default().tol,
                        )
                        .map_err(|e| e.to_string())
                        .and_then(|shooting| {
                            model::draw(net, header, sampler, &shooting, a.guesses as usize, seed)
                                .map_err(|e| e.to_string())
                        })
                        .map(|drawn| {
                            let starts: Vec<[f64; 8]> = drawn.starts.iter().filter_map(|s| s.ok()).collect();
                            let mut o = benchmark::solve_warm(&problem, &starts);
                            o.guesses = a.guesses;
                            o.wall_s += drawn.sample_s;
                            o
                        });
                        match outcome {
                            Ok(o) => row.model = Some(o),
                            Err(e) => {
                                *failed.lock().expect("not poisoned") = Some(CliError::Usage(e));
                                break;
                            }
                        }
                    }
                    rows.lock().expect("not poisoned")[i] = row;
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_multiple_of(20) || n == requests.len() {
                        eprintln!(
                            "low-thrust benchmark: {n}/{} requests, {:.0} s",
                            requests.len(),
                            started.elapsed().as_secs_f64()
                        );
                    }
                }
            });
        }
    });
    if let Some(e) = failed.into_inner().expect("not poisoned") {
        return Err(e);
    }
    if crate::interrupt::requested() {
        return Err(CliError::Interrupted(
            "stopped before writing the results; nothing was written".into(),
        ));
    }
    let rows = rows.into_inner().expect("not poisoned");
    // The best known: the best of the random search and of every method.
    let best_known: Vec<Option<f64>> = rows
        .iter()
        .map(|r| {
            [
                r.best_of_random_kg,
                r.random.best_kg,
                r.neighbour.best_kg,
                r.model.and_then(|m| m.best_kg),
            ]
            .into_iter()
            .flatten()
            .reduce(f64::max)
        })
        .collect();
    let random: Vec<Outcome> = rows.iter().map(|r| r.random).collect();
    let neighbour: Vec<Outcome> = rows.iter().map(|r| r.neighbour).collect();
    let s_random = benchmark::summarise(&random, &best_known);
    let s_neighbour = benchmark::summarise(&neighbour, &best_known);
    let s_model = network.as_ref().map(|_| {
        let outcomes: Vec<Outcome> = rows.iter().map(|r| r.model.unwrap_or_default()).collect();
        benchmark::summarise(&outcomes, &best_known)
    });
    std::fs::create_dir_all(&a.out).map_err(|source| CliError::Io {
        path: a.out.clone(),
        source,
    })?;
    let mut csv = String::from(
        "depart_mjd2000,tof_days,best_known_kg,best_of_random_kg,random_converged,random_best_kg,random_s,neighbour_converged,neighbour_best_kg,neighbour_s,model_converged,model_best_kg,model_s\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.7}"));
    for (r, b) in rows.iter().zip(&best_known) {
        let Some(q) = r.request else { continue };
        csv.push_str(&format!(
            "{},{},{},{},{},{},{:.6},{},{},{:.6},{},{},{}\n",
            q.depart_mjd2000,
            q.tof_days,
            opt(*b),
            opt(r.best_of_random_kg),
            r.random.converged,
            opt(r.random.best_kg),
            r.random.wall_s,
            r.neighbour.converged,
            opt(r.neighbour.best_kg),
            r.neighbour.wall_s,
            r.model.map_or(String::new(), |m| m.converged.to_string()),
            opt(r.model.and_then(|m| m.best_kg)),
            r.model.map_or(String::new(), |m| format!("{:.6}", m.wall_s)),
        ));
    }
    let csv_path = a.out.join("requests.csv");
    atomic::write_atomic(&csv_path, csv.as_bytes()).map_err(|source| CliError::Io {
        path: csv_path.clone(),
        source,
    })?;
    let mut methods = json!({
        "random_restarts": summary_json(&s_random, &s_random),
        "nearest_neighbour": summary_json(&s_neighbour, &s_random),
    });
    if let (Some(s), Some(m)) = (&s_model, &loaded) {
        let mut entry = summary_json(s, &s_random);
        entry["weights"] = json!(m.file);
        entry["sampler"] = json!(a.sampler.name());
        entry["evaluations_per_guess"] = json!(sampler.evaluations(&m.header));
        methods["model"] = entry;
    }
    let json = json!({
        "dataset": a.dataset,
        "requests_drawn": requests.len(),
        "feasible": s_random.requests,
        "guesses": a.guesses,
        "best_of": a.best_of,
        "seed": a.seed,
        "threads": a.threads,
        "wall_s": started.elapsed().as_secs_f64(),
        "methods": methods,
        "out": a.out,
    });
    super::write_json(&a.out.join("summary.json"), &json)?;
    let line = |name: &str, s: &Summary| {
        format!(
            "{name:<18} solved {}/{} ({:.1} %), median converged {:.3}, within 0.1 kg {:.1} %, {:.4} s per solved request ({:.3}x random)\n",
            s.solved,
            s.requests,
            100.0 * s.solved as f64 / s.requests.max(1) as f64,
            s.median_converged_fraction,
            100.0 * s.within_0_1_kg as f64 / s.requests.max(1) as f64,
            s.per_solved_s,
            s.per_solved_s / s_random.per_solved_s
        )
    };
    let text = format!(
        "{} requests drawn, {} feasible, {} guesses each\n{}{}{}wrote {}",
        requests.len(),
        s_random.requests,
        a.guesses,
        line("random restarts", &s_random),
        line("nearest neighbour", &s_neighbour),
        s_model.as_ref().map_or(String::new(), |s| line("model", s)),
        a.out.display()
    );
    Ok(Report { json, text })
}
