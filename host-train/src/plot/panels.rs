//! Several figures in one PNG: small multiples and side-by-side comparisons.
//!
//! Each panel is drawn by the caller with any of this module's figure functions into a
//! temporary PNG of the tile size; the tiles are then laid out row-major on a white canvas,
//! encoded once and written atomically. The temporary files live in a hidden folder beside
//! the target and are removed whatever happens.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::{MAX_SIDE_PX, PlotError, encode_png, invalid};
use crate::atomic::write_atomic;

/// Distinguishes temporary folders of one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Removes the temporary folder on every exit path.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Draws `count` panels of `tile_px` (width, height) each, `cols` per row, into one PNG at
/// `path`. `draw(i, tile_path, tile_px)` draws panel `i` (row-major) as a PNG at
/// `tile_path`, for example with [`super::draw_orbit_figure`] or [`super::draw_histograms`].
/// A last row that is not full is left white on the right.
pub fn draw_panels<F>(path: &Path, count: usize, cols: usize, tile_px: (u32, u32), mut draw: F) -> Result<(), PlotError>
where
    F: FnMut(usize, &Path, (u32, u32)) -> Result<(), PlotError>,
{
    if count == 0 || cols == 0 {
        return Err(invalid(format!(
            "{count} panels in {cols} columns (need at least 1 of each)"
        )));
    }
    let cols = cols.min(count);
    let rows = count.div_ceil(cols);
    let (tw, th) = (tile_px.0 as usize, tile_px.1 as usize);
    let (w, h) = (tw * cols, th * rows);
    if tw == 0 || th == 0 || w > MAX_SIDE_PX as usize || h > MAX_SIDE_PX as usize {
        return Err(invalid(format!(
            "{cols} x {rows} panels of {tw} x {th} px make {w} x {h} px (each side 1..={MAX_SIDE_PX})"
        )));
    }
    let name = path
        .file_name()
        .ok_or_else(|| invalid(format!("{} names no file", path.display())))?
        .to_string_lossy();
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = TempDir(parent.join(format!(".{name}.panels-{}-{n}", std::process::id())));
    std::fs::create_dir(&tmp.0)?;

    let mut canvas = vec![255u8; w * h * 3];
    for i in 0..count {
        let tile_path = tmp.0.join(format!("{i}.png"));
        // A tile is scratch, read back at once: written outside any open output group.
        crate::atomic::outside_group(|| draw(i, &tile_path, tile_px))?;
        let (iw, ih, rgb) = decode_rgb(&tile_path)?;
        if (iw as usize, ih as usize) != (tw, th) {
            return Err(invalid(format!("panel {i} is {iw} x {ih} px, not {tw} x {th}")));
        }
        let (x0, y0) = ((i % cols) * tw, (i / cols) * th);
        for row in 0..th {
            let dst = ((y0 + row) * w + x0) * 3;
            canvas[dst..dst + tw * 3].copy_from_slice(&rgb[row * tw * 3..(row + 1) * tw * 3]);
        }
    }
    write_atomic(path, &encode_png(&canvas, (w as u32, h as u32))?)?;
    Ok(())
}

/// Decodes an 8-bit RGB PNG (what [`super::encode_png`] writes).
fn decode_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), PlotError> {
    let dec_err = |e: png::DecodingError| PlotError::Encode(format!("reading panel {}: {e}", path.display()));
    let file = std::io::BufReader::new(std::fs::File::open(path)?);
    let mut reader = png::Decoder::new(file).read_info().map_err(dec_err)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| PlotError::Encode(format!("panel {} is too large", path.display())))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(dec_err)?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(PlotError::Encode(format!("panel {} is not 8-bit RGB", path.display())));
    }
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::atomic::testutil::scratch_dir;
    use crate::plot::{PALETTE, draw_histograms};

    #[test]
    fn panels_are_stitched_row_major_and_temporaries_removed() {
        let d = scratch_dir("plot-panels");
        let p = d.join("grid.png");
        let values: Vec<f64> = (0..500).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut seen = vec![];
        draw_panels(&p, 3, 2, (300, 200), |i, tile, size| {
            seen.push(i);
            let series = [("a", PALETTE[i], &values[..])];
            draw_histograms(tile, &format!("panel {i}"), "v", &series, 20, size)
        })
        .unwrap();
        assert_eq!(seen, [0, 1, 2]);
        let (w, h, rgb) = decode_rgb(&p).unwrap();
        assert_eq!((w, h), (600, 400));
        // The missing fourth panel (bottom right) is white, the others have ink.
        let ink = |x0: usize, y0: usize| {
            (y0..y0 + 200)
                .flat_map(|y| (x0..x0 + 300).map(move |x| (y * 600 + x) * 3))
                .filter(|&k| rgb[k..k + 3] != [255, 255, 255])
                .count()
        };
        assert!(ink(0, 0) > 1000 && ink(300, 0) > 1000 && ink(0, 200) > 1000);
        assert_eq!(ink(300, 200), 0);
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, [std::ffi::OsString::from("grid.png")]);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn bad_layouts_and_failing_panels_are_errors() {
        let d = scratch_dir("plot-panels-bad");
        let p = d.join("x.png");
        let ok = |_: usize, _: &Path, _: (u32, u32)| Ok(());
        assert!(draw_panels(&p, 0, 2, (10, 10), ok).is_err());
        assert!(draw_panels(&p, 2, 0, (10, 10), ok).is_err());
        assert!(draw_panels(&p, 2, 2, (20_000, 10), ok).is_err());
        let failing = |_: usize, _: &Path, _: (u32, u32)| Err(invalid("nope"));
        assert!(matches!(
            draw_panels(&p, 2, 2, (10, 10), failing),
            Err(PlotError::InvalidInput(_))
        ));
        assert!(!p.exists());
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            0,
            "temporary folder left behind"
        );
        std::fs::remove_dir_all(d).unwrap();
    }
}
