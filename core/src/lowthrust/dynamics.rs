//! The Pontryagin system of a thrusting spacecraft around the Sun, in non-dimensional units.
//!
//! State `y = [r (3), v (3), m, lambda_r (3), lambda_v (3), lambda_m]` (pykep's order), with
//! the parameters `mu`, `c1 = T_max`, `c2 = Isp g0`, the smoothing `eps` and the cost
//! multiplier `lambda0`, all in the units of [`Units`](super::problem::Units).
//!
//! ```text
//!   r' = v                    v' = -mu r / |r|^3 + c1 u / m * i        m' = -c1 / c2 u
//!   H  = lr.v + lv.(-mu r/|r|^3 + c1 u/m i) - lm c1/c2 u + l0 c1/c2 L(u)
//!        L(u) = u - eps ln(u (1 - u))   (fuel, log-barrier smoothing; eps = 1 is minimum energy)
//!        L(u) = 1                       (time; u = 1)
//!   i  = -lv / |lv|           rho = 1 - c2 |lv| / (m l0) - lm / l0     (switching function)
//!   u  = 2 eps / (rho + 2 eps + sqrt(rho^2 + 4 eps^2))
//!   lr' = -dH/dr = mu (lv / |r|^3 - 3 (r.lv) r / |r|^5)    lv' = -lr    lm' = -c1 u |lv| / m^2
//! ```
//!
//! The variational equations `S' = A(y) S` (`A = df/dy`, with `u`'s dependence on `y`
//! through `rho`) are applied column by column ([`tangent`]) without forming `A`.

/// Length of the state-costate vector.
pub const DIM: usize = 14;

/// What the control minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Objective {
    /// Propellant at a fixed time of flight: bang-bang throttle, smoothed by the logarithmic
    /// barrier `eps` and continued to a small `eps`.
    Fuel,
    /// The `eps = 1` end of the fuel homotopy: a smooth throttle, minimum "energy".
    Energy,
    /// Time of flight at full throttle (`u = 1`), the final time free.
    Time,
}

impl Objective {
    /// The name used in problem files: `fuel`, `energy` or `time`.
    pub const fn name(self) -> &'static str {
        match self {
            Objective::Fuel => "fuel",
            Objective::Energy => "energy",
            Objective::Time => "time",
        }
    }

    /// The objective named `text` (`fuel`, `energy`, `time`), if any.
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "fuel" => Some(Objective::Fuel),
            "energy" => Some(Objective::Energy),
            "time" => Some(Objective::Time),
            _ => None,
        }
    }
}

/// The constants of the system, non-dimensional.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Gravitational parameter (1 in the default units).
    pub mu: f64,
    /// Maximum thrust `c1 = T_max`, MASS L / TIME^2.
    pub c1: f64,
    /// Effective exhaust speed `c2 = Isp g0`, L / TIME.
    pub c2: f64,
    /// Smoothing of the throttle (dimensionless; unused for [`Objective::Time`]).
    pub eps: f64,
    /// Cost multiplier `lambda0` (dimensionless).
    pub l0: f64,
    /// Which throttle law applies.
    pub objective: Objective,
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn norm(a: &[f64]) -> f64 {
    libm::sqrt(dot(a, a))
}

/// The throttle's pieces at one point: `u`, `du/drho`, `rho` and `|lambda_v|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Control {
    /// Throttle in [0, 1].
    pub u: f64,
    /// `du/drho` (0 for minimum time).
    pub du_drho: f64,
    /// Switching function `rho` (dimensionless; thrust where it is negative).
    pub rho: f64,
    /// `|lambda_v|`.
    pub lv_norm: f64,
}

/// The smoothed throttle `u(rho)` and its derivative, free of cancellation for either sign
/// of `rho`: with `s = sqrt(rho^2 + 4 eps^2)` and `p = s + rho` (computed as
/// `4 eps^2 / (s - rho)` when `rho < 0`), `u = 2 eps / (2 eps + p)` and
/// `du/drho = -u^2 p / (2 eps s)`.
#[inline]
pub fn smoothed_throttle(rho: f64, eps: f64) -> (f64, f64) {
    let s = libm::sqrt(rho * rho + 4.0 * eps * eps);
    let p = if rho >= 0.0 {
        s + rho
    } else {
        4.0 * eps * eps / (s - rho)
    };
    let u = 2.0 * eps / (2.0 * eps + p);
    (u, -u * u * p / (2.0 * eps * s))
}

/// The switching function `rho` at `y` (dimensionless).
#[inline]
pub fn switching(y: &[f64; DIM], p: &Params) -> f64 {
    let lv = norm(&y[10..13]);
    match p.objective {
        Objective::Time => -p.c2 * lv / (y[6] * p.l0) - y[13] / p.l0,
        _ => 1.0 - p.c2 * lv / (y[6] * p.l0) - y[13] / p.l0,
    }
}

/// The optimal throttle at `y` (Pontryagin's minimum principle).
#[inline]
pub fn control(y: &[f64; DIM], p: &Params) -> Control {
    let lv_norm = norm(&y[10..13]);
    let rho = switching(y, p);
    match p.objective {
        Objective::Time => Control {
            u: 1.0,
            du_drho: 0.0,
            rho,
            lv_norm,
        },
        _ => {
            let (u, du_drho) = smoothed_throttle(rho, p.eps);
            Control {
                u,
                du_drho,
                rho,
                lv_norm,
            }
        }
    }
}

/// `dy/dt` of the Pontryagin system at `y`.
#[inline]
pub fn rhs(y: &[f64; DIM], p: &Params, out: &mut [f64]) {
    let c = control(y, p);
    rhs_with(y, p, &c, out);
}

#[inline]
fn rhs_with(y: &[f64; DIM], p: &Params, c: &Control, out: &mut [f64]) {
    let r = &y[0..3];
    let lv = &y[10..13];
    let m = y[6];
    let r2 = dot(r, r);
    let rn = libm::sqrt(r2);
    let r3 = r2 * rn;
    let r5 = r3 * r2;
    let rl = dot(r, lv);
    // Thrust acceleration c1 u / m along -lv / |lv|.
    let k = if c.lv_norm > 0.0 {
        p.c1 * c.u / (m * c.lv_norm)
    } else {
        0.0
    };
    for i in 0..3 {
        out[i] = y[3 + i];
        out[3 + i] = -p.mu * r[i] / r3 - k * lv[i];
        out[7 + i] = p.mu * (lv[i] / r3 - 3.0 * rl * r[i] / r5);
        out[10 + i] = -y[7 + i];
    }
    out[6] = -p.c1 / p.c2 * c.u;
    out[13] = -p.c1 * c.u * c.lv_norm / (m * m);
}

/// The Hamiltonian `H(y)` with the optimal control (non-dimensional).
pub fn hamiltonian(y: &[f64; DIM], p: &Params) -> f64 {
    let c = control(y, p);
    let mut f = [0.0; DIM];
    rhs_with(y, p, &c, &mut f);
    let mut h = 0.0;
    for i in 0..6 {
        // lr.r' + lv.v'
        h += y[7 + i] * f[i];
    }
    h += y[13] * f[6];
    let running = match p.objective {
        Objective::Time => 1.0,
        _ => {
            let u = c.u.clamp(f64::MIN_POSITIVE, 1.0 - f64::EPSILON);
            c.u - p.eps * libm::log(u * (1.0 - u))
        }
    };
    h + p.l0 * p.c1 / p.c2 * running
}

/// `dy/dt` at `y` and the tangents `A(y) s_j` of `columns` directions at once.
///
/// `state` holds `[y (14), s_1 (14), ..., s_K (14)]` and `out` the same shape. `l0_column`
/// names the column (if any) that is the derivative with respect to `lambda0`, which adds
/// the forcing `df/dl0`.
pub fn tangent(state: &[f64], p: &Params, l0_column: Option<usize>, out: &mut [f64]) {
    let mut y = [0.0; DIM];
    y.copy_from_slice(&state[..DIM]);
    let c = control(&y, p);
    rhs_with(&y, p, &c, &mut out[..DIM]);

    let r = &y[0..3];
    let lv = &y[10..13];
    let m = y[6];
    let q = c.lv_norm;
    let r2 = dot(r, r);
    let rn = libm::sqrt(r2);
    let r3 = r2 * rn;
    let r5 = r3 * r2;
    let r7 = r5 * r2;
    let rl = dot(r, lv);
    let mut ihat = [0.0; 3];
    if q > 0.0 {
        for i in 0..3 {
            ihat[i] = lv[i] / q;
        }
    }
    // d rho / d(m, lv, lm, l0).
    let (rho_m, rho_lv, rho_lm, rho_l0) = match p.objective {
        Objective::Time => (0.0, 0.0, 0.0, 0.0),
        _ => (
            p.c2 * q / (m * m * p.l0),
            -p.c2 / (m * p.l0),
            -1.0 / p.l0,
            (p.c2 * q / m + y[13]) / (p.l0 * p.l0),
        ),
    };
    let columns = state.len() / DIM - 1;
    for j in 0..columns {
        let s = &state[DIM * (j + 1)..DIM * (j + 2)];
        let (dr, dv, dm, dlr, dlv, dlm) = (&s[0..3], &s[3..6], s[6], &s[7..10], &s[10..13], s[13]);
        let dl0 = if l0_column == Some(j) { 1.0 } else { 0.0 };
        let ihat_dlv = dot(&ihat, dlv);
        let drho = rho_m * dm + rho_lv * ihat_dlv + rho_lm * dlm + rho_l0 * dl0;
        let du = c.du_drho * drho;
        let rdr = dot(r, dr);
        let lvdr = dot(lv, dr);
        let o = &mut out[DIM * (j + 1)..DIM * (j + 2)];
        for i in 0..3 {
            // G dr with G = -mu (I / r^3 - 3 r r^T / r^5).
            let g_dr = -p.mu * (dr[i] / r3 - 3.0 * r[i] * rdr / r5);
            let g_dlv = -p.mu * (dlv[i] / r3 - 3.0 * r[i] * dot(r, dlv) / r5);
            let dihat = if q > 0.0 {
                (dlv[i] - ihat[i] * ihat_dlv) / q
            } else {
                0.0
            };
            o[i] = dv[i];
            o[3 + i] = g_dr - p.c1 / m * ((du - c.u * dm / m) * ihat[i] + c.u * dihat);
            o[7 + i] = -g_dlv
                + p.mu
                    * (-3.0 * lv[i] * rdr / r5 - 3.0 * (dr[i] * rl + r[i] * lvdr) / r5 + 15.0 * r[i] * rl * rdr / r7);
            o[10 + i] = -dlr[i];
        }
        o[6] = -p.c1 / p.c2 * du;
        o[13] = -p.c1 * (du * q / (m * m) + c.u * ihat_dlv / (m * m) - 2.0 * c.u * q * dm / (m * m * m));
    }
}
