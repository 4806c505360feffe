//! A map of values on a regular grid (for example final mass over departure and time of
//! flight), with a colour bar; cells without a value in grey.

use std::path::Path;

use plotters::prelude::*;

use super::{PlotError, draw_err, invalid, render_png, style_mesh, tick_label, titled};

/// Colour of cells without a value.
const EMPTY: RGBColor = RGBColor(215, 215, 215);

/// Anchors of the colour scale, low to high (viridis, as matplotlib defines it, at 0, 1/4,
/// 1/2, 3/4 and 1), interpolated linearly between.
const SCALE: [(u8, u8, u8); 5] = [
    (68, 1, 84),
    (59, 82, 139),
    (33, 145, 140),
    (94, 201, 98),
    (253, 231, 37),
];

/// The scale's colour at `t` in [0, 1].
fn colour(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0) * (SCALE.len() - 1) as f64;
    let k = (t.floor() as usize).min(SCALE.len() - 2);
    let f = t - k as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
    let (a, b) = (SCALE[k], SCALE[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A cell of a grid map: its centre `(x, y)` and its value, if any.
pub type MapCell = (f64, f64, Option<f64>);

/// A grid map: `cells` are `(x, y, value)` centres of cells `cell_w` by `cell_h` wide (axis
/// units); `None` draws grey. A colour bar on the right labels `value_label` from the smallest
/// to the largest value.
#[allow(clippy::too_many_arguments)]
pub fn draw_grid_map(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    value_label: &str,
    cells: &[MapCell],
    (cell_w, cell_h): (f64, f64),
    size_px: (u32, u32),
) -> Result<(), PlotError> {
    if cells.is_empty() || !(cell_w > 0.0 && cell_h > 0.0) {
        return Err(invalid("an empty grid or a non-positive cell size"));
    }
    let fold = |f: fn(f64, f64) -> f64, init: f64, pick: &dyn Fn(&MapCell) -> Option<f64>| {
        cells.iter().filter_map(pick).filter(|v| v.is_finite()).fold(init, f)
    };
    let (x0, x1) = (
        fold(f64::min, f64::INFINITY, &|c| Some(c.0)),
        fold(f64::max, f64::NEG_INFINITY, &|c| Some(c.0)),
    );
    let (y0, y1) = (
        fold(f64::min, f64::INFINITY, &|c| Some(c.1)),
        fold(f64::max, f64::NEG_INFINITY, &|c| Some(c.1)),
    );
    if !(x0.is_finite() && y0.is_finite()) {
        return Err(invalid("no finite cell position"));
    }
    let (v0, v1) = (
        fold(f64::min, f64::INFINITY, &|c| c.2),
        fold(f64::max, f64::NEG_INFINITY, &|c| c.2),
    );
    let span = if v1 > v0 { v1 - v0 } else { 1.0 };
    let (bx0, bx1) = (x0 - cell_w / 2.0, x1 + cell_w / 2.0);
    let (by0, by1) = (y0 - cell_h / 2.0, y1 + cell_h / 2.0);
    render_png(path, size_px, |root, theme| {
        root.fill(&WHITE).map_err(draw_err)?;
        let area = titled(root, theme, title)?;
        let bar_w = (f64::from(size_px.0) * 0.14) as u32;
        let (main, bar) = area.split_horizontally(area.dim_in_pixel().0.saturating_sub(bar_w));
        let mut chart = ChartBuilder::on(&main)
            .margin(theme.margin)
            .x_label_area_size(theme.x_label_area())
            .y_label_area_size(theme.y_label_area())
            .build_cartesian_2d(bx0..bx1, by0..by1)
            .map_err(draw_err)?;
        let fmt = |v: &f64| tick_label(*v);
        chart
            .draw_series(
                cells
                    .iter()
                    .filter(|c| c.0.is_finite() && c.1.is_finite())
                    .map(|&(x, y, v)| {
                        let fill = match v {
                            Some(v) if v.is_finite() => colour((v - v0) / span),
                            _ => EMPTY,
                        };
                        Rectangle::new(
                            [
                                (x - cell_w / 2.0, y - cell_h / 2.0),
                                (x + cell_w / 2.0, y + cell_h / 2.0),
                            ],
                            fill.filled(),
                        )
                    }),
            )
            .map_err(draw_err)?;
        style_mesh(&mut chart, theme, x_label, y_label, &fmt, &fmt)?;
        if v1 >= v0 {
            let mut scale = ChartBuilder::on(&bar)
                .margin(theme.margin)
                .x_label_area_size(theme.x_label_area())
                .y_label_area_size(theme.y_label_area())
                .build_cartesian_2d(0.0..1.0, v0..v0 + span)
                .map_err(draw_err)?;
            let steps = 64;
            scale
                .draw_series((0..steps).map(|k| {
                    let (a, b) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
                    Rectangle::new(
                        [(0.0, v0 + a * span), (1.0, v0 + b * span)],
                        colour((a + b) / 2.0).filled(),
                    )
                }))
                .map_err(draw_err)?;
            style_mesh(&mut scale, theme, "", value_label, &|_| String::new(), &fmt)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_runs_from_its_first_anchor_to_its_last() {
        assert_eq!(colour(0.0), RGBColor(68, 1, 84));
        assert_eq!(colour(1.0), RGBColor(253, 231, 37));
        assert_eq!(colour(0.5), RGBColor(33, 145, 140));
        assert_eq!(colour(-3.0), colour(0.0));
    }

    #[test]
    fn a_map_is_written_and_bad_grids_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cells: Vec<_> = (0..20)
            .flat_map(|i| (0..10).map(move |j| (f64::from(i), f64::from(j), (i > j).then(|| f64::from(i + j)))))
            .collect();
        let path = dir.path().join("map.png");
        draw_grid_map(&path, "t", "x", "y", "v", &cells, (1.0, 1.0), (400, 300)).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 100);
        assert!(draw_grid_map(&path, "t", "x", "y", "v", &[], (1.0, 1.0), (400, 300)).is_err());
        assert!(draw_grid_map(&path, "t", "x", "y", "v", &cells, (0.0, 1.0), (400, 300)).is_err());
    }
}
