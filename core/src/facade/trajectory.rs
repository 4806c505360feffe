//! A trajectory of `N` nodes in the dataset's units, and its checks.

use crate::Vec2;
use crate::conditioning::Condition;
use crate::corrector;
use crate::metrics::{self, DEFAULT_RK, MetricError, PlanetEnds, TrajectoryView};

use super::Error;

/// `N` nodes of a planar heliocentric trajectory: rows t (s from the first node), x and y
/// (km), vx and vy (km/s), stored `[5, N]` row by row, as the metrics and the corrector read
/// it. Plain data (`N = 64`: 2,560 bytes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trajectory<const N: usize> {
    rows: [[f64; N]; 5],
}

/// How far a guess's ends are from the condition it was made for.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Misses {
    /// `|r_0 - r_Earth(depart)|`, km (planar ephemeris).
    pub earth_km: f64,
    /// `|r_{N-1} - r_Mars(depart + tof)|`, km.
    pub mars_km: f64,
    /// `t_{N-1} - t_0 - tof_s`, s.
    pub tof_error_s: f64,
}

impl<const N: usize> Default for Trajectory<N> {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl<const N: usize> Trajectory<N> {
    /// All values 0 (a buffer to sample into).
    pub const fn zeroed() -> Self {
        Trajectory { rows: [[0.0; N]; 5] }
    }

    /// A trajectory from its rows t s, x km, y km, vx km/s, vy km/s.
    pub const fn from_rows(rows: [[f64; N]; 5]) -> Self {
        Trajectory { rows }
    }

    /// The rows t s, x km, y km, vx km/s, vy km/s.
    pub const fn rows(&self) -> &[[f64; N]; 5] {
        &self.rows
    }

    /// Node times, s.
    pub const fn t_s(&self) -> &[f64; N] {
        &self.rows[0]
    }

    /// x, km (heliocentric ecliptic J2000, planar).
    pub const fn x_km(&self) -> &[f64; N] {
        &self.rows[1]
    }

    /// y, km.
    pub const fn y_km(&self) -> &[f64; N] {
        &self.rows[2]
    }

    /// vx, km/s.
    pub const fn vx_km_s(&self) -> &[f64; N] {
        &self.rows[3]
    }

    /// vy, km/s.
    pub const fn vy_km_s(&self) -> &[f64; N] {
        &self.rows[4]
    }

    /// The `5 N` values row by row (`[5, N]`), as [`crate::metrics::TrajectoryView`] and
    /// [`crate::corrector::refine`] take them.
    pub fn as_slice(&self) -> &[f64] {
        self.rows.as_flattened()
    }

    /// [`Trajectory::as_slice`], writable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        self.rows.as_flattened_mut()
    }

    /// Time of flight `t_{N-1} - t_0`, s.
    pub fn tof_s(&self) -> f64 {
        match (self.rows[0].first(), self.rows[0].last()) {
            (Some(first), Some(last)) => last - first,
            _ => 0.0,
        }
    }

    /// The paper's dynamical residual norm (DRN, dimensionless): each segment propagated by
    /// two-body RK8 and compared with the next node ([`crate::metrics::drn()`] with
    /// [`crate::metrics::DEFAULT_RK`]). About 1e-3 for a good guess, 1e-10 after refinement.
    ///
    /// Errors: [`Error::Metric`] (non-finite values, times not increasing, fewer than 2 nodes).
    pub fn drn(&self) -> Result<f64, Error> {
        let view = TrajectoryView::new(self.as_slice(), N)?;
        Ok(metrics::drn(&view, &DEFAULT_RK)?)
    }

    /// How far the ends are from Earth at `condition.depart_mjd2000` and Mars at the arrival
    /// `depart_mjd2000 + tof_s / 86,400` ([`crate::metrics::PlanetEnds`]), and the
    /// time-of-flight error.
    ///
    /// Errors: [`Error::Ephemeris`] for dates outside 1800-2050; [`Error::Metric`] with
    /// [`MetricError::NonFinite`] when an end node or the time of flight is NaN or infinite,
    /// or a distance overflows.
    pub fn misses(&self, condition: &Condition) -> Result<Misses, Error> {
        let ends = PlanetEnds::at(condition.depart_mjd2000, condition.tof_s)?;
        let at = |k: usize| {
            let v = |row: usize| self.rows[row].get(k).copied().unwrap_or(f64::NAN);
            Vec2::new(v(1), v(2))
        };
        let m = ends.miss(at(0), at(N.wrapping_sub(1)));
        let misses = Misses {
            earth_km: m.earth_miss_km,
            mars_km: m.mars_miss_km,
            tof_error_s: self.tof_s() - condition.tof_s,
        };
        if [misses.earth_km, misses.mars_km, misses.tof_error_s]
            .iter()
            .all(|v| v.is_finite())
        {
            Ok(misses)
        } else {
            Err(Error::Metric(MetricError::NonFinite))
        }
    }

    /// Spaces the node times uniformly over the time of flight when it is positive, and says
    /// whether it did ([`crate::corrector::uniform_node_times`]): what `traj refine` and the
    /// firmware do before refining a guess with [`crate::corrector::Boundary::KeepEndpoints`].
    pub fn make_node_times_uniform(&mut self) -> bool {
        corrector::uniform_node_times(self.as_mut_slice(), N)
    }
}
