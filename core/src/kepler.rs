//! Exact planar two-body propagation by universal variables.
//!
//! Units: any consistent set. Position in L, velocity in L/s, time in s, `mu` in L^3/s^2
//! (for example km, km/s and [`MU_SUN_KM3_S2`](crate::constants::MU_SUN_KM3_S2)).
//!
//! With `alpha = 2/r0 - v0^2/mu` (the inverse semi-major axis), `sigma0 = r0.v0 / sqrt(mu)`
//! and the universal anomaly `chi`, the universal functions `U_k(chi; alpha)` give Kepler's
//! equation
//!
//! ```text
//!   sqrt(mu) dt = r0 U1 + sigma0 U2 + U3,        r(chi) = r0 U0 + sigma0 U1 + U2,
//! ```
//!
//! solved for `chi` by Laguerre-Conway iteration (globally convergent for elliptic,
//! parabolic and hyperbolic arcs, forward and backward in time). The state follows from the
//! Lagrange coefficients
//!
//! ```text
//!   f = 1 - U2/r0,  g = (r0 U1 + sigma0 U2)/sqrt(mu),  fdot = -sqrt(mu) U1/(r r0),  gdot = 1 - U2/r.
//! ```
//!
//! `g` is formed from `U1` and `U2` rather than as `dt - U3/sqrt(mu)` and the `U_k` come from
//! series for small `alpha chi^2`, so tiny and negative steps keep full relative accuracy.
//!
//! Limits: on strongly hyperbolic arcs (`-alpha chi^2` in the hundreds, e.g. 100x escape
//! speed) the terms grow like `e^sqrt(-alpha chi^2)` and cancel, so the result carries that
//! factor times the rounding error. The test `near_collision_hyperbola_converges` (2.2x
//! eccentricity, 125x escape speed, periapsis at 4e-5 of the start radius) keeps energy to
//! 7e-9 but angular momentum only to 8e-5. Transfers of up to one revolution on elliptic
//! orbits have |alpha chi^2| <= 4 pi^2 and keep full accuracy.

use crate::state::{PlanarState, Vec2};

/// Why a Kepler propagation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum KeplerError {
    /// A state component, the time step or `mu` is NaN or infinite, or the result overflowed.
    NonFinite,
    /// `mu` is zero or negative.
    NonPositiveMu,
    /// The initial position is the origin (r0 = 0).
    ZeroRadius,
    /// The universal anomaly did not converge within the iteration cap.
    NoConvergence,
    /// An output buffer for [`sample_arc`] is not `5 n` values with `n >= 2`.
    BadLength,
}

impl core::fmt::Display for KeplerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            KeplerError::NonFinite => "kepler: non-finite state, time step or mu",
            KeplerError::NonPositiveMu => "kepler: mu must be positive",
            KeplerError::ZeroRadius => "kepler: initial position is at the origin",
            KeplerError::NoConvergence => "kepler: universal anomaly did not converge",
            KeplerError::BadLength => "kepler: arc buffer must hold 5 rows of n >= 2 nodes",
        })
    }
}

impl core::error::Error for KeplerError {}

/// Most Laguerre iterations before [`KeplerError::NoConvergence`]; typical arcs need 3-6.
const MAX_ITERATIONS: u32 = 60;

/// The universal functions U0..U3 at `chi` for `alpha` (1/L).
///
/// `U0 = 1 - z C(z)`, `U1 = chi (1 - z S(z))`, `U2 = chi^2 C(z)`, `U3 = chi^3 S(z)` with
/// `z = alpha chi^2` and the Stumpff functions `C`, `S`.
#[derive(Clone, Copy, Debug)]
struct Universal {
    u0: f64,
    u1: f64,
    u2: f64,
    u3: f64,
}

/// Stumpff functions `(C(z), S(z))`, by series for |z| < 1 (no cancellation) and closed
/// forms elsewhere.
fn stumpff(z: f64) -> (f64, f64) {
    if libm::fabs(z) < 1.0 {
        // C = sum (-z)^k / (2k+2)!, S = sum (-z)^k / (2k+3)!; 12 terms leave < 1e-25.
        let mut c = 0.0;
        let mut s = 0.0;
        let mut term_c = 0.5; // 1/2!
        let mut term_s = 1.0 / 6.0; // 1/3!
        let mut k = 0.0_f64;
        while k < 12.0 {
            c += term_c;
            s += term_s;
            term_c *= -z / ((2.0 * k + 3.0) * (2.0 * k + 4.0));
            term_s *= -z / ((2.0 * k + 4.0) * (2.0 * k + 5.0));
            k += 1.0;
        }
        (c, s)
    } else if z > 0.0 {
        let sz = libm::sqrt(z);
        let half = libm::sin(0.5 * sz);
        (2.0 * half * half / z, (sz - libm::sin(sz)) / (z * sz))
    } else {
        let sz = libm::sqrt(-z);
        let half = libm::sinh(0.5 * sz);
        (-2.0 * half * half / z, (libm::sinh(sz) - sz) / (-z * sz))
    }
}

impl Universal {
    fn at(chi: f64, alpha: f64) -> Self {
        let chi2 = chi * chi;
        let z = alpha * chi2;
        let (c, s) = stumpff(z);
        Universal {
            u0: 1.0 - z * c,
            u1: chi * (1.0 - z * s),
            u2: chi2 * c,
            u3: chi2 * chi * s,
        }
    }
}

/// Propagates a planar two-body state by `dt_s` seconds (negative goes backward).
///
/// Units: `state.r` in L, `state.v` in L/s, `mu` in L^3/s^2; the result in the same units.
/// `dt_s == 0` returns the state unchanged.
pub fn propagate(state: &PlanarState, dt_s: f64, mu: f64) -> Result<PlanarState, KeplerError> {
    propagate_with_iterations(state, dt_s, mu).map(|(s, _)| s)
}

/// As [`propagate`], also returning the number of Laguerre iterations taken.
pub fn propagate_with_iterations(state: &PlanarState, dt_s: f64, mu: f64) -> Result<(PlanarState, u32), KeplerError> {
    if !state.is_finite() || !dt_s.is_finite() || !mu.is_finite() {
        return Err(KeplerError::NonFinite);
    }
    if mu <= 0.0 {
        return Err(KeplerError::NonPositiveMu);
    }
    let r0 = state.r.norm();
    if r0 == 0.0 {
        return Err(KeplerError::ZeroRadius);
    }
    if dt_s == 0.0 {
        return Ok((*state, 0));
    }
    let sqrt_mu = libm::sqrt(mu);
    let v0_sq = state.v.norm_squared();
    let alpha = 2.0 / r0 - v0_sq / mu;
    let sigma0 = state.r.dot(&state.v) / sqrt_mu;
    let target = sqrt_mu * dt_s;

    // Start: first-order exact for elliptic arcs; for hyperbolic arcs Vallado's logarithmic
    // guess, since a linear start overshoots into overflowing sinh for long steps.
    let mut chi = target / r0;
    if alpha < 0.0 {
        let a = 1.0 / alpha;
        let sign = libm::copysign(1.0, dt_s);
        let arg = -2.0 * mu * alpha * dt_s / (state.r.dot(&state.v) + sign * libm::sqrt(-mu * a) * (1.0 - r0 * alpha));
        let guess = sign * libm::sqrt(-a) * libm::log(arg);
        if guess.is_finite() && libm::fabs(guess) > libm::fabs(chi) * 1e-3 && libm::fabs(guess) < libm::fabs(chi) {
            chi = guess;
        }
    }
    let mut iterations = 0;
    let mut u = Universal::at(chi, alpha);
    // Kepler's equation f(chi) = 0 is increasing in chi (f' = r > 0), and f(0) = -target: the
    // root lies on dt's side of 0. `lo < root < hi` narrows with every residual's sign, and
    // `best` is the smallest |f| met. Laguerre alone can overshoot: through a periapsis close
    // to the focus f' = r is tiny and one step lands at chi ~ 100, where the terms are ~1e30
    // and Laguerre crawls back by about one unit of chi per step.
    let (mut lo, mut hi) = if dt_s > 0.0 {
        (0.0, f64::INFINITY)
    } else {
        (f64::NEG_INFINITY, 0.0)
    };
    let mut best = f64::INFINITY;
    loop {
        iterations += 1;
        let f = r0 * u.u1 + sigma0 * u.u2 + u.u3 - target;
        let df = r0 * u.u0 + sigma0 * u.u1 + u.u2; // = r(chi) > 0
        let ddf = sigma0 * u.u0 + (1.0 - alpha * r0) * u.u1;
        const N: f64 = 5.0;
        let disc = libm::fabs((N - 1.0) * (N - 1.0) * df * df - N * (N - 1.0) * f * ddf);
        let denom = df + libm::copysign(libm::sqrt(disc), df);
        let delta = if denom != 0.0 { N * f / denom } else { f / df };
        if !delta.is_finite() {
            return Err(KeplerError::NonFinite);
        }
        // On strongly hyperbolic arcs (alpha chi^2 in the hundreds) the terms of Kepler's
        // equation grow like e^sqrt(-z) and cancel, so the residual bottoms out in rounding
        // noise: stop there too, after this last (tiny, safeguarded) step. The noise is that
        // of the terms `f` was computed from (the current chi): measured after the step
        // instead, a step that overshoots through a near-focus periapsis (f' = r tiny) to a
        // huge chi would count as converged.
        let noise = 32.0
            * f64::EPSILON
            * (libm::fabs(r0 * u.u1) + libm::fabs(sigma0 * u.u2) + libm::fabs(u.u3) + libm::fabs(target));
        if libm::fabs(f) <= noise {
            chi -= delta;
            u = Universal::at(chi, alpha);
            break;
        }
        if f < 0.0 {
            lo = lo.max(chi);
        } else {
            hi = hi.min(chi);
        }
        // Bisect the bracket when this iterate made |f| worse or Laguerre would leave it.
        let laguerre = chi - delta;
        let bracketed = lo.is_finite() && hi.is_finite();
        let next = if bracketed && (libm::fabs(f) > best || !(lo..=hi).contains(&laguerre)) {
            0.5 * (lo + hi)
        } else {
            laguerre
        };
        best = best.min(libm::fabs(f));
        let step = next - chi;
        chi = next;
        u = Universal::at(chi, alpha);
        // Laguerre converges cubically: once a step is below 1e-11 relative, the step just
        // taken leaves an error far below rounding.
        if libm::fabs(step) <= 1e-11 * libm::fabs(chi) {
            break;
        }
        if iterations >= MAX_ITERATIONS {
            return Err(KeplerError::NoConvergence);
        }
    }

    let r = r0 * u.u0 + sigma0 * u.u1 + u.u2;
    let f = 1.0 - u.u2 / r0;
    let g = (r0 * u.u1 + sigma0 * u.u2) / sqrt_mu;
    let fdot = -sqrt_mu * u.u1 / (r * r0);
    let gdot = 1.0 - u.u2 / r;
    let out = PlanarState {
        r: Vec2::new(f * state.r.x + g * state.v.x, f * state.r.y + g * state.v.y),
        v: Vec2::new(fdot * state.r.x + gdot * state.v.x, fdot * state.r.y + gdot * state.v.y),
    };
    if !out.is_finite() {
        return Err(KeplerError::NonFinite);
    }
    Ok((out, iterations))
}

/// Samples an exact arc at `n` nodes `t_k = linspace(0, tof_s, n)` (endpoints exact) by
/// propagating `state` to each `t_k`, writing rows `[t (s), x, y, vx, vy]` row-major as
/// `[5, n]` into `out` (the dataset's layout). Units: L, L/s, `mu` in L^3/s^2.
///
/// `out.len()` must be `5 n` with `n >= 2`, else [`KeplerError::BadLength`].
pub fn sample_arc(state: &PlanarState, tof_s: f64, mu: f64, out: &mut [f64]) -> Result<(), KeplerError> {
    let n = out.len() / 5;
    if n < 2 || out.len() != 5 * n {
        return Err(KeplerError::BadLength);
    }
    for k in 0..n {
        let t = if k == n - 1 {
            tof_s
        } else {
            tof_s * k as f64 / (n - 1) as f64
        };
        let s = propagate(state, t, mu)?;
        for (row, v) in [t, s.r.x, s.r.y, s.v.x, s.v.y].into_iter().enumerate() {
            out[row * n + k] = v;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MU: f64 = 1.0;

    fn energy(s: &PlanarState) -> f64 {
        0.5 * s.v.norm_squared() - MU / s.r.norm()
    }

    fn h(s: &PlanarState) -> f64 {
        s.r.x * s.v.y - s.r.y * s.v.x
    }

    #[test]
    fn circular_orbit_quarter_period() {
        let s = PlanarState::new(1.0, 0.0, 0.0, 1.0);
        let out = propagate(&s, core::f64::consts::FRAC_PI_2, MU).unwrap();
        assert!((out.r - Vec2::new(0.0, 1.0)).norm() < 1e-14, "{out:?}");
        assert!((out.v - Vec2::new(-1.0, 0.0)).norm() < 1e-14, "{out:?}");
    }

    #[test]
    fn full_period_returns_home() {
        // a = 1.5, e = 1/3: r_p = 1, v_p = sqrt(mu (2/r_p - 1/a)).
        let a: f64 = 1.5;
        let vp = (2.0 - 1.0 / a).sqrt();
        let s = PlanarState::new(1.0, 0.0, 0.0, vp);
        let period = 2.0 * core::f64::consts::PI * a.powf(1.5);
        for k in 1..4 {
            let out = propagate(&s, k as f64 * period, MU).unwrap();
            assert!((out.r - s.r).norm() < 1e-12 * k as f64, "{k}: {out:?}");
            assert!((out.v - s.v).norm() < 1e-12 * k as f64, "{k}: {out:?}");
        }
    }

    #[test]
    fn tiny_steps_keep_relative_accuracy() {
        let s = PlanarState::new(1.0, 0.2, -0.1, 0.9);
        for &dt in &[1e-12, -1e-12, 1e-9, -3e-7] {
            let out = propagate(&s, dt, MU).unwrap();
            // Taylor: r(dt) = r + v dt + a dt^2/2 with a = -mu r/|r|^3.
            let r3 = s.r.norm().powi(3);
            let expect_r = s.r + s.v * dt - s.r * (0.5 * dt * dt / r3);
            let moved = out.r - s.r;
            let expect_moved = expect_r - s.r;
            assert!((moved - expect_moved).norm() <= 1e-9 * expect_moved.norm(), "{dt}");
        }
    }

    #[test]
    fn hyperbolic_and_parabolic() {
        for &v in &[2.0_f64.sqrt(), 2.0, 5.0] {
            let s = PlanarState::new(1.0, 0.0, 0.0, v);
            for &dt in &[0.3, 10.0, -10.0, 100.0] {
                let out = propagate(&s, dt, MU).unwrap();
                assert!((energy(&out) - energy(&s)).abs() < 1e-12 * (1.0 + energy(&s).abs()));
                assert!((h(&out) - h(&s)).abs() < 1e-12 * h(&s).abs());
            }
        }
    }

    #[test]
    fn a_step_through_a_close_periapsis_does_not_overshoot() {
        // Found by the round-trip property test: 1.2x escape speed, periapsis at ~1e-3 of r0.
        // Backward, Laguerre once jumped to chi ~ -87 (terms ~1e30) and, with the rounding
        // noise taken from the new terms, stopped there: r came back as 1.4e29.
        let s = PlanarState::new(
            0.8998328617422979,
            -1.0856173070348196,
            -0.8971144474068621,
            1.132469825199813,
        );
        let dt = 15.802334438289888;
        let out = propagate(&s, dt, MU).unwrap();
        let (back, iterations) = propagate_with_iterations(&out, -dt, MU).unwrap();
        assert!((back.r - s.r).norm() < 1e-11 * (1.0 + out.r.norm()), "{back:?}");
        assert!(iterations < 20, "{iterations}");
    }

    #[test]
    fn near_collision_hyperbola_converges() {
        // Nearly radial, 125x escape speed, through periapsis at ~2e-5 of r0: the residual
        // sits at rounding noise (~1e-10) instead of converging to 1e-11 relative steps.
        let s = PlanarState::new(0.3, 0.0, -322.1914717403226, 0.020571214808521268);
        let dt = 0.0018617539242341509;
        let out = propagate(&s, dt, MU).unwrap();
        // The swing round the focus amplifies rounding (see the module docs): measured
        // relative errors 6.8e-9 in energy and 7.6e-5 in angular momentum, and the round trip
        // comes back to within 1e-4 of r0, not to 1e-12 as on ordinary arcs.
        assert!((energy(&out) - energy(&s)).abs() < 1e-7 * energy(&s).abs());
        assert!((h(&out) - h(&s)).abs() < 2e-4 * h(&s).abs());
        let back = propagate(&out, -dt, MU).unwrap();
        assert!((back.r - s.r).norm() < 1e-4 * s.r.norm(), "{back:?}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let s = PlanarState::new(1.0, 0.0, 0.0, 1.0);
        assert_eq!(propagate(&s, f64::NAN, MU), Err(KeplerError::NonFinite));
        assert_eq!(propagate(&s, 1.0, -1.0), Err(KeplerError::NonPositiveMu));
        assert_eq!(propagate(&s, 1.0, 0.0), Err(KeplerError::NonPositiveMu));
        let z = PlanarState::new(0.0, 0.0, 0.0, 1.0);
        assert_eq!(propagate(&z, 1.0, MU), Err(KeplerError::ZeroRadius));
        let n = PlanarState::new(f64::INFINITY, 0.0, 0.0, 1.0);
        assert_eq!(propagate(&n, 1.0, MU), Err(KeplerError::NonFinite));
        assert_eq!(propagate(&s, 0.0, MU), Ok(s));
    }

    #[test]
    fn sampled_arc_has_exact_endpoints() {
        let s = PlanarState::new(1.0, 0.0, 0.0, 1.0);
        let mut out = [0.0; 5 * 5];
        sample_arc(&s, core::f64::consts::PI, MU, &mut out).unwrap();
        assert_eq!((out[0], out[4]), (0.0, core::f64::consts::PI));
        assert!((out[5 + 4] + 1.0).abs() < 1e-14 && (out[5] - 1.0).abs() < 1e-15);
        assert_eq!(sample_arc(&s, 1.0, MU, &mut [0.0; 9]), Err(KeplerError::BadLength));
        assert_eq!(sample_arc(&s, 1.0, MU, &mut [0.0; 5]), Err(KeplerError::BadLength));
    }

    proptest! {
        #[test]
        fn forward_then_backward_is_identity(
            rx in -3.0..3.0f64, ry in -3.0..3.0f64,
            vx in -1.5..1.5f64, vy in -1.5..1.5f64,
            dt in -20.0..20.0f64,
        ) {
            let s = PlanarState::new(rx, ry, vx, vy);
            prop_assume!(s.r.norm() > 0.2);
            let out = propagate(&s, dt, MU).unwrap();
            let back = propagate(&out, -dt, MU).unwrap();
            let scale = 1.0 + out.r.norm() + s.r.norm();
            prop_assert!((back.r - s.r).norm() < 1e-9 * scale, "{:?} {:?}", s, back);
            // Energy and angular momentum are conserved.
            let e0 = energy(&s);
            prop_assert!((energy(&out) - e0).abs() < 1e-10 * (1.0 + e0.abs() + s.v.norm_squared()));
            prop_assert!((h(&out) - h(&s)).abs() < 1e-10 * (1.0 + h(&s).abs() * scale));
        }

        #[test]
        fn composition_of_steps(
            rx in 0.5..2.0f64, vy in 0.3..1.3f64, dt1 in -5.0..5.0f64, dt2 in -5.0..5.0f64,
        ) {
            let s = PlanarState::new(rx, 0.1, 0.05, vy);
            let direct = propagate(&s, dt1 + dt2, MU).unwrap();
            let composed = propagate(&propagate(&s, dt1, MU).unwrap(), dt2, MU).unwrap();
            prop_assert!((direct.r - composed.r).norm() < 1e-10 * (1.0 + direct.r.norm()));
            prop_assert!((direct.v - composed.v).norm() < 1e-10 * (1.0 + direct.v.norm()));
        }
    }
}
