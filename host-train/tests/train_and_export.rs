//! The main job end to end on the smoke preset: dataset, training, sampling, evaluation,
//! and the report that says export is not there yet.

use std::process::Command;

use serde_json::Value;

#[test]
fn smoke_preset_runs_the_whole_pipeline() {
    let dir = std::env::temp_dir().join(format!("traj-tae-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("main");
    let dataset = dir.join("dataset-16");
    let run = |extra: &[&str]| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_traj"));
        cmd.args(["train-and-export", "--preset", "smoke", "--json", "--out"]).arg(&out).arg("--dataset").arg(&dataset);
        cmd.args(extra).output().expect("run traj")
    };
    let first = run(&[]);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let v: Value = serde_json::from_slice(&first.stdout).expect("one JSON object");
    assert_eq!(v["preset"], "smoke");
    assert_eq!(v["stages"]["train"]["step"], 60);
    assert_eq!(v["stages"]["sample"]["count"], 32);
    assert!(v["export"].as_str().unwrap().starts_with("skipped"));
    let drn = v["evaluation"]["summary"]["drn"]["mean"].as_f64().unwrap();
    assert!(drn.is_finite() && drn > 0.0, "{drn}");
    for f in ["samples.npy", "snapshots.npy", "evaluation/evaluation.json", "train/checkpoint.safetensors", "train/metrics.csv"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(dataset.join("meta.json").is_file());

    // A second run reuses the dataset and continues training from the checkpoint.
    let second = run(&["--steps", "70"]);
    assert!(second.status.success(), "{}", String::from_utf8_lossy(&second.stderr));
    let v: Value = serde_json::from_slice(&second.stdout).unwrap();
    assert!(v["stages"]["dataset"]["reused"].is_string());
    assert_eq!(v["stages"]["train"]["step"], 70);
    std::fs::remove_dir_all(&dir).ok();
}
