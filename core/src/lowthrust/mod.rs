//! Low-thrust transfers by the indirect method: Pontryagin's minimum principle on 3-D
//! heliocentric two-body motion with a thrust-limited, mass-expelling engine, solved by
//! single shooting on the initial costates.
//!
//! - [`dynamics`]: the state-costate system, the Hamiltonian, the switching function and the
//!   optimal control (fuel with pykep's logarithmic smoothing, energy, time), and its
//!   variational equations.
//! - [`dop853`]: adaptive DOP853 integration with the throttle switches located at step ends.
//! - [`problem`]: a request in SI units, its validation, and the non-dimensional units
//!   (1 AU, `mu` = 1, the initial mass).
//! - [`shooting`]: boundary residuals and their exact Jacobian from the variational equations.
//! - [`multiple`]: multiple shooting (up to four segments) for long flights, with each
//!   segment's full state-transition matrix.
//! - [`newton`]: Powell's dogleg trust-region Newton method.
//! - [`solve`]: the smoothing continuation, the checks and the sampled trajectory.
//! - [`restarts`]: pykep-style random starts through the same solver (the baseline).
//! - [`guess`]: the low-thrust model's image and the solver: what a request fixes in it, and
//!   the start its first column gives.
//!
//! A solution counts as converged when `max |F| <= 1e-9` (non-dimensional), `lambda0 > 0`, the
//! Hamiltonian is constant along the arc to [`solve::HAMILTONIAN_TOL`] and the throttle is
//! bang-bang outside the smoothing layer to [`solve::THROTTLE_TOL`].

pub mod dop853;
pub mod dynamics;
pub mod guess;
pub mod multiple;
pub mod newton;
pub mod problem;
pub mod restarts;
pub mod shooting;
pub mod solve;

#[cfg(test)]
mod tests;

pub use dynamics::Objective;
pub use problem::{Arrival, Problem, ProblemError, Spacecraft};
pub use restarts::{Restarts, RestartsError, random_restarts, random_start, solve_start};
pub use shooting::Shooting;
pub use solve::{Node, Solution, SolveOptions, for_each_node, sample, solve_from};
