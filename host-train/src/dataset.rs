//! The paper's dataset of planar Earth->Mars ballistic transfers (as the paper describes it).
//!
//! Grid: 366 daily departures 2005-01-01 through 2006-01-01 at 00:00 x 76 times of flight
//! 120, 122, ..., 270 days = 27,816 problems. Earth at departure and Mars at arrival come
//! from the JPL approximate ephemeris with z set to 0; each problem is solved by the
//! zero-revolution prograde Lambert arc, and problems whose prograde transfer angle lies in
//! [175, 185] deg are dropped (1,797), leaving 26,019 transfers. Each transfer is sampled at
//! `n` nodes `t_k = linspace(0, TOF, n)` by exact Kepler propagation of `(r1, v1)`.
//!
//! Layout: trajectories `[count, 5, n]` f64 with rows t (s), x, y (km), vx, vy (km/s); the
//! network's input `[count, 1, 6, n]` f32 with row 0 = t / t_max, rows 1-4 min-max scaled
//! by dataset-wide ranges per row, row 5 zeros.

use std::fmt;

use traj_core::constants::{DAY_S, MU_SUN_KM3_S2, RAD_PER_DEG};
use traj_core::ephemeris::{self, Body};
use traj_core::kepler;
use traj_core::lambert::{self, Direction};
use traj_core::state::PlanarState;

/// Version of the generator, stored in `meta.json`; bump when the output changes.
pub const GENERATOR_VERSION: u32 = 1;

/// Normalisation time, s: 270 days, the longest time of flight.
pub const T_MAX_S: f64 = 270.0 * DAY_S;

/// Rows of a trajectory: t (s), x, y (km), vx, vy (km/s).
pub const ROW_NAMES: [&str; 5] = traj_core::family::Family::BallisticPlanar.range_keys();

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetConfig {
    /// Nodes per transfer, `n >= 2` (the paper uses 16, 64, 256, 1024).
    pub nodes: usize,
    /// First departure, MJD2000 days (2005-01-01 00:00).
    pub first_departure_mjd2000: f64,
    /// Number of daily departures.
    pub departures: u32,
    /// Times of flight, days.
    pub tof_days: Vec<f64>,
    /// Prograde transfer angles in this closed range (deg) are dropped.
    pub excluded_angle_deg: (f64, f64),
    /// Seed of the train/test shuffle.
    pub split_seed: u64,
    /// Fraction of transfers held out for testing.
    pub test_fraction: f64,
}

impl DatasetConfig {
    /// The paper's grid at `nodes` nodes.
    pub fn paper(nodes: usize) -> Self {
        DatasetConfig {
            nodes,
            first_departure_mjd2000: 1827.0,
            departures: 366,
            tof_days: (0..76).map(|k| 120.0 + 2.0 * f64::from(k)).collect(),
            excluded_angle_deg: (175.0, 185.0),
            split_seed: 2019,
            test_fraction: 0.1,
        }
    }
}

/// One Lambert problem of the grid that was kept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Problem {
    /// Departure epoch, MJD2000 days.
    pub departure_mjd2000: f64,
    /// Time of flight, days.
    pub tof_days: f64,
    /// Prograde transfer angle, deg in [0, 360).
    pub angle_deg: f64,
    /// Earth at departure (planar, km) and the Lambert departure velocity (km/s).
    pub departure: PlanarState,
}

/// Why generation failed.
#[derive(Debug)]
pub enum DatasetError {
    /// The configuration is unusable (the message says why).
    Config(String),
    /// A grid point has no Lambert solution or could not be propagated.
    Solve {
        departure_mjd2000: f64,
        tof_days: f64,
        reason: String,
    },
    /// Ctrl-C was pressed ([`crate::interrupt`]).
    Interrupted,
}

impl fmt::Display for DatasetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatasetError::Config(m) => write!(f, "dataset configuration: {m}"),
            DatasetError::Interrupted => write!(f, "dataset: {}", crate::interrupt::Interrupted),
            DatasetError::Solve {
                departure_mjd2000,
                tof_days,
                reason,
            } => {
                write!(
                    f,
                    "dataset: departure MJD2000 {departure_mjd2000}, TOF {tof_days} d: {reason}"
                )
            }
        }
    }
}

impl std::error::Error for DatasetError {}

/// Minimum and maximum of one row over the whole dataset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// A generated dataset.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Nodes per transfer.
    pub nodes: usize,
    /// The problems kept, in grid order (departure-major).
    pub problems: Vec<Problem>,
    /// Grid points dropped for their transfer angle.
    pub excluded: usize,
    /// Trajectories `[count, 5, nodes]`: t (s), x, y (km), vx, vy (km/s).
    pub trajectories: Vec<f64>,
    /// Dataset-wide range of each of the 5 rows.
    pub ranges: [Range; 5],
    /// Row indices of the training split (90 %), in shuffled order.
    pub train: Vec<usize>,
    /// Row indices of the held-out split (10 %), in shuffled order.
    pub test: Vec<usize>,
}

/// Solves the grid's Lambert problems, keeping those outside the excluded angles.
pub fn solve_grid(cfg: &DatasetConfig) -> Result<(Vec<Problem>, usize), DatasetError> {
    let mut problems = Vec::with_capacity(cfg.departures as usize * cfg.tof_days.len());
    let mut excluded = 0;
    for d in 0..cfg.departures {
        let dep = cfg.first_departure_mjd2000 + f64::from(d);
        let err = |tof: f64, reason: String| DatasetError::Solve {
            departure_mjd2000: dep,
            tof_days: tof,
            reason,
        };
        let earth = ephemeris::position_planar_km(Body::Earth, dep).map_err(|e| err(0.0, e.to_string()))?;
        for &tof in &cfg.tof_days {
            let mars = ephemeris::position_planar_km(Body::Mars, dep + tof).map_err(|e| err(tof, e.to_string()))?;
            let angle_deg = lambert::transfer_angle_rad(earth, mars, Direction::Prograde) / RAD_PER_DEG;
            if angle_deg >= cfg.excluded_angle_deg.0 && angle_deg <= cfg.excluded_angle_deg.1 {
                excluded += 1;
                continue;
            }
            let sol = lambert::solve(earth, mars, tof * DAY_S, MU_SUN_KM3_S2, Direction::Prograde)
                .map_err(|e| err(tof, e.to_string()))?;
            problems.push(Problem {
                departure_mjd2000: dep,
                tof_days: tof,
                angle_deg,
                departure: PlanarState { r: earth, v: sol.v1 },
            });
        }
    }
    Ok((problems, excluded))
}

/// The documented, portable generator behind the train/test shuffle (and the sampler's
/// portable noise): SplitMix64, from traj-core so that host and firmware share one copy.
pub use traj_core::rng::SplitMix64;

/// A Fisher-Yates permutation of `0..count` from `seed`, split into (train, test) with
/// `round(count * test_fraction)` held out.
pub fn split_indices(count: usize, seed: u64, test_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..count).collect();
    let mut rng = SplitMix64::new(seed);
    for i in (1..count).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        idx.swap(i, j);
    }
    let n_test = ((count as f64) * test_fraction).round() as usize;
    let test = idx.split_off(count - n_test.min(count));
    (idx, test)
}

/// Generates the dataset: solves the grid, samples nodes (on all cores), computes ranges
/// and the split.
pub fn generate(cfg: &DatasetConfig) -> Result<Dataset, DatasetError> {
    let n = cfg.nodes;
    if n < 2 {
        return Err(DatasetError::Config(format!("nodes must be at least 2, got {n}")));
    }
    if !(0.0..1.0).contains(&cfg.test_fraction) {
        return Err(DatasetError::Config(format!(
            "test fraction must be in [0, 1), got {}",
            cfg.test_fraction
        )));
    }
    if cfg.tof_days.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(DatasetError::Config("times of flight must be positive".into()));
    }
    let (problems, excluded) = solve_grid(cfg)?;
    let mut trajectories = vec![0.0; problems.len() * 5 * n];
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).max(1);
    let per_chunk = problems.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let workers: Vec<_> = problems
            .chunks(per_chunk)
            .zip(trajectories.chunks_mut(per_chunk * 5 * n))
            .map(|(ps, out)| {
                scope.spawn(move || {
                    for (p, rows) in ps.iter().zip(out.chunks_mut(5 * n)) {
                        if crate::interrupt::requested() {
                            return Err(DatasetError::Interrupted);
                        }
                        kepler::sample_arc(&p.departure, p.tof_days * DAY_S, MU_SUN_KM3_S2, rows).map_err(|e| {
                            DatasetError::Solve {
                                departure_mjd2000: p.departure_mjd2000,
                                tof_days: p.tof_days,
                                reason: e.to_string(),
                            }
                        })?;
                    }
                    Ok::<(), DatasetError>(())
                })
            })
            .collect();
        workers.into_iter().try_for_each(|w| {
            w.join()
                .unwrap_or_else(|_| Err(DatasetError::Config("worker panicked".into())))
        })
    })?;

    let mut ranges = [Range {
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
    }; 5];
    for traj in trajectories.chunks(5 * n) {
        for (row, range) in ranges.iter_mut().enumerate() {
            for &v in &traj[row * n..(row + 1) * n] {
                range.min = range.min.min(v);
                range.max = range.max.max(v);
            }
        }
    }
    let (train, test) = split_indices(problems.len(), cfg.split_seed, cfg.test_fraction);
    Ok(Dataset {
        nodes: n,
        problems,
        excluded,
        trajectories,
        ranges,
        train,
        test,
    })
}

impl Dataset {
    /// Number of transfers.
    pub fn count(&self) -> usize {
        self.problems.len()
    }

    /// Trajectory `i` as `[5, n]` values.
    pub fn trajectory(&self, i: usize) -> &[f64] {
        &self.trajectories[i * 5 * self.nodes..(i + 1) * 5 * self.nodes]
    }

    /// The scaling of this dataset's rows.
    pub fn scaling(&self) -> Scaling {
        Scaling {
            t_max_s: T_MAX_S,
            ranges: self.ranges,
        }
    }

    /// The network's input `[count, 1, 6, n]` f32: t / t_max, min-max scaled x, y, vx, vy,
    /// and a zero row (the network wants an even height).
    pub fn scaled(&self) -> Vec<f32> {
        let n = self.nodes;
        let scaling = self.scaling();
        let mut out = vec![0.0f32; self.count() * 6 * n];
        for (traj, img) in self.trajectories.chunks(5 * n).zip(out.chunks_mut(6 * n)) {
            scaling.scale(traj, img);
        }
        out
    }
}

/// How physical rows map to the network's [0, 1] image: row 0 is `t / t_max`, rows 1-4 are
/// `(v - min) / (max - min)` with dataset-wide ranges, row 5 is zero.
///
/// The dataset's copy of the numbers, as `meta.json` and `scaling.json` hold them (with this
/// module's [`Range`] and the reading errors of [`Scaling::from_meta`]); the arithmetic is
/// traj-core's ([`Scaling::to_core`]), so that the dataset, the samplers and a weight file's
/// header scale alike.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaling {
    /// Time normalisation, s.
    pub t_max_s: f64,
    /// Range of each physical row (t, x, y, vx, vy); the t range is informative only.
    pub ranges: [Range; 5],
}

/// A `meta.json` whose scaling cannot be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalingError {
    /// No `t_max_s` number.
    NoTimeScale,
    /// `ranges.<row>` is not `[min, max]` (the row's name).
    NotARange(&'static str),
    /// A time scale that is not positive, or a range with `max <= min` (or NaN).
    Degenerate,
    /// `family` names no problem family this build knows.
    UnknownFamily,
}

impl fmt::Display for ScalingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScalingError::NoTimeScale => write!(f, "meta.json: no t_max_s"),
            ScalingError::NotARange(name) => write!(f, "meta.json: ranges.{name} is not [min, max]"),
            ScalingError::Degenerate => write!(f, "meta.json: degenerate scaling ranges"),
            ScalingError::UnknownFamily => write!(
                f,
                "meta.json: family is not one of {}",
                traj_core::family::Family::ALL
                    .map(|f| format!("\"{}\"", f.name()))
                    .join(", ")
            ),
        }
    }
}

impl std::error::Error for ScalingError {}

/// The problem family a dataset's `meta.json` (or a run's `scaling.json`) names: its `family`
/// key, ballistic planar when absent (the files written before families had names).
pub fn family_of(meta: &serde_json::Value) -> Result<traj_core::family::Family, ScalingError> {
    use traj_core::family::Family;
    match &meta["family"] {
        serde_json::Value::Null => Ok(Family::BallisticPlanar),
        serde_json::Value::String(name) => Family::from_name(name).ok_or(ScalingError::UnknownFamily),
        _ => Err(ScalingError::UnknownFamily),
    }
}

/// The window of departures and times of flight a dataset's `meta.json` (or a run's
/// `scaling.json`) spans: its `window` object (`first_depart_mjd2000`,
/// `last_depart_mjd2000`, `tof_min_days`, `tof_max_days`, as `traj low-thrust dataset`
/// writes it: the grid requested), or else the extent of its `requests`
/// (`[depart_mjd2000, tof_days]` pairs); `None` when it has neither or they do not make a
/// valid window.
pub fn window_of(meta: &serde_json::Value) -> Option<traj_core::weights::Window> {
    use traj_core::weights::Window;
    let w = &meta["window"];
    let window = if w.is_object() {
        Window {
            depart_first_mjd2000: w["first_depart_mjd2000"].as_f64()?,
            depart_last_mjd2000: w["last_depart_mjd2000"].as_f64()?,
            tof_min_s: w["tof_min_days"].as_f64()? * 86_400.0,
            tof_max_s: w["tof_max_days"].as_f64()? * 86_400.0,
        }
    } else {
        let requests = meta["requests"].as_array()?;
        let mut window = Window {
            depart_first_mjd2000: f64::INFINITY,
            depart_last_mjd2000: f64::NEG_INFINITY,
            tof_min_s: f64::INFINITY,
            tof_max_s: f64::NEG_INFINITY,
        };
        for r in requests {
            let (d, t) = (r.get(0)?.as_f64()?, r.get(1)?.as_f64()? * 86_400.0);
            window.depart_first_mjd2000 = window.depart_first_mjd2000.min(d);
            window.depart_last_mjd2000 = window.depart_last_mjd2000.max(d);
            window.tof_min_s = window.tof_min_s.min(t);
            window.tof_max_s = window.tof_max_s.max(t);
        }
        window
    };
    window.is_valid().then_some(window)
}

/// The JSON object [`window_of`] reads (the keys of `traj low-thrust dataset`'s `meta.json`).
pub fn window_json(w: &traj_core::weights::Window) -> serde_json::Value {
    serde_json::json!({
        "first_depart_mjd2000": w.depart_first_mjd2000,
        "last_depart_mjd2000": w.depart_last_mjd2000,
        "tof_min_days": w.tof_min_s / 86_400.0,
        "tof_max_days": w.tof_max_s / 86_400.0,
    })
}

impl Scaling {
    /// Reads the scaling from a dataset's `meta.json` (`t_max_s` and `ranges`, keyed as the
    /// family's [`range_keys`](traj_core::family::Family::range_keys)).
    pub fn from_meta(meta: &serde_json::Value) -> Result<Scaling, ScalingError> {
        let t_max_s = meta["t_max_s"].as_f64().ok_or(ScalingError::NoTimeScale)?;
        let names = family_of(meta)?.range_keys();
        let mut ranges = [Range { min: 0.0, max: 0.0 }; 5];
        for (range, name) in ranges.iter_mut().zip(names) {
            let pair = &meta["ranges"][name];
            let (Some(min), Some(max)) = (pair[0].as_f64(), pair[1].as_f64()) else {
                return Err(ScalingError::NotARange(name));
            };
            *range = Range { min, max };
        }
        if t_max_s.is_nan()
            || t_max_s <= 0.0
            || ranges[1..]
                .iter()
                .any(|r| r.max.is_nan() || r.min.is_nan() || r.max <= r.min)
        {
            return Err(ScalingError::Degenerate);
        }
        Ok(Scaling { t_max_s, ranges })
    }

    /// The same scaling as traj-core's [`traj_core::weights::Scaling`] (what a weight file's
    /// header stores), whose methods are the one definition of the arithmetic.
    pub fn to_core(&self) -> traj_core::weights::Scaling {
        traj_core::weights::Scaling {
            t_max_s: self.t_max_s,
            ranges: self
                .ranges
                .map(|r| traj_core::weights::Range { min: r.min, max: r.max }),
        }
    }

    /// Scales one trajectory `[5, n]` (physical) into one image `[6, n]` (f32), value by
    /// value with [`traj_core::weights::Scaling::scale`]; the sixth row is zero.
    pub fn scale(&self, traj: &[f64], img: &mut [f32]) {
        let n = traj.len() / 5;
        let core = self.to_core();
        for row in 0..5 {
            for k in 0..n {
                img[row * n + k] = core.scale(row, traj[row * n + k]);
            }
        }
        img[5 * n..6 * n].fill(0.0);
    }

    /// Unscales one image `[6, n]` (any float, widened to f64) into a trajectory `[5, n]`
    /// in physical units, value by value with [`traj_core::weights::Scaling::unscale`]; the
    /// sixth row is dropped.
    pub fn unscale(&self, img: &[f64], traj: &mut [f64]) {
        let n = img.len() / 6;
        let core = self.to_core();
        for row in 0..5 {
            for k in 0..n {
                traj[row * n + k] = core.unscale(row, img[row * n + k]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_a_seeded_permutation() {
        let (train, test) = split_indices(1000, 2019, 0.1);
        assert_eq!((train.len(), test.len()), (900, 100));
        let mut all: Vec<usize> = train.iter().chain(&test).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..1000).collect::<Vec<_>>());
        assert_eq!(split_indices(1000, 2019, 0.1).1, test);
        assert_ne!(split_indices(1000, 2020, 0.1).1, test);
    }

    #[test]
    fn bad_config_is_an_error() {
        let mut cfg = DatasetConfig::paper(1);
        assert!(matches!(generate(&cfg), Err(DatasetError::Config(_))));
        cfg.nodes = 8;
        cfg.test_fraction = 1.5;
        assert!(matches!(generate(&cfg), Err(DatasetError::Config(_))));
        cfg.test_fraction = 0.1;
        cfg.first_departure_mjd2000 = 19_000.0; // past 2050
        assert!(matches!(generate(&cfg), Err(DatasetError::Solve { .. })));
    }

    #[test]
    fn small_grid_scales_into_unit_range() {
        let mut cfg = DatasetConfig::paper(16);
        cfg.departures = 5;
        let ds = generate(&cfg).unwrap();
        assert_eq!(ds.count() + ds.excluded, 5 * 76);
        let img = ds.scaled();
        assert_eq!(img.len(), ds.count() * 6 * 16);
        assert!(img.iter().all(|v| (0.0..=1.0).contains(v)));
        // The first node's time is 0 and the last is TOF / t_max.
        let last_t = img[15] as f64 * T_MAX_S;
        assert!((last_t - ds.problems[0].tof_days * DAY_S).abs() < 1.0);
        // The zero row stays zero.
        assert!(img[5 * 16..6 * 16].iter().all(|v| *v == 0.0));
        // Unscaling inverts scaling to f32 precision.
        let wide: Vec<f64> = img[..6 * 16].iter().map(|&v| f64::from(v)).collect();
        let mut back = vec![0.0; 5 * 16];
        ds.scaling().unscale(&wide, &mut back);
        for (row, range) in ds.ranges.iter().enumerate().skip(1) {
            for k in 0..16 {
                let (a, b) = (back[row * 16 + k], ds.trajectory(0)[row * 16 + k]);
                assert!((a - b).abs() <= 1e-7 * (range.max - range.min), "row {row}: {a} vs {b}");
            }
        }
    }
}
