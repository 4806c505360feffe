//! The dataset folder that samples are judged against (`traj dataset --out DIR`):
//! `meta.json` (ranges, grid, split, per-row departure and time of flight) and
//! `trajectories.npy`.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::dataset::ROW_NAMES;
use crate::npy;

/// A dataset folder that cannot be judged against.
#[derive(Debug)]
pub enum ReferenceError {
    /// A file could not be read.
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `trajectories.npy` is not a valid .npy file.
    Npy {
        /// The file.
        path: PathBuf,
        /// Why.
        source: npy::NpyError,
    },
    /// A file reads but does not hold a dataset (the message says what is wrong).
    NotADataset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

impl fmt::Display for ReferenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReferenceError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            ReferenceError::Npy { path, source } => write!(f, "{}: {source}", path.display()),
            ReferenceError::NotADataset { path, why } => write!(f, "{}: {why}", path.display()),
        }
    }
}

impl std::error::Error for ReferenceError {}

/// What the evaluation needs from a dataset folder.
#[derive(Clone, Debug)]
pub struct Reference {
    /// The folder.
    pub dir: PathBuf,
    /// Nodes per transfer.
    pub nodes: usize,
    /// Transfers in the dataset.
    pub count: usize,
    /// Every transfer, `[count, 5, nodes]`.
    pub trajectories: Vec<f64>,
    /// Dataset-wide (min, max) of each row t, x, y, vx, vy.
    pub ranges: [(f64, f64); 5],
    /// The grid's times of flight, days.
    pub tof_grid_days: Vec<f64>,
    /// The grid's departure epochs, MJD2000 days (daily).
    pub departure_grid_mjd2000: Vec<f64>,
    /// Indices of the training transfers.
    pub train: Vec<usize>,
    /// Indices of the held-out transfers.
    pub test: Vec<usize>,
    /// Departure epoch of each transfer, MJD2000 days.
    pub departure_mjd2000: Vec<f64>,
    /// Time of flight of each transfer, days.
    pub tof_days: Vec<f64>,
}

#[derive(Deserialize)]
struct Meta {
    count: usize,
    nodes: usize,
    ranges: std::collections::BTreeMap<String, [f64; 2]>,
    grid: Grid,
    split: Split,
    rows: Rows,
}

#[derive(Deserialize)]
struct Grid {
    first_departure_mjd2000: f64,
    departures: u32,
    tof_days: Vec<f64>,
}

#[derive(Deserialize)]
struct Split {
    #[serde(default)]
    train: Vec<usize>,
    test: Vec<usize>,
}

#[derive(Deserialize)]
struct Rows {
    departure_mjd2000: Vec<f64>,
    tof_days: Vec<f64>,
}

/// The node count a dataset folder's `meta.json` declares (a cheap check before loading).
pub fn folder_nodes(dir: &Path) -> Result<usize, ReferenceError> {
    #[derive(Deserialize)]
    struct Nodes {
        nodes: usize,
    }
    let path = dir.join("meta.json");
    let bytes = std::fs::read(&path).map_err(|source| ReferenceError::Io {
        path: path.clone(),
        source,
    })?;
    let m: Nodes = serde_json::from_slice(&bytes).map_err(|e| ReferenceError::NotADataset {
        path: path.clone(),
        why: format!("not a dataset's meta.json: {e}"),
    })?;
    Ok(m.nodes)
}

impl Reference {
    /// Loads and checks a dataset folder.
    pub fn load(dir: &Path) -> Result<Reference, ReferenceError> {
        let meta_path = dir.join("meta.json");
        let bad = |why: String| ReferenceError::NotADataset {
            path: meta_path.clone(),
            why,
        };
        let bytes = std::fs::read(&meta_path).map_err(|source| ReferenceError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta: Meta = serde_json::from_slice(&bytes).map_err(|e| bad(format!("not a dataset's meta.json: {e}")))?;
        let mut ranges = [(0.0, 0.0); 5];
        for (r, name) in ranges.iter_mut().zip(ROW_NAMES) {
            let [lo, hi] = *meta
                .ranges
                .get(name)
                .ok_or_else(|| bad(format!("ranges.{name} missing")))?;
            if !(lo.is_finite() && hi.is_finite() && hi >= lo) {
                return Err(bad(format!("ranges.{name} = [{lo}, {hi}] is not a range")));
            }
            *r = (lo, hi);
        }
        if meta.rows.departure_mjd2000.len() != meta.count || meta.rows.tof_days.len() != meta.count {
            return Err(bad(format!(
                "rows hold {} / {} entries for {} transfers",
                meta.rows.departure_mjd2000.len(),
                meta.rows.tof_days.len(),
                meta.count
            )));
        }
        if let Some(&i) = meta
            .split
            .test
            .iter()
            .chain(&meta.split.train)
            .find(|&&i| i >= meta.count)
        {
            return Err(bad(format!("split index {i} out of range (count {})", meta.count)));
        }
        if meta.split.test.is_empty() {
            return Err(bad("no held-out transfers (split.test is empty)".into()));
        }
        if meta.grid.tof_days.is_empty() || meta.grid.departures == 0 || !meta.grid.first_departure_mjd2000.is_finite()
        {
            return Err(bad("empty grid".into()));
        }

        let traj_path = dir.join("trajectories.npy");
        let arr = npy::read_f64(&traj_path).map_err(|source| ReferenceError::Npy {
            path: traj_path.clone(),
            source,
        })?;
        if arr.shape != [meta.count, 5, meta.nodes] {
            return Err(ReferenceError::NotADataset {
                why: format!(
                    "shape {:?}, but meta.json says [{}, 5, {}]",
                    arr.shape, meta.count, meta.nodes
                ),
                path: traj_path,
            });
        }
        let first = meta.grid.first_departure_mjd2000;
        Ok(Reference {
            dir: dir.to_path_buf(),
            nodes: meta.nodes,
            count: meta.count,
            trajectories: arr.data,
            ranges,
            tof_grid_days: meta.grid.tof_days,
            departure_grid_mjd2000: (0..meta.grid.departures).map(|d| first + f64::from(d)).collect(),
            train: meta.split.train,
            test: meta.split.test,
            departure_mjd2000: meta.rows.departure_mjd2000,
            tof_days: meta.rows.tof_days,
        })
    }

    /// Transfer `i` as `[5, nodes]` values.
    pub fn trajectory(&self, i: usize) -> &[f64] {
        let per = 5 * self.nodes;
        &self.trajectories[i * per..(i + 1) * per]
    }

    /// The held-out transfers, `[test.len(), 5, nodes]`.
    pub fn held_out(&self) -> Vec<f64> {
        self.gather(&self.test)
    }

    /// The transfers `indices`, `[indices.len(), 5, nodes]`.
    pub fn gather(&self, indices: &[usize]) -> Vec<f64> {
        indices
            .iter()
            .flat_map(|&i| self.trajectory(i).iter().copied())
            .collect()
    }

    /// The departure search window: the grid's first to last departure, MJD2000 days.
    pub fn departure_window(&self) -> (f64, f64) {
        let g = &self.departure_grid_mjd2000;
        (g[0], g[g.len() - 1])
    }
}
