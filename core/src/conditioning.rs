//! What a chosen departure date and time of flight fix in the network's image, for sampling
//! by inpainting ([`crate::langevin::sample_inpainted`]).
//!
//! A transfer that leaves on day `d` (MJD2000) and flies `tof_s` seconds has, in the scaled
//! image `[6, n]` the network sees (rows t, x, y, vx, vy, padding):
//!
//! ```text
//! row 0, every node k:    t_k / t_max,  t_k = tof_s k / (n - 1)   (the dataset's node times)
//! rows 1-2, node 0:       Earth at d, planar (z dropped), min-max scaled  (not for Neither)
//! rows 1-2, node n - 1:   Mars at d + tof_s / 86,400, planar, scaled   (ends = Both only)
//! row 5, every node:      0                                          (the padding row)
//! ```
//!
//! Everything else (the path between, every velocity) is left to the model. The values are
//! computed in f64 with the dataset's own formulas and rounded once to f32, so a dataset
//! transfer with the same date and time of flight scales to the same f32 values.

use crate::constants::DAY_S;
use crate::ephemeris::{self, Body, EphemerisError};
use crate::weights::Scaling;
use crate::{PlanarState, Vec2};

/// Which ends of the transfer are fixed besides the time row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Ends {
    /// Neither position: only the time row and the padding (a chosen time of flight, the
    /// departure left to the model).
    Neither,
    /// The first node's position (Earth at departure).
    Departure,
    /// The first node's position and the last node's (Mars at arrival).
    Both,
}

/// A departure date, a time of flight and the ends to fix.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Condition {
    /// Departure, days since 2000-01-01 00:00 (MJD2000).
    pub depart_mjd2000: f64,
    /// Time of flight, s (> 0, at most the scaling's `t_max_s` for an in-range time row).
    pub tof_s: f64,
    /// Which ends to fix.
    pub ends: Ends,
}

/// Why the known entries could not be built.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ConditionError {
    /// The time of flight is not finite and positive (s).
    TimeOfFlight(f64),
    /// The buffers are not both `6 n` long with `n >= 2`.
    Length {
        /// Entries of `values`.
        values: usize,
        /// Entries of `known`.
        known: usize,
    },
    /// The ephemeris refused a date (outside 1800-2050).
    Ephemeris(EphemerisError),
}

impl From<EphemerisError> for ConditionError {
    fn from(e: EphemerisError) -> Self {
        ConditionError::Ephemeris(e)
    }
}

impl core::fmt::Display for ConditionError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConditionError::TimeOfFlight(t) => write!(f, "time of flight {t} s must be finite and positive"),
            ConditionError::Length { values, known } => {
                write!(
                    f,
                    "known-entry buffers hold {values} and {known} values; both must be 6 n with n >= 2"
                )
            }
            ConditionError::Ephemeris(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for ConditionError {}

/// Scales a physical value of row `row` (1-4: x, y km, vx, vy km/s) as the dataset does:
/// `(v - min) / (max - min)`, in f64, rounded to f32 ([`Scaling::scale`], of which this is
/// another name).
pub fn scale_value(scaling: &Scaling, row: usize, v: f64) -> f32 {
    scaling.scale(row, v)
}

/// Fills `values` (scaled image `[6, n]`) and `known` (`[6, n]`, true where fixed) for
/// `condition` under `scaling` (module docs); entries that are not known get value 0 and
/// `false`. `n` is `values.len() / 6`.
///
/// Errors: [`ConditionError::Length`], [`ConditionError::TimeOfFlight`] (not finite and
/// positive, or so large that the scaled time row is not finite in f32), and
/// [`ConditionError::Ephemeris`] for dates the ephemeris does not cover.
pub fn known_entries(
    scaling: &Scaling,
    condition: &Condition,
    values: &mut [f32],
    known: &mut [bool],
) -> Result<(), ConditionError> {
    let n = values.len() / 6;
    if n < 2 || values.len() != 6 * n || known.len() != values.len() {
        return Err(ConditionError::Length {
            values: values.len(),
            known: known.len(),
        });
    }
    let tof_s = condition.tof_s;
    if !(tof_s.is_finite() && tof_s > 0.0) {
        return Err(ConditionError::TimeOfFlight(tof_s));
    }
    let earth = ephemeris::position_planar_km(Body::Earth, condition.depart_mjd2000)?;
    let mars = match condition.ends {
        Ends::Both => Some(ephemeris::position_planar_km(
            Body::Mars,
            condition.depart_mjd2000 + tof_s / DAY_S,
        )?),
        Ends::Departure | Ends::Neither => None,
    };
    values.fill(0.0);
    known.fill(false);
    for k in 0..n {
        // `kepler::sample_arc`'s node times: the last one exactly the time of flight.
        let t_s = if k == n - 1 {
            tof_s
        } else {
            tof_s * k as f64 / (n - 1) as f64
        };
        values[k] = scaling.scale(Scaling::T, t_s);
        known[k] = true;
        known[5 * n + k] = true;
    }
    let mut fix = |row: usize, k: usize, v: f64| {
        values[row * n + k] = scaling.scale(row, v);
        known[row * n + k] = true;
    };
    if condition.ends != Ends::Neither {
        fix(Scaling::X, 0, earth.x);
        fix(Scaling::Y, 0, earth.y);
    }
    if let Some(m) = mars {
        fix(Scaling::X, n - 1, m.x);
        fix(Scaling::Y, n - 1, m.y);
    }
    // A time of flight that passes the check above can still be too large for the time row,
    // or too small for finite velocities: refused, never handed on as infinity.
    if values.iter().any(|v| !v.is_finite()) {
        return Err(ConditionError::TimeOfFlight(tof_s));
    }
    Ok(())
}

/// Holds known end positions by moving the whole denoised path, for the few-step sampler
/// ([`crate::edm::sample_batch`] with [`crate::langevin::Known::shift`]).
///
/// Replacing the known end positions alone leaves a kink where the network's path meets
/// them: the largest defect of such guesses is at the first or last segment. Instead, with
/// `D = x + g e` the denoised image at level `g` and `a`, `b` the scaled position offsets that
/// put D's first and last positions on the known ones,
///
/// ```text
/// D'(t) = D(t) + a + (b - a) (t - t_0) / (t_{n-1} - t_0)      rows x, y
/// V'    = V    + (b - a) q / (t_{n-1} - t_0)                   rows vx, vy
/// e'    = (D' - x) / g
/// ```
///
/// with `q = (max - min)_position / ((max - min)_velocity t_max)` per axis, so that the velocity
/// change is the position shift's rate in physical units. A Galilean shift `r + a + w t`,
/// `v + w` keeps a ballistic path ballistic up to the gravity gradient: over half a segment
/// `h` the midpoint defect changes by about `(mu / r^3) |shift| h^2` in position. With one
/// known end only the path is translated (`b = a`). Times come from the known time row where
/// it is known, else from D.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EndShift {
    /// `q` of the x and y axes (scaled velocity per scaled position per scaled time).
    pub rate: [f64; 2],
}

impl EndShift {
    /// The shift for images scaled by `scaling`.
    pub fn of(scaling: &Scaling) -> EndShift {
        let width = |i: usize| scaling.ranges[i].max - scaling.ranges[i].min;
        let q = |p: usize, v: usize| width(p) / (width(v) * scaling.t_max_s);
        EndShift {
            rate: [q(Scaling::X, Scaling::VX), q(Scaling::Y, Scaling::VY)],
        }
    }

    /// Adds the shift (type docs) to the sigma-free output `e` of the image `x` (`[6, n]`) at
    /// noise level `g` (scaled units, > 0), for the end positions `known` marks in `values`.
    /// Does nothing when neither end position (x and y of node 0 or of node n - 1) is known.
    pub fn apply(&self, values: &[f32], known: &[bool], x: &[f32], g: f32, e: &mut [f32]) {
        let n = values.len() / 6;
        if n < 2 || x.len() != 6 * n || e.len() != 6 * n || known.len() != 6 * n {
            return;
        }
        // Checked reads (`get`), so that no bounds check is left to panic in the firmware;
        // every index is below 6 n, which the lengths above guarantee.
        let g64 = f64::from(g);
        let at = |s: &[f32], i: usize| s.get(i).map(|&v| f64::from(v));
        let is_known = |i: usize| known.get(i).copied().unwrap_or(false);
        let denoised = |e: &[f32], i: usize| Some(at(x, i)? + g64 * at(e, i)?);
        let time = |e: &[f32], k: usize| {
            if is_known(k) { at(values, k) } else { denoised(e, k) }
        };
        let offset = |e: &[f32], k: usize| {
            let (ix, iy) = (Scaling::X * n + k, Scaling::Y * n + k);
            if is_known(ix) && is_known(iy) {
                Some([at(values, ix)? - denoised(e, ix)?, at(values, iy)? - denoised(e, iy)?])
            } else {
                None
            }
        };
        let (Some(t0), Some(t1)) = (time(e, 0), time(e, n - 1)) else {
            return;
        };
        let span = t1 - t0;
        let (a, slope) = match (offset(e, 0), offset(e, n - 1)) {
            (Some(a), Some(b)) if span > 0.0 && span.is_finite() => (a, [(b[0] - a[0]) / span, (b[1] - a[1]) / span]),
            (Some(a), _) => (a, [0.0; 2]),
            (None, Some(b)) => (b, [0.0; 2]),
            (None, None) => return,
        };
        for k in 0..n {
            // The time row is not moved, so reading it while the rows below change is sound.
            let Some(tk) = time(e, k) else {
                return;
            };
            let dt = tk - t0;
            for c in 0..2 {
                let position = a[c] + slope[c] * dt;
                if let Some(v) = e.get_mut((Scaling::X + c) * n + k) {
                    *v += (position / g64) as f32;
                }
                if let Some(v) = e.get_mut((Scaling::VX + c) * n + k) {
                    *v += (slope[c] * self.rate[c] / g64) as f32;
                }
            }
        }
    }
}

/// The polar interpolation between the positions `r1_km` and `r2_km` (km) over `tof_s` (s)
/// at the fraction `s` of the time of flight (0 at `r1`): radius and angle linear in time, the
/// angle sweeping prograde from `theta1` to `theta2` (`0 < dtheta <= 2 pi`),
/// `v = (dr/dt) e_r + r (dtheta/dt) e_theta` (km/s). The cheap guess every other one is
/// compared with, and the start of the few-step conditioned sampler.
pub fn polar_state(r1_km: Vec2, r2_km: Vec2, tof_s: f64, s: f64) -> PlanarState {
    let (a1, a2) = (libm::atan2(r1_km.y, r1_km.x), libm::atan2(r2_km.y, r2_km.x));
    // (a2 - a1) mod 2 pi in (0, 2 pi].
    let mut sweep = a2 - a1;
    if sweep < 0.0 {
        sweep += core::f64::consts::TAU;
    }
    if sweep == 0.0 {
        sweep = core::f64::consts::TAU;
    }
    let (m1, m2) = (r1_km.norm(), r2_km.norm());
    let (rdot, thdot) = ((m2 - m1) / tof_s, sweep / tof_s);
    let (r, th) = (m1 + (m2 - m1) * s, a1 + sweep * s);
    let (sin, cos) = (libm::sin(th), libm::cos(th));
    let (er, et) = (Vec2::new(cos, sin), Vec2::new(-sin, cos));
    PlanarState {
        r: er * r,
        v: er * rdot + et * (r * thdot),
    }
}

/// The polar-interpolation guess of `condition`'s requested ends (Earth at departure, Mars at
/// arrival, [`polar_state`] at the node times of [`known_entries`]) as a scaled image
/// `[6, n]` under `scaling`, the padding row 0. `n` is `image.len() / 6`.
///
/// Errors: [`ConditionError::Length`] (for `image`), [`ConditionError::TimeOfFlight`] (not
/// finite and positive, or so small or large that the scaled image is not finite in f32),
/// [`ConditionError::Ephemeris`].
pub fn polar_guess(scaling: &Scaling, condition: &Condition, image: &mut [f32]) -> Result<(), ConditionError> {
    let n = image.len() / 6;
    if n < 2 || image.len() != 6 * n {
        return Err(ConditionError::Length {
            values: image.len(),
            known: image.len(),
        });
    }
    let tof_s = condition.tof_s;
    if !(tof_s.is_finite() && tof_s > 0.0) {
        return Err(ConditionError::TimeOfFlight(tof_s));
    }
    let earth = ephemeris::position_planar_km(Body::Earth, condition.depart_mjd2000)?;
    let mars = ephemeris::position_planar_km(Body::Mars, condition.depart_mjd2000 + tof_s / DAY_S)?;
    image.fill(0.0);
    for k in 0..n {
        let t_s = if k == n - 1 {
            tof_s
        } else {
            tof_s * k as f64 / (n - 1) as f64
        };
        let state = polar_state(earth, mars, tof_s, t_s / tof_s);
        image[k] = scaling.scale(Scaling::T, t_s);
        for (row, v) in [
            (Scaling::X, state.r.x),
            (Scaling::Y, state.r.y),
            (Scaling::VX, state.v.x),
            (Scaling::VY, state.v.y),
        ] {
            image[row * n + k] = scaling.scale(row, v);
        }
    }
    if image.iter().any(|v| !v.is_finite()) {
        return Err(ConditionError::TimeOfFlight(tof_s));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::Range;

    fn scaling() -> Scaling {
        // The paper's 64-node ranges.
        Scaling {
            t_max_s: 270.0 * DAY_S,
            ranges: [
                Range {
                    min: 0.0,
                    max: 270.0 * DAY_S,
                },
                Range {
                    min: -2.7294e8,
                    max: 2.0838e8,
                },
                Range {
                    min: -2.0241e8,
                    max: 2.3568e8,
                },
                Range {
                    min: -29.93,
                    max: 41.65,
                },
                Range {
                    min: -50.13,
                    max: 33.45,
                },
            ],
        }
    }

    /// An 8-node case for the end shift: the known values of `ends`, an image `x` at noise
    /// level `g` and an output `e` such that the denoised image `x + g e` is `path`, a smooth
    /// path whose ends miss the known ones.
    struct ShiftedCase {
        values: [f32; 48],
        known: [bool; 48],
        x: [f32; 48],
        g: f32,
        e: [f32; 48],
        path: [f32; 48],
    }

    fn shifted_case(ends: Ends) -> ShiftedCase {
        let n = 8;
        let c = Condition {
            depart_mjd2000: 2053.0,
            tof_s: 200.0 * DAY_S,
            ends,
        };
        let (mut values, mut known) = ([0f32; 48], [false; 48]);
        known_entries(&scaling(), &c, &mut values, &mut known).unwrap();
        // The denoised path: the polar guess moved away from the known ends.
        let mut path = [0f32; 48];
        polar_guess(&scaling(), &c, &mut path).unwrap();
        for k in 0..n {
            path[n + k] += 0.02 + 0.01 * k as f32 / 7.0;
            path[2 * n + k] -= 0.015 + 0.006 * k as f32 / 7.0;
            path[3 * n + k] += 0.003;
        }
        let g = 0.25f32;
        let x: [f32; 48] = core::array::from_fn(|i| path[i] + 0.1 * ((i * 7 % 11) as f32 - 5.0));
        let e: [f32; 48] = core::array::from_fn(|i| (path[i] - x[i]) / g);
        ShiftedCase {
            values,
            known,
            x,
            g,
            e,
            path,
        }
    }

    #[test]
    fn the_end_shift_lands_both_ends_and_moves_velocities_at_the_shift_s_rate() {
        let n = 8;
        let s = scaling();
        let ShiftedCase {
            values,
            known,
            x,
            g,
            mut e,
            path,
        } = shifted_case(Ends::Both);
        EndShift::of(&s).apply(&values, &known, &x, g, &mut e);
        let d = |i: usize| x[i] + g * e[i];
        for row in [Scaling::X, Scaling::Y] {
            for k in [0, n - 1] {
                let i = row * n + k;
                assert!(
                    (d(i) - values[i]).abs() < 1e-6,
                    "row {row} node {k}: {} vs {}",
                    d(i),
                    values[i]
                );
            }
        }
        // In physical units the velocity change times the time of flight is the change of the
        // position shift from the first node to the last.
        let width = |row: usize| s.ranges[row].max - s.ranges[row].min;
        for (p, v) in [(Scaling::X, Scaling::VX), (Scaling::Y, Scaling::VY)] {
            let shift_km = |k: usize| f64::from(d(p * n + k) - path[p * n + k]) * width(p);
            let dv_km_s: [f64; 8] = core::array::from_fn(|k| f64::from(d(v * n + k) - path[v * n + k]) * width(v));
            let expect = (shift_km(n - 1) - shift_km(0)) / (200.0 * DAY_S);
            assert!(expect.abs() > 1e-2, "the case must move the ends apart: {expect} km/s");
            for dv in dv_km_s {
                assert!((dv - expect).abs() < 1e-3 * expect.abs(), "{dv} vs {expect} km/s");
            }
            // Linear in time: node 3 moves 3/7 of the way from the first node's shift to the
            // last's (the polar guess's nodes are equally spaced in time).
            let mid = (shift_km(0) + (shift_km(n - 1) - shift_km(0)) * 3.0 / 7.0) / width(p);
            assert!((f64::from(d(p * n + 3) - path[p * n + 3]) - mid).abs() < 1e-6);
        }
        // The time row and the padding are left alone.
        for i in (0..n).chain(5 * n..6 * n) {
            assert!((d(i) - path[i]).abs() < 1e-6);
        }
    }

    #[test]
    fn with_one_end_the_shift_translates_and_without_ends_it_does_nothing() {
        let n = 8;
        let ShiftedCase {
            values,
            known,
            x,
            g,
            mut e,
            path,
        } = shifted_case(Ends::Departure);
        EndShift::of(&scaling()).apply(&values, &known, &x, g, &mut e);
        let d = |i: usize| x[i] + g * e[i];
        for row in [Scaling::X, Scaling::Y] {
            let a = values[row * n] - path[row * n];
            for k in 0..n {
                let i = row * n + k;
                assert!((d(i) - path[i] - a).abs() < 1e-6, "row {row} node {k}");
            }
        }
        for (i, p) in path.iter().enumerate().take(5 * n).skip(3 * n) {
            assert!((d(i) - p).abs() < 1e-6, "velocities stay");
        }
        let case = shifted_case(Ends::Neither);
        let mut e = case.e;
        EndShift::of(&scaling()).apply(&case.values, &case.known, &case.x, case.g, &mut e);
        assert_eq!(e, case.e);
    }

    #[test]
    fn the_polar_guess_joins_the_planets_prograde() {
        let mut image = [9.0f32; 48];
        let c = Condition {
            depart_mjd2000: 2053.0,
            tof_s: 200.0 * DAY_S,
            ends: Ends::Both,
        };
        polar_guess(&scaling(), &c, &mut image).unwrap();
        let (mut values, mut known) = ([0f32; 48], [false; 48]);
        known_entries(&scaling(), &c, &mut values, &mut known).unwrap();
        // It passes through the known entries: the time row, both ends, the padding.
        for i in 0..48 {
            if known[i] {
                assert!(
                    (image[i] - values[i]).abs() <= 1e-6,
                    "entry {i}: {} vs {}",
                    image[i],
                    values[i]
                );
            }
        }
        // Radius linear in time, the angle increasing (prograde).
        let s = |k: usize| {
            polar_state(
                ephemeris::position_planar_km(Body::Earth, 2053.0).unwrap(),
                ephemeris::position_planar_km(Body::Mars, 2253.0).unwrap(),
                c.tof_s,
                k as f64 / 7.0,
            )
        };
        let (a, b, m) = (s(0), s(7), s(3));
        assert!((m.r.norm() - (a.r.norm() + 3.0 / 7.0 * (b.r.norm() - a.r.norm()))).abs() < 1e-3);
        assert!(a.r.x * m.r.y - a.r.y * m.r.x > 0.0);
        let mut short = [0f32; 47];
        assert!(matches!(
            polar_guess(&scaling(), &c, &mut short),
            Err(ConditionError::Length { .. })
        ));
    }

    #[test]
    fn fixes_the_time_row_the_padding_and_the_ends() {
        let n = 8;
        let (mut values, mut known) = ([9.0f32; 48], [false; 48]);
        let c = Condition {
            depart_mjd2000: 2005.0,
            tof_s: 135.0 * DAY_S,
            ends: Ends::Both,
        };
        known_entries(&scaling(), &c, &mut values, &mut known).unwrap();
        // Time row 0 .. 135/270 = 0.5, padding row, two positions at each end: 8 + 8 + 4.
        assert_eq!(known.iter().filter(|&&k| k).count(), 20);
        assert_eq!(values[0], 0.0);
        assert_eq!(values[n - 1], 0.5);
        assert!(
            known[n..3 * n]
                .iter()
                .enumerate()
                .all(|(i, &k)| k == (i % n == 0 || i % n == n - 1))
        );
        assert!(
            !known[3 * n..5 * n].iter().any(|&k| k),
            "velocities are left to the model"
        );
        assert!(values[5 * n..].iter().all(|&v| v == 0.0));
        // Earth is about 1 AU from the Sun: its scaled position maps back to that radius.
        let s = scaling();
        let unscale = |row: usize, v: f32| s.unscale(row, f64::from(v));
        let r_km = libm::hypot(unscale(1, values[n]), unscale(2, values[2 * n]));
        assert!((1.47e8..1.53e8).contains(&r_km), "{r_km}");
        let mars_km = libm::hypot(unscale(1, values[2 * n - 1]), unscale(2, values[3 * n - 1]));
        assert!((2.0e8..2.5e8).contains(&mars_km), "{mars_km}");
    }

    #[test]
    fn departure_only_leaves_the_arrival_free() {
        let (mut values, mut known) = ([0.0f32; 48], [false; 48]);
        let c = Condition {
            depart_mjd2000: 2005.0,
            tof_s: 200.0 * DAY_S,
            ends: Ends::Departure,
        };
        known_entries(&scaling(), &c, &mut values, &mut known).unwrap();
        assert_eq!(known.iter().filter(|&&k| k).count(), 18);
        assert!(!known[8 + 7] && !known[16 + 7]);
        let c = Condition {
            ends: Ends::Neither,
            ..c
        };
        known_entries(&scaling(), &c, &mut values, &mut known).unwrap();
        assert_eq!(known.iter().filter(|&&k| k).count(), 16);
        assert!(!known[8] && !known[16]);
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let (mut values, mut known) = ([0.0f32; 48], [false; 48]);
        let mut c = Condition {
            depart_mjd2000: 2005.0,
            tof_s: -1.0,
            ends: Ends::Both,
        };
        assert_eq!(
            known_entries(&scaling(), &c, &mut values, &mut known),
            Err(ConditionError::TimeOfFlight(-1.0))
        );
        c.tof_s = 100.0 * DAY_S;
        assert!(matches!(
            known_entries(&scaling(), &c, &mut values[..47], &mut known[..47]),
            Err(ConditionError::Length { .. })
        ));
        assert!(matches!(
            known_entries(&scaling(), &c, &mut values, &mut known[..42]),
            Err(ConditionError::Length { .. })
        ));
        c.depart_mjd2000 = 30_000.0; // 2082, past the table
        assert!(matches!(
            known_entries(&scaling(), &c, &mut values, &mut known),
            Err(ConditionError::Ephemeris(_))
        ));
    }

    /// Found by the `conditioning` fuzz target: a tiny time of flight gave infinite polar
    /// velocities, and a huge one an infinite time row; both are typed errors now.
    #[test]
    fn times_of_flight_that_would_make_infinite_entries_are_refused() {
        let tiny = Condition {
            depart_mjd2000: 3.9e-294,
            tof_s: 5.7e-270,
            ends: Ends::Both,
        };
        let mut image = [0.0f32; 24];
        assert_eq!(
            polar_guess(&scaling(), &tiny, &mut image),
            Err(ConditionError::TimeOfFlight(5.7e-270))
        );
        let huge = Condition {
            depart_mjd2000: 2053.0,
            tof_s: 1e300,
            ends: Ends::Neither,
        };
        let (mut values, mut known) = ([0.0f32; 24], [false; 24]);
        assert_eq!(
            known_entries(&scaling(), &huge, &mut values, &mut known),
            Err(ConditionError::TimeOfFlight(1e300))
        );
    }
}
