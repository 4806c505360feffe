//! The `traj` binary end to end: JSON output, files written, and errors with exit status 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn traj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "traj failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "--json prints one line: {text}");
    serde_json::from_str(&text).expect("valid JSON")
}

/// A path for one test's output folder, not created (the command creates it).
fn temp_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("cli-{name}")).join("out")
}

#[test]
fn ephem_json() {
    let v = json_of(&traj(&["ephem", "--body", "earth", "--date", "2005-01-01", "--json"]));
    assert_eq!(v["body"], "earth");
    assert_eq!(v["mjd2000"], 1827.0);
    // pykep (the oracle grid of tests/data, first row): Earth at 2005-01-01, metres, within 20 m.
    let r = &v["r_m"];
    assert!((r[0].as_f64().unwrap() - -27_064_411_934.164).abs() < 20.0);
    assert!((r[1].as_f64().unwrap() - 144_589_531_091.598).abs() < 20.0);
    let same = json_of(&traj(&["ephem", "--body", "earth", "--mjd2000", "1827", "--json"]));
    assert_eq!(same["r_m"], v["r_m"]);
}

#[test]
fn lambert_json_matches_pykep() {
    // The grid's first row: 2005-01-01, 120 days.
    let v = json_of(&traj(&[
        "lambert",
        "--r1-m",
        "-27064411934.16405,144589531091.59808",
        "--r2-m",
        "65165225931.23303,-202406885905.8011",
        "--tof-s",
        "10368000",
        "--json",
    ]));
    let v1 = &v["v1_m_s"];
    assert!((v1[0].as_f64().unwrap() - -27_366.787_554_239_552).abs() < 1e-6);
    assert!((v1[1].as_f64().unwrap() - -27_034.126_910_133_92).abs() < 1e-6);
    assert!(v["iterations"].as_u64().unwrap() >= 1);
}

#[test]
fn dataset_then_drn() {
    let dir = temp_dir("dataset");
    let out = dir.to_str().unwrap();
    let v = json_of(&traj(&["dataset", "--nodes", "16", "--out", out, "--json"]));
    assert_eq!(v["count"], 26_019);
    assert_eq!(v["nodes"], 16);
    assert!(v["max_drn"].as_f64().unwrap() <= 1e-12);
    for f in ["trajectories.npy", "scaled.npy", "meta.json", "dataset.png"] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let meta: Value = serde_json::from_slice(&std::fs::read(dir.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["split"]["test"].as_array().unwrap().len(), 2_602);
    assert_eq!(meta["rows"]["tof_days"].as_array().unwrap().len(), 26_019);

    let traj_file = dir.join("trajectories.npy");
    let d = json_of(&traj(&["drn", "--input", traj_file.to_str().unwrap(), "--json"]));
    assert_eq!(d["count"], 26_019);
    assert_eq!(d["failures"], 0);
    assert!(d["summary"]["drn"]["max"].as_f64().unwrap() <= 1e-12);
    // Exact Lambert arcs from Earth to Mars: no dv, no endpoint miss.
    assert!(d["summary"]["dv1_m_s"]["max"].as_f64().unwrap() < 1e-6);
    assert!(d["summary"]["earth_miss_km"]["max"].as_f64().unwrap() < 1e-3);
    assert!(d["summary"]["mars_miss_km"]["max"].as_f64().unwrap() < 1e-3);
    let rk = json_of(&traj(&[
        "drn",
        "--input",
        traj_file.to_str().unwrap(),
        "--propagator",
        "rk8",
        "--json",
    ]));
    assert!(rk["summary"]["drn"]["max"].as_f64().unwrap() <= 1e-10);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let cases: &[&[&str]] = &[
        &["ephem", "--body", "mars", "--date", "2005-02-30"],
        &["ephem", "--body", "mars", "--mjd2000", "99999"],
        &["lambert", "--r1-m", "1,0", "--r2-m", "0,1", "--tof-s", "-5"],
        &["lambert", "--r1-m", "1,nan", "--r2-m", "0,1", "--tof-s", "5"],
        &["lambert", "--r1-m", "0,0", "--r2-m", "0,1", "--tof-s", "5", "--mu", "1"],
        &["drn", "--input", "/nonexistent/file.npy"],
        &["dataset", "--nodes", "1", "--out", "/tmp/never"],
    ];
    for args in cases {
        let out = traj(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("error"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn drn_rejects_wrong_shapes() {
    let dir = temp_dir("shape");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.npy");
    traj_host::npy::write_f64(&path, &[2, 4, 8], &[1.0; 64]).unwrap();
    let out = traj(&["drn", "--input", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("[B, 5, n]"));
    // A file cut short is an error too, not a panic.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 9]).unwrap();
    let out = traj(&["drn", "--input", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).ok();
}

/// `traj export --weights` converts each shipped model's f32 flat file (no training run, no
/// tch reference) into exactly its shipped f16 file and its shipped ONNX, and refuses a file
/// that is not a weight file.
#[test]
fn export_from_a_flat_file_reproduces_the_shipped_exports() {
    let dir = temp_dir("export-from-flat");
    std::fs::create_dir_all(&dir).unwrap();
    for (f32_file, f16_file, onnx_file) in [
        (traj_models::F32_TRAJW, traj_models::F16_TRAJW, traj_models::F32_ONNX),
        (
            traj_models::size2::F32_TRAJW,
            traj_models::size2::F16_TRAJW,
            traj_models::size2::F32_ONNX,
        ),
    ] {
        let f16 = dir.join("f16.trajw");
        let onnx = dir.join("model.onnx");
        let export = |format: &str, dtype: &str, out: &Path| {
            traj(&[
                "--json",
                "export",
                "--weights",
                f32_file,
                "--format",
                format,
                "--dtype",
                dtype,
                "--out",
                out.to_str().unwrap(),
            ])
        };
        let out = export("flat", "f16", &f16);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(json_of(&out)["source"], "traj-core");
        assert!(
            std::fs::read(&f16).unwrap() == std::fs::read(f16_file).unwrap(),
            "{f16_file}"
        );
        let out = export("onnx", "f32", &onnx);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let report = json_of(&out);
        assert_eq!(report["check"]["reference"], "traj-core");
        assert!(report["check"]["max_rel_error"].as_f64().unwrap() <= 1e-4, "{report}");
        assert!(
            std::fs::read(&onnx).unwrap() == std::fs::read(onnx_file).unwrap(),
            "{onnx_file}"
        );
    }

    let bad = dir.join("bad.trajw");
    std::fs::write(&bad, b"not weights").unwrap();
    let out = traj(&[
        "export",
        "--weights",
        bad.to_str().unwrap(),
        "--out",
        dir.join("x").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a valid weight file"));
    assert!(!dir.join("x").exists());
}
