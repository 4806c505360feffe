//! The project's figures, built from its data types on top of [`crate::plot`] (the drawing
//! layer: raster, panels, legends): the dataset figure here, the evaluation's figures in
//! [`evaluation`], the transfer figures of `generate` and `refine` in [`transfers`], the
//! quality-vs-steps curve of `traj curve`, the low-thrust transfer of `traj low-thrust solve`
//! in [`low_thrust`], and the planets' orbits and colours they share.

pub mod evaluation;
pub mod low_thrust;
pub mod porkchop;
pub mod transfers;

use std::fmt;
use std::path::{Path, PathBuf};

use traj_core::ephemeris::{self, Body, EphemerisError};

use crate::dataset::{Dataset, SplitMix64};
use crate::evaluate::PAPER_BAR;
use crate::plot::{self, OrbitFigure, PALETTE, PlotError, RGBColor};

/// A figure that could not be made.
#[derive(Debug)]
pub enum FigureError {
    /// A planet's position for the figure is outside the ephemeris (its years).
    Ephemeris(EphemerisError),
    /// Drawing or writing the file failed.
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        source: PlotError,
    },
}

impl FigureError {
    /// The error of drawing the figure at `path`, for `map_err`.
    pub(crate) fn draw(path: &Path) -> impl Fn(PlotError) -> FigureError + '_ {
        move |source| FigureError::Draw {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl fmt::Display for FigureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FigureError::Ephemeris(e) => write!(f, "{e}"),
            FigureError::Draw { path, source } => write!(f, "figure {}: {source}", path.display()),
        }
    }
}

impl std::error::Error for FigureError {}

impl From<EphemerisError> for FigureError {
    fn from(e: EphemerisError) -> Self {
        FigureError::Ephemeris(e)
    }
}

/// Mean DRN (dimensionless) against optimiser steps, `(step, mean DRN)` in step order, on
/// log-log axes with the paper's bar as a line across the steps; nothing is drawn for no points.
pub fn drn_vs_steps(png: &Path, title: &str, drn: &[(u64, f64)]) -> Result<(), FigureError> {
    let (Some(&(first, _)), Some(&(last, _))) = (drn.first(), drn.last()) else {
        return Ok(());
    };
    let (first, last) = (first.max(1) as f64, last.max(1) as f64);
    let bar_label = format!(
        "the paper's bar (mean DRN {:.2e}, ngf 32, 1,301 evaluations)",
        PAPER_BAR.mean_drn
    );
    let series: Vec<plot::Series<'_>> = vec![
        (
            "mean DRN",
            PALETTE[0],
            drn.iter().map(|&(s, d)| (s as f64, d)).collect(),
        ),
        (
            &bar_label,
            RGBColor(0, 0, 0),
            vec![(first, PAPER_BAR.mean_drn), (last, PAPER_BAR.mean_drn)],
        ),
    ];
    plot::draw_log_log_series(png, title, "optimiser steps", "mean DRN", &series, (1100, 750))
        .map_err(FigureError::draw(png))
}

/// A planet's planar position (km) at `mjd2000` (days), as a plot point.
pub(crate) fn planet_point(body: Body, mjd2000: f64) -> Result<(f64, f64), FigureError> {
    let r = ephemeris::position_planar_km(body, mjd2000)?;
    Ok((r.x, r.y))
}

/// Earth's colour in every figure.
pub(crate) const EARTH: RGBColor = RGBColor(31, 119, 180);
/// Mars's colour in every figure.
pub(crate) const MARS: RGBColor = RGBColor(214, 39, 40);

/// A planet's planar orbit (km) over one period from `from_mjd2000`, 360 points.
pub(crate) fn orbit_polyline(body: Body, from_mjd2000: f64) -> Result<Vec<(f64, f64)>, FigureError> {
    let period_days = match body {
        Body::Earth => 365.256,
        Body::Mars => 686.98,
    };
    (0..=360)
        .map(|k| planet_point(body, from_mjd2000 + period_days * f64::from(k) / 360.0))
        .collect()
}

/// The dataset figure in the style of the paper's: `count` random transfers (seeded) with
/// transparency, Earth's and Mars's orbits, Earth at the first departure and Mars at the
/// last arrival.
pub fn dataset_figure(ds: &Dataset, path: &Path, count: usize, seed: u64) -> Result<(), FigureError> {
    let per = 5 * ds.nodes;
    let mut rng = SplitMix64::new(seed);
    let mut picked = Vec::with_capacity(count.min(ds.count()) * per);
    // Partial Fisher-Yates: `count` distinct transfers.
    let mut idx: Vec<usize> = (0..ds.count()).collect();
    for i in 0..count.min(ds.count()) {
        let j = i + rng.below((idx.len() - i) as u64) as usize;
        idx.swap(i, j);
        picked.extend_from_slice(ds.trajectory(idx[i]));
    }
    let first_dep = ds
        .problems
        .iter()
        .map(|p| p.departure_mjd2000)
        .fold(f64::INFINITY, f64::min);
    let last_arr = ds
        .problems
        .iter()
        .map(|p| p.departure_mjd2000 + p.tof_days)
        .fold(f64::NEG_INFINITY, f64::max);
    let earth = orbit_polyline(Body::Earth, first_dep)?;
    let mars = orbit_polyline(Body::Mars, first_dep)?;
    let title = format!(
        "{} of {} Earth->Mars transfers ({} nodes), departures 2005-01-01..2006-01-01",
        count.min(ds.count()),
        ds.count(),
        ds.nodes
    );
    let orbits = [
        ("Earth orbit", EARTH, earth.as_slice()),
        ("Mars orbit", MARS, mars.as_slice()),
    ];
    let markers = [
        ("Earth at first departure", EARTH, planet_point(Body::Earth, first_dep)?),
        ("Mars at last arrival", MARS, planet_point(Body::Mars, last_arr)?),
    ];
    let fig = OrbitFigure {
        title: &title,
        trajectories: &picked,
        nodes: ds.nodes,
        orbits: &orbits,
        markers: &markers,
        arc_alpha: 0.03,
        highlights: &[],
    };
    plot::draw_orbit_figure(path, &fig, (1400, 1100)).map_err(FigureError::draw(path))
}
