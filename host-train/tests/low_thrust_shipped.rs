//! The shipped low-thrust model against pykep: its guesses for held-out requests (departures
//! and times of flight off the dataset's grid, `tests/data/low_thrust/held_out.json`, each
//! solved by pykep 3 from 60 random starts with its smoothing continuation) converge, and the
//! best of them reaches pykep's best final mass to 1e-3 kg or beats it. Its weight file names
//! the low-thrust family and records the training window, and the command refuses a request
//! outside it.

use std::process::Command;

use serde_json::Value;
use traj_core::family::Family;
use traj_core::lowthrust::{Objective, Problem, Shooting, SolveOptions, Spacecraft};
use traj_core::nn::Ncsnv2;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;
use traj_host::low_thrust::benchmark::solve_warm;
use traj_host::low_thrust::model::{self, GuessSampler};

fn held_out() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/low_thrust/held_out.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect("held_out.json")).unwrap()
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

#[test]
fn the_shipped_models_guesses_reach_pykeps_best_on_held_out_requests() {
    let bytes = AlignedBytes::copy_from(&std::fs::read(traj_models::low_thrust::F32_TRAJW).unwrap());
    let view = WeightsView::from_bytes(bytes.as_slice()).unwrap();
    let h = *view.header();
    assert_eq!(h.family, Family::LowThrust);
    let window = h.window.expect("the shipped model records its window");
    let net = Ncsnv2::new(&view).unwrap();
    let data = held_out();
    let craft = Spacecraft {
        m0_kg: data["spacecraft"]["m0_kg"].as_f64().unwrap(),
        thrust_n: data["spacecraft"]["T_max_N"].as_f64().unwrap(),
        isp_s: data["spacecraft"]["Isp_s"].as_f64().unwrap(),
    };
    assert_eq!(craft, Spacecraft::DEFAULT, "the dataset's spacecraft");
    let mut checked = 0;
    for r in data["requests"].as_array().unwrap() {
        let Some(pykep_kg) = r["best_m_final_kg"].as_f64() else {
            continue;
        };
        let (depart, tof_days) = (r["dep_mjd2000"].as_f64().unwrap(), r["tof_days"].as_f64().unwrap());
        assert!(
            window.contains(depart, tof_days * 86_400.0),
            "{depart} + {tof_days} d is in the window"
        );
        // The ephemeris states agree with pykep's (its jpl_lp), so the request is pykep's.
        let problem = Problem::between_bodies(
            traj_core::ephemeris::Body::Earth,
            traj_core::ephemeris::Body::Mars,
            depart,
            tof_days * 86_400.0,
            craft,
            Objective::Fuel,
        )
        .unwrap();
        for (ours, theirs) in problem.r0_m.iter().zip(vec3(&r["r0_m"])) {
            assert!((ours - theirs).abs() < 1e3, "r0 {ours} against pykep's {theirs}");
        }
        let shooting = Shooting::new(&problem, SolveOptions::default().tol).unwrap();
        let drawn = model::draw(&net, &h, GuessSampler::FEW_STEP, &shooting, 8, 1).unwrap();
        let starts: Vec<[f64; 8]> = drawn.starts.iter().filter_map(|s| s.ok()).collect();
        let outcome = solve_warm(&problem, &starts);
        let best = outcome.best_kg.expect("at least one guess converges");
        assert!(
            best >= pykep_kg - 1e-3,
            "{depart} + {tof_days} d: best of the model's guesses {best} kg, pykep's best of 60 starts {pykep_kg} kg"
        );
        checked += 1;
    }
    assert!(checked >= 3, "{checked} held-out requests with a pykep solution");
}

#[test]
fn the_command_refuses_a_request_outside_the_window_unless_asked() {
    let traj = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_traj")).args(args).output().unwrap();
    let outside = traj(&["low-thrust", "generate", "--depart", "2008-06-01", "--tof-days", "400"]);
    assert_eq!(outside.status.code(), Some(2));
    let err = String::from_utf8_lossy(&outside.stderr);
    assert!(
        err.contains("outside the model's window (departures 2005-01-01 to 2006-12-31")
            && err.contains("--allow-extrapolation"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let allowed = traj(&[
        "--json",
        "low-thrust",
        "generate",
        "--depart",
        "2008-06-01",
        "--tof-days",
        "400",
        "--count",
        "1",
        "--allow-extrapolation",
    ]);
    assert_eq!(
        allowed.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&allowed.stderr)
    );
    let v: Value = serde_json::from_slice(&allowed.stdout).unwrap();
    assert_eq!(v["inside_window"], false);
    assert_eq!(v["guesses"].as_array().unwrap().len(), 1);
}
