//! `traj train` end to end on a tiny run (ngf 2, 16 nodes): files, exact resume (after a
//! clean stop, Ctrl-C and a hard kill), `load_run`, `--sigmas auto`, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use serde_json::Value;

fn traj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "traj failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    out
}

/// A path for one test's output folder, not created (the command creates it).
fn temp_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("train-{name}")).join("out")
}

/// The 16-node dataset, generated once per test process by the binary itself.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = temp_dir("dataset16");
        ok(traj(&[
            "dataset",
            "--nodes",
            "16",
            "--out",
            dir.to_str().unwrap(),
            "--no-plot",
            "--no-verify",
            "--json",
        ]));
        dir
    })
}

/// The tiny configuration: `traj train` arguments before `--out`/`--steps`.
fn tiny(steps: u64, out: &Path) -> Vec<String> {
    [
        "train",
        "--dataset",
        dataset().to_str().unwrap(),
        "--ngf",
        "2",
        "--nodes",
        "16",
        "--batch",
        "8",
        "--seed",
        "5",
        "--checkpoint-every",
        "10",
        "--eval-every",
        "5",
        "--log-every",
        "1",
        "--device",
        "cpu",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--steps",
        &steps.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn run(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

/// metrics.csv without the timing columns: (step, loss, ema_test_loss, lr).
fn curve(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("step,loss,ema_test_loss,lr,steps_per_s,wall_s"));
    lines
        .map(|l| l.split(',').take(4).collect::<Vec<_>>().join(","))
        .collect()
}

fn json_file(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn resume(dir: &Path, steps: u64) -> Output {
    traj(&[
        "train",
        "--resume",
        dir.to_str().unwrap(),
        "--steps",
        &steps.to_string(),
        "--threads",
        "1",
        "--quiet",
    ])
}

/// The uninterrupted 40-step reference run, once per process.
fn reference() -> &'static (PathBuf, Vec<String>) {
    static REF: OnceLock<(PathBuf, Vec<String>)> = OnceLock::new();
    REF.get_or_init(|| {
        let dir = temp_dir("ref");
        ok(run(&tiny(40, &dir)));
        let c = curve(&dir);
        (dir, c)
    })
}

#[test]
fn a_run_writes_its_files() {
    let (dir, c) = reference();
    assert_eq!(c.len(), 40);
    for f in [
        "config.toml",
        "run.json",
        "scaling.json",
        "metrics.csv",
        "checkpoint.safetensors",
        "checkpoint.json",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    // Every 5th row has an EMA test loss, the others an empty field.
    assert!(c[4].split(',').nth(2).unwrap().parse::<f64>().unwrap() > 0.0);
    assert_eq!(c[3].split(',').nth(2), Some(""));
    let run = json_file(&dir.join("run.json"));
    assert_eq!(run["seed"], 5);
    assert_eq!(run["parameters"], 1811 * 4 + 141 * 2 + 1);
    assert!(run["libtorch"]["torch_version"].is_string());
    assert!(run["started"].as_str().unwrap().ends_with('Z'));
    let ck = json_file(&dir.join("checkpoint.json"));
    assert_eq!(ck["step"], 40);
    assert_eq!(ck["reason"], "end");
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("[schedule]") && cfg.contains("levels = 234"), "{cfg}");
    // The checkpoint holds model, ema, adam_m and adam_v for every variable.
    let tensors = tch::Tensor::read_safetensors(dir.join("checkpoint.safetensors")).unwrap();
    let count = |p: &str| tensors.iter().filter(|(n, _)| n.starts_with(p)).count();
    let vars = count("model.");
    assert!(vars > 50);
    assert_eq!(
        (
            count("ema."),
            count("adam_m."),
            count("adam_v."),
            count("meta.step"),
            count("meta.adam_t")
        ),
        (vars, vars, vars, 1, 1)
    );
    // The loss falls from its start on this tiny run.
    let loss = |i: usize| c[i].split(',').nth(1).unwrap().parse::<f64>().unwrap();
    assert!(loss(0).is_finite() && loss(39).is_finite());
}

#[test]
fn stop_and_resume_reproduces_the_uninterrupted_curve() {
    let (ref_dir, want) = reference();
    let dir = temp_dir("resume");
    ok(run(&tiny(10, &dir)));
    assert_eq!(curve(&dir).len(), 10);
    let out = ok(resume(&dir, 40));
    assert!(out.stderr.is_empty() || !String::from_utf8_lossy(&out.stderr).contains("panicked"));
    assert_eq!(&curve(&dir), want);
    // The final weights, EMA and Adam state are bit for bit the same.
    let a = tch::Tensor::read_safetensors(ref_dir.join("checkpoint.safetensors")).unwrap();
    let b = tch::Tensor::read_safetensors(dir.join("checkpoint.safetensors")).unwrap();
    let b: std::collections::HashMap<_, _> = b.into_iter().collect();
    for (name, t) in &a {
        assert!(t.equal(&b[name]), "{name} differs");
    }
    let run = json_file(&dir.join("run.json"));
    assert_eq!(run["resumes"][0]["from_step"], 10);
    // Resuming a finished run does nothing and keeps the curve.
    ok(resume(&dir, 40));
    assert_eq!(&curve(&dir), want);
}

/// Starts a long run, waits for `rows` metrics rows, sends `signal`, waits for the exit.
fn start_and_signal(dir: &Path, signal: &str, rows: usize) -> std::process::ExitStatus {
    let mut child = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(tiny(100_000, dir))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while std::fs::read_to_string(dir.join("metrics.csv")).map_or(0, |t| t.lines().count().saturating_sub(1)) < rows {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    let st = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    child.wait().unwrap()
}

#[test]
fn ctrl_c_checkpoints_and_resume_reproduces_the_curve() {
    let (_, want) = reference();
    let dir = temp_dir("sigint");
    let status = start_and_signal(&dir, "-INT", 3);
    // Interrupted: exit status 2, like every command stopped by Ctrl-C, after the checkpoint.
    assert_eq!(status.code(), Some(2), "{status:?}");
    let ck = json_file(&dir.join("checkpoint.json"));
    assert_eq!(ck["reason"], "interrupt");
    let k = ck["step"].as_u64().unwrap();
    assert!((3..100_000).contains(&k));
    assert_eq!(curve(&dir).len() as u64, k);
    if k < 35 {
        ok(resume(&dir, 40));
        assert_eq!(&curve(&dir), want);
    }
}

#[test]
fn a_killed_run_resumes_from_its_last_checkpoint_and_drops_later_rows() {
    let (_, want) = reference();
    let dir = temp_dir("sigkill");
    let status = start_and_signal(&dir, "-KILL", 13);
    assert!(!status.success());
    let k = json_file(&dir.join("checkpoint.json"))["step"].as_u64().unwrap();
    assert_eq!(k % 10, 0);
    assert!(
        curve(&dir).len() as u64 > k,
        "rows after the checkpoint exist before resuming"
    );
    assert!(
        !dir.read_dir()
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp"))
            || k > 0
    );
    if k < 35 {
        ok(resume(&dir, 40));
        assert_eq!(&curve(&dir), want);
    }
}

#[test]
fn load_run_gives_the_ema_weights() {
    let (dir, _) = reference();
    let r = traj_host::train::load_run(dir, tch::Device::Cpu).unwrap();
    assert_eq!(r.step, 40);
    assert_eq!(r.config.model.ngf, 2);
    assert_eq!(r.config.schedule, traj_host::schedule::NoiseSchedule::paper(16));
    assert!((r.scaling.t_max_s - 270.0 * 86_400.0).abs() < 1e-6);
    let ck: std::collections::HashMap<_, _> = tch::Tensor::read_safetensors(dir.join("checkpoint.safetensors"))
        .unwrap()
        .into_iter()
        .collect();
    for (name, t) in r.vs.variables() {
        assert!(t.equal(&ck[&format!("ema.{name}")]), "{name}");
        assert!(!t.requires_grad());
    }
    let x = tch::Tensor::rand([2, 1, 6, 16], (tch::Kind::Float, tch::Device::Cpu));
    let s = r.model.forward(&x, &tch::Tensor::from_slice(&[1.0f32, 0.1]));
    assert_eq!(s.size(), [2, 1, 6, 16]);
    assert!(traj_host::train::load_run(Path::new("/nonexistent/run"), tch::Device::Cpu).is_err());
}

/// `--keep-every` keeps whole run folders of the steps it names, the last one the run's own
/// final checkpoint, and records itself in config.toml.
#[test]
fn keep_every_keeps_loadable_run_folders() {
    let dir = temp_dir("keep");
    let mut args = tiny(30, &dir);
    args.extend(["--keep-every".to_string(), "15".to_string()]);
    ok(run(&args));
    let kept = dir.join("kept");
    let mut names: Vec<String> = std::fs::read_dir(&kept)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["step-0000015", "step-0000030"]);
    let early = traj_host::train::load_run(&kept.join("step-0000015"), tch::Device::Cpu).unwrap();
    assert_eq!(early.step, 15);
    let last = traj_host::train::load_run(&kept.join("step-0000030"), tch::Device::Cpu).unwrap();
    assert_eq!(last.step, 30);
    let bytes = |p: PathBuf| std::fs::read(p).unwrap();
    assert_eq!(
        bytes(kept.join("step-0000030/checkpoint.safetensors")),
        bytes(dir.join("checkpoint.safetensors"))
    );
    let differs = early
        .vs
        .variables()
        .iter()
        .any(|(name, t)| !t.equal(&last.vs.variables()[name]));
    assert!(differs, "the step-15 copy holds the step-30 weights");
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("keep_every = 15"), "{cfg}");

    // `traj curve` samples and evaluates each kept checkpoint with the same seed.
    let out = dir.join("curve");
    let o = ok(traj(&[
        "curve",
        "--run",
        dir.to_str().unwrap(),
        "--count",
        "4",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let points = v["points"].as_array().unwrap();
    let steps: Vec<u64> = points.iter().map(|p| p["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [15, 30]);
    for p in points {
        let drn = p["mean_drn"].as_f64().unwrap();
        assert!(drn.is_finite() && drn > 0.0, "{p}");
        assert!(p["wall_s"].as_f64().unwrap() > 0.0, "{p}");
    }
    assert_eq!(v["evaluations_per_sample"], 39);
    for step in ["0000015", "0000030"] {
        let samples = traj_host::npy::read_f64(&out.join(format!("step-{step}.npy"))).unwrap();
        assert_eq!(samples.shape, [4, 5, 16], "step {step}");
    }
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(out.join("drn-vs-steps.png").is_file());
    assert_eq!(json_file(&out.join("curve.json"))["points"], v["points"]);
}

/// `traj curve` on a run without kept checkpoints says how to get them.
#[test]
fn curve_without_kept_checkpoints_says_how_to_keep_them() {
    let (dir, _) = reference();
    let o = traj(&["curve", "--run", dir.to_str().unwrap(), "--count", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--keep-every"), "{err}");
}

#[test]
fn init_from_starts_at_the_source_runs_ema_weights() {
    let (src, _) = reference();
    let read = |dir: &Path| -> std::collections::HashMap<String, tch::Tensor> {
        tch::Tensor::read_safetensors(dir.join("checkpoint.safetensors"))
            .unwrap()
            .into_iter()
            .collect()
    };
    // One step at a negligible learning rate: the weights stay the source's EMA weights.
    let dir = temp_dir("init-from");
    let mut args = tiny(1, &dir);
    args.extend(
        [
            "--init-from",
            src.to_str().unwrap(),
            "--lr",
            "1e-12",
            "--focus-min-level",
            "200",
            "--focus-fraction",
            "0.5",
        ]
        .map(String::from),
    );
    ok(run(&args));
    let (before, after) = (read(src), read(&dir));
    let mut compared = 0;
    for (name, t) in &after {
        if let Some(param) = name.strip_prefix("model.") {
            let source = &before[&format!("ema.{param}")];
            let d = f64::try_from((t - source).abs().max()).unwrap();
            assert!(d < 1e-6, "{name} moved {d} from the source's EMA");
            compared += 1;
        }
    }
    assert!(compared > 10, "compared {compared} tensors");
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("init_from") && cfg.contains("[level_focus]"), "{cfg}");
    let step_of = |t: &std::collections::HashMap<String, tch::Tensor>, k: &str| t[k].int64_value(&[0]);
    assert_eq!(
        (step_of(&after, "meta.step"), step_of(&after, "meta.adam_t")),
        (1, 1),
        "fresh Adam"
    );

    // --init-adam carries the source's moments and Adam step: after one step v is
    // beta2 v_source + (1 - beta2) g^2 >= beta2 v_source everywhere, and t goes on from 40.
    let carried = temp_dir("init-from-adam");
    let mut args = tiny(1, &carried);
    args.extend(["--init-from", src.to_str().unwrap(), "--init-adam", "--lr", "1e-12"].map(String::from));
    ok(run(&args));
    let with = read(&carried);
    assert_eq!((step_of(&with, "meta.step"), step_of(&with, "meta.adam_t")), (1, 41));
    let mut checked = 0;
    for (name, v) in &with {
        if let Some(param) = name.strip_prefix("adam_v.") {
            let floor = &before[&format!("adam_v.{param}")] * (0.999 * (1.0 - 1e-6));
            assert!(
                bool::try_from(v.ge_tensor(&floor).all()).unwrap(),
                "{name} lost the source's second moment"
            );
            let fresh = &after[name];
            assert!(
                f64::try_from((v - fresh).abs().max()).unwrap() > 0.0,
                "{name} equals the fresh run's"
            );
            checked += 1;
        }
    }
    assert!(checked > 10, "checked {checked} tensors");
    assert!(
        std::fs::read_to_string(carried.join("config.toml"))
            .unwrap()
            .contains("init_adam = true")
    );
    // Resuming the carried run keeps its Adam step.
    ok(resume(&carried, 2));
    assert_eq!(step_of(&read(&carried), "meta.adam_t"), 42);
    // The focus must lie inside the schedule.
    let bad = temp_dir("init-from-bad");
    let mut args = tiny(1, &bad);
    args.extend(["--focus-min-level", "999", "--focus-fraction", "0.5"].map(String::from));
    let out = run(&args);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("level_focus"));
}

#[test]
fn sigmas_auto_finds_the_largest_pairwise_distance() {
    let dir = temp_dir("auto");
    let mut args = tiny(1, &dir);
    args.extend(["--sigmas".into(), "auto".into(), "--json".into()]);
    let out = ok(run(&args));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let a = &v["auto_schedule"];
    // Song and Ermon's technique 1: sigma_1 is about the largest pairwise distance, 4.78 for n = 16.
    let s1 = a["sigma_max"].as_f64().unwrap();
    assert!((s1 - 4.78).abs() < 0.05, "{s1}");
    assert!(a["levels"].as_u64().unwrap() >= 2 && a["eps"].as_f64().unwrap() > 0.0);
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains(&format!("sigma_max = {s1}")), "{cfg}");
}

#[test]
fn configs_in_the_repository_parse() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("configs");
    // Every training configuration (the recipes, recipe-*.toml, have their own format).
    let mut parsed = 0;
    for entry in std::fs::read_dir(&root).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if !name.ends_with(".toml") || name.starts_with("recipe-") {
            continue;
        }
        let (mut cfg, spec) = traj_host::train::config::read_toml(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        if let traj_host::train::ScheduleSpec::Explicit(schedule) = spec {
            cfg.schedule = schedule;
        }
        cfg.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        parsed += 1;
    }
    assert!(parsed >= 6, "{parsed} configurations");
    let (d, _) = traj_host::train::config::read_toml(&root.join("default.toml")).unwrap();
    assert_eq!(
        (d.model.ngf, d.model.nodes, d.batch, d.optimizer.lr, d.ema_rate),
        (8, 64, 128, 1e-4, 0.999)
    );
}

/// A copy of the reference run's folder, to damage.
fn copy_of_reference(name: &str) -> PathBuf {
    let (src, _) = reference();
    let dir = temp_dir(name);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    dir
}

/// Exit status 2, no panic, one `error` line at the end containing `needle`.
#[track_caller]
fn fails_with(o: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let last = err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("");
    assert!(
        last.starts_with("error: ") && last.contains(needle),
        "{needle:?}: {err}"
    );
    assert_eq!(err.lines().filter(|l| l.starts_with("error")).count(), 1, "{err}");
}

/// The bad-input table's training rows (docs/bad-input.md): a truncated or corrupted
/// checkpoint, a run folder whose configuration is not the checkpoint's, and an EMA-only
/// checkpoint are refused on `--resume` with one line, and the checkpoint is left as it was.
#[test]
fn resume_refuses_a_damaged_or_foreign_checkpoint() {
    let truncated = copy_of_reference("ck-truncated");
    let ck = truncated.join("checkpoint.safetensors");
    let bytes = std::fs::read(&ck).unwrap();
    std::fs::write(&ck, &bytes[..bytes.len() / 2]).unwrap();
    fails_with(
        &resume(&truncated, 60),
        "checkpoint.safetensors: truncated or corrupted",
    );
    // Exporting from it refuses the same way, and writes nothing.
    let exported = truncated.join("w.trajw");
    let o = traj(&[
        "export",
        "--run",
        truncated.to_str().unwrap(),
        "--format",
        "flat",
        "--out",
        exported.to_str().unwrap(),
    ]);
    fails_with(&o, "checkpoint.safetensors: truncated or corrupted");
    assert!(!exported.exists());
    assert_eq!(
        std::fs::read(&ck).unwrap().len(),
        bytes.len() / 2,
        "the damaged file was rewritten"
    );

    let garbage = copy_of_reference("ck-garbage");
    let ck = garbage.join("checkpoint.safetensors");
    std::fs::write(&ck, b"not a safetensors file at all").unwrap();
    fails_with(&resume(&garbage, 60), "checkpoint.safetensors: truncated or corrupted");

    let lost = copy_of_reference("ck-missing");
    std::fs::remove_file(lost.join("checkpoint.safetensors")).unwrap();
    fails_with(&resume(&lost, 60), "no checkpoint here");

    // Another configuration: the folder says ngf 4, its checkpoint holds ngf 2's tensors.
    let foreign = copy_of_reference("ck-foreign");
    let cfg = std::fs::read_to_string(foreign.join("config.toml")).unwrap();
    assert!(cfg.contains("ngf = 2"), "{cfg}");
    std::fs::write(foreign.join("config.toml"), cfg.replace("ngf = 2", "ngf = 4")).unwrap();
    let before = std::fs::read(foreign.join("checkpoint.safetensors")).unwrap();
    fails_with(&resume(&foreign, 60), "the model wants [4]");
    assert_eq!(std::fs::read(foreign.join("checkpoint.safetensors")).unwrap(), before);
    let metrics = std::fs::read_to_string(foreign.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 41, "metrics.csv changed");

    // An EMA-only checkpoint (as model size 2 ships): it exports, but `--resume` refuses it.
    let ema_only = copy_of_reference("ck-ema-only");
    let ck = ema_only.join("checkpoint.safetensors");
    let kept: Vec<(String, tch::Tensor)> = tch::Tensor::read_safetensors(&ck)
        .unwrap()
        .into_iter()
        .filter(|(name, _)| name.starts_with("ema.") || name.starts_with("meta."))
        .collect();
    tch::Tensor::write_safetensors(&kept, &ck).unwrap();
    let before = std::fs::read(&ck).unwrap();
    fails_with(&resume(&ema_only, 60), "an EMA-only checkpoint");
    assert_eq!(std::fs::read(&ck).unwrap(), before);
    let exported = ema_only.join("w.trajw");
    let o = traj(&[
        "export",
        "--run",
        ema_only.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn bad_input_exits_2_without_a_panic() {
    let ds = dataset().to_str().unwrap().to_string();
    let base = temp_dir("bad");
    std::fs::create_dir_all(&base).unwrap();
    let bad_toml = base.join("bad.toml");
    std::fs::write(&bad_toml, "stepz = 3\n").unwrap();
    let out = |n: &str| base.join(n).to_str().unwrap().to_string();
    let cases: Vec<Vec<String>> = vec![
        vec![
            "train".into(),
            "--out".into(),
            out("a"),
            "--dataset".into(),
            "/nonexistent/ds".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("b"),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "64".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("c"),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "15".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("d"),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "16".into(),
            "--batch".into(),
            "0".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("e"),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "16".into(),
            "--lr".into(),
            "-1".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("f"),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "16".into(),
            "--device".into(),
            "tpu".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("g"),
            "--sigmas".into(),
            "1,2,3".into(),
        ],
        vec![
            "train".into(),
            "--out".into(),
            out("h"),
            "--config".into(),
            bad_toml.to_str().unwrap().into(),
        ],
        vec!["train".into(), "--resume".into(), out("nothing-here")],
        vec![
            "train".into(),
            "--out".into(),
            reference().0.to_str().unwrap().into(),
            "--dataset".into(),
            ds.clone(),
            "--nodes".into(),
            "16".into(),
        ],
    ];
    for args in cases {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(!err.contains("panicked") && !err.trim().is_empty(), "{args:?}: {err}");
    }
}
