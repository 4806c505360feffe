//! Dynamics for the corrector: a planar force model `dy/dt = f(t, y)` with its Jacobian, and
//! propagation of a state together with its state transition matrix by the fixed-step RK of
//! [`crate::rk`].
//!
//! The state is `y = [x, y, vx, vy]` in the caller's units (the corrector uses km and km/s).
//! The state transition matrix `Phi(t) = dy(t)/dy(t0)` obeys `dPhi/dt = J(t, y) Phi`,
//! `Phi(t0) = I`, integrated with `y` as one 20-value system (`y`, then `Phi` column-major).

use nalgebra::{SMatrix, SVector};

use crate::rk::{self, Method, RkError};

/// A state `[x, y, vx, vy]`.
pub type State4 = SVector<f64, 4>;
/// A 4 x 4 matrix (Jacobians, state transition matrices).
pub type Mat4 = SMatrix<f64, 4, 4>;

/// A planar force model. Implement it to plug in perturbed dynamics; [`TwoBody`] is supplied.
pub trait Dynamics {
    /// `dy/dt` at time `t_s` (s) for state `y` (L, L/s): `[vx, vy, ax, ay]`.
    fn derivative(&self, t_s: f64, y: &State4) -> State4;
    /// The Jacobian `d(dy/dt)/dy` at `(t_s, y)`.
    fn jacobian(&self, t_s: f64, y: &State4) -> Mat4;
}

/// Point-mass gravity of one body at the origin, `mu` in L^3/s^2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoBody {
    /// Gravitational parameter, L^3/s^2 (km^3/s^2 for the corrector's km and km/s).
    pub mu: f64,
}

impl Dynamics for TwoBody {
    fn derivative(&self, _t_s: f64, y: &State4) -> State4 {
        let r2 = y[0] * y[0] + y[1] * y[1];
        let k = -self.mu / (r2 * libm::sqrt(r2));
        State4::new(y[2], y[3], k * y[0], k * y[1])
    }

    /// `d a / d r = mu / r^5 (3 r r^T - r^2 I)`; velocity rows are the identity.
    fn jacobian(&self, _t_s: f64, y: &State4) -> Mat4 {
        let (x, yy) = (y[0], y[1]);
        let r2 = x * x + yy * yy;
        let r5 = r2 * r2 * libm::sqrt(r2);
        let c = self.mu / r5;
        let (gxx, gxy, gyy) = (c * (3.0 * x * x - r2), c * 3.0 * x * yy, c * (3.0 * yy * yy - r2));
        #[rustfmt::skip]
        let j = Mat4::new(
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            gxx, gxy, 0.0, 0.0,
            gxy, gyy, 0.0, 0.0,
        );
        j
    }
}

/// Propagates `y0` from `t0_s` by `dt_s` (negative goes back) in `steps` steps of `method`,
/// with the state transition matrix. Returns `(y(t0 + dt), Phi)`.
///
/// Errors: [`RkError`] for zero steps or a non-finite result (for example a zero radius).
pub fn propagate_with_stm<D: Dynamics>(
    dynamics: &D,
    method: Method,
    steps: u32,
    t0_s: f64,
    y0: &State4,
    dt_s: f64,
) -> Result<(State4, Mat4), RkError> {
    let mut z0 = SVector::<f64, 20>::zeros();
    z0.fixed_rows_mut::<4>(0).copy_from(y0);
    for i in 0..4 {
        z0[4 + 5 * i] = 1.0; // Phi(t0) = I, column-major after the state
    }
    let f = |t: f64, z: &SVector<f64, 20>| {
        let y: State4 = z.fixed_rows::<4>(0).into_owned();
        let phi = Mat4::from_column_slice(&z.as_slice()[4..]);
        let mut out = SVector::<f64, 20>::zeros();
        out.fixed_rows_mut::<4>(0).copy_from(&dynamics.derivative(t, &y));
        let dphi = dynamics.jacobian(t, &y) * phi;
        out.as_mut_slice()[4..].copy_from_slice(dphi.as_slice());
        out
    };
    let z = rk::integrate(method, f, t0_s, z0, dt_s, steps)?;
    let y = z.fixed_rows::<4>(0).into_owned();
    let phi = Mat4::from_column_slice(&z.as_slice()[4..]);
    Ok((y, phi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constants::MU_SUN_KM3_S2;
    use crate::kepler;
    use crate::state::PlanarState;

    fn earthish() -> State4 {
        State4::new(1.4e8, 3.0e7, -6.0, 28.0)
    }

    #[test]
    fn the_state_matches_kepler_and_the_stm_matches_finite_differences() {
        let dynamics = TwoBody { mu: MU_SUN_KM3_S2 };
        let y0 = earthish();
        let dt = 20.0 * 86_400.0;
        let (y, phi) = propagate_with_stm(&dynamics, Method::Rk8, 8, 0.0, &y0, dt).unwrap();
        let exact = kepler::propagate(&PlanarState::new(y0[0], y0[1], y0[2], y0[3]), dt, MU_SUN_KM3_S2).unwrap();
        assert!(
            (y[0] - exact.r.x).abs() < 1e-3 && (y[1] - exact.r.y).abs() < 1e-3,
            "{y} vs {exact:?}"
        );
        assert!((y[2] - exact.v.x).abs() < 1e-9 && (y[3] - exact.v.y).abs() < 1e-9);
        // Central differences of the Kepler map, step 1 km and 1 mm/s.
        for j in 0..4 {
            let h = if j < 2 { 1.0 } else { 1e-6 };
            let mut plus = y0;
            let mut minus = y0;
            plus[j] += h;
            minus[j] -= h;
            let p =
                kepler::propagate(&PlanarState::new(plus[0], plus[1], plus[2], plus[3]), dt, MU_SUN_KM3_S2).unwrap();
            let m = kepler::propagate(
                &PlanarState::new(minus[0], minus[1], minus[2], minus[3]),
                dt,
                MU_SUN_KM3_S2,
            )
            .unwrap();
            let fd = [(p.r.x - m.r.x), (p.r.y - m.r.y), (p.v.x - m.v.x), (p.v.y - m.v.y)].map(|d| d / (2.0 * h));
            for i in 0..4 {
                let scale = phi.row(i).abs().max().max(1e-12);
                let rel = (phi[(i, j)] - fd[i]).abs() / scale;
                assert!(
                    rel < 1e-5,
                    "Phi[{i},{j}] = {} vs finite difference {}",
                    phi[(i, j)],
                    fd[i]
                );
            }
        }
    }

    #[test]
    fn two_body_stm_is_symplectic() {
        // det Phi = 1 for a Hamiltonian flow.
        let (_, phi) =
            propagate_with_stm(&TwoBody { mu: MU_SUN_KM3_S2 }, Method::Rk8, 8, 0.0, &earthish(), -3.0e6).unwrap();
        assert!((phi.determinant() - 1.0).abs() < 1e-8, "{}", phi.determinant());
    }

    #[test]
    fn zero_radius_is_an_error() {
        let r = propagate_with_stm(
            &TwoBody { mu: 1.0 },
            Method::Rk4,
            2,
            0.0,
            &State4::new(0.0, 0.0, 1.0, 0.0),
            1.0,
        );
        assert_eq!(r.map(|_| ()), Err(RkError::NonFinite));
    }
}
