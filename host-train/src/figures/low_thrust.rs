//! The figure of `traj low-thrust solve`: a low-thrust transfer in the ecliptic plane, its
//! thrust arcs drawn apart from its coasts, beside its throttle and mass against time.

use std::path::Path;

use traj_core::constants::DAY_S;
use traj_core::ephemeris::Body;
use traj_core::lowthrust::Node;

use super::{EARTH, FigureError, MARS, orbit_polyline};
use crate::plot::{self, OrbitFigure, PALETTE, RGBColor};

/// Colour of the thrust arcs (bluish green, apart from Mars's red and the Sun's orange).
const THRUST: RGBColor = PALETTE[2];
/// Colour of the coasts.
const COAST: RGBColor = RGBColor(40, 40, 40);

/// A node counts as thrusting when its throttle is above this.
pub const THRUST_THROTTLE: f64 = 0.5;

/// What the figure shows besides the trajectory.
pub struct TransferLabels<'a> {
    /// The title of the path panel (the problem and the final mass).
    pub title: &'a str,
    /// The departure and arrival bodies and the departure epoch (MJD2000, days), when the
    /// problem names them: their orbits are drawn.
    pub bodies: Option<(Body, Body, f64)>,
}

/// Left: the path in the ecliptic plane (x, y in AU) with the Sun, the departure and arrival
/// points, thrust arcs (throttle above [`THRUST_THROTTLE`]) in one colour and coasts in
/// another, and the bodies' orbits when the problem names them. Right: the throttle and the
/// mass as a fraction of the initial mass against time since departure (days).
pub fn transfer(path: &Path, nodes: &[Node], labels: &TransferLabels<'_>) -> Result<(), FigureError> {
    let n = nodes.len();
    let (Some(first), Some(last)) = (nodes.first(), nodes.last()) else {
        return Ok(());
    };
    let thrusting: Vec<bool> = nodes.iter().map(|p| p.throttle > THRUST_THROTTLE).collect();
    // Segment k (nodes k and k + 1) thrusts when both ends do; a node is drawn in a kind when a
    // segment next to it is of that kind, so the pieces of the two kinds meet.
    let segment_thrusts = |k: usize| thrusting[k] && thrusting[k + 1];
    let piece = |thrust: bool| {
        let mut rows = vec![f64::NAN; 5 * n];
        for (k, p) in nodes.iter().enumerate() {
            let before = k > 0 && segment_thrusts(k - 1) == thrust;
            let after = k + 1 < n && segment_thrusts(k) == thrust;
            if before || after || (n == 1 && thrusting[0] == thrust) {
                rows[k] = p.t_s;
                rows[n + k] = p.r_m[0] / 1e3;
                rows[2 * n + k] = p.r_m[1] / 1e3;
                rows[3 * n + k] = p.v_m_s[0] / 1e3;
                rows[4 * n + k] = p.v_m_s[1] / 1e3;
            }
        }
        rows
    };
    let (thrust, coast) = (piece(true), piece(false));
    let highlights = [
        ("coast", COAST, coast.as_slice()),
        ("thrust (throttle > 0.5)", THRUST, thrust.as_slice()),
    ];
    let start = (first.r_m[0] / 1e3, first.r_m[1] / 1e3);
    let end = (last.r_m[0] / 1e3, last.r_m[1] / 1e3);
    let color = |b: Body| match b {
        Body::Earth => EARTH,
        Body::Mars => MARS,
    };
    let name = |b: Body| match b {
        Body::Earth => "Earth",
        Body::Mars => "Mars",
    };
    let (orbit_lines, markers) = match labels.bodies {
        Some((from, to, depart)) => {
            let from_orbit = orbit_polyline(from, depart)?;
            let to_orbit = (to != from).then(|| orbit_polyline(to, depart)).transpose()?;
            let markers = [
                (format!("{} at departure", name(from)), color(from), start),
                (format!("{} at arrival", name(to)), color(to), end),
            ];
            (
                vec![(from, from_orbit)]
                    .into_iter()
                    .chain(to_orbit.map(|o| (to, o)))
                    .collect(),
                markers,
            )
        }
        None => (
            Vec::new(),
            [
                ("departure".to_string(), PALETTE[0], start),
                ("arrival".to_string(), PALETTE[3], end),
            ],
        ),
    };
    let orbit_names: Vec<String> = orbit_lines.iter().map(|(b, _)| format!("{} orbit", name(*b))).collect();
    let orbits: Vec<plot::Orbit<'_>> = orbit_lines
        .iter()
        .zip(&orbit_names)
        .map(|((b, pts), name)| (name.as_str(), color(*b), pts.as_slice()))
        .collect();
    let markers: Vec<plot::Marker<'_>> = markers.iter().map(|(l, c, p)| (l.as_str(), *c, *p)).collect();
    let fig = OrbitFigure {
        title: labels.title,
        trajectories: &[],
        nodes: n.max(2),
        orbits: &orbits,
        markers: &markers,
        arc_alpha: 1.0,
        highlights: if n >= 2 { &highlights } else { &[] },
    };
    let m0 = first.m_kg;
    let days = |p: &Node| p.t_s / DAY_S;
    let mass_label = format!("mass / m0 (m0 {m0} kg)");
    let series: Vec<plot::Series<'_>> = vec![
        (
            "throttle",
            THRUST,
            nodes.iter().map(|p| (days(p), p.throttle)).collect(),
        ),
        (
            &mass_label,
            PALETTE[0],
            nodes.iter().map(|p| (days(p), p.m_kg / m0)).collect(),
        ),
    ];
    plot::draw_panels(path, 2, 2, (1000, 860), |i, tile, size| match i {
        0 => plot::draw_orbit_figure(tile, &fig, size),
        _ => plot::draw_line_series(
            tile,
            "Throttle and mass",
            "time since departure (days)",
            "throttle, mass / m0",
            &series,
            Some((-0.02, 1.3)),
            size,
        ),
    })
    .map_err(FigureError::draw(path))
}

/// The dataset's map: final mass (kg) over departure date and time of flight (days), the
/// infeasible cells in grey. `cells` are `(depart_mjd2000, tof_days, m_final_kg)`; the
/// departure axis is in days since the first departure.
pub fn dataset_map(
    path: &Path,
    cells: &[(f64, f64, Option<f64>)],
    steps_days: (f64, f64),
    first_depart: &str,
) -> Result<(), FigureError> {
    let first = cells.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    let shifted: Vec<_> = cells.iter().map(|&(d, t, m)| (d - first, t, m)).collect();
    let feasible = cells.iter().filter(|c| c.2.is_some()).count();
    let title = format!(
        "minimum-fuel Earth->Mars transfers: {feasible} of {} requests converged (grey: infeasible)",
        cells.len()
    );
    plot::draw_grid_map(
        path,
        &title,
        &format!("departure, days after {first_depart}"),
        "time of flight (days)",
        "final mass (kg)",
        &shifted,
        steps_days,
        (1600, 800),
    )
    .map_err(FigureError::draw(path))
}
