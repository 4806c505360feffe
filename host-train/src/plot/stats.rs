//! Distribution and per-node summary figures: overlaid histograms, mean with a ±std band,
//! series on log-log or linear axes.

use std::path::Path;

use plotters::coord::combinators::BindKeyPoints;
use plotters::prelude::*;

use super::legend::{self, Entry, Sample};
use super::raster::{Coverage, PixelMap};
use super::{PALETTE, PlotError, draw_err, finite_range, invalid, log_tick_label, render_png};
use super::{style_mesh, tick_label, titled};

/// Opacity of histogram fills.
const FILL_ALPHA: f64 = 0.3;
/// Opacity of the ±std band.
const BAND_ALPHA: f64 = 0.22;

/// Overlaid histograms, each normalised to unit area (a probability density), on `bins`
/// common bins spanning all series; translucent fills under solid outlines, legend in the
/// upper right. `series`: (label, colour, values); non-finite values are left out.
pub fn draw_histograms(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(&str, RGBColor, &[f64])],
    bins: usize,
    size_px: (u32, u32),
) -> Result<(), PlotError> {
    if !(1..=100_000).contains(&bins) {
        return Err(invalid(format!("bins = {bins} (need 1..=100000)")));
    }
    if series.is_empty() {
        return Err(invalid("no series to draw"));
    }
    let (mut lo, mut hi) = finite_range(series.iter().flat_map(|s| s.2.iter().copied()))
        .ok_or_else(|| invalid("no finite values in any series"))?;
    if hi - lo <= f64::EPSILON * lo.abs().max(1.0) {
        (lo, hi) = (lo - 0.5, hi + 0.5);
    }
    let width = (hi - lo) / bins as f64;
    let densities: Vec<Vec<f64>> = series.iter().map(|s| density(s.2, lo, width, bins)).collect();
    let top = densities.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    let top = if top > 0.0 { top * 1.12 } else { 1.0 };
    let edge = |k: usize| lo + k as f64 * width;

    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(theme.margin)
            .x_label_area_size(theme.x_label_area())
            .y_label_area_size(theme.y_label_area())
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(draw_err)?;
        let fmt = |v: &f64| tick_label(*v);
        style_mesh(&mut chart, theme, x_label, "probability density", &fmt, &fmt)?;

        for (&(_, color, _), dens) in series.iter().zip(&densities) {
            let bars = dens.iter().enumerate().filter(|(_, d)| **d > 0.0);
            chart
                .draw_series(
                    bars.map(|(k, &d)| {
                        Rectangle::new([(edge(k), 0.0), (edge(k + 1), d)], color.mix(FILL_ALPHA).filled())
                    }),
                )
                .map_err(draw_err)?;
        }
        let (px, py) = chart.plotting_area().get_pixel_range();
        let map = PixelMap::new(px.clone(), py.clone(), (lo, hi), (0.0, top), false);
        let mut cov = Coverage::new(px.start + 1, py.start + 1, px.end - 1, py.end - 1);
        for (&(_, color, _), dens) in series.iter().zip(&densities) {
            // Step outline along the bin tops.
            let steps = dens
                .iter()
                .enumerate()
                .flat_map(|(k, &d)| [(edge(k), d), (edge(k + 1), d)]);
            let outline = [(lo, 0.0)].into_iter().chain(steps).chain([(hi, 0.0)]);
            cov.stroke(root, outline.map(|p| map.map(p)), theme.line / 2.0, color)?;
        }
        let entries: Vec<Entry> = series
            .iter()
            .map(|s| Entry::new(s.0, s.1, Sample::Patch(FILL_ALPHA + 0.2, true)))
            .collect();
        legend::draw_upper_right(root, theme, &entries, px, py)
    })
}

/// Probability density of the finite `values` on `bins` bins of `width` from `lo`.
fn density(values: &[f64], lo: f64, width: f64, bins: usize) -> Vec<f64> {
    let mut counts = vec![0usize; bins];
    let mut n = 0usize;
    for &v in values.iter().filter(|v| v.is_finite()) {
        // `as usize` saturates: values at the top edge fall in the last bin.
        let k = (((v - lo) / width) as usize).min(bins - 1);
        counts[k] += 1;
        n += 1;
    }
    let scale = if n > 0 { 1.0 / (n as f64 * width) } else { 0.0 };
    counts.iter().map(|&c| c as f64 * scale).collect()
}

/// A curve with a shaded band and its legend labels, e.g. the median of the dynamics defect
/// per segment between its 10th and 90th percentiles.
pub struct Band<'a> {
    /// The curve, one value per x.
    pub center: &'a [f64],
    /// The band's lower edge, one value per x.
    pub low: &'a [f64],
    /// The band's upper edge, one value per x.
    pub high: &'a [f64],
    /// Legend label of the curve (e.g. "median").
    pub center_label: &'a str,
    /// Legend label of the band (e.g. "10th-90th percentile").
    pub band_label: &'a str,
}

/// A curve with a shaded band under it ([`Band`]); legend in the upper right. `x` and the
/// band's three slices have one entry per point; points with a non-finite x or center are
/// left out, a non-finite edge falls back to the center. With `log_y` the y axis is
/// logarithmic, points whose center is not positive are left out and the band's lower edge
/// is clipped to a tenth of the smallest positive center. Percentiles suit a log axis; a
/// mean ± std band collapses on one, since its lower edge is often negative.
#[allow(clippy::too_many_arguments)]
pub fn draw_line_with_band(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    band: &Band<'_>,
    log_y: bool,
    size_px: (u32, u32),
) -> Result<(), PlotError> {
    if x.len() != band.center.len() || x.len() != band.low.len() || x.len() != band.high.len() {
        return Err(invalid(format!(
            "x, center, low, high have {}, {}, {}, {} points (must be equal)",
            x.len(),
            band.center.len(),
            band.low.len(),
            band.high.len()
        )));
    }
    let usable = |m: f64| m.is_finite() && (!log_y || m > 0.0);
    let pts: Vec<(f64, f64, f64, f64)> = (0..x.len())
        .filter(|&i| x[i].is_finite() && usable(band.center[i]))
        .map(|i| {
            let m = band.center[i];
            let or_m = |v: f64| if v.is_finite() { v } else { m };
            (x[i], m, or_m(band.low[i]).min(m), or_m(band.high[i]).max(m))
        })
        .collect();
    if pts.is_empty() {
        return Err(invalid(if log_y {
            "no finite positive center value for a log axis"
        } else {
            "no finite points"
        }));
    }
    let floor = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) / 10.0;
    let lower = |lo: f64| if log_y { lo.max(floor) } else { lo };
    let (mut x0, mut x1) = finite_range(pts.iter().map(|p| p.0)).unwrap_or((0.0, 1.0));
    if x1 <= x0 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    let (mut y0, mut y1) = finite_range(pts.iter().flat_map(|&(_, _, lo, hi)| [lower(lo), hi])).unwrap_or((0.0, 1.0));
    if log_y {
        (y0, y1) = (y0 / 1.5, y1 * 1.5);
    } else {
        let pad = ((y1 - y0) * 0.06).max(y1.abs().max(y0.abs()) * 1e-6).max(1e-300);
        (y0, y1) = (y0 - pad, y1 + pad);
    }
    let polygon: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, _, _, hi)| (x, hi))
        .chain(pts.iter().rev().map(|&(x, _, lo, _)| (x, lower(lo))))
        .collect();
    let line: Vec<(f64, f64)> = pts.iter().map(|&(x, m, _, _)| (x, m)).collect();
    let color = PALETTE[0];

    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, title)?;
        let mut builder = ChartBuilder::on(&area);
        builder
            .margin(theme.margin)
            .x_label_area_size(theme.x_label_area())
            .y_label_area_size(theme.y_label_area());
        let xfmt = |v: &f64| tick_label(*v);
        let (px, py) = if log_y {
            let y_spec = (y0..y1).log_scale().with_key_points(log_ticks(y0, y1));
            let mut chart = builder.build_cartesian_2d(x0..x1, y_spec).map_err(draw_err)?;
            let yfmt = |v: &f64| log_tick_label(*v);
            style_mesh(&mut chart, theme, x_label, y_label, &xfmt, &yfmt)?;
            chart
                .draw_series([Polygon::new(polygon, color.mix(BAND_ALPHA).filled())])
                .map_err(draw_err)?;
            chart.plotting_area().get_pixel_range()
        } else {
            let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(draw_err)?;
            style_mesh(&mut chart, theme, x_label, y_label, &xfmt, &xfmt)?;
            chart
                .draw_series([Polygon::new(polygon, color.mix(BAND_ALPHA).filled())])
                .map_err(draw_err)?;
            chart.plotting_area().get_pixel_range()
        };
        let map = PixelMap::new(px.clone(), py.clone(), (x0, x1), (y0, y1), log_y);
        let mut cov = Coverage::new(px.start + 1, py.start + 1, px.end - 1, py.end - 1);
        cov.stroke(root, line.iter().map(|&p| map.map(p)), theme.line / 2.0, color)?;
        let entries = [
            Entry::new(band.center_label, color, Sample::Line(theme.line)),
            Entry::new(band.band_label, color, Sample::Patch(BAND_ALPHA, false)),
        ];
        legend::draw_upper_right(root, theme, &entries, px, py)
    })
}

/// One series of [`draw_log_log_series`]: label, colour, (x, y) points.
pub type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Lines with dot markers on log-log axes, e.g. sample quality against score evaluations,
/// one series per (label, colour, points); points that are not finite and positive in both
/// coordinates are left out; legend in the upper right.
pub fn draw_log_log_series(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    size_px: (u32, u32),
) -> Result<(), PlotError> {
    let ok = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0;
    let kept: Vec<Series<'_>> = series
        .iter()
        .map(|(l, c, p)| (*l, *c, p.iter().copied().filter(ok).collect::<Vec<_>>()))
        .filter(|s| !s.2.is_empty())
        .collect();
    let all = || kept.iter().flat_map(|s| s.2.iter().copied());
    let (Some((x0, x1)), Some((y0, y1))) = (finite_range(all().map(|p| p.0)), finite_range(all().map(|p| p.1))) else {
        return Err(invalid("no point is finite and positive"));
    };
    let (x0, x1, y0, y1) = (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5);
    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, title)?;
        let mut builder = ChartBuilder::on(&area);
        builder
            .margin(theme.margin)
            .x_label_area_size(theme.x_label_area())
            .y_label_area_size(theme.y_label_area());
        let x_spec = (x0..x1).log_scale().with_key_points(log_ticks(x0, x1));
        let y_spec = (y0..y1).log_scale().with_key_points(log_ticks(y0, y1));
        let mut chart = builder.build_cartesian_2d(x_spec, y_spec).map_err(draw_err)?;
        let fmt = |v: &f64| log_tick_label(*v);
        style_mesh(&mut chart, theme, x_label, y_label, &fmt, &fmt)?;
        let stroke = (theme.line as u32).max(1);
        for (_, color, pts) in &kept {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts.clone(),
                    color.stroke_width(stroke),
                )))
                .map_err(draw_err)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, stroke * 3, color.filled())))
                .map_err(draw_err)?;
        }
        let (px, py) = chart.plotting_area().get_pixel_range();
        series_legend(root, theme, &kept, px, py)
    })
}

/// The legend of line series, one line sample each, in the upper right of the plotting area
/// whose pixel ranges are `px`, `py`.
fn series_legend(
    root: &super::Area<'_>,
    theme: &super::Theme,
    kept: &[Series<'_>],
    px: std::ops::Range<i32>,
    py: std::ops::Range<i32>,
) -> Result<(), PlotError> {
    let entries: Vec<Entry> = kept
        .iter()
        .map(|(l, c, _)| Entry::new(*l, *c, Sample::Line(theme.line)))
        .collect();
    legend::draw_upper_right(root, theme, &entries, px, py)
}

/// Lines on linear axes, e.g. a throttle and a mass fraction against time, one series per
/// (label, colour, points), anti-aliased; points that are not finite in both coordinates are
/// left out. `y_range` fixes the y axis (else it spans the points with a margin); legend in
/// the upper right.
pub fn draw_line_series(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    y_range: Option<(f64, f64)>,
    size_px: (u32, u32),
) -> Result<(), PlotError> {
    let ok = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    let kept: Vec<Series<'_>> = series
        .iter()
        .map(|(l, c, p)| (*l, *c, p.iter().copied().filter(ok).collect::<Vec<_>>()))
        .filter(|s| !s.2.is_empty())
        .collect();
    let all = || kept.iter().flat_map(|s| s.2.iter().copied());
    let (Some((mut x0, mut x1)), Some((mut y0, mut y1))) =
        (finite_range(all().map(|p| p.0)), finite_range(all().map(|p| p.1)))
    else {
        return Err(invalid("no finite point"));
    };
    if x1 <= x0 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    match y_range {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => (y0, y1) = (lo, hi),
        Some(r) => return Err(invalid(format!("y range {r:?} (need finite lo < hi)"))),
        None => {
            let pad = ((y1 - y0) * 0.06).max(y1.abs().max(y0.abs()) * 1e-6).max(1e-300);
            (y0, y1) = (y0 - pad, y1 + pad);
        }
    }
    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(theme.margin)
            .x_label_area_size(theme.x_label_area())
            .y_label_area_size(theme.y_label_area())
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(draw_err)?;
        let fmt = |v: &f64| tick_label(*v);
        style_mesh(&mut chart, theme, x_label, y_label, &fmt, &fmt)?;
        let (px, py) = chart.plotting_area().get_pixel_range();
        let map = PixelMap::new(px.clone(), py.clone(), (x0, x1), (y0, y1), false);
        let mut cov = Coverage::new(px.start + 1, py.start + 1, px.end - 1, py.end - 1);
        for (_, color, pts) in &kept {
            cov.stroke(root, pts.iter().map(|&p| map.map(p)), theme.line / 2.0, *color)?;
        }
        series_legend(root, theme, &kept, px, py)
    })
}

/// Ticks for a log axis over `[lo, hi]` (0 < lo < hi): the decades, also 2x and 5x when
/// it spans at most three, every k-th decade (at most nine ticks) when it spans more.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let mults: &[f64] = if b - a <= 3 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    let step = usize::try_from(b - a).unwrap_or(1).div_ceil(8).max(1);
    let mut ticks = Vec::new();
    for e in (a..=b).step_by(step) {
        for m in mults {
            let t = m * 10f64.powi(e);
            if (lo..=hi).contains(&t) {
                ticks.push(t);
            }
        }
    }
    ticks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_are_decades_or_one_two_five() {
        assert_eq!(log_ticks(1.2e-6, 6e-4).len(), 8); // 2e-6 5e-6 1e-5 ... 5e-4
        assert_eq!(
            log_ticks(1e-12, 1.0),
            (0..=6).map(|k| 10f64.powi(2 * k - 12)).collect::<Vec<_>>()
        );
        assert_eq!(log_ticks(1e-9, 1e-1).len(), 9);
        assert!(log_ticks(1e-300, 1e300).len() <= 10);
    }

    #[test]
    fn density_integrates_to_one_and_keeps_the_top_edge() {
        let v = [0.0, 0.1, 0.5, 0.9, 1.0, f64::NAN];
        let d = density(&v, 0.0, 0.25, 4);
        let area: f64 = d.iter().map(|x| x * 0.25).sum();
        assert!((area - 1.0).abs() < 1e-12);
        assert_eq!(d[3], 2.0 / (5.0 * 0.25)); // 0.9 and 1.0
        assert_eq!(density(&[f64::NAN], 0.0, 1.0, 2), [0.0, 0.0]);
    }
}
