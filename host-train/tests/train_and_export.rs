//! The main job end to end on the smoke preset: dataset, training, sampling, evaluation and
//! export (flat f16 and f32, ONNX), with the exported files read back.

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
    let export = &v["export"];
    for (key, file) in [
        ("flat-f16", "export/ncsnv2-ngf4-n16-f16.trajw"),
        ("flat-f32", "export/ncsnv2-ngf4-n16-f32.trajw"),
        ("onnx-f32", "export/ncsnv2-ngf4-n16-f32.onnx"),
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
        assert_eq!(export[key]["bytes"].as_u64().unwrap(), std::fs::metadata(out.join(file)).unwrap().len(), "{key}");
    }
    assert!(export["onnx-f32"]["check"]["max_rel_error"].as_f64().unwrap() <= 1e-4);
    // The f16 file is what the firmware embeds: it must open in traj-core with the run's facts.
    let bytes = traj_export::flat::AlignedBytes::copy_from(&std::fs::read(out.join("export/ncsnv2-ngf4-n16-f16.trajw")).unwrap());
    let view = traj_core::weights::WeightsView::from_bytes(bytes.as_slice()).expect("a valid weight file");
    let h = view.header();
    assert_eq!((h.ngf, h.nodes, h.train_steps), (4, 16, 60));
    assert_eq!(view.dtype(), traj_core::weights::Dtype::F16);
    for f in ["f16", "f32"] {
        assert_eq!(export[format!("flat-{f}")]["check"]["bit_exact_values"].as_u64().unwrap() > 0, true);
    }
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
