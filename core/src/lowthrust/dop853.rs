//! Adaptive Dormand-Prince 8(5,3) integration (DOP853; Hairer, Norsett and Wanner, *Solving
//! ODEs I*, II.10) of an autonomous system `y' = f(y)` with a fixed-size state, and location of
//! the sign changes of an event function so that each throttle switch ends a step.
//!
//! The 12 stages and the 8th-order weights are [`rk`](crate::rk)'s; the error estimate
//! combines the 5th- and 3rd-order embedded differences as DOP853 does:
//! `err = h |e5|^2 / sqrt(|e5|^2 + 0.01 |e3|^2) / sqrt(n)`, each component scaled by
//! `atol + rtol max(|y0|, |y1|)`, over the first `err_dims` components only (the variational
//! columns ride along on the state's steps).
//!
//! Written here rather than taken from a crate: traj-core is `no_std` without an allocator,
//! and the switch location and the variational columns need the step loop itself.

use crate::rk::{A, B};

// DOP853's embedded error weights (E3 = B - bhh at stages 1, 9, 12; E5 as published).
#[allow(clippy::excessive_precision)]
const BHH: [f64; 3] = [
    0.244094488188976377952755905512,
    0.733846688281611857341361741547,
    0.220588235294117647058823529412e-1,
];
#[allow(clippy::excessive_precision)]
const E5: [f64; 12] = [
    0.1312004499419488073250102996e-1,
    0.0,
    0.0,
    0.0,
    0.0,
    -0.1225156446376204440720569753e+1,
    -0.4957589496572501915214079952,
    0.1664377182454986536961530415e+1,
    -0.3503288487499736816886487290,
    0.3341791187130174790297318841,
    0.8192320648511571246570742613e-1,
    -0.2235530786388629525884427845e-1,
];

/// Why a propagation stopped early.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PropagationError {
    /// The state or its derivative became NaN or infinite (for example a radius of zero or
    /// a mass that reached zero).
    NonFinite,
    /// More than [`Tolerances::max_steps`] steps.
    StepLimit,
    /// The step size fell below the resolution of the time.
    StepTooSmall,
}

impl core::fmt::Display for PropagationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            PropagationError::NonFinite => "the propagated state became non-finite",
            PropagationError::StepLimit => "the integrator reached its step limit",
            PropagationError::StepTooSmall => "the integrator's step fell below the time's resolution",
        })
    }
}

impl core::error::Error for PropagationError {}

/// Error tolerances and limits of the adaptive integrator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance per step.
    pub rtol: f64,
    /// Absolute tolerance per step, in the state's (non-dimensional) units.
    pub atol: f64,
    /// Most accepted plus rejected steps of one propagation.
    pub max_steps: u32,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            rtol: 1e-12,
            atol: 1e-12,
            max_steps: 100_000,
        }
    }
}

/// What one propagation cost and met.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StepStats {
    /// Accepted steps.
    pub steps: u32,
    /// Rejected steps (error too large).
    pub rejected: u32,
    /// Evaluations of `f`.
    pub evaluations: u32,
    /// Sign changes of the event function from positive to negative (thrust arcs begin).
    pub falls: u32,
    /// Sign changes of the event function from negative to positive (thrust arcs end).
    pub rises: u32,
}

impl StepStats {
    /// Adds `other`'s counts to these.
    pub fn add(&mut self, other: &StepStats) {
        self.steps += other.steps;
        self.rejected += other.rejected;
        self.evaluations += other.evaluations;
        self.falls += other.falls;
        self.rises += other.rises;
    }
}

/// One DOP853 step of size `h` from `y`: the 8th-order result in `out` and the error norm.
// The arguments are the step's state, its scratch and the caller's tolerances: a struct would
// only rename them.
#[allow(clippy::too_many_arguments)]
fn step<const D: usize, F: FnMut(&[f64; D], &mut [f64; D])>(
    f: &mut F,
    y: &[f64; D],
    k0: &[f64; D],
    h: f64,
    tol: &Tolerances,
    err_dims: usize,
    k: &mut [[f64; D]; 12],
    out: &mut [f64; D],
) -> f64 {
    k[0] = *k0;
    let mut yi = [0.0; D];
    for i in 1..12 {
        yi.copy_from_slice(y);
        for j in 0..i {
            let a = A[i][j];
            if a != 0.0 {
                let ah = a * h;
                for (y, kj) in yi.iter_mut().zip(k[j].iter()) {
                    *y += ah * kj;
                }
            }
        }
        let mut ki = [0.0; D];
        f(&yi, &mut ki);
        k[i] = ki;
    }
    *out = *y;
    for (j, &b) in B.iter().enumerate() {
        if b != 0.0 {
            let bh = b * h;
            for (o, kj) in out.iter_mut().zip(k[j].iter()) {
                *o += bh * kj;
            }
        }
    }
    let (mut e5, mut e3) = (0.0, 0.0);
    for i in 0..err_dims {
        let sk = tol.atol + tol.rtol * libm::fmax(libm::fabs(y[i]), libm::fabs(out[i]));
        let mut d5 = 0.0;
        let mut d3 = 0.0;
        for (j, kj) in k.iter().enumerate() {
            d5 += E5[j] * kj[i];
            d3 += B[j] * kj[i];
        }
        d3 -= BHH[0] * k[0][i] + BHH[1] * k[8][i] + BHH[2] * k[11][i];
        e5 += (d5 / sk) * (d5 / sk);
        e3 += (d3 / sk) * (d3 / sk);
    }
    if e5 == 0.0 && e3 == 0.0 {
        return 0.0;
    }
    libm::fabs(h) * e5 / libm::sqrt((e5 + 0.01 * e3) * err_dims as f64)
}

fn finite<const D: usize>(y: &[f64; D]) -> bool {
    y.iter().all(|v| v.is_finite())
}

/// Propagates `y' = f(y)` from time 0 to `duration` (either sign) in place, with adaptive
/// steps, locating each sign change of `event(y)` to a step boundary (Illinois regula falsi on
/// the step length). `err_dims` components take part in the error control. `h_guess`
/// is the first step to try (0: chosen from `f`); the last accepted step's successor is
/// returned with the counts, for the next call.
pub fn propagate<const D: usize, F, G>(
    y: &mut [f64; D],
    duration: f64,
    mut f: F,
    event: Option<G>,
    err_dims: usize,
    tol: &Tolerances,
    h_guess: f64,
) -> Result<(StepStats, f64), PropagationError>
where
    F: FnMut(&[f64; D], &mut [f64; D]),
    G: Fn(&[f64; D]) -> f64,
{
    let mut stats = StepStats::default();
    if duration == 0.0 {
        return Ok((stats, h_guess));
    }
    if !duration.is_finite() || !finite(y) {
        return Err(PropagationError::NonFinite);
    }
    let dir = if duration > 0.0 { 1.0 } else { -1.0 };
    let span = libm::fabs(duration);
    let mut k = [[0.0; D]; 12];
    let mut k0 = [0.0; D];
    f(y, &mut k0);
    stats.evaluations += 1;
    if !finite(&k0) {
        return Err(PropagationError::NonFinite);
    }
    let mut h = if h_guess > 0.0 {
        h_guess
    } else {
        // Hairer's first guess: 1 % of |y| / |f| in the tolerance's norm.
        let (mut d0, mut d1) = (0.0, 0.0);
        for i in 0..err_dims {
            let sk = tol.atol + tol.rtol * libm::fabs(y[i]);
            d0 += (y[i] / sk) * (y[i] / sk);
            d1 += (k0[i] / sk) * (k0[i] / sk);
        }
        if d0 < 1e-10 || d1 < 1e-10 {
            1e-6
        } else {
            0.01 * libm::sqrt(d0 / d1)
        }
    };
    h = libm::fmin(h, span);
    let mut t = 0.0;
    let mut g0 = event.as_ref().map(|g| g(y));
    let mut y1 = [0.0; D];
    let mut last_rejected = false;
    while t < span {
        if stats.steps + stats.rejected >= tol.max_steps {
            return Err(PropagationError::StepLimit);
        }
        let last = t + h >= span * (1.0 - 1e-15);
        if last {
            h = span - t;
        }
        if h <= 1e-15 * libm::fmax(span, 1.0) && !last {
            return Err(PropagationError::StepTooSmall);
        }
        let err = step(&mut f, y, &k0, dir * h, tol, err_dims, &mut k, &mut y1);
        stats.evaluations += 11;
        if !err.is_finite() || !finite(&y1) {
            // Treat like a too-large error: the step left the region where f is defined.
            stats.rejected += 1;
            h *= 0.25;
            last_rejected = true;
            continue;
        }
        if err > 1.0 {
            stats.rejected += 1;
            h *= libm::fmax(0.333, 0.9 * libm::pow(err, -1.0 / 8.0));
            last_rejected = true;
            continue;
        }
        let mut taken = h;
        if let (Some(g), Some(ga)) = (event.as_ref(), g0) {
            let gb = g(&y1);
            if ga != 0.0 && gb != 0.0 && (ga < 0.0) != (gb < 0.0) {
                // Regula falsi (Illinois) on the step length for g = 0; keep the best point
                // beyond the switch so that it is crossed once.
                let (mut lo, mut glo, mut hi, mut ghi) = (0.0, ga, h, gb);
                let mut side = 0i8;
                let mut trial = [0.0; D];
                for _ in 0..12 {
                    if (hi - lo) <= 1e-13 * libm::fmax(span, 1.0) {
                        break;
                    }
                    let mid = (lo * ghi - hi * glo) / (ghi - glo);
                    let mid = mid.clamp(lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo));
                    let _ = step(&mut f, y, &k0, dir * mid, tol, err_dims, &mut k, &mut trial);
                    stats.evaluations += 11;
                    let gm = g(&trial);
                    if !gm.is_finite() {
                        break;
                    }
                    if (gm < 0.0) == (ga < 0.0) {
                        lo = mid;
                        glo = gm;
                        if side == -1 {
                            ghi *= 0.5;
                        }
                        side = -1;
                    } else {
                        hi = mid;
                        ghi = gm;
                        y1 = trial;
                        if side == 1 {
                            glo *= 0.5;
                        }
                        side = 1;
                    }
                    if libm::fabs(gm) <= 1e-12 {
                        break;
                    }
                }
                // y1 holds the state at `hi`, a shorter step than the accepted one.
                taken = hi;
            }
            let g1 = g(&y1);
            if ga < 0.0 && g1 > 0.0 {
                stats.rises += 1;
            } else if ga > 0.0 && g1 < 0.0 {
                stats.falls += 1;
            }
            g0 = Some(g1);
        }
        *y = y1;
        t += taken;
        stats.steps += 1;
        f(y, &mut k0);
        stats.evaluations += 1;
        if !finite(&k0) {
            return Err(PropagationError::NonFinite);
        }
        let grow = if err == 0.0 {
            6.0
        } else {
            (0.9 * libm::pow(err, -1.0 / 8.0)).clamp(0.333, 6.0)
        };
        let grow = if last_rejected { libm::fmin(grow, 1.0) } else { grow };
        last_rejected = false;
        let h_next = taken * grow;
        if taken < h {
            // After a switch, restart small: the throttle changes over a short time.
            h = libm::fmin(h_next, h);
        } else {
            h = h_next;
        }
        if (last && taken == h) || t >= span * (1.0 - 1e-15) {
            break;
        }
        h = libm::fmin(h, span - t);
    }
    Ok((stats, h))
}
