//! The main job end to end on the smoke recipe (`configs/recipe-smoke.toml`): dataset, the
//! chain of training stages (a base run, a fine-tune that stops early and is continued, a
//! fine-tune that carries Adam's moments), sampling, evaluation and export (flat f16 and
//! f32, ONNX), with the exported files read back. The job is stopped after the second stage
//! and run again, so the test also checks that a stopped main job picks up where it was.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

/// The checkpoint's step and the total in the run's config.toml.
fn run_state(dir: &Path) -> (u64, u64) {
    let meta: Value = serde_json::from_slice(&std::fs::read(dir.join("checkpoint.json")).unwrap()).unwrap();
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let total = config
        .lines()
        .find_map(|l| l.strip_prefix("steps = "))
        .and_then(|v| v.trim().parse().ok())
        .expect("steps in config.toml");
    (meta["step"].as_u64().unwrap(), total)
}

#[test]
fn smoke_recipe_runs_the_whole_chain_and_resumes_where_it_stopped() {
    let dir = std::env::temp_dir().join(format!("traj-tae-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("main");
    let dataset = dir.join("dataset-16");
    let run = |extra: &[&str]| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_traj"));
        cmd.args(["train-and-export", "--preset", "smoke", "--json", "--out"])
            .arg(&out)
            .arg("--dataset")
            .arg(&dataset);
        let o = cmd.args(extra).output().expect("run traj");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<Value>(&o.stdout).expect("one JSON object")
    };
    let ran = |v: &Value| -> Vec<(String, bool)> {
        v["stages"]["train"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| (s["stage"].as_str().unwrap().to_owned(), s["ran"].as_bool().unwrap()))
            .collect()
    };
    let stages = out.join("stages");

    // 1. Up to the fine-tune that stops at step 10 of its 20-step schedule.
    let first = run(&["--stop-after", "fine-tune"]);
    assert_eq!(first["stopped_after"], "fine-tune");
    assert_eq!(ran(&first), [("base".to_owned(), true), ("fine-tune".to_owned(), true)]);
    assert_eq!(run_state(&stages.join("01-base")), (60, 60));
    assert_eq!(run_state(&stages.join("02-fine-tune")), (10, 20));
    assert!(
        !out.join("samples.npy").exists(),
        "no sampling before the chain is done"
    );

    // 2. The rest: the done stages are skipped, the continuation and the last stage run.
    let v = run(&[]);
    assert_eq!(
        ran(&v),
        [
            ("base".to_owned(), false),
            ("fine-tune".to_owned(), false),
            ("fine-tune-continued".to_owned(), true),
            ("fine-tune-adam".to_owned(), true)
        ]
    );
    assert!(v["stages"]["dataset"]["reused"].is_string());
    assert_eq!(run_state(&stages.join("02-fine-tune")), (24, 24));
    assert_eq!(run_state(&stages.join("04-fine-tune-adam")), (10, 10));
    // The last stage started from the fine-tune's run with its Adam moments.
    let last = std::fs::read_to_string(stages.join("04-fine-tune-adam/config.toml")).unwrap();
    assert!(
        last.contains("init_adam = true") && last.contains("02-fine-tune"),
        "{last}"
    );
    assert_eq!(v["stages"]["sample"]["count"], 32);
    let export = &v["export"];
    for (key, file) in [
        ("flat-f16", "export/ncsnv2-ngf4-n16-f16.trajw"),
        ("flat-f32", "export/ncsnv2-ngf4-n16-f32.trajw"),
        ("onnx-f32", "export/ncsnv2-ngf4-n16-f32.onnx"),
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
        assert_eq!(
            export[key]["bytes"].as_u64().unwrap(),
            std::fs::metadata(out.join(file)).unwrap().len(),
            "{key}"
        );
    }
    assert!(export["onnx-f32"]["check"]["max_rel_error"].as_f64().unwrap() <= 1e-4);
    // The f16 file is what the firmware embeds: it must open in traj-core with the last
    // stage's facts (its 260 levels down to sigma_L 0.005, its 10 steps).
    let bytes = traj_export::flat::AlignedBytes::copy_from(
        &std::fs::read(out.join("export/ncsnv2-ngf4-n16-f16.trajw")).unwrap(),
    );
    let view = traj_core::weights::WeightsView::from_bytes(bytes.as_slice()).expect("a valid weight file");
    let h = view.header();
    assert_eq!((h.ngf, h.nodes, h.train_steps, h.schedule.levels), (4, 16, 10, 260));
    assert!((h.schedule.sigma_min - 0.005).abs() < 1e-9, "{}", h.schedule.sigma_min);
    assert_eq!(view.dtype(), traj_core::weights::Dtype::F16);
    for f in ["f16", "f32"] {
        assert!(
            export[format!("flat-{f}")]["check"]["bit_exact_values"]
                .as_u64()
                .unwrap()
                > 0
        );
    }
    let drn = v["evaluation"]["summary"]["drn"]["mean"].as_f64().unwrap();
    assert!(drn.is_finite() && drn > 0.0, "{drn}");
    for f in [
        "samples.npy",
        "snapshots.npy",
        "evaluation/evaluation.json",
        "evaluation/snapshots.png",
        "configs/smoke.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(dataset.join("meta.json").is_file());

    // 3. Once everything is done, a third run trains nothing.
    let again = run(&["--samples", "4"]);
    assert!(ran(&again).iter().all(|(_, r)| !r), "{:?}", ran(&again));
    assert_eq!(again["stages"]["sample"]["count"], 4);

    // 4. An unknown stage name is a usage error (exit 2), naming the stages.
    let bad = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(["train-and-export", "--preset", "smoke", "--stop-after", "nope", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("fine-tune-adam"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Ctrl-C during a stage (the bad-input table, docs/bad-input.md): the stage checkpoints, the
/// job ends with one error line and exit status 2 saying how to go on, and nothing after the
/// stage (samples, exports) is written.
#[test]
fn ctrl_c_in_a_stage_checkpoints_and_says_how_to_continue() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let dir = std::env::temp_dir().join(format!("traj-tae-int-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    std::fs::copy(root.join("configs/smoke.toml"), dir.join("smoke.toml")).unwrap();
    // One long stage: it cannot finish before the signal arrives.
    std::fs::write(
        dir.join("recipe.toml"),
        "nodes = 16\nsamples = 4\nlevels_every = 8\n\n[[stage]]\nname = \"base\"\nconfig = \"smoke.toml\"\nsteps = 1000000\n",
    )
    .unwrap();
    let out = dir.join("main");
    let mut child = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(["train-and-export", "--recipe"])
        .arg(dir.join("recipe.toml"))
        .arg("--out")
        .arg(&out)
        .arg("--dataset")
        .arg(dir.join("dataset-16"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "ended early:\n{seen}");
        seen.push_str(&line);
        if line.contains("stage 1 of 1: base") {
            break;
        }
    }
    // Let the stage take a few steps (its metrics file appears with the first rows).
    let metrics = out.join("stages/01-base/metrics.csv");
    while std::fs::read_to_string(&metrics).map_or(0, |t| t.lines().count()) < 3 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(
        Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let status = child.wait().unwrap();
    let all = seen + &rest;
    assert_eq!(status.code(), Some(2), "{all}");
    let last = all.lines().rev().find(|l| !l.trim().is_empty()).unwrap();
    assert!(
        last.starts_with("error: interrupted (Ctrl-C): stage base checkpointed in")
            && last.ends_with("run the same command again to continue from there"),
        "{all}"
    );
    let ck: Value =
        serde_json::from_slice(&std::fs::read(out.join("stages/01-base/checkpoint.json")).unwrap()).unwrap();
    assert_eq!(ck["reason"], "interrupt");
    assert!(!out.join("samples.npy").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// The low-thrust chain on its smoke recipe (`configs/recipe-low-thrust-smoke.toml`): a 3 x 3
/// grid of minimum-fuel transfers, a tiny model, the flat exports (which name the low-thrust
/// family and record the training window) and the guess benchmark with the model beside the
/// baselines.
#[test]
fn the_low_thrust_smoke_recipe_runs_dataset_training_export_and_benchmark() {
    let dir = std::env::temp_dir().join(format!("traj-tae-lt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("main");
    let dataset = dir.join("dataset");
    let o = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args([
            "train-and-export",
            "--family",
            "low-thrust",
            "--preset",
            "smoke",
            "--json",
            "--out",
        ])
        .arg(&out)
        .arg("--dataset")
        .arg(&dataset)
        .output()
        .expect("run traj");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["family"], "low-thrust");
    let meta: Value = serde_json::from_slice(&std::fs::read(dataset.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["family"], "low-thrust");
    for dtype in ["f16", "f32"] {
        let path = out.join(format!("export/low-thrust-ngf4-n32-{dtype}.trajw"));
        let bytes = traj_export::flat::AlignedBytes::copy_from(&std::fs::read(&path).unwrap());
        let view = traj_core::weights::WeightsView::from_bytes(bytes.as_slice()).unwrap();
        let h = view.header();
        assert_eq!(h.family, traj_core::family::Family::LowThrust);
        assert_eq!(view.version(), traj_core::weights::VERSION, "a window needs 1.2");
        let w = h.window.expect("the window of the training data");
        // The grid's departures (2005-06-01 to 06-03) and times of flight (380 to 400 d) that
        // converged lie inside it.
        assert!(
            w.depart_first_mjd2000 >= 1978.0 && w.depart_last_mjd2000 <= 1980.0,
            "{w:?}"
        );
        assert!(
            w.tof_min_s >= 380.0 * 86_400.0 && w.tof_max_s <= 400.0 * 86_400.0,
            "{w:?}"
        );
    }
    let methods = &v["evaluation"]["methods"];
    for m in ["random_restarts", "nearest_neighbour", "model"] {
        assert!(methods[m]["requests"].as_u64().is_some(), "{m}: {}", methods[m]);
    }
    assert!(out.join("evaluation/summary.json").is_file() && out.join("evaluation/requests.csv").is_file());
    std::fs::remove_dir_all(&dir).ok();
}
