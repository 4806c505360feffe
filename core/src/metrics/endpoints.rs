//! Endpoint consistency: does a trajectory leave from Earth and arrive at Mars?
//!
//! The paper reports no such check: a sample can obey two-body dynamics and still start and
//! end in the wrong places. The departure epoch is the one in a search window whose planar
//! Earth position is nearest the first node (a 1-day scan, then golden-section refinement
//! to 1e-7 day); the arrival epoch is that plus the trajectory's time of flight.

use super::{MetricError, TrajectoryView};
use crate::constants::DAY_S;
use crate::ephemeris::{self, Body};
use crate::state::Vec2;

/// The dataset's departure window, MJD2000 days: 2005-01-01 through 2006-01-01.
pub const DATASET_DEPARTURE_WINDOW_MJD2000: (f64, f64) = (1827.0, 2192.0);

/// How far a trajectory's endpoints are from the planets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndpointMiss {
    /// Departure epoch whose Earth position is nearest the first node, MJD2000 days.
    pub departure_mjd2000: f64,
    /// Distance from the first node to Earth at that epoch, km (planar).
    pub earth_miss_km: f64,
    /// Distance from the last node to Mars at departure plus time of flight, km (planar).
    pub mars_miss_km: f64,
}

/// Endpoint misses with the departure searched in `window_mjd2000 = (first, last)` days.
/// The window should be at most about a year long: Earth returns to the same place yearly.
pub fn endpoint_miss(view: &TrajectoryView<'_>, window_mjd2000: (f64, f64)) -> Result<EndpointMiss, MetricError> {
    let (lo, hi) = window_mjd2000;
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Err(MetricError::NonFinite);
    }
    let r1 = view.first().state.r;
    let miss = |t: f64| -> Result<f64, MetricError> { Ok((ephemeris::position_planar_km(Body::Earth, t)? - r1).norm()) };

    // Coarse scan at 1-day steps.
    let steps = libm::ceil(hi - lo) as u32;
    let mut best_t = lo;
    let mut best = miss(lo)?;
    for k in 1..=steps {
        let t = libm::fmin(lo + f64::from(k), hi);
        let m = miss(t)?;
        if m < best {
            best = m;
            best_t = t;
        }
    }
    // Golden-section search on the bracketing two days.
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let (mut a, mut b) = (libm::fmax(lo, best_t - 1.0), libm::fmin(hi, best_t + 1.0));
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let (mut fc, mut fd) = (miss(c)?, miss(d)?);
    while b - a > 1e-7 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = miss(c)?;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = miss(d)?;
        }
    }
    let (departure, earth_miss_km) = if fc < best { (c, fc) } else { (best_t, best) };
    let arrival = departure + view.tof_s() / DAY_S;
    let mars: Vec2 = ephemeris::position_planar_km(Body::Mars, arrival)?;
    Ok(EndpointMiss { departure_mjd2000: departure, earth_miss_km, mars_miss_km: (mars - view.last().state.r).norm() })
}
