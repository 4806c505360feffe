//! `traj_core::lowthrust` against pykep 3.0.1's Pontryagin solver (`tests/data/low_thrust/`,
//! computed by `make_oracles.py`, see its README): the same requests solved from the same
//! random starts that pykep drew, each start through traj's own continuation and checks.
//!
//! Asserted: where both converge to the same local optimum, the final masses agree to
//! 1e-3 kg; over the same starts, traj's best is never worse than pykep's best by more than
//! 1e-3 kg; a request pykep solved, traj solves too.

use std::path::PathBuf;

use serde_json::Value;
use traj_core::ephemeris::Body;
use traj_core::lowthrust::problem::{G0_M_S2, MU_SUN_PYKEP_M3_S2};
use traj_core::lowthrust::{Arrival, Objective, Problem, Shooting, SolveOptions, Spacecraft, solve_start};

/// Agreement asked of a final mass, kg.
const MASS_TOL_KG: f64 = 1e-3;

fn data(name: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/low_thrust")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("valid JSON")
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("a 3-vector");
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

fn x9(v: &Value) -> [f64; 9] {
    let mut x = [0.0; 9];
    for (o, v) in x.iter_mut().zip(v.as_array().expect("a decision vector")) {
        *o = v.as_f64().unwrap();
    }
    x
}

/// What traj finds from pykep's starts for one request.
struct Outcome {
    converged: usize,
    pykep_converged: usize,
    best_kg: Option<f64>,
    pykep_best_kg: Option<f64>,
}

/// Solves `problem` from every start in `starts` (pykep's records) and compares start by start.
fn from_pykep_starts(label: &str, problem: &Problem, starts: &[Value]) -> Outcome {
    let options = SolveOptions::default();
    let shooting = Shooting::new(problem, options.tol).expect("a valid problem");
    let pykep_optima: Vec<f64> = starts
        .iter()
        .filter(|s| s["converged"].as_bool() == Some(true))
        .map(|s| s["m_final_kg"].as_f64().unwrap())
        .collect();
    let mut out = Outcome {
        converged: 0,
        pykep_converged: pykep_optima.len(),
        best_kg: None,
        pykep_best_kg: pykep_optima.iter().copied().reduce(f64::max),
    };
    for (k, s) in starts.iter().enumerate() {
        let sol = solve_start(&shooting, &x9(&s["x0"]), &options).expect("single shooting");
        if !sol.converged {
            continue;
        }
        out.converged += 1;
        out.best_kg = Some(out.best_kg.map_or(sol.m_final_kg, |b: f64| b.max(sol.m_final_kg)));
        if s["converged"].as_bool() == Some(true) {
            // The same start may end in another local optimum; it must be one pykep also found
            // or a better one.
            let same = pykep_optima.iter().any(|m| (m - sol.m_final_kg).abs() < MASS_TOL_KG);
            let better = pykep_optima.iter().all(|m| sol.m_final_kg > m - MASS_TOL_KG);
            assert!(
                same || better,
                "{label} start {k}: traj {} kg, pykep's optima {pykep_optima:?}",
                sol.m_final_kg
            );
        }
    }
    eprintln!(
        "{label}: traj {} of {} starts, best {:?} kg; pykep {} of {}, best {:?} kg",
        out.converged,
        starts.len(),
        out.best_kg,
        out.pykep_converged,
        starts.len(),
        out.pykep_best_kg
    );
    if let Some(pb) = out.pykep_best_kg {
        let best = out
            .best_kg
            .unwrap_or_else(|| panic!("{label}: pykep converged, traj did not"));
        assert!(
            best >= pb - MASS_TOL_KG,
            "{label}: traj's best {best} kg, pykep's {pb} kg"
        );
    }
    out
}

fn fixed(case: &Value, m0: f64, thrust: f64, isp: f64) -> Problem {
    let p = &case["problem"];
    Problem {
        mu_m3_s2: MU_SUN_PYKEP_M3_S2,
        g0_m_s2: G0_M_S2,
        craft: Spacecraft {
            m0_kg: m0,
            thrust_n: thrust,
            isp_s: isp,
        },
        tof_s: p["tof_days"].as_f64().unwrap() * 86_400.0,
        objective: Objective::Fuel,
        r0_m: vec3(&p["r0_m"]),
        v0_m_s: vec3(&p["v0_m_s"]),
        rf_m: vec3(&p["rf_m"]),
        vf_m_s: vec3(&p["vf_m_s"]),
        arrival: Arrival::Fixed,
    }
}

#[test]
fn case_a_from_pykeps_starts() {
    let case = data("case_a.json");
    let problem = fixed(&case, 1500.0, 0.6, 3000.0);
    let out = from_pykep_starts("case A", &problem, case["starts"].as_array().unwrap());
    assert!((out.best_kg.unwrap() - case["m_final_kg"].as_f64().unwrap()).abs() < MASS_TOL_KG);
}

#[test]
fn literature_case_from_pykeps_starts() {
    let case = data("case_literature.json");
    let problem = fixed(&case, 1000.0, 0.5, 2000.0);
    let out = from_pykep_starts("literature", &problem, case["starts"].as_array().unwrap());
    assert!((out.best_kg.unwrap() - case["m_final_kg"].as_f64().unwrap()).abs() < MASS_TOL_KG);
}

#[test]
fn case_c_minimum_time_from_pykeps_starts() {
    let case = data("case_c.json");
    let problem = Problem::between_bodies(
        Body::Earth,
        Body::Mars,
        400.0,
        250.0 * 86_400.0,
        Spacecraft::DEFAULT,
        Objective::Time,
    )
    .expect("a valid problem");
    // pykep's states come from its own jpl_lp; ours from the same Standish elements.
    for (ours, key) in [(problem.r0_m, "r0_m"), (problem.v0_m_s, "v0_m_s")] {
        let theirs = vec3(&case[key]);
        let scale = if key == "r0_m" { 100.0 } else { 1e-3 };
        assert!(
            (0..3).all(|i| (ours[i] - theirs[i]).abs() < scale),
            "{key}: {ours:?} vs {theirs:?}"
        );
    }
    let out = from_pykep_starts("case C", &problem, case["starts"].as_array().unwrap());
    assert!((out.best_kg.unwrap() - case["m_final_kg"].as_f64().unwrap()).abs() < MASS_TOL_KG);
}

#[test]
fn earth_mars_grid_from_pykeps_starts() {
    let grid = data("grid.json");
    let sc = &grid["spacecraft"];
    let craft = Spacecraft {
        m0_kg: sc["m0_kg"].as_f64().unwrap(),
        thrust_n: sc["T_max_N"].as_f64().unwrap(),
        isp_s: sc["Isp_s"].as_f64().unwrap(),
    };
    let (mut solved_by_both, mut solved_by_pykep) = (0, 0);
    for r in grid["requests"].as_array().unwrap() {
        let (dep, tof) = (r["dep_mjd2000"].as_f64().unwrap(), r["tof_days"].as_f64().unwrap());
        let problem =
            Problem::between_bodies(Body::Earth, Body::Mars, dep, tof * 86_400.0, craft, Objective::Fuel).unwrap();
        for (ours, key) in [(problem.r0_m, "r0_m"), (problem.rf_m, "rf_m")] {
            let theirs = vec3(&r[key]);
            assert!(
                (0..3).all(|i| (ours[i] - theirs[i]).abs() < 100.0),
                "{key} at {dep}: {ours:?} vs {theirs:?}"
            );
        }
        let out = from_pykep_starts(
            &format!("MJD2000 {dep}, {tof} d"),
            &problem,
            r["starts"].as_array().unwrap(),
        );
        solved_by_both += usize::from(out.best_kg.is_some() && out.pykep_best_kg.is_some());
        solved_by_pykep += usize::from(out.pykep_best_kg.is_some());
    }
    // Four of the twelve have a solution from pykep's starts (the others look infeasible at
    // 0.6 N: every start of both ends at full thrust without meeting Mars).
    assert_eq!((solved_by_both, solved_by_pykep), (4, 4));
}
