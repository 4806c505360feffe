//! Quality metrics of a trajectory given as nodes (as the paper defines them).
//!
//! A trajectory is `n` nodes of `[t (s), x, y (km), vx, vy (km/s)]`, stored row-major as
//! `[5, n]` (the dataset's layout; see [`TrajectoryView`]).
//! - [`drn`](mod@drn): the paper's dynamics residual norm (DRN) and its 16-node condensed form (EDRN),
//!   with propagation by exact Kepler (reference) or fixed-step RK (onboard).
//! - [`lambert_check`]: the velocity differences to the Lambert solution of the same
//!   endpoints and time of flight.
//! - [`endpoints`]: how far the first node is from Earth and the last from Mars, which the
//!   paper does not check ([`PlanetEnds`] for a known departure, [`endpoint_miss`] searching
//!   it).

pub mod drn;
pub mod endpoints;
pub mod lambert_check;
mod trajectory;

pub use drn::{DEFAULT_RK, Propagator, drn, edrn, midpoint_defect, segment_defects};
pub use endpoints::{
    DATASET_DEPARTURE_WINDOW_MJD2000, EndpointMiss, ExcessSpeeds, PlanetEnds, endpoint_miss, excess_speeds, miss_km,
};
pub use lambert_check::{LambertComparison, lambert_comparison};
pub use trajectory::{Node, TrajectoryView};

use crate::{ephemeris::EphemerisError, kepler::KeplerError, lambert::LambertError, rk::RkError};

/// Why a metric could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum MetricError {
    /// The buffer is not `5 * n` values with `n >= 2` nodes.
    BadShape,
    /// A node value is NaN or infinite.
    NonFinite,
    /// Kepler propagation of a half segment failed.
    Kepler(KeplerError),
    /// RK propagation of a half segment failed.
    Rk(RkError),
    /// The Lambert problem of the endpoints has no zero-revolution prograde solution.
    Lambert(LambertError),
    /// An ephemeris lookup failed (for example a date outside 1800-2050).
    Ephemeris(EphemerisError),
}

impl core::fmt::Display for MetricError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MetricError::BadShape => f.write_str("metrics: a trajectory needs 5 rows of n >= 2 nodes"),
            MetricError::NonFinite => f.write_str("metrics: a node value is not finite"),
            MetricError::Kepler(e) => write!(f, "metrics: {e}"),
            MetricError::Rk(e) => write!(f, "metrics: {e}"),
            MetricError::Lambert(e) => write!(f, "metrics: {e}"),
            MetricError::Ephemeris(e) => write!(f, "metrics: {e}"),
        }
    }
}

impl core::error::Error for MetricError {}

impl From<KeplerError> for MetricError {
    fn from(e: KeplerError) -> Self {
        MetricError::Kepler(e)
    }
}
impl From<RkError> for MetricError {
    fn from(e: RkError) -> Self {
        MetricError::Rk(e)
    }
}
impl From<LambertError> for MetricError {
    fn from(e: LambertError) -> Self {
        MetricError::Lambert(e)
    }
}
impl From<EphemerisError> for MetricError {
    fn from(e: EphemerisError) -> Self {
        MetricError::Ephemeris(e)
    }
}
