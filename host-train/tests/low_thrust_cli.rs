//! `traj low-thrust solve` end to end: pykep's case A solved to pykep's final mass, the files
//! it writes, a request with no converged start (a result, exit 0), and the bad-input rows of
//! docs/bad-input.md (exit 2, one line naming the key, nothing written).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::{Value, json};

/// pykep's best final mass for case A, kg.
const CASE_A_M_FINAL_KG: f64 = 1259.9008822;

fn traj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/low-thrust")
        .join(name)
}

fn case_a() -> Value {
    serde_json::from_slice(&std::fs::read(example("case-a.json")).unwrap()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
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

#[test]
fn case_a_reaches_pykeps_final_mass_and_writes_its_files() {
    let dir = traj_test_support::scratch_dir("lt-case-a");
    let out = dir.join("out");
    let v = json_of(&traj(&[
        "low-thrust",
        "solve",
        s(&example("case-a.json")),
        "--json",
        "--starts",
        "5",
        "--out",
        s(&out),
    ]));
    assert_eq!(v["converged"], true);
    let m = v["m_final_kg"].as_f64().unwrap();
    assert!((m - CASE_A_M_FINAL_KG).abs() <= 1e-3, "m_final {m} kg");
    assert_eq!(v["starts_tried"], 5);
    assert!(v["starts_converged"].as_u64().unwrap() >= 1);
    assert!((v["tof_days"].as_f64().unwrap() - 250.0).abs() < 1e-9);
    assert!(v["residual"].as_f64().unwrap() <= 1e-9);
    assert!(v["thrust_arcs"].as_u64().unwrap() >= 1);
    for k in ["lambda_r", "lambda_v"] {
        assert_eq!(v["costates"][k].as_array().unwrap().len(), 3, "{k}");
    }
    assert!(v["costates"]["lambda0"].as_f64().unwrap() > 0.0);
    assert_eq!(v["costates"]["units"]["length_m"], 149_597_870_700.0);
    assert!(v["costates"].get("tf").is_none(), "tf only for the time objective");
    assert_eq!(v["problem"]["mu_m3_s2_default"], true);
    assert_eq!(v["problem"]["g0_m_s2_default"], true);
    assert_eq!(v["problem"]["thrust_n"], 0.6);
    for k in ["total_s", "per_start_s", "per_converged_s"] {
        assert!(v["timings"][k].as_f64().unwrap() >= 0.0, "{k}");
    }
    for k in [
        "iterations",
        "propagations",
        "integrator_steps",
        "hamiltonian_drift",
        "eps",
    ] {
        assert!(v[k].is_number(), "{k}");
    }
    assert!(v.get("reason").is_none());

    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,m_kg,throttle,ux,uy,uz,rho")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 400);
    assert!(rows.iter().all(|r| r.len() == 13 && r.iter().all(|x| x.is_finite())));
    assert_eq!(rows[0][0], 0.0);
    assert!((rows[399][7] - CASE_A_M_FINAL_KG).abs() <= 1e-3);
    assert!(std::fs::metadata(out.join("trajectory.png")).unwrap().len() > 10_000);
    let summary: Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary, v, "summary.json is the --json report");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn no_converged_start_is_a_result_with_its_reason() {
    let dir = traj_test_support::scratch_dir("lt-weak");
    let mut p = case_a();
    p["thrust_n"] = json!(0.01); // far too weak for 250 days
    let file = dir.join("weak.json");
    std::fs::write(&file, p.to_string()).unwrap();
    let out = dir.join("out");
    let v = json_of(&traj(&[
        "low-thrust",
        "solve",
        s(&file),
        "--json",
        "--starts",
        "2",
        "--out",
        s(&out),
    ]));
    assert_eq!(v["converged"], false);
    assert!(!v["reason"].as_str().unwrap().is_empty());
    assert_eq!(v["m_final_kg"], Value::Null);
    assert_eq!(v["starts_converged"], 0);
    let mut names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(names, ["summary.json"], "only the result is written");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Exit status 2, no panic, nothing on stdout, one stderr line `error: ...` containing `needle`.
#[track_caller]
fn fails_with(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit status; stderr:\n{err}");
    assert!(!err.contains("panicked"), "a panic:\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one stderr line:\n{err}");
    assert!(lines[0].starts_with("error: "), "not an error line: {}", lines[0]);
    assert!(
        lines[0].contains(needle),
        "{needle:?} not in the error line: {}",
        lines[0]
    );
    assert!(out.stdout.is_empty(), "stdout on an error");
}

#[test]
fn bad_problem_files_name_the_key_and_write_nothing() {
    let dir = traj_test_support::scratch_dir("lt-bad");
    let bodies = json!({"m0_kg": 1500, "thrust_n": 0.6, "isp_s": 3000, "tof_days": 400, "objective": "fuel",
                        "depart": "2005-06-21", "from": "earth", "to": "mars"});
    let edit = |base: &Value, key: &str, value: Option<Value>| {
        let mut v = base.clone();
        match value {
            Some(x) => v[key] = x,
            None => {
                v.as_object_mut().unwrap().remove(key);
            }
        }
        v.to_string()
    };
    let a = case_a();
    let rows: Vec<(&str, String, &str)> = vec![
        ("missing-key", edit(&a, "isp_s", None), "key \"isp_s\" is missing"),
        (
            "nan-string",
            edit(&a, "v0_m_s", Some(json!([1.0, "NaN", 2.0]))),
            "key \"v0_m_s[1]\": must be a finite number",
        ),
        (
            "null",
            edit(&a, "m0_kg", Some(Value::Null)),
            "key \"m0_kg\": must be a finite number, got null",
        ),
        (
            "negative-thrust",
            edit(&a, "thrust_n", Some(json!(-0.6))),
            "key \"thrust_n\": must be positive",
        ),
        (
            "zero-tof",
            edit(&a, "tof_days", Some(json!(0))),
            "key \"tof_days\": must be positive",
        ),
        (
            "vector-length",
            edit(&a, "rf_m", Some(json!([1e11, 2e11]))),
            "key \"rf_m\": must hold 3 numbers",
        ),
        (
            "objective",
            edit(&a, "objective", Some(json!("mass"))),
            "key \"objective\": unknown objective \"mass\"",
        ),
        (
            "unknown-key",
            edit(&a, "thrust", Some(json!(0.6))),
            "unknown key \"thrust\"",
        ),
        (
            "body",
            edit(&bodies, "to", Some(json!("venus"))),
            "key \"to\": unknown body \"venus\"",
        ),
        (
            "date",
            edit(&bodies, "depart", Some(json!("2100-01-01"))),
            "key \"depart\": 2100-01-01 lies outside the ephemeris",
        ),
        (
            "arrival",
            edit(&bodies, "depart", Some(json!("2049-12-01"))),
            "key \"tof_days\": the arrival",
        ),
        ("both", edit(&bodies, "r0_m", Some(json!([1e11, 0, 0]))), "not both"),
        ("json", "{\"m0_kg\": 1500,".to_string(), "not valid JSON"),
    ];
    for (name, text, needle) in rows {
        let file = dir.join(format!("{name}.json"));
        std::fs::write(&file, text).unwrap();
        let out = dir.join(format!("{name}-out"));
        fails_with(&traj(&["low-thrust", "solve", s(&file), "--out", s(&out)]), needle);
        assert!(!out.exists(), "{name}: {} was created", out.display());
    }
    let out = dir.join("missing-out");
    let missing = dir.join("no-such.json");
    fails_with(
        &traj(&["low-thrust", "solve", s(&missing), "--out", s(&out)]),
        "No such file or directory",
    );
    let ok = dir.join("ok.json");
    std::fs::write(&ok, a.to_string()).unwrap();
    for starts in ["0", "100001"] {
        fails_with(
            &traj(&["low-thrust", "solve", s(&ok), "--starts", starts, "--out", s(&out)]),
            "--starts",
        );
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn dataset_builds_a_small_grid_writes_its_files_and_refuses_bad_grids() {
    let dir = traj_test_support::scratch_dir("lt-dataset");
    let out = dir.join("grid");
    let grid = [
        "--first-depart",
        "2005-06-01",
        "--last-depart",
        "2005-06-03",
        "--tof-min-days",
        "390",
        "--tof-max-days",
        "400",
        "--tof-step-days",
        "5",
    ];
    let mut args = vec!["--json", "low-thrust", "dataset"];
    args.extend_from_slice(&grid);
    args.extend_from_slice(&["--out", s(&out)]);
    let v = json_of(&traj(&args));
    assert_eq!(v["cells"], 9);
    assert_eq!(v["converged"].as_u64().unwrap() + v["infeasible"].as_u64().unwrap(), 9);
    assert!(v["converged"].as_u64().unwrap() >= 6, "{v}");
    for f in [
        "transfers.npy",
        "transfers.json",
        "transfers.png",
        "infeasible.csv",
        "min_time.csv",
        "cells.jsonl",
        "grid.json",
        "scaled.npy",
        "meta.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The training images: one per converged transfer, 16 rows of 32 nodes, all in [0, 1].
    let images = traj_host::npy::read_f32(&out.join("scaled.npy")).unwrap();
    let converged = v["converged"].as_u64().unwrap() as usize;
    assert_eq!(images.shape, vec![converged, 1, 16, 32]);
    assert!(images.data.iter().all(|x| (0.0..=1.0).contains(x)));
    let meta: Value = serde_json::from_slice(&std::fs::read(out.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["family"], "low-thrust");
    assert_eq!(meta["ranges"]["costates"].as_array().unwrap().len(), 2);
    // The benchmark on held-out requests of this grid: every feasible request's best known
    // comes from some method, the CSV has a line per drawn request.
    let bench = dir.join("bench");
    let b = json_of(&traj(&[
        "--json",
        "low-thrust",
        "benchmark",
        "--dataset",
        s(&out),
        "--requests",
        "3",
        "--guesses",
        "2",
        "--best-of",
        "4",
        "--out",
        s(&bench),
    ]));
    assert_eq!(b["requests_drawn"], 3);
    let random = &b["methods"]["random_restarts"];
    assert!(random["solved"].as_u64().unwrap() <= random["requests"].as_u64().unwrap());
    let csv = std::fs::read_to_string(bench.join("requests.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4);
    // A folder that is no finished dataset: exit 2, one line, nothing written.
    let refused = traj(&[
        "low-thrust",
        "benchmark",
        "--dataset",
        s(&dir),
        "--out",
        s(&dir.join("b2")),
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(!dir.join("b2").exists());
    // Run again: everything comes from the checkpoint.
    let again = json_of(&traj(&args));
    assert_eq!(again["resumed_departures"], 3);
    assert_eq!(again["converged"], v["converged"]);
    // Another spacecraft in the same folder, and bad steps: exit 2, one line.
    let mut other = args.clone();
    other.extend_from_slice(&["--thrust-n", "0.5"]);
    let refused = traj(&other);
    assert_eq!(refused.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&refused.stderr).trim().lines().count(), 1);
    let bad = traj(&[
        "low-thrust",
        "dataset",
        "--tof-step-days",
        "0",
        "--out",
        s(&dir.join("bad")),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(!dir.join("bad").exists(), "nothing written for a refused grid");
}
