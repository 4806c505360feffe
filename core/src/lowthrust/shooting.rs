//! Single shooting: the boundary residuals of a costate guess and their exact Jacobian from the
//! variational equations.
//!
//! Decision vector (pykep's): `x = [lambda_r (3), lambda_v (3), lambda_m, lambda0]`, and for
//! [`Objective::Time`] the final time `tf` (in time units) as `x[8]`. Residuals, all
//! non-dimensional:
//!
//! ```text
//!   F = [ r(tf) - r_T,  v(tf) - v_T,  lambda_m(tf),  |x[..8]|^2 - 1  (, H(tf) - lr.v_T - lv.a_T) ]
//! ```
//!
//! The Jacobian's columns for the costates are columns 7..14 of the 14 x 14 state-transition
//! matrix, with the sensitivity to `lambda0` as an eighth column (`S' = A S + df/dl0`); the
//! column for `tf` is `dF/dtf` from the dynamics and the target's motion.

use super::dop853::{self, PropagationError, StepStats, Tolerances};
use super::dynamics::{self, DIM, Objective, Params};
use super::problem::{Arrival, Problem, Units};
use crate::constants::DAY_S;
use crate::ephemeris;

/// Most unknowns of a shooting problem (eight costate components and the final time).
pub const MAX_UNKNOWNS: usize = 9;

/// Variational state: `y` and eight sensitivity columns.
const VAR_DIM: usize = DIM * 9;

/// The non-dimensional boundary-value problem of one request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shooting {
    /// The request.
    pub problem: Problem,
    /// Its units.
    pub units: Units,
    /// Departure position and velocity, units.
    pub r0: [f64; 3],
    /// Departure velocity, units.
    pub v0: [f64; 3],
    /// Arrival position (fixed target), units.
    pub rf: [f64; 3],
    /// Arrival velocity (fixed target), units.
    pub vf: [f64; 3],
    /// Time of flight (the first guess for minimum time), units.
    pub tof: f64,
    /// Integrator tolerances.
    pub tol: Tolerances,
}

/// The target at the final time, units: position, velocity, and the velocity and acceleration
/// that the transversality condition sees (zero for a fixed target).
pub type Target = ([f64; 3], [f64; 3], [f64; 3], [f64; 3]);

/// One evaluation of the residuals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evaluation {
    /// The residuals (`n` of them).
    pub f: [f64; MAX_UNKNOWNS],
    /// `dF/dx`, row-major, `n x n` used.
    pub jac: [[f64; MAX_UNKNOWNS]; MAX_UNKNOWNS],
    /// The state-costate at `tf`.
    pub y_final: [f64; DIM],
    /// Integrator counts.
    pub stats: StepStats,
}

impl Shooting {
    /// The shooting problem of `problem` (validated first).
    pub fn new(problem: &Problem, tol: Tolerances) -> Result<Shooting, super::problem::ProblemError> {
        problem.validate()?;
        let units = problem.units();
        let (r0, v0) = units.scale_state(&problem.r0_m, &problem.v0_m_s);
        let (rf, vf) = units.scale_state(&problem.rf_m, &problem.vf_m_s);
        Ok(Shooting {
            problem: *problem,
            units,
            r0,
            v0,
            rf,
            vf,
            tof: problem.tof_s / units.time_s,
            tol,
        })
    }

    /// Number of unknowns and residuals: 8, or 9 for minimum time.
    pub fn unknowns(&self) -> usize {
        if self.problem.objective == Objective::Time {
            9
        } else {
            8
        }
    }

    /// The system's constants at smoothing `eps` for decision `x`.
    pub fn params(&self, x: &[f64], eps: f64) -> Params {
        self.units.params(&self.problem, eps, x[7])
    }

    /// The final time of decision `x`, units.
    pub fn final_time(&self, x: &[f64]) -> f64 {
        if self.problem.objective == Objective::Time {
            x[8]
        } else {
            self.tof
        }
    }

    /// The state-costate at departure for decision `x`.
    pub fn initial(&self, x: &[f64]) -> [f64; DIM] {
        let mut y = [0.0; DIM];
        y[0..3].copy_from_slice(&self.r0);
        y[3..6].copy_from_slice(&self.v0);
        y[6] = 1.0;
        y[7..14].copy_from_slice(&x[..7]);
        y
    }

    /// Whether the target moves during the free final time (minimum time to a body).
    fn moving_target(&self) -> bool {
        self.problem.objective == Objective::Time && matches!(self.problem.arrival, Arrival::Body { .. })
    }

    /// Target position and velocity at final time `tf` (units), and its velocity and
    /// two-body acceleration as seen by the transversality condition (zero for a fixed
    /// target).
    pub fn target(&self, tf: f64) -> Result<Target, PropagationError> {
        let (r, v) = match (self.moving_target(), self.problem.arrival) {
            (true, Arrival::Body { body, depart_mjd2000 }) => {
                let s = ephemeris::state(body, depart_mjd2000 + tf * self.units.time_s / DAY_S)
                    .map_err(|_| PropagationError::NonFinite)?;
                self.units.scale_state(&s.r_m.into(), &s.v_m_s.into())
            }
            _ => (self.rf, self.vf),
        };
        if !self.moving_target() {
            return Ok((r, v, [0.0; 3], [0.0; 3]));
        }
        let rn = libm::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
        let mut a = [0.0; 3];
        for i in 0..3 {
            a[i] = -r[i] / (rn * rn * rn);
        }
        Ok((r, v, v, a))
    }

    /// Propagates decision `x` at smoothing `eps` to its final time; the state-costate there.
    pub fn propagate(&self, x: &[f64], eps: f64) -> Result<([f64; DIM], StepStats), PropagationError> {
        let p = self.params(x, eps);
        let mut y = self.initial(x);
        let event = switch_event(&p);
        let (stats, _) = dop853::propagate(
            &mut y,
            self.final_time(x),
            |s: &[f64; DIM], o: &mut [f64; DIM]| dynamics::rhs(s, &p, o),
            event,
            DIM,
            &self.tol,
            0.0,
        )?;
        Ok((y, stats))
    }

    /// The residuals at decision `x` and smoothing `eps` from a propagation without the
    /// variational equations (for quasi-Newton steps), and the integrator's counts.
    pub fn residuals(&self, x: &[f64], eps: f64) -> Result<([f64; MAX_UNKNOWNS], StepStats), PropagationError> {
        let (y, stats) = self.propagate(x, eps)?;
        Ok((self.residuals_at(x, &y, &self.params(x, eps))?, stats))
    }

    /// The residuals of decision `x` whose propagation ended at `y`.
    fn residuals_at(&self, x: &[f64], y: &[f64; DIM], p: &Params) -> Result<[f64; MAX_UNKNOWNS], PropagationError> {
        let (rt, vt, vr, ar) = self.target(self.final_time(x))?;
        let mut f = [0.0; MAX_UNKNOWNS];
        for i in 0..3 {
            f[i] = y[i] - rt[i];
            f[3 + i] = y[3 + i] - vt[i];
        }
        f[6] = y[13];
        f[7] = x[..8].iter().map(|v| v * v).sum::<f64>() - 1.0;
        if self.unknowns() == 9 {
            // Transversality: H(tf) - lr.vT - lv.aT = 0 (vT, aT zero for a fixed target).
            let dot3 = |a: &[f64], b: &[f64]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            f[8] = dynamics::hamiltonian(y, p) - dot3(&y[7..10], &vr) - dot3(&y[10..13], &ar);
        }
        Ok(f)
    }

    /// Residuals and their Jacobian at decision `x` (`unknowns()` entries) and smoothing `eps`.
    pub fn evaluate(&self, x: &[f64], eps: f64) -> Result<Evaluation, PropagationError> {
        let n = self.unknowns();
        let p = self.params(x, eps);
        let mut s = [0.0; VAR_DIM];
        s[..DIM].copy_from_slice(&self.initial(x));
        for j in 0..7 {
            s[DIM * (j + 1) + 7 + j] = 1.0;
        }
        let tf = self.final_time(x);
        let (stats, _) = dop853::propagate(
            &mut s,
            tf,
            |st: &[f64; VAR_DIM], o: &mut [f64; VAR_DIM]| dynamics::tangent(st, &p, Some(7), o),
            switch_event(&p).map(|g| {
                move |st: &[f64; VAR_DIM]| {
                    let mut y = [0.0; DIM];
                    y.copy_from_slice(&st[..DIM]);
                    g(&y)
                }
            }),
            DIM,
            &self.tol,
            0.0,
        )?;
        let mut y = [0.0; DIM];
        y.copy_from_slice(&s[..DIM]);
        let (rt, _, vr, ar) = self.target(tf)?;
        let mut e = Evaluation {
            f: self.residuals_at(x, &y, &p)?,
            jac: [[0.0; MAX_UNKNOWNS]; MAX_UNKNOWNS],
            y_final: y,
            stats,
        };
        // Rows 0..6 and 6 (lambda_m) from the sensitivity columns.
        for j in 0..8 {
            let col = &s[DIM * (j + 1)..DIM * (j + 2)];
            for (i, c) in col.iter().take(6).enumerate() {
                e.jac[i][j] = *c;
            }
            e.jac[6][j] = col[13];
            e.jac[7][j] = 2.0 * x[j];
        }
        if n == 9 {
            let mut f = [0.0; DIM];
            dynamics::rhs(&y, &p, &mut f);
            // Transversality: H(tf) - lr.vT - lv.aT = 0 (vT, aT zero for a fixed target).
            let dot3 = |a: &[f64], b: &[f64]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            // dH/dy = [-lr', -lv', -lm', r', v', m'] (the costate order of y).
            let mut grad = [0.0; DIM];
            for i in 0..7 {
                grad[i] = -f[7 + i];
                grad[7 + i] = f[i];
            }
            for i in 0..3 {
                grad[7 + i] -= vr[i];
                grad[10 + i] -= ar[i];
            }
            for j in 0..8 {
                let col = &s[DIM * (j + 1)..DIM * (j + 2)];
                e.jac[8][j] = (0..DIM).map(|k| grad[k] * col[k]).sum();
            }
            // The direct dependence of H on lambda0: c1/c2 L(u), with L = 1 at u = 1.
            e.jac[8][7] += p.c1 / p.c2;
            // Column tf: the state's rate minus the target's; H itself is constant in time.
            let mut jr = [0.0; 3];
            let rn2 = dot3(&rt, &rt);
            let rn = libm::sqrt(rn2);
            let rv = dot3(&rt, &vr);
            for i in 0..3 {
                jr[i] = -(vr[i] / (rn2 * rn) - 3.0 * rt[i] * rv / (rn2 * rn2 * rn));
            }
            for i in 0..3 {
                e.jac[i][8] = f[i] - vr[i];
                e.jac[3 + i][8] = f[3 + i] - ar[i];
            }
            e.jac[6][8] = f[13];
            e.jac[7][8] = 0.0;
            let d = -(dot3(&f[7..10], &vr) + dot3(&y[7..10], &ar) + dot3(&f[10..13], &ar) + dot3(&y[10..13], &jr));
            e.jac[8][8] = d;
        }
        Ok(e)
    }
}

/// The switching function as the integrator's event, where the throttle can switch.
pub(crate) fn switch_event(p: &Params) -> Option<impl Fn(&[f64; DIM]) -> f64 + Copy + '_> {
    if p.objective == Objective::Time {
        None
    } else {
        Some(move |y: &[f64; DIM]| dynamics::switching(y, p))
    }
}
