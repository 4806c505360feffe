//! Between a low-thrust model's image and the solver: the image entries a request fixes (for
//! sampling by inpainting), and the start a sampled image gives.
//!
//! The image is the low-thrust family's ([`crate::family::LOW_THRUST_ROWS`]): `[16, n]` with
//! the time, the state `(r km, v km/s, m kg)` and the costates at `n` equal times. A request
//! fixes the time row, the whole departure state (Earth's position and velocity, the initial
//! mass) and the arrival position and velocity (Mars's); the model fills in the rest, and the
//! first column's costates, with `lambda0`, are the solver's start once normalised to unit
//! length.

use crate::edm::{EdmSettings, NoiseLevel, Phase, Step};
use crate::family::LOW_THRUST_ROWS;
use crate::weights::Scaling;

use super::dynamics::DIM;
use super::multiple::{MAX_MS_UNKNOWNS, MAX_SEGMENTS};
use super::shooting::{MAX_UNKNOWNS, Shooting};

/// Rows of a low-thrust image.
pub const ROWS: usize = LOW_THRUST_ROWS.len();

/// The few-step path for a low-thrust model's guesses ([`crate::edm`]): Heun along 24 levels
/// from sigma 7 (the training schedule's largest) to 1e-3 (its smallest), rho 7, churn 0.3
/// above sigma 0.05. The level is the nominal one: the family's images have no padding row
/// to measure it on. Hold the request's entries ([`known_entries`]) with reconstruction
/// guidance [`FEW_STEP_GUIDANCE`].
pub const FEW_STEP: EdmSettings = EdmSettings {
    steps: 24,
    sigma_max: 7.0,
    sigma_min: 1e-3,
    rho: 7.0,
    level: NoiseLevel::Nominal,
    high: Phase {
        step: Step::Heun,
        churn: 0.3,
    },
    low: Phase {
        step: Step::Heun,
        churn: 0.0,
    },
    split: 0.05,
};

/// The reconstruction-guidance weight of [`FEW_STEP`] (0 would hold the entries by
/// replacement alone).
pub const FEW_STEP_GUIDANCE: f32 = 32.0;

/// Why the known entries or a start could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum GuessError {
    /// The buffers are not `16 n` long with `n >= 2`.
    Length {
        /// Entries of the image buffer.
        image: usize,
        /// Entries expected.
        expected: usize,
    },
    /// A scaling range is not finite with `max > min`, or the time scale is not positive.
    Scaling,
    /// The sampled first column is not finite, or all zero.
    NotFinite,
}

impl core::fmt::Display for GuessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GuessError::Length { image, expected } => {
                write!(f, "low-thrust image: {image} entries, expected {expected}")
            }
            GuessError::Scaling => f.write_str("low-thrust image: the model's scaling is degenerate"),
            GuessError::NotFinite => f.write_str("low-thrust image: the first column is not finite"),
        }
    }
}

impl core::error::Error for GuessError {}

/// `v` in row `row`'s scaled units, `None` when not finite (a degenerate scaling).
fn scale(scaling: &Scaling, row: usize, v: f64) -> Option<f64> {
    let s = scaling.scale_as(LOW_THRUST_ROWS.get(row)?.scale, v);
    s.is_finite().then_some(s)
}

/// Row `row`'s value of scaled entry `s`, in the row's unit.
fn unscale(scaling: &Scaling, row: usize, s: f64) -> Option<f64> {
    Some(scaling.unscale_as(LOW_THRUST_ROWS.get(row)?.scale, s))
}

/// Fills `values` and `known` (each `16 n`, row-major) with what `shooting`'s request fixes:
/// the time row at every node, the departure state at node 0 and the arrival position and
/// velocity at node `n - 1`, scaled with `scaling`, each rounded once to f32. Every other
/// entry is unknown (and zero in `values`).
pub fn known_entries(
    shooting: &Shooting,
    scaling: &Scaling,
    values: &mut [f32],
    known: &mut [bool],
) -> Result<(), GuessError> {
    let n = values.len() / ROWS;
    if n < 2 || values.len() != ROWS * n || known.len() != values.len() {
        return Err(GuessError::Length {
            image: values.len(),
            expected: ROWS * n.max(2),
        });
    }
    values.fill(0.0);
    known.fill(false);
    let p = &shooting.problem;
    let mut set = |row: usize, k: usize, v: f64| -> Result<(), GuessError> {
        let s = scale(scaling, row, v)
            .filter(|s| s.is_finite())
            .ok_or(GuessError::Scaling)?;
        values[row * n + k] = s as f32;
        known[row * n + k] = true;
        Ok(())
    };
    for k in 0..n {
        set(0, k, p.tof_s * k as f64 / (n - 1) as f64)?;
    }
    for i in 0..3 {
        set(1 + i, 0, p.r0_m[i] / 1e3)?;
        set(4 + i, 0, p.v0_m_s[i] / 1e3)?;
        set(1 + i, n - 1, p.rf_m[i] / 1e3)?;
        set(4 + i, n - 1, p.vf_m_s[i] / 1e3)?;
    }
    set(7, 0, p.craft.m0_kg)?;
    Ok(())
}

/// The solver's start from a sampled image (`16 n` scaled entries): the first column's seven
/// costates and `lambda0` unscaled, normalised to unit length (the decision vector of
/// [`Shooting`]); for the time objective the final time is the request's.
pub fn start_from_image(
    shooting: &Shooting,
    scaling: &Scaling,
    image: &[f32],
) -> Result<[f64; MAX_UNKNOWNS], GuessError> {
    let n = image.len() / ROWS;
    if n < 2 || image.len() != ROWS * n {
        return Err(GuessError::Length {
            image: image.len(),
            expected: ROWS * n.max(2),
        });
    }
    let mut x = [0.0; MAX_UNKNOWNS];
    for (j, v) in x.iter_mut().take(8).enumerate() {
        let row = 8 + j;
        *v = unscale(scaling, row, f64::from(image[row * n])).ok_or(GuessError::Scaling)?;
    }
    let norm = libm::sqrt(x[..8].iter().map(|v| v * v).sum());
    if !norm.is_finite() || norm == 0.0 {
        return Err(GuessError::NotFinite);
    }
    for v in x.iter_mut().take(8) {
        *v /= norm;
    }
    x[8] = shooting.tof;
    Ok(x)
}

/// Row `row` of an image of `n` columns at fractional column `u` in `[0, n - 1]`: the
/// Catmull-Rom cubic through the four nearest columns (the end columns repeated at the ends),
/// so that a smooth row is read to third order between the columns.
fn row_at(image: &[f32], n: usize, row: usize, u: f64) -> f64 {
    let at = |j: isize| f64::from(image[row * n + j.clamp(0, n as isize - 1) as usize]);
    let j = libm::floor(u) as isize;
    let t = u - j as f64;
    let (p0, p1, p2, p3) = (at(j - 1), at(j), at(j + 1), at(j + 2));
    0.5 * (2.0 * p1
        + (p2 - p0) * t
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t * t
        + (3.0 * (p1 - p2) + p3 - p0) * t * t * t)
}

/// The multiple-shooting start from a sampled image ([`super::multiple::solve_multiple_from_nodes`]):
/// the first column's decision vector as [`start_from_image`] gives it, then the
/// state-costates `[r, v, m, lambda_r, lambda_v, lambda_m]` at the `segments - 1` inner
/// segment boundaries (equal times), read from the image between its columns
/// (a Catmull-Rom cubic through the four nearest columns) and put in the solver's units, the costates divided by the same norm
/// as the first column's. A guess of the whole arc makes the inner nodes a better start than
/// a propagation of the first column, which carries its error through the whole flight.
pub fn multiple_start_from_image(
    shooting: &Shooting,
    scaling: &Scaling,
    image: &[f32],
    segments: usize,
) -> Result<[f64; MAX_MS_UNKNOWNS], GuessError> {
    let n = image.len() / ROWS;
    if n < 2 || image.len() != ROWS * n || segments == 0 || segments > MAX_SEGMENTS {
        return Err(GuessError::Length {
            image: image.len(),
            expected: ROWS * n.max(2),
        });
    }
    let x = start_from_image(shooting, scaling, image)?;
    // The norm start_from_image divided by.
    let mut raw = [0.0; 8];
    for (j, v) in raw.iter_mut().enumerate() {
        *v = unscale(scaling, 8 + j, f64::from(image[(8 + j) * n])).ok_or(GuessError::Scaling)?;
    }
    let norm = libm::sqrt(raw.iter().map(|v| v * v).sum());
    let mut z = [0.0; MAX_MS_UNKNOWNS];
    z[..8].copy_from_slice(&x[..8]);
    let u = &shooting.units;
    let (km, km_s, kg) = (u.length_m / 1e3, u.speed_m_s / 1e3, u.mass_kg);
    for k in 1..segments {
        let col = (n - 1) as f64 * k as f64 / segments as f64;
        let y = &mut z[8 + DIM * (k - 1)..8 + DIM * k];
        let value = |row: usize| unscale(scaling, row, row_at(image, n, row, col)).ok_or(GuessError::Scaling);
        for i in 0..3 {
            y[i] = value(1 + i)? / km;
            y[3 + i] = value(4 + i)? / km_s;
        }
        y[6] = value(7)? / kg;
        for i in 0..7 {
            y[7 + i] = value(8 + i)? / norm;
        }
        if y.iter().any(|v| !v.is_finite()) {
            return Err(GuessError::NotFinite);
        }
    }
    Ok(z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lowthrust::Problem;
    use crate::lowthrust::solve::SolveOptions;
    use crate::weights::Range;

    fn scaling() -> Scaling {
        Scaling {
            t_max_s: 4.32e7,
            ranges: [
                Range { min: 0.0, max: 4.32e7 },
                Range {
                    min: -2.8e8,
                    max: 2.4e8,
                },
                Range { min: -47.0, max: 44.0 },
                Range {
                    min: 600.0,
                    max: 1500.0,
                },
                Range { min: -1.2, max: 1.6 },
            ],
        }
    }

    #[test]
    fn a_request_fixes_time_departure_and_arrival() {
        let s = Shooting::new(&Problem::PYKEP_CASE_A, SolveOptions::default().tol).unwrap();
        let n = 8;
        let mut v = [0.0f32; ROWS * 8];
        let mut k = [false; ROWS * 8];
        known_entries(&s, &scaling(), &mut v, &mut k).unwrap();
        assert_eq!(k.iter().filter(|b| **b).count(), 8 + 7 + 6);
        assert_eq!(v[0], 0.0);
        assert!((f64::from(v[n - 1]) - 2.16e7 / 4.32e7).abs() < 1e-7);
        // x at departure, m0 at departure, vz at arrival.
        assert!((f64::from(v[n]) - (3.411e7 + 2.8e8) / 5.2e8).abs() < 1e-3);
        assert!(k[7 * n] && (v[7 * n] - 1.0).abs() < 1e-7);
        assert!(k[6 * n + n - 1] && !k[6 * n + 1] && !k[8 * n]);
        assert!(matches!(
            known_entries(&s, &scaling(), &mut v[..17], &mut k[..17]),
            Err(GuessError::Length { .. })
        ));
        let mut flat = scaling();
        flat.ranges[1].max = flat.ranges[1].min;
        assert_eq!(known_entries(&s, &flat, &mut v, &mut k), Err(GuessError::Scaling));
    }

    #[test]
    fn the_first_column_gives_a_unit_decision_vector() {
        let s = Shooting::new(&Problem::PYKEP_CASE_A, SolveOptions::default().tol).unwrap();
        let sc = scaling();
        let n = 4;
        let want = [0.1, -0.2, 0.3, 0.05, -0.4, 0.6, 0.2, 0.5];
        let mut img = [0.0f32; ROWS * 4];
        for (j, w) in want.iter().enumerate() {
            img[(8 + j) * n] = scale(&sc, 8 + j, *w).unwrap() as f32;
        }
        let x = start_from_image(&s, &sc, &img).unwrap();
        let norm: f64 = want.iter().map(|v| v * v).sum::<f64>().sqrt();
        for j in 0..8 {
            assert!((x[j] - want[j] / norm).abs() < 1e-6, "{j}");
        }
        assert!((x[..8].iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        let mut bad = img;
        bad[8 * n] = f32::NAN;
        assert_eq!(start_from_image(&s, &sc, &bad), Err(GuessError::NotFinite));
    }

    /// The image of a converged solution (its nodes scaled as the dataset scales them) gives
    /// the multiple-shooting start: the first column's decision vector, the inner nodes close
    /// to the solution's own arc (Catmull-Rom between 32 columns), and the multiple-shooting
    /// solve from them converges to the same final mass.
    #[test]
    fn an_image_of_a_solution_starts_multiple_shooting_on_its_arc() {
        use crate::lowthrust::multiple::solve_multiple_from_nodes;
        use crate::lowthrust::solve::{SolveOptions, for_each_node, solve_from};
        let p = Problem::PYKEP_CASE_A;
        let s = Shooting::new(&p, SolveOptions::default().tol).unwrap();
        let mut x = [0.0; MAX_UNKNOWNS];
        x[..8].copy_from_slice(&[-0.0283, -0.1218, -0.1718, 0.0427, -0.0343, 0.6291, 0.1363, 0.7325]);
        let best = solve_from(&p, &x, &SolveOptions::default()).unwrap();
        assert!(best.converged);
        let sc = scaling();
        let n = 32;
        let mut img = [0.0f32; ROWS * 32];
        let (km, km_s) = (s.units.length_m / 1e3, s.units.speed_m_s / 1e3);
        let mut nodes = [[0.0; DIM]; 32];
        for_each_node(&s, &best.x, best.eps, n, |k, node, y| {
            nodes[k] = *y;
            let mut col = [0.0; ROWS];
            col[0] = node.t_s;
            for i in 0..3 {
                col[1 + i] = y[i] * km;
                col[4 + i] = y[3 + i] * km_s;
            }
            col[7] = y[6] * s.units.mass_kg;
            col[8..15].copy_from_slice(&y[7..14]);
            col[15] = best.x[7];
            for (r, v) in col.iter().enumerate() {
                img[r * n + k] = scale(&sc, r, *v).unwrap() as f32;
            }
        })
        .unwrap();
        let z = multiple_start_from_image(&s, &sc, &img, 2).unwrap();
        for (j, (got, want)) in z.iter().zip(&best.x).take(8).enumerate() {
            assert!((got - want).abs() < 2e-3, "x[{j}]: {got} against {want}");
        }
        // The inner node at half the flight, against the solution's nodes 15 and 16 around it.
        for i in 0..DIM {
            let (a, b) = (nodes[15][i], nodes[16][i]);
            let (lo, hi) = (a.min(b), a.max(b));
            let slack = 2e-3 * (1.0 + a.abs());
            assert!(
                z[8 + i] > lo - slack && z[8 + i] < hi + slack,
                "Y_1[{i}] = {} not near [{lo}, {hi}]",
                z[8 + i]
            );
        }
        let opts = SolveOptions {
            eps_start: 0.1,
            ..SolveOptions::default()
        };
        let ms = solve_multiple_from_nodes(&s, 2, &z, &opts).unwrap();
        assert!(ms.converged, "{ms:?}");
        assert!(
            (ms.m_final_kg - best.m_final_kg).abs() < 1e-6,
            "{} against {}",
            ms.m_final_kg,
            best.m_final_kg
        );
        assert_eq!(
            multiple_start_from_image(&s, &sc, &img, 5),
            Err(GuessError::Length {
                image: ROWS * 32,
                expected: ROWS * 32
            })
        );
    }
}
