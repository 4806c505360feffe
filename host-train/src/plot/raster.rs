//! Anti-aliased strokes composited in floating point, and the data-to-pixel map they use.
//!
//! `plotters`' bitmap backend draws lines without anti-aliasing and blends every line into
//! 8-bit pixels, so thousands of arcs at alpha 0.01 round away to nothing. Strokes here are
//! rasterised by distance to each segment (a one-pixel linear edge), accumulated as `f32`
//! transmittance, and laid over the image once.

use std::ops::Range;

use plotters::prelude::*;

use super::{Area, PlotError, draw_err};

/// Maps data coordinates to continuous absolute pixel coordinates, matching `plotters`:
/// a value that `plotters` puts in pixel `n` lands in `[n, n + 1)`, so pixel centres are at
/// `n + 0.5`.
#[derive(Clone, Copy, Debug)]
pub(super) struct PixelMap {
    x: AxisMap,
    y: AxisMap,
}

#[derive(Clone, Copy, Debug)]
struct AxisMap {
    lo: f64,
    hi: f64,
    p_lo: f64,
    p_hi: f64,
    log: bool,
}

impl AxisMap {
    fn map(&self, v: f64) -> f64 {
        let f = |v: f64| if self.log { v.ln() } else { v };
        let t = (f(v) - f(self.lo)) / (f(self.hi) - f(self.lo));
        self.p_lo + t * (self.p_hi - self.p_lo) + 0.5
    }
}

impl PixelMap {
    /// For a chart whose plotting area spans `px` x `py` (absolute pixels, as from
    /// `get_pixel_range`) and shows `x` x `y` in data units; `log_y` for a log y axis.
    pub(super) fn new(px: Range<i32>, py: Range<i32>, x: (f64, f64), y: (f64, f64), log_y: bool) -> Self {
        PixelMap {
            x: AxisMap {
                lo: x.0,
                hi: x.1,
                p_lo: f64::from(px.start),
                p_hi: f64::from(px.end - 1),
                log: false,
            },
            y: AxisMap {
                lo: y.0,
                hi: y.1,
                p_lo: f64::from(py.end - 1),
                p_hi: f64::from(py.start),
                log: log_y,
            },
        }
    }

    pub(super) fn map(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (self.x.map(x), self.y.map(y))
    }
}

/// Coverage of a pixel window by strokes, composited in `f32`.
///
/// A stroke (one arc, one orbit) marks each pixel with its coverage in [0, 1], the maximum
/// over its segments so that joints are not counted twice; [`Coverage::end_stroke`] folds
/// it into the window's transmittance, `T *= 1 - alpha * coverage`; [`Coverage::paint`]
/// lays a colour over the image with opacity `1 - T`.
pub(super) struct Coverage {
    x0: i32,
    y0: i32,
    w: usize,
    h: usize,
    /// Transmittance of the strokes ended so far, row-major.
    trans: Vec<f32>,
    /// Coverage of the stroke in progress.
    cur: Vec<f32>,
    /// Indices the stroke in progress has touched.
    touched: Vec<usize>,
    /// Indices whose transmittance is below 1.
    painted: Vec<usize>,
}

impl Coverage {
    /// A window of absolute pixels `[x0, x1) x [y0, y1)`.
    pub(super) fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> Self {
        let w = usize::try_from(x1 - x0).unwrap_or(0);
        let h = usize::try_from(y1 - y0).unwrap_or(0);
        Coverage {
            x0,
            y0,
            w,
            h,
            trans: vec![1.0; w * h],
            cur: vec![0.0; w * h],
            touched: Vec::new(),
            painted: Vec::new(),
        }
    }

    /// Forgets everything drawn (cheap: only touched pixels are reset).
    pub(super) fn clear(&mut self) {
        for &i in &self.painted {
            self.trans[i] = 1.0;
        }
        for &i in &self.touched {
            self.cur[i] = 0.0;
        }
        self.painted.clear();
        self.touched.clear();
    }

    /// Marks pixels within `half_width` px of the segment `a`-`b` (absolute pixel
    /// coordinates), row by row over the segment's own span, so the cost grows with its
    /// length times its width, not its bounding box. Non-finite ends are skipped.
    pub(super) fn segment(&mut self, a: (f64, f64), b: (f64, f64), half_width: f64) {
        if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
            return;
        }
        let reach = half_width + 1.0;
        let (wx0, wy0) = (f64::from(self.x0), f64::from(self.y0));
        let (wx1, wy1) = (wx0 + self.w as f64, wy0 + self.h as f64);
        let lo_y = (a.1.min(b.1) - reach).floor().max(wy0);
        let hi_y = (a.1.max(b.1) + reach).ceil().min(wy1);
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        let mut py = lo_y;
        while py < hi_y {
            let cy = py + 0.5;
            // Part of the segment within `reach` of this row, then its x extent.
            let (t0, t1) = if dy.abs() > 1e-12 {
                let (u, v) = ((cy - reach - a.1) / dy, (cy + reach - a.1) / dy);
                (u.min(v).max(0.0), u.max(v).min(1.0))
            } else {
                (0.0, 1.0)
            };
            let (xa, xb) = (a.0 + t0 * dx, a.0 + t1 * dx);
            let lo_x = (xa.min(xb) - reach).floor().max(wx0);
            let hi_x = (xa.max(xb) + reach).ceil().min(wx1);
            let mut px = lo_x;
            while px < hi_x {
                let cx = px + 0.5;
                let t = if len2 > 0.0 {
                    (((cx - a.0) * dx + (cy - a.1) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (cx - a.0 - t * dx, cy - a.1 - t * dy);
                let c = (half_width + 0.5 - (ex * ex + ey * ey).sqrt()).clamp(0.0, 1.0);
                self.mark(px as i32, py as i32, c as f32);
                px += 1.0;
            }
            py += 1.0;
        }
    }

    /// Marks a polyline through `pts` (absolute pixel coordinates).
    pub(super) fn polyline(&mut self, pts: impl IntoIterator<Item = (f64, f64)>, half_width: f64) {
        let mut prev: Option<(f64, f64)> = None;
        for p in pts {
            if let Some(q) = prev {
                self.segment(q, p, half_width);
            }
            prev = Some(p);
        }
    }

    /// Marks a filled disc of radius `r` px centred at `c`.
    pub(super) fn disc(&mut self, c: (f64, f64), r: f64) {
        self.segment(c, c, r);
    }

    fn mark(&mut self, px: i32, py: i32, c: f32) {
        if c <= 0.0 {
            return;
        }
        let (Ok(col), Ok(row)) = (usize::try_from(px - self.x0), usize::try_from(py - self.y0)) else {
            return;
        };
        if col >= self.w || row >= self.h {
            return;
        }
        let i = row * self.w + col;
        let slot = &mut self.cur[i];
        if *slot == 0.0 {
            self.touched.push(i);
        }
        *slot = slot.max(c);
    }

    /// Folds the stroke in progress into the transmittance with opacity `alpha`.
    pub(super) fn end_stroke(&mut self, alpha: f32) {
        for &i in &self.touched {
            if self.trans[i] == 1.0 {
                self.painted.push(i);
            }
            self.trans[i] *= 1.0 - alpha * self.cur[i];
            self.cur[i] = 0.0;
        }
        self.touched.clear();
    }

    /// Lays `color` over the image with opacity `1 - T` wherever something was drawn.
    pub(super) fn paint(&self, root: &Area<'_>, color: RGBColor) -> Result<(), PlotError> {
        for &i in &self.painted {
            let t = self.trans[i];
            if t < 0.998 {
                let (x, y) = ((i % self.w) as i32 + self.x0, (i / self.w) as i32 + self.y0);
                root.draw_pixel((x, y), &color.mix(f64::from(1.0 - t)))
                    .map_err(draw_err)?;
            }
        }
        Ok(())
    }

    /// One opaque polyline in `color`, drawn at once.
    pub(super) fn stroke(
        &mut self,
        root: &Area<'_>,
        pts: impl IntoIterator<Item = (f64, f64)>,
        half_width: f64,
        color: RGBColor,
    ) -> Result<(), PlotError> {
        self.clear();
        self.polyline(pts, half_width);
        self.end_stroke(1.0);
        self.paint(root, color)
    }

    /// A filled disc, optionally with a thin dark rim, drawn at once.
    pub(super) fn dot(
        &mut self,
        root: &Area<'_>,
        c: (f64, f64),
        r: f64,
        color: RGBColor,
        rim: bool,
    ) -> Result<(), PlotError> {
        if rim {
            self.clear();
            self.disc(c, r + 1.0);
            self.end_stroke(1.0);
            self.paint(root, RGBColor(30, 30, 30))?;
        }
        self.clear();
        self.disc(c, r);
        self.end_stroke(1.0);
        self.paint(root, color)
    }

    #[cfg(test)]
    fn transmittance(&self, x: i32, y: i32) -> f32 {
        self.trans[(y - self.y0) as usize * self.w + (x - self.x0) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizontal_line_covers_its_rows_only() {
        let mut c = Coverage::new(0, 0, 20, 10);
        c.polyline([(2.0, 5.0), (18.0, 5.0)], 0.5);
        c.end_stroke(1.0);
        // Rows 4 and 5 have centres 0.5 px from the line: half covered each.
        assert!((c.transmittance(10, 4) - 0.5).abs() < 1e-6);
        assert!((c.transmittance(10, 5) - 0.5).abs() < 1e-6);
        assert_eq!(c.transmittance(10, 2), 1.0);
        assert_eq!(c.transmittance(0, 5), 1.0);
    }

    #[test]
    fn strokes_compose_as_over() {
        let mut c = Coverage::new(0, 0, 8, 8);
        for _ in 0..100 {
            // Two segments meeting at a joint: counted once per stroke.
            c.polyline([(0.0, 4.0), (4.0, 4.0), (8.0, 4.0)], 1.0);
            c.end_stroke(0.01);
        }
        let want = 0.99f32.powi(100);
        assert!((c.transmittance(4, 4) - want).abs() < 1e-4, "{}", c.transmittance(4, 4));
    }

    #[test]
    fn off_window_and_nan_segments_are_ignored() {
        let mut c = Coverage::new(10, 10, 20, 20);
        c.segment((-1e300, 0.0), (f64::NAN, 5.0), 1.0);
        c.segment((100.0, 100.0), (200.0, 200.0), 1.0);
        c.segment((f64::INFINITY, 15.0), (15.0, 15.0), 1.0);
        c.end_stroke(1.0);
        assert!(c.painted.is_empty());
    }

    #[test]
    fn long_diagonal_costs_its_length() {
        let mut c = Coverage::new(0, 0, 2000, 2000);
        c.segment((0.0, 0.0), (2000.0, 2000.0), 0.6);
        // About 2000 * sqrt(2) * 2.2 px of capsule, not 4 million.
        assert!(c.touched.len() < 12_000, "{}", c.touched.len());
        assert!(c.touched.len() > 4_000, "{}", c.touched.len());
    }

    #[test]
    fn pixel_map_matches_plotters_corners() {
        let m = PixelMap::new(100..201, 50..151, (0.0, 1.0), (0.0, 1.0), false);
        assert_eq!(m.map((0.0, 0.0)), (100.5, 150.5));
        assert_eq!(m.map((1.0, 1.0)), (200.5, 50.5));
        let l = PixelMap::new(0..11, 0..11, (0.0, 1.0), (1e-6, 1e-4), true);
        assert!((l.map((0.0, 1e-5)).1 - 5.5).abs() < 1e-9);
    }
}
