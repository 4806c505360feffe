//! NCSNv2 training (Song and Ermon 2020, the paper's configuration): denoising score matching with anneal power 2,
//! Adam in Rust ([`adam`]), EMA 0.999 ([`ema`]), checkpoints that resume exactly
//! ([`checkpoint`], [`data`]), `metrics.csv` and progress ([`progress`]), `--sigmas auto`
//! ([`sigmas`]), TOML configuration ([`config`]).
//!
//! A run folder holds:
//! - `config.toml`: the resolved [`TrainConfig`] (noise levels explicit);
//! - `run.json`: seed, git commit, libtorch, device, parameter count, start time, command
//!   line, and one entry per resume;
//! - `scaling.json`: `t_max_s`, `ranges` (and `nodes`) of the dataset, so samples can be
//!   unscaled without it ([`Scaling::from_meta`] reads it);
//! - `checkpoint.safetensors` + `checkpoint.json` (see [`checkpoint`]);
//! - `metrics.csv` (see [`progress`]).
//!
//! Determinism: step k's batch, noise levels and noise are functions of (seed, k) only, so a
//! run stopped at any step and resumed reproduces the losses of an uninterrupted one exactly
//! on the same machine and thread count (tested).

pub mod adam;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod ema;
pub mod progress;
pub mod recipe;
pub mod sigmas;

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use serde_json::json;
use tch::{Device, Kind, Tensor, nn};

pub use config::{LrSchedule, OptimConfig, ScheduleSpec, TrainConfig};

use crate::dataset::Scaling;
use crate::model::{Ncsnv2, parameter_count};

/// Why training (or loading a run) failed.
#[derive(Debug)]
pub enum TrainError {
    /// A configuration value is invalid, or configuration and data disagree.
    Config(String),
    /// A file could not be read or written.
    Io { path: PathBuf, source: std::io::Error },
    /// The dataset folder is missing or malformed.
    Dataset { path: PathBuf, message: String },
    /// A checkpoint or run folder is missing or malformed.
    Checkpoint { path: PathBuf, message: String },
    /// The loss became NaN or infinite.
    Diverged { step: u64 },
}

impl fmt::Display for TrainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainError::Config(m) => write!(f, "configuration: {m}"),
            TrainError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            TrainError::Dataset { path, message } => write!(f, "dataset {}: {message}", path.display()),
            TrainError::Checkpoint { path, message } => write!(f, "checkpoint {}: {message}", path.display()),
            TrainError::Diverged { step } => write!(f, "the loss is not finite at step {step}"),
        }
    }
}

impl std::error::Error for TrainError {}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

/// A trained run loaded for sampling: the VarStore holds the EMA weights (frozen).
pub struct LoadedRun {
    /// The EMA weights.
    pub vs: nn::VarStore,
    /// The network built on `vs`.
    pub model: Ncsnv2,
    /// The run's resolved configuration.
    pub config: TrainConfig,
    /// Optimiser steps of the checkpoint.
    pub step: u64,
    /// The dataset's scaling (from the run's scaling.json).
    pub scaling: Scaling,
    /// The problem family of the run's images (scaling.json's `family`, ballistic when absent).
    pub family: traj_core::family::Family,
    /// The requests the training data spanned: scaling.json's `window`, or else the extent of
    /// the run's dataset's requests (`crate::dataset::window_of`); `None` for ballistic runs.
    pub window: Option<traj_core::weights::Window>,
}

/// Reads a run's resolved `config.toml`.
pub fn read_run_config(run_dir: &Path) -> Result<TrainConfig, TrainError> {
    let path = run_dir.join("config.toml");
    if !path.is_file() {
        return Err(TrainError::Checkpoint {
            path,
            message: "no config.toml (not a training run folder?)".into(),
        });
    }
    let (mut cfg, spec) = config::read_toml(&path)?;
    match spec {
        ScheduleSpec::Explicit(s) => cfg.schedule = s,
        _ => {
            return Err(TrainError::Config(format!(
                "{}: schedule must be resolved (a table)",
                path.display()
            )));
        }
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Loads the EMA weights of the latest checkpoint of `run_dir` onto `device`.
pub fn load_run(run_dir: &Path, device: Device) -> Result<LoadedRun, TrainError> {
    let config = read_run_config(run_dir)?;
    let ckpt = checkpoint::load(run_dir)?;
    let scaling_path = run_dir.join("scaling.json");
    let text = std::fs::read_to_string(&scaling_path).map_err(io(&scaling_path))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| TrainError::Checkpoint {
        path: scaling_path.clone(),
        message: e.to_string(),
    })?;
    let scaling = Scaling::from_meta(&value).map_err(|e| TrainError::Checkpoint {
        path: scaling_path.clone(),
        message: e.to_string(),
    })?;
    let family = crate::dataset::family_of(&value).map_err(|e| TrainError::Checkpoint {
        path: scaling_path.clone(),
        message: e.to_string(),
    })?;
    // The window: the run's own record, or the dataset's (runs before the record existed).
    let window = if family == traj_core::family::Family::BallisticPlanar {
        None
    } else {
        crate::dataset::window_of(&value).or_else(|| {
            let meta = std::fs::read_to_string(config.dataset.join("meta.json")).ok()?;
            crate::dataset::window_of(&serde_json::from_str(&meta).ok()?)
        })
    };
    let mut vs = nn::VarStore::new(device);
    let model = Ncsnv2::new(&vs.root(), &config.model);
    copy_group(&vs, &ckpt, "ema", &run_dir.join(checkpoint::WEIGHTS))?;
    vs.freeze();
    Ok(LoadedRun {
        vs,
        model,
        config,
        step: ckpt.step,
        scaling,
        family,
        window,
    })
}

/// The variable names of `vs`, sorted, and the variables in that order.
pub fn sorted_variables(vs: &nn::VarStore) -> (Vec<String>, Vec<Tensor>) {
    let vars = vs.variables();
    let mut names: Vec<String> = vars.keys().cloned().collect();
    names.sort();
    let tensors = names.iter().map(|n| vars[n].shallow_clone()).collect();
    (names, tensors)
}

fn copy_group(vs: &nn::VarStore, ckpt: &checkpoint::Checkpoint, group: &str, path: &Path) -> Result<(), TrainError> {
    let (names, mut vars) = sorted_variables(vs);
    copy_into(&names, &mut vars, ckpt, group, path)
}

fn copy_into(
    names: &[String],
    dst: &mut [Tensor],
    ckpt: &checkpoint::Checkpoint,
    group: &str,
    path: &Path,
) -> Result<(), TrainError> {
    let count = ckpt.groups.get(group).map_or(0, |g| g.len());
    if count == 0 {
        return Err(TrainError::Checkpoint {
            path: path.to_path_buf(),
            message: format!(
                "no {group:?} tensors: an EMA-only checkpoint samples, exports and starts a fine-tune \
                 (--init-from), but cannot be resumed or carry Adam moments"
            ),
        });
    }
    if count != names.len() {
        return Err(TrainError::Checkpoint {
            path: path.to_path_buf(),
            message: format!(
                "{count} tensors in group {group:?}, the model has {} variables (other ngf or nodes?)",
                names.len()
            ),
        });
    }
    for (name, d) in names.iter().zip(dst.iter_mut()) {
        let src = ckpt.get(group, name, path)?;
        if src.size() != d.size() {
            return Err(TrainError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("{group}.{name}: shape {:?}, the model wants {:?}", src.size(), d.size()),
            });
        }
        tch::no_grad(|| d.copy_(src));
    }
    Ok(())
}

/// The DSM loss with anneal power 2 (ncsnv2 `losses/dsm.py`): for images `x` [B, 1, 6, n],
/// standard normal `z` of the same shape and per-sample levels `sigma` `[B]`,
/// `mean_b 1/2 sum((s(x + sigma z, sigma) + z / sigma)^2) sigma^2`.
pub fn dsm_loss(model: &Ncsnv2, x: &Tensor, z: &Tensor, sigma: &Tensor) -> Tensor {
    let s4 = sigma.view([-1, 1, 1, 1]);
    let perturbed = x + z * &s4;
    let target = -(z / &s4);
    let score = model.forward(&perturbed, sigma);
    let per = (score - target)
        .square()
        .sum_dim_intlist([1i64, 2, 3].as_slice(), false, Kind::Float)
        * 0.5
        * sigma.square();
    per.mean(Kind::Float)
}

/// How a training command starts.
pub enum Start {
    /// A new run in `out` with this configuration (its schedule still to resolve).
    New {
        config: Box<TrainConfig>,
        schedule: ScheduleSpec,
    },
    /// Continue the run in `out`, to `steps` total if given; `device`/`threads` override the
    /// saved ones (they do not change the mathematics).
    Resume {
        steps: Option<u64>,
        device: Option<String>,
        threads: Option<usize>,
    },
}

/// What a training command did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// The run folder.
    pub run_dir: PathBuf,
    /// The resolved configuration.
    pub config: TrainConfig,
    /// Step at the start (0 for a new run).
    pub start_step: u64,
    /// Steps taken in total at the end.
    pub step: u64,
    /// Whether Ctrl-C stopped it.
    pub interrupted: bool,
    /// Last training batch loss.
    pub last_loss: Option<f64>,
    /// Last EMA held-out loss.
    pub last_ema_test_loss: Option<f64>,
    /// Seconds of this piece.
    pub wall_s: f64,
    /// Mean seconds per step of this piece (excluding set-up).
    pub seconds_per_step: f64,
    /// The device.
    pub device: String,
    /// Number of parameters.
    pub parameters: i64,
    /// Techniques 1, 2 and 4 when `--sigmas auto` was used.
    pub auto: Option<sigmas::AutoSchedule>,
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// `YYYY-MM-DDTHH:MM:SSZ` for unix seconds (civil-from-days, H. Hinnant).
pub fn iso_utc(unix: f64) -> String {
    let secs = unix.floor() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn git_dirty() -> Option<bool> {
    let out = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()?;
    out.status.success().then_some(!out.stdout.is_empty())
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), TrainError> {
    crate::atomic::write_atomic(
        path,
        format!("{}\n", serde_json::to_string_pretty(v).unwrap()).as_bytes(),
    )
    .map_err(io(path))
}

/// Runs (or resumes) training in `out`. `stop_at`: stop after this step with a checkpoint,
/// as Ctrl-C would, while the learning-rate schedule still runs to the configuration's
/// `steps` (a later `--resume` continues the same schedule). `quiet` silences progress output.
/// The configuration a [`Start`] trains with in `out`, where its schedule comes from, and
/// whether it resumes: a new run's (refused over an existing run) or the saved one with the
/// resume's overrides; the noise levels set unless `--sigmas auto` derives them from the data.
fn resolve_config(out: &Path, start: Start) -> Result<(TrainConfig, ScheduleSpec, bool), TrainError> {
    let resuming = matches!(start, Start::Resume { .. });
    let (mut cfg, spec) = match start {
        Start::New { config, schedule } => {
            if out.join(checkpoint::WEIGHTS).exists() || out.join("config.toml").exists() {
                return Err(TrainError::Config(format!(
                    "{} already holds a run; continue it with --resume {0}",
                    out.display()
                )));
            }
            (*config, schedule)
        }
        Start::Resume { steps, device, threads } => {
            let mut c = read_run_config(out)?;
            let s = c.schedule;
            if let Some(n) = steps {
                c.steps = n;
            }
            if let Some(d) = device {
                c.device = d;
            }
            if let Some(t) = threads {
                c.threads = t;
            }
            (c, ScheduleSpec::Explicit(s))
        }
    };
    // Checked before the data load; the focus and the curriculum are checked against the
    // levels only once they are known (`--sigmas auto` derives L from the data below).
    match spec {
        ScheduleSpec::Paper => cfg.schedule = crate::schedule::NoiseSchedule::paper(cfg.model.nodes as usize),
        ScheduleSpec::Explicit(s) => cfg.schedule = s,
        ScheduleSpec::Auto => {}
    }
    if matches!(spec, ScheduleSpec::Auto) {
        TrainConfig {
            level_focus: config::LevelFocus::default(),
            level_curriculum: config::LevelCurriculum::default(),
            ..cfg.clone()
        }
        .validate()?;
    } else {
        cfg.validate()?;
    }
    Ok((cfg, spec, resuming))
}

/// Restores a resumed run's weights, EMA and Adam state from `ckpt`, or a fine-tune's start
/// from its `init_from` run (both the model and its EMA from the source's EMA weights, Adam's
/// moments with `init_adam`). Returns the step reached and the wall time spent before, s.
fn restore_state(
    out: &Path,
    cfg: &TrainConfig,
    ckpt: Option<&checkpoint::Checkpoint>,
    names: &[String],
    params: &mut [Tensor],
    ema: &mut ema::Ema,
    adam: &mut adam::Adam,
) -> Result<(u64, f64), TrainError> {
    let (mut step, mut wall_before) = (0u64, 0.0);
    if let Some(ck) = ckpt {
        let path = out.join(checkpoint::WEIGHTS);
        copy_into(names, params, ck, "model", &path)?;
        copy_into(names, &mut ema.shadow, ck, "ema", &path)?;
        copy_into(names, &mut adam.m, ck, "adam_m", &path)?;
        copy_into(names, &mut adam.v, ck, "adam_v", &path)?;
        adam.t = ck.adam_t;
        step = ck.step;
        wall_before = std::fs::read_to_string(out.join(checkpoint::SUMMARY))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["wall_s"].as_f64())
            .unwrap_or(0.0);
    }
    if let (None, Some(src)) = (ckpt, &cfg.init_from) {
        // Fine-tuning: both the model and its EMA start from the source run's EMA weights.
        let source = checkpoint::load(src)?;
        let path = src.join(checkpoint::WEIGHTS);
        copy_into(names, params, &source, "ema", &path)?;
        copy_into(names, &mut ema.shadow, &source, "ema", &path)?;
        if cfg.init_adam {
            copy_into(names, &mut adam.m, &source, "adam_m", &path)?;
            copy_into(names, &mut adam.v, &source, "adam_v", &path)?;
            adam.t = source.adam_t;
        }
    }
    Ok((step, wall_before))
}

/// What a run folder records besides the checkpoint: `run.json` (provenance; on resume a
/// `resumes` entry), `config.toml` (the resolved configuration, rewritten on resume: `--steps`
/// may have changed the total) and `scaling.json` (new runs).
struct RunFiles<'a> {
    out: &'a Path,
    cfg: &'a TrainConfig,
    resuming: bool,
    step: u64,
    start_unix: f64,
    device_name: &'a str,
    parameters: i64,
    auto: Option<&'a sigmas::AutoSchedule>,
    scaling_json: &'a serde_json::Value,
}

impl RunFiles<'_> {
    fn write(&self) -> Result<(), TrainError> {
        let (out, cfg) = (self.out, self.cfg);
        let run_json = out.join("run.json");
        if self.resuming {
            let mut v: serde_json::Value = std::fs::read_to_string(&run_json)
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_else(|| json!({}));
            let entry = json!({ "at_unix": self.start_unix, "at": iso_utc(self.start_unix), "from_step": self.step, "to_steps": cfg.steps,
                                "device": self.device_name, "threads": cfg.threads, "git_commit": git_commit() });
            if let Some(a) = v
                .as_object_mut()
                .and_then(|obj| obj.entry("resumes").or_insert_with(|| json!([])).as_array_mut())
            {
                a.push(entry);
            }
            write_json(&run_json, &v)?;
        }
        let cfg_path = out.join("config.toml");
        let header = "# Resolved training configuration written by `traj train` (noise levels explicit).\n";
        crate::atomic::write_atomic(&cfg_path, format!("{header}{}", cfg.to_toml()).as_bytes())
            .map_err(io(&cfg_path))?;
        if !self.resuming {
            let v = json!({
                "seed": cfg.seed,
                "git_commit": git_commit(),
                "git_dirty": git_dirty(),
                "traj_version": env!("CARGO_PKG_VERSION"),
                "libtorch": crate::torch_info::libtorch_summary(),
                "device": self.device_name,
                "threads": cfg.threads,
                "parameters": self.parameters,
                "started_unix": self.start_unix,
                "started": iso_utc(self.start_unix),
                "command_line": std::env::args().collect::<Vec<_>>(),
                "auto_schedule": self.auto.map(|a| json!({ "sigma_max": a.schedule.sigma_max, "levels": a.schedule.levels,
                    "gamma_technique2": a.gamma, "eps_technique4": a.eps, "variance_ratio": a.variance_ratio, "farthest_pair_train_positions": [a.pair.0, a.pair.1] })),
                "resumes": [],
            });
            write_json(&run_json, &v)?;
            write_json(&out.join("scaling.json"), self.scaling_json)?;
        }
        Ok(())
    }
}

/// The held-out batch the EMA model's test loss is measured on: the first `n` test
/// transfers with a fixed draw of noise and levels (`data::eval_draw`).
struct EvalSet {
    x: Tensor,
    z: Tensor,
    sigma: Tensor,
    n: i64,
}

impl EvalSet {
    /// `None` when the configuration asks for no evaluation or there are no test transfers.
    fn new(cfg: &TrainConfig, data: &data::TrainData, sigmas: &Tensor, device: Device) -> Option<EvalSet> {
        let nodes = cfg.model.nodes;
        let n = cfg.eval_batch.min(data.test.size()[0] as usize);
        (cfg.eval_every > 0 && n > 0).then(|| {
            let d = data::eval_draw(cfg.seed, n, cfg.schedule.levels, (data.rows * nodes) as usize);
            EvalSet {
                x: data.test.narrow(0, 0, n as i64),
                z: data::to_image(&d.noise, n, data.rows, nodes, device),
                sigma: sigmas.index_select(0, &Tensor::from_slice(&d.labels).to_device(device)),
                n: n as i64,
            }
        })
    }

    /// The mean DSM loss of `m` on the set, in chunks of 256 to bound memory.
    fn loss(&self, m: &Ncsnv2) -> f64 {
        tch::no_grad(|| {
            let mut total = 0.0;
            let mut at = 0i64;
            while at < self.n {
                let len = 256.min(self.n - at);
                let l = dsm_loss(
                    m,
                    &self.x.narrow(0, at, len),
                    &self.z.narrow(0, at, len),
                    &self.sigma.narrow(0, at, len),
                );
                total += l.double_value(&[]) * len as f64;
                at += len;
            }
            total / self.n as f64
        })
    }
}

/// Trains (module docs): a new run or a resumed one, to `stop_at` steps at most (then it
/// stops with a checkpoint, to be resumed), quiet without the progress bar.
pub fn train(out: &Path, start: Start, stop_at: Option<u64>, quiet: bool) -> Result<TrainSummary, TrainError> {
    let t_setup = Instant::now();
    let (mut cfg, spec, resuming) = resolve_config(out, start)?;
    let device = config::parse_device(&cfg.device)?;
    tch::set_num_threads(cfg.threads as i32);
    let ckpt = if resuming { Some(checkpoint::load(out)?) } else { None };

    let data = data::load(&cfg.dataset, cfg.model.nodes, device)?;
    let mut auto = None;
    if matches!(spec, ScheduleSpec::Auto) {
        let a = sigmas::auto_schedule(&data.train, 0.01, cfg.langevin.steps_per_level);
        cfg.langevin.eps = a.eps;
        cfg.schedule = a.schedule;
        auto = Some(a);
        cfg.validate()?;
    }

    if !resuming {
        std::fs::create_dir_all(out).map_err(io(out))?;
    }
    let start_unix = unix_now();

    // Model, EMA model, optimiser.
    tch::manual_seed(data::init_seed(cfg.seed));
    let vs = nn::VarStore::new(device);
    let model = Ncsnv2::new(&vs.root(), &cfg.model);
    let evs = nn::VarStore::new(device);
    let ema_model = Ncsnv2::new(&evs.root(), &cfg.model);
    let (names, mut params) = sorted_variables(&vs);
    let (_, ema_vars) = sorted_variables(&evs);
    let parameters = parameter_count(&vs);
    let o = cfg.optimizer;
    let mut adam = adam::Adam::new(
        params.iter().map(Tensor::shallow_clone).collect(),
        o.beta1,
        o.beta2,
        o.eps,
    );
    let mut ema = ema::Ema::new(ema_vars, &params, cfg.ema_rate);
    let (mut step, wall_before) = restore_state(out, &cfg, ckpt.as_ref(), &names, &mut params, &mut ema, &mut adam)?;
    let start_step = step;

    let device_name = format!("{device:?}");
    RunFiles {
        out,
        cfg: &cfg,
        resuming,
        step,
        start_unix,
        device_name: &device_name,
        parameters,
        auto: auto.as_ref(),
        scaling_json: &data.scaling_json,
    }
    .write()?;
    let mut metrics = progress::Metrics::open(&out.join("metrics.csv"), resuming.then_some(step))?;

    // Fixed tensors.
    let nodes = cfg.model.nodes;
    let per_sample = (data.rows * nodes) as usize;
    let sigmas_t =
        Tensor::from_slice(&cfg.schedule.sigmas().iter().map(|&s| s as f32).collect::<Vec<_>>()).to_device(device);
    let levels = cfg.schedule.levels;
    let n_train = data.train.size()[0] as usize;
    let mut batcher = data::Batcher::new(cfg.seed, n_train);
    let eval = EvalSet::new(&cfg, &data, &sigmas_t, device);

    // The first Ctrl-C checkpoints and stops after the current step (`crate::interrupt`).
    crate::interrupt::install();
    let display = progress::Progress::new(step, cfg.steps, quiet);
    if let Some(a) = &auto {
        display.println(&format!(
            "--sigmas auto: sigma_1 {:.4} (technique 1), gamma {:.5} (technique 2) -> L {} (ratio {:.5}), eps {:.4e} for T = {} (technique 4, variance ratio {:.4})",
            a.schedule.sigma_max, a.gamma, a.schedule.levels, a.schedule.ratio(), a.eps, cfg.langevin.steps_per_level, a.variance_ratio
        ));
    }
    let setup_s = t_setup.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let (mut last_row_t, mut last_row_step) = (0.0f64, step);
    let (mut last_loss, mut last_eval) = (None, None);
    let mut interrupted = false;
    let save = |step: u64, reason: &str, params: &[Tensor], ema: &ema::Ema, adam: &adam::Adam, loss: Option<f64>| {
        checkpoint::save(
            out,
            step,
            adam.t,
            &[
                ("model", &names, params),
                ("ema", &names, &ema.shadow),
                ("adam_m", &names, &adam.m),
                ("adam_v", &names, &adam.v),
            ],
            json!({ "wall_s": wall_before + t0.elapsed().as_secs_f64(), "saved_at_unix": unix_now(), "reason": reason,
                    "loss": loss, "steps_total": cfg.steps }),
        )
    };
    let end = stop_at.map_or(cfg.steps, |s| s.min(cfg.steps));
    while step < end {
        if crate::interrupt::requested() {
            interrupted = true;
            break;
        }
        let k = step + 1;
        let idx = batcher.indices(k, cfg.batch);
        let x = data.train.index_select(0, &Tensor::from_slice(&idx).to_device(device));
        let d = data::step_draw(
            cfg.seed,
            k,
            cfg.batch,
            levels,
            per_sample,
            cfg.level_focus,
            cfg.level_curriculum,
        );
        let z = data::to_image(&d.noise, cfg.batch, data.rows, nodes, device);
        let sig = sigmas_t.index_select(0, &Tensor::from_slice(&d.labels).to_device(device));
        let loss = dsm_loss(&model, &x, &z, &sig);
        let grads = Tensor::run_backward(&[&loss], &params, false, false);
        let lr = o.lr_at(k, cfg.steps);
        adam.step(&grads, lr);
        ema.update(&params);
        step = k;
        let loss_v = loss.double_value(&[]);
        if !loss_v.is_finite() {
            return Err(TrainError::Diverged { step });
        }
        last_loss = Some(loss_v);
        let evaluated = (cfg.eval_every > 0 && step.is_multiple_of(cfg.eval_every))
            .then(|| eval.as_ref().map(|e| e.loss(&ema_model)))
            .flatten();
        if evaluated.is_some() {
            last_eval = evaluated;
        }
        let log_line = step.is_multiple_of(cfg.log_every) || step == cfg.steps;
        if log_line || evaluated.is_some() {
            let now = t0.elapsed().as_secs_f64();
            let sps = (step - last_row_step) as f64 / (now - last_row_t).max(1e-9);
            metrics.row(step, loss_v, evaluated, lr, sps, wall_before + now)?;
            display.update(step, cfg.steps, loss_v, evaluated, sps, log_line);
            (last_row_t, last_row_step) = (now, step);
        } else if let progress::Progress::Bar(b) = &display {
            b.set_position(step);
        }
        let keep = cfg.keeps(step);
        if (step.is_multiple_of(cfg.checkpoint_every) || keep) && step < end {
            save(step, "periodic", &params, &ema, &adam, last_loss)?;
            if keep {
                checkpoint::keep(out, step)?;
            }
        }
    }
    let reason = if interrupted {
        "interrupt"
    } else if step < cfg.steps {
        "stop-at"
    } else {
        "end"
    };
    if step > start_step || ckpt.is_none() {
        save(step, reason, &params, &ema, &adam, last_loss)?;
        if cfg.keeps(step) {
            checkpoint::keep(out, step)?;
        }
    }
    display.finish();
    let train_s = t0.elapsed().as_secs_f64();
    if interrupted {
        display.println(&format!(
            "stopped at step {step}; checkpoint written; continue with `traj train --resume {}`",
            out.display()
        ));
    }
    Ok(TrainSummary {
        run_dir: out.to_path_buf(),
        config: cfg,
        start_step,
        step,
        interrupted,
        last_loss,
        last_ema_test_loss: last_eval,
        wall_s: setup_s + train_s,
        seconds_per_step: if step > start_step {
            train_s / (step - start_step) as f64
        } else {
            0.0
        },
        device: device_name,
        parameters,
        auto,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(iso_utc(0.0), "1970-01-01T00:00:00Z");
        assert_eq!(iso_utc(951_782_400.0 + 3661.0), "2000-02-29T01:01:01Z");
    }

    /// The loss equals the ncsnv2 formula written out on a tiny model.
    #[test]
    fn dsm_loss_matches_the_formula() {
        let _rng = crate::torch_rng_lock();
        let vs = nn::VarStore::new(Device::Cpu);
        let m = Ncsnv2::new(&vs.root(), &crate::model::ModelConfig { ngf: 2, nodes: 8 });
        let x = Tensor::rand([3, 1, 6, 8], (Kind::Float, Device::Cpu));
        let z = Tensor::randn([3, 1, 6, 8], (Kind::Float, Device::Cpu));
        let sig = Tensor::from_slice(&[0.5f32, 2.0, 0.01]);
        let got = dsm_loss(&m, &x, &z, &sig).double_value(&[]);
        let mut want = 0.0;
        for b in 0..3 {
            let s = sig.double_value(&[b]);
            let xt = x.get(b).unsqueeze(0) + z.get(b).unsqueeze(0) * s;
            let score = m.forward(&xt, &Tensor::from_slice(&[s as f32]));
            let noise = z.get(b).unsqueeze(0) * s;
            let target = -(noise / (s * s));
            let l = (score - target).square().sum(Kind::Float).double_value(&[]) * 0.5 * s * s;
            want += l / 3.0;
        }
        assert!((got - want).abs() < 1e-5 * want.abs().max(1.0), "{got} vs {want}");
    }
}
