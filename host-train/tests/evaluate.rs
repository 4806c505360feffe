//! `traj evaluate` end to end, on a 16-node dataset made by the binary: the held-out
//! transfers themselves score as exact, perturbed copies get worse by the expected amounts,
//! figures decode, and bad input exits with status 2 and a message.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;
use traj_host::dataset::SplitMix64;
use traj_host::npy;

const KM_PER_AU: f64 = 1.495_978_707e8;
const NODES: usize = 16;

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
    assert_eq!(text.trim().lines().count(), 1, "--json prints one line");
    serde_json::from_str(&text).expect("valid JSON")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("traj-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The 16-node dataset, generated once per test process, and its held-out transfers.
struct Fixture {
    dir: PathBuf,
    /// Held-out transfers `[m, 5, 16]`.
    held: Vec<f64>,
    /// Their times of flight, days.
    tof_days: Vec<f64>,
    /// Dataset-wide range of x, km.
    x_range: f64,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = scratch("dataset");
        let out = traj(&[
            "dataset",
            "--nodes",
            "16",
            "--out",
            s(&dir),
            "--no-plot",
            "--no-verify",
            "--json",
        ]);
        json_of(&out);
        let meta: Value = serde_json::from_slice(&std::fs::read(dir.join("meta.json")).unwrap()).unwrap();
        let all = npy::read_f64(&dir.join("trajectories.npy")).unwrap();
        let per = 5 * NODES;
        let test: Vec<usize> = meta["split"]["test"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let held = test
            .iter()
            .flat_map(|&i| all.data[i * per..(i + 1) * per].iter().copied())
            .collect();
        let tof: Vec<f64> = meta["rows"]["tof_days"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let x = &meta["ranges"]["x_km"];
        Fixture {
            dir,
            held,
            tof_days: test.iter().map(|&i| tof[i]).collect(),
            x_range: x[1].as_f64().unwrap() - x[0].as_f64().unwrap(),
        }
    })
}

fn write_samples(path: &Path, data: &[f64]) {
    npy::write_f64(path, &[data.len() / (5 * NODES), 5, NODES], data).unwrap();
}

/// `traj evaluate --json` on `samples` against the fixture, with extra arguments.
fn evaluate(samples: &Path, out: &Path, extra: &[&str]) -> Value {
    let f = fixture();
    let mut args = vec![
        "evaluate",
        "--samples",
        s(samples),
        "--dataset",
        s(&f.dir),
        "--out",
        s(out),
        "--json",
    ];
    args.extend_from_slice(extra);
    json_of(&traj(&args))
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Standard normal draws (Box-Muller on SplitMix64).
fn normals(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = SplitMix64::new(seed);
    move || {
        let u = |r: &mut SplitMix64| ((r.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let (a, b) = (u(&mut rng), u(&mut rng));
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// Decodes a PNG; returns its size.
fn png_size(path: &Path) -> (u32, u32) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())));
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    assert!(buf.iter().any(|&b| b != 255), "{} is blank", path.display());
    (info.width, info.height)
}

#[test]
fn held_out_transfers_score_as_exact_and_figures_decode() {
    let f = fixture();
    let dir = scratch("exact");
    let samples = dir.join("held.npy");
    write_samples(&samples, &f.held);
    // Snapshots: one transfer under shrinking noise, [8, 5, 16].
    let mut z = normals(5);
    let snap: Vec<f64> = (0..8)
        .flat_map(|k| {
            let scale = 0.3 * KM_PER_AU * (1.0 - k as f64 / 7.0);
            let mut t = f.held[..5 * NODES].to_vec();
            for v in &mut t[NODES..3 * NODES] {
                *v += scale * z();
            }
            t
        })
        .collect();
    let snap_path = dir.join("snaps.npy");
    npy::write_f64(&snap_path, &[8, 5, NODES], &snap).unwrap();
    let out = dir.join("eval");
    let v = evaluate(&samples, &out, &["--snapshots", s(&snap_path)]);

    let count = f.held.len() / (5 * NODES);
    assert_eq!(v["count"], count);
    assert_eq!(v["nodes"], NODES);
    assert_eq!(v["failures"]["any"], 0);
    let sm = &v["summary"];
    assert!(num(&sm["drn"]["max"]) < 1e-14, "DRN {}", sm["drn"]);
    assert!(num(&sm["drn"]["mean"]) < 1e-15);
    assert!(num(&sm["edrn"]["max"]) < 1e-14);
    assert!(num(&sm["dv1_m_s"]["max"]) < 1e-6 && num(&sm["dv2_m_s"]["max"]) < 1e-6);
    assert!(num(&sm["dv1_scaled"]["max"]) < 1e-10);
    assert!(num(&sm["earth_miss_km"]["max"]) < 1e-3 && num(&sm["mars_miss_km"]["max"]) < 1e-3);
    // Every grid TOF and, with ~7 held-out transfers per day, nearly every day is hit.
    let cov = &v["coverage"];
    assert_eq!(num(&cov["tof"]["fraction"]), 1.0);
    assert_eq!(cov["tof"]["bins"], 76);
    assert_eq!(cov["tof"]["outside"], 0);
    assert!(num(&cov["departure"]["fraction"]) > 0.97);
    assert_eq!(cov["departure"]["bins"], 366);
    assert_eq!(num(&cov["tof"]["wasserstein_days"]), 0.0);
    assert!(num(&cov["departure"]["wasserstein_days"]) < 1e-6);
    // Against itself every row's distance is exactly 0; the baseline (as many training
    // transfers) is small but not 0.
    for row in ["t_s", "x_km", "y_km", "vx_km_s", "vy_km_s"] {
        let d = &v["wasserstein"]["rows"][row];
        assert_eq!(num(&d["physical"]), 0.0, "{row}");
        assert_eq!(num(&d["scaled"]), 0.0, "{row}");
        let b = num(&d["baseline_scaled"]);
        assert!(b > 0.0 && b < 0.03, "{row} baseline {b}");
    }
    let def = &v["defect_per_segment"];
    assert_eq!(def["segments"], NODES - 1);
    assert_eq!(def["mean"].as_array().unwrap().len(), NODES - 1);
    assert!(def["mean"].as_array().unwrap().iter().all(|m| num(m) < 1e-13));
    assert_eq!(v["per_sample"].as_array().unwrap().len(), count);
    assert!(v["per_sample"][0]["tof_days"].is_number());

    // evaluation.json holds the same object; the figures exist and decode.
    let file: Value = serde_json::from_slice(&std::fs::read(out.join("evaluation.json")).unwrap()).unwrap();
    assert_eq!(file, v);
    for name in [
        "dataset_vs_generated",
        "xy_histograms",
        "coverage",
        "defect_per_segment",
        "snapshots",
    ] {
        let p = PathBuf::from(
            v["figures"][name]
                .as_str()
                .unwrap_or_else(|| panic!("figure {name} missing")),
        );
        assert_eq!(p, out.join(format!("{name}.png")));
        let (w, h) = png_size(&p);
        assert!(w >= 600 && h >= 400, "{name}: {w} x {h}");
    }
    // Two orbit panels side by side; 8 snapshots in 4 columns, 2 rows.
    let (w, h) = png_size(&out.join("dataset_vs_generated.png"));
    assert!(w > 2 * h, "{w} x {h}");
    let (w, h) = png_size(&out.join("snapshots.png"));
    assert_eq!((w / 4, h / 2), (620, 520));
    // Nothing else left in the folder (no temporary panels).
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 6);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn position_noise_worsens_the_metrics_by_the_expected_amounts() {
    let f = fixture();
    let dir = scratch("noise");
    let sigma = 1000.0; // km, on x and y of every node
    let mut z = normals(11);
    let mut noisy = f.held.clone();
    for t in noisy.chunks_exact_mut(5 * NODES) {
        for v in &mut t[NODES..3 * NODES] {
            *v += sigma * z();
        }
    }
    let samples = dir.join("noisy.npy");
    write_samples(&samples, &noisy);
    // Default output folder: `<stem>-eval` beside the samples.
    let fx = fixture();
    let v = json_of(&traj(&[
        "evaluate",
        "--samples",
        s(&samples),
        "--dataset",
        s(&fx.dir),
        "--no-plot",
        "--json",
    ]));
    assert!(dir.join("noisy-eval/evaluation.json").exists());
    assert_eq!(v["failures"]["any"], 0);
    let sm = &v["summary"];

    // Over a half segment (~6 days) the state transition is near identity, so each
    // segment's position defect is (d_i - d_{i+1}) / AU, 2 sigma^2 / AU^2 per component,
    // and the velocity defect is negligible: DRN^2 = (2 + 2) sigma^2 / AU^2 / 4.
    let drn = num(&sm["drn"]["mean"]);
    let expect = sigma / KM_PER_AU;
    assert!((drn / expect - 1.0).abs() < 0.05, "DRN {drn:e} vs {expect:e}");
    // The defect norm per segment is Rayleigh with scale sqrt(2) sigma: mean sigma sqrt(pi).
    let expect_def = sigma * std::f64::consts::PI.sqrt() / KM_PER_AU;
    for m in v["defect_per_segment"]["mean"].as_array().unwrap() {
        assert!((num(m) / expect_def - 1.0).abs() < 0.1, "defect {m} vs {expect_def:e}");
    }
    // Earth miss: the along-track error is absorbed by re-timing the departure (Earth
    // moves 2.6e6 km a day), the cross-track one is not: E|N(0, sigma^2)| = sigma sqrt(2/pi).
    let earth = num(&sm["earth_miss_km"]["mean"]);
    let expect_earth = sigma * (2.0 / std::f64::consts::PI).sqrt();
    assert!(
        (earth / expect_earth - 1.0).abs() < 0.1,
        "Earth miss {earth} vs {expect_earth}"
    );
    // Mars miss: the last node's own error plus Mars's motion over the departure shift.
    let mars = num(&sm["mars_miss_km"]["mean"]);
    assert!(mars > sigma && mars < 3.0 * sigma, "Mars miss {mars}");
    // Lambert dv: from exact (1e-11 m/s) to the km-over-months scale, 0.01..10 m/s.
    for k in ["dv1_m_s", "dv2_m_s"] {
        let dv = num(&sm[k]["mean"]);
        assert!(dv > 1e-2 && dv < 10.0, "{k} {dv}");
    }
    // Distances: a coupling bound, W1 <= E|noise| = sigma sqrt(2/pi); untouched rows stay 0.
    for row in ["x_km", "y_km"] {
        let w = num(&v["wasserstein"]["rows"][row]["physical"]);
        assert!(w > 0.0 && w <= expect_earth * 1.05, "{row} W1 {w}");
    }
    for row in ["t_s", "vx_km_s", "vy_km_s"] {
        assert_eq!(num(&v["wasserstein"]["rows"][row]["physical"]), 0.0, "{row}");
    }
    // Times untouched: full TOF coverage; departures move by < 0.001 day.
    assert_eq!(num(&v["coverage"]["tof"]["fraction"]), 1.0);
    assert!(num(&v["coverage"]["departure"]["wasserstein_days"]) < 1e-3);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_shift_and_a_subset_move_distance_and_coverage_exactly() {
    let f = fixture();
    let dir = scratch("shift");
    // Transfers of at most 200 days only (x shifted too), written as float32.
    let shift = 1.0e6;
    let per = 5 * NODES;
    let kept: Vec<f64> = f
        .held
        .chunks_exact(per)
        .zip(&f.tof_days)
        .filter(|(_, tof)| **tof <= 200.0)
        .flat_map(|(t, _)| {
            let mut t = t.to_vec();
            for v in &mut t[NODES..2 * NODES] {
                *v += shift;
            }
            t
        })
        .collect();
    let as_f32: Vec<f32> = kept.iter().map(|&v| v as f32).collect();
    let samples = dir.join("shifted.npy");
    npy::write_f32(&samples, &[kept.len() / per, 5, NODES], &as_f32).unwrap();
    let v = evaluate(&samples, &dir.join("eval"), &["--no-plot"]);
    assert_eq!(v["count"], kept.len() / per);
    // TOF bins 120, 122, ..., 200 only: 41 of 76.
    let tof = &v["coverage"]["tof"];
    assert_eq!(tof["covered"], 41);
    assert!((num(&tof["fraction"]) - 41.0 / 76.0).abs() < 1e-12);
    assert_eq!(tof["uncovered"][0], 202.0);
    assert!(num(&tof["wasserstein_days"]) > 10.0);
    // The closed form: the whole held-out set with x shifted is W1 = shift from itself.
    let shifted_all: Vec<f64> = f
        .held
        .chunks_exact(per)
        .flat_map(|t| {
            let mut t = t.to_vec();
            for v in &mut t[NODES..2 * NODES] {
                *v += shift;
            }
            t
        })
        .collect();
    let all_path = dir.join("shifted_all.npy");
    write_samples(&all_path, &shifted_all);
    let w = evaluate(&all_path, &dir.join("eval_all"), &["--no-plot"]);
    let x = &w["wasserstein"]["rows"]["x_km"];
    assert!(
        (num(&x["physical"]) / shift - 1.0).abs() < 1e-9,
        "W1 x {}",
        x["physical"]
    );
    assert!((num(&x["scaled"]) - shift / f.x_range).abs() < 1e-9 * shift / f.x_range);
    for row in ["t_s", "y_km", "vx_km_s", "vy_km_s"] {
        assert_eq!(num(&w["wasserstein"]["rows"][row]["physical"]), 0.0, "{row}");
    }
    // A shift of 1e6 km moves the first node off Earth: the Earth miss grows to up to
    // 1e6 km (less where the shift is along-track).
    let earth = &w["summary"]["earth_miss_km"];
    assert!(
        num(&earth["max"]) <= 1.0e6 * 1.001 && num(&earth["mean"]) > 2.0e5,
        "{earth}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn failures_are_counted_and_reported_not_fatal() {
    let f = fixture();
    let dir = scratch("fail");
    let per = 5 * NODES;
    let mut data = f.held[..10 * per].to_vec();
    data[3 * per + 2 * NODES + 4] = f64::NAN; // sample 3: y at node 4
    // Sample 5: every node at the Sun, so nothing can be propagated.
    for v in &mut data[5 * per + NODES..5 * per + 5 * NODES] {
        *v = 0.0;
    }
    let samples = dir.join("bad.npy");
    write_samples(&samples, &data);
    // NaN samples are refused unless --allow-nonfinite asks to count them (docs/bad-input.md).
    let v = evaluate(&samples, &dir.join("eval"), &["--no-plot", "--allow-nonfinite"]);
    assert_eq!(v["count"], 10);
    assert_eq!(v["failures"]["any"], 2);
    assert_eq!(v["failures"]["drn"], 2);
    assert_eq!(v["summary"]["drn"]["count"], 8);
    assert!(
        v["per_sample"][3]["errors"]["drn"]
            .as_str()
            .unwrap()
            .contains("not finite")
    );
    assert!(v["per_sample"][5]["errors"]["drn"].is_string());
    assert!(v["per_sample"][4].get("errors").is_none());
    let ex = v["failure_examples"].as_array().unwrap();
    assert!(!ex.is_empty() && ex.len() <= 10 && ex[0]["index"] == 3);
    // The text report names the failing samples too.
    let out = traj(&[
        "evaluate",
        "--samples",
        s(&samples),
        "--dataset",
        s(&f.dir),
        "--out",
        s(&dir.join("t")),
        "--no-plot",
        "--allow-nonfinite",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("[3] drn") && text.contains("2 samples with any"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let f = fixture();
    let dir = scratch("badinput");
    let per = 5 * NODES;
    let good = dir.join("good.npy");
    write_samples(&good, &f.held[..4 * per]);
    let four_rows = dir.join("four_rows.npy");
    npy::write_f64(&four_rows, &[2, 4, NODES], &vec![1.0; 2 * 4 * NODES]).unwrap();
    let eight = dir.join("eight_nodes.npy");
    npy::write_f64(&eight, &[2, 5, 8], &vec![1.0; 2 * 5 * 8]).unwrap();
    let empty = dir.join("empty.npy");
    npy::write_f64(&empty, &[0, 5, NODES], &[]).unwrap();
    let no_traj = dir.join("meta_only");
    std::fs::create_dir_all(&no_traj).unwrap();
    std::fs::copy(f.dir.join("meta.json"), no_traj.join("meta.json")).unwrap();
    let junk_meta = dir.join("junk_meta");
    std::fs::create_dir_all(&junk_meta).unwrap();
    std::fs::write(junk_meta.join("meta.json"), "{\"nodes\": 16}").unwrap();
    let ds = s(&f.dir);
    let (missing, nowhere) = (dir.join("missing.npy"), dir.join("nowhere"));
    let out = dir.join("out");
    let o = s(&out);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--samples", s(&missing), "--dataset", ds], "missing.npy"),
        (vec!["--samples", s(&four_rows), "--dataset", ds], "[B, 5, n]"),
        (vec!["--samples", s(&empty), "--dataset", ds], "B >= 1"),
        (vec!["--samples", s(&eight), "--dataset", ds], "8 nodes"),
        (vec!["--samples", s(&good), "--dataset", s(&nowhere)], "no such folder"),
        (
            vec!["--samples", s(&good), "--dataset", s(&no_traj)],
            "trajectories.npy",
        ),
        (vec!["--samples", s(&good), "--dataset", s(&junk_meta)], "meta.json"),
        (
            vec!["--samples", s(&good), "--dataset", ds, "--snapshots", s(&eight)],
            "--snapshots",
        ),
        (
            vec![
                "--samples",
                s(&good),
                "--dataset",
                ds,
                "--propagator",
                "rk8",
                "--rk-steps",
                "0",
            ],
            "--rk-steps",
        ),
    ];
    for (args, needle) in cases {
        let mut full = vec!["evaluate", "--out", o, "--no-plot"];
        full.extend(args);
        let r = traj(&full);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{full:?}: {err}");
        assert!(err.contains(needle), "{full:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{full:?}: {err}");
    }
    // With --propagator rk8 the same samples evaluate, and agree with Kepler's DRN floor.
    let v = evaluate(&good, &out, &["--no-plot", "--propagator", "rk8"]);
    assert!(v["propagator"].as_str().unwrap().contains("Rk8"));
    assert!(num(&v["summary"]["drn"]["max"]) < 1e-10);
    std::fs::remove_dir_all(&dir).ok();
}
