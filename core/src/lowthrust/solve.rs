//! From a costate guess to a checked optimal transfer: the smoothing continuation, the
//! checks a solution must pass, the trajectory's nodes, and pykep's random starts.

use super::dop853::{self, PropagationError, StepStats, Tolerances};
use super::dynamics::{self, DIM, Objective};
use super::newton::{self, NewtonStop};
use super::problem::{Problem, ProblemError};
use super::shooting::{MAX_UNKNOWNS, Shooting};

/// How hard and how far to solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    /// The smoothing the fuel continuation ends at (dimensionless).
    pub eps_final: f64,
    /// The smoothing it starts at: 1 (minimum energy) from a random start; `eps_final` for a
    /// start that already solves a nearby request.
    pub eps_start: f64,
    /// A solution's `max |F|` (non-dimensional) must not exceed this.
    pub residual_tol: f64,
    /// `max |F|` at which an intermediate smoothing level counts as solved (the next level
    /// starts from it, so it need not be tight).
    pub level_residual_tol: f64,
    /// Propagations allowed per smoothing level.
    pub evaluations_per_level: u32,
    /// Integrator tolerances of the final level and of the checks.
    pub tol: Tolerances,
    /// Integrator tolerances of the intermediate levels.
    pub level_tol: Tolerances,
    /// Shooting segments: 1 (single shooting) to [`MAX_SEGMENTS`](super::multiple::MAX_SEGMENTS)
    /// (multiple shooting, fixed time of flight only), for starts solved through
    /// [`solve_start`](super::restarts::solve_start).
    pub segments: usize,
}

impl SolveOptions {
    /// `shooting` with the intermediate levels' tolerances and with the final level's.
    pub fn shootings(&self, shooting: &Shooting) -> (Shooting, Shooting) {
        (
            Shooting {
                tol: self.level_tol,
                ..*shooting
            },
            Shooting {
                tol: self.tol,
                ..*shooting
            },
        )
    }
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            eps_final: 1e-5,
            eps_start: 1.0,
            residual_tol: 1e-9,
            level_residual_tol: 1e-4,
            evaluations_per_level: 150,
            tol: Tolerances::default(),
            level_tol: Tolerances {
                rtol: 1e-6,
                atol: 1e-6,
                ..Tolerances::default()
            },
            segments: 1,
        }
    }
}

/// A solution's Hamiltonian may vary along the arc by at most this, relative to `max(1, |H|)`.
pub const HAMILTONIAN_TOL: f64 = 1e-8;

/// Outside the smoothing layer (`|rho| > 1000 eps`) the throttle must lie within this of the
/// bang-bang law (1 where `rho < 0`, else 0).
pub const THROTTLE_TOL: f64 = 1e-3;

/// Nodes at which the checks sample a solution.
pub const CHECK_NODES: usize = 65;

/// Why a start did not give a solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Failure {
    /// Newton's method did not converge at smoothing level `eps` (the continuation could not
    /// go on).
    NotConverged,
    /// The propagation failed (non-finite state, step limit).
    Propagation(PropagationError),
    /// `lambda0 <= 0`: the costates maximise the cost.
    Multiplier,
    /// The Hamiltonian drifts along the arc by more than [`HAMILTONIAN_TOL`].
    Hamiltonian,
    /// The throttle disagrees with the switching function (not bang-bang outside the layer).
    Throttle,
    /// Minimum time: the free final time converged to zero or below.
    TimeOfFlight,
}

impl Failure {
    /// A short reason for reports.
    pub const fn reason(self) -> &'static str {
        match self {
            Failure::NotConverged => "newton did not converge",
            Failure::Propagation(PropagationError::NonFinite) => "propagation became non-finite",
            Failure::Propagation(PropagationError::StepLimit) => "propagation reached the step limit",
            Failure::Propagation(PropagationError::StepTooSmall) => "propagation step too small",
            Failure::Multiplier => "lambda0 <= 0 (a maximum, not a minimum)",
            Failure::Hamiltonian => "hamiltonian not constant along the arc",
            Failure::Throttle => "throttle disagrees with the switching function",
            Failure::TimeOfFlight => "the free time of flight is not positive",
        }
    }
}

/// The result of solving from one start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution {
    /// Whether every check passed.
    pub converged: bool,
    /// Why not, if not.
    pub failure: Option<Failure>,
    /// The decision vector `[lambda_r, lambda_v, lambda_m, lambda0 (, tf)]`, non-dimensional.
    pub x: [f64; MAX_UNKNOWNS],
    /// Its length: 8, or 9 for minimum time.
    pub unknowns: usize,
    /// Final mass, kg.
    pub m_final_kg: f64,
    /// Time of flight, s.
    pub tof_s: f64,
    /// `max |F|` at the end (non-dimensional).
    pub residual: f64,
    /// Maximal intervals with `rho < 0` (full-throttle arcs; 1 for minimum time).
    pub thrust_arcs: u32,
    /// The smoothing reached.
    pub eps: f64,
    /// Accepted Newton steps over all levels.
    pub iterations: u32,
    /// Smoothing levels solved.
    pub levels: u32,
    /// Propagations of the shooting problem.
    pub propagations: u32,
    /// Of those, the ones with the variational equations (for an exact Jacobian).
    pub jacobians: u32,
    /// Integrator counts over every propagation.
    pub integrator: StepStats,
    /// Largest `|H - H(0)| / max(1, |H(0)|)` over the check nodes.
    pub hamiltonian_drift: f64,
    /// Largest throttle deviation from bang-bang outside the smoothing layer.
    pub throttle_deviation: f64,
}

impl Solution {
    pub(crate) fn empty(n: usize, x: &[f64; MAX_UNKNOWNS]) -> Solution {
        Solution {
            converged: false,
            failure: None,
            x: *x,
            unknowns: n,
            m_final_kg: f64::NAN,
            tof_s: f64::NAN,
            residual: f64::INFINITY,
            thrust_arcs: 0,
            eps: f64::NAN,
            iterations: 0,
            levels: 0,
            propagations: 0,
            jacobians: 0,
            integrator: StepStats::default(),
            hamiltonian_drift: f64::NAN,
            throttle_deviation: f64::NAN,
        }
    }
}

/// One sampled point of a solution.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Node {
    /// Time since departure, s.
    pub t_s: f64,
    /// Position, m.
    pub r_m: [f64; 3],
    /// Velocity, m/s.
    pub v_m_s: [f64; 3],
    /// Mass, kg.
    pub m_kg: f64,
    /// Throttle in [0, 1].
    pub throttle: f64,
    /// Thrust direction (unit vector).
    pub direction: [f64; 3],
    /// Switching function (dimensionless).
    pub rho: f64,
    /// Hamiltonian (non-dimensional).
    pub hamiltonian: f64,
}

/// Fills `nodes` at equal times from departure to arrival along the solution `x` at smoothing
/// `eps`; returns the integrator counts and the thrust arcs met.
pub fn sample(
    shooting: &Shooting,
    x: &[f64],
    eps: f64,
    nodes: &mut [Node],
) -> Result<(StepStats, u32), PropagationError> {
    let count = nodes.len();
    for_each_node(shooting, x, eps, count, |k, node, _| {
        if let Some(n) = nodes.get_mut(k) {
            *n = *node;
        }
    })
}

/// Calls `each(k, node, y)` at `count` equal times from departure to arrival along the
/// solution `x` at smoothing `eps`, with `y` the state-costate there in the solver's units
/// (`[r, v, m, lambda_r, lambda_v, lambda_m]`); returns the integrator counts and the thrust
/// arcs met.
pub fn for_each_node(
    shooting: &Shooting,
    x: &[f64],
    eps: f64,
    count: usize,
    mut each: impl FnMut(usize, &Node, &[f64; DIM]),
) -> Result<(StepStats, u32), PropagationError> {
    let p = shooting.params(x, eps);
    let u = &shooting.units;
    let mut y = shooting.initial(x);
    let tf = shooting.final_time(x);
    let mut total = StepStats::default();
    let mut h = 0.0;
    let mut arcs = u32::from(dynamics::switching(&y, &p) < 0.0 || p.objective == Objective::Time);
    let mut t = 0.0;
    for k in 0..count {
        let tk = if count > 1 {
            tf * k as f64 / (count - 1) as f64
        } else {
            0.0
        };
        let (stats, h_next) = dop853::propagate(
            &mut y,
            tk - t,
            |s: &[f64; DIM], o: &mut [f64; DIM]| dynamics::rhs(s, &p, o),
            super::shooting::switch_event(&p),
            DIM,
            &shooting.tol,
            h,
        )?;
        if stats.steps > 0 {
            h = h_next;
        }
        t = tk;
        total.add(&stats);
        arcs += stats.falls;
        let c = dynamics::control(&y, &p);
        let mut dir = [0.0; 3];
        if c.lv_norm > 0.0 {
            for i in 0..3 {
                dir[i] = -y[10 + i] / c.lv_norm;
            }
        }
        let node = Node {
            t_s: tk * u.time_s,
            r_m: [y[0] * u.length_m, y[1] * u.length_m, y[2] * u.length_m],
            v_m_s: [y[3] * u.speed_m_s, y[4] * u.speed_m_s, y[5] * u.speed_m_s],
            m_kg: y[6] * u.mass_kg,
            throttle: c.u,
            direction: dir,
            rho: c.rho,
            hamiltonian: dynamics::hamiltonian(&y, &p),
        };
        each(k, &node, &y);
    }
    Ok((total, arcs))
}

/// Solves `problem` from the decision vector `start` (see [`Shooting`]): the fuel objective
/// continues its smoothing from `options.eps_start` down to `options.eps_final`, the energy
/// objective solves at `eps = 1`, the time objective at full throttle. A start that does not
/// lead to a checked solution is a result (`converged: false` with the reason), not an error.
pub fn solve_from(
    problem: &Problem,
    start: &[f64; MAX_UNKNOWNS],
    options: &SolveOptions,
) -> Result<Solution, ProblemError> {
    let shooting = Shooting::new(problem, options.tol)?;
    Ok(solve_shooting(&shooting, start, options))
}

/// [`solve_from`] on a prepared [`Shooting`].
pub fn solve_shooting(shooting: &Shooting, start: &[f64; MAX_UNKNOWNS], options: &SolveOptions) -> Solution {
    let n = shooting.unknowns();
    let mut x = *start;
    let mut sol = Solution::empty(n, &x);
    let (coarse, fine) = options.shootings(shooting);
    let reached = continuation(
        shooting.problem.objective,
        options,
        n,
        &mut x,
        &mut sol,
        |xt, eps, last, jac| {
            let s = if last { &fine } else { &coarse };
            if jac {
                s.evaluate(xt, eps).map(|e| (e.f, Some(e.jac), e.stats))
            } else {
                s.residuals(xt, eps).map(|(f, stats)| (f, None, stats))
            }
        },
    );
    sol.x = x;
    match reached {
        Ok(eps) => {
            sol.eps = eps;
            finish(&fine, &mut sol);
        }
        Err(failure) => sol.failure = Some(failure),
    }
    sol
}

/// The smoothing continuation on any shooting formulation with `n` unknowns in `z`:
/// `eval(z, eps, last, jac)` gives the residuals, their Jacobian when `jac` (it may give it
/// unasked) and the integrator's counts (`last`: the final level, at the tight tolerances).
/// Returns the smoothing reached, with `z` at its solution.
pub(crate) fn continuation<const N: usize, E>(
    objective: Objective,
    options: &SolveOptions,
    n: usize,
    z: &mut [f64; N],
    sol: &mut Solution,
    mut eval: E,
) -> Result<f64, Failure>
where
    E: FnMut(&[f64; N], f64, bool, bool) -> Result<([f64; N], Option<[[f64; N]; N]>, StepStats), PropagationError>,
{
    let (eps_first, eps_last) = match objective {
        Objective::Fuel => (libm::fmax(options.eps_start, options.eps_final), options.eps_final),
        Objective::Energy | Objective::Time => (1.0, 1.0),
    };
    let mut last_error = None;
    let mut level = |z: &mut [f64; N], eps: f64, last: bool, sol: &mut Solution| {
        let tol = if last {
            options.residual_tol
        } else {
            options.level_residual_tol
        };
        let outcome = newton::solve(
            n,
            z,
            &mut None,
            tol,
            options.evaluations_per_level,
            |zt, jac| match eval(zt, eps, last, jac) {
                Ok((f, j, stats)) => {
                    sol.integrator.add(&stats);
                    Some((f, j))
                }
                Err(err) => {
                    last_error = Some(err);
                    None
                }
            },
        );
        sol.propagations += outcome.evaluations;
        sol.jacobians += outcome.jacobians;
        sol.iterations += outcome.iterations;
        sol.residual = outcome.residual;
        outcome.stop == NewtonStop::Converged
    };
    // Shrink eps by `factor`; a failed level is retried from the last solved one with a
    // gentler factor, a quick one lets the next step grow.
    let mut eps = eps_first;
    let mut solved_eps = f64::NAN;
    let mut factor: f64 = 0.1;
    loop {
        let mut trial = *z;
        if level(&mut trial, eps, eps <= eps_last, sol) {
            *z = trial;
            solved_eps = eps;
            sol.levels += 1;
            if eps <= eps_last {
                return Ok(solved_eps);
            }
            if sol.iterations > 0 && factor > 1e-2 {
                factor = libm::fmax(factor * factor, 1e-2);
            }
            eps = libm::fmax(eps * factor, eps_last);
        } else {
            if solved_eps.is_nan() {
                *z = trial;
                return Err(last_error.map_or(Failure::NotConverged, Failure::Propagation));
            }
            factor = libm::sqrt(factor);
            if factor > 0.9 {
                sol.eps = solved_eps;
                return Err(Failure::NotConverged);
            }
            eps = libm::fmax(solved_eps * factor, eps_last);
        }
    }
}

/// Final mass, time and the checks of a converged decision vector.
pub(crate) fn finish(shooting: &Shooting, sol: &mut Solution) {
    let mut nodes = [Node::default(); CHECK_NODES];
    let (stats, arcs) = match sample(shooting, &sol.x, sol.eps, &mut nodes) {
        Ok(v) => v,
        Err(e) => {
            sol.failure = Some(Failure::Propagation(e));
            return;
        }
    };
    sol.integrator.add(&stats);
    sol.thrust_arcs = arcs;
    let last = nodes[CHECK_NODES - 1];
    sol.m_final_kg = last.m_kg;
    sol.tof_s = last.t_s;
    let h0 = nodes[0].hamiltonian;
    sol.hamiltonian_drift = nodes
        .iter()
        .map(|n| libm::fabs(n.hamiltonian - h0))
        .fold(0.0, libm::fmax)
        / libm::fmax(1.0, libm::fabs(h0));
    let fuel = shooting.problem.objective == Objective::Fuel;
    sol.throttle_deviation = if fuel {
        nodes
            .iter()
            .filter(|n| libm::fabs(n.rho) > 1e3 * sol.eps)
            .map(|n| libm::fabs(n.throttle - if n.rho < 0.0 { 1.0 } else { 0.0 }))
            .fold(0.0, libm::fmax)
    } else {
        0.0
    };
    sol.failure = if sol.x[7] <= 0.0 {
        Some(Failure::Multiplier)
    } else if shooting.final_time(&sol.x) <= 0.0 {
        Some(Failure::TimeOfFlight)
    } else if sol.hamiltonian_drift.is_nan() || sol.hamiltonian_drift > HAMILTONIAN_TOL {
        Some(Failure::Hamiltonian)
    } else if sol.throttle_deviation.is_nan() || sol.throttle_deviation > THROTTLE_TOL {
        Some(Failure::Throttle)
    } else {
        None
    };
    sol.converged = sol.failure.is_none();
}
