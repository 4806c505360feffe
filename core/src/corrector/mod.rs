//! Refines a guessed transfer into a converged one by multiple shooting (f64, no allocator).
//!
//! ## The problem
//! A trajectory is `n` nodes `[5, n]` (rows t s, x y km, vx vy km/s), as the sampler writes
//! and the metrics read. The node times are kept; the unknowns are the node states. For each
//! of the `n - 1` segments the constraint is the DRN's midpoint defect: node `k` propagated
//! forward and node `k + 1` backward by half the segment must meet,
//!
//! ```text
//!   d_k = S (phi(X_k, t_k, +h_k/2) - phi(X_{k+1}, t_{k+1}, -h_k/2)) = 0,   h_k = t_{k+1} - t_k,
//! ```
//!
//! with `S = diag(1/AU, 1/AU, 1/(30 km/s), 1/(30 km/s))`, so `DRN = |d| / sqrt(4 (n - 1))`.
//! The boundary conditions fix the first and the last positions ([`Boundary`]): (a) those of
//! the guess, or (b) Earth at a departure date and Mars at that date plus a time of flight.
//! That leaves `4 (n - 1)` unknowns (the two end velocities and every interior state) for
//! `4 (n - 1)` equations.
//!
//! ## The method
//! Damped Newton: the Jacobian is block-bidiagonal (segment `k` touches nodes `k` and
//! `k + 1` only: `S Phi S^-1` blocks from the state transition matrices of [`dynamics`]),
//! so it is stored and solved as a band matrix (module `band`, bandwidths 5 and 5), memory linear
//! in `n` and supplied by the caller ([`workspace_len`]). Each step is shortened by halving
//! until `DRN^2` falls by the Armijo factor `1 - 2e-4 lambda`; the run stops when the DRN is
//! at most [`Settings::tolerance_drn`] (1e-10 by default) or after
//! [`Settings::max_iterations`]. Propagation is the fixed-step RK of [`crate::rk`] on any
//! [`Dynamics`] (two-body [`TwoBody`] supplied), with the same steps per half segment as the
//! DRN's onboard propagator ([`crate::metrics::DEFAULT_RK`]), so the DRN the corrector drives
//! to zero is the one the metrics report.

pub(crate) mod band;
pub mod dynamics;

pub use dynamics::{Dynamics, Mat4, State4, TwoBody, propagate_with_stm};

use crate::constants::{DAY_S, DRN_POSITION_SCALE_KM, DRN_VELOCITY_SCALE_KM_S};
use crate::ephemeris::{self, Body, EphemerisError};
use crate::metrics::{self, TrajectoryView};
use crate::rk::{self, Method, RkError};
use crate::state::{PlanarState, Vec2};
use band::{BandError, BandMatrix, band_width};

/// Lower and upper bandwidth of the Jacobian (module docs).
const KL: usize = 5;
/// Upper bandwidth.
const KU: usize = 5;
/// Scales of the four state components: km and km/s to the DRN's units.
const SCALE: [f64; 4] = [
    DRN_POSITION_SCALE_KM,
    DRN_POSITION_SCALE_KM,
    DRN_VELOCITY_SCALE_KM_S,
    DRN_VELOCITY_SCALE_KM_S,
];

/// Which boundary conditions hold the transfer in place.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Boundary {
    /// (a) Keep the guess's first and last positions and its node times (so its time of
    /// flight).
    KeepEndpoints,
    /// (b) First position = Earth (EM barycentre) at `depart_mjd2000`, last = Mars at
    /// `depart_mjd2000 + tof_s / 86,400`; the guess's node times are rescaled to span
    /// `0 ..= tof_s` (their relative spacing kept).
    Ephemeris {
        /// Departure epoch, MJD2000 days.
        depart_mjd2000: f64,
        /// Time of flight, s (> 0).
        tof_s: f64,
    },
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Settings {
    /// RK formula of the propagation.
    pub method: Method,
    /// RK steps per half segment.
    pub steps: u32,
    /// Newton iterations at most.
    pub max_iterations: u32,
    /// Converged when the DRN is at most this (dimensionless).
    pub tolerance_drn: f64,
}

impl Default for Settings {
    /// RK8 with 2 steps per half segment (the metrics' onboard propagator), 30 iterations,
    /// DRN 1e-10.
    fn default() -> Self {
        Settings {
            method: Method::Rk8,
            steps: 2,
            max_iterations: 30,
            tolerance_drn: 1e-10,
        }
    }
}

/// A converged refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Outcome {
    /// Newton iterations taken.
    pub iterations: u32,
    /// DRN of the guess after the boundary conditions were applied.
    pub initial_drn: f64,
    /// DRN of the result (at most the tolerance).
    pub drn: f64,
}

/// Why a refinement failed. Where an iterate exists (`Singular`, `NotConverged`), the
/// trajectory buffer holds the best one, whose DRN is given.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CorrectorError {
    /// The buffer is not `[5, n]` with `n >= 2`.
    BadShape,
    /// A value of the guess is NaN or infinite.
    NonFinite,
    /// A node is at the origin (no two-body motion there).
    ZeroRadius {
        /// Node index.
        node: usize,
    },
    /// Node times do not strictly increase.
    NonIncreasingTimes {
        /// Index of the first node whose time is not after its predecessor's.
        node: usize,
    },
    /// The workspace is shorter than [`workspace_len`].
    WorkspaceTooSmall {
        /// Values needed.
        needed: usize,
        /// Values given.
        got: usize,
    },
    /// The boundary conditions are unusable (the message says why).
    BadBoundary(&'static str),
    /// The ephemeris refused the departure or arrival epoch.
    Ephemeris(EphemerisError),
    /// A propagation failed (a NaN or infinite state, for example through a zero radius).
    Propagation(RkError),
    /// The Newton system was singular.
    Singular {
        /// Iteration (0-based) at which it happened.
        iteration: u32,
        /// DRN of the best iterate.
        drn: f64,
    },
    /// No convergence within the iteration cap, or the line search found no decrease.
    NotConverged {
        /// Iterations taken.
        iterations: u32,
        /// DRN of the best iterate.
        drn: f64,
    },
}

impl core::fmt::Display for CorrectorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CorrectorError::BadShape => f.write_str("corrector: a trajectory needs 5 rows of n >= 2 nodes"),
            CorrectorError::NonFinite => f.write_str("corrector: the guess holds NaN or infinity"),
            CorrectorError::ZeroRadius { node } => write!(f, "corrector: node {node} is at the origin"),
            CorrectorError::NonIncreasingTimes { node } => {
                write!(f, "corrector: node {node}'s time is not after node {}'s", node - 1)
            }
            CorrectorError::WorkspaceTooSmall { needed, got } => {
                write!(f, "corrector: workspace of {got} values, {needed} needed")
            }
            CorrectorError::BadBoundary(m) => write!(f, "corrector: boundary conditions: {m}"),
            CorrectorError::Ephemeris(e) => write!(f, "corrector: {e}"),
            CorrectorError::Propagation(e) => write!(f, "corrector: propagation: {e}"),
            CorrectorError::Singular { iteration, drn } => {
                write!(
                    f,
                    "corrector: singular Newton system at iteration {iteration} (best DRN {drn:.3e})"
                )
            }
            CorrectorError::NotConverged { iterations, drn } => {
                write!(
                    f,
                    "corrector: not converged after {iterations} iterations (best DRN {drn:.3e})"
                )
            }
        }
    }
}

impl core::error::Error for CorrectorError {}

impl From<RkError> for CorrectorError {
    fn from(e: RkError) -> Self {
        CorrectorError::Propagation(e)
    }
}

/// Unknowns (and equations) for `n` nodes: `4 (n - 1)`.
pub const fn unknowns(nodes: usize) -> usize {
    4 * nodes.saturating_sub(1)
}

/// The exact workspace length (f64 values) for `n` nodes: the band matrix `N (2 kl + ku + 1)`
/// with `N = 4 (n - 1)`, the right-hand side `N` and a copy of the iterate `4 n`. 4,540
/// values (36,320 bytes) for 64 nodes.
pub const fn workspace_len(nodes: usize) -> usize {
    let n = unknowns(nodes);
    n * band_width(KL, KU) + n + 4 * nodes
}

/// First column and count of node `k`'s unknowns (the end nodes have only their velocity).
const fn columns(k: usize, nodes: usize) -> (usize, usize) {
    if k == 0 {
        (0, 2)
    } else if k + 1 == nodes {
        (2 + 4 * (k - 1), 2)
    } else {
        (2 + 4 * (k - 1), 4)
    }
}

/// The state components node `k` lets vary: velocity only at the ends.
const fn free_components(k: usize, nodes: usize) -> core::ops::Range<usize> {
    if k == 0 || k + 1 == nodes { 2..4 } else { 0..4 }
}

fn state4(state: &PlanarState) -> State4 {
    State4::new(state.r.x, state.r.y, state.v.x, state.v.y)
}

fn planar(y: &State4) -> PlanarState {
    PlanarState {
        r: Vec2::new(y[0], y[1]),
        v: Vec2::new(y[2], y[3]),
    }
}

/// The nodes of `traj` through the metrics' view; a NaN or infinity, which a trial step can
/// produce, is the propagation error the RK would report for it.
fn view(traj: &[f64], n: usize) -> Result<TrajectoryView<'_>, RkError> {
    TrajectoryView::new(traj, n).map_err(|_| RkError::NonFinite)
}

/// The scaled defects into `out` (`4 (n - 1)` values) and the DRN: the metrics' midpoint
/// defect ([`metrics::midpoint_defect`]) under `dynamics`.
fn defects<D: Dynamics>(dynamics: &D, s: &Settings, traj: &[f64], n: usize, out: &mut [f64]) -> Result<f64, RkError> {
    let nodes = view(traj, n)?;
    let mut sum = 0.0;
    for k in 0..n - 1 {
        let d = metrics::midpoint_defect(&nodes.node(k), &nodes.node(k + 1), |node, dt_s| {
            let y = rk::integrate(
                s.method,
                |t, y: &State4| dynamics.derivative(t, y),
                node.t_s,
                state4(&node.state),
                dt_s,
                s.steps,
            )?;
            Ok::<_, RkError>(planar(&y))
        })?;
        for (i, v) in d.into_iter().enumerate() {
            out[4 * k + i] = v;
            sum += v * v;
        }
    }
    Ok(libm::sqrt(sum / (4.0 * (n - 1) as f64)))
}

/// Defects (negated, the Newton right-hand side) and the scaled Jacobian into `jac`.
fn linearise<D: Dynamics>(
    dynamics: &D,
    s: &Settings,
    traj: &[f64],
    n: usize,
    jac: &mut BandMatrix<'_>,
    rhs: &mut [f64],
) -> Result<(), CorrectorError> {
    let band = |r: Result<(), BandError>| r.map_err(|_| CorrectorError::BadShape);
    let nodes = view(traj, n)?;
    for k in 0..n - 1 {
        // The state transition matrices of the forward and the backward half, in the order
        // `midpoint_defect` propagates them.
        let mut phis = [Mat4::zeros(); 2];
        let mut half = 0;
        let d = metrics::midpoint_defect(&nodes.node(k), &nodes.node(k + 1), |node, dt_s| {
            let (y, phi) = propagate_with_stm(dynamics, s.method, s.steps, node.t_s, &state4(&node.state), dt_s)?;
            if let Some(slot) = phis.get_mut(half) {
                *slot = phi;
            }
            half += 1;
            Ok::<_, RkError>(planar(&y))
        })?;
        let [phi_f, phi_b] = phis;
        for (i, &di) in d.iter().enumerate() {
            let row = 4 * k + i;
            rhs[row] = -di;
            for (node, phi, sign) in [(k, &phi_f, 1.0), (k + 1, &phi_b, -1.0)] {
                let (c0, _) = columns(node, n);
                for (c, j) in free_components(node, n).enumerate() {
                    band(jac.set(row, c0 + c, sign * phi[(i, j)] * SCALE[j] / SCALE[i]))?;
                }
            }
        }
    }
    Ok(())
}

/// `traj = base + lambda * delta` on the free components (delta in scaled units).
fn step_to(traj: &mut [f64], base: &[f64], delta: &[f64], lambda: f64, n: usize) {
    for k in 0..n {
        let (c0, _) = columns(k, n);
        for (c, j) in free_components(k, n).enumerate() {
            let at = (j + 1) * n + k;
            traj[at] = base[j * n + k] + lambda * delta[c0 + c] * SCALE[j];
        }
    }
}

fn check_guess(traj: &[f64], n: usize) -> Result<(), CorrectorError> {
    if n < 2 || traj.len() != 5 * n {
        return Err(CorrectorError::BadShape);
    }
    if !traj.iter().all(|v| v.is_finite()) {
        return Err(CorrectorError::NonFinite);
    }
    if let Some(k) = (1..n).find(|&k| traj[k] <= traj[k - 1]) {
        return Err(CorrectorError::NonIncreasingTimes { node: k });
    }
    if let Some(k) = (0..n).find(|&k| traj[n + k] == 0.0 && traj[2 * n + k] == 0.0) {
        return Err(CorrectorError::ZeroRadius { node: k });
    }
    Ok(())
}

fn apply_boundary(traj: &mut [f64], n: usize, boundary: Boundary) -> Result<(), CorrectorError> {
    let Boundary::Ephemeris { depart_mjd2000, tof_s } = boundary else {
        return Ok(());
    };
    if !(tof_s.is_finite() && tof_s > 0.0) {
        return Err(CorrectorError::BadBoundary(
            "the time of flight must be finite and positive",
        ));
    }
    let (t0, span) = (traj[0], traj[n - 1] - traj[0]);
    for t in traj[..n].iter_mut() {
        *t = (*t - t0) / span * tof_s;
    }
    traj[n - 1] = tof_s;
    let earth = ephemeris::position_planar_km(Body::Earth, depart_mjd2000).map_err(CorrectorError::Ephemeris)?;
    let mars =
        ephemeris::position_planar_km(Body::Mars, depart_mjd2000 + tof_s / DAY_S).map_err(CorrectorError::Ephemeris)?;
    traj[n] = earth.x;
    traj[2 * n] = earth.y;
    traj[2 * n - 1] = mars.x;
    traj[3 * n - 1] = mars.y;
    Ok(())
}

/// Sets the node times of the `[5, n]` trajectory `traj` (row 0, s) uniform over its time of
/// flight, `t_k = t_0 + (t_{n-1} - t_0) k / (n - 1)`, when `t_{n-1} > t_0` (the dataset's
/// spacing), and returns whether it did. Generated time rows are close to uniform but not
/// always monotone, and boundary (a) keeps the time of flight, not every node time, so
/// `traj refine` and the firmware call this before refining; a guess whose last time is not
/// after its first keeps its times, and [`refine`] refuses it with a typed error.
pub fn uniform_node_times(traj: &mut [f64], n: usize) -> bool {
    let (Some(&t0), Some(&t1)) = (traj.first(), traj.get(n.wrapping_sub(1))) else {
        return false;
    };
    if n >= 2 && t1 > t0 {
        for (k, t) in traj.iter_mut().take(n).enumerate() {
            *t = t0 + (t1 - t0) * k as f64 / (n - 1) as f64;
        }
        true
    } else {
        false
    }
}

/// Refines the guess in `traj` (`[5, nodes]`, t s, x y km, vx vy km/s, as written by
/// [`crate::langevin::unscale`]) in place under `dynamics` and `boundary`, using `workspace`
/// (at least [`workspace_len`]`(nodes)` values).
///
/// On success `traj` holds the converged transfer (DRN at most the tolerance). On
/// [`CorrectorError::Singular`] or [`CorrectorError::NotConverged`] it holds the best iterate;
/// on the input errors it is unchanged except that [`Boundary::Ephemeris`] may have been
/// applied.
pub fn refine<D: Dynamics>(
    dynamics: &D,
    traj: &mut [f64],
    nodes: usize,
    boundary: Boundary,
    settings: &Settings,
    workspace: &mut [f64],
) -> Result<Outcome, CorrectorError> {
    let n = nodes;
    check_guess(traj, n)?;
    if settings.steps == 0 || settings.tolerance_drn.is_nan() || settings.tolerance_drn < 0.0 {
        return Err(CorrectorError::BadBoundary(
            "settings: steps must be positive and the tolerance non-negative",
        ));
    }
    let needed = workspace_len(n);
    if workspace.len() < needed {
        return Err(CorrectorError::WorkspaceTooSmall {
            needed,
            got: workspace.len(),
        });
    }
    apply_boundary(traj, n, boundary)?;
    let big = unknowns(n);
    let (band_storage, rest) = workspace.split_at_mut(big * band_width(KL, KU));
    let (rhs, rest) = rest.split_at_mut(big);
    let base = &mut rest[..4 * n];

    let mut drn = defects(dynamics, settings, traj, n, rhs)?;
    let initial_drn = drn;
    let mut iteration = 0;
    loop {
        if drn <= settings.tolerance_drn {
            return Ok(Outcome {
                iterations: iteration,
                initial_drn,
                drn,
            });
        }
        if iteration == settings.max_iterations {
            return Err(CorrectorError::NotConverged {
                iterations: iteration,
                drn,
            });
        }
        let mut jac = BandMatrix::zeroed(band_storage, big, KL, KU).map_err(|_| CorrectorError::BadShape)?;
        linearise(dynamics, settings, traj, n, &mut jac, rhs)?;
        jac.solve(rhs)
            .map_err(|_| CorrectorError::Singular { iteration, drn })?;
        base.copy_from_slice(&traj[n..]);
        // Armijo on DRN^2 with halving; `rhs` now holds the Newton step, so the trial defects
        // go to the band storage, which is rebuilt next iteration anyway.
        let mut lambda = 1.0;
        let mut accepted = None;
        for _ in 0..12 {
            step_to(traj, base, rhs, lambda, n);
            let trial = defects(dynamics, settings, traj, n, &mut band_storage[..big]);
            if let Ok(t) = trial
                && t.is_finite()
                && t * t <= (1.0 - 2e-4 * lambda) * drn * drn
            {
                accepted = Some(t);
                break;
            }
            lambda *= 0.5;
        }
        iteration += 1;
        match accepted {
            Some(t) => drn = t,
            None => {
                traj[n..].copy_from_slice(base);
                return Err(CorrectorError::NotConverged {
                    iterations: iteration,
                    drn,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests;
