//! Transfer arcs in the ecliptic plane around the Sun (cf. Presser et al., Fig. 1).

use std::ops::Range;
use std::path::Path;

use plotters::prelude::*;

use super::legend::{self, Entry, Sample};
use super::raster::{Coverage, PixelMap};
use super::{ARC_COLOR, KM_PER_AU, PlotError, SUN_COLOR, draw_err, finite_range, invalid, render_png};
use super::{style_mesh, tick_label, titled};

/// Points per arc drawn at most; longer arcs are thinned evenly (endpoints kept).
const MAX_ARC_POINTS: usize = 400;

/// A closed orbit polyline: label, colour, points (km).
pub type Orbit<'a> = (&'a str, RGBColor, &'a [(f64, f64)]);
/// A marked point: label, colour, position (km).
pub type Marker<'a> = (&'a str, RGBColor, (f64, f64));
/// One trajectory drawn on top in its own colour with a legend entry: label, colour,
/// `[5, nodes]` values (rows t, x, y, vx, vy; km); non-finite points break it into pieces
/// (e.g. the thrust arcs of a low-thrust transfer, NaN on its coasts).
pub type Highlight<'a> = (&'a str, RGBColor, &'a [f64]);

/// Many transfer arcs in the ecliptic plane around the Sun.
pub struct OrbitFigure<'a> {
    /// Figure title (may be empty).
    pub title: &'a str,
    /// Trajectories, row-major `[count, 5, nodes]`: rows t (s), x, y (km), vx, vy (km/s).
    /// Only x and y are drawn; non-finite points break an arc.
    pub trajectories: &'a [f64],
    /// Nodes per trajectory (≥ 2).
    pub nodes: usize,
    /// Closed orbit polylines (km), each with a label and colour, e.g. Earth and Mars over
    /// one period.
    pub orbits: &'a [Orbit<'a>],
    /// Marked points (km) with labels, e.g. "Earth at first departure".
    pub markers: &'a [Marker<'a>],
    /// Line alpha for the arcs in (0, 1] (e.g. 0.05 for 5,000 arcs).
    pub arc_alpha: f64,
    /// Trajectories drawn over everything else, opaque, each in its colour (e.g. a guess and
    /// its refined transfer); usually empty.
    pub highlights: &'a [Highlight<'a>],
}

/// Draws `fig` as a `size_px` (width, height) PNG at `path`: axes in AU at equal scale,
/// the Sun at the origin, arcs in [`ARC_COLOR`] under the orbits and markers, the legend
/// in a column on the right.
///
/// Arcs are composited in floating point, so thousands of them at alpha 0.01 build up a
/// smooth density instead of vanishing in 8-bit rounding. Arcs of more than 400 nodes are
/// thinned evenly for drawing (endpoints kept). The view spans every finite point given.
pub fn draw_orbit_figure(path: &Path, fig: &OrbitFigure, size_px: (u32, u32)) -> Result<(), PlotError> {
    if fig.nodes < 2 {
        return Err(invalid(format!("nodes = {} (need at least 2)", fig.nodes)));
    }
    let row = 5 * fig.nodes;
    if !fig.trajectories.len().is_multiple_of(row) {
        return Err(invalid(format!(
            "trajectories hold {} values, not a multiple of 5 x {} nodes",
            fig.trajectories.len(),
            fig.nodes
        )));
    }
    if !(fig.arc_alpha > 0.0 && fig.arc_alpha <= 1.0) {
        return Err(invalid(format!("arc_alpha = {} (need 0 < alpha <= 1)", fig.arc_alpha)));
    }
    let count = fig.trajectories.len() / row;
    let arcs = arc_polylines(fig.trajectories, fig.nodes);
    if fig.highlights.iter().any(|h| h.2.len() != row) {
        return Err(invalid(format!("a highlighted trajectory is not [5, {}]", fig.nodes)));
    }
    let highlighted: Vec<Vec<Vec<(f64, f64)>>> = fig.highlights.iter().map(|h| arc_polylines(h.2, fig.nodes)).collect();

    let orbit_pts = fig.orbits.iter().flat_map(|o| o.2.iter().map(|&p| au(p)));
    let marker_pts = fig.markers.iter().map(|m| au(m.2));
    let pts: Vec<(f64, f64)> = arcs
        .iter()
        .flatten()
        .copied()
        .chain(orbit_pts)
        .chain(marker_pts)
        .chain(highlighted.iter().flatten().flatten().copied())
        .chain([(0.0, 0.0)])
        .collect();
    let (x0, x1) = finite_range(pts.iter().map(|p| p.0)).unwrap_or((-1.0, 1.0));
    let (y0, y1) = finite_range(pts.iter().map(|p| p.1)).unwrap_or((-1.0, 1.0));

    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, fig.title)?;
        let (arc_w, orbit_w) = (theme.line * 0.65, theme.line * 1.4);
        let (r_sun, r_mark) = ((theme.tick * 0.55).max(3.0), (theme.tick * 0.4).max(2.5));

        let mut entries = Vec::new();
        if count > 0 {
            entries.push(Entry::new(
                format!("transfer arcs ({count})"),
                ARC_COLOR,
                Sample::Line(theme.line),
            ));
        }
        entries.extend(
            fig.highlights
                .iter()
                .map(|h| Entry::new(h.0, h.1, Sample::Line(orbit_w))),
        );
        entries.extend(fig.orbits.iter().map(|o| Entry::new(o.0, o.1, Sample::Line(orbit_w))));
        entries.push(Entry::new("Sun", SUN_COLOR, Sample::Dot(r_sun, false)));
        entries.extend(
            fig.markers
                .iter()
                .map(|m| Entry::new(m.0, m.1, Sample::Dot(r_mark, true))),
        );
        let column = if theme.text {
            legend::box_width(&area, theme, &entries)? + 2 * theme.margin
        } else {
            0
        };
        let (aw, _) = area.dim_in_pixel();
        let (plot_area, _) = area.split_horizontally(aw.saturating_sub(column));

        // Equal scale: measure the plotting rectangle, then widen the data box to its aspect.
        let build = |xr: Range<f64>, yr: Range<f64>| {
            ChartBuilder::on(&plot_area)
                .margin(theme.margin)
                .x_label_area_size(theme.x_label_area())
                .y_label_area_size(theme.y_label_area())
                .build_cartesian_2d(xr, yr)
                .map_err(draw_err)
        };
        let (px, py) = build(0.0..1.0, 0.0..1.0)?.plotting_area().get_pixel_range();
        let pw = f64::from((px.end - px.start - 1).max(1));
        let ph = f64::from((py.end - py.start - 1).max(1));
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let per_px = ((x1 - x0) / pw).max((y1 - y0) / ph).max(1e-9) * 1.1;
        let (hx, hy) = (per_px * pw / 2.0, per_px * ph / 2.0);
        let (xr, yr) = ((cx - hx, cx + hx), (cy - hy, cy + hy));
        let mut chart = build(xr.0..xr.1, yr.0..yr.1)?;
        let fmt = |v: &f64| tick_label(*v);
        style_mesh(&mut chart, theme, "x (AU)", "y (AU)", &fmt, &fmt)?;

        let (px, py) = chart.plotting_area().get_pixel_range();
        let map = PixelMap::new(px.clone(), py.clone(), xr, yr, false);
        // Inset by one pixel so the frame stays on top.
        let mut cov = Coverage::new(px.start + 1, py.start + 1, px.end - 1, py.end - 1);
        for arc in &arcs {
            cov.polyline(arc.iter().map(|&p| map.map(p)), arc_w / 2.0);
            cov.end_stroke(fig.arc_alpha as f32);
        }
        cov.paint(root, ARC_COLOR)?;
        for &(_, color, pts) in fig.orbits {
            let closed = pts.iter().chain(pts.first()).map(|&p| map.map(au(p)));
            cov.stroke(root, closed, orbit_w / 2.0, color)?;
        }
        for (pieces, &(_, color, _)) in highlighted.iter().zip(fig.highlights) {
            for pts in pieces {
                cov.stroke(root, pts.iter().map(|&p| map.map(p)), orbit_w / 2.0, color)?;
            }
        }
        cov.dot(root, map.map((0.0, 0.0)), r_sun, SUN_COLOR, false)?;
        for &(_, color, p) in fig.markers {
            cov.dot(root, map.map(au(p)), r_mark, color, true)?;
        }
        let right = (root.dim_in_pixel().0 - theme.margin) as i32;
        legend::draw(root, theme, &entries, right, py.start)
    })
}

fn au((x, y): (f64, f64)) -> (f64, f64) {
    (x / KM_PER_AU, y / KM_PER_AU)
}

/// Arcs in AU from `[count, 5, n]` trajectories, thinned to at most [`MAX_ARC_POINTS`]
/// points, split at non-finite points.
fn arc_polylines(trajectories: &[f64], n: usize) -> Vec<Vec<(f64, f64)>> {
    let stride = n.div_ceil(MAX_ARC_POINTS);
    let mut arcs = Vec::with_capacity(trajectories.len() / (5 * n));
    for traj in trajectories.chunks_exact(5 * n) {
        let (xs, ys) = (&traj[n..2 * n], &traj[2 * n..3 * n]);
        let mut run = Vec::with_capacity(n / stride + 2);
        let tail = (!(n - 1).is_multiple_of(stride)).then_some(n - 1);
        for k in (0..n).step_by(stride).chain(tail) {
            let p = au((xs[k], ys[k]));
            if p.0.is_finite() && p.1.is_finite() {
                run.push(p);
            } else if !run.is_empty() {
                arcs.push(std::mem::take(&mut run));
            }
        }
        if !run.is_empty() {
            arcs.push(run);
        }
    }
    arcs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_endpoints_and_splits_at_nan() {
        let n = 1024;
        let mut t = vec![0.0; 5 * n];
        for k in 0..n {
            t[n + k] = k as f64 * KM_PER_AU;
            t[2 * n + k] = 0.0;
        }
        let arcs = arc_polylines(&t, n);
        assert_eq!(arcs.len(), 1);
        assert!(arcs[0].len() <= MAX_ARC_POINTS + 1);
        assert_eq!(arcs[0].first(), Some(&(0.0, 0.0)));
        assert_eq!(arcs[0].last(), Some(&au((1023.0 * KM_PER_AU, 0.0))));

        t[n + 500] = f64::NAN;
        t[n + 501] = f64::NAN;
        t[n + 502] = f64::NAN;
        assert_eq!(arc_polylines(&t, n).len(), 2);
    }
}
