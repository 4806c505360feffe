//! The low-thrust dataset: minimum-fuel Earth->Mars rendezvous transfers over a grid of
//! departures and times of flight, every one checked by `traj_core::lowthrust`.
//!
//! **Continuation along the grid.** Each departure first gets its minimum time of flight at
//! full thrust (from the previous departure's, else from random starts). The grid is split
//! into chunks of [`CHUNK_DEPARTURES`] departures, which the threads take in turn; each chunk
//! is swept departure by departure, and within a departure from the longest time of flight to
//! the shortest. A cell is solved directly at the final smoothing from the costates of its
//! solved neighbours (the same departure one step longer, and the previous departure at the
//! same, the next longer and the next shorter time of flight); the best of the local optima
//! they reach is kept. Where none converges, the nearest is continued from a smoothing of
//! 1e-2; only where that fails too, and the time of flight is not below the minimum time, are
//! random starts tried (drawn as pykep draws them, with the full smoothing continuation). A
//! cell with no solution is recorded as infeasible with the reason.
//!
//! **Checkpoints.** Each finished departure is appended as one line of JSON to
//! `cells.jsonl`; a run started again on the same folder with the same grid skips what is
//! there (a torn last line is dropped and redone) and continues from the stored costates.
//! The dataset files are written atomically at the end.

use std::collections::BTreeMap;
use std::fs::{self, OpenOptions};
use std::io::{self, BufRead, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use traj_core::ephemeris::Body;
use traj_core::lowthrust::restarts::{RestartsError, better};
use traj_core::lowthrust::solve::Failure;
use traj_core::lowthrust::{Objective, Problem, ProblemError, SolveOptions, Spacecraft, random_restarts, solve_from};

/// The grid and the spacecraft of a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// First departure, days since 2000-01-01 00:00.
    pub first_depart_mjd2000: f64,
    /// Last departure (included when on the step), days since 2000-01-01.
    pub last_depart_mjd2000: f64,
    /// Departure step, days.
    pub depart_step_days: f64,
    /// Shortest time of flight, days.
    pub tof_min_days: f64,
    /// Longest time of flight, days.
    pub tof_max_days: f64,
    /// Time-of-flight step, days.
    pub tof_step_days: f64,
    /// Initial mass, kg.
    pub m0_kg: f64,
    /// Maximum thrust, N.
    pub thrust_n: f64,
    /// Specific impulse, s.
    pub isp_s: f64,
    /// Random starts tried where no neighbour leads to a solution.
    pub restarts: u32,
    /// Seed of the random starts.
    pub seed: u64,
}

/// Most cells a grid may have.
pub const MAX_CELLS: usize = 2_000_000;

/// Why a dataset could not be built.
#[derive(Debug)]
pub enum DatasetError {
    /// The grid is empty, too large or has a non-positive step; the message says which.
    Grid(String),
    /// The spacecraft or a date is out of range.
    Problem(RestartsError),
    /// The folder holds a checkpoint of another grid.
    OtherGrid(PathBuf),
    /// A file could not be read or written.
    Io { path: PathBuf, source: io::Error },
    /// Ctrl-C: the finished departures are in the checkpoint.
    Interrupted,
}

impl std::fmt::Display for DatasetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DatasetError::Grid(m) => write!(f, "grid: {m}"),
            DatasetError::Problem(e) => write!(f, "{e}"),
            DatasetError::OtherGrid(p) => write!(
                f,
                "{} holds a checkpoint of another grid or spacecraft; use another --out or delete it",
                p.display()
            ),
            DatasetError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            DatasetError::Interrupted => {
                f.write_str("stopped; the finished departures are kept in the checkpoint, run again to resume")
            }
        }
    }
}

impl std::error::Error for DatasetError {}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl GridSpec {
    /// Departures, days since 2000-01-01.
    pub fn departures(&self) -> Vec<f64> {
        steps(
            self.first_depart_mjd2000,
            self.last_depart_mjd2000,
            self.depart_step_days,
        )
    }

    /// Times of flight, days, shortest first.
    pub fn tofs(&self) -> Vec<f64> {
        steps(self.tof_min_days, self.tof_max_days, self.tof_step_days)
    }

    /// The spacecraft.
    pub fn craft(&self) -> Spacecraft {
        Spacecraft {
            m0_kg: self.m0_kg,
            thrust_n: self.thrust_n,
            isp_s: self.isp_s,
        }
    }

    /// Checks the grid before any work.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let finite = [
            self.first_depart_mjd2000,
            self.last_depart_mjd2000,
            self.depart_step_days,
            self.tof_min_days,
            self.tof_max_days,
            self.tof_step_days,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(DatasetError::Grid("every bound and step must be finite".into()));
        }
        if self.depart_step_days <= 0.0 || self.tof_step_days <= 0.0 {
            return Err(DatasetError::Grid("steps must be positive".into()));
        }
        if self.last_depart_mjd2000 < self.first_depart_mjd2000 || self.tof_max_days < self.tof_min_days {
            return Err(DatasetError::Grid(
                "the last departure and the longest time of flight must not precede the first".into(),
            ));
        }
        if self.tof_min_days <= 0.0 {
            return Err(DatasetError::Grid("times of flight must be positive".into()));
        }
        let cells = (((self.last_depart_mjd2000 - self.first_depart_mjd2000) / self.depart_step_days).floor() + 1.0)
            * (((self.tof_max_days - self.tof_min_days) / self.tof_step_days).floor() + 1.0);
        if cells > MAX_CELLS as f64 {
            return Err(DatasetError::Grid(format!(
                "{cells} cells is more than the limit of {MAX_CELLS}"
            )));
        }
        // The corners reach the ephemeris' range and the craft is valid.
        for (dep, tof) in [
            (self.first_depart_mjd2000, self.tof_min_days),
            (self.last_depart_mjd2000, self.tof_max_days),
        ] {
            problem_for(self, dep, tof).map_err(|e| DatasetError::Problem(e.into()))?;
        }
        Ok(())
    }
}

fn steps(first: f64, last: f64, step: f64) -> Vec<f64> {
    let n = ((last - first) / step + 1e-9).floor() as usize + 1;
    (0..n).map(|k| first + step * k as f64).collect()
}

/// The minimum-fuel rendezvous request of one cell.
pub fn problem_for(spec: &GridSpec, depart_mjd2000: f64, tof_days: f64) -> Result<Problem, ProblemError> {
    Problem::between_bodies(
        Body::Earth,
        Body::Mars,
        depart_mjd2000,
        tof_days * 86_400.0,
        spec.craft(),
        Objective::Fuel,
    )
}

/// What one cell of the grid holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Departure, days since 2000-01-01.
    pub depart_mjd2000: f64,
    /// Time of flight, days.
    pub tof_days: f64,
    /// Whether a checked solution was found.
    pub converged: bool,
    /// The decision vector `[lambda_r, lambda_v, lambda_m, lambda0]` (non-dimensional, unit
    /// length), when converged.
    pub x: Option<[f64; 8]>,
    /// Final mass, kg.
    pub m_final_kg: Option<f64>,
    /// Full-throttle arcs.
    pub thrust_arcs: Option<u32>,
    /// `max |F|` of the solution (non-dimensional).
    pub residual: Option<f64>,
    /// Smoothing reached.
    pub eps: Option<f64>,
    /// `neighbour` or `restart`: where the solution's start came from.
    pub source: Option<String>,
    /// Distinct final masses found (local optima), kg.
    pub optima: Vec<f64>,
    /// Starts tried (neighbours and random).
    pub starts: u32,
    /// Why there is no solution.
    pub reason: Option<String>,
}

/// The minimum time of flight at full thrust for departure `depart` (days since 2000-01-01):
/// from `previous` (the last departure's minimum-time decision vector) if given and it
/// converges, else from random starts. The decision vector and the time (days), or `None`.
pub fn minimum_time(
    spec: &GridSpec,
    depart: f64,
    previous: Option<[f64; 9]>,
    seed: u64,
) -> Result<Option<([f64; 9], f64)>, RestartsError> {
    let guess_days = previous.map_or(300.0, |x| x[8] * spec_units(spec).time_s / 86_400.0);
    let problem = Problem::between_bodies(
        Body::Earth,
        Body::Mars,
        depart,
        guess_days * 86_400.0,
        spec.craft(),
        Objective::Time,
    )?;
    if let Some(x) = previous {
        let s = solve_from(
            &problem,
            &x,
            &SolveOptions {
                evaluations_per_level: 25,
                ..SolveOptions::default()
            },
        )?;
        if s.converged {
            return Ok(Some((s.x, s.tof_s / 86_400.0)));
        }
    }
    let r = random_restarts(&problem, 20, seed, &SolveOptions::default(), |_, _| {
        ControlFlow::Continue(())
    })?;
    Ok(r.best.map(|b| (b.x, b.tof_s / 86_400.0)))
}

fn spec_units(spec: &GridSpec) -> traj_core::lowthrust::problem::Units {
    traj_core::lowthrust::problem::Units::new(traj_core::lowthrust::problem::MU_SUN_PYKEP_M3_S2, spec.m0_kg)
}

/// Solves one cell from its neighbours' decision vectors; random starts only when none of
/// them leads to a solution and `restarts` is true.
fn solve_cell(
    spec: &GridSpec,
    depart: f64,
    tof: f64,
    neighbours: &[[f64; 8]],
    restarts: bool,
    cell_seed: u64,
) -> Result<Cell, RestartsError> {
    let problem = problem_for(spec, depart, tof)?;
    let direct = SolveOptions {
        eps_start: 1e-5,
        evaluations_per_level: 25,
        ..SolveOptions::default()
    };
    let mut best: Option<traj_core::lowthrust::Solution> = None;
    let mut optima: Vec<f64> = Vec::new();
    let mut starts = 0;
    let mut failures: BTreeMap<&'static str, u32> = BTreeMap::new();
    let mut consider = |s: traj_core::lowthrust::Solution, best: &mut Option<traj_core::lowthrust::Solution>| {
        if s.converged {
            if !optima.iter().any(|m| (m - s.m_final_kg).abs() < 1e-3) {
                optima.push(s.m_final_kg);
            }
            if best.as_ref().is_none_or(|b| better(Objective::Fuel, &s, b)) {
                *best = Some(s);
            }
        } else {
            *failures
                .entry(s.failure.unwrap_or(Failure::NotConverged).reason())
                .or_default() += 1;
        }
    };
    for x8 in neighbours {
        let mut x = [0.0; 9];
        x[..8].copy_from_slice(x8);
        starts += 1;
        consider(solve_from(&problem, &x, &direct)?, &mut best);
    }
    // Where no neighbour converges directly at the final smoothing, the nearest one is
    // continued from eps 1e-2, which widens Newton's basin near the throttle switches.
    if best.is_none()
        && let Some(x8) = neighbours.first()
    {
        let mut x = [0.0; 9];
        x[..8].copy_from_slice(x8);
        starts += 1;
        let gentle = SolveOptions {
            eps_start: 1e-2,
            evaluations_per_level: 25,
            ..SolveOptions::default()
        };
        consider(solve_from(&problem, &x, &gentle)?, &mut best);
    }
    let mut source = "neighbour";
    if best.is_none() && restarts && spec.restarts > 0 {
        source = "restart";
        let mut collected = Vec::new();
        random_restarts(&problem, spec.restarts, cell_seed, &SolveOptions::default(), |_, s| {
            collected.push(*s);
            ControlFlow::Continue(())
        })?;
        for s in collected {
            starts += 1;
            consider(s, &mut best);
        }
    }
    optima.sort_by(f64::total_cmp);
    Ok(match best {
        Some(b) => Cell {
            depart_mjd2000: depart,
            tof_days: tof,
            converged: true,
            x: Some(core::array::from_fn(|i| b.x[i])),
            m_final_kg: Some(b.m_final_kg),
            thrust_arcs: Some(b.thrust_arcs),
            residual: Some(b.residual),
            eps: Some(b.eps),
            source: Some(source.into()),
            optima,
            starts,
            reason: None,
        },
        None => {
            let common = failures.iter().max_by_key(|(_, n)| **n).map_or("no start", |(r, _)| r);
            Cell {
                depart_mjd2000: depart,
                tof_days: tof,
                converged: false,
                x: None,
                m_final_kg: None,
                thrust_arcs: None,
                residual: None,
                eps: None,
                source: None,
                optima,
                starts,
                reason: Some(format!("no solution from {starts} starts (most: {common})")),
            }
        }
    })
}

/// One departure's solved cells and its minimum time of flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Index of the departure in the grid.
    pub dep_index: usize,
    /// The minimum-time decision vector (for the next departure's start), if found.
    pub min_time_x: Option<[f64; 9]>,
    /// The minimum time of flight at full thrust, days, if found.
    pub min_time_days: Option<f64>,
    /// The cells, shortest time of flight first.
    pub cells: Vec<Cell>,
}

/// Solves one departure's row from the previous departure's: first its minimum time of flight
/// at full thrust; then the cells, longest time of flight first. Cells shorter than the
/// minimum time are tried from their neighbours only, without random starts.
pub fn solve_row(spec: &GridSpec, dep_index: usize, previous: Option<&Row>) -> Result<Row, RestartsError> {
    let depart = spec.departures()[dep_index];
    let tofs = spec.tofs();
    let seed = spec.seed ^ (dep_index as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let min_time = minimum_time(spec, depart, previous.and_then(|r| r.min_time_x), seed)?;
    let previous = previous.map(|r| r.cells.as_slice());
    let mut row: Vec<Option<Cell>> = vec![None; tofs.len()];
    for j in (0..tofs.len()).rev() {
        let mut neighbours = Vec::new();
        let mut push = |c: Option<&Cell>| {
            if let Some(x) = c.and_then(|c| c.x)
                && !neighbours.contains(&x)
            {
                neighbours.push(x);
            }
        };
        push(row.get(j + 1).and_then(|c| c.as_ref()));
        if let Some(prev) = previous {
            push(prev.get(j));
            push(prev.get(j + 1));
            if j > 0 {
                push(prev.get(j - 1));
            }
        }
        let seed = spec.seed ^ ((dep_index as u64) << 20 | j as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let below = min_time.is_some_and(|(_, t)| tofs[j] < t);
        let mut cell = solve_cell(spec, depart, tofs[j], &neighbours, !below, seed)?;
        if let (false, Some((_, t))) = (cell.converged, min_time.filter(|_| below)) {
            cell.reason = Some(format!(
                "shorter than the minimum time at full thrust, {t:.3} d; no neighbour's costates converge"
            ));
        }
        row[j] = Some(cell);
    }
    Ok(Row {
        dep_index,
        min_time_x: min_time.map(|(x, _)| x),
        min_time_days: min_time.map(|(_, t)| t),
        cells: row.into_iter().map(|c| c.expect("every cell solved")).collect(),
    })
}

/// Counts for the progress report.
#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// Departures finished.
    pub rows_done: usize,
    /// Departures in all.
    pub rows: usize,
    /// Cells with a solution so far.
    pub converged: usize,
    /// Cells without.
    pub infeasible: usize,
}

/// What a finished run built.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Every cell, by departure then time of flight.
    pub cells: Vec<Cell>,
    /// Each departure (days since 2000-01-01) with its minimum time of flight (days).
    pub min_time_days: Vec<(f64, Option<f64>)>,
    /// Seconds of this run (not counting resumed work).
    pub wall_s: f64,
    /// Departures taken from the checkpoint.
    pub resumed_rows: usize,
}

const CHECKPOINT: &str = "cells.jsonl";

/// Departures per chunk: the unit of work a thread takes, swept in order from a fresh start.
/// Fixed, so that the cells do not depend on the number of threads or their timing.
pub const CHUNK_DEPARTURES: usize = 30;
const SPEC: &str = "grid.json";

/// Builds (or resumes) the dataset in `dir` with `threads` threads taking chunks of departures; `progress`
/// sees each finished departure; `stop()` is polled between cells' rows.
pub fn build(
    spec: &GridSpec,
    dir: &Path,
    threads: usize,
    progress: &(dyn Fn(Progress) + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Summary, DatasetError> {
    spec.validate()?;
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let spec_path = dir.join(SPEC);
    let spec_text = serde_json::to_string_pretty(spec).expect("a grid serialises");
    match fs::read_to_string(&spec_path) {
        Ok(old) => {
            let same = serde_json::from_str::<GridSpec>(&old).is_ok_and(|o| o == *spec);
            if !same {
                return Err(DatasetError::OtherGrid(dir.to_path_buf()));
            }
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            crate::atomic::write_atomic(&spec_path, spec_text.as_bytes()).map_err(io_err(&spec_path))?;
        }
        Err(e) => {
            return Err(DatasetError::Io {
                path: spec_path,
                source: e,
            });
        }
    }
    let rows = spec.departures().len();
    let mut done: BTreeMap<usize, Row> = BTreeMap::new();
    let ck_path = dir.join(CHECKPOINT);
    if let Ok(file) = fs::File::open(&ck_path) {
        for line in io::BufReader::new(file).lines() {
            let line = line.map_err(io_err(&ck_path))?;
            // A torn last line (a run killed mid-write) does not parse: that row is redone.
            if let Ok(row) = serde_json::from_str::<Row>(&line)
                && row.dep_index < rows
                && row.cells.len() == spec.tofs().len()
            {
                done.insert(row.dep_index, row);
            }
        }
    }
    let resumed_rows = done.len();
    // Drop a torn tail so that appended rows start on a line of their own.
    {
        let mut text = String::new();
        for row in done.values() {
            text.push_str(&serde_json::to_string(row).expect("serialises"));
            text.push('\n');
        }
        crate::atomic::write_atomic(&ck_path, text.as_bytes()).map_err(io_err(&ck_path))?;
    }
    let start = Instant::now();
    let threads = threads.clamp(1, rows.max(1));
    let out = Mutex::new((
        done,
        OpenOptions::new()
            .append(true)
            .open(&ck_path)
            .map_err(io_err(&ck_path))?,
    ));
    let rows_done = AtomicUsize::new(resumed_rows);
    let failed: Mutex<Option<DatasetError>> = Mutex::new(None);
    let chunks = rows.div_ceil(CHUNK_DEPARTURES);
    let next_chunk = AtomicUsize::new(0);
    let report = |state: &BTreeMap<usize, Row>| {
        let cells = state.values().flat_map(|r| r.cells.iter());
        let converged = cells.clone().filter(|c| c.converged).count();
        let infeasible = cells.count() - converged;
        progress(Progress {
            rows_done: rows_done.load(Ordering::Relaxed),
            rows,
            converged,
            infeasible,
        });
    };
    report(&out.lock().expect("not poisoned").0);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            let next_chunk = &next_chunk;
            let out = &out;
            let failed = &failed;
            let rows_done = &rows_done;
            let report = &report;
            let ck_path = &ck_path;
            scope.spawn(move || {
                loop {
                    let chunk = next_chunk.fetch_add(1, Ordering::Relaxed);
                    if chunk >= chunks {
                        return;
                    }
                    let (lo, hi) = (chunk * CHUNK_DEPARTURES, ((chunk + 1) * CHUNK_DEPARTURES).min(rows));
                    let mut previous: Option<Row> = None;
                    for i in lo..hi {
                        if stop() || failed.lock().expect("not poisoned").is_some() {
                            return;
                        }
                        let stored = out.lock().expect("not poisoned").0.get(&i).cloned();
                        let row = match stored {
                            Some(r) => r,
                            None => match solve_row(spec, i, previous.as_ref()) {
                                Ok(r) => {
                                    let mut guard = out.lock().expect("not poisoned");
                                    let line = serde_json::to_string(&r).expect("serialises");
                                    if let Err(e) = writeln!(guard.1, "{line}").and_then(|_| guard.1.flush()) {
                                        *failed.lock().expect("not poisoned") = Some(DatasetError::Io {
                                            path: ck_path.clone(),
                                            source: e,
                                        });
                                        return;
                                    }
                                    guard.0.insert(i, r.clone());
                                    rows_done.fetch_add(1, Ordering::Relaxed);
                                    report(&guard.0);
                                    r
                                }
                                Err(e) => {
                                    *failed.lock().expect("not poisoned") = Some(DatasetError::Problem(e));
                                    return;
                                }
                            },
                        };
                        previous = Some(row);
                    }
                }
            });
        }
    });
    if let Some(e) = failed.into_inner().expect("not poisoned") {
        return Err(e);
    }
    let (done, _) = out.into_inner().expect("not poisoned");
    if done.len() < rows {
        return Err(DatasetError::Interrupted);
    }
    let rows: Vec<Row> = done.into_values().collect();
    Ok(Summary {
        cells: rows.iter().flat_map(|r| r.cells.iter().cloned()).collect(),
        min_time_days: rows
            .iter()
            .map(|r| (spec.departures()[r.dep_index], r.min_time_days))
            .collect(),
        wall_s: start.elapsed().as_secs_f64(),
        resumed_rows,
    })
}

/// Reads a finished dataset folder: its grid and every cell (by departure, then time of
/// flight). A folder that is not a finished dataset is [`DatasetError::Grid`] with what is
/// missing.
pub fn load(dir: &Path) -> Result<(GridSpec, Vec<Cell>), DatasetError> {
    let spec_path = dir.join(SPEC);
    let text = fs::read_to_string(&spec_path).map_err(io_err(&spec_path))?;
    let spec: GridSpec = serde_json::from_str(&text)
        .map_err(|e| DatasetError::Grid(format!("{}: not a grid ({e})", spec_path.display())))?;
    let ck_path = dir.join(CHECKPOINT);
    let file = fs::File::open(&ck_path).map_err(io_err(&ck_path))?;
    let mut rows: BTreeMap<usize, Row> = BTreeMap::new();
    for line in io::BufReader::new(file).lines() {
        let line = line.map_err(io_err(&ck_path))?;
        if let Ok(row) = serde_json::from_str::<Row>(&line) {
            rows.insert(row.dep_index, row);
        }
    }
    let departures = spec.departures().len();
    if rows.len() != departures {
        return Err(DatasetError::Grid(format!(
            "{}: {} of {departures} departures done; finish it with `traj low-thrust dataset --out {}`",
            dir.display(),
            rows.len(),
            dir.display()
        )));
    }
    Ok((spec, rows.into_values().flat_map(|r| r.cells).collect()))
}

/// Column names of `transfers.npy`, in order, with units.
pub const COLUMNS: [&str; 33] = [
    "depart_mjd2000",
    "tof_days",
    "m0_kg",
    "thrust_n",
    "isp_s",
    "r0x_m",
    "r0y_m",
    "r0z_m",
    "v0x_m_s",
    "v0y_m_s",
    "v0z_m_s",
    "rfx_m",
    "rfy_m",
    "rfz_m",
    "vfx_m_s",
    "vfy_m_s",
    "vfz_m_s",
    "lambda_rx",
    "lambda_ry",
    "lambda_rz",
    "lambda_vx",
    "lambda_vy",
    "lambda_vz",
    "lambda_m",
    "lambda0",
    "m_final_kg",
    "thrust_arcs",
    "residual",
    "eps",
    "optima",
    "length_unit_m",
    "time_unit_s",
    "speed_unit_m_s",
];

/// The rows of `transfers.npy` (converged cells only), `COLUMNS.len()` values each.
pub fn table(spec: &GridSpec, cells: &[Cell]) -> Result<Vec<f64>, ProblemError> {
    let mut out = Vec::new();
    for c in cells.iter().filter(|c| c.converged) {
        let p = problem_for(spec, c.depart_mjd2000, c.tof_days)?;
        let u = p.units();
        out.extend_from_slice(&[c.depart_mjd2000, c.tof_days, spec.m0_kg, spec.thrust_n, spec.isp_s]);
        out.extend_from_slice(&p.r0_m);
        out.extend_from_slice(&p.v0_m_s);
        out.extend_from_slice(&p.rf_m);
        out.extend_from_slice(&p.vf_m_s);
        out.extend_from_slice(&c.x.unwrap_or([f64::NAN; 8]));
        out.extend_from_slice(&[
            c.m_final_kg.unwrap_or(f64::NAN),
            f64::from(c.thrust_arcs.unwrap_or(0)),
            c.residual.unwrap_or(f64::NAN),
            c.eps.unwrap_or(f64::NAN),
            c.optima.len() as f64,
            u.length_m,
            u.time_s,
            u.speed_m_s,
        ]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> GridSpec {
        // 2005-06-21 and the next two days, times of flight 400 and 410 d: all feasible.
        GridSpec {
            first_depart_mjd2000: 1998.0,
            last_depart_mjd2000: 2000.0,
            depart_step_days: 1.0,
            tof_min_days: 400.0,
            tof_max_days: 410.0,
            tof_step_days: 10.0,
            m0_kg: 1500.0,
            thrust_n: 0.6,
            isp_s: 3000.0,
            restarts: 8,
            seed: 1,
        }
    }

    #[test]
    fn a_small_grid_converges_and_resumes_to_the_same_cells() {
        let spec = small();
        let dir = tempfile::tempdir().unwrap();
        let full = build(&spec, &dir.path().join("full"), 1, &|_| {}, &|| false).unwrap();
        assert_eq!(full.cells.len(), 6);
        assert!(
            full.cells.iter().all(|c| c.converged && c.residual.unwrap() <= 1e-9),
            "{:?}",
            full.cells
        );
        // Stopped after the first departure, then resumed: the same cells, bit for bit.
        let part = dir.path().join("part");
        let done = std::sync::atomic::AtomicUsize::new(0);
        let stopped = build(
            &spec,
            &part,
            1,
            &|p| done.store(p.rows_done, Ordering::Relaxed),
            &|| done.load(Ordering::Relaxed) >= 1,
        );
        assert!(matches!(stopped, Err(DatasetError::Interrupted)));
        let resumed = build(&spec, &part, 1, &|_| {}, &|| false).unwrap();
        assert_eq!(resumed.resumed_rows, 1);
        assert_eq!(resumed.cells, full.cells);
        // A torn last line is dropped and its departure redone.
        let ck = part.join(CHECKPOINT);
        let text = fs::read_to_string(&ck).unwrap();
        fs::write(&ck, &text[..text.len() - 40]).unwrap();
        let again = build(&spec, &part, 1, &|_| {}, &|| false).unwrap();
        assert_eq!(again.resumed_rows, 2);
        assert_eq!(again.cells, full.cells);
    }

    #[test]
    fn another_grid_in_the_same_folder_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small();
        spec.last_depart_mjd2000 = spec.first_depart_mjd2000;
        spec.tof_max_days = spec.tof_min_days;
        build(&spec, dir.path(), 1, &|_| {}, &|| false).unwrap();
        spec.thrust_n = 0.5;
        assert!(matches!(
            build(&spec, dir.path(), 1, &|_| {}, &|| false),
            Err(DatasetError::OtherGrid(_))
        ));
    }

    #[test]
    fn bad_grids_are_refused_before_work() {
        let mut spec = small();
        spec.tof_step_days = 0.0;
        assert!(matches!(spec.validate(), Err(DatasetError::Grid(_))));
        let mut spec = small();
        spec.depart_step_days = 1e-6;
        assert!(matches!(spec.validate(), Err(DatasetError::Grid(_))));
        let mut spec = small();
        spec.thrust_n = -0.6;
        assert!(matches!(
            spec.validate(),
            Err(DatasetError::Problem(RestartsError::Problem(ProblemError::Thrust)))
        ));
        let mut spec = small();
        spec.last_depart_mjd2000 = 19_000.0;
        assert!(matches!(
            spec.validate(),
            Err(DatasetError::Problem(RestartsError::Problem(ProblemError::Epoch)))
        ));
    }
}
