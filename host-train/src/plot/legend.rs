//! Legends drawn by hand: framed, anti-aliased samples, label text from `plotters`.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::raster::Coverage;
use super::{Area, PlotError, Theme, draw_err};

/// What a legend row shows before its label.
pub(super) enum Sample {
    /// A line of this width, px.
    Line(f64),
    /// A disc of this radius, px, with or without a dark rim.
    Dot(f64, bool),
    /// A filled box at this opacity, with or without a solid outline.
    Patch(f64, bool),
}

/// One legend row.
pub(super) struct Entry {
    pub(super) label: String,
    pub(super) color: RGBColor,
    pub(super) sample: Sample,
}

impl Entry {
    pub(super) fn new(label: impl Into<String>, color: RGBColor, sample: Sample) -> Self {
        Entry {
            label: label.into(),
            color,
            sample,
        }
    }
}

/// Width of the legend box, px: padding, sample, gap, longest label, padding.
pub(super) fn box_width(area: &Area<'_>, theme: &Theme, entries: &[Entry]) -> Result<u32, PlotError> {
    let font = theme.font(theme.legend);
    let mut widest = 0;
    for e in entries {
        widest = widest.max(area.estimate_text_size(&e.label, &font).map_err(draw_err)?.0);
    }
    Ok(widest + (theme.legend * 3.4) as u32)
}

/// Draws the legend box in the upper right of a plotting area whose pixel ranges are `px`,
/// `py`, one margin in from its corner.
pub(super) fn draw_upper_right(
    root: &Area<'_>,
    theme: &Theme,
    entries: &[Entry],
    px: std::ops::Range<i32>,
    py: std::ops::Range<i32>,
) -> Result<(), PlotError> {
    draw(
        root,
        theme,
        entries,
        px.end - 1 - theme.margin as i32,
        py.start + theme.margin as i32,
    )
}

/// Draws the legend box with its top-right corner at absolute pixel (`right`, `top`), on a
/// white ground so that it stays legible over data. Nothing without text.
pub(super) fn draw(root: &Area<'_>, theme: &Theme, entries: &[Entry], right: i32, top: i32) -> Result<(), PlotError> {
    if !theme.text || entries.is_empty() {
        return Ok(());
    }
    let width = box_width(root, theme, entries)? as i32;
    let row = theme.legend * 1.7;
    let pad = theme.legend * 0.6;
    let left = right - width;
    let bottom = top + (2.0 * pad + row * entries.len() as f64) as i32;
    root.draw(&Rectangle::new([(left, top), (right, bottom)], WHITE.mix(0.9).filled()))
        .map_err(draw_err)?;
    root.draw(&Rectangle::new(
        [(left, top), (right, bottom)],
        RGBColor(170, 170, 170).stroke_width(1),
    ))
    .map_err(draw_err)?;

    let sample_w = theme.legend * 1.6;
    let mut cov = Coverage::new(left, top, right + 1, bottom + 1);
    let font = theme.font(theme.legend).pos(Pos::new(HPos::Left, VPos::Center));
    for (i, e) in entries.iter().enumerate() {
        let y = f64::from(top) + pad + row * (i as f64 + 0.5);
        let x = f64::from(left) + pad;
        match e.sample {
            Sample::Line(w) => cov.stroke(root, [(x, y), (x + sample_w, y)], w / 2.0, e.color)?,
            Sample::Dot(r, rim) => cov.dot(root, (x + sample_w / 2.0, y), r, e.color, rim)?,
            Sample::Patch(alpha, outline) => {
                let h = theme.legend * 0.45;
                let corners = [(x as i32, (y - h) as i32), ((x + sample_w) as i32, (y + h) as i32)];
                root.draw(&Rectangle::new(corners, e.color.mix(alpha).filled()))
                    .map_err(draw_err)?;
                if outline {
                    root.draw(&Rectangle::new(corners, e.color.stroke_width(1)))
                        .map_err(draw_err)?;
                }
            }
        }
        let at = ((x + sample_w + pad) as i32, y as i32);
        root.draw(&Text::new(e.label.as_str(), at, font.clone()))
            .map_err(draw_err)?;
    }
    Ok(())
}
