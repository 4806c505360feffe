//! Coverage of a grid (the dataset's times of flight or departure days) by sample values.

use serde::Serialize;

/// How well values cover a grid of bins centred on the grid points.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridCoverage {
    /// Number of grid points (bins).
    pub bins: usize,
    /// Half the bin width: a value `v` falls in the bin of grid point `g` when
    /// `|v - g| <= half_width`.
    pub half_width: f64,
    /// Bins holding at least one value.
    pub covered: usize,
    /// `covered / bins` (0 when there are no bins).
    pub fraction: f64,
    /// Finite values given.
    pub values: usize,
    /// Finite values in no bin (beyond the grid's span or in a gap of it).
    pub outside: usize,
    /// The grid points whose bins hold no value, ascending.
    pub uncovered: Vec<f64>,
}

/// The coverage of `grid` (any order) by the finite `values`, bins `2 * half_width` wide
/// centred on the grid points and closed at both ends.
pub fn grid_coverage(grid: &[f64], half_width: f64, values: &[f64]) -> GridCoverage {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_unstable_by(f64::total_cmp);
    let mut g: Vec<f64> = grid.iter().copied().filter(|x| x.is_finite()).collect();
    g.sort_unstable_by(f64::total_cmp);
    let hw = if half_width.is_finite() { half_width.abs() } else { 0.0 };

    // Smallest value >= lo, if any, is <= hi?
    let any_in = |sorted: &[f64], lo: f64, hi: f64| {
        let k = sorted.partition_point(|&x| x < lo);
        sorted.get(k).is_some_and(|&x| x <= hi)
    };
    let uncovered: Vec<f64> = g.iter().copied().filter(|&c| !any_in(&v, c - hw, c + hw)).collect();
    let outside = v.iter().filter(|&&x| !any_in(&g, x - hw, x + hw)).count();
    let covered = g.len() - uncovered.len();
    GridCoverage {
        bins: g.len(),
        half_width: hw,
        covered,
        fraction: if g.is_empty() {
            0.0
        } else {
            covered as f64 / g.len() as f64
        },
        values: v.len(),
        outside,
        uncovered,
    }
}

/// The spacing of a regular grid: the smallest positive gap between sorted grid points
/// (1 for a grid of fewer than two distinct points).
pub fn grid_step(grid: &[f64]) -> f64 {
    let mut g: Vec<f64> = grid.iter().copied().filter(|x| x.is_finite()).collect();
    g.sort_unstable_by(f64::total_cmp);
    g.windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.min(d))))
        .unwrap_or(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tof_grid() -> Vec<f64> {
        (0..76).map(|k| 120.0 + 2.0 * f64::from(k)).collect()
    }

    #[test]
    fn the_grid_itself_covers_everything() {
        let g = tof_grid();
        let c = grid_coverage(&g, 1.0, &g);
        assert_eq!((c.bins, c.covered, c.fraction, c.outside), (76, 76, 1.0, 0));
        assert!(c.uncovered.is_empty());
        assert_eq!(grid_step(&g), 2.0);
    }

    #[test]
    fn partial_and_edge_cases() {
        let g = tof_grid();
        // Every TOF below 200 days: the bins of 120..=200 are covered (41 of 76).
        let short: Vec<f64> = (0..1000).map(|i| 119.0 + 80.9 * f64::from(i) / 999.0).collect();
        let c = grid_coverage(&g, 1.0, &short);
        assert_eq!(c.covered, 41);
        assert!((c.fraction - 41.0 / 76.0).abs() < 1e-15);
        assert_eq!(c.uncovered.first(), Some(&202.0));
        assert_eq!(c.outside, 0);
        // Bin edges are closed; values beyond the span are counted outside.
        let c = grid_coverage(&g, 1.0, &[119.0, 271.0, 118.99, 271.01, f64::NAN]);
        assert_eq!((c.covered, c.values, c.outside), (2, 4, 2));
        assert_eq!(c.uncovered.len(), 74);
        // No values, no grid.
        let c = grid_coverage(&g, 1.0, &[]);
        assert_eq!((c.covered, c.fraction), (0, 0.0));
        assert_eq!(grid_coverage(&[], 1.0, &[1.0]).fraction, 0.0);
        // Daily departures with half-day bins: a value at 10.6 covers day 11 only.
        let days: Vec<f64> = (0..366).map(f64::from).collect();
        let c = grid_coverage(&days, 0.5, &[10.6]);
        assert_eq!(c.covered, 1);
        assert!(!c.uncovered.contains(&11.0) && c.uncovered.contains(&10.0));
        assert_eq!(grid_step(&days), 1.0);
        assert_eq!(grid_step(&[5.0]), 1.0);
    }
}
