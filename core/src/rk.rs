//! Fixed-step explicit Runge-Kutta integration of `dy/dt = f(t, y)`.
//!
//! Two methods, both with a step count chosen by the caller (fixed work, fixed time: what an
//! onboard loop wants):
//! - [`Method::Rk4`]: the classical 4-stage, 4th-order method.
//! - [`Method::Rk8`]: the 12-stage, 8th-order propagation formula of Dormand and Prince's
//!   DOP853 (Hairer, Norsett and Wanner, *Solving ODEs I*), used here without its error
//!   estimator.
//!
//! Units are the caller's: `t` and the duration in s, `y` in whatever `f` expects. For
//! two-body motion use [`propagate_two_body`] (L, L/s, `mu` in L^3/s^2).
//!
//! ## Error against exact Kepler propagation
//! `cargo run --release -p traj-core --example rk_error` measures the DRN of the dataset's
//! exact arcs with RK half segments (so the DRN is the RK error). Worst case over 1,800
//! grid arcs, by nodes (half segment 9.0 / 2.1 / 0.53 / 0.13 days for a 270-day arc):
//!
//! | nodes | RK8 x1 | RK8 x2 | RK8 x4 | RK4 x4 | RK4 x16 | RK4 x64 |
//! |---|---|---|---|---|---|---|
//! | 16 | 3.6e-11 | 1.6e-13 | 8.6e-16 | 3.8e-8 | 1.5e-10 | 5.7e-13 |
//! | 64 | 6.2e-16 | 6.5e-16 | 6.9e-16 | 2.9e-11 | 1.1e-13 | 8.2e-16 |
//! | 256 | 5.6e-16 | 5.8e-16 | 6.2e-16 | 2.7e-14 | 5.9e-16 | 6.7e-16 |
//! | 1024 | 5.4e-16 | 5.7e-16 | 6.0e-16 | 5.3e-16 | 5.7e-16 | 6.6e-16 |
//!
//! (the Kepler DRN of the same arcs is 5e-16 to 7e-16: rounding). RK8 with 2 steps per half
//! segment is [`DEFAULT_RK`](crate::metrics::DEFAULT_RK).

use crate::state::{PlanarState, Vec2};
use nalgebra::SVector;

/// Which Runge-Kutta formula to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Method {
    /// Classical RK4: 4 evaluations of `f` per step, global error O(h^4).
    Rk4,
    /// DOP853's 8th-order formula: 12 evaluations of `f` per step, global error O(h^8).
    Rk8,
}

impl Method {
    /// Evaluations of `f` per step.
    pub const fn stages(self) -> u32 {
        match self {
            Method::Rk4 => 4,
            Method::Rk8 => 12,
        }
    }
}

/// Why an integration failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RkError {
    /// Zero steps were asked for.
    ZeroSteps,
    /// The start, the duration or the result is NaN or infinite.
    NonFinite,
    /// The two-body radius is zero (the dynamics are singular).
    ZeroRadius,
}

impl core::fmt::Display for RkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            RkError::ZeroSteps => "rk: the step count must be at least 1",
            RkError::NonFinite => "rk: non-finite start, duration or result",
            RkError::ZeroRadius => "rk: two-body radius is zero",
        })
    }
}

impl core::error::Error for RkError {}

// DOP853 nodes c_i, coupling a_ij (row i, i = 1..11) and 8th-order weights b_i.
// The published coefficients carry more digits than f64 holds; they are kept as printed.
#[allow(clippy::excessive_precision)]
pub(crate) const C: [f64; 12] = [
    0.0,
    0.526001519587677318785587544488e-1,
    0.789002279381515978178381316732e-1,
    0.118350341907227396726757197510,
    0.281649658092772603273242802490,
    0.333333333333333333333333333333,
    0.25,
    0.307692307692307692307692307692,
    0.651282051282051282051282051282,
    0.6,
    0.857142857142857142857142857142,
    1.0,
];

#[allow(clippy::excessive_precision)]
pub(crate) const A: [[f64; 11]; 12] = [
    [0.0; 11],
    [
        5.26001519587677318785587544488e-2,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        1.97250569845378994544595329183e-2,
        5.91751709536136983633785987549e-2,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        2.95875854768068491816892993775e-2,
        0.,
        8.87627564304205475450678981324e-2,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        2.41365134159266685502369798665e-1,
        0.,
        -8.84549479328286085344864962717e-1,
        9.24834003261792003115737966543e-1,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        3.7037037037037037037037037037e-2,
        0.,
        0.,
        1.70828608729473871279604482173e-1,
        1.25467687566822425016691814123e-1,
        0.,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        3.7109375e-2,
        0.,
        0.,
        1.70252211019544039314978060272e-1,
        6.02165389804559606850219397283e-2,
        -1.7578125e-2,
        0.,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        3.70920001185047927108779319836e-2,
        0.,
        0.,
        1.70383925712239993810214054705e-1,
        1.07262030446373284651809199168e-1,
        -1.53194377486244017527936158236e-2,
        8.27378916381402288758473766002e-3,
        0.,
        0.,
        0.,
        0.,
    ],
    [
        6.24110958716075717114429577812e-1,
        0.,
        0.,
        -3.36089262944694129406857109825,
        -8.68219346841726006818189891453e-1,
        2.75920996994467083049415600797e1,
        2.01540675504778934086186788979e1,
        -4.34898841810699588477366255144e1,
        0.,
        0.,
        0.,
    ],
    [
        4.77662536438264365890433908527e-1,
        0.,
        0.,
        -2.48811461997166764192642586468,
        -5.90290826836842996371446475743e-1,
        2.12300514481811942347288949897e1,
        1.52792336328824235832596922938e1,
        -3.32882109689848629194453265587e1,
        -2.03312017085086261358222928593e-2,
        0.,
        0.,
    ],
    [
        -9.3714243008598732571704021658e-1,
        0.,
        0.,
        5.18637242884406370830023853209,
        1.09143734899672957818500254654,
        -8.14978701074692612513997267357,
        -1.85200656599969598641566180701e1,
        2.27394870993505042818970056734e1,
        2.49360555267965238987089396762,
        -3.0467644718982195003823669022,
        0.,
    ],
    [
        2.27331014751653820792359768449,
        0.,
        0.,
        -1.05344954667372501984066689879e1,
        -2.00087205822486249909675718444,
        -1.79589318631187989172765950534e1,
        2.79488845294199600508499808837e1,
        -2.85899827713502369474065508674,
        -8.87285693353062954433549289258,
        1.23605671757943030647266201528e1,
        6.43392746015763530355970484046e-1,
    ],
];

#[allow(clippy::excessive_precision)]
pub(crate) const B: [f64; 12] = [
    5.42937341165687622380535766363e-2,
    0.0,
    0.0,
    0.0,
    0.0,
    4.45031289275240888144113950566,
    1.89151789931450038304281599044,
    -5.8012039600105847814672114227,
    3.1116436695781989440891606237e-1,
    -1.52160949662516078556178806805e-1,
    2.01365400804030348374776537501e-1,
    4.47106157277725905176885569043e-2,
];

/// One RK4 step of size `h` (s) from `(t, y)`.
#[inline]
fn rk4_step<const N: usize, F>(f: &mut F, t: f64, y: &SVector<f64, N>, h: f64) -> SVector<f64, N>
where
    F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    let k1 = f(t, y);
    let k2 = f(t + 0.5 * h, &(y + k1 * (0.5 * h)));
    let k3 = f(t + 0.5 * h, &(y + k2 * (0.5 * h)));
    let k4 = f(t + h, &(y + k3 * h));
    y + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// One DOP853 8th-order step of size `h` (s) from `(t, y)`.
#[inline]
fn rk8_step<const N: usize, F>(f: &mut F, t: f64, y: &SVector<f64, N>, h: f64) -> SVector<f64, N>
where
    F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    let mut k = [SVector::<f64, N>::zeros(); 12];
    k[0] = f(t, y);
    for i in 1..12 {
        let mut yi = *y;
        for (j, kj) in k.iter().enumerate().take(i) {
            let a = A[i][j];
            if a != 0.0 {
                yi += kj * (a * h);
            }
        }
        k[i] = f(t + C[i] * h, &yi);
    }
    let mut out = *y;
    for (kj, &b) in k.iter().zip(B.iter()) {
        if b != 0.0 {
            out += kj * (b * h);
        }
    }
    out
}

/// Integrates `dy/dt = f(t, y)` from `(t0_s, y0)` over `duration_s` (negative goes back)
/// in `steps` equal steps of `method`. Returns `y(t0 + duration)`.
pub fn integrate<const N: usize, F>(
    method: Method,
    mut f: F,
    t0_s: f64,
    y0: SVector<f64, N>,
    duration_s: f64,
    steps: u32,
) -> Result<SVector<f64, N>, RkError>
where
    F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    if steps == 0 {
        return Err(RkError::ZeroSteps);
    }
    if !t0_s.is_finite() || !duration_s.is_finite() || !y0.iter().all(|v| v.is_finite()) {
        return Err(RkError::NonFinite);
    }
    let h = duration_s / f64::from(steps);
    let mut y = y0;
    for i in 0..steps {
        let t = t0_s + f64::from(i) * h;
        y = match method {
            Method::Rk4 => rk4_step(&mut f, t, &y, h),
            Method::Rk8 => rk8_step(&mut f, t, &y, h),
        };
    }
    if y.iter().all(|v| v.is_finite()) {
        Ok(y)
    } else {
        Err(RkError::NonFinite)
    }
}

/// Two-body acceleration field: `d/dt [x, y, vx, vy] = [vx, vy, -mu x/r^3, -mu y/r^3]`
/// (L, L/s, `mu` in L^3/s^2).
#[inline]
pub fn two_body(mu: f64) -> impl Fn(f64, &SVector<f64, 4>) -> SVector<f64, 4> + Copy {
    move |_t, y| {
        let r2 = y[0] * y[0] + y[1] * y[1];
        let k = -mu / (r2 * libm::sqrt(r2));
        SVector::<f64, 4>::new(y[2], y[3], k * y[0], k * y[1])
    }
}

/// Propagates a planar two-body state by `dt_s` seconds with `steps` fixed steps of
/// `method`. Units: L, L/s, `mu` in L^3/s^2.
pub fn propagate_two_body(
    state: &PlanarState,
    dt_s: f64,
    mu: f64,
    method: Method,
    steps: u32,
) -> Result<PlanarState, RkError> {
    if state.r.norm_squared() == 0.0 {
        return Err(RkError::ZeroRadius);
    }
    let y0 = SVector::<f64, 4>::new(state.r.x, state.r.y, state.v.x, state.v.y);
    let y = integrate(method, two_body(mu), 0.0, y0, dt_s, steps)?;
    Ok(PlanarState {
        r: Vec2::new(y[0], y[1]),
        v: Vec2::new(y[2], y[3]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kepler;

    #[test]
    fn exponential_growth_orders() {
        // y' = y: the error ratio between h and h/2 shows the order.
        let f = |_t: f64, y: &SVector<f64, 1>| *y;
        let exact = 1.0_f64.exp();
        for (method, order) in [(Method::Rk4, 4.0), (Method::Rk8, 8.0)] {
            let e1 = (integrate(method, f, 0.0, SVector::<f64, 1>::new(1.0), 1.0, 2).unwrap()[0] - exact).abs();
            let e2 = (integrate(method, f, 0.0, SVector::<f64, 1>::new(1.0), 1.0, 4).unwrap()[0] - exact).abs();
            let observed = (e1 / e2).log2();
            assert!((observed - order).abs() < 0.6, "{method:?}: observed order {observed}");
        }
    }

    #[test]
    fn time_dependent_rhs_is_exact_for_polynomials() {
        // y' = 8 t^7 integrates exactly with an 8th-order method: y(1) = 1.
        let f = |t: f64, _y: &SVector<f64, 1>| SVector::<f64, 1>::new(8.0 * t.powi(7));
        let y = integrate(Method::Rk8, f, 0.0, SVector::<f64, 1>::new(0.0), 1.0, 1).unwrap();
        assert!((y[0] - 1.0).abs() < 1e-14, "{}", y[0]);
    }

    #[test]
    fn two_body_matches_kepler() {
        let s = PlanarState::new(1.0, 0.1, -0.05, 1.1);
        for &dt in &[0.5, -0.5, 3.0] {
            let exact = kepler::propagate(&s, dt, 1.0).unwrap();
            let rk8 = propagate_two_body(&s, dt, 1.0, Method::Rk8, 40).unwrap();
            let rk4 = propagate_two_body(&s, dt, 1.0, Method::Rk4, 400).unwrap();
            assert!((rk8.r - exact.r).norm() < 1e-13, "{dt}: {}", (rk8.r - exact.r).norm());
            assert!((rk4.r - exact.r).norm() < 1e-9, "{dt}: {}", (rk4.r - exact.r).norm());
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let s = PlanarState::new(1.0, 0.0, 0.0, 1.0);
        assert_eq!(
            propagate_two_body(&s, 1.0, 1.0, Method::Rk8, 0),
            Err(RkError::ZeroSteps)
        );
        assert_eq!(
            propagate_two_body(&s, f64::NAN, 1.0, Method::Rk8, 1),
            Err(RkError::NonFinite)
        );
        let z = PlanarState::new(0.0, 0.0, 0.0, 1.0);
        assert_eq!(
            propagate_two_body(&z, 1.0, 1.0, Method::Rk4, 1),
            Err(RkError::ZeroRadius)
        );
    }
}
