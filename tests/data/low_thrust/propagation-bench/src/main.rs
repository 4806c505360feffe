//! Times one propagation of case A: traj-core's `Shooting::evaluate` (8 variational columns)
//! and `Shooting::propagate`, and pykep-core's Taylor and DOP853 propagations of the same
//! Cartesian mass-optimal system, same state, parameters and tolerances.
use std::time::Instant;
use traj_core::lowthrust::dop853::Tolerances;
use traj_core::lowthrust::{Problem, Shooting};
use pykep_core::dynamics::pontryagin::CartesianMassOptimal;
use pykep_core::integration::{Dop853, InitialValueProblem, IntegratorOptions, Taylor};

// Median over 5 batches of the time per call (each batch about 0.4 s).
fn time<F: FnMut() -> f64>(mut f: F) -> (f64, f64) {
    let t = Instant::now();
    let mut v = f();
    let one = t.elapsed().as_secs_f64();
    let reps = ((0.4 / one) as usize).max(3);
    let mut b: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps { v = std::hint::black_box(f()); }
            t.elapsed().as_secs_f64() / reps as f64
        })
        .collect();
    b.sort_by(|a, c| a.partial_cmp(c).unwrap());
    (b[2], v)
}

fn main() {
    let x = [-0.02807396185915497, -0.12122012140349442, -0.17087465475946625, 0.043013292036617724,
             -0.03373681248324836, 0.6295520980125496, 0.13396008912327925, 0.7335188626034159];
    // pykep's case A, and pykep's converged decision vector for it (tests/data/low_thrust/case_a.json "x").
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../../examples/low-thrust/case-a.json");
    let text = std::fs::read_to_string(path).unwrap();
    let j = |k: &str| -> Vec<f64> {
        let s = &text[text.find(&format!("\"{k}\"")).unwrap()..];
        let s = &s[s.find(':').unwrap() + 1..];
        let end = s.find(|c| c == ',' || c == '\n').unwrap();
        let s = if s.trim_start().starts_with('[') { &s[..s.find(']').unwrap()] } else { &s[..end] };
        s.trim().trim_start_matches('[').split(',').map(|t| t.trim().parse().unwrap()).collect()
    };
    let v3 = |k| { let v = j(k); [v[0], v[1], v[2]] };
    use traj_core::lowthrust::problem::{G0_M_S2, MU_SUN_PYKEP_M3_S2};
    let problem = Problem {
        mu_m3_s2: MU_SUN_PYKEP_M3_S2, g0_m_s2: G0_M_S2,
        craft: traj_core::lowthrust::Spacecraft { m0_kg: j("m0_kg")[0], thrust_n: j("thrust_n")[0], isp_s: j("isp_s")[0] },
        tof_s: j("tof_days")[0] * 86400.0, objective: traj_core::lowthrust::Objective::Fuel,
        r0_m: v3("r0_m"), v0_m_s: v3("v0_m_s"), rf_m: v3("rf_m"), vf_m_s: v3("vf_m_s"),
        arrival: traj_core::lowthrust::Arrival::Fixed,
    };
    let m0 = problem.craft.m0_kg;
    for tol in [1e-12, 1e-8] {
        let sh = Shooting::new(&problem, Tolerances { rtol: tol, atol: tol, max_steps: 100_000 }).unwrap();
        let e = sh.evaluate(&x, 1e-5).unwrap();
        let (t, m) = time(|| sh.evaluate(&x, 1e-5).unwrap().y_final[6] * m0);
        println!("traj evaluate tol {tol:e}: {:.2} us, m_final {m:.9} kg, {:?}, max|F| {:.1e}", t * 1e6, e.stats,
                 e.f[..8].iter().fold(0.0f64, |a, v| a.max(v.abs())));
        let (t, m) = time(|| sh.propagate(&x, 1e-5).unwrap().0[6] * m0);
        println!("traj propagate tol {tol:e}: {:.2} us, m_final {m:.9} kg, {:?}", t * 1e6, sh.propagate(&x, 1e-5).unwrap().1);
    }
    // pykep-core: same non-dimensional state and parameters [mu, c1, c2, eps, l0] as heyoka's udp.ta.
    let sh = Shooting::new(&problem, Tolerances::default()).unwrap();
    let p = sh.params(&x, 1e-5);
    let ivp = InitialValueProblem::new(0.0, sh.initial(&x), sh.tof, [p.mu, p.c1, p.c2, p.eps, p.l0]);
    println!("pars {:?} tof {}", ivp.parameters, sh.tof);
    for tol in [1e-16, 1e-12, 1e-8] {
        let o = IntegratorOptions { relative_tolerance: tol, absolute_tolerance: tol, ..Default::default() };
        match Taylor.propagate(&CartesianMassOptimal, ivp, o) {
            Ok(r) => { let (t, m) = time(|| Taylor.propagate(&CartesianMassOptimal, ivp, o).unwrap().state[6] * m0);
                       println!("pykep-core Taylor tol {tol:e}: {:.2} us, m_final {m:.9} kg, {:?}", t * 1e6, r.stats) }
            Err(e) => println!("pykep-core Taylor tol {tol:e}: error {e}"),
        }
        match Dop853.propagate(&CartesianMassOptimal, ivp, o) {
            Ok(r) => { let (t, m) = time(|| Dop853.propagate(&CartesianMassOptimal, ivp, o).unwrap().state[6] * m0);
                       println!("pykep-core Dop853 tol {tol:e}: {:.2} us, m_final {m:.9} kg, {:?}", t * 1e6, r.stats) }
            Err(e) => println!("pykep-core Dop853 tol {tol:e}: error {e}"),
        }
    }
}
