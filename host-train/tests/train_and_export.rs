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
