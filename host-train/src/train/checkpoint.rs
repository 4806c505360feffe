//! Checkpoints: `RUN_DIR/checkpoint.safetensors` and `RUN_DIR/checkpoint.json`.
//!
//! The safetensors file holds, for every model variable `<name>` (the PyTorch state_dict
//! keys), `model.<name>`, `ema.<name>`, `adam_m.<name>` and `adam_v.<name>` (f32), plus
//! `meta.step` (int64 `[1]`: optimiser steps taken) and `meta.adam_t` (int64 `[1]`: Adam's t, the
//! step count of its bias correction; larger than `meta.step` when a fine-tune carried a
//! source run's moments; older checkpoints lack it and mean t = step). It is written to a
//! temporary file in the run folder, synced and renamed over the old one. `checkpoint.json`
//! (`{format, step, wall_s, saved_at_unix, reason}`) follows, also atomically; the step inside
//! the safetensors file is the authoritative one. No RNG state is needed: every draw of step
//! k is a function of (seed, k) (see [`super::data`]).

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use tch::{Device, Tensor};

use super::TrainError;

/// File names inside a run folder.
pub const WEIGHTS: &str = "checkpoint.safetensors";
/// The checkpoint's JSON summary.
pub const SUMMARY: &str = "checkpoint.json";
/// The checkpoint format version.
pub const FORMAT: u32 = 1;
/// The folder of a run's kept checkpoints (`keep_every`).
pub const KEPT: &str = "kept";

/// The folder [`keep`] writes for `step`: `RUN_DIR/kept/step-NNNNNNN`.
pub fn kept_dir(run_dir: &Path, step: u64) -> PathBuf {
    run_dir.join(KEPT).join(format!("step-{step:07}"))
}

/// Copies the run's current checkpoint (of `step`) with its `config.toml` and `scaling.json`
/// into [`kept_dir`], a run folder of its own. The copy is made in a temporary folder beside it
/// and renamed into place, so a kept folder is whole or absent; an existing one is replaced.
pub fn keep(run_dir: &Path, step: u64) -> Result<PathBuf, TrainError> {
    let dest = kept_dir(run_dir, step);
    let parent = run_dir.join(KEPT);
    fs::create_dir_all(&parent).map_err(io(&parent))?;
    let tmp = tempfile::Builder::new()
        .prefix(".step-")
        .tempdir_in(&parent)
        .map_err(io(&parent))?;
    for name in ["config.toml", "scaling.json", WEIGHTS, SUMMARY] {
        let from = run_dir.join(name);
        fs::copy(&from, tmp.path().join(name)).map_err(io(&from))?;
    }
    if dest.exists() {
        fs::remove_dir_all(&dest).map_err(io(&dest))?;
    }
    let kept = tmp.keep();
    fs::rename(&kept, &dest).map_err(io(&dest))?;
    Ok(dest)
}

/// The tensors of one checkpoint, by group.
pub struct Checkpoint {
    /// Steps taken.
    pub step: u64,
    /// Adam's t (bias correction), `step` where the checkpoint predates `meta.adam_t`.
    pub adam_t: u64,
    /// `model.*`, `ema.*`, `adam_m.*`, `adam_v.*` without the prefix, by name.
    pub groups: HashMap<String, HashMap<String, Tensor>>,
}

impl Checkpoint {
    /// The tensor `<group>.<name>`.
    pub fn get(&self, group: &str, name: &str, path: &Path) -> Result<&Tensor, TrainError> {
        self.groups
            .get(group)
            .and_then(|g| g.get(name))
            .ok_or_else(|| TrainError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("no tensor {group}.{name}"),
            })
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

/// Writes the checkpoint of `step`: `groups` maps a prefix to (names, tensors) in the same
/// order; `adam_t` is Adam's step count. `extra` is merged into checkpoint.json.
pub fn save(
    run_dir: &Path,
    step: u64,
    adam_t: u64,
    groups: &[(&str, &[String], &[Tensor])],
    extra: serde_json::Value,
) -> Result<(), TrainError> {
    let mut named: Vec<(String, Tensor)> = Vec::new();
    for (prefix, names, tensors) in groups {
        assert_eq!(names.len(), tensors.len());
        for (n, t) in names.iter().zip(tensors.iter()) {
            named.push((format!("{prefix}.{n}"), t.detach().to_device(Device::Cpu).contiguous()));
        }
    }
    named.push(("meta.step".into(), Tensor::from_slice(&[step as i64])));
    named.push(("meta.adam_t".into(), Tensor::from_slice(&[adam_t as i64])));
    let path = run_dir.join(WEIGHTS);
    let tmp: PathBuf = run_dir.join(format!(".{WEIGHTS}.tmp-{}", std::process::id()));
    let result = Tensor::write_safetensors(&named, &tmp)
        .map_err(|e| TrainError::Checkpoint {
            path: tmp.clone(),
            message: e.to_string(),
        })
        .and_then(|()| fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io(&tmp)))
        .and_then(|()| fs::rename(&tmp, &path).map_err(io(&path)));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result?;
    if let Ok(d) = fs::File::open(run_dir) {
        let _ = d.sync_all();
    }
    let mut summary = serde_json::json!({ "format": FORMAT, "step": step, "weights": WEIGHTS });
    if let (Some(s), serde_json::Value::Object(e)) = (summary.as_object_mut(), extra) {
        s.extend(e);
    }
    let json_path = run_dir.join(SUMMARY);
    crate::atomic::write_atomic(
        &json_path,
        format!("{}\n", serde_json::to_string_pretty(&summary).unwrap()).as_bytes(),
    )
    .map_err(io(&json_path))
}

/// Reads `RUN_DIR/checkpoint.safetensors`.
pub fn load(run_dir: &Path) -> Result<Checkpoint, TrainError> {
    let path = run_dir.join(WEIGHTS);
    if !path.is_file() {
        return Err(TrainError::Checkpoint {
            path,
            message: "no checkpoint here (not a training run folder?)".into(),
        });
    }
    let tensors = Tensor::read_safetensors(&path).map_err(|e| {
        // tch's message repeats the path before the safetensors reason; keep the reason.
        let text = e.to_string();
        let reason = text.lines().next().unwrap_or("").rsplit(": ").next().unwrap_or("");
        TrainError::Checkpoint {
            path: path.clone(),
            message: format!("truncated or corrupted, not a readable safetensors file ({reason})"),
        }
    })?;
    let mut groups: HashMap<String, HashMap<String, Tensor>> = HashMap::new();
    let mut step = None;
    let mut adam_t = None;
    for (name, t) in tensors {
        if name == "meta.step" {
            step = Some(t.int64_value(&[0]) as u64);
            continue;
        }
        if name == "meta.adam_t" {
            adam_t = Some(t.int64_value(&[0]) as u64);
            continue;
        }
        let Some((group, rest)) = name.split_once('.') else {
            return Err(TrainError::Checkpoint {
                path,
                message: format!("unexpected tensor name {name:?}"),
            });
        };
        groups.entry(group.to_string()).or_default().insert(rest.to_string(), t);
    }
    let step = step.ok_or_else(|| TrainError::Checkpoint {
        path: path.clone(),
        message: "no meta.step".into(),
    })?;
    Ok(Checkpoint {
        step,
        adam_t: adam_t.unwrap_or(step),
        groups,
    })
}
