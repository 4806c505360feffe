//! The low-thrust family's training images: each converged transfer of the dataset sampled at
//! equal times into the rows of [`traj_core::family::LOW_THRUST_ROWS`] (time, state, costates),
//! the five scaling ranges over the whole set, and the scaled `[count, 1, 16, nodes]` array the
//! trainer reads.
//!
//! The costates are the solver's (non-dimensional, the scale of the decision vector), so the
//! first column of an image, renormalised to unit length with its `lambda0`, is a start for
//! `traj_core::lowthrust::solve_from`.

use traj_core::family::{Family, LOW_THRUST_ROWS, RANGES, RowScale};
use traj_core::lowthrust::{Shooting, SolveOptions, for_each_node};
use traj_core::weights::{Range, Scaling};

use super::dataset::{Cell, GridSpec, problem_for};

pub use traj_core::lowthrust::guess::ROWS;

/// Image columns (nodes) by default: enough to follow four thrust arcs, and a multiple of 4 as
/// the network's two resolutions need.
pub const DEFAULT_NODES: usize = 32;

/// Why the images could not be built.
#[derive(Debug)]
#[non_exhaustive]
pub enum ImageError {
    /// A converged cell's request could not be rebuilt (a date outside the ephemeris).
    Problem {
        /// The cell's departure, MJD2000.
        depart_mjd2000: f64,
        /// Its time of flight, days.
        tof_days: f64,
        /// What the solver said.
        source: traj_core::lowthrust::ProblemError,
    },
    /// The propagation of a converged solution failed.
    Propagation {
        /// The cell's departure, MJD2000.
        depart_mjd2000: f64,
        /// Its time of flight, days.
        tof_days: f64,
    },
    /// Fewer than two nodes, or an odd count.
    Nodes(usize),
    /// No converged transfer to build images from.
    Empty,
}

impl std::fmt::Display for ImageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ImageError::Problem {
                depart_mjd2000,
                tof_days,
                source,
            } => write!(f, "request MJD2000 {depart_mjd2000}, {tof_days} d: {source}"),
            ImageError::Propagation {
                depart_mjd2000,
                tof_days,
            } => write!(
                f,
                "request MJD2000 {depart_mjd2000}, {tof_days} d: the converged solution did not propagate"
            ),
            ImageError::Nodes(n) => write!(f, "images need an even node count of at least 4, not {n}"),
            ImageError::Empty => write!(f, "the dataset has no converged transfer"),
        }
    }
}

impl std::error::Error for ImageError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ImageError::Problem { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Unscaled images of a set of transfers.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageSet {
    /// Columns per image.
    pub nodes: usize,
    /// `[count, ROWS, nodes]` row-major, in the rows' units (s, km, km/s, kg, non-dimensional).
    pub values: Vec<f64>,
    /// `(depart_mjd2000, tof_days)` of each image.
    pub requests: Vec<(f64, f64)>,
}

impl ImageSet {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.requests.len()
    }

    /// True for an empty set.
    pub fn is_empty(&self) -> bool {
        self.requests.is_empty()
    }
}

/// One transfer's image: the solution `x` of `shooting` at smoothing `eps`, `nodes` columns.
pub fn transfer_image(shooting: &Shooting, x: &[f64; 9], eps: f64, nodes: usize) -> Option<Vec<f64>> {
    let mut img = vec![0.0; ROWS * nodes];
    let km = shooting.units.length_m / 1e3;
    let km_s = shooting.units.speed_m_s / 1e3;
    let kg = shooting.units.mass_kg;
    for_each_node(shooting, x, eps, nodes, |k, node, y| {
        let mut col = [0.0; ROWS];
        col[0] = node.t_s;
        for i in 0..3 {
            col[1 + i] = y[i] * km;
            col[4 + i] = y[3 + i] * km_s;
        }
        col[7] = y[6] * kg;
        col[8..15].copy_from_slice(&y[7..14]);
        col[15] = x[7];
        for (r, v) in col.iter().enumerate() {
            img[r * nodes + k] = *v;
        }
    })
    .ok()?;
    img.iter().all(|v| v.is_finite()).then_some(img)
}

/// The images of every converged cell, in the cells' order.
pub fn build(spec: &GridSpec, cells: &[Cell], nodes: usize) -> Result<ImageSet, ImageError> {
    if nodes < 4 || !nodes.is_multiple_of(2) {
        return Err(ImageError::Nodes(nodes));
    }
    let options = SolveOptions::default();
    let mut set = ImageSet {
        nodes,
        values: Vec::new(),
        requests: Vec::new(),
    };
    for c in cells.iter().filter(|c| c.converged) {
        let (Some(x8), Some(eps)) = (c.x, c.eps) else { continue };
        let problem = problem_for(spec, c.depart_mjd2000, c.tof_days).map_err(|source| ImageError::Problem {
            depart_mjd2000: c.depart_mjd2000,
            tof_days: c.tof_days,
            source,
        })?;
        let shooting = Shooting::new(&problem, options.tol).map_err(|source| ImageError::Problem {
            depart_mjd2000: c.depart_mjd2000,
            tof_days: c.tof_days,
            source,
        })?;
        let mut x = [0.0; 9];
        x[..8].copy_from_slice(&x8);
        let img = transfer_image(&shooting, &x, eps, nodes).ok_or(ImageError::Propagation {
            depart_mjd2000: c.depart_mjd2000,
            tof_days: c.tof_days,
        })?;
        set.values.extend_from_slice(&img);
        set.requests.push((c.depart_mjd2000, c.tof_days));
    }
    if set.is_empty() {
        return Err(ImageError::Empty);
    }
    Ok(set)
}

/// The five ranges of the low-thrust family over `set` (each row's values pooled by the range
/// it uses); range 0 (time) is `[0, t_max_s]`.
pub fn ranges(set: &ImageSet, t_max_s: f64) -> [Range; RANGES] {
    let mut out = [Range {
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
    }; RANGES];
    out[0] = Range { min: 0.0, max: t_max_s };
    let n = set.nodes;
    for img in set.values.chunks_exact(ROWS * n) {
        for (row, spec) in LOW_THRUST_ROWS.iter().enumerate() {
            if let RowScale::MinMax { range } = spec.scale {
                let r = &mut out[usize::from(range)];
                for v in &img[row * n..(row + 1) * n] {
                    r.min = r.min.min(*v);
                    r.max = r.max.max(*v);
                }
            }
        }
    }
    out
}

/// `set` scaled into the image the network sees, `[count, 1, ROWS, nodes]` row-major f32
/// (each value by [`Scaling::scale_as`], in f64, then rounded once).
pub fn scaled(set: &ImageSet, t_max_s: f64, ranges: &[Range; RANGES]) -> Vec<f32> {
    let scaling = Scaling {
        t_max_s,
        ranges: *ranges,
    };
    let n = set.nodes;
    let mut out = Vec::with_capacity(set.values.len());
    for img in set.values.chunks_exact(ROWS * n) {
        for (row, spec) in LOW_THRUST_ROWS.iter().enumerate() {
            for v in &img[row * n..(row + 1) * n] {
                out.push(scaling.scale_as(spec.scale, *v) as f32);
            }
        }
    }
    out
}

/// The family these images are for.
pub const FAMILY: Family = Family::LowThrust;

#[cfg(test)]
mod tests {
    use super::*;
    use traj_core::lowthrust::{Problem, random_restarts};

    #[test]
    fn an_image_holds_the_transfer_and_its_first_column_restarts_the_solver() {
        // pykep's case A, solved from random starts.
        let p = Problem::PYKEP_CASE_A;
        let r = random_restarts(&p, 6, 1, &SolveOptions::default(), |_, _| {
            std::ops::ControlFlow::Continue(())
        })
        .unwrap();
        let best = r.best.unwrap();
        let shooting = Shooting::new(&p, SolveOptions::default().tol).unwrap();
        let img = transfer_image(&shooting, &best.x, best.eps, 8).unwrap();
        let n = 8;
        let at = |row: usize, k: usize| img[row * n + k];
        // Time from 0 to the time of flight; the mass from m0 down to the final mass.
        assert_eq!(at(0, 0), 0.0);
        assert!((at(0, n - 1) - p.tof_s).abs() < 1e-6);
        assert!((at(7, 0) - 1500.0).abs() < 1e-9);
        assert!((at(7, n - 1) - best.m_final_kg).abs() < 1e-6);
        // Departure and arrival states in km and km/s.
        for i in 0..3 {
            assert!((at(1 + i, 0) - p.r0_m[i] / 1e3).abs() < 1e-3);
            assert!((at(1 + i, n - 1) - p.rf_m[i] / 1e3).abs() < 1e-2);
            assert!((at(4 + i, n - 1) - p.vf_m_s[i] / 1e3).abs() < 1e-6);
        }
        // lambda0 constant; the first column is the decision vector.
        assert!((0..n).all(|k| at(15, k) == best.x[7]));
        let mut x = [0.0; 9];
        for (j, v) in x.iter_mut().take(8).enumerate() {
            *v = at(8 + j, 0);
        }
        assert_eq!(&x[..8], &best.x[..8]);
        let again = traj_core::lowthrust::solve_from(
            &p,
            &x,
            &SolveOptions {
                eps_start: 1e-5,
                ..SolveOptions::default()
            },
        )
        .unwrap();
        assert!(again.converged);
        assert!((again.m_final_kg - best.m_final_kg).abs() < 1e-6);
    }

    #[test]
    fn scaling_maps_each_range_onto_the_unit_interval() {
        let set = ImageSet {
            nodes: 2,
            values: (0..2 * ROWS * 2).map(|v| v as f64).collect(),
            requests: vec![(0.0, 1.0), (1.0, 1.0)],
        };
        let r = ranges(&set, 64.0);
        let s = scaled(&set, 64.0, &r);
        assert_eq!(s.len(), set.values.len());
        assert!(s.iter().all(|v| (0.0..=1.0).contains(v)));
        // Row 0 is time over t_max.
        assert_eq!(s[1], 1.0 / 64.0);
        // The costate range pools rows 8-15 of both images.
        assert_eq!(r[4], Range { min: 16.0, max: 63.0 });
    }

    #[test]
    fn odd_or_tiny_node_counts_are_refused() {
        let spec = GridSpec {
            first_depart_mjd2000: 1998.0,
            last_depart_mjd2000: 1998.0,
            depart_step_days: 1.0,
            tof_min_days: 400.0,
            tof_max_days: 400.0,
            tof_step_days: 10.0,
            m0_kg: 1500.0,
            thrust_n: 0.6,
            isp_s: 3000.0,
            restarts: 0,
            seed: 1,
        };
        assert!(matches!(build(&spec, &[], 3), Err(ImageError::Nodes(3))));
        assert!(matches!(build(&spec, &[], 2), Err(ImageError::Nodes(2))));
        assert!(matches!(build(&spec, &[], 8), Err(ImageError::Empty)));
    }
}
