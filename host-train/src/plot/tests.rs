//! Rendering tests: every figure decodes as a PNG of the asked size, with ink on it.
use std::path::{Path, PathBuf};

use super::*;
use crate::atomic::testutil::scratch_dir;

/// Decodes a PNG file; returns (width, height, RGB bytes).
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Fraction of pixels that are not white.
fn ink(rgb: &[u8]) -> f64 {
    let n = rgb.chunks_exact(3).filter(|p| p != &[255, 255, 255]).count();
    n as f64 / (rgb.len() / 3) as f64
}

fn circle(r_au: f64, n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            (r_au * KM_PER_AU * a.cos(), r_au * KM_PER_AU * a.sin())
        })
        .collect()
}

/// `count` arcs `[count, 5, nodes]` from 1 AU towards 1.52 AU (a spiral, not Kepler).
fn synthetic_arcs(count: usize, nodes: usize) -> Vec<f64> {
    let mut v = Vec::with_capacity(count * 5 * nodes);
    for c in 0..count {
        let start = c as f64 * 0.35;
        let sweep = 2.6 + 0.6 * (c as f64 * 0.7).sin();
        let mut rows: Vec<Vec<f64>> = (0..5).map(|_| Vec::with_capacity(nodes)).collect();
        for k in 0..nodes {
            let f = k as f64 / (nodes - 1) as f64;
            let (a, r) = (start + f * sweep, (1.0 + 0.52 * f) * KM_PER_AU);
            let vals = [f * 2e7, r * a.cos(), r * a.sin(), -25.0 * a.sin(), 25.0 * a.cos()];
            for (row, val) in rows.iter_mut().zip(vals) {
                row.push(val);
            }
        }
        v.extend(rows.into_iter().flatten());
    }
    v
}

/// Earth and Mars orbits, two markers and `count` arcs.
fn example(dir: &Path, count: usize, nodes: usize, size: (u32, u32)) -> Result<PathBuf, PlotError> {
    let arcs = synthetic_arcs(count, nodes);
    let (earth, mars) = (circle(1.0, 360), circle(1.524, 360));
    let orbits = [
        ("Earth orbit", PALETTE[0], &earth[..]),
        ("Mars orbit", PALETTE[1], &mars[..]),
    ];
    let markers = [
        ("Earth at first departure", PALETTE[0], (KM_PER_AU, 0.0)),
        ("Mars at last arrival", PALETTE[1], (-0.3 * KM_PER_AU, 1.49 * KM_PER_AU)),
    ];
    let fig = OrbitFigure {
        title: "Synthetic transfer arcs",
        trajectories: &arcs,
        nodes,
        orbits: &orbits,
        markers: &markers,
        arc_alpha: (20.0 / count as f64).min(1.0),
        highlights: &[],
    };
    let p = dir.join("orbits.png");
    draw_orbit_figure(&p, &fig, size)?;
    Ok(p)
}

#[test]
fn orbit_figure_is_a_png_of_the_right_size() {
    let d = scratch_dir("plot-orbit");
    let p = example(&d, 40, 64, (480, 400)).unwrap();
    let (w, h, rgb) = decode(&p);
    assert_eq!((w, h), (480, 400));
    assert!(ink(&rgb) > 0.02, "figure is nearly blank");
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn orbit_figure_rejects_bad_input() {
    let d = scratch_dir("plot-orbit-bad");
    let p = d.join("x.png");
    let fig = |traj: &'static [f64], nodes, alpha| OrbitFigure {
        title: "",
        trajectories: traj,
        nodes,
        orbits: &[],
        markers: &[],
        arc_alpha: alpha,
        highlights: &[],
    };
    assert!(draw_orbit_figure(&p, &fig(&[0.0; 10], 1, 0.5), (100, 100)).is_err());
    assert!(draw_orbit_figure(&p, &fig(&[0.0; 11], 2, 0.5), (100, 100)).is_err());
    assert!(draw_orbit_figure(&p, &fig(&[0.0; 10], 2, f64::NAN), (100, 100)).is_err());
    assert!(draw_orbit_figure(&p, &fig(&[0.0; 10], 2, 0.5), (0, 100)).is_err());
    // NaN-ridden and empty data still draw.
    assert!(draw_orbit_figure(&p, &fig(&[f64::NAN; 10], 2, 0.5), (100, 100)).is_ok());
    assert!(draw_orbit_figure(&p, &fig(&[], 2, 0.5), (100, 100)).is_ok());
    let e = draw_orbit_figure(&d.join("missing/x.png"), &fig(&[], 2, 0.5), (100, 100));
    assert!(matches!(e, Err(PlotError::Io(_))));
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn histograms_render() {
    let d = scratch_dir("plot-hist");
    let a: Vec<f64> = (0..2000).map(|i| ((i as f64) * 0.618).fract() * 2.0 - 1.0).collect();
    let b: Vec<f64> = (0..1500)
        .map(|i| ((i as f64 * 0.37).sin() * 0.6) + 0.2)
        .chain([f64::NAN])
        .collect();
    let p = d.join("h.png");
    let series = [("dataset", PALETTE[0], &a[..]), ("generated", PALETTE[1], &b[..])];
    draw_histograms(&p, "x at node 32", "x (scaled)", &series, 40, (500, 360)).unwrap();
    let (w, h, rgb) = decode(&p);
    assert_eq!((w, h), (500, 360));
    assert!(ink(&rgb) > 0.05);
    // Degenerate and bad input.
    let c = [3.0; 5];
    draw_histograms(&p, "", "", &[("const", PALETTE[2], &c[..])], 10, (200, 150)).unwrap();
    assert!(draw_histograms(&p, "", "", &[("nan", PALETTE[2], &[f64::NAN][..])], 10, (200, 150)).is_err());
    assert!(draw_histograms(&p, "", "", &series, 0, (200, 150)).is_err());
    assert!(draw_histograms(&p, "", "", &[], 10, (200, 150)).is_err());
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn line_with_band_renders_linear_and_log() {
    let d = scratch_dir("plot-band");
    let x: Vec<f64> = (0..63).map(f64::from).collect();
    let mean: Vec<f64> = x.iter().map(|v| 1e-6 * (1.0 + (v * 0.2).sin().abs() * 30.0)).collect();
    let low: Vec<f64> = mean.iter().map(|m| m * -0.3).collect(); // lower edge < 0: clipped
    let high: Vec<f64> = mean.iter().map(|m| m * 2.3).collect();
    for log_y in [false, true] {
        let p = d.join(format!("band-{log_y}.png"));
        draw_line_with_band(
            &p,
            "DRN defect per segment",
            "segment",
            "defect",
            &x,
            &Band {
                center: &mean,
                low: &low,
                high: &high,
                center_label: "median",
                band_label: "10th-90th percentile",
            },
            log_y,
            (520, 340),
        )
        .unwrap();
        let (w, h, rgb) = decode(&p);
        assert_eq!((w, h), (520, 340));
        assert!(ink(&rgb) > 0.03);
    }
    let p = d.join("bad.png");
    assert!(
        draw_line_with_band(
            &p,
            "",
            "",
            "",
            &x,
            &Band {
                center: &mean[..3],
                low: &low,
                high: &high,
                center_label: "median",
                band_label: "10th-90th percentile"
            },
            false,
            (200, 100)
        )
        .is_err()
    );
    assert!(
        draw_line_with_band(
            &p,
            "",
            "",
            "",
            &[1.0],
            &Band {
                center: &[-1.0],
                low: &[-1.0],
                high: &[-1.0],
                center_label: "median",
                band_label: "10th-90th percentile"
            },
            true,
            (200, 100)
        )
        .is_err()
    );
    draw_line_with_band(
        &p,
        "",
        "",
        "",
        &[1.0],
        &Band {
            center: &[2.0],
            low: &[2.0],
            high: &[2.0],
            center_label: "median",
            band_label: "10th-90th percentile",
        },
        false,
        (200, 100),
    )
    .unwrap();
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn tick_labels_are_short() {
    assert_eq!(tick_label(0.0), "0");
    assert_eq!(tick_label(1.5), "1.5");
    assert_eq!(tick_label(-0.25), "-0.25");
    assert_eq!(tick_label(2.0e8), "2.0e8");
    assert_eq!(tick_label(1e-5), "1.0e-5");
}

/// Child half of [`figures_draw_without_a_font`]: only acts in the spawned process.
#[test]
fn no_font_child() {
    let Some(dir) = std::env::var_os("TRAJ_PLOT_TEST_DIR") else {
        return;
    };
    assert!(!text_available());
    let dir = PathBuf::from(dir);
    let p = example(&dir, 10, 16, (300, 300)).unwrap();
    assert_eq!(decode(&p).0, 300);
    let v = [1.0, 2.0, 2.5];
    draw_histograms(
        &dir.join("h.png"),
        "t",
        "x",
        &[("a", PALETTE[0], &v[..])],
        5,
        (200, 150),
    )
    .unwrap();
    draw_line_with_band(
        &dir.join("b.png"),
        "t",
        "x",
        "y",
        &v,
        &Band {
            center: &v,
            low: &v,
            high: &v,
            center_label: "median",
            band_label: "10th-90th percentile",
        },
        true,
        (200, 150),
    )
    .unwrap();
}

/// With `TRAJ_PLOT_FONT=none` (as when no font is installed) figures are still drawn.
#[test]
fn figures_draw_without_a_font() {
    let d = scratch_dir("plot-nofont");
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "plot::tests::no_font_child", "--test-threads=1"])
        .env("TRAJ_PLOT_FONT", "none")
        .env("TRAJ_PLOT_TEST_DIR", &d)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && log.contains("1 passed"), "child failed:\n{log}");
    assert!(d.join("orbits.png").exists() && d.join("h.png").exists() && d.join("b.png").exists());
    std::fs::remove_dir_all(d).unwrap();
}

/// Renders example figures to `/tmp/{orbit,hist,band}_example.png` for a look by eye:
/// `cargo test -p traj-host --lib plot::tests::example_figures -- --ignored`.
#[test]
#[ignore = "writes /tmp/*_example.png"]
fn example_figures() {
    let p = example(Path::new("/tmp"), 3000, 64, (1200, 900)).unwrap();
    std::fs::rename(p, "/tmp/orbit_example.png").unwrap();

    let gauss = |seed: u64, n: usize, mu: f64, sd: f64| -> Vec<f64> {
        let mut s = seed;
        let mut u = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| mu + sd * (-2.0 * u().max(1e-300).ln()).sqrt() * (std::f64::consts::TAU * u()).cos())
            .collect()
    };
    let (a, b) = (gauss(1, 20_000, 0.45, 0.12), gauss(2, 1000, 0.5, 0.15));
    let series = [
        ("dataset (26,019)", PALETTE[0], &a[..]),
        ("generated (1,000)", PALETTE[1], &b[..]),
    ];
    draw_histograms(
        Path::new("/tmp/hist_example.png"),
        "x at the middle node",
        "x (scaled to [0, 1])",
        &series,
        50,
        (900, 600),
    )
    .unwrap();

    let x: Vec<f64> = (1..64).map(f64::from).collect();
    let mean: Vec<f64> = x
        .iter()
        .map(|v| 2e-4 * (-(v - 32.0).powi(2) / 300.0).exp() + 1e-6)
        .collect();
    let low: Vec<f64> = mean.iter().map(|m| m * 0.2).collect();
    let high: Vec<f64> = mean.iter().map(|m| m * 1.8).collect();
    draw_line_with_band(
        Path::new("/tmp/band_example.png"),
        "Dynamics defect per segment (1,000 samples)",
        "segment",
        "scaled defect",
        &x,
        &Band {
            center: &mean,
            low: &low,
            high: &high,
            center_label: "median",
            band_label: "10th-90th percentile",
        },
        true,
        (900, 600),
    )
    .unwrap();
}
