//! Comparison with the Lambert solution of a trajectory's own endpoints.
//!
//! `r1`, `r2` are the first and last nodes' positions and the time of flight is
//! [`TrajectoryView::tof_s`]; the zero-revolution prograde Lambert arc gives `v1`, `v2`, and
//! `dv1 = |v1_lambert - v_first|`, `dv2 = |v2_lambert - v_last|`.

use super::{MetricError, TrajectoryView};
use crate::constants::{DRN_VELOCITY_SCALE_KM_S, MU_SUN_KM3_S2};
use crate::lambert::{self, Direction};

/// Velocity differences to the Lambert arc of the same endpoints and time of flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LambertComparison {
    /// |v1_lambert - v_first|, m/s.
    pub dv1_m_s: f64,
    /// |v2_lambert - v_last|, m/s.
    pub dv2_m_s: f64,
    /// `dv1` divided by 30 km/s (the paper's scaled value).
    pub dv1_scaled: f64,
    /// `dv2` divided by 30 km/s.
    pub dv2_scaled: f64,
}

/// The Lambert comparison of a trajectory (km, km/s, s).
pub fn lambert_comparison(view: &TrajectoryView<'_>) -> Result<LambertComparison, MetricError> {
    let (first, last) = (view.first(), view.last());
    let sol = lambert::solve(
        first.state.r,
        last.state.r,
        view.tof_s(),
        MU_SUN_KM3_S2,
        Direction::Prograde,
    )?;
    let dv1 = (sol.v1 - first.state.v).norm();
    let dv2 = (sol.v2 - last.state.v).norm();
    Ok(LambertComparison {
        dv1_m_s: dv1 * 1000.0,
        dv2_m_s: dv2 * 1000.0,
        dv1_scaled: dv1 / DRN_VELOCITY_SCALE_KM_S,
        dv2_scaled: dv2 / DRN_VELOCITY_SCALE_KM_S,
    })
}
