//! Planar Lambert solver: Izzo's algorithm ("Revisiting Lambert's problem", CMDA 2015) with the
//! orbit normal fixed to +z (prograde) or -z (retrograde).
//!
//! Units: any consistent set. Positions in L, time of flight in s, `mu` in L^3/s^2, velocities
//! returned in L/s (for example m, s, [`MU_SUN_M3_S2`](crate::constants::MU_SUN_M3_S2)).
//!
//! ## Geometry
//! With `r1 = |r1|`, `r2 = |r2|`, the chord `c = |r2 - r1|`, the semi-perimeter
//! `s = (r1 + r2 + c)/2` and the transfer angle `theta` measured in the chosen direction
//! ([`transfer_angle_rad`]),
//!
//! ```text
//!   lambda = sqrt(r1 r2) cos(theta/2) / s,      1 - lambda^2 = c/s,      T = sqrt(2 mu / s^3) tof,
//! ```
//!
//! so `lambda` is negative for `theta > pi` and passes through zero continuously at
//! `theta = pi`: because the orbit normal is fixed instead of taken from `r1 x r2`, 180-degree
//! transfers are not singular. `lambda^2` is formed as `r1 r2 (1 + cos theta) / (2 s^2)` with
//! `r1 r2 (1 + cos theta) = |r1 x r2|^2 / (r1 r2 - r1.r2)` when `r1.r2 < 0`, so it keeps full
//! relative accuracy near 180 degrees; `sigma = sqrt(1 - rho^2) = sqrt(2 r1 r2 (1 - cos theta)) / c`
//! likewise near 0 and 360 degrees.
//!
//! ## Time-of-flight curve and root finding
//! Lancaster's variable `x` (`-1 < x < 1` elliptic, `x = 1` parabolic, `x > 1` hyperbolic) and
//! `y = sqrt(1 - lambda^2 (1 - x^2))` give the non-dimensional time of flight of an `N`-revolution
//! arc. With `E = x^2 - 1`:
//!
//! ```text
//!   T(x) = (x - lambda y - d / sqrt|E|) / E,     d = N pi + acos(x y - lambda E)   (E < 0)
//!                                                 d = ln(sqrt(E) (y - lambda x) + x y - lambda E)   (E > 0)
//! ```
//!
//! (Lancaster), and for `|x - 1| < 0.01` Battin's series
//! `T = (eta^3 Q + 4 lambda eta)/2 (+ N pi / |E|^1.5)` with `eta = y - lambda x`,
//! `Q = 4/3 2F1(3, 1; 5/2; (1 - lambda - x eta)/2)`. `T(x) = T` is solved by Householder's
//! third-order iteration with the analytic derivatives
//!
//! ```text
//!   (1 - x^2) T'   = 3 T x - 2 + 2 lambda^3 x / y
//!   (1 - x^2) T''  = 3 T + 5 x T' + 2 (1 - lambda^2) lambda^3 / y^3
//!   (1 - x^2) T''' = 7 x T'' + 8 T' - 6 (1 - lambda^2) lambda^5 x / y^5
//! ```
//!
//! from Izzo's starting points (as in pykep/kep3; the log-interpolated one is evaluated in f32,
//! since it is only a start), stopping when a step is below `1e-5` (zero revolutions) or
//! `1e-8` (multi-revolution); the iteration converges with order four, so the root is then
//! accurate to rounding. Measured: 2 iterations for 99.8 % of the Earth->Mars grid (1 for the
//! rest); 2.2 on average and never more than 3 over random planar problems.
//!
//! ## Velocities
//! With `gamma = sqrt(mu s / 2)`, `rho = (r1 - r2)/c`, unit radial vectors `i_r` and the
//! tangential `i_t = n x i_r` for the fixed normal `n = +-z`:
//!
//! ```text
//!   v1 = gamma [((lambda y - x) - rho (lambda y + x)) i_r1 + sigma (y + lambda x) i_t1] / r1
//!   v2 = gamma [-((lambda y - x) + rho (lambda y + x)) i_r2 + sigma (y + lambda x) i_t2] / r2
//! ```
//!
//! Nothing here panics or allocates; every bad input is a [`LambertError`].

use crate::state::Vec2;
use core::f64::consts::{PI, TAU};

/// Sense of motion of the transfer arc.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Direction {
    /// Counter-clockwise seen from +z: the orbit normal is +z.
    Prograde,
    /// Clockwise seen from +z: the orbit normal is -z.
    Retrograde,
}

/// Which of the two solutions of an `N >= 1` revolution problem.
///
/// The multi-revolution time-of-flight curve `T(x)` has one minimum `T_min(N)` at `x_M`; a
/// time of flight above it is met once on each side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Branch {
    /// The root with `x < x_M` (pykep's first solution of each revolution pair).
    Left,
    /// The root with `x > x_M` (pykep's second solution of each revolution pair).
    Right,
}

/// A Lambert arc: the velocities at both ends (L/s) and the root-finder's iteration count.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LambertSolution {
    /// Velocity at `r1` at departure, L/s.
    pub v1: Vec2,
    /// Velocity at `r2` at arrival, L/s.
    pub v2: Vec2,
    /// Householder iterations taken on `T(x) = T` (each one evaluation of `T` and its
    /// derivatives).
    pub iterations: u32,
}

/// Why a Lambert solve failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum LambertError {
    /// A position component, the time of flight or `mu` is NaN or infinite, or an intermediate
    /// or the result overflowed (radii above about 1e154 L).
    NonFinite,
    /// `mu` is zero or negative.
    NonPositiveMu,
    /// `r1` or `r2` is the origin (or so small that `|r|^2` underflows, below about 1e-154 L).
    ZeroRadius,
    /// The time of flight is zero or negative.
    NonPositiveTimeOfFlight,
    /// `r1 == r2`: the chord is zero and the transfer is undefined.
    DegenerateGeometry,
    /// No arc with the requested revolution count exists: the time of flight is below that
    /// branch's minimum `T_min(N)`.
    NoSolution,
    /// The Householder iteration did not converge within the iteration cap. Seen only for
    /// non-dimensional times of flight `T = sqrt(2 mu / s^3) tof` outside about `[1e-50, 1e15]`
    /// (then `x` is beyond what f64 resolves near -1, or its powers overflow).
    NoConvergence,
}

impl core::fmt::Display for LambertError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            LambertError::NonFinite => "lambert: non-finite position, time of flight, mu or result",
            LambertError::NonPositiveMu => "lambert: mu must be positive",
            LambertError::ZeroRadius => "lambert: a position is at the origin",
            LambertError::NonPositiveTimeOfFlight => "lambert: time of flight must be positive",
            LambertError::DegenerateGeometry => "lambert: r1 == r2 (zero chord)",
            LambertError::NoSolution => "lambert: time of flight below the minimum for this revolution count",
            LambertError::NoConvergence => "lambert: Householder iteration did not converge",
        })
    }
}

impl core::error::Error for LambertError {}

/// Most Householder iterations before [`LambertError::NoConvergence`]; 2-3 are typical.
const MAX_ITERATIONS: u32 = 30;
/// Most Halley iterations when locating `T_min(N)`.
const MAX_HALLEY_ITERATIONS: u32 = 30;
/// Householder step tolerance on `x`, zero revolutions (pykep's value).
const TOL_ZERO_REV: f64 = 1e-5;
/// Householder step tolerance on `x`, multi-revolution (pykep's value).
const TOL_MULTI_REV: f64 = 1e-8;
/// Halley step tolerance on `x` for `x_M`, the minimiser of `T(x)`.
const TOL_HALLEY: f64 = 1e-13;
/// `|x - 1|` below which Battin's series replaces Lancaster's expression.
const BATTIN_BAND: f64 = 0.01;

/// The transfer angle from `r1` to `r2` in `direction`, radians in `[0, 2 pi)`.
///
/// Prograde: `atan2((r1 x r2).z, r1 . r2)` taken modulo `2 pi`; retrograde: `2 pi` minus that
/// (and 0 stays 0). Angles that round up to `2 pi` are returned as the largest `f64` below it.
/// Any units; NaN if an input is NaN.
#[inline]
pub fn transfer_angle_rad(r1: Vec2, r2: Vec2, direction: Direction) -> f64 {
    let cross = r1.x * r2.y - r1.y * r2.x;
    let dot = r1.x * r2.x + r1.y * r2.y;
    // `+ 0.0` turns atan2's -0.0 into +0.0.
    let mut angle = libm::atan2(cross, dot) + 0.0;
    if angle < 0.0 {
        angle += TAU;
    }
    if direction == Direction::Retrograde && angle > 0.0 {
        angle = TAU - angle;
    }
    if angle >= TAU {
        angle = TAU.next_down();
    }
    angle
}

/// Solves the zero-revolution Lambert problem from `r1` to `r2` in `tof_s` seconds.
///
/// Units: `r1`, `r2` in L, `tof_s` in s, `mu` in L^3/s^2; the velocities in L/s. The arc moves
/// in `direction` (prograde: counter-clockwise about +z), short or long way as the transfer
/// angle ([`transfer_angle_rad`]) dictates. The zero-revolution problem has exactly one
/// solution (elliptic, parabolic or hyperbolic) for every `tof_s > 0`; 180-degree transfers
/// are regular, and radial (0-degree) ones with `|r1| != |r2|` are rectilinear arcs.
///
/// # Errors
/// [`LambertError::NonFinite`], [`LambertError::NonPositiveMu`],
/// [`LambertError::NonPositiveTimeOfFlight`], [`LambertError::ZeroRadius`],
/// [`LambertError::DegenerateGeometry`] (`r1 == r2`), checked in that order;
/// [`LambertError::NoConvergence`] if the iteration fails (only for absurd times of flight, see
/// the variant).
#[inline]
pub fn solve(r1: Vec2, r2: Vec2, tof_s: f64, mu: f64, direction: Direction) -> Result<LambertSolution, LambertError> {
    let geometry = Geometry::new(r1, r2, tof_s, mu, direction)?;
    let (x, iterations) = geometry.zero_rev_root()?;
    geometry.velocities(x, iterations)
}

/// Solves the Lambert problem with `revolutions` complete revolutions before arrival.
///
/// Units as [`solve`]. `revolutions == 0` is [`solve`] (and `branch` is ignored). For `N >= 1`
/// the arc exists only when `T >= T_min(N)` (found by Halley iteration on `T'(x) = 0` when
/// `T < T(x = 0)`), and then twice: [`Branch::Left`] and [`Branch::Right`], both elliptic.
///
/// # Errors
/// As [`solve`], plus [`LambertError::NoSolution`] when the time of flight is below the
/// minimum for `revolutions`.
#[inline]
pub fn solve_multi_rev(
    r1: Vec2,
    r2: Vec2,
    tof_s: f64,
    mu: f64,
    direction: Direction,
    revolutions: u32,
    branch: Branch,
) -> Result<LambertSolution, LambertError> {
    let geometry = Geometry::new(r1, r2, tof_s, mu, direction)?;
    let (x, iterations) = if revolutions == 0 {
        geometry.zero_rev_root()?
    } else {
        geometry.multi_rev_root(revolutions, branch)?
    };
    geometry.velocities(x, iterations)
}

/// The non-dimensional problem and what the velocity reconstruction needs.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    /// Izzo's lambda, negative for transfer angles above pi.
    lambda: f64,
    /// lambda^2 (accurate near lambda = 0).
    l2: f64,
    /// 1 - lambda^2 = c/s (accurate near |lambda| = 1).
    om_l2: f64,
    /// Non-dimensional time of flight sqrt(2 mu / s^3) tof.
    t: f64,
    /// sqrt(mu s / 2), L/s.
    gamma: f64,
    /// (|r1| - |r2|) / c.
    rho: f64,
    /// sqrt(1 - rho^2).
    sigma: f64,
    r1: Vec2,
    r2: Vec2,
    /// 1/|r1|^2, 1/|r2|^2.
    inv_r1_sq: f64,
    inv_r2_sq: f64,
    /// +1 prograde (normal +z), -1 retrograde.
    normal: f64,
}

/// The time of flight and its first three derivatives at one `x`.
#[derive(Clone, Copy, Debug)]
struct TofDerivatives {
    t: f64,
    dt: f64,
    ddt: f64,
    dddt: f64,
}

impl Geometry {
    #[inline(always)]
    fn new(r1: Vec2, r2: Vec2, tof_s: f64, mu: f64, direction: Direction) -> Result<Self, LambertError> {
        if !(r1.x.is_finite()
            && r1.y.is_finite()
            && r2.x.is_finite()
            && r2.y.is_finite()
            && tof_s.is_finite()
            && mu.is_finite())
        {
            return Err(LambertError::NonFinite);
        }
        if mu <= 0.0 {
            return Err(LambertError::NonPositiveMu);
        }
        if tof_s <= 0.0 {
            return Err(LambertError::NonPositiveTimeOfFlight);
        }
        let r1_sq = r1.x * r1.x + r1.y * r1.y;
        let r2_sq = r2.x * r2.x + r2.y * r2.y;
        if r1_sq == 0.0 || r2_sq == 0.0 {
            return Err(LambertError::ZeroRadius);
        }
        let (dx, dy) = (r2.x - r1.x, r2.y - r1.y);
        let c_sq = dx * dx + dy * dy;
        if c_sq == 0.0 {
            return Err(LambertError::DegenerateGeometry);
        }
        if !(r1_sq.is_finite() && r2_sq.is_finite() && c_sq.is_finite()) {
            return Err(LambertError::NonFinite);
        }
        let r1n = libm::sqrt(r1_sq);
        let r2n = libm::sqrt(r2_sq);
        let c = libm::sqrt(c_sq);
        let s = 0.5 * (r1n + r2n + c);

        let normal = match direction {
            Direction::Prograde => 1.0,
            Direction::Retrograde => -1.0,
        };
        // (r1 x r2).z along the chosen normal, and r1 . r2.
        let cross = normal * (r1.x * r2.y - r1.y * r2.x);
        let dot = r1.x * r2.x + r1.y * r2.y;
        let p = r1n * r2n;
        // p_plus = r1 r2 (1 + cos theta), p_minus = r1 r2 (1 - cos theta); p_plus p_minus = cross^2.
        let (p_plus, p_minus) = if dot >= 0.0 {
            let a = p + dot;
            (a, cross * cross / a)
        } else {
            let b = p - dot;
            (cross * cross / b, b)
        };
        let inv_s = 1.0 / s;
        let l2 = 0.5 * p_plus * inv_s * inv_s;
        let lambda_abs = libm::sqrt(0.5 * p_plus) * inv_s;
        // Short way (theta <= pi in the chosen direction) when cross >= 0.
        let lambda = (if cross >= 0.0 { lambda_abs } else { -lambda_abs }).clamp(-1.0, 1.0);
        let om_l2 = c * inv_s;

        let gamma = libm::sqrt(0.5 * mu * s);
        // sqrt(2 mu / s^3) = 2 gamma / s^2.
        let t = 2.0 * gamma * tof_s * inv_s * inv_s;
        let inv_c = 1.0 / c;
        let rho = (r1n - r2n) * inv_c;
        let sigma = libm::sqrt(2.0 * p_minus) * inv_c;
        if !(t.is_finite() && t > 0.0 && gamma.is_finite() && l2.is_finite() && sigma.is_finite()) {
            return Err(LambertError::NonFinite);
        }
        Ok(Geometry {
            lambda,
            l2,
            om_l2,
            t,
            gamma,
            rho,
            sigma,
            r1,
            r2,
            inv_r1_sq: 1.0 / r1_sq,
            inv_r2_sq: 1.0 / r2_sq,
            normal,
        })
    }

    /// `y = sqrt(1 - lambda^2 (1 - x^2)) = sqrt((1 - lambda^2) + lambda^2 x^2)`.
    #[inline(always)]
    fn y(&self, x: f64) -> f64 {
        libm::sqrt(self.om_l2 + self.l2 * x * x)
    }

    /// `T(x)` for `n` revolutions, and the derivatives `T'`, `T''`, `T'''`.
    #[inline(always)]
    fn tof(&self, x: f64, n: u32) -> TofDerivatives {
        let lambda = self.lambda;
        let y = self.y(x);
        // 1 - x^2 as a product: exact-ish near x = +-1.
        let umx2 = (1.0 - x) * (1.0 + x);
        let n_pi = n as f64 * PI;
        let inv_umx2 = 1.0 / umx2;
        let t = if libm::fabs(x - 1.0) < BATTIN_BAND {
            let eta = y - lambda * x;
            let s1 = 0.5 * (1.0 - lambda - x * eta);
            let q = 4.0 / 3.0 * hypergeometric_2f1_3_1_5half(s1);
            let mut t = 0.5 * (eta * eta * eta * q + 4.0 * lambda * eta);
            if n > 0 {
                let e = libm::fabs(umx2);
                t += n_pi / (e * libm::sqrt(e));
            }
            t
        } else {
            // Lancaster with E = x^2 - 1 = -umx2; 1/E = -inv_umx2 and 1/sqrt|E| = sqrt|E| / |E|.
            let e = -umx2;
            let sqrt_e = libm::sqrt(libm::fabs(e));
            let d = if e < 0.0 {
                let g = x * y - lambda * e;
                n_pi + libm::acos(g.clamp(-1.0, 1.0))
            } else {
                // psi = asinh(sqrt(E) (y - lambda x)); for lambda > 0 and large x, y - lambda x
                // cancels, so form it as (1 - lambda^2) / (y + lambda x).
                let y_minus_lx = if lambda > 0.0 {
                    self.om_l2 / (y + lambda * x)
                } else {
                    y - lambda * x
                };
                libm::asinh(sqrt_e * y_minus_lx)
            };
            -(x - lambda * y - d * sqrt_e * libm::fabs(inv_umx2)) * inv_umx2
        };
        let inv_y = 1.0 / y;
        let inv_y2 = inv_y * inv_y;
        let l3 = self.l2 * lambda;
        let l3_om = l3 * self.om_l2;
        let dt = inv_umx2 * (3.0 * t * x - 2.0 + 2.0 * l3 * x * inv_y);
        let ddt = inv_umx2 * (3.0 * t + 5.0 * x * dt + 2.0 * l3_om * inv_y * inv_y2);
        let dddt = inv_umx2 * (7.0 * x * ddt + 8.0 * dt - 6.0 * l3_om * self.l2 * x * inv_y * inv_y2 * inv_y2);
        TofDerivatives { t, dt, ddt, dddt }
    }

    /// Householder iteration on `T(x) = self.t` from `x`, keeping `x` inside `(lo, hi)`.
    #[inline(always)]
    fn householder(&self, mut x: f64, n: u32, tol: f64, lo: f64, hi: f64) -> Result<(f64, u32), LambertError> {
        let mut iterations = 0;
        loop {
            iterations += 1;
            // The derivatives are 0/0 at exactly x = 1 (the parabola); step off it.
            if x == 1.0 {
                x = 1.0 + 1e-9;
            }
            let d = self.tof(x, n);
            let f = d.t - self.t;
            let dt2 = d.dt * d.dt;
            let step = f * (dt2 - 0.5 * f * d.ddt) / (d.dt * (dt2 - f * d.ddt) + d.dddt * f * f / 6.0);
            if !step.is_finite() {
                return Err(LambertError::NoConvergence);
            }
            let mut next = x - step;
            // Stay inside the branch's domain: halve the way to a bound instead of crossing it.
            if next <= lo {
                next = 0.5 * (x + lo);
            } else if next >= hi {
                next = 0.5 * (x + hi);
            }
            x = next;
            // Relative once |x| > 1: a huge hyperbolic x (tiny T) has an ulp above `tol`.
            let ax = libm::fabs(x);
            if libm::fabs(step) < tol * if ax > 1.0 { ax } else { 1.0 } {
                return Ok((x, iterations));
            }
            if iterations >= MAX_ITERATIONS {
                return Err(LambertError::NoConvergence);
            }
        }
    }

    /// `T00 = T(x = 0)` of the zero-revolution curve: `acos(lambda) + lambda sqrt(1 - lambda^2)`.
    #[inline(always)]
    fn t00(&self) -> f64 {
        libm::acos(self.lambda) + self.lambda * libm::sqrt(self.om_l2)
    }

    /// The zero-revolution root `x` and the iteration count (Izzo's start as in kep3).
    #[inline(always)]
    fn zero_rev_root(&self) -> Result<(f64, u32), LambertError> {
        let t = self.t;
        let lambda = self.lambda;
        // T1 = T(x = 1), the parabolic time: 2/3 (1 - lambda^3); T(x) falls from T00 to T1.
        let t1 = 2.0 / 3.0 * (1.0 - self.l2 * lambda);
        let x0 = if t <= t1 {
            let l5 = self.l2 * self.l2 * lambda;
            t1 * (t1 - t) / (0.4 * (1.0 - l5) * t) + 1.0
        } else {
            // T00 only picks and shapes the start here, so f32 acos is enough.
            let t00 = f64::from(libm::acosf(lambda as f32)) + lambda * libm::sqrt(self.om_l2);
            if t >= t00 {
                -(t - t00) / (t - t00 + 4.0)
            } else {
                // (T/T00)^(ln 2 / ln(T1/T00)) - 1 = 2^(ln(T/T00) / ln(T1/T00)) - 1, in f32: only a
                // starting point, and far cheaper than f64 pow.
                let u = libm::logf((t / t00) as f32) / libm::logf((t1 / t00) as f32);
                f64::from(libm::exp2f(u)) - 1.0
            }
        };
        self.householder(x0, 0, TOL_ZERO_REV, -1.0, f64::INFINITY)
    }

    /// The root of an `n >= 1` revolution branch, or [`LambertError::NoSolution`].
    fn multi_rev_root(&self, n: u32, branch: Branch) -> Result<(f64, u32), LambertError> {
        let t = self.t;
        let n_pi = n as f64 * PI;
        // T(x) > N pi for every x of an N-revolution arc.
        if t <= n_pi {
            return Err(LambertError::NoSolution);
        }
        let t0 = self.t00() + n_pi;
        if t < t0 {
            // T_min lies below T(0): find x_M by Halley iteration on T'(x) = 0 from x = 0.
            let mut x = 0.0;
            let mut d = self.tof(x, n);
            let mut it = 0;
            loop {
                let denom = d.ddt * d.ddt - 0.5 * d.dt * d.dddt;
                let step = d.dt * d.ddt / denom;
                if !step.is_finite() {
                    break;
                }
                let next = x - step;
                if !(next > -1.0 && next < 1.0) {
                    break;
                }
                x = next;
                d = self.tof(x, n);
                it += 1;
                if libm::fabs(step) < TOL_HALLEY || it >= MAX_HALLEY_ITERATIONS {
                    break;
                }
            }
            if d.t > t {
                return Err(LambertError::NoSolution);
            }
        }
        let x0 = match branch {
            Branch::Left => {
                let k = libm::cbrt((n_pi + PI) / (8.0 * t));
                let k = k * k;
                (k - 1.0) / (k + 1.0)
            }
            Branch::Right => {
                let k = libm::cbrt(8.0 * t / n_pi);
                let k = k * k;
                (k - 1.0) / (k + 1.0)
            }
        };
        self.householder(x0, n, TOL_MULTI_REV, -1.0, 1.0)
    }

    /// Terminal velocities of the arc with root `x` (L/s).
    #[inline(always)]
    fn velocities(&self, x: f64, iterations: u32) -> Result<LambertSolution, LambertError> {
        let lambda = self.lambda;
        let y = self.y(x);
        let a = lambda * y - x;
        let b = lambda * y + x;
        let g = self.gamma;
        // gamma * (radial, tangential) velocity times |r|, so that dividing by |r|^2 and
        // multiplying by r (or n x r) needs no unit vectors.
        let vt = g * self.sigma * (y + lambda * x) * self.normal;
        let vr1 = g * (a - self.rho * b);
        let vr2 = -g * (a + self.rho * b);
        let (r1, r2) = (self.r1, self.r2);
        let v1 = Vec2::new(
            (vr1 * r1.x - vt * r1.y) * self.inv_r1_sq,
            (vr1 * r1.y + vt * r1.x) * self.inv_r1_sq,
        );
        let v2 = Vec2::new(
            (vr2 * r2.x - vt * r2.y) * self.inv_r2_sq,
            (vr2 * r2.y + vt * r2.x) * self.inv_r2_sq,
        );
        if !(v1.x.is_finite() && v1.y.is_finite() && v2.x.is_finite() && v2.y.is_finite()) {
            return Err(LambertError::NonFinite);
        }
        Ok(LambertSolution { v1, v2, iterations })
    }
}

/// Gauss's hypergeometric `2F1(3, 1; 5/2; z)` by its series, for `|z|` well below 1
/// (Battin's band gives `|z| <= 0.02`): term ratio `z (3 + j) / (5/2 + j)`.
#[inline]
fn hypergeometric_2f1_3_1_5half(z: f64) -> f64 {
    let mut sum = 1.0;
    let mut term = 1.0;
    let mut j = 0.0;
    while j < 60.0 {
        term *= z * (3.0 + j) / (2.5 + j);
        sum += term;
        if libm::fabs(term) <= 1e-17 * libm::fabs(sum) {
            break;
        }
        j += 1.0;
    }
    sum
}

#[cfg(test)]
mod tests;
