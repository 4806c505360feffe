use super::dynamics::{self, DIM, Objective, Params};
use super::shooting::Shooting;
use super::*;
use crate::rng::SplitMix64;

/// pykep's case A (the Cartesian mass-optimal notebook's default request).
pub(crate) fn case_a() -> Problem {
    Problem {
        mu_m3_s2: problem::MU_SUN_PYKEP_M3_S2,
        g0_m_s2: problem::G0_M_S2,
        craft: Spacecraft::DEFAULT,
        tof_s: 250.0 * 86_400.0,
        objective: Objective::Fuel,
        r0_m: [34110913367.783306, -139910016918.87585, -14037825669.025244],
        v0_m_s: [29090.9902134693, 10000.390168313803, 1003.3858682643288],
        rf_m: [-159018773159.22266, -18832495968.945133, 15781467087.350443],
        vf_m_s: [2781.182556622003, -28898.40730995848, -483.4533989771214],
        arrival: Arrival::Fixed,
    }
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
            let p = Params { mu: 1.0, c1: 0.05, c2: 5.0, eps: 0.05, l0: 0.3, objective };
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
                    assert!((fd - an).abs() <= 1e-6 * (1.0 + fd.abs()), "{objective:?} d f{i} / d y{j}: {an} vs {fd}");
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
        let p = Params { mu: 1.0, c1: 0.05, c2: 5.0, eps: 0.05, l0: 0.3, objective };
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
            assert!((fd - expect).abs() <= 1e-6 * (1.0 + fd.abs()), "{objective:?} dH/dy{j}: {fd} vs {expect}");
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
    let tol = dop853::Tolerances { rtol: 1e-13, atol: 1e-13, max_steps: 100_000 };
    let s = Shooting::new(&case_a(), tol).unwrap();
    let mut rng = SplitMix64::new(11);
    let x = random_start(&s, &mut rng);
    check_jacobian(&s, &x, 0.5);
    let mut time = case_a();
    time.objective = Objective::Time;
    time.arrival = Arrival::Body { body: crate::ephemeris::Body::Mars, depart_mjd2000: 400.0 };
    let s = Shooting::new(&time, tol).unwrap();
    let x = random_start(&s, &mut rng);
    check_jacobian(&s, &x, 1.0);
    time.arrival = Arrival::Fixed;
    let s = Shooting::new(&time, tol).unwrap();
    check_jacobian(&s, &x, 1.0);
}

#[test]
fn case_a_from_random_starts() {
    let options = SolveOptions::default();
    let mut n = 0;
    let r = random_restarts(&case_a(), 20, 1, &options, |k, s| {
        n += 1;
        std::println!(
            "start {k}: conv {} {:?} m {:.7} res {:.1e} arcs {} eps {:.1e} it {} lev {} prop {} steps {} H {:.1e} thr {:.1e}",
            s.converged, s.failure, s.m_final_kg, s.residual, s.thrust_arcs, s.eps, s.iterations, s.levels, s.propagations,
            s.integrator.steps, s.hamiltonian_drift, s.throttle_deviation
        );
    })
    .unwrap();
    std::println!("{} of {} converged; best {:?}", r.converged, r.tried, r.best.map(|b| b.m_final_kg));
    let best = r.best.expect("a converged start");
    assert!((best.m_final_kg - 1259.9008822).abs() < 1e-3, "{}", best.m_final_kg);
}
