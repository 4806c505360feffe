//! Random starts drawn as pykep draws them, and runs of them through the same solver,
//! continuation and checks as any other start (the baseline a learned guess is judged by).

use core::ops::ControlFlow;

use super::dynamics::Objective;
use super::multiple::{self, MultipleShootingError};
use super::problem::{Problem, ProblemError};
use super::shooting::{MAX_UNKNOWNS, Shooting};
use super::solve::{Solution, SolveOptions, solve_shooting};
use crate::rng::SplitMix64;

/// Solves from `start` by single shooting, or by multiple shooting when
/// `options.segments > 1`.
pub fn solve_start(
    shooting: &Shooting,
    start: &[f64; MAX_UNKNOWNS],
    options: &SolveOptions,
) -> Result<Solution, MultipleShootingError> {
    if options.segments == 1 {
        Ok(solve_shooting(shooting, start, options))
    } else {
        multiple::solve_multiple(shooting, options.segments, start, options)
    }
}

/// A uniform draw in [0, 1) with 53 random bits.
fn unit(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// A random start drawn as pykep's Pontryagin problems bound it: `lambda_r, lambda_v` uniform
/// in [-1, 1], `lambda_m, lambda0` in [0, 1], normalised to unit length; for minimum time the
/// final time uniform in [tof / 2, 2 tof] (units).
pub fn random_start(shooting: &Shooting, rng: &mut SplitMix64) -> [f64; MAX_UNKNOWNS] {
    let mut x = [0.0; MAX_UNKNOWNS];
    for v in x.iter_mut().take(6) {
        *v = 2.0 * unit(rng) - 1.0;
    }
    x[6] = unit(rng);
    x[7] = unit(rng);
    let n = libm::sqrt(x[..8].iter().map(|v| v * v).sum());
    for v in x.iter_mut().take(8) {
        *v /= n;
    }
    if shooting.problem.objective == Objective::Time {
        x[8] = shooting.tof * (0.5 + 1.5 * unit(rng));
    }
    x
}

/// Why a run of random starts cannot begin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RestartsError {
    /// A field of the problem.
    Problem(ProblemError),
    /// The segment count or the objective does not allow multiple shooting.
    Shooting(MultipleShootingError),
}

impl core::fmt::Display for RestartsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RestartsError::Problem(e) => e.fmt(f),
            RestartsError::Shooting(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for RestartsError {}

impl From<ProblemError> for RestartsError {
    fn from(e: ProblemError) -> Self {
        RestartsError::Problem(e)
    }
}

/// What a run of random starts found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Restarts {
    /// Starts tried.
    pub tried: u32,
    /// Starts that gave a checked solution.
    pub converged: u32,
    /// The converged solution of largest final mass (minimum time: shortest flight), if any.
    pub best: Option<Solution>,
    /// Propagations over all starts.
    pub propagations: u64,
}

/// Whether `a` is a better solution than `b` for the problem's objective.
pub fn better(objective: Objective, a: &Solution, b: &Solution) -> bool {
    match objective {
        Objective::Time => a.tof_s < b.tof_s,
        _ => a.m_final_kg > b.m_final_kg,
    }
}

/// Solves from `starts` random starts (seeded `seed`) with the same solver and checks as any
/// other start; `each` sees every start's solution and may stop the run early
/// (`ControlFlow::Break`, for example on Ctrl-C).
pub fn random_restarts<F: FnMut(u32, &Solution) -> ControlFlow<()>>(
    problem: &Problem,
    starts: u32,
    seed: u64,
    options: &SolveOptions,
    mut each: F,
) -> Result<Restarts, RestartsError> {
    let shooting = Shooting::new(problem, options.tol)?;
    if options.segments != 1 {
        // Refused before any work, not at the first start.
        multiple::check(&shooting, options.segments).map_err(RestartsError::Shooting)?;
    }
    let mut rng = SplitMix64::new(seed);
    let mut out = Restarts {
        tried: 0,
        converged: 0,
        best: None,
        propagations: 0,
    };
    for k in 0..starts {
        let x0 = random_start(&shooting, &mut rng);
        let sol = solve_start(&shooting, &x0, options).map_err(RestartsError::Shooting)?;
        out.tried += 1;
        out.propagations += u64::from(sol.propagations);
        if sol.converged {
            out.converged += 1;
            if out.best.as_ref().is_none_or(|b| better(problem.objective, &sol, b)) {
                out.best = Some(sol);
            }
        }
        if each(k, &sol).is_break() {
            break;
        }
    }
    Ok(out)
}
