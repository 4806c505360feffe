//! The transfer figures of `traj generate` (the guesses for one request, with a refined
//! transfer when there is one) and `traj refine` (one guess and its refined transfer), on the
//! planets' orbits. Trajectories are `[B, 5, n]` flat (rows t s, x, y km, vx, vy km/s).

use std::path::Path;

use traj_core::constants::DAY_S;

use super::{EARTH, FigureError, MARS, orbit_polyline};
use crate::generate::Target;
use crate::plot::{self, OrbitFigure, RGBColor};

/// What the figure's titles say.
pub struct GuessLabels<'a> {
    /// The weights (file stem).
    pub model: &'a str,
    /// The sampler: ends held, guidance, evaluations.
    pub method: &'a str,
    /// The requested departure date, as given.
    pub depart: &'a str,
    /// The requested time of flight, days.
    pub tof_days: f64,
}

/// Left: the guesses (grey arcs), one refined transfer (black), the planets' orbits and the
/// requested ends. Right, with a refined transfer: each guess's distance from it node by
/// node (median and range over the guesses, log y), since at this scale the guesses lie
/// under the refined transfer.
pub fn guesses(
    path: &Path,
    guesses: &[f64],
    refined: Option<&[f64]>,
    n: usize,
    target: &Target,
    labels: &GuessLabels<'_>,
) -> Result<(), FigureError> {
    let earth = orbit_polyline(traj_core::ephemeris::Body::Earth, 1827.0)?;
    let mars = orbit_polyline(traj_core::ephemeris::Body::Mars, 1827.0)?;
    let orbits = [
        ("Earth orbit", EARTH, earth.as_slice()),
        ("Mars orbit", MARS, mars.as_slice()),
    ];
    let markers = [
        (
            "Earth at departure",
            EARTH,
            (target.ends.earth_km.x, target.ends.earth_km.y),
        ),
        ("Mars at arrival", MARS, (target.ends.mars_km.x, target.ends.mars_km.y)),
    ];
    let highlights: Vec<(&str, RGBColor, &[f64])> = refined
        .map(|r| ("refined transfer", RGBColor(20, 20, 20), r))
        .into_iter()
        .collect();
    let count = guesses.len() / (5 * n);
    let title = format!(
        "{}: {count} guesses for {} + {} d",
        labels.model, labels.depart, labels.tof_days
    );
    let fig = OrbitFigure {
        title: &title,
        trajectories: guesses,
        nodes: n,
        orbits: &orbits,
        markers: &markers,
        arc_alpha: 0.6,
        highlights: &highlights,
    };
    let err = FigureError::draw(path);
    let Some(best) = refined else {
        let title = format!("{title} ({})", labels.method);
        return plot::draw_orbit_figure(path, &OrbitFigure { title: &title, ..fig }, (1100, 950)).map_err(err);
    };
    // Distance of guess j's node k from the refined transfer's node k (km).
    let per = 5 * n;
    let distance = |j: usize, k: usize| {
        let g = &guesses[j * per..(j + 1) * per];
        (g[n + k] - best[n + k]).hypot(g[2 * n + k] - best[2 * n + k])
    };
    // Median, smallest and largest distance at each node.
    let bands: Vec<Vec<f64>> = (0..n)
        .map(|k| {
            crate::stats::quantiles(
                &(0..count).map(|j| distance(j, k)).collect::<Vec<f64>>(),
                &[0.5, 0.0, 1.0],
            )
        })
        .collect();
    let edge = |j: usize| bands.iter().map(|b| b[j]).collect::<Vec<f64>>();
    let days: Vec<f64> = (0..n).map(|k| best[k] / DAY_S).collect();
    let (median, low, high) = (edge(0), edge(1), edge(2));
    let band = plot::Band {
        center: &median,
        low: &low,
        high: &high,
        center_label: "median over the guesses",
        band_label: "smallest to largest",
    };
    let right = format!("Distance from the refined transfer ({})", labels.method);
    plot::draw_panels(path, 2, 2, (1000, 860), |i, tile, size| match i {
        0 => plot::draw_orbit_figure(tile, &fig, size),
        _ => plot::draw_line_with_band(
            tile,
            &right,
            "time since departure (days)",
            "distance at the node (km)",
            &days,
            &band,
            true,
            size,
        ),
    })
    .map_err(err)
}

/// One guess, its refined transfer and the planets' orbits.
pub fn refined(path: &Path, guess: &[f64], refined: &[f64], n: usize, j: usize) -> Result<(), FigureError> {
    let depart = 1827.0; // orbits drawn from the 2005 window's first departure
    let earth = orbit_polyline(traj_core::ephemeris::Body::Earth, depart)?;
    let mars = orbit_polyline(traj_core::ephemeris::Body::Mars, depart)?;
    let orbits = [
        ("Earth orbit", EARTH, earth.as_slice()),
        ("Mars orbit", MARS, mars.as_slice()),
    ];
    let markers = [
        ("departure", EARTH, (refined[n], refined[2 * n])),
        ("arrival", MARS, (refined[2 * n - 1], refined[3 * n - 1])),
    ];
    let highlights = [
        ("guess", RGBColor(150, 150, 150), guess),
        ("refined transfer", RGBColor(20, 20, 20), refined),
    ];
    let title = format!("Guess {j} and its refined transfer");
    let fig = OrbitFigure {
        title: &title,
        trajectories: &[],
        nodes: n,
        orbits: &orbits,
        markers: &markers,
        arc_alpha: 1.0,
        highlights: &highlights,
    };
    plot::draw_orbit_figure(path, &fig, (1100, 950)).map_err(FigureError::draw(path))
}
