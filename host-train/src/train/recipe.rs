//! A training recipe: a chain of `traj train` stages that `traj train-and-export` runs end to
//! end, each stage resumable from its checkpoint.
//!
//! A recipe is TOML (`configs/recipe-*.toml`):
//!
//! ```toml
//! nodes = 64            # the dataset's node count
//! samples = 1000        # samples drawn and evaluated at the end
//! # levels_every = 8    # optional: sample every k-th level (cheap presets)
//!
//! [[stage]]
//! name = "base"
//! config = "default.toml"      # a training configuration, relative to the recipe
//! steps = 20000                # the stage's total (its learning-rate schedule's length)
//! lr = 1e-3                    # optional overrides, as `traj train` flags
//!
//! [[stage]]
//! name = "fine-tune"
//! config = "fine-tune.toml"
//! init_from_previous = true    # start from the previous stage's EMA weights
//! init_adam = true             # ... and its Adam moments
//! steps = 11000
//! stop_at = 5558               # stop early; the schedule still runs to `steps`
//!
//! [[stage]]
//! name = "fine-tune-continued"
//! continue = true              # continue the previous stage's run to a new total
//! steps = 9500
//! ```
//!
//! A stage that starts a run (`config` given) gets its own run folder; a `continue` stage is
//! a further segment of the run before it, in the same folder, like `traj train --resume DIR
//! --steps N`. [`next_segment`] decides from a run folder's checkpoint which of its segments
//! still has to run, so a stopped chain picks up where it was.

use std::path::Path;

use serde::Deserialize;

/// Why a recipe cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub struct RecipeError(pub String);

impl std::fmt::Display for RecipeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "recipe: {}", self.0)
    }
}

impl std::error::Error for RecipeError {}

/// A whole recipe.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// The problem family of the dataset and the model ([`traj_core::family::Family::name`]:
    /// `"ballistic planar"`, the default, or `"low-thrust"`).
    #[serde(default)]
    pub family: Option<String>,
    /// Extra arguments of the dataset command when the dataset is generated (`traj dataset`,
    /// or `traj low-thrust dataset` for the low-thrust family), e.g. a smaller grid.
    #[serde(default)]
    pub dataset_args: Vec<String>,
    /// The dataset's node count.
    pub nodes: usize,
    /// Samples drawn and evaluated after the last stage (for the low-thrust family: the
    /// held-out requests drawn by the benchmark).
    pub samples: usize,
    /// Sample every k-th noise level (default: every level, the model's own schedule).
    #[serde(default)]
    pub levels_every: Option<usize>,
    /// The stages in order.
    #[serde(rename = "stage")]
    pub stages: Vec<Stage>,
}

/// One stage: a new run (`config`) or a further segment of the previous one (`continue`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// Name: lowercase letters, digits, `-` and `.`; names the run folder.
    pub name: String,
    /// Training configuration file, relative to the recipe (a new run).
    #[serde(default)]
    pub config: Option<String>,
    /// Continue the previous stage's run folder to a new total `steps`.
    #[serde(default, rename = "continue")]
    pub continues: bool,
    /// Start from the previous stage's EMA weights (`traj train --init-from`).
    #[serde(default)]
    pub init_from_previous: bool,
    /// Also carry the previous stage's Adam moments (`--init-adam`).
    #[serde(default)]
    pub init_adam: bool,
    /// The run's total optimiser steps for this segment (`--steps`).
    pub steps: u64,
    /// Stop after this step; the schedule still runs to `steps` (`--stop-at`).
    #[serde(default)]
    pub stop_at: Option<u64>,
    /// `--lr`.
    #[serde(default)]
    pub lr: Option<f64>,
    /// `--lr-schedule`: constant or cosine.
    #[serde(default)]
    pub lr_schedule: Option<String>,
    /// `--warmup-steps`.
    #[serde(default)]
    pub warmup_steps: Option<u64>,
    /// `--focus-min-level` (with `focus_fraction`; either alone takes the other from the
    /// configuration's `[level_focus]`).
    #[serde(default)]
    pub focus_min_level: Option<usize>,
    /// `--focus-fraction`.
    #[serde(default)]
    pub focus_fraction: Option<f64>,
}

impl Stage {
    /// The step this segment ends at: `stop_at`, else `steps`.
    pub fn end_step(&self) -> u64 {
        self.stop_at.unwrap_or(self.steps)
    }
}

impl Recipe {
    /// Parses and checks a recipe.
    pub fn parse(text: &str) -> Result<Recipe, RecipeError> {
        let r: Recipe = toml::from_str(text).map_err(|e| RecipeError(e.to_string()))?;
        r.check()?;
        Ok(r)
    }

    /// The recipe's problem family (ballistic planar when it names none).
    pub fn family(&self) -> Result<traj_core::family::Family, RecipeError> {
        match &self.family {
            None => Ok(traj_core::family::Family::BallisticPlanar),
            Some(name) => traj_core::family::Family::from_name(name).ok_or_else(|| {
                RecipeError(format!(
                    "family {name:?}: expected \"ballistic planar\" or \"low-thrust\""
                ))
            }),
        }
    }

    fn check(&self) -> Result<(), RecipeError> {
        let bad = |m: String| Err(RecipeError(m));
        self.family()?;
        if self.stages.is_empty() {
            return bad("no [[stage]]".into());
        }
        if self.nodes < 2 || self.samples == 0 || self.levels_every == Some(0) {
            return bad(format!(
                "need nodes >= 2, samples >= 1 and levels_every >= 1, got {}, {}, {:?}",
                self.nodes, self.samples, self.levels_every
            ));
        }
        let mut previous_steps = 0;
        for (i, s) in self.stages.iter().enumerate() {
            let valid_name = !s.name.is_empty()
                && s.name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '.');
            if !valid_name {
                return bad(format!(
                    "stage {}: name {:?} must be lowercase letters, digits, '-' and '.'",
                    i + 1,
                    s.name
                ));
            }
            if self.stages[..i].iter().any(|t| t.name == s.name) {
                return bad(format!("stage {:?} appears twice", s.name));
            }
            let at = |m: &str| RecipeError(format!("stage {:?}: {m}", s.name));
            if s.steps == 0 || s.stop_at.is_some_and(|e| e == 0 || e >= s.steps) {
                return Err(at("need steps >= 1 and 0 < stop_at < steps"));
            }
            if s.continues {
                let overrides = s.config.is_some()
                    || s.init_from_previous
                    || s.init_adam
                    || s.lr.is_some()
                    || s.lr_schedule.is_some()
                    || s.warmup_steps.is_some()
                    || s.focus_min_level.is_some()
                    || s.focus_fraction.is_some();
                if i == 0 {
                    return Err(at("the first stage cannot continue a run"));
                }
                if overrides {
                    return Err(at(
                        "a continue stage takes only steps and stop_at (the run keeps its configuration)",
                    ));
                }
                if s.end_step() <= previous_steps {
                    return Err(at(&format!(
                        "continues a run already at step {previous_steps}: end past it"
                    )));
                }
            } else {
                if s.config.is_none() {
                    return Err(at("give config = \"FILE\" (or continue = true)"));
                }
                if i == 0 && (s.init_from_previous || s.init_adam) {
                    return Err(at("the first stage has no previous stage to start from"));
                }
                if s.init_adam && !s.init_from_previous {
                    return Err(at("init_adam needs init_from_previous"));
                }
            }
            if let Some(f) = s.lr_schedule.as_deref()
                && f != "constant"
                && f != "cosine"
            {
                return Err(at(&format!("lr_schedule must be constant or cosine, got {f:?}")));
            }
            previous_steps = s.end_step();
        }
        Ok(())
    }

    /// The stages grouped by run folder: `(index of the stage that starts the run, its
    /// segments)`, in order.
    pub fn runs(&self) -> Vec<(usize, &[Stage])> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..=self.stages.len() {
            if i == self.stages.len() || !self.stages[i].continues {
                out.push((start, &self.stages[start..i]));
                start = i;
            }
        }
        out
    }
}

/// Where a run folder stands: its checkpoint's step and the total its `config.toml` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunState {
    /// Optimiser steps taken (the checkpoint's).
    pub step: u64,
    /// The run's configured total (`steps` in its `config.toml`).
    pub total: u64,
}

/// Reads a run folder's state; `None` when it holds no checkpoint yet.
pub fn run_state(run_dir: &Path) -> Result<Option<RunState>, super::TrainError> {
    if !run_dir.join("checkpoint.json").is_file() {
        return Ok(None);
    }
    // The step inside the safetensors file is the authoritative one.
    let step = super::checkpoint::load(run_dir)?.step;
    let cfg = super::read_run_config(run_dir)?;
    Ok(Some(RunState { step, total: cfg.steps }))
}

/// The first segment of a run that still has to run, given the folder's state (`None`: a
/// fresh folder). A segment is done when the run got past its end, or stands at its end with
/// its total, or already holds the total of a later segment.
pub fn next_segment(segments: &[Stage], state: Option<RunState>) -> Option<usize> {
    let Some(s) = state else { return Some(0) };
    (0..segments.len()).find(|&j| {
        let seg = &segments[j];
        let later_total = segments[j + 1..].iter().any(|t| t.steps == s.total);
        let done = s.step > seg.end_step() || (s.step == seg.end_step() && s.total == seg.steps) || later_total;
        !done
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHAIN: &str = r#"
nodes = 16
samples = 4
[[stage]]
name = "base"
config = "a.toml"
steps = 30
[[stage]]
name = "ft"
config = "b.toml"
init_from_previous = true
steps = 20
stop_at = 10
[[stage]]
name = "ft-continued"
continue = true
steps = 24
[[stage]]
name = "ft2"
config = "b.toml"
init_from_previous = true
init_adam = true
steps = 5
"#;

    #[test]
    fn runs_group_continue_stages_with_their_run() {
        let r = Recipe::parse(CHAIN).unwrap();
        let runs = r.runs();
        let shape: Vec<(usize, usize)> = runs.iter().map(|(i, s)| (*i, s.len())).collect();
        assert_eq!(shape, [(0, 1), (1, 2), (3, 1)]);
    }

    #[test]
    fn the_next_segment_follows_the_checkpoint() {
        let r = Recipe::parse(CHAIN).unwrap();
        let segs = r.runs()[1].1;
        let at = |step, total| Some(RunState { step, total });
        assert_eq!(next_segment(segs, None), Some(0));
        assert_eq!(next_segment(segs, at(7, 20)), Some(0)); // stopped inside the first segment
        assert_eq!(next_segment(segs, at(10, 20)), Some(1)); // at stop_at: continue to 24
        assert_eq!(next_segment(segs, at(10, 24)), Some(1)); // continued, stopped at once
        assert_eq!(next_segment(segs, at(17, 24)), Some(1));
        assert_eq!(next_segment(segs, at(24, 24)), None);
        let single = r.runs()[0].1;
        assert_eq!(next_segment(single, at(29, 30)), Some(0));
        assert_eq!(next_segment(single, at(30, 30)), None);
    }

    #[test]
    fn bad_recipes_are_refused_with_the_stage_named() {
        let cases = [
            ("nodes = 16\nsamples = 1\nstage = []\n", "no [[stage]]"),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\ncontinue = true\nsteps = 3\n",
                "first stage cannot continue",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nsteps = 3\n",
                "give config",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nconfig = \"x\"\nsteps = 3\nstop_at = 3\n",
                "stop_at < steps",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"A\"\nconfig = \"x\"\nsteps = 3\n",
                "lowercase",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nconfig = \"x\"\nsteps = 3\n[[stage]]\nname = \"b\"\ncontinue = true\nsteps = 2\n",
                "end past it",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nconfig = \"x\"\nsteps = 3\n[[stage]]\nname = \"b\"\ncontinue = true\nlr = 1.0\nsteps = 9\n",
                "takes only steps",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nconfig = \"x\"\nsteps = 3\nlr_schedule = \"step\"\n",
                "constant or cosine",
            ),
            (
                "nodes = 16\nsamples = 1\n[[stage]]\nname = \"a\"\nconfig = \"x\"\nsteps = 3\nspeed = 2\n",
                "unknown field",
            ),
        ];
        for (text, want) in cases {
            let e = Recipe::parse(text).expect_err(text);
            assert!(e.to_string().contains(want), "{text:?}: {e}");
        }
    }
}
