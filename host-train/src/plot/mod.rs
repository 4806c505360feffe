//! PNG figures: transfer arcs around the Sun, overlaid histograms, a mean line with a
//! ±1σ band.
//!
//! Each figure is drawn with `plotters` into an in-memory RGB buffer, encoded with the
//! `png` crate and written atomically ([`crate::atomic`]), so a reader never sees half a
//! figure. Curves, orbits and markers are anti-aliased and composited in floating point
//! (`raster`); axes, grid and text come from `plotters`.
//!
//! Text uses a TrueType font loaded once per process at run time: `$TRAJ_PLOT_FONT` if set,
//! else DejaVu Sans or Liberation Sans from the usual system folders. With no font found
//! (or `TRAJ_PLOT_FONT=none`) figures are still drawn, framed, without title, tick labels
//! or legend; see [`text_available`].
//!
//! | function | figure |
//! | --- | --- |
//! | [`draw_orbit_figure`] | arcs in the ecliptic plane, AU, equal scale, legend column |
//! | [`draw_histograms`] | overlaid densities on common bins |
//! | [`draw_line_with_band`] | a curve with a band (e.g. median and percentiles) against x, linear or log y |
//! | [`draw_log_log_series`] | lines with dots on log-log axes |
//! | [`draw_line_series`] | lines on linear axes (e.g. throttle and mass against time) |

mod legend;
mod map;
mod orbit;
mod panels;
mod raster;
mod stats;

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::atomic::write_atomic;

pub use map::draw_grid_map;
pub use orbit::{Highlight, Marker, Orbit, OrbitFigure, draw_orbit_figure};
pub use panels::draw_panels;
pub use plotters::style::RGBColor;
pub use stats::{Band, Series, draw_histograms, draw_line_series, draw_line_with_band, draw_log_log_series};

/// km per astronomical unit: the DRN position scale, 1.495978707e8 km.
pub const KM_PER_AU: f64 = traj_core::constants::DRN_POSITION_SCALE_KM;
/// Colour of the transfer arcs in [`draw_orbit_figure`] (a dark slate blue).
pub const ARC_COLOR: RGBColor = RGBColor(38, 70, 140);
/// The Sun's marker colour.
pub const SUN_COLOR: RGBColor = RGBColor(245, 170, 20);
/// A colour-blind-safe palette (Okabe–Ito) for callers' series.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
];

/// Largest accepted image side, pixels.
const MAX_SIDE_PX: u32 = 16_384;
/// Font family name under which the run-time font is registered.
const FAMILY: &str = "sans-serif";

/// Why a figure could not be made.
#[derive(Debug)]
#[non_exhaustive]
pub enum PlotError {
    /// Writing the PNG file failed.
    Io(io::Error),
    /// The data or size given cannot make a figure; says why.
    InvalidInput(String),
    /// `plotters` failed while drawing.
    Draw(String),
    /// PNG encoding failed.
    Encode(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Io(e) => write!(f, "writing figure: {e}"),
            PlotError::InvalidInput(why) => write!(f, "cannot plot: {why}"),
            PlotError::Draw(why) => write!(f, "drawing figure: {why}"),
            PlotError::Encode(why) => write!(f, "encoding PNG: {why}"),
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PlotError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<io::Error> for PlotError {
    fn from(e: io::Error) -> Self {
        PlotError::Io(e)
    }
}

fn draw_err(e: impl fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

fn invalid(why: impl Into<String>) -> PlotError {
    PlotError::InvalidInput(why.into())
}

// ---------------------------------------------------------------------------------------
// Fonts, sizes, rendering and encoding
// ---------------------------------------------------------------------------------------

/// Whether figures get text. Loads the font on first call; the answer is fixed for the
/// life of the process. The font's bytes are leaked (once, about 0.7 MB), as `plotters`
/// keeps a `'static` reference to them.
pub fn text_available() -> bool {
    static LOADED: OnceLock<bool> = OnceLock::new();
    *LOADED.get_or_init(load_font)
}

fn load_font() -> bool {
    let chosen = std::env::var_os("TRAJ_PLOT_FONT");
    if chosen.as_ref().is_some_and(|v| v == "none") {
        return false;
    }
    let system = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    ];
    let candidates = chosen
        .map(PathBuf::from)
        .into_iter()
        .chain(system.iter().map(PathBuf::from));
    for path in candidates {
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
            return true;
        }
    }
    false
}

/// Pixel sizes of text and lines, scaled with the image (`sqrt(w h)` = 760 px: 15 px tick
/// labels, 20 px title).
struct Theme {
    text: bool,
    title: f64,
    label: f64,
    tick: f64,
    legend: f64,
    margin: u32,
    /// Curve width, px.
    line: f64,
}

impl Theme {
    fn new((w, h): (u32, u32), text: bool) -> Self {
        let s = ((f64::from(w) * f64::from(h)).sqrt() / 760.0).clamp(0.4, 5.0);
        Theme {
            text,
            title: 20.0 * s,
            label: 17.0 * s,
            tick: 15.0 * s,
            legend: 15.0 * s,
            margin: (14.0 * s).round() as u32,
            line: (1.8 * s).max(1.0),
        }
    }

    fn font(&self, px: f64) -> TextStyle<'static> {
        TextStyle::from((FAMILY, px))
    }

    /// Room for tick labels plus an axis title. None without text: `plotters` draws tick
    /// labels in any label area, and would fail without a font.
    fn x_label_area(&self) -> u32 {
        if self.text {
            (self.tick * 1.6 + self.label * 1.8) as u32
        } else {
            0
        }
    }

    fn y_label_area(&self) -> u32 {
        if self.text {
            (self.tick * 3.6 + self.label * 1.8) as u32
        } else {
            0
        }
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Renders with `draw` on a white `size` canvas, encodes PNG, writes `path` atomically.
fn render_png<F>(path: &Path, size: (u32, u32), draw: F) -> Result<(), PlotError>
where
    F: FnOnce(&Area<'_>, &Theme) -> Result<(), PlotError>,
{
    let (w, h) = size;
    if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX {
        return Err(invalid(format!(
            "image size {w} x {h} px (each side 1..={MAX_SIDE_PX})"
        )));
    }
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root, &Theme::new(size, text_available()))?;
        root.present().map_err(draw_err)?;
    }
    write_atomic(path, &encode_png(&rgb, size)?)?;
    Ok(())
}

/// 8-bit RGB PNG of a `w * h * 3`-byte buffer.
fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, PlotError> {
    let enc_err = |e: png::EncodingError| PlotError::Encode(e.to_string());
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(enc_err)?;
    writer.write_image_data(rgb).map_err(enc_err)?;
    writer.finish().map_err(enc_err)?;
    Ok(out)
}

/// Splits off a title band at the top when there is text.
fn titled<'a>(root: &Area<'a>, theme: &Theme, title: &str) -> Result<Area<'a>, PlotError> {
    if theme.text && !title.is_empty() {
        let top = (theme.title * 0.5) as u32;
        root.margin(top, 0, 0, 0)
            .titled(title, theme.font(theme.title))
            .map_err(draw_err)
    } else {
        Ok(root.clone())
    }
}

/// Short tick label: `0`, `0.25`, `-1.5`, `2.0e8`.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".to_owned()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

/// Tick label on a log axis: `1e-12`, `1e0`, `3e-5`.
fn log_tick_label(v: f64) -> String {
    format!("{v:.0e}")
}

/// Grid, axes, ticks and axis titles in a common style; a plain frame without text.
fn style_mesh<X, Y>(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
    theme: &Theme,
    x_desc: &str,
    y_desc: &str,
    x_fmt: &dyn Fn(&f64) -> String,
    y_fmt: &dyn Fn(&f64) -> String,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let grid = RGBColor(225, 225, 225);
    let mut mesh = chart.configure_mesh();
    mesh.bold_line_style(grid.stroke_width(1))
        .light_line_style(TRANSPARENT)
        .axis_style(RGBColor(40, 40, 40).stroke_width(1))
        .set_all_tick_mark_size((theme.tick * 0.35) as u32)
        .x_labels(8)
        .y_labels(8);
    if theme.text {
        mesh.x_desc(x_desc)
            .y_desc(y_desc)
            .axis_desc_style(theme.font(theme.label))
            .label_style(theme.font(theme.tick))
            .x_label_formatter(x_fmt)
            .y_label_formatter(y_fmt);
    }
    mesh.draw().map_err(draw_err)?;
    // A full frame (plotters draws only the left and bottom axes).
    let area = chart.plotting_area().strip_coord_spec();
    let (w, h) = area.dim_in_pixel();
    let frame = [(0, 0), (w as i32 - 1, h as i32 - 1)];
    area.draw(&Rectangle::new(frame, RGBColor(40, 40, 40).stroke_width(1)))
        .map_err(draw_err)
}

/// Finite (min, max) of `values`, or `None` if none is finite.
fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

#[cfg(test)]
mod tests;
