//! `traj train-and-export`: the main job. Dataset, a recipe's chain of training stages,
//! sampling, evaluation, export.
//!
//! Each step is the matching subcommand run with arguments this module builds, so it
//! validates, reports and writes exactly as it does alone. Work that already exists is
//! skipped or continued: the dataset is reused when its `meta.json` has the right node count,
//! and each training stage ([`crate::train::recipe`]) is skipped when its run folder's
//! checkpoint is past it, continued when it stopped inside it, and started otherwise; a
//! stopped job (Ctrl-C, a crash, `--stop-after`) therefore picks up where it was. The export
//! writes the flat format in f16 and f32 and ONNX in f32 under `export/`, each checked on
//! reload (`traj export`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::ValueEnum;
use serde_json::{Value, json};

use super::{CheckError, CliError, Report, path_arg, stage};
use crate::train::recipe::{self, Recipe, RecipeError, Stage};

/// A built-in recipe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// `configs/recipe-one-run-ngf8-n64.toml`: model size 1 (ngf 8) at 64 nodes in one run
    /// from fresh weights (40,000 steps at batch 64, a level curriculum, then a level focus;
    /// under the paper's bar), then 1,000 samples with the model's own schedule.
    Default,
    /// The shipped model's recipe, `configs/recipe-ngf8-n64.toml`: a base run and five
    /// fine-tune stages down to sigma_L 0.001 (63,000 steps at batch 128), then 1,000
    /// samples with the model's own schedule.
    Shipped,
    /// `configs/recipe-smoke.toml`: a tiny model (ngf 4) at 16 nodes through the same kinds
    /// of stages as `shipped`, 32 samples over every 8th noise level: under a minute, for
    /// tests.
    Smoke,
}

impl Preset {
    /// The recipe of the preset for `family`: the low-thrust family's default and shipped
    /// recipes are one, `configs/recipe-low-thrust-ngf8-n32.toml`; its smoke recipe is
    /// `configs/recipe-low-thrust-smoke.toml`.
    fn recipe_toml(self, family: FamilyArg) -> &'static str {
        match (family, self) {
            (FamilyArg::Ballistic, Preset::Default) => include_str!("../../../configs/recipe-one-run-ngf8-n64.toml"),
            (FamilyArg::Ballistic, Preset::Shipped) => include_str!("../../../configs/recipe-ngf8-n64.toml"),
            (FamilyArg::Ballistic, Preset::Smoke) => include_str!("../../../configs/recipe-smoke.toml"),
            (FamilyArg::LowThrust, Preset::Smoke) => include_str!("../../../configs/recipe-low-thrust-smoke.toml"),
            (FamilyArg::LowThrust, _) => include_str!("../../../configs/recipe-low-thrust-ngf8-n32.toml"),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Shipped => "shipped",
            Preset::Smoke => "smoke",
        }
    }
}

/// The problem family to train for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FamilyArg {
    /// Ballistic planar Earth->Mars transfers (the paper's problem): dataset, training,
    /// sampling, evaluation and export.
    Ballistic,
    /// Minimum-fuel low-thrust Earth->Mars rendezvous: `traj low-thrust dataset`, training,
    /// the flat exports (f16 and f32; no ONNX, whose graph has the ballistic family's six
    /// rows) and `traj low-thrust benchmark` of the model against random restarts and the
    /// nearest neighbour.
    LowThrust,
}

impl FamilyArg {
    /// The family.
    pub fn family(self) -> traj_core::family::Family {
        match self {
            FamilyArg::Ballistic => traj_core::family::Family::BallisticPlanar,
            FamilyArg::LowThrust => traj_core::family::Family::LowThrust,
        }
    }
}

/// A model size: the network's filter count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModelSize {
    /// ngf 8 (117,033 parameters; the shipped model).
    #[value(name = "1")]
    One,
    /// ngf 16 (465,873 parameters).
    #[value(name = "2")]
    Two,
    /// ngf 32.
    #[value(name = "3")]
    Three,
    /// ngf 64.
    #[value(name = "4")]
    Four,
}

impl ModelSize {
    /// The filter count (ngf).
    pub const fn ngf(self) -> u32 {
        match self {
            ModelSize::One => 8,
            ModelSize::Two => 16,
            ModelSize::Three => 32,
            ModelSize::Four => 64,
        }
    }
}

/// The training configurations the built-in recipes name (files in `configs/`), embedded so
/// that the presets run from any working directory.
const CONFIGS: [(&str, &str); 8] = [
    (
        "scratch-sigma-0.001-curriculum-focus-40k.toml",
        include_str!("../../../configs/scratch-sigma-0.001-curriculum-focus-40k.toml"),
    ),
    ("default.toml", include_str!("../../../configs/default.toml")),
    (
        "fine-tune-sigma-0.002.toml",
        include_str!("../../../configs/fine-tune-sigma-0.002.toml"),
    ),
    (
        "fine-tune-sigma-0.001.toml",
        include_str!("../../../configs/fine-tune-sigma-0.001.toml"),
    ),
    ("smoke.toml", include_str!("../../../configs/smoke.toml")),
    (
        "smoke-fine-tune.toml",
        include_str!("../../../configs/smoke-fine-tune.toml"),
    ),
    (
        "low-thrust-ngf8-n32.toml",
        include_str!("../../../configs/low-thrust-ngf8-n32.toml"),
    ),
    (
        "low-thrust-smoke.toml",
        include_str!("../../../configs/low-thrust-smoke.toml"),
    ),
];

/// Arguments of `traj train-and-export`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The problem family: the dataset must be of it, and the model's weight file names it.
    #[arg(long, value_enum, default_value_t = FamilyArg::Ballistic)]
    pub family: FamilyArg,
    /// The model size, over the recipe's configurations (fresh runs; a continued run keeps
    /// its own): 1 = ngf 8, 2 = ngf 16, 3 = ngf 32, 4 = ngf 64.
    #[arg(long, value_enum)]
    pub size: Option<ModelSize>,
    /// Which built-in recipe to run.
    #[arg(long, value_enum, default_value_t = Preset::Default)]
    pub preset: Preset,
    /// Run this recipe file instead of a preset (its `config` files are relative to it;
    /// format in `configs/recipe-ngf8-n64.toml`).
    #[arg(long)]
    pub recipe: Option<PathBuf>,
    /// Output folder: stages/NN-name/ (one run folder per stage), configs/, samples.npy,
    /// snapshots.npy, evaluation/, export/ (default runs/main-<preset>, or
    /// runs/main-low-thrust-<preset>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Dataset folder (default runs/dataset-<nodes>, or runs/low-thrust-dataset; generated
    /// when missing).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Number of samples to draw and evaluate (overrides the recipe).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the sampler's noise.
    #[arg(long, default_value_t = 7)]
    pub sample_seed: u64,
    /// Run the stages up to and including this one, then stop (no sampling, evaluation or
    /// export); the same command without it continues from there.
    #[arg(long)]
    pub stop_after: Option<String>,
}

fn dataset_ready(dir: &Path, nodes: usize, family: traj_core::family::Family) -> bool {
    let data = if family == traj_core::family::Family::LowThrust {
        "transfers.npy"
    } else {
        "trajectories.npy"
    };
    std::fs::read(dir.join("meta.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        .is_some_and(|m| m["nodes"].as_u64() == Some(nodes as u64))
        && dir.join("scaled.npy").is_file()
        && dir.join(data).is_file()
}

/// The recipe to run and where its configuration files come from.
struct Loaded {
    recipe: Recipe,
    name: String,
    /// Folder of a recipe file (its configs are read from there); `None`: the embedded ones.
    dir: Option<PathBuf>,
}

impl Loaded {
    /// A built-in recipe, its configurations the embedded ones.
    fn built_in(preset: Preset, family: FamilyArg) -> Result<Loaded, RecipeError> {
        let name = match family {
            FamilyArg::Ballistic => preset.name().to_string(),
            FamilyArg::LowThrust => format!("low-thrust-{}", preset.name()),
        };
        Ok(Loaded {
            recipe: Recipe::parse(preset.recipe_toml(family))?,
            name,
            dir: None,
        })
    }

    fn config_text(&self, file: &str) -> Result<String, CliError> {
        match &self.dir {
            Some(dir) => {
                let path = dir.join(file);
                std::fs::read_to_string(&path).map_err(|source| CliError::Io { path, source })
            }
            None => CONFIGS
                .iter()
                .find(|(name, _)| *name == file)
                .map(|(_, text)| (*text).to_string())
                .ok_or_else(|| CliError::Usage(format!("recipe: no built-in configuration {file:?}"))),
        }
    }
}

fn load(args: &Args) -> Result<Loaded, CliError> {
    match &args.recipe {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| CliError::Io {
                path: path.clone(),
                source,
            })?;
            let recipe = Recipe::parse(&text).map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))?;
            let name = path
                .file_stem()
                .map_or("recipe".into(), |s| s.to_string_lossy().into_owned());
            let dir = path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
            Ok(Loaded {
                recipe,
                name,
                dir: Some(dir),
            })
        }
        None => Loaded::built_in(args.preset, args.family).map_err(|e| CliError::Usage(e.to_string())),
    }
}

/// The `traj train` arguments that start the run of stage `s` in `dir`.
fn new_run_args(
    loaded: &Loaded,
    s: &Stage,
    config: &Path,
    dir: &Path,
    dataset: &Path,
    previous: Option<&Path>,
    size: Option<ModelSize>,
) -> Result<Vec<String>, CliError> {
    let mut a: Vec<String> = vec![
        "train".into(),
        "--config".into(),
        path_arg(config),
        "--out".into(),
        path_arg(dir),
        "--dataset".into(),
        path_arg(dataset),
        "--steps".into(),
        s.steps.to_string(),
    ];
    if let Some(size) = size {
        a.extend(["--ngf".into(), size.ngf().to_string()]);
    }
    if let Some(v) = s.lr {
        a.extend(["--lr".into(), v.to_string()]);
    }
    if let Some(v) = &s.lr_schedule {
        a.extend(["--lr-schedule".into(), v.clone()]);
    }
    if let Some(v) = s.warmup_steps {
        a.extend(["--warmup-steps".into(), v.to_string()]);
    }
    if s.focus_min_level.is_some() || s.focus_fraction.is_some() {
        // Either alone takes the other from the configuration's [level_focus].
        let text = loaded.config_text(s.config.as_deref().unwrap_or_default())?;
        let (cfg, _) = crate::train::config::parse_toml(&text, config).map_err(|e| CliError::Usage(e.to_string()))?;
        let min_level = s.focus_min_level.unwrap_or(cfg.level_focus.min_level);
        let fraction = s.focus_fraction.unwrap_or(cfg.level_focus.fraction);
        a.extend([
            "--focus-min-level".into(),
            min_level.to_string(),
            "--focus-fraction".into(),
            fraction.to_string(),
        ]);
    }
    if s.init_from_previous {
        let prev =
            previous.ok_or_else(|| CliError::Usage(format!("recipe: stage {:?} has no previous stage", s.name)))?;
        a.extend(["--init-from".into(), path_arg(prev)]);
    }
    if s.init_adam {
        a.push("--init-adam".into());
    }
    Ok(a)
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let loaded = load(args)?;
    let recipe = &loaded.recipe;
    let family = recipe.family().map_err(|e| CliError::Usage(e.to_string()))?;
    if family != args.family.family() {
        return Err(CliError::Usage(format!(
            "the recipe is for the {family} family; --family names the {} family",
            args.family.family()
        )));
    }
    let low_thrust = family == traj_core::family::Family::LowThrust;
    let stop_after = match &args.stop_after {
        Some(name) => Some(recipe.stages.iter().position(|s| &s.name == name).ok_or_else(|| {
            let names: Vec<&str> = recipe.stages.iter().map(|s| s.name.as_str()).collect();
            CliError::Usage(format!(
                "--stop-after {name:?}: the recipe's stages are {}",
                names.join(", ")
            ))
        })?),
        None => None,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/main-{}", loaded.name)));
    let dataset = args.dataset.clone().unwrap_or_else(|| {
        PathBuf::from(if low_thrust {
            "runs/low-thrust-dataset".to_string()
        } else {
            format!("runs/dataset-{}", recipe.nodes)
        })
    });
    let io = |path: &Path, source| CliError::Io {
        path: path.to_path_buf(),
        source,
    };
    // A dataset of another family is refused before any work, naming both families.
    if let Ok(text) = std::fs::read_to_string(dataset.join("meta.json"))
        && let Ok(meta) = serde_json::from_str::<Value>(&text)
    {
        let found =
            crate::dataset::family_of(&meta).map_err(|e| CliError::Usage(format!("{}: {e}", dataset.display())))?;
        let wanted = args.family.family();
        if found != wanted {
            return Err(CliError::Usage(format!(
                "{}: a dataset of the {found} family; this needs one of the {wanted} family",
                dataset.display()
            )));
        }
    }

    std::fs::create_dir_all(&out).map_err(|e| io(&out, e))?;
    let mut stages = serde_json::Map::new();
    let mut seconds = serde_json::Map::new();
    let started = Instant::now();

    // 1. Dataset.
    let t = Instant::now();
    if dataset_ready(&dataset, recipe.nodes, family) {
        stages.insert("dataset".into(), json!({ "reused": dataset }));
    } else {
        eprintln!(
            "train-and-export: generating the {}-node {family} dataset in {}",
            recipe.nodes,
            dataset.display()
        );
        let mut dataset_args: Vec<String> = if low_thrust {
            vec!["low-thrust".into(), "dataset".into()]
        } else {
            vec!["dataset".into()]
        };
        dataset_args.extend([
            "--nodes".into(),
            recipe.nodes.to_string(),
            "--out".into(),
            path_arg(&dataset),
        ]);
        dataset_args.extend(recipe.dataset_args.iter().cloned());
        let v = stage(&dataset_args)?;
        stages.insert("dataset".into(), v);
    }
    seconds.insert("dataset".into(), json!(t.elapsed().as_secs_f64()));

    // 2. Training: the recipe's runs in order, each segment resumed from where it stands.
    let t = Instant::now();
    let configs_dir = out.join("configs");
    let mut trained = Vec::new();
    let mut previous: Option<PathBuf> = None;
    let mut stopped = false;
    'runs: for (first, segments) in recipe.runs() {
        let head = &segments[0];
        let dir = out.join("stages").join(format!("{:02}-{}", first + 1, head.name));
        let config_file = head.config.as_deref().unwrap_or_default();
        let config_path = configs_dir.join(config_file);
        let text = loaded.config_text(config_file)?;
        std::fs::create_dir_all(&configs_dir).map_err(|e| io(&configs_dir, e))?;
        crate::atomic::write_atomic(&config_path, text.as_bytes()).map_err(|e| io(&config_path, e))?;
        let state = |dir: &Path| {
            recipe::run_state(dir).map_err(|source| CliError::Train {
                run: Some(dir.to_path_buf()),
                source,
            })
        };
        let mut before = state(&dir)?;
        for (j, seg) in segments.iter().enumerate() {
            let index = first + j;
            let pending = recipe::next_segment(segments, before).is_some_and(|next| next <= j);
            let mut entry =
                json!({ "stage": seg.name, "run_dir": dir, "steps": seg.steps, "end_step": seg.end_step() });
            if pending {
                let mut train_args = if before.is_none() {
                    new_run_args(
                        &loaded,
                        seg,
                        &config_path,
                        &dir,
                        &dataset,
                        previous.as_deref(),
                        args.size,
                    )?
                } else {
                    eprintln!("train-and-export: stage {} continues {}", seg.name, dir.display());
                    vec![
                        "train".into(),
                        "--resume".into(),
                        path_arg(&dir),
                        "--steps".into(),
                        seg.steps.to_string(),
                    ]
                };
                if let Some(e) = seg.stop_at {
                    train_args.extend(["--stop-at".into(), e.to_string()]);
                }
                eprintln!(
                    "train-and-export: stage {} of {}: {} to step {}",
                    index + 1,
                    recipe.stages.len(),
                    seg.name,
                    seg.end_step()
                );
                let v = match stage(&train_args) {
                    Err(CliError::Interrupted(_)) => {
                        return Err(CliError::Interrupted(format!(
                            "stage {} checkpointed in {}; run the same command again to continue from there",
                            seg.name,
                            dir.display()
                        )));
                    }
                    other => other?,
                };
                let after = state(&dir)?;
                if after.is_none_or(|a| a.step != seg.end_step()) {
                    return Err(CliError::Check(CheckError::StageStep {
                        stage: seg.name.clone(),
                        dir: dir.clone(),
                        step: seg.end_step(),
                    }));
                }
                entry["ran"] = json!(true);
                entry["step"] = v["step"].clone();
                entry["wall_s"] = v["wall_s"].clone();
                entry["seconds_per_step"] = v["seconds_per_step"].clone();
                entry["last_ema_test_loss"] = v["last_ema_test_loss"].clone();
                before = after;
            } else {
                eprintln!("train-and-export: stage {} already done in {}", seg.name, dir.display());
                entry["ran"] = json!(false);
            }
            trained.push(entry);
            if stop_after == Some(index) {
                stopped = true;
                previous = Some(dir.clone());
                break 'runs;
            }
        }
        previous = Some(dir);
    }
    seconds.insert("train".into(), json!(t.elapsed().as_secs_f64()));
    stages.insert("train".into(), Value::Array(trained));
    let train_dir = previous.expect("a recipe has a stage");
    if stopped {
        seconds.insert("total".into(), json!(started.elapsed().as_secs_f64()));
        let text = format!(
            "train-and-export ({} recipe) -> {}: stopped after stage {}; run the same command without --stop-after to go on",
            loaded.name,
            out.display(),
            args.stop_after.as_deref().unwrap_or_default()
        );
        return Ok(Report {
            json: json!({ "recipe": loaded.name, "out": out, "dataset": dataset, "stopped_after": args.stop_after, "stages": stages, "seconds": seconds }),
            text,
        });
    }
    let model = crate::train::read_run_config(&train_dir)
        .map_err(|source| CliError::Train { run: None, source })?
        .model;
    if low_thrust {
        let stem = format!("low-thrust-ngf{}-n{}", model.ngf, model.nodes);
        let count = args.samples.unwrap_or(recipe.samples);
        return finish_low_thrust(
            &loaded.name,
            &out,
            &dataset,
            &train_dir,
            &stem,
            count,
            stages,
            seconds,
            started,
        );
    }
    // The exports' file stem, as `models/<stem>/<stem>-f16.trajw` names the shipped ones.
    let stem = format!("ncsnv2-ngf{}-n{}", model.ngf, model.nodes);

    // 3. Sampling on traj-core (the engine of the shipped evaluation), and one tch chain
    //    with the same portable noise for the denoising snapshots.
    let t = Instant::now();
    let samples = out.join("samples.npy");
    let snapshots = out.join("snapshots.npy");
    let count = args.samples.unwrap_or(recipe.samples);
    let every: Vec<String> = recipe
        .levels_every
        .map(|k| vec!["--levels-every".into(), k.to_string()])
        .unwrap_or_default();
    let mut sample_args = vec![
        "sample".into(),
        "--run".into(),
        path_arg(&train_dir),
        "--engine".into(),
        "core".into(),
        "--count".into(),
        count.to_string(),
        "--seed".into(),
        args.sample_seed.to_string(),
        "--out".into(),
        path_arg(&samples),
    ];
    sample_args.extend(every.iter().cloned());
    let mut sampled = stage(&sample_args)?;
    sampled.as_object_mut().map(|o| o.remove("settings"));
    stages.insert("sample".into(), sampled);
    let mut snapshot_args = vec![
        "sample".into(),
        "--run".into(),
        path_arg(&train_dir),
        "--engine".into(),
        "tch".into(),
        "--noise".into(),
        "portable".into(),
        "--count".into(),
        "1".into(),
        "--seed".into(),
        args.sample_seed.to_string(),
        "--out".into(),
        path_arg(&out.join("snapshot-sample.npy")),
        "--snapshots".into(),
        path_arg(&snapshots),
        "--snapshot-every".into(),
        "20".into(),
    ];
    snapshot_args.extend(every.iter().cloned());
    stage(&snapshot_args)?;
    seconds.insert("sample".into(), json!(t.elapsed().as_secs_f64()));

    // 4. Evaluation.
    let t = Instant::now();
    let eval_dir = out.join("evaluation");
    let mut evaluation = stage(&[
        "evaluate".into(),
        "--samples".into(),
        path_arg(&samples),
        "--dataset".into(),
        path_arg(&dataset),
        "--out".into(),
        path_arg(&eval_dir),
        "--snapshots".into(),
        path_arg(&snapshots),
        "--model".into(),
        format!("{stem} ({} recipe)", loaded.name),
    ])?;
    // The per-sample rows stay in evaluation.json; the job's report keeps the summary.
    if let Some(o) = evaluation.as_object_mut() {
        o.remove("per_sample");
    }
    seconds.insert("evaluate".into(), json!(t.elapsed().as_secs_f64()));

    // 5. Export: flat f16 and f32 (traj-core, firmware) and ONNX f32, each checked on reload.
    let t = Instant::now();
    let export_dir = out.join("export");
    let mut exports = serde_json::Map::new();
    for (format, dtype, ext) in [
        ("flat", "f16", "trajw"),
        ("flat", "f32", "trajw"),
        ("onnx", "f32", "onnx"),
    ] {
        let file = export_dir.join(format!("{stem}-{dtype}.{ext}"));
        exports.insert(format!("{format}-{dtype}"), export(&train_dir, format, dtype, &file)?);
    }
    seconds.insert("export".into(), json!(t.elapsed().as_secs_f64()));
    seconds.insert("total".into(), json!(started.elapsed().as_secs_f64()));
    let export_line = exports
        .values()
        .map(|v| {
            format!(
                "{} ({} bytes)",
                v["out"].as_str().unwrap_or("?"),
                v["bytes"].as_u64().unwrap_or(0)
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let export = Value::Object(exports);
    let summary = &evaluation["summary"];
    let mean = |k: &str| summary[k]["mean"].as_f64().unwrap_or(f64::NAN);
    let stage_lines: Vec<String> = stages["train"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|s| {
            let how = if s["ran"] == json!(true) {
                format!("trained, {:.1} s", s["wall_s"].as_f64().unwrap_or(0.0))
            } else {
                "already done".into()
            };
            format!(
                "    {} to step {} ({how})",
                s["stage"].as_str().unwrap_or("?"),
                s["end_step"]
            )
        })
        .collect();
    let text = format!(
        "train-and-export ({} recipe) -> {}\n  stages ({:.1} s):\n{}\n  {} samples in {:.1} s\n  mean DRN {:.3e}, EDRN {:.3e}, dv1 {:.3e}, dv2 {:.3e} (scaled)\n  evaluation: {}\n  export: {export_line}",
        loaded.name,
        out.display(),
        seconds["train"].as_f64().unwrap_or(0.0),
        stage_lines.join("\n"),
        count,
        seconds["sample"].as_f64().unwrap_or(0.0),
        mean("drn"),
        mean("edrn"),
        mean("dv1_scaled"),
        mean("dv2_scaled"),
        eval_dir.join("evaluation.json").display(),
    );
    Ok(Report {
        json: json!({
            "recipe": loaded.name, "out": out, "dataset": dataset, "final_run": train_dir,
            "stages": stages, "evaluation": evaluation, "export": export, "seconds": seconds,
        }),
        text,
    })
}

/// `traj export` of the run `train_dir` in `format` (flat or onnx) and `dtype` to `file`,
/// checked on reload; its report.
fn export(train_dir: &Path, format: &str, dtype: &str, file: &Path) -> Result<Value, CliError> {
    stage(&[
        "export".into(),
        "--run".into(),
        path_arg(train_dir),
        "--format".into(),
        format.into(),
        "--dtype".into(),
        dtype.into(),
        "--out".into(),
        path_arg(file),
    ])
}

/// The low-thrust family's end of the chain: the flat exports (f16 and f32, each checked on
/// reload) under `export/`, then `traj low-thrust benchmark` of the f32 export on `count`
/// held-out requests into `evaluation/`.
#[allow(clippy::too_many_arguments)] // the chain's state so far, each a distinct role
fn finish_low_thrust(
    name: &str,
    out: &Path,
    dataset: &Path,
    train_dir: &Path,
    stem: &str,
    count: usize,
    mut stages: serde_json::Map<String, Value>,
    mut seconds: serde_json::Map<String, Value>,
    started: Instant,
) -> Result<Report, CliError> {
    let t = Instant::now();
    let export_dir = out.join("export");
    let mut exports = serde_json::Map::new();
    for dtype in ["f16", "f32"] {
        let file = export_dir.join(format!("{stem}-{dtype}.trajw"));
        exports.insert(format!("flat-{dtype}"), export(train_dir, "flat", dtype, &file)?);
    }
    seconds.insert("export".into(), json!(t.elapsed().as_secs_f64()));
    let t = Instant::now();
    let eval_dir = out.join("evaluation");
    let evaluation = stage(&[
        "low-thrust".into(),
        "benchmark".into(),
        "--dataset".into(),
        path_arg(dataset),
        "--weights".into(),
        path_arg(&export_dir.join(format!("{stem}-f32.trajw"))),
        "--requests".into(),
        count.to_string(),
        "--out".into(),
        path_arg(&eval_dir),
    ])?;
    seconds.insert("evaluate".into(), json!(t.elapsed().as_secs_f64()));
    seconds.insert("total".into(), json!(started.elapsed().as_secs_f64()));
    let method = |key: &str| {
        let m = &evaluation["methods"][key];
        format!(
            "solved {}/{}, median converged {:.3}, {:.4} s per solved request",
            m["solved"],
            m["requests"],
            m["median_converged_fraction"].as_f64().unwrap_or(f64::NAN),
            m["per_solved_s"].as_f64().unwrap_or(f64::NAN)
        )
    };
    let text = format!(
        "train-and-export ({name} recipe) -> {}\n  training {:.1} s\n  random restarts: {}\n  nearest neighbour: {}\n  model: {}\n  evaluation: {}\n  export: {}",
        out.display(),
        seconds["train"].as_f64().unwrap_or(0.0),
        method("random_restarts"),
        method("nearest_neighbour"),
        method("model"),
        eval_dir.join("summary.json").display(),
        export_dir.display()
    );
    stages.insert("evaluate".into(), evaluation.clone());
    Ok(Report {
        json: json!({
            "recipe": name, "family": "low-thrust", "out": out, "dataset": dataset, "final_run": train_dir,
            "stages": stages, "evaluation": evaluation, "export": Value::Object(exports), "seconds": seconds,
        }),
        text,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::ScheduleSpec;
    use clap::Parser;

    /// The `shipped` recipe's last stage, resolved as `traj train` resolves it, is the shipped
    /// model's configuration (`models/ncsnv2-ngf8-n64/config.toml`), up to the paths of the
    /// dataset and the run it starts from.
    #[test]
    fn the_shipped_recipe_ends_in_the_shipped_configuration() {
        let loaded = Loaded::built_in(Preset::Shipped, FamilyArg::Ballistic).unwrap();
        let last = loaded.recipe.stages.last().unwrap();
        let tmp = std::env::temp_dir().join(format!("traj-recipe-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let config = tmp.join(last.config.as_deref().unwrap());
        std::fs::write(&config, loaded.config_text(last.config.as_deref().unwrap()).unwrap()).unwrap();
        let argv = new_run_args(
            &loaded,
            last,
            &config,
            &tmp.join("run"),
            Path::new("ds"),
            Some(Path::new("prev")),
            None,
        )
        .unwrap();
        let sized = new_run_args(
            &loaded,
            last,
            &config,
            &tmp.join("run"),
            Path::new("ds"),
            Some(Path::new("prev")),
            Some(ModelSize::Two),
        )
        .unwrap();
        assert!(sized.windows(2).any(|w| w[0] == "--ngf" && w[1] == "16"), "{sized:?}");
        let cli = super::super::Cli::try_parse_from(std::iter::once("traj".to_string()).chain(argv)).unwrap();
        let super::super::Command::Train(a) = &cli.command else {
            panic!("not a train command")
        };
        let (mut ours, spec) = super::super::train::resolve_new(a).unwrap();
        let ScheduleSpec::Explicit(schedule) = spec else {
            panic!("the last stage has an explicit schedule")
        };
        ours.schedule = schedule;
        let mut shipped = crate::train::read_run_config(Path::new(traj_models::RUN_DIR)).unwrap();
        shipped.dataset = ours.dataset.clone();
        shipped.init_from = ours.init_from.clone();
        assert_eq!(ours.to_toml(), shipped.to_toml());
        std::fs::remove_dir_all(&tmp).ok();
    }

    #[test]
    fn every_built_in_recipe_names_built_in_configurations() {
        for (&preset, &family) in Preset::value_variants()
            .iter()
            .flat_map(|p| FamilyArg::value_variants().iter().map(move |f| (p, f)))
        {
            let loaded = Loaded::built_in(preset, family).unwrap();
            assert_eq!(loaded.recipe.family().unwrap(), family.family());
            for s in &loaded.recipe.stages {
                if let Some(c) = &s.config {
                    let text = loaded.config_text(c).unwrap();
                    crate::train::config::parse_toml(&text, Path::new(c)).unwrap();
                }
            }
        }
    }

    /// The default recipe is one `traj train --config` run from fresh weights: one stage, no
    /// weights or moments carried in, no early stop.
    #[test]
    fn the_default_recipe_is_one_run_from_fresh_weights() {
        let loaded = Loaded::built_in(Preset::Default, FamilyArg::Ballistic).unwrap();
        let recipe = &loaded.recipe;
        assert_eq!(recipe.stages.len(), 1);
        let s = &recipe.stages[0];
        assert!(s.config.is_some() && !s.continues && !s.init_from_previous && !s.init_adam);
        assert_eq!(s.stop_at, None);
        assert_eq!((recipe.nodes, recipe.samples, recipe.levels_every), (64, 1000, None));
        let text = loaded.config_text(s.config.as_deref().unwrap()).unwrap();
        let (cfg, _) = crate::train::config::parse_toml(&text, Path::new("c.toml")).unwrap();
        assert_eq!(cfg.steps, s.steps);
    }
}
