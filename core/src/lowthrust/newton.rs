//! A trust-region Newton method for `F(x) = 0`: Powell's dogleg (MINPACK's `hybrj` step) with
//! an exact Jacobian at the start and Broyden's updates after it, re-evaluated exactly when
//! the steps stop reducing `|F|`. A propagation without the variational equations costs about
//! a sixth of one with them, so most steps are taken on the updated Jacobian.
//!
//! Step: the Gauss-Newton step `-J^-1 F` if it lies in the trust region, else the dogleg
//! between it and the Cauchy point along `-J^T F`. Ratio of actual to predicted reduction of
//! `|F|^2`: below 0.25 the region halves, above 0.75 it doubles; a step is taken when the
//! ratio exceeds 1e-4.

type Vector<const N: usize> = [f64; N];
type Matrix<const N: usize> = [[f64; N]; N];

/// Why the iteration stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum NewtonStop {
    /// `max |F| <= tol`.
    Converged,
    /// The iteration limit.
    IterationLimit,
    /// The trust region collapsed without progress (a local minimum of `|F|` that is not a
    /// root, or a Jacobian too poorly conditioned).
    Stalled,
    /// `F` could not be evaluated at the start.
    Failed,
}

/// Outcome of one solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonOutcome {
    /// How it stopped.
    pub stop: NewtonStop,
    /// Evaluations of `F` (one propagation each).
    pub evaluations: u32,
    /// Of those, the evaluations that also gave `J` (with the variational equations).
    pub jacobians: u32,
    /// Accepted steps.
    pub iterations: u32,
    /// `max |F|` at the returned point.
    pub residual: f64,
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| libm::fmax(m, libm::fabs(*x)))
}

fn norm(v: &[f64]) -> f64 {
    libm::sqrt(v.iter().map(|x| x * x).sum())
}

/// Solves `J p = -F` (first `n` rows) by Gaussian elimination with partial pivoting; `None`
/// when `J` is singular to working precision.
fn newton_step<const N: usize>(n: usize, j: &Matrix<N>, f: &Vector<N>) -> Option<Vector<N>> {
    let mut a = *j;
    let mut b = [0.0; N];
    for i in 0..n {
        b[i] = -f[i];
    }
    let scale = (0..n).map(|i| max_abs(&a[i][..n])).fold(0.0, libm::fmax);
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    for c in 0..n {
        let pivot = (c..n).max_by(|&p, &q| libm::fabs(a[p][c]).total_cmp(&libm::fabs(a[q][c])))?;
        if libm::fabs(a[pivot][c]) <= 1e-14 * scale {
            return None;
        }
        a.swap(c, pivot);
        b.swap(c, pivot);
        for r in c + 1..n {
            let k = a[r][c] / a[c][c];
            let (upper, lower) = a.split_at_mut(r);
            for (arc, acc) in lower[0][c..n].iter_mut().zip(&upper[c][c..n]) {
                *arc -= k * acc;
            }
            b[r] -= k * b[c];
        }
    }
    let mut x = [0.0; N];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| a[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    if x[..n].iter().all(|v| v.is_finite()) {
        Some(x)
    } else {
        None
    }
}

fn mul<const N: usize>(n: usize, j: &Matrix<N>, p: &Vector<N>) -> Vector<N> {
    let mut out = [0.0; N];
    for i in 0..n {
        out[i] = (0..n).map(|k| j[i][k] * p[k]).sum();
    }
    out
}

/// The dogleg step for trust radius `delta`.
fn dogleg<const N: usize>(n: usize, j: &Matrix<N>, f: &Vector<N>, gn: Option<&Vector<N>>, delta: f64) -> Vector<N> {
    if let Some(gn) = gn.filter(|gn| norm(&gn[..n]) <= delta) {
        return *gn;
    }
    // Gradient of |F|^2 / 2: g = J^T F; Cauchy point -t g with t = |g|^2 / |J g|^2.
    let mut g = [0.0; N];
    for k in 0..n {
        g[k] = (0..n).map(|i| j[i][k] * f[i]).sum();
    }
    let gnorm = norm(&g[..n]);
    let jg = mul(n, j, &g);
    let jgn2: f64 = jg[..n].iter().map(|v| v * v).sum();
    let mut out = [0.0; N];
    if gnorm == 0.0 || jgn2 == 0.0 {
        return out;
    }
    let t = gnorm * gnorm / jgn2;
    if t * gnorm >= delta || gn.is_none() {
        let s = libm::fmin(t, delta / gnorm);
        for k in 0..n {
            out[k] = -s * g[k];
        }
        return out;
    }
    // Between the Cauchy point c and the Newton point q: c + beta (q - c), |.| = delta.
    let gn = gn.unwrap_or(&out);
    let mut c = [0.0; N];
    let mut d = [0.0; N];
    for k in 0..n {
        c[k] = -t * g[k];
        d[k] = gn[k] - c[k];
    }
    let dd: f64 = d[..n].iter().map(|v| v * v).sum();
    let cd: f64 = (0..n).map(|k| c[k] * d[k]).sum();
    let cc: f64 = c[..n].iter().map(|v| v * v).sum();
    let disc = libm::sqrt(libm::fmax(cd * cd - dd * (cc - delta * delta), 0.0));
    let beta = if dd > 0.0 { (-cd + disc) / dd } else { 0.0 };
    for k in 0..n {
        out[k] = c[k] + beta * d[k];
    }
    out
}

/// Solves `F(x) = 0` for the first `n` entries of `x` from its value on entry. `eval(x, jac)`
/// returns `F` and, when `jac` is true, `J` (first `n` entries, rows); it may return `J` when
/// not asked. `None` means `F` cannot be evaluated there (the step is then rejected). `x` holds
/// the best point found on return.
///
/// As MINPACK's `hybrj`: `J` is exact at the start (or `jacobian`, when given: a nearby
/// problem's) and is then kept by Broyden's rank-one update `J += (dF - J p) p^T / (p^T p)`
/// after every trial step, which costs one plain propagation instead of one with the
/// variational equations; it is evaluated exactly again after two consecutive steps whose
/// reduction ratio is below 0.1, or when the trust region collapses on an updated `J`. On
/// return `jacobian` holds the last `J`.
pub fn solve<const N: usize, E>(
    n: usize,
    x: &mut Vector<N>,
    jacobian: &mut Option<Matrix<N>>,
    tol: f64,
    max_evaluations: u32,
    mut eval: E,
) -> NewtonOutcome
where
    E: FnMut(&Vector<N>, bool) -> Option<(Vector<N>, Option<Matrix<N>>)>,
{
    let mut out = NewtonOutcome {
        stop: NewtonStop::Failed,
        evaluations: 1,
        jacobians: u32::from(jacobian.is_none()),
        iterations: 0,
        residual: f64::INFINITY,
    };
    let (mut f, mut j) = match (eval(x, jacobian.is_none()), *jacobian) {
        (Some((f, Some(j))), _) | (Some((f, None)), Some(j)) => (f, j),
        _ => return out,
    };
    out.residual = max_abs(&f[..n]);
    // pykep's scipy call: factor 1, unit diagonal scaling, so the first region is |x|.
    let mut delta = libm::fmax(norm(&x[..n]), 1e-3);
    // Consecutive poor steps, and whether `j` is exact (no update since its evaluation).
    let mut failures = 0u32;
    let mut fresh = out.jacobians == 1;
    out.stop = loop {
        if out.residual <= tol {
            break NewtonStop::Converged;
        }
        if out.evaluations >= max_evaluations {
            break NewtonStop::IterationLimit;
        }
        if failures >= 2 {
            out.evaluations += 1;
            out.jacobians += 1;
            let Some((fx, Some(jx))) = eval(x, true) else {
                break NewtonStop::Failed;
            };
            f = fx;
            j = jx;
            out.residual = max_abs(&f[..n]);
            failures = 0;
            fresh = true;
            continue;
        }
        let gn = newton_step(n, &j, &f);
        let p = dogleg(n, &j, &f, gn.as_ref(), delta);
        let pnorm = norm(&p[..n]);
        if pnorm <= 1e-15 * libm::fmax(norm(&x[..n]), 1.0) {
            if fresh {
                break NewtonStop::Stalled;
            }
            failures = 2;
            continue;
        }
        let mut trial = *x;
        for k in 0..n {
            trial[k] += p[k];
        }
        let f2: f64 = f[..n].iter().map(|v| v * v).sum();
        let jp = mul(n, &j, &p);
        let predicted = f2 - (0..n).map(|k| (f[k] + jp[k]) * (f[k] + jp[k])).sum::<f64>();
        out.evaluations += 1;
        let next = eval(&trial, false).filter(|(ft, _)| ft[..n].iter().all(|v| v.is_finite()));
        let ratio = match &next {
            Some((ft, _)) => {
                let actual = f2 - ft[..n].iter().map(|v| v * v).sum::<f64>();
                if predicted > 0.0 {
                    actual / predicted
                } else if actual > 0.0 {
                    1.0
                } else {
                    -1.0
                }
            }
            None => -1.0,
        };
        if ratio < 0.25 {
            delta = 0.5 * libm::fmin(delta, pnorm);
        } else if ratio > 0.75 {
            delta = libm::fmax(delta, 2.0 * pnorm);
        }
        failures = if ratio < 0.1 { failures + 1 } else { 0 };
        if let Some((ft, jt)) = next {
            if let Some(jt) = jt.filter(|_| ratio > 1e-4) {
                j = jt;
                fresh = true;
            } else {
                broyden(n, &mut j, &p, &f, &ft);
                fresh = false;
            }
            if ratio > 1e-4 {
                *x = trial;
                f = ft;
                out.iterations += 1;
                out.residual = max_abs(&f[..n]);
            }
        }
        if delta <= 1e-14 * libm::fmax(norm(&x[..n]), 1.0) {
            if fresh {
                break NewtonStop::Stalled;
            }
            failures = 2;
        }
    };
    *jacobian = Some(j);
    out
}

/// Broyden's rank-one update of `j` from the step `p` and the residuals before (`f`) and after
/// (`ft`) it.
fn broyden<const N: usize>(n: usize, j: &mut Matrix<N>, p: &Vector<N>, f: &Vector<N>, ft: &Vector<N>) {
    let pp: f64 = p[..n].iter().map(|v| v * v).sum();
    if pp == 0.0 {
        return;
    }
    let jp = mul(n, j, p);
    for i in 0..n {
        let k = (ft[i] - f[i] - jp[i]) / pp;
        for c in 0..n {
            j[i][c] += k * p[c];
        }
    }
}
