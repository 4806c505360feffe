//! The porkchop maps of `traj porkchop`: a launch or arrival quantity over departure date and
//! time of flight.

use std::path::Path;

use super::FigureError;
use crate::plot;

/// A map of `label` over departure (days after `first_depart`) and time of flight (days):
/// `cells` are `(days after the first departure, tof_days, value)`, `None` drawn grey. The
/// colour scale is clipped at the 90th percentile of the values, because the cells near a
/// transfer angle of 180 degrees reach thousands of km^2/s^2 and would flatten the rest.
pub fn map(
    path: &Path,
    label: &str,
    first_depart: &str,
    cells: &[(f64, f64, Option<f64>)],
    steps_days: (f64, f64),
) -> Result<(), FigureError> {
    let mut values: Vec<f64> = cells.iter().filter_map(|c| c.2).filter(|v| v.is_finite()).collect();
    values.sort_by(f64::total_cmp);
    let cap = values.get(values.len() * 9 / 10).copied().unwrap_or(f64::INFINITY);
    let clipped: Vec<_> = cells.iter().map(|&(d, t, v)| (d, t, v.map(|v| v.min(cap)))).collect();
    let title = format!("Earth->Mars, direct Lambert arc: {label} (clipped at {cap:.1}; grey: no solution)");
    plot::draw_grid_map(
        path,
        &title,
        &format!("departure, days after {first_depart}"),
        "time of flight (days)",
        label,
        &clipped,
        steps_days,
        (1400, 800),
    )
    .map_err(FigureError::draw(path))
}
