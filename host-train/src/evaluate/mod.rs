//! Evaluation of generated transfers against two-body dynamics and the dataset
//! (`traj evaluate`; the paper's metrics and figures).
//!
//! For samples `[B, 5, n]` in the dataset's units (t s, x y km, vx vy km/s):
//! - per sample, summarised by mean and std: DRN and EDRN, Lambert dv1 and dv2 (m/s and
//!   scaled by 30 km/s), endpoint misses (Earth at the inferred departure, Mars at
//!   departure + TOF), time of flight; failures are counted and kept, not fatal
//!   ([`metrics`]);
//! - coverage of the dataset's grid of times of flight (bins one grid step wide centred on
//!   120, 122, ..., 270 d) and departure days (1-day bins), with the 1-D Wasserstein
//!   distance of both to the held-out transfers ([`coverage`]);
//! - a distribution distance per row to the held-out 10 %: the 1-D Wasserstein-1 distance
//!   between the row's values pooled over all nodes, physical and divided by the row's
//!   dataset range ([`distance`]);
//! - the scaled defect `|[dx/AU, dy/AU, dvx/30, dvy/30]|` per segment: mean and std over
//!   samples, and the defects' coherence (whether they add up along the arc,
//!   [`metrics::SegmentDefects::coherence`]);
//! - the paper-style figures ([`crate::figures::evaluation`]).
//!
//! Coverage and distances come with a **baseline**: the same statistic for as many random
//! training transfers as there are samples, i.e. what a model that draws exactly from the
//! data distribution would score at this sample size (1,000 samples cannot cover all 366
//! departure days, and two finite sets are never at distance 0).

pub mod coverage;
pub mod distance;
pub mod metrics;
pub mod reference;

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::{Value, json};
use traj_core::metrics::Propagator;

use crate::dataset::ROW_NAMES;
use crate::stats::Summary;
use coverage::{GridCoverage, grid_coverage, grid_step};
use distance::wasserstein1;
use metrics::{FIELDS, MetricOptions, TrajectoryMetrics, all_metrics};
pub use reference::Reference;

/// The paper's bar for 64-node samples (Presser et al., ngf 32, 1,301 score evaluations per
/// sample, 1,000 samples): the means a model must reach or beat, dimensionless.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperBar {
    /// Mean DRN.
    pub mean_drn: f64,
    /// Mean scaled Lambert dv at departure.
    pub dv1_scaled: f64,
    /// Mean scaled Lambert dv at arrival.
    pub dv2_scaled: f64,
}

/// The paper's bar: mean DRN 2.83e-3, scaled dv1 / dv2 3.69e-3 / 3.02e-3.
pub const PAPER_BAR: PaperBar = PaperBar {
    mean_drn: 2.83e-3,
    dv1_scaled: 3.69e-3,
    dv2_scaled: 3.02e-3,
};

impl PaperBar {
    /// Whether means (DRN, scaled dv1, scaled dv2) reach the bar (each at most the bar's).
    pub fn met_by(&self, mean_drn: f64, dv1_scaled: f64, dv2_scaled: f64) -> bool {
        mean_drn <= self.mean_drn && dv1_scaled <= self.dv1_scaled && dv2_scaled <= self.dv2_scaled
    }
}

/// Units of the rows t, x, y, vx, vy.
pub const ROW_UNITS: [&str; 5] = ["s", "km", "km", "km/s", "km/s"];

/// At most this many failures are quoted in the report.
const MAX_FAILURE_EXAMPLES: usize = 10;

/// Samples that could not be evaluated, per metric.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Failures {
    /// DRN failed (non-finite values, or propagation failed).
    pub drn: usize,
    /// EDRN failed.
    pub edrn: usize,
    /// No zero-revolution prograde Lambert arc for the endpoints.
    pub lambert: usize,
    /// The endpoint search failed (for example a non-finite time of flight).
    pub endpoints: usize,
    /// The per-segment defects failed.
    pub defects: usize,
    /// Samples with at least one failure.
    pub any: usize,
}

/// One quoted failure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailureExample {
    /// Sample index.
    pub index: usize,
    /// Which metric.
    pub metric: &'static str,
    /// Why.
    pub error: String,
}

/// Coverage of one axis of the dataset's grid, with the distance to the held-out set.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxisCoverage {
    /// Grid spacing, days (the bin width).
    pub grid_step_days: f64,
    /// First and last grid point (TOF in days, departures in MJD2000 days).
    pub grid_span: (f64, f64),
    /// Bins, covered bins, values outside every bin.
    #[serde(flatten)]
    pub coverage: GridCoverage,
    /// Wasserstein-1 distance between the samples' values and the held-out transfers',
    /// days (null without values).
    pub wasserstein_days: Option<f64>,
    /// `fraction` for the baseline transfers (null without a training split).
    pub baseline_fraction: Option<f64>,
    /// `wasserstein_days` for the baseline transfers.
    pub baseline_wasserstein_days: Option<f64>,
}

/// Coverage of times of flight and departure dates.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Coverage {
    /// Times of flight: last t minus first t, days.
    pub tof: AxisCoverage,
    /// Departures inferred by the endpoint search, MJD2000 days.
    pub departure: AxisCoverage,
}

/// The distance of one row's pooled values to the held-out set's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowDistance {
    /// Unit of `physical`.
    pub unit: &'static str,
    /// Wasserstein-1 distance in the row's unit (null if no finite value).
    pub physical: Option<f64>,
    /// The row's dataset range (min, max).
    pub range: (f64, f64),
    /// `physical / (max - min)`.
    pub scaled: Option<f64>,
    /// Non-finite sample values left out.
    pub nonfinite: usize,
    /// `physical` for the baseline transfers (null without a training split).
    pub baseline_physical: Option<f64>,
    /// `scaled` for the baseline transfers.
    pub baseline_scaled: Option<f64>,
}

/// Distribution distances per row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Distances {
    /// What the samples are compared with.
    pub reference: &'static str,
    /// Held-out transfers.
    pub reference_transfers: usize,
    /// Per row, by name (t_s, x_km, y_km, vx_km_s, vy_km_s).
    pub rows: BTreeMap<&'static str, RowDistance>,
    /// Mean of the scaled distances of the five rows (null if any is missing).
    pub mean_scaled: Option<f64>,
    /// Random training transfers in the baseline (as many as samples, at most the split).
    pub baseline_transfers: usize,
    /// `mean_scaled` for the baseline transfers.
    pub baseline_mean_scaled: Option<f64>,
}

/// The scaled defect per segment over the samples.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DefectProfile {
    /// What is summarised.
    pub definition: &'static str,
    /// Samples whose defects were computed.
    pub samples: usize,
    /// Segments (n - 1); `mean[i]`, `std[i]` are for the segment from node i to node i + 1.
    pub segments: usize,
    /// Mean over samples, per segment.
    pub mean: Vec<f64>,
    /// Population standard deviation over samples, per segment.
    pub std: Vec<f64>,
    /// Median over samples, per segment.
    pub median: Vec<f64>,
    /// 10th percentile over samples, per segment.
    pub p10: Vec<f64>,
    /// 90th percentile over samples, per segment.
    pub p90: Vec<f64>,
    /// Mean over samples and segments.
    pub overall_mean: f64,
    /// [`metrics::SegmentDefects::coherence`] over the samples (dimensionless; about 1 for
    /// independent defects, `sqrt(segments)` for defects all alike).
    pub coherence: Summary,
    /// Median of the coherence over the samples.
    pub coherence_median: f64,
}

/// Everything `traj evaluate` measures (figures and paths are added by the caller).
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    /// Samples evaluated.
    pub count: usize,
    /// Nodes per sample.
    pub nodes: usize,
    /// The DRN's propagator, e.g. `Kepler` or `Rk { method: Rk8, steps: 2 }`.
    pub propagator: String,
    /// Where the departure was searched (the dataset's departures), MJD2000 days.
    pub departure_window_mjd2000: (f64, f64),
    /// Failures per metric.
    pub failures: Failures,
    /// The first few failures.
    pub failure_examples: Vec<FailureExample>,
    /// Mean, std, min, max over the samples where the metric was computed: the fields of
    /// [`FIELDS`] plus `tof_days` and `departure_mjd2000`.
    pub summary: BTreeMap<&'static str, Summary>,
    /// Coverage of the dataset's grid.
    pub coverage: Coverage,
    /// Distribution distance per row to the held-out set.
    pub wasserstein: Distances,
    /// Scaled defect per segment.
    pub defect_per_segment: DefectProfile,
    /// Per-sample metrics (in the JSON as `per_sample`).
    #[serde(skip)]
    pub per_sample: Vec<TrajectoryMetrics>,
}

/// How to evaluate.
#[derive(Clone, Copy, Debug)]
pub struct EvalOptions {
    /// Propagator of the DRN's half segments.
    pub propagator: Propagator,
    /// Seed of the choice of baseline transfers.
    pub seed: u64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            propagator: Propagator::Kepler,
            seed: 2019,
        }
    }
}

/// `count` distinct random picks from `0..len` (seeded partial Fisher-Yates); all of them,
/// in order, if `count >= len`.
pub fn pick(len: usize, count: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..len).collect();
    if count >= len {
        return idx;
    }
    let mut rng = crate::dataset::SplitMix64::new(seed);
    for i in 0..count {
        let j = i + rng.below((len - i) as u64) as usize;
        idx.swap(i, j);
    }
    idx.truncate(count);
    idx
}

/// Pooled values of `row` over every node of `[count, 5, n]` trajectories.
pub(crate) fn pooled_row(data: &[f64], n: usize, row: usize) -> impl Iterator<Item = f64> + '_ {
    data.chunks_exact(5 * n)
        .flat_map(move |t| t[row * n..(row + 1) * n].iter().copied())
}

fn axis(grid: &[f64], values: &[f64], held_out: &[f64], baseline: Option<&[f64]>) -> AxisCoverage {
    let step = grid_step(grid);
    let lo = grid.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = grid.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    AxisCoverage {
        grid_step_days: step,
        grid_span: (lo, hi),
        coverage: grid_coverage(grid, step / 2.0, values),
        wasserstein_days: wasserstein1(values, held_out),
        baseline_fraction: baseline.map(|b| grid_coverage(grid, step / 2.0, b).fraction),
        baseline_wasserstein_days: baseline.and_then(|b| wasserstein1(b, held_out)),
    }
}

/// Evaluates `samples` = `[count, 5, n]` (n = `reference.nodes`) against the dataset.
pub fn evaluate(samples: &[f64], reference: &Reference, options: &EvalOptions) -> Evaluation {
    let propagator = options.propagator;
    let n = reference.nodes;
    let window = reference.departure_window();
    let opts = MetricOptions {
        propagator,
        window_mjd2000: window,
        defects: true,
    };
    let per_sample = all_metrics(samples, n, &opts);
    let count = per_sample.len();

    let mut failures = Failures::default();
    let mut failure_examples = Vec::new();
    for (i, m) in per_sample.iter().enumerate() {
        let errors = m.errors();
        for &(metric, error) in &errors {
            match metric {
                "drn" => failures.drn += 1,
                "edrn" => failures.edrn += 1,
                "lambert" => failures.lambert += 1,
                "endpoints" => failures.endpoints += 1,
                _ => failures.defects += 1,
            }
            if failure_examples.len() < MAX_FAILURE_EXAMPLES {
                failure_examples.push(FailureExample {
                    index: i,
                    metric,
                    error: error.to_string(),
                });
            }
        }
        failures.any += usize::from(!errors.is_empty());
    }

    let values = |name: &str| -> Vec<f64> { per_sample.iter().filter_map(|m| m.field(name)).collect() };
    let mut summary = BTreeMap::new();
    for name in FIELDS.iter().copied().chain(["tof_days", "departure_mjd2000"]) {
        summary.insert(name, Summary::of(&values(name)));
    }

    // Baseline: as many random training transfers as samples.
    let base_idx: Vec<usize> = pick(reference.train.len(), count, options.seed)
        .into_iter()
        .map(|k| reference.train[k])
        .collect();
    let has_base = !base_idx.is_empty();
    let rows_of = |idx: &[usize], v: &[f64]| -> Vec<f64> { idx.iter().map(|&i| v[i]).collect() };
    let held_tof = rows_of(&reference.test, &reference.tof_days);
    let held_dep = rows_of(&reference.test, &reference.departure_mjd2000);
    let base_tof = rows_of(&base_idx, &reference.tof_days);
    let base_dep = rows_of(&base_idx, &reference.departure_mjd2000);
    let coverage = Coverage {
        tof: axis(
            &reference.tof_grid_days,
            &values("tof_days"),
            &held_tof,
            has_base.then_some(&base_tof[..]),
        ),
        departure: axis(
            &reference.departure_grid_mjd2000,
            &values("departure_mjd2000"),
            &held_dep,
            has_base.then_some(&base_dep[..]),
        ),
    };

    let held = reference.held_out();
    let base = reference.gather(&base_idx);
    let mut rows = BTreeMap::new();
    for (r, name) in ROW_NAMES.iter().enumerate() {
        let s: Vec<f64> = pooled_row(samples, n, r).collect();
        let h: Vec<f64> = pooled_row(&held, n, r).collect();
        let b: Vec<f64> = pooled_row(&base, n, r).collect();
        let physical = wasserstein1(&s, &h);
        let baseline_physical = wasserstein1(&b, &h);
        let (lo, hi) = reference.ranges[r];
        let span = hi - lo;
        let per_range = |w: Option<f64>| {
            w.map(|w| if span > 0.0 { w / span } else { f64::NAN })
                .filter(|w| w.is_finite())
        };
        rows.insert(
            *name,
            RowDistance {
                unit: ROW_UNITS[r],
                physical,
                range: (lo, hi),
                scaled: per_range(physical),
                nonfinite: s.iter().filter(|v| !v.is_finite()).count(),
                baseline_physical,
                baseline_scaled: per_range(baseline_physical),
            },
        );
    }
    let mean5 = |v: Vec<f64>| (v.len() == 5).then(|| v.iter().sum::<f64>() / 5.0);
    let mean_scaled = mean5(rows.values().filter_map(|d| d.scaled).collect());
    let baseline_mean_scaled = mean5(rows.values().filter_map(|d| d.baseline_scaled).collect());
    let wasserstein = Distances {
        reference: "held-out",
        reference_transfers: reference.test.len(),
        rows,
        mean_scaled,
        baseline_transfers: base_idx.len(),
        baseline_mean_scaled,
    };

    let defect_samples: Vec<&metrics::SegmentDefects> = per_sample
        .iter()
        .filter_map(|m| m.defects.as_ref()?.as_ref().ok())
        .collect();
    let defect_rows: Vec<&Vec<f64>> = defect_samples.iter().map(|d| &d.norms).collect();
    let coherences: Vec<f64> = defect_samples.iter().filter_map(|d| d.coherence).collect();
    let segments = n.saturating_sub(1);
    let column = |i: usize| defect_rows.iter().map(|d| d[i]).collect::<Vec<_>>();
    let per_segment: Vec<Summary> = (0..segments).map(|i| Summary::of(&column(i))).collect();
    // Median, 10th and 90th percentile of each segment.
    let bands: Vec<Vec<f64>> = (0..segments)
        .map(|i| crate::stats::quantiles(&column(i), &[0.5, 0.1, 0.9]))
        .collect();
    let quantile = |j: usize| bands.iter().map(|b| b[j]).collect::<Vec<_>>();
    let all: Vec<f64> = defect_rows.iter().flat_map(|d| d.iter().copied()).collect();
    let defect_per_segment = DefectProfile {
        definition: "|[dx/AU, dy/AU, dvx/(30 km/s), dvy/(30 km/s)]| of the midpoint defect of each segment",
        samples: defect_rows.len(),
        segments,
        mean: per_segment.iter().map(|s| s.mean).collect(),
        std: per_segment.iter().map(|s| s.std).collect(),
        median: quantile(0),
        p10: quantile(1),
        p90: quantile(2),
        overall_mean: Summary::of(&all).mean,
        coherence: Summary::of(&coherences),
        coherence_median: crate::stats::quantile(&coherences, 0.5),
    };

    Evaluation {
        count,
        nodes: n,
        propagator: format!("{propagator:?}"),
        departure_window_mjd2000: window,
        failures,
        failure_examples,
        summary,
        coverage,
        wasserstein,
        defect_per_segment,
        per_sample,
    }
}

impl Evaluation {
    /// The report as one JSON object, with `per_sample` and the `extra` fields (paths,
    /// figures) merged in at the top level.
    pub fn to_json(&self, extra: serde_json::Map<String, Value>) -> Value {
        let mut v = serde_json::to_value(self).unwrap_or_else(|e| json!({ "error": e.to_string() }));
        if let Value::Object(m) = &mut v {
            let per: Vec<Value> = self
                .per_sample
                .iter()
                .enumerate()
                .map(|(i, s)| s.sample_json(i))
                .collect();
            m.insert("per_sample".into(), Value::Array(per));
            m.extend(extra);
        }
        v
    }

    /// The report for people: a table of the metrics, coverage, distances and defects.
    pub fn text(&self) -> String {
        let f = &self.failures;
        let mut t = format!(
            "{} samples of {} nodes, DRN by {} propagation\n  failures: drn {}, edrn {}, lambert {}, endpoints {}, defects {} ({} samples with any)\n",
            self.count, self.nodes, self.propagator, f.drn, f.edrn, f.lambert, f.endpoints, f.defects, f.any
        );
        for (i, m) in self
            .per_sample
            .iter()
            .enumerate()
            .filter(|(_, m)| m.first_error().is_some())
            .take(3)
        {
            let errors = m.errors();
            let names: Vec<&str> = errors.iter().map(|e| e.0).collect();
            t += &format!("    [{i}] {}: {}\n", names.join(", "), errors[0].1);
        }
        t += &format!(
            "  {:18} {:>12} {:>12} {:>12} {:>12} {:>6}\n",
            "metric", "mean", "std", "min", "max", "n"
        );
        for name in FIELDS.iter().copied().chain(["tof_days"]) {
            if let Some(s) = self.summary.get(name) {
                t += &format!(
                    "  {name:18} {:12.4e} {:12.4e} {:12.4e} {:12.4e} {:>6}\n",
                    s.mean, s.std, s.min, s.max, s.count
                );
            }
        }
        let num = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
        let cov = |name: &str, a: &AxisCoverage| {
            let c = &a.coverage;
            format!(
                "  {name:10} {:>4}/{:<4} {}-day bins covered ({:5.1} %, baseline {} %), {} of {} samples outside; W1 to held-out {} d (baseline {} d)\n",
                c.covered,
                c.bins,
                a.grid_step_days,
                100.0 * c.fraction,
                num(a.baseline_fraction.map(|f| 100.0 * f), 1),
                c.outside,
                c.values,
                num(a.wasserstein_days, 3),
                num(a.baseline_wasserstein_days, 3),
            )
        };
        t += &format!(
            "coverage of the dataset's grid (baseline: {} random training transfers)\n",
            self.wasserstein.baseline_transfers
        );
        t += &cov("TOF", &self.coverage.tof);
        t += &cov("departure", &self.coverage.departure);
        t += &format!(
            "distance to the {} held-out transfers (Wasserstein-1, values pooled over nodes)\n  {:10} {:>12} {:6} {:>12} {:>16}\n",
            self.wasserstein.reference_transfers, "row", "physical", "unit", "/ range", "baseline / range"
        );
        let sci = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
        for name in ROW_NAMES {
            let d = &self.wasserstein.rows[name];
            t += &format!(
                "  {name:10} {:>12} {:6} {:>12} {:>16}\n",
                sci(d.physical),
                d.unit,
                sci(d.scaled),
                sci(d.baseline_scaled)
            );
        }
        t += &format!(
            "  {:10} {:>12} {:6} {:>12} {:>16}\n",
            "mean",
            "",
            "",
            sci(self.wasserstein.mean_scaled),
            sci(self.wasserstein.baseline_mean_scaled)
        );
        let d = &self.defect_per_segment;
        if d.segments > 0 && d.samples > 0 {
            let mid = d.segments / 2;
            t += &format!(
                "scaled defect per segment over {} samples: mean {:.3e}; segment 0 {:.3e} ± {:.2e}, {mid} {:.3e} ± {:.2e}, {} {:.3e} ± {:.2e}\n",
                d.samples,
                d.overall_mean,
                d.mean[0],
                d.std[0],
                d.mean[mid],
                d.std[mid],
                d.segments - 1,
                d.mean[d.segments - 1],
                d.std[d.segments - 1],
            );
            if d.coherence.count > 0 {
                t += &format!(
                    "defect coherence |sum of defects in the orbit frame| / sqrt(sum of squares): mean {:.2}, median {:.2} (independent ~1, all alike {:.2})\n",
                    d.coherence.mean,
                    d.coherence_median,
                    (d.segments as f64).sqrt(),
                );
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{DatasetConfig, generate};

    /// A 12-node dataset on the first 20 departure days, as a [`Reference`].
    fn small_reference() -> Reference {
        let mut cfg = DatasetConfig::paper(12);
        cfg.departures = 20;
        cfg.test_fraction = 0.25;
        let ds = generate(&cfg).unwrap();
        Reference {
            dir: "mem".into(),
            nodes: ds.nodes,
            count: ds.count(),
            trajectories: ds.trajectories.clone(),
            ranges: ds.ranges.map(|r| (r.min, r.max)),
            tof_grid_days: cfg.tof_days.clone(),
            departure_grid_mjd2000: (0..cfg.departures)
                .map(|d| cfg.first_departure_mjd2000 + f64::from(d))
                .collect(),
            train: ds.train.clone(),
            test: ds.test.clone(),
            departure_mjd2000: ds.problems.iter().map(|p| p.departure_mjd2000).collect(),
            tof_days: ds.problems.iter().map(|p| p.tof_days).collect(),
        }
    }

    #[test]
    fn held_out_against_itself_is_perfect() {
        let r = small_reference();
        let e = evaluate(&r.held_out(), &r, &EvalOptions::default());
        assert_eq!(e.count, r.test.len());
        assert_eq!(e.failures, Failures::default());
        assert!(e.summary["drn"].max < 1e-13);
        assert!(e.summary["earth_miss_km"].max < 1e-3);
        for d in e.wasserstein.rows.values() {
            assert_eq!(d.physical, Some(0.0));
        }
        assert_eq!(e.coverage.tof.wasserstein_days, Some(0.0));
        assert!(e.coverage.departure.wasserstein_days.unwrap() < 1e-6);
        assert_eq!(e.coverage.tof.coverage.outside, 0);
        // The baseline (as many training transfers) is near, not at, zero distance.
        assert_eq!(e.wasserstein.baseline_transfers, e.count);
        let b = e.wasserstein.baseline_mean_scaled.unwrap();
        assert!(b > 0.0 && b < 0.05, "{b}");
        assert!(e.coverage.tof.baseline_fraction.unwrap() > 0.9);
        assert_eq!(e.defect_per_segment.mean.len(), 11);
        // Exact arcs' defects are rounding noise, so only their count is checked here (the
        // coherence itself is tested on built defects in `metrics`).
        assert_eq!(e.defect_per_segment.coherence.count, e.count);
        let j = e.to_json(serde_json::Map::new());
        assert_eq!(j["per_sample"].as_array().unwrap().len(), e.count);
        assert_eq!(j["coverage"]["tof"]["bins"], 76);
        assert!(e.text().contains("departure"));
    }

    #[test]
    fn failures_are_counted_not_fatal() {
        let r = small_reference();
        let mut s = r.held_out();
        let n = r.nodes;
        s[5 * n + 2 * n + 3] = f64::NAN; // sample 1, y at node 3
        let e = evaluate(&s, &r, &EvalOptions::default());
        assert_eq!(e.failures.any, 1);
        assert_eq!((e.failures.drn, e.failures.lambert, e.failures.defects), (1, 1, 1));
        assert_eq!(e.failure_examples[0].index, 1);
        assert_eq!(e.summary["drn"].count, e.count - 1);
        assert_eq!(e.wasserstein.rows["y_km"].nonfinite, 1);
        assert_eq!(e.defect_per_segment.samples, e.count - 1);
        let j = e.to_json(serde_json::Map::new());
        assert!(j["per_sample"][1]["errors"]["drn"].is_string());
        // The time row is intact, so the sample's TOF still counts.
        assert!(j["per_sample"][1]["tof_days"].is_number());
    }
}
