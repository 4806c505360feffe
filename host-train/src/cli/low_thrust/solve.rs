//! `traj low-thrust solve`: one low-thrust rendezvous from a problem file, solved from random
//! costate starts (pykep's bounds) by traj-core's indirect method; the best converged transfer
//! is reported and written as a trajectory of 400 nodes (CSV), a figure and its summary.

use std::fmt::Write as _;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::{Value, json};
use traj_core::constants::DAY_S;
use traj_core::lowthrust::{Node, Objective, Restarts, Shooting, Solution, SolveOptions, random_restarts, sample};

use super::problem_file::{ProblemFile, Source};
use super::{CliError, Report};
use crate::atomic;
use crate::figures::low_thrust::{TransferLabels, transfer};

/// Nodes of the written trajectory, at equal times from departure to arrival.
pub const NODES: usize = 400;

/// The CSV's columns.
pub const CSV_HEADER: &str = "t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,m_kg,throttle,ux,uy,uz,rho";

/// The problem file's keys, shown after the flags in `--help`.
const PROBLEM_HELP: &str = "\
PROBLEM.json: one JSON object, SI units, heliocentric ecliptic J2000. Unknown keys are errors.
  m0_kg        initial (wet) mass, kg, > 0
  thrust_n     maximum thrust, N, > 0
  isp_s        specific impulse, s, > 0
  tof_days     time of flight, days, > 0 (for \"time\": the first guess of the free time)
  objective    \"fuel\" (least propellant, fixed time), \"energy\" (the smooth-throttle
               start of the fuel problem, pykep's minimum energy, fixed time) or \"time\"
               (shortest flight at full thrust)
  mu_m3_s2     the Sun's gravitational parameter, m^3/s^2; default 1.3271244004127942e20
               (pykep's)
  g0_m_s2      standard gravity of Isp g0, m/s^2; default 9.80665
  description  optional free text, echoed
The boundary states, either all four (3-vectors [x, y, z] of finite numbers):
  r0_m, v0_m_s position (m) and velocity (m/s) at departure
  rf_m, vf_m_s position (m) and velocity (m/s) at arrival
or from the ephemeris (JPL's approximate, 3-D, 1800-2050):
  depart       departure date, \"YYYY-MM-DD\" or \"YYYY-MM-DDTHH:MM:SS\" (TDB)
  from, to     the departure and arrival bodies: \"earth\" or \"mars\"

Bad input (a missing or wrong key, a value that is not a finite number: NaN, strings and
nulls included, a vector without 3 components, an unknown objective or body, a date
outside 1800-2050) exits with status 2 and one line naming the key; nothing is written.
No converged start is a result, not an error: exit 0, \"converged\": false with the most
common reason, and summary.json is the only file written.

Example: traj low-thrust solve examples/low-thrust/case-a.json --starts 5";

/// Arguments of `traj low-thrust solve`.
#[derive(clap::Args, Debug)]
#[command(after_help = PROBLEM_HELP)]
pub struct Args {
    /// The problem file (JSON; its keys are listed below).
    #[arg(value_name = "PROBLEM.json")]
    pub problem: PathBuf,
    /// Output folder for trajectory.csv (400 nodes), trajectory.png and summary.json (the
    /// report); without a converged start only summary.json. Default
    /// runs/low-thrust/<PROBLEM file name without .json>/.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Random costate starts to solve from (1 to 100000); the best converged one is kept.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub starts: u32,
    /// Seed of the random starts (the same seed draws the same starts).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Shooting segments: 1 is single shooting; 2 to 4 cut the flight into that many arcs
    /// joined by continuity conditions (multiple shooting, for long flights; fuel and energy
    /// only).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=4))]
    pub segments: u64,
}

/// `runs/low-thrust/<file stem>`.
fn default_out(problem: &Path) -> PathBuf {
    let stem = problem
        .file_stem()
        .map_or("problem".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from("runs/low-thrust").join(stem)
}

/// The reasons the starts failed, in order of first appearance, with their counts.
#[derive(Default)]
struct Failures(Vec<(&'static str, u32)>);

impl Failures {
    fn add(&mut self, reason: &'static str) {
        match self.0.iter_mut().find(|(r, _)| *r == reason) {
            Some((_, n)) => *n += 1,
            None => self.0.push((reason, 1)),
        }
    }

    /// The most common reason (the first seen among equals) and its count.
    fn most_common(&self) -> Option<(&'static str, u32)> {
        self.0.iter().fold(None, |best, &(r, n)| match best {
            Some((_, m)) if m >= n => best,
            _ => Some((r, n)),
        })
    }

    fn to_json(&self) -> Value {
        Value::Object(self.0.iter().map(|&(r, n)| (r.to_string(), json!(n))).collect())
    }
}

/// The problem as the report echoes it: every key, the defaults marked.
fn problem_json(file: &ProblemFile) -> Value {
    let p = &file.problem;
    let mut v = json!({
        "mu_m3_s2": p.mu_m3_s2, "mu_m3_s2_default": file.mu_default,
        "g0_m_s2": p.g0_m_s2, "g0_m_s2_default": file.g0_default,
        "m0_kg": p.craft.m0_kg, "thrust_n": p.craft.thrust_n, "isp_s": p.craft.isp_s,
        "tof_days": file.tof_days, "objective": p.objective.name(),
        "r0_m": p.r0_m, "v0_m_s": p.v0_m_s, "rf_m": p.rf_m, "vf_m_s": p.vf_m_s,
        "states": match file.source { Source::States => "given", Source::Bodies { .. } => "ephemeris" },
    });
    if let Source::Bodies {
        from,
        to,
        depart,
        depart_mjd2000,
    } = &file.source
    {
        v["depart"] = json!(depart);
        v["depart_mjd2000"] = json!(depart_mjd2000);
        v["from"] = json!(from.name());
        v["to"] = json!(to.name());
    }
    if let Some(d) = &file.description {
        v["description"] = json!(d);
    }
    v
}

/// The decision vector with its names and the units it is non-dimensional in.
fn costates_json(file: &ProblemFile, sol: &Solution) -> Value {
    let u = file.problem.units();
    let x = &sol.x;
    let mut v = json!({
        "lambda_r": &x[0..3], "lambda_v": &x[3..6], "lambda_m": x[6], "lambda0": x[7],
        "units": { "length_m": u.length_m, "time_s": u.time_s, "speed_m_s": u.speed_m_s, "mass_kg": u.mass_kg },
    });
    if file.problem.objective == Objective::Time {
        v["tf"] = json!(x[8]);
    }
    v
}

/// The trajectory as CSV: [`CSV_HEADER`], then one line per node.
pub(super) fn csv(nodes: &[Node]) -> String {
    let mut s = String::with_capacity(nodes.len() * 260);
    s.push_str(CSV_HEADER);
    s.push('\n');
    for p in nodes {
        let (r, v, d) = (p.r_m, p.v_m_s, p.direction);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.t_s, r[0], r[1], r[2], v[0], v[1], v[2], p.m_kg, p.throttle, d[0], d[1], d[2], p.rho
        );
    }
    s
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Prints a progress line on stderr at most once a second, and for the last start.
struct Progress {
    starts: u32,
    last: Option<Instant>,
    best_kg: f64,
}

impl Progress {
    fn start(&mut self, k: u32, sol: &Solution, converged: u32) {
        if sol.converged {
            self.best_kg = self.best_kg.max(sol.m_final_kg);
        }
        let now = Instant::now();
        if k + 1 < self.starts && self.last.is_some_and(|t| now.duration_since(t).as_secs_f64() < 1.0) {
            return;
        }
        self.last = Some(now);
        let best = if converged > 0 {
            format!(", best final mass {:.4} kg", self.best_kg)
        } else {
            String::new()
        };
        eprintln!("  start {}/{}: {converged} converged{best}", k + 1, self.starts);
    }
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let started = Instant::now();
    let text = std::fs::read_to_string(&args.problem).map_err(io_error(&args.problem))?;
    let file = ProblemFile::parse(&text).map_err(|e| CliError::Usage(format!("{}: {e}", args.problem.display())))?;
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.problem));
    super::super::check_out_folder(&out)?;
    let problem = &file.problem;
    let options = SolveOptions {
        segments: args.segments as usize,
        ..SolveOptions::default()
    };
    let shooting = Shooting::new(problem, options.tol).map_err(|e| CliError::Usage(e.to_string()))?;
    traj_core::lowthrust::multiple::check(&shooting, options.segments)
        .map_err(|e| CliError::Usage(format!("--segments {}: {e}", args.segments)))?;

    eprintln!(
        "low-thrust solve {}: {}, {} d, {} random starts (seed {})",
        args.problem.display(),
        problem.objective.name(),
        file.tof_days,
        args.starts,
        args.seed
    );
    let mut failures = Failures::default();
    let mut progress = Progress {
        starts: args.starts,
        last: None,
        best_kg: f64::NEG_INFINITY,
    };
    let mut converged = 0;
    let restarts: Restarts = random_restarts(problem, args.starts, args.seed, &options, |k, sol| {
        converged += u32::from(sol.converged);
        if !sol.converged {
            failures.add(sol.failure.map_or("not converged", |f| f.reason()));
        }
        progress.start(k, sol, converged);
        // Ctrl-C stops after the start in progress; nothing is written then.
        if crate::interrupt::requested() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .map_err(|e| CliError::Usage(e.to_string()))?;
    let solve_s = started.elapsed().as_secs_f64();
    crate::interrupt::check()?;

    let nodes = match &restarts.best {
        Some(best) => {
            let mut nodes = vec![Node::default(); NODES];
            sample(&shooting, &best.x, best.eps, &mut nodes).map_err(|source| CliError::LowThrust {
                what: "sampling the converged transfer",
                source,
            })?;
            Some(nodes)
        }
        None => None,
    };

    let csv_path = out.join("trajectory.csv");
    let png_path = out.join("trajectory.png");
    let json_path = out.join("summary.json");
    let group = atomic::Group::begin();
    std::fs::create_dir_all(&out).map_err(io_error(&out))?;
    if let (Some(nodes), Some(best)) = (&nodes, &restarts.best) {
        atomic::write_atomic(&csv_path, csv(nodes).as_bytes()).map_err(io_error(&csv_path))?;
        let name = args
            .problem
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let title = format!(
            "{name}: {}, {:.1} d, final mass {:.3} kg, {} thrust arcs",
            problem.objective.name(),
            best.tof_s / DAY_S,
            best.m_final_kg,
            best.thrust_arcs
        );
        let bodies = match &file.source {
            Source::Bodies {
                from,
                to,
                depart_mjd2000,
                ..
            } => Some((*from, *to, *depart_mjd2000)),
            Source::States => None,
        };
        transfer(&png_path, nodes, &TransferLabels { title: &title, bodies })?;
    }

    let tried = restarts.tried.max(1);
    let best = restarts.best.as_ref();
    let files = match best {
        Some(_) => json!({ "trajectory_csv": csv_path, "figure": png_path, "summary_json": json_path }),
        None => json!({ "summary_json": json_path }),
    };
    let mut report = json!({
        "converged": best.is_some(),
        "objective": problem.objective.name(),
        "m_final_kg": best.map(|b| b.m_final_kg),
        "propellant_kg": best.map(|b| problem.craft.m0_kg - b.m_final_kg),
        "tof_days": best.map(|b| b.tof_s / DAY_S),
        "residual": best.map(|b| b.residual),
        "thrust_arcs": best.map(|b| b.thrust_arcs),
        "eps": best.map(|b| b.eps),
        "costates": best.map(|b| costates_json(&file, b)),
        "starts_tried": restarts.tried,
        "starts_converged": restarts.converged,
        "seed": args.seed,
        "segments": args.segments,
        "iterations": best.map(|b| b.iterations),
        "levels": best.map(|b| b.levels),
        "propagations": best.map(|b| b.propagations),
        "propagations_all_starts": restarts.propagations,
        "integrator_steps": best.map(|b| b.integrator.steps),
        "integrator_rejected": best.map(|b| b.integrator.rejected),
        "integrator_evaluations": best.map(|b| b.integrator.evaluations),
        "hamiltonian_drift": best.map(|b| b.hamiltonian_drift),
        "throttle_deviation": best.map(|b| b.throttle_deviation),
        "failures": failures.to_json(),
        "timings": {
            "total_s": solve_s,
            "per_start_s": solve_s / f64::from(tried),
            "per_converged_s": (restarts.converged > 0).then(|| solve_s / f64::from(restarts.converged)),
        },
        "problem": problem_json(&file),
        "problem_file": args.problem,
        "nodes": nodes.as_ref().map(Vec::len),
        "out": out,
        "files": files,
    });
    let reason = failures.most_common().map(|(r, _)| r).unwrap_or("not converged");
    if best.is_none() {
        report["reason"] = json!(reason);
    }
    let bytes = serde_json::to_vec_pretty(&report).map_err(CliError::Json)?;
    atomic::write_atomic(&json_path, &bytes).map_err(io_error(&json_path))?;
    // Every output above is renamed into place only now (`atomic::Group`).
    group.commit().map_err(io_error(&out))?;

    let text = text_report(args, &file, &restarts, solve_s, &failures, &out);
    Ok(Report { json: report, text })
}

/// The report for people.
fn text_report(
    args: &Args,
    file: &ProblemFile,
    restarts: &Restarts,
    solve_s: f64,
    failures: &Failures,
    out: &Path,
) -> String {
    let p = &file.problem;
    let mut t = format!(
        "{}: {}, {} d",
        args.problem.display(),
        p.objective.name(),
        file.tof_days
    );
    if let Source::Bodies { from, to, depart, .. } = &file.source {
        let _ = write!(t, ", {} -> {} departing {depart}", from.name(), to.name());
    }
    t.push('\n');
    let default = |d: bool| if d { " (default)" } else { "" };
    let _ = writeln!(
        t,
        "  m0 {} kg, thrust {} N, Isp {} s; mu {:e} m^3/s^2{}, g0 {} m/s^2{}",
        p.craft.m0_kg,
        p.craft.thrust_n,
        p.craft.isp_s,
        p.mu_m3_s2,
        default(file.mu_default),
        p.g0_m_s2,
        default(file.g0_default)
    );
    let per_start = solve_s / f64::from(restarts.tried.max(1));
    let _ = writeln!(
        t,
        "  {} starts (seed {}), {} converged, {solve_s:.2} s ({per_start:.3} s per start)",
        restarts.tried, args.seed, restarts.converged
    );
    match &restarts.best {
        Some(b) => {
            let _ = writeln!(
                t,
                "  converged: final mass {:.7} kg ({:.3} kg of propellant), time of flight {:.3} d, {} thrust arcs",
                b.m_final_kg,
                p.craft.m0_kg - b.m_final_kg,
                b.tof_s / DAY_S,
                b.thrust_arcs
            );
            let _ = writeln!(
                t,
                "  residual {:.2e}, eps {:.0e}, {} Newton iterations, {} propagations, {} integrator steps, Hamiltonian drift {:.1e}",
                b.residual, b.eps, b.iterations, b.propagations, b.integrator.steps, b.hamiltonian_drift
            );
            let _ = write!(
                t,
                "  wrote {}/{{trajectory.csv, trajectory.png, summary.json}}",
                out.display()
            );
        }
        None => {
            let (reason, count) = failures.most_common().unwrap_or(("not converged", restarts.tried));
            let _ = writeln!(t, "  not converged: {reason} ({count} of {} starts)", restarts.tried);
            let _ = write!(t, "  wrote {} only", out.join("summary.json").display());
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_most_common_failure_wins_and_ties_go_to_the_first() {
        let mut f = Failures::default();
        assert_eq!(f.most_common(), None);
        for r in ["a", "b", "b", "a", "c"] {
            f.add(r);
        }
        assert_eq!(f.most_common(), Some(("a", 2)));
        f.add("c");
        f.add("c");
        assert_eq!(f.most_common(), Some(("c", 3)));
        assert_eq!(f.to_json(), json!({"a": 2, "b": 2, "c": 3}));
    }

    #[test]
    fn the_default_folder_is_named_after_the_file() {
        assert_eq!(
            default_out(Path::new("examples/low-thrust/case-a.json")),
            PathBuf::from("runs/low-thrust/case-a")
        );
    }
}
