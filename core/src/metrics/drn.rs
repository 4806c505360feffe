//! Dynamics residual norm (DRN) and its condensed form (EDRN).
//!
//! For each of the `n - 1` segments, node `i` is propagated forward and node `i + 1`
//! backward by half the segment's time `(t[i+1] - t[i]) / 2`; the defect is the difference
//! of the two states, positions divided by 1 AU ([`DRN_POSITION_SCALE_KM`]) and velocities
//! by 30 km/s ([`DRN_VELOCITY_SCALE_KM_S`]):
//!
//! ```text
//!   DRN = sqrt( sum over segments and the 4 components of defect^2 / (4 (n - 1)) )
//! ```
//!
//! The EDRN is the DRN of the 16 nodes with 1-based indices `1, 1 + s, ..., 1 + 14 s, n`,
//! `s = floor((n - 2) / 15)` (the paper's rule; the last gap is longer), and equals the DRN
//! for `n <= 16`.

use super::{MetricError, Node, TrajectoryView};
use crate::constants::{DRN_POSITION_SCALE_KM, DRN_VELOCITY_SCALE_KM_S, MU_SUN_KM3_S2};
use crate::{kepler, rk, state::PlanarState};

/// How half segments are propagated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Propagator {
    /// Exact two-body propagation (universal variables): the reference.
    Kepler,
    /// Fixed-step Runge-Kutta with `steps` steps per half segment: the onboard choice.
    Rk {
        /// RK4 or RK8.
        method: rk::Method,
        /// Steps per half segment.
        steps: u32,
    },
}

/// The onboard default: RK8 with 2 steps per half segment. On the dataset's exact arcs
/// its DRN is at most 1.6e-13 at 16 nodes and at the rounding floor (~6e-16) from 64 nodes
/// up (`cargo run --release -p traj-core --example rk_error`; table in the README).
pub const DEFAULT_RK: Propagator = Propagator::Rk {
    method: rk::Method::Rk8,
    steps: 2,
};

impl Propagator {
    /// Propagates a state (km, km/s) by `dt_s` seconds under the Sun's gravity.
    pub fn propagate(&self, state: &PlanarState, dt_s: f64) -> Result<PlanarState, MetricError> {
        Ok(match *self {
            Propagator::Kepler => kepler::propagate(state, dt_s, MU_SUN_KM3_S2)?,
            Propagator::Rk { method, steps } => rk::propagate_two_body(state, dt_s, MU_SUN_KM3_S2, method, steps)?,
        })
    }
}

/// The scaled midpoint defect of the segment from node `a` to node `b`, the one definition
/// the DRN and the corrector share:
///
/// ```text
///   h = (t_b - t_a) / 2,   d = S (propagate(a, +h) - propagate(b, -h)),
///   S = diag(1/AU, 1/AU, 1/(30 km/s), 1/(30 km/s))
/// ```
///
/// `propagate(node, dt_s)` moves a node's state (km, km/s) by `dt_s` seconds; it is called
/// for `a` first, then for `b`. Returns `[dx, dy, dvx, dvy]` (dimensionless), not checked
/// for finiteness.
pub fn midpoint_defect<E>(
    a: &Node,
    b: &Node,
    mut propagate: impl FnMut(&Node, f64) -> Result<PlanarState, E>,
) -> Result<[f64; 4], E> {
    let half = 0.5 * (b.t_s - a.t_s);
    let fwd = propagate(a, half)?;
    let bwd = propagate(b, -half)?;
    Ok([
        (fwd.r.x - bwd.r.x) / DRN_POSITION_SCALE_KM,
        (fwd.r.y - bwd.r.y) / DRN_POSITION_SCALE_KM,
        (fwd.v.x - bwd.v.x) / DRN_VELOCITY_SCALE_KM_S,
        (fwd.v.y - bwd.v.y) / DRN_VELOCITY_SCALE_KM_S,
    ])
}

/// [`midpoint_defect`] under `propagator`; [`MetricError::NonFinite`] when a propagation of
/// finite but extreme nodes overflows (fixed-step RK does not report that itself).
fn defect(a: &Node, b: &Node, propagator: &Propagator) -> Result<[f64; 4], MetricError> {
    let d = midpoint_defect(a, b, |node, dt_s| propagator.propagate(&node.state, dt_s))?;
    if d.iter().all(|v| v.is_finite()) {
        Ok(d)
    } else {
        Err(MetricError::NonFinite)
    }
}

/// Calls `visit(segment, scaled_defect)` for each of the `n - 1` segments in order (the
/// defect per node that the evaluation plots).
pub fn segment_defects(
    view: &TrajectoryView<'_>,
    propagator: &Propagator,
    mut visit: impl FnMut(usize, [f64; 4]),
) -> Result<(), MetricError> {
    let mut prev = view.first();
    for i in 1..view.len() {
        let next = view.node(i);
        visit(i - 1, defect(&prev, &next, propagator)?);
        prev = next;
    }
    Ok(())
}

/// DRN over `count >= 2` nodes given by `node_at(0..count)`.
fn drn_of(count: usize, node_at: impl Fn(usize) -> Node, propagator: &Propagator) -> Result<f64, MetricError> {
    let mut sum = 0.0;
    let mut prev = node_at(0);
    for j in 1..count {
        let next = node_at(j);
        sum += defect(&prev, &next, propagator)?.iter().map(|d| d * d).sum::<f64>();
        prev = next;
    }
    let drn = libm::sqrt(sum / (4.0 * (count - 1) as f64));
    if drn.is_finite() {
        Ok(drn)
    } else {
        Err(MetricError::NonFinite)
    }
}

/// The DRN of a trajectory (dimensionless). Errors: [`MetricError::NonFinite`] also when a
/// propagation or the sum of squared defects overflows.
pub fn drn(view: &TrajectoryView<'_>, propagator: &Propagator) -> Result<f64, MetricError> {
    drn_of(view.len(), |k| view.node(k), propagator)
}

/// 0-based index of the `j`-th of the 16 EDRN nodes of an `n`-node trajectory (`n > 16`).
pub const fn edrn_index(j: usize, n: usize) -> usize {
    if j >= 15 { n - 1 } else { j * ((n - 2) / 15) }
}

/// The EDRN: the DRN of the 16 condensed nodes (the DRN itself for `n <= 16`).
pub fn edrn(view: &TrajectoryView<'_>, propagator: &Propagator) -> Result<f64, MetricError> {
    let n = view.len();
    if n <= 16 {
        return drn(view, propagator);
    }
    drn_of(16, |j| view.node(edrn_index(j, n)), propagator)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::PlanarState;
    use std::vec::Vec;

    /// An exact arc of `n` nodes over `tof_s` from a near-circular 1 AU orbit (km, km/s).
    fn exact_arc(n: usize, tof_s: f64) -> Vec<f64> {
        let s0 = PlanarState::new(1.5e8, 0.0, 0.0, 32.0);
        let mut rows = std::vec![0.0; 5 * n];
        kepler::sample_arc(&s0, tof_s, MU_SUN_KM3_S2, &mut rows).unwrap();
        rows
    }

    #[test]
    fn an_overflowing_propagation_is_an_error_not_an_infinite_drn() {
        let mut data = exact_arc(16, 200.0 * 86_400.0);
        data[3 * 16 + 5] = 1e300; // vx of node 5, km/s: finite, but the RK steps overflow
        let view = TrajectoryView::new(&data, 16).unwrap();
        assert_eq!(drn(&view, &DEFAULT_RK), Err(MetricError::NonFinite));
        assert_eq!(edrn(&view, &DEFAULT_RK), Err(MetricError::NonFinite));
    }

    #[test]
    fn exact_arcs_have_zero_drn() {
        for n in [16, 64, 256] {
            let data = exact_arc(n, 200.0 * 86_400.0);
            let view = TrajectoryView::new(&data, n).unwrap();
            let k = drn(&view, &Propagator::Kepler).unwrap();
            let r = drn(&view, &DEFAULT_RK).unwrap();
            assert!(k < 1e-14, "{n}: kepler {k}");
            assert!(r < 1e-10, "{n}: rk {r}");
            assert!(edrn(&view, &Propagator::Kepler).unwrap() < 1e-14);
        }
    }

    #[test]
    fn a_velocity_kick_shows_up_with_the_expected_size() {
        let n = 16;
        let mut data = exact_arc(n, 200.0 * 86_400.0);
        // A kick of 30 m/s in vx at the middle node enters two segments' defects with a
        // velocity part of 1e-3 each, plus position parts it causes over half a segment.
        data[3 * n + 8] += 0.03;
        let view = TrajectoryView::new(&data, n).unwrap();
        let d = drn(&view, &Propagator::Kepler).unwrap();
        let lower = (2.0 * 1e-6 / (4.0 * 15.0_f64)).sqrt();
        assert!(d > lower && d < 3.0 * lower, "{d} vs {lower}");
        let mut seen = std::vec![];
        segment_defects(&view, &Propagator::Kepler, |i, def| seen.push((i, def[2]))).unwrap();
        assert_eq!(seen.len(), 15);
        assert!(seen[7].1.abs() > 9e-4 && seen[8].1.abs() > 9e-4 && seen[0].1.abs() < 1e-12);
    }

    #[test]
    fn edrn_indices_follow_the_paper() {
        // n = 64: s = 4, 1-based 1, 5, ..., 57, 64.
        let idx: Vec<usize> = (0..16).map(|j| edrn_index(j, 64)).collect();
        assert_eq!(idx, [0, 4, 8, 12, 16, 20, 24, 28, 32, 36, 40, 44, 48, 52, 56, 63]);
        // n = 1024: s = 68.
        assert_eq!(edrn_index(14, 1024), 14 * 68);
        assert_eq!(edrn_index(15, 1024), 1023);
    }

    #[test]
    fn bad_views_are_errors() {
        assert_eq!(TrajectoryView::new(&[0.0; 9], 2).unwrap_err(), MetricError::BadShape);
        assert_eq!(TrajectoryView::new(&[0.0; 5], 1).unwrap_err(), MetricError::BadShape);
        let mut d = [1.0; 10];
        d[3] = f64::NAN;
        assert_eq!(TrajectoryView::new(&d, 2).unwrap_err(), MetricError::NonFinite);
        // A node at the Sun cannot be propagated.
        let zeros = [0.0; 10];
        let v = TrajectoryView::new(&zeros, 2).unwrap();
        assert!(matches!(drn(&v, &Propagator::Kepler), Err(MetricError::Kepler(_))));
        assert!(matches!(drn(&v, &DEFAULT_RK), Err(MetricError::Rk(_))));
    }
}
