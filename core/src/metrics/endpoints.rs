//! Endpoint consistency: does a trajectory leave from Earth and arrive at Mars?
//!
//! The paper reports no such check: a sample can obey two-body dynamics and still start and
//! end in the wrong places. The departure epoch is searched in a window: a 1-day scan of the
//! planar Earth distance from the first node, golden-section refinement to 1e-7 day of each
//! local minimum (the window's ends included), and the candidate whose Earth miss plus Mars
//! miss (at departure plus the time of flight) is smallest. Earth returns to the same place
//! after 365.256 days, so a first node near Earth just before a year-long window opens is
//! also near Earth just after it closes: both ends are candidates, and only the arrival at
//! Mars tells the two years apart.
//!
//! The check itself, for a known departure, is [`PlanetEnds`]: Earth at departure and Mars at
//! arrival ([`PlanetEnds::at`]) and the planar distances of a trajectory's first and last
//! positions from them ([`PlanetEnds::miss`], [`miss_km`]). The search above, the facade's
//! [`crate::Trajectory::misses`] and the host's checks of conditioned guesses all go through it.

use super::{MetricError, TrajectoryView};
use crate::constants::DAY_S;
use crate::ephemeris::{self, Body, EphemerisError};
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

/// The planar distance of a node's position `node_km` from a planet's `planet_km`, km: how far
/// an end misses the planet.
pub fn miss_km(node_km: Vec2, planet_km: Vec2) -> f64 {
    (node_km - planet_km).norm()
}

/// The hyperbolic excess of a transfer at its ends, the mission designer's measure of a launch
/// and an arrival: `v_inf = |v - v_planet|` in the plane, Earth's velocity at departure and
/// Mars's at arrival from the planar ephemeris, and the launch energy `C3 = v_inf_depart^2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExcessSpeeds {
    /// Departure C3, km^2/s^2.
    pub c3_km2_s2: f64,
    /// Departure v-infinity (relative to Earth), km/s.
    pub v_inf_depart_km_s: f64,
    /// Arrival v-infinity (relative to Mars), km/s.
    pub v_inf_arrive_km_s: f64,
}

/// [`ExcessSpeeds`] of a transfer whose first velocity is `first_km_s` and last `last_km_s`
/// (km/s, planar), departing at `departure_mjd2000` (days) with time of flight `tof_s` (s).
///
/// Errors: the ephemeris's, for dates outside 1800-2050.
pub fn excess_speeds(
    first_km_s: Vec2,
    last_km_s: Vec2,
    departure_mjd2000: f64,
    tof_s: f64,
) -> Result<ExcessSpeeds, EphemerisError> {
    let earth = ephemeris::state(Body::Earth, departure_mjd2000)?.planar_km();
    let mars = ephemeris::state(Body::Mars, departure_mjd2000 + tof_s / DAY_S)?.planar_km();
    let v_inf_depart_km_s = (first_km_s - earth.v).norm();
    Ok(ExcessSpeeds {
        c3_km2_s2: v_inf_depart_km_s * v_inf_depart_km_s,
        v_inf_depart_km_s,
        v_inf_arrive_km_s: (last_km_s - mars.v).norm(),
    })
}

/// Where a transfer is asked to start and end: Earth at departure and Mars at arrival, from the
/// planar ephemeris.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanetEnds {
    /// Departure epoch, MJD2000 days.
    pub departure_mjd2000: f64,
    /// Earth at departure, km (planar).
    pub earth_km: Vec2,
    /// Mars at arrival, km (planar).
    pub mars_km: Vec2,
}

impl PlanetEnds {
    /// Earth at `departure_mjd2000` and Mars at the arrival `departure_mjd2000 + tof_s /
    /// 86,400` (`tof_s` in s).
    ///
    /// Errors: the ephemeris's, for dates outside 1800-2050 (Earth's date first).
    pub fn at(departure_mjd2000: f64, tof_s: f64) -> Result<PlanetEnds, EphemerisError> {
        Ok(PlanetEnds {
            departure_mjd2000,
            earth_km: ephemeris::position_planar_km(Body::Earth, departure_mjd2000)?,
            mars_km: ephemeris::position_planar_km(Body::Mars, departure_mjd2000 + tof_s / DAY_S)?,
        })
    }

    /// How far a trajectory whose first node is at `first_km` and last at `last_km` misses
    /// these ends ([`miss_km`] of each).
    pub fn miss(&self, first_km: Vec2, last_km: Vec2) -> EndpointMiss {
        EndpointMiss {
            departure_mjd2000: self.departure_mjd2000,
            earth_miss_km: miss_km(first_km, self.earth_km),
            mars_miss_km: miss_km(last_km, self.mars_km),
        }
    }
}

/// Endpoint misses with the departure searched in `window_mjd2000 = (first, last)` days.
/// The window should be at most about a year long: Earth returns to the same place yearly,
/// and only the best [`MAX_CANDIDATES`] local minima of the Earth miss are weighed.
pub fn endpoint_miss(view: &TrajectoryView<'_>, window_mjd2000: (f64, f64)) -> Result<EndpointMiss, MetricError> {
    let (lo, hi) = window_mjd2000;
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Err(MetricError::NonFinite);
    }
    let (r1, r2) = (view.first().state.r, view.last().state.r);
    let miss = |t: f64| -> Result<f64, MetricError> { Ok(miss_km(r1, ephemeris::position_planar_km(Body::Earth, t)?)) };

    // Coarse scan at 1-day steps, keeping the local minima (an end counts when its one
    // neighbour is no nearer).
    let steps = libm::ceil(hi - lo) as u32;
    let day = |k: u32| libm::fmin(lo + f64::from(k), hi);
    let mut minima = Candidates::default();
    let (mut prev, mut here) = (f64::INFINITY, miss(lo)?);
    for k in 0..=steps {
        let next = if k < steps { miss(day(k + 1))? } else { f64::INFINITY };
        if here <= prev && here <= next {
            minima.offer(day(k), here);
        }
        (prev, here) = (here, next);
    }

    let tof_s = view.tof_s();
    let mut best: Option<(f64, EndpointMiss)> = None;
    for &(t, at_t) in minima.as_slice() {
        // The refined epoch's Earth miss is `miss` there again, computed by `PlanetEnds::miss`.
        let (departure, _) = refine_minimum(&miss, (t, at_t), (lo, hi))?;
        let m = PlanetEnds::at(departure, tof_s)?.miss(r1, r2);
        let total = m.earth_miss_km + m.mars_miss_km;
        if best.is_none_or(|(b, _)| total < b) {
            best = Some((total, m));
        }
    }
    // The scan always keeps the global minimum of its samples, so `best` is set.
    best.map(|(_, m)| m).ok_or(MetricError::NonFinite)
}

/// How many local minima of the Earth miss [`endpoint_miss`] refines and weighs: a window
/// of about a year has at most one inside and one at each end.
pub const MAX_CANDIDATES: usize = 4;

/// The [`MAX_CANDIDATES`] smallest `(epoch, miss)` pairs offered, in no particular order.
#[derive(Default)]
struct Candidates {
    items: [(f64, f64); MAX_CANDIDATES],
    len: usize,
}

impl Candidates {
    fn offer(&mut self, t: f64, m: f64) {
        if self.len < MAX_CANDIDATES {
            self.items[self.len] = (t, m);
            self.len += 1;
            return;
        }
        let mut worst = 0;
        for k in 1..MAX_CANDIDATES {
            if self.items[k].1 > self.items[worst].1 {
                worst = k;
            }
        }
        if m < self.items[worst].1 {
            self.items[worst] = (t, m);
        }
    }

    fn as_slice(&self) -> &[(f64, f64)] {
        &self.items[..self.len]
    }
}

/// Golden-section search for the minimum of `miss` on `[t - 1, t + 1]` days clipped to
/// `window`, to 1e-7 day, given `at_t = miss(t)` from the scan. Returns `(epoch, miss)`,
/// never worse than `(t, at_t)`.
fn refine_minimum(
    miss: &impl Fn(f64) -> Result<f64, MetricError>,
    (t, at_t): (f64, f64),
    (lo, hi): (f64, f64),
) -> Result<(f64, f64), MetricError> {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let (mut a, mut b) = (libm::fmax(lo, t - 1.0), libm::fmin(hi, t + 1.0));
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
    Ok(if fc < at_t { (c, fc) } else { (t, at_t) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::trajectory::ROWS;

    /// A two-node trajectory from Earth at `depart` to Mars `tof_days` later (velocities 0:
    /// only the positions and the time of flight matter here).
    fn earth_to_mars(depart: f64, tof_days: f64) -> [f64; ROWS * 2] {
        let e = ephemeris::position_planar_km(Body::Earth, depart).unwrap();
        let m = ephemeris::position_planar_km(Body::Mars, depart + tof_days).unwrap();
        [0.0, tof_days * DAY_S, e.x, m.x, e.y, m.y, 0.0, 0.0, 0.0, 0.0]
    }

    #[test]
    fn a_departure_inside_the_window_is_found_to_a_kilometre() {
        for depart in [1830.4, 1960.25, 2100.0, 2191.5] {
            let data = earth_to_mars(depart, 200.0);
            let view = TrajectoryView::new(&data, 2).unwrap();
            let m = endpoint_miss(&view, DATASET_DEPARTURE_WINDOW_MJD2000).unwrap();
            assert!((m.departure_mjd2000 - depart).abs() < 1e-5, "{depart}: {m:?}");
            assert!(m.earth_miss_km < 1.0 && m.mars_miss_km < 10.0, "{depart}: {m:?}");
        }
    }

    /// Leaving 0.2 day before the window opens puts the first node nearer Earth at the
    /// window's other end (0.06 day past it, a year later) than at its start; the Mars miss
    /// picks the right year.
    #[test]
    fn a_departure_just_before_the_window_is_dated_to_its_start_not_a_year_later() {
        let (lo, hi) = DATASET_DEPARTURE_WINDOW_MJD2000;
        let data = earth_to_mars(lo - 0.2, 250.0);
        let view = TrajectoryView::new(&data, 2).unwrap();
        let near_end = (ephemeris::position_planar_km(Body::Earth, hi).unwrap() - view.first().state.r).norm();
        let near_start = (ephemeris::position_planar_km(Body::Earth, lo).unwrap() - view.first().state.r).norm();
        assert!(
            near_end < near_start,
            "the case needs the far end nearer: {near_end} vs {near_start}"
        );

        let m = endpoint_miss(&view, DATASET_DEPARTURE_WINDOW_MJD2000).unwrap();
        assert!((m.departure_mjd2000 - lo).abs() < 1e-3, "{m:?}");
        // 0.2 day of Earth's and Mars's motion: about 5e5 and 4e5 km.
        assert!(m.earth_miss_km < 1e6 && m.mars_miss_km < 1e6, "{m:?}");
    }

    #[test]
    fn the_check_at_a_known_departure_is_the_searched_one_at_its_epoch() {
        let data = earth_to_mars(1900.0, 200.0);
        let view = TrajectoryView::new(&data, 2).unwrap();
        let searched = endpoint_miss(&view, DATASET_DEPARTURE_WINDOW_MJD2000).unwrap();
        let ends = PlanetEnds::at(searched.departure_mjd2000, view.tof_s()).unwrap();
        assert_eq!(ends.miss(view.first().state.r, view.last().state.r), searched);
        let exact = PlanetEnds::at(1900.0, 200.0 * DAY_S).unwrap();
        let m = exact.miss(exact.earth_km, exact.mars_km);
        assert_eq!(
            (m.departure_mjd2000, m.earth_miss_km, m.mars_miss_km),
            (1900.0, 0.0, 0.0)
        );
        assert_eq!(miss_km(Vec2::new(3.0, 0.0), Vec2::new(0.0, 4.0)), 5.0);
        // 2060 lies outside the ephemeris, for the departure and for the arrival.
        assert!(PlanetEnds::at(60.0 * 365.25, DAY_S).is_err());
        assert!(PlanetEnds::at(18_200.0, 400.0 * DAY_S).is_err());
    }

    #[test]
    fn a_reversed_or_non_finite_window_is_an_error() {
        let data = earth_to_mars(1900.0, 200.0);
        let view = TrajectoryView::new(&data, 2).unwrap();
        assert_eq!(endpoint_miss(&view, (2000.0, 1900.0)), Err(MetricError::NonFinite));
        assert_eq!(endpoint_miss(&view, (f64::NAN, 1900.0)), Err(MetricError::NonFinite));
    }

    #[test]
    fn keeps_the_smallest_candidates() {
        let mut c = Candidates::default();
        for (t, m) in [(0.0, 5.0), (1.0, 1.0), (2.0, 9.0), (3.0, 2.0), (4.0, 0.5), (5.0, 7.0)] {
            c.offer(t, m);
        }
        let mut kept: [f64; MAX_CANDIDATES] = [0.0; MAX_CANDIDATES];
        for (k, &(t, _)) in c.as_slice().iter().enumerate() {
            kept[k] = t;
        }
        kept.sort_unstable_by(f64::total_cmp);
        assert_eq!(kept, [0.0, 1.0, 3.0, 4.0]);
    }
}
