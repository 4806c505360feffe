//! `traj refine` end to end on guesses whose answer is known: dataset transfers (exact
//! Lambert arcs) perturbed by about 1e-3 AU and 0.2 km/s must all converge back, with the
//! Lambert check passing; a NaN guess is a recorded failure, not an abort; bad arguments exit
//! with status 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use traj_core::metrics::{self, DEFAULT_RK, TrajectoryView};
use traj_host::npy;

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
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// A path for one test's output folder, not created (the command creates it).
fn temp_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("refine-{name}")).join("out")
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 temp path")
}

#[test]
fn perturbed_dataset_transfers_converge_and_bad_input_is_reported() {
    let dir = temp_dir("main");
    let ds = dir.join("dataset");
    json_of(&traj(&[
        "dataset",
        "--nodes",
        "16",
        "--out",
        p(&ds),
        "--no-plot",
        "--no-verify",
        "--json",
    ]));
    let all = npy::read_f64(&ds.join("trajectories.npy")).expect("dataset trajectories");
    let n = 16;
    let (count, per) = (6usize, 5 * n);
    // Transfers spread over the dataset, perturbed deterministically except the end positions.
    let stride = all.shape[0] / count;
    let mut guesses: Vec<f64> = (0..count)
        .flat_map(|j| all.data[j * stride * per..][..per].to_vec())
        .collect();
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    for (j, g) in guesses.chunks_exact_mut(per).enumerate() {
        for k in 0..n {
            for row in 1..5 {
                if row <= 2 && (k == 0 || k == n - 1) {
                    continue;
                }
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let u = (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
                g[row * n + k] += u * if row <= 2 { 1.5e5 } else { 0.2 } * (1.0 + j as f64 * 0.1);
            }
        }
    }
    // One more guess that is NaN: a failure in the table, not an abort.
    let mut with_nan = guesses.clone();
    with_nan.extend_from_slice(&guesses[..per]);
    with_nan[count * per + 2 * n + 5] = f64::NAN;
    let samples = dir.join("guesses.npy");
    npy::write_f64(&samples, &[count + 1, 5, n], &with_nan).expect("write guesses");

    let out_dir = dir.join("out");
    // Without --allow-nonfinite the NaN guess is refused (docs/bad-input.md); with it, it is
    // counted as a failure.
    let args = [
        "refine",
        "--samples",
        p(&samples),
        "--dataset",
        p(&ds),
        "--out",
        p(&out_dir),
    ];
    let refused = traj(&args);
    assert_eq!(refused.status.code(), Some(2));
    assert!(!out_dir.exists());
    let v = json_of(&traj(&[&args[..], &["--allow-nonfinite", "--json"]].concat()));
    let table = &v["table"];
    assert_eq!(table["diffusion"]["guesses"], count + 1);
    assert_eq!(table["diffusion"]["converged"], count, "{table}");
    assert_eq!(table["diffusion"]["lambert_agree_1e-6"], count, "{table}");
    for kind in ["straight_line", "polar", "nearest_dataset"] {
        assert_eq!(table[kind]["guesses"], count + 1, "{kind}");
    }
    // Baselines need only the ends, which the NaN (an interior node) leaves intact; the
    // dataset's own transfer is the nearest neighbour of each perturbed one.
    assert_eq!(table["nearest_dataset"]["converged"], count + 1, "{table}");
    let full: Value = serde_json::from_slice(&std::fs::read(out_dir.join("refine.json")).unwrap()).unwrap();
    let last = &full["per_guess"]["diffusion"][count];
    assert_eq!(last["converged"], false);
    assert!(last["error"].as_str().unwrap().contains("NaN"), "{last}");
    // The refined file holds converged transfers (checked with the metrics, not the corrector).
    let refined = npy::read_f64(&out_dir.join("refined.npy")).expect("refined.npy");
    assert_eq!(refined.shape, vec![count + 1, 5, n]);
    for t in refined.data.chunks_exact(per).take(count) {
        let drn = metrics::drn(&TrajectoryView::new(t, n).unwrap(), &DEFAULT_RK).unwrap();
        assert!(drn <= 1e-10, "{drn}");
    }
    assert!(out_dir.join("refine.png").is_file());

    // Boundary conditions (b): the dataset's departure grid, at a grid time of flight.
    let v = json_of(&traj(&[
        "refine",
        "--samples",
        p(&samples),
        "--count",
        "3",
        "--depart",
        "2005-06-01",
        "--tof-days",
        "200",
        "--no-baselines",
        "--no-plot",
        "--allow-nonfinite",
        "--out",
        p(&dir.join("out-b")),
        "--json",
    ]));
    assert_eq!(v["table"]["diffusion"]["guesses"], 3);
    assert!(v["table"].get("polar").is_none());

    for bad in [
        vec![
            "refine",
            "--samples",
            p(&samples),
            "--depart",
            "2005-13-01",
            "--tof-days",
            "200",
        ],
        vec!["refine", "--samples", p(&samples), "--depart", "2005-06-01"],
        vec![
            "refine",
            "--samples",
            p(&samples),
            "--depart",
            "2005-06-01",
            "--tof-days",
            "-3",
        ],
        vec!["refine", "--samples", p(&ds.join("meta.json"))],
    ] {
        let out = traj(&bad);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{bad:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!out.stderr.is_empty());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
