//! Guesses for a chosen date and time of flight (`traj_host::generate`, `traj generate`) on
//! the shipped model: the known entries come back exactly, reconstruction guidance makes the
//! known positions matter (replacement alone leaves a gap of about an AU after the first
//! node), and the command writes its files and refuses bad input with exit status 2.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;
use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::langevin::{Known, SamplerSettings};
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;
use traj_host::generate::{self, Request, Target};
use traj_host::sample::core_engine::CoreSampler;

fn weights_path() -> PathBuf {
    PathBuf::from(traj_models::F32_TRAJW)
}

/// Mean DRN and the largest ratio of the first segment's length to the median segment's.
fn guesses(view: &WeightsView<'_>, guidance: f32) -> (f64, f64) {
    let depart = CalendarDate::ymd(2005, 5, 15).unwrap().to_mjd2000();
    let tof_s = 215.0 * DAY_S;
    let target = Target::of(depart, tof_s).expect("ephemeris and Lambert");
    // Every 4th level, T = 5, eps scaled (331 evaluations, 661 guided): cheap enough for the
    // test profile, and guided it already gives transfers (mean DRN ~3e-3).
    let request = Request {
        condition: Condition {
            depart_mjd2000: depart,
            tof_s,
            ends: Ends::Both,
        },
        count: 2,
        seed: 5,
        sampler: CoreSampler::Langevin(SamplerSettings::subsampled(&view.header().schedule, 4, 5)),
        start: traj_host::generate::Start::Noise,
        guidance,
        shift: false,
        threads: 2,
        kernels: traj_host::sample::core_engine::Kernels::Batched,
    };
    let drawn = generate::generate(view, &request, &|_, _, _| {}).expect("sampling");
    let n = drawn.nodes;
    let (mut drn, mut worst_gap) = (0.0, 0.0f64);
    for g in drawn.trajectories.chunks_exact(5 * n) {
        let c = generate::check(g, n, &target, tof_s).expect("check");
        // Held exactly: only the f32 rounding of the scaled image remains (~10 km, ~1 s).
        assert!(c.earth_miss_km < 100.0 && c.mars_miss_km < 100.0, "{c:?}");
        assert!(c.tof_error_s.abs() < 60.0, "{c:?}");
        drn += c.drn / 2.0;
        let seg = |k: usize| (g[n + k + 1] - g[n + k]).hypot(g[2 * n + k + 1] - g[2 * n + k]);
        let mut lengths: Vec<f64> = (0..n - 1).map(seg).collect();
        let first = lengths[0];
        lengths.sort_by(f64::total_cmp);
        worst_gap = worst_gap.max(first / lengths[lengths.len() / 2]);
    }
    (drn, worst_gap)
}

#[test]
fn guidance_makes_the_held_positions_part_of_the_transfer() {
    let raw = std::fs::read(weights_path()).expect("shipped weights");
    let bytes = traj_export::flat::AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let (drn_guided, gap_guided) = guesses(&view, Known::DEFAULT_GUIDANCE);
    let (drn_plain, gap_plain) = guesses(&view, 0.0);
    eprintln!(
        "guided: DRN {drn_guided:.3e}, first segment / median {gap_guided:.2}; replacement only: {drn_plain:.3e}, {gap_plain:.2}"
    );
    assert!(
        gap_guided < 3.0,
        "guided: the first segment is {gap_guided:.1}x the median"
    );
    assert!(
        gap_plain > 3.0,
        "replacement only no longer leaves a gap ({gap_plain:.1}x): the test lost its contrast"
    );
    assert!(
        drn_guided < 0.2 * drn_plain,
        "guided DRN {drn_guided:e} vs replacement {drn_plain:e}"
    );
    assert!(drn_guided < 2e-2, "guided DRN {drn_guided:e}");
}

fn traj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

#[test]
fn traj_generate_writes_guesses_summary_and_refined_transfers() {
    let dir = std::env::temp_dir().join(format!("traj-generate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let w = weights_path();
    let out = traj(&[
        "generate",
        "--depart",
        "2005-08-15",
        "--tof-days",
        "200",
        "--count",
        "2",
        "--schedule",
        "onboard",
        "--refine",
        "--weights",
        w.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--threads",
        "2",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["count"], 2);
    assert_eq!(v["ends"], "both");
    // Onboard schedule on the shipped 347 levels: 36 levels x 1 step, guided (2 evaluations
    // each), plus denoising.
    assert_eq!(v["sampler"]["evaluations"], 73);
    assert!(v["summary"]["earth_miss_km"]["max"].as_f64().unwrap() < 100.0);
    assert!(v["summary"]["refined"]["converged"].as_u64().is_some());
    assert!(v.get("per_guess").is_none(), "per-guess rows go to generate.json only");
    for f in ["guesses.npy", "refined.npy", "generate.json", "generate.png"] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let full: Value = serde_json::from_slice(&std::fs::read(dir.join("generate.json")).unwrap()).unwrap();
    assert_eq!(full["per_guess"].as_array().map(Vec::len), Some(2));
    assert!(full["per_guess"][0]["refined"]["iterations"].as_u64().is_some());

    // The default: the few-step sampler from the polar guess, the ends held by the end shift.
    let out = traj(&[
        "generate",
        "--depart",
        "2005-08-15",
        "--tof-days",
        "200",
        "--count",
        "2",
        "--weights",
        w.to_str().unwrap(),
        "--out",
        dir.join("default").to_str().unwrap(),
        "--no-plot",
        "--threads",
        "2",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let sampler = &v["sampler"];
    assert_eq!(
        (
            &sampler["kind"],
            &sampler["hold"],
            &sampler["evaluations"],
            &sampler["guidance"]
        ),
        (
            &Value::from("few-step"),
            &Value::from("shift"),
            &Value::from(20),
            &Value::from(0.0)
        ),
        "{sampler}"
    );
    assert!(v["summary"]["mars_miss_km"]["max"].as_f64().unwrap() < 100.0);

    for (bad, why) in [
        (
            vec![
                "--depart",
                "2005-08-15",
                "--tof-days",
                "200",
                "--schedule",
                "onboard",
                "--hold",
                "shift",
            ],
            "--hold shift",
        ),
        (
            vec![
                "--depart",
                "2005-08-15",
                "--tof-days",
                "200",
                "--ends",
                "departure",
                "--schedule",
                "few-step",
            ],
            "--ends both",
        ),
        (vec!["--depart", "2005-13-40", "--tof-days", "200"], "--depart"),
        (vec!["--depart", "2005-08-15", "--tof-days", "-3"], "--tof-days"),
        (vec!["--depart", "2060-01-01", "--tof-days", "200"], "ephemeris"),
        (
            vec!["--depart", "2005-08-15", "--tof-days", "200", "--guidance=-1"],
            "--guidance",
        ),
    ] {
        let mut args = vec!["generate"];
        args.extend(bad);
        args.extend(["--weights", w.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
        let out = traj(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(why), "{args:?}: {err}");
    }
}
