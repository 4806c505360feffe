//! The training data and the per-step randomness.
//!
//! Every random draw of step k (1-based) comes from SplitMix64 streams keyed by (seed, k), so
//! a resumed run needs only the step counter: the batch is positions `(k-1) B .. k B` of an
//! endless stream of epoch permutations of the training split (epoch e shuffled by
//! Fisher-Yates from (seed, e); batches run across epoch boundaries, so every batch is full);
//! the noise levels and the Gaussian noise (Box-Muller) come from (seed, k). Noise is drawn
//! on the host and copied to the device, so CPU and CUDA runs see the same numbers.

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use super::TrainError;
use super::config::{LevelCurriculum, LevelFocus};
use crate::dataset::{Scaling, SplitMix64};

/// Domain tags of the streams.
const TAG_EPOCH: u64 = 0x4550_4f43_4800_0001;
const TAG_STEP: u64 = 0x5354_4550_0000_0002;
const TAG_EVAL: u64 = 0x4556_414c_0000_0003;
const TAG_INIT: u64 = 0x494e_4954_0000_0004;

/// A SplitMix64 stream for (seed, tag, index).
pub fn stream(seed: u64, tag: u64, index: u64) -> SplitMix64 {
    let mut a = SplitMix64::new(seed ^ tag);
    let k = a.next_u64() ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    let mut b = SplitMix64::new(k);
    SplitMix64::new(b.next_u64())
}

/// The libtorch seed for the initial weights.
pub fn init_seed(seed: u64) -> i64 {
    (stream(seed, TAG_INIT, 0).next_u64() >> 1) as i64
}

/// Uniform in [0, 1) with 53 bits.
fn uniform(r: &mut SplitMix64) -> f64 {
    (r.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `count` standard normals (Box-Muller on SplitMix64), as f32.
pub fn normals(r: &mut SplitMix64, count: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(count + 1);
    while out.len() < count {
        let u1 = 1.0 - uniform(r); // (0, 1]
        let u2 = uniform(r);
        let rad = (-2.0 * u1.ln()).sqrt();
        let th = 2.0 * std::f64::consts::PI * u2;
        out.push((rad * th.cos()) as f32);
        out.push((rad * th.sin()) as f32);
    }
    out.truncate(count);
    out
}

/// Noise levels (indices into the schedule) and noise for one batch.
pub struct Draw {
    /// Level index per sample.
    pub labels: Vec<i64>,
    /// Standard normal noise, `[B, 1, rows, n]` flattened.
    pub noise: Vec<f32>,
}

/// The draws of one batch from a stream.
pub fn draw(r: &mut SplitMix64, batch: usize, levels: usize, per_sample: usize, focus: LevelFocus) -> Draw {
    let labels = (0..batch)
        .map(|_| {
            // Without a focus the stream is exactly the plain uniform draw (older runs resume
            // unchanged); with one, each label first draws whether it is focused.
            if focus.fraction > 0.0 && uniform(r) < focus.fraction {
                let first = focus.min_level.min(levels - 1);
                (first as u64 + r.below((levels - first) as u64)) as i64
            } else {
                r.below(levels as u64) as i64
            }
        })
        .collect();
    let noise = normals(r, batch * per_sample);
    Draw { labels, noise }
}

/// The level/noise draw of step `step` (1-based): inside the `curriculum`, uniform over its
/// large sigmas; after it, over all `levels` as `focus` says.
pub fn step_draw(
    seed: u64,
    step: u64,
    batch: usize,
    levels: usize,
    per_sample: usize,
    focus: LevelFocus,
    curriculum: LevelCurriculum,
) -> Draw {
    let r = &mut stream(seed, TAG_STEP, step);
    let active = curriculum.levels_at(step, levels);
    if active < levels {
        draw(r, batch, active, per_sample, LevelFocus::default())
    } else {
        draw(r, batch, levels, per_sample, focus)
    }
}

/// The fixed draw of the held-out batch (levels uniform over all `levels`, whatever the
/// training focus, so that test losses stay comparable across runs).
pub fn eval_draw(seed: u64, batch: usize, levels: usize, per_sample: usize) -> Draw {
    draw(
        &mut stream(seed, TAG_EVAL, 0),
        batch,
        levels,
        per_sample,
        LevelFocus::default(),
    )
}

/// Batch indices into the training split from the endless stream of epoch permutations.
pub struct Batcher {
    seed: u64,
    count: usize,
    epoch: u64,
    perm: Vec<usize>,
}

impl Batcher {
    /// Over `count` training images.
    pub fn new(seed: u64, count: usize) -> Batcher {
        assert!(count > 0);
        let mut b = Batcher {
            seed,
            count,
            epoch: u64::MAX,
            perm: Vec::new(),
        };
        b.load(0);
        b
    }

    fn load(&mut self, epoch: u64) {
        if self.epoch == epoch {
            return;
        }
        let mut idx: Vec<usize> = (0..self.count).collect();
        let mut r = stream(self.seed, TAG_EPOCH, epoch);
        for i in (1..self.count).rev() {
            let j = r.below(i as u64 + 1) as usize;
            idx.swap(i, j);
        }
        self.perm = idx;
        self.epoch = epoch;
    }

    /// The indices of step `step` (1-based) for batch size `batch`.
    pub fn indices(&mut self, step: u64, batch: usize) -> Vec<i64> {
        let start = (step - 1) as u128 * batch as u128;
        (0..batch as u128)
            .map(|k| {
                let pos = start + k;
                self.load((pos / self.count as u128) as u64);
                self.perm[(pos % self.count as u128) as usize] as i64
            })
            .collect()
    }
}

/// A dataset folder loaded for training.
pub struct TrainData {
    /// Training images `[N_train, 1, rows, n]` (f32, on the device).
    pub train: Tensor,
    /// Test images `[N_test, 1, rows, n]` (f32, on the device).
    pub test: Tensor,
    /// `t_max_s`, `ranges`, `nodes`, `family` and `rows` of meta.json, as they were.
    pub scaling_json: serde_json::Value,
    /// The scaling.
    pub scaling: Scaling,
    /// The problem family of the images.
    pub family: traj_core::family::Family,
    /// Image rows (the family's).
    pub rows: i64,
}

fn bad(path: &Path, m: impl Into<String>) -> TrainError {
    TrainError::Dataset {
        path: path.to_path_buf(),
        message: m.into(),
    }
}

/// Reads `meta.json` and `scaled.npy` of `dir` for a model of `nodes` nodes.
pub fn load(dir: &Path, nodes: i64, device: Device) -> Result<TrainData, TrainError> {
    if !dir.is_dir() {
        return Err(bad(
            dir,
            "no such dataset folder (make one with `traj dataset --nodes N --out DIR`)",
        ));
    }
    let meta_path = dir.join("meta.json");
    let text = std::fs::read_to_string(&meta_path).map_err(|e| TrainError::Io {
        path: meta_path.clone(),
        source: e,
    })?;
    let meta: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(&meta_path, e.to_string()))?;
    let scaling = Scaling::from_meta(&meta).map_err(|e| bad(&meta_path, e.to_string()))?;
    let family = crate::dataset::family_of(&meta).map_err(|e| bad(&meta_path, e.to_string()))?;
    let rows = family.rows().len();
    if meta["rows"].as_u64().is_some_and(|r| r != rows as u64) {
        return Err(bad(&meta_path, format!("rows must be {rows} for the {family} family")));
    }
    let meta_nodes = meta["nodes"].as_i64().ok_or_else(|| bad(&meta_path, "no nodes"))?;
    if meta_nodes != nodes {
        return Err(TrainError::Config(format!(
            "the dataset {} has {meta_nodes} nodes but the model has {nodes} (set model.nodes or pick another dataset)",
            dir.display()
        )));
    }
    let split = |name: &str| -> Result<Vec<i64>, TrainError> {
        meta["split"][name]
            .as_array()
            .ok_or_else(|| bad(&meta_path, format!("no split.{name}")))?
            .iter()
            .map(|v| {
                v.as_i64()
                    .ok_or_else(|| bad(&meta_path, format!("split.{name}: not an index")))
            })
            .collect()
    };
    let (train_idx, test_idx) = (split("train")?, split("test")?);
    let npy_path: PathBuf = dir.join("scaled.npy");
    let arr = crate::npy::read_f32(&npy_path).map_err(|e| bad(&npy_path, e.to_string()))?;
    let n = nodes as usize;
    if arr.shape.len() != 4 || arr.shape[1..] != [1, rows, n] {
        return Err(bad(
            &npy_path,
            format!("expected shape [count, 1, {rows}, {n}], got {:?}", arr.shape),
        ));
    }
    let count = arr.shape[0] as i64;
    if train_idx.is_empty() || train_idx.iter().chain(&test_idx).any(|&i| i < 0 || i >= count) {
        return Err(bad(
            &meta_path,
            format!("split indices must be in 0..{count} and the training split non-empty"),
        ));
    }
    let rows = rows as i64;
    let all = Tensor::from_slice(&arr.data).reshape([count, 1, rows, nodes]);
    let take = |idx: &[i64]| all.index_select(0, &Tensor::from_slice(idx)).to_device(device);
    let mut scaling_json = serde_json::json!({ "t_max_s": meta["t_max_s"], "ranges": meta["ranges"], "nodes": nodes });
    // Ballistic runs keep the scaling.json they always had; others name their family.
    if family != traj_core::family::Family::BallisticPlanar {
        scaling_json["family"] = family.name().into();
        scaling_json["rows"] = rows.into();
        if let Some(w) = crate::dataset::window_of(&meta) {
            scaling_json["window"] = crate::dataset::window_json(&w);
        }
    }
    Ok(TrainData {
        train: take(&train_idx),
        test: take(&test_idx),
        scaling_json,
        scaling,
        family,
        rows,
    })
}

/// `[B, 1, rows, n]` f32 on `device` from host data.
pub fn to_image(data: &[f32], batch: usize, rows: i64, nodes: i64, device: Device) -> Tensor {
    Tensor::from_slice(data)
        .reshape([batch as i64, 1, rows, nodes])
        .to_device(device)
        .to_kind(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_are_epoch_permutations_and_repeatable() {
        let mut b = Batcher::new(7, 10);
        let mut seen: Vec<i64> = (1..=5).flat_map(|s| b.indices(s, 2)).collect();
        seen.sort();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        // Across the boundary: step 4 with batch 3 spans epochs 0 and 1.
        let x = Batcher::new(7, 10).indices(4, 3);
        let mut fresh = Batcher::new(7, 10);
        fresh.indices(9, 3);
        assert_eq!(fresh.indices(4, 3), x);
    }

    #[test]
    fn normals_have_unit_moments() {
        let z = normals(&mut stream(1, TAG_STEP, 3), 100_001);
        assert_eq!(z.len(), 100_001);
        let m: f64 = z.iter().map(|&v| f64::from(v)).sum::<f64>() / z.len() as f64;
        let v: f64 = z.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / z.len() as f64;
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.02, "{m} {v}");
        let (off, none) = (LevelFocus::default(), LevelCurriculum::default());
        assert_eq!(
            step_draw(5, 9, 4, 10, 3, off, none).noise,
            step_draw(5, 9, 4, 10, 3, off, none).noise
        );
        assert_ne!(
            step_draw(5, 9, 4, 10, 3, off, none).noise,
            step_draw(5, 10, 4, 10, 3, off, none).noise
        );
    }

    #[test]
    fn a_level_focus_draws_that_fraction_from_the_small_sigmas() {
        let focus = LevelFocus {
            min_level: 75,
            fraction: 0.5,
        };
        let d = step_draw(3, 1, 20_000, 100, 1, focus, LevelCurriculum::default());
        // Half the batch from 75..100, half uniform over 0..100: P(label >= 75) = 0.5 + 0.5/4.
        let high = d.labels.iter().filter(|&&l| l >= 75).count() as f64 / 20_000.0;
        assert!((high - 0.625).abs() < 0.015, "{high}");
        assert!(d.labels.iter().all(|&l| (0..100).contains(&l)));
        // Off, the draw is the plain uniform one, so older runs resume unchanged.
        let plain = draw(&mut stream(3, TAG_STEP, 1), 64, 100, 1, LevelFocus::default());
        let mut r = stream(3, TAG_STEP, 1);
        let uniform: Vec<i64> = (0..64).map(|_| r.below(100) as i64).collect();
        assert_eq!(plain.labels, uniform);
    }

    #[test]
    fn a_level_curriculum_trains_the_large_sigmas_first() {
        let curriculum = LevelCurriculum { steps: 10, levels: 30 };
        let focus = LevelFocus {
            min_level: 90,
            fraction: 0.5,
        };
        // Inside: uniform over the 30 largest sigmas only, the focus not applied.
        for step in [1, 10] {
            let d = step_draw(4, step, 5_000, 100, 1, focus, curriculum);
            assert!(d.labels.iter().all(|&l| (0..30).contains(&l)), "step {step}");
            assert!(d.labels.contains(&29));
        }
        // After: all 100 levels with the focus, the same draw as a run without a curriculum.
        let after = step_draw(4, 11, 5_000, 100, 1, focus, curriculum);
        assert_eq!(
            after.labels,
            step_draw(4, 11, 5_000, 100, 1, focus, LevelCurriculum::default()).labels
        );
        let high = after.labels.iter().filter(|&&l| l >= 90).count() as f64 / 5_000.0;
        assert!((high - 0.55).abs() < 0.03, "{high}");
    }
}
