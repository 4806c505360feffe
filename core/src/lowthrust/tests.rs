use super::dynamics::{self, DIM, Objective, Params};
use super::shooting::Shooting;
use super::*;
use crate::rng::SplitMix64;
use core::ops::ControlFlow;

/// pykep's case A.
pub(crate) fn case_a() -> Problem {
    Problem::PYKEP_CASE_A
}

fn sample_state(rng: &mut SplitMix64) -> [f64; DIM] {
    let mut y = [0.0; DIM];
    for v in y.iter_mut() {
        *v = (rng.next_u64() >> 11) as f64 / 9_007_199_254_740_992.0 - 0.5;
    }
    y[0] += 1.0;
    y[6] = 0.8;
    y
}

#[test]
fn tangent_matches_finite_differences_of_the_dynamics() {
    let mut rng = SplitMix64::new(3);
    for objective in [Objective::Fuel, Objective::Time] {
        for _ in 0..20 {
            let p = Params {
                mu: 1.0,
                c1: 0.05,
                c2: 5.0,
                eps: 0.05,
                l0: 0.3,
                objective,
            };
            let y = sample_state(&mut rng);
            // Columns: the 14 unit directions, then d/dl0.
            let mut st = [0.0; DIM * 16];
            st[..DIM].copy_from_slice(&y);
            for j in 0..DIM {
                st[DIM * (j + 1) + j] = 1.0;
            }
            let mut out = [0.0; DIM * 16];
            dynamics::tangent(&st, &p, Some(14), &mut out);
            for j in 0..15 {
                let h = 1e-6;
                let (mut yp, mut ym, mut pp, mut pm) = (y, y, p, p);
                if j < DIM {
                    yp[j] += h;
                    ym[j] -= h;
                } else {
                    pp.l0 += h;
                    pm.l0 -= h;
                }
                let (mut fp, mut fm) = ([0.0; DIM], [0.0; DIM]);
                dynamics::rhs(&yp, &pp, &mut fp);
                dynamics::rhs(&ym, &pm, &mut fm);
                for i in 0..DIM {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    let an = out[DIM * (j + 1) + i];
                    assert!(
                        (fd - an).abs() <= 1e-6 * (1.0 + fd.abs()),
                        "{objective:?} d f{i} / d y{j}: {an} vs {fd}"
                    );
                }
            }
        }
    }
}

#[test]
fn hamiltonian_gradient_is_the_dynamics() {
    // dH/dlambda = f_state and dH/dstate = -f_costate (with u optimal, by the envelope theorem).
    let mut rng = SplitMix64::new(5);
    for objective in [Objective::Fuel, Objective::Time] {
        let p = Params {
            mu: 1.0,
            c1: 0.05,
            c2: 5.0,
            eps: 0.05,
            l0: 0.3,
            objective,
        };
        let y = sample_state(&mut rng);
        let mut f = [0.0; DIM];
        dynamics::rhs(&y, &p, &mut f);
        for j in 0..DIM {
            let h = 1e-6;
            let (mut yp, mut ym) = (y, y);
            yp[j] += h;
            ym[j] -= h;
            let fd = (dynamics::hamiltonian(&yp, &p) - dynamics::hamiltonian(&ym, &p)) / (2.0 * h);
            let expect = if j < 7 { -f[j + 7] } else { f[j - 7] };
            assert!(
                (fd - expect).abs() <= 1e-6 * (1.0 + fd.abs()),
                "{objective:?} dH/dy{j}: {fd} vs {expect}"
            );
        }
    }
}

fn check_jacobian(shooting: &Shooting, x: &[f64; 9], eps: f64) {
    let n = shooting.unknowns();
    let e = shooting.evaluate(x, eps).unwrap();
    for j in 0..n {
        let h = 1e-7;
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        let fp = shooting.evaluate(&xp, eps).unwrap().f;
        let fm = shooting.evaluate(&xm, eps).unwrap().f;
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * h);
            let an = e.jac[i][j];
            assert!((fd - an).abs() <= 1e-5 * (1.0 + fd.abs()), "dF{i}/dx{j}: {an} vs {fd}");
        }
    }
}

#[test]
fn shooting_jacobian_matches_finite_differences() {
    let tol = dop853::Tolerances {
        rtol: 1e-13,
        atol: 1e-13,
        max_steps: 100_000,
    };
    let s = Shooting::new(&case_a(), tol).unwrap();
    let mut rng = SplitMix64::new(11);
    let x = random_start(&s, &mut rng);
    check_jacobian(&s, &x, 0.5);
    let mut time = case_a();
    time.objective = Objective::Time;
    time.arrival = Arrival::Body {
        body: crate::ephemeris::Body::Mars,
        depart_mjd2000: 400.0,
    };
    let s = Shooting::new(&time, tol).unwrap();
    let x = random_start(&s, &mut rng);
    check_jacobian(&s, &x, 1.0);
    time.arrival = Arrival::Fixed;
    let s = Shooting::new(&time, tol).unwrap();
    check_jacobian(&s, &x, 1.0);
}

/// pykep 3.0.1's final masses (kg): its Pontryagin classes with scipy `root` (`hybr`) and a
/// 26-step smoothing continuation to eps 1e-5 (`tests/data/low_thrust/README.md`).
const PYKEP_CASE_A_KG: f64 = 1259.9008822030;
const PYKEP_CASE_C_KG: f64 = 1049.4338611857;
const PYKEP_CASE_C_TOF_DAYS: f64 = 255.702802384;
const PYKEP_LITERATURE_KG: f64 = 603.9324784654;
/// Agreement asked of a final mass, kg.
const MASS_TOL_KG: f64 = 1e-3;

fn literature_case() -> Problem {
    // Taheri and co-authors' Earth->Mars case (m0 1000 kg, T 0.5 N, Isp 2000 s, 348.795 d).
    Problem {
        mu_m3_s2: problem::MU_SUN_PYKEP_M3_S2,
        g0_m_s2: problem::G0_M_S2,
        craft: Spacecraft {
            m0_kg: 1000.0,
            thrust_n: 0.5,
            isp_s: 2000.0,
        },
        tof_s: 348.795 * 86_400.0,
        objective: Objective::Fuel,
        r0_m: [-140699693e3, -51614428e3, 980e3],
        v0_m_s: [9.774596e3, -28.07828e3, 4.337725e-1],
        rf_m: [-172682023e3, 176959469e3, 7948912e3],
        vf_m_s: [-16.427384e3, -14.860506e3, 9.21486e1],
        arrival: Arrival::Fixed,
    }
}

fn best_of(problem: &Problem, starts: u32, seed: u64) -> (Restarts, Solution) {
    let r = random_restarts(problem, starts, seed, &SolveOptions::default(), |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let best = r.best.expect("at least one start converges");
    (r, best)
}

#[test]
fn case_a_matches_pykep() {
    let (r, best) = best_of(&case_a(), 20, 1);
    assert!(r.converged >= 10, "{} of 20", r.converged);
    assert!(
        (best.m_final_kg - PYKEP_CASE_A_KG).abs() < MASS_TOL_KG,
        "{}",
        best.m_final_kg
    );
    assert!(best.residual <= 1e-9 && best.eps <= 1e-5);
    assert_eq!(best.thrust_arcs, 2);
}

#[test]
fn case_c_minimum_time_matches_pykep() {
    let p = Problem::between_bodies(
        crate::ephemeris::Body::Earth,
        crate::ephemeris::Body::Mars,
        400.0,
        250.0 * 86_400.0,
        Spacecraft::DEFAULT,
        Objective::Time,
    )
    .unwrap();
    let (_, best) = best_of(&p, 20, 3);
    assert!(
        (best.m_final_kg - PYKEP_CASE_C_KG).abs() < MASS_TOL_KG,
        "{}",
        best.m_final_kg
    );
    // 1e-3 kg of propellant is 49 s of flight at full throttle.
    assert!((best.tof_s / 86_400.0 - PYKEP_CASE_C_TOF_DAYS).abs() < 49.0 / 86_400.0);
    assert_eq!(best.thrust_arcs, 1);
}

#[test]
fn literature_case_matches_pykep() {
    let (_, best) = best_of(&literature_case(), 20, 2);
    assert!(
        (best.m_final_kg - PYKEP_LITERATURE_KG).abs() < MASS_TOL_KG,
        "{}",
        best.m_final_kg
    );
}

/// The Pontryagin system written out again, independently of [`dynamics`], for the check below.
fn independent_rhs(y: &[f64; 14], c1: f64, c2: f64, eps: f64, l0: f64) -> [f64; 14] {
    let (r, v, m) = ([y[0], y[1], y[2]], [y[3], y[4], y[5]], y[6]);
    let (lr, lv, lm) = ([y[7], y[8], y[9]], [y[10], y[11], y[12]], y[13]);
    let rn = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let lvn = (lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2]).sqrt();
    let rho = 1.0 - c2 * lvn / m / l0 - lm / l0;
    let u = 2.0 * eps / (rho + 2.0 * eps + (rho * rho + 4.0 * eps * eps).sqrt());
    let rl = r[0] * lv[0] + r[1] * lv[1] + r[2] * lv[2];
    let mut d = [0.0; 14];
    for i in 0..3 {
        d[i] = v[i];
        d[3 + i] = -r[i] / rn.powi(3) - c1 * u / m * lv[i] / lvn;
        d[7 + i] = lv[i] / rn.powi(3) - 3.0 * rl * r[i] / rn.powi(5);
        d[10 + i] = -lr[i];
    }
    d[6] = -c1 / c2 * u;
    d[13] = -c1 * u * lvn / (m * m);
    d
}

#[test]
fn converged_case_a_meets_the_target_under_an_independent_integrator() {
    let (_, best) = best_of(&case_a(), 4, 1);
    let s = Shooting::new(&case_a(), SolveOptions::default().tol).unwrap();
    let p = s.params(&best.x, best.eps);
    let mut y = s.initial(&best.x);
    // Classical RK4 with 4 million equal steps: about ten steps across each throttle switch.
    let steps = 4_000_000;
    let h = s.tof / steps as f64;
    let f = |y: &[f64; 14]| independent_rhs(y, p.c1, p.c2, p.eps, p.l0);
    let add = |y: &[f64; 14], k: &[f64; 14], a: f64| core::array::from_fn::<f64, 14, _>(|i| y[i] + a * k[i]);
    for _ in 0..steps {
        let k1 = f(&y);
        let k2 = f(&add(&y, &k1, h / 2.0));
        let k3 = f(&add(&y, &k2, h / 2.0));
        let k4 = f(&add(&y, &k3, h));
        for i in 0..14 {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    let miss = (0..3)
        .map(|i| (y[i] - s.rf[i]).abs().max((y[3 + i] - s.vf[i]).abs()))
        .fold(0.0, f64::max);
    // 1e-8 of an AU is 1.5 km; of the speed unit, 0.3 mm/s.
    assert!(miss < 1e-8, "miss {miss:e}");
    assert!(
        (y[6] * 1500.0 - best.m_final_kg).abs() < 1e-6,
        "{} vs {}",
        y[6] * 1500.0,
        best.m_final_kg
    );
    assert!(y[13].abs() < 1e-8);
}

#[test]
fn a_hopeless_request_is_a_result_not_an_error() {
    // 20 days to Mars: no start converges, each reports why.
    let mut p = case_a();
    p.tof_s = 20.0 * 86_400.0;
    let mut reasons = 0;
    let r = random_restarts(&p, 3, 1, &SolveOptions::default(), |_, s| {
        assert!(!s.converged);
        reasons += usize::from(s.failure.is_some());
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!((r.converged, reasons), (0, 3));
    assert!(r.best.is_none());
}

#[test]
fn multiple_shooting_jacobian_matches_finite_differences() {
    let s = Shooting::new(
        &case_a(),
        dop853::Tolerances {
            rtol: 1e-13,
            atol: 1e-13,
            max_steps: 100_000,
        },
    )
    .unwrap();
    let mut rng = SplitMix64::new(17);
    let x = random_start(&s, &mut rng);
    let z = multiple::tests_support::start(&s, 3, &x, 0.5);
    let n = 8 + 14 * 2;
    let (_, jac, _) = multiple::tests_support::evaluate(&s, 3, &z, 0.5);
    for c in 0..n {
        let h = 1e-7;
        let (mut zp, mut zm) = (z, z);
        zp[c] += h;
        zm[c] -= h;
        let (fp, _, _) = multiple::tests_support::evaluate(&s, 3, &zp, 0.5);
        let (fm, _, _) = multiple::tests_support::evaluate(&s, 3, &zm, 0.5);
        for r in 0..n {
            let fd = (fp[r] - fm[r]) / (2.0 * h);
            assert!(
                (fd - jac[r][c]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "dF{r}/dz{c}: {} vs {fd}",
                jac[r][c]
            );
        }
    }
}

#[test]
fn multiple_shooting_reaches_single_shootings_optimum() {
    let options = SolveOptions::default();
    let s = Shooting::new(&case_a(), options.tol).unwrap();
    let (_, single) = best_of(&case_a(), 4, 1);
    let mut converged = 0;
    for seed in 1..=4 {
        let x = random_start(&s, &mut SplitMix64::new(seed));
        let m = multiple::solve_multiple(&s, 3, &x, &options).unwrap();
        if m.converged {
            converged += 1;
            assert!(
                (m.m_final_kg - single.m_final_kg).abs() < 1e-6,
                "{} vs {}",
                m.m_final_kg,
                single.m_final_kg
            );
        }
    }
    assert!(converged >= 2, "{converged} of 4");
    assert_eq!(
        multiple::solve_multiple(&s, 5, &single.x, &options),
        Err(multiple::MultipleShootingError::Segments)
    );
}

#[test]
fn restarts_stop_when_asked() {
    let r = random_restarts(&case_a(), 10, 1, &SolveOptions::default(), |k, _| {
        if k == 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap();
    assert_eq!(r.tried, 3);
}

#[test]
fn bad_problems_are_refused_with_the_field() {
    let mut p = case_a();
    p.craft.thrust_n = -1.0;
    assert_eq!(p.validate(), Err(ProblemError::Thrust));
    let mut p = case_a();
    p.r0_m[1] = f64::NAN;
    assert_eq!(
        solve_from(&p, &[0.0; 9], &SolveOptions::default()),
        Err(ProblemError::State)
    );
    let mut p = case_a();
    p.craft.isp_s = 0.0;
    assert_eq!(p.validate(), Err(ProblemError::Isp));
    assert_eq!(
        Problem::between_bodies(
            crate::ephemeris::Body::Earth,
            crate::ephemeris::Body::Mars,
            20_000.0,
            1e7,
            Spacecraft::DEFAULT,
            Objective::Fuel
        ),
        Err(ProblemError::Epoch)
    );
}
