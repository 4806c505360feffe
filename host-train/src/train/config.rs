//! The training configuration: TOML on disk, command-line overrides on top, resolved before
//! training (noise levels fixed, values checked).
//!
//! A user file may give any subset of the fields; missing ones take the defaults of
//! [`TrainConfig::default`] (tables are merged key by key, so `[model]\nngf = 16` keeps
//! `nodes`). Unknown keys are errors. The `schedule` key is special: `"paper"` (the default:
//! the authors' levels for the model's node count, [`NoiseSchedule::paper`]), `"auto"`
//! (Song and Ermon's techniques 1, 2 and 4 on the training data, see [`super::sigmas`]), or a
//! table `{ sigma_max, sigma_min, levels }`. The resolved configuration written with a run
//! (`config.toml`) always has the table.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::model::ModelConfig;
use crate::schedule::{LangevinConfig, NoiseSchedule};

/// Learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// `lr` throughout (the paper).
    #[default]
    Constant,
    /// Cosine decay from `lr` (after warm-up) to `lr_min` at the last step (`steps`).
    Cosine,
}

/// Adam and its learning rate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Peak learning rate (the paper: 1e-4).
    pub lr: f64,
    /// Adam beta1 (0.9).
    pub beta1: f64,
    /// Adam beta2 (0.999).
    pub beta2: f64,
    /// Adam eps (1e-8), added after the bias-corrected square root.
    pub eps: f64,
    /// Learning-rate schedule (`"constant"`, the paper, or `"cosine"`).
    pub lr_schedule: LrSchedule,
    /// Linear warm-up from 0 over this many steps (0: none, the paper).
    pub warmup_steps: u64,
    /// Final learning rate of the cosine schedule.
    pub lr_min: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            lr_schedule: LrSchedule::Constant,
            warmup_steps: 0,
            lr_min: 0.0,
        }
    }
}

impl OptimConfig {
    /// The learning rate of step `step` (1-based) of `total`.
    pub fn lr_at(&self, step: u64, total: u64) -> f64 {
        let warm = if self.warmup_steps > 0 && step <= self.warmup_steps {
            step as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        let base = match self.lr_schedule {
            LrSchedule::Constant => self.lr,
            LrSchedule::Cosine => {
                let span = total.saturating_sub(self.warmup_steps).max(1) as f64;
                let done = (step.saturating_sub(self.warmup_steps) as f64 / span).clamp(0.0, 1.0);
                self.lr_min + 0.5 * (self.lr - self.lr_min) * (1.0 + (std::f64::consts::PI * done).cos())
            }
        };
        base * warm
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// A resolved training configuration (what `config.toml` of a run holds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Dataset folder from `traj dataset` (scaled.npy, meta.json).
    pub dataset: PathBuf,
    /// Total optimiser steps (the paper: 300,001).
    pub steps: u64,
    /// Batch size (128).
    pub batch: usize,
    /// EMA rate (0.999); the EMA weights are evaluated and sampled.
    pub ema_rate: f64,
    /// Write a checkpoint every this many steps (also at the end and on Ctrl-C).
    pub checkpoint_every: u64,
    /// Also keep a copy of the checkpoint every this many steps, in `RUN_DIR/kept/step-NNNNNNN`
    /// (each a run folder of its own that `traj sample --run` reads), for a quality-vs-steps
    /// curve (0: never, the default).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub keep_every: u64,
    /// Evaluate the EMA model's loss on the fixed held-out batch every this many steps (0: never).
    pub eval_every: u64,
    /// Size of the fixed held-out batch (at most the test split).
    pub eval_batch: usize,
    /// A metrics.csv row (and a plain progress line off a TTY) every this many steps.
    pub log_every: u64,
    /// Seed of everything random: initial weights, batches, noise levels and noise.
    pub seed: u64,
    /// `"auto"` (CUDA when available, else CPU), `"cpu"`, `"cuda"` or `"cuda:N"`.
    pub device: String,
    /// CPU threads of libtorch's intra-op pool.
    pub threads: usize,
    /// The network.
    pub model: ModelConfig,
    /// Noise levels (resolved).
    pub schedule: NoiseSchedule,
    /// Annealed Langevin settings for sampling (not used by training).
    pub langevin: LangevinConfig,
    /// Adam.
    pub optimizer: OptimConfig,
    /// Start from another run's EMA weights (fine-tuning): the model and its EMA both start
    /// from them, Adam and the step count start fresh. Absent: PyTorch's random init.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
    /// With `init_from`: also carry that run's Adam moments and Adam step count (its bias
    /// correction goes on from there), so a fine-tune with a changed schedule or loss starts
    /// without the fresh-optimiser transient. The step count and learning-rate schedule still
    /// start at 0.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub init_adam: bool,
    /// Draw some training noise levels from the small-sigma end only (absent: uniform over
    /// all levels, the paper's).
    #[serde(default, skip_serializing_if = "LevelFocus::is_off")]
    pub level_focus: LevelFocus,
    /// Train the large sigmas alone for the first steps (absent: every level from the first
    /// step, the paper's).
    #[serde(default, skip_serializing_if = "LevelCurriculum::is_off")]
    pub level_curriculum: LevelCurriculum,
}

/// A fraction `fraction` of each batch's noise levels drawn uniformly from
/// `min_level..L` (the small sigmas; level 0 is sigma_max), the rest from all L levels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelFocus {
    /// First focused level (0-based index into the schedule).
    pub min_level: usize,
    /// Fraction of the batch in the focus, in [0, 1] (0: off).
    pub fraction: f64,
}

impl LevelFocus {
    /// Whether the focus is off (`fraction == 0`).
    pub fn is_off(&self) -> bool {
        self.fraction == 0.0
    }
}

/// For optimiser steps `1..=steps`, every noise level is drawn uniformly from the `levels`
/// largest sigmas (indices `0..levels`; no focus); from step `steps + 1` on, from all L
/// levels as usual (with the focus, if any). The arcs' coarse shape is learnt first, before
/// the small sigmas take their share of each batch, as a base run at a larger sigma_L and a
/// fine-tune to the small one would do, in one run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelCurriculum {
    /// Optimiser steps at the start that train the large sigmas alone (0: off).
    pub steps: u64,
    /// How many of the largest sigmas they train, in `1..L`.
    pub levels: usize,
}

impl LevelCurriculum {
    /// Whether the curriculum is off (`steps == 0`).
    pub fn is_off(&self) -> bool {
        self.steps == 0
    }

    /// The number of levels step `step` (1-based) draws from, of `levels` in the schedule.
    pub fn levels_at(&self, step: u64, levels: usize) -> usize {
        if step <= self.steps {
            self.levels.min(levels)
        } else {
            levels
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            dataset: PathBuf::from("runs/dataset-64"),
            steps: 20_000,
            batch: 128,
            ema_rate: 0.999,
            checkpoint_every: 1000,
            keep_every: 0,
            eval_every: 500,
            eval_batch: 512,
            log_every: 50,
            seed: 2019,
            device: "auto".into(),
            threads: 2,
            model: ModelConfig { ngf: 8, nodes: 64 },
            schedule: NoiseSchedule::paper(64),
            langevin: LangevinConfig::default(),
            optimizer: OptimConfig::default(),
            init_from: None,
            init_adam: false,
            level_focus: LevelFocus::default(),
            level_curriculum: LevelCurriculum::default(),
        }
    }
}

/// Where the noise levels come from before resolution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScheduleSpec {
    /// The authors' levels for the node count.
    Paper,
    /// Techniques 1, 2 and 4 on the training data (sets `langevin.eps` too).
    Auto,
    /// Given explicitly.
    Explicit(NoiseSchedule),
}

impl ScheduleSpec {
    /// Parses `auto`, `paper` or `SIGMA_MAX,SIGMA_MIN,L` (the `--sigmas` flag).
    pub fn parse(text: &str) -> Result<ScheduleSpec, SigmasError> {
        match text.trim() {
            "auto" => return Ok(ScheduleSpec::Auto),
            "paper" => return Ok(ScheduleSpec::Paper),
            _ => {}
        }
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        let [a, b, l] = parts.as_slice() else {
            return Err(SigmasError::Form(text.to_owned()));
        };
        let num = |s: &str| s.parse::<f64>().map_err(|_| SigmasError::NotANumber(s.to_owned()));
        let levels = l.parse::<usize>().map_err(|_| SigmasError::Levels((*l).to_owned()))?;
        let s = NoiseSchedule {
            sigma_max: num(a)?,
            sigma_min: num(b)?,
            levels,
        };
        s.validate().map_err(SigmasError::Schedule)?;
        Ok(ScheduleSpec::Explicit(s))
    }
}

/// A `--sigmas` value that [`ScheduleSpec::parse`] refuses.
#[derive(Clone, Debug, PartialEq)]
pub enum SigmasError {
    /// Not `auto`, `paper` or three comma-separated values (the text).
    Form(String),
    /// A sigma that is not a number (the text).
    NotANumber(String),
    /// A level count that is not a whole number (the text).
    Levels(String),
    /// Values that make no usable schedule.
    Schedule(crate::schedule::ScheduleError),
}

impl std::fmt::Display for SigmasError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SigmasError::Form(t) => write!(f, "--sigmas: expected auto, paper or SIGMA_MAX,SIGMA_MIN,L, got {t:?}"),
            SigmasError::NotANumber(t) => write!(f, "--sigmas: not a number: {t:?}"),
            SigmasError::Levels(t) => write!(f, "--sigmas: L must be a whole number, got {t:?}"),
            SigmasError::Schedule(e) => write!(f, "--sigmas: {e}"),
        }
    }
}

impl std::error::Error for SigmasError {}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Errors on keys of `user` that `known` lacks (tables recursively).
fn unknown_keys(known: &toml::Table, user: &toml::Table, prefix: &str) -> Result<(), String> {
    for (k, v) in user {
        match (known.get(k), v) {
            (None, _) => return Err(format!("unknown key {prefix}{k}")),
            (Some(toml::Value::Table(kt)), toml::Value::Table(ut)) => unknown_keys(kt, ut, &format!("{prefix}{k}."))?,
            _ => {}
        }
    }
    Ok(())
}

/// Parses TOML text over the defaults; returns the configuration (its `schedule` a
/// placeholder) and where the schedule comes from.
pub fn parse_toml(text: &str, origin: &Path) -> Result<(TrainConfig, ScheduleSpec), TrainError> {
    let bad = |m: String| TrainError::Config(format!("{}: {m}", origin.display()));
    let mut user: toml::Table = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
    let spec = match user.remove("schedule") {
        None => ScheduleSpec::Paper,
        Some(toml::Value::String(s)) if s == "auto" => ScheduleSpec::Auto,
        Some(toml::Value::String(s)) if s == "paper" => ScheduleSpec::Paper,
        Some(toml::Value::Table(t)) => {
            let known = toml::Table::try_from(NoiseSchedule::paper(64)).expect("a schedule serialises");
            unknown_keys(&known, &t, "schedule.").map_err(bad)?;
            let v = toml::Value::Table(t);
            ScheduleSpec::Explicit(
                v.try_into()
                    .map_err(|e: toml::de::Error| bad(format!("schedule: {e}")))?,
            )
        }
        Some(v) => {
            return Err(bad(format!(
                "schedule must be \"paper\", \"auto\" or a table {{ sigma_max, sigma_min, levels }}, got {v}"
            )));
        }
    };
    let mut base = toml::Table::try_from(TrainConfig::default()).expect("the default configuration serialises");
    // The optional keys are left out of the serialised defaults: add them to the known ones.
    let mut known = base.clone();
    known.insert("init_from".into(), toml::Value::String(String::new()));
    known.insert("init_adam".into(), toml::Value::Boolean(false));
    known.insert("keep_every".into(), toml::Value::Integer(0));
    let focus = toml::Table::try_from(LevelFocus::default()).expect("a level focus serialises");
    known.insert("level_focus".into(), toml::Value::Table(focus));
    let curriculum = toml::Table::try_from(LevelCurriculum::default()).expect("a level curriculum serialises");
    known.insert("level_curriculum".into(), toml::Value::Table(curriculum));
    unknown_keys(&known, &user, "").map_err(bad)?;
    merge(&mut base, user);
    let cfg: TrainConfig = toml::Value::Table(base)
        .try_into()
        .map_err(|e: toml::de::Error| bad(e.to_string()))?;
    Ok((cfg, spec))
}

/// Reads a TOML file (see [`parse_toml`]).
pub fn read_toml(path: &Path) -> Result<(TrainConfig, ScheduleSpec), TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    parse_toml(&text, path)
}

impl TrainConfig {
    /// Whether the checkpoint of `step` is also kept (`keep_every`; never when 0).
    pub fn keeps(&self, step: u64) -> bool {
        self.keep_every > 0 && step.is_multiple_of(self.keep_every)
    }

    /// The resolved configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig serialises to TOML")
    }

    /// Checks every value that does not need the dataset (call before building the model).
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Config(m));
        let o = &self.optimizer;
        if self.model.ngf < 1 || self.model.ngf > 512 {
            return bad(format!("model.ngf must be in 1..=512, got {}", self.model.ngf));
        }
        if self.model.nodes < 2 || self.model.nodes % 2 != 0 {
            return bad(format!(
                "model.nodes must be even and at least 2, got {}",
                self.model.nodes
            ));
        }
        if self.steps == 0 {
            return bad("steps must be at least 1".into());
        }
        if self.batch == 0 {
            return bad("batch must be at least 1".into());
        }
        if !(self.ema_rate >= 0.0 && self.ema_rate <= 1.0) {
            return bad(format!("ema_rate must be in [0, 1], got {}", self.ema_rate));
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            return bad("checkpoint_every and log_every must be at least 1".into());
        }
        if self.eval_every > 0 && self.eval_batch == 0 {
            return bad("eval_batch must be at least 1 when eval_every > 0".into());
        }
        if self.init_adam && self.init_from.is_none() {
            return bad("init_adam needs init_from (the run whose Adam moments to carry)".into());
        }
        let f = self.level_focus;
        if !(0.0..=1.0).contains(&f.fraction) {
            return bad(format!("level_focus.fraction must be in [0, 1], got {}", f.fraction));
        }
        if f.fraction > 0.0 && f.min_level >= self.schedule.levels {
            return bad(format!(
                "level_focus.min_level {} is not below the {} levels",
                f.min_level, self.schedule.levels
            ));
        }
        let c = self.level_curriculum;
        if !c.is_off() {
            if c.levels == 0 || c.levels >= self.schedule.levels {
                return bad(format!(
                    "level_curriculum.levels must be in 1..{} (fewer than the schedule's levels), got {}",
                    self.schedule.levels, c.levels
                ));
            }
            if c.steps >= self.steps {
                return bad(format!(
                    "level_curriculum.steps {} leaves none of the {} steps to the smallest levels",
                    c.steps, self.steps
                ));
            }
        }
        if self.threads == 0 || self.threads > 1024 {
            return bad(format!("threads must be in 1..=1024, got {}", self.threads));
        }
        if !(o.lr.is_finite() && o.lr > 0.0 && o.lr_min.is_finite() && o.lr_min >= 0.0 && o.lr_min <= o.lr) {
            return bad(format!(
                "optimizer: need lr > 0 and 0 <= lr_min <= lr, got lr {} lr_min {}",
                o.lr, o.lr_min
            ));
        }
        if !(0.0..1.0).contains(&o.beta1) || !(0.0..1.0).contains(&o.beta2) {
            return bad(format!(
                "optimizer: betas must be in [0, 1), got {} and {}",
                o.beta1, o.beta2
            ));
        }
        if !(o.eps.is_finite() && o.eps > 0.0) {
            return bad(format!("optimizer.eps must be positive, got {}", o.eps));
        }
        self.schedule
            .validate()
            .map_err(|e| TrainError::Config(format!("schedule: {e}")))?;
        let l = &self.langevin;
        if l.steps_per_level == 0 || !(l.eps.is_finite() && l.eps > 0.0) {
            return bad(format!(
                "langevin: need steps_per_level >= 1 and eps > 0, got {} and {}",
                l.steps_per_level, l.eps
            ));
        }
        parse_device(&self.device)?;
        Ok(())
    }
}

/// Parses `auto`, `cpu`, `cuda` or `cuda:N` into a device.
pub fn parse_device(text: &str) -> Result<tch::Device, TrainError> {
    let cuda = |i: usize| {
        if tch::Cuda::is_available() && (i as i64) < tch::Cuda::device_count() {
            Ok(tch::Device::Cuda(i))
        } else {
            Err(TrainError::Config(format!(
                "device {text:?}: CUDA device {i} is not available"
            )))
        }
    };
    match text {
        "auto" => Ok(if tch::Cuda::is_available() {
            tch::Device::Cuda(0)
        } else {
            tch::Device::Cpu
        }),
        "cpu" => Ok(tch::Device::Cpu),
        "cuda" => cuda(0),
        s => match s.strip_prefix("cuda:").and_then(|i| i.parse::<usize>().ok()) {
            Some(i) => cuda(i),
            None => Err(TrainError::Config(format!(
                "device must be auto, cpu, cuda or cuda:N, got {text:?}"
            ))),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_tables_merge_over_the_defaults() {
        let (c, s) = parse_toml(
            "steps = 7\n[model]\nngf = 4\n[optimizer]\nlr = 1e-3\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.steps, 7);
        assert_eq!(c.model, ModelConfig { ngf: 4, nodes: 64 });
        assert_eq!(c.optimizer.lr, 1e-3);
        assert_eq!(c.optimizer.beta2, 0.999);
        assert_eq!(s, ScheduleSpec::Paper);
        let (_, s) = parse_toml("schedule = \"auto\"", Path::new("x")).unwrap();
        assert_eq!(s, ScheduleSpec::Auto);
        let (_, s) = parse_toml(
            "[schedule]\nsigma_max = 5.0\nsigma_min = 0.01\nlevels = 10\n",
            Path::new("x"),
        )
        .unwrap();
        assert_eq!(
            s,
            ScheduleSpec::Explicit(NoiseSchedule {
                sigma_max: 5.0,
                sigma_min: 0.01,
                levels: 10
            })
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors() {
        assert!(parse_toml("stepz = 7", Path::new("x")).is_err());
        assert!(parse_toml("[model]\nngff = 7", Path::new("x")).is_err());
        assert!(parse_toml("schedule = 3", Path::new("x")).is_err());
        let (mut c, _) = parse_toml("", Path::new("x")).unwrap();
        c.validate().unwrap();
        c.model.nodes = 15;
        assert!(c.validate().is_err());
        let (mut c, _) = parse_toml("", Path::new("x")).unwrap();
        c.optimizer.beta1 = 1.0;
        assert!(c.validate().is_err());
        c.optimizer.beta1 = 0.9;
        c.device = "tpu".into();
        assert!(c.validate().is_err());
    }

    #[test]
    fn resolved_config_round_trips() {
        let c = TrainConfig::default();
        let (back, spec) = parse_toml(&c.to_toml(), Path::new("config.toml")).unwrap();
        assert_eq!(spec, ScheduleSpec::Explicit(c.schedule));
        assert_eq!(
            TrainConfig {
                schedule: c.schedule,
                ..back
            },
            c
        );
    }

    #[test]
    fn fine_tuning_keys_round_trip() {
        let c = TrainConfig {
            init_from: Some(PathBuf::from("models/run")),
            init_adam: true,
            level_focus: LevelFocus {
                min_level: 173,
                fraction: 0.5,
            },
            ..TrainConfig::default()
        };
        assert!(c.to_toml().contains("init_adam = true"));
        let lone = TrainConfig {
            init_adam: true,
            ..TrainConfig::default()
        };
        assert!(lone.validate().is_err(), "init_adam without init_from is refused");
        let (back, _) = parse_toml(&c.to_toml(), Path::new("config.toml")).unwrap();
        assert_eq!(
            TrainConfig {
                schedule: c.schedule,
                ..back
            },
            c
        );
        let bad = TrainConfig {
            level_focus: LevelFocus {
                min_level: 260,
                fraction: 0.5,
            },
            ..TrainConfig::default()
        };
        assert!(bad.validate().is_err(), "a focus past the last level is refused");
        let bad = TrainConfig {
            level_focus: LevelFocus {
                min_level: 10,
                fraction: 1.5,
            },
            ..TrainConfig::default()
        };
        assert!(bad.validate().is_err(), "a fraction above 1 is refused");
        assert!(
            parse_toml(
                "[level_focus]\nmin_level = 3\nfraction = 0.5\nwidth = 2\n",
                Path::new("x.toml")
            )
            .is_err()
        );
    }

    #[test]
    fn a_level_curriculum_is_read_checked_and_written() {
        let (c, _) = parse_toml(
            "steps = 30000\n[level_curriculum]\nsteps = 10000\nlevels = 200\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(
            c.level_curriculum,
            LevelCurriculum {
                steps: 10_000,
                levels: 200
            }
        );
        c.validate().unwrap();
        assert!(c.to_toml().contains("[level_curriculum]"));
        assert!(
            !TrainConfig::default().to_toml().contains("level_curriculum"),
            "off is left out"
        );
        let (back, _) = parse_toml(&c.to_toml(), Path::new("config.toml")).unwrap();
        assert_eq!(back.level_curriculum, c.level_curriculum);
        assert_eq!(c.level_curriculum.levels_at(10_000, 260), 200);
        assert_eq!(c.level_curriculum.levels_at(10_001, 260), 260);
        for (steps, levels, why) in [
            (10_000, 260, "every level of the schedule"),
            (10_000, 0, "no level"),
            (30_000, 200, "the whole run"),
        ] {
            let bad = TrainConfig {
                level_curriculum: LevelCurriculum { steps, levels },
                ..c.clone()
            };
            assert!(bad.validate().is_err(), "a curriculum over {why} is refused");
        }
        assert!(parse_toml("[level_curriculum]\nsteps = 3\nlevel = 2\n", Path::new("x.toml")).is_err());
    }

    #[test]
    fn sigmas_flag() {
        assert_eq!(ScheduleSpec::parse("auto").unwrap(), ScheduleSpec::Auto);
        assert_eq!(
            ScheduleSpec::parse("10,0.01,260").unwrap(),
            ScheduleSpec::Explicit(NoiseSchedule::paper(64))
        );
        assert!(matches!(
            ScheduleSpec::parse("0.01,10,260"),
            Err(SigmasError::Schedule(_))
        ));
        assert!(matches!(ScheduleSpec::parse("1,2"), Err(SigmasError::Form(_))));
        assert!(matches!(
            ScheduleSpec::parse("ten,0.01,260"),
            Err(SigmasError::NotANumber(_))
        ));
        assert!(matches!(
            ScheduleSpec::parse("10,0.01,2.5"),
            Err(SigmasError::Levels(_))
        ));
    }

    #[test]
    fn learning_rate_schedules() {
        let mut o = OptimConfig::default();
        assert_eq!(o.lr_at(1, 100), 1e-4);
        o.lr_schedule = LrSchedule::Cosine;
        o.warmup_steps = 10;
        assert!((o.lr_at(5, 110) - 0.5e-4).abs() < 1e-18);
        assert!((o.lr_at(10, 110) - 1e-4).abs() < 1e-18);
        assert!((o.lr_at(60, 110) - 0.5e-4).abs() < 1e-15);
        assert!(o.lr_at(110, 110).abs() < 1e-18);
    }
}
