//! Multiple shooting for long flights: the arc is cut into `K` segments of equal time, and the
//! state-costates at the `K - 1` inner nodes become unknowns beside the initial costates, so
//! that no single propagation spans the whole (sensitive) flight.
//!
//! Unknowns `z = [x (8), Y_1 (14), ..., Y_{K-1} (14)]` with `x` as in
//! [`shooting`](super::shooting); residuals
//!
//! ```text
//!   d_k = Phi_k(Y_k) - Y_{k+1}     k = 0..K-2, Y_0 = [r0, v0, 1, x[..7]]   (continuity, 14 each)
//!   [ r(tf) - r_f, v(tf) - v_f, lambda_m(tf), |x|^2 - 1 ]                   (boundary, 8)
//! ```
//!
//! Each segment's Jacobian block is its full 14 x 14 state-transition matrix with the
//! sensitivity to `lambda0` as a fifteenth column. Fixed final time only (fuel and energy).

use super::dop853::{self, PropagationError, StepStats};
use super::dynamics::{self, DIM, Objective};
use super::shooting::{MAX_UNKNOWNS, Shooting, switch_event};
use super::solve::{self, Failure, Solution, SolveOptions};

/// Most segments.
pub const MAX_SEGMENTS: usize = 4;

/// Most unknowns: 8 costate components and 14 per inner node.
pub const MAX_MS_UNKNOWNS: usize = 8 + DIM * (MAX_SEGMENTS - 1);

/// State with the 14 columns of the state-transition matrix and the `lambda0` column.
const FULL_DIM: usize = DIM * 16;

type Vector = [f64; MAX_MS_UNKNOWNS];
type Matrix = [[f64; MAX_MS_UNKNOWNS]; MAX_MS_UNKNOWNS];

/// Why a multiple-shooting request cannot be set up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum MultipleShootingError {
    /// The segment count is 0 or more than [`MAX_SEGMENTS`].
    Segments,
    /// Minimum time has a free final time: single shooting only.
    FreeTime,
}

impl core::fmt::Display for MultipleShootingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            MultipleShootingError::Segments => "segments must be 1 to 4",
            MultipleShootingError::FreeTime => "multiple shooting needs a fixed time of flight (fuel or energy)",
        })
    }
}

impl core::error::Error for MultipleShootingError {}

fn unknowns(segments: usize) -> usize {
    8 + DIM * (segments - 1)
}

/// The inner nodes of the arc of decision `x` at smoothing `eps`, by propagation, as the
/// start of the unknowns.
fn start_nodes(
    shooting: &Shooting,
    segments: usize,
    x: &[f64; MAX_UNKNOWNS],
    eps: f64,
) -> Result<Vector, PropagationError> {
    let p = shooting.params(x, eps);
    let mut z = [0.0; MAX_MS_UNKNOWNS];
    z[..8].copy_from_slice(&x[..8]);
    let mut y = shooting.initial(x);
    let dt = shooting.tof / segments as f64;
    for k in 1..segments {
        dop853::propagate(
            &mut y,
            dt,
            |s: &[f64; DIM], o: &mut [f64; DIM]| dynamics::rhs(s, &p, o),
            switch_event(&p),
            DIM,
            &shooting.tol,
            0.0,
        )?;
        z[8 + DIM * (k - 1)..8 + DIM * k].copy_from_slice(&y);
    }
    Ok(z)
}

/// Residuals and Jacobian of the multiple-shooting system at `z`.
fn evaluate(
    shooting: &Shooting,
    segments: usize,
    z: &Vector,
    eps: f64,
) -> Result<(Vector, Matrix, StepStats), PropagationError> {
    let mut x = [0.0; MAX_UNKNOWNS];
    x[..8].copy_from_slice(&z[..8]);
    let p = shooting.params(&x, eps);
    let dt = shooting.tof / segments as f64;
    let mut f = [0.0; MAX_MS_UNKNOWNS];
    let mut j = [[0.0; MAX_MS_UNKNOWNS]; MAX_MS_UNKNOWNS];
    let mut stats = StepStats::default();
    for k in 0..segments {
        let mut s = [0.0; FULL_DIM];
        if k == 0 {
            s[..DIM].copy_from_slice(&shooting.initial(&x));
        } else {
            s[..DIM].copy_from_slice(&z[8 + DIM * (k - 1)..8 + DIM * k]);
        }
        for c in 0..DIM {
            s[DIM * (c + 1) + c] = 1.0;
        }
        let (st, _) = dop853::propagate(
            &mut s,
            dt,
            |st: &[f64; FULL_DIM], o: &mut [f64; FULL_DIM]| dynamics::tangent(st, &p, Some(DIM), o),
            switch_event(&p).map(|g| {
                move |st: &[f64; FULL_DIM]| {
                    let mut y = [0.0; DIM];
                    y.copy_from_slice(&st[..DIM]);
                    g(&y)
                }
            }),
            DIM,
            &shooting.tol,
            0.0,
        )?;
        stats.add(&st);
        // d(end)/d(start) column c is s[DIM (c + 1)..]; d(end)/d(lambda0) is column DIM.
        let column = |c: usize, i: usize| s[DIM * (c + 1) + i];
        // Columns of the unknowns this segment's start depends on: x's costates (k = 0) or
        // all of Y_k, and lambda0 always.
        let start_col = |c: usize| -> Option<usize> {
            if k == 0 {
                (c >= 7).then(|| c - 7)
            } else {
                Some(8 + DIM * (k - 1) + c)
            }
        };
        if k + 1 < segments {
            let row = DIM * k;
            for i in 0..DIM {
                f[row + i] = s[i] - z[8 + DIM * k + i];
                for c in 0..DIM {
                    if let Some(col) = start_col(c) {
                        j[row + i][col] = column(c, i);
                    }
                }
                j[row + i][7] += column(DIM, i);
                j[row + i][8 + DIM * k + i] = -1.0;
            }
        } else {
            let row = DIM * k;
            let rows: [usize; 7] = [0, 1, 2, 3, 4, 5, 13];
            for (r, &i) in rows.iter().enumerate() {
                f[row + r] = match i {
                    0..=2 => s[i] - shooting.rf[i],
                    3..=5 => s[i] - shooting.vf[i - 3],
                    _ => s[13],
                };
                for c in 0..DIM {
                    if let Some(col) = start_col(c) {
                        j[row + r][col] = column(c, i);
                    }
                }
                j[row + r][7] += column(DIM, i);
            }
            f[row + 7] = z[..8].iter().map(|v| v * v).sum::<f64>() - 1.0;
            for c in 0..8 {
                j[row + 7][c] = 2.0 * z[c];
            }
        }
    }
    Ok((f, j, stats))
}

/// Whether `shooting` can be solved with `segments` segments.
pub fn check(shooting: &Shooting, segments: usize) -> Result<(), MultipleShootingError> {
    if segments == 0 || segments > MAX_SEGMENTS {
        return Err(MultipleShootingError::Segments);
    }
    if shooting.problem.objective == Objective::Time {
        return Err(MultipleShootingError::FreeTime);
    }
    Ok(())
}

/// Solves the shooting problem from `start` by multiple shooting with `segments` segments
/// (1 is single shooting's system, solved the same way), with the same continuation and
/// checks as [`solve::solve_shooting`]. The inner nodes start on the arc of `start`.
pub fn solve_multiple(
    shooting: &Shooting,
    segments: usize,
    start: &[f64; MAX_UNKNOWNS],
    options: &SolveOptions,
) -> Result<Solution, MultipleShootingError> {
    check(shooting, segments)?;
    let (coarse, _) = options.shootings(shooting);
    match start_nodes(&coarse, segments, start, first_eps(shooting, options)) {
        Ok(z) => solve_multiple_from_nodes(shooting, segments, &z, options),
        Err(e) => {
            let mut sol = Solution::empty(8, start);
            sol.failure = Some(Failure::Propagation(e));
            Ok(sol)
        }
    }
}

/// The smoothing the continuation starts from.
fn first_eps(shooting: &Shooting, options: &SolveOptions) -> f64 {
    match shooting.problem.objective {
        Objective::Fuel => libm::fmax(options.eps_start, options.eps_final),
        _ => 1.0,
    }
}

/// [`solve_multiple`] from given unknowns `z = [x (8), Y_1 (14), ..., Y_{K-1} (14)]` (module
/// docs, the solver's units): the inner nodes from a guess of the whole arc (a low-thrust
/// model's image, [`super::guess::multiple_start_from_image`]) rather than propagated from
/// `x`. Entries past the `8 + 14 (K - 1)` unknowns are ignored.
pub fn solve_multiple_from_nodes(
    shooting: &Shooting,
    segments: usize,
    start: &[f64; MAX_MS_UNKNOWNS],
    options: &SolveOptions,
) -> Result<Solution, MultipleShootingError> {
    check(shooting, segments)?;
    let n = unknowns(segments);
    let mut x = [0.0; MAX_UNKNOWNS];
    x[..8].copy_from_slice(&start[..8]);
    x[8] = shooting.tof;
    let mut sol = Solution::empty(8, &x);
    let (coarse, fine) = options.shootings(shooting);
    let mut z = [0.0; MAX_MS_UNKNOWNS];
    z[..n].copy_from_slice(&start[..n]);
    let reached = solve::continuation(
        shooting.problem.objective,
        options,
        n,
        &mut z,
        &mut sol,
        |zt, eps, last, _| {
            evaluate(if last { &fine } else { &coarse }, segments, zt, eps).map(|(f, j, s)| (f, Some(j), s))
        },
    );
    sol.x = [0.0; MAX_UNKNOWNS];
    sol.x[..8].copy_from_slice(&z[..8]);
    match reached {
        Ok(eps) => {
            sol.eps = eps;
            solve::finish(&fine, &mut sol);
        }
        Err(failure) => sol.failure = Some(failure),
    }
    Ok(sol)
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;

    pub fn start(s: &Shooting, segments: usize, x: &[f64; MAX_UNKNOWNS], eps: f64) -> Vector {
        start_nodes(s, segments, x, eps).unwrap()
    }

    pub fn evaluate(s: &Shooting, segments: usize, z: &Vector, eps: f64) -> (Vector, Matrix, StepStats) {
        super::evaluate(s, segments, z, eps).unwrap()
    }
}
