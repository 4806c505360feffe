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
mod tests {
    use super::*;
    use crate::kepler;
    use crate::state::PlanarState;
    use proptest::prelude::*;

    const MU: f64 = 1.0;

    fn rel(a: Vec2, b: Vec2) -> f64 {
        (a - b).norm() / b.norm()
    }

    /// Propagates (r1, v1) for `tof` and returns the relative misses of r2 and v2.
    ///
    /// `kepler::propagate` first. Arcs that pass very close to the focus (near-collision
    /// hyperbolas at short tof, and transfers within a hair of 360 degrees in their direction
    /// of travel, whose angular momentum is ~ sin(theta/2)) make it fail to converge or lose
    /// accuracy; then the collision-regular [`levi_civita_propagate`] must land instead.
    fn misses(r1: Vec2, r2: Vec2, tof: f64, mu: f64, sol: &LambertSolution) -> (f64, f64) {
        let start = PlanarState { r: r1, v: sol.v1 };
        let miss = |end: PlanarState| (rel(end.r, r2), rel(end.v, sol.v2));
        match kepler::propagate(&start, tof, mu).map(miss) {
            Ok((dr, dv)) if dr <= 1e-7 && dv <= 1e-7 => (dr, dv),
            _ => miss(levi_civita_propagate(start, tof, mu)),
        }
    }

    /// Complex product and conjugate on (re, im) pairs.
    fn cmul(a: Vec2, b: Vec2) -> Vec2 {
        Vec2::new(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x)
    }
    fn conj(a: Vec2) -> Vec2 {
        Vec2::new(a.x, -a.y)
    }

    /// `z - sin z` (or `sinh z - z` when `hyp`) without cancellation for small `z`.
    fn z_minus_sin(z: f64, hyp: bool) -> f64 {
        if z.abs() > 0.5 {
            return if hyp { z.sinh() - z } else { z - z.sin() };
        }
        let (mut term, mut sum, z2) = (z * z * z / 6.0, 0.0, z * z);
        let sign = if hyp { 1.0 } else { -1.0 };
        for k in 0..12 {
            sum += term;
            term *= sign * z2 / ((2 * k + 4) as f64 * (2 * k + 5) as f64);
        }
        sum
    }

    /// Test-only two-body propagation by the Levi-Civita regularisation (independent of
    /// `kepler`): with `x = u^2` (complex), `dt = |x| ds` and energy `eps`, the motion is the
    /// oscillator `u'' = (eps/2) u`, solved in closed form, and `t(s)` is in closed form too,
    /// inverted by bracketed Newton. Collisions are regular points, so
    /// near-rectilinear arcs through the focus keep their accuracy.
    fn levi_civita_propagate(s0: PlanarState, dt: f64, mu: f64) -> PlanarState {
        let r0 = s0.r.norm();
        let eps = 0.5 * s0.v.norm_squared() - mu / r0;
        // A complex square root of x0, without cancellation on either side of the y axis.
        let u0 = if s0.r.x >= 0.0 {
            let ux = (0.5 * (r0 + s0.r.x)).sqrt();
            Vec2::new(ux, 0.5 * s0.r.y / ux)
        } else {
            let uy = (0.5 * (r0 - s0.r.x)).sqrt();
            Vec2::new(0.5 * s0.r.y / uy, uy)
        };
        let du0 = cmul(s0.v, conj(u0)) * 0.5;
        let hyp = eps > 0.0;
        let w = (0.5 * eps.abs()).sqrt();
        // u(s) = u0 C(s) + du0 S(s); C = cos ws or cosh ws, S = sin(ws)/w or sinh(ws)/w.
        let cs = |s: f64| -> (f64, f64, f64) {
            if w == 0.0 {
                return (1.0, s, 0.0);
            }
            let z = w * s;
            if hyp {
                (z.cosh(), z.sinh() / w, w * w)
            } else {
                (z.cos(), z.sin() / w, -w * w)
            }
        };
        let (a2, b2, ab) = (u0.norm_squared(), du0.norm_squared(), u0.dot(&du0));
        let u_at = |s: f64| {
            let (c, sv, k) = cs(s);
            (u0 * c + du0 * sv, u0 * (k * sv) + du0 * c)
        };
        // t(s) two ways, whichever rounds less: (a) |u0|^2 I_cc + |du0|^2 I_ss + 2 u0.du0 I_cs
        // with the integrals of C^2, S^2, C S (cancels when u passes near 0); (b) from
        // d(u.u')/ds = eps |u|^2 + mu/2: t = (u.u' - u0.du0 - mu s / 2) / eps (bad as eps -> 0).
        let t_of = |s: f64| -> f64 {
            let (_, sv, _) = cs(s);
            let z2 = 2.0 * w * s;
            // I_ss = (2ws - sin 2ws) / (4 w^3) (elliptic) or (sinh 2ws - 2ws) / (4 w^3).
            let i_ss = if w == 0.0 {
                s * s * s / 3.0
            } else {
                z_minus_sin(z2, hyp) / (4.0 * w * w * w)
            };
            let i_cc = if hyp { s + w * w * i_ss } else { s - w * w * i_ss };
            let i_cs = 0.5 * sv * sv;
            let (p, q, r) = (a2 * i_cc, b2 * i_ss, 2.0 * ab * i_cs);
            let err_a = p.abs() + q.abs() + r.abs();
            let (u, du) = u_at(s);
            let (m, n, o) = (u.dot(&du), ab, 0.5 * mu * s);
            let err_b = (m.abs() + n.abs() + o) / eps.abs();
            if err_a <= err_b { p + q + r } else { (m - n - o) / eps }
        };
        let (mut lo, mut hi) = (0.0, dt / r0);
        while t_of(hi) < dt {
            lo = hi;
            hi *= 2.0;
        }
        let mut s = 0.5 * (lo + hi);
        for _ in 0..300 {
            let f = t_of(s) - dt;
            if f > 0.0 {
                hi = s
            } else {
                lo = s
            }
            let mut next = s - f / u_at(s).0.norm_squared();
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if next == s || hi - lo <= 2.0 * f64::EPSILON * hi {
                break;
            }
            s = next;
        }
        let (u, du) = u_at(s);
        let r = cmul(u, u);
        let v = cmul(du, Vec2::new(u.x, u.y)) * (2.0 / u.norm_squared());
        PlanarState { r, v }
    }

    fn izzo(r1: Vec2, r2: Vec2, tof: f64, mu: f64, direction: Direction) -> (Vec2, Vec2) {
        // lambert_izzo takes the plane from r1 x r2 and the way explicitly.
        let cross = r1.x * r2.y - r1.y * r2.x;
        let short = (cross > 0.0) == (direction == Direction::Prograde);
        let input = lambert_izzo::LambertInput {
            r1: [r1.x, r1.y, 0.0],
            r2: [r2.x, r2.y, 0.0],
            tof,
            mu,
            way: if short {
                lambert_izzo::TransferWay::Short
            } else {
                lambert_izzo::TransferWay::Long
            },
            revolutions: lambert_izzo::RevolutionBudget::SingleOnly,
        };
        let sol = lambert_izzo::lambert(&input).unwrap().single;
        (Vec2::new(sol.v1[0], sol.v1[1]), Vec2::new(sol.v2[0], sol.v2[1]))
    }

    fn polar(radius: f64, angle: f64) -> Vec2 {
        Vec2::new(radius * angle.cos(), radius * angle.sin())
    }

    #[test]
    fn solves_across_fifty_decades_of_time_of_flight() {
        // Non-dimensional T from about 1e-50 (x ~ 1e50, hyperbolic) to 1e15 (x -> -1).
        for angle in [0.0, 1.0, PI, 4.0, TAU - 1e-9] {
            for direction in [Direction::Prograde, Direction::Retrograde] {
                for k in -50..=15 {
                    let tof = 10f64.powi(k);
                    let sol = solve(Vec2::new(1.0, 0.0), polar(1.5, angle), tof, MU, direction);
                    assert!(sol.is_ok(), "angle {angle} tof 1e{k}: {sol:?}");
                }
            }
        }
    }

    #[test]
    fn vallado_example_7_5() {
        // Vallado, Fundamentals of Astrodynamics and Applications (4th ed.), Example 7-5.
        let mu = 398_600.441_8;
        let r1 = Vec2::new(15_945.34, 0.0);
        let r2 = Vec2::new(12_214.838_99, 10_249.467_31);
        let sol = solve(r1, r2, 76.0 * 60.0, mu, Direction::Prograde).unwrap();
        assert!(rel(sol.v1, Vec2::new(2.058_913, 2.915_965)) < 1e-6, "{sol:?}");
        assert!(rel(sol.v2, Vec2::new(-3.451_565, 0.910_315)) < 1e-6, "{sol:?}");
    }

    #[test]
    fn curtis_example_5_2_in_its_own_plane() {
        // Curtis, Orbital Mechanics for Engineering Students, Example 5.2 (3-D, prograde):
        // solved in the plane of r1 and r2 and rotated back.
        type V3 = nalgebra::Vector3<f64>;
        let mu = 398_600.0;
        let (r1, r2) = (V3::new(5000.0, 10_000.0, 2100.0), V3::new(-14_600.0, 2500.0, 7000.0));
        let e1 = r1.normalize();
        let n = r1.cross(&r2).normalize();
        let e2 = n.cross(&e1);
        let to_plane = |v: V3| Vec2::new(v.dot(&e1), v.dot(&e2));
        let back = |v: Vec2| e1 * v.x + e2 * v.y;
        let sol = solve(to_plane(r1), to_plane(r2), 3600.0, mu, Direction::Prograde).unwrap();
        let (v1, v2) = (back(sol.v1), back(sol.v2));
        let expect_v1 = V3::new(-5.9925, 1.9254, 3.2456);
        let expect_v2 = V3::new(-3.3125, -4.1966, -0.38529);
        assert!((v1 - expect_v1).norm() < 1e-4 * expect_v1.norm(), "{v1:?}");
        assert!((v2 - expect_v2).norm() < 1e-4 * expect_v2.norm(), "{v2:?}");
    }

    #[test]
    fn recovers_propagated_orbits() {
        // (state, tof, direction): prograde and retrograde ellipses on both sides of 180
        // degrees, a hyperbola, and a near-parabola.
        let cases = [
            (PlanarState::new(1.0, 0.0, 0.1, 1.1), 2.0, Direction::Prograde),
            (PlanarState::new(1.0, 0.0, 0.1, 1.1), 6.0, Direction::Prograde),
            (PlanarState::new(1.2, 0.3, -0.1, -0.9), 1.5, Direction::Retrograde),
            (PlanarState::new(1.2, 0.3, -0.1, -0.9), 5.0, Direction::Retrograde),
            (PlanarState::new(0.8, -0.5, 1.3, 1.0), 3.0, Direction::Prograde),
            (
                PlanarState::new(1.0, 0.0, 0.0, 2.0_f64.sqrt() * (1.0 - 1e-9)),
                2.0,
                Direction::Prograde,
            ),
        ];
        for (start, tof, direction) in cases {
            let end = kepler::propagate(&start, tof, MU).unwrap();
            let sol = solve(start.r, end.r, tof, MU, direction).unwrap();
            assert!(rel(sol.v1, start.v) < 1e-12, "{start:?} {tof}: {sol:?}");
            assert!(rel(sol.v2, end.v) < 1e-12, "{start:?} {tof}: {sol:?}");
            assert!((1..=4).contains(&sol.iterations), "{sol:?}");
        }
    }

    #[test]
    fn levi_civita_helper_agrees_with_kepler() {
        for (st, dt) in [
            (PlanarState::new(1.0, 0.2, 0.1, 1.1), 7.0),
            (PlanarState::new(-0.5, 1.2, -0.9, -0.3), 3.0),
            (PlanarState::new(0.8, -0.5, 1.3, 1.0), 3.0),
            (PlanarState::new(0.0, -2.0, 1.0, 0.0), 0.01),
            (PlanarState::new(-1.0, 0.0, 0.0, 2.0_f64.sqrt()), 5.0),
        ] {
            let a = kepler::propagate(&st, dt, MU).unwrap();
            let b = levi_civita_propagate(st, dt, MU);
            assert!(rel(b.r, a.r) < 1e-12 && rel(b.v, a.v) < 1e-12, "{st:?}: {a:?} {b:?}");
        }
    }

    #[test]
    fn hyperbola_grazing_the_focus() {
        // A 233-degree prograde transfer in 1.9e-3 time units: a hyperbola (e = 2.2) that
        // swings 1.1e-5 from the focus. kepler::propagate does not converge across that
        // periapsis (reported); lambert_izzo and the Levi-Civita propagator confirm the arc.
        let (r1, r2) = (polar(0.3, 0.0), polar(0.3, 4.073_463_322_374_113));
        let tof = 10f64.powf(-2.730_077_722_070_901);
        let sol = solve(r1, r2, tof, MU, Direction::Prograde).unwrap();
        let (v1, v2) = izzo(r1, r2, tof, MU, Direction::Prograde);
        assert!(rel(sol.v1, v1) < 1e-12 && rel(sol.v2, v2) < 1e-12, "{sol:?}");
        let end = levi_civita_propagate(PlanarState { r: r1, v: sol.v1 }, tof, MU);
        assert!(rel(end.r, r2) < 1e-10 && rel(end.v, sol.v2) < 1e-10, "{end:?}");
    }

    #[test]
    fn former_property_test_failures_land() {
        // Cases the property test once shrank to (each failed in kepler::propagate, not here):
        // an exact-180-degree near-collision hyperbola, an exact-360-degree (rectilinear,
        // through-the-focus) arc and a 1e-8 rad retrograde-sense near-collision hyperbola.
        for (rad1, rad2, theta, log_tof, direction) in [
            (
                3.698_876_184_262_340_8,
                0.3,
                PI,
                -2.856_924_445_449_384_7,
                Direction::Prograde,
            ),
            (
                1.208_074_050_130_075_5,
                0.3,
                TAU,
                -1.856_219_591_679_070_2,
                Direction::Prograde,
            ),
            (
                1.000_006_514_031_660_5,
                1.645_784_398_611_621_6,
                1.364_548_368_943_789e-8,
                -2.128_343_174_838_101,
                Direction::Retrograde,
            ),
        ] {
            let (r1, r2) = (polar(rad1, 0.0), polar(rad2, theta));
            let tof = 10f64.powf(log_tof);
            let sol = solve(r1, r2, tof, MU, direction).unwrap();
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            assert!(dr <= 1e-6 && dv <= 1e-6, "{dr:e} {dv:e} {sol:?}");
        }
    }

    #[test]
    fn half_circle_is_regular() {
        // Exactly 180 degrees: lambda = 0, no plane ambiguity because the normal is fixed.
        let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(-1.0, 0.0));
        let pro = solve(r1, r2, PI, MU, Direction::Prograde).unwrap();
        assert!((pro.v1 - Vec2::new(0.0, 1.0)).norm() < 1e-14, "{pro:?}");
        assert!((pro.v2 - Vec2::new(0.0, -1.0)).norm() < 1e-14, "{pro:?}");
        let retro = solve(r1, r2, PI, MU, Direction::Retrograde).unwrap();
        assert!((retro.v1 - Vec2::new(0.0, -1.0)).norm() < 1e-14, "{retro:?}");
        assert!((retro.v2 - Vec2::new(0.0, 1.0)).norm() < 1e-14, "{retro:?}");
        // A hair either side of 180 degrees gives a hair-different arc.
        for eps in [1e-12, -1e-12, 1e-8, -1e-8] {
            let r2 = polar(1.0, PI + eps);
            let sol = solve(r1, r2, PI, MU, Direction::Prograde).unwrap();
            assert!((sol.v1 - pro.v1).norm() < 10.0 * eps.abs() + 1e-14, "{eps}: {sol:?}");
        }
    }

    #[test]
    fn radial_transfer() {
        // Zero transfer angle, r1 != r2: a rectilinear arc, velocity along the radius.
        let (r1, r2) = (Vec2::new(0.0, 1.0), Vec2::new(0.0, 2.0));
        for tof in [0.3, 1.0, 3.0] {
            for direction in [Direction::Prograde, Direction::Retrograde] {
                let sol = solve(r1, r2, tof, MU, direction).unwrap();
                assert_eq!(sol.v1.x, 0.0);
                assert_eq!(sol.v2.x, 0.0);
                let (dr, dv) = misses(r1, r2, tof, MU, &sol);
                assert!(dr < 1e-9 && dv < 1e-9, "{tof}: {dr:e} {dv:e} {sol:?}");
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.5));
        let p = Direction::Prograde;
        let nan = f64::NAN;
        let inf = f64::INFINITY;
        for (a, b) in [
            (Vec2::new(nan, 0.0), r2),
            (r1, Vec2::new(0.0, inf)),
            (Vec2::new(-inf, 1.0), r2),
        ] {
            assert_eq!(solve(a, b, 1.0, MU, p), Err(LambertError::NonFinite));
        }
        assert_eq!(solve(r1, r2, nan, MU, p), Err(LambertError::NonFinite));
        assert_eq!(solve(r1, r2, inf, MU, p), Err(LambertError::NonFinite));
        assert_eq!(solve(r1, r2, 1.0, nan, p), Err(LambertError::NonFinite));
        assert_eq!(solve(r1, r2, 1.0, inf, p), Err(LambertError::NonFinite));
        assert_eq!(solve(r1, r2, 1.0, 0.0, p), Err(LambertError::NonPositiveMu));
        assert_eq!(solve(r1, r2, 1.0, -1.0, p), Err(LambertError::NonPositiveMu));
        assert_eq!(solve(r1, r2, 0.0, MU, p), Err(LambertError::NonPositiveTimeOfFlight));
        assert_eq!(solve(r1, r2, -1.0, MU, p), Err(LambertError::NonPositiveTimeOfFlight));
        assert_eq!(solve(Vec2::zeros(), r2, 1.0, MU, p), Err(LambertError::ZeroRadius));
        assert_eq!(solve(r1, Vec2::zeros(), 1.0, MU, p), Err(LambertError::ZeroRadius));
        assert_eq!(solve(r1, r1, 1.0, MU, p), Err(LambertError::DegenerateGeometry));
        assert_eq!(
            solve(r2, r2, 1.0, MU, Direction::Retrograde),
            Err(LambertError::DegenerateGeometry)
        );
        // Overflowing magnitudes are reported, not turned into NaN velocities.
        let huge = Vec2::new(1e200, 0.0);
        assert_eq!(solve(huge, r2, 1.0, MU, p), Err(LambertError::NonFinite));
        assert_eq!(
            solve_multi_rev(r1, r1, 1.0, MU, p, 1, Branch::Left),
            Err(LambertError::DegenerateGeometry)
        );
        assert_eq!(
            solve_multi_rev(r1, r2, -1.0, MU, p, 2, Branch::Right),
            Err(LambertError::NonPositiveTimeOfFlight)
        );
        for e in [
            LambertError::NoSolution,
            LambertError::NoConvergence,
            LambertError::ZeroRadius,
        ] {
            assert!(format!("{e}").starts_with("lambert: "));
        }
    }

    #[test]
    fn extreme_but_finite_inputs_never_panic() {
        let values = [1e-300, 1e-12, 1e-3, 0.7, 1.0, 3.0, 1e6, 1e150, 1e300];
        let points = [
            Vec2::new(1.0, 0.0),
            Vec2::new(-1.0, 1e-300),
            Vec2::new(1.0, 1e-17),
            Vec2::new(0.0, -2.0),
        ];
        for &a in &points {
            for &b in &points {
                for &scale in &values {
                    for &tof in &values {
                        for &mu in &values {
                            for direction in [Direction::Prograde, Direction::Retrograde] {
                                if let Ok(sol) = solve(a * scale, b, tof, mu, direction) {
                                    assert!(sol.v1.x.is_finite() && sol.v2.y.is_finite());
                                }
                                for n in 1..3 {
                                    let _ = solve_multi_rev(a * scale, b, tof, mu, direction, n, Branch::Left);
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn transfer_angles() {
        let d = |r2: Vec2, direction| transfer_angle_rad(Vec2::new(2.0, 0.0), r2, direction);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
        assert!(close(d(Vec2::new(0.0, 1.0), Direction::Prograde), PI / 2.0));
        assert!(close(d(Vec2::new(0.0, 1.0), Direction::Retrograde), 1.5 * PI));
        assert!(close(d(Vec2::new(0.0, -1.0), Direction::Prograde), 1.5 * PI));
        assert!(close(d(Vec2::new(-1.0, 0.0), Direction::Prograde), PI));
        assert!(close(d(Vec2::new(-1.0, 0.0), Direction::Retrograde), PI));
        assert_eq!(d(Vec2::new(3.0, 0.0), Direction::Prograde), 0.0);
        assert_eq!(d(Vec2::new(3.0, 0.0), Direction::Retrograde), 0.0);
        assert!(d(Vec2::new(3.0, -0.0), Direction::Prograde).is_sign_positive());
        // Angles that would round to 2 pi stay below it.
        let a = d(Vec2::new(1.0, -1e-300), Direction::Prograde);
        assert_eq!(a, TAU.next_down());
        let b = d(Vec2::new(1.0, 1e-300), Direction::Retrograde);
        assert_eq!(b, TAU.next_down());
        assert!(d(Vec2::new(f64::NAN, 0.0), Direction::Prograde).is_nan());
    }

    #[test]
    fn multi_rev_circle() {
        // Circle of radius 1: a quarter turn plus N full turns takes (2N + 1/2) pi.
        let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.0));
        for n in 1..4u32 {
            let tof = (2.0 * n as f64 + 0.5) * PI;
            let left = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, n, Branch::Left).unwrap();
            let right = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, n, Branch::Right).unwrap();
            let circular = Vec2::new(0.0, 1.0);
            assert!(
                rel(left.v1, circular) < 1e-9 || rel(right.v1, circular) < 1e-9,
                "{left:?} {right:?}"
            );
            assert!(rel(left.v1, right.v1) > 1e-3, "the branches differ");
            for sol in [left, right] {
                let (dr, dv) = misses(r1, r2, tof, MU, &sol);
                assert!(dr < 1e-9 && dv < 1e-9, "{n}: {dr:e} {dv:e} {sol:?}");
            }
            // Zero revolutions through the same call.
            let zero = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, 0, Branch::Right).unwrap();
            assert_eq!(zero, solve(r1, r2, tof, MU, Direction::Prograde).unwrap());
            // Too short for N revolutions: below N pi in units of sqrt(s^3 / (2 mu)).
            let s = 0.5 * (2.0 + 2.0_f64.sqrt());
            let short = 0.99 * n as f64 * PI * (s * s * s / (2.0 * MU)).sqrt();
            assert_eq!(
                solve_multi_rev(r1, r2, short, MU, Direction::Prograde, n, Branch::Left),
                Err(LambertError::NoSolution)
            );
        }
    }

    #[test]
    fn multi_rev_minimum_time_of_flight() {
        // Between N pi and T(x = 0) the Halley search for T_min decides; compare it with a
        // brute-force scan of T(x) and check both sides of the minimum.
        for (r2, n, direction) in [
            (polar(1.5, 1.0), 1u32, Direction::Prograde),
            (polar(0.7, 4.0), 2, Direction::Prograde),
            (polar(2.0, 2.5), 1, Direction::Retrograde),
            (polar(1.2, PI), 3, Direction::Prograde),
        ] {
            let r1 = Vec2::new(1.0, 0.0);
            let g = Geometry::new(r1, r2, 1.0, MU, direction).unwrap();
            let scale = 1.0 / g.t; // tof per unit of non-dimensional T
            let t_min = (1..20_000)
                .map(|i| g.tof(-1.0 + i as f64 * 1e-4, n).t)
                .fold(f64::INFINITY, f64::min);
            assert!(t_min < g.t00() + n as f64 * PI && t_min > n as f64 * PI);
            for branch in [Branch::Left, Branch::Right] {
                let below = solve_multi_rev(r1, r2, t_min * (1.0 - 1e-6) * scale, MU, direction, n, branch);
                assert_eq!(below, Err(LambertError::NoSolution), "{n} {branch:?}");
                let tof = t_min * (1.0 + 1e-3) * scale;
                let sol = solve_multi_rev(r1, r2, tof, MU, direction, n, branch).unwrap();
                let (dr, dv) = misses(r1, r2, tof, MU, &sol);
                assert!(dr < 1e-9 && dv < 1e-9, "{n} {branch:?}: {dr:e} {dv:e}");
            }
        }
    }

    #[test]
    fn multi_rev_recovers_propagated_orbit() {
        let start = PlanarState::new(1.0, 0.0, 0.2, 1.05);
        let period = {
            let a = 1.0 / (2.0 / start.r.norm() - start.v.norm_squared() / MU);
            TAU * (a * a * a / MU).sqrt()
        };
        for (n, frac) in [(1u32, 0.3), (2, 0.7), (3, 0.55)] {
            let tof = (n as f64 + frac) * period;
            let end = kepler::propagate(&start, tof, MU).unwrap();
            let hit = [Branch::Left, Branch::Right]
                .into_iter()
                .map(|b| solve_multi_rev(start.r, end.r, tof, MU, Direction::Prograde, n, b).unwrap())
                .filter(|s| rel(s.v1, start.v) < 1e-10 && rel(s.v2, end.v) < 1e-10)
                .count();
            assert_eq!(hit, 1, "{n} revolutions: exactly one branch is the propagated orbit");
        }
    }

    #[test]
    fn iteration_counts_over_random_problems() {
        // Deterministic LCG sweep: radii 0.3..5, any angle, tof log-uniform 1e-2..1e3, both
        // directions. Prints the histogram; asserts a small cap and a low mean.
        let mut state = 0x2545_F491_4F6C_DD1D_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut histogram = [0u32; 16];
        let total = 50_000;
        for i in 0..total {
            let r1 = polar(0.3 + 4.7 * next(), TAU * next());
            let r2 = polar(0.3 + 4.7 * next(), TAU * next());
            let tof = 10f64.powf(-2.0 + 5.0 * next());
            let direction = if i % 2 == 0 {
                Direction::Prograde
            } else {
                Direction::Retrograde
            };
            let sol = solve(r1, r2, tof, MU, direction).unwrap();
            histogram[sol.iterations.min(15) as usize] += 1;
        }
        let mean = histogram
            .iter()
            .enumerate()
            .map(|(k, &n)| k as f64 * n as f64)
            .sum::<f64>()
            / total as f64;
        println!("iterations histogram {histogram:?}, mean {mean:.2}");
        assert!(mean < 3.0, "{histogram:?}");
        assert!(histogram[8..].iter().all(|&n| n == 0), "{histogram:?}");
    }

    /// Transfer angles: anywhere, or within 1e-6 deg of 180, 0 or 360 degrees.
    fn transfer_angle() -> impl Strategy<Value = f64> {
        let tiny = 1e-6 * crate::constants::RAD_PER_DEG;
        prop_oneof![
            4 => 0.0..TAU,
            1 => (-tiny..tiny).prop_map(|d| PI + d),
            1 => 0.0..tiny,
            1 => (0.0..tiny).prop_map(|d| TAU - d),
            1 => Just(PI),
        ]
    }

    fn direction() -> impl Strategy<Value = Direction> {
        prop_oneof![Just(Direction::Prograde), Just(Direction::Retrograde)]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn solution_lands_on_r2(
            rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
            log_tof in -3.0..3.0f64, direction in direction(),
        ) {
            let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
            let tof = 10f64.powf(log_tof);
            let sol = match solve(r1, r2, tof, MU, direction) {
                Err(LambertError::DegenerateGeometry) if r1 == r2 => return Ok(()),
                other => other.unwrap(),
            };
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            prop_assert!(dr <= 1e-6, "r2 miss {:e}: {:?}", dr, sol);
            prop_assert!(dv <= 1e-6, "v2 miss {:e}: {:?}", dv, sol);
        }

        #[test]
        fn agrees_with_lambert_izzo(
            rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in 1e-3..(TAU - 1e-3),
            log_tof in -3.0..3.0f64, direction in direction(),
        ) {
            // lambert_izzo refuses (near-)collinear geometry; stay 1e-3 rad from it.
            prop_assume!((theta - PI).abs() > 1e-3);
            let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
            let tof = 10f64.powf(log_tof);
            let ours = solve(r1, r2, tof, MU, direction).unwrap();
            let (v1, v2) = izzo(r1, r2, tof, MU, direction);
            prop_assert!(rel(ours.v1, v1) < 1e-9, "{:?} vs {:?}", ours.v1, v1);
            prop_assert!(rel(ours.v2, v2) < 1e-9, "{:?} vs {:?}", ours.v2, v2);
        }

        #[test]
        fn retrograde_is_the_mirror_of_prograde(
            rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
            log_tof in -2.0..2.0f64,
        ) {
            let mirror = |v: Vec2| Vec2::new(v.x, -v.y);
            let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
            prop_assume!(r1 != r2);
            let tof = 10f64.powf(log_tof);
            let retro = solve(r1, r2, tof, MU, Direction::Retrograde).unwrap();
            let pro = solve(mirror(r1), mirror(r2), tof, MU, Direction::Prograde).unwrap();
            prop_assert!(rel(retro.v1, mirror(pro.v1)) < 1e-13);
            prop_assert!(rel(retro.v2, mirror(pro.v2)) < 1e-13);
            let a = transfer_angle_rad(r1, r2, Direction::Retrograde);
            let b = transfer_angle_rad(mirror(r1), mirror(r2), Direction::Prograde);
            prop_assert!((0.0..TAU).contains(&a));
            prop_assert!((a - b).abs() < 1e-12 || (a - b).abs() > TAU - 1e-12);
        }

        #[test]
        fn multi_rev_lands_on_r2(
            rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
            n in 1u32..4, margin in 0.0..2.0f64, left in any::<bool>(), direction in direction(),
        ) {
            let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
            prop_assume!(r1 != r2);
            // Above T(x = 0) = T00 + N pi an N-revolution arc always exists.
            let c = (r2 - r1).norm();
            let s = 0.5 * (rad1 + rad2 + c);
            let lambda = {
                let l = (1.0 - c / s).max(0.0).sqrt();
                if transfer_angle_rad(r1, r2, direction) > PI { -l } else { l }
            };
            let t0 = lambda.acos() + lambda * (1.0 - lambda * lambda).max(0.0).sqrt() + n as f64 * PI;
            let tof = t0 * (1.0 + margin) / (2.0 * MU / (s * s * s)).sqrt();
            let branch = if left { Branch::Left } else { Branch::Right };
            let sol = solve_multi_rev(r1, r2, tof, MU, direction, n, branch).unwrap();
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            prop_assert!(dr <= 1e-6, "r2 miss {:e}: {:?}", dr, sol);
            prop_assert!(dv <= 1e-6, "v2 miss {:e}: {:?}", dv, sol);
            // Below N pi (non-dimensional) there is none.
            let short = 0.999 * n as f64 * PI / (2.0 * MU / (s * s * s)).sqrt();
            prop_assert_eq!(solve_multi_rev(r1, r2, short, MU, direction, n, branch), Err(LambertError::NoSolution));
        }
    }
}
