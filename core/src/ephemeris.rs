//! JPL "Approximate Positions of the Planets" (E. M. Standish), the 1800-2050 table.
//!
//! Keplerian elements at J2000 plus linear rates per Julian century, evaluated at
//! `T = (MJD2000 - 0.5) / 36525` (pykep's `jpl_lp` convention), converted to a heliocentric
//! ecliptic J2000 state. Positions in metres, velocities in m/s (the osculating two-body
//! velocity with [`MU_SUN_M3_S2`]). Stated accuracy over 1800-2050: thousands of km for the
//! Earth-Moon barycentre, tens of thousands of km for Mars; this is the paper's ephemeris,
//! which is what matters for reproducing its dataset.

use crate::constants::{AU_EPHEMERIS_M, JULIAN_CENTURY_DAYS, MU_SUN_M3_S2, RAD_PER_DEG};
use crate::state::{PlanarState, Vec2};
use nalgebra::Vector3;

/// A body of the ephemeris.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Body {
    /// The Earth-Moon barycentre (pykep's `jpl_lp("earth")`).
    Earth,
    /// Mars.
    Mars,
}

impl Body {
    /// Lower-case name, as on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Body::Earth => "earth",
            Body::Mars => "mars",
        }
    }
}

/// Why an ephemeris lookup failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum EphemerisError {
    /// The epoch is NaN or infinite.
    NonFinite,
    /// The epoch lies outside 1800-01-01..=2050-01-01, where the table is defined.
    OutOfRange,
}

impl core::fmt::Display for EphemerisError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            EphemerisError::NonFinite => "ephemeris: epoch is not finite",
            EphemerisError::OutOfRange => "ephemeris: epoch outside 1800-01-01..2050-01-01 (MJD2000 -73048..18263)",
        })
    }
}

impl core::error::Error for EphemerisError {}

/// First epoch of the table, MJD2000 days (1800-01-01 00:00).
pub const FIRST_MJD2000: f64 = -73_048.0;
/// Last epoch of the table, MJD2000 days (2050-01-01 00:00).
pub const LAST_MJD2000: f64 = 18_263.0;

/// Keplerian elements: a (AU), e, I (deg), L mean longitude (deg), longitude of
/// perihelion (deg), longitude of the ascending node (deg).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Elements {
    /// Semi-major axis, AU (per century for rates).
    pub a_au: f64,
    /// Eccentricity (per century for rates).
    pub e: f64,
    /// Inclination to the ecliptic, deg.
    pub i_deg: f64,
    /// Mean longitude, deg.
    pub l_deg: f64,
    /// Longitude of perihelion, deg.
    pub long_peri_deg: f64,
    /// Longitude of the ascending node, deg.
    pub long_node_deg: f64,
}

/// Elements at J2000 and their rates per Julian century (Standish's table 1, 1800-2050).
pub const fn table(body: Body) -> (Elements, Elements) {
    match body {
        Body::Earth => (
            Elements {
                a_au: 1.000_002_61,
                e: 0.016_711_23,
                i_deg: -0.000_015_31,
                l_deg: 100.464_571_66,
                long_peri_deg: 102.937_681_93,
                long_node_deg: 0.0,
            },
            Elements {
                a_au: 0.000_005_62,
                e: -0.000_043_92,
                i_deg: -0.012_946_68,
                l_deg: 35_999.372_449_81,
                long_peri_deg: 0.323_273_64,
                long_node_deg: 0.0,
            },
        ),
        Body::Mars => (
            Elements {
                a_au: 1.523_710_34,
                e: 0.093_394_10,
                i_deg: 1.849_691_42,
                l_deg: -4.553_432_05,
                long_peri_deg: -23.943_629_59,
                long_node_deg: 49.559_538_91,
            },
            Elements {
                a_au: 0.000_018_47,
                e: 0.000_078_82,
                i_deg: -0.008_131_31,
                l_deg: 19_140.302_684_99,
                long_peri_deg: 0.444_410_88,
                long_node_deg: -0.292_573_43,
            },
        ),
    }
}

/// A 3-D heliocentric ecliptic J2000 state: position in m, velocity in m/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State3 {
    /// Position, m.
    pub r_m: Vector3<f64>,
    /// Velocity, m/s.
    pub v_m_s: Vector3<f64>,
}

impl State3 {
    /// The planar projection (z dropped) in km and km/s, the dataset's units.
    pub fn planar_km(&self) -> PlanarState {
        PlanarState {
            r: Vec2::new(self.r_m.x, self.r_m.y) / 1000.0,
            v: Vec2::new(self.v_m_s.x, self.v_m_s.y) / 1000.0,
        }
    }

    /// The planar projection (z dropped) in m and m/s.
    pub fn planar_m(&self) -> PlanarState {
        PlanarState {
            r: Vec2::new(self.r_m.x, self.r_m.y),
            v: Vec2::new(self.v_m_s.x, self.v_m_s.y),
        }
    }
}

/// Eccentric anomaly E (rad) from the mean anomaly M (rad) and eccentricity e < 1, by
/// Newton's method on `E - e sin E = M` (M reduced to [-pi, pi]; converges in 3-4 steps
/// for the planets' e < 0.1).
fn eccentric_anomaly(mean_anomaly_rad: f64, e: f64) -> f64 {
    use core::f64::consts::PI;
    let m = mean_anomaly_rad - 2.0 * PI * libm::floor((mean_anomaly_rad + PI) / (2.0 * PI));
    let mut ea = m + e * libm::sin(m);
    for _ in 0..20 {
        let (s, c) = libm::sincos(ea);
        let delta = (ea - e * s - m) / (1.0 - e * c);
        ea -= delta;
        if libm::fabs(delta) < 1e-15 {
            break;
        }
    }
    ea
}

/// Heliocentric ecliptic J2000 state of `body` at `mjd2000` (days since 2000-01-01 00:00):
/// position in m, velocity in m/s.
pub fn state(body: Body, mjd2000: f64) -> Result<State3, EphemerisError> {
    if !mjd2000.is_finite() {
        return Err(EphemerisError::NonFinite);
    }
    if !(FIRST_MJD2000..=LAST_MJD2000).contains(&mjd2000) {
        return Err(EphemerisError::OutOfRange);
    }
    let (el0, rate) = table(body);
    let t_cy = (mjd2000 - 0.5) / JULIAN_CENTURY_DAYS;
    let a = (el0.a_au + rate.a_au * t_cy) * AU_EPHEMERIS_M;
    let e = el0.e + rate.e * t_cy;
    let i = (el0.i_deg + rate.i_deg * t_cy) * RAD_PER_DEG;
    let l = (el0.l_deg + rate.l_deg * t_cy) * RAD_PER_DEG;
    let long_peri = (el0.long_peri_deg + rate.long_peri_deg * t_cy) * RAD_PER_DEG;
    let node = (el0.long_node_deg + rate.long_node_deg * t_cy) * RAD_PER_DEG;
    let arg_peri = long_peri - node;
    let ea = eccentric_anomaly(l - long_peri, e);

    // Perifocal position and velocity.
    let b = a * libm::sqrt(1.0 - e * e);
    let n = libm::sqrt(MU_SUN_M3_S2 / (a * a * a));
    let (se, ce) = libm::sincos(ea);
    let edot = n / (1.0 - e * ce);
    let (xp, yp) = (a * (ce - e), b * se);
    let (vxp, vyp) = (-a * se * edot, b * ce * edot);

    // Rotate by R3(-node) R1(-i) R3(-arg_peri).
    let (sw, cw) = libm::sincos(arg_peri);
    let (so, co) = libm::sincos(node);
    let (si, ci) = libm::sincos(i);
    let p = Vector3::new(co * cw - so * sw * ci, so * cw + co * sw * ci, sw * si);
    let q = Vector3::new(-co * sw - so * cw * ci, -so * sw + co * cw * ci, cw * si);
    Ok(State3 {
        r_m: p * xp + q * yp,
        v_m_s: p * vxp + q * vyp,
    })
}

/// Planar position of `body` at `mjd2000` (days), km (z dropped).
pub fn position_planar_km(body: Body, mjd2000: f64) -> Result<Vec2, EphemerisError> {
    state(body, mjd2000).map(|s| s.planar_km().r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn earth_is_about_one_au_away() {
        for k in 0..40 {
            let s = state(Body::Earth, 1827.0 + 10.0 * f64::from(k)).unwrap();
            let r_au = s.r_m.norm() / AU_EPHEMERIS_M;
            assert!((0.98..1.02).contains(&r_au), "{r_au}");
            assert!(s.r_m.z.abs() < 1e7);
            // Prograde: h_z > 0.
            assert!(s.r_m.x * s.v_m_s.y - s.r_m.y * s.v_m_s.x > 0.0);
        }
    }

    #[test]
    fn mars_period_is_687_days() {
        // Mean-longitude rate gives the sidereal period 360 / (19140.30 / 36525) days.
        let period = 360.0 / (19_140.302_684_99 / 36_525.0);
        let a = state(Body::Mars, 1000.0).unwrap();
        let b = state(Body::Mars, 1000.0 + period).unwrap();
        // The elements drift slowly, so one period later Mars is back within ~1e4 km.
        assert!((a.r_m - b.r_m).norm() < 2e7, "{}", (a.r_m - b.r_m).norm());
        assert!((period - 687.0).abs() < 0.5);
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        for body in [Body::Earth, Body::Mars] {
            let h = 1e-3; // days
            let s = state(body, 2000.0).unwrap();
            let p = state(body, 2000.0 + h).unwrap();
            let m = state(body, 2000.0 - h).unwrap();
            let fd = (p.r_m - m.r_m) / (2.0 * h * 86_400.0);
            // The osculating velocity ignores the slow element drift: agree to ~1e-5 relative.
            assert!((fd - s.v_m_s).norm() < 1e-4 * s.v_m_s.norm(), "{body:?}");
        }
    }

    #[test]
    fn range_is_enforced() {
        assert_eq!(state(Body::Earth, f64::NAN), Err(EphemerisError::NonFinite));
        assert_eq!(state(Body::Mars, LAST_MJD2000 + 1.0), Err(EphemerisError::OutOfRange));
        assert_eq!(state(Body::Mars, FIRST_MJD2000 - 1.0), Err(EphemerisError::OutOfRange));
        assert!(state(Body::Mars, LAST_MJD2000).is_ok());
    }
}
