//! The evaluation's figures, in the style of the paper's (built on [`crate::plot`]):
//!
//! | file | what |
//! | --- | --- |
//! | `dataset_vs_generated.png` | held-out dataset transfers beside generated ones, same count, two orbit panels |
//! | `xy_histograms.png` | x and y pooled over nodes, held-out vs generated, two panels |
//! | `coverage.png` | times of flight and inferred departures, held-out vs generated, two panels |
//! | `defect_per_segment.png` | scaled defect per segment, median and 10th-90th percentile over samples, log y |
//! | `snapshots.png` | one sample through the denoising (only with snapshots), small multiples |

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use traj_core::ephemeris::Body;

use super::{EARTH, FigureError, MARS, orbit_polyline, planet_point};
use crate::evaluate::{Evaluation, Reference, pick, pooled_row};
use crate::plot::{self, KM_PER_AU, OrbitFigure, PALETTE, PlotError, RGBColor};

/// Series colours: dataset, generated.
const DATASET: RGBColor = PALETTE[0];
const GENERATED: RGBColor = PALETTE[1];
/// At most this many snapshots are drawn (evenly spaced, first and last kept).
pub const MAX_SNAPSHOT_PANELS: usize = 12;

/// What to draw.
#[derive(Clone, Debug)]
pub struct FigureOptions {
    /// Transfers per orbit panel (the paper: 1,000).
    pub transfers: usize,
    /// Seed of the choice of transfers.
    pub seed: u64,
    /// The model and sampler the samples came from, put at the front of every title (e.g.
    /// "ncsnv2-ngf8-n64, annealed Langevin"); `None`: no prefix.
    pub model: Option<String>,
    /// One label per snapshot (e.g. "after sigma = 0.0123"), as `traj sample` writes them
    /// beside the snapshots; empty: "snapshot k of S".
    pub snapshot_labels: Vec<String>,
}

impl Default for FigureOptions {
    fn default() -> Self {
        FigureOptions {
            transfers: 1000,
            seed: 2019,
            model: None,
            snapshot_labels: Vec::new(),
        }
    }
}

/// `count` evenly spaced indices of `0..len`, first and last included.
fn evenly(len: usize, count: usize) -> Vec<usize> {
    if len <= count {
        return (0..len).collect();
    }
    let mut v: Vec<usize> = (0..count)
        .map(|k| (k as f64 * (len - 1) as f64 / (count - 1) as f64).round() as usize)
        .collect();
    v.dedup();
    v
}

/// Arc opacity for `count` overlaid transfers (0.05 for the paper's 1,000).
fn arc_alpha(count: usize) -> f64 {
    (50.0 / count.max(1) as f64).clamp(0.02, 1.0)
}

/// Draws every figure into `out` and returns name -> path. `samples` = `[B, 5, n]`;
/// `snapshots` = `[S, 5, n]` of one sample through the denoising, if given.
pub fn draw_all(
    out: &Path,
    samples: &[f64],
    reference: &Reference,
    eval: &Evaluation,
    snapshots: Option<&[f64]>,
    opts: &FigureOptions,
) -> Result<BTreeMap<&'static str, PathBuf>, FigureError> {
    let n = reference.nodes;
    let per = 5 * n;
    let title_prefix = opts.model.as_ref().map_or(String::new(), |m| format!("{m}: "));
    let mut made = BTreeMap::new();
    let (dep0, dep1) = reference.departure_window();
    let earth = orbit_polyline(Body::Earth, dep0)?;
    let mars = orbit_polyline(Body::Mars, dep0)?;
    let orbits = [
        ("Earth orbit", EARTH, earth.as_slice()),
        ("Mars orbit", MARS, mars.as_slice()),
    ];

    // 1. Dataset (held-out) transfers beside generated ones.
    let path = out.join("dataset_vs_generated.png");
    let count = samples.len() / per;
    let shown = opts.transfers.min(count).min(reference.test.len()).max(1);
    let generated: Vec<f64> = pick(count, shown, opts.seed)
        .iter()
        .flat_map(|&i| samples[i * per..(i + 1) * per].iter().copied())
        .collect();
    let data: Vec<f64> = pick(reference.test.len(), shown, opts.seed)
        .iter()
        .flat_map(|&k| reference.trajectory(reference.test[k]).iter().copied())
        .collect();
    let max_tof = reference.tof_grid_days.iter().copied().fold(0.0, f64::max);
    let markers = [
        ("Earth at first departure", EARTH, planet_point(Body::Earth, dep0)?),
        ("Mars at last arrival", MARS, planet_point(Body::Mars, dep1 + max_tof)?),
    ];
    let d_title = format!("Dataset: {} held-out transfers ({n} nodes)", data.len() / per);
    let g_title = format!("{title_prefix}{} of {} samples", generated.len() / per, count);
    let panels = [
        (d_title.as_str(), data.as_slice()),
        (g_title.as_str(), generated.as_slice()),
    ];
    plot::draw_panels(&path, 2, 2, (1150, 950), |i, tile, size| {
        let fig = OrbitFigure {
            title: panels[i].0,
            trajectories: panels[i].1,
            nodes: n,
            orbits: &orbits,
            markers: &markers,
            arc_alpha: arc_alpha(shown),
            highlights: &[],
        };
        plot::draw_orbit_figure(tile, &fig, size)
    })
    .map_err(FigureError::draw(&path))?;
    made.insert("dataset_vs_generated", path);

    // 2. x and y histograms, held-out vs generated, in AU.
    let path = out.join("xy_histograms.png");
    let held = reference.held_out();
    let au_row = |d: &[f64], row: usize| -> Vec<f64> { pooled_row(d, n, row).map(|v| v / KM_PER_AU).collect() };
    let rows = [(1usize, "x"), (2, "y")];
    let series: Vec<(Vec<f64>, Vec<f64>)> = rows
        .iter()
        .map(|&(r, _)| (au_row(&held, r), au_row(samples, r)))
        .collect();
    let d_label = format!("dataset, held-out ({})", reference.test.len());
    // The generated series' legend names the model where the caller gave it (these tiles
    // are too narrow for the prefix in their titles).
    let g_label = match &opts.model {
        Some(m) => format!("{m} ({count})"),
        None => format!("generated ({count})"),
    };
    plot::draw_panels(&path, 2, 2, (950, 620), |i, tile, size| {
        let (name, (h, g)) = (rows[i].1, &series[i]);
        let w = eval.wasserstein.rows[if i == 0 { "x_km" } else { "y_km" }].scaled;
        let title = format!(
            "{name}, all nodes pooled (W1 / range {})",
            w.map_or("-".into(), |w| format!("{w:.2e}"))
        );
        let s = [
            (d_label.as_str(), DATASET, h.as_slice()),
            (g_label.as_str(), GENERATED, g.as_slice()),
        ];
        plot::draw_histograms(tile, &title, &format!("{name} (AU)"), &s, 60, size)
    })
    .map_err(FigureError::draw(&path))?;
    made.insert("xy_histograms", path);

    // 3. Coverage: times of flight and departures.
    let path = out.join("coverage.png");
    let cov = &eval.coverage;
    let tof_gen: Vec<f64> = eval.per_sample.iter().filter_map(|m| m.tof_days).collect();
    let dep_gen: Vec<f64> = eval
        .per_sample
        .iter()
        .filter_map(|m| m.field("departure_mjd2000"))
        .map(|d| d - dep0)
        .collect();
    // The dataset's values are grid points; spread each evenly over its bin (the bin that
    // coverage counts), so that histogram bins not aligned with the grid do not alias.
    let spread = |v: f64, i: usize, step: f64| v + ((i as f64 * 0.618_033_988_749_895).fract() - 0.5) * step;
    let (tof_step, dep_step) = (cov.tof.grid_step_days, cov.departure.grid_step_days);
    let tof_held: Vec<f64> = reference
        .test
        .iter()
        .enumerate()
        .map(|(k, &i)| spread(reference.tof_days[i], k, tof_step))
        .collect();
    let dep_held: Vec<f64> = reference
        .test
        .iter()
        .enumerate()
        .map(|(k, &i)| spread(reference.departure_mjd2000[i] - dep0, k, dep_step))
        .collect();
    let spread_label = format!("dataset, held-out ({}), spread over bins", reference.test.len());
    let date0 = traj_core::time::CalendarDate::from_mjd2000(dep0)
        .map(|d| d.to_string())
        .unwrap_or_else(|_| format!("MJD2000 {dep0}"));
    let date0 = date0.split(['T', ' ']).next().unwrap_or("").to_string();
    plot::draw_panels(&path, 2, 2, (950, 620), |i, tile, size| {
        let (title, label, h, g, bins) = if i == 0 {
            let c = &cov.tof.coverage;
            (
                format!(
                    "Time of flight: {} of {} {}-day bins covered",
                    c.covered, c.bins, tof_step
                ),
                "time of flight (days)".to_string(),
                &tof_held,
                &tof_gen,
                c.bins.div_ceil(2).max(1),
            )
        } else {
            let c = &cov.departure.coverage;
            (
                format!("Departure: {} of {} days covered", c.covered, c.bins),
                format!("departure (days after {date0})"),
                &dep_held,
                &dep_gen,
                c.bins.div_ceil(6).max(1),
            )
        };
        let s = [
            (spread_label.as_str(), DATASET, h.as_slice()),
            (g_label.as_str(), GENERATED, g.as_slice()),
        ];
        plot::draw_histograms(tile, &title, &label, &s, bins, size)
    })
    .map_err(FigureError::draw(&path))?;
    made.insert("coverage", path);

    // 4. Defect per segment.
    let path = out.join("defect_per_segment.png");
    let d = &eval.defect_per_segment;
    let x: Vec<f64> = (0..d.segments).map(|i| i as f64).collect();
    let title = format!("{}scaled defect per segment, {} samples", title_prefix, d.samples);
    let band = plot::Band {
        center: &d.median,
        low: &d.p10,
        high: &d.p90,
        center_label: "median",
        band_label: "10th-90th percentile",
    };
    match plot::draw_line_with_band(
        &path,
        &title,
        "segment (node i to i + 1)",
        "scaled defect norm",
        &x,
        &band,
        true,
        (1300, 700),
    ) {
        Ok(()) => {
            made.insert("defect_per_segment", path);
        }
        // All defects zero or none computed: nothing to draw on a log axis; say so in the
        // report by leaving the figure out rather than failing the evaluation.
        Err(PlotError::InvalidInput(_)) => {}
        Err(e) => return Err(FigureError::draw(&path)(e)),
    }

    // 5. Denoising snapshots of one sample.
    if let Some(snap) = snapshots {
        let path = out.join("snapshots.png");
        let s = snap.len() / per;
        let chosen = evenly(s, MAX_SNAPSHOT_PANELS);
        let cols = chosen.len().min(4);
        let titles: Vec<String> = chosen
            .iter()
            .map(|&k| match opts.snapshot_labels.get(k) {
                Some(label) if opts.snapshot_labels.len() == s => format!("{title_prefix}{label}"),
                _ => format!("{title_prefix}snapshot {} of {s}", k + 1),
            })
            .collect();
        plot::draw_panels(&path, chosen.len(), cols, (620, 520), |i, tile, size| {
            let k = chosen[i];
            let fig = OrbitFigure {
                title: &titles[i],
                trajectories: &snap[k * per..(k + 1) * per],
                nodes: n,
                orbits: &orbits,
                markers: &[],
                arc_alpha: 1.0,
                highlights: &[],
            };
            plot::draw_orbit_figure(tile, &fig, size)
        })
        .map_err(FigureError::draw(&path))?;
        made.insert("snapshots", path);
    }
    Ok(made)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_are_distinct_and_seeded() {
        let p = pick(100, 10, 7);
        let mut q = p.clone();
        q.sort_unstable();
        q.dedup();
        assert_eq!(q.len(), 10);
        assert_eq!(p, pick(100, 10, 7));
        assert_eq!(pick(5, 10, 7), [0, 1, 2, 3, 4]);
        assert_eq!(evenly(5, 12), [0, 1, 2, 3, 4]);
        assert_eq!(evenly(261, 12).len(), 12);
        assert_eq!(evenly(261, 12)[11], 260);
        assert_eq!(evenly(261, 12)[0], 0);
    }
}
